//! Maps of the network: the strain map (paper Figs. 1c, 2a) and node-set
//! maps (tensile / compressive clusters, Figs. 2b-e; two-dipole classes
//! common / gained / shielded, Figs. 3, 4, 9, 10).

use std::fmt::Write;

use super::colour::{diverging, Rgb};
use super::svg::{num, value, Doc};
use crate::lattice::{Lattice, SQRT3_2};

/// A dipole to mark: its nodes, force magnitude and sign (`+1`
/// contractile: forces point at each other; `-1` extensile).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DipoleMark {
    pub nodes: [usize; 2],
    pub force: f64,
    pub sign: f64,
}

/// What every map is drawn from: plain data, no solver types.
#[derive(Debug, Clone, Copy)]
pub struct MapInput<'a> {
    pub lattice: Lattice,
    /// Node pairs of the present bonds.
    pub bonds: &'a [[usize; 2]],
    /// Displacement, 2 per node (`None`: draw the reference network).
    pub displacement: Option<&'a [f64]>,
    pub dipoles: &'a [DipoleMark],
}

/// Settings of the strain map.
#[derive(Debug, Clone, PartialEq)]
pub struct StrainMapOptions {
    /// `eps_th`: bonds with `|eps| > eps_th` are drawn bold.
    pub threshold: f64,
    /// The colour scale saturates at this quantile of `|eps|` over the drawn
    /// bonds, so the few extreme near-dipole bonds do not wash out the far
    /// field. (default: 0.95)
    pub clip_quantile: f64,
    /// Explicit saturation strain (overrides `clip_quantile`).
    pub clip: Option<f64>,
    /// Draw only a square window of this half-width (units r0) about the
    /// dipole centre.
    pub zoom: Option<f64>,
    /// Width of the map itself, pixels.
    pub width_px: f64,
    pub title: Option<String>,
}

impl Default for StrainMapOptions {
    fn default() -> Self {
        StrainMapOptions {
            threshold: 0.003,
            clip_quantile: 0.95,
            clip: None,
            zoom: None,
            width_px: 860.0,
            title: None,
        }
    }
}

/// Settings of a node-set map.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeMapOptions {
    pub zoom: Option<f64>,
    pub width_px: f64,
    pub title: Option<String>,
    /// Lines of text under the legend.
    pub notes: Vec<String>,
}

impl Default for NodeMapOptions {
    fn default() -> Self {
        NodeMapOptions {
            zoom: None,
            width_px: 860.0,
            title: None,
            notes: Vec::new(),
        }
    }
}

/// One class of nodes on a node-set map.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeClass<'a> {
    pub label: String,
    pub colour: Rgb,
    pub nodes: &'a [usize],
}

/// The world window drawn and its mapping to pixels.
struct View {
    lat: Lattice,
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    /// Pixels per r0.
    s: f64,
    /// Pixel offset of the map's top-left corner.
    ox: f64,
    oy: f64,
}

impl View {
    fn new(
        lat: Lattice,
        zoom: Option<f64>,
        centre: [f64; 2],
        width_px: f64,
        ox: f64,
        oy: f64,
    ) -> View {
        let (w, h) = (lat.width(), lat.height());
        let (x0, y0, x1, y1) = match zoom {
            Some(r) if r > 0.0 && r < 0.5 * w.min(h) => {
                (centre[0] - r, centre[1] - r, centre[0] + r, centre[1] + r)
            }
            // One periodic cell, placed so that no node sits on its edge.
            _ => (-0.25, -0.5 * SQRT3_2, w - 0.25, h - 0.5 * SQRT3_2),
        };
        let s = width_px / (x1 - x0);
        View {
            lat,
            x0,
            y0,
            x1,
            y1,
            s,
            ox,
            oy,
        }
    }
    fn centre(&self) -> [f64; 2] {
        [0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1)]
    }
    fn px(&self, p: [f64; 2]) -> (f64, f64) {
        (
            self.ox + (p[0] - self.x0) * self.s,
            self.oy + (self.y1 - p[1]) * self.s,
        )
    }
    fn width_px(&self) -> f64 {
        (self.x1 - self.x0) * self.s
    }
    fn height_px(&self) -> f64 {
        (self.y1 - self.y0) * self.s
    }
    /// The image of `p` nearest the window centre.
    fn near(&self, p: [f64; 2]) -> [f64; 2] {
        let c = self.centre();
        let d = self.lat.wrap([p[0] - c[0], p[1] - c[1]]);
        [c[0] + d[0], c[1] + d[1]]
    }
    /// The periodic copies of segment `a -> a + v` (a already near the
    /// centre) that touch the window.
    fn copies(&self, a: [f64; 2], v: [f64; 2], pad: f64, out: &mut Vec<([f64; 2], [f64; 2])>) {
        let (w, h) = (self.lat.width(), self.lat.height());
        out.clear();
        for kx in -1..=1 {
            for ky in -1..=1 {
                let p = [a[0] + kx as f64 * w, a[1] + ky as f64 * h];
                let q = [p[0] + v[0], p[1] + v[1]];
                if p[0].max(q[0]) < self.x0 - pad
                    || p[0].min(q[0]) > self.x1 + pad
                    || p[1].max(q[1]) < self.y0 - pad
                    || p[1].min(q[1]) > self.y1 + pad
                {
                    continue;
                }
                out.push((p, q));
            }
        }
    }
    fn clip_def(&self, doc: &mut Doc) {
        let _ = writeln!(
            doc,
            r#"<defs><clipPath id="view"><rect x="{}" y="{}" width="{}" height="{}"/></clipPath>{ARROW}</defs>"#,
            num(self.ox),
            num(self.oy),
            num(self.width_px()),
            num(self.height_px())
        );
    }
    fn frame(&self, doc: &mut Doc) {
        let _ = writeln!(
            doc,
            r##"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#444" stroke-width="1"/>"##,
            num(self.ox),
            num(self.oy),
            num(self.width_px()),
            num(self.height_px())
        );
    }
}

const ARROW: &str = r##"<marker id="arrow" viewBox="0 0 10 10" refX="9" refY="5" markerWidth="4" markerHeight="4" orient="auto" markerUnits="strokeWidth"><path d="M0,0 L10,5 L0,10 z" fill="#111"/></marker>"##;

/// Deformed position of a node and the deformed minimum-image bond vector.
struct Geometry<'a> {
    lat: Lattice,
    u: Option<&'a [f64]>,
}

impl Geometry<'_> {
    fn pos(&self, n: usize) -> [f64; 2] {
        let p = self.lat.position(n);
        match self.u {
            Some(u) => [p[0] + u[2 * n], p[1] + u[2 * n + 1]],
            None => p,
        }
    }
    fn vector(&self, a: usize, b: usize) -> [f64; 2] {
        let v = self.lat.min_image(a, b);
        match self.u {
            Some(u) => [
                v[0] + u[2 * b] - u[2 * a],
                v[1] + u[2 * b + 1] - u[2 * a + 1],
            ],
            None => v,
        }
    }
}

/// Centre of the dipoles (mean of midpoints by minimum image from the
/// first), or the box centre without dipoles.
fn dipole_centre(lat: &Lattice, dipoles: &[DipoleMark]) -> [f64; 2] {
    let mid = |d: &DipoleMark| {
        let p = lat.position(d.nodes[0]);
        let v = lat.min_image(d.nodes[0], d.nodes[1]);
        [p[0] + 0.5 * v[0], p[1] + 0.5 * v[1]]
    };
    let Some(first) = dipoles.first() else {
        return [0.5 * lat.width(), 0.5 * lat.height()];
    };
    let c0 = mid(first);
    let mut s = [0.0, 0.0];
    for d in dipoles {
        let m = mid(d);
        let v = lat.wrap([m[0] - c0[0], m[1] - c0[1]]);
        s[0] += v[0];
        s[1] += v[1];
    }
    let k = dipoles.len() as f64;
    [c0[0] + s[0] / k, c0[1] + s[1] / k]
}

/// Writes the `d` attribute of the segments, or `None` when none touches.
fn segment_path(view: &View, segs: &[([f64; 2], [f64; 2])]) -> String {
    let mut d = String::new();
    for (p, q) in segs {
        let (x1, y1) = view.px(*p);
        let (x2, y2) = view.px(*q);
        let _ = write!(d, "M{} {}L{} {}", num(x1), num(y1), num(x2), num(y2));
    }
    d
}

/// The `q`-quantile of `|x|` (nearest rank), ignoring non-finite values.
pub fn abs_quantile(x: &[f64], q: f64) -> f64 {
    let mut a: Vec<f64> = x
        .iter()
        .map(|v| v.abs())
        .filter(|v| v.is_finite())
        .collect();
    if a.is_empty() {
        return 0.0;
    }
    a.sort_by(f64::total_cmp);
    let k = ((q.clamp(0.0, 1.0) * a.len() as f64).ceil() as usize).clamp(1, a.len()) - 1;
    a[k]
}

/// A "nice" step near `x` (1, 2, 2.5 or 5 times a power of ten).
pub fn nice_step(x: f64) -> f64 {
    if x <= 0.0 || !x.is_finite() {
        return 1.0;
    }
    let e = 10f64.powf(x.log10().floor());
    let m = x / e;
    let n = if m < 1.5 {
        1.0
    } else if m < 2.25 {
        2.0
    } else if m < 3.5 {
        2.5
    } else if m < 7.5 {
        5.0
    } else {
        10.0
    };
    n * e
}

/// The strain map of a solved network: every present bond, coloured by its
/// strain `eps` on the symmetric diverging scale, bold beyond the
/// threshold, with the colour bar, dipole nodes and force arrows.
///
/// Structure (relied on by tests and the dashboard): `<g id="bonds">` holds
/// exactly one `<line>` or `<path>` per drawn bond, `<g id="colourbar">` the
/// bar, `<g id="dipoles">` the marks.
pub fn strain_map(input: &MapInput, eps: &[f64], opts: &StrainMapOptions) -> String {
    assert_eq!(input.bonds.len(), eps.len(), "one strain per bond");
    let lat = input.lattice;
    let geo = Geometry {
        lat,
        u: input.displacement,
    };
    let centre = dipole_centre(&lat, input.dipoles);
    let (mx, top) = (20.0, if opts.title.is_some() { 44.0 } else { 20.0 });
    let view = View::new(lat, opts.zoom, centre, opts.width_px, mx, top);
    let bar_w = 150.0;
    let total_w = mx + view.width_px() + bar_w;
    let total_h = (top + view.height_px() + 20.0).max(top + 360.0);
    let title = opts
        .title
        .clone()
        .unwrap_or_else(|| "strain map".to_string());
    let mut doc = Doc::new(total_w, total_h, &title);
    view.clip_def(&mut doc);
    let thin = (0.09 * view.s).clamp(0.4, 3.0);
    let bold = (0.24 * view.s).clamp(1.4, 8.0);
    let _ = writeln!(doc, "<style>.bold{{stroke-width:{}px}}</style>", num(bold));
    if opts.title.is_some() {
        doc.text(mx, 26.0, "start", r#"font-size="16""#, &title);
    }

    // Saturation of the colour scale.
    let clip = match opts.clip {
        Some(c) if c > 0.0 => c,
        _ => {
            let q = abs_quantile(eps, opts.clip_quantile);
            if q > 0.0 {
                q
            } else {
                opts.threshold.max(1e-12)
            }
        }
    };

    // Bonds, weakest first so strong bonds lie on top.
    let mut order: Vec<usize> = (0..eps.len()).collect();
    order.sort_by(|&a, &b| eps[a].abs().total_cmp(&eps[b].abs()));
    let _ = writeln!(
        doc,
        r#"<g id="bonds" clip-path="url(#view)" stroke-width="{}" stroke-linecap="round" fill="none">"#,
        num(thin)
    );
    let mut segs = Vec::with_capacity(9);
    for k in order {
        let [a, b] = input.bonds[k];
        let p = view.near(geo.pos(a));
        let v = geo.vector(a, b);
        view.copies(p, v, 1.0, &mut segs);
        if segs.is_empty() {
            continue;
        }
        let e = eps[k];
        let colour = diverging(e / clip).hex();
        let class = if e.abs() > opts.threshold {
            r#" class="bold""#
        } else {
            ""
        };
        if segs.len() == 1 {
            let (x1, y1) = view.px(segs[0].0);
            let (x2, y2) = view.px(segs[0].1);
            let _ = writeln!(
                doc,
                r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="{colour}"{class}/>"#,
                num(x1),
                num(y1),
                num(x2),
                num(y2)
            );
        } else {
            let _ = writeln!(
                doc,
                r#"<path d="{}" stroke="{colour}"{class}/>"#,
                segment_path(&view, &segs)
            );
        }
    }
    doc.raw("</g>\n");
    draw_dipoles(&mut doc, &view, &geo, input.dipoles);
    view.frame(&mut doc);

    // Colour bar.
    let bx = mx + view.width_px() + 28.0;
    let (by, bh, bw) = (top + 20.0, 260.0, 18.0);
    let _ = writeln!(doc, r#"<g id="colourbar">"#);
    doc.text(bx, by - 8.0, "start", "", "tension  ε > 0");
    let n = 64;
    for i in 0..n {
        // Top = +clip, bottom = -clip.
        let t = 1.0 - (i as f64 + 0.5) * 2.0 / n as f64;
        let _ = writeln!(
            doc,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{}"/>"#,
            num(bx),
            num(by + i as f64 * bh / n as f64),
            num(bw),
            num(bh / n as f64 + 0.3),
            diverging(t).hex()
        );
    }
    let _ = writeln!(
        doc,
        r##"<rect x="{}" y="{}" width="{}" height="{}" fill="none" stroke="#444"/>"##,
        num(bx),
        num(by),
        num(bw),
        num(bh)
    );
    let ypos = |e: f64| by + bh * (0.5 - 0.5 * e / clip);
    let step = nice_step(clip / 2.0);
    let mut k = -((clip / step).floor() as i64);
    while k as f64 * step <= clip * (1.0 + 1e-9) {
        let e = k as f64 * step;
        let y = ypos(e);
        let _ = writeln!(
            doc,
            r##"<line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="#444"/>"##,
            num(bx + bw),
            num(bx + bw + 5.0),
            y = num(y)
        );
        doc.text(
            bx + bw + 8.0,
            y + 4.0,
            "start",
            r#"class="tick""#,
            &value(e),
        );
        k += 1;
    }
    if opts.threshold > 0.0 && opts.threshold < clip {
        for e in [opts.threshold, -opts.threshold] {
            let y = ypos(e);
            let _ = writeln!(
                doc,
                r##"<line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="#000" stroke-width="2"/>"##,
                num(bx - 4.0),
                num(bx + bw),
                y = num(y)
            );
        }
        doc.text(
            bx - 6.0,
            ypos(opts.threshold) + 4.0,
            "end",
            r#"font-size="10""#,
            "+ε_th",
        );
        doc.text(
            bx - 6.0,
            ypos(-opts.threshold) + 4.0,
            "end",
            r#"font-size="10""#,
            "−ε_th",
        );
    }
    doc.text(bx, by + bh + 18.0, "start", "", "compression  ε < 0");
    if opts.threshold >= clip {
        doc.text(
            bx - 10.0,
            by + bh + 100.0,
            "start",
            r#"font-size="11""#,
            "(ε_th beyond the scale)",
        );
    }
    let how = match opts.clip {
        Some(c) if c > 0.0 => "set".to_string(),
        _ => format!("{:.0}th pct of |ε|", 100.0 * opts.clip_quantile),
    };
    doc.text(
        bx - 10.0,
        by + bh + 40.0,
        "start",
        r#"font-size="11" id="clip-note""#,
        &format!("clipped at ±{}", value(clip)),
    );
    doc.text(
        bx - 10.0,
        by + bh + 54.0,
        "start",
        r#"font-size="11""#,
        &format!("({how})"),
    );
    doc.text(
        bx - 10.0,
        by + bh + 72.0,
        "start",
        r#"font-size="11""#,
        &format!("bold: |ε| > {}", value(opts.threshold)),
    );
    let max = eps.iter().fold(0.0f64, |m, e| m.max(e.abs()));
    doc.text(
        bx - 10.0,
        by + bh + 86.0,
        "start",
        r#"font-size="11""#,
        &format!("max |ε| = {}", value(max)),
    );
    doc.raw("</g>\n");
    doc.finish()
}

fn draw_dipoles(doc: &mut Doc, view: &View, geo: &Geometry, dipoles: &[DipoleMark]) {
    let _ = writeln!(doc, r#"<g id="dipoles" clip-path="url(#view)">"#);
    let r = (0.3 * view.s).clamp(3.0, 10.0);
    let aw = (0.12 * view.s).clamp(1.5, 4.0);
    for d in dipoles {
        let [m, n] = d.nodes;
        let pm = view.near(geo.pos(m));
        let v = geo.vector(m, n);
        let pn = [pm[0] + v[0], pm[1] + v[1]];
        let len = v[0].hypot(v[1]).max(1e-12);
        let dir = [v[0] / len, v[1] / len];
        // Arrow length: 1.5 r0 at f = 0.4, at least 3 arrow heads.
        let al = (1.5 * d.force.abs() / 0.4).clamp(0.6, 3.0) * view.s;
        let al = al.max(4.0 * aw).max(18.0);
        for p in [pm, pn] {
            let (x, y) = view.px(p);
            let _ = writeln!(
                doc,
                r##"<circle class="dipole-node" cx="{}" cy="{}" r="{}" fill="#ffd400" stroke="#111" stroke-width="1.5"/>"##,
                num(x),
                num(y),
                num(r)
            );
        }
        // Force arrows on top, black on a white halo so they show on the
        // dark strained bonds around the dipole.
        for (p, sgn) in [(pm, d.sign), (pn, -d.sign)] {
            let (x, y) = view.px(p);
            // Screen y points down.
            let (dx, dy) = (sgn * dir[0], -sgn * dir[1]);
            let (x2, y2) = (x + dx * al, y + dy * al);
            let _ = writeln!(
                doc,
                r##"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="white" stroke-width="{}" stroke-linecap="round"/>"##,
                num(x),
                num(y),
                num(x2),
                num(y2),
                num(aw + 3.0)
            );
            let _ = writeln!(
                doc,
                r##"<line class="force" x1="{}" y1="{}" x2="{}" y2="{}" stroke="#111" stroke-width="{}" marker-end="url(#arrow)"/>"##,
                num(x),
                num(y),
                num(x2),
                num(y2),
                num(aw)
            );
        }
    }
    doc.raw("</g>\n");
}

/// A map of node sets over the network (bonds in grey): one colour per
/// class, with a legend giving each class's node count. `<g id="class-K">`
/// holds one `<circle>` per drawn node of class `K` (0-based).
pub fn node_map(input: &MapInput, classes: &[NodeClass], opts: &NodeMapOptions) -> String {
    let lat = input.lattice;
    let geo = Geometry {
        lat,
        u: input.displacement,
    };
    let centre = dipole_centre(&lat, input.dipoles);
    let (mx, top) = (20.0, if opts.title.is_some() { 44.0 } else { 20.0 });
    let view = View::new(lat, opts.zoom, centre, opts.width_px, mx, top);
    let legend_w = 250.0;
    let total_w = mx + view.width_px() + legend_w;
    let total_h = (top + view.height_px() + 20.0)
        .max(top + 40.0 + 22.0 * classes.len() as f64 + 16.0 * opts.notes.len() as f64);
    let title = opts.title.clone().unwrap_or_else(|| "node map".to_string());
    let mut doc = Doc::new(total_w, total_h, &title);
    view.clip_def(&mut doc);
    if opts.title.is_some() {
        doc.text(mx, 26.0, "start", r#"font-size="16""#, &title);
    }
    let thin = (0.07 * view.s).clamp(0.4, 2.0);
    // All bonds as one path (grey).
    let mut d = String::new();
    let mut segs = Vec::with_capacity(9);
    for &[a, b] in input.bonds {
        let p = view.near(geo.pos(a));
        view.copies(p, geo.vector(a, b), 1.0, &mut segs);
        d.push_str(&segment_path(&view, &segs));
    }
    let _ = writeln!(
        doc,
        r##"<path id="network" clip-path="url(#view)" d="{d}" stroke="#b8b8b8" stroke-width="{}" fill="none"/>"##,
        num(thin)
    );
    let r = (0.28 * view.s).clamp(1.2, 8.0);
    let (w, h) = (lat.width(), lat.height());
    for (k, class) in classes.iter().enumerate() {
        let _ = writeln!(
            doc,
            r#"<g id="class-{k}" clip-path="url(#view)" fill="{}">"#,
            class.colour.hex()
        );
        for &n in class.nodes {
            if n >= lat.nodes() {
                continue;
            }
            let p = view.near(geo.pos(n));
            for kx in -1..=1 {
                for ky in -1..=1 {
                    let q = [p[0] + kx as f64 * w, p[1] + ky as f64 * h];
                    if q[0] < view.x0 - 0.5
                        || q[0] > view.x1 + 0.5
                        || q[1] < view.y0 - 0.5
                        || q[1] > view.y1 + 0.5
                    {
                        continue;
                    }
                    let (x, y) = view.px(q);
                    let _ = writeln!(
                        doc,
                        r#"<circle cx="{}" cy="{}" r="{}"/>"#,
                        num(x),
                        num(y),
                        num(r)
                    );
                }
            }
        }
        doc.raw("</g>\n");
    }
    draw_dipoles(&mut doc, &view, &geo, input.dipoles);
    view.frame(&mut doc);
    // Legend.
    let lx = mx + view.width_px() + 20.0;
    let _ = writeln!(doc, r#"<g id="legend">"#);
    for (k, class) in classes.iter().enumerate() {
        let y = top + 20.0 + 22.0 * k as f64;
        let _ = writeln!(
            doc,
            r#"<circle cx="{}" cy="{}" r="6" fill="{}"/>"#,
            num(lx + 6.0),
            num(y),
            class.colour.hex()
        );
        doc.text(
            lx + 18.0,
            y + 4.0,
            "start",
            "",
            &format!("{}: {}", class.label, class.nodes.len()),
        );
    }
    for (k, note) in opts.notes.iter().enumerate() {
        let y = top + 28.0 + 22.0 * classes.len() as f64 + 16.0 * k as f64;
        doc.text(lx, y, "start", r#"font-size="11""#, note);
    }
    doc.raw("</g>\n");
    doc.finish()
}

/// Tension blue, compression red, both purple.
pub const TENSILE: Rgb = Rgb(30, 80, 200);
pub const COMPRESSIVE: Rgb = Rgb(200, 40, 30);
pub const BOTH: Rgb = Rgb(140, 40, 160);

/// The cluster map: nodes of the tensile and compressive clusters (nodes in
/// both drawn as a third class).
pub fn cluster_map(
    input: &MapInput,
    tensile: &[usize],
    compressive: &[usize],
    threshold: f64,
    opts: &NodeMapOptions,
) -> String {
    let n = input.lattice.nodes();
    let mut flag = vec![0u8; n];
    for &i in tensile.iter().filter(|&&i| i < n) {
        flag[i] |= 1;
    }
    for &i in compressive.iter().filter(|&&i| i < n) {
        flag[i] |= 2;
    }
    let only = |f: u8| -> Vec<usize> { (0..n).filter(|&i| flag[i] == f).collect() };
    let (t, c, b) = (only(1), only(2), only(3));
    let mut o = opts.clone();
    if o.title.is_none() {
        o.title = Some(format!("strain clusters, |ε| > {}", value(threshold)));
    }
    o.notes
        .push(format!("tensile cluster: N = {}", t.len() + b.len()));
    o.notes
        .push(format!("compressive cluster: N = {}", c.len() + b.len()));
    node_map(
        input,
        &[
            NodeClass {
                label: "tensile only".to_string(),
                colour: TENSILE,
                nodes: &t,
            },
            NodeClass {
                label: "compressive only".to_string(),
                colour: COMPRESSIVE,
                nodes: &c,
            },
            NodeClass {
                label: "tensile and compressive".into(),
                colour: BOTH,
                nodes: &b,
            },
        ],
        &o,
    )
}

/// The two-dipole class map (SPEC.md §4 cluster interaction): common
/// `(C1 u C2) n C12`, gained `C12 - (C1 u C2)`, shielded `C1 - C12`.
pub fn interaction_map(
    input: &MapInput,
    common: &[usize],
    gained: &[usize],
    shielded: &[usize],
    opts: &NodeMapOptions,
) -> String {
    let mut o = opts.clone();
    if o.title.is_none() {
        o.title = Some("two-dipole cluster classes".into());
    }
    node_map(
        input,
        &[
            NodeClass {
                label: "common".into(),
                colour: Rgb(90, 90, 90),
                nodes: common,
            },
            NodeClass {
                label: "gained".into(),
                colour: Rgb(0, 158, 115),
                nodes: gained,
            },
            NodeClass {
                label: "shielded".into(),
                colour: Rgb(230, 120, 0),
                nodes: shielded,
            },
        ],
        &o,
    )
}

/// Node classes from the three cluster node sets `C12`, `C1`, `C2`.
pub fn interaction_classes(
    nodes: usize,
    c12: &[usize],
    c1: &[usize],
    c2: &[usize],
) -> (Vec<usize>, Vec<usize>, Vec<usize>) {
    // Bits: 1 in C12, 2 in C1, 4 in C2.
    let mut f = vec![0u8; nodes];
    for (set, bit) in [(c12, 1u8), (c1, 2), (c2, 4)] {
        for &i in set.iter().filter(|&&i| i < nodes) {
            f[i] |= bit;
        }
    }
    let pick = |keep: &dyn Fn(u8) -> bool| (0..nodes).filter(|&i| keep(f[i])).collect::<Vec<_>>();
    (
        pick(&|v| v & 1 != 0 && v & 6 != 0),
        pick(&|v| v == 1),
        pick(&|v| v & 2 != 0 && v & 1 == 0),
    )
}

/// Nodes incident to a bond with `eps > th` (tensile) and `eps < -th`
/// (compressive), sorted: the cluster sets, computed here when a caller has
/// only the strain field.
pub fn cluster_nodes(
    nodes: usize,
    bonds: &[[usize; 2]],
    eps: &[f64],
    th: f64,
) -> (Vec<usize>, Vec<usize>) {
    let mut f = vec![0u8; nodes];
    for (&[a, b], &e) in bonds.iter().zip(eps) {
        let bit = if e > th {
            1
        } else if e < -th {
            2
        } else {
            continue;
        };
        if a < nodes && b < nodes {
            f[a] |= bit;
            f[b] |= bit;
        }
    }
    (
        (0..nodes).filter(|&i| f[i] & 1 != 0).collect(),
        (0..nodes).filter(|&i| f[i] & 2 != 0).collect(),
    )
}
