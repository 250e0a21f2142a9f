//! The observables of the paper (issue 3) against hand counts and theory
//! (SPEC.md §4, §5). Run with `cargo test --release --test observables`.

use fibernet::analysis::clusters::{self, Kind};
use fibernet::analysis::decay::least_squares;
use fibernet::analysis::{self, histogram};
use fibernet::lattice::{Lattice, Network, SQRT3_2};
use fibernet::observer::NoObserver;
use fibernet::scene::{self, Outcome};
use fibernet::spec::{self, HistogramSpec, SceneSpec};
use serde_json::{json, Value};

fn spec_of(v: Value) -> SceneSpec {
    spec::from_value(v).expect("valid spec")
}

fn run(v: Value) -> Outcome {
    let out = scene::run(&spec_of(v), &mut NoObserver);
    assert!(
        out.result.solver.converged,
        "{:?}",
        out.result.solver.reason
    );
    out
}

/// The full lattice on an `l x l` box.
fn full(l: usize) -> Network {
    let lat = Lattice::new(l);
    Network::from_present(lat, vec![true; lat.lattice_bonds()])
}

/// Node 0 (a corner, so the cluster straddles the periodic boundary) moved
/// by `+0.01` along x: its bond to the left neighbour stretches by exactly
/// 0.01, the two bonds to the upper-left and lower-left by
/// `sqrt(1.51^2/1 ... ) - 1 = sqrt(0.51^2 + 0.75) - 1 = 0.00504`, and the
/// three bonds on the right side compress by the same amounts.
fn poked(l: usize, node: usize) -> Vec<f64> {
    let mut u = vec![0.0; 2 * l * l];
    u[2 * node] = 0.01;
    u
}

#[test]
fn clusters_of_one_poked_node_match_hand_count() {
    let net = full(8);
    let lat = net.lattice;
    let field = analysis::strains(&net, 1.0, &poked(8, 0));
    let th = 0.003;
    let left: Vec<usize> = [2, 3, 4].iter().map(|&d| lat.neighbour(0, d)).collect();
    let right: Vec<usize> = [0, 1, 5].iter().map(|&d| lat.neighbour(0, d)).collect();
    let sorted = |mut v: Vec<usize>| {
        v.push(0);
        v.sort();
        v
    };
    let sets = clusters::cluster_sets(&net, &field, th);
    assert_eq!(sets.tensile, sorted(left));
    assert_eq!(sets.compressive, sorted(right));
    // Hand count: tensile nodes at (0,0), (-1,0), (-1/2, +-sqrt3/2) about
    // node 0; centroid (-1/2, 0); Rg^2 = (1/4 + 1/4 + 3/4 + 3/4)/4 = 1/2.
    let centre = lat.position(0);
    let (report, _) = clusters::analyse(&net, &field, th, centre, &[]);
    for c in [&report.tensile, &report.compressive] {
        assert_eq!(c.n, 4);
        assert_eq!(c.bonds, 3);
        assert_eq!(c.components, 1);
        assert!((c.rg.unwrap() - 0.5f64.sqrt()).abs() < 1e-12, "{c:?}");
        assert!((c.shape.unwrap() - 0.125).abs() < 1e-12);
        // The walked component agrees with the minimum-image unwrapping.
        assert!((c.largest[0].rg.unwrap() - 0.5f64.sqrt()).abs() < 1e-12);
    }
    // Above the 60-degree bonds' strain only the stretched row bond is left:
    // two nodes one spacing apart, Rg = 1/2.
    let (high, _) = clusters::analyse(&net, &field, 0.006, centre, &[]);
    assert_eq!(high.tensile.n, 2);
    assert!((high.tensile.rg.unwrap() - 0.5).abs() < 1e-12);
    let none = clusters::gyration(&lat, &[], centre);
    assert_eq!((none.n, none.rg, none.shape), (0, None, None));
}

#[test]
fn separate_strained_spots_are_separate_components_and_the_dipole_one_is_marked() {
    let l = 16;
    let net = full(l);
    let lat = net.lattice;
    let far = lat.index(8, 8);
    let mut u = poked(l, 0);
    u[2 * far] = -0.02; // pushed left: its left side compresses
    let field = analysis::strains(&net, 1.0, &u);
    let dipole = [far, lat.neighbour(far, 0)];
    let (stats, nodes) = clusters::cluster_stats(
        &net,
        &field,
        0.003,
        Kind::Tensile,
        lat.position(0),
        &[dipole],
    );
    assert_eq!(nodes.len(), 8);
    assert_eq!(stats.components, 2);
    assert_eq!(stats.largest.len(), 2);
    let marked = stats.dipole_component.expect("dipole component");
    assert_eq!((marked.n, marked.dipoles.clone()), (4, vec![0]));
    let unmarked: Vec<_> = stats
        .largest
        .iter()
        .filter(|c| c.dipoles.is_empty())
        .collect();
    assert_eq!(unmarked.len(), 1);
    // Both spots have the same geometry, so the same Rg.
    assert!((stats.largest[0].rg.unwrap() - stats.largest[1].rg.unwrap()).abs() < 1e-12);
}

#[test]
fn lattice_disk_has_the_continuum_gyration_shape() {
    let lat = Lattice::new(64);
    let c = lat.position(lat.index(32, 32));
    let disk: Vec<usize> = (0..lat.nodes())
        .filter(|&i| analysis::distance(&lat, c, lat.position(i)) <= 20.0)
        .collect();
    let g = clusters::gyration(&lat, &disk, c);
    let theory = 3f64.sqrt() / (4.0 * std::f64::consts::PI);
    let rel = (g.shape.unwrap() - theory).abs() / theory;
    assert!(rel < 0.02, "Rg^2/N = {:?} vs {theory}", g.shape);
}

#[test]
fn histogram_bins_the_hand_built_strains() {
    let net = full(8);
    let th = 0.003;
    let field = analysis::strains(&net, 1.0, &poked(8, 0));
    let h = histogram::histograms(
        &net.lattice,
        &field,
        th,
        net.lattice.position(0),
        &HistogramSpec::default(),
    );
    // Three stretched bonds: x = 0.01/th and twice x = 0.00504/th.
    let t = &h.tensile;
    assert_eq!(t.bonds, 3);
    let x_diag = ((0.51f64 * 0.51 + 0.75).sqrt() - 1.0) / th;
    for (x, count) in [(0.01 / th, 1), (x_diag, 2)] {
        let bin = t
            .bins
            .iter()
            .find(|b| b.lo <= x && x < b.hi.unwrap())
            .expect("in range");
        assert_eq!(bin.count, count);
        assert!((bin.fraction - count as f64 / 3.0).abs() < 1e-12);
        assert!((bin.mean_x.unwrap() - x).abs() < 1e-9);
        assert!((bin.mean_distance.unwrap() - 0.5).abs() < 1e-12);
    }
    let total: usize =
        t.bins.iter().map(|b| b.count).sum::<usize>() + t.below.count + t.above.count;
    assert_eq!(total, 3);
    let low = t.lowest_bins.as_ref().expect("two non-empty bins");
    assert!((low.delta_fraction - (2.0 / 3.0 - 1.0 / 3.0)).abs() < 1e-12);
    assert!((low.delta_mean_x - (0.01 / th - x_diag)).abs() < 1e-9);
    assert!(h.compressive.is_none());
}

#[test]
fn least_squares_recovers_a_line_and_its_error() {
    let xs = [0.0, 1.0, 2.0, 3.0];
    let exact: Vec<f64> = xs.iter().map(|x| 3.0 - 2.0 * x).collect();
    let f = least_squares(&xs, &exact).unwrap();
    assert!((f.slope + 2.0).abs() < 1e-12 && (f.intercept - 3.0).abs() < 1e-12);
    assert!(f.slope_error.unwrap() < 1e-12);
    // Residuals +-1 alternating: SSR = 4 - fit absorbs part; the textbook
    // formula sqrt(SSR/(n-2)/Sxx) with Sxx = 5.
    let noisy = [4.0, 0.0, 0.0, -4.0];
    let f = least_squares(&xs, &noisy).unwrap();
    let ssr: f64 = xs
        .iter()
        .zip(&noisy)
        .map(|(x, y)| (y - f.intercept - f.slope * x).powi(2))
        .sum();
    assert!((f.slope_error.unwrap() - (ssr / 2.0 / 5.0).sqrt()).abs() < 1e-12);
    assert!(least_squares(&[1.0], &[1.0]).is_none());
}

fn single(l: usize, force: f64, steps: usize, analysis: Value) -> Value {
    let (i, j) = (l / 2 - 2, l / 2);
    json!({
        "network": { "size": l, "p": 1.0, "kappa_tilde": 1e-6 },
        "dipoles": [ { "nodes": [j * l + i, j * l + i + 4], "force": force } ],
        "loading": { "steps": steps },
        "analysis": analysis,
    })
}

#[test]
fn strain_energy_decays_as_r_to_the_minus_four_on_the_uniform_lattice() {
    let out = run(single(96, 0.4, 10, json!({ "decay": true })));
    let d = out.result.decay.expect("decay asked for");
    let slope = d.slope.unwrap();
    eprintln!(
        "decay slope {slope} +- {:?} over {:?} ({} annuli)",
        d.slope_error, d.fit_range, d.fit_points
    );
    assert!((slope + 4.0).abs() < 0.4, "slope {slope}");
    // Defaults 2 / 4 / 40: annuli [4,6) ... [38,40), all inside L = 96.
    assert_eq!(d.annuli.len(), 18);
    assert_eq!(d.fit_points, 18);
    assert!(d.annuli.iter().all(|a| a.bonds > 0 && a.complete));
}

#[test]
fn only_the_observables_asked_for_are_in_the_result() {
    let out = run(single(16, 0.1, 2, json!({})));
    let v: Value = serde_json::from_str(&scene::to_json(&out.result)).unwrap();
    for absent in ["decay", "histogram", "interaction", "fields"] {
        assert!(v.get(absent).is_none(), "{absent} was not asked for");
    }
    assert!(v["clusters"]["tensile"]["n"].as_u64().unwrap() > 0);
    assert!(v["clusters"].get("steps").is_none());
    assert_eq!(out.clusters.tensile.len(), out.result.clusters.tensile.n);
    let out = run(single(
        16,
        0.1,
        2,
        json!({ "fields": true, "histogram": { "bins": 4, "compressive": true } }),
    ));
    let f = out.result.fields.as_ref().expect("fields asked for");
    assert_eq!(f.strains.eps.len(), out.strains.eps.len());
    assert_eq!(f.displacement.len(), 16 * 16);
    let h = out.result.histogram.as_ref().expect("histogram asked for");
    assert_eq!(h.tensile.bins.len(), 4);
    assert!(h.compressive.is_some());
}

#[test]
fn analysis_spec_forms_and_errors() {
    let base = |analysis: Value| single(16, 0.1, 2, analysis);
    let t = spec_of(base(json!({ "decay": true })));
    let o = spec_of(base(json!({ "decay": {} })));
    assert_eq!(t.canonical_json(), o.canonical_json());
    assert!(spec_of(base(json!({ "decay": false })))
        .analysis
        .decay
        .is_none());
    let d = spec_of(base(json!({ "decay": { "dR": 1, "R_max": 10 } })));
    let d = d.analysis.decay.unwrap();
    assert_eq!((d.d_r, d.r_min, d.r_max), (1.0, 4.0, 10.0));
    let err = |v: Value| spec::from_value(base(v)).unwrap_err().field;
    assert_eq!(err(json!({ "decay": { "dr": 1 } })), "analysis.decay.dr");
    assert_eq!(
        err(json!({ "decay": { "R_max": 5 } })),
        "analysis.decay.R_max"
    );
    assert_eq!(
        err(json!({ "histogram": { "min": 0 } })),
        "analysis.histogram.min"
    );
    assert_eq!(err(json!({ "histogram": 3 })), "analysis.histogram");
}

#[test]
fn offset_placement_translates_and_turns_dipoles() {
    let l = 64;
    let lat = Lattice::new(l);
    let first = json!({ "center": lat.index(30, 30) });
    let pairs = |second: Value| {
        let s = spec_of(json!({
            "network": { "size": l },
            "dipoles": [first.clone(), second],
        }));
        fibernet::placement::resolve_all(l, &s.dipoles).unwrap()
    };
    let p = pairs(json!({ "offset": { "d_x": 8 } }));
    assert_eq!(p[0], [lat.index(28, 30), lat.index(32, 30)]);
    assert_eq!(p[1], [lat.index(36, 30), lat.index(40, 30)]);
    let p = pairs(json!({ "offset": { "d_y": 6 } }));
    assert_eq!(p[1], [lat.index(28, 36), lat.index(32, 36)]);
    // An odd row shift has no vertical lattice translation: half a spacing right.
    let p = pairs(json!({ "offset": { "d_y": 1 } }));
    let sep = lat.min_image(p[0][0], p[1][0]);
    assert!((sep[0] - 0.5).abs() < 1e-12 && (sep[1] - SQRT3_2).abs() < 1e-12);
    // Perpendicular: the span 4 along y snaps to rows +-2 (|l| = 2 sqrt3).
    let p = pairs(json!({ "offset": { "d_x": 10, "perpendicular": true } }));
    let l1 = lat.min_image(p[1][0], p[1][1]);
    assert!(
        l1[0].abs() < 1e-12 && (l1[1] - 4.0 * SQRT3_2).abs() < 1e-12,
        "{l1:?}"
    );
    let bad = |second: Value| {
        spec::from_value(json!({ "network": { "size": l }, "dipoles": [first.clone(), second] }))
            .unwrap_err()
            .field
    };
    assert_eq!(
        bad(json!({ "offset": { "of": 1 } })),
        "dipoles[1].offset.of"
    );
    assert_eq!(
        bad(json!({ "nodes": [0, 4], "offset": {} })),
        "dipoles[1].offset"
    );
}

/// `E_int` etc. of two x-dipoles, the second placed by `offset`.
fn pair(l: usize, force: f64, offset: Value, method: &str) -> Outcome {
    let c = l * (l / 2) + l / 2 - 8;
    run(json!({
        "network": { "size": l, "p": 1.0, "kappa_tilde": 1e-6 },
        "dipoles": [ { "center": c, "force": force }, { "offset": offset, "force": force } ],
        "solver": { "method": method },
        "interaction": true,
    }))
}

#[test]
fn dipoles_separated_along_x_attract_as_d_to_the_minus_two() {
    let (mut ln_d, mut ln_e) = (Vec::new(), Vec::new());
    for d_x in [8, 12, 16, 20, 24] {
        let out = pair(64, 0.4, json!({ "d_x": d_x }), "newton");
        let i = out.result.interaction.as_ref().unwrap();
        eprintln!(
            "d_x {d_x}: E_int {:.6e}, dN tensile {} compressive {}, dd {:.4e}",
            i.energy, i.delta_n.tensile, i.delta_n.compressive, i.delta_d
        );
        assert!(i.converged);
        assert!(i.energy < 0.0, "attractive along x: E_int = {}", i.energy);
        assert!((i.distance - d_x as f64).abs() < 1e-12);
        // Class bookkeeping: C12 = common + gained; dN = gained - lost.
        for c in [&i.clusters.tensile, &i.clusters.compressive] {
            assert_eq!(c.n_both, c.common + c.gained);
            assert_eq!(c.delta_n, c.gained as i64 - (c.n_union - c.common) as i64);
        }
        let sets = out.interaction_sets.as_ref().unwrap();
        assert_eq!(sets.tensile.gained.len(), i.clusters.tensile.gained);
        ln_d.push((d_x as f64).ln());
        ln_e.push(i.energy.abs().ln());
    }
    let slope = least_squares(&ln_d, &ln_e).unwrap().slope;
    eprintln!("log-log slope of |E_int| vs d_x: {slope}");
    assert!((slope + 2.0).abs() < 0.4, "slope {slope}");
}

#[test]
fn dipoles_separated_along_y_repel_at_short_range() {
    for d_y in [6, 8, 10] {
        let out = pair(64, 0.4, json!({ "d_y": d_y }), "newton");
        let i = out.result.interaction.as_ref().unwrap();
        eprintln!("d_y {d_y}: E_int {:.6e}, dd {:.4e}", i.energy, i.delta_d);
        assert!(i.energy > 0.0, "repulsive along y: E_int = {}", i.energy);
    }
}

/// An interaction scene's "dipole 2 alone" is not solved again where it is
/// "dipole 1 alone" translated (a full lattice, the same force): its
/// energies are the first's to the bit and no progress of that solve is
/// reported, while the interaction agrees with three separate solves. On a
/// diluted network all three are solved.
#[test]
fn a_translated_lone_dipole_is_not_solved_again() {
    use fibernet::observer::{Flow, Progress};
    let scene = |p: f64| {
        spec_of(json!({
            "network": { "size": 32, "p": p, "seed": 3, "kappa_tilde": 1e-4 },
            "dipoles": [ { "center": 32 * 16 + 8 }, { "offset": { "d_x": 9 } } ],
            "interaction": true,
        }))
    };
    let solves_seen = |spec: &SceneSpec| {
        let mut seen = [false; 3];
        let mut obs = |q: &Progress| {
            seen[q.solve] = true;
            Flow::Continue
        };
        let out = scene::run(spec, &mut obs);
        (out, seen)
    };
    let full_spec = scene(1.0);
    let (out, seen) = solves_seen(&full_spec);
    assert_eq!(seen, [true, true, false]);
    let i = out.result.interaction.unwrap();
    assert!(i.converged);
    assert_eq!(i.elastic.second.to_bits(), i.elastic.first.to_bits());
    assert_eq!(i.lengths_alone[0].to_bits(), i.lengths_alone[1].to_bits());
    let direct = scene::run_with(&full_spec, &mut NoObserver, &mut scene::Direct);
    let d = direct.result.interaction.unwrap();
    assert!(
        (i.energy - d.energy).abs() <= 1e-9 * d.elastic.first,
        "{} vs {} solved three times",
        i.energy,
        d.energy
    );
    assert_eq!(
        (i.delta_n.tensile, i.delta_n.compressive),
        (d.delta_n.tensile, d.delta_n.compressive)
    );
    let (out, seen) = solves_seen(&scene(0.9));
    assert_eq!(seen, [true, true, true]);
    assert!(out.result.interaction.unwrap().converged);
}

#[test]
fn interaction_energy_tends_to_linear_response_at_small_force() {
    let rel = |f: f64| {
        let e = |m| {
            pair(64, f, json!({ "d_x": 8 }), m)
                .result
                .interaction
                .unwrap()
                .energy
        };
        let (nonlinear, linear) = (e("newton"), e("linear"));
        eprintln!("f {f}: E_int {nonlinear:.6e}, linear response {linear:.6e}");
        (nonlinear - linear).abs() / linear.abs()
    };
    let (small, large) = (rel(0.004), rel(0.4));
    assert!(small < 0.01, "relative difference {small} at f = 0.004");
    // At f = 0.4 the difference is real nonlinearity, and ~ f.
    assert!(large > 10.0 * small, "{large} vs {small}");
}

#[test]
fn tensile_cluster_grows_with_force_and_compressive_cluster_is_round() {
    let out = run(single(64, 0.4, 10, json!({ "per_step": true })));
    let steps = &out.result.clusters.steps;
    assert_eq!(steps.len(), 10);
    let n: Vec<usize> = steps.iter().map(|s| s.tensile.n).collect();
    eprintln!("tensile N per step: {n:?}");
    assert!(n.windows(2).all(|w| w[1] > w[0]), "{n:?}");
    let c = &out.result.clusters.compressive;
    eprintln!("compressive N {} Rg {:?} Rg^2/N {:?}", c.n, c.rg, c.shape);
    let shape = c.shape.unwrap();
    assert!((0.12..=0.18).contains(&shape), "Rg^2/N = {shape}");
    // The last step is the final state.
    assert_eq!(steps[9].tensile, out.result.clusters.tensile);
}

#[test]
fn per_step_results_equal_separate_solves_at_those_forces() {
    let l = 48;
    let one = run(single(l, 0.4, 10, json!({ "per_step": true })));
    for k in [3, 6] {
        // Same increments (0.04) up to k * 0.04.
        let sep = run(single(l, 0.04 * k as f64, k, json!({})));
        let step = &one.result.solver.steps[k - 1];
        let (a, b) = (step.energy.elastic, sep.result.energy.elastic);
        assert!((a - b).abs() <= 1e-8 * b.abs(), "step {k}: {a} vs {b}");
        let (a, b) = (step.energy.total, sep.result.energy.total);
        assert!((a - b).abs() <= 1e-8 * b.abs(), "step {k}: {a} vs {b}");
        let cl = &one.result.clusters.steps[k - 1];
        assert_eq!(cl.tensile.n, sep.result.clusters.tensile.n, "step {k}");
        assert_eq!(
            cl.compressive.n, sep.result.clusters.compressive.n,
            "step {k}"
        );
        let (a, b) = (
            cl.tensile.rg.unwrap(),
            sep.result.clusters.tensile.rg.unwrap(),
        );
        assert!((a - b).abs() < 1e-12, "step {k}: {a} vs {b}");
    }
}

#[test]
fn histogram_of_the_uniform_lattice_follows_the_affine_law() {
    let out = run(single(64, 0.4, 10, json!({ "histogram": true })));
    let h = &out.result.histogram.as_ref().unwrap().tensile;
    let frac: f64 =
        h.bins.iter().map(|b| b.fraction).sum::<f64>() + h.below.fraction + h.above.fraction;
    assert!((frac - 1.0).abs() < 1e-12);
    let slope = h.slope.unwrap();
    eprintln!("tensile histogram density slope {slope}");
    assert!((slope + 2.0).abs() < 0.5, "slope {slope}");
    // Strain falls with distance: mean distance decreases across the bins.
    let d: Vec<f64> = h.bins.iter().filter_map(|b| b.mean_distance).collect();
    assert!(d.first().unwrap() > d.last().unwrap());
}

#[test]
fn examples_are_valid_specs() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/examples");
    let mut seen = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let text = std::fs::read_to_string(&path).unwrap();
            // Figure studies are sweeps (a `base` scene plus axes).
            let value: Value = serde_json::from_str(&text).unwrap();
            let checked = if value.get("base").is_some() {
                fibernet::study::parse(&text).map(|_| ())
            } else {
                spec::parse(&text).map(|_| ())
            };
            checked.unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            seen += 1;
        }
    }
    assert!(seen >= 6, "{seen} examples");
}
