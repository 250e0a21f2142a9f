//! The paper's plots as hand-written SVG on log-log axes: strain-energy
//! decay per annulus (Fig. 6), the strain histogram (Fig. 7), the
//! interaction energy against separation, and cluster size against force.
//!
//! [`LogLog`] is the one plotting engine; the named functions only choose
//! series and guides. Every plot is a `<g id="plot">` area with
//! `<g id="series-K">` per series (one `<circle>` per point) and
//! `<g id="guides">` for the power-law guides.

use std::fmt::Write;

use super::colour::{sequential, Rgb};
use super::svg::{esc, num, value, Doc};

/// One point: `x`, `y`, optional symmetric error on `y`, optional own
/// colour (else the series').
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub err: Option<f64>,
    pub colour: Option<Rgb>,
    /// Draw as an open marker (for example a repulsive interaction).
    pub open: bool,
}

impl Point {
    pub fn new(x: f64, y: f64) -> Point {
        Point {
            x,
            y,
            err: None,
            colour: None,
            open: false,
        }
    }
}

/// A data series.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    pub label: String,
    pub colour: Rgb,
    pub points: Vec<Point>,
    /// Join the points by a line.
    pub line: bool,
}

/// A power law `y = a x^slope` drawn across the plot.
#[derive(Debug, Clone, PartialEq)]
pub struct Guide {
    pub label: String,
    pub slope: f64,
    /// A point the line passes through.
    pub through: (f64, f64),
    /// Restrict to this x range (default: the whole axis).
    pub range: Option<(f64, f64)>,
    pub dashed: bool,
    pub colour: Rgb,
}

/// A colour bar for points coloured by a third quantity.
#[derive(Debug, Clone, PartialEq)]
pub struct ColourScale {
    pub label: String,
    pub min: f64,
    pub max: f64,
}

/// A log-log plot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LogLog {
    pub title: String,
    pub xlabel: String,
    pub ylabel: String,
    pub series: Vec<Series>,
    pub guides: Vec<Guide>,
    pub colour_scale: Option<ColourScale>,
    /// Lines of text under the legend.
    pub notes: Vec<String>,
}

const W: f64 = 720.0;
const H: f64 = 480.0;
const L: f64 = 80.0;
const R: f64 = 190.0;
const T: f64 = 46.0;
const B: f64 = 56.0;

fn decades(lo: f64, hi: f64) -> (f64, f64) {
    let (mut a, mut b) = (lo.log10().floor(), hi.log10().ceil());
    if b <= a {
        b = a + 1.0;
    }
    if !a.is_finite() || !b.is_finite() {
        a = 0.0;
        b = 1.0;
    }
    (a, b)
}

impl LogLog {
    /// Renders the plot. Points with a non-positive or non-finite
    /// coordinate cannot sit on log axes and are left out (counted in a
    /// note).
    pub fn render(&self) -> String {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        let mut dropped = 0usize;
        for s in &self.series {
            for p in &s.points {
                if ok(p.x) && ok(p.y) {
                    xs.push(p.x);
                    ys.push(p.y);
                    if let Some(e) = p.err {
                        if ok(p.y + e) {
                            ys.push(p.y + e);
                        }
                        if ok(p.y - e) {
                            ys.push(p.y - e);
                        }
                    }
                } else {
                    dropped += 1;
                }
            }
        }
        let min = |v: &[f64]| v.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = |v: &[f64]| v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let (xa, xb) = if xs.is_empty() {
            (0.0, 1.0)
        } else {
            decades(min(&xs), max(&xs))
        };
        let (ya, yb) = if ys.is_empty() {
            (0.0, 1.0)
        } else {
            decades(min(&ys), max(&ys))
        };
        let (pw, ph) = (W - L - R, H - T - B);
        let sx = |x: f64| L + (x.log10() - xa) / (xb - xa) * pw;
        let sy = |y: f64| T + (yb - y.log10()) / (yb - ya) * ph;
        let mut doc = Doc::new(W, H, &self.title);
        let _ = writeln!(
            doc,
            r#"<defs><clipPath id="plotarea"><rect x="{L}" y="{T}" width="{}" height="{}"/></clipPath></defs>"#,
            num(pw),
            num(ph)
        );
        doc.text(L, 26.0, "start", r#"font-size="16""#, &self.title);
        // Axes and ticks.
        let _ = writeln!(doc, r##"<g id="axes" stroke="#333" fill="none">"##);
        let _ = writeln!(
            doc,
            r#"<rect x="{L}" y="{T}" width="{}" height="{}"/>"#,
            num(pw),
            num(ph)
        );
        let mut labels = String::new();
        for (a, b, horizontal) in [(xa, xb, true), (ya, yb, false)] {
            let span = (b - a) as i64;
            let every = if span > 8 { 2 } else { 1 };
            let mut k = a as i64;
            while k <= b as i64 {
                for m in 1..10 {
                    let v = m as f64 * 10f64.powi(k as i32);
                    let lv = v.log10();
                    if lv > b + 1e-9 {
                        break;
                    }
                    let len = if m == 1 { 7.0 } else { 3.5 };
                    if horizontal {
                        let x = sx(v);
                        let _ = writeln!(
                            doc,
                            r#"<line x1="{x}" y1="{}" x2="{x}" y2="{}"/>"#,
                            num(T + ph),
                            num(T + ph - len),
                            x = num(x)
                        );
                        if m == 1 && (k - a as i64) % every == 0 {
                            let _ = write!(
                                labels,
                                r#"<text class="tick" x="{}" y="{}" text-anchor="middle">10<tspan dy="-6" font-size="9">{}</tspan></text>"#,
                                num(x),
                                num(T + ph + 18.0),
                                k
                            );
                            labels.push('\n');
                        }
                    } else {
                        let y = sy(v);
                        let _ = writeln!(
                            doc,
                            r#"<line x1="{}" y1="{y}" x2="{}" y2="{y}"/>"#,
                            num(L),
                            num(L + len),
                            y = num(y)
                        );
                        if m == 1 && (k - a as i64) % every == 0 {
                            let _ = write!(
                                labels,
                                r#"<text class="tick" x="{}" y="{}" text-anchor="end">10<tspan dy="-6" font-size="9">{}</tspan></text>"#,
                                num(L - 8.0),
                                num(y + 4.0),
                                k
                            );
                            labels.push('\n');
                        }
                    }
                }
                k += 1;
            }
        }
        doc.raw("</g>\n");
        doc.raw(&labels);
        doc.text(L + pw / 2.0, H - 12.0, "middle", "", &self.xlabel);
        let _ = writeln!(
            doc,
            r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">{}</text>"#,
            num(T + ph / 2.0),
            num(T + ph / 2.0),
            esc(&self.ylabel)
        );
        // Guides.
        let _ = writeln!(
            doc,
            r#"<g id="guides" clip-path="url(#plotarea)" fill="none">"#
        );
        for g in &self.guides {
            let (x0, y0) = g.through;
            if !(ok(x0) && ok(y0)) {
                continue;
            }
            let (lo, hi) = g.range.unwrap_or((10f64.powf(xa), 10f64.powf(xb)));
            let f = |x: f64| y0 * (x / x0).powf(g.slope);
            let dash = if g.dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = writeln!(
                doc,
                r#"<line x1="{}" y1="{}" x2="{}" y2="{}" stroke="{}" stroke-width="1.6"{dash}/>"#,
                num(sx(lo)),
                num(sy(f(lo))),
                num(sx(hi)),
                num(sy(f(hi))),
                g.colour.hex()
            );
        }
        doc.raw("</g>\n");
        // Series.
        for (k, s) in self.series.iter().enumerate() {
            let _ = writeln!(doc, r#"<g id="series-{k}" clip-path="url(#plotarea)">"#);
            let pts: Vec<&Point> = s.points.iter().filter(|p| ok(p.x) && ok(p.y)).collect();
            if s.line && pts.len() > 1 {
                let mut d = String::new();
                for (i, p) in pts.iter().enumerate() {
                    let _ = write!(
                        d,
                        "{}{} {}",
                        if i == 0 { "M" } else { "L" },
                        num(sx(p.x)),
                        num(sy(p.y))
                    );
                }
                let _ = writeln!(
                    doc,
                    r#"<path d="{d}" stroke="{}" stroke-width="1.2" fill="none"/>"#,
                    s.colour.hex()
                );
            }
            for p in &pts {
                let c = p.colour.unwrap_or(s.colour).hex();
                if let Some(e) = p.err {
                    let hi = p.y + e;
                    let lo = if p.y - e > 0.0 {
                        p.y - e
                    } else {
                        10f64.powf(ya)
                    };
                    let x = num(sx(p.x));
                    let _ = writeln!(
                        doc,
                        r#"<path class="errorbar" d="M{x} {}L{x} {}M{} {}L{} {}M{} {}L{} {}" stroke="{c}" fill="none"/>"#,
                        num(sy(lo)),
                        num(sy(hi)),
                        num(sx(p.x) - 4.0),
                        num(sy(lo)),
                        num(sx(p.x) + 4.0),
                        num(sy(lo)),
                        num(sx(p.x) - 4.0),
                        num(sy(hi)),
                        num(sx(p.x) + 4.0),
                        num(sy(hi))
                    );
                }
                let fill = if p.open {
                    "white".to_string()
                } else {
                    c.clone()
                };
                let _ = writeln!(
                    doc,
                    r#"<circle cx="{}" cy="{}" r="4" fill="{fill}" stroke="{c}" stroke-width="1.4"/>"#,
                    num(sx(p.x)),
                    num(sy(p.y))
                );
            }
            doc.raw("</g>\n");
        }
        // Legend.
        let lx = L + pw + 16.0;
        let mut ly = T + 12.0;
        let _ = writeln!(doc, r#"<g id="legend" font-size="11">"#);
        for s in &self.series {
            let _ = writeln!(
                doc,
                r#"<circle cx="{}" cy="{}" r="4" fill="{c}" stroke="{c}"/>"#,
                num(lx + 6.0),
                num(ly),
                c = s.colour.hex()
            );
            doc.text(lx + 16.0, ly + 4.0, "start", "", &s.label);
            ly += 18.0;
        }
        for g in &self.guides {
            let dash = if g.dashed {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = writeln!(
                doc,
                r#"<line x1="{}" y1="{y}" x2="{}" y2="{y}" stroke="{}" stroke-width="1.6"{dash}/>"#,
                num(lx),
                num(lx + 12.0),
                g.colour.hex(),
                y = num(ly)
            );
            doc.text(lx + 16.0, ly + 4.0, "start", "", &g.label);
            ly += 18.0;
        }
        if let Some(cs) = &self.colour_scale {
            ly += 8.0;
            doc.text(lx, ly + 4.0, "start", "", &cs.label);
            ly += 12.0;
            let n = 32;
            for i in 0..n {
                let t = i as f64 / (n - 1) as f64;
                let _ = writeln!(
                    doc,
                    r#"<rect x="{}" y="{}" width="{}" height="14" fill="{}"/>"#,
                    num(lx + i as f64 * 4.0),
                    num(ly),
                    num(4.3),
                    sequential(t).hex()
                );
            }
            doc.text(lx, ly + 28.0, "start", "", &value(cs.min));
            doc.text(lx + 128.0, ly + 28.0, "end", "", &value(cs.max));
            ly += 40.0;
        }
        let mut notes = self.notes.clone();
        if dropped > 0 {
            notes.push(format!("{dropped} point(s) ≤ 0 not shown"));
        }
        for n in &notes {
            ly += 4.0;
            doc.text(lx, ly + 4.0, "start", "", n);
            ly += 16.0;
        }
        doc.raw("</g>\n");
        doc.finish()
    }
}

/// Least-squares slope and intercept of `log y` against `log x`.
pub fn fit_power_law(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0 && x.is_finite() && y.is_finite())
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    if pts.len() < 2 {
        return None;
    }
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    Some((slope, my - slope * mx))
}

/// The strain-energy decay as drawn: one entry per annulus.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct DecayData {
    /// Annulus mid-radius `R + dR/2`.
    pub radius: Vec<f64>,
    /// Mean `(mu/2) eps^2` over the annulus' bonds.
    pub mean: Vec<f64>,
    /// Whether the annulus is in the fit range.
    pub fitted: Vec<bool>,
    /// The fitted slope as reported (else fitted here).
    pub slope: Option<f64>,
}

const BLACK: Rgb = Rgb(20, 20, 20);
const GREY: Rgb = Rgb(120, 120, 120);
const BLUE: Rgb = Rgb(30, 80, 200);
const RED: Rgb = Rgb(200, 40, 30);

/// Strain-energy decay per annulus (Fig. 6) with the `r^-4` guide and the
/// fitted power law.
pub fn decay_plot(d: &DecayData, title: &str) -> String {
    let pts: Vec<Point> = d
        .radius
        .iter()
        .zip(&d.mean)
        .enumerate()
        .map(|(i, (&r, &m))| {
            let mut p = Point::new(r, m);
            p.open = !d.fitted.get(i).copied().unwrap_or(true);
            p
        })
        .collect();
    let fit_pts: Vec<(f64, f64)> = d
        .radius
        .iter()
        .zip(&d.mean)
        .enumerate()
        .filter(|(i, _)| d.fitted.get(*i).copied().unwrap_or(true))
        .map(|(_, (&r, &m))| (r, m))
        .collect();
    let fit = fit_power_law(&fit_pts);
    let slope = d.slope.or(fit.map(|f| f.0));
    let mut guides = Vec::new();
    if let Some(&(r0, m0)) = fit_pts.iter().find(|(r, m)| *r > 0.0 && *m > 0.0) {
        guides.push(Guide {
            label: "r⁻⁴ (continuum)".into(),
            slope: -4.0,
            through: (r0, m0),
            range: None,
            dashed: true,
            colour: GREY,
        });
    }
    if let (Some((s, c)), Some(lo), Some(hi)) = (
        fit,
        fit_pts.iter().map(|p| p.0).reduce(f64::min),
        fit_pts.iter().map(|p| p.0).reduce(f64::max),
    ) {
        guides.push(Guide {
            label: format!("fit, slope {}", value(s)),
            slope: s,
            through: (1.0, c.exp()),
            range: Some((lo, hi)),
            dashed: false,
            colour: RED,
        });
    }
    let mut notes = Vec::new();
    if let Some(s) = slope {
        notes.push(format!("fitted slope = {}", value(s)));
    }
    if pts.iter().any(|p| p.open) {
        notes.push("open: not fitted".into());
    }
    LogLog {
        title: title.into(),
        xlabel: "annulus mid-radius r / r0".into(),
        ylabel: "mean strain energy per bond".into(),
        series: vec![Series {
            label: "annulus mean".into(),
            colour: BLACK,
            points: pts,
            line: false,
        }],
        guides,
        colour_scale: None,
        notes,
    }
    .render()
}

/// One bin of a strain histogram, in `x = eps / eps_th`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistogramBin {
    pub lo: f64,
    pub hi: f64,
    /// Fraction of the histogrammed bonds in this bin.
    pub fraction: f64,
    /// Mean distance of the bin's bonds from the dipole centre (r0).
    pub mean_distance: Option<f64>,
}

/// The strain histogram (Fig. 7): the number density `n(x) = fraction / bin
/// width` against `x = eps / eps_th` at the bins' geometric centres, each
/// point coloured by the mean distance of its bonds, with the affine
/// `eps^-2` guide.
pub fn histogram_plot(bins: &[HistogramBin], title: &str) -> String {
    let dists: Vec<f64> = bins
        .iter()
        .filter(|b| b.fraction > 0.0)
        .filter_map(|b| b.mean_distance)
        .filter(|d| d.is_finite())
        .collect();
    let dmin = dists.iter().cloned().fold(f64::INFINITY, f64::min);
    let dmax = dists.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let (dmin, dmax) = if dists.is_empty() {
        (0.0, 1.0)
    } else {
        (dmin, dmax)
    };
    let pts: Vec<Point> = bins
        .iter()
        .filter(|b| b.lo > 0.0 && b.hi > b.lo)
        .map(|b| {
            let mut p = Point::new((b.lo * b.hi).sqrt(), b.fraction / (b.hi - b.lo));
            p.colour = b.mean_distance.map(|d| {
                sequential(if dmax > dmin {
                    (d - dmin) / (dmax - dmin)
                } else {
                    0.5
                })
            });
            p
        })
        .collect();
    let mut guides = Vec::new();
    // Through the densest point of the middle decades.
    if let Some(p) = pts
        .iter()
        .filter(|p| p.y > 0.0)
        .nth(pts.iter().filter(|p| p.y > 0.0).count() / 2)
    {
        guides.push(Guide {
            label: "ε⁻² (affine)".into(),
            slope: -2.0,
            through: (p.x, p.y),
            range: None,
            dashed: true,
            colour: GREY,
        });
    }
    LogLog {
        title: title.into(),
        xlabel: "ε / ε_th".into(),
        ylabel: "n(ε)  (fraction per unit ε/ε_th)".into(),
        series: vec![Series {
            label: "tensile bonds".into(),
            colour: BLACK,
            points: pts,
            line: false,
        }],
        guides,
        colour_scale: Some(ColourScale {
            label: "mean distance / r0".into(),
            min: dmin,
            max: dmax,
        }),
        notes: vec![],
    }
    .render()
}

/// Colours of the groups of a multi-series plot (one group per value of
/// the axes a sweep varies besides the plotted one).
const GROUP_COLOURS: [Rgb; 6] = [
    BLACK,
    Rgb(30, 80, 200),
    Rgb(200, 40, 30),
    Rgb(20, 140, 60),
    Rgb(150, 60, 170),
    Rgb(210, 130, 0),
];

/// A labelled group of points of a sweep plot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Group<P> {
    /// Legend label (the other axes' values); empty for a lone group.
    pub label: String,
    pub points: Vec<P>,
}

/// `|E_int|` against separation `d` with error bars over seeds and the
/// `d^-2` guide. Points are `(d, mean, std)`; negative means (attractive)
/// are filled, positive (repulsive) open.
pub fn interaction_plot(points: &[(f64, f64, f64)], title: &str) -> String {
    interaction_plot_groups(
        &[Group {
            label: String::new(),
            points: points.to_vec(),
        }],
        title,
        &[],
    )
}

/// [`interaction_plot`] with one series per group (their own colours,
/// labelled by the group), the `d^-2` guide through the first point, and
/// extra notes under the legend.
pub fn interaction_plot_groups(
    groups: &[Group<(f64, f64, f64)>],
    title: &str,
    notes: &[String],
) -> String {
    let series: Vec<Series> = groups
        .iter()
        .enumerate()
        .map(|(k, g)| Series {
            label: if g.label.is_empty() {
                "|E_int| ± std".into()
            } else {
                g.label.clone()
            },
            colour: GROUP_COLOURS[k % GROUP_COLOURS.len()],
            points: g
                .points
                .iter()
                .map(|&(d, m, s)| Point {
                    x: d,
                    y: m.abs(),
                    err: if s > 0.0 { Some(s) } else { None },
                    colour: None,
                    open: m > 0.0,
                })
                .collect(),
            line: false,
        })
        .collect();
    let mut guides = Vec::new();
    if let Some(p) = series
        .iter()
        .flat_map(|s| &s.points)
        .find(|p| p.x > 0.0 && p.y > 0.0 && p.x.is_finite() && p.y.is_finite())
    {
        guides.push(Guide {
            label: "d⁻² (continuum)".into(),
            slope: -2.0,
            through: (p.x, p.y),
            range: None,
            dashed: true,
            colour: GREY,
        });
    }
    let mut all_notes = vec![
        "filled: attractive (E_int < 0)".to_string(),
        "open: repulsive".to_string(),
    ];
    all_notes.extend(notes.iter().cloned());
    LogLog {
        title: title.into(),
        xlabel: "separation d / r0".into(),
        ylabel: "|E_int|".into(),
        series,
        guides,
        colour_scale: None,
        notes: all_notes,
    }
    .render()
}

/// Cluster size `N` and radius of gyration `Rg` against force. Points are
/// `(force, N, Rg)`.
pub fn cluster_size_plot(points: &[(f64, f64, f64)], title: &str) -> String {
    cluster_size_plot_groups(
        &[Group {
            label: String::new(),
            points: points
                .iter()
                .map(|&(f, n, r)| ClusterPoint {
                    force: f,
                    n,
                    n_std: None,
                    rg: r,
                    rg_std: None,
                })
                .collect(),
        }],
        title,
        &[],
    )
}

/// One point of the cluster-size plot, with optional spreads over seeds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterPoint {
    pub force: f64,
    pub n: f64,
    pub n_std: Option<f64>,
    pub rg: f64,
    pub rg_std: Option<f64>,
}

/// [`cluster_size_plot`] with an `N` and an `Rg` series per group (blue
/// and red shades), error bars where a spread is given, and extra notes.
pub fn cluster_size_plot_groups(
    groups: &[Group<ClusterPoint>],
    title: &str,
    notes: &[String],
) -> String {
    let shade = |c: Rgb, k: usize, n: usize| {
        // Darkest first; later groups lighter.
        let t = if n > 1 {
            0.6 * k as f64 / (n - 1) as f64
        } else {
            0.0
        };
        let mix = |a: u8| (a as f64 + t * (235.0 - a as f64)).round() as u8;
        Rgb(mix(c.0), mix(c.1), mix(c.2))
    };
    let err = |e: Option<f64>| e.filter(|e| *e > 0.0 && e.is_finite());
    let mut series = Vec::new();
    for (k, g) in groups.iter().enumerate() {
        let suffix = if g.label.is_empty() {
            String::new()
        } else {
            format!(" ({})", g.label)
        };
        let mut pts = g.points.clone();
        pts.sort_by(|a, b| a.force.total_cmp(&b.force));
        series.push(Series {
            label: format!("N{suffix}"),
            colour: shade(BLUE, k, groups.len()),
            points: pts
                .iter()
                .map(|p| Point {
                    err: err(p.n_std),
                    ..Point::new(p.force, p.n)
                })
                .collect(),
            line: true,
        });
        series.push(Series {
            label: format!("Rg{suffix}"),
            colour: shade(RED, k, groups.len()),
            points: pts
                .iter()
                .map(|p| Point {
                    err: err(p.rg_std),
                    ..Point::new(p.force, p.rg)
                })
                .collect(),
            line: true,
        });
    }
    LogLog {
        title: title.into(),
        xlabel: "force f".into(),
        ylabel: "N (nodes), Rg (r0)".into(),
        series,
        guides: vec![],
        colour_scale: None,
        notes: notes.to_vec(),
    }
    .render()
}

/// A heat map of a value on a grid (the interaction map of the studies:
/// `E_int` over dipole separations `d_x`, `d_y`), on the diverging scale
/// symmetric about zero (attractive `E_int < 0` red, repulsive blue),
/// saturating at the largest `|value|`. `values[j][i]` belongs to
/// `(xs[i], ys[j])`; `None` cells are left blank. `<g id="cells">` holds one
/// `<rect>` per defined cell.
pub fn heat_map(
    xs: &[f64],
    ys: &[f64],
    values: &[Vec<Option<f64>>],
    title: &str,
    xlabel: &str,
    ylabel: &str,
    value_label: &str,
) -> String {
    use super::colour::diverging;
    let (pw, ph) = (W - L - R, H - T - B);
    let nx = xs.len().max(1);
    let ny = ys.len().max(1);
    let (cw, ch) = (pw / nx as f64, ph / ny as f64);
    let max = values
        .iter()
        .flatten()
        .flatten()
        .filter(|v| v.is_finite())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let scale = if max > 0.0 { max } else { 1.0 };
    let mut doc = Doc::new(W, H, title);
    doc.text(L, 26.0, "start", r#"font-size="16""#, title);
    let _ = writeln!(doc, r#"<g id="cells">"#);
    for (j, row) in values.iter().enumerate().take(ny) {
        for (i, v) in row.iter().enumerate().take(nx) {
            let Some(v) = v.filter(|v| v.is_finite()) else {
                continue;
            };
            // Row 0 at the bottom.
            let x = L + i as f64 * cw;
            let y = T + ph - (j + 1) as f64 * ch;
            let _ = writeln!(
                doc,
                r##"<rect x="{}" y="{}" width="{}" height="{}" fill="{}" stroke="#fff" stroke-width="0.5"><title>{}</title></rect>"##,
                num(x),
                num(y),
                num(cw),
                num(ch),
                // Negative (attractive) is red: the compression side.
                diverging(v / scale).hex(),
                esc(&value(v))
            );
        }
    }
    doc.raw("</g>\n");
    let _ = writeln!(
        doc,
        r##"<rect x="{L}" y="{T}" width="{}" height="{}" fill="none" stroke="#333"/>"##,
        num(pw),
        num(ph)
    );
    let every_x = nx.div_ceil(12).max(1);
    for (i, x) in xs.iter().enumerate().step_by(every_x) {
        doc.text(
            L + (i as f64 + 0.5) * cw,
            T + ph + 16.0,
            "middle",
            r#"class="tick""#,
            &value(*x),
        );
    }
    let every_y = ny.div_ceil(12).max(1);
    for (j, y) in ys.iter().enumerate().step_by(every_y) {
        doc.text(
            L - 6.0,
            T + ph - (j as f64 + 0.5) * ch + 4.0,
            "end",
            r#"class="tick""#,
            &value(*y),
        );
    }
    doc.text(L + pw / 2.0, H - 12.0, "middle", "", xlabel);
    let _ = writeln!(
        doc,
        r#"<text x="18" y="{}" text-anchor="middle" transform="rotate(-90 18 {})">{}</text>"#,
        num(T + ph / 2.0),
        num(T + ph / 2.0),
        esc(ylabel)
    );
    // Colour bar.
    let (bx, by, bw, bh) = (L + pw + 30.0, T + 20.0, 18.0, 240.0);
    let _ = writeln!(doc, r#"<g id="colourbar">"#);
    doc.text(bx, by - 8.0, "start", "", value_label);
    let n = 48;
    for k in 0..n {
        let t = 1.0 - (k as f64 + 0.5) * 2.0 / n as f64;
        let _ = writeln!(
            doc,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{}"/>"#,
            num(bx),
            num(by + k as f64 * bh / n as f64),
            num(bw),
            num(bh / n as f64 + 0.3),
            diverging(t).hex()
        );
    }
    for (t, label) in [
        (1.0, value(scale)),
        (0.0, "0".to_string()),
        (-1.0, value(-scale)),
    ] {
        doc.text(
            bx + bw + 6.0,
            by + bh * (0.5 - 0.5 * t) + 4.0,
            "start",
            r#"class="tick""#,
            &label,
        );
    }
    doc.text(
        bx,
        by + bh + 18.0,
        "start",
        r#"font-size="11""#,
        "red: attractive (< 0)",
    );
    doc.text(
        bx,
        by + bh + 32.0,
        "start",
        r#"font-size="11""#,
        "blue: repulsive (> 0)",
    );
    doc.raw("</g>\n");
    doc.finish()
}
