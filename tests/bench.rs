//! The bench's own logic (statistics, fit, errors, tables, plot) on tiny
//! scenes, and `fibernet bench --quick` end to end. No timing assertions.

use fibernet::bench::{
    self, errors, measure, power_fit, report, spread, stats, Job, Measure, Plan, Report, Row,
};
use serde_json::{json, Value};

fn tiny(solver: Value) -> Value {
    json!({
        "network": {"size": 8, "p": 1.0, "seed": 1},
        "dipoles": [{"nodes": bench::centre_dipole(8)}],
        "solver": solver,
    })
}

fn run(spec: Value) -> Measure {
    measure(&Job {
        spec,
        budget_s: 60.0,
        want_u: true,
        time_floor: true,
        one_thread: false,
        warm: false,
    })
    .expect("valid spec")
}

/// A warm job (the scene solved once first, untimed, in the same
/// process) measures the same solve: the same path and numbers, bit for
/// bit (what the first solve leaves in the process must not change the
/// second).
#[test]
fn a_warm_job_measures_the_same_solve_after_a_first() {
    for size in [8, 16] {
        let spec = json!({
            "network": {"size": size, "p": 0.8, "seed": 2, "kappa_tilde": 1e-6},
            "dipoles": [{"nodes": bench::centre_dipole(size)}],
            "solver": {"method": "newton"},
        });
        let job = |warm| Job {
            spec: spec.clone(),
            budget_s: 60.0,
            want_u: false,
            time_floor: false,
            one_thread: false,
            warm,
        };
        let cold = measure(&job(false)).expect("valid spec");
        let warm = measure(&job(true)).expect("valid spec");
        assert!(cold.converged && warm.converged);
        assert_eq!(
            (warm.iterations, warm.factorizations, warm.linear_iterations),
            (cold.iterations, cold.factorizations, cold.linear_iterations),
            "L = {size}"
        );
        assert_eq!(warm.elastic.to_bits(), cold.elastic.to_bits(), "L = {size}");
        assert_eq!(warm.max_force.to_bits(), cold.max_force.to_bits());
    }
}

#[test]
fn spread_median_min_max() {
    let s = spread(&[3.0, 1.0, 2.0]).unwrap();
    assert_eq!((s.median, s.min, s.max), (2.0, 1.0, 3.0));
    let s = spread(&[4.0, 1.0, 3.0, 2.0]).unwrap();
    assert_eq!((s.median, s.min, s.max), (2.5, 1.0, 4.0));
    let s = spread(&[7.0]).unwrap();
    assert_eq!((s.median, s.min, s.max), (7.0, 7.0, 7.0));
    assert!(spread(&[]).is_none());
    assert!(spread(&[1.0, f64::NAN]).is_none());
}

#[test]
fn power_fit_recovers_exponent() {
    let x = [100.0, 1000.0, 10000.0, 100000.0];
    let y: Vec<f64> = x.iter().map(|x: &f64| 3.0 * x.powf(1.25)).collect();
    let f = power_fit(&x, &y).unwrap();
    assert!((f.exponent - 1.25).abs() < 1e-12, "{f:?}");
    assert!((f.prefactor - 3.0).abs() < 1e-9, "{f:?}");
    assert_eq!(f.points, 4);
    // Non-positive points are ignored; one point is not a fit.
    let f = power_fit(&[0.0, 10.0, 100.0], &[5.0, 10.0, 100.0]).unwrap();
    assert!((f.exponent - 1.0).abs() < 1e-12);
    assert!(power_fit(&[10.0], &[1.0]).is_none());
    assert!(power_fit(&[10.0, 10.0], &[1.0, 2.0]).is_none());
}

#[test]
fn local_exponents_show_each_stretch_of_a_series() {
    // y = x up to 2, then y ~ x^3: a fit over all three would hide both.
    let b = bench::local_exponents(&[1.0, 2.0, 4.0], &[1.0, 2.0, 16.0]);
    assert_eq!(b.len(), 2);
    assert!(
        (b[0] - 1.0).abs() < 1e-12 && (b[1] - 3.0).abs() < 1e-12,
        "{b:?}"
    );
    // A pair with an unusable point gives nothing; the others stay.
    let b = bench::local_exponents(&[1.0, 2.0, 2.0, 8.0], &[1.0, f64::NAN, 4.0, 32.0]);
    assert_eq!(b.len(), 1, "{b:?}");
    assert!((b[0] - 1.5).abs() < 1e-12, "{b:?}");
}

#[test]
fn scaling_section_gives_the_fit_and_each_stretch() {
    let mut rep = fake_report(fake_rows());
    let (dofs, ms) = ([100usize, 200, 400, 800], [1.0, 2.0, 16.0, 32.0]);
    rep.scaling = dofs
        .iter()
        .zip(ms)
        .enumerate()
        .map(|(k, (&n, t))| bench::ScalePoint {
            size: 8 << k,
            p: 0.8,
            dofs: n,
            factor_nnz: 0,
            // The last point failed: neither the fit nor a stretch uses it.
            converged: k < 3,
            reason: None,
            time_ms: spread(&[t]),
            runs: 1,
            one_factor_ms: None,
            exact_factor_ms: None,
            factorizations: 1,
            iterations: 1,
            peak_rss_mb: None,
        })
        .collect();
    let x = [100.0, 200.0, 400.0];
    rep.scaling_fits = vec![bench::ScaleFit {
        p: 0.8,
        time_vs_dofs: power_fit(&x, &[1.0, 2.0, 16.0]),
        memory_vs_dofs: None,
    }];
    let md = report::markdown(&rep);
    assert!(
        md.contains(
            "- p = 0.8: time ~ dofs^2.000 (3 points; between consecutive points 1.000, 3.000)"
        ),
        "{}",
        &md[md.find("## Scaling").unwrap()..]
    );
}

#[test]
fn displacement_difference_is_per_node_euclidean() {
    let u = [0.0, 0.0, 3.0, 4.0, 1.0, 1.0];
    let r = [0.0, 0.0, 0.0, 0.0, 1.0, 2.0];
    assert_eq!(stats::max_node_diff(&u, &r), Some(5.0));
    assert_eq!(stats::max_node_diff(&u, &r[..4]), None);
    assert!((stats::rel_err(1.1, 1.0) - 0.1).abs() < 1e-12);
}

#[test]
fn tensile_cluster_counts_nodes_of_stretched_bonds() {
    let bonds = [[0, 1], [1, 2], [2, 3], [4, 5]];
    let eps = [0.01, 0.002, 0.004, -0.01];
    assert_eq!(bench::tensile_n(6, &bonds, &eps, 0.003), 4); // 0,1 and 2,3
}

#[test]
fn failure_classes() {
    use stats::failure_class as c;
    assert_eq!(
        c("load step 1: iteration limit 200 reached with residual 1e-7"),
        "iteration cap"
    );
    assert_eq!(
        c("wall budget 4 s exceeded after 10 iterations"),
        "wall budget"
    );
    assert_eq!(
        c("load step 3: line search failed at residual 1e-3"),
        "line-search failure"
    );
    assert_eq!(
        c("line search stalled at residual 1e-9"),
        "line-search stall"
    );
    assert_eq!(
        c("load step 2: dipole 0 collapsed (its nodes met): ..."),
        "collapse"
    );
    assert_eq!(c("not run: force_tol 1e-6 failed"), "not run");
}

#[test]
fn errors_against_a_reference_on_a_tiny_scene() {
    let reference = run(tiny(json!({"method": "newton", "force_tol": 1e-12})));
    assert!(reference.converged, "{:?}", reference.reason);
    assert_eq!(reference.u.as_ref().unwrap().len(), 2 * 64);
    assert!(reference.peak_rss_kb.unwrap_or(1) > 0);

    // The reference against itself: no error at all.
    let e = errors(&reference, &reference);
    assert_eq!(e.rel_energy, Some(0.0));
    assert_eq!(e.max_displacement, Some(0.0));
    assert_eq!(e.delta_n, Some(0));
    assert_eq!(e.delta_e_int, None);

    // Newton at its default tolerance: tiny error.
    let newton = run(tiny(json!({"method": "newton"})));
    let e = errors(&newton, &reference);
    assert!(e.rel_energy.unwrap() < 1e-8, "{e:?}");
    assert!(e.max_displacement.unwrap() < 1e-6, "{e:?}");

    // The paper's energy rule stops early: a visible, positive error, and
    // the error is exactly |E - E_ref| / |E_ref|.
    let cg = run(tiny(json!({"method": "cg"})));
    let e = errors(&cg, &reference);
    let want = (cg.elastic - reference.elastic).abs() / reference.elastic.abs();
    assert_eq!(e.rel_energy, Some(want));
    assert!(want > 0.0);
    let du = stats::max_node_diff(cg.u.as_ref().unwrap(), reference.u.as_ref().unwrap());
    assert_eq!(e.max_displacement, du);

    // A row carries the errors and the factorisation ratio (newton only).
    let cases = bench::solver_cases(&[1e-8], true);
    let row = bench::row_from(
        "tiny",
        &cases[0],
        &newton,
        &[2.0, 1.0, 3.0],
        bench::floor_medians(&[(newton.main_solve_ms, newton.exact_factor_ms)]),
        bench::median_split(vec![bench::Split {
            wall_ms: newton.main_solve_ms,
            timings: newton.timings,
        }]),
        Some(&reference),
    );
    assert_eq!(row.time_ms.unwrap().median, 2.0);
    assert_eq!(row.repeats, 3);
    // Where the time went: the stages were timed, and they are disjoint
    // parts of the wall time (no stage counted twice).
    let split = row.split.expect("a split was given");
    assert_eq!(split.wall_ms, newton.main_solve_ms);
    let t = &split.timings;
    assert!(
        t.symbolic_ms > 0.0 && t.factor_ms > 0.0 && t.solve_ms > 0.0,
        "{t:?}"
    );
    assert!(
        split.other_ms() >= 0.0,
        "stages exceed the wall time: {split:?}"
    );
    // The ratio's floor is one factorisation of the exact Hessian, timed
    // after the solve; cg factors nothing and has none.
    let floor = newton
        .exact_factor_ms
        .expect("newton factorises: its floor is timed");
    assert!(
        floor > 0.0 && floor < newton.main_solve_ms,
        "floor {floor} ms"
    );
    assert_eq!(row.factor_ratio, Some(newton.main_solve_ms / floor));
    // Its own factorisations' mean time, from the solve's stage timings.
    assert!(newton.factorizations > 0);
    assert_eq!(
        row.one_factor_ms,
        Some(newton.timings.factor_ms / newton.factorizations as f64)
    );
    assert_eq!(cg.exact_factor_ms, None);
    // A job that does not ask for it (a reference) gets none.
    let repeat = measure(&Job {
        spec: tiny(json!({"method": "newton"})),
        budget_s: 60.0,
        want_u: false,
        time_floor: false,
        one_thread: false,
        warm: false,
    })
    .expect("valid spec");
    assert_eq!(repeat.exact_factor_ms, None);
    let cg_floor = bench::floor_medians(&[(cg.main_solve_ms, cg.exact_factor_ms)]);
    let row = bench::row_from(
        "tiny",
        &cases[1],
        &cg,
        &[1.0],
        cg_floor,
        None,
        Some(&reference),
    );
    assert!(row.factor_ratio.is_none());
    assert!(row.one_factor_ms.is_none(), "cg factors nothing");
}

#[test]
fn interaction_energy_is_measured() {
    let [a, b] = bench::centre_dipole(16);
    let spec = json!({
        "network": {"size": 16, "p": 1.0, "seed": 1},
        "dipoles": [{"nodes": [a, b]}, {"nodes": [a + 6, b + 6]}],
        "interaction": true,
        "solver": {"method": "newton"},
    });
    let m = run(spec.clone());
    assert!(m.converged);
    let e_int = m.e_int.expect("interaction energy");
    // Independently: E_int = E_el(1+2) - E_el(1) - E_el(2).
    let alone = |k: usize| {
        let mut s = spec.clone();
        s["interaction"] = json!(false);
        s["dipoles"] = json!([spec["dipoles"][k].clone()]);
        run(s).elastic
    };
    let want = m.elastic - alone(0) - alone(1);
    assert!(
        (e_int - want).abs() <= 1e-9 * want.abs().max(1e-12),
        "{e_int} vs {want}"
    );
}

#[test]
fn every_bench_scene_is_a_valid_spec() {
    let mut scenes = bench::standard_scenes(false);
    scenes.extend(bench::standard_scenes(true));
    scenes.extend(bench::hard_scenes(false));
    scenes.extend(bench::hard_scenes(true));
    scenes.extend(bench::seed_scenes(false));
    scenes.extend(bench::seed_scenes(true));
    let mut cases = bench::solver_cases(&[1e-6, 1e-8, 1e-10], true);
    cases.extend(bench::hard_solvers());
    for sc in &scenes {
        for c in &cases {
            let spec = bench::with_solver(&sc.spec, &c.solver);
            fibernet::spec::from_value(spec)
                .unwrap_or_else(|e| panic!("{} / {}: {e}", sc.name, c.label));
        }
    }
    assert_eq!(bench::standard_scenes(false).len(), 12);
    assert_eq!(bench::hard_scenes(false).len(), 15 + 6);
    // The seed scenes differ in their dilution seed only.
    let seeds = bench::seed_scenes(false);
    assert_eq!(seeds.len(), 20);
    let first = &seeds[0].spec;
    for (k, sc) in seeds.iter().take(4).enumerate() {
        assert_eq!(sc.spec["network"]["seed"], json!(k as u64 + 1));
        let mut same = sc.spec.clone();
        same["network"]["seed"] = first["network"]["seed"].clone();
        assert_eq!(&same, first);
    }
    // The coordination-2 case really leaves both dipole nodes two bonds.
    let [a, b] = bench::centre_dipole(64);
    let removed = bench::coordination_two(64, a, b);
    assert_eq!(removed.len(), 8);
    for node in [a, b] {
        let touching = removed.iter().filter(|e| e.contains(&node)).count();
        assert_eq!(touching, 4);
    }
}

/// The reference measure the fake rows' errors are against.
fn fake_reference() -> Measure {
    Measure {
        elastic: 1.0,
        tensile_n: 10,
        converged: true,
        ..Measure::default()
    }
}

fn fake_rows() -> Vec<Row> {
    let cases = bench::solver_cases(&[1e-6, 1e-8], true);
    let reference = fake_reference();
    let mut rows = Vec::new();
    for (k, c) in cases.iter().enumerate() {
        for scene in ["A", "B"] {
            let m = Measure {
                converged: k != 4,
                reason: (k == 4).then(|| "load step 1: iteration limit 5 reached".to_string()),
                elastic: 1.0 + 10f64.powi(-(k as i32) - 2),
                tensile_n: 10 + k,
                factorizations: if k == 0 { 2 } else { 0 },
                timings: fibernet::solver::Timings {
                    factor_ms: 4.0,
                    ..Default::default()
                },
                main_solve_ms: 10.0,
                max_force: 1e-9,
                ..Measure::default()
            };
            // Newton's run spent 2 + 1 + 4 + 2 + 0.5 of its 10 ms in stages.
            let split = (k == 0).then_some(bench::Split {
                wall_ms: 10.0,
                timings: fibernet::solver::Timings {
                    symbolic_ms: 2.0,
                    assembly_ms: 1.0,
                    factor_ms: 4.0,
                    solve_ms: 2.0,
                    energy_ms: 0.5,
                    patch_ms: 0.0,
                },
            });
            rows.push(bench::row_from(
                scene,
                c,
                &m,
                &[10.0 * (k + 1) as f64],
                None,
                split,
                Some(&reference),
            ));
        }
    }
    rows.push(bench::skipped_row("A", &cases[3], "not run: test".into()));
    rows
}

/// A report of `rows` on scenes "A" and "B" (calibrated after each).
fn fake_report(rows: Vec<Row>) -> Report {
    Report {
        machine: bench::Machine {
            nproc: 2,
            cpu: "test".into(),
            date: "today".into(),
            version: "0".into(),
            git_commit: None,
            command: "fibernet bench".into(),
            total_s: 1.0,
        },
        plan: Plan::new(true, None),
        references: ["A", "B"]
            .iter()
            .map(|s| bench::Reference {
                scene: s.to_string(),
                method: "newton".into(),
                force_tol: 1e-12,
                converged: true,
                positive_definite: Some(true),
                reason: None,
                max_force: 1e-15,
                elastic: 1.0,
                tensile_n: 10,
                e_int: None,
                solve_ms: 1.0,
            })
            .collect(),
        hard: rows.clone(),
        seeds: rows.clone(),
        rows,
        scaling: vec![],
        scaling_fits: vec![],
        calibration: ["start", "A", "B"]
            .iter()
            .zip([(100.0, 50.0), (150.0, 50.0), (120.0, 100.0)])
            .map(|(a, (n, f))| bench::Calibration {
                after: a.to_string(),
                elapsed_s: 1.0,
                newton_ms: n,
                fire_ms: f,
            })
            .collect(),
    }
}

#[test]
fn markdown_tables_have_consistent_columns() {
    let rep = fake_report(fake_rows());
    // Drift over a scene: its calibration over the one before it.
    assert_eq!(report::drift_over(&rep.calibration, "A"), Some((1.5, 1.0)));
    assert_eq!(report::drift_over(&rep.calibration, "B"), Some((0.8, 2.0)));
    assert_eq!(report::drift_over(&rep.calibration, "start"), None);
    assert_eq!(report::drift_over(&rep.calibration, "C"), None);
    let md = report::markdown(&rep);
    assert!(md.contains("## Host speed during the run"));
    assert!(md.contains("newton 100-150 ms (slowest / fastest 1.500), fire 50.000-100 ms (2.000)"));
    assert!(md.contains("## Hard cases"));
    assert!(md.contains("## Scaling of newton"));
    assert!(md.contains("## Newton across dilution seeds"));
    assert!(md.contains("iteration cap"));
    // Newton's split, per scene: each stage's share, the remainder as other.
    assert!(
        md.contains("| A | 10.000 | 2.000 (20 %) | 1.000 (10 %) | 4.000 (40 %) (2) | 2.000 (20 %) (0) | 0.500 (5 %) | 0 (0 %) | 0.500 (5 %) |"),
        "{md}"
    );
    // Newton at its looser tolerances (rows 10 and 11: 110 and 120 ms),
    // loosest first, against its default row (10 ms); 1 + 1e-13 is not
    // exact in binary, hence 9.99e-14.
    assert!(
        md.contains("| A | 10.000 ms, 0.010, 0 it | 110 ms (11.000x), 1.00e-12, 0 it | 120 ms (12.000x), 9.99e-14, 0 it |"),
        "{md}"
    );
    let without: Vec<Row> = fake_rows()
        .into_iter()
        .filter(|r| r.family != bench::NEWTON_FORCE_TOL)
        .collect();
    assert!(!report::markdown(&fake_report(without)).contains("## Newton at looser tolerances"));
    // Every table line has as many unescaped cell separators as its header.
    let mut header: Option<usize> = None;
    for line in md.lines() {
        if !line.starts_with('|') {
            header = None;
            continue;
        }
        let bars = line.replace("\\|", "").matches('|').count();
        match header {
            None => header = Some(bars),
            Some(h) => assert_eq!(bars, h, "ragged table line: {line}"),
        }
    }
    // The JSON round trip (NaN fields of skipped rows included).
    let text = serde_json::to_string(&rep).unwrap();
    let back: Report = serde_json::from_str(&text).unwrap();
    assert_eq!(back.rows.len(), rep.rows.len());
}

/// Where a tighter tolerance was not run because a looser one failed, the
/// headline gives that failure as the lower bound on the ratio; a family
/// that reached its tightest tolerance gives its own ratio.
#[test]
fn the_headline_bounds_a_skipped_tolerance_by_the_failure_that_barred_it() {
    let cases = bench::solver_cases(&[1e-6, 1e-8], true);
    let reference = fake_reference();
    let mut rows = Vec::new();
    let mut add = |label: &str, converged: bool, reason: Option<&str>, ms: f64| {
        let c = cases.iter().find(|c| c.label == label).unwrap();
        let m = Measure {
            converged,
            // Newton's check found zero modes (cg and fire check nothing).
            positive_definite: (label == "newton").then_some(false),
            reason: reason.map(str::to_string),
            elastic: 1.0,
            tensile_n: 10,
            max_force: 1e-9,
            main_solve_ms: ms,
            ..Measure::default()
        };
        rows.push(bench::row_from(
            "A",
            c,
            &m,
            &[ms],
            None,
            None,
            Some(&reference),
        ));
    };
    add("newton", true, None, 10.0);
    add("cg f<=1e-6", true, None, 100.0);
    add("cg f<=1e-8", true, None, 200.0);
    let budget = "wall budget 15 s exceeded after 17475 iterations at residual 6.169e-5";
    add("fire f<=1e-6", false, Some(budget), 1500.0);
    let fire8 = cases.iter().find(|c| c.label == "fire f<=1e-8").unwrap();
    rows.push(bench::skipped_row("A", fire8, "not run: test".into()));
    let md = report::markdown(&fake_report(rows));
    let line = md
        .lines()
        .skip_while(|l| !l.starts_with("## Newton against the iterative solvers"))
        .find(|l| l.starts_with("| A |"))
        .expect("headline row of scene A");
    assert!(line.contains("| 200 ms (20.000x) |"), "{line}");
    assert!(
        line.contains("| not run: fire f<=1e-6 failed after 1500 ms (> 150x; wall budget) |"),
        "{line}"
    );
    // A converged run whose Hessian is semidefinite, not definite, has
    // zero modes: never "a saddle" (that fails the solve).
    assert!(md.contains("| newton | yes (zero modes) |"), "{md}");
}

/// Issue 6's targets, judged from the rows: a ratio below its target is
/// missed, a lower bound above it met, a lower bound below it open; the
/// speed-ups are asked of the L = 64 single-dipole scenes only (20x at
/// p = 1, 100x diluted); the JSON carries them and still reads back.
#[test]
fn targets_are_judged_from_the_rows() {
    use fibernet::bench::targets::{self, Target};
    let cases = bench::solver_cases(&[1e-6, 1e-8], true);
    let reference = fake_reference();
    let (diluted, complete, pair) = (
        "L=64 p=0.8 k=1e-6",
        "L=64 p=1 k=1e-2",
        "L=64 p=1 k=1e-6 E_int d_x=16",
    );
    let mut rows = Vec::new();
    let mut add = |scene: &str, label: &str, ok: bool, ms: f64, err: f64, ratio: Option<f64>| {
        let c = cases.iter().find(|c| c.label == label).unwrap();
        let m = Measure {
            converged: ok,
            reason: (!ok).then(|| "wall budget 15 s exceeded after 9 iterations".to_string()),
            elastic: 1.0 + err,
            tensile_n: 10,
            max_force: 1e-11,
            main_solve_ms: ms,
            ..Measure::default()
        };
        let floor = ratio.and_then(|r| bench::floor_medians(&[(10.0 * r, Some(10.0))]));
        rows.push(bench::row_from(
            scene,
            c,
            &m,
            &[ms],
            floor,
            None,
            Some(&reference),
        ));
    };
    add(diluted, "newton", true, 10.0, 1e-12, Some(13.0));
    add(diluted, "cg f<=1e-6", true, 300.0, 1e-6, None);
    add(diluted, "cg f<=1e-8", true, 500.0, 1e-9, None);
    add(diluted, "fire f<=1e-6", false, 1500.0, 1e-6, None);
    add(diluted, "cg 2e-6 |l|", true, 5.0, 1e-3, None);
    add(complete, "newton", true, 10.0, 1e-12, Some(4.0));
    add(complete, "cg f<=1e-8", true, 300.0, 1e-9, None);
    add(complete, "fire f<=1e-6", true, 100.0, 1e-6, None);
    add(complete, "fire f<=1e-8", false, 150.0, 1e-8, None);
    add(complete, "cg 2e-6 |l|", true, 30.0, 1e-9, None);
    add(pair, "newton", true, 10.0, 1e-12, Some(3.0));
    add(pair, "cg f<=1e-8", true, 50.0, 1e-9, None);
    // Newton's runs on the diluted scene spread over 8-12.5 ms.
    rows[0].time_ms = Some(stats::Spread {
        median: 10.0,
        min: 8.0,
        max: 12.5,
    });
    let fire8 = cases.iter().find(|c| c.label == "fire f<=1e-8").unwrap();
    rows.push(bench::skipped_row(diluted, fire8, "not run: test".into()));
    let mut rep = fake_report(rows);
    let r0 = rep.references[0].clone();
    rep.references = [diluted, complete, pair]
        .iter()
        .map(|s| bench::Reference {
            scene: s.to_string(),
            ..r0.clone()
        })
        .collect();
    rep.scaling_fits = vec![bench::ScaleFit {
        p: 0.8,
        time_vs_dofs: Some(stats::PowerFit {
            exponent: 1.6,
            prefactor: 1.0,
            points: 4,
        }),
        memory_vs_dofs: None,
    }];
    let all = targets::judge(&rep);
    let get = |scene: &str, kind: &str| -> &Target {
        all.iter()
            .find(|t| t.scene == scene && t.kind == kind)
            .unwrap_or_else(|| panic!("{kind} on {scene}"))
    };
    let close = |t: &Target, v: f64| (t.value.unwrap() - v).abs() < 1e-9 * v;
    // Diluted: cg 50x is short of 100x; fire's looser tolerance failed at
    // 150x, a lower bound above the target.
    let t = get(diluted, "speedup_cg");
    assert!(
        close(t, 50.0) && !t.lower_bound && t.met == Some(false),
        "{t:?}"
    );
    // ...judged on Newton's median; over its slowest and fastest runs the
    // ratio spans 40-62.5x.
    let (lo, hi) = t.spread.unwrap();
    assert!(
        (lo - 40.0).abs() < 1e-9 && (hi - 62.5).abs() < 1e-9,
        "{t:?}"
    );
    let t = get(diluted, "speedup_fire");
    assert!(
        close(t, 150.0) && t.lower_bound && t.met == Some(true),
        "{t:?}"
    );
    assert_eq!(t.threshold, 100.0);
    let t = get(diluted, "paper_rule_speed");
    assert!(close(t, 0.5) && t.met == Some(false), "{t:?}");
    let t = get(diluted, "paper_rule_accuracy");
    assert!(
        (t.value.unwrap() / 1e9 - 1.0).abs() < 1e-3 && t.met == Some(true),
        "{t:?}"
    );
    let t = get(diluted, "factor_ratio");
    assert!(t.at_most && close(t, 13.0) && t.met == Some(false), "{t:?}");
    // Complete: 30x meets 20x; fire's failure at 15x bounds nothing.
    let t = get(complete, "speedup_cg");
    assert!(
        close(t, 30.0) && t.threshold == 20.0 && t.met == Some(true),
        "{t:?}"
    );
    let t = get(complete, "speedup_fire");
    assert!(close(t, 15.0) && t.lower_bound && t.met.is_none(), "{t:?}");
    assert_eq!(get(complete, "paper_rule_speed").met, Some(true));
    // The rule's error only 1e3 times newton's: short of 1e4.
    assert_eq!(get(complete, "paper_rule_accuracy").met, Some(false));
    assert_eq!(get(complete, "factor_ratio").met, Some(true));
    // The interaction scene is not asked the speed-ups.
    assert!(!all
        .iter()
        .any(|t| t.scene == pair && t.kind.starts_with("speedup")));
    assert_eq!(get(pair, "factor_ratio").met, Some(true));
    assert_eq!(get("scaling p=0.8", "scaling").met, Some(false));
    // The markdown's summary counts them; the JSON carries them.
    let md = report::markdown(&rep);
    // Open: a bound below the target; the pair's two paper-rule targets
    // have no rule run at all.
    let count = |m: Option<bool>| {
        all.iter()
            .filter(|t| t.met == m && t.value.is_some())
            .count()
    };
    assert_eq!(
        (
            count(None),
            all.iter().filter(|t| t.value.is_none()).count()
        ),
        (1, 2)
    );
    let summary = format!(
        "{} met, {} missed, {} open",
        count(Some(true)),
        count(Some(false)),
        count(None)
    );
    assert!(
        md.contains("the true one may be above it), 2 not measured, of"),
        "{md}"
    );
    assert!(md.contains("## Targets") && md.contains(&summary), "{md}");
    assert!(
        md.contains(
            "| L=64 p=0.8 k=1e-6 | **missed**: 50.000 [40.000, 62.500] | met: > 150 | **missed**: 0.500 [0.400, 0.625] |"
        ),
        "{md}"
    );
    // One run (the complete scene's Newton): nothing to spread over.
    assert!(md.contains("| L=64 p=1 k=1e-2 | met: 30.000 |"), "{md}");
    let dir = tempfile::tempdir().unwrap();
    bench::write(&rep, dir.path()).unwrap();
    let text = std::fs::read_to_string(dir.path().join("bench.json")).unwrap();
    let json: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(json["targets"].as_array().unwrap().len(), all.len());
    let back: Report = serde_json::from_str(&text).unwrap();
    assert_eq!(targets::judge(&back), all);
}

#[test]
fn the_split_is_the_median_runs_own() {
    let run = |wall_ms: f64| bench::Split {
        wall_ms,
        timings: fibernet::solver::Timings {
            factor_ms: wall_ms / 2.0,
            ..Default::default()
        },
    };
    let m = bench::median_split(vec![run(30.0), run(10.0), run(20.0)]).unwrap();
    assert_eq!((m.wall_ms, m.timings.factor_ms), (20.0, 10.0));
    // Of two, the faster (a slow run is the host's, not the solver's).
    assert_eq!(
        bench::median_split(vec![run(30.0), run(10.0)])
            .unwrap()
            .wall_ms,
        10.0
    );
    assert_eq!(bench::median_split(vec![]), None);
}

#[test]
fn iterative_runs_may_last_long_enough_to_show_the_target_ratio() {
    let full = Plan::new(false, None);
    let b = |ms| bench::ratio_budget(full.budget_s, ms, &full);
    // 150x newton's 0.3 s, within the minute.
    assert!((b(Some(300.0)) - 45.0).abs() < 1e-9);
    // Never below the plain budget...
    assert_eq!(b(Some(100.0)), full.budget_s);
    // ...nor stretched where even a minute cannot show the ratio, or
    // without a converged newton time.
    assert_eq!(b(Some(600.0)), full.budget_s);
    assert_eq!(b(None), full.budget_s);
    // The quick plan never extends.
    let quick = Plan::new(true, None);
    for ms in [1.0, 10.0, 100.0, 1000.0] {
        assert_eq!(
            bench::ratio_budget(quick.budget_s, Some(ms), &quick),
            quick.budget_s
        );
    }
}

#[test]
fn newton_on_a_standard_scene_is_repeated_up_to_a_longer_first_run() {
    let full = Plan::new(false, None);
    // Newton's median is every target ratio's numerator: a 2.2 s first run
    // on a standard scene is repeated, one of cg, of a hard case's newton
    // or of a report's plan from before the rule is not.
    let repeated =
        |p: &Plan, family: &str, standard: bool| 2_200.0 < p.repeat_below(family, standard);
    assert!(repeated(&full, "newton", true));
    assert!(!repeated(&full, "newton", false));
    assert!(!repeated(&full, "cg", true));
    let old = Plan {
        newton_repeat_below_ms: 0.0,
        ..full.clone()
    };
    assert!(!repeated(&old, "newton", true));
    assert_eq!(old.repeat_below("newton", true), full.repeat_below_ms);
}

#[test]
fn cheap_scaling_points_are_timed_again_up_to_the_bounds() {
    use bench::{wants_run, SCALING_MAX_RUNS as MAX, SCALING_RUNS_WITHIN_MS as WITHIN};
    // L = 32: 40 ms a run, the full nine.
    let mut times = vec![40.0; 3];
    while wants_run(&times, WITHIN, MAX) {
        times.push(40.0);
    }
    assert_eq!(times.len(), MAX);
    // L = 128 p = 0.8: three runs already add up to more than the bound.
    assert!(!wants_run(&[1700.0, 1690.0, 1720.0], WITHIN, MAX));
    // Under the bound, one more; at the count, none.
    assert!(wants_run(&[1000.0, 900.0], WITHIN, MAX));
    assert!(!wants_run(&[1.0; 9], WITHIN, 9));
    // The quick plan's bounds add none.
    let quick = bench::Plan::new(true, None);
    assert!(!wants_run(
        &[1.0],
        quick.scaling_runs_within_ms,
        quick.scaling_max_runs
    ));
    let full = bench::Plan::new(false, None);
    assert_eq!(
        (full.scaling_runs_within_ms, full.scaling_max_runs),
        (WITHIN, MAX)
    );
}

#[test]
fn the_factorisation_ratio_is_the_median_of_each_runs_own() {
    // Each run's solve over the factorisation timed after it: a slow first
    // run (the host was busy for both) does not set the row's ratio.
    let runs = [
        (600.0, Some(20.0)),
        (400.0, Some(10.0)),
        (380.0, Some(10.0)),
    ];
    let f = bench::floor_medians(&runs).unwrap();
    assert_eq!((f.ratio, f.exact_ms), (38.0, 10.0));
    // Runs without a factorisation time are left out; none: no medians.
    let f = bench::floor_medians(&[(100.0, None), (90.0, Some(3.0))]).unwrap();
    assert_eq!((f.ratio, f.exact_ms), (30.0, 3.0));
    assert_eq!(bench::floor_medians(&[(100.0, None)]), None);
    assert_eq!(bench::floor_medians(&[]), None);
    // Budgets in reasons: to 0.1 s, no float noise.
    assert_eq!(bench::seconds(15.0), "15");
    assert_eq!(bench::seconds(33.30599423999999), "33.3");
}

#[test]
fn svg_has_one_path_per_series() {
    let rows = fake_rows();
    let series = report::series(&rows);
    // The failing family (index 4) has no converged point... unless others
    // share its family; count from the data.
    let svg = report::svg(&rows);
    assert!(svg.starts_with("<svg"));
    assert!(svg.trim_end().ends_with("</svg>"));
    assert_eq!(svg.matches("<path").count(), series.len());
    assert!(series.len() >= 5, "{}", series.len());
    for (fam, pts) in &series {
        assert!(svg.contains(&format!("data-series=\"{}\"", fam)));
        assert!(pts.iter().all(|p| p.2 > 0.0 && p.3 > 0.0));
    }
    // No data: still a well-formed, empty plot.
    let empty = report::svg(&[]);
    assert!(empty.starts_with("<svg") && !empty.contains("<path"));
}

/// Newton is benched at each of the plan's tolerances looser than its
/// default, plotted in its own series as one curve per scene, and the
/// targets stay judged on its default row.
#[test]
fn newton_runs_at_each_looser_tolerance_in_its_own_series() {
    let cases = bench::solver_cases(&[1e-6, 1e-8, 1e-10], true);
    let loose: Vec<_> = cases
        .iter()
        .filter(|c| c.family == bench::NEWTON_FORCE_TOL)
        .collect();
    let labels: Vec<&str> = loose.iter().map(|c| c.label.as_str()).collect();
    assert_eq!(labels, ["newton f<=1e-6", "newton f<=1e-8"]);
    for c in &loose {
        assert_eq!(c.solver["method"], "newton");
        assert_eq!(c.solver["force_tol"], json!(c.force_tol.unwrap()));
    }
    // The default row is still the one `newton` row.
    assert_eq!(cases.iter().filter(|c| c.label == "newton").count(), 1);

    let rows = fake_rows();
    let series = report::series(&rows);
    assert!(series.iter().all(|(f, _)| f != bench::NEWTON_FORCE_TOL));
    let (_, newton) = series.iter().find(|(f, _)| f == "newton").unwrap();
    // Scenes A and B, each at 1e-10 (the default row), 1e-6 and 1e-8.
    assert_eq!(newton.len(), 6, "{newton:?}");
    let on_a: Vec<_> = newton.iter().filter(|p| p.0 == "A").collect();
    let tols: Vec<f64> = on_a.iter().map(|p| p.1.unwrap()).collect();
    assert_eq!(tols, [1e-10, 1e-6, 1e-8]);
    // Its path joins each scene's three points: one move, two lines (each
    // point's cross is two moves of one line each).
    let svg = report::svg(&rows);
    let path = svg
        .lines()
        .find(|l| l.contains("data-series=\"newton\""))
        .unwrap();
    let d = path.split(" d=\"").nth(1).unwrap();
    let joined = d.split('M').filter(|seg| seg.matches('L').count() == 2);
    assert_eq!(joined.count(), 2, "{d}");

    // A faster looser row changes no verdict: the targets are newton's.
    use fibernet::bench::targets;
    let all = targets::judge(&fake_report(rows.clone()));
    let mut faster = rows;
    for r in faster
        .iter_mut()
        .filter(|r| r.family == bench::NEWTON_FORCE_TOL)
    {
        r.time_ms = stats::spread(&[0.001]);
        r.factor_ratio = Some(0.001);
    }
    assert_eq!(targets::judge(&fake_report(faster)), all);
}

/// The bench runs cg and fire under their own default iteration caps, as
/// a user gets them (the wall budget bounds each run).
#[test]
fn cg_and_fire_run_under_their_own_default_iteration_caps() {
    let cases = bench::solver_cases(&[1e-6], true);
    let mut seen = 0;
    for c in cases.iter().chain(&bench::hard_solvers()) {
        let m = c.solver["method"].as_str().unwrap();
        if m == "cg" || m == "fire" {
            let spec: fibernet::spec::SolverSpec =
                serde_json::from_value(json!({ "method": m })).unwrap();
            let default = spec.resolved().max_iterations;
            assert_eq!(c.solver["max_iterations"], json!(default), "{}", c.label);
            seen += 1;
        }
    }
    assert!(seen >= 6, "{seen} cg/fire cases");
}

#[test]
fn bench_budgets_must_be_positive_seconds() {
    for flag in ["--budget", "--long-budget"] {
        for bad in ["0", "-1", "nan", "soon"] {
            let out = std::process::Command::new(env!("CARGO_BIN_EXE_fibernet"))
                .args(["bench", "--quick", flag, bad])
                .output()
                .unwrap();
            assert_eq!(out.status.code(), Some(2), "{flag} {bad}");
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(err.contains(flag), "{flag} {bad}: {err}");
        }
    }
}

#[test]
fn quick_bench_writes_its_three_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("b");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_fibernet"))
        .args([
            "bench",
            "--quick",
            "--budget",
            "3",
            "--long-budget",
            "2.5",
            "--out",
        ])
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let json: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("bench.json")).unwrap()).unwrap();
    // --budget overrides the quick plan's 2 s and is recorded.
    assert_eq!(json["plan"]["budget_s"], json!(3.0));
    // So does --long-budget (below the budget here: no run is extended).
    assert_eq!(json["plan"]["long_budget_s"], json!(2.5));
    let rows = json["rows"].as_array().unwrap();
    assert!(!rows.is_empty());
    assert!(!json["hard"].as_array().unwrap().is_empty());
    assert!(!json["seeds"].as_array().unwrap().is_empty());
    assert!(!json["scaling"].as_array().unwrap().is_empty());
    // The host's speed was taken at the start and after every standard
    // scene, both sections and every scaling point; both calibration jobs
    // ran (a FIRE run that stopped short of its iterations records null).
    let cal = json["calibration"].as_array().unwrap();
    let mut scenes: Vec<&str> = Vec::new();
    for r in rows {
        let s = r["scene"].as_str().unwrap();
        if !scenes.contains(&s) {
            scenes.push(s);
        }
    }
    let points = json["scaling"].as_array().unwrap().len();
    assert_eq!(cal.len(), 1 + scenes.len() + 2 + points);
    assert_eq!(cal[0]["after"], json!("start"));
    assert_eq!(cal[1]["after"], json!(scenes[0]));
    assert_eq!(cal[scenes.len() + 1]["after"], json!("hard cases"));
    for c in cal {
        assert!(c["newton_ms"].as_f64().unwrap_or(0.0) > 0.0, "{c}");
        assert!(c["fire_ms"].as_f64().unwrap_or(0.0) > 0.0, "{c}");
    }
    // Newton on a standard scene ran as often again after the scene's cg
    // and fire runs; every other row at most the plan's repeats.
    let repeats = json["plan"]["repeats"].as_u64().unwrap();
    for r in rows.iter().filter(|r| r["ran"] == json!(true)) {
        let n = r["repeats"].as_u64().unwrap();
        if r["solver"] == json!("newton") && r["converged"] == json!(true) {
            assert_eq!(n, 2 * repeats, "{}", r["scene"]);
        } else {
            assert!(n <= repeats, "{} {}", r["scene"], r["solver"]);
        }
    }
    // Every converged scaling point was timed the plan's repeats (all are
    // far below the threshold in the quick plan).
    for s in json["scaling"].as_array().unwrap() {
        if s["converged"] == json!(true) {
            assert_eq!(s["runs"].as_u64().unwrap(), repeats, "{s}");
        }
    }
    // Every row ran in a child that reported its own peak memory.
    assert!(rows
        .iter()
        .filter(|r| r["ran"] == json!(true))
        .all(|r| r["peak_rss_mb"].as_f64().unwrap_or(0.0) > 0.0));
    let md = std::fs::read_to_string(out.join("bench.md")).unwrap();
    assert!(md.starts_with("# fibernet bench"));
    let svg = std::fs::read_to_string(out.join("time_vs_error.svg")).unwrap();
    assert!(svg.starts_with("<svg"));
    let mut families: Vec<&str> = Vec::new();
    for r in rows {
        let plotted = r["converged"] == json!(true)
            && r["errors"]["rel_energy"].is_f64()
            && r["time_ms"]["median"].as_f64().unwrap_or(0.0) > 0.0;
        // Newton's looser tolerances are drawn in its series.
        let f = match r["family"].as_str().unwrap() {
            bench::NEWTON_FORCE_TOL => "newton",
            f => f,
        };
        if plotted && !families.contains(&f) {
            families.push(f);
        }
    }
    assert!(!families.is_empty());
    assert_eq!(svg.matches("<path").count(), families.len());
    // Re-rendering from the JSON gives the same tables.
    let again = dir.path().join("r");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_fibernet"))
        .args(["bench", "--render"])
        .arg(out.join("bench.json"))
        .arg("--out")
        .arg(&again)
        .status()
        .unwrap();
    assert!(status.success());
    assert_eq!(std::fs::read_to_string(again.join("bench.md")).unwrap(), md);
}
