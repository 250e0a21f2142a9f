//! Polak–Ribière nonlinear conjugate gradient: the paper's method.
//!
//! Faithful mode stops when the relative energy change of one iteration is
//! below `energy_tol` by Numerical Recipes' `frprmn` rule,
//! `2 |E_new - E_old| <= tol (|E_new| + |E_old| + 1e-10)`, with the energy zero
//! chosen by `energy_zero` (the paper's `E_d = f|l|` by default). With
//! `force_tol` it runs to a residual-force tolerance instead. The line search
//! is a real one: bracketing, then safeguarded secant steps on the
//! directional derivative until it has fallen to 1% of its initial size.

use super::{dot, energy_noise, residual, Problem, StepEnd, StepOut, StepSolver, Timings, Tracker};
use crate::energy::Energies;
use crate::spec::{EnergyZero, ResolvedSolver};

/// Residual below which the rule's line minimisation finding no lower point
/// is a minimum to roundoff: the default force tolerance of the other
/// methods. Above it a failed search is a stall, reported as one (a kink
/// where the energy is flat and the forces are not, say).
const ROUNDOFF_RESIDUAL: f64 = 1e-10;

pub struct Cg<'a> {
    p: &'a Problem<'a>,
    s: ResolvedSolver,
    g: Vec<f64>,
    d: Vec<f64>,
    trial: Vec<f64>,
    gt: Vec<f64>,
    /// Last accepted step length, the next search's first guess.
    alpha: f64,
}

impl<'a> Cg<'a> {
    pub fn new(p: &'a Problem<'a>, s: &ResolvedSolver) -> Self {
        let n = 2 * p.model.nodes;
        Cg {
            p,
            s: s.clone(),
            g: vec![0.0; n],
            d: vec![0.0; n],
            trial: vec![0.0; n],
            gt: vec![0.0; n],
            alpha: 1.0,
        }
    }

    fn energy_for_rule(&self, e: &Energies) -> f64 {
        match self.s.energy_zero {
            EnergyZero::Absolute => e.total(),
            EnergyZero::Rest => e.objective(),
        }
    }
}

/// Evaluates energy and masked gradient at `u + a d`.
fn probe(
    p: &Problem,
    u: &[f64],
    d: &[f64],
    a: f64,
    t: f64,
    x: &mut [f64],
    g: &mut [f64],
) -> (Energies, f64) {
    for k in 0..u.len() {
        x[k] = u[k] + a * d[k];
    }
    let e = p.model.energies(x, t);
    p.model.gradient(x, t, g);
    p.mask(g);
    (e, dot(g, d))
}

/// Line minimisation of `E(u + a d)`; on success `u` and `g` hold the new
/// point. Returns the step length and number of evaluations.
pub(crate) fn line_min(
    p: &Problem,
    u: &mut [f64],
    g: &mut [f64],
    d: &[f64],
    t: f64,
    a0: f64,
    x: &mut [f64],
    gx: &mut [f64],
) -> Option<(f64, usize)> {
    let e0 = p.model.energies(u, t);
    let f0 = e0.objective();
    let noise = energy_noise(&e0);
    let s0 = dot(g, d);
    if !(s0 < 0.0) {
        return None;
    }
    let mut evals = 0;
    let (mut lo, mut slo, mut flo) = (0.0, s0, f0);
    let mut hi: Option<(f64, f64)> = None;
    let mut a = a0;
    let mut best: Option<f64> = None;
    for _ in 0..60 {
        evals += 1;
        let (e, s) = probe(p, u, d, a, t, x, gx);
        let f = e.objective();
        if !f.is_finite() || super::collapsed(p.model, x).is_some() {
            hi = Some((a, f64::INFINITY));
        } else if f > f0 + 1e-4 * a * s0 + noise {
            hi = Some((a, s));
        } else {
            best = Some(a);
            if s.abs() <= 0.01 * s0.abs() {
                u.copy_from_slice(x);
                g.copy_from_slice(gx);
                return Some((a, evals));
            }
            if s < 0.0 {
                lo = a;
                slo = s;
                flo = f;
            } else {
                hi = Some((a, s));
            }
        }
        let _ = flo;
        a = match hi {
            None => 2.0 * a,
            Some((ah, sh)) => {
                // Secant on the derivative, kept inside the bracket.
                let sec = if sh.is_finite() && sh > slo {
                    lo - slo * (ah - lo) / (sh - slo)
                } else {
                    0.5 * (lo + ah)
                };
                let w = ah - lo;
                if (ah - lo).abs() < 1e-15 * ah.abs().max(1e-300) {
                    break;
                }
                sec.clamp(lo + 0.05 * w, ah - 0.05 * w)
            }
        };
    }
    // Accept the best sufficient-decrease point found, if any.
    let a = best?;
    evals += 1;
    probe(p, u, d, a, t, x, gx);
    u.copy_from_slice(x);
    g.copy_from_slice(gx);
    Some((a, evals))
}

impl StepSolver for Cg<'_> {
    fn step(
        &mut self,
        u: &mut [f64],
        _t_prev: f64,
        t: f64,
        tr: &mut Tracker,
        _timings: &mut Timings,
    ) -> StepOut {
        let mut out = StepOut::default();
        let p = self.p;
        p.model.gradient(u, t, &mut self.g);
        p.mask(&mut self.g);
        for k in 0..u.len() {
            self.d[k] = -self.g[k];
        }
        let mut e_old = self.energy_for_rule(&p.model.energies(u, t));
        loop {
            let (rmax, _) = residual(&self.g, p.loaded_nodes);
            if tr.tick(out.iterations, rmax) {
                out.end = StepEnd::Failed("stopped by request".into());
                return out;
            }
            if let Some(ft) = self.s.force_tol {
                // The pinned node's force is not in the masked gradient;
                // the tolerance holds for the residual we report.
                if rmax <= ft && super::full_residual(p, u, t, &mut self.gt) <= ft {
                    return out;
                }
            }
            if out.iterations >= self.s.max_iterations {
                out.end = StepEnd::iteration_limit(self.s.max_iterations, rmax);
                return out;
            }
            // The line search treats a collapsed dipole as a wall (infinite
            // energy): a network that cannot resist the load leaves CG
            // creeping along it until the iteration limit (L = 20, 200000
            // iterations, 91 s at a residual of 2e-2). Stop at the wall.
            if out.iterations % 64 == 0 {
                if let Some(why) = super::near_collapse(p.model, u) {
                    out.end = StepEnd::Failed(why);
                    return out;
                }
            }
            let g_old = self.g.clone();
            let gg = dot(&g_old, &g_old);
            if gg == 0.0 {
                return out;
            }
            // First guess: the step that moved the largest node by ~0.1 r0 at most.
            let dmax = self
                .d
                .iter()
                .fold(0.0f64, |m, x| m.max(x.abs()))
                .max(1e-300);
            let a0 = self.alpha.min(0.1 / dmax);
            let res = line_min(
                p,
                u,
                &mut self.g,
                &self.d,
                t,
                a0,
                &mut self.trial,
                &mut self.gt,
            );
            out.iterations += 1;
            let Some((a, _)) = res else {
                // No descent along d: restart along -g once, else stall.
                let restart = (0..u.len()).all(|k| self.d[k] == -self.g[k]);
                if restart {
                    if self.s.force_tol.is_none() && rmax <= ROUNDOFF_RESIDUAL {
                        // No lower point along -g at a residual this small:
                        // a minimum to roundoff (a zero load, say). The
                        // line minimisation left the energy as it was, which
                        // meets the rule (as in Numerical Recipes' frprmn).
                        out.rel_energy_change = 0.0;
                        return out;
                    }
                    if self.s.force_tol.is_none() {
                        // The energy rule cannot be met either: report honestly.
                        out.end =
                            StepEnd::Failed(format!("line search stalled at residual {rmax:.3e}"));
                    } else {
                        out.end = StepEnd::Failed(format!(
                            "line search stalled at residual {rmax:.3e} (energy flat to roundoff)"
                        ));
                    }
                    return out;
                }
                for k in 0..u.len() {
                    self.d[k] = -self.g[k];
                }
                continue;
            };
            self.alpha = a;
            let e_new = self.energy_for_rule(&p.model.energies(u, t));
            out.rel_energy_change =
                2.0 * (e_new - e_old).abs() / (e_new.abs() + e_old.abs() + 1e-10);
            if let Some(et) = self.s.energy_tol {
                if out.rel_energy_change <= et {
                    return out;
                }
            }
            e_old = e_new;
            // Polak–Ribière+, restarting on loss of descent.
            let beta = (dot(&self.g, &self.g) - dot(&self.g, &g_old)) / gg;
            let beta = beta.max(0.0);
            for k in 0..u.len() {
                self.d[k] = -self.g[k] + beta * self.d[k];
            }
            if dot(&self.d, &self.g) >= 0.0 {
                for k in 0..u.len() {
                    self.d[k] = -self.g[k];
                }
            }
        }
    }

    fn check_minimum(
        &mut self,
        _: &[f64],
        _: f64,
        _: &mut Timings,
    ) -> (Option<super::HessianCheck>, usize) {
        (None, 0)
    }
}
