//! The interaction map (linear response): `E_int` of a test dipole at every
//! lattice offset within a radius of dipole 0, from one factorisation.
//!
//! With `K` the elastic Hessian at rest (pinned gauge on dipole 0's
//! component) and `F_k` the dipole forces along the reference separations,
//! linear response gives `E_int = F_1 . K^+ F_2`. `K` is symmetric, so one
//! back-substitution `x_1 = K^+ F_1` serves every offset: each map entry is
//! the dot product `x_1 . F_2` (and `dd = -E_int / (s_1 f_1)`, the change of
//! dipole 1's length, for free). `F_1.K^+F_2` equals the linear scene's
//! `E_el(12) - E_el(1) - E_el(2)` to roundoff.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::Point;
use crate::energy::{Dipole, Model};
use crate::lattice::Network;
use crate::placement;
use crate::solver::Problem;
use crate::sparse::{Cholesky, Pattern};
use crate::spec::{DipoleSpec, OffsetSpec};

/// One offset of the test dipole.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MapEntry {
    pub d_x: i64,
    pub d_y: i64,
    /// Reference vector between the dipole midpoints, and its length.
    pub separation: [f64; 2],
    pub distance: f64,
    /// Test dipole's nodes.
    pub nodes: [usize; 2],
    /// `E_int`, units mu r0^2 (absent when not defined, see `note`).
    pub e_int: Option<f64>,
    /// `dd` of dipole 1 (linear).
    pub delta_d: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

/// A map on one network.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct InteractionMap {
    /// Index of the network group (the non-separation axis values).
    pub group: usize,
    pub axes: serde_json::Map<String, serde_json::Value>,
    pub radius: f64,
    /// Whether the test dipole is turned by 90 degrees.
    pub perpendicular: bool,
    pub dipole: [usize; 2],
    /// `E_el` of dipole 0 alone, `F_1.K^+F_1 / 2`.
    pub e_self: f64,
    /// Whether the reference Hessian was singular (regularised; values are
    /// then a pseudo-inverse's and not reliable).
    pub singular: bool,
    pub factorizations: usize,
    /// Back-substitutions.
    pub solves: usize,
    pub factor_ms: f64,
    pub wall_ms: f64,
    pub entries: Vec<MapEntry>,
}

fn midpoint(lat: &crate::lattice::Lattice, p: [usize; 2]) -> [f64; 2] {
    let a = lat.position(p[0]);
    let l = lat.min_image(p[0], p[1]);
    [a[0] + 0.5 * l[0], a[1] + 0.5 * l[1]]
}

/// Computes the map of one group spec: dipole 0 fixed, the test dipole as
/// the spec's dipole 1 (its force, kind and `perpendicular`), or a copy of
/// dipole 0.
pub fn interaction_map(group: &Point, radius: f64) -> InteractionMap {
    let t0 = Instant::now();
    let spec = &group.spec;
    let size = spec.network.size;
    let d0 = spec.dipoles[0].clone();
    let template = spec.dipoles.get(1).cloned().unwrap_or_else(|| d0.clone());
    let perpendicular = template.offset.as_ref().is_some_and(|o| o.perpendicular);
    let pairs0 = placement::resolve_all(size, &spec.dipoles[..1]).expect("validated");
    let pair0 = pairs0[0];
    let (net, _) = Network::build(&spec.network, &pairs0);
    let lat = net.lattice;
    let mu = spec.network.mu;
    let kappa = spec.network.kappa_tilde * mu;
    let dip0 = Dipole::new(&lat, pair0[0], pair0[1], d0.force, d0.kind.sign());
    let (label, _) = net.components();
    let comp = label[pair0[0]];
    let keep = |n: usize| label[n] == comp;
    let model = Model::new(&net, mu, kappa, vec![dip0], keep);
    let pin = (0..lat.nodes()).find(|&n| keep(n)).expect("dipole node");
    let loaded = (0..lat.nodes()).filter(|&n| keep(n)).count();
    let problem = Problem::new(&model, |n| keep(n) && n != pin, loaded);
    let pattern = Pattern::new(&model, &problem.dof, problem.n_free);
    let zero = vec![0.0; 2 * lat.nodes()];
    let mut values = vec![0.0; pattern.nnz()];
    pattern.assemble(&model, &zero, 0.0, &mut values);
    let tf = Instant::now();
    let mut chol = Cholesky::new(&pattern).expect("symbolic factorisation");
    let mut singular = false;
    if chol.factor(&pattern, &values, None).is_none() {
        singular = true;
        let scale = pattern.max_diag(&values).max(1e-300);
        chol.factor(&pattern, &values, Some(1e-12 * scale));
    }
    let factor_ms = tf.elapsed().as_secs_f64() * 1e3;
    // Reduced force vector of a dipole (forces along the reference separation).
    let force = |d: &Dipole| {
        let mut f = vec![0.0; problem.n_free];
        let lhat = [d.l0[0] / d.len0, d.l0[1] / d.len0];
        for (node, s) in [(d.n, -1.0), (d.m, 1.0)] {
            for c in 0..2 {
                let k = problem.dof[2 * node + c];
                if k != u32::MAX {
                    f[k as usize] += s * d.sf * lhat[c];
                }
            }
        }
        f
    };
    let f1 = force(&dip0);
    let mut x1 = f1.clone();
    chol.solve(&mut x1);
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let e_self = 0.5 * dot(&f1, &x1);
    let rows = (radius / crate::lattice::SQRT3_2).ceil() as i64;
    let cols = radius.ceil() as i64 + 1;
    let mut entries = Vec::new();
    let m0 = midpoint(&lat, pair0);
    for d_y in -rows..=rows {
        for d_x in -cols..=cols {
            let off = OffsetSpec {
                of: 0,
                d_x,
                d_y,
                perpendicular,
            };
            let v = placement::offset_vector(&off);
            if v[0].hypot(v[1]) > radius + 1e-9 || (d_x == 0 && d_y == 0 && !perpendicular) {
                continue;
            }
            let test = DipoleSpec {
                nodes: None,
                center: None,
                orientation: None,
                span: None,
                offset: Some(off),
                force: template.force,
                kind: template.kind,
            };
            let Ok(pairs) = placement::resolve_all(size, &[d0.clone(), test]) else {
                continue;
            };
            let p2 = pairs[1];
            let sep = lat.wrap([midpoint(&lat, p2)[0] - m0[0], midpoint(&lat, p2)[1] - m0[1]]);
            let mut entry = MapEntry {
                d_x,
                d_y,
                separation: sep,
                distance: sep[0].hypot(sep[1]),
                nodes: p2,
                e_int: None,
                delta_d: None,
                note: None,
            };
            if p2.iter().any(|n| pair0.contains(n)) {
                entry.note = Some("the test dipole shares a node with dipole 0".into());
            } else if !keep(p2[0]) || !keep(p2[1]) {
                entry.note = Some(if keep(p2[0]) || keep(p2[1]) {
                    "the test dipole's nodes lie in different components".into()
                } else {
                    "the test dipole is not connected to dipole 0: E_int = 0".into()
                });
                if !keep(p2[0]) && !keep(p2[1]) {
                    entry.e_int = Some(0.0);
                    entry.delta_d = Some(0.0);
                }
            } else {
                let d2 = Dipole::new(&lat, p2[0], p2[1], template.force, template.kind.sign());
                let e = dot(&x1, &force(&d2));
                entry.e_int = Some(e);
                entry.delta_d = Some(-e / dip0.sf);
            }
            entries.push(entry);
        }
    }
    InteractionMap {
        group: group.index,
        axes: group.axes.clone(),
        radius,
        perpendicular,
        dipole: pair0,
        e_self,
        singular,
        factorizations: 1,
        solves: 1,
        factor_ms,
        wall_ms: t0.elapsed().as_secs_f64() * 1e3,
        entries,
    }
}
