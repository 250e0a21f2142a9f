//! PNG on request: any of our SVG pictures rasterised by resvg (usvg parses,
//! tiny-skia paints). No system fonts are read and nothing is loaded from
//! disk or network: the one font is DejaVu Sans (`assets/fonts/`, Bitstream
//! Vera licence), embedded in the binary, and every family our SVGs name
//! (`DejaVu Sans, Helvetica, Arial, sans-serif`, see `svg::Doc`) and every
//! generic family resolves to it. resvg is built without its `system-fonts`,
//! `memmap-fonts` and `raster-images` features.

use std::sync::{Arc, OnceLock};

use resvg::tiny_skia;
use resvg::usvg::{self, fontdb};

/// The embedded font.
const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");

/// Its family name, as the SVGs ask for it.
pub const FONT_FAMILY: &str = "DejaVu Sans";

/// Largest picture drawn, in pixels (width x height): larger requests are
/// drawn at the largest scale that fits.
pub const MAX_PIXELS: f64 = 32.0e6;

/// Scales a client may ask for.
pub const SCALE_RANGE: (f64, f64) = (0.25, 4.0);

fn fonts() -> Arc<fontdb::Database> {
    static DB: OnceLock<Arc<fontdb::Database>> = OnceLock::new();
    DB.get_or_init(|| {
        let mut db = fontdb::Database::new();
        db.load_font_data(FONT.to_vec());
        db.set_sans_serif_family(FONT_FAMILY);
        db.set_serif_family(FONT_FAMILY);
        db.set_monospace_family(FONT_FAMILY);
        db.set_cursive_family(FONT_FAMILY);
        db.set_fantasy_family(FONT_FAMILY);
        Arc::new(db)
    })
    .clone()
}

/// Number of font faces the rasteriser knows (1: the embedded one).
pub fn font_faces() -> usize {
    fonts().len()
}

/// The pixel size an SVG of `w` x `h` is drawn at for a requested `scale`
/// (clamped to [`SCALE_RANGE`], then reduced to fit [`MAX_PIXELS`]).
pub fn pixel_size(w: f64, h: f64, scale: f64) -> (u32, u32, f64) {
    let mut s = if scale.is_finite() {
        scale.clamp(SCALE_RANGE.0, SCALE_RANGE.1)
    } else {
        1.0
    };
    let area = w.max(1.0) * h.max(1.0);
    if area * s * s > MAX_PIXELS {
        s = (MAX_PIXELS / area).sqrt();
    }
    let px = |v: f64| ((v * s).round() as u32).max(1);
    (px(w), px(h), s)
}

/// Rasterises an SVG document at `scale` (1 = one pixel per SVG user unit)
/// and encodes it as PNG.
pub fn svg_to_png(svg: &str, scale: f64) -> Result<Vec<u8>, String> {
    let opt = usvg::Options {
        font_family: FONT_FAMILY.to_string(),
        fontdb: fonts(),
        ..Default::default()
    };
    let tree = usvg::Tree::from_str(svg, &opt).map_err(|e| format!("SVG: {e}"))?;
    let size = tree.size();
    let (w, h, _) = pixel_size(size.width() as f64, size.height() as f64, scale);
    let mut pixmap =
        tiny_skia::Pixmap::new(w, h).ok_or_else(|| format!("cannot allocate {w} x {h} pixels"))?;
    // Our pictures paint their own white background; this only matters
    // for SVGs that do not.
    pixmap.fill(tiny_skia::Color::WHITE);
    let (sx, sy) = (
        w as f32 / size.width().max(1e-6),
        h as f32 / size.height().max(1e-6),
    );
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(sx, sy),
        &mut pixmap.as_mut(),
    );
    pixmap.encode_png().map_err(|e| format!("PNG: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_size_clamps_and_caps() {
        assert_eq!(pixel_size(720.0, 480.0, 1.0), (720, 480, 1.0));
        assert_eq!(pixel_size(720.0, 480.0, 2.0).0, 1440);
        assert_eq!(pixel_size(720.0, 480.0, 100.0).0, 2880);
        assert_eq!(pixel_size(720.0, 480.0, 0.0).0, 180);
        let (w, h, _) = pixel_size(4000.0, 4000.0, 4.0);
        assert!((w as f64) * (h as f64) <= MAX_PIXELS * 1.001);
    }

    #[test]
    fn one_embedded_face() {
        assert_eq!(font_faces(), 1);
        let db = fonts();
        let id = db
            .query(&fontdb::Query {
                families: &[fontdb::Family::Name("Helvetica"), fontdb::Family::SansSerif],
                ..Default::default()
            })
            .expect("sans-serif resolves");
        assert!(db.face(id).unwrap().families[0].0.contains("DejaVu"));
    }
}
