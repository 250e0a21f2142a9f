//! The interaction map (linear response): `E_int` of a test dipole at every
//! lattice offset within a radius of dipole 0, from one factorisation (none
//! on a complete lattice, whose `K` the spectral inverse inverts exactly;
//! both are `solver::linear::RestInverse`).
//!
//! With `K` the elastic Hessian at rest (pinned gauge on dipole 0's
//! component) and `F_k` the dipole forces along the reference separations,
//! linear response gives `E_int = F_1 . K^+ F_2`. `K` is symmetric, so one
//! back-substitution `x_1 = K^+ F_1` serves every offset: each map entry is
//! the dot product `x_1 . F_2` (and `dd = -E_int / (s_1 f_1)`, the change of
//! dipole 1's length, for free). `F_1.K^+F_2` equals the linear scene's
//! `E_el(12) - E_el(1) - E_el(2)` to roundoff.
//!
//! With `order: 3` each entry also gets `e_int_corrected`, the 2n+1
//! (third-order) value (see `analysis::interaction::third_order`): with
//! `u1 = x_1`, `u2 = K^+ F_2` (one more back-substitution per offset) and
//! `M = W3[u1, ., .]` assembled once (central difference of the Hessian
//! along `u1`), the cubic part of `E_int = W(12) - W(1) - W(2)` is
//!
//! ```text
//! dE_int = -(W3[u1,u1,u2] + W3[u1,u2,u2]) - 2 u1.G1 u2 - u2.G1 u2 - u1.G2 u1 - 2 u1.G2 u2
//! ```
//!
//! (`Gk`: dipole k's geometric stiffness): `-2 (c3(12) - c3(1) - c3(2))`.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::cache::Shift;
use super::Point;
use crate::analysis::interaction::third_order;
use crate::energy::{Dipole, Model};
use crate::lattice::Network;
use crate::placement;
use crate::solver::linear::RestInverse;
use crate::solver::{Problem, Timings};
use crate::sparse::Pattern;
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
    /// Third-order `E_int` (map `order: 3`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub e_int_corrected: Option<f64>,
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
    /// 1: linear response; 3: also the third-order `e_int_corrected`.
    pub order: u8,
    pub dipole: [usize; 2],
    /// `E_el` of dipole 0 alone, `F_1.K^+F_1 / 2`.
    pub e_self: f64,
    /// Whether the reference Hessian was singular (regularised; values are
    /// then a pseudo-inverse's and not reliable).
    pub singular: bool,
    /// 1, or 0 on a complete lattice (the spectral inverse).
    pub factorizations: usize,
    /// Solves with `K^+` (back-substitutions, or spectral applications).
    pub solves: usize,
    /// Time to make `K^+`: the factorisation, or the spectral inverse.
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
pub fn interaction_map(group: &Point, radius: f64, order: u8) -> InteractionMap {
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
    // The third-order terms work in the Hessian's pattern; a factor uses it too.
    let pattern = (order == 3).then(|| Pattern::new(&model, &problem.dof, problem.n_free));
    let tf = Instant::now();
    let (mut inverse, singular) =
        RestInverse::new(&problem, pattern.as_ref(), &mut Timings::default())
            .expect("symbolic factorisation");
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
    inverse.solve(&mut x1);
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let e_self = 0.5 * dot(&f1, &x1);
    let full = net.bonds.len() == lat.lattice_bonds();
    let cubic = pattern
        .as_ref()
        .filter(|_| !singular)
        .map(|pattern| Cubic::new(&model, &problem, pattern, &x1, full));
    let mut solves = 1;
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
                e_int_corrected: None,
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
                    entry.e_int_corrected = cubic.as_ref().map(|_| 0.0);
                }
            } else {
                let d2 = Dipole::new(&lat, p2[0], p2[1], template.force, template.kind.sign());
                let f2 = force(&d2);
                let e = dot(&x1, &f2);
                entry.e_int = Some(e);
                entry.delta_d = Some(-e / dip0.sf);
                if let Some(c) = &cubic {
                    let mut x2 = f2;
                    if !c.translate(&problem, size, pair0, p2, d2.sf / dip0.sf, &mut x2) {
                        inverse.solve(&mut x2);
                        solves += 1;
                    }
                    let pattern = pattern.as_ref().expect("made for order 3");
                    entry.e_int_corrected = Some(e + c.delta(&problem, pattern, &dip0, &d2, &x2));
                }
            }
            entries.push(entry);
        }
    }
    InteractionMap {
        group: group.index,
        axes: group.axes.clone(),
        radius,
        perpendicular,
        order,
        dipole: pair0,
        e_self,
        singular,
        factorizations: inverse.factorizations(),
        solves,
        factor_ms,
        wall_ms: t0.elapsed().as_secs_f64() * 1e3,
        entries,
    }
}

/// What the third-order map needs of dipole 0's linear state `u1`.
struct Cubic {
    /// `W3[u1, u1, .]` on the free dofs.
    v: Vec<f64>,
    /// `W3[u1, ., .]` in the Hessian pattern (lower triangle).
    m: Vec<f64>,
    /// `u1` on the free dofs.
    u1: Vec<f64>,
    /// `u1` at every dof (full lattice only: test dipoles congruent to
    /// dipole 0 respond with it translated).
    u1_full: Option<Vec<f64>>,
}

/// Value of free-dof vector `x` at a full dof (0 when fixed).
fn at(problem: &Problem, x: &[f64], k: usize) -> f64 {
    match problem.dof[k] {
        u32::MAX => 0.0,
        d => x[d as usize],
    }
}

/// `x.G_d y`: dipole `d`'s geometric stiffness at full load,
/// `(s f / l0) (I - lhat lhat^T)` on the relative displacements.
fn dipole_form(problem: &Problem, d: &Dipole, x: &[f64], y: &[f64]) -> f64 {
    let rel = |v: &[f64]| {
        [
            at(problem, v, 2 * d.n) - at(problem, v, 2 * d.m),
            at(problem, v, 2 * d.n + 1) - at(problem, v, 2 * d.m + 1),
        ]
    };
    let (a, b) = (rel(x), rel(y));
    let l = [d.l0[0] / d.len0, d.l0[1] / d.len0];
    let (al, bl) = (a[0] * l[0] + a[1] * l[1], b[0] * l[0] + b[1] * l[1]);
    d.sf / d.len0 * (a[0] * b[0] + a[1] * b[1] - al * bl)
}

impl Cubic {
    fn new(model: &Model, problem: &Problem, pattern: &Pattern, x1: &[f64], full: bool) -> Cubic {
        let mut u1 = vec![0.0; 2 * model.nodes];
        for (k, &d) in problem.dof.iter().enumerate() {
            if d != u32::MAX {
                u1[k] = x1[d as usize];
            }
        }
        let third = third_order::third_derivative(model, &u1);
        let mut v = vec![0.0; problem.n_free];
        for (k, &d) in problem.dof.iter().enumerate() {
            if d != u32::MAX {
                v[d as usize] = third.vector[k];
            }
        }
        let umax = u1.iter().fold(0.0f64, |a, x| a.max(x.abs())).max(1e-300);
        let h = 1e-4 / umax;
        let mut m = vec![0.0; pattern.nnz()];
        let mut minus = vec![0.0; pattern.nnz()];
        let up: Vec<f64> = u1.iter().map(|x| h * x).collect();
        let dn: Vec<f64> = u1.iter().map(|x| -h * x).collect();
        // t = 0: elastic only.
        pattern.assemble(model, &up, 0.0, &mut m);
        pattern.assemble(model, &dn, 0.0, &mut minus);
        for (a, b) in m.iter_mut().zip(&minus) {
            *a = (*a - b) / (2.0 * h);
        }
        Cubic {
            v,
            m,
            u1: x1.to_vec(),
            u1_full: full.then_some(u1),
        }
    }

    /// On a full lattice, `x2 = K^+ F_2` for a test dipole `p2` that is
    /// dipole 0 (`p0`) translated, with force ratio `scale`: `u1` moved
    /// by the lattice translation, scaled, and shifted to the pinned gauge
    /// (no back-substitution). False when it does not apply.
    fn translate(
        &self,
        problem: &Problem,
        l: usize,
        p0: [usize; 2],
        p2: [usize; 2],
        scale: f64,
        x2: &mut [f64],
    ) -> bool {
        let Some(u1) = &self.u1_full else {
            return false;
        };
        let (s0, s2) = (Shift::to_origin(l, p0[0]), Shift::to_origin(l, p2[0]));
        if s0.apply(p0[1]) != s2.apply(p2[1]) {
            return false;
        }
        let nodes = u1.len() / 2;
        let mut inv = vec![0; nodes];
        for m in 0..nodes {
            inv[s2.apply(m)] = m;
        }
        let mut u2 = vec![0.0; u1.len()];
        for n in 0..nodes {
            let m = inv[s0.apply(n)];
            u2[2 * m] = scale * u1[2 * n];
            u2[2 * m + 1] = scale * u1[2 * n + 1];
        }
        let pin = (0..nodes)
            .find(|&n| problem.dof[2 * n] == u32::MAX)
            .unwrap_or(0);
        let c = [u2[2 * pin], u2[2 * pin + 1]];
        for (k, &d) in problem.dof.iter().enumerate() {
            if d != u32::MAX {
                x2[d as usize] = u2[k] - c[k % 2];
            }
        }
        true
    }

    /// The cubic part of `E_int` for test dipole `d2` with `x2 = K^+ F_2`.
    fn delta(
        &self,
        problem: &Problem,
        pattern: &Pattern,
        d1: &Dipole,
        d2: &Dipole,
        x2: &[f64],
    ) -> f64 {
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
        let mut mx = vec![0.0; x2.len()];
        pattern.matvec(&self.m, x2, &mut mx);
        let (u1, u2) = (&self.u1[..], x2);
        -(dot(&self.v, u2) + dot(&mx, u2))
            - 2.0 * dipole_form(problem, d1, u1, u2)
            - dipole_form(problem, d1, u2, u2)
            - dipole_form(problem, d2, u1, u1)
            - 2.0 * dipole_form(problem, d2, u1, u2)
    }
}
