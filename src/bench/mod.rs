//! `fibernet bench`: the speed-against-error report (issue 6).
//!
//! Every (scene, solver) measurement runs in its own child process
//! (`fibernet bench --one JOB`, hidden), so the peak memory reported is that
//! solve's own (the child's VmHWM). Each scene is first solved by a tight
//! Newton reference; every other solver's energy, displacement, tensile
//! cluster and interaction energy are compared with it. Iterative solvers
//! run under an iteration cap and a wall budget; a run that hits either is
//! reported as failed with its reason, and tighter tolerances of the same
//! family on the same scene are then not run (recorded as such).
//!
//! Outputs (in `--out`): `bench.json` (everything), `bench.md` (tables),
//! `time_vs_error.svg` (log-log plot, hand-written SVG).

mod measure;
pub mod report;
pub mod stats;
pub mod targets;

use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

pub use measure::{
    child_main, measure, measure_in_child, seconds, tensile_n, vm_hwm_kb, Job, Measure,
};
pub use stats::{errors, local_exponents, power_fit, spread, Errors, PowerFit, Spread};

/// Iteration cap per load step for `cg` in the bench: its own default.
pub const ITERATION_CAP: usize = 200_000;
/// Iteration cap per load step for `fire` in the bench: its own default.
/// (The bench at `156c579` capped it at cg's, which ended FIRE on L = 64
/// p = 0.48 kappa_tilde 1e-6 at 1e-10 after 27 s of its 116 s budget, 28x
/// Newton's time.)
pub const FIRE_ITERATION_CAP: usize = 1_000_000;

/// The bench's iteration cap per load step for `method` (cg or fire).
fn cap(method: &str) -> usize {
    if method == "fire" {
        FIRE_ITERATION_CAP
    } else {
        ITERATION_CAP
    }
}
/// A first run slower than this (ms) is not repeated...
pub const REPEAT_BELOW_MS: f64 = 2_000.0;
/// ...except Newton's on a standard scene, below this: its median is every
/// target ratio's numerator, and L = 64 p = 0.67 at kappa_tilde 1e-6 (~1.6 s)
/// had one first run at 2211 ms on a slow spell of the host (at `cc61363`),
/// which then stood alone for the row...
pub const NEWTON_REPEAT_BELOW_MS: f64 = 10_000.0;
/// ...and a scaling point's, below this: the fitted exponent leans on
/// the L = 256 points, and one run of those on this shared host can fall
/// in a slow spell (the run at `e290dce`: p = 0.8 took 18.2 s in one,
/// with the calibration after it 1.15-1.37x slow). The two more runs of
/// both L = 256 points cost ~40 s (2.2 s and 16.4 s each at `44af779`).
pub const SCALING_REPEAT_BELOW_MS: f64 = 30_000.0;
/// A scaling point's runs go on past the plan's repeats, up to
/// `SCALING_MAX_RUNS` in all, while they add up to less than this (ms):
/// every point weighs the same in the fit, and the small ones are cheap to
/// time again. Their run-to-run spread here is wide (L = 32 p = 0.8: 27-46
/// ms over 8 back-to-back runs; its median of three was 41.7 ms at
/// `b3792eb` against 27.9 ms the run before, with the same counts, and
/// moved the p = 0.8 exponent from 1.49 to 1.41). With 3 s, the L = 32 and
/// 64 points get 9 runs each and p = 1 at L = 128 eight (at `66433cb`; ~5 s
/// more in all), the others the repeats.
pub const SCALING_RUNS_WITHIN_MS: f64 = 3_000.0;
/// See [`SCALING_RUNS_WITHIN_MS`].
pub const SCALING_MAX_RUNS: usize = 9;

/// One solver configuration of the bench.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SolverCase {
    /// Row label, e.g. `cg f<=1e-8`.
    pub label: String,
    /// Series of the plot: `newton`, `cg paper (|l|)`, `cg paper (|l|-l0)`,
    /// `cg force_tol`, `fire force_tol`, `linear` (`newton force_tol` is
    /// drawn in `newton`'s).
    pub family: String,
    pub force_tol: Option<f64>,
    /// The `solver` object of the spec.
    pub solver: Value,
}

fn case(label: &str, family: &str, force_tol: Option<f64>, solver: Value) -> SolverCase {
    SolverCase {
        label: label.into(),
        family: family.into(),
        force_tol,
        solver,
    }
}

/// Label and family of Newton solved without the helper thread.
pub const NEWTON_ONE_THREAD: &str = "newton 1 thread";
/// Label and family of Newton solved after a first, untimed solve of the
/// same scene in the same process ([`Job::warm`]).
pub const NEWTON_WARM: &str = "newton warm";

/// Newton's default force tolerance (`solver.force_tol`), at which its
/// `newton` rows run.
pub const NEWTON_TOL: f64 = 1e-10;
/// Family of Newton's rows at the plan's tolerances looser than
/// [`NEWTON_TOL`] (plotted in the `newton` series).
pub const NEWTON_FORCE_TOL: &str = "newton force_tol";

/// Newton at its defaults: the row every target is judged on.
fn newton_case() -> SolverCase {
    case(
        "newton",
        "newton",
        Some(NEWTON_TOL),
        json!({"method": "newton"}),
    )
}

/// The solver set: newton (default 1e-10) with and without the helper
/// thread ([`crate::pair`]) and after a first solve in its process
/// ([`NEWTON_WARM`]), cg with the paper's rule under
/// both energy zeros, cg and fire to each force tolerance, linear, and
/// newton to each force tolerance looser than its default.
pub fn solver_cases(tols: &[f64], paper_rest: bool) -> Vec<SolverCase> {
    let mut v = vec![
        newton_case(),
        // The same on one thread: what the helper thread buys (cg and fire
        // run on one).
        case(
            NEWTON_ONE_THREAD,
            NEWTON_ONE_THREAD,
            Some(NEWTON_TOL),
            json!({"method": "newton"}),
        ),
        // The same after a first solve in its process: every run here is a
        // fresh process, whose first solve ran slower (`Job::warm`).
        case(
            NEWTON_WARM,
            NEWTON_WARM,
            Some(NEWTON_TOL),
            json!({"method": "newton"}),
        ),
    ];
    v.push(case(
        "cg 2e-6 |l|",
        "cg paper (|l|)",
        None,
        json!({"method": "cg", "energy_zero": "absolute", "max_iterations": ITERATION_CAP}),
    ));
    if paper_rest {
        v.push(case(
            "cg 2e-6 |l|-l0",
            "cg paper (|l|-l0)",
            None,
            json!({"method": "cg", "energy_zero": "rest", "max_iterations": ITERATION_CAP}),
        ));
    }
    for m in ["cg", "fire"] {
        for &t in tols {
            v.push(case(
                &format!("{m} f<={t:e}"),
                &format!("{m} force_tol"),
                Some(t),
                json!({"method": m, "force_tol": t, "max_iterations": cap(m)}),
            ));
        }
    }
    v.push(case("linear", "linear", None, json!({"method": "linear"})));
    // Newton to the looser tolerances too: what each buys it (the targets
    // are judged on `newton`, at its default 1e-10). Last, so that the
    // other rows keep their places.
    for &t in tols.iter().filter(|&&t| t > NEWTON_TOL) {
        v.push(case(
            &format!("newton f<={t:e}"),
            NEWTON_FORCE_TOL,
            Some(t),
            json!({"method": "newton", "force_tol": t}),
        ));
    }
    v
}

/// A scene of the bench.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Scene {
    pub name: String,
    /// The spec without its `solver` object.
    pub spec: Value,
}

/// The default dipole of an `L` lattice: row `L/2`, columns `L/2` and `L/2 + 4`.
pub fn centre_dipole(l: usize) -> [usize; 2] {
    let c = (l / 2) * l + l / 2;
    [c, c + 4]
}

fn scene(l: usize, p: f64, kappa: f64, dipoles: Value, interaction: bool) -> Value {
    json!({
        "network": {"size": l, "p": p, "seed": 1, "kappa_tilde": kappa},
        "dipoles": dipoles,
        "interaction": interaction,
    })
}

fn std_scene(l: usize, p: f64, kappa: f64) -> Scene {
    Scene {
        name: format!("L={l} p={p} k={kappa:e}"),
        spec: scene(l, p, kappa, json!([{"nodes": centre_dipole(l)}]), false),
    }
}

fn interaction_scene(l: usize, dx: usize) -> Scene {
    let [a, b] = centre_dipole(l);
    Scene {
        name: format!("L={l} p=1 k=1e-6 E_int d_x={dx}"),
        spec: scene(
            l,
            1.0,
            1e-6,
            json!([{"nodes": [a, b]}, {"nodes": [a + dx, b + dx]}]),
            true,
        ),
    }
}

/// The standard scenes.
pub fn standard_scenes(quick: bool) -> Vec<Scene> {
    if quick {
        return vec![
            std_scene(32, 1.0, 1e-6),
            std_scene(32, 0.6, 1e-6),
            interaction_scene(32, 8),
        ];
    }
    let mut v = Vec::new();
    for p in [1.0, 0.8, 0.67, 0.6, 0.48] {
        for k in [1e-6, 1e-2] {
            v.push(std_scene(64, p, k));
        }
    }
    v.push(std_scene(96, 1.0, 1e-6));
    v.push(interaction_scene(64, 16));
    v
}

/// Bonds to remove so that both nodes of the dipole `[m, n]` (n to the
/// right of m along x) keep only two bonds each, at 60 degrees.
pub fn coordination_two(l: usize, m: usize, n: usize) -> Vec<[usize; 2]> {
    let lat = crate::lattice::Lattice::new(l);
    let mut removed = Vec::new();
    for (node, keep) in [(m, [0usize, 1]), (n, [3, 2])] {
        for d in 0..6 {
            if !keep.contains(&d) {
                removed.push([node, lat.neighbour(node, d)]);
            }
        }
    }
    removed
}

/// The hard cases of the core issue.
pub fn hard_scenes(quick: bool) -> Vec<Scene> {
    let l = if quick { 16 } else { 64 };
    let [a, b] = centre_dipole(l);
    let mut v = Vec::new();
    let (ps, ks): (&[f64], &[f64]) = if quick {
        (&[0.48], &[0.0])
    } else {
        (&[0.67, 0.6, 0.48, 0.44, 0.35], &[1e-6, 1e-2, 0.0])
    };
    for &p in ps {
        for &k in ks {
            v.push(std_scene(l, p, k));
        }
    }
    let row = (l / 2) * l;
    let mut extra = vec![
        (
            "dipole across the boundary",
            json!({"network": {"size": l, "p": 0.8, "seed": 1},
                   "dipoles": [{"nodes": [row + l - 2, row + 2]}]}),
        ),
        (
            "dipole nodes of coordination 2",
            json!({"network": {"size": l, "removed_bonds": coordination_two(l, a, b)},
                   "dipoles": [{"nodes": [a, b]}]}),
        ),
        (
            "two dipoles sharing a node",
            json!({"network": {"size": l, "p": 0.8, "seed": 1},
                   "dipoles": [{"nodes": [a, b]}, {"nodes": [b, b + 4]}]}),
        ),
        (
            "f = 2",
            json!({"network": {"size": l, "p": 0.8, "seed": 1},
                   "dipoles": [{"nodes": [a, b], "force": 2.0}]}),
        ),
        (
            "f = 1e-8",
            json!({"network": {"size": l, "p": 0.8, "seed": 1},
                   "dipoles": [{"nodes": [a, b], "force": 1e-8}]}),
        ),
        (
            "L = 4",
            json!({"network": {"size": 4}, "dipoles": [{"nodes": [0, 1]}]}),
        ),
    ];
    if quick {
        extra.retain(|(n, _)| n.starts_with("two") || n.starts_with("L ="));
    }
    for (name, spec) in extra {
        v.push(Scene {
            name: format!("{name} (L={})", spec["network"]["size"]),
            spec,
        });
    }
    v
}

/// Newton across dilution seeds near rigidity at small bending, where the
/// path to equilibrium is least predictable: one seed says little.
pub fn seed_scenes(quick: bool) -> Vec<Scene> {
    let (l, ps, seeds): (usize, &[f64], u64) = if quick {
        (16, &[0.6], 2)
    } else {
        (64, &[0.67, 0.6, 0.48, 0.44, 0.35], 4)
    };
    let mut v = Vec::new();
    for &p in ps {
        for seed in 1..=seeds {
            let mut spec = scene(l, p, 1e-6, json!([{"nodes": centre_dipole(l)}]), false);
            spec["network"]["seed"] = json!(seed);
            v.push(Scene {
                name: format!("L={l} p={p} k=1e-6 seed {seed}"),
                spec,
            });
        }
    }
    v
}

/// Solvers tried on the hard cases.
pub fn hard_solvers() -> Vec<SolverCase> {
    vec![
        newton_case(),
        case(
            "cg 2e-6 |l|",
            "cg paper (|l|)",
            None,
            json!({"method": "cg", "max_iterations": ITERATION_CAP}),
        ),
        case(
            "cg f<=1e-8",
            "cg force_tol",
            Some(1e-8),
            json!({"method": "cg", "force_tol": 1e-8, "max_iterations": ITERATION_CAP}),
        ),
        case(
            "fire f<=1e-8",
            "fire force_tol",
            Some(1e-8),
            json!({"method": "fire", "force_tol": 1e-8, "max_iterations": FIRE_ITERATION_CAP}),
        ),
        case("linear", "linear", None, json!({"method": "linear"})),
    ]
}

/// Bench parameters.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Plan {
    pub quick: bool,
    pub repeats: usize,
    pub budget_s: f64,
    pub hard_budget_s: f64,
    pub scaling_budget_s: f64,
    pub reference_budget_s: f64,
    pub tolerances: Vec<f64>,
    pub scaling_sizes: Vec<usize>,
    /// cg's iteration cap per load step (fire's too in reports from before
    /// `fire_iteration_cap`).
    pub iteration_cap: usize,
    /// fire's iteration cap per load step; 0 in reports from before it.
    #[serde(default)]
    pub fire_iteration_cap: usize,
    pub repeat_below_ms: f64,
    /// The same for scaling points; 0 in reports from before it, where
    /// `repeat_below_ms` applied to them too (only a measuring plan,
    /// always new, reads it).
    #[serde(default)]
    pub scaling_repeat_below_ms: f64,
    /// The same for Newton on the standard scenes; 0 in reports from
    /// before it, where `repeat_below_ms` applied.
    #[serde(default)]
    pub newton_repeat_below_ms: f64,
    /// A scaling point's runs go on, up to `scaling_max_runs` in all, while
    /// they add up to less than this (ms); 0 in reports from before it.
    #[serde(default)]
    pub scaling_runs_within_ms: f64,
    #[serde(default)]
    pub scaling_max_runs: usize,
    /// On the standard scenes a cg or fire run to a force tolerance may run
    /// until it is this many times slower than newton there (so a target
    /// ratio can be shown, or shown to be missed), when that stays within
    /// `long_budget_s`; otherwise it has `budget_s`. 0 in reports from
    /// before the rule.
    #[serde(default)]
    pub ratio_budget: f64,
    #[serde(default)]
    pub long_budget_s: f64,
    /// Runs of each calibration job per calibration point (the fastest is
    /// kept); 0 in reports from before calibration existed.
    #[serde(default)]
    pub calibration_repeats: usize,
}

impl Plan {
    /// The time (ms) below which a first run of `family` is repeated, on a
    /// standard scene or not.
    pub fn repeat_below(&self, family: &str, standard: bool) -> f64 {
        if ["newton", NEWTON_ONE_THREAD, NEWTON_WARM].contains(&family) && standard {
            self.newton_repeat_below_ms.max(self.repeat_below_ms)
        } else {
            self.repeat_below_ms
        }
    }

    pub fn new(quick: bool, repeats: Option<usize>) -> Plan {
        Plan {
            quick,
            repeats: repeats.unwrap_or(if quick { 1 } else { 3 }).max(1),
            budget_s: if quick { 2.0 } else { 15.0 },
            hard_budget_s: if quick { 1.0 } else { 4.0 },
            scaling_budget_s: if quick { 10.0 } else { 60.0 },
            reference_budget_s: if quick { 5.0 } else { 15.0 },
            tolerances: if quick {
                vec![1e-8]
            } else {
                vec![1e-6, 1e-8, 1e-10]
            },
            scaling_sizes: if quick {
                vec![16, 32]
            } else {
                vec![32, 64, 128, 256]
            },
            iteration_cap: ITERATION_CAP,
            fire_iteration_cap: FIRE_ITERATION_CAP,
            repeat_below_ms: REPEAT_BELOW_MS,
            scaling_repeat_below_ms: SCALING_REPEAT_BELOW_MS,
            newton_repeat_below_ms: NEWTON_REPEAT_BELOW_MS,
            // The quick plan's points keep its repeats (the CI test counts
            // them).
            scaling_runs_within_ms: if quick { 0.0 } else { SCALING_RUNS_WITHIN_MS },
            scaling_max_runs: if quick { 0 } else { SCALING_MAX_RUNS },
            // A single ~0.1 s run on this shared host varies by up to 1.5x
            // from one to the next; the fastest of five is steadier.
            calibration_repeats: if quick { 1 } else { 5 },
            // Above the 100x by the host's drift: the budget is set
            // from Newton's runs before cg and fire, the row's median also
            // covers the runs after, and at 120x that left p = 0.48
            // kappa_tilde 1e-2's failures at "> 98x" (the row's median
            // 1.22x the earlier runs', `4d7f422`). The quick plan never
            // extends.
            ratio_budget: 150.0,
            long_budget_s: if quick { 2.0 } else { 60.0 },
        }
    }
}

/// One row of the report: a solver on a scene.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Row {
    pub scene: String,
    pub solver: String,
    pub family: String,
    pub force_tol: Option<f64>,
    /// False when the row was skipped (a looser tolerance already failed).
    pub ran: bool,
    pub converged: bool,
    /// Hessian check at the final state (newton, linear).
    #[serde(default)]
    pub positive_definite: Option<bool>,
    pub reason: Option<String>,
    pub repeats: usize,
    /// Solver wall time (ms) over the repeats.
    pub time_ms: Option<Spread>,
    pub iterations: usize,
    pub factorizations: usize,
    pub linear_iterations: usize,
    pub peak_rss_mb: Option<f64>,
    #[serde(deserialize_with = "stats::f64_or_nan")]
    pub max_force: f64,
    #[serde(deserialize_with = "stats::f64_or_nan")]
    pub elastic: f64,
    pub tensile_n: usize,
    pub e_int: Option<f64>,
    pub errors: Errors,
    /// Mean cost of the solve's own numeric factorisations
    /// (`factor_ms / factorizations`; sparsified or exact).
    pub one_factor_ms: Option<f64>,
    /// One numeric factorisation of the exact Hessian at the final state
    /// (median over the row's runs; reports before `floor_medians`: the
    /// first run's).
    #[serde(default)]
    pub exact_factor_ms: Option<f64>,
    /// Main solve wall time / `exact_factor_ms`, per run, median over the
    /// row's runs (methods that factorise; before: the first run's).
    pub factor_ratio: Option<f64>,
    /// Where the time of the run with the median main-solve time went
    /// (absent in reports before it was recorded).
    #[serde(default)]
    pub split: Option<Split>,
}

/// A solve's wall time by stage (ms), of one run.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Split {
    /// The main solve's wall time.
    pub wall_ms: f64,
    pub timings: crate::solver::Timings,
}

impl Split {
    /// The wall time the stages leave (gradients, line-search energies
    /// and bookkeeping outside the timed stages).
    pub fn other_ms(&self) -> f64 {
        let t = &self.timings;
        self.wall_ms
            - (t.symbolic_ms + t.assembly_ms + t.factor_ms + t.solve_ms + t.energy_ms + t.patch_ms)
    }
}

/// The reference of a scene.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Reference {
    pub scene: String,
    pub method: String,
    pub force_tol: f64,
    pub converged: bool,
    pub positive_definite: Option<bool>,
    pub reason: Option<String>,
    #[serde(deserialize_with = "stats::f64_or_nan")]
    pub max_force: f64,
    #[serde(deserialize_with = "stats::f64_or_nan")]
    pub elastic: f64,
    pub tensile_n: usize,
    pub e_int: Option<f64>,
    pub solve_ms: f64,
}

/// A scaling point.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ScalePoint {
    pub size: usize,
    pub p: f64,
    pub dofs: usize,
    pub factor_nnz: usize,
    pub converged: bool,
    pub reason: Option<String>,
    pub time_ms: Option<Spread>,
    /// Runs timed (0 in reports from before it was recorded).
    #[serde(default)]
    pub runs: usize,
    pub one_factor_ms: Option<f64>,
    #[serde(default)]
    pub exact_factor_ms: Option<f64>,
    pub factorizations: usize,
    pub iterations: usize,
    pub peak_rss_mb: Option<f64>,
}

/// The fitted exponent of one scaling series.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ScaleFit {
    pub p: f64,
    pub time_vs_dofs: Option<PowerFit>,
    pub memory_vs_dofs: Option<PowerFit>,
}

/// The host's speed at one moment of the run: the fastest of a few runs
/// of each [`calibration_specs`] job, timed between measurements. The
/// machine is shared, and its speed drifts (up to 2x within half an hour
/// on the bench host); two rows are only comparable as far as the
/// calibration times around them agree.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Calibration {
    /// What had just been measured: `start`, a standard scene's name,
    /// `hard cases`, `seeds`, or a scaling point.
    pub after: String,
    /// Seconds since the bench started.
    pub elapsed_s: f64,
    /// Newton calibration solve, ms (NaN when it did not converge).
    #[serde(deserialize_with = "stats::f64_or_nan")]
    pub newton_ms: f64,
    /// FIRE calibration run, ms (NaN when it did not run its
    /// [`FIRE_CALIBRATION_ITERATIONS`]).
    #[serde(deserialize_with = "stats::f64_or_nan")]
    pub fire_ms: f64,
}

/// Iterations of the FIRE calibration job.
pub const FIRE_CALIBRATION_ITERATIONS: usize = 1500;

/// The two calibration jobs, each a fixed amount of one kind of work:
/// Newton on L = 48, p = 1, kappa_tilde 1e-2 (analysis, factorisations,
/// triangular solves; ~0.1 s), and FIRE on L = 32, p = 1 stopped by its
/// iteration cap in load step 1 (a `force_tol` no run reaches: gradient
/// sweeps only; ~0.1 s).
pub fn calibration_specs() -> [Value; 2] {
    [
        with_solver(&std_scene(48, 1.0, 1e-2).spec, &json!({"method": "newton"})),
        with_solver(
            &std_scene(32, 1.0, 1e-6).spec,
            &json!({"method": "fire", "force_tol": 1e-300,
                    "max_iterations": FIRE_CALIBRATION_ITERATIONS}),
        ),
    ]
}

/// Times the calibration jobs `plan.calibration_repeats` times each (in
/// children, like every measurement) and keeps the fastest of each: the
/// least disturbed.
fn calibrate(after: &str, start: std::time::Instant, plan: &Plan) -> Calibration {
    let [newton, fire] = calibration_specs();
    let fastest = |spec: &Value, ok: &dyn Fn(&Measure) -> bool| {
        let times: Vec<f64> = (0..plan.calibration_repeats.max(1))
            .map(|_| {
                let m = measure_in_child(&Job {
                    spec: spec.clone(),
                    budget_s: 30.0,
                    want_u: false,
                    time_floor: false,
                    one_thread: false,
                    warm: false,
                });
                if ok(&m) {
                    m.solve_ms
                } else {
                    f64::NAN
                }
            })
            .collect();
        spread(&times).map_or(f64::NAN, |s| s.min)
    };
    Calibration {
        after: after.to_string(),
        elapsed_s: start.elapsed().as_secs_f64(),
        newton_ms: fastest(&newton, &|m| m.converged),
        fire_ms: fastest(&fire, &|m| m.iterations == FIRE_CALIBRATION_ITERATIONS),
    }
}

/// [`calibrate`], logged and appended to `into`.
fn calibrate_into(
    into: &mut Vec<Calibration>,
    after: &str,
    start: std::time::Instant,
    plan: &Plan,
    log: &mut dyn FnMut(&str),
) {
    let c = calibrate(after, start, plan);
    log(&format!(
        "  calibration after {after}: newton {:.1} ms, fire {:.1} ms",
        c.newton_ms, c.fire_ms
    ));
    into.push(c);
}

/// Where and how the bench ran.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Machine {
    pub nproc: usize,
    pub cpu: String,
    pub date: String,
    pub version: String,
    pub git_commit: Option<String>,
    pub command: String,
    pub total_s: f64,
}

/// The whole report (`bench.json`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Report {
    pub machine: Machine,
    pub plan: Plan,
    pub references: Vec<Reference>,
    pub rows: Vec<Row>,
    pub hard: Vec<Row>,
    /// Newton on [`seed_scenes`] (empty in reports from before it existed).
    #[serde(default)]
    pub seeds: Vec<Row>,
    pub scaling: Vec<ScalePoint>,
    pub scaling_fits: Vec<ScaleFit>,
    /// The host's speed through the run, in order (empty in reports from
    /// before it existed).
    #[serde(default)]
    pub calibration: Vec<Calibration>,
}

pub fn with_solver(spec: &Value, solver: &Value) -> Value {
    let mut s = spec.clone();
    s["solver"] = solver.clone();
    s
}

fn mb(kb: Option<u64>) -> Option<f64> {
    kb.map(|k| k as f64 / 1024.0)
}

/// The runs of one measurement: the first (whose measure the row reports),
/// then repeats while it is converged and quicker than `repeat_below_ms`.
struct Runs {
    job: Job,
    repeat_below_ms: f64,
    first: Measure,
    times: Vec<f64>,
    /// `(main solve ms, exact factorisation ms)` per run.
    floors: Vec<(f64, Option<f64>)>,
    splits: Vec<Split>,
}

impl Runs {
    /// Measures `spec` up to `plan.repeats` times (a failed first run, or
    /// one slower than `repeat_below_ms`, is not repeated).
    fn measure(
        spec: Value,
        budget_s: f64,
        want_u: bool,
        plan: &Plan,
        repeat_below_ms: f64,
        one_thread: bool,
        warm: bool,
    ) -> Runs {
        let job = Job {
            spec,
            budget_s,
            want_u,
            time_floor: true,
            one_thread,
            warm,
        };
        let first = measure_in_child(&job);
        let mut runs = Runs {
            floors: vec![(first.main_solve_ms, first.exact_factor_ms)],
            splits: vec![split_of(&first)],
            times: vec![first.solve_ms],
            job: Job {
                want_u: false,
                ..job
            },
            repeat_below_ms,
            first,
        };
        runs.more(plan.repeats - 1);
        runs
    }

    /// `n` more runs, if the first is repeatable.
    fn more(&mut self, n: usize) {
        if !self.repeatable() {
            return;
        }
        for _ in 0..n {
            let m = measure_in_child(&self.job);
            self.times.push(m.solve_ms);
            self.floors.push((m.main_solve_ms, m.exact_factor_ms));
            self.splits.push(split_of(&m));
        }
    }

    /// More runs, up to `max_runs` in all, while they add up to less than
    /// `within_ms` (if the first is repeatable).
    fn more_within(&mut self, within_ms: f64, max_runs: usize) {
        while self.repeatable() && wants_run(&self.times, within_ms, max_runs) {
            self.more(1);
        }
    }

    /// The first run converged within `repeat_below_ms`.
    fn repeatable(&self) -> bool {
        self.first.converged && self.first.solve_ms < self.repeat_below_ms
    }

    /// Where the method factorises, the medians over the runs of
    /// `time/fact` and of the exact factorisation's time. Each run times
    /// its own factorisation right after its solve, in the same process,
    /// so a ratio is of one moment of the shared host; the median keeps
    /// one slow run from setting it.
    fn floor(&self) -> Option<FloorMedians> {
        floor_medians(&self.floors)
    }

    fn split(&self) -> Option<Split> {
        median_split(self.splits.clone())
    }
}

/// Whether runs timed `times` (ms) get one more: fewer than `max_runs`, and
/// adding up to less than `within_ms`.
pub fn wants_run(times: &[f64], within_ms: f64, max_runs: usize) -> bool {
    times.len() < max_runs && times.iter().sum::<f64>() < within_ms
}

fn split_of(m: &Measure) -> Split {
    Split {
        wall_ms: m.main_solve_ms,
        timings: m.timings,
    }
}

/// The split of the run with the median main-solve time (the lower of
/// the two middle ones for an even count): one run's stages, which add up
/// to its wall time, rather than medians per stage, which need not.
pub fn median_split(mut splits: Vec<Split>) -> Option<Split> {
    splits.sort_by(|a, b| a.wall_ms.total_cmp(&b.wall_ms));
    let k = splits.len().checked_sub(1)? / 2;
    Some(splits[k])
}

/// Medians over runs of `time/fact` and of the factorisation time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorMedians {
    pub ratio: f64,
    pub exact_ms: f64,
}

/// [`FloorMedians`] of `(main solve ms, exact factorisation ms)` per run;
/// runs without a factorisation time are left out (None if all are).
pub fn floor_medians(runs: &[(f64, Option<f64>)]) -> Option<FloorMedians> {
    let timed: Vec<(f64, f64)> = runs
        .iter()
        .filter_map(|&(s, f)| f.filter(|f| *f > 0.0).map(|f| (s, f)))
        .collect();
    let ratios: Vec<f64> = timed.iter().map(|(s, f)| s / f).collect();
    let exact: Vec<f64> = timed.iter().map(|(_, f)| *f).collect();
    Some(FloorMedians {
        ratio: spread(&ratios)?.median,
        exact_ms: spread(&exact)?.median,
    })
}

/// The row of a measurement: `m` is its first run, `times` the wall times
/// of all runs, `floor` their [`floor_medians`] (methods that factorise).
pub fn row_from(
    scene: &str,
    c: &SolverCase,
    m: &Measure,
    times: &[f64],
    floor: Option<FloorMedians>,
    split: Option<Split>,
    reference: Option<&Measure>,
) -> Row {
    Row {
        scene: scene.into(),
        solver: c.label.clone(),
        family: c.family.clone(),
        force_tol: c.force_tol,
        ran: true,
        converged: m.converged,
        positive_definite: m.positive_definite,
        reason: m.reason.clone(),
        repeats: times.len(),
        time_ms: spread(times),
        iterations: m.iterations,
        factorizations: m.factorizations,
        linear_iterations: m.linear_iterations,
        peak_rss_mb: mb(m.peak_rss_kb),
        max_force: m.max_force,
        elastic: m.elastic,
        tensile_n: m.tensile_n,
        e_int: m.e_int,
        errors: reference.map(|r| errors(m, r)).unwrap_or_default(),
        one_factor_ms: m.one_factor_ms(),
        exact_factor_ms: floor.map(|f| f.exact_ms),
        factor_ratio: floor.map(|f| f.ratio),
        split,
    }
}

pub fn skipped_row(scene: &str, c: &SolverCase, why: String) -> Row {
    Row {
        scene: scene.into(),
        solver: c.label.clone(),
        family: c.family.clone(),
        force_tol: c.force_tol,
        ran: false,
        converged: false,
        positive_definite: None,
        reason: Some(why),
        repeats: 0,
        time_ms: None,
        iterations: 0,
        factorizations: 0,
        linear_iterations: 0,
        peak_rss_mb: None,
        max_force: f64::NAN,
        elastic: f64::NAN,
        tensile_n: 0,
        e_int: None,
        errors: Errors::default(),
        one_factor_ms: None,
        exact_factor_ms: None,
        factor_ratio: None,
        split: None,
    }
}

/// The reference of a scene: newton to 1e-12, else newton to 1e-10, else
/// cg to 1e-10; the first that converges, else the attempt with the
/// smallest residual (flagged `converged: false`).
fn reference(scene: &Scene, budget_s: f64) -> (Reference, Measure) {
    let attempts = [
        ("newton", 1e-12, 400),
        ("newton", 1e-10, 400),
        ("cg", 1e-10, ITERATION_CAP),
    ];
    let mut best: Option<(&str, f64, Measure)> = None;
    for (method, tol, cap) in attempts {
        let spec = with_solver(
            &scene.spec,
            &json!({"method": method, "force_tol": tol, "max_iterations": cap}),
        );
        let m = measure_in_child(&Job {
            spec,
            budget_s: if method == "cg" {
                2.0 * budget_s
            } else {
                budget_s
            },
            want_u: true,
            time_floor: false,
            one_thread: false,
            warm: false,
        });
        if m.converged {
            best = Some((method, tol, m));
            break;
        }
        let better = match &best {
            None => true,
            Some((_, _, b)) => !(b.max_force <= m.max_force),
        };
        if better {
            best = Some((method, tol, m));
        }
    }
    let (method, tol, m) = best.expect("at least one attempt");
    (
        Reference {
            scene: scene.name.clone(),
            method: method.into(),
            force_tol: tol,
            converged: m.converged,
            positive_definite: m.positive_definite,
            reason: m.reason.clone(),
            max_force: m.max_force,
            elastic: m.elastic,
            tensile_n: m.tensile_n,
            e_int: m.e_int,
            solve_ms: m.solve_ms,
        },
        m,
    )
}

/// The wall budget (s) of a cg or fire run on a standard scene where newton
/// took `newton_ms`: long enough to be `plan.ratio_budget` times slower
/// than newton, if that is at most `plan.long_budget_s`; else `budget_s`.
/// (Where even the long budget cannot show the ratio, spending it would
/// only lengthen the bench.)
pub fn ratio_budget(budget_s: f64, newton_ms: Option<f64>, plan: &Plan) -> f64 {
    match newton_ms {
        Some(t) if plan.ratio_budget * t / 1e3 <= plan.long_budget_s => {
            budget_s.max(plan.ratio_budget * t / 1e3)
        }
        _ => budget_s,
    }
}

/// Runs every solver case on `scene`; returns the rows.
fn run_scene(
    scene: &Scene,
    cases: &[SolverCase],
    reference: Option<&Measure>,
    budget_s: f64,
    plan: &Plan,
    log: &mut dyn FnMut(&str),
) -> Vec<Row> {
    let mut rows = Vec::new();
    // family -> (tolerance, failure class) of a failure that bars tighter runs
    let mut barred: Vec<(String, f64, String)> = Vec::new();
    let mut newton_ms: Option<f64> = None;
    // The standard scene's newton row: its index, case and runs.
    let mut newton: Option<(usize, SolverCase, Runs)> = None;
    for c in cases {
        if let Some(t) = c.force_tol {
            if let Some((_, t0, why)) = barred.iter().find(|(f, _, _)| *f == c.family) {
                rows.push(skipped_row(
                    &scene.name,
                    c,
                    format!(
                        "not run: force_tol {t0:e} of this family already failed ({why}); {t:e} is tighter"
                    ),
                ));
                continue;
            }
        }
        let spec = with_solver(&scene.spec, &c.solver);
        let one_thread = c.family == NEWTON_ONE_THREAD;
        let warm = c.family == NEWTON_WARM;
        // Newton gets at least the reference budget: its failures should be
        // its own, not the hard-case budget's.
        let b = if c.family == "newton" || one_thread || warm {
            budget_s.max(plan.reference_budget_s)
        } else if c.force_tol.is_some() && reference.is_some() {
            // Only the standard scenes have a reference (and the ratios
            // the targets are set in); hard cases keep their budget.
            ratio_budget(budget_s, newton_ms, plan)
        } else {
            budget_s
        };
        let repeat_below_ms = plan.repeat_below(&c.family, reference.is_some());
        let runs = Runs::measure(
            spec,
            b,
            reference.is_some(),
            plan,
            repeat_below_ms,
            one_thread,
            warm,
        );
        let m = &runs.first;
        let row = row_from(
            &scene.name,
            c,
            m,
            &runs.times,
            runs.floor(),
            runs.split(),
            reference,
        );
        if c.family == "newton" && m.converged {
            newton_ms = row.time_ms.map(|t| t.median);
        }
        log(&format!(
            "  {:<16} {:>10.1} ms  conv={} its={} {}",
            c.label,
            row.time_ms.map(|s| s.median).unwrap_or(f64::NAN),
            m.converged,
            m.iterations,
            m.reason.as_deref().unwrap_or("")
        ));
        if !m.converged {
            if let (Some(t), Some(r)) = (c.force_tol, m.reason.as_deref()) {
                let class = stats::failure_class(r);
                if class == "wall budget" || class == "iteration cap" {
                    barred.push((c.family.clone(), t, class.to_string()));
                }
            }
        }
        if c.family == "newton" && reference.is_some() {
            newton = Some((rows.len(), c.clone(), runs));
        }
        rows.push(row);
    }
    // On a standard scene newton is timed as often again after the cg and
    // fire runs, so its median spans the stretch of the shared host's time
    // that theirs (single runs of seconds to minutes) do, not only the
    // first few seconds of it.
    if let Some((k, c, mut runs)) = newton {
        runs.more(plan.repeats);
        let (m, times) = (&runs.first, &runs.times);
        rows[k] = row_from(
            &scene.name,
            &c,
            m,
            times,
            runs.floor(),
            runs.split(),
            reference,
        );
    }
    rows
}

fn scaling(
    plan: &Plan,
    log: &mut dyn FnMut(&str),
    calibration: &mut Vec<Calibration>,
    start: std::time::Instant,
) -> (Vec<ScalePoint>, Vec<ScaleFit>) {
    let mut pts = Vec::new();
    let mut fits = Vec::new();
    for p in [1.0, 0.8] {
        let mut series = Vec::new();
        for &l in &plan.scaling_sizes {
            let spec = with_solver(&std_scene(l, p, 1e-6).spec, &json!({"method": "newton"}));
            let below = plan.scaling_repeat_below_ms;
            let mut runs = Runs::measure(
                spec,
                plan.scaling_budget_s,
                false,
                plan,
                below,
                false,
                false,
            );
            runs.more_within(plan.scaling_runs_within_ms, plan.scaling_max_runs);
            let (m, floor) = (&runs.first, runs.floor());
            let t = spread(&runs.times);
            log(&format!(
                "  scaling L={l} p={p}: {:.1} ms, dofs {}, peak {:.1} MB",
                t.map(|s| s.median).unwrap_or(f64::NAN),
                m.dofs,
                mb(m.peak_rss_kb).unwrap_or(f64::NAN)
            ));
            let pt = ScalePoint {
                size: l,
                p,
                dofs: m.dofs,
                factor_nnz: m.factor_nnz,
                converged: m.converged,
                reason: m.reason.clone(),
                time_ms: t,
                runs: runs.times.len(),
                one_factor_ms: m.one_factor_ms(),
                exact_factor_ms: floor.map(|f| f.exact_ms),
                factorizations: m.factorizations,
                iterations: m.iterations,
                peak_rss_mb: mb(m.peak_rss_kb),
            };
            series.push(pt.clone());
            pts.push(pt);
            calibrate_into(
                calibration,
                &format!("scaling L={l} p={p}"),
                start,
                plan,
                log,
            );
        }
        let ok: Vec<&ScalePoint> = series.iter().filter(|s| s.converged).collect();
        let x: Vec<f64> = ok.iter().map(|s| s.dofs as f64).collect();
        let yt: Vec<f64> = ok
            .iter()
            .map(|s| s.time_ms.map(|t| t.median).unwrap_or(f64::NAN))
            .collect();
        let ym: Vec<f64> = ok
            .iter()
            .map(|s| s.peak_rss_mb.unwrap_or(f64::NAN))
            .collect();
        fits.push(ScaleFit {
            p,
            time_vs_dofs: power_fit(&x, &yt),
            memory_vs_dofs: power_fit(&x, &ym),
        });
    }
    (pts, fits)
}

fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into())
}

/// The commit the binary was built from; failing that (built outside a
/// checkout), that of the working directory.
fn git_commit() -> Option<String> {
    if let Some(c) = crate::COMMIT {
        return Some(c.to_string());
    }
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// Runs the whole bench.
pub fn run(plan: &Plan, command: String, log: &mut dyn FnMut(&str)) -> Report {
    let start = std::time::Instant::now();
    let mut calibration = Vec::new();
    calibrate_into(&mut calibration, "start", start, plan, log);
    let mut references = Vec::new();
    let mut rows = Vec::new();
    let cases = solver_cases(&plan.tolerances, true);
    // FIBERNET_BENCH_ONLY=substring restricts every section to the scenes
    // whose name contains it (for re-measuring one scene).
    let only = std::env::var("FIBERNET_BENCH_ONLY").ok();
    let keep = |name: &str| only.as_deref().is_none_or(|o| name.contains(o));
    for sc in standard_scenes(plan.quick)
        .into_iter()
        .filter(|s| keep(&s.name))
    {
        log(&format!("scene {}", sc.name));
        let (r, m) = reference(&sc, plan.reference_budget_s);
        log(&format!(
            "  reference {} f<={:e}: conv={} pd={:?} |F|={:.2e} E_el={:.12e}",
            r.method, r.force_tol, r.converged, r.positive_definite, r.max_force, r.elastic
        ));
        references.push(r);
        rows.extend(run_scene(&sc, &cases, Some(&m), plan.budget_s, plan, log));
        calibrate_into(&mut calibration, &sc.name, start, plan, log);
    }
    // Hard cases and the seed scan: one run each, at the hard-case budget.
    let hplan = Plan {
        repeats: 1,
        ..plan.clone()
    };
    let once = |scenes: Vec<Scene>, cases: &[SolverCase], what: &str, log: &mut dyn FnMut(&str)| {
        let mut out = Vec::new();
        for sc in scenes.into_iter().filter(|s| keep(&s.name)) {
            log(&format!("{what} {}", sc.name));
            out.extend(run_scene(&sc, cases, None, plan.hard_budget_s, &hplan, log));
        }
        out
    };
    let hard = once(hard_scenes(plan.quick), &hard_solvers(), "hard case", log);
    calibrate_into(&mut calibration, "hard cases", start, plan, log);
    let seeds = once(seed_scenes(plan.quick), &[newton_case()], "seed", log);
    calibrate_into(&mut calibration, "seeds", start, plan, log);
    let (scaling, scaling_fits) = if only.is_none() {
        log("scaling");
        scaling(plan, log, &mut calibration, start)
    } else {
        (Vec::new(), Vec::new())
    };
    Report {
        machine: Machine {
            nproc: std::thread::available_parallelism()
                .map(|n| n.get())
                .unwrap_or(1),
            cpu: cpu_model(),
            date: chrono::Utc::now().to_rfc3339(),
            version: crate::VERSION.into(),
            git_commit: git_commit(),
            command,
            total_s: start.elapsed().as_secs_f64(),
        },
        plan: plan.clone(),
        references,
        rows,
        hard,
        seeds,
        scaling,
        scaling_fits,
        calibration,
    }
}

/// Writes `bench.json`, `bench.md` and `time_vs_error.svg` into `out`.
pub fn write(report: &Report, out: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(out)?;
    // The targets are derived from the rows (`targets::judge`), written
    // beside them for readers of the JSON, and judged again on reading.
    let mut json = serde_json::to_value(report).expect("report serialises");
    json["targets"] = serde_json::to_value(targets::judge(report)).expect("targets serialise");
    std::fs::write(
        out.join("bench.json"),
        serde_json::to_string_pretty(&json).expect("report serialises"),
    )?;
    write_views(report, out)
}

/// Writes `bench.md` and `time_vs_error.svg` into `out`.
pub fn write_views(report: &Report, out: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(out)?;
    std::fs::write(out.join("bench.md"), report::markdown(report))?;
    std::fs::write(out.join("time_vs_error.svg"), report::svg(&report.rows))?;
    Ok(())
}

/// `fibernet bench`: returns the process exit code.
pub fn cli(
    quick: bool,
    out: &Path,
    repeats: Option<usize>,
    (budget, long_budget): (Option<f64>, Option<f64>),
    one: Option<&str>,
    render: Option<&Path>,
) -> i32 {
    if let Some(job) = one {
        return child_main(job);
    }
    if let Some(json) = render {
        let report: Report = match std::fs::read_to_string(json)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
        {
            Ok(r) => r,
            Err(e) => {
                eprintln!("error: cannot read {}: {e}", json.display());
                return 2;
            }
        };
        return match write_views(&report, out) {
            Ok(()) => 0,
            Err(e) => {
                eprintln!("error: cannot write {}: {e}", out.display());
                1
            }
        };
    }
    let mut plan = Plan::new(quick, repeats);
    if let Some(b) = budget {
        plan.budget_s = b;
    }
    if let Some(b) = long_budget {
        plan.long_budget_s = b;
    }
    let command = std::env::args().collect::<Vec<_>>().join(" ");
    let pinned = measure::pin_executable();
    let report = run(&plan, command, &mut |s| eprintln!("{s}"));
    if let Some(p) = pinned {
        let _ = std::fs::remove_file(p);
    }
    if let Err(e) = write(&report, out) {
        eprintln!("error: cannot write {}: {e}", out.display());
        return 1;
    }
    eprintln!(
        "bench: wrote {}/bench.md, bench.json, time_vs_error.svg in {:.0} s",
        out.display(),
        report.machine.total_s
    );
    0
}
