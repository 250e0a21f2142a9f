//! Test helpers: an in-process server on a random port with a fresh SQLite
//! file (zero-to-production's `spawn_app`), the real binary as a child
//! process, and JSON helpers.
#![allow(dead_code)] // each test binary uses a different subset

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use fibernet::service::{App, Config};
use serde_json::{json, Value};

pub const BIN: &str = env!("CARGO_BIN_EXE_fibernet");

/// The small valid scene of the brief (L=16, row 8, columns 8 and 12).
pub fn small_spec() -> Value {
    json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}]})
}

/// A scene that takes seconds (FIRE to a tight tolerance on L=128), for
/// tests that need a job to be running for a while.
pub fn slow_spec() -> Value {
    json!({"network": {"size": 128}, "dipoles": [{"nodes": [8256, 8260]}],
           "solver": {"method": "fire", "force_tol": 1e-10}})
}

/// The network of `core::a_linkage_drawn_taut_is_solved_with_the_rest` on
/// L = 8: a fibre `m - mid - n` and beside it a linkage `m - a - b - n`
/// (kinked at `a` and `b`), every other bond removed; with an extensile
/// dipole on `(m, n)` at `f`. Returns the spec and `[m, mid, n, a, b]`.
pub fn taut_linkage_spec(f: f64) -> (Value, [usize; 5]) {
    let lat = &fibernet::lattice::Lattice::new(8);
    let m = lat.index(2, 2);
    let mid = lat.neighbour(m, 0);
    let n = lat.neighbour(mid, 0);
    let a = lat.neighbour(m, 1);
    let b = lat.neighbour(a, 0);
    assert_eq!(lat.neighbour(b, 5), n, "the linkage ends at n");
    let keep = [[m, mid], [mid, n], [m, a], [a, b], [b, n]];
    let removed: Vec<[usize; 2]> = (0..lat.nodes())
        .flat_map(|v| (0..3).map(move |d| [v, lat.neighbour(v, d)]))
        .filter(|e| {
            !keep
                .iter()
                .any(|k| k == e || (k[0] == e[1] && k[1] == e[0]))
        })
        .collect();
    let spec = json!({
        "network": {"size": 8, "kappa_tilde": 1e-2, "removed_bonds": removed},
        "dipoles": [{"nodes": [m, n], "force": f, "kind": "extensile"}],
        "analysis": {"fields": true}
    });
    (spec, [m, mid, n, a, b])
}

/// About two seconds on one core (L=64, FIRE).
pub fn medium_spec() -> Value {
    json!({"network": {"size": 64}, "dipoles": [{"nodes": [2080, 2084]}],
           "solver": {"method": "fire", "force_tol": 1e-10}})
}

pub struct TestApp {
    pub addr: SocketAddr,
    pub base: String,
    pub client: reqwest::Client,
    pub db_path: PathBuf,
    abort: Arc<AtomicBool>,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    _dir: tempfile::TempDir,
}

impl Drop for TestApp {
    fn drop(&mut self) {
        // Stop running solves now: the test runtime waits for blocking tasks.
        self.abort.store(true, Ordering::Relaxed);
        if let Some(tx) = self.stop.take() {
            let _ = tx.send(());
        }
    }
}

pub async fn spawn_app() -> TestApp {
    spawn_app_with(|_| {}).await
}

pub async fn spawn_app_with(tweak: impl FnOnce(&mut Config)) -> TestApp {
    let dir = tempfile::tempdir().expect("temp dir");
    let db_path = dir.path().join("test.db");
    let mut config = Config::new("127.0.0.1:0", format!("sqlite://{}", db_path.display()));
    config.workers = 2;
    config.shutdown_grace = Duration::ZERO;
    config.poll_interval = Duration::from_millis(500);
    config.progress_interval = Duration::from_millis(50);
    tweak(&mut config);
    let app = App::build(config).await.expect("app builds");
    let addr = app.local_addr();
    let abort = app.state().abort.clone();
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(async move {
        let _ = app
            .run(async move {
                let _ = rx.await;
            })
            .await;
    });
    TestApp {
        addr,
        base: format!("http://{addr}"),
        client: reqwest::Client::new(),
        db_path,
        abort,
        stop: Some(tx),
        _dir: dir,
    }
}

impl TestApp {
    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }
}

/// Typed requests against any running server (in-process or child process).
#[derive(Clone)]
pub struct Api {
    pub base: String,
    pub client: reqwest::Client,
}

impl From<&TestApp> for Api {
    fn from(a: &TestApp) -> Api {
        Api {
            base: a.base.clone(),
            client: a.client.clone(),
        }
    }
}

impl Api {
    pub fn new(base: String) -> Api {
        Api {
            base,
            client: reqwest::Client::new(),
        }
    }

    pub async fn submit_raw(&self, body: &str) -> reqwest::Response {
        self.client
            .post(format!("{}/v1/jobs", self.base))
            .header("content-type", "application/json")
            .body(body.to_string())
            .send()
            .await
            .expect("request")
    }

    /// Submits and returns the job id; panics unless `202`.
    pub async fn submit(&self, spec: &Value) -> String {
        let r = self.submit_raw(&spec.to_string()).await;
        assert_eq!(
            r.status(),
            202,
            "submit: {}",
            r.text().await.unwrap_or_default()
        );
        let v: Value = r.json().await.expect("json");
        v["id"].as_str().expect("id").to_string()
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client
            .get(format!("{}{}", self.base, path))
            .send()
            .await
            .expect("request")
    }

    pub async fn post(&self, path: &str) -> reqwest::Response {
        self.client
            .post(format!("{}{}", self.base, path))
            .send()
            .await
            .expect("request")
    }

    /// `DELETE path`: the status and the JSON answer.
    pub async fn delete(&self, path: &str) -> (u16, Value) {
        let r = self
            .client
            .delete(format!("{}{}", self.base, path))
            .send()
            .await
            .expect("request");
        let status = r.status().as_u16();
        (status, r.json().await.expect("json"))
    }

    pub async fn job(&self, id: &str) -> Value {
        let r = self.get(&format!("/v1/jobs/{id}")).await;
        assert_eq!(r.status(), 200);
        r.json().await.expect("json")
    }

    /// Polls the job until `done(job)` holds, or panics at the deadline.
    pub async fn wait_for(
        &self,
        id: &str,
        within: Duration,
        done: impl Fn(&Value) -> bool,
    ) -> Value {
        let deadline = Instant::now() + within;
        loop {
            let j = self.job(id).await;
            if done(&j) {
                return j;
            }
            assert!(Instant::now() < deadline, "timed out waiting on job: {j:#}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    pub async fn wait_status(&self, id: &str, status: &str, within: Duration) -> Value {
        self.wait_for(id, within, |j| {
            let s = j["status"].as_str().unwrap_or("");
            if s != status && matches!(s, "succeeded" | "failed" | "cancelled") {
                panic!("job ended {s}, expected {status}: {j:#}");
            }
            s == status
        })
        .await
    }
}

/// Asserts an error document: status, code and field.
#[track_caller]
pub fn assert_error(status: u16, body: &Value, want_status: u16, code: &str, field: Option<&str>) {
    assert_eq!(status, want_status, "status; body {body}");
    assert_eq!(body["error"]["code"], code, "code; body {body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .is_some_and(|m| !m.is_empty()),
        "message; body {body}"
    );
    match field {
        Some(f) => assert_eq!(body["error"]["field"], f, "field; body {body}"),
        None => assert!(
            body["error"].get("field").is_none(),
            "no field expected; body {body}"
        ),
    }
}

/// Removes the keys that legitimately differ between two runs (timings).
pub fn strip_timing(v: &mut Value) {
    match v {
        Value::Object(m) => {
            m.remove("wall_ms");
            m.remove("timings");
            m.values_mut().for_each(strip_timing);
        }
        Value::Array(a) => a.iter_mut().for_each(strip_timing),
        _ => {}
    }
}

/// `fibernet solve` on a spec, parsed.
pub fn solve_cli(spec: &Value) -> Value {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("spec.json");
    std::fs::write(&path, spec.to_string()).expect("write spec");
    let out = Command::new(BIN)
        .arg("solve")
        .arg(&path)
        .output()
        .expect("run fibernet solve");
    assert!(
        out.status.success(),
        "solve failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("solve prints JSON")
}

/// A port that was free a moment ago.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("free port")
}

/// `fibernet serve` as a child process; killed on drop.
pub struct ServerProcess {
    pub child: Child,
    pub api: Api,
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub async fn start_server_process(db: &Path, extra: &[&str]) -> ServerProcess {
    let port = free_port();
    let child = Command::new(BIN)
        .args(["serve", "--addr", &format!("127.0.0.1:{port}")])
        .arg("--database")
        .arg(format!("sqlite://{}", db.display()))
        .args(extra)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn fibernet serve");
    let server = ServerProcess {
        child,
        api: Api::new(format!("http://127.0.0.1:{port}")),
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(r) = server
            .api
            .client
            .get(format!("{}/healthz", server.api.base))
            .send()
            .await
        {
            if r.status() == 200 {
                return server;
            }
        }
        assert!(Instant::now() < deadline, "server did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}
