//! FIRE 2.0 (Guénolé et al., Comput. Mater. Sci. 175, 109584, 2020):
//! damped dynamics with unit masses, semi-implicit Euler, velocity mixing,
//! and the half-step correction on uphill motion.

use super::{dot, residual, Problem, StepEnd, StepOut, StepSolver, Timings, Tracker};
use crate::spec::ResolvedSolver;

/// FIRE 2.0 parameters (the paper's defaults; `dt` scaled to the stiffest
/// lattice mode, `omega_max^2 ~ 9 mu`).
#[derive(Debug, Clone, Copy)]
pub struct FireParams {
    pub dt_start: f64,
    pub dt_max: f64,
    pub dt_min: f64,
    pub n_delay: usize,
    pub f_inc: f64,
    pub f_dec: f64,
    pub alpha_start: f64,
    pub f_alpha: f64,
    pub n_neg_max: usize,
}

impl Default for FireParams {
    fn default() -> Self {
        FireParams {
            dt_start: 0.1,
            dt_max: 0.5,
            dt_min: 0.002,
            n_delay: 20,
            f_inc: 1.1,
            f_dec: 0.5,
            alpha_start: 0.25,
            f_alpha: 0.99,
            n_neg_max: 2000,
        }
    }
}

pub struct Fire<'a> {
    p: &'a Problem<'a>,
    s: ResolvedSolver,
    prm: FireParams,
    v: Vec<f64>,
    f: Vec<f64>,
    v_scratch: Vec<f64>,
}

impl<'a> Fire<'a> {
    pub fn new(p: &'a Problem<'a>, s: &ResolvedSolver) -> Self {
        let n = 2 * p.model.nodes;
        Fire {
            p,
            s: s.clone(),
            prm: FireParams::default(),
            v: vec![0.0; n],
            f: vec![0.0; n],
            v_scratch: vec![0.0; n],
        }
    }
}

impl StepSolver for Fire<'_> {
    fn step(
        &mut self,
        u: &mut [f64],
        _t_prev: f64,
        t: f64,
        tr: &mut Tracker,
        _timings: &mut Timings,
    ) -> StepOut {
        let mut out = StepOut::default();
        let (p, prm) = (self.p, self.prm);
        let tol = self.s.force_tol.unwrap_or(1e-10);
        let mut dt = prm.dt_start;
        let mut alpha = prm.alpha_start;
        let (mut n_pos, mut n_neg) = (0usize, 0usize);
        self.v.iter_mut().for_each(|x| *x = 0.0);
        let grad = |u: &[f64], f: &mut [f64]| {
            p.model.gradient(u, t, f);
            p.mask(f);
            f.iter_mut().for_each(|x| *x = -*x);
        };
        grad(u, &mut self.f);
        let mut e_prev = p.model.energies(u, t).objective();
        loop {
            let (rmax, _) = residual(&self.f, p.loaded_nodes);
            if out.iterations % 16 == 0 && tr.tick(out.iterations, rmax) {
                out.end = StepEnd::Failed("stopped by request".into());
                return out;
            }
            if !rmax.is_finite() {
                out.end = StepEnd::Failed("non-finite force".into());
                return out;
            }
            if rmax <= tol && super::full_residual(p, u, t, &mut self.v_scratch) <= tol {
                return out;
            }
            if out.iterations >= self.s.max_iterations {
                out.end = StepEnd::iteration_limit(self.s.max_iterations, rmax);
                return out;
            }
            if out.iterations % 64 == 0 {
                if let Some(why) = super::collapsed(p.model, u) {
                    out.end = StepEnd::Failed(why);
                    return out;
                }
            }
            out.iterations += 1;
            let power = dot(&self.f, &self.v);
            if power > 0.0 {
                n_pos += 1;
                n_neg = 0;
                if n_pos > prm.n_delay {
                    dt = (dt * prm.f_inc).min(prm.dt_max);
                    alpha *= prm.f_alpha;
                }
            } else {
                n_pos = 0;
                n_neg += 1;
                if n_neg > prm.n_neg_max {
                    out.end = StepEnd::Failed(format!(
                        "{} consecutive uphill steps at residual {rmax:.3e}",
                        prm.n_neg_max
                    ));
                    return out;
                }
                if out.iterations > prm.n_delay {
                    if dt * prm.f_dec >= prm.dt_min {
                        dt *= prm.f_dec;
                    }
                    alpha = prm.alpha_start;
                }
                for k in 0..u.len() {
                    u[k] -= 0.5 * dt * self.v[k];
                    self.v[k] = 0.0;
                }
            }
            // Semi-implicit Euler with FIRE mixing.
            for k in 0..u.len() {
                self.v[k] += dt * self.f[k];
            }
            let vn = dot(&self.v, &self.v).sqrt();
            let fn_ = dot(&self.f, &self.f).sqrt().max(1e-300);
            for k in 0..u.len() {
                self.v[k] = (1.0 - alpha) * self.v[k] + alpha * vn * self.f[k] / fn_;
                u[k] += dt * self.v[k];
            }
            grad(u, &mut self.f);
            if out.iterations % 64 == 0 {
                let e = p.model.energies(u, t).objective();
                out.rel_energy_change = super::rel_change(e, e_prev);
                e_prev = e;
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
