//! The bench's outputs: the Markdown report and the log-log SVG plot.

use std::fmt::Write;

use super::{Calibration, Report, Row};

/// A Markdown table cell: pipes escaped, newlines flattened.
pub fn cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// Compact number: scientific for small or large magnitudes.
pub fn num(x: f64) -> String {
    if !x.is_finite() {
        return "–".into();
    }
    let a = x.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{x:.2e}")
    } else if a >= 100.0 {
        format!("{x:.0}")
    } else {
        format!("{x:.3}")
    }
}

fn opt(x: Option<f64>) -> String {
    x.map(num).unwrap_or_else(|| "–".into())
}

fn time_cell(r: &Row) -> String {
    match r.time_ms {
        Some(t) if r.repeats > 1 => format!(
            "{} [{}, {}] ×{}",
            num(t.median),
            num(t.min),
            num(t.max),
            r.repeats
        ),
        Some(t) => num(t.median),
        None => "–".into(),
    }
}

fn status(r: &Row) -> &'static str {
    if !r.ran {
        "skip"
    } else if r.converged && r.positive_definite == Some(false) {
        // Converged with a checked Hessian that is not definite: it is
        // semidefinite, since negative curvature at the end fails the
        // solve ("a saddle"). Zero modes: floppy parts that carry no load.
        "yes (zero modes)"
    } else if r.converged {
        "yes"
    } else {
        "**no**"
    }
}

fn row_table(out: &mut String, rows: &[&Row]) {
    out.push_str(
        "| solver | conv | time ms (median [min, max] ×n) | iters | facts | time/fact | peak MB | max \\|F\\| | rel err E_el | max \\|Δu\\| | ΔN | ΔE_int (rel) | reason |\n",
    );
    out.push_str("|---|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let de = match (r.errors.delta_e_int, r.errors.rel_e_int) {
            (Some(d), Some(rel)) => format!("{} ({})", num(d), num(rel)),
            _ => "–".into(),
        };
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            cell(&r.solver),
            status(r),
            time_cell(r),
            if r.ran {
                r.iterations.to_string()
            } else {
                "–".into()
            },
            if r.ran {
                r.factorizations.to_string()
            } else {
                "–".into()
            },
            opt(r.factor_ratio),
            opt(r.peak_rss_mb),
            num(r.max_force),
            opt(r.errors.rel_energy),
            opt(r.errors.max_displacement),
            r.errors
                .delta_n
                .map(|d| d.to_string())
                .unwrap_or_else(|| "–".into()),
            de,
            cell(r.reason.as_deref().unwrap_or("")),
        );
    }
}

pub(super) fn median(r: &Row) -> Option<f64> {
    r.time_ms.map(|t| t.median)
}

/// Speed of `other` relative to `newton` at the scene: "12x", or "> 12x
/// (class)" when `other` did not converge (its time is then a lower bound).
fn speedup(newton: &Row, other: Option<&Row>) -> String {
    let (Some(tn), Some(o)) = (median(newton), other) else {
        return "–".into();
    };
    match (o.ran, o.converged, median(o)) {
        (true, true, Some(t)) => format!("{} ms ({}x)", num(t), num(t / tn)),
        (true, false, Some(t)) => format!(
            "fails after {} ms (> {}x; {})",
            num(t),
            num(t / tn),
            super::stats::failure_class(o.reason.as_deref().unwrap_or(""))
        ),
        _ => "not run (a looser tolerance already failed)".to_string(),
    }
}

/// Newton at each looser tolerance of the plan against its default row,
/// per standard scene: what a looser `force_tol` buys in time, and what
/// it costs in accuracy. Absent from reports without such rows.
fn loose_newton_section(o: &mut String, rep: &Report) {
    let loose = |x: &&Row| x.family == super::NEWTON_FORCE_TOL;
    let mut tols: Vec<f64> = rep
        .rows
        .iter()
        .filter(loose)
        .filter_map(|x| x.force_tol)
        .collect();
    tols.sort_by(|a, b| b.total_cmp(a));
    tols.dedup();
    if tols.is_empty() {
        return;
    }
    o.push_str("## Newton at looser tolerances\n\n");
    let _ = write!(
        o,
        "Newton to each looser `force_tol` against its default ({d:e}): median ms (its time over the default's), relative E_el error, iterations. Near rigidity the load path decides which minimum a solve ends in, so a looser run's error there can be the distance to another minimum.\n\n| scene | newton ({d:e}) |",
        d = super::NEWTON_TOL
    );
    for t in &tols {
        let _ = write!(o, " f<={t:e} |");
    }
    o.push_str("\n|---|---|");
    o.push_str(&"---|".repeat(tols.len()));
    o.push('\n');
    let at = |x: &Row, tn: Option<f64>| -> String {
        match (x.ran, x.converged, median(x)) {
            (true, true, Some(t)) => format!(
                "{} ms{}, {}, {} it",
                num(t),
                tn.map(|tn| format!(" ({}x)", num(t / tn)))
                    .unwrap_or_default(),
                opt(x.errors.rel_energy),
                x.iterations
            ),
            (true, false, _) => format!(
                "fails ({})",
                super::stats::failure_class(x.reason.as_deref().unwrap_or(""))
            ),
            _ => "not run".into(),
        }
    };
    for r in &rep.references {
        let rows: Vec<&Row> = rep.rows.iter().filter(|x| x.scene == r.scene).collect();
        let Some(nt) = rows.iter().copied().find(|x| x.solver == "newton") else {
            continue;
        };
        let _ = write!(o, "| {} | {} |", cell(&r.scene), at(nt, None));
        for t in &tols {
            let x = rows
                .iter()
                .copied()
                .filter(loose)
                .find(|x| x.force_tol == Some(*t));
            let _ = write!(
                o,
                " {} |",
                x.map(|x| at(x, median(nt))).unwrap_or_else(|| "–".into())
            );
        }
        o.push('\n');
    }
    o.push('\n');
}

/// The headline cell of a cg or fire family (its rows at a scene): its
/// tightest tolerance against newton ([`speedup`]), or, where that was not
/// run because a looser one failed (wall budget or iteration cap), the
/// failure that barred it, taken as a lower bound on the tighter one's
/// ratio: each of its load steps passes the looser tolerance on the way.
fn family_speedup(newton: &Row, family: &[&Row]) -> String {
    match super::targets::headline(family) {
        Some((h, true)) => match (median(h), median(newton)) {
            (Some(tf), Some(tn)) => format!(
                "not run: {} failed after {} ms (> {}x; {})",
                h.solver,
                num(tf),
                num(tf / tn),
                super::stats::failure_class(h.reason.as_deref().unwrap_or(""))
            ),
            _ => speedup(newton, Some(h)),
        },
        h => speedup(newton, h.map(|h| h.0)),
    }
}

/// Issue 6's targets as this report's rows judge them
/// ([`super::targets::judge`]): one row per scene, one column per target.
fn targets_section(o: &mut String, rep: &Report) {
    use super::targets::Target;
    let all = super::targets::judge(rep);
    if all.is_empty() {
        return;
    }
    let count = |m: Option<bool>| {
        all.iter()
            .filter(|t| t.met == m && t.value.is_some())
            .count()
    };
    let unmeasured = all.iter().filter(|t| t.value.is_none()).count();
    let _ = writeln!(
        o,
        "## Targets\n\nIssue 6's targets, judged from this run's rows (`targets` in bench.json): {} met, {} missed, {} open (the other solver failed within its budget, at a speed-up below the target: the true one may be above it){}, of {}. A speed ratio is judged on Newton's median; `[a, b]` after it is the same ratio over Newton's slowest and fastest runs, the other solver's time kept.\n",
        count(Some(true)),
        count(Some(false)),
        count(None),
        if unmeasured > 0 { format!(", {unmeasured} not measured") } else { String::new() },
        all.len()
    );
    let cell = |t: Option<&Target>| -> String {
        let Some(t) = t else { return "–".into() };
        let Some(v) = t.value else {
            return "not measured".into();
        };
        let mut v = format!("{}{}", if t.lower_bound { "> " } else { "" }, num(v));
        if let (Some((lo, hi)), false) = (t.spread.filter(|(lo, hi)| lo != hi), t.lower_bound) {
            let _ = write!(v, " [{}, {}]", num(lo), num(hi));
        }
        match t.met {
            Some(true) => format!("met: {v}"),
            Some(false) => format!("**missed**: {v}"),
            None => format!("open: {v}"),
        }
    };
    let kinds = [
        ("speedup_cg", "vs cg at 1e-10 (>= 20x p=1, 100x diluted)"),
        ("speedup_fire", "vs fire at 1e-10 (same)"),
        ("paper_rule_speed", "vs cg 2e-6 rule (> 1x)"),
        (
            "paper_rule_accuracy",
            "E_el error, 2e-6 rule / newton (>= 1e4)",
        ),
        ("factor_ratio", "time/fact (<= 12)"),
    ];
    o.push_str("| scene |");
    for (_, head) in kinds {
        let _ = write!(o, " {head} |");
    }
    o.push_str("\n|---|");
    for _ in kinds {
        o.push_str("---|");
    }
    o.push('\n');
    for r in &rep.references {
        let _ = write!(o, "| {} |", self::cell(&r.scene));
        for (kind, _) in kinds {
            let t = all.iter().find(|t| t.scene == r.scene && t.kind == kind);
            let _ = write!(o, " {} |", cell(t));
        }
        o.push('\n');
    }
    for t in all.iter().filter(|t| t.kind == "scaling") {
        let _ = writeln!(o, "\n{}: exponent {}.", t.scene, cell(Some(t)));
    }
    o.push('\n');
}

/// How the host's speed changed over the measurement that ended at the
/// calibration point `after`: (newton, fire) calibration time at that
/// point over the one before it (> 1: the host got slower). `None` without
/// such a point.
pub fn drift_over(cal: &[Calibration], after: &str) -> Option<(f64, f64)> {
    let i = cal.iter().position(|c| c.after == after)?;
    let (a, b) = (cal.get(i.checked_sub(1)?)?, &cal[i]);
    Some((b.newton_ms / a.newton_ms, b.fire_ms / a.fire_ms))
}

fn drift_cell(cal: &[Calibration], after: &str) -> String {
    drift_over(cal, after)
        .map(|(n, f)| format!("{} / {}", num(n), num(f)))
        .unwrap_or_else(|| "–".into())
}

/// Where Newton's time went on each standard scene (the run with the
/// median time), against one exact factorisation: the floor of a direct
/// method is the analysis, a factorisation and one back-substitution per
/// Newton iteration, so this shows how far from it each stage is.
fn split_section(o: &mut String, rep: &Report) {
    let rows: Vec<&Row> = rep
        .references
        .iter()
        .filter_map(|r| {
            rep.rows
                .iter()
                .find(|x| x.scene == r.scene && x.solver == "newton")
        })
        .filter(|r| r.split.is_some())
        .collect();
    if rows.is_empty() {
        return;
    }
    o.push_str("## Where Newton's time goes

The run with the median solve time, by stage: ms and share of its wall time (E_int scenes: the two-dipole solve alone). `symbolic`: pattern, ordering and analyses; `factor`: its numeric factorisations (sparsified or exact) and the final check's; `solve`: PCG and back-substitutions (with PCG's Hessian products); `energy`: the energies of line searches and predictors; `patch`: the patches solved alone; `other`: gradients and the rest. `exact fact.`: one factorisation of the exact Hessian at the final state (the `time/fact` denominator).\n\n");
    o.push_str("| scene | wall ms | symbolic | assembly | factor (count) | solve (PCG its) | energy | patch | other | exact fact. ms |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for r in rows {
        let Some(sp) = r.split else { continue };
        let t = &sp.timings;
        let share = |x: f64| format!("{} ({:.0} %)", num(x), 100.0 * x / sp.wall_ms);
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} ({}) | {} ({}) | {} | {} | {} | {} |",
            cell(&r.scene),
            num(sp.wall_ms),
            share(t.symbolic_ms),
            share(t.assembly_ms),
            share(t.factor_ms),
            r.factorizations,
            share(t.solve_ms),
            r.linear_iterations,
            share(t.energy_ms),
            share(t.patch_ms),
            share(sp.other_ms()),
            opt(r.exact_factor_ms),
        );
    }
    o.push('\n');
}

/// The calibration section: every point, and the spread over the run.
fn calibration_section(o: &mut String, cal: &[Calibration], runs: usize) {
    if cal.is_empty() {
        return;
    }
    let fire = super::FIRE_CALIBRATION_ITERATIONS;
    let _ = write!(o, "## Host speed during the run\n\nThe same two jobs, timed (fastest of {runs} runs) at the start and after each measurement: Newton on L=48 p=1 k=1e-2, and {fire} FIRE iterations on L=32 p=1. The machine is shared; a row's times compare with another's only as far as these agree. `drift` in the table above is the calibration after a scene over the one before it.\n\n");
    let range = |f: &dyn Fn(&Calibration) -> f64| {
        let v: Vec<f64> = cal.iter().map(f).filter(|x| x.is_finite()).collect();
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    };
    let (nlo, nhi) = range(&|c| c.newton_ms);
    let (flo, fhi) = range(&|c| c.fire_ms);
    let _ = writeln!(
        o,
        "Over the run: newton {}-{} ms (slowest / fastest {}), fire {}-{} ms ({}).\n",
        num(nlo),
        num(nhi),
        num(nhi / nlo),
        num(flo),
        num(fhi),
        num(fhi / flo)
    );
    o.push_str("| after | elapsed s | newton ms | fire ms | newton / first | fire / first |\n|---|---|---|---|---|---|\n");
    let first = &cal[0];
    for c in cal {
        let _ = writeln!(
            o,
            "| {} | {:.0} | {} | {} | {} | {} |",
            cell(&c.after),
            c.elapsed_s,
            num(c.newton_ms),
            num(c.fire_ms),
            num(c.newton_ms / first.newton_ms),
            num(c.fire_ms / first.fire_ms)
        );
    }
    o.push('\n');
}

/// The whole Markdown report.
pub fn markdown(rep: &Report) -> String {
    let mut o = String::new();
    let m = &rep.machine;
    let _ = writeln!(o, "# fibernet bench: speed against error\n");
    let _ = writeln!(
        o,
        "- machine: {} cores, {}\n- date: {}\n- fibernet {} (commit {})\n- command: `{}`\n- total bench time: {:.0} s",
        m.nproc,
        m.cpu,
        m.date,
        m.version,
        m.git_commit.as_deref().unwrap_or("unknown"),
        m.command,
        m.total_s
    );
    let p = &rep.plan;
    let _ = writeln!(
        o,
        "- plan: {} repeats (a first run slower than {} ms{}{} or failed is not repeated); iteration cap per load step cg {}, fire {}; wall budget {} s per run ({} s for cg/fire on hard cases, newton at least {} s; on a standard scene cg/fire to a force tolerance may take up to {}x newton's time there, if that is at most {} s); newton on a standard scene is run as many times again after the scene's cg and fire runs, so that its median spans the host's time theirs did; time = solver wall time (E_int scenes: the whole three-solve scene); peak MB = VmHWM of the child process running that one measurement\n",
        p.repeats,
        p.repeat_below_ms,
        match (p.scaling_repeat_below_ms > 0.0, p.scaling_max_runs > p.repeats) {
            (true, true) => format!(
                " ({} ms for a scaling point, whose runs go on up to {} in all while they add up to under {} ms)",
                p.scaling_repeat_below_ms, p.scaling_max_runs, p.scaling_runs_within_ms
            ),
            (true, false) => format!(" ({} ms for a scaling point)", p.scaling_repeat_below_ms),
            _ => String::new(),
        },
        if p.newton_repeat_below_ms > p.repeat_below_ms {
            format!(" ({} ms for newton on a standard scene)", p.newton_repeat_below_ms)
        } else {
            String::new()
        },
        p.iteration_cap,
        if p.fire_iteration_cap > 0 {
            p.fire_iteration_cap
        } else {
            p.iteration_cap
        },
        p.budget_s,
        p.hard_budget_s,
        p.reference_budget_s,
        p.ratio_budget,
        p.long_budget_s
    );
    o.push_str("Errors are against a Newton reference of the same scene (tolerance and residual below). `max |F|` is the core's reported residual `max_i |dE/dr_i|` over all loaded nodes including the pinned one. `max |Δu|` is the largest per-node distance between the mean-free displacement fields. `ΔN`: change of the tensile-cluster size (eps > 0.003). `yes (zero modes)`: converged, and the Hessian at the final state is positive semidefinite but not definite (floppy parts that carry no load; negative curvature there would have failed the solve as a saddle). `time/fact`: Newton's wall time over the cost of one numeric factorisation of the exact Hessian at the final state (timed after each run's solve in the same process, best of three; the median over the row's runs of each run's ratio): the floor of a direct method. Newton's own factorisations may be cheaper (at kappa_tilde < 2e-3 it factors a sparsified Hessian).\n\n");

    targets_section(&mut o, rep);
    o.push_str("## Newton against the iterative solvers\n\n");
    o.push_str("| scene | newton ms | time/fact | cg f<=1e-10 | fire f<=1e-10 | cg 2e-6 \\|l\\| | rel err E_el: newton / cg 2e-6 \\|l\\| / cg 2e-6 \\|l\\|-l0 | drift newton / fire |\n");
    o.push_str("|---|---|---|---|---|---|---|---|\n");
    for r in &rep.references {
        let rows: Vec<&Row> = rep.rows.iter().filter(|x| x.scene == r.scene).collect();
        let get = |label: &str| rows.iter().copied().find(|x| x.solver == label);
        let Some(nt) = get("newton") else { continue };
        let family =
            |f: &str| -> Vec<&Row> { rows.iter().copied().filter(|x| x.family == f).collect() };
        let err = |x: Option<&Row>| opt(x.and_then(|x| x.errors.rel_energy));
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {} | {} / {} / {} | {} |",
            cell(&r.scene),
            opt(median(nt)),
            opt(nt.factor_ratio),
            family_speedup(nt, &family("cg force_tol")),
            family_speedup(nt, &family("fire force_tol")),
            speedup(nt, get("cg 2e-6 |l|")),
            err(Some(nt)),
            err(get("cg 2e-6 |l|")),
            err(get("cg 2e-6 |l|-l0")),
            drift_cell(&rep.calibration, &r.scene),
        );
    }
    o.push('\n');
    loose_newton_section(&mut o, rep);
    split_section(&mut o, rep);
    calibration_section(
        &mut o,
        &rep.calibration,
        rep.plan.calibration_repeats.max(1),
    );

    o.push_str("## All standard scenes\n\n");
    for r in &rep.references {
        let _ = writeln!(
            o,
            "### {}\n\nreference: {} force_tol {:e}, converged {}, Hessian positive definite {}, residual {}, E_el = {:.12e}, N_tensile = {}{}{}\n",
            r.scene,
            r.method,
            r.force_tol,
            r.converged,
            r.positive_definite
                .map(|b| b.to_string())
                .unwrap_or_else(|| "–".into()),
            num(r.max_force),
            r.elastic,
            r.tensile_n,
            r.e_int
                .map(|e| format!(", E_int = {e:.10e}"))
                .unwrap_or_default(),
            r.reason
                .as_ref()
                .map(|s| format!(" ({})", cell(s)))
                .unwrap_or_default()
        );
        let rows: Vec<&Row> = rep.rows.iter().filter(|x| x.scene == r.scene).collect();
        row_table(&mut o, &rows);
        o.push('\n');
    }

    // Hard cases.
    o.push_str("## Hard cases\n\nWhich solvers converge; a failure shows its class (the full reason is in the table below and in bench.json).\n\n");
    let mut solvers: Vec<String> = Vec::new();
    let mut scenes: Vec<String> = Vec::new();
    for r in &rep.hard {
        if !solvers.contains(&r.solver) {
            solvers.push(r.solver.clone());
        }
        if !scenes.contains(&r.scene) {
            scenes.push(r.scene.clone());
        }
    }
    o.push_str("| case |");
    for s in &solvers {
        let _ = write!(o, " {} |", cell(s));
    }
    o.push_str("\n|---|");
    for _ in &solvers {
        o.push_str("---|");
    }
    o.push('\n');
    for sc in &scenes {
        let _ = write!(o, "| {} |", cell(sc));
        for s in &solvers {
            let c = rep
                .hard
                .iter()
                .find(|r| &r.scene == sc && &r.solver == s)
                .map(|r| {
                    if r.converged {
                        format!("ok {} ms", opt(median(r)))
                    } else {
                        format!(
                            "**{}**",
                            super::stats::failure_class(r.reason.as_deref().unwrap_or(""))
                        )
                    }
                })
                .unwrap_or_else(|| "–".into());
            let _ = write!(o, " {} |", c);
        }
        o.push('\n');
    }
    o.push_str("\n| case | solver | time ms | iters | max \\|F\\| | E_el | reason |\n|---|---|---|---|---|---|---|\n");
    for r in rep.hard.iter().filter(|r| !r.converged) {
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {} | {} |",
            cell(&r.scene),
            cell(&r.solver),
            opt(median(r)),
            r.iterations,
            num(r.max_force),
            num(r.elastic),
            cell(r.reason.as_deref().unwrap_or(""))
        );
    }
    o.push('\n');

    // Newton across seeds.
    if !rep.seeds.is_empty() {
        let conv = rep.seeds.iter().filter(|r| r.converged).count();
        // The seeds run Newton's defaults (this build's).
        let d = crate::spec::SolverSpec::default().resolved();
        let _ = write!(
            o,
            "## Newton across dilution seeds (kappa_tilde = 1e-6, near rigidity)\n\nConverged on {conv} of {} scenes (default settings: force_tol {:e}, {} iterations per load step, saddles left; a failure shows its class and full reason).\n\n| scene | conv | time ms | iters | facts | max \\|F\\| | E_el | Hessian PD | reason |\n|---|---|---|---|---|---|---|---|---|\n",
            rep.seeds.len(),
            d.force_tol.unwrap_or(f64::NAN),
            d.max_iterations
        );
        for r in &rep.seeds {
            let _ = writeln!(
                o,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                cell(&r.scene),
                if r.converged { "yes" } else { "**no**" },
                opt(median(r)),
                r.iterations,
                r.factorizations,
                num(r.max_force),
                num(r.elastic),
                r.positive_definite
                    .map(|b| b.to_string())
                    .unwrap_or_else(|| "–".into()),
                cell(r.reason.as_deref().unwrap_or(""))
            );
        }
        o.push('\n');
    }

    // Scaling.
    o.push_str("## Scaling of newton\n\n| L | p | dofs | factor nnz | conv | time ms | runs | own factorisation ms | exact factorisation ms | factorisations | iterations | peak MB |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n");
    for s in &rep.scaling {
        let _ = writeln!(
            o,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            s.size,
            s.p,
            s.dofs,
            s.factor_nnz,
            if s.converged { "yes" } else { "**no**" },
            s.time_ms
                .map(|t| format!("{} [{}, {}]", num(t.median), num(t.min), num(t.max)))
                .unwrap_or_else(|| "–".into()),
            if s.runs > 0 {
                s.runs.to_string()
            } else {
                "–".into()
            },
            opt(s.one_factor_ms),
            opt(s.exact_factor_ms),
            s.factorizations,
            s.iterations,
            opt(s.peak_rss_mb)
        );
    }
    o.push('\n');
    for f in &rep.scaling_fits {
        // The fit's own points (converged, by size), pair by pair.
        let (x, y): (Vec<f64>, Vec<f64>) = rep
            .scaling
            .iter()
            .filter(|s| s.p == f.p && s.converged)
            .map(|s| (s.dofs as f64, s.time_ms.map_or(f64::NAN, |t| t.median)))
            .unzip();
        let local: Vec<String> = super::stats::local_exponents(&x, &y)
            .iter()
            .map(|b| format!("{b:.3}"))
            .collect();
        let _ = writeln!(
            o,
            "- p = {}: time ~ dofs^{} ({} points; between consecutive points {}), peak memory ~ dofs^{}",
            f.p,
            f.time_vs_dofs
                .map(|x| format!("{:.3}", x.exponent))
                .unwrap_or_else(|| "?".into()),
            f.time_vs_dofs.map(|x| x.points).unwrap_or(0),
            if local.is_empty() {
                "–".to_string()
            } else {
                local.join(", ")
            },
            f.memory_vs_dofs
                .map(|x| format!("{:.3}", x.exponent))
                .unwrap_or_else(|| "?".into()),
        );
    }
    o
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const COLORS: [&str; 8] = [
    "#1f77b4", "#d62728", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
];

/// Smallest energy error drawn (errors below it are drawn at it).
pub const ERROR_FLOOR: f64 = 1e-16;

/// The plot's series: family name and its points `(scene, force_tol,
/// rel energy error, time ms)`, converged rows only, in first-seen order
/// (`newton force_tol` rows in `newton`'s).
pub type Series = Vec<(String, Vec<(String, Option<f64>, f64, f64)>)>;

pub fn series(rows: &[Row]) -> Series {
    let mut out: Series = Vec::new();
    for r in rows.iter().filter(|r| r.converged) {
        let (Some(e), Some(t)) = (r.errors.rel_energy, r.time_ms.map(|t| t.median)) else {
            continue;
        };
        if !(t > 0.0) {
            continue;
        }
        let pt = (r.scene.clone(), r.force_tol, e.max(ERROR_FLOOR), t);
        // Newton's looser tolerances join its default in one series: one
        // curve of time against error per scene, as cg's and fire's.
        let family = match r.family.as_str() {
            super::NEWTON_FORCE_TOL => "newton",
            f => f,
        };
        match out.iter_mut().find(|(f, _)| f == family) {
            Some((_, v)) => v.push(pt),
            None => out.push((family.to_string(), vec![pt])),
        }
    }
    out
}

/// Log-log plot of wall time against relative elastic-energy error: one
/// `<path>` per series (cross markers; points of one scene joined in
/// tolerance order).
pub fn svg(rows: &[Row]) -> String {
    let ser = series(rows);
    let (w, h) = (900.0, 600.0);
    let (ml, mr, mt, mb) = (80.0, 230.0, 40.0, 60.0);
    let all: Vec<(f64, f64)> = ser
        .iter()
        .flat_map(|(_, v)| v.iter().map(|p| (p.2.log10(), p.3.log10())))
        .collect();
    let (mut x0, mut x1, mut y0, mut y1) = all.iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), &(x, y)| (a.min(x), b.max(x), c.min(y), d.max(y)),
    );
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (-12.0, 0.0, 0.0, 4.0);
    }
    let (x0, x1) = (x0.floor(), x1.ceil().max(x0.floor() + 1.0));
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    let px = |x: f64| ml + (x - x0) / (x1 - x0) * (w - ml - mr);
    let py = |y: f64| h - mb - (y - y0) / (y1 - y0) * (h - mt - mb);
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        s,
        r#"<rect x="0" y="0" width="{w}" height="{h}" fill="white"/>"#
    );
    let _ = writeln!(
        s,
        r#"<text x="{}" y="24" text-anchor="middle" font-size="15">fibernet bench: wall time against relative elastic-energy error (converged runs)</text>"#,
        (ml + w - mr) / 2.0
    );
    // Axes box and decade grid.
    let _ = writeln!(
        s,
        r#"<rect x="{ml}" y="{mt}" width="{}" height="{}" fill="none" stroke="black"/>"#,
        w - ml - mr,
        h - mt - mb
    );
    let mut k = x0;
    while k <= x1 + 1e-9 {
        let x = px(k);
        let _ = writeln!(
            s,
            r##"<line x1="{x:.1}" y1="{mt}" x2="{x:.1}" y2="{}" stroke="#ddd"/><text x="{x:.1}" y="{}" text-anchor="middle">1e{}</text>"##,
            h - mb,
            h - mb + 18.0,
            k as i64
        );
        k += 1.0;
    }
    let mut k = y0;
    while k <= y1 + 1e-9 {
        let y = py(k);
        let _ = writeln!(
            s,
            r##"<line x1="{ml}" y1="{y:.1}" x2="{}" y2="{y:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">1e{}</text>"##,
            w - mr,
            ml - 6.0,
            y + 4.0,
            k as i64
        );
        k += 1.0;
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">relative elastic-energy error |E_el - E_ref| / |E_ref| (floor {ERROR_FLOOR:e})</text>"#,
        (ml + w - mr) / 2.0,
        h - 18.0
    );
    let _ = writeln!(
        s,
        r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">solver wall time (ms)</text>"#,
        (mt + h - mb) / 2.0,
        (mt + h - mb) / 2.0
    );
    for (i, (fam, pts)) in ser.iter().enumerate() {
        let c = COLORS[i % COLORS.len()];
        let mut d = String::new();
        for p in pts {
            let (x, y) = (px(p.2.log10()), py(p.3.log10()));
            let _ = write!(
                d,
                "M{:.1} {:.1}L{:.1} {:.1}M{:.1} {:.1}L{:.1} {:.1}",
                x - 4.0,
                y - 4.0,
                x + 4.0,
                y + 4.0,
                x - 4.0,
                y + 4.0,
                x + 4.0,
                y - 4.0
            );
        }
        // Join the tolerances of one scene (descending tolerance).
        let mut scenes: Vec<&String> = Vec::new();
        for p in pts {
            if !scenes.contains(&&p.0) {
                scenes.push(&p.0);
            }
        }
        for sc in scenes {
            let mut v: Vec<_> = pts.iter().filter(|p| &p.0 == sc && p.1.is_some()).collect();
            if v.len() < 2 {
                continue;
            }
            v.sort_by(|a, b| b.1.partial_cmp(&a.1).expect("finite"));
            for (j, p) in v.iter().enumerate() {
                let _ = write!(
                    d,
                    "{}{:.1} {:.1}",
                    if j == 0 { "M" } else { "L" },
                    px(p.2.log10()),
                    py(p.3.log10())
                );
            }
        }
        let _ = writeln!(
            s,
            r#"<path class="series" data-series="{}" d="{d}" fill="none" stroke="{c}" stroke-width="1.5" stroke-opacity="0.85"/>"#,
            esc(fam)
        );
        let ly = mt + 10.0 + 22.0 * i as f64;
        let lx = w - mr + 15.0;
        let _ = writeln!(
            s,
            r#"<rect x="{lx}" y="{}" width="14" height="4" fill="{c}"/><text x="{}" y="{ly:.1}" dominant-baseline="middle">{} ({} pts)</text>"#,
            ly - 2.0,
            lx + 20.0,
            esc(fam),
            pts.len()
        );
    }
    s.push_str("</svg>\n");
    s
}
