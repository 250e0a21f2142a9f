//! Physics-core checks through the public scene API: invariance, symmetry,
//! the linear limit, solver agreement, and the hard cases.

mod common;

use fibernet::observer::{Flow, NoObserver, Progress};
use fibernet::scene::{self, Outcome};
use fibernet::spec::{self, SceneSpec};
use serde_json::json;

fn spec_of(v: serde_json::Value) -> SceneSpec {
    spec::from_value(v).expect("valid spec")
}

fn run(v: serde_json::Value) -> Outcome {
    scene::run(&spec_of(v), &mut NoObserver)
}

fn node(l: usize, i: usize, j: usize) -> usize {
    j * l + i
}

/// The default dipole (4 columns long) at the centre of an `l x l`
/// network, as a spec's `dipoles`.
fn centre_dipole(l: usize) -> serde_json::Value {
    json!([{"nodes": [node(l, l / 2, l / 2), node(l, l / 2 + 4, l / 2)]}])
}

#[track_caller]
fn assert_rel(a: f64, b: f64, tol: f64, what: &str) {
    let rel = (a - b).abs() / a.abs().max(b.abs()).max(1e-300);
    assert!(
        rel <= tol,
        "{what}: {a} vs {b} (relative {rel:.3e} > {tol:.1e})"
    );
}

#[test]
fn default_scene_converges_to_a_minimum() {
    let out = run(json!({
        "network": {"size": 32},
        "dipoles": [{"nodes": [node(32, 14, 16), node(32, 18, 16)]}]
    }));
    let s = &out.result.solver;
    assert!(s.converged, "{:?}", s.reason);
    assert!(s.max_force <= 1e-10);
    assert_eq!(s.steps.len(), 10);
    assert_eq!(s.hessian.as_ref().map(|h| h.positive_definite), Some(true));
    // A contractile dipole shortens and stores positive elastic energy.
    let d = &out.result.dipoles[0];
    assert!(d.length < d.rest_length);
    let e = &out.result.energy;
    assert!(e.elastic > 0.0 && e.stretch > 0.0 && e.bend >= 0.0);
    assert_rel(e.dipole, 0.4 * d.length, 1e-12, "E_d = f |l|");
    assert_rel(e.total, e.elastic + e.dipole, 1e-14, "E_total");
    // Energies grow along the loading path.
    for w in s.steps.windows(2) {
        assert!(w[1].energy.elastic > w[0].energy.elastic);
    }
}

#[test]
fn translating_the_dipole_by_a_lattice_vector_changes_no_energy() {
    let l = 24;
    let base = |i: usize, j: usize| {
        run(json!({
            "network": {"size": l, "kappa_tilde": 1e-2},
            "dipoles": [{"nodes": [node(l, i, j), node(l, i + 4, j)], "force": 0.3}],
            "loading": {"steps": 3},
            // Energies other than the total are first order in the residual.
            "solver": {"force_tol": 1e-13}
        }))
    };
    let a = base(3, 5);
    // Odd and even row shifts, across the periodic boundary too.
    for (i, j) in [(10, 6), (7, 11), (18, 22), (0, 0)] {
        let b = base(i, j);
        for (x, y, name) in [
            (a.result.energy.stretch, b.result.energy.stretch, "stretch"),
            (a.result.energy.bend, b.result.energy.bend, "bend"),
            (a.result.energy.dipole, b.result.energy.dipole, "dipole"),
            (a.result.energy.total, b.result.energy.total, "total"),
        ] {
            assert_rel(x, y, 1e-12, name);
        }
    }
}

#[test]
fn strain_field_is_mirror_symmetric_about_the_dipole_axes() {
    let l = 24;
    let (ci, cj) = (12, 12);
    let out = run(json!({
        "network": {"size": l, "kappa_tilde": 1e-4},
        "dipoles": [{"nodes": [node(l, ci - 2, cj), node(l, ci + 2, cj)]}]
    }));
    let lat = fibernet::lattice::Lattice::new(l);
    let c = lat.position(node(l, ci, cj));
    let mut eps = std::collections::HashMap::new();
    for (b, e) in out.strains.bonds.iter().zip(&out.strains.eps) {
        eps.insert((b[0].min(b[1]), b[0].max(b[1])), *e);
    }
    let mirror = |n: usize, axis: usize| {
        let p = lat.position(n);
        let q = if axis == 0 {
            [p[0], 2.0 * c[1] - p[1]]
        } else {
            [2.0 * c[0] - p[0], p[1]]
        };
        let m = lat.nearest_node(q);
        let d = lat.wrap([lat.position(m)[0] - q[0], lat.position(m)[1] - q[1]]);
        assert!(
            d[0].abs() < 1e-9 && d[1].abs() < 1e-9,
            "mirror is a lattice map"
        );
        m
    };
    for axis in 0..2 {
        let mut worst: f64 = 0.0;
        for (&(a, b), &e) in &eps {
            let (ma, mb) = (mirror(a, axis), mirror(b, axis));
            let me = eps[&(ma.min(mb), ma.max(mb))];
            worst = worst.max((e - me).abs());
        }
        assert!(worst < 1e-9, "axis {axis}: strain asymmetry {worst:.3e}");
    }
}

#[test]
fn linear_limit_matches_one_linear_solve() {
    let l = 24;
    let scene = |f: f64, method: &str| {
        run(json!({
            "network": {"size": l, "p": 0.85, "seed": 4, "kappa_tilde": 1e-3},
            "dipoles": [{"nodes": [node(l, 10, 12), node(l, 14, 12)], "force": f}],
            "loading": {"steps": 1},
            "solver": {"method": method}
        }))
    };
    let lin = scene(1.0, "linear");
    assert!(
        lin.result.solver.converged,
        "{:?}",
        lin.result.solver.reason
    );
    // 1/2 F.K+F at unit force.
    let half_fkf = lin.result.energy.elastic;
    assert!(half_fkf > 0.0);
    let mut ratios = vec![];
    for f in [1e-4, 1e-3, 1e-2] {
        let nl = scene(f, "newton");
        assert!(nl.result.solver.converged);
        ratios.push(nl.result.energy.elastic / (f * f));
    }
    for r in &ratios {
        assert_rel(*r, ratios[0], 1e-3, "E_el / f^2 constant");
        assert_rel(*r, half_fkf, 1e-3, "E_el / f^2 = F.K+F / 2");
    }
    // And the smallest force is linear to far better than 1e-3.
    assert_rel(ratios[0], half_fkf, 1e-5, "f = 1e-4");
}

#[test]
fn newton_and_cg_agree_at_tight_tolerance() {
    for p in [1.0, 0.8] {
        let scene = |method: &str, tol: f64| {
            run(json!({
                "network": {"size": 16, "p": p, "seed": 2, "kappa_tilde": 1e-2},
                "dipoles": [{"nodes": [node(16, 6, 8), node(16, 10, 8)]}],
                "loading": {"steps": 2},
                "solver": {"method": method, "force_tol": tol}
            }))
        };
        let n = scene("newton", 1e-11);
        // The elastic energy alone is first order in the residual (only the
        // total is stationary), so the comparison needs a tight residual.
        let c = scene("cg", 1e-11);
        let f = scene("fire", 1e-11);
        for o in [&n, &c, &f] {
            assert!(o.result.solver.converged, "{:?}", o.result.solver.reason);
        }
        assert_rel(
            n.result.energy.elastic,
            c.result.energy.elastic,
            1e-8,
            "newton vs cg",
        );
        assert_rel(
            n.result.energy.elastic,
            f.result.energy.elastic,
            1e-8,
            "newton vs fire",
        );
    }
}

#[test]
fn paper_cg_rule_stops_early_with_visible_error() {
    let scene = |solver: serde_json::Value| {
        run(json!({
            "network": {"size": 24, "kappa_tilde": 1e-6},
            "dipoles": [{"nodes": [node(24, 10, 12), node(24, 14, 12)]}],
            "solver": solver
        }))
    };
    let paper = scene(json!({"method": "cg"}));
    let exact = scene(json!({"method": "newton"}));
    let s = &paper.result.solver;
    assert!(s.converged);
    assert_eq!(s.settings.energy_tol, Some(2e-6));
    // The energy rule leaves a residual far above Newton's.
    assert!(s.max_force > 1e3 * exact.result.solver.max_force);
    let err = (paper.result.energy.elastic - exact.result.energy.elastic).abs()
        / exact.result.energy.elastic;
    assert!(err > 1e-9 && err < 0.5, "paper-rule error {err:.3e}");
}

/// Watches a Newton solve: energy must not rise within a load step.
struct Monotone {
    last: (usize, usize, f64),
    worst_rise: f64,
}

impl fibernet::observer::Observer for Monotone {
    fn progress(&mut self, p: &Progress) -> Flow {
        if p.energy.is_finite() {
            let key = (p.solve, p.step);
            if (self.last.0, self.last.1) == key && self.last.2.is_finite() {
                let rise = (p.energy - self.last.2) / self.last.2.abs().max(1e-300);
                self.worst_rise = self.worst_rise.max(rise);
            }
            self.last = (key.0, key.1, p.energy);
        }
        Flow::Continue
    }
}

/// Runs a hard case; asserts it ends cleanly (converged to tolerance, or a
/// reason), with finite output and monotone Newton descent.
fn hard(v: serde_json::Value) -> Outcome {
    let spec = spec_of(v);
    let mut obs = Monotone {
        last: (usize::MAX, 0, f64::NAN),
        worst_rise: 0.0,
    };
    let out = scene::run(&spec, &mut obs);
    let r = &out.result;
    let mut numbers = vec![
        r.energy.stretch,
        r.energy.bend,
        r.energy.dipole,
        r.energy.total,
    ];
    numbers.extend([r.solver.max_force, r.solver.rms_force]);
    for s in &r.solver.steps {
        numbers.extend([s.energy.total, s.energy.elastic, s.max_force, s.rms_force]);
    }
    numbers.extend(r.dipoles.iter().map(|d| d.length));
    assert!(
        numbers.iter().all(|x| x.is_finite()),
        "non-finite output: {numbers:?}"
    );
    assert!(out.displacement.iter().all(|x| x.is_finite()));
    if spec.solver.method == fibernet::spec::Method::Newton {
        assert!(
            obs.worst_rise <= 1e-12,
            "energy rose by {:.3e}",
            obs.worst_rise
        );
    }
    if r.solver.converged {
        assert!(r.solver.max_force <= spec.solver.resolved().force_tol.unwrap_or(1.0));
        assert!(r.solver.reason.is_none());
    } else {
        let reason = r.solver.reason.as_deref().unwrap_or("");
        assert!(!reason.is_empty());
        // A stall or a Newton step out of iterations says where the
        // residual sits (the user's first question).
        let newton = spec.solver.method == fibernet::spec::Method::Newton;
        if reason.starts_with("load step")
            && (reason.contains("stalled at residual")
                || (newton && reason.contains("iteration limit")))
        {
            let node: usize = reason
                .split("largest at node ")
                .nth(1)
                .and_then(|rest| rest.split(' ').next())
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("stall names no node: {reason}"));
            assert!(node < r.network.nodes, "{reason}");
        }
    }
    out
}

/// The solve converged, and its final Hessian was checked and is positive
/// semidefinite: a minimum, not a saddle.
#[track_caller]
fn assert_at_minimum(s: &fibernet::solver::SolveReport, what: &str) {
    assert!(s.converged, "{what} {:?}", s.reason);
    assert!(
        s.hessian.as_ref().is_some_and(|h| h.positive_semidefinite),
        "{what} {:?}",
        s.hessian
    );
}

#[test]
fn hard_cases_diluted_bending_dominated_and_floppy() {
    let l = 32;
    let mut converged = 0;
    for p in [0.67, 0.6, 0.48, 0.44, 0.35] {
        for kt in [1e-6, 1e-2, 0.0] {
            let out = hard(json!({
                "network": {"size": l, "p": p, "seed": 1, "kappa_tilde": kt},
                "dipoles": [{"nodes": [node(l, 14, 16), node(l, 18, 16)]}]
            }));
            converged += out.result.solver.converged as usize;
        }
    }
    // The protected rigid strip always resists. 13 converged once slow
    // creeping was no longer a stall and saddles were left (11 before);
    // the two left, p = 0.67 kappa 0 and p = 0.44 kappa 1e-6, ran out of
    // Newton's old 200 iterations per load step while still converging.
    // With 1000 all do.
    assert_eq!(converged, 15, "only {converged} of 15 converged");
}

#[test]
fn slow_creep_near_rigidity_runs_on_instead_of_stalling() {
    // Near rigidity at small bending a floppy linkage moves to its minimum
    // over tens of Newton iterations in a load step, in which the residual
    // wanders while the energy falls steadily. A residual-only stall rule
    // (no halving in 40 iterations) would cut such a step; it converges.
    // (p = 0.67 seed 3 stalled at 63 iterations under that rule. Since
    // patches are solved alone, p = 0.67 seed 2 takes 25 at most; at
    // p = 0.44 seed 1, load step 1 took 84, 50 of them in a row without
    // halving the residual, measured at `e0d7823`. Since floppy steps
    // follow their arcs under small shifts too, seed 1's longest step takes
    // 35 and seed 2's, used here, 133.)
    let l = 32;
    let scene = |solver: serde_json::Value| {
        hard(json!({
            "network": {"size": l, "p": 0.44, "seed": 2, "kappa_tilde": 1e-6},
            "dipoles": centre_dipole(l),
            "solver": solver
        }))
    };
    let out = scene(json!({}));
    let s = &out.result.solver;
    assert_at_minimum(s, "");
    // The longest load step went on past the old cut-off.
    let longest = s.steps.iter().map(|st| st.iterations).max().unwrap();
    assert!(longest > 40, "longest step {longest}");
    // Out of iterations, the reason says so, where, and what to change.
    let out = scene(json!({"max_iterations": longest - 1}));
    let reason = out.result.solver.reason.as_deref().unwrap_or("");
    assert!(!out.result.solver.converged);
    assert!(
        reason.contains(&format!("iteration limit {} reached", longest - 1))
            && reason.contains("solver.max_iterations"),
        "{reason}"
    );
}

#[test]
fn floppy_steps_follow_their_arcs_under_a_small_shift() {
    // Near rigidity at strong bending, Newton's factor is often of H plus a
    // small shift (H was indefinite a few iterations before). A long step
    // along a floppy linkage then stretches its members unless it follows
    // their arcs (the geodesic acceleration, solved with that factor); cut
    // to 1/64 by the line search instead, a load step creeps. Measured at
    // L = 32 p = 0.44 seed 3, kappa_tilde 1e-2: 268 iterations with the
    // acceleration under unshifted factors only, 142 with it under shifts
    // up to 0.01 kappa (124 up to 0.1 kappa), the same energy to 13
    // digits.
    let l = 32;
    let out = hard(json!({
        "network": {"size": l, "p": 0.44, "seed": 3, "kappa_tilde": 1e-2},
        "dipoles": centre_dipole(l)
    }));
    let s = &out.result.solver;
    assert_at_minimum(s, "");
    assert!(s.iterations <= 180, "{} iterations", s.iterations);
}

#[test]
fn near_rigidity_newton_solves_the_patches_it_fails_on_alone() {
    // L = 32 p = 0.67 seed 2 at kappa_tilde 1e-6: buckling leaves spots
    // whose forces Newton's quadratic model misses, and the solver minimises
    // over the patches around them alone (`patch_steps`). Measured: 74
    // iterations, at most 27 per load step, 2 of them damped (76 and 25
    // before damping, at `e0d7823`); without patches (at `c46c4c6`), 150,
    // and 46 in the first load step.
    let l = 32;
    let out = hard(json!({
        "network": {"size": l, "p": 0.67, "seed": 2, "kappa_tilde": 1e-6},
        "dipoles": centre_dipole(l)
    }));
    let s = &out.result.solver;
    assert_at_minimum(s, "");
    assert!(s.patch_steps > 0 && s.timings.patch_ms > 0.0);
    // The total is the load steps' sum (as for iterations).
    let per_step: usize = s.steps.iter().map(|st| st.patch_steps).sum();
    assert_eq!(s.patch_steps, per_step);
    assert_eq!(
        s.iterations,
        s.steps.iter().map(|st| st.iterations).sum::<usize>()
    );
    let longest = s.steps.iter().map(|st| st.iterations).max().unwrap();
    assert!(longest <= 30, "longest load step {longest}");
    // Where Newton's model holds (the full lattice, quadratic convergence
    // in every load step) no patch is solved: no work no result needs.
    let out = hard(json!({
        "network": {"size": l, "kappa_tilde": 1e-6},
        "dipoles": centre_dipole(l)
    }));
    let s = &out.result.solver;
    assert!(s.converged, "{:?}", s.reason);
    assert_eq!((s.patch_steps, s.timings.patch_ms), (0, 0.0));
}

#[test]
fn near_rigidity_newton_damps_the_steps_that_creep() {
    // L = 32 p = 0.44 seed 3 at kappa_tilde 1e-6: in load step 1 the
    // `L|D|L^T` steps along barely stable floppy modes are cut by the line
    // search to a few percent, again and again. Without damped steps (at
    // `68167bc`) the step ran out of its 200 iterations at residual
    // 9.1e-9; with them the solve converges (measured: 397 iterations, 41
    // of them damped, in every load step).
    let l = 32;
    let out = hard(json!({
        "network": {"size": l, "p": 0.44, "seed": 3, "kappa_tilde": 1e-6},
        "dipoles": centre_dipole(l)
    }));
    let s = &out.result.solver;
    assert_at_minimum(s, "");
    assert!(s.max_force <= 1e-10);
    assert!(s.damped_steps > 0);
    // Each damped step is one Newton iteration of its load step.
    let per_step: usize = s.steps.iter().map(|st| st.damped_steps).sum();
    assert_eq!(s.damped_steps, per_step);
    assert!(s.steps.iter().all(|st| st.damped_steps <= st.iterations));
    // Where Newton's steps are not cut (the full lattice, and diluted but
    // far from rigidity) none is damped: no work no result needs.
    for p in [1.0, 0.8] {
        let out = hard(json!({
            "network": {"size": l, "p": p, "seed": 1, "kappa_tilde": 1e-6},
            "dipoles": centre_dipole(l)
        }));
        let s = &out.result.solver;
        assert!(s.converged, "p {p}: {:?}", s.reason);
        assert_eq!(s.damped_steps, 0, "p {p}");
    }
}

/// A straight fibre segment along row 8 of an L = 16 lattice, compressed by
/// a dipole of force 0.01 on its ends, nodes (6, 8) and (`end`, 8): every
/// node between them keeps only its two bonds along the row, so the network
/// stays mirror-symmetric about the fibre. Solved in `steps` load steps.
fn compressed_segment(end: usize, kt: f64, steps: usize, check: bool) -> Outcome {
    let l = 16;
    let cut: Vec<[usize; 2]> = (7..end)
        .flat_map(|c| {
            let m = node(l, c, 8);
            [(c, 9), (c - 1, 9), (c - 1, 7), (c, 7)].map(|(x, y)| [m, node(l, x, y)])
        })
        .collect();
    hard(json!({
        "network": {"size": l, "kappa_tilde": kt, "removed_bonds": cut},
        "dipoles": [{"nodes": [node(l, 6, 8), node(l, end, 8)], "force": 0.01}],
        "loading": {"steps": steps},
        "solver": {"check_minimum": check}
    }))
}

#[test]
fn a_saddle_at_the_final_load_is_left_for_a_minimum() {
    // A segment through two 2-coordinated nodes a, b: the symmetric path
    // ends on the straight state. With bending between about 0.4 and 1
    // times the segment's compression, each node alone is stable sideways
    // (its own block of H is definite, so no node relaxation) but the two
    // moving to one side together are not: a saddle, which the final check
    // finds and Newton leaves along negative curvature for the buckled
    // minimum. kappa_tilde 1.5e-3 factors the sparsified Hessian, 2e-3 the
    // exact one.
    let (a, b) = (node(16, 7, 8), node(16, 8, 8));
    for kt in [1.5e-3, 2e-3] {
        let straight = compressed_segment(9, kt, 1, false);
        let one = compressed_segment(9, kt, 1, true);
        let ten = compressed_segment(9, kt, 10, true);
        for out in [&one, &ten] {
            let s = &out.result.solver;
            assert!(s.converged, "kappa {kt}: {:?}", s.reason);
            assert!(s.hessian.as_ref().is_some_and(|h| h.positive_definite));
            // The re-solve after leaving the saddle counts once, in the
            // last load step's entry.
            let steps: usize = s.steps.iter().map(|st| st.iterations).sum();
            let patches: usize = s.steps.iter().map(|st| st.patch_steps).sum();
            assert_eq!((s.iterations, s.patch_steps), (steps, patches));
            // Buckled: both nodes left the fibre's line, to the same side.
            let (ya, yb) = (out.displacement[2 * a + 1], out.displacement[2 * b + 1]);
            assert!(ya.abs() > 1e-2 && ya * yb > 0.0, "kappa {kt}: {ya} {yb}");
        }
        // Unchecked, the solve stops on the straight saddle.
        assert!(straight.displacement[2 * a + 1].abs() < 1e-8);
        assert!(straight.displacement[2 * b + 1].abs() < 1e-8);
        let (e_saddle, e_min) = (straight.result.energy.total, one.result.energy.total);
        assert!(e_min < e_saddle - 1e-8, "kappa {kt}: {e_min} vs {e_saddle}");
        // One minimum (up to its mirror image), whichever load path.
        assert_rel(
            ten.result.energy.total,
            e_min,
            1e-9,
            "ten steps against one",
        );
    }
}

#[test]
fn a_loose_tolerance_that_ends_near_a_saddle_is_solved_on_to_the_minimum() {
    // Near rigidity a state within a loose force_tol need not be near an
    // equilibrium along the softest modes, and its Hessian is indefinite:
    // L = 32 p = 0.48 seed 2 kappa_tilde 1e-2 at force_tol 1e-6 ended "on
    // a saddle" (residual 6e-8, total energy 1.1e-12 above the minimum's),
    // as 17 of 56 solves did (28 scenes at L = 32: p = 0.44-0.55, seeds
    // 1-8, kappa_tilde 1e-6 and 1e-2; force_tol 1e-6 and 1e-7). The last
    // load is now solved on to 1e-10 and certified, at the minimum the
    // default tolerance finds. Since the load path's linkages are left out
    // of the solve, that scene no longer ends on a saddle; p = 0.44 seed 1
    // does at both tolerances.
    let l = 32;
    let scene = |tol: f64| {
        hard(json!({
            "network": {"size": l, "p": 0.44, "seed": 1, "kappa_tilde": 1e-2},
            "dipoles": centre_dipole(l),
            "solver": {"force_tol": tol}
        }))
    };
    let tight = scene(1e-10);
    assert!(tight.result.solver.converged);
    for tol in [1e-6, 1e-7] {
        let loose = scene(tol);
        let s = &loose.result.solver;
        assert_at_minimum(s, &format!("force_tol {tol}"));
        assert!(s.max_force <= 1e-10, "force_tol {tol}: {}", s.max_force);
        // The total energy, being minimised, is second order in the
        // residual (the elastic part is not: at a residual of 1e-10 it
        // moved by 2e-12 of itself); the saddle lay 7.6e-13 of it above.
        assert_rel(
            loose.result.energy.total,
            tight.result.energy.total,
            1e-13,
            "loose against default tolerance",
        );
    }
}

#[test]
fn complete_lattice_minimum_is_certified_without_bending() {
    // On a complete lattice stretching alone holds the network, so the
    // final check proves H positive definite with one factorisation of a
    // bound without bending, on the sparsified pattern, at every bending
    // stiffness: the same factor size as at kappa_tilde 1e-6 (where the
    // solve factors that pattern itself), no exact analysis. The bound
    // that keeps the bending but moves each dropped end-to-end block onto
    // the diagonals failed from kappa_tilde ~1e-3 on, and the exact
    // Hessian (three times the fill) was factored after it.
    let l = 32;
    let nnz = |kt: f64| {
        let out = run(json!({
            "network": {"size": l, "kappa_tilde": kt},
            "dipoles": centre_dipole(l)
        }));
        let s = out.result.solver;
        assert!(s.converged, "kappa_tilde {kt}: {:?}", s.reason);
        assert!(
            s.hessian.is_some_and(|h| h.positive_definite),
            "kappa_tilde {kt}"
        );
        assert_eq!(s.factorizations, 1, "kappa_tilde {kt}");
        let sys = s.system.expect("a factor");
        (sys.factor_nnz, sys.hessian_nnz)
    };
    let soft = nnz(1e-6);
    for kt in [1e-3, 1e-2, 0.1] {
        assert_eq!(nnz(kt), soft, "kappa_tilde {kt}");
    }
}

#[test]
fn a_node_that_buckles_alone_leaves_the_line_without_the_check() {
    // A segment through one 2-coordinated node: the symmetric path leads
    // onto the straight saddle, but the node's own block of H is indefinite
    // there, so node relaxation moves it off the line even with the final
    // check off, to the minimum the check certifies.
    let m = node(16, 7, 8);
    for kt in [0.0, 1e-4] {
        let unchecked = compressed_segment(8, kt, 1, false);
        let checked = compressed_segment(8, kt, 1, true);
        let ten = compressed_segment(8, kt, 10, true);
        for out in [&unchecked, &checked, &ten] {
            let s = &out.result.solver;
            assert!(s.converged, "kappa {kt}: {:?}", s.reason);
            let uy = out.displacement[2 * m + 1];
            assert!(uy.abs() > 1e-2, "kappa {kt}: u_y = {uy}");
        }
        for out in [&checked, &ten] {
            let h = out.result.solver.hessian.as_ref();
            assert!(h.is_some_and(|h| h.positive_definite), "kappa {kt}");
        }
        let e = checked.result.energy.total;
        assert_rel(unchecked.result.energy.total, e, 1e-9, "unchecked");
        assert_rel(ten.result.energy.total, e, 1e-9, "ten steps against one");
    }
}

#[test]
fn unprotected_floppy_network_reports_collapse_or_failure() {
    let l = 32;
    let mut failures = 0;
    for seed in 1..=4 {
        let out = hard(json!({
            "network": {"size": l, "p": 0.45, "seed": seed, "kappa_tilde": 0.0, "protect_radius": 0.0},
            "dipoles": [{"nodes": [node(l, 14, 16), node(l, 18, 16)]}]
        }));
        failures += !out.result.solver.converged as usize;
    }
    // Far below rigidity with no bending, a bare dipole cannot be resisted.
    assert!(failures >= 1);
}

#[test]
fn hard_cases_geometry() {
    let l = 16;
    // Across the periodic boundary, in x and in y.
    let a = hard(json!({
        "network": {"size": l},
        "dipoles": [{"nodes": [node(l, 14, 3), node(l, 2, 3)]}]
    }));
    let b = hard(json!({
        "network": {"size": l},
        "dipoles": [{"nodes": [node(l, 4, 3), node(l, 8, 3)]}]
    }));
    assert!(a.result.solver.converged && b.result.solver.converged);
    assert_rel(
        a.result.energy.elastic,
        b.result.energy.elastic,
        1e-12,
        "wrapped dipole",
    );
    // Two dipoles sharing a node.
    let c = hard(json!({
        "network": {"size": l, "p": 0.9, "seed": 3},
        "dipoles": [{"nodes": [node(l, 4, 8), node(l, 8, 8)]}, {"nodes": [node(l, 8, 8), node(l, 12, 8)]}]
    }));
    assert!(c.result.solver.converged, "{:?}", c.result.solver.reason);
    // L = 4 with an adjacent-node dipole.
    let d = hard(json!({"network": {"size": 4}, "dipoles": [{"nodes": [5, 6]}]}));
    assert!(d.result.solver.converged, "{:?}", d.result.solver.reason);
}

#[test]
fn hard_cases_dipole_nodes_of_coordination_two() {
    let l = 16;
    let lat = fibernet::lattice::Lattice::new(l);
    let (m, n) = (node(l, 4, 8), node(l, 8, 8));
    // Keep only the two row bonds at each dipole node (a straight fibre).
    let mut removed = vec![];
    for v in [m, n] {
        for d in [1, 2, 4, 5] {
            let w = lat.neighbour(v, d);
            removed.push([v.min(w), v.max(w)]);
        }
    }
    let out = hard(json!({
        "network": {"size": l, "kappa_tilde": 1e-2, "removed_bonds": removed},
        "dipoles": [{"nodes": [m, n]}]
    }));
    assert!(
        out.result.solver.converged,
        "{:?}",
        out.result.solver.reason
    );
    // With kappa_tilde = 1e-6 the nodes' transverse stiffness is ~1e-6
    // against compressed neighbours: converge or say why, promptly.
    let soft = hard(json!({
        "network": {"size": l, "kappa_tilde": 1e-6, "removed_bonds": removed},
        "dipoles": [{"nodes": [m, n]}]
    }));
    assert!(soft.result.solver.converged || soft.result.solver.iterations < 200);
}

#[test]
fn hard_cases_force_extremes() {
    let l = 24;
    let scene = |f: f64| {
        hard(json!({
            "network": {"size": l, "p": 0.8, "seed": 5},
            "dipoles": [{"nodes": [node(l, 10, 12), node(l, 14, 12)], "force": f}]
        }))
    };
    let strong = scene(2.0);
    let r = &strong.result;
    assert!(r.solver.converged || r.solver.reason.is_some());
    let tiny = scene(1e-8);
    assert!(
        tiny.result.solver.converged,
        "{:?}",
        tiny.result.solver.reason
    );
    // Far in the linear regime: E_el scales as f^2.
    let small = scene(1e-6);
    assert_rel(
        small.result.energy.elastic / 1e-12,
        tiny.result.energy.elastic / 1e-16,
        1e-4,
        "f^2 scaling",
    );
}

#[test]
fn dipole_across_components_is_reported_not_solved() {
    let l = 8;
    let lat = fibernet::lattice::Lattice::new(l);
    // Isolate node 0 completely; a dipole from it cannot be resisted.
    let removed: Vec<[usize; 2]> = (0..6)
        .map(|d| {
            let w = lat.neighbour(0, d);
            [0, w]
        })
        .collect();
    let out = hard(json!({
        "network": {"size": l, "removed_bonds": removed},
        "dipoles": [{"nodes": [0, 2]}]
    }));
    assert!(!out.result.solver.converged);
    assert!(out
        .result
        .solver
        .reason
        .as_deref()
        .unwrap()
        .contains("component"));
}

#[test]
fn same_spec_same_numbers() {
    let v = json!({
        "network": {"size": 16, "p": 0.7, "seed": 9, "kappa_tilde": 1e-4},
        "dipoles": [{"nodes": [node(16, 4, 8), node(16, 8, 8)]}]
    });
    let a = run(v.clone());
    let b = run(v);
    assert_eq!(a.displacement, b.displacement);
    assert_eq!(a.result.energy, b.result.energy);
    assert_eq!(a.result.fibernet.spec_hash, b.result.fibernet.spec_hash);
}

#[test]
fn bad_specs_name_their_field() {
    for (v, field) in [
        // Missing fields are named with their parent's path.
        (json!({"dipoles": [{"nodes": [1, 2]}]}), "network"),
        (
            json!({"network": {}, "dipoles": [{"nodes": [1, 2]}]}),
            "network.size",
        ),
        (json!({"network": {"size": 8}}), "dipoles"),
        // Sections are objects: not serde's positional array form.
        (
            json!({"network": [8], "dipoles": [{"nodes": [1, 2]}]}),
            "network",
        ),
        (
            json!({"network": {"size": 8}, "dipoles": [[[1, 2]]]}),
            "dipoles[0]",
        ),
        (
            json!({"network": {"size": 8}, "dipoles": [{"nodes": [1, 2]}], "solver": ["cg"]}),
            "solver",
        ),
        (json!(null), ""),
        (
            json!({"network": {"size": 7}, "dipoles": [{"nodes": [1, 2]}]}),
            "network.size",
        ),
        (
            json!({"network": {"size": 8, "p": 1.5}, "dipoles": [{"nodes": [1, 2]}]}),
            "network.p",
        ),
        (
            json!({"network": {"size": 8}, "dipoles": [{"nodes": [1, 99]}]}),
            "dipoles[0].nodes",
        ),
        (
            json!({"network": {"size": 8}, "dipoles": [{"nodes": [1, 1]}]}),
            "dipoles[0].nodes",
        ),
        (
            json!({"network": {"size": 8, "colour": 1}, "dipoles": []}),
            "network.colour",
        ),
        (json!({"network": {"size": 8}, "dipoles": []}), "dipoles"),
        (
            json!({"network": {"size": 8}, "dipoles": [{"nodes": [1, 2]}], "loading": {"steps": 0}}),
            "loading.steps",
        ),
        (
            json!({"network": {"size": 8}, "dipoles": [{"nodes": [1, 2], "force": -1}]}),
            "dipoles[0].force",
        ),
        (
            json!({"network": {"size": 8}, "dipoles": [{"nodes": [1, 2]}], "solver": {"method": "magic"}}),
            "solver.method",
        ),
        (
            json!({"network": {"size": 8, "removed_bonds": [[0, 9]]}, "dipoles": [{"nodes": [1, 2]}]}),
            "network.removed_bonds[0]",
        ),
    ] {
        let err = spec::from_value(v.clone()).expect_err("invalid");
        assert_eq!(err.field, field, "{v}: {err}");
    }
    // Numbers in messages are short: the bound and the value as written,
    // not a 309-digit expansion of 1e308.
    let err = spec::from_value(json!({
        "network": {"size": 8}, "dipoles": [{"nodes": [1, 2], "force": 1e308}]
    }))
    .expect_err("invalid");
    assert!(err.to_string().contains("in [0, 1e6], got 1e308"), "{err}");
    let err =
        spec::from_value(json!({"network": {"size": 8, "p": 1.5}, "dipoles": [{"nodes": [1, 2]}]}))
            .expect_err("invalid");
    assert!(err.to_string().contains("in [0, 1], got 1.5"), "{err}");
    // An untagged enum's error says what it accepts.
    let err = spec::from_value(json!({
        "network": {"size": 8}, "dipoles": [{"center": 20, "orientation": "diag"}]
    }))
    .expect_err("invalid");
    assert_eq!(err.field, "dipoles[0].orientation");
    assert!(err.message.contains("angle in degrees"), "{err}");
    let err = spec::parse("{not json").expect_err("malformed");
    assert!(err.malformed);
}

/// The bench's L = 64 hard cases that used to stall (indefinite Hessians
/// whose negative pivots the pivot floor hid; collapses read as stalls):
/// two dipoles sharing a node converge to a certified minimum; f = 2 on the
/// diluted network and coordination-2 dipole nodes converge or are reported
/// as the collapses they are.
#[test]
fn hard_cases_at_bench_size() {
    let l = 64;
    let [a, b] = fibernet::bench::centre_dipole(l);
    let shared = hard(json!({
        "network": {"size": l, "p": 0.8, "seed": 1},
        "dipoles": [{"nodes": [a, b]}, {"nodes": [b, b + 4]}]
    }));
    let s = &shared.result.solver;
    assert_at_minimum(s, "");
    let strong = hard(json!({
        "network": {"size": l, "p": 0.8, "seed": 1},
        "dipoles": [{"nodes": [a, b], "force": 2.0}]
    }));
    let s = &strong.result.solver;
    assert!(
        s.converged || s.reason.as_deref().is_some_and(|r| r.contains("collapsed")),
        "{:?}",
        s.reason
    );
    let two = hard(json!({
        "network": {"size": l, "removed_bonds": fibernet::bench::coordination_two(l, a, b)},
        "dipoles": [{"nodes": [a, b]}]
    }));
    // Each dipole node hangs on two bonds at 60 degrees: it can snap through
    // to its mirror position, and then the nodes are pulled together
    // (E_el stays far below the f|l| released). Either answer is clean.
    let s = &two.result.solver;
    assert!(
        s.converged || s.reason.as_deref().is_some_and(|r| r.contains("collapsed")),
        "{:?}",
        s.reason
    );
}

/// A strong dipole on a stiff-bending diluted network pushes the nodes of a
/// compressed bond through each other (a harmonic bond's energy is finite
/// at zero length; the bending terms are singular there): Newton then
/// stalls, and the reason names the bond, whose final length is ~0.
/// A dipole's collapse ends every method's solve. And a state already at a
/// minimum to roundoff (a zero load) meets the paper's CG rule at once, as
/// Numerical Recipes' frprmn would.
#[test]
fn collapses_are_reported_and_a_zero_load_meets_the_paper_rule() {
    let out = run(json!({
        "network": {"size": 12, "p": 0.6, "seed": 6, "kappa_tilde": 1.0},
        "dipoles": [{"center": 78, "force": 5.0}],
        "loading": {"steps": 1}
    }));
    let s = &out.result.solver;
    assert!(!s.converged);
    let why = s.reason.as_deref().expect("a reason");
    let named = why
        .split("bond ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|ij| ij.split_once('-'))
        .map(|(i, j)| [i.parse::<usize>().unwrap(), j.parse::<usize>().unwrap()])
        .unwrap_or_else(|| panic!("no bond named: {why}"));
    assert!(why.contains("collapsed"), "{why}");
    let k = out
        .strains
        .bonds
        .iter()
        .position(|b| *b == named || *b == [named[1], named[0]])
        .expect("the named bond is present");
    assert!(
        out.strains.eps[k] < -0.998,
        "{why}: eps {}",
        out.strains.eps[k]
    );

    // A dipole the network cannot hold: every method says so. CG's line
    // search treats the collapse as a wall and used to creep along it (to
    // the 200000-iteration limit at 1e-8; the paper's rule even "converged"
    // there at a residual of 0.85).
    for solver in [
        json!({"method": "newton"}),
        json!({"method": "cg"}),
        json!({"method": "cg", "force_tol": 1e-8}),
        json!({"method": "fire"}),
    ] {
        let out = run(json!({
            "network": {"size": 16, "p": 0.8, "seed": 1},
            "dipoles": [{"center": 136, "force": 2.0}],
            "solver": solver
        }));
        let s = &out.result.solver;
        let why = s.reason.as_deref().unwrap_or("");
        assert!(
            !s.converged && why.contains("dipole 0 collapsed"),
            "{solver}: {why}"
        );
        let last = s.steps.last().expect("steps");
        if solver["method"] == "cg" {
            assert!(last.iterations < 1000, "{solver}: {}", last.iterations);
        }
    }

    for method in ["cg", "newton", "fire"] {
        let out = run(json!({
            "network": {"size": 12, "p": 0.9, "seed": 30, "kappa_tilde": 1e-4},
            "dipoles": [{"center": 78, "force": 0.0}],
            "loading": {"steps": 1},
            "solver": {"method": method}
        }));
        let s = &out.result.solver;
        assert!(s.converged, "{method}: {:?}", s.reason);
        assert!(s.max_force <= 1e-10 && s.iterations <= 1, "{method}: {s:?}");
        assert_eq!(out.result.energy.elastic, 0.0, "{method}");
    }
}

/// Shared symbolic analyses (the service and sweeps switch them on) are
/// reused across solves of one network, node orders even across dipole
/// placements, and change no number: orders are decided on the network
/// alone and the analysis is deterministic.
#[test]
fn shared_symbolic_factorisations_are_reused_and_change_nothing() {
    use fibernet::sparse::shared;
    let l = 16;
    let spec = |b: usize| {
        json!({
            // Below `SPARSIFY_BELOW`: a sparsified and an exact pattern.
            // One bond removed, far from the dipoles: on a complete
            // lattice the check's bound without bending succeeds and no
            // exact analysis is made.
            "network": {"size": l, "kappa_tilde": 1e-3, "removed_bonds": [[0, 1]]},
            "dipoles": [{"nodes": [node(l, 4, 8), node(l, b, 8)]}]
        })
    };
    // (Undiluted: on a diluted network the protected strip around each
    // dipole makes every placement a network of its own.)
    let fresh = [run(spec(8)), run(spec(11))];
    shared::share_symbolic(true);
    let (h0, _) = shared::stats();
    let o0 = shared::ordering_hits();
    let first = run(spec(8));
    let again = run(spec(8));
    let (h1, _) = shared::stats();
    let o1 = shared::ordering_hits();
    let moved = run(spec(11));
    let o2 = shared::ordering_hits();
    shared::share_symbolic(false);
    // The repeat found both of its patterns (sparsified, exact); the moved
    // dipole has new patterns but the same network, so both node orders.
    assert!(h1 >= h0 + 2, "hits {h0} -> {h1}");
    assert!(o2 >= o1 + 2, "ordering hits {o0} -> {o1} -> {o2}");
    for (o, f) in [
        (&first, &fresh[0]),
        (&again, &fresh[0]),
        (&moved, &fresh[1]),
    ] {
        assert_eq!(o.displacement, f.displacement);
        assert_eq!(
            o.result.energy.total.to_bits(),
            f.result.energy.total.to_bits()
        );
    }
}

/// Parts hinged off the load path are not solved but moved with their hinge,
/// and linkages are not solved but placed at rest length: the *whole*
/// network (every element of the loaded component, hinged ones and
/// linkages included) must then be at equilibrium at the reported displacement, with
/// the reported energies.
#[test]
fn hinged_off_parts_and_linkages_are_at_rest() {
    use fibernet::energy::{Dipole, Model};
    let l = 32;
    let (mut seen, mut linkage) = (0, 0);
    for (p, seed, kt) in [
        (0.5, 1, 1e-2),
        (0.6, 1, 1e-2),
        (0.5, 1, 0.0),
        (1.0, 1, 1e-6),
    ] {
        let spec = spec_of(json!({
            "network": {"size": l, "p": p, "seed": seed, "kappa_tilde": kt},
            "dipoles": centre_dipole(l),
            "solver": {"force_tol": 1e-11}
        }));
        let out = scene::run(&spec, &mut NoObserver);
        let r = &out.result;
        assert!(r.solver.converged, "p {p} kt {kt}: {:?}", r.solver.reason);
        if p == 1.0 {
            assert_eq!(r.network.hinged_nodes, 0, "the full lattice has no hinge");
        }
        seen += r.network.hinged_nodes;
        linkage += r.network.linkage_nodes;
        let (net, _, pairs) = scene::build_network(&spec);
        let (label, _) = net.components();
        let c = label[pairs[0][0]];
        let d = &spec.dipoles[0];
        let dip = Dipole::new(
            &net.lattice,
            pairs[0][0],
            pairs[0][1],
            d.force,
            d.kind.sign(),
        );
        let mu = spec.network.mu;
        let full = Model::new(&net, mu, kt * mu, vec![dip], |v| label[v] == c);
        let u = &out.displacement;
        let e = full.energies(u, 1.0);
        assert_rel(e.stretch, r.energy.stretch, 1e-12, "stretch");
        assert_rel(e.bend + 1e-300, r.energy.bend + 1e-300, 1e-12, "bend");
        let mut g = vec![0.0; u.len()];
        full.gradient(u, 1.0, &mut g);
        let worst = g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        assert!(
            worst <= 2e-11,
            "p {p} kt {kt}: full-network residual {worst:.3e}"
        );
    }
    assert!(
        seen >= 5,
        "the diluted scenes have hinged parts ({seen} nodes)"
    );
    assert!(
        linkage >= 2,
        "the diluted scenes have linkages ({linkage} nodes)"
    );
}

/// A solve without the load path's linkages that fails while they are
/// slack is the network's own failure, reported as it is (not made again
/// with them): L = 16 p = 0.5 has linkages on the load path (seen at a load
/// it resists), and at f = 2 its dipole collapses.
#[test]
fn a_failure_with_slack_linkages_is_reported_as_it_is() {
    let at = |f: f64| {
        run(json!({
            "network": {"size": 16, "p": 0.5, "seed": 1, "kappa_tilde": 1e-4},
            "dipoles": [{"nodes": [136, 138], "force": f}]
        }))
    };
    let resisted = at(0.3).result;
    assert!(resisted.solver.converged, "{:?}", resisted.solver.reason);
    assert!(
        resisted.network.linkage_nodes > 0,
        "no linkage to leave out"
    );
    let failed = at(2.0);
    let r = &failed.result;
    assert!(!r.solver.converged);
    assert!(
        r.solver
            .reason
            .as_deref()
            .is_some_and(|r| r.contains("collapsed")),
        "{:?}",
        r.solver.reason
    );
    assert_eq!(r.network.linkage_nodes, resisted.network.linkage_nodes);
    assert!(failed.displacement.iter().all(|x| x.is_finite()));
}

/// A linkage drawn taut carries force, so the solve that left it out is
/// discarded and the scene solved again with it. The network: an extensile
/// dipole on a straight fibre of two bonds, `m - mid - n`, and beside it a
/// linkage of three bars from `m` to `n` (two nodes, each kinked), nothing
/// else. While `|m - n| = D < 3` the linkage is slack and the fibre alone
/// carries the load `f t`: `D = 2 (1 + f t)`, `E = (f t)^2`. Beyond, the
/// linkage is a straight bar of three in parallel with the fibre:
/// `f t = (D/2 - 1) + (D/3 - 1)` and `E = (D/2 - 1)^2 + 3/2 (D/3 - 1)^2`.
/// At `f = 0.9` it is drawn taut from `t = 5/9`; at `f = 0.4` never.
#[test]
fn a_linkage_drawn_taut_is_solved_with_the_rest() {
    let lat = &fibernet::lattice::Lattice::new(8);
    let [m, _, n, a, b] = common::taut_linkage_spec(0.0).1;
    let at = |f: f64, obs: &mut (dyn fibernet::observer::Observer + Send)| {
        scene::run(&spec_of(common::taut_linkage_spec(f).0), obs)
    };
    let theory = |ft: f64| {
        let d = 1.2 * (ft + 2.0);
        if d <= 3.0 {
            ft * ft
        } else {
            (d / 2.0 - 1.0).powi(2) + 1.5 * (d / 3.0 - 1.0).powi(2)
        }
    };
    let at_rest_length = |u: &[f64], path: [usize; 4]| {
        path.windows(2)
            .map(|w| {
                let (p, q) = (lat.position(w[0]), lat.position(w[1]));
                let dx = q[0] - p[0] + u[2 * w[1]] - u[2 * w[0]];
                let dy = q[1] - p[1] + u[2 * w[1] + 1] - u[2 * w[0] + 1];
                (dx.hypot(dy) - 1.0).abs()
            })
            .fold(0.0f64, f64::max)
    };
    // Slack throughout: left out of the solve, placed at rest length.
    let slack = at(0.4, &mut NoObserver);
    let r = &slack.result;
    assert!(r.solver.converged, "{:?}", r.solver.reason);
    assert_eq!(r.network.linkage_nodes, 2);
    assert!(r.solver.discarded.is_none());
    for s in &r.solver.steps {
        assert_rel(s.energy.elastic, theory(0.4 * s.load), 1e-9, "slack step");
    }
    assert!(at_rest_length(&slack.displacement, [m, a, b, n]) < 1e-12);
    // Drawn taut: the first solve is discarded, the second solves it.
    let mut seen: Vec<(usize, usize)> = Vec::new();
    let mut watch = |p: &Progress| {
        if seen.last() != Some(&(p.attempt, p.step)) {
            seen.push((p.attempt, p.step));
        }
        Flow::Continue
    };
    let taut = at(0.9, &mut watch);
    let r = &taut.result;
    assert!(r.solver.converged, "{:?}", r.solver.reason);
    let first = r
        .solver
        .discarded
        .as_ref()
        .expect("the first solve discarded");
    assert!(first.iterations > 0 && first.wall_ms > 0.0, "{first:?}");
    assert_eq!(r.network.linkage_nodes, 0, "solved, not left out");
    for s in &r.solver.steps {
        assert_rel(s.energy.elastic, theory(0.9 * s.load), 1e-9, "step");
    }
    // Taut, its bars are stretched alike along the line m - n (the
    // structure floats: turned, perhaps, as a whole).
    let u = &taut.displacement;
    let from_m = |v: usize| {
        let (p, q) = (lat.position(m), lat.position(v));
        [
            q[0] - p[0] + u[2 * v] - u[2 * m],
            q[1] - p[1] + u[2 * v + 1] - u[2 * m + 1],
        ]
    };
    let mn = from_m(n);
    let d = mn[0].hypot(mn[1]);
    assert_rel(d, 1.2 * 2.9, 1e-9, "D");
    for (v, k) in [(a, 1.0), (b, 2.0)] {
        let x = from_m(v);
        assert_rel((x[0] * mn[0] + x[1] * mn[1]) / d, k * d / 3.0, 1e-9, "bar");
        assert!(
            (x[0] * mn[1] - x[1] * mn[0]).abs() / d < 1e-9,
            "off the line"
        );
    }
    // Progress: each attempt's steps from 1 to 10, the second marked.
    let want: Vec<(usize, usize)> = (0..2).flat_map(|k| (1..=10).map(move |s| (k, s))).collect();
    assert_eq!(seen, want);
}

/// On the full lattice the Hessian changes little from one load step to the
/// next, so a handful of factorisations serve all ten steps — with weak
/// bending (the sparsified factor suffices) and with strong bending (where
/// it does not, and the exact factor must take over rather than be
/// re-factored every step: it was 12 factorisations for 13 iterations).
#[test]
fn factorisations_are_reused_across_load_steps_at_any_bending() {
    let l = 32;
    for kt in [1e-6, 1e-2, 1e-1] {
        let out = run(json!({
            "network": {"size": l, "kappa_tilde": kt},
            "dipoles": centre_dipole(l)
        }));
        let s = &out.result.solver;
        assert!(s.converged, "kt {kt}: {:?}", s.reason);
        assert!(
            s.factorizations <= 5,
            "kt {kt}: {} factorisations for {} iterations over 10 load steps",
            s.factorizations,
            s.iterations
        );
    }
}

#[test]
fn the_predictor_leaves_one_newton_iteration_per_load_step_on_a_smooth_path() {
    // Along a path without buckling the extrapolation through the rest
    // state and the last converged states (degree up to 4) is accurate to
    // O(dt^5): from the fourth load step on, one Newton iteration lands
    // within the force tolerance. (With degree 2 every step took two at
    // p = 0.8, kappa_tilde 1e-2.)
    let l = 32;
    for (p, kt) in [(1.0, 1e-6), (1.0, 1e-2), (0.8, 1e-2)] {
        let out = run(json!({
            "network": {"size": l, "p": p, "kappa_tilde": kt},
            "dipoles": centre_dipole(l)
        }));
        let s = &out.result.solver;
        assert!(s.converged, "p {p} kt {kt}: {:?}", s.reason);
        let per_step: Vec<usize> = s.steps.iter().map(|st| st.iterations).collect();
        assert_eq!(per_step.len(), 10, "p {p} kt {kt}");
        assert!(
            per_step[3..].iter().all(|&k| k == 1),
            "p {p} kt {kt}: iterations per load step {per_step:?}"
        );
    }
}
