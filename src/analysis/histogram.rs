//! Strain histograms (paper Figs. 7, S5, S6).
//!
//! Tensile bonds (`eps > 0`; on request also compressed bonds, `eps < 0`)
//! binned in `x = |eps| / eps_th` on log-spaced bins between `min` and
//! `max`, with a `below` bin `[0, min)` (the paper's "eps/eps0 < 1e-2" bin)
//! and an `above` bin `[max, inf)`. The affine prediction: bonds at distance
//! `r` number `~ r dr` and carry `eps ~ r^-2`, so the density per unit `x`
//! goes as `x^-2`.

use serde::Serialize;

use super::decay::least_squares;
use super::{distance, StrainField};
use crate::lattice::Lattice;
use crate::spec::HistogramSpec;

/// The affine exponent of the density `n(x)`.
pub const AFFINE_EXPONENT: f64 = -2.0;

/// One bin `[lo, hi)`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Bin {
    pub lo: f64,
    /// Upper edge (absent for the open `above` bin).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hi: Option<f64>,
    pub count: usize,
    /// Fraction of the histogrammed bonds in this bin.
    pub fraction: f64,
    /// `fraction / (hi - lo)`: the density per unit `x` (log bins only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub density: Option<f64>,
    /// Mean `x = |eps| / eps_th` of its bonds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_x: Option<f64>,
    /// Mean minimum-image distance of its bonds' midpoints from the dipole
    /// centre, units r0.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_distance: Option<f64>,
    /// Affine reference density `A x^-2` at the bin's geometric centre, `A`
    /// fitted to the non-empty log bins (log bins only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub affine: Option<f64>,
}

/// The paper's Fig. S6 measures: the two lowest non-empty bins compared.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LowestBins {
    /// Lower edges of the two bins compared.
    pub lo: [f64; 2],
    /// `fraction(lowest) - fraction(second)`.
    pub delta_fraction: f64,
    /// `mean_x(second) - mean_x(lowest)`.
    pub delta_mean_x: f64,
}

/// One histogram (tensile or compressive bonds).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Histogram {
    /// Bonds histogrammed (the denominator of `fraction`).
    pub bonds: usize,
    pub below: Bin,
    pub bins: Vec<Bin>,
    pub above: Bin,
    /// Least-squares slope of `ln density` vs `ln x` over the non-empty log
    /// bins (affine: -2).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slope: Option<f64>,
    pub affine_exponent: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lowest_bins: Option<LowestBins>,
}

/// Both histograms.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HistogramReport {
    pub settings: HistogramSpec,
    pub threshold: f64,
    pub tensile: Histogram,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compressive: Option<Histogram>,
}

/// Histograms of a strain field about `centre`.
pub fn histograms(
    lat: &Lattice,
    field: &StrainField,
    th: f64,
    centre: [f64; 2],
    s: &HistogramSpec,
) -> HistogramReport {
    let pick = |sign: f64| -> Vec<(f64, f64)> {
        field
            .eps
            .iter()
            .zip(&field.midpoint)
            .filter(|(e, _)| sign * **e > 0.0)
            .map(|(e, m)| (e.abs() / th, distance(lat, centre, *m)))
            .collect()
    };
    HistogramReport {
        settings: s.clone(),
        threshold: th,
        tensile: histogram(&pick(1.0), s),
        compressive: s.compressive.then(|| histogram(&pick(-1.0), s)),
    }
}

/// Bins `(x, distance)` samples.
pub fn histogram(samples: &[(f64, f64)], s: &HistogramSpec) -> Histogram {
    let nb = s.bins;
    let (l0, l1) = (s.min.ln(), s.max.ln());
    let edge = |k: usize| (l0 + (l1 - l0) * k as f64 / nb as f64).exp();
    // Slot 0 = below, 1..=nb = log bins, nb + 1 = above.
    let mut count = vec![0usize; nb + 2];
    let mut sx = vec![0.0; nb + 2];
    let mut sd = vec![0.0; nb + 2];
    for &(x, d) in samples {
        let slot = if x < s.min {
            0
        } else if x >= s.max {
            nb + 1
        } else {
            // Clamp: rounding at an edge must not step outside the range.
            1 + (((x.ln() - l0) / (l1 - l0) * nb as f64).floor() as usize).min(nb - 1)
        };
        count[slot] += 1;
        sx[slot] += x;
        sd[slot] += d;
    }
    let total = samples.len();
    let frac = |k: usize| {
        if total == 0 {
            0.0
        } else {
            count[k] as f64 / total as f64
        }
    };
    let mean = |sum: &[f64], k: usize| (count[k] > 0).then(|| sum[k] / count[k] as f64);
    let mut bins: Vec<Bin> = (1..=nb)
        .map(|k| {
            let (lo, hi) = (edge(k - 1), edge(k));
            Bin {
                lo,
                hi: Some(hi),
                count: count[k],
                fraction: frac(k),
                density: Some(frac(k) / (hi - lo)),
                mean_x: mean(&sx, k),
                mean_distance: mean(&sd, k),
                affine: None,
            }
        })
        .collect();
    // Affine amplitude and measured slope from the non-empty log bins.
    let (mut lx, mut ly) = (Vec::new(), Vec::new());
    for b in &bins {
        if b.count > 0 {
            lx.push((b.lo * b.hi.unwrap_or(b.lo)).sqrt().ln());
            ly.push(b.density.unwrap_or_default().ln());
        }
    }
    if !lx.is_empty() {
        let ln_a = lx
            .iter()
            .zip(&ly)
            .map(|(x, y)| y - AFFINE_EXPONENT * x)
            .sum::<f64>()
            / lx.len() as f64;
        for b in &mut bins {
            let xm = (b.lo * b.hi.unwrap_or(b.lo)).sqrt();
            b.affine = Some((ln_a + AFFINE_EXPONENT * xm.ln()).exp());
        }
    }
    let slope = least_squares(&lx, &ly).map(|f| f.slope);
    let open = |k: usize, lo: f64, hi: Option<f64>| Bin {
        lo,
        hi,
        count: count[k],
        fraction: frac(k),
        density: None,
        mean_x: mean(&sx, k),
        mean_distance: mean(&sd, k),
        affine: None,
    };
    let below = open(0, 0.0, Some(s.min));
    let above = open(nb + 1, s.max, None);
    let lowest_bins = {
        let all: Vec<&Bin> = std::iter::once(&below)
            .chain(&bins)
            .chain(std::iter::once(&above))
            .filter(|b| b.count > 0)
            .collect();
        (all.len() >= 2).then(|| LowestBins {
            lo: [all[0].lo, all[1].lo],
            delta_fraction: all[0].fraction - all[1].fraction,
            delta_mean_x: all[1].mean_x.unwrap_or_default() - all[0].mean_x.unwrap_or_default(),
        })
    };
    Histogram {
        bonds: total,
        below,
        bins,
        above,
        slope,
        affine_exponent: AFFINE_EXPONENT,
        lowest_bins,
    }
}
