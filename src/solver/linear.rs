//! Linear response about the reference state: `K u = F` with `K` the elastic
//! Hessian at rest and `F` the dipole forces along the reference separations.
//! One factorisation serves every load (u scales with the load factor); on
//! a complete lattice none: `K` is then the rest Hessian the spectral
//! inverse inverts exactly ([`super::spectral`]).
//!
//! Energies are those of the quadratic model (`E_el = u.K u / 2`, dipole term
//! linearised), so `E_el = F.K^+F / 2` exactly; the reported residual force is
//! the *nonlinear* one at the linear state: how far the fast path is from
//! true equilibrium.

use std::time::Instant;

use super::spectral::Spectral;
use super::{ms, Problem, StepEnd, StepOut, StepSolver, Timings, Tracker};
use crate::energy::Energies;
use crate::sparse::{Cholesky, Pattern};

pub struct Linear<'a> {
    p: &'a Problem<'a>,
    /// Displacement at full load (t = 1), once solved.
    u1: Option<Vec<f64>>,
    error: Option<String>,
}

impl<'a> Linear<'a> {
    pub fn new(p: &'a Problem<'a>) -> Self {
        Linear {
            p,
            u1: None,
            error: None,
        }
    }

    /// `u1 = K^+ F` for the unit load. Returns the factorisations made.
    fn solve_unit(&mut self, timings: &mut Timings) -> usize {
        let p = self.p;
        let zero = vec![0.0; 2 * p.model.nodes];
        let mut g = vec![0.0; 2 * p.model.nodes];
        p.model.gradient_dt(&zero, &mut g);
        let mut r = vec![0.0; p.n_free];
        p.gather(&g, &mut r);
        r.iter_mut().for_each(|x| *x = -*x);
        let (mut inverse, singular) = match RestInverse::new(p, None, timings) {
            Ok(k) => k,
            Err(e) => {
                self.error = Some(e);
                return 0;
            }
        };
        let t0 = Instant::now();
        inverse.solve(&mut r);
        timings.solve_ms += ms(t0);
        if singular {
            self.error = Some(
                "the reference Hessian is singular (floppy network): linear response is not defined"
                    .into(),
            );
        }
        let mut u1 = zero;
        p.scatter_add(&r, 1.0, &mut u1);
        self.u1 = Some(u1);
        inverse.factorizations()
    }

    /// Energies of the quadratic model at `u` and load factor `t`.
    pub fn quadratic_energies(&self, u: &[f64], t: f64) -> Energies {
        let m = self.p.model;
        let [ks, kb] = m.rest_forms(u, u);
        let mut e = Energies {
            stretch: 0.5 * ks,
            bend: 0.5 * kb,
            ..Energies::default()
        };
        for d in &m.dipoles {
            let du = [u[2 * d.n] - u[2 * d.m], u[2 * d.n + 1] - u[2 * d.m + 1]];
            let lhat = [d.l0[0] / d.len0, d.l0[1] / d.len0];
            e.dipole_rest += t * d.sf * (lhat[0] * du[0] + lhat[1] * du[1]);
            e.dipole_ref += t * d.sf * d.len0;
        }
        e
    }
}

impl StepSolver for Linear<'_> {
    fn step(
        &mut self,
        u: &mut [f64],
        _t_prev: f64,
        t: f64,
        tr: &mut Tracker,
        timings: &mut Timings,
    ) -> StepOut {
        let mut out = StepOut::default();
        if self.u1.is_none() {
            out.factorizations = self.solve_unit(timings);
        }
        if let Some(e) = &self.error {
            out.end = StepEnd::Failed(e.clone());
            return out;
        }
        let u1 = self.u1.as_ref().expect("solved");
        for (x, y) in u.iter_mut().zip(u1) {
            *x = t * y;
        }
        out.iterations = 1;
        if tr.tick(1, 0.0) {
            out.end = StepEnd::Failed("stopped by request".into());
        }
        out
    }

    fn check_minimum(
        &mut self,
        _: &[f64],
        _: f64,
        _: &mut Timings,
    ) -> (Option<super::HessianCheck>, usize) {
        (None, 0)
    }

    fn energies(&self, u: &[f64], t: f64) -> Option<Energies> {
        Some(self.quadratic_energies(u, t))
    }
}

/// `K^+`, `K` the elastic Hessian at rest on a problem's free dofs: the
/// spectral inverse on a complete lattice (exact there, no factorisation),
/// else a factor of `K`. For linear response and the interaction map.
pub enum RestInverse {
    Spectral(Spectral),
    Factor(Box<Cholesky>),
}

impl RestInverse {
    /// The inverse for `p`; a factor is over `pattern`, or over the
    /// problem's own pattern, made only then, if None. The flag: `K` was
    /// singular (floppy at rest, a null space beyond translation) and the
    /// factor is the regularised one, a pseudo-inverse on the loaded
    /// subspace. Err: the symbolic analysis failed.
    pub fn new(
        p: &Problem,
        pattern: Option<&Pattern>,
        timings: &mut Timings,
    ) -> Result<(RestInverse, bool), String> {
        let t0 = Instant::now();
        let spectral = Spectral::new(p.model, &p.dof);
        timings.symbolic_ms += ms(t0);
        if let Some(s) = spectral {
            return Ok((RestInverse::Spectral(s), false));
        }
        let t0 = Instant::now();
        let own;
        let pattern = match pattern {
            Some(q) => q,
            None => {
                own = Pattern::new(p.model, &p.dof, p.n_free);
                &own
            }
        };
        timings.symbolic_ms += ms(t0);
        let t0 = Instant::now();
        let zero = vec![0.0; 2 * p.model.nodes];
        let mut values = vec![0.0; pattern.nnz()];
        pattern.assemble(p.model, &zero, 0.0, &mut values);
        timings.assembly_ms += ms(t0);
        let t0 = Instant::now();
        let mut chol = Cholesky::new(pattern)?;
        timings.symbolic_ms += ms(t0);
        let t0 = Instant::now();
        let singular = chol.factor(pattern, &values, None).is_none();
        if singular {
            let scale = pattern.max_diag(&values).max(1e-300);
            chol.factor(pattern, &values, Some(1e-12 * scale));
        }
        timings.factor_ms += ms(t0);
        Ok((RestInverse::Factor(Box::new(chol)), singular))
    }

    /// `x <- K^+ x`.
    pub fn solve(&mut self, x: &mut [f64]) {
        match self {
            RestInverse::Factor(c) => c.solve(x),
            RestInverse::Spectral(s) => s.apply(x),
        }
    }

    /// Factorisations it took: 1, or 0 for the spectral inverse.
    pub fn factorizations(&self) -> usize {
        usize::from(matches!(self, RestInverse::Factor(_)))
    }
}
