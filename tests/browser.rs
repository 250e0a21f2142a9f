//! End to end: the real `fibernet serve` binary, its pictures over HTTP, and
//! the dashboard in headless Chromium.
//!
//! The browser test loads `/?autosubmit=1&...`, which fills the dashboard's
//! form from the query and submits it through the same path as the Submit
//! button (`form.requestSubmit`); the page then long-polls the job and, when
//! it has succeeded, shows its strain map. Chromium's `--dump-dom` with a
//! virtual-time budget returns the DOM after that (pending requests hold
//! virtual time), and the test asserts the job's strain-map `<img>` is in
//! it. A screenshot of the finished job's page is saved and its path
//! printed (`screenshot: PATH`); set `FIBERNET_ARTIFACTS` to choose the
//! directory. A second test loads `/?sweep=ID` for a finished sweep and finds
//! its E_int plot and PNG link (screenshot `dashboard_sweep.png`). A third
//! drives Chromium through ChromeDriver (W3C WebDriver, plain HTTP) to type
//! into the form and click: Submit, Cancel, and Delete with its
//! confirmation dismissed and then accepted. Without a Chromium binary (or
//! ChromeDriver, for the third) the browser tests print why and skip,
//! unless `FIBERNET_REQUIRE_BROWSER=1` (set by `.ci/run`).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

struct Server {
    child: Child,
    port: u16,
    _dir: tempfile::TempDir,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn start_server() -> Server {
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let db = format!("sqlite://{}?mode=rwc", dir.path().join("x.db").display());
    let log = std::fs::File::create(dir.path().join("server.log")).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_fibernet"))
        .args([
            "serve",
            "--addr",
            &format!("127.0.0.1:{port}"),
            "--database",
            &db,
        ])
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .expect("start fibernet serve");
    let server = Server {
        child,
        port,
        _dir: dir,
    };
    let t = Instant::now();
    loop {
        if let Ok((200, _, _)) = http(port, "GET", "/healthz", None) {
            return server;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "server did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A minimal HTTP/1.1 client: `(status, headers, body)`.
fn http(
    port: u16,
    method: &str,
    path: &str,
    body: Option<&str>,
) -> std::io::Result<(u16, String, String)> {
    let mut s = TcpStream::connect(("127.0.0.1", port))?;
    s.set_read_timeout(Some(Duration::from_secs(60)))?;
    let body = body.unwrap_or("");
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\nContent-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    )?;
    // To the end of the body: its Content-Length where given (ChromeDriver
    // keeps the connection open despite `Connection: close`), else EOF.
    let mut raw = Vec::new();
    let mut buf = [0u8; 16384];
    loop {
        let n = s.read(&mut buf)?;
        if n == 0 {
            break;
        }
        raw.extend_from_slice(&buf[..n]);
        if let Some(end) = raw.windows(4).position(|w| w == b"\r\n\r\n") {
            let head = String::from_utf8_lossy(&raw[..end]).to_ascii_lowercase();
            let len = head
                .lines()
                .find_map(|l| l.strip_prefix("content-length:"))
                .and_then(|v| v.trim().parse::<usize>().ok());
            if len.is_some_and(|len| raw.len() >= end + 4 + len) {
                break;
            }
        }
    }
    let text = String::from_utf8_lossy(&raw).to_string();
    let (head, rest) = text.split_once("\r\n\r\n").unwrap_or((&text, ""));
    let status = head
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = if head
        .to_ascii_lowercase()
        .contains("transfer-encoding: chunked")
    {
        dechunk(rest)
    } else {
        rest.to_string()
    };
    Ok((status, head.to_string(), body))
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((len, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(len.trim(), 16).unwrap_or(0);
        if n == 0 || rest.len() < n {
            break;
        }
        out.push_str(&rest[..n]);
        s = rest[n..].trim_start_matches("\r\n");
    }
    out
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("not JSON ({e}): {s}"))
}

fn wait_done(port: u16, id: &str) -> serde_json::Value {
    let t = Instant::now();
    loop {
        let (_, _, b) = http(port, "GET", &format!("/v1/jobs/{id}"), None).unwrap();
        let job = json(&b);
        let st = job["status"].as_str().unwrap_or("").to_string();
        if !matches!(st.as_str(), "queued" | "running") {
            return job;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "job {id} did not finish"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Prints past the test harness's capture (CI logs show it).
fn say(msg: &str) {
    let _ = writeln!(std::io::stderr(), "{msg}");
}

#[test]
fn pictures_are_served_for_a_finished_job() {
    let srv = start_server();
    let spec = r#"{"network":{"size":16,"seed":3},"dipoles":[{"nodes":[134,138]}],
        "loading":{"steps":2},"analysis":{"decay":{"R_min":2,"dR":1,"R_max":7},"fields":true}}"#;
    let (st, _, b) = http(srv.port, "POST", "/v1/jobs", Some(spec)).unwrap();
    assert_eq!(st, 202, "{b}");
    let id = json(&b)["id"].as_str().unwrap().to_string();
    let job = wait_done(srv.port, &id);
    assert_eq!(job["status"], "succeeded", "{job}");

    // The strain map: SVG, one element per present bond, colour bar.
    let (st, head, svg) =
        http(srv.port, "GET", &format!("/v1/jobs/{id}/strain.svg"), None).unwrap();
    assert_eq!(st, 200, "{svg}");
    assert!(
        head.to_ascii_lowercase()
            .contains("content-type: image/svg+xml"),
        "{head}"
    );
    let doc = roxmltree::Document::parse(&svg).expect("strain.svg is XML");
    let (_, _, strains) = http(srv.port, "GET", &format!("/v1/jobs/{id}/strains"), None).unwrap();
    let nbonds = json(&strains)["bonds"].as_array().unwrap().len();
    let bonds = doc
        .descendants()
        .find(|n| n.attribute("id") == Some("bonds"))
        .expect("bonds group");
    assert_eq!(bonds.children().filter(|n| n.is_element()).count(), nbonds);
    assert!(doc
        .descendants()
        .any(|n| n.attribute("id") == Some("colourbar")));

    // The listed pictures all render; decay was asked for, histogram not.
    let (_, _, list) = http(srv.port, "GET", &format!("/v1/jobs/{id}/pictures"), None).unwrap();
    let names: Vec<String> = json(&list)["pictures"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect();
    assert!(
        names.contains(&"strain".into())
            && names.contains(&"clusters".into())
            && names.contains(&"decay".into()),
        "{names:?}"
    );
    assert!(!names.contains(&"histogram".into()), "{names:?}");
    for n in &names {
        let (st, _, svg) = http(
            srv.port,
            "GET",
            &format!("/v1/jobs/{id}/{n}.svg?zoom=5"),
            None,
        )
        .unwrap();
        assert_eq!(st, 200, "{n}: {svg}");
        roxmltree::Document::parse(&svg).unwrap_or_else(|e| panic!("{n}.svg: {e}"));
    }
    let (st, _, b) = http(
        srv.port,
        "GET",
        &format!("/v1/jobs/{id}/histogram.svg"),
        None,
    )
    .unwrap();
    assert_eq!(st, 404, "{b}");
    assert_eq!(json(&b)["error"]["code"], "not_found");
    // Unknown job: 404 in the error shape.
    let (st, _, b) = http(
        srv.port,
        "GET",
        "/v1/jobs/00000000-0000-0000-0000-000000000000/strain.svg",
        None,
    )
    .unwrap();
    assert_eq!(st, 404, "{b}");
    // The dashboard and its assets are served.
    let (st, head, page) = http(srv.port, "GET", "/", None).unwrap();
    assert_eq!(st, 200);
    assert!(head.to_ascii_lowercase().contains("text/html"));
    assert!(page.contains("submit-form") && page.contains("/dashboard.js"));
    let (st, _, js) = http(srv.port, "GET", "/dashboard.js", None).unwrap();
    assert_eq!(st, 200);
    assert!(js.contains("requestSubmit") && js.contains("/v1/jobs"));
    // Long-poll of a finished job answers at once.
    let t = Instant::now();
    let (st, _, b) = http(
        srv.port,
        "GET",
        &format!("/v1/jobs/{id}/wait?timeout=10"),
        None,
    )
    .unwrap();
    assert_eq!(st, 200);
    assert_eq!(json(&b)["status"], "succeeded");
    assert!(t.elapsed() < Duration::from_secs(5));
}

fn find_chromium() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("FIBERNET_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser", "google-chrome", "chrome"] {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// Runs headless Chromium with `args`, killing it after `limit`.
fn chromium(bin: &Path, profile: &Path, args: &[String], limit: Duration) -> (String, String) {
    let mut cmd = Command::new(bin);
    cmd.args([
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--no-default-browser-check",
        "--hide-scrollbars",
    ])
    .arg(format!("--user-data-dir={}", profile.display()))
    .args(args)
    .stdout(Stdio::piped())
    .stderr(Stdio::piped());
    let mut child = cmd.spawn().expect("start chromium");
    let mut out = child.stdout.take().unwrap();
    let mut err = child.stderr.take().unwrap();
    let to = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    let te = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = err.read_to_string(&mut s);
        s
    });
    let t = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if t.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!("chromium ran longer than {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    (to.join().unwrap(), te.join().unwrap())
}

#[test]
fn dashboard_submits_a_scene_and_shows_its_strain_map() {
    let Some(bin) = find_chromium() else {
        let msg = "SKIPPED browser test: no chromium binary on PATH (install Debian's `chromium`, or set FIBERNET_CHROMIUM)";
        if std::env::var("FIBERNET_REQUIRE_BROWSER").as_deref() == Ok("1") {
            panic!("{msg}, but FIBERNET_REQUIRE_BROWSER=1");
        }
        say(msg);
        return;
    };
    let srv = start_server();
    let base = format!("http://127.0.0.1:{}", srv.port);
    let tmp = tempfile::tempdir().unwrap();

    // 1. Load the dashboard, submit a small scene through the form, and
    //    read the DOM once the page has settled.
    let url = format!("{base}/?autosubmit=1&size=16&nodes=134,138&steps=3&force=0.4");
    let (dom, log) = chromium(
        &bin,
        &tmp.path().join("p1"),
        &[
            "--virtual-time-budget=30000".into(),
            "--dump-dom".into(),
            url,
        ],
        Duration::from_secs(180),
    );
    // The submitted job's id, from the status line the form writes.
    let marker = "submitted job ";
    let at = dom
        .find(marker)
        .unwrap_or_else(|| panic!("the form did not submit; DOM:\n{dom}\nchromium:\n{log}"));
    let id: String = dom[at + marker.len()..]
        .chars()
        .take_while(|c| c.is_ascii_hexdigit() || *c == '-')
        .collect();
    assert_eq!(id.len(), 36, "job id {id:?}");
    // The server agrees the job exists and finished.
    let job = wait_done(srv.port, &id);
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(
        job["spec"]["network"]["size"], 16,
        "the form's values were sent"
    );
    assert_eq!(job["spec"]["loading"]["steps"], 3);
    let img = format!(r#"id="strain-map-{id}""#);
    let src = format!(r#"src="/v1/jobs/{id}/strain.svg""#);
    let tag = dom
        .match_indices("<img")
        .map(|(i, _)| &dom[i..i + dom[i..].find('>').unwrap_or(0)])
        .find(|t| t.contains(&img))
        .unwrap_or_else(|| panic!("no strain map <img> for job {id} in the DOM:\n{dom}"));
    assert!(tag.contains(&src), "{tag}");
    // Energies and the solver report are shown too.
    assert!(dom.contains(r#"id="energies""#) && dom.contains(r#"id="solver""#));
    let row = format!(r#"id="job-{id}""#);
    assert!(dom.contains(&row), "the job is listed");
    // A finished job can be deleted from its page (`DELETE /v1/jobs/{id}`,
    // tested in tests/api.rs); the button asks first.
    assert!(
        dom.contains(r#"id="delete-job""#),
        "no Delete button on the finished job's page:\n{dom}"
    );

    // 2. A screenshot of the finished job's page, kept as an artifact.
    let dir = std::env::var_os("FIBERNET_ARTIFACTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser"));
    std::fs::create_dir_all(&dir).unwrap();
    let shot = dir.join("dashboard.png");
    let _ = std::fs::remove_file(&shot);
    chromium(
        &bin,
        &tmp.path().join("p2"),
        &[
            "--window-size=1600,1300".into(),
            "--virtual-time-budget=15000".into(),
            format!("--screenshot={}", shot.display()),
            format!("{base}/?job={id}"),
        ],
        Duration::from_secs(180),
    );
    let png =
        std::fs::read(&shot).unwrap_or_else(|e| panic!("no screenshot at {}: {e}", shot.display()));
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "screenshot is a PNG");
    assert!(
        png.len() > 20_000,
        "screenshot is not blank ({} bytes)",
        png.len()
    );
    say(&format!("screenshot: {}", shot.display()));
}

#[test]
fn dashboard_shows_a_sweeps_plots() {
    let Some(bin) = find_chromium() else {
        let msg = "SKIPPED browser sweep test: no chromium binary on PATH";
        if std::env::var("FIBERNET_REQUIRE_BROWSER").as_deref() == Ok("1") {
            panic!("{msg}, but FIBERNET_REQUIRE_BROWSER=1");
        }
        say(msg);
        return;
    };
    let srv = start_server();
    let base = format!("http://127.0.0.1:{}", srv.port);
    let tmp = tempfile::tempdir().unwrap();
    let spec = r#"{"base": {"network": {"size": 16, "p": 0.9}, "dipoles": [{"center": 134}]},
                   "axes": {"seed": [1, 2], "d_x": [3, 4, 6]}}"#;
    let (status, _, body) = http(srv.port, "POST", "/v1/sweeps", Some(spec)).unwrap();
    assert_eq!(status, 202, "{body}");
    let id = json(&body)["id"].as_str().unwrap().to_string();
    let t = Instant::now();
    loop {
        let (_, _, b) = http(srv.port, "GET", &format!("/v1/sweeps/{id}"), None).unwrap();
        let s = json(&b);
        match s["status"].as_str().unwrap_or("") {
            "succeeded" => break,
            "queued" | "running" => {}
            other => panic!("sweep ended {other}: {s}"),
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "sweep did not finish"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let (dom, log) = chromium(
        &bin,
        &tmp.path().join("p1"),
        &[
            "--virtual-time-budget=10000".into(),
            "--dump-dom".into(),
            format!("{base}/?sweep={id}"),
        ],
        Duration::from_secs(120),
    );
    assert!(
        dom.contains(&format!(r#"id="sweep-{id}""#)),
        "the sweep is listed; DOM:\n{dom}\nchromium:\n{log}"
    );
    let tag = dom
        .match_indices("<img")
        .map(|(i, _)| &dom[i..i + dom[i..].find('>').unwrap_or(0)])
        .find(|t| t.contains(r#"id="sweep-interaction""#))
        .unwrap_or_else(|| panic!("no E_int plot <img> for sweep {id} in the DOM:\n{dom}"));
    assert!(
        tag.contains(&format!(r#"src="/v1/sweeps/{id}/interaction.svg""#)),
        "{tag}"
    );
    assert!(
        dom.contains(&format!(r#"href="/v1/sweeps/{id}/interaction.png""#)),
        "PNG link"
    );
    assert!(
        dom.contains(r#"id="delete-sweep""#),
        "no Delete button on the finished sweep's page:\n{dom}"
    );
    let dir = std::env::var_os("FIBERNET_ARTIFACTS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser"));
    std::fs::create_dir_all(&dir).unwrap();
    let shot = dir.join("dashboard_sweep.png");
    let _ = std::fs::remove_file(&shot);
    chromium(
        &bin,
        &tmp.path().join("p2"),
        &[
            "--window-size=1600,1000".into(),
            "--virtual-time-budget=10000".into(),
            format!("--screenshot={}", shot.display()),
            format!("{base}/?sweep={id}"),
        ],
        Duration::from_secs(120),
    );
    let png =
        std::fs::read(&shot).unwrap_or_else(|e| panic!("no screenshot at {}: {e}", shot.display()));
    assert!(png.starts_with(b"\x89PNG\r\n\x1a\n"), "screenshot is a PNG");
    say(&format!("screenshot: {}", shot.display()));
}

/// Skips (returns `None`) or, under `FIBERNET_REQUIRE_BROWSER=1`, fails
/// when a browser tool is missing.
fn required<T>(found: Option<T>, what: &str) -> Option<T> {
    if found.is_none() {
        let msg = format!("SKIPPED browser test: no {what}");
        if std::env::var("FIBERNET_REQUIRE_BROWSER").as_deref() == Ok("1") {
            panic!("{msg}, but FIBERNET_REQUIRE_BROWSER=1");
        }
        say(&msg);
    }
    found
}

fn on_path(names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .flat_map(|d| names.iter().map(move |n| d.join(n)))
        .find(|p| p.is_file())
}

/// One ChromeDriver process and one headless Chromium session of it,
/// both ended on drop.
struct Driver {
    child: Child,
    port: u16,
    session: String,
    _profile: tempfile::TempDir,
}

impl Driver {
    fn start(chromium: &Path, chromedriver: &Path) -> Driver {
        let port = free_port();
        let child = Command::new(chromedriver)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start chromedriver");
        let profile = tempfile::tempdir().unwrap();
        let mut d = Driver {
            child,
            port,
            session: String::new(),
            _profile: profile,
        };
        let t = Instant::now();
        while !matches!(http(port, "GET", "/status", None), Ok((200, _, _))) {
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "chromedriver did not start"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        let caps = serde_json::json!({"capabilities": {"alwaysMatch": {"goog:chromeOptions": {
            "binary": chromium,
            "args": ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--disable-quic", "--disable-background-networking",
                     "--disable-component-update", "--disable-sync", "--no-first-run",
                     "--no-default-browser-check", "--window-size=1400,1000",
                     format!("--user-data-dir={}", d._profile.path().display())]
        }}}});
        let v = d.call("POST", "/session", Some(caps));
        d.session = v["sessionId"]
            .as_str()
            .unwrap_or_else(|| panic!("no WebDriver session: {v}"))
            .to_string();
        d
    }

    /// One WebDriver command; its `value`, or a panic with the driver's error.
    fn call(&self, method: &str, path: &str, body: Option<serde_json::Value>) -> serde_json::Value {
        let body = body.map(|b| b.to_string());
        let (st, _, b) = http(self.port, method, path, body.as_deref())
            .unwrap_or_else(|e| panic!("WebDriver {method} {path}: {e}"));
        let v = json(&b);
        assert_eq!(st, 200, "WebDriver {method} {path}: {v}");
        v["value"].clone()
    }

    /// A command of the session; a `Null` body sends none (GETs).
    fn cmd(&self, method: &str, what: &str, body: serde_json::Value) -> serde_json::Value {
        let path = format!("/session/{}/{what}", self.session);
        self.call(method, &path, Some(body).filter(|b| !b.is_null()))
    }

    fn goto(&self, url: &str) {
        self.cmd("POST", "url", serde_json::json!({ "url": url }));
    }

    /// The element matching `css`, waited for (the page renders from its
    /// polls).
    fn find(&self, css: &str) -> String {
        let t = Instant::now();
        loop {
            let path = format!("/session/{}/element", self.session);
            let body = serde_json::json!({"using": "css selector", "value": css}).to_string();
            let (st, _, b) = http(self.port, "POST", &path, Some(&body)).unwrap();
            if st == 200 {
                let v = json(&b);
                if let Some((_, id)) = v["value"].as_object().and_then(|o| o.iter().next()) {
                    return id.as_str().unwrap().to_string();
                }
            }
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "no element {css} on {}: {}",
                self.url(),
                self.cmd("GET", "source", serde_json::Value::Null)
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// Clicks the element matching `css`; found again if the page drew it
    /// anew between the find and the click (its polls redraw the lists).
    fn click(&self, css: &str) {
        for _ in 0..50 {
            let e = self.find(css);
            let path = format!("/session/{}/element/{e}/click", self.session);
            let (st, _, b) = http(self.port, "POST", &path, Some("{}")).unwrap();
            if st == 200 {
                return;
            }
            let v = json(&b);
            assert_eq!(
                v["value"]["error"], "stale element reference",
                "WebDriver click {css}: {v}"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        panic!("{css} was drawn anew at every click");
    }

    fn type_into(&self, css: &str, text: &str) {
        let e = self.find(css);
        self.cmd("POST", &format!("element/{e}/clear"), serde_json::json!({}));
        self.cmd(
            "POST",
            &format!("element/{e}/value"),
            serde_json::json!({ "text": text }),
        );
    }

    /// The text of the element matching `css`, once it contains `needle`.
    fn text(&self, css: &str, needle: &str) -> String {
        let t = Instant::now();
        loop {
            let e = self.find(css);
            let path = format!("/session/{}/element/{e}/text", self.session);
            if let Ok((200, _, b)) = http(self.port, "GET", &path, None) {
                let text = json(&b)["value"].as_str().unwrap_or_default().to_string();
                if text.contains(needle) {
                    return text;
                }
                assert!(
                    t.elapsed() < Duration::from_secs(60),
                    "{css} says {text:?}, not {needle:?}"
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// What `js` (a function body) returns in the page, once it is `want`.
    fn script_until(&self, js: &str, want: serde_json::Value) {
        let t = Instant::now();
        loop {
            let got = self.cmd(
                "POST",
                "execute/sync",
                serde_json::json!({"script": js, "args": []}),
            );
            if got == want {
                return;
            }
            assert!(
                t.elapsed() < Duration::from_secs(60),
                "`{js}` gives {got}, not {want}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The open `confirm()`'s message, answered yes or no.
    fn answer(&self, yes: bool) -> String {
        let t = Instant::now();
        let text = loop {
            let path = format!("/session/{}/alert/text", self.session);
            let (st, _, b) = http(self.port, "GET", &path, None).unwrap();
            if st == 200 {
                break json(&b)["value"].as_str().unwrap_or_default().to_string();
            }
            assert!(t.elapsed() < Duration::from_secs(10), "no dialog opened");
            std::thread::sleep(Duration::from_millis(50));
        };
        let what = if yes { "alert/accept" } else { "alert/dismiss" };
        self.cmd("POST", what, serde_json::json!({}));
        text
    }

    fn url(&self) -> String {
        let path = format!("/session/{}/url", self.session);
        let (_, _, b) = http(self.port, "GET", &path, None).unwrap();
        json(&b)["value"].as_str().unwrap_or_default().to_string()
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        if !self.session.is_empty() {
            let _ = http(
                self.port,
                "DELETE",
                &format!("/session/{}", self.session),
                None,
            );
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn status_of(port: u16, path: &str) -> u16 {
    http(port, "GET", path, None).unwrap().0
}

/// Waits until `what` of `path`'s JSON holds (a job's or sweep's status).
/// POSTs a job's or sweep's spec to `path`; its id (`202`, else a panic).
fn submit(port: u16, path: &str, spec: &str) -> String {
    let (st, _, b) = http(port, "POST", path, Some(spec)).unwrap();
    assert_eq!(st, 202, "{b}");
    json(&b)["id"].as_str().unwrap().to_string()
}

fn wait_for(port: u16, path: &str, want: &str) -> serde_json::Value {
    let t = Instant::now();
    loop {
        let (_, _, b) = http(port, "GET", path, None).unwrap();
        let v = json(&b);
        if v["status"] == want {
            return v;
        }
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "{path} never {want}: {v}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The dashboard's buttons do what they say when a user clicks them:
/// the form, typed into and submitted; Cancel on a running job; Delete on
/// a finished job and sweep, nothing deleted while its confirmation is
/// dismissed. The header shows the service's load.
#[test]
fn dashboard_buttons_act_when_clicked() {
    let Some(chromium) = required(find_chromium(), "chromium binary on PATH") else {
        return;
    };
    let driver = std::env::var_os("FIBERNET_CHROMEDRIVER")
        .map(PathBuf::from)
        .or_else(|| on_path(&["chromedriver"]));
    let Some(chromedriver) = required(driver, "chromedriver on PATH (Debian's `chromium-driver`)")
    else {
        return;
    };
    let srv = start_server();
    let port = srv.port;
    let base = format!("http://127.0.0.1:{port}");
    let d = Driver::start(&chromium, &chromedriver);

    // 1. Type a scene into the form and click Submit.
    d.goto(&format!("{base}/"));
    d.type_into("input[name=size]", "16");
    d.type_into("input[name=nodes]", "134, 138");
    d.type_into("input[name=steps]", "2");
    d.type_into("input[name=user]", "carol");
    d.click("#submit-button");
    let line = d.text("#submit-status", "submitted job ");
    let id: String = line
        .split("submitted job ")
        .nth(1)
        .unwrap_or_else(|| panic!("the form did not submit: {line:?}"))
        .chars()
        .take_while(|c| c.is_ascii_hexdigit() || *c == '-')
        .collect();
    let job = wait_for(port, &format!("/v1/jobs/{id}"), "succeeded");
    assert_eq!(job["spec"]["network"]["size"], 16, "{job}");
    assert_eq!(
        job["spec"]["dipoles"][0]["nodes"],
        serde_json::json!([134, 138])
    );
    assert_eq!(job["spec"]["loading"]["steps"], 2);
    assert_eq!(job["user"], "carol", "submitted as the form's user");

    // 2. Delete it from its page: dismissed, nothing happens; accepted, it
    //    is gone from the server and the page says so.
    d.goto(&format!("{base}/?job={id}"));
    d.text("#job-user", "by carol");
    // The form remembers the user for the next submission.
    let e = d.find("input[name=user]");
    let v = d.cmd(
        "GET",
        &format!("element/{e}/property/value"),
        serde_json::Value::Null,
    );
    assert_eq!(v, "carol");
    d.click("#delete-job");
    let asked = d.answer(false);
    assert!(
        asked.contains(&id),
        "the confirmation names the job: {asked:?}"
    );
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(
        status_of(port, &format!("/v1/jobs/{id}")),
        200,
        "deleted though dismissed"
    );
    d.click("#delete-job");
    d.answer(true);
    d.text("#deleted", &id);
    assert_eq!(status_of(port, &format!("/v1/jobs/{id}")), 404);
    assert!(
        !d.url().contains("job="),
        "the page still names the job: {}",
        d.url()
    );

    // 3. Cancel a running job from the list; its page then offers Delete.
    let slow = r#"{"network": {"size": 256, "p": 0.67}, "dipoles": [{"nodes": [32896, 32900]}]}"#;
    let slow_id = submit(port, "/v1/jobs", slow);
    d.goto(&format!("{base}/?job={slow_id}"));
    // The header shows the service's load (`GET /v1/status`).
    d.text("#load", "1 running, 0 queued");
    // The page follows the running job's event stream, with its progress.
    d.text("#detail", "step ");
    let following = "return state.events && state.events.id";
    d.script_until(following, serde_json::json!(slow_id));
    // Progress moves the bar and its text in place: the detail's Cancel
    // button stays the element it was, so a click is never lost to a redraw.
    let button = d.find("#detail button.secondary");
    let before = d.text("#detail .ptext", "step ");
    let t = Instant::now();
    while d.text("#detail .ptext", "step ") == before {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "progress stuck at {before:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let label = d.cmd(
        "GET",
        &format!("element/{button}/text"),
        serde_json::Value::Null,
    );
    assert_eq!(label, "Cancel");
    d.click(&format!("button.cancel[data-job=\"{slow_id}\"]"));
    wait_for(port, &format!("/v1/jobs/{slow_id}"), "cancelled");
    // The event of its end reaches the page, which closes the stream.
    d.text("#detail .badge", "cancelled");
    d.script_until(following, serde_json::Value::Null);
    d.goto(&format!("{base}/?job={slow_id}"));
    d.click("#delete-job");
    d.answer(true);
    d.text("#deleted", &slow_id);
    assert_eq!(status_of(port, &format!("/v1/jobs/{slow_id}")), 404);

    // 4. A running sweep's page follows its events too; its Cancel button
    //    stops it, and the page closes the stream at the end.
    let spec = r#"{"base": {"network": {"size": 256, "p": 0.67}, "dipoles": [{"nodes": [32896, 32900]}]},
                   "axes": {"force": [0.2, 0.4]}}"#;
    let slow_sweep = submit(port, "/v1/sweeps", spec);
    wait_for(port, &format!("/v1/sweeps/{slow_sweep}"), "running");
    d.goto(&format!("{base}/?sweep={slow_sweep}"));
    d.text("#detail .badge", "running");
    d.script_until(following, serde_json::json!(slow_sweep));
    d.click("#detail button.secondary");
    wait_for(port, &format!("/v1/sweeps/{slow_sweep}"), "cancelled");
    d.text("#detail .badge", "cancelled");
    d.script_until(following, serde_json::Value::Null);

    // 5. Delete a finished sweep from its page.
    let spec = r#"{"base": {"network": {"size": 16}, "dipoles": [{"center": 134}]},
                   "axes": {"force": [0.2, 0.4]}}"#;
    let sweep = submit(port, "/v1/sweeps", spec);
    wait_for(port, &format!("/v1/sweeps/{sweep}"), "succeeded");
    d.goto(&format!("{base}/?sweep={sweep}"));
    d.click("#delete-sweep");
    let asked = d.answer(true);
    assert!(asked.contains(&sweep), "{asked:?}");
    d.text("#deleted", &sweep);
    assert_eq!(status_of(port, &format!("/v1/sweeps/{sweep}")), 404);
}
