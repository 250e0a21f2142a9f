//! The HTTP service against a real server on a random port with a fresh
//! SQLite file (and, for the crash test, the real binary).

mod common;

use std::collections::HashSet;
use std::io::Read;
use std::time::Duration;

use common::*;
use serde_json::{json, Value};

const SHORT: Duration = Duration::from_secs(30);

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submit_poll_result_matches_cli() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let spec = small_spec();
    let r = api.submit_raw(&spec.to_string()).await;
    assert_eq!(r.status(), 202);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    assert!(r.headers().contains_key("x-request-id"));
    let created: Value = r.json().await.unwrap();
    assert_eq!(created["status"], "queued");
    let id = created["id"].as_str().unwrap();
    assert_eq!(location, format!("/v1/jobs/{id}"));
    uuid::Uuid::parse_str(id).expect("id is a uuid");

    let job = api.wait_status(id, "succeeded", SHORT).await;
    assert!(job["finished_at"].is_string());
    assert_eq!(job["attempts"], 1);
    assert!(job["progress"]["iteration"].as_u64().is_some(), "{job}");

    let r = api.get(&format!("/v1/jobs/{id}/result")).await;
    assert_eq!(r.status(), 200);
    assert!(r.headers()["content-type"]
        .to_str()
        .unwrap()
        .starts_with("application/json"));
    let mut served: Value = serde_json::from_str(&r.text().await.unwrap()).unwrap();
    assert_eq!(served["fibernet"]["spec_hash"], job["spec_hash"]);
    // The result names the commit built (build.rs), as git sees the
    // checkout: marked dirty while the binary's inputs differ from it.
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let dirty = git(&[
        &["status", "--porcelain", "--"][..],
        &fibernet::COMMIT_INPUTS[..],
    ]
    .concat())
    .is_some_and(|s| !s.is_empty());
    let head =
        git(&["rev-parse", "--short=12", "HEAD"])
            .map(|h| if dirty { format!("{h}-dirty") } else { h });
    assert_eq!(
        served["fibernet"]["commit"],
        json!(head),
        "{}",
        served["fibernet"]
    );
    assert_eq!(served["fibernet"]["build"], fibernet::build_key().as_str());
    let mut cli = solve_cli(&spec);
    strip_timing(&mut served);
    strip_timing(&mut cli);
    assert_eq!(served, cli, "service result differs from `fibernet solve`");
}

/// A scene solved twice (its linkage drawn taut the first time) ends with
/// the second attempt's progress, and its result, with the first attempt's
/// cost, is the CLI's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_solve_made_again_reports_its_attempt() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let spec = taut_linkage_spec(0.9).0;
    let id = api.submit(&spec).await;
    let job = api.wait_status(&id, "succeeded", SHORT).await;
    assert_eq!(job["progress"]["attempt"], 1, "{job}");
    assert_eq!(job["progress"]["step"], 10, "{job}");
    let r = api.get(&format!("/v1/jobs/{id}/result")).await;
    let mut served: Value = serde_json::from_str(&r.text().await.unwrap()).unwrap();
    assert!(served["solver"]["discarded"]["iterations"].as_u64() > Some(0));
    assert_eq!(served["network"]["linkage_nodes"], 0);
    let mut cli = solve_cli(&spec);
    strip_timing(&mut served);
    strip_timing(&mut cli);
    assert_eq!(served, cli);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn strains_are_gzipped_and_clusters_served() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let id = api.submit(&small_spec()).await;
    api.wait_status(&id, "succeeded", SHORT).await;

    // A client that does not decompress, to see the wire.
    let raw = reqwest::Client::builder().no_gzip().build().unwrap();
    let r = raw
        .get(app.url(&format!("/v1/jobs/{id}/strains")))
        .header("accept-encoding", "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-encoding"], "gzip");
    let bytes = r.bytes().await.unwrap();
    let mut text = String::new();
    flate2::read::GzDecoder::new(&bytes[..])
        .read_to_string(&mut text)
        .expect("valid gzip");
    let strains: Value = serde_json::from_str(&text).unwrap();
    let bonds = strains["bonds"].as_array().unwrap();
    assert_eq!(bonds.len(), 768, "full L=16 lattice");
    assert_eq!(strains["eps"].as_array().unwrap().len(), bonds.len());

    let c: Value = api
        .get(&format!("/v1/jobs/{id}/clusters"))
        .await
        .json()
        .await
        .unwrap();
    let tensile = c["tensile"].as_array().expect("tensile set");
    let compressive = c["compressive"].as_array().expect("compressive set");
    // A contractile dipole pulls its nodes together: both kinds of strain appear.
    assert!(!tensile.is_empty() && !compressive.is_empty(), "{c}");
    // The sets are consistent with the strain field and the result's counts.
    let th = c["strain_threshold"].as_f64().unwrap();
    let eps = strains["eps"].as_array().unwrap();
    let mut loaded = std::collections::BTreeSet::new();
    for (b, e) in bonds.iter().zip(eps) {
        if e.as_f64().unwrap() > th {
            loaded.insert(b[0].as_u64().unwrap());
            loaded.insert(b[1].as_u64().unwrap());
        }
    }
    let result: Value = api
        .get(&format!("/v1/jobs/{id}/result"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        result["clusters"]["tensile"]["n"].as_u64().unwrap() as usize,
        tensile.len(),
        "{c}"
    );
    assert!(
        tensile
            .iter()
            .all(|n| loaded.contains(&n.as_u64().unwrap())),
        "tensile nodes touch tensile bonds"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_validation_error_names_its_field() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let cases: Vec<(Value, &str)> = vec![
        (
            json!({"network": {"size": 15}, "dipoles": [{"nodes": [0, 4]}]}),
            "network.size",
        ),
        (
            json!({"network": {"size": 2}, "dipoles": [{"nodes": [0, 1]}]}),
            "network.size",
        ),
        (
            json!({"network": {"size": 100000}, "dipoles": [{"nodes": [0, 4]}]}),
            "network.size",
        ),
        (
            json!({"network": {"size": 16, "p": 1.5}, "dipoles": [{"nodes": [136, 140]}]}),
            "network.p",
        ),
        (
            json!({"network": {"size": 16, "p": -0.1}, "dipoles": [{"nodes": [136, 140]}]}),
            "network.p",
        ),
        (
            json!({"network": {"size": 16, "kappa_tilde": -1.0}, "dipoles": [{"nodes": [136, 140]}]}),
            "network.kappa_tilde",
        ),
        (
            json!({"network": {"size": 16, "bogus": 1}, "dipoles": [{"nodes": [136, 140]}]}),
            "network.bogus",
        ),
        (
            json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}], "colour": "red"}),
            "colour",
        ),
        (
            json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 256]}]}),
            "dipoles[0].nodes",
        ),
        (
            json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 136]}]}),
            "dipoles[0].nodes",
        ),
        (
            json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140], "force": -1.0}]}),
            "dipoles[0].force",
        ),
        (json!({"network": {"size": 16}, "dipoles": []}), "dipoles"),
        (
            json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}], "loading": {"steps": 0}}),
            "loading.steps",
        ),
        (
            json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}], "solver": {"max_iterations": 0}}),
            "solver.max_iterations",
        ),
        (
            json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}], "interaction": true}),
            "interaction",
        ),
        (
            json!({"network": {"size": "big"}, "dipoles": [{"nodes": [136, 140]}]}),
            "network.size",
        ),
    ];
    for (spec, field) in cases {
        let r = api.submit_raw(&spec.to_string()).await;
        let status = r.status().as_u16();
        let body: Value = r.json().await.expect("error body is JSON");
        assert_error(status, &body, 422, "validation_failed", Some(field));
    }

    for bad in ["{", "not json", "", "{\"network\": }"] {
        let r = api.submit_raw(bad).await;
        let status = r.status().as_u16();
        let body: Value = r.json().await.unwrap();
        assert_error(status, &body, 400, "malformed_json", None);
    }

    let r = app
        .client
        .post(app.url("/v1/jobs"))
        .header("content-type", "text/plain")
        .body(small_spec().to_string())
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    assert_error(
        status,
        &r.json().await.unwrap(),
        415,
        "unsupported_media_type",
        None,
    );

    // Nothing rejected was stored.
    let list: Value = api.get("/v1/jobs").await.json().await.unwrap();
    assert_eq!(list["items"].as_array().unwrap().len(), 0, "{list}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn oversized_body_is_413_in_the_error_shape() {
    // A small limit, so the whole body is written before the server answers
    // (with megabytes the server may close the socket while the client still sends).
    let app = spawn_app_with(|c| c.body_limit = 1024).await;
    let api = Api::from(&app);
    let mut spec = small_spec();
    spec["network"]["removed_bonds"] = json!(vec![[0, 1]; 300]);
    let r = api.submit_raw(&spec.to_string()).await;
    let status = r.status().as_u16();
    assert_error(
        status,
        &r.json().await.unwrap(),
        413,
        "payload_too_large",
        None,
    );
    // Under the limit is fine.
    api.submit(&small_spec()).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_jobs_routes_and_methods_answer_in_the_error_shape() {
    let app = spawn_app_with(|c| c.workers = 1).await;
    let api = Api::from(&app);
    for path in [
        format!("/v1/jobs/{}", uuid::Uuid::new_v4()),
        format!("/v1/jobs/{}/result", uuid::Uuid::new_v4()),
        "/v1/jobs/not-a-uuid".to_string(),
        "/v1/nothing".to_string(),
    ] {
        let r = api.get(&path).await;
        let status = r.status().as_u16();
        assert_error(status, &r.json().await.unwrap(), 404, "not_found", None);
    }
    let r = api
        .post(&format!("/v1/jobs/{}/cancel", uuid::Uuid::new_v4()))
        .await;
    let status = r.status().as_u16();
    assert_error(status, &r.json().await.unwrap(), 404, "not_found", None);

    let r = app.client.delete(app.url("/v1/jobs")).send().await.unwrap();
    let status = r.status().as_u16();
    assert_error(
        status,
        &r.json().await.unwrap(),
        405,
        "method_not_allowed",
        None,
    );

    // Result of an unfinished job, then cancel of a finished one: 409.
    let slow = api.submit(&slow_spec()).await;
    let r = api.get(&format!("/v1/jobs/{slow}/result")).await;
    let status = r.status().as_u16();
    assert_error(status, &r.json().await.unwrap(), 409, "conflict", None);
    let r = api.post(&format!("/v1/jobs/{slow}/cancel")).await;
    assert!(r.status().is_success());
    api.wait_status(&slow, "cancelled", SHORT).await;
    let r = api.get(&format!("/v1/jobs/{slow}/strains")).await;
    let status = r.status().as_u16();
    assert_error(status, &r.json().await.unwrap(), 409, "conflict", None);

    let done = api.submit(&small_spec()).await;
    api.wait_status(&done, "succeeded", SHORT).await;
    let r = api.post(&format!("/v1/jobs/{done}/cancel")).await;
    let status = r.status().as_u16();
    assert_error(status, &r.json().await.unwrap(), 409, "conflict", None);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancel_queued_and_running_jobs() {
    let app = spawn_app_with(|c| c.workers = 1).await;
    let api = Api::from(&app);
    let busy = api.submit(&slow_spec()).await;
    api.wait_status(&busy, "running", SHORT).await;
    let queued = api.submit(&small_spec()).await;
    assert_eq!(api.job(&queued).await["status"], "queued");

    let r = api.post(&format!("/v1/jobs/{queued}/cancel")).await;
    assert_eq!(r.status(), 200);
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["status"], "cancelled");
    // Cancelling again is a no-op, not an error.
    assert_eq!(
        api.post(&format!("/v1/jobs/{queued}/cancel"))
            .await
            .status(),
        200
    );

    // The running job reports progress before we stop it.
    let running = api
        .wait_for(&busy, SHORT, |j| {
            j["progress"]["iteration"].as_u64().is_some()
        })
        .await;
    assert_eq!(running["status"], "running");
    let r = api.post(&format!("/v1/jobs/{busy}/cancel")).await;
    assert_eq!(r.status(), 202);
    let j: Value = r.json().await.unwrap();
    assert_eq!(j["cancel_requested"], true);
    // Within an iteration, not at the end of the (many-second) solve.
    api.wait_status(&busy, "cancelled", Duration::from_secs(5))
        .await;

    // The worker is free again, and the cancelled queued job never ran.
    let next = api.submit(&small_spec()).await;
    api.wait_status(&next, "succeeded", SHORT).await;
    let q = api.job(&queued).await;
    assert_eq!(q["status"], "cancelled");
    assert!(q["started_at"].is_null(), "{q}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_over_its_time_limit_fails() {
    let app = spawn_app_with(|c| c.job_time_limit = Duration::from_millis(300)).await;
    let api = Api::from(&app);
    let id = api.submit(&slow_spec()).await;
    let j = api.wait_status(&id, "failed", SHORT).await;
    assert_eq!(j["error"], "time limit exceeded");
    let small = api.submit(&small_spec()).await;
    api.wait_status(&small, "succeeded", SHORT).await;
    // A failed job can be deleted like any finished one.
    let (s, body) = api.delete(&format!("/v1/jobs/{id}")).await;
    assert_eq!(s, 200, "{body}");
    assert_eq!(api.get(&format!("/v1/jobs/{id}")).await.status(), 404);
}

/// The ids of a page of `GET /v1/jobs`, in order.
async fn listed_ids(api: &Api, path: &str) -> Vec<String> {
    let page: Value = api.get(path).await.json().await.unwrap();
    page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn list_is_newest_first_filtered_and_paginated() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let mut ids = Vec::new();
    for seed in 1..=5 {
        let spec = json!({"network": {"size": 8, "seed": seed, "p": 0.9}, "dipoles": [{"nodes": [34, 36]}]});
        ids.push(api.submit(&spec).await);
    }
    for id in &ids {
        api.wait_status(id, "succeeded", SHORT).await;
    }
    let mut seen = Vec::new();
    let mut cursor: Option<String> = None;
    let mut pages = 0;
    loop {
        let path = match &cursor {
            Some(c) => format!("/v1/jobs?limit=2&cursor={c}"),
            None => "/v1/jobs?limit=2".into(),
        };
        let page: Value = api.get(&path).await.json().await.unwrap();
        pages += 1;
        for j in page["items"].as_array().unwrap() {
            seen.push(j["id"].as_str().unwrap().to_string());
        }
        match page["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_string()),
            None => break,
        }
    }
    assert_eq!(pages, 3);
    let newest_first: Vec<String> = ids.iter().rev().cloned().collect();
    assert_eq!(seen, newest_first);

    let count = |v: Value| v["items"].as_array().unwrap().len();
    assert_eq!(
        count(
            api.get("/v1/jobs?status=succeeded")
                .await
                .json()
                .await
                .unwrap()
        ),
        5
    );
    assert_eq!(
        count(
            api.get("/v1/jobs?status=queued")
                .await
                .json()
                .await
                .unwrap()
        ),
        0
    );
    let third = api.job(&ids[2]).await;
    let t = third["created_at"].as_str().unwrap();
    let older = listed_ids(&api, &format!("/v1/jobs?created_before={t}")).await;
    assert_eq!(older, [ids[1].as_str(), ids[0].as_str()]);
    let newer: Value = api
        .get(&format!("/v1/jobs?created_after={t}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(count(newer), 2);

    for (q, field) in [
        ("status=done", "status"),
        ("limit=0", "limit"),
        ("cursor=abc", "cursor"),
        ("created_after=yesterday", "created_after"),
        ("spec_hash=abc", "spec_hash"),
    ] {
        let r = api.get(&format!("/v1/jobs?{q}")).await;
        let status = r.status().as_u16();
        assert_error(
            status,
            &r.json().await.unwrap(),
            422,
            "validation_failed",
            Some(field),
        );
    }

    // By scene: the third seed's job alone, and then also its copy.
    let hash = third["spec_hash"].as_str().unwrap().to_string();
    let again = api.submit(&third["spec"]).await;
    api.wait_status(&again, "succeeded", SHORT).await;
    let path = format!("/v1/jobs?spec_hash={}", hash.to_uppercase());
    assert_eq!(
        listed_ids(&api, &path).await,
        [again.as_str(), ids[2].as_str()]
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_concurrent_submissions_all_complete_once() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let mut set = tokio::task::JoinSet::new();
    for k in 0..200u64 {
        let api = api.clone();
        set.spawn(async move {
            let spec = json!({"network": {"size": 8, "seed": k, "p": 0.95},
                              "dipoles": [{"nodes": [34, 36]}], "loading": {"steps": 2}});
            api.submit(&spec).await
        });
    }
    let mut ids = HashSet::new();
    while let Some(id) = set.join_next().await {
        assert!(ids.insert(id.unwrap()), "duplicate id");
    }
    assert_eq!(ids.len(), 200);

    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    let listed = loop {
        let mut all = Vec::new();
        let mut cursor = String::new();
        loop {
            let page: Value = api
                .get(&format!("/v1/jobs?limit=500{cursor}"))
                .await
                .json()
                .await
                .unwrap();
            all.extend(page["items"].as_array().unwrap().iter().cloned());
            match page["next_cursor"].as_str() {
                Some(c) => cursor = format!("&cursor={c}"),
                None => break,
            }
        }
        if all.iter().all(|j| j["status"] == "succeeded") {
            break all;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "jobs did not all finish"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let listed_ids: HashSet<String> = listed
        .iter()
        .map(|j| j["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(listed.len(), 200, "no extra rows");
    assert_eq!(listed_ids, ids, "exactly the submitted jobs");
    assert!(listed.iter().all(|j| j["attempts"] == 1), "each ran once");
    // Every one has its result.
    for id in ids.iter().take(20) {
        assert_eq!(
            api.get(&format!("/v1/jobs/{id}/result")).await.status(),
            200
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn killed_server_resumes_the_job_after_restart() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("x.db");
    let server = start_server_process(&db, &["--workers", "1"]).await;
    let id = server.api.submit(&medium_spec()).await;
    server
        .api
        .wait_for(&id, SHORT, |j| {
            j["status"] == "running" && !j["progress"].is_null()
        })
        .await;
    // A real SIGKILL: no shutdown code runs.
    let mut server = server;
    server.child.kill().unwrap();
    server.child.wait().unwrap();
    drop(server);

    let server = start_server_process(&db, &["--workers", "1"]).await;
    let j = server
        .api
        .wait_status(&id, "succeeded", Duration::from_secs(60))
        .await;
    assert_eq!(j["attempts"], 2, "ran again after the restart: {j}");
    let r: Value = server
        .api
        .get(&format!("/v1/jobs/{id}/result"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(r["solver"]["converged"], true);
}

#[cfg(unix)]
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_returns_running_jobs_to_the_queue() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("x.db");
    let server = start_server_process(&db, &["--workers", "1", "--shutdown-grace", "0"]).await;
    let id = server.api.submit(&slow_spec()).await;
    server.api.wait_status(&id, "running", SHORT).await;
    let mut server = server;
    let pid = server.child.id() as i32;
    // SAFETY: signalling our own child process.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let t = std::time::Instant::now();
    let status = server.child.wait().unwrap();
    assert!(status.success(), "clean exit on SIGTERM: {status:?}");
    assert!(t.elapsed() < Duration::from_secs(10));
    drop(server);

    // Back in the queue, not failed: a restarted server runs it again.
    let server = start_server_process(&db, &["--workers", "1"]).await;
    let j = server.api.job(&id).await;
    assert!(
        matches!(j["status"].as_str(), Some("queued" | "running")),
        "{j}"
    );
    server.api.post(&format!("/v1/jobs/{id}/cancel")).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cors_request_id_and_health() {
    let app = spawn_app().await;
    let r = app
        .client
        .request(reqwest::Method::OPTIONS, app.url("/v1/jobs"))
        .header("origin", "http://dashboard.example")
        .header("access-control-request-method", "POST")
        .header("access-control-request-headers", "content-type")
        .send()
        .await
        .unwrap();
    assert!(r.status().is_success());
    assert_eq!(r.headers()["access-control-allow-origin"], "*");
    // Another origin's page may read and submit, never delete.
    let r = app
        .client
        .request(reqwest::Method::OPTIONS, app.url("/v1/jobs/x"))
        .header("origin", "http://dashboard.example")
        .header("access-control-request-method", "DELETE")
        .send()
        .await
        .unwrap();
    let allowed = r
        .headers()
        .get("access-control-allow-methods")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    assert!(
        allowed.contains("POST") && !allowed.contains("DELETE"),
        "{allowed}"
    );

    let r = app
        .client
        .get(app.url("/healthz"))
        .header("x-request-id", "abc-123")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(
        r.headers()["x-request-id"],
        "abc-123",
        "request id propagated"
    );
    let h: Value = r.json().await.unwrap();
    assert_eq!(h["status"], "ok");
}

/// Two dipoles on L = 16, 6 rows apart, with the interaction analysis.
fn interaction_spec() -> Value {
    json!({"network": {"size": 16, "kappa_tilde": 1e-4},
           "dipoles": [{"nodes": [66, 68]}, {"nodes": [162, 164]}],
           "interaction": true})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn interaction_energies_are_queryable_rows() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let spec = interaction_spec();
    let id = api.submit(&spec).await;
    api.wait_status(&id, "succeeded", SHORT).await;
    let result: Value = api
        .get(&format!("/v1/jobs/{id}/result"))
        .await
        .json()
        .await
        .unwrap();
    let rows: Value = api
        .get("/v1/interactions?p=1&kappa_tilde=1e-4")
        .await
        .json()
        .await
        .unwrap();
    let rows = rows["items"].as_array().unwrap();
    let none: Value = api
        .get("/v1/interactions?kappa_tilde=0.5")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(none["items"].as_array().unwrap().len(), 0);
    let Some(int) = result.get("interaction") else {
        // The core does not report the interaction (yet): no row either.
        assert!(rows.is_empty());
        return;
    };
    assert_eq!(rows.len(), 1, "{rows:?}");
    let row = &rows[0];
    assert_eq!(row["job_id"], id.as_str());
    let num = |v: &Value| v.as_f64().expect("number");
    assert_eq!(num(&row["e_int"]), num(&int["energy"]));
    assert_eq!(num(&row["dn_tensile"]), num(&int["delta_n"]["tensile"]));
    assert_eq!(
        num(&row["dn_compressive"]),
        num(&int["delta_n"]["compressive"])
    );
    assert_eq!(num(&row["dd"]), num(&int["delta_d"]));
    // Centres at rows 4 and 10, same columns: 6 rows apart, sqrt(3)/2 each.
    let d = row["distance"].as_f64().unwrap();
    assert!((d - 6.0 * 3f64.sqrt() / 2.0).abs() < 1e-9, "distance {d}");
    assert!(row["d_x"].as_f64().unwrap().abs() < 1e-9);

    let r = api.get("/v1/interactions?p=high").await;
    let status = r.status().as_u16();
    assert_error(
        status,
        &r.json().await.unwrap(),
        422,
        "validation_failed",
        Some("p"),
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn openapi_drift() {
    let generated = fibernet::service::openapi::document();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json");
    if std::env::var_os("UPDATE_OPENAPI").is_some() {
        std::fs::write(path, &generated).unwrap();
    }
    let committed = std::fs::read_to_string(path).unwrap_or_default();
    assert!(
        committed == generated,
        "openapi/openapi.json is stale: rerun with UPDATE_OPENAPI=1 and commit it"
    );
    let v: Value = serde_json::from_str(&generated).unwrap();
    assert_eq!(v["openapi"], "3.1.0");
    for route in [
        "/v1/jobs",
        "/v1/jobs/{id}",
        "/v1/jobs/{id}/result",
        "/v1/jobs/{id}/strains",
        "/v1/jobs/{id}/clusters",
        "/v1/jobs/{id}/cancel",
        "/healthz",
        "/openapi.json",
    ] {
        assert!(v["paths"].get(route).is_some(), "{route} documented");
    }
    let app = spawn_app().await;
    let served = Api::from(&app)
        .get("/openapi.json")
        .await
        .text()
        .await
        .unwrap();
    assert_eq!(
        served, committed,
        "served document equals the committed one"
    );
}

async fn submit_with(api: &Api, query: &str, spec: &Value) -> reqwest::Response {
    api.client
        .post(format!("{}/v1/jobs{query}", api.base))
        .json(spec)
        .send()
        .await
        .expect("request")
}

async fn documents(api: &Api, id: &str) -> [String; 3] {
    let mut out = [String::new(), String::new(), String::new()];
    for (doc, o) in ["result", "strains", "clusters"].iter().zip(out.iter_mut()) {
        let r = api.get(&format!("/v1/jobs/{id}/{doc}")).await;
        assert_eq!(r.status(), 200, "{doc} of {id}");
        *o = r.text().await.unwrap();
    }
    out
}

/// Waits until job `id` has succeeded, served from `source`: it names
/// `source` and serves its documents byte for byte.
async fn wait_served(api: &Api, id: &str, source: &str) -> Value {
    let j = api.wait_status(id, "succeeded", SHORT).await;
    assert_eq!(j["reused_from"], source, "{j}");
    assert_eq!(
        documents(api, id).await,
        documents(api, source).await,
        "byte for byte"
    );
    j
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spec_solved_before_is_served_from_that_solve() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    // An interaction scene: its interaction row must follow it too.
    let spec = interaction_spec();
    let first = api.submit(&spec).await;
    let a = api.wait_status(&first, "succeeded", SHORT).await;
    assert!(a["reused_from"].is_null(), "{a}");
    let docs = documents(&api, &first).await;

    // The same scene, written otherwise (defaults spelled out, fields in
    // another order): the same canonical spec, so served from `first`.
    let same = json!({"interaction": true, "loading": {"steps": 10},
                      "dipoles": [{"nodes": [66, 68], "force": 0.4}, {"nodes": [162, 164]}],
                      "network": {"kappa_tilde": 1e-4, "size": 16, "p": 1.0}});
    let r = submit_with(&api, "", &same).await;
    assert_eq!(r.status(), 202);
    let accepted: Value = r.json().await.unwrap();
    assert_eq!(accepted["status"], "queued", "the contract's answer");
    let second = accepted["id"].as_str().unwrap().to_string();
    let b = wait_served(&api, &second, &first).await;
    assert_eq!(b["spec_hash"], a["spec_hash"]);
    assert!(b["attempts"].as_i64().unwrap() <= 1, "{b}");
    let svg = api.get(&format!("/v1/jobs/{second}/strain.svg")).await;
    assert_eq!(svg.status(), 200);

    // `reuse=false` solves it again: the same numbers, its own timings.
    let r = submit_with(&api, "?reuse=false", &spec).await;
    assert_eq!(r.status(), 202);
    let third = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let c = api.wait_status(&third, "succeeded", SHORT).await;
    assert!(c["reused_from"].is_null(), "{c}");
    assert_eq!(c["attempts"], 1);
    let mut fresh: Value = serde_json::from_str(&documents(&api, &third).await[0]).unwrap();
    let mut old: Value = serde_json::from_str(&docs[0]).unwrap();
    strip_timing(&mut fresh);
    strip_timing(&mut old);
    assert_eq!(fresh, old, "same spec, same build: same numbers");

    // Reuse names the newest job that was solved, never one served so.
    let fourth = api.submit(&spec).await;
    wait_served(&api, &fourth, &third).await;

    // Another scene is solved.
    let mut other = spec.clone();
    other["network"]["kappa_tilde"] = json!(1e-2);
    let fifth = api.submit(&other).await;
    let e = api.wait_status(&fifth, "succeeded", SHORT).await;
    assert!(e["reused_from"].is_null(), "{e}");

    // Every job, reused or not, has its interaction row, with its numbers.
    let rows: Value = api
        .get("/v1/interactions?p=1&kappa_tilde=1e-4")
        .await
        .json()
        .await
        .unwrap();
    let rows = rows["items"].as_array().unwrap();
    let mut ids: Vec<&str> = rows.iter().map(|r| r["job_id"].as_str().unwrap()).collect();
    ids.sort();
    let mut want = vec![
        first.as_str(),
        second.as_str(),
        third.as_str(),
        fourth.as_str(),
    ];
    want.sort();
    assert_eq!(ids, want);
    assert!(
        rows.iter().all(|r| r["e_int"] == rows[0]["e_int"]),
        "{rows:?}"
    );

    let r = submit_with(&api, "?reuse=maybe", &spec).await;
    let status = r.status().as_u16();
    assert_error(
        status,
        &r.json().await.unwrap(),
        422,
        "validation_failed",
        Some("reuse"),
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_queued_before_a_restart_is_served_by_its_worker() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let first = api.submit(&small_spec()).await;
    api.wait_status(&first, "succeeded", SHORT).await;
    // A row as a process that crashed after accepting it would leave it:
    // queued, with no try at submission. A worker claims it (`attempts` 1).
    let pool = fibernet::service::db::connect(&format!("sqlite://{}", app.db_path.display()))
        .await
        .unwrap();
    let spec = fibernet::spec::parse(&small_spec().to_string()).unwrap();
    let id = uuid::Uuid::now_v7().hyphenated().to_string();
    fibernet::service::db::insert_job(&pool, &id, &spec.canonical_json(), &spec.hash(), true, "")
        .await
        .unwrap();
    let j = wait_served(&api, &id, &first).await;
    assert_eq!(j["attempts"], 1, "{j}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_reuse_off_or_no_build_key_every_job_is_solved() {
    for tweak in [
        (|c: &mut fibernet::service::Config| c.build = None) as fn(&mut _),
        |c: &mut fibernet::service::Config| c.reuse = false,
    ] {
        let app = spawn_app_with(tweak).await;
        let api = Api::from(&app);
        let first = api.submit(&small_spec()).await;
        api.wait_status(&first, "succeeded", SHORT).await;
        let second = api.submit(&small_spec()).await;
        let j = api.wait_status(&second, "succeeded", SHORT).await;
        assert!(j["reused_from"].is_null(), "{j}");
        assert_eq!(j["attempts"], 1, "{j}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_twin_of_a_running_job_waits_and_is_served_by_it() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    // About a second of FIRE, so the twin arrives while it runs.
    let spec = json!({"network": {"size": 48}, "dipoles": [{"nodes": [1174, 1178]}],
                      "solver": {"method": "fire", "force_tol": 1e-10}});
    let first = api.submit(&spec).await;
    api.wait_status(&first, "running", SHORT).await;
    let twin = api.submit(&spec).await;
    // The other worker is not held by the twin: it takes the next job.
    let other = api.submit(&small_spec()).await;
    api.wait_status(&other, "succeeded", SHORT).await;
    let t = api.job(&twin).await;
    if api.job(&first).await["status"] == "running" {
        assert_eq!(t["status"], "queued", "{t}");
    }
    let t = wait_served(&api, &twin, &first).await;
    assert_eq!(t["attempts"], 0, "never claimed: {t}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deleting_a_job_keeps_the_documents_of_the_jobs_served_from_it() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let spec = interaction_spec();
    let source = api.submit(&spec).await;
    api.wait_status(&source, "succeeded", SHORT).await;
    let docs = documents(&api, &source).await;
    let mut served = Vec::new();
    for _ in 0..2 {
        let id = api.submit(&spec).await;
        wait_served(&api, &id, &source).await;
        served.push(id);
    }
    let (heir, other) = (served[0].clone(), served[1].clone());

    // The source goes; the first job served from it now holds its documents
    // and serves the other.
    let (s, body) = api.delete(&format!("/v1/jobs/{source}")).await;
    assert_eq!(s, 200, "{body}");
    assert_eq!(body, json!({"id": source, "deleted": true, "heir": heir}));
    for path in ["", "/result", "/strains", "/clusters", "/strain.svg"] {
        let r = api.get(&format!("/v1/jobs/{source}{path}")).await;
        assert_eq!(r.status(), 404, "{path}");
    }
    let h = api.job(&heir).await;
    assert!(h["reused_from"].is_null(), "{h}");
    assert_eq!(api.job(&other).await["reused_from"], heir.as_str());
    assert_eq!(documents(&api, &heir).await, docs, "byte for byte");
    assert_eq!(documents(&api, &other).await, docs, "byte for byte");
    // The heir is a source like any solved job.
    let next = api.submit(&spec).await;
    wait_served(&api, &next, &heir).await;

    // Each remaining job keeps its interaction row; the deleted one's is gone.
    let interactions = || async {
        let rows: Value = api.get("/v1/interactions").await.json().await.unwrap();
        let mut ids: Vec<String> = rows["items"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r["job_id"].as_str().unwrap().to_string())
            .collect();
        ids.sort();
        ids
    };
    let mut want = vec![heir.clone(), other.clone(), next.clone()];
    want.sort();
    assert_eq!(interactions().await, want);

    // Served jobs go alone; the last job takes the documents with it.
    for id in [&other, &next, &heir] {
        let (s, body) = api.delete(&format!("/v1/jobs/{id}")).await;
        assert_eq!(s, 200, "{body}");
        assert_eq!(body, json!({"id": id, "deleted": true}));
    }
    assert!(interactions().await.is_empty());
    let pool = fibernet::service::db::connect(&format!("sqlite://{}", app.db_path.display()))
        .await
        .unwrap();
    for table in ["jobs", "results", "interactions"] {
        let n: i64 = sqlx::query_scalar(&format!("SELECT COUNT(*) FROM {table}"))
            .fetch_one(&pool)
            .await
            .unwrap();
        assert_eq!(n, 0, "{table}");
    }
    // Gone is gone: a second delete, like any unknown id, is a 404.
    for id in [
        source.as_str(),
        "not-a-uuid",
        "0190c7d2-0000-7000-8000-000000000000",
    ] {
        let (s, body) = api.delete(&format!("/v1/jobs/{id}")).await;
        assert_error(s, &body, 404, "not_found", None);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_queued_or_running_job_is_not_deleted_until_cancelled() {
    let app = spawn_app_with(|c| c.workers = 1).await;
    let api = Api::from(&app);
    let busy = api.submit(&slow_spec()).await;
    api.wait_status(&busy, "running", SHORT).await;
    let queued = api.submit(&small_spec()).await;
    for (id, status) in [(&busy, "running"), (&queued, "queued")] {
        let (s, body) = api.delete(&format!("/v1/jobs/{id}")).await;
        assert_error(s, &body, 409, "conflict", None);
        let message = body["error"]["message"].as_str().unwrap();
        assert!(
            message.contains(status) && message.contains("cancel"),
            "{message}"
        );
        assert_eq!(api.job(id).await["status"], status, "untouched");
    }
    for id in [&queued, &busy] {
        api.post(&format!("/v1/jobs/{id}/cancel")).await;
        api.wait_status(id, "cancelled", SHORT).await;
        let (s, body) = api.delete(&format!("/v1/jobs/{id}")).await;
        assert_eq!(s, 200, "{body}");
        assert_eq!(api.get(&format!("/v1/jobs/{id}")).await.status(), 404);
    }
}

/// A queued job or sweep says how many go before it, and `/v1/status`
/// counts the jobs and sweeps in each state. No workers here, so nothing
/// leaves the queue but by cancel.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queued_work_knows_its_place_and_the_status_counts_it() {
    let app = spawn_app_with(|c| c.workers = 0).await;
    let api = Api::from(&app);
    let mut ids = vec![];
    for seed in 1..=4 {
        let mut spec = small_spec();
        spec["network"]["seed"] = json!(seed);
        ids.push(api.submit(&spec).await);
    }
    let ahead = |v: &Value| v["queued_ahead"].as_i64();
    for (k, id) in ids.iter().enumerate() {
        assert_eq!(ahead(&api.job(id).await), Some(k as i64), "job {k}");
    }
    // The list says the same, newest first.
    let list: Value = api.get("/v1/jobs").await.json().await.unwrap();
    let listed: Vec<_> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(ahead)
        .collect();
    assert_eq!(listed, [Some(3), Some(2), Some(1), Some(0)]);
    // A sweep waits behind every queued job, even one submitted after it.
    let sweep = json!({"base": {"network": {"size": 16}, "dipoles": [{"center": 134}]},
                       "axes": {"force": [0.2, 0.4]}});
    let r = api
        .client
        .post(app.url("/v1/sweeps"))
        .header("content-type", "application/json")
        .body(sweep.to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let sweep: Value = r.json().await.unwrap();
    assert_eq!(ahead(&sweep), Some(4));
    let sweep_id = sweep["id"].as_str().unwrap().to_string();
    let mut later = small_spec();
    later["network"]["seed"] = json!(9);
    let later = api.submit(&later).await;
    assert_eq!(ahead(&api.job(&later).await), Some(4));
    let sweep_ahead = || async {
        let v: Value = api
            .get(&format!("/v1/sweeps/{sweep_id}"))
            .await
            .json()
            .await
            .unwrap();
        ahead(&v)
    };
    assert_eq!(sweep_ahead().await, Some(5));
    // Cancelled, a job leaves the queue: those after it move up.
    let r = api.post(&format!("/v1/jobs/{}/cancel", ids[1])).await;
    assert_eq!(r.status(), 200);
    assert_eq!(ahead(&api.job(&ids[1]).await), None);
    assert_eq!(ahead(&api.job(&ids[0]).await), Some(0));
    assert_eq!(ahead(&api.job(&ids[2]).await), Some(1));
    assert_eq!(ahead(&api.job(&later).await), Some(3));
    assert_eq!(sweep_ahead().await, Some(4));

    let s: Value = api.get("/v1/status").await.json().await.unwrap();
    assert_eq!(
        s["jobs"],
        json!({"queued": 4, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 1})
    );
    assert_eq!(
        s["sweeps"],
        json!({"queued": 1, "running": 0, "succeeded": 0, "failed": 0, "cancelled": 0})
    );
    assert_eq!(s["workers"], 0);
    assert_eq!(s["version"], env!("CARGO_PKG_VERSION"));
    let cores = std::thread::available_parallelism().unwrap().get();
    assert_eq!(s["cores"], cores);
    assert!(s["sweep_threads"].as_u64().unwrap() <= cores as u64);
    let started = s["started_at"].as_str().unwrap();
    assert!(
        started.len() > 20 && started.ends_with('Z') && started.as_bytes()[10] == b'T',
        "{started}"
    );
}

/// `examples/client.py` (Python's standard library alone), run against the
/// service: it prints a job's result and a sweep's CSV byte for byte as
/// the service serves them, and exits 2 naming the field of a bad spec.
/// Skipped without `python3` unless `FIBERNET_REQUIRE_PYTHON=1` (`.ci/run`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_client_prints_what_the_service_serves() {
    let python = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join("python3"))
            .find(|p| p.is_file())
    });
    let Some(python) = python else {
        assert_ne!(
            std::env::var("FIBERNET_REQUIRE_PYTHON").as_deref(),
            Ok("1"),
            "no python3 on PATH, but FIBERNET_REQUIRE_PYTHON=1"
        );
        eprintln!("SKIPPED: no python3 on PATH");
        return;
    };
    let app = spawn_app().await;
    let api = Api::from(&app);
    let dir = tempfile::tempdir().unwrap();
    let run = |args: Vec<String>| {
        let python = python.clone();
        let base = app.base.clone();
        async move {
            tokio::task::spawn_blocking(move || {
                std::process::Command::new(python)
                    .env("FIBERNET_USER", "tester")
                    .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/examples/client.py"))
                    .args(["--server", &base])
                    .args(args)
                    .output()
                    .unwrap()
            })
            .await
            .unwrap()
        }
    };
    let write = |name: &str, v: &Value| {
        let p = dir.path().join(name);
        std::fs::write(&p, v.to_string()).unwrap();
        p.display().to_string()
    };

    let out = run(vec![write("scene.json", &small_spec())]).await;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains("succeeded"), "{stderr}");
    let list: Value = api.get("/v1/jobs").await.json().await.unwrap();
    let id = list["items"][0]["id"].as_str().unwrap().to_string();
    assert_eq!(
        list["items"][0]["user"], "tester",
        "submitted as $FIBERNET_USER"
    );
    let served = api
        .get(&format!("/v1/jobs/{id}/result"))
        .await
        .bytes()
        .await;
    assert_eq!(out.stdout, served.unwrap().to_vec());

    let bad = json!({"network": {"size": 17}, "dipoles": [{"nodes": [1, 2]}]});
    let out = run(vec![write("bad.json", &bad)]).await;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("network.size"), "{stderr}");
    assert!(out.stdout.is_empty());

    let sweep = json!({"base": {"network": {"size": 16}, "dipoles": [{"center": 134}]},
                       "axes": {"force": [0.2, 0.4]}});
    let file = write("sweep.json", &sweep);
    let out = run(vec!["--sweep".into(), "--csv".into(), file]).await;
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    let list: Value = api.get("/v1/sweeps").await.json().await.unwrap();
    let id = list["items"][0]["id"].as_str().unwrap().to_string();
    let csv = api
        .get(&format!("/v1/sweeps/{id}/results?format=csv"))
        .await
        .bytes()
        .await;
    assert_eq!(out.stdout, csv.unwrap().to_vec());
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 3);
}

/// `X-Fibernet-User` names who submits: it is checked (422 naming it),
/// shown as `user`, filters the list, and shares the workers out, which
/// `queued_ahead` foretells.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn submitters_are_named_and_share_the_queue() {
    let app = spawn_app_with(|c| c.workers = 0).await;
    let api = Api::from(&app);
    let post = |user: Option<&str>, seed: u64| {
        let mut spec = small_spec();
        spec["network"]["seed"] = json!(seed);
        let mut req = app
            .client
            .post(app.url("/v1/jobs"))
            .header("content-type", "application/json")
            .body(spec.to_string());
        if let Some(u) = user {
            // From bytes: a non-ASCII value must reach the server.
            let v = reqwest::header::HeaderValue::from_bytes(u.as_bytes()).unwrap();
            req = req.header("X-Fibernet-User", v);
        }
        async move {
            let r = req.send().await.unwrap();
            (r.status().as_u16(), r.json::<Value>().await.unwrap())
        }
    };
    let (s, a1) = post(Some("alice"), 1).await;
    assert_eq!(s, 202, "{a1}");
    assert_eq!(a1["user"], "alice");
    let (_, a2) = post(Some("alice"), 2).await;
    let (_, b1) = post(Some("bob@lab"), 3).await;
    let (_, anon) = post(None, 4).await;
    assert_eq!(anon["user"], Value::Null);
    for bad in ["", "a b", &"x".repeat(65), "é"] {
        let (s, body) = post(Some(bad), 5).await;
        assert_error(s, &body, 422, "validation_failed", Some("X-Fibernet-User"));
    }
    // Bob's and the anonymous job each go after alice's first, alice's
    // second after both.
    let ahead = |j: &Value| {
        let id = j["id"].as_str().unwrap().to_string();
        let api = api.clone();
        async move { api.job(&id).await["queued_ahead"].as_i64().unwrap() }
    };
    assert_eq!(ahead(&a1).await, 0);
    assert_eq!(ahead(&b1).await, 1);
    assert_eq!(ahead(&anon).await, 2);
    assert_eq!(ahead(&a2).await, 3);
    let list: Value = api.get("/v1/jobs?user=alice").await.json().await.unwrap();
    let ids: Vec<_> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].clone())
        .collect();
    assert_eq!(ids, [a2["id"].clone(), a1["id"].clone()]);
    let list: Value = api.get("/v1/jobs?user=carol").await.json().await.unwrap();
    assert_eq!(list["items"], json!([]));
    // The status shows each user's load (none running: no workers).
    let s: Value = api.get("/v1/status").await.json().await.unwrap();
    assert_eq!(
        s["users"],
        json!([{"user": null, "queued": 1, "running": 0},
               {"user": "alice", "queued": 2, "running": 0},
               {"user": "bob@lab", "queued": 1, "running": 0}])
    );
}

/// With `--memory-mb` too small even for one L = 128 job (an estimate of
/// 16 MB and 8 KB a node: 144 MB each), two workers still run one, alone,
/// and the second starts when the first ends; with room for both, both
/// run at once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn jobs_start_only_while_their_memory_fits() {
    let one = (16u64 << 20) + 8192 * 128 * 128;
    for (memory, together) in [(one / 2, false), (3 * one, true)] {
        let app = spawn_app_with(|c| {
            c.workers = 2;
            c.memory = Some(memory);
            c.poll_interval = Duration::from_millis(100);
        })
        .await;
        let api = Api::from(&app);
        let mut ids = vec![];
        for seed in [1, 2] {
            let mut spec = slow_spec();
            spec["network"]["seed"] = json!(seed);
            ids.push(api.submit(&spec).await);
        }
        api.wait_status(&ids[0], "running", SHORT).await;
        let s: Value = api.get("/v1/status").await.json().await.unwrap();
        assert_eq!(s["memory_budget_mb"], memory as f64 / 1048576.0);
        let reserved = s["memory_reserved_mb"].as_f64().unwrap() * 1048576.0;
        assert!(
            reserved == one as f64 || reserved == 2.0 * one as f64,
            "{s}"
        );
        if together {
            api.wait_status(&ids[1], "running", SHORT).await;
        } else {
            // Polled for a second and more: the second stays queued.
            for _ in 0..12 {
                tokio::time::sleep(Duration::from_millis(100)).await;
                let j = api.job(&ids[1]).await;
                assert_eq!(j["status"], "queued", "{j}");
                assert_eq!(j["queued_ahead"], 0);
            }
            // The first ends: the second starts.
            assert!(api
                .post(&format!("/v1/jobs/{}/cancel", ids[0]))
                .await
                .status()
                .is_success());
            api.wait_status(&ids[0], "cancelled", SHORT).await;
            api.wait_status(&ids[1], "running", SHORT).await;
        }
        for id in &ids {
            api.post(&format!("/v1/jobs/{id}/cancel")).await;
            api.wait_status(id, "cancelled", SHORT).await;
        }
    }
}
