//! Pictures: SVG output parses as XML, holds one line/path per present
//! bond and the colour bar, periodic bonds never cross the picture, the
//! colour scale is symmetric, and the plots and node maps are well formed.
//! PNG: the rasterisation has the SVG's size times the scale, its bonds'
//! colours where the bonds are, and its text drawn with the embedded font.

mod png;

use fibernet::lattice::{Lattice, SQRT3_2};
use fibernet::render::{self, colour, maps, plots, DipoleMark, MapInput, StrainMapOptions};

/// A full L x L lattice's bond pairs (3 L^2, directions 0, 60, 120 deg).
fn full_bonds(lat: &Lattice) -> Vec<[usize; 2]> {
    let mut v = Vec::new();
    for n in 0..lat.nodes() {
        for d in 0..3 {
            v.push([n, lat.neighbour(n, d)]);
        }
    }
    v
}

/// A dipole-like strain pattern: decays as r^-2 from the centre, tension
/// along x-ish bonds and compression elsewhere, with extreme values near.
fn fake_eps(lat: &Lattice, bonds: &[[usize; 2]], c: [f64; 2]) -> Vec<f64> {
    bonds
        .iter()
        .enumerate()
        .map(|(k, &[a, _])| {
            let p = lat.position(a);
            let d = lat.wrap([p[0] - c[0], p[1] - c[1]]);
            let r2 = d[0] * d[0] + d[1] * d[1] + 1.0;
            let s = if k % 3 == 0 { 1.0 } else { -0.6 };
            s * 0.2 / r2
        })
        .collect()
}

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

/// All (x, y) pixel coordinates of a line or path element's segments.
fn segments(n: roxmltree::Node) -> Vec<[f64; 4]> {
    match n.tag_name().name() {
        "line" => vec![[num(n, "x1"), num(n, "y1"), num(n, "x2"), num(n, "y2")]],
        "path" => {
            let d = n.attribute("d").unwrap();
            let nums: Vec<f64> = d
                .split(['M', 'L', ' '])
                .filter(|s| !s.is_empty())
                .map(|s| s.parse().unwrap())
                .collect();
            nums.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect()
        }
        t => panic!("unexpected bond element {t}"),
    }
}

#[test]
fn strain_map_has_one_element_per_bond_and_a_colour_bar() {
    let lat = Lattice::new(16);
    let mut bonds = full_bonds(&lat);
    // Dilute a little: every 7th bond removed.
    bonds = bonds
        .into_iter()
        .enumerate()
        .filter(|(k, _)| k % 7 != 3)
        .map(|(_, b)| b)
        .collect();
    let dip = [DipoleMark {
        nodes: [lat.index(6, 8), lat.index(10, 8)],
        force: 0.4,
        sign: 1.0,
    }];
    let c = [8.0, 8.0 * SQRT3_2];
    let eps = fake_eps(&lat, &bonds, c);
    let input = MapInput {
        lattice: lat,
        bonds: &bonds,
        displacement: None,
        dipoles: &dip,
    };
    let svg = render::strain_map(&input, &eps, &StrainMapOptions::default());
    let doc = parse(&svg);
    let g = by_id(&doc, "bonds");
    let elems: Vec<_> = g.children().filter(|n| n.is_element()).collect();
    assert_eq!(elems.len(), bonds.len(), "one line/path per present bond");
    assert!(elems
        .iter()
        .all(|n| matches!(n.tag_name().name(), "line" | "path")));
    // Bold bonds are exactly those beyond the threshold.
    let bold = elems
        .iter()
        .filter(|n| n.attribute("class") == Some("bold"))
        .count();
    assert_eq!(bold, eps.iter().filter(|e| e.abs() > 0.003).count());
    // Colour bar with ticks and the clip note.
    let bar = by_id(&doc, "colourbar");
    assert!(bar.children().filter(|n| n.has_tag_name("rect")).count() >= 32);
    let ticks: Vec<&str> = bar
        .descendants()
        .filter(|n| n.attribute("class") == Some("tick"))
        .filter_map(|n| n.text())
        .collect();
    assert!(ticks.contains(&"0"), "zero tick: {ticks:?}");
    assert!(ticks.len() >= 3, "{ticks:?}");
    let note = by_id(&doc, "clip-note").text().unwrap();
    let q = maps::abs_quantile(&eps, 0.95);
    assert!(
        note.contains(&fibernet::render::svg::value(q)),
        "{note} vs {q}"
    );
    // Dipole nodes and two force arrows.
    let dg = by_id(&doc, "dipoles");
    assert_eq!(
        dg.children()
            .filter(|n| n.attribute("class") == Some("dipole-node"))
            .count(),
        2
    );
    assert_eq!(
        dg.children()
            .filter(|n| n.attribute("class") == Some("force"))
            .count(),
        2
    );
}

#[test]
fn periodic_bonds_are_short_segments() {
    let lat = Lattice::new(8);
    let bonds = full_bonds(&lat);
    let eps = vec![0.0; bonds.len()];
    let mut u = vec![0.0; 2 * lat.nodes()];
    // Push node 0 a bit outside the box.
    u[0] = -0.3;
    u[1] = -0.2;
    let input = MapInput {
        lattice: lat,
        bonds: &bonds,
        displacement: Some(&u),
        dipoles: &[],
    };
    let opts = StrainMapOptions {
        width_px: 400.0,
        ..Default::default()
    };
    let svg = render::strain_map(&input, &eps, &opts);
    let doc = parse(&svg);
    let s = 400.0 / lat.width();
    let mut split = 0;
    for n in by_id(&doc, "bonds").children().filter(|n| n.is_element()) {
        let segs = segments(n);
        if segs.len() > 1 {
            split += 1;
        }
        for [x1, y1, x2, y2] in segs {
            let len = (x2 - x1).hypot(y2 - y1) / s;
            assert!(
                len < 1.6,
                "a bond drawn {len} r0 long crosses the picture: {x1} {y1} {x2} {y2}"
            );
        }
    }
    // Bonds crossing the boundary are drawn as their two images.
    assert!(split >= 2 * lat.l, "only {split} bonds split");
}

#[test]
fn zoom_draws_only_the_window() {
    let lat = Lattice::new(32);
    let bonds = full_bonds(&lat);
    let dip = [DipoleMark {
        nodes: [lat.index(14, 16), lat.index(18, 16)],
        force: 0.4,
        sign: 1.0,
    }];
    let eps = fake_eps(&lat, &bonds, [16.0, 16.0 * SQRT3_2]);
    let input = MapInput {
        lattice: lat,
        bonds: &bonds,
        displacement: None,
        dipoles: &dip,
    };
    let opts = StrainMapOptions {
        zoom: Some(5.0),
        ..Default::default()
    };
    let svg = render::strain_map(&input, &eps, &opts);
    let doc = parse(&svg);
    let n = by_id(&doc, "bonds")
        .children()
        .filter(|n| n.is_element())
        .count();
    // The window is 10 x 10 r0: about 3 bonds per 0.866 r0^2, ~350.
    assert!(n > 200 && n < 700, "{n} bonds in a 10x10 window");
}

#[test]
fn colour_scale_is_symmetric() {
    let zero = colour::diverging(0.0);
    assert_eq!(zero.0, zero.1);
    assert_eq!(zero.1, zero.2, "zero strain is a neutral grey");
    for k in 1..=100 {
        let t = k as f64 / 100.0;
        let pos = colour::diverging(t);
        let neg = colour::diverging(-t);
        assert_eq!(neg, pos.swap_rb(), "colour(-e) mirrors colour(+e) at {t}");
        assert!(pos.2 > pos.0, "tension is blue at {t}: {pos:?}");
        assert!(neg.0 > neg.2, "compression is red at {t}: {neg:?}");
    }
    // Monotone: the colour moves away from neutral as |t| grows.
    let dist = |c: colour::Rgb| {
        let d = |a: u8, b: u8| (a as f64 - b as f64).powi(2);
        (d(c.0, zero.0) + d(c.1, zero.1) + d(c.2, zero.2)).sqrt()
    };
    let mut last = 0.0;
    for k in 1..=20 {
        let dd = dist(colour::diverging(k as f64 / 20.0));
        assert!(dd > last, "not monotone at {k}");
        last = dd;
    }
    // Clipped beyond +-1.
    assert_eq!(colour::diverging(3.0), colour::diverging(1.0));
    assert_eq!(colour::diverging(-3.0), colour::diverging(-1.0));
}

#[test]
fn cluster_and_interaction_maps_have_legends_and_nodes() {
    let lat = Lattice::new(16);
    let bonds = full_bonds(&lat);
    let eps = fake_eps(&lat, &bonds, [8.0, 8.0 * SQRT3_2]);
    let (t, c) = maps::cluster_nodes(lat.nodes(), &bonds, &eps, 0.003);
    assert!(!t.is_empty() && !c.is_empty());
    let input = MapInput {
        lattice: lat,
        bonds: &bonds,
        displacement: None,
        dipoles: &[],
    };
    let svg = render::cluster_map(&input, &t, &c, 0.003, &Default::default());
    let doc = parse(&svg);
    let drawn: usize = (0..3)
        .map(|k| {
            by_id(&doc, &format!("class-{k}"))
                .children()
                .filter(|n| n.is_element())
                .count()
        })
        .sum();
    let union: std::collections::BTreeSet<usize> = t.iter().chain(&c).copied().collect();
    assert!(drawn >= union.len(), "{drawn} < {}", union.len());
    let legend: Vec<String> = by_id(&doc, "legend")
        .descendants()
        .filter_map(|n| n.text())
        .map(String::from)
        .collect();
    assert!(
        legend.iter().any(|s| s.starts_with("tensile")),
        "{legend:?}"
    );
    assert!(legend.iter().any(|s| s.starts_with("compressive only")));

    let (common, gained, shielded) =
        maps::interaction_classes(lat.nodes(), &[1, 2, 3, 4], &[1, 2, 9], &[3, 10]);
    assert_eq!(common, vec![1, 2, 3]);
    assert_eq!(gained, vec![4]);
    assert_eq!(shielded, vec![9]);
    let svg = render::interaction_map(&input, &common, &gained, &shielded, &Default::default());
    let doc = parse(&svg);
    let legend: Vec<String> = by_id(&doc, "legend")
        .descendants()
        .filter_map(|n| n.text())
        .map(String::from)
        .collect();
    for l in ["common", "gained", "shielded"] {
        assert!(legend.iter().any(|s| s.starts_with(l)), "{l} in {legend:?}");
    }
}

#[test]
fn plots_parse_and_carry_guides() {
    let r: Vec<f64> = (0..10).map(|k| 5.0 + 2.0 * k as f64).collect();
    let m: Vec<f64> = r.iter().map(|r| 3.0 * r.powf(-4.0)).collect();
    let d = plots::DecayData {
        radius: r.clone(),
        mean: m,
        fitted: vec![true; 10],
        slope: None,
    };
    let svg = render::decay_plot(&d, "decay");
    let doc = parse(&svg);
    assert_eq!(
        by_id(&doc, "series-0")
            .children()
            .filter(|n| n.has_tag_name("circle"))
            .count(),
        10
    );
    assert_eq!(
        by_id(&doc, "guides")
            .children()
            .filter(|n| n.is_element())
            .count(),
        2
    );
    assert!(svg.contains("slope -4"), "fitted slope shown");
    let (s, _) =
        plots::fit_power_law(&r.iter().map(|&x| (x, x.powf(-4.0))).collect::<Vec<_>>()).unwrap();
    assert!((s + 4.0).abs() < 1e-9);

    let bins: Vec<plots::HistogramBin> = (0..16)
        .map(|k| {
            let lo = 0.01 * 10f64.powf(k as f64 / 4.0);
            let hi = lo * 10f64.powf(0.25);
            plots::HistogramBin {
                lo,
                hi,
                fraction: 0.1 * (lo * hi).sqrt().powf(-1.0),
                mean_distance: Some(30.0 / (1.0 + k as f64)),
            }
        })
        .collect();
    let doc_s = render::histogram_plot(&bins, "histogram");
    let doc = parse(&doc_s);
    assert_eq!(
        by_id(&doc, "series-0")
            .children()
            .filter(|n| n.has_tag_name("circle"))
            .count(),
        16
    );
    assert!(doc_s.contains("ε⁻²"));

    let pts = [
        (4.0, -0.01, 0.002),
        (8.0, -0.0025, 0.0005),
        (16.0, 0.0006, 0.0001),
    ];
    let s = render::interaction_plot(&pts, "E_int");
    let doc = parse(&s);
    assert_eq!(
        doc.descendants()
            .filter(|n| n.attribute("class") == Some("errorbar"))
            .count(),
        3
    );
    assert!(s.contains("d⁻²"));

    let s = render::cluster_size_plot(
        &[(0.1, 10.0, 2.0), (0.2, 40.0, 3.5), (0.4, 150.0, 6.0)],
        "N, Rg",
    );
    parse(&s);
}

#[test]
fn progress_bar_line() {
    use fibernet::observer::Progress;
    use fibernet::render::progress::TermProgress;
    let p = Progress {
        solve: 0,
        solves: 1,
        step: 6,
        steps: 10,
        iteration: 3,
        max_force: 1e-4,
        ..Default::default()
    };
    assert!((TermProgress::fraction(&p) - 0.5).abs() < 1e-12);
    let bar = TermProgress::new(Box::new(std::io::sink()));
    let line = bar.line(&p);
    assert!(line.contains("step 6/10  it"), "{line}");
    assert!(line.contains(" 50%"), "{line}");
    let again = bar.line(&Progress { attempt: 1, ..p });
    assert!(again.contains("step 6/10 again"), "{again}");
}

#[test]
fn interaction_heat_map_has_one_cell_per_value() {
    let xs: Vec<f64> = (4..=12).map(|x| x as f64).collect();
    let ys: Vec<f64> = (0..=6).map(|y| y as f64).collect();
    let values: Vec<Vec<Option<f64>>> = ys
        .iter()
        .map(|&y| {
            xs.iter()
                .map(|&x| {
                    if x == 8.0 && y == 3.0 {
                        None
                    } else {
                        Some((y * y - x * x) / (x * x + y * y).powi(2))
                    }
                })
                .collect()
        })
        .collect();
    let svg = render::heat_map(&xs, &ys, &values, "E_int map", "d_x", "d_y (rows)", "E_int");
    let doc = parse(&svg);
    let cells = by_id(&doc, "cells")
        .children()
        .filter(|n| n.has_tag_name("rect"))
        .count();
    assert_eq!(cells, xs.len() * ys.len() - 1);
    by_id(&doc, "colourbar");
}

/// The test strain map of `strain_map_has_one_element_per_bond_and_a_colour_bar`.
fn test_strain_map() -> String {
    let lat = Lattice::new(16);
    let bonds = full_bonds(&lat);
    let dip = [DipoleMark {
        nodes: [lat.index(6, 8), lat.index(10, 8)],
        force: 0.4,
        sign: 1.0,
    }];
    let eps = fake_eps(&lat, &bonds, [8.0, 8.0 * SQRT3_2]);
    let input = MapInput {
        lattice: lat,
        bonds: &bonds,
        displacement: None,
        dipoles: &dip,
    };
    render::strain_map(
        &input,
        &eps,
        &StrainMapOptions {
            title: Some("strain map as PNG".into()),
            ..Default::default()
        },
    )
}

/// The SVG with every `<text>` element removed.
fn without_text(svg: &str) -> String {
    let mut out = String::new();
    let mut rest = svg;
    while let Some(i) = rest.find("<text") {
        out.push_str(&rest[..i]);
        let j = rest[i..].find("</text>").expect("closed text") + i + "</text>".len();
        rest = &rest[j..];
    }
    out.push_str(rest);
    out
}

fn hex(c: &str) -> [u8; 3] {
    let v = u32::from_str_radix(c.trim_start_matches('#'), 16).unwrap();
    [(v >> 16) as u8, (v >> 8) as u8, v as u8]
}

#[test]
fn png_has_the_svg_size_the_bond_colours_and_the_text() {
    let svg = test_strain_map();
    let doc = parse(&svg);
    let root = doc.root_element();
    let (w, h) = (num(root, "width"), num(root, "height"));
    for scale in [1.0, 2.0, 0.5] {
        let bytes = render::png::svg_to_png(&svg, scale).expect("rasterises");
        assert_eq!(
            png::dimensions(&bytes),
            ((w * scale).round() as u32, (h * scale).round() as u32),
            "IHDR at scale {scale}"
        );
    }
    let s = 2.0;
    let img = png::decode(&render::png::svg_to_png(&svg, s).unwrap());
    assert_eq!(img.width, (w * s).round() as u32);

    // Every bold bond's midpoint has (close to) its stroke colour.
    let bold: Vec<_> = by_id(&doc, "bonds")
        .children()
        .filter(|n| n.has_tag_name("line") && n.attribute("class") == Some("bold"))
        .collect();
    assert!(bold.len() > 20, "{} bold bonds", bold.len());
    let matching = bold
        .iter()
        .filter(|n| {
            let c = hex(n.attribute("stroke").unwrap());
            let x = 0.5 * (num(**n, "x1") + num(**n, "x2")) * s;
            let y = 0.5 * (num(**n, "y1") + num(**n, "y2")) * s;
            let p = img.pixel(x as u32, y as u32);
            (0..3).all(|k| (p[k] as i32 - c[k] as i32).abs() < 40)
        })
        .count();
    assert!(
        matching * 10 >= bold.len() * 8,
        "{matching} of {} bold bonds drawn in their colour",
        bold.len()
    );
    // Away from the network and the bar, the background is white.
    assert!(png::is_white(img.pixel(img.width - 3, img.height - 3)));

    // Text: dark pixels at each colour-bar tick label and the title, and
    // none there once the text is removed (so they are glyphs).
    let bare = png::decode(&render::png::svg_to_png(&without_text(&svg), s).unwrap());
    let mut boxes: Vec<[f64; 4]> = by_id(&doc, "colourbar")
        .descendants()
        .filter(|n| n.attribute("class") == Some("tick"))
        .map(|n| {
            let (x, y) = (num(n, "x"), num(n, "y"));
            [
                x,
                y - 10.0,
                x + 7.0 * n.text().unwrap().len() as f64,
                y + 2.0,
            ]
        })
        .collect();
    assert!(boxes.len() >= 3, "{} ticks", boxes.len());
    boxes.push([20.0, 12.0, 200.0, 30.0]); // the title
    for b in &boxes {
        let [x0, y0, x1, y1] = b.map(|v| v * s);
        let with = img.count(x0, y0, x1, y1, png::is_dark);
        let without = bare.count(x0, y0, x1, y1, png::is_dark);
        assert!(with >= 15, "text at {b:?}: {with} dark pixels");
        assert_eq!(without, 0, "nothing dark at {b:?} without the text");
    }
    assert_eq!(render::png::font_faces(), 1, "only the embedded font");
}

#[test]
fn plots_rasterise_with_their_labels() {
    let pts = [
        (4.0, -0.01, 0.002),
        (8.0, -0.0025, 0.0005),
        (16.0, 0.0006, 0.0001),
    ];
    let svg = render::interaction_plot(&pts, "E_int against separation");
    let bytes = render::png::svg_to_png(&svg, 1.0).unwrap();
    assert_eq!(png::dimensions(&bytes), (720, 480));
    let img = png::decode(&bytes);
    let bare = png::decode(&render::png::svg_to_png(&without_text(&svg), 1.0).unwrap());
    // Title (x = 80, baseline 26, 16 px) and the x-axis label (centred, 12 from the bottom).
    for [x0, y0, x1, y1] in [[80.0, 10.0, 300.0, 30.0], [200.0, 455.0, 420.0, 472.0]] {
        assert!(img.count(x0, y0, x1, y1, png::is_dark) >= 30);
        assert_eq!(bare.count(x0, y0, x1, y1, png::is_dark), 0);
    }
    // Bad input is an error, not a panic.
    assert!(render::png::svg_to_png("<svg", 1.0).is_err());
    // A huge request is drawn at a capped size.
    let (w, h) = png::dimensions(&render::png::svg_to_png(&svg, 1e6).unwrap());
    assert_eq!((w, h), (2880, 1920), "scale clamped to 4");
}
