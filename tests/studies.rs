//! Studies: sweep expansion, ensembles, the sub-solve cache, the linear
//! fast path and interaction map, and sweeps through HTTP.

mod common;

use std::time::{Duration, Instant};

use common::*;
use fibernet::study::{self, Quiet};
use serde_json::{json, Value};

fn expand(v: Value) -> study::Sweep {
    study::from_value(v).expect("valid sweep")
}

fn field_of(v: Value) -> String {
    study::from_value(v).expect_err("invalid sweep").field
}

fn base(size: usize, p: f64) -> Value {
    let c = size * size / 2 + size / 2 - 2;
    json!({ "network": { "size": size, "p": p }, "dipoles": [ { "center": c } ] })
}

#[test]
fn expansion_counts_order_and_errors() {
    let s = expand(json!({
        "base": base(16, 0.9),
        "axes": { "d_x": [4, 6], "seed": [1, 2, 3], "p": [0.8, 0.9] }
    }));
    assert_eq!(s.points.len(), 12);
    assert_eq!(s.axis_order, vec!["p", "seed", "d_x"]);
    // Documented order: p slowest, then seed, then d_x fastest.
    let got: Vec<(f64, u64, i64)> = s
        .points
        .iter()
        .map(|p| {
            (
                p.axes["p"].as_f64().unwrap(),
                p.axes["seed"].as_u64().unwrap(),
                p.axes["d_x"].as_i64().unwrap(),
            )
        })
        .collect();
    assert_eq!(got[0], (0.8, 1, 4));
    assert_eq!(got[1], (0.8, 1, 6));
    assert_eq!(got[2], (0.8, 2, 4));
    assert_eq!(got[11], (0.9, 3, 6));
    for p in &s.points {
        // Separations imply the interaction and place dipole 1 by offset.
        assert!(p.spec.interaction);
        assert_eq!(p.spec.dipoles.len(), 2);
        let o = p.spec.dipoles[1].offset.as_ref().unwrap();
        assert_eq!(o.d_x, p.axes["d_x"].as_i64().unwrap());
        // Every point is a full valid scene, and p/seed were applied.
        p.spec.validate().unwrap();
        assert_eq!(p.spec.network.seed, p.axes["seed"].as_u64().unwrap());
        // Shared network per (p, seed): written out as removed bonds.
        assert!(p.spec.network.removed_bonds.is_some());
    }
    assert_eq!(
        s.points[0].spec.network.removed_bonds,
        s.points[1].spec.network.removed_bonds
    );
    assert_ne!(
        s.points[0].spec.network.removed_bonds,
        s.points[2].spec.network.removed_bonds
    );
    // Explicit scenes come after the product.
    let s = expand(
        json!({ "base": base(16, 1.0), "axes": { "force": [0.1, 0.2] },
        "scenes": [ base(16, 1.0) ] }),
    );
    assert_eq!(s.points.len(), 3);
    assert_eq!(s.points[2].axes["scene"], 0);
    assert_eq!(s.points[1].spec.dipoles[0].force, 0.2);

    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "axes": { "colour": [1] } })),
        "axes.colour"
    );
    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "axes": { "p": [0.5, 0.6, 1.5] } })),
        "axes.p[2]"
    );
    // The bounds as written (`1e6`, not `1000000`), the value as sent.
    let err =
        study::from_value(json!({ "base": base(16, 1.0), "axes": { "force": [0.1, 1e308] } }))
            .expect_err("invalid sweep");
    assert_eq!(err.field, "axes.force[1]");
    let msg = err.to_string();
    assert!(
        msg.contains("in [0, 1e6], got 1e") && msg.len() < 80,
        "{msg}"
    );
    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "axes": { "seed": [1, -2] } })),
        "axes.seed[1]"
    );
    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "axes": { "d_x": [2, 30] } })),
        "axes.d_x[1]"
    );
    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "axes": { "p": [] } })),
        "axes.p"
    );
    assert_eq!(
        field_of(json!({ "base": { "network": { "size": 15 }, "dipoles": [] } })),
        "base.network.size"
    );
    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "observables": ["e_int", "mass"] })),
        "observables[1]"
    );
    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "bogus": 1 })),
        "bogus"
    );
    let nodes = json!({ "network": { "size": 16 }, "dipoles": [ { "nodes": [0, 4] } ] });
    assert_eq!(
        field_of(json!({ "base": nodes, "axes": { "orientation": ["x", "y"] } })),
        "axes.orientation[0]"
    );
}

#[test]
fn ensemble_statistics_by_hand() {
    let s = expand(json!({
        "base": base(16, 0.85),
        "axes": { "force": [0.1, 0.2], "seed": [1, 2, 3] },
        "observables": ["energy_elastic", "n_tensile"]
    }));
    let r = study::run(&s, &mut Quiet);
    assert_eq!(r.rows.len(), 6);
    assert_eq!(r.ensembles.len(), 2);
    for (g, e) in r.ensembles.iter().enumerate() {
        assert_eq!(e.seeds, vec![1, 2, 3]);
        assert_eq!(e.axes["force"], json!([0.1, 0.2][g]));
        for o in ["energy_elastic", "n_tensile"] {
            let x: Vec<f64> = (0..3)
                .map(|k| r.rows[3 * g + k].values[o].unwrap())
                .collect();
            let mean = (x[0] + x[1] + x[2]) / 3.0;
            let var = ((x[0] - mean).powi(2) + (x[1] - mean).powi(2) + (x[2] - mean).powi(2)) / 2.0;
            let st = e.values[o].unwrap();
            assert_eq!(st.count, 3);
            assert!((st.mean - mean).abs() <= 1e-12 * mean.abs().max(1.0), "{o}");
            assert!(
                (st.std.unwrap() - var.sqrt()).abs() <= 1e-12 * var.sqrt().max(1.0),
                "{o}"
            );
        }
    }
    // Different seeds are different networks.
    assert_ne!(
        r.rows[0].values["energy_elastic"],
        r.rows[1].values["energy_elastic"]
    );
    let csv = study::ensembles_csv(&r);
    assert_eq!(csv.lines().count(), 3);
    assert!(
        csv.starts_with("force,seeds,energy_elastic_mean,energy_elastic_std,energy_elastic_count")
    );
}

#[test]
fn cache_counts_diluted_and_undiluted() {
    let n = 3;
    // Diluted: dipole 1 alone shared, every pair and dipole 2 alone new.
    let s = expand(
        json!({ "base": base(24, 0.85), "axes": { "d_x": [6, 7, 8] },
        "observables": ["e_int"] }),
    );
    let r = study::run(&s, &mut Quiet);
    assert_eq!(r.cache.solves_requested, 3 * n);
    assert_eq!(r.cache.solves_done, (n + 1) + n);
    assert_eq!(r.cache.cache_hits, n - 1);
    assert_eq!(r.cache.translated_hits, 0);
    for row in &r.rows[1..] {
        let alone = row.solves.iter().find(|x| x.dipoles == [0]).unwrap();
        assert_eq!((alone.source, alone.from_point), ("cache", 0));
    }
    // Each point equals its lone scene (same network, written out).
    for (row, p) in r.rows.iter().zip(&s.points) {
        let lone = fibernet::scene::run(&p.spec, &mut fibernet::observer::NoObserver);
        assert_eq!(
            row.values["e_int"],
            Some(lone.result.interaction.unwrap().energy)
        );
    }
    // p = 1: dipole 2 alone is dipole 1 alone translated: one single solve.
    let s = expand(json!({ "base": base(24, 1.0), "axes": { "d_x": [6, 7, 8] },
        "observables": ["e_int"] }));
    let r = study::run(&s, &mut Quiet);
    assert_eq!(r.cache.solves_requested, 3 * n);
    assert_eq!(r.cache.solves_done, n + 1);
    assert_eq!(r.cache.translated_hits, n);
    assert_eq!(r.cache.exact_hits, n - 1);
    let second = r.rows[0].solves.iter().find(|x| x.dipoles == [1]).unwrap();
    assert_eq!((second.source, second.from_point), ("translated", 0));
    for (row, p) in r.rows.iter().zip(&s.points) {
        let lone = fibernet::scene::run(&p.spec, &mut fibernet::observer::NoObserver);
        let e = lone.result.interaction.unwrap();
        let got = row.values["e_int"].unwrap();
        assert!(
            (got - e.energy).abs() <= 1e-9 * e.elastic.first,
            "{got} vs {}",
            e.energy
        );
    }
}

/// `(E_int newton, E_int linear, E_int linear third-order)` at `sep` on
/// L = 32, p = 1 (Newton to a 1e-13 residual).
fn e_int_three_ways(f: f64, sep: [i64; 2]) -> (f64, f64, f64) {
    let mut b = base(32, 1.0);
    b["dipoles"][0]["force"] = json!(f);
    b["solver"] = json!({ "method": "newton", "force_tol": 1e-13 });
    let mut lin = b.clone();
    lin["solver"] = json!({ "method": "linear", "order": 3 });
    let axes = json!({ "separation": [sep] });
    let run = |b: &Value| {
        let r = study::run(
            &expand(json!({ "base": b, "axes": axes,
                "observables": ["e_int", "e_int_corrected"] })),
            &mut Quiet,
        );
        assert!(r.rows[0].converged);
        r.rows[0].values.clone()
    };
    let (nl, l) = (run(&b), run(&lin));
    assert_eq!(nl["e_int_corrected"], None, "only linear order 3 corrects");
    (
        nl["e_int"].unwrap(),
        l["e_int"].unwrap(),
        l["e_int_corrected"].unwrap(),
    )
}

#[test]
fn third_order_linear_e_int_matches_nonlinear_to_second_order() {
    // `solver.order` is the linear method's: 1 or 3.
    for (solver, field) in [
        (
            json!({ "method": "newton", "order": 3 }),
            "base.solver.order",
        ),
        (
            json!({ "method": "linear", "order": 2 }),
            "base.solver.order",
        ),
    ] {
        let mut b = base(16, 1.0);
        b["solver"] = solver;
        assert_eq!(field_of(json!({ "base": b })), field);
    }
    assert_eq!(
        field_of(json!({ "base": base(16, 1.0), "map": { "radius": 4, "order": 2 } })),
        "map.order"
    );
    let rel = |a: f64, b: f64| ((a - b) / b).abs();
    for sep in [[8, 0], [0, 8]] {
        let (n4, l4, c4) = e_int_three_ways(0.004, sep);
        let (n8, l8, c8) = e_int_three_ways(0.008, sep);
        let (p4, p8, q4, q8) = (rel(l4, n4), rel(l8, n8), rel(c4, n4), rel(c8, n8));
        eprintln!("{sep:?}: plain {p4:.3e} {p8:.3e} corrected {q4:.3e} {q8:.3e}");
        assert!(
            q4 < 1e-3,
            "{sep:?}: corrected E_int off by {q4} at f = 0.004"
        );
        assert!(q4 < 0.05 * p4, "{sep:?}: {q4} vs plain {p4}");
        assert!((1.8..2.2).contains(&(p8 / p4)), "plain not O(f): {p4} {p8}");
        assert!(
            (3.5..4.5).contains(&(q8 / q4)),
            "corrected not O(f^2): {q4} {q8}"
        );
    }
    // The map's third-order entries equal the order-3 scenes, and the
    // study reports both differences against its nonlinear rows, for map
    // entries and for linear rows of the same scenes.
    let mut b = base(32, 1.0);
    b["dipoles"][0]["force"] = json!(0.004);
    b["solver"] = json!({ "method": "newton", "force_tol": 1e-13 });
    let mut lin = b.clone();
    lin["solver"] = json!({ "method": "linear", "order": 3 });
    let scene = |sep: [i64; 2], spec: &Value| {
        let mut s = spec.clone();
        s["dipoles"]
            .as_array_mut()
            .unwrap()
            .push(json!({ "offset": { "of": 0, "d_x": sep[0], "d_y": sep[1] }, "force": 0.004 }));
        s["interaction"] = json!(true);
        s
    };
    let r = study::run(
        &expand(
            json!({ "base": b, "axes": { "separation": [[8, 0], [0, 8]] },
            "map": { "radius": 9, "order": 3 },
            "scenes": [scene([8, 0], &lin), scene([8, 0], &b)],
            "observables": ["e_int", "e_int_corrected"] }),
        ),
        &mut Quiet,
    );
    let map = &r.maps[0];
    // A complete lattice: the spectral inverse, no factorisation.
    assert_eq!((map.order, map.factorizations), (3, 0));
    let at = |x: i64, y: i64| {
        let e = map
            .entries
            .iter()
            .find(|e| (e.d_x, e.d_y) == (x, y))
            .unwrap();
        (e.e_int.unwrap(), e.e_int_corrected.unwrap())
    };
    for sep in [[8, 0], [0, 8]] {
        let (_, l, c) = e_int_three_ways(0.004, sep);
        let (ml, mc) = at(sep[0], sep[1]);
        assert!(rel(ml, l) < 1e-9, "{sep:?}: map {ml} scene {l}");
        // Central differences along different directions: equal to ~1e-8
        // of the correction.
        assert!(
            (mc - c).abs() < 1e-6 * (c - l).abs(),
            "{sep:?}: map {mc} scene {c}"
        );
    }
    let checks = &r.linear_vs_nonlinear;
    let maps: Vec<_> = checks.iter().filter(|c| c.source == "map").collect();
    // Both axis rows and the explicit newton scene at (8, 0).
    assert_eq!(maps.len(), 3, "{checks:?}");
    for c in &maps {
        let q = c.relative_difference_corrected.unwrap();
        assert!(q < 1e-4 && q < 0.01 * c.relative_difference, "{c:?}");
    }
    let rows: Vec<_> = checks.iter().filter(|c| c.source == "row").collect();
    // On a diluted network (a back-substitution per offset, no translation)
    // the map's third-order values equal the order-3 scenes too.
    let mut d = base(32, 0.9);
    d["solver"] = json!({ "method": "linear", "order": 3 });
    let r = study::run(
        &expand(
            json!({ "base": d, "axes": { "separation": [[8, 0], [0, 8], [5, 3]] },
            "map": { "radius": 9 }, "observables": ["e_int", "e_int_corrected"] }),
        ),
        &mut Quiet,
    );
    assert_eq!((r.maps[0].order, r.maps[0].factorizations), (3, 1));
    assert!(r.maps[0].solves > 100, "{}", r.maps[0].solves);
    for row in &r.rows {
        let sep = row.axes["separation"].as_array().unwrap();
        let e = r.maps[0]
            .entries
            .iter()
            .find(|e| json!([e.d_x, e.d_y]) == json!(sep))
            .unwrap();
        let (l, c) = (
            row.values["e_int"].unwrap(),
            row.values["e_int_corrected"].unwrap(),
        );
        assert!(rel(e.e_int.unwrap(), l) < 1e-9, "{sep:?}");
        assert!(
            (e.e_int_corrected.unwrap() - c).abs() < 1e-6 * (c - l).abs(),
            "{sep:?}: {e:?} vs {c}"
        );
        assert!(rel(c, l) > 1e-4, "{sep:?}: a real correction");
    }
    // The linear scene (row 2) against the axis row and the explicit
    // newton scene (rows 0 and 3: the same scene).
    assert_eq!(rows.len(), 2, "{checks:?}");
    for (c, row) in rows.iter().zip([0, 3]) {
        assert_eq!((c.linear_row, c.row), (Some(2), row));
        assert!(c.relative_difference_corrected.unwrap() < 1e-5, "{c:?}");
    }
}

#[test]
fn interaction_map_equals_linear_sweeps_on_both_axes() {
    let mut b = base(32, 1.0);
    b["solver"] = json!({ "method": "linear" });
    let m = study::run(
        &expand(json!({ "base": b, "map": { "radius": 10 } })),
        &mut Quiet,
    );
    assert!(m.rows.is_empty());
    let map = &m.maps[0];
    assert_eq!(map.factorizations, 0);
    // Every offset within the radius, except the origin.
    assert!(map.entries.len() > 300, "{}", map.entries.len());
    let wx =
        expand(json!({ "base": b, "axes": { "d_x": [5, 6, 8, 10] }, "observables": ["e_int"] }));
    let wy =
        expand(json!({ "base": b, "axes": { "d_y": [4, 6, 8, 10] }, "observables": ["e_int"] }));
    let (sx, sy) = (study::run(&wx, &mut Quiet), study::run(&wy, &mut Quiet));
    for (r, p) in sx
        .rows
        .iter()
        .chain(&sy.rows)
        .zip(wx.points.iter().chain(&wy.points))
    {
        let o = p.spec.dipoles[1].offset.as_ref().unwrap();
        let e = map
            .entries
            .iter()
            .find(|e| e.d_x == o.d_x && e.d_y == o.d_y)
            .unwrap();
        let (a, b) = (e.e_int.unwrap(), r.values["e_int"].unwrap());
        assert!(
            ((a - b) / b).abs() < 1e-8,
            "({}, {}): map {a} sweep {b}",
            o.d_x,
            o.d_y
        );
    }
    // Symmetry of the map: (d_x, 0) and (-d_x, 0) are the same interaction.
    let at = |x: i64, y: i64| {
        map.entries
            .iter()
            .find(|e| e.d_x == x && e.d_y == y)
            .unwrap()
            .e_int
            .unwrap()
    };
    assert!((at(6, 0) - at(-6, 0)).abs() <= 1e-9 * at(6, 0).abs());
    // Map plus nonlinear rows in one study: the linear error is reported.
    let mut nb = base(32, 1.0);
    nb["dipoles"][0]["force"] = json!(0.002);
    let both = study::run(
        &expand(
            json!({ "base": nb, "axes": { "d_x": [8] }, "map": { "radius": 9 },
        "observables": ["e_int"] }),
        ),
        &mut Quiet,
    );
    assert_eq!(both.linear_vs_nonlinear.len(), 1);
    let c = &both.linear_vs_nonlinear[0];
    assert_eq!((c.d_x, c.d_y, c.method), (8, 0, "newton"));
    assert!(c.relative_difference < 1e-3, "{c:?}");
}

async fn post_sweep(api: &Api, body: &Value) -> reqwest::Response {
    post_sweep_to(api, "", body).await
}

async fn post_sweep_to(api: &Api, query: &str, body: &Value) -> reqwest::Response {
    api.client
        .post(format!("{}/v1/sweeps{query}", api.base))
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .unwrap()
}

#[tokio::test]
async fn sweep_over_http_end_to_end() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    // Invalid axes: 422 naming the axis.
    let r = post_sweep(
        &api,
        &json!({ "base": base(16, 1.0), "axes": { "colour": ["red"] } }),
    )
    .await;
    let st = r.status().as_u16();
    assert_error(
        st,
        &r.json().await.unwrap(),
        422,
        "validation_failed",
        Some("axes.colour"),
    );
    let r = post_sweep(
        &api,
        &json!({ "base": base(16, 1.0), "axes": { "p": [1, 0.5, 2] } }),
    )
    .await;
    let st = r.status().as_u16();
    assert_error(
        st,
        &r.json().await.unwrap(),
        422,
        "validation_failed",
        Some("axes.p[2]"),
    );

    let spec = json!({ "base": base(16, 0.9), "axes": { "seed": [1, 2], "d_x": [4, 6] },
        "observables": ["e_int", "delta_n_tensile", "delta_d"] });
    let r = post_sweep(&api, &spec).await;
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.unwrap();
    let id = v["id"].as_str().unwrap().to_string();
    assert_eq!(v["points"], 4);
    let deadline = Instant::now() + Duration::from_secs(60);
    let done = loop {
        let s = sweep_status(&api, &id).await;
        let c = &s["counts"];
        let sum: i64 = ["queued", "running", "succeeded", "failed", "cancelled"]
            .iter()
            .map(|k| c[k].as_i64().unwrap())
            .sum();
        assert_eq!(sum, 4, "{s}");
        if s["status"] == "succeeded" {
            break s;
        }
        assert!(Instant::now() < deadline, "{s}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(done["counts"]["succeeded"], 4);
    assert_eq!(done["progress"], 1.0);
    assert_eq!(done["cache"]["solves_requested"], 12);
    assert_eq!(done["cache"]["solves_done"], 10);
    let res: Value = api
        .get(&format!("/v1/sweeps/{id}/results"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(res["rows"].as_array().unwrap().len(), 4);
    assert_eq!(res["ensembles"].as_array().unwrap().len(), 2);
    assert_eq!(res["cache"]["cache_hits"], 2);
    // Same numbers as the library (and hence `fibernet sweep`).
    let local = study::run(&study::from_value(spec.clone()).unwrap(), &mut Quiet);
    for (a, b) in res["rows"].as_array().unwrap().iter().zip(&local.rows) {
        let (x, y) = (
            a["values"]["e_int"].as_f64().unwrap(),
            b.values["e_int"].unwrap(),
        );
        assert!((x - y).abs() <= 1e-14 * y.abs(), "{x} vs {y}");
    }
    let r = api
        .get(&format!("/v1/sweeps/{id}/results?format=csv"))
        .await;
    assert!(r.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("text/csv"));
    let csv = r.text().await.unwrap();
    assert_eq!(csv.lines().count(), 5);
    assert!(csv.starts_with("index,seed,d_x,converged,e_int,delta_n_tensile,delta_d"));
    let ens = api
        .get(&format!(
            "/v1/sweeps/{id}/results?format=csv&table=ensembles"
        ))
        .await
        .text()
        .await
        .unwrap();
    assert_eq!(ens.lines().count(), 3);

    // The same sweep again is served from this one, byte for byte; with
    // `reuse=false` it runs again, to the same numbers.
    let r = post_sweep(&api, &spec).await;
    assert_eq!(r.status(), 202);
    let again: Value = r.json().await.unwrap();
    assert_eq!(again["status"], "queued");
    let again = again["id"].as_str().unwrap().to_string();
    let s = wait_succeeded(&api, &again).await;
    assert_eq!(s["reused_from"], id.as_str(), "{s}");
    assert_eq!(
        (&s["counts"], &s["cache"]),
        (&done["counts"], &done["cache"])
    );
    assert_eq!(
        results_text(&api, &again).await,
        results_text(&api, &id).await
    );
    let pics = api
        .get(&format!("/v1/sweeps/{again}/interaction.svg"))
        .await;
    assert_eq!(pics.status(), 200);
    let r = post_sweep_to(&api, "?reuse=false", &spec).await;
    let own = sweep_id(r).await;
    let s = wait_succeeded(&api, &own).await;
    assert!(s["reused_from"].is_null(), "{s}");
    let rows = |t: String| {
        let mut v: Value = serde_json::from_str(&t).unwrap();
        for row in v["rows"].as_array_mut().unwrap() {
            row.as_object_mut().unwrap().remove("wall_ms");
        }
        v["rows"].clone()
    };
    assert_eq!(
        rows(results_text(&api, &own).await),
        rows(results_text(&api, &id).await)
    );
    let r = post_sweep_to(&api, "?reuse=yes", &spec).await;
    let st = r.status().as_u16();
    assert_error(
        st,
        &r.json().await.unwrap(),
        422,
        "validation_failed",
        Some("reuse"),
    );

    // Deleting a source hands its result to the first sweep served from
    // it, which then serves the others; a served sweep goes alone.
    let mut served = Vec::new();
    for _ in 0..2 {
        let s = sweep_id(post_sweep(&api, &spec).await).await;
        let t = wait_succeeded(&api, &s).await;
        assert_eq!(t["reused_from"], own.as_str(), "the newest solve: {t}");
        served.push(s);
    }
    let text = results_text(&api, &own).await;
    let id_text = results_text(&api, &id).await;
    let (s, body) = api.delete(&format!("/v1/sweeps/{own}")).await;
    assert_eq!(s, 200, "{body}");
    assert_eq!(body, json!({"id": own, "deleted": true, "heir": served[0]}));
    for path in ["", "/results", "/interaction.svg"] {
        let r = api.get(&format!("/v1/sweeps/{own}{path}")).await;
        assert_eq!(r.status(), 404, "{path}");
    }
    assert!(sweep_status(&api, &served[0]).await["reused_from"].is_null());
    assert_eq!(
        sweep_status(&api, &served[1]).await["reused_from"],
        served[0].as_str()
    );
    for s in &served {
        assert_eq!(results_text(&api, s).await, text, "byte for byte");
        let pics = api.get(&format!("/v1/sweeps/{s}/interaction.svg")).await;
        assert_eq!(pics.status(), 200);
    }
    let (s, body) = api.delete(&format!("/v1/sweeps/{again}")).await;
    assert_eq!((s, body), (200, json!({"id": again, "deleted": true})));
    assert_eq!(
        results_text(&api, &id).await,
        id_text,
        "its source keeps it"
    );

    // Cancel a whole sweep; it can be deleted only once it has stopped.
    let big =
        json!({ "base": base(32, 0.9), "axes": { "seed": [1, 2, 3, 4], "d_x": [6, 8, 10, 12] } });
    let r = post_sweep(&api, &big).await;
    let id: String = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .into();
    let (s, body) = api.delete(&format!("/v1/sweeps/{id}")).await;
    assert_error(s, &body, 409, "conflict", None);
    let c = api.post(&format!("/v1/sweeps/{id}/cancel")).await;
    assert!(c.status() == 200 || c.status() == 202);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let s = sweep_status(&api, &id).await;
        if s["status"] == "cancelled" {
            assert!(s["counts"]["cancelled"].as_i64().unwrap() > 0);
            break;
        }
        assert!(Instant::now() < deadline, "{s}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let (s, body) = api.delete(&format!("/v1/sweeps/{id}")).await;
    assert_eq!(s, 200, "{body}");
    let (s, body) = api.delete(&format!("/v1/sweeps/{id}")).await;
    assert_error(s, &body, 404, "not_found", None);
    assert_eq!(
        api.get("/v1/sweeps/00000000-0000-0000-0000-000000000000")
            .await
            .status(),
        404
    );
}

async fn sweep_status(api: &Api, id: &str) -> Value {
    api.get(&format!("/v1/sweeps/{id}"))
        .await
        .json()
        .await
        .unwrap()
}

async fn wait_succeeded(api: &Api, id: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let s = sweep_status(api, id).await;
        if s["status"] == "succeeded" {
            return s;
        }
        assert!(Instant::now() < deadline, "{s}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn results_text(api: &Api, id: &str) -> String {
    let r = api.get(&format!("/v1/sweeps/{id}/results")).await;
    assert_eq!(r.status(), 200);
    r.text().await.unwrap()
}

async fn sweep_id(r: reqwest::Response) -> String {
    assert_eq!(r.status(), 202);
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string()
}

#[tokio::test]
async fn a_twin_of_a_running_sweep_waits_and_is_served_by_it() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let spec = json!({ "base": base(32, 0.9), "axes": { "seed": [1, 2, 3], "d_x": [6, 8, 10] } });
    let first = sweep_id(post_sweep(&api, &spec).await).await;
    let deadline = Instant::now() + Duration::from_secs(60);
    while sweep_status(&api, &first).await["status"] == "queued" {
        assert!(Instant::now() < deadline);
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let twin = sweep_id(post_sweep(&api, &spec).await).await;
    let t = loop {
        let t = sweep_status(&api, &twin).await;
        let f = sweep_status(&api, &first).await;
        if f["status"] == "running" {
            // Read before `f`: then `first` was running too.
            assert_eq!(t["status"], "queued", "{t}");
        }
        if t["status"] == "succeeded" {
            break t;
        }
        assert!(Instant::now() < deadline, "{t}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    assert_eq!(t["reused_from"], first.as_str(), "{t}");
    assert_eq!(t["attempts"], 0, "never claimed: {t}");
    assert_eq!(t["points_done"], 9);
    assert_eq!(
        results_text(&api, &twin).await,
        results_text(&api, &first).await
    );
}
