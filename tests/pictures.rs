//! Pictures through HTTP: every job picture as PNG (size, bond colours,
//! text), the sweep plots (E_int against separation, N and Rg against
//! force, the interaction map) as SVG and PNG, their listings, and the
//! error documents for unknown, unfinished and data-less requests.

mod common;
mod png;

use std::time::{Duration, Instant};

use common::*;
use serde_json::{json, Value};

const SHORT: Duration = Duration::from_secs(30);

fn parse(svg: &str) -> roxmltree::Document<'_> {
    roxmltree::Document::parse(svg).unwrap_or_else(|e| panic!("SVG is not XML: {e}"))
}

fn by_id<'a, 'i>(doc: &'a roxmltree::Document<'i>, id: &str) -> roxmltree::Node<'a, 'i> {
    doc.descendants()
        .find(|n| n.attribute("id") == Some(id))
        .unwrap_or_else(|| panic!("no element with id {id}"))
}

fn num(n: roxmltree::Node, a: &str) -> f64 {
    n.attribute(a).unwrap().parse().unwrap()
}

fn svg_size(svg: &str) -> (f64, f64) {
    let doc = parse(svg);
    let r = doc.root_element();
    (num(r, "width"), num(r, "height"))
}

async fn get_ok(
    api: &Api,
    path: &str,
    content_type: &str,
) -> (reqwest::header::HeaderMap, Vec<u8>) {
    let r = api.get(path).await;
    let status = r.status();
    let headers = r.headers().clone();
    let body = r.bytes().await.unwrap().to_vec();
    assert_eq!(status, 200, "{path}: {}", String::from_utf8_lossy(&body));
    assert_eq!(headers["content-type"], content_type, "{path}");
    (headers, body)
}

async fn get_svg(api: &Api, path: &str) -> String {
    String::from_utf8(get_ok(api, path, "image/svg+xml").await.1).unwrap()
}

async fn get_png(api: &Api, path: &str) -> Vec<u8> {
    get_ok(api, path, "image/png").await.1
}

async fn error_of(api: &Api, path: &str) -> (u16, Value) {
    let r = api.get(path).await;
    let status = r.status().as_u16();
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("application/json"),
        "{path}: error as JSON"
    );
    (status, r.json().await.unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_pictures_are_served_as_png() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let mut spec = small_spec();
    spec["analysis"] = json!({"decay": true, "histogram": true, "fields": true});
    let id = api.submit(&spec).await;
    api.wait_status(&id, "succeeded", SHORT).await;

    let list: Value = api
        .get(&format!("/v1/jobs/{id}/pictures"))
        .await
        .json()
        .await
        .unwrap();
    let pics = list["pictures"].as_array().unwrap();
    let names: Vec<&str> = pics.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        ["strain", "clusters", "decay", "histogram"],
        "{list}"
    );
    for p in pics {
        let svg = get_svg(&api, p["href"].as_str().unwrap()).await;
        let png_url = p["png"].as_str().unwrap();
        assert_eq!(
            png_url,
            format!("/v1/jobs/{id}/{}.png", p["name"].as_str().unwrap())
        );
        let bytes = get_png(&api, png_url).await;
        let (w, h) = svg_size(&svg);
        assert_eq!(
            png::dimensions(&bytes),
            (w.round() as u32, h.round() as u32),
            "{png_url}: PNG of the SVG's size"
        );
    }

    // The same query as the SVG, plus the scale.
    let q = "width=400&zoom=6";
    let svg = get_svg(&api, &format!("/v1/jobs/{id}/strain.svg?{q}")).await;
    let (w, h) = svg_size(&svg);
    assert_eq!(w, 20.0 + 400.0 + 150.0, "width applies");
    let bytes = get_png(&api, &format!("/v1/jobs/{id}/strain.png?{q}&scale=2")).await;
    assert_eq!(
        png::dimensions(&bytes),
        ((2.0 * w).round() as u32, (2.0 * h).round() as u32)
    );
    let img = png::decode(&bytes);
    // Bonds: most bold bonds' midpoints carry their stroke colour.
    let doc = parse(&svg);
    let bold: Vec<_> = by_id(&doc, "bonds")
        .children()
        .filter(|n| n.has_tag_name("line") && n.attribute("class") == Some("bold"))
        .collect();
    assert!(bold.len() >= 10, "{} bold bonds", bold.len());
    let hex = |c: &str| {
        let v = u32::from_str_radix(c.trim_start_matches('#'), 16).unwrap();
        [(v >> 16) as u8, (v >> 8) as u8, v as u8]
    };
    let coloured = bold
        .iter()
        .filter(|n| {
            let c = hex(n.attribute("stroke").unwrap());
            let x = (num(**n, "x1") + num(**n, "x2")) as u32;
            let y = (num(**n, "y1") + num(**n, "y2")) as u32;
            let p = img.pixel(x, y);
            (0..3).all(|k| (p[k] as i32 - c[k] as i32).abs() < 40)
        })
        .count();
    assert!(
        coloured * 10 >= bold.len() * 7,
        "{coloured} of {} bold bonds",
        bold.len()
    );
    // Text: the colour bar's tick labels are drawn (dark glyph pixels).
    for t in by_id(&doc, "colourbar")
        .descendants()
        .filter(|n| n.attribute("class") == Some("tick"))
    {
        let (x, y) = (2.0 * num(t, "x"), 2.0 * num(t, "y"));
        let len = t.text().unwrap().len() as f64;
        let dark = img.count(x, y - 20.0, x + 14.0 * len, y + 4.0, png::is_dark);
        assert!(dark >= 20, "tick {:?}: {dark} dark pixels", t.text());
    }

    // Conditional requests: the PNG has its own ETag.
    let r = api.get(&format!("/v1/jobs/{id}/strain.png")).await;
    let etag = r.headers()["etag"].to_str().unwrap().to_string();
    let svg_etag = api
        .get(&format!("/v1/jobs/{id}/strain.svg"))
        .await
        .headers()["etag"]
        .to_str()
        .unwrap()
        .to_string();
    assert_ne!(etag, svg_etag);
    let r = api
        .client
        .get(app.url(&format!("/v1/jobs/{id}/strain.png")))
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn job_picture_errors_are_json() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let unknown = uuid::Uuid::new_v4();
    for path in [
        format!("/v1/jobs/{unknown}/strain.png"),
        "/v1/jobs/not-a-uuid/strain.png".to_string(),
        format!("/v1/jobs/{unknown}/pictures"),
    ] {
        let (s, body) = error_of(&api, &path).await;
        assert_error(s, &body, 404, "not_found", None);
    }
    // A job without that analysis: 404 naming the picture.
    let id = api.submit(&small_spec()).await;
    api.wait_status(&id, "succeeded", SHORT).await;
    for ext in ["svg", "png"] {
        let (s, body) = error_of(&api, &format!("/v1/jobs/{id}/decay.{ext}")).await;
        assert_error(s, &body, 404, "not_found", None);
        assert!(
            body["error"]["message"].as_str().unwrap().contains("decay"),
            "{body}"
        );
    }
    // Not succeeded: 409.
    let slow = api.submit(&slow_spec()).await;
    let (s, body) = error_of(&api, &format!("/v1/jobs/{slow}/strain.png")).await;
    assert_error(s, &body, 409, "conflict", None);
    api.post(&format!("/v1/jobs/{slow}/cancel")).await;
    api.wait_status(&slow, "cancelled", SHORT).await;
    let (s, body) = error_of(&api, &format!("/v1/jobs/{slow}/clusters.png")).await;
    assert_error(s, &body, 409, "conflict", None);
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("cancelled"),
        "{body}"
    );
}

async fn post_sweep(api: &Api, body: &Value) -> String {
    let r = api
        .client
        .post(format!("{}/v1/sweeps", api.base))
        .header("content-type", "application/json")
        .body(body.to_string())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap_or_default());
    r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string()
}

async fn wait_sweep(api: &Api, id: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let s: Value = api
            .get(&format!("/v1/sweeps/{id}"))
            .await
            .json()
            .await
            .unwrap();
        match s["status"].as_str().unwrap() {
            "succeeded" => {
                return api
                    .get(&format!("/v1/sweeps/{id}/results"))
                    .await
                    .json()
                    .await
                    .unwrap()
            }
            "queued" | "running" => {}
            other => panic!("sweep ended {other}: {s}"),
        }
        assert!(Instant::now() < deadline, "sweep timed out: {s}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

async fn picture_names(api: &Api, id: &str) -> Vec<String> {
    let v: Value = api
        .get(&format!("/v1/sweeps/{id}/pictures"))
        .await
        .json()
        .await
        .unwrap();
    v["pictures"]
        .as_array()
        .unwrap_or_else(|| panic!("{v}"))
        .iter()
        .map(|p| p["name"].as_str().unwrap().to_string())
        .collect()
}

fn circles(doc: &roxmltree::Document, series: &str) -> Vec<(f64, f64)> {
    by_id(doc, series)
        .children()
        .filter(|n| n.has_tag_name("circle"))
        .map(|n| (num(n, "cx"), num(n, "cy")))
        .collect()
}

fn base(size: usize, p: f64) -> Value {
    let c = size * size / 2 + size / 2 - 2;
    json!({ "network": { "size": size, "p": p }, "dipoles": [ { "center": c } ] })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn separation_sweep_plots_e_int_with_error_bars() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    // No `distance` observable: the separation comes from the axes.
    let id = post_sweep(
        &api,
        &json!({ "base": base(16, 0.9), "axes": { "seed": [1, 2], "d_x": [3, 4, 6] },
                 "observables": ["e_int"] }),
    )
    .await;
    let res = wait_sweep(&api, &id).await;
    let ens = res["ensembles"].as_array().unwrap();
    assert_eq!(ens.len(), 3);
    assert_eq!(picture_names(&api, &id).await, ["interaction"]);

    let svg = get_svg(&api, &format!("/v1/sweeps/{id}/interaction.svg")).await;
    let doc = parse(&svg);
    let pts = circles(&doc, "series-0");
    let plotted = ens
        .iter()
        .filter(|e| {
            e["values"]["e_int"]["mean"]
                .as_f64()
                .is_some_and(|m| m != 0.0)
        })
        .count();
    assert_eq!(pts.len(), plotted, "one point per ensemble");
    assert!(plotted >= 2);
    // x grows with d_x (log axis), one d^-2 guide, error bars over the seeds.
    assert!(pts.windows(2).all(|w| w[0].0 < w[1].0), "{pts:?}");
    assert_eq!(
        by_id(&doc, "guides")
            .children()
            .filter(|n| n.is_element())
            .count(),
        1
    );
    assert!(svg.contains("d⁻²"));
    let bars = doc
        .descendants()
        .filter(|n| n.attribute("class") == Some("errorbar"))
        .count();
    let spread = ens
        .iter()
        .filter(|e| {
            e["values"]["e_int"]["std"]
                .as_f64()
                .is_some_and(|s| s > 0.0)
        })
        .count();
    assert_eq!(bars, spread, "an error bar per ensemble with a spread");
    assert!(svg.contains("2 seeds"), "title names the ensemble size");

    let bytes = get_png(&api, &format!("/v1/sweeps/{id}/interaction.png?scale=0.5")).await;
    assert_eq!(png::dimensions(&bytes), (360, 240));
    let img = png::decode(&bytes);
    // The data points are drawn (filled or open, in black).
    let drawn = pts
        .iter()
        .filter(|(x, y)| {
            img.count(
                x / 2.0 - 3.0,
                y / 2.0 - 3.0,
                x / 2.0 + 3.0,
                y / 2.0 + 3.0,
                png::is_dark,
            ) > 0
        })
        .count();
    assert_eq!(drawn, pts.len());

    // No force axis, no map: 404 saying why.
    for (name, why) in [("clusters", "force axis"), ("map", "map")] {
        for ext in ["svg", "png"] {
            let (s, body) = error_of(&api, &format!("/v1/sweeps/{id}/{name}.{ext}")).await;
            assert_error(s, &body, 404, "not_found", None);
            let m = body["error"]["message"].as_str().unwrap();
            assert!(m.contains(why) && m.contains(&id), "{m}");
        }
    }
    // The list links to the pictures.
    let list: Value = api.get("/v1/sweeps").await.json().await.unwrap();
    let item = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == id.as_str())
        .expect("listed");
    assert_eq!(
        item["links"]["pictures"],
        format!("/v1/sweeps/{id}/pictures")
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn force_sweep_and_map_plots() {
    let app = spawn_app().await;
    let api = Api::from(&app);
    let force = post_sweep(
        &api,
        &json!({ "base": base(16, 1.0), "axes": { "force": [0.2, 0.4, 0.8] },
                 "observables": ["n_tensile", "rg_tensile", "n_compressive", "rg_compressive"] }),
    )
    .await;
    let map = post_sweep(
        &api,
        &json!({ "base": base(16, 1.0), "map": { "radius": 4 } }),
    )
    .await;

    let res = wait_sweep(&api, &force).await;
    assert_eq!(picture_names(&api, &force).await, ["clusters"]);
    for kind in ["tensile", "compressive"] {
        let svg = get_svg(
            &api,
            &format!("/v1/sweeps/{force}/clusters.svg?kind={kind}"),
        )
        .await;
        assert!(svg.contains(&format!("{kind} cluster size against force")));
        let doc = parse(&svg);
        let rows = res["rows"].as_array().unwrap();
        let positive = |o: &str| {
            rows.iter()
                .filter(|r| r["values"][o].as_f64().is_some_and(|v| v > 0.0))
                .count()
        };
        let (n, rg) = (circles(&doc, "series-0"), circles(&doc, "series-1"));
        assert_eq!(n.len(), positive(&format!("n_{kind}")), "N points ({kind})");
        assert_eq!(
            rg.len(),
            positive(&format!("rg_{kind}")),
            "Rg points ({kind})"
        );
        assert_eq!(n.len(), 3, "{res}");
        // More force, more nodes beyond the threshold (y grows upwards).
        assert!(
            n.windows(2).all(|w| w[0].0 < w[1].0 && w[0].1 >= w[1].1),
            "{n:?}"
        );
        let bytes = get_png(
            &api,
            &format!("/v1/sweeps/{force}/clusters.png?kind={kind}"),
        )
        .await;
        assert_eq!(png::dimensions(&bytes), (720, 480));
    }
    let (s, body) = error_of(&api, &format!("/v1/sweeps/{force}/interaction.png")).await;
    assert_error(s, &body, 404, "not_found", None);
    assert!(
        body["error"]["message"].as_str().unwrap().contains("e_int"),
        "{body}"
    );

    let res = wait_sweep(&api, &map).await;
    let v: Value = api
        .get(&format!("/v1/sweeps/{map}/pictures"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(
        v["pictures"],
        json!([{"name": "map", "map": 0, "href": format!("/v1/sweeps/{map}/map.svg?map=0"),
                "png": format!("/v1/sweeps/{map}/map.png?map=0")}])
    );
    let svg = get_svg(&api, &format!("/v1/sweeps/{map}/map.svg")).await;
    let doc = parse(&svg);
    let cells = by_id(&doc, "cells")
        .children()
        .filter(|n| n.has_tag_name("rect"))
        .count();
    let entries = res["maps"][0]["entries"].as_array().unwrap();
    let defined = entries
        .iter()
        .filter(|e| e["e_int"].as_f64().is_some())
        .count();
    assert_eq!(cells, defined, "one cell per defined offset");
    assert!(defined >= 20, "{defined} offsets within radius 4");
    by_id(&doc, "colourbar");
    let bytes = get_png(&api, &format!("/v1/sweeps/{map}/map.png?map=0")).await;
    let img = png::decode(&bytes);
    assert_eq!((img.width, img.height), (720, 480));
    // Coloured cells: strongly red or blue pixels in the plot area.
    let vivid = img.count(80.0, 46.0, 530.0, 424.0, |p| {
        (p[0] as i32 - p[2] as i32).abs() > 80
    });
    assert!(vivid > 1000, "{vivid} coloured pixels");
    let (s, body) = error_of(&api, &format!("/v1/sweeps/{map}/map.svg?map=3")).await;
    assert_error(s, &body, 404, "not_found", None);
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("1 interaction map"),
        "{body}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sweep_picture_errors_are_json() {
    let app = spawn_app_with(|c| c.workers = 1).await;
    let api = Api::from(&app);
    let unknown = uuid::Uuid::new_v4();
    for path in [
        format!("/v1/sweeps/{unknown}/pictures"),
        format!("/v1/sweeps/{unknown}/interaction.svg"),
        format!("/v1/sweeps/{unknown}/map.png"),
        "/v1/sweeps/not-a-uuid/clusters.png".to_string(),
    ] {
        let (s, body) = error_of(&api, &path).await;
        assert_error(s, &body, 404, "not_found", None);
        assert!(
            body["error"]["message"]
                .as_str()
                .unwrap()
                .contains("no sweep"),
            "{body}"
        );
    }
    // Unfinished (queued behind a slow job, or running): 409.
    let job = api.submit(&slow_spec()).await;
    let id = post_sweep(
        &api,
        &json!({ "base": base(16, 0.9), "axes": { "d_x": [3, 4] } }),
    )
    .await;
    for path in ["pictures", "interaction.svg", "interaction.png"] {
        let (s, body) = error_of(&api, &format!("/v1/sweeps/{id}/{path}")).await;
        assert_error(s, &body, 409, "conflict", None);
        // Queued as a rule, or running if the one worker looked for a
        // sweep after finding no job: both are unfinished. (Asking for
        // "queued" alone failed once on a loaded machine; the message was
        // not kept.)
        let message = body["error"]["message"].as_str().unwrap();
        assert!(
            message.contains("is queued") || message.contains("is running"),
            "{body}"
        );
    }
    api.post(&format!("/v1/jobs/{job}/cancel")).await;
    wait_sweep(&api, &id).await;
    assert_eq!(picture_names(&api, &id).await, ["interaction"]);
}

#[test]
fn solve_writes_png_beside_svg() {
    let dir = tempfile::tempdir().unwrap();
    let spec = dir.path().join("spec.json");
    let mut s = small_spec();
    s["analysis"] = json!({"decay": true});
    std::fs::write(&spec, s.to_string()).unwrap();
    let out_dir = dir.path().join("pics");
    let out = std::process::Command::new(BIN)
        .arg("solve")
        .arg(&spec)
        .arg("--svg")
        .arg(&out_dir)
        .arg("--png")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for name in ["strain", "strain_zoom", "clusters", "decay"] {
        let svg = std::fs::read_to_string(out_dir.join(format!("{name}.svg"))).unwrap();
        let png = std::fs::read(out_dir.join(format!("{name}.png")))
            .unwrap_or_else(|e| panic!("{name}.png: {e}"));
        let (w, h) = svg_size(&svg);
        assert_eq!(
            png::dimensions(&png),
            (w.round() as u32, h.round() as u32),
            "{name}"
        );
        let img = png::decode(&png);
        assert!(
            img.count(0.0, 0.0, w, h, png::is_dark) > 100,
            "{name} has ink"
        );
    }
    // --png needs --svg.
    let out = std::process::Command::new(BIN)
        .arg("solve")
        .arg(&spec)
        .arg("--png")
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--svg"));
}
