//! The bench's arithmetic: summary statistics, the log-log fit, and the
//! errors of one measurement against its reference.

use serde::{Deserialize, Serialize};

use super::Measure;

/// Reads an `f64` that JSON may hold as `null` (serde_json writes NaN as
/// `null`) back as NaN.
pub fn f64_or_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// Median, minimum and maximum of a sample.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

/// Median (mean of the two middle values for an even count), min and max.
/// `None` for an empty sample or one holding a NaN.
pub fn spread(xs: &[f64]) -> Option<Spread> {
    if xs.is_empty() || xs.iter().any(|x| x.is_nan()) {
        return None;
    }
    let mut v = xs.to_vec();
    v.sort_by(|a, b| a.partial_cmp(b).expect("no NaN"));
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    Some(Spread {
        median,
        min: v[0],
        max: v[n - 1],
    })
}

/// Least-squares line `log y = a + b log x` through positive points.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct PowerFit {
    /// Exponent `b`: `y ~ x^b`.
    pub exponent: f64,
    /// Prefactor `exp(a)`.
    pub prefactor: f64,
    /// Points used.
    pub points: usize,
}

/// Fits `y = c x^b` by least squares in log-log; needs two distinct
/// positive `x` (non-positive points are ignored).
pub fn power_fit(xs: &[f64], ys: &[f64]) -> Option<PowerFit> {
    let pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .filter(|(x, y)| **x > 0.0 && **y > 0.0 && x.is_finite() && y.is_finite())
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return None;
    }
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let b = sxy / sxx;
    Some(PowerFit {
        exponent: b,
        prefactor: (my - b * mx).exp(),
        points: pts.len(),
    })
}

/// The exponents between consecutive points, `log(y2 / y1) / log(x2 /
/// x1)`: where a fit over a series hides a steeper or flatter stretch
/// (pairs with a non-positive or equal `x`, or a non-positive `y`, give
/// none).
pub fn local_exponents(xs: &[f64], ys: &[f64]) -> Vec<f64> {
    let pts: Vec<(f64, f64)> = xs.iter().copied().zip(ys.iter().copied()).collect();
    pts.windows(2)
        .filter_map(|w| {
            let ((x1, y1), (x2, y2)) = (w[0], w[1]);
            let ok = x1 > 0.0 && x2 > 0.0 && y1 > 0.0 && y2 > 0.0 && x1 != x2;
            let b = (y2 / y1).ln() / (x2 / x1).ln();
            (ok && b.is_finite()).then_some(b)
        })
        .collect()
}

/// Errors of one measurement against the reference solve of its scene.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Default)]
pub struct Errors {
    /// `|E_el - E_el,ref| / |E_el,ref|`.
    pub rel_energy: Option<f64>,
    /// `max_i |u_i - u_ref,i|` (Euclidean per node), both fields mean-free.
    pub max_displacement: Option<f64>,
    /// `N - N_ref` of the tensile cluster.
    pub delta_n: Option<i64>,
    /// `E_int - E_int,ref` (interaction scenes).
    pub delta_e_int: Option<f64>,
    /// `|E_int - E_int,ref| / |E_int,ref|`.
    pub rel_e_int: Option<f64>,
}

/// Relative difference with a guard for a zero reference.
pub fn rel_err(x: f64, r: f64) -> f64 {
    (x - r).abs() / r.abs().max(1e-300)
}

/// Largest per-node Euclidean difference of two displacement fields
/// (2 components per node). `None` when the lengths differ.
pub fn max_node_diff(u: &[f64], r: &[f64]) -> Option<f64> {
    if u.len() != r.len() || u.len() % 2 != 0 {
        return None;
    }
    Some(
        u.chunks_exact(2)
            .zip(r.chunks_exact(2))
            .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
            .fold(0.0, f64::max),
    )
}

/// All errors of `m` against `reference`.
pub fn errors(m: &Measure, reference: &Measure) -> Errors {
    let finite = m.elastic.is_finite() && reference.elastic.is_finite();
    Errors {
        rel_energy: finite.then(|| rel_err(m.elastic, reference.elastic)),
        max_displacement: match (&m.u, &reference.u) {
            (Some(u), Some(r)) => max_node_diff(u, r),
            _ => None,
        },
        delta_n: Some(m.tensile_n as i64 - reference.tensile_n as i64),
        delta_e_int: match (m.e_int, reference.e_int) {
            (Some(a), Some(b)) => Some(a - b),
            _ => None,
        },
        rel_e_int: match (m.e_int, reference.e_int) {
            (Some(a), Some(b)) => Some(rel_err(a, b)),
            _ => None,
        },
    }
}

/// The class of a failure reason, for the hard-case table.
pub fn failure_class(reason: &str) -> &'static str {
    let r = reason.to_ascii_lowercase();
    if r.starts_with("not run") {
        "not run"
    } else if r.contains("wall budget") {
        "wall budget"
    } else if r.contains("iteration limit") {
        "iteration cap"
    } else if r.contains("line search") && r.contains("stall") {
        "line-search stall"
    } else if r.contains("line search") {
        "line-search failure"
    } else if r.contains("stall") {
        "stall"
    } else if r.contains("uphill") {
        "uphill steps"
    } else if r.contains("collapsed") {
        "collapse"
    } else if r.contains("different connected components") {
        "split dipole"
    } else if r.contains("no free degrees") {
        "no free dofs"
    } else if r.contains("non-finite") {
        "non-finite"
    } else if r.contains("indefinite") || r.contains("saddle") || r.contains("positive definite") {
        "not a minimum"
    } else if r.contains("singular") {
        "singular Hessian"
    } else if r.contains("child process") {
        "crash"
    } else {
        "other"
    }
}
