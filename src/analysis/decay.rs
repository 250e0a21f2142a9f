//! Strain-energy decay with distance from the dipole (paper Fig. 6).
//!
//! Annuli of width `dR` centred on the dipole midpoint; per annulus the mean
//! bond stretch energy `(mu/2) eps^2` over the bonds whose reference midpoint
//! lies inside. The decay exponent is the least-squares slope of
//! `ln(mean)` against `ln(R + dR/2)` (continuum theory: `-4`).

use serde::Serialize;

use super::{distance, StrainField};
use crate::lattice::Lattice;
use crate::spec::DecaySpec;

/// The continuum prediction for the slope (strain `~ r^-2`).
pub const THEORY_SLOPE: f64 = -4.0;

/// One annulus `[r_inner, r_outer)`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Annulus {
    pub r_inner: f64,
    pub r_outer: f64,
    /// `R + dR/2`, the abscissa of the fit.
    pub r_mid: f64,
    /// Bonds whose midpoint lies inside.
    pub bonds: usize,
    /// Mean `(mu/2) eps^2` (absent when the annulus holds no bond).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_energy: Option<f64>,
    /// Whether the whole annulus lies within half the box (beyond it, the
    /// minimum image folds periodic copies into the ring).
    pub complete: bool,
    /// Whether this annulus entered the fit (not when empty, zero or
    /// incomplete).
    pub fitted: bool,
}

/// The decay analysis.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DecayReport {
    pub settings: DecaySpec,
    pub center: [f64; 2],
    pub annuli: Vec<Annulus>,
    /// Least-squares log-log slope (absent with fewer than two fitted annuli).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slope: Option<f64>,
    /// Its standard error (absent with fewer than three fitted annuli).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slope_error: Option<f64>,
    /// Intercept `ln(mean)` at `r = 1`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub intercept: Option<f64>,
    /// `[first, last]` fitted mid-radius.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fit_range: Option<[f64; 2]>,
    pub fit_points: usize,
    pub theory_slope: f64,
}

/// Annulus means and the log-log fit.
pub fn decay(lat: &Lattice, field: &StrainField, centre: [f64; 2], s: &DecaySpec) -> DecayReport {
    // Count annuli by integer steps so that rounding cannot add or drop one.
    let count = ((s.r_max - s.r_min) / s.d_r + 1e-9).floor().max(0.0) as usize;
    let half_box = 0.5 * lat.width().min(lat.height());
    let mut sum = vec![0.0; count];
    let mut bonds = vec![0usize; count];
    for (m, e) in field.midpoint.iter().zip(&field.energy) {
        let r = distance(lat, centre, *m);
        if r < s.r_min {
            continue;
        }
        let k = ((r - s.r_min) / s.d_r).floor() as usize;
        if k < count {
            sum[k] += e;
            bonds[k] += 1;
        }
    }
    let mut annuli = Vec::with_capacity(count);
    let (mut xs, mut ys) = (Vec::new(), Vec::new());
    for k in 0..count {
        let r_inner = s.r_min + k as f64 * s.d_r;
        let r_outer = r_inner + s.d_r;
        let r_mid = r_inner + 0.5 * s.d_r;
        let mean = (bonds[k] > 0).then(|| sum[k] / bonds[k] as f64);
        let complete = r_outer <= half_box;
        let fitted = complete && mean.is_some_and(|m| m > 0.0 && m.is_finite());
        if fitted {
            xs.push(r_mid.ln());
            ys.push(mean.unwrap_or_default().ln());
        }
        annuli.push(Annulus {
            r_inner,
            r_outer,
            r_mid,
            bonds: bonds[k],
            mean_energy: mean,
            complete,
            fitted,
        });
    }
    let fit = least_squares(&xs, &ys);
    DecayReport {
        settings: s.clone(),
        center: centre,
        fit_range: (xs.len() >= 2).then(|| [xs[0].exp(), xs[xs.len() - 1].exp()]),
        fit_points: xs.len(),
        slope: fit.map(|f| f.slope),
        slope_error: fit.and_then(|f| f.slope_error),
        intercept: fit.map(|f| f.intercept),
        annuli,
        theory_slope: THEORY_SLOPE,
    }
}

/// A straight-line fit `y = intercept + slope x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineFit {
    pub slope: f64,
    pub intercept: f64,
    /// Standard error of the slope, `sqrt(SSR / (n - 2) / Sxx)`.
    pub slope_error: Option<f64>,
}

/// Ordinary least squares; `None` with fewer than two distinct `x`.
pub fn least_squares(xs: &[f64], ys: &[f64]) -> Option<LineFit> {
    let n = xs.len();
    if n < 2 {
        return None;
    }
    let k = n as f64;
    let mx = xs.iter().sum::<f64>() / k;
    let my = ys.iter().sum::<f64>() / k;
    let sxx: f64 = xs.iter().map(|x| (x - mx).powi(2)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let sxy: f64 = xs.iter().zip(ys).map(|(x, y)| (x - mx) * (y - my)).sum();
    let slope = sxy / sxx;
    let intercept = my - slope * mx;
    let ssr: f64 = xs
        .iter()
        .zip(ys)
        .map(|(x, y)| (y - intercept - slope * x).powi(2))
        .sum();
    let slope_error = (n > 2).then(|| (ssr / (k - 2.0) / sxx).sqrt());
    Some(LineFit {
        slope,
        intercept,
        slope_error,
    })
}
