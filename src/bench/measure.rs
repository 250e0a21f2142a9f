//! One measurement: a scene solved once, in its own process, so its peak
//! memory is its own (`fibernet bench --one JOB` prints a [`Measure`]).

use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::observer::{Flow, Progress};
use crate::spec::SceneSpec;

/// The executable the children run (see [`pin_executable`]).
static EXE: std::sync::OnceLock<std::path::PathBuf> = std::sync::OnceLock::new();

/// Copies the current executable to a private temporary file and makes the
/// children run that copy, so a concurrent `cargo build` replacing the
/// binary mid-bench cannot change (or break) what is measured. Returns the
/// copy's path (remove it when done).
pub fn pin_executable() -> Option<std::path::PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let copy = std::env::temp_dir().join(format!("fibernet-bench-{}", std::process::id()));
    std::fs::copy(&exe, &copy).ok()?;
    EXE.set(copy.clone()).ok()?;
    Some(copy)
}

/// What a child process is asked to measure.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Job {
    /// The scene spec (validated by the child).
    pub spec: serde_json::Value,
    /// Wall budget for the whole job (s): the solver is asked to stop when
    /// it is spent, and the run is reported as failed.
    pub budget_s: f64,
    /// Return the final displacement field (for the displacement error).
    pub want_u: bool,
    /// Time the exact Hessian's factorisation after the solve
    /// (`Measure::exact_factor_ms`); every run of a row does, references
    /// do not.
    #[serde(default)]
    pub time_floor: bool,
    /// Solve on this thread alone (`pair::set_enabled(false)`).
    #[serde(default)]
    pub one_thread: bool,
    /// Solve the scene once first, untimed, in the same process: what a
    /// solve costs that follows another (a sweep's later points, a service
    /// worker's next job). A process's first solve ran slower here
    /// (`BENCHMARKS.md`, *Fresh processes*; with glibc keeping freed memory
    /// a later one stayed fast, so memory is part of why).
    #[serde(default)]
    pub warm: bool,
}

/// What one job measured.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
pub struct Measure {
    /// Solver wall time (ms); an interaction job's is its three solves'
    /// (both dipoles, each alone) as a whole, since the lone ones may run
    /// beside the pair.
    pub solve_ms: f64,
    /// Wall time of the whole job in the child (network build, solves,
    /// strain analysis), ms.
    pub job_ms: f64,
    pub converged: bool,
    pub reason: Option<String>,
    /// Of the main (all-dipole) solve:
    pub main_solve_ms: f64,
    pub iterations: usize,
    pub factorizations: usize,
    pub linear_iterations: usize,
    /// Where the main solve's time went.
    #[serde(default)]
    pub timings: crate::solver::Timings,
    pub dofs: usize,
    pub factor_nnz: usize,
    #[serde(deserialize_with = "super::stats::f64_or_nan")]
    pub max_force: f64,
    #[serde(deserialize_with = "super::stats::f64_or_nan")]
    pub rms_force: f64,
    #[serde(deserialize_with = "super::stats::f64_or_nan")]
    pub elastic: f64,
    #[serde(deserialize_with = "super::stats::f64_or_nan")]
    pub total: f64,
    /// Hessian check of the main solve (methods that factorise).
    #[serde(default)]
    pub positive_definite: Option<bool>,
    /// Tensile-cluster node count (eps > strain threshold).
    pub tensile_n: usize,
    /// Interaction energy `E_el(1+2) - E_el(1) - E_el(2)` (interaction jobs).
    pub e_int: Option<f64>,
    /// Peak resident memory of the child process (kB, VmHWM), read before
    /// `exact_factor_ms` is measured.
    pub peak_rss_kb: Option<u64>,
    /// One numeric factorisation of the exact Hessian at the final state
    /// (methods that factorise; ms, best of three): the floor of a direct
    /// method, whatever the solver factored itself.
    #[serde(default)]
    pub exact_factor_ms: Option<f64>,
    /// Final mean-free displacement, 2 per node (when asked for).
    pub u: Option<Vec<f64>>,
}

impl Measure {
    /// Mean time of the main solve's own numeric factorisations (None if
    /// it made none).
    pub fn one_factor_ms(&self) -> Option<f64> {
        (self.factorizations > 0).then(|| self.timings.factor_ms / self.factorizations as f64)
    }
}

/// A budget in seconds as a reason gives it: to 0.1 s (`15`, `33.3`).
pub fn seconds(s: f64) -> String {
    format!("{}", (s * 10.0).round() / 10.0)
}

/// Peak resident set size of this process (kB), from `/proc/self/status`.
pub fn vm_hwm_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Tensile-cluster size: nodes incident to a bond with `eps > eps_th`.
pub fn tensile_n(nodes: usize, bonds: &[[usize; 2]], eps: &[f64], eps_th: f64) -> usize {
    let mut mark = vec![false; nodes];
    for (b, e) in bonds.iter().zip(eps) {
        if *e > eps_th {
            mark[b[0]] = true;
            mark[b[1]] = true;
        }
    }
    mark.iter().filter(|&&m| m).count()
}

fn lookup<'v>(v: &'v serde_json::Value, path: &[&str]) -> Option<&'v serde_json::Value> {
    path.iter().try_fold(v, |v, k| v.get(k))
}

struct One {
    report: crate::solver::SolveReport,
    /// Wall time of the whole `scene::run` (ms).
    run_ms: f64,
    /// `interaction.converged` of the result (all three solves), when the
    /// core computed the interaction.
    int_converged: Option<bool>,
    stopped_by_budget: bool,
    elastic: f64,
    total: f64,
    tensile_n: usize,
    e_int: Option<f64>,
    u: Vec<f64>,
}

fn run_one(spec: &SceneSpec, deadline: Instant, budget_s: f64) -> One {
    let mut stopped_by_budget = false;
    let mut calls = 0u32;
    let mut obs = |_: &Progress| {
        calls = calls.wrapping_add(1);
        if calls % 8 == 0 && Instant::now() > deadline {
            stopped_by_budget = true;
            Flow::Stop
        } else {
            Flow::Continue
        }
    };
    let t0 = Instant::now();
    let out = crate::scene::run(spec, &mut obs);
    let run_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut report = out.result.solver.clone();
    if stopped_by_budget && !report.converged {
        report.reason = Some(format!(
            "wall budget {} s exceeded after {} iterations at residual {:.3e}",
            seconds(budget_s),
            report.iterations,
            report.max_force
        ));
    }
    let value = serde_json::to_value(&out.result).unwrap_or_default();
    let n = lookup(&value, &["clusters", "tensile", "n"])
        .and_then(|v| v.as_u64())
        .map(|n| n as usize)
        .unwrap_or_else(|| {
            tensile_n(
                out.result.network.nodes,
                &out.strains.bonds,
                &out.strains.eps,
                spec.analysis.strain_threshold,
            )
        });
    let e_int = lookup(&value, &["interaction", "energy"]).and_then(|v| v.as_f64());
    let int_converged = lookup(&value, &["interaction", "converged"]).and_then(|v| v.as_bool());
    One {
        run_ms,
        int_converged,
        stopped_by_budget,
        elastic: out.result.energy.elastic,
        total: out.result.energy.total,
        report,
        tensile_n: n,
        e_int,
        u: out.displacement,
    }
}

/// Runs a job in this process.
pub fn measure(job: &Job) -> Result<Measure, String> {
    let spec = crate::spec::from_value(job.spec.clone()).map_err(|e| e.to_string())?;
    crate::pair::set_enabled(!job.one_thread);
    if job.warm {
        let deadline = Instant::now() + Duration::from_secs_f64(job.budget_s.max(0.0));
        run_one(&spec, deadline, job.budget_s);
    }
    let start = Instant::now();
    let deadline = start + Duration::from_secs_f64(job.budget_s.max(0.0));
    let main = run_one(&spec, deadline, job.budget_s);
    let mut solve_ms = main.report.wall_ms;
    let mut converged = main.report.converged;
    let mut reason = main.report.reason.clone();
    let mut e_int = main.e_int;
    if spec.interaction && e_int.is_some() {
        // The core solved all three: the time is the whole scene's, and the
        // measure converged only if every solve did.
        solve_ms = main.run_ms;
        if converged && main.int_converged == Some(false) {
            converged = false;
            reason = Some(if main.stopped_by_budget {
                format!(
                    "wall budget {} s exceeded in a dipole-alone solve of the interaction",
                    seconds(job.budget_s)
                )
            } else {
                "a dipole-alone solve of the interaction did not converge".to_string()
            });
        }
    }
    if spec.interaction && e_int.is_none() {
        // The core does not report E_int (yet): solve each dipole alone.
        let mut e_alone = 0.0;
        for k in 0..spec.dipoles.len() {
            let mut alone = spec.clone();
            alone.interaction = false;
            alone.dipoles = vec![spec.dipoles[k].clone()];
            let o = run_one(&alone, deadline, job.budget_s);
            solve_ms += o.report.wall_ms;
            if !o.report.converged {
                converged = false;
                if reason.is_none() {
                    reason = o.report.reason.map(|r| format!("dipole {k} alone: {r}"));
                }
            }
            e_alone += o.elastic;
        }
        e_int = Some(main.elastic - e_alone);
    }
    let r = &main.report;
    let peak_rss_kb = vm_hwm_kb();
    let exact_factor_ms = (job.time_floor && r.system.is_some())
        .then(|| crate::scene::exact_factor_ms(&spec, &main.u))
        .flatten();
    Ok(Measure {
        solve_ms,
        job_ms: start.elapsed().as_secs_f64() * 1e3,
        converged,
        reason,
        main_solve_ms: r.wall_ms,
        iterations: r.iterations,
        factorizations: r.factorizations,
        linear_iterations: r.linear_iterations,
        timings: r.timings,
        dofs: r.system.map(|s| s.dofs).unwrap_or(0),
        factor_nnz: r.system.map(|s| s.factor_nnz).unwrap_or(0),
        max_force: r.max_force,
        rms_force: r.rms_force,
        elastic: main.elastic,
        total: main.total,
        positive_definite: r.hessian.as_ref().map(|h| h.positive_definite),
        tensile_n: main.tensile_n,
        e_int,
        peak_rss_kb,
        exact_factor_ms,
        u: job.want_u.then_some(main.u),
    })
}

/// The child side of `fibernet bench --one JOB`: prints the measure as one
/// JSON line; returns the exit code.
pub fn child_main(job_text: &str) -> i32 {
    let job: Job = match serde_json::from_str(job_text) {
        Ok(j) => j,
        Err(e) => {
            eprintln!("error: bad bench job: {e}");
            return 2;
        }
    };
    match measure(&job) {
        Ok(m) => {
            println!("{}", serde_json::to_string(&m).expect("measure serialises"));
            0
        }
        Err(e) => {
            eprintln!("error: {e}");
            2
        }
    }
}

/// Runs a job in a child process (the current executable) and returns its
/// measure; a child that crashes or outlives `2 budget + 60 s` is reported
/// as a failed measure, never an error of the bench.
pub fn measure_in_child(job: &Job) -> Measure {
    let failed = |why: String| Measure {
        converged: false,
        reason: Some(format!("child process failed: {why}")),
        elastic: f64::NAN,
        total: f64::NAN,
        max_force: f64::NAN,
        rms_force: f64::NAN,
        ..Measure::default()
    };
    let exe = match EXE.get() {
        Some(e) => e.clone(),
        None => match std::env::current_exe() {
            Ok(e) => e,
            Err(e) => return failed(format!("no current executable: {e}")),
        },
    };
    let text = serde_json::to_string(job).expect("job serialises");
    let mut child = match Command::new(exe)
        .args(["bench", "--one", &text])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
    {
        Ok(c) => c,
        Err(e) => return failed(format!("cannot spawn: {e}")),
    };
    let mut stdout = child.stdout.take().expect("piped");
    let mut stderr = child.stderr.take().expect("piped");
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let err_reader = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stderr.read_to_string(&mut s);
        s
    });
    let limit = Duration::from_secs_f64(2.0 * job.budget_s + 60.0);
    let start = Instant::now();
    let status = loop {
        match child.try_wait() {
            Ok(Some(st)) => break Ok(st),
            Ok(None) if start.elapsed() > limit => {
                let _ = child.kill();
                let _ = child.wait();
                break Err(format!("killed after {:.0} s", limit.as_secs_f64()));
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(5)),
            Err(e) => break Err(format!("wait failed: {e}")),
        }
    };
    let out = reader.join().unwrap_or_default();
    let err = err_reader.join().unwrap_or_default();
    match status {
        Err(why) => failed(why),
        Ok(st) if !st.success() => {
            let last = err.lines().last().unwrap_or("").to_string();
            failed(format!("{st}: {last}"))
        }
        Ok(_) => serde_json::from_str(out.trim())
            .unwrap_or_else(|e| failed(format!("unreadable output: {e}"))),
    }
}
