//! Load benchmark, not a test (ignored by default):
//!
//!     cargo test --release --test api_bench -- --ignored --nocapture
//!
//! Measures submissions per second (50 concurrent clients, small scenes)
//! and status-poll latency p50/p99 under 100 concurrent pollers; and the
//! studies of issue 5 through the real service (`bench_study_*`: Figs. 10
//! and 11, the interaction map against its points one by one; run them
//! with `--test-threads=1` so they do not share the cores).

mod common;

use std::time::{Duration, Instant};

use common::*;
use serde_json::json;

fn percentile(sorted: &[Duration], q: f64) -> Duration {
    sorted[((sorted.len() as f64 - 1.0) * q).round() as usize]
}

#[tokio::test(flavor = "multi_thread")]
#[ignore]
async fn bench_submit_and_poll() {
    let app = spawn_app().await;
    let api = Api::from(&app);

    let submissions = 1000;
    let clients = 50;
    let t = Instant::now();
    let mut set = tokio::task::JoinSet::new();
    for c in 0..clients {
        let api = api.clone();
        set.spawn(async move {
            let mut ids = Vec::new();
            for k in (c..submissions).step_by(clients) {
                let spec = json!({"network": {"size": 8, "seed": k},
                                  "dipoles": [{"nodes": [34, 36]}], "loading": {"steps": 1}});
                ids.push(api.submit(&spec).await);
            }
            ids
        });
    }
    let mut ids = Vec::new();
    while let Some(r) = set.join_next().await {
        ids.extend(r.unwrap());
    }
    let elapsed = t.elapsed();
    println!(
        "submissions: {} in {:.2} s = {:.0}/s ({clients} concurrent clients, workers solving meanwhile)",
        ids.len(),
        elapsed.as_secs_f64(),
        ids.len() as f64 / elapsed.as_secs_f64()
    );

    let pollers = 100;
    let run_for = Duration::from_secs(5);
    let mut set = tokio::task::JoinSet::new();
    for p in 0..pollers {
        let api = api.clone();
        let id = ids[p % ids.len()].clone();
        set.spawn(async move {
            let mut lat = Vec::new();
            let end = Instant::now() + run_for;
            while Instant::now() < end {
                let t = Instant::now();
                let r = api.get(&format!("/v1/jobs/{id}")).await;
                assert_eq!(r.status(), 200);
                let _ = r.bytes().await.unwrap();
                lat.push(t.elapsed());
            }
            lat
        });
    }
    let mut lat = Vec::new();
    while let Some(r) = set.join_next().await {
        lat.extend(r.unwrap());
    }
    lat.sort();
    println!(
        "status polls: {} in {:?} by {pollers} pollers = {:.0}/s; p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms",
        lat.len(),
        run_for,
        lat.len() as f64 / run_for.as_secs_f64(),
        percentile(&lat, 0.5).as_secs_f64() * 1e3,
        percentile(&lat, 0.99).as_secs_f64() * 1e3,
        lat.last().unwrap().as_secs_f64() * 1e3,
    );
}

// ---------------------------------------------------------------------------
// Studies through the service (issue 5, "Measure"): the real binary
// (`fibernet serve`, SQLite file), HTTP only, end to end from POST to the
// downloaded results.
//
//     cargo test --release --test api_bench -- --ignored --nocapture study

fn example(name: &str) -> serde_json::Value {
    let path = format!("{}/examples/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).expect("example")).expect("json")
}

/// Submits a sweep, polls it to the end, downloads its results; returns
/// (end-to-end wall time, results document).
async fn run_sweep(api: &Api, spec: &serde_json::Value) -> (Duration, serde_json::Value) {
    let t = Instant::now();
    let r = api
        .client
        .post(format!("{}/v1/sweeps", api.base))
        .header("content-type", "application/json")
        .body(spec.to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    let id = r.json::<serde_json::Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    loop {
        let s: serde_json::Value = api
            .get(&format!("/v1/sweeps/{id}"))
            .await
            .json()
            .await
            .unwrap();
        match s["status"].as_str().unwrap() {
            "succeeded" => break,
            "failed" | "cancelled" => panic!("sweep ended: {s}"),
            _ => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
    let res: serde_json::Value = api
        .get(&format!("/v1/sweeps/{id}/results"))
        .await
        .json()
        .await
        .unwrap();
    (t.elapsed(), res)
}

fn report(name: &str, wall: Duration, res: &serde_json::Value) {
    let c = &res["cache"];
    let rows = res["rows"].as_array().unwrap();
    let converged = rows.iter().filter(|r| r["converged"] == true).count();
    println!(
        "{name}: {} points ({converged} converged) in {:.1} s end to end (runner {:.1} s); \
         sub-solves requested {}, done {}, cache hits {} ({} exact, {} translated)",
        rows.len(),
        wall.as_secs_f64(),
        res["wall_ms"].as_f64().unwrap() / 1e3,
        c["solves_requested"],
        c["solves_done"],
        c["cache_hits"],
        c["exact_hits"],
        c["translated_hits"],
    );
    for r in rows.iter().filter(|r| r["converged"] != true) {
        println!("  not converged: point {} {}", r["index"], r["axes"]);
    }
}

async fn server() -> (tempfile::TempDir, ServerProcess) {
    let dir = tempfile::tempdir().unwrap();
    let s = start_server_process(&dir.path().join("bench.db"), &[]).await;
    (dir, s)
}

#[tokio::test(flavor = "multi_thread")]
#[ignore]
async fn bench_study_fig11() {
    let (_dir, srv) = server().await;
    let spec = example("fig11_sweep.json");
    let (wall, res) = run_sweep(&srv.api, &spec).await;
    report("Fig. 11 (p = 1, 18 separations)", wall, &res);
    let n = res["rows"].as_array().unwrap().len();
    assert_eq!(n, 18);
    assert_eq!(res["cache"]["solves_requested"], 3 * n);
    // p = 1: one single-dipole solve for the whole study.
    assert_eq!(res["cache"]["solves_done"], n + 1);
}

#[tokio::test(flavor = "multi_thread")]
#[ignore]
async fn bench_study_fig10() {
    let (_dir, srv) = server().await;
    let spec = example("fig10_sweep.json");
    let (wall, res) = run_sweep(&srv.api, &spec).await;
    report("Fig. 10 (p = 0.8, 4 seeds x 9 d_y)", wall, &res);
    let n = res["rows"].as_array().unwrap().len();
    assert_eq!(n, 36);
    assert_eq!(res["cache"]["solves_requested"], 3 * n);
    // Per seed: dipole 1 alone once, 9 pairs, 9 of dipole 2 alone.
    assert_eq!(res["cache"]["solves_done"], 4 * (1 + 9 + 9));
}

/// The Fig. 11 map (R = 24, linear) as one sweep, against the same kind of
/// point done one by one: each axis offset as its own linear interaction
/// job (three linear solves), then extrapolated to the map's offsets.
#[tokio::test(flavor = "multi_thread")]
#[ignore]
async fn bench_study_map_vs_one_by_one() {
    let (_dir, srv) = server().await;
    let api = &srv.api;
    let full = example("fig11_map.json");
    let mut base = full["base"].clone();
    base["solver"] = json!({ "method": "linear" });
    for order in [1, 3] {
        let spec = json!({ "base": base, "map": { "radius": 24, "order": order } });
        let (wall, res) = run_sweep(api, &spec).await;
        let m = &res["maps"][0];
        let n = m["entries"].as_array().unwrap().len();
        println!(
            "map (order {order}): {n} offsets in {:.2} s end to end; map {:.2} s \
             ({:.2} ms/offset; K^+ in {:.0} ms, {} factorisations, {} solves)",
            wall.as_secs_f64(),
            m["wall_ms"].as_f64().unwrap() / 1e3,
            m["wall_ms"].as_f64().unwrap() / n as f64,
            m["factor_ms"].as_f64().unwrap(),
            m["factorizations"],
            m["solves"],
        );
    }
    let seps = full["axes"]["separation"].as_array().unwrap().clone();
    let (wall_map, map_res) =
        run_sweep(api, &json!({ "base": base, "map": { "radius": 24 } })).await;
    let entries = map_res["maps"][0]["entries"].as_array().unwrap().clone();
    let t = Instant::now();
    for sep in &seps {
        let mut spec = base.clone();
        spec["dipoles"]
            .as_array_mut()
            .unwrap()
            .push(json!({ "offset": { "of": 0, "d_x": sep[0], "d_y": sep[1] }, "force": 0.4 }));
        spec["interaction"] = json!(true);
        let id = api.submit(&spec).await;
        api.wait_status(&id, "succeeded", Duration::from_secs(120))
            .await;
        let r: serde_json::Value = api
            .get(&format!("/v1/jobs/{id}/result"))
            .await
            .json()
            .await
            .unwrap();
        let e = r["interaction"]["energy"].as_f64().unwrap();
        let m = entries
            .iter()
            .find(|x| x["d_x"] == sep[0] && x["d_y"] == sep[1])
            .unwrap()["e_int"]
            .as_f64()
            .unwrap();
        assert!((e - m).abs() <= 1e-8 * m.abs(), "{sep}: job {e} map {m}");
    }
    let per = t.elapsed().as_secs_f64() / seps.len() as f64;
    println!(
        "one by one: {} linear interaction jobs in {:.1} s = {:.2} s per offset; \
         the map's {} offsets one by one would take ~{:.0} s against {:.2} s for the map \
         (x{:.0})",
        seps.len(),
        t.elapsed().as_secs_f64(),
        per,
        entries.len(),
        per * entries.len() as f64,
        wall_map.as_secs_f64(),
        per * entries.len() as f64 / wall_map.as_secs_f64()
    );
    let (wall, res) = run_sweep(
        api,
        &json!({ "base": base, "axes": full["axes"], "observables": ["e_int"] }),
    )
    .await;
    report("the same axis offsets as one linear sweep", wall, &res);
}
