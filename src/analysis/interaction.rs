//! Interaction of two dipoles (paper Figs. 8-11, S7, S8), from three solves
//! on the same network: both dipoles (`12`), dipole 1 alone, dipole 2 alone.
//!
//! `E_int = E_el(12) - E_el(1) - E_el(2)` (negative = attractive);
//! `dN = n(C12) - n(C1 u C2)` per cluster kind, with `dN/N1`, `N1 = n(C1)`;
//! node classes common `(C1 u C2) n C12`, gained `C12 - (C1 u C2)`,
//! shielded `C1 - C12`; `dd = |l_1|(12) - |l_1|(1 alone)`.

use serde::Serialize;

use super::clusters::ClusterSets;

pub mod third_order;

/// What the interaction needs from one solve.
#[derive(Debug, Clone)]
pub struct SolveState {
    /// Elastic energy `E_s + E_b`.
    pub elastic: f64,
    /// Its third-order value (linear method with `solver.order: 3`).
    pub elastic_corrected: Option<f64>,
    pub sets: ClusterSets,
    /// `|l|` of each dipole at the final state (its rest length when absent
    /// from the solve).
    pub lengths: [f64; 2],
    pub converged: bool,
}

/// The node classes of one cluster kind.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct NodeClasses {
    pub common: Vec<usize>,
    pub gained: Vec<usize>,
    pub shielded: Vec<usize>,
}

/// Node classes of both kinds (served with the cluster sets).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct InteractionSets {
    pub tensile: NodeClasses,
    pub compressive: NodeClasses,
}

/// `dN` and the class sizes of one cluster kind.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClusterInteraction {
    /// `n(C12)`, `n(C1)`, `n(C2)`, `n(C1 u C2)`.
    pub n_both: usize,
    pub n_first: usize,
    pub n_second: usize,
    pub n_union: usize,
    pub delta_n: i64,
    /// `dN / N1` (absent when `C1` is empty).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub delta_n_ratio: Option<f64>,
    pub common: usize,
    pub gained: usize,
    pub shielded: usize,
}

/// Per-kind pair of numbers, named as CONTRACT.md's `delta_n.tensile`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PerKind<T> {
    pub tensile: T,
    pub compressive: T,
}

/// `dN/N1` per kind (each absent when `C1` of that kind is empty).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Ratios {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tensile: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compressive: Option<f64>,
}

/// Elastic energies of the three solves.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ThreeEnergies {
    pub both: f64,
    pub first: f64,
    pub second: f64,
}

/// The interaction result.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct InteractionReport {
    /// `E_int`, units mu r0^2.
    pub energy: f64,
    pub elastic: ThreeEnergies,
    /// `E_int` from the third-order (2n+1) energies of the three linear
    /// solves (`solver.order: 3`): accurate to O(f^2) relative, where the
    /// linear `energy` is accurate to O(f). `energy_corrected - energy`
    /// estimates the linear value's error.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub energy_corrected: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub elastic_corrected: Option<ThreeEnergies>,
    pub delta_n: PerKind<i64>,
    pub delta_n_ratio: Ratios,
    pub clusters: PerKind<ClusterInteraction>,
    /// `dd = |l_1|(both) - |l_1|(1 alone)`, units r0 (> 0: dipole 2 holds
    /// dipole 1 open).
    pub delta_d: f64,
    /// `|l_1|`, `|l_2|` with both dipoles.
    pub lengths_both: [f64; 2],
    /// `|l_1|` with dipole 1 alone, `|l_2|` with dipole 2 alone.
    pub lengths_alone: [f64; 2],
    /// Reference vector from dipole 1's midpoint to dipole 2's (minimum
    /// image), and its length.
    pub separation: [f64; 2],
    pub distance: f64,
    /// Whether all three solves converged.
    pub converged: bool,
}

fn classes(
    c12: &[usize],
    c1: &[usize],
    c2: &[usize],
    nodes: usize,
) -> (ClusterInteraction, NodeClasses) {
    let mark = |s: &[usize]| {
        let mut m = vec![false; nodes];
        s.iter().for_each(|&i| m[i] = true);
        m
    };
    let (m12, m1, m2) = (mark(c12), mark(c1), mark(c2));
    let mut cl = NodeClasses::default();
    let mut n_union = 0;
    for i in 0..nodes {
        let u = m1[i] || m2[i];
        n_union += u as usize;
        if u && m12[i] {
            cl.common.push(i);
        }
        if m12[i] && !u {
            cl.gained.push(i);
        }
        if m1[i] && !m12[i] {
            cl.shielded.push(i);
        }
    }
    let delta_n = c12.len() as i64 - n_union as i64;
    (
        ClusterInteraction {
            n_both: c12.len(),
            n_first: c1.len(),
            n_second: c2.len(),
            n_union,
            delta_n,
            delta_n_ratio: (!c1.is_empty()).then(|| delta_n as f64 / c1.len() as f64),
            common: cl.common.len(),
            gained: cl.gained.len(),
            shielded: cl.shielded.len(),
        },
        cl,
    )
}

/// Combines the three solves. `separation` is the reference vector between
/// the dipole midpoints.
pub fn interaction(
    both: &SolveState,
    first: &SolveState,
    second: &SolveState,
    nodes: usize,
    separation: [f64; 2],
) -> (InteractionReport, InteractionSets) {
    let (t, tc) = classes(
        &both.sets.tensile,
        &first.sets.tensile,
        &second.sets.tensile,
        nodes,
    );
    let (c, cc) = classes(
        &both.sets.compressive,
        &first.sets.compressive,
        &second.sets.compressive,
        nodes,
    );
    let corrected = match (
        both.elastic_corrected,
        first.elastic_corrected,
        second.elastic_corrected,
    ) {
        (Some(both), Some(first), Some(second)) => Some(ThreeEnergies {
            both,
            first,
            second,
        }),
        _ => None,
    };
    let report = InteractionReport {
        energy: both.elastic - first.elastic - second.elastic,
        elastic: ThreeEnergies {
            both: both.elastic,
            first: first.elastic,
            second: second.elastic,
        },
        energy_corrected: corrected.as_ref().map(|c| c.both - c.first - c.second),
        elastic_corrected: corrected,
        delta_n: PerKind {
            tensile: t.delta_n,
            compressive: c.delta_n,
        },
        delta_n_ratio: Ratios {
            tensile: t.delta_n_ratio,
            compressive: c.delta_n_ratio,
        },
        clusters: PerKind {
            tensile: t,
            compressive: c,
        },
        delta_d: both.lengths[0] - first.lengths[0],
        lengths_both: both.lengths,
        lengths_alone: [first.lengths[0], second.lengths[1]],
        separation,
        distance: separation[0].hypot(separation[1]),
        converged: both.converged && first.converged && second.converged,
    };
    (
        report,
        InteractionSets {
            tensile: tc,
            compressive: cc,
        },
    )
}
