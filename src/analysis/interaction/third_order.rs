//! Third-order (2n+1) correction of the linear response (`solver.method:
//! "linear"` with `solver.order: 3`).
//!
//! The objective is `Pi(u) = W(u) + G(u)` with `W = E_s + E_b` and
//! `G = sum_d s f (|l_d| - l0_d)` at full load (energy.rs's `E_d'`, zero at
//! rest). About the reference state
//!
//! ```text
//! W = u.K u / 2 + W3[u,u,u] / 6 + ...      G = G1.u + u.Gamma u / 2 + ...
//! ```
//!
//! where `K` is the elastic Hessian at rest, `G1` the dipole load vector
//! (`-F`) and `Gamma` the dipoles' geometric stiffness at full load, the
//! follower force's `(s f / l0) (I - lhat lhat^T)` on each dipole's relative
//! displacement (energy.rs's dipole block at `u = 0`, `t = 1`). Scaling the
//! loads by `e`, the equilibrium is `u = e u1 + e^2 u2 + ...` with
//!
//! ```text
//! K u1 = -G1            K u2 = -(W3[u1,u1,.] / 2 + Gamma u1)
//! ```
//!
//! and the equilibrium energy `Pi(e) = -(a/2) e^2 + c3 e^3 + O(e^4)`,
//! `a = G1.K^+G1`; by the 2n+1 theorem `c3` needs only `u1`:
//!
//! ```text
//! c3 = W3[u1,u1,u1] / 6 + u1.Gamma u1 / 2
//! ```
//!
//! The loads enter linearly, so `dPi/de = G(u(e))` (envelope theorem):
//! `G = -a e^2 + 3 c3 e^3` and `W = Pi - e dPi/de = (a/2) e^2 - 2 c3 e^3`,
//! every energy to O(f^3), i.e. to O(f^2) relative. The stretch/bend split
//! of `W` needs `u2` (one more back-substitution):
//! `W_s = u1.K_s u1 / 2 + u1.K_s u2 + W3_s[u1,u1,u1] / 6`, likewise bending;
//! their sum is `(a/2) - 2 c3` again (checked in the tests).
//!
//! `W3[u,u,.]` and `W3[u,u,u]` are central differences of the elastic
//! Hessian-vector products `H(+-h u) u` (energy.rs's element Hessians), with
//! `h max|u| = 1e-4`: truncation ~1e-8, roundoff ~1e-12 relative.

use crate::energy::{ElementNodes, Energies, Model};
use crate::solver::Problem;
use crate::sparse::{Cholesky, Pattern};

/// `h max|u|` of the central differences.
const STEP: f64 = 1e-4;

/// The elastic third derivative at rest along `u`.
#[derive(Debug, Clone)]
pub struct Third {
    /// `W3[u, u, .]` (full length 2N).
    pub vector: Vec<f64>,
    /// `W3[u, u, u]` of the stretching and the bending energy.
    pub stretch: f64,
    pub bend: f64,
}

impl Third {
    pub fn total(&self) -> f64 {
        self.stretch + self.bend
    }
}

/// `W3[u,u,.]` and `W3[u,u,u]` (per energy term) at the reference state, by
/// central differences of `H(h u) u` with `h = 1e-4 / max|u|`.
pub fn third_derivative(model: &Model, u: &[f64]) -> Third {
    let mut out = Third {
        vector: vec![0.0; u.len()],
        stretch: 0.0,
        bend: 0.0,
    };
    let umax = u.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    if umax == 0.0 {
        return out;
    }
    let h = STEP / umax;
    for sign in [1.0, -1.0] {
        let w: Vec<f64> = u.iter().map(|x| sign * h * x).collect();
        let c = sign / (2.0 * h);
        let mut sb = [0.0; 2];
        // The elastic energy only (the dipole terms are G's).
        model.for_each_elastic_product(&w, u, |bend, dofs, y| {
            let mut q = 0.0;
            for (&d, &ya) in dofs.iter().zip(y) {
                out.vector[d] += c * ya;
                q += u[d] * ya;
            }
            sb[bend as usize] += q;
        });
        let [s, b] = sb;
        out.stretch += c * s;
        out.bend += c * b;
    }
    out
}

/// `Gamma x` (full length) and `y.Gamma x`: the dipoles' geometric
/// stiffness at full load, from energy.rs's dipole element Hessians at rest.
pub fn dipole_stiffness(model: &Model, x: &[f64], y: &[f64]) -> (Vec<f64>, f64) {
    let zero = vec![0.0; x.len()];
    let nel = model.bonds.len() + model.triplets.len();
    let els: Vec<ElementNodes> = model.element_nodes().collect();
    let mut gx = vec![0.0; x.len()];
    model.for_each_hessian(&zero, 1.0, |k, hk| {
        if k < nel {
            return;
        }
        let nodes = els[k].as_slice();
        for a in 0..4 {
            let ga = 2 * nodes[a / 2] + a % 2;
            for b in 0..4 {
                gx[ga] += hk[4 * a + b] * x[2 * nodes[b / 2] + b % 2];
            }
        }
    });
    let q = gx.iter().zip(y).map(|(a, b)| a * b).sum();
    (gx, q)
}

/// `G1.x`: the linearised dipole term (`sum s f lhat.(x_n - x_m)`).
pub fn load_dot(model: &Model, x: &[f64]) -> f64 {
    let zero = vec![0.0; x.len()];
    let mut g = vec![0.0; x.len()];
    model.gradient_dt(&zero, &mut g);
    g.iter().zip(x).map(|(a, b)| a * b).sum()
}

/// The linear response and its third-order correction at full load.
#[derive(Debug, Clone)]
pub struct Correction {
    /// Energies of the quadratic model (what `linear` reports).
    pub linear: Energies,
    /// Energies to O(f^3).
    pub corrected: Energies,
    /// `c3` (the O(f^3) term of the equilibrium objective).
    pub c3: f64,
    /// `W3[u1,u1,u1]`.
    pub w3: f64,
    /// `u1.Gamma u1`.
    pub dipole_curvature: f64,
    /// Second-order displacement `u2` (pinned gauge).
    pub u2: Vec<f64>,
}

/// The correction of the linear state `u1` (full load, full length) of
/// `model`, with `solve` applying `K^+` in place to a reduced vector (free
/// dofs of `dof`, `n_free` of them).
pub fn correct(
    model: &Model,
    dof: &[u32],
    n_free: usize,
    u1: &[f64],
    solve: impl FnOnce(&mut [f64]),
) -> Correction {
    let w3 = third_derivative(model, u1);
    let (gu1, q) = dipole_stiffness(model, u1, u1);
    // K u2 = -(W3[u1,u1,.]/2 + Gamma u1) on the free dofs.
    let mut r = vec![0.0; n_free];
    for (k, &d) in dof.iter().enumerate() {
        if d != u32::MAX {
            r[d as usize] = -(0.5 * w3.vector[k] + gu1[k]);
        }
    }
    solve(&mut r);
    let mut u2 = vec![0.0; u1.len()];
    for (k, &d) in dof.iter().enumerate() {
        if d != u32::MAX {
            u2[k] = r[d as usize];
        }
    }
    let k11 = model.rest_forms(u1, u1);
    let k12 = model.rest_forms(u1, &u2);
    let dipole_ref: f64 = model.dipoles.iter().map(|d| d.sf * d.len0).sum();
    let g1u1 = load_dot(model, u1);
    let linear = Energies {
        stretch: 0.5 * k11[0],
        bend: 0.5 * k11[1],
        dipole_rest: g1u1,
        dipole_ref,
    };
    let corrected = Energies {
        stretch: 0.5 * k11[0] + k12[0] + w3.stretch / 6.0,
        bend: 0.5 * k11[1] + k12[1] + w3.bend / 6.0,
        dipole_rest: g1u1 + load_dot(model, &u2) + 0.5 * q,
        dipole_ref,
    };
    Correction {
        linear,
        corrected,
        c3: w3.total() / 6.0 + 0.5 * q,
        w3: w3.total(),
        dipole_curvature: q,
        u2,
    }
}

/// Assembles and factorises `K` at rest on `problem`'s free dofs (`None`
/// when it is singular: the correction is then not defined).
pub fn factor_at_rest(problem: &Problem) -> Option<(Pattern, Cholesky)> {
    let m = problem.model;
    let pattern = Pattern::new(m, &problem.dof, problem.n_free);
    let zero = vec![0.0; 2 * m.nodes];
    let mut values = vec![0.0; pattern.nnz()];
    pattern.assemble(m, &zero, 0.0, &mut values);
    let mut chol = Cholesky::new(&pattern).ok()?;
    chol.factor(&pattern, &values, None)?;
    Some((pattern, chol))
}

/// [`correct`] with its own factorisation of `K` (`None` when singular).
pub fn correct_linear(problem: &Problem, u1: &[f64]) -> Option<Correction> {
    let (_, mut chol) = factor_at_rest(problem)?;
    Some(correct(
        problem.model,
        &problem.dof,
        problem.n_free,
        u1,
        |r| chol.solve(r),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::Dipole;
    use crate::lattice::{Lattice, Network};
    use crate::spec::{Dilution, NetworkSpec};

    /// A diluted 12x12 network, one contractile and one extensile dipole
    /// (one across the boundary, one not along a lattice line), and a
    /// smooth-ish test displacement.
    fn setup(kappa: f64) -> (Model, Vec<f64>) {
        let spec = NetworkSpec {
            size: 12,
            p: 0.9,
            seed: 3,
            kappa_tilde: kappa,
            mu: 1.3,
            dilution: Dilution::Independent,
            protect_radius: 0.0,
            prune_dangling: false,
            removed_bonds: None,
        };
        let lat = Lattice::new(12);
        let d = vec![
            Dipole::new(&lat, lat.index(10, 5), lat.index(2, 5), 0.3, 1.0),
            Dipole::new(&lat, lat.index(4, 8), lat.index(6, 9), 0.2, -1.0),
        ];
        let (net, _) = Network::build(&spec, &[]);
        let model = Model::new(&net, 1.3, kappa, d, |_| true);
        let u = (0..2 * 144)
            .map(|k| 0.01 * ((0.37 * k as f64).sin() + 0.5 * (1.3 * k as f64).cos()))
            .collect();
        (model, u)
    }

    #[test]
    fn third_derivative_matches_finite_differences_of_gradient_and_energy() {
        for kappa in [0.0, 0.02, 0.5] {
            let (m, u) = setup(kappa);
            let w = third_derivative(&m, &u);
            // Independent: second differences of the gradient along u,
            // (g(hu) - 2 g(0) + g(-hu)) / h^2 = W3[u,u,.] + O(h^2).
            let h = 1e-3;
            let grad = |s: f64| {
                let x: Vec<f64> = u.iter().map(|v| s * v).collect();
                let mut g = vec![0.0; u.len()];
                m.gradient(&x, 0.0, &mut g);
                g
            };
            let (gp, g0, gm) = (grad(h), grad(0.0), grad(-h));
            let fd: Vec<f64> = (0..u.len())
                .map(|k| (gp[k] - 2.0 * g0[k] + gm[k]) / (h * h))
                .collect();
            let scale = fd.iter().fold(0.0f64, |a, x| a.max(x.abs()));
            let err = (0..u.len())
                .map(|k| (fd[k] - w.vector[k]).abs())
                .fold(0.0f64, f64::max)
                / scale;
            assert!(err < 1e-4, "kappa {kappa}: W3[u,u,.] error {err}");
            let vu: f64 = w.vector.iter().zip(&u).map(|(a, b)| a * b).sum();
            assert!(
                (vu - w.total()).abs() <= 1e-9 * vu.abs(),
                "{vu} {}",
                w.total()
            );
            // Energy: (E(2h) - 2E(h) + 2E(-h) - E(-2h)) / (2 h^3) = W3[u,u,u],
            // per term (stretch, bend).
            let e = |s: f64| {
                let x: Vec<f64> = u.iter().map(|v| s * v).collect();
                m.energies(&x, 0.0)
            };
            let h = 2e-2;
            let (a, b, c, d) = (e(2.0 * h), e(h), e(-h), e(-2.0 * h));
            let fd3 = |f: fn(&Energies) -> f64| {
                (f(&a) - 2.0 * f(&b) + 2.0 * f(&c) - f(&d)) / (2.0 * h * h * h)
            };
            let (fs, fb) = (fd3(|e| e.stretch), fd3(|e| e.bend));
            assert!(
                (fs - w.stretch).abs() <= 2e-3 * w.stretch.abs(),
                "kappa {kappa}: stretch W3 {} vs FD {fs}",
                w.stretch
            );
            if kappa > 0.0 {
                assert!(
                    (fb - w.bend).abs() <= 2e-3 * w.bend.abs() + 1e-12,
                    "kappa {kappa}: bend W3 {} vs FD {fb}",
                    w.bend
                );
            }
        }
    }

    #[test]
    fn dipole_stiffness_is_the_follower_forces_curvature() {
        // u.Gamma u = d^2/dh^2 G(h u) at 0, G = sum s f (|l| - l0).
        let (m, u) = setup(0.1);
        let (_, q) = dipole_stiffness(&m, &u, &u);
        let g = |s: f64| {
            let x: Vec<f64> = u.iter().map(|v| s * v).collect();
            m.energies(&x, 1.0).dipole_rest
        };
        let h = 1e-3;
        let fd = (g(h) - 2.0 * g(0.0) + g(-h)) / (h * h);
        assert!((fd - q).abs() <= 1e-5 * q.abs(), "{fd} vs {q}");
        // And G1.u is its first derivative.
        let fd1 = (g(h) - g(-h)) / (2.0 * h);
        assert!((fd1 - load_dot(&m, &u)).abs() <= 1e-6 * fd1.abs());
    }

    #[test]
    fn split_energies_agree_with_the_envelope_theorem() {
        // W = a/2 - 2 c3 and G = -a + 3 c3 (from u1 alone) equal the
        // u2-based split energies, and the objective is -a/2 + c3.
        let (m, _) = setup(0.01);
        let lat = Lattice::new(12);
        let (label, _) = Network::build(
            &NetworkSpec {
                size: 12,
                p: 0.9,
                seed: 3,
                kappa_tilde: 0.01,
                mu: 1.3,
                dilution: Dilution::Independent,
                protect_radius: 0.0,
                prune_dangling: false,
                removed_bonds: None,
            },
            &[],
        )
        .0
        .components();
        let comp = label[m.dipoles[0].m];
        let keep: Vec<bool> = (0..lat.nodes()).map(|n| label[n] == comp).collect();
        let pin = (0..lat.nodes()).find(|&n| keep[n]).unwrap();
        let mut model = m.clone();
        model.dipoles.retain(|d| keep[d.m] && keep[d.n]);
        let loaded = keep.iter().filter(|&&k| k).count();
        let p = Problem::new(&model, |n| keep[n] && n != pin, loaded);
        let (_, mut chol) = factor_at_rest(&p).expect("rigid");
        let mut r = vec![0.0; p.n_free];
        let mut g = vec![0.0; 2 * model.nodes];
        model.gradient_dt(&vec![0.0; g.len()], &mut g);
        for (k, &d) in p.dof.iter().enumerate() {
            if d != u32::MAX {
                r[d as usize] = -g[k];
            }
        }
        chol.solve(&mut r);
        let mut u1 = vec![0.0; g.len()];
        for (k, &d) in p.dof.iter().enumerate() {
            if d != u32::MAX {
                u1[k] = r[d as usize];
            }
        }
        let c = correct(&model, &p.dof, p.n_free, &u1, |r| chol.solve(r));
        let a = -c.linear.dipole_rest;
        assert!((c.linear.elastic() - 0.5 * a).abs() <= 1e-12 * a);
        let el = c.corrected.elastic();
        assert!(
            (el - (0.5 * a - 2.0 * c.c3)).abs() <= 1e-9 * c.c3.abs(),
            "{el} vs {}",
            0.5 * a - 2.0 * c.c3
        );
        let gd = c.corrected.dipole_rest;
        assert!((gd - (-a + 3.0 * c.c3)).abs() <= 1e-9 * c.c3.abs());
        assert!(c.c3.abs() > 1e-6 * a, "a real correction: {} vs {a}", c.c3);
    }
}
