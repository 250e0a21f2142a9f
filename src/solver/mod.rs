//! Equilibrium solvers behind one interface (SPEC.md §3).
//!
//! Every solver loads incrementally (`steps` equal force increments, each
//! step starting from the previous equilibrium), records per step how well
//! it solved, and reports failure as data (`converged: false` plus a
//! reason) rather than panicking or returning NaN.

mod cg;
mod fire;
pub(crate) mod linear;
mod newton;
mod patch;
mod relax;
mod spectral;

use serde::Serialize;
use std::time::Instant;

use crate::energy::{Energies, Model};
use crate::observer::{Flow, Observer, Progress};
use crate::spec::{Method, ResolvedSolver};

/// The unknowns of one solve: which nodes move.
pub struct Problem<'a> {
    pub model: &'a Model,
    /// Free-dof index of each full dof, `u32::MAX` when fixed.
    pub dof: Vec<u32>,
    pub n_free: usize,
    /// Nodes that take part in the model (free or pinned); the residual is
    /// reported over these.
    pub loaded_nodes: usize,
    /// Keep the state of every load step in [`Solution::step_states`]
    /// (for per-step observables). (default: false)
    pub record_steps: bool,
    /// [`Progress::attempt`] of this solve. (default: 0)
    pub attempt: usize,
}

impl<'a> Problem<'a> {
    /// `free(node)` says which nodes move; `loaded_nodes` counts the nodes
    /// of the loaded part (free plus pinned).
    pub fn new(model: &'a Model, free: impl Fn(usize) -> bool, loaded_nodes: usize) -> Self {
        let mut dof = vec![u32::MAX; 2 * model.nodes];
        let mut n = 0u32;
        for node in 0..model.nodes {
            if free(node) {
                dof[2 * node] = n;
                dof[2 * node + 1] = n + 1;
                n += 2;
            }
        }
        Problem {
            model,
            dof,
            n_free: n as usize,
            loaded_nodes,
            record_steps: false,
            attempt: 0,
        }
    }

    /// Zeroes the fixed components of a full-length vector.
    pub fn mask(&self, g: &mut [f64]) {
        for (x, &d) in g.iter_mut().zip(&self.dof) {
            if d == u32::MAX {
                *x = 0.0;
            }
        }
    }

    fn gather(&self, full: &[f64], red: &mut [f64]) {
        for (k, &d) in self.dof.iter().enumerate() {
            if d != u32::MAX {
                red[d as usize] = full[k];
            }
        }
    }

    fn scatter_add(&self, red: &[f64], alpha: f64, full: &mut [f64]) {
        for (k, &d) in self.dof.iter().enumerate() {
            if d != u32::MAX {
                full[k] += alpha * red[d as usize];
            }
        }
    }
}

/// The energies at `x` if a step may land there: finite, and no dipole
/// collapsed (Newton's and its patches', hence two threads).
pub(crate) fn admissible(model: &Model, x: &[f64], t: f64) -> Option<Energies> {
    let e = model.energies_split(x, t);
    (e.objective().is_finite() && collapsed(model, x).is_none()).then_some(e)
}

/// Residual forces of a full gradient: `(max_i |g_i|, rms over loaded nodes)`.
pub fn residual(g: &[f64], loaded_nodes: usize) -> (f64, f64) {
    let mut max: f64 = 0.0;
    let mut sum = 0.0;
    for c in g.chunks_exact(2) {
        let s = c[0] * c[0] + c[1] * c[1];
        sum += s;
        max = max.max(s);
    }
    (max.sqrt(), (sum / loaded_nodes.max(1) as f64).sqrt())
}

/// The node carrying the largest residual force (where a stall sits:
/// users look there for a mechanism or a near-floppy region).
pub fn worst_node(g: &[f64]) -> usize {
    worst_node_among(g, |_| true)
}

/// The node carrying the largest residual force among those `keep` admits
/// (the first of them if every force is zero).
pub(crate) fn worst_node_among(g: &[f64], keep: impl Fn(usize) -> bool) -> usize {
    let mut best = (-1.0, 0);
    for (k, c) in g.chunks_exact(2).enumerate() {
        let s = c[0] * c[0] + c[1] * c[1];
        if s > best.0 && keep(k) {
            best = (s, k);
        }
    }
    best.1
}

/// Max residual force over all loaded nodes, pinned ones included
/// (`scratch` is overwritten with the full gradient).
pub(crate) fn full_residual(p: &Problem, u: &[f64], t: f64, scratch: &mut [f64]) -> f64 {
    p.model.gradient(u, t, scratch);
    residual(scratch, p.loaded_nodes).0
}

/// Energy terms as reported (SPEC.md §2 names).
#[derive(Debug, Clone, Copy, Serialize, PartialEq, Default)]
pub struct EnergyReport {
    pub stretch: f64,
    pub bend: f64,
    pub elastic: f64,
    pub dipole: f64,
    pub total: f64,
}

impl From<Energies> for EnergyReport {
    fn from(e: Energies) -> Self {
        EnergyReport {
            stretch: e.stretch,
            bend: e.bend,
            elastic: e.elastic(),
            dipole: e.dipole(),
            total: e.total(),
        }
    }
}

/// What one load step did.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StepLog {
    /// 1-based step number.
    pub step: usize,
    /// Load factor `t` (dipole forces are `t f`).
    pub load: f64,
    pub energy: EnergyReport,
    pub max_force: f64,
    pub rms_force: f64,
    /// Relative energy change of the step's last iteration (objective).
    pub rel_energy_change: f64,
    pub iterations: usize,
    pub factorizations: usize,
    /// Newton steps on patches solved alone in this load step.
    pub patch_steps: usize,
    /// Newton iterations of this load step that took a damped
    /// (Levenberg-Marquardt) step, where its own steps crept.
    pub damped_steps: usize,
    pub converged: bool,
    pub wall_ms: f64,
}

/// Result of the Hessian check at the final state.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HessianCheck {
    /// Plain Cholesky of the reduced Hessian succeeded: a strict minimum.
    pub positive_definite: bool,
    /// Cholesky of the Hessian shifted by `1e-10 max|H_ii|` succeeded: no
    /// negative curvature beyond roundoff. True with `positive_definite`
    /// false means zero modes that carry no load (hinges, floppy parts).
    pub positive_semidefinite: bool,
}

/// Size of the factorised system.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct LinearSystem {
    pub dofs: usize,
    /// Nonzeros of the Hessian's lower triangle.
    pub hessian_nnz: usize,
    /// Nonzeros of the Cholesky factor (fill-reducing ordering applied).
    pub factor_nnz: usize,
}

/// Per-stage timings (ms), so a user sees where the time went.
#[derive(Debug, Clone, Copy, Serialize, serde::Deserialize, PartialEq, Default)]
#[serde(default)]
pub struct Timings {
    pub symbolic_ms: f64,
    pub assembly_ms: f64,
    pub factor_ms: f64,
    pub solve_ms: f64,
    pub energy_ms: f64,
    /// Patches solved alone (`newton`): their assembly, factors and steps.
    pub patch_ms: f64,
}

/// The whole solve.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SolveReport {
    pub method: &'static str,
    pub converged: bool,
    /// Why the solve did not converge (absent when it did).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    pub max_force: f64,
    pub rms_force: f64,
    pub iterations: usize,
    pub factorizations: usize,
    /// Inner linear iterations (PCG) summed over the solve, where used.
    pub linear_iterations: usize,
    /// Newton steps on patches solved alone (`newton`; each factors a
    /// small sparse matrix of a few hundred unknowns).
    pub patch_steps: usize,
    /// Newton iterations that took a damped (Levenberg-Marquardt) step
    /// `-(H + s)^-1 g`: near rigidity, where Newton's own steps crept.
    pub damped_steps: usize,
    pub wall_ms: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub hessian: Option<HessianCheck>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub system: Option<LinearSystem>,
    pub timings: Timings,
    pub settings: ResolvedSolver,
    pub steps: Vec<StepLog>,
    /// The solve that was made first and discarded, where there was one:
    /// without the load path's linkages, it left a linkage's anchors
    /// farther apart than the linkage is long (drawn taut, it would carry
    /// force), so this solve is the scene's made again with them solved.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub discarded: Option<Discarded>,
}

/// What a discarded solve cost (see [`SolveReport::discarded`]).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Discarded {
    pub converged: bool,
    pub iterations: usize,
    pub factorizations: usize,
    pub wall_ms: f64,
}

/// Final state and report.
pub struct Solution {
    /// Full displacement vector (2N).
    pub u: Vec<f64>,
    pub report: SolveReport,
    pub energies: Energies,
    /// Displacement at the end of each load step, when
    /// [`Problem::record_steps`] asked for it (empty otherwise).
    pub step_states: Vec<Vec<f64>>,
}

/// Shared per-step bookkeeping for the iterative solvers.
pub(crate) struct Tracker<'o> {
    pub obs: &'o mut dyn Observer,
    pub progress: Progress,
    pub stopped: bool,
}

impl Tracker<'_> {
    /// Reports an iteration; returns true when the observer asks to stop.
    pub fn tick(&mut self, iteration: usize, max_force: f64) -> bool {
        self.tick_e(iteration, max_force, f64::NAN)
    }

    /// As [`Tracker::tick`], with the current objective.
    pub fn tick_e(&mut self, iteration: usize, max_force: f64, energy: f64) -> bool {
        self.progress.iteration = iteration;
        self.progress.max_force = max_force;
        self.progress.energy = energy;
        if self.obs.progress(&self.progress) == Flow::Stop {
            self.stopped = true;
        }
        self.stopped
    }
}

/// Why a step ended.
pub(crate) enum StepEnd {
    Converged,
    Failed(String),
}

impl StepEnd {
    pub fn iteration_limit(max: usize, residual: f64) -> StepEnd {
        StepEnd::Failed(format!(
            "iteration limit {max} reached with residual {residual:.3e}"
        ))
    }
}

/// Shorter dipoles than this fraction of their rest length count as
/// collapsed: the network did not resist the load.
pub const COLLAPSE_FRACTION: f64 = 1e-3;

pub(crate) fn collapsed(model: &Model, u: &[f64]) -> Option<String> {
    collapsed_within(model, u, 1.0)
}

/// The margin of [`near_collapse`].
const NEAR_COLLAPSE: f64 = 2.0;

/// A collapse a solver whose line search will not cross the threshold
/// has met: within [`NEAR_COLLAPSE`] times it. A stall there is a
/// collapse: `E_d = f|l|` pulls the nodes together and the network gives
/// way.
pub(crate) fn near_collapse(model: &Model, u: &[f64]) -> Option<String> {
    collapsed_within(model, u, NEAR_COLLAPSE)
}

/// As [`collapsed`], with the threshold scaled by `margin`: a solver stuck
/// just outside it (its line search will not cross) has met a collapse.
pub(crate) fn collapsed_within(model: &Model, u: &[f64], margin: f64) -> Option<String> {
    model
        .dipole_lengths(u)
        .iter()
        .zip(&model.dipoles)
        .position(|(l, d)| !(l.is_finite() && *l > margin * COLLAPSE_FRACTION * d.len0))
        .map(|k| {
            format!("dipole {k} collapsed (its nodes met): the network cannot resist the load")
        })
}

/// Why a failed load step failed, if a bond collapsed on the way: its two
/// nodes met (a compressed harmonic bond has finite energy at zero length,
/// so a strong enough load can push them through each other, where the
/// bending terms are singular: Newton stalled there at a residual of 1e6,
/// L = 12 p = 0.6 kappa_tilde 1 under f = 5). Checked only on failure: the
/// hot paths check the dipoles alone.
pub(crate) fn collapsed_bond(model: &Model, u: &[f64]) -> Option<String> {
    let r_min = NEAR_COLLAPSE * COLLAPSE_FRACTION;
    model
        .bonds
        .iter()
        .zip(model.bond_lengths(u))
        .find(|(_, r)| !(*r > r_min))
        .map(|(b, _)| {
            format!(
                "bond {}-{} collapsed (its nodes met): the network cannot resist the load",
                b.i, b.j
            )
        })
}

/// Energies (the method's own, else the nonlinear ones) and the max and
/// RMS residual force at `(u, t)`: what a load step and the result report.
fn state_at(problem: &Problem, engine: &dyn StepSolver, u: &[f64], t: f64) -> (Energies, f64, f64) {
    let e = engine
        .energies(u, t)
        .unwrap_or_else(|| problem.model.energies(u, t));
    let mut g = vec![0.0; u.len()];
    problem.model.gradient(u, t, &mut g);
    let (max_force, rms_force) = residual(&g, problem.loaded_nodes);
    (e, max_force, rms_force)
}

/// A fixed pseudo-random number in [-0.5, 0.5) for index `k` (a
/// multiplicative hash): start vectors that are the same on every run.
pub(crate) fn fixed_uniform(k: u64) -> f64 {
    let h = (k + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    (h >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// Times a converged saddle is left before it is reported as one.
const SADDLE_ESCAPES: usize = 3;
/// Force tolerance the last load is solved to again once its state shows
/// negative curvature, if the one asked for is looser. Near rigidity at
/// small bending a state within a loose tolerance need not be near an
/// equilibrium along the softest modes, and the Hessian there is not a
/// minimum's: L = 64 p = 0.48 kappa_tilde 1e-6 at force_tol 1e-6 and 1e-7
/// ended "on a saddle", at total energies 1.6e-9 and 4.1e-8 above the
/// minimum's, which both reach when solved on to this.
const SADDLE_TOL: f64 = 1e-10;

/// Runs `settings.method` on `problem` with `steps` load increments.
pub fn solve(
    problem: &Problem,
    settings: &ResolvedSolver,
    steps: usize,
    obs: &mut dyn Observer,
    solve_index: usize,
    solves: usize,
) -> Solution {
    let start = Instant::now();
    let _running = crate::pair::Running::enter();
    let mut tracker = Tracker {
        obs,
        progress: Progress {
            solve: solve_index,
            solves,
            steps,
            attempt: problem.attempt,
            ..Progress::default()
        },
        stopped: false,
    };
    let mut u = vec![0.0; 2 * problem.model.nodes];
    let mut logs = Vec::with_capacity(steps);
    let mut timings = Timings::default();
    let mut failure = None;
    // iterations, factorisations, linear iterations, patch steps, damped steps
    let mut totals = (0usize, 0usize, 0usize, 0usize, 0usize);
    let mut hessian = None;
    let mut engine: Box<dyn StepSolver + '_> = match settings.method {
        Method::Newton => Box::new(newton::Newton::new(problem, settings, &mut timings)),
        Method::Cg => Box::new(cg::Cg::new(problem, settings)),
        Method::Fire => Box::new(fire::Fire::new(problem, settings)),
        Method::Linear => Box::new(linear::Linear::new(problem)),
    };
    if problem.n_free == 0 {
        failure = Some("no free degrees of freedom: the dipoles touch no bonds".to_string());
    }
    let mut prev_t = 0.0;
    let mut step_states = Vec::new();
    // The last load step's state at `u` (the final one unless `u` moves).
    let mut last_state = None;
    for step in 1..=steps {
        if failure.is_some() {
            break;
        }
        let t = step as f64 / steps as f64;
        tracker.progress.step = step;
        let step_start = Instant::now();
        let out = engine.step(&mut u, prev_t, t, &mut tracker, &mut timings);
        prev_t = t;
        if problem.record_steps {
            step_states.push(u.clone());
        }
        let (e, max_force, rms_force) = out
            .state
            .unwrap_or_else(|| state_at(problem, engine.as_ref(), &u, t));
        last_state = Some((e, max_force, rms_force));
        totals.0 += out.iterations;
        totals.1 += out.factorizations;
        totals.2 += out.linear_iterations;
        totals.3 += out.patch_steps;
        totals.4 += out.damped_steps;
        let converged = matches!(out.end, StepEnd::Converged);
        logs.push(StepLog {
            step,
            load: t,
            energy: e.into(),
            max_force,
            rms_force,
            rel_energy_change: out.rel_energy_change,
            iterations: out.iterations,
            factorizations: out.factorizations,
            patch_steps: out.patch_steps,
            damped_steps: out.damped_steps,
            converged,
            wall_ms: ms(step_start),
        });
        if tracker.stopped {
            failure = Some("stopped by request".to_string());
        } else if let StepEnd::Failed(why) = out.end {
            failure = Some(match collapsed_bond(problem.model, &u) {
                Some(c) if !why.contains("collapsed") => format!("load step {step}: {c}; {why}"),
                _ => format!("load step {step}: {why}"),
            });
        } else if !(e.objective().is_finite() && max_force.is_finite()) {
            failure = Some(format!("load step {step}: non-finite energy or force"));
        }
    }
    if failure.is_none() && settings.check_minimum {
        let (mut check, f) = engine.check_minimum(&u, prev_t, &mut timings);
        totals.1 += f;
        // Converged onto a saddle (the residual vanishes there too, and a
        // symmetric path can lead onto one): step off it along negative
        // curvature and solve the last load again, a bounded number of times.
        for _ in 0..SADDLE_ESCAPES {
            if check.as_ref().is_none_or(|h| h.positive_semidefinite) {
                break;
            }
            let (moved, f) = engine.escape_saddle(&mut u, prev_t, &mut timings);
            totals.1 += f;
            let tightened = engine.tighten();
            if !moved && !tightened {
                break;
            }
            tracing::debug!(target: "fibernet::solver", "left a saddle at the final load");
            let step_start = Instant::now();
            let out = engine.step(&mut u, prev_t, prev_t, &mut tracker, &mut timings);
            totals.0 += out.iterations;
            totals.1 += out.factorizations;
            totals.2 += out.linear_iterations;
            totals.3 += out.patch_steps;
            totals.4 += out.damped_steps;
            if let Some(last) = logs.last_mut() {
                let (e, max_force, rms_force) = out
                    .state
                    .unwrap_or_else(|| state_at(problem, engine.as_ref(), &u, prev_t));
                last_state = Some((e, max_force, rms_force));
                (last.energy, last.max_force, last.rms_force) = (e.into(), max_force, rms_force);
                last.iterations += out.iterations;
                last.factorizations += out.factorizations;
                last.patch_steps += out.patch_steps;
                last.damped_steps += out.damped_steps;
                last.rel_energy_change = out.rel_energy_change;
                last.converged = matches!(out.end, StepEnd::Converged);
                last.wall_ms += ms(step_start);
            }
            if let Some(last) = step_states.last_mut() {
                last.copy_from_slice(&u);
            }
            if tracker.stopped {
                failure = Some("stopped by request".to_string());
                check = None;
                break;
            }
            if let StepEnd::Failed(why) = out.end {
                failure = Some(format!("load step {steps}, after leaving a saddle: {why}"));
                check = None;
                break;
            }
            let (c, f) = engine.check_minimum(&u, prev_t, &mut timings);
            totals.1 += f;
            check = c;
        }
        hessian = check;
    }
    // A non-finite state is never reported: fall back to the last finite one.
    if u.iter().any(|x| !x.is_finite()) {
        u.iter_mut().for_each(|x| *x = 0.0);
        last_state = None;
    }
    let t_final = prev_t;
    let (energies, max_force, rms_force) =
        last_state.unwrap_or_else(|| state_at(problem, engine.as_ref(), &u, t_final));
    if hessian.as_ref().is_some_and(|h| !h.positive_semidefinite) {
        failure = Some(
            "the Hessian at the final state has negative curvature: a saddle, not a stable equilibrium".into(),
        );
    }
    let converged = failure.is_none() && logs.len() == steps && logs.iter().all(|s| s.converged);
    let report = SolveReport {
        method: settings.method.name(),
        converged,
        reason: failure,
        max_force,
        rms_force,
        iterations: totals.0,
        factorizations: totals.1,
        linear_iterations: totals.2,
        patch_steps: totals.3,
        damped_steps: totals.4,
        wall_ms: ms(start),
        hessian,
        system: engine.system(),
        timings,
        settings: settings.clone(),
        steps: logs,
        discarded: None,
    };
    Solution {
        u,
        report,
        energies,
        step_states,
    }
}

pub(crate) fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// What one load step reports back (default: converged, nothing spent).
pub(crate) struct StepOut {
    pub end: StepEnd,
    pub iterations: usize,
    pub factorizations: usize,
    pub linear_iterations: usize,
    pub patch_steps: usize,
    pub damped_steps: usize,
    pub rel_energy_change: f64,
    /// The state at the returned `u` as [`state_at`] would compute it, when
    /// the method has it in hand (Newton's last iteration evaluated both):
    /// the driver then does not evaluate it again.
    pub state: Option<(Energies, f64, f64)>,
}

impl Default for StepOut {
    fn default() -> Self {
        StepOut {
            end: StepEnd::Converged,
            iterations: 0,
            factorizations: 0,
            linear_iterations: 0,
            patch_steps: 0,
            damped_steps: 0,
            rel_energy_change: 0.0,
            state: None,
        }
    }
}

/// One solver's way of taking a load step from `t_prev` to `t`.
pub(crate) trait StepSolver {
    fn step(
        &mut self,
        u: &mut [f64],
        t_prev: f64,
        t: f64,
        tracker: &mut Tracker,
        timings: &mut Timings,
    ) -> StepOut;

    /// Checks that the reduced Hessian at `u` is positive definite
    /// (None when the method has no factorisation to offer). Returns the
    /// check and the factorisations it cost.
    fn check_minimum(
        &mut self,
        u: &[f64],
        t: f64,
        timings: &mut Timings,
    ) -> (Option<HessianCheck>, usize);

    /// Moves `u` off a saddle along a direction of negative curvature of
    /// the Hessian, to strictly lower energy. Returns whether it moved and
    /// the factorisations it cost.
    fn escape_saddle(&mut self, _u: &mut [f64], _t: f64, _timings: &mut Timings) -> (bool, usize) {
        (false, 0)
    }

    /// Lowers the force tolerance to [`SADDLE_TOL`] for a final solve
    /// after a saddle; whether it was looser.
    fn tighten(&mut self) -> bool {
        false
    }

    /// Size of the linear system, for methods that factorise.
    fn system(&self) -> Option<LinearSystem> {
        None
    }

    /// Energies to report, when the method's model differs from the full
    /// nonlinear one (the linear fast path).
    fn energies(&self, _u: &[f64], _t: f64) -> Option<Energies> {
        None
    }
}

/// Relative change `|a - b| / max(|a|, |b|, tiny)`.
pub(crate) fn rel_change(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

/// `T[d, d]`, the energy's third derivative along the full-length
/// direction `d` twice, into `out`, from the gradient `g0` at `u`: the
/// central second difference of the gradient, the largest node move
/// `1e-4 r0` (truncation and roundoff both ~1e-8 relative). `at` and
/// `scratch` are overwritten.
pub(crate) fn gradient_curvature(
    model: &Model,
    (u, t): (&[f64], f64),
    d: &[f64],
    g0: &[f64],
    at: &mut [f64],
    scratch: &mut [f64],
    out: &mut [f64],
) {
    let big = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    if !(big > 0.0 && big.is_finite()) {
        out.iter_mut().for_each(|x| *x = 0.0);
        return;
    }
    let h = 1e-4 / big;
    for sign in [1.0, -1.0] {
        for ((a, &x), &y) in at.iter_mut().zip(u).zip(d) {
            *a = x + sign * h * y;
        }
        model.gradient_split(at, t, if sign > 0.0 { &mut *out } else { &mut *scratch });
    }
    for ((o, &m), &g) in out.iter_mut().zip(scratch.iter()).zip(g0) {
        *o = (*o + m - 2.0 * g) / (h * h);
    }
}

/// Roundoff level of an objective evaluation: energies below this apart are
/// indistinguishable, so a line search may not insist on decrease below it.
pub(crate) fn energy_noise(e: &Energies) -> f64 {
    64.0 * f64::EPSILON * (e.stretch.abs() + e.bend.abs() + e.dipole_rest.abs()) + 1e-300
}

pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
