//! The observables of the paper (SPEC.md §4), computed from a solved state.
//!
//! Pure functions of the network, a displacement and a centre: no solving,
//! no I/O. `scene` decides which of them a spec asks for and runs them.
//!
//! Conventions shared by every analysis: strains are `eps = r/r0 - 1` of
//! present bonds (r0 = 1); positions are *reference* positions, and every
//! distance from the dipole centre is a minimum-image distance.

pub mod clusters;
pub mod decay;
pub mod histogram;
pub mod interaction;

use serde::Serialize;

use crate::lattice::{Lattice, Network};

/// Per-bond strain of one state, column-wise, in bond-id order.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StrainField {
    /// Node pairs `[i, j]` of the present bonds.
    pub bonds: Vec<[usize; 2]>,
    /// `eps = r/r0 - 1` per bond.
    pub eps: Vec<f64>,
    /// Reference midpoint of each bond, `r_i + e0/2` (may lie up to half a
    /// spacing outside the box; distances use the minimum image).
    pub midpoint: Vec<[f64; 2]>,
    /// Stretch energy `(mu/2) (r - r0)^2` per bond.
    pub energy: Vec<f64>,
}

/// The strain field and node displacements put in a result when
/// `analysis.fields` is asked for.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Fields {
    pub strains: StrainField,
    /// Displacement `[u_x, u_y]` per node (zero mean per loaded component).
    pub displacement: Vec<[f64; 2]>,
    /// Strain and displacement after every load step, when
    /// `analysis.per_step` asked (bond order as in `strains`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub steps: Vec<StepField>,
}

/// The fields after one load step.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StepField {
    pub step: usize,
    pub load: f64,
    pub eps: Vec<f64>,
    pub displacement: Vec<[f64; 2]>,
}

/// Strain of every present bond at displacement `u` (length 2N).
pub fn strains(net: &Network, mu: f64, u: &[f64]) -> StrainField {
    let n = net.bonds.len();
    let mut out = StrainField {
        bonds: Vec::with_capacity(n),
        eps: Vec::with_capacity(n),
        midpoint: Vec::with_capacity(n),
        energy: Vec::with_capacity(n),
    };
    for b in &net.bonds {
        let e0 = Lattice::direction(b.dir);
        let d = [u[2 * b.j] - u[2 * b.i], u[2 * b.j + 1] - u[2 * b.i + 1]];
        // The cancellation-free form: eps stays accurate at 1e-8 strains.
        let (_, dr) = crate::energy::stretch_of(e0, d);
        let p = net.lattice.position(b.i);
        out.bonds.push([b.i, b.j]);
        out.eps.push(dr);
        out.midpoint.push([p[0] + 0.5 * e0[0], p[1] + 0.5 * e0[1]]);
        out.energy.push(0.5 * mu * dr * dr);
    }
    out
}

/// Displacement as `[u_x, u_y]` pairs.
pub fn node_pairs(u: &[f64]) -> Vec<[f64; 2]> {
    u.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

/// Reference midpoint of a dipole `m -> n` (minimum image).
pub fn dipole_midpoint(lat: &Lattice, pair: [usize; 2]) -> [f64; 2] {
    let p = lat.position(pair[0]);
    let l0 = lat.min_image(pair[0], pair[1]);
    [p[0] + 0.5 * l0[0], p[1] + 0.5 * l0[1]]
}

/// The centre of a set of dipoles: the mean of their midpoints, each taken
/// by minimum image from the first one's, so that a pair straddling the
/// periodic boundary has its centre between them and not across the box.
pub fn dipole_centre(lat: &Lattice, pairs: &[[usize; 2]]) -> [f64; 2] {
    let Some(&first) = pairs.first() else {
        return [0.0, 0.0];
    };
    let c0 = dipole_midpoint(lat, first);
    let mut s = [0.0, 0.0];
    for &p in pairs {
        let d = lat.wrap(sub(dipole_midpoint(lat, p), c0));
        s[0] += d[0];
        s[1] += d[1];
    }
    let k = pairs.len() as f64;
    [c0[0] + s[0] / k, c0[1] + s[1] / k]
}

/// Minimum-image vector from `c` to `x`.
pub fn offset_from(lat: &Lattice, c: [f64; 2], x: [f64; 2]) -> [f64; 2] {
    lat.wrap(sub(x, c))
}

/// Minimum-image distance from `c` to `x`.
pub fn distance(lat: &Lattice, c: [f64; 2], x: [f64; 2]) -> f64 {
    let d = offset_from(lat, c, x);
    d[0].hypot(d[1])
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
