//! Watching jobs and sweeps: `GET /v1/jobs/{id}/events`,
//! `GET /v1/sweeps/{id}/events` (server-sent events) and
//! `GET /v1/jobs/{id}/wait` (long-poll). Every app here has a one-hour
//! fallback poll, so what the watchers see came from the service's
//! wake-ups, not from re-reading the database on a timer.

mod common;

use std::time::Duration;

use common::*;
use serde_json::{json, Value};

const HOUR: Duration = Duration::from_secs(3600);
/// Only a guard against a hang: every wait below ends on an event.
const GUARD: Duration = Duration::from_secs(60);

/// One server-sent event.
#[derive(Debug)]
struct Sse {
    event: String,
    data: String,
}

/// An open event stream, read incrementally.
struct Stream {
    resp: reqwest::Response,
    buf: String,
    ended: bool,
}

impl Stream {
    async fn open(api: &Api, id: &str) -> Stream {
        Stream::open_at(api, &format!("/v1/jobs/{id}/events")).await
    }

    async fn open_at(api: &Api, path: &str) -> Stream {
        let resp = api.get(path).await;
        assert_eq!(resp.status(), 200);
        let ct = resp.headers()["content-type"].to_str().unwrap().to_string();
        assert!(ct.starts_with("text/event-stream"), "{ct}");
        Stream {
            resp,
            buf: String::new(),
            ended: false,
        }
    }

    /// The next event, or None once the server has ended the stream.
    async fn next(&mut self) -> Option<Sse> {
        // Keep-alive comments arrive every 15 s, so the guard is on the
        // whole wait for an event, not on each chunk.
        let deadline = tokio::time::Instant::now() + GUARD;
        loop {
            if let Some(i) = self.buf.find("\n\n") {
                let block: String = self.buf.drain(..i + 2).collect();
                let (mut event, mut data) = (String::from("message"), Vec::new());
                for line in block.lines() {
                    if let Some(v) = line.strip_prefix("event:") {
                        event = v.trim_start().to_string();
                    } else if let Some(v) = line.strip_prefix("data:") {
                        data.push(v.strip_prefix(' ').unwrap_or(v).to_string());
                    }
                }
                // A block of comments only is a keep-alive.
                if data.is_empty() {
                    continue;
                }
                return Some(Sse {
                    event,
                    data: data.join("\n"),
                });
            }
            if self.ended {
                assert!(
                    self.buf.trim().is_empty(),
                    "a partial event: {:?}",
                    self.buf
                );
                return None;
            }
            let chunk = tokio::time::timeout_at(deadline, self.resp.chunk())
                .await
                .expect("the stream neither sent an event nor ended");
            match chunk.expect("the stream broke") {
                Some(bytes) => self.buf.push_str(std::str::from_utf8(&bytes).unwrap()),
                None => self.ended = true,
            }
        }
    }

    /// The next event, which must be a `job` one: the job.
    async fn job(&mut self) -> Value {
        let e = self.next().await.expect("the stream ended early");
        assert_eq!(e.event, "job", "{e:?}");
        serde_json::from_str(&e.data).unwrap()
    }
}

/// A scene that runs long enough for several progress writes (FIRE on
/// L = 48), short enough for a test.
fn progressing_spec() -> Value {
    json!({"network": {"size": 48}, "dipoles": [{"nodes": [1176, 1180]}],
           "solver": {"method": "fire", "force_tol": 1e-9}})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_streams_its_changes_until_it_ends() {
    let app = spawn_app_with(|c| {
        c.workers = 1;
        c.poll_interval = HOUR;
    })
    .await;
    let api = Api::from(&app);
    let id = api.submit(&progressing_spec()).await;
    // The client asks for gzip (reqwest's default here): the stream must
    // still arrive event by event, not compressed and held to the end.
    let mut s = Stream::open(&api, &id).await;
    let mut jobs = Vec::new();
    while let Some(e) = s.next().await {
        assert_eq!(e.event, "job", "{e:?}");
        jobs.push(serde_json::from_str::<Value>(&e.data).unwrap());
    }
    let rank = |j: &Value| match j["status"].as_str().unwrap() {
        "queued" => 0,
        "running" => 1,
        "succeeded" => 2,
        s => panic!("job ended {s}: {j}"),
    };
    for w in jobs.windows(2) {
        assert!(
            rank(&w[0]) <= rank(&w[1]),
            "out of order: {} then {}",
            w[0],
            w[1]
        );
        assert_ne!(w[0], w[1], "an event that changed nothing");
    }
    let progress: Vec<&Value> = jobs
        .iter()
        .filter(|j| j["status"] == "running")
        .map(|j| &j["progress"])
        .filter(|p| !p.is_null())
        .collect();
    assert!(
        progress.len() >= 2,
        "progress was not streamed: {} events",
        jobs.len()
    );
    // Progress only moves forward.
    let at: Vec<[u64; 4]> = progress
        .iter()
        .map(|p| ["attempt", "solve", "step", "iteration"].map(|k| p[k].as_u64().unwrap()))
        .collect();
    assert!(at.windows(2).all(|w| w[0] <= w[1]), "{at:?}");
    // The last event is the finished job, exactly as the status route has it.
    let last = jobs.last().unwrap();
    assert_eq!(last["status"], "succeeded");
    assert_eq!(*last, api.job(&id).await);
    assert!(last["links"]["events"]
        .as_str()
        .unwrap()
        .ends_with(&format!("/v1/jobs/{id}/events")));
    // A finished job's stream is that one event.
    let mut again = Stream::open(&api, &id).await;
    assert_eq!(again.job().await, *last);
    assert!(again.next().await.is_none());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sweep_streams_its_points_until_it_ends() {
    let app = spawn_app_with(|c| {
        c.workers = 1;
        c.poll_interval = HOUR;
    })
    .await;
    let api = Api::from(&app);
    let spec = json!({"base": {"network": {"size": 32}, "dipoles": [{"center": 528}]},
                      "axes": {"force": [0.1, 0.2, 0.3, 0.4]}});
    let r = api
        .client
        .post(format!("{}/v1/sweeps", api.base))
        .json(&spec)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202);
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let mut s = Stream::open_at(&api, &format!("/v1/sweeps/{id}/events")).await;
    let mut sweeps = Vec::new();
    while let Some(e) = s.next().await {
        assert_eq!(e.event, "sweep", "{e:?}");
        sweeps.push(serde_json::from_str::<Value>(&e.data).unwrap());
    }
    let done = |v: &Value| v["points_done"].as_i64().unwrap();
    for w in sweeps.windows(2) {
        assert!(done(&w[0]) <= done(&w[1]), "{} then {}", w[0], w[1]);
        assert_ne!(w[0], w[1], "an event that changed nothing");
    }
    assert!(
        sweeps
            .iter()
            .any(|v| v["status"] == "running" && (1..4).contains(&done(v))),
        "no point's end was streamed: {} events",
        sweeps.len()
    );
    let last = sweeps.last().unwrap();
    assert_eq!(
        (last["status"].as_str(), done(last)),
        (Some("succeeded"), 4)
    );
    let served: Value = api
        .get(&format!("/v1/sweeps/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(*last, served);
    assert!(last["links"]["events"]
        .as_str()
        .unwrap()
        .ends_with(&format!("/v1/sweeps/{id}/events")));
    let r = api
        .get("/v1/sweeps/00000000-0000-0000-0000-000000000000/events")
        .await;
    let st = r.status().as_u16();
    assert_error(st, &r.json().await.unwrap(), 404, "not_found", None);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watchers_wake_on_changes_to_the_queue() {
    let app = spawn_app_with(|c| {
        c.workers = 0;
        c.poll_interval = HOUR;
    })
    .await;
    let api = Api::from(&app);
    let a = api.submit(&small_spec()).await;
    let b = api.submit(&small_spec()).await;
    let mut s = Stream::open(&api, &b).await;
    let j = s.job().await;
    assert_eq!(
        (j["status"].as_str(), j["queued_ahead"].as_u64()),
        (Some("queued"), Some(1))
    );
    // A long-poll of b, open across the changes below.
    let waiting = {
        let api = api.clone();
        let b = b.clone();
        tokio::spawn(async move { api.get(&format!("/v1/jobs/{b}/wait?timeout=600")).await })
    };
    // A job submitted behind b does not move b, so no event; the cancel of
    // the job ahead of it does.
    let c = api.submit(&small_spec()).await;
    assert_eq!(
        api.post(&format!("/v1/jobs/{a}/cancel")).await.status(),
        200
    );
    let j = s.job().await;
    assert_eq!(
        (j["status"].as_str(), j["queued_ahead"].as_u64()),
        (Some("queued"), Some(0))
    );
    assert_eq!(
        api.post(&format!("/v1/jobs/{b}/cancel")).await.status(),
        200
    );
    let j = s.job().await;
    assert_eq!(j["status"], "cancelled");
    assert!(s.next().await.is_none(), "the stream goes on after the end");
    // The long-poll answered with the change, not at its timeout (capped
    // at 28 s here) with b still queued.
    let r = tokio::time::timeout(GUARD, waiting)
        .await
        .expect("the long-poll hung")
        .unwrap();
    assert_eq!(r.status(), 200);
    let w: Value = r.json().await.unwrap();
    assert_eq!(w["status"], "cancelled", "{w}");
    assert_eq!(api.job(&c).await["queued_ahead"], 0);

    // A deleted job, an unknown one, a bad timeout.
    let (st, _) = api.delete(&format!("/v1/jobs/{b}")).await;
    assert_eq!(st, 200);
    for path in [
        format!("/v1/jobs/{b}/events"),
        format!("/v1/jobs/{b}/wait"),
        "/v1/jobs/not-a-job/events".to_string(),
    ] {
        let r = api.get(&path).await;
        let st = r.status().as_u16();
        assert_error(st, &r.json().await.unwrap(), 404, "not_found", None);
    }
    for t in ["NaN", "-1", "601", "inf"] {
        let r = api.get(&format!("/v1/jobs/{c}/wait?timeout={t}")).await;
        let st = r.status().as_u16();
        assert_error(
            st,
            &r.json().await.unwrap(),
            422,
            "validation_failed",
            Some("timeout"),
        );
    }
    let r = api.get(&format!("/v1/jobs/{c}/wait?timeout=soon")).await;
    assert_eq!(r.status(), 400);
    // 0 answers at once with the job as it is.
    let r = api.get(&format!("/v1/jobs/{c}/wait?timeout=0")).await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap()["status"], "queued");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn open_watchers_end_when_the_service_stops() {
    let app = spawn_app_with(|c| {
        c.workers = 0;
        c.poll_interval = HOUR;
    })
    .await;
    let api = Api::from(&app);
    let id = api.submit(&small_spec()).await;
    let mut s = Stream::open(&api, &id).await;
    assert_eq!(s.job().await["status"], "queued");
    let waiting = {
        let api = api.clone();
        let id = id.clone();
        tokio::spawn(async move { api.get(&format!("/v1/jobs/{id}/wait?timeout=600")).await })
    };
    // Let the long-poll reach its wait before the stop.
    tokio::time::sleep(Duration::from_millis(200)).await;
    // Shutdown: the stream must end and the long-poll answer (the graceful
    // stop waits for open connections, so either would hold the server up:
    // the long-poll until its timeout, capped at 28 s here).
    drop(app);
    let e = s.next().await;
    assert!(e.is_none(), "{e:?}");
    let r = tokio::time::timeout(Duration::from_secs(20), waiting)
        .await
        .expect("the long-poll held the stop")
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap()["status"], "queued");
}
