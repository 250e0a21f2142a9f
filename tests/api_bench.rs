//! Load benchmark, not a test (ignored by default):
//!
//!     cargo test --release --test api_bench -- --ignored --nocapture
//!
//! Measures submissions per second (50 concurrent clients, small scenes)
//! and status-poll latency p50/p99 under 100 concurrent pollers.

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
