//! Turns a dipole spec (node indices, centre + orientation + span, or an
//! offset from an earlier dipole) into the two node indices it acts on, with
//! the checks that make it well posed.

use crate::lattice::{Lattice, SQRT3_2};
use crate::spec::{Axis, DipoleSpec, OffsetSpec, Orientation};

/// Resolves every dipole of a scene in order (an offset dipole refers to an
/// earlier one). Errors are `(dipole index, field, message)`.
pub fn resolve_all(
    size: usize,
    dipoles: &[DipoleSpec],
) -> Result<Vec<[usize; 2]>, (usize, String, String)> {
    let mut pairs: Vec<[usize; 2]> = Vec::with_capacity(dipoles.len());
    for (k, d) in dipoles.iter().enumerate() {
        let pair = match &d.offset {
            None => resolve(size, d),
            Some(o) => resolve_offset(size, d, o, &pairs, k),
        }
        .map_err(|(f, m)| (k, f, m))?;
        pairs.push(pair);
    }
    Ok(pairs)
}

/// The lattice translation of an offset: `d_x` spacings along x, `d_y` rows
/// up (plus half a spacing when `d_y` is odd; see [`OffsetSpec`]).
pub fn offset_vector(o: &OffsetSpec) -> [f64; 2] {
    let half = 0.5 * o.d_y.rem_euclid(2) as f64;
    [o.d_x as f64 + half, o.d_y as f64 * SQRT3_2]
}

fn resolve_offset(
    size: usize,
    d: &DipoleSpec,
    o: &OffsetSpec,
    earlier: &[[usize; 2]],
    k: usize,
) -> Result<[usize; 2], (String, String)> {
    if d.nodes.is_some() || d.center.is_some() || d.orientation.is_some() || d.span.is_some() {
        return Err((
            "offset".into(),
            "give either nodes, a placement (center, orientation, span) or an offset, not several"
                .into(),
        ));
    }
    if o.of >= k {
        return Err((
            "offset.of".into(),
            format!("must name an earlier dipole (0..{k}), got {}", o.of),
        ));
    }
    let lat = Lattice::new(size);
    let bound = size as i64;
    if o.d_x.abs() >= bound || o.d_y.abs() >= bound {
        return Err((
            "offset".into(),
            format!("d_x and d_y must be smaller than the lattice side {size} in magnitude"),
        ));
    }
    let [m, n] = earlier[o.of];
    let t = offset_vector(o);
    let shift = |node: usize| {
        let p = lat.position(node);
        lat.nearest_node([p[0] + t[0], p[1] + t[1]])
    };
    let pair = if o.perpendicular {
        // Turn the separation by 90 degrees about the (translated) midpoint
        // and snap each end to its nearest node.
        let l0 = lat.min_image(m, n);
        let p = lat.position(m);
        let c = [p[0] + 0.5 * l0[0] + t[0], p[1] + 0.5 * l0[1] + t[1]];
        let h = [-0.5 * l0[1], 0.5 * l0[0]];
        [
            lat.nearest_node([c[0] - h[0], c[1] - h[1]]),
            lat.nearest_node([c[0] + h[0], c[1] + h[1]]),
        ]
    } else {
        [shift(m), shift(n)]
    };
    check_pair(&lat, pair, "offset")
}

/// Default dipole span in units of r0 (the paper's `|l| = 4 r0`).
pub const DEFAULT_SPAN: f64 = 4.0;

/// The node pair of a dipole. Errors are `(field, message)` relative to the
/// dipole, e.g. `("nodes", "...")`.
pub fn resolve(size: usize, d: &DipoleSpec) -> Result<[usize; 2], (String, String)> {
    if d.offset.is_some() {
        return Err((
            "offset".into(),
            "an offset dipole needs the dipoles before it: use resolve_all".into(),
        ));
    }
    let lat = Lattice::new(size);
    let n = lat.nodes();
    let pair = match (d.nodes, d.center) {
        (Some(_), Some(_)) => {
            return Err((
                "center".into(),
                "give either nodes or a placement (center, orientation, span), not both".into(),
            ))
        }
        (Some([a, b]), None) => {
            if d.orientation.is_some() || d.span.is_some() {
                return Err((
                    "nodes".into(),
                    "orientation and span belong to the placement form (center)".into(),
                ));
            }
            if a >= n || b >= n {
                return Err((
                    "nodes".into(),
                    format!("node index out of range (network has {n} nodes)"),
                ));
            }
            [a, b]
        }
        (None, Some(c)) => {
            if c >= n {
                return Err((
                    "center".into(),
                    format!("node index out of range (network has {n} nodes)"),
                ));
            }
            let span = d.span.unwrap_or(DEFAULT_SPAN);
            if !(span.is_finite() && span > 0.0) {
                return Err(("span".into(), "must be a positive number".into()));
            }
            let theta = match d.orientation.unwrap_or(Orientation::Axis(Axis::X)) {
                Orientation::Axis(Axis::X) => 0.0,
                Orientation::Axis(Axis::Y) => 90.0,
                Orientation::Degrees(t) if t.is_finite() => t,
                Orientation::Degrees(_) => {
                    return Err(("orientation".into(), "must be finite".into()))
                }
            }
            .to_radians();
            let [cx, cy] = lat.position(c);
            let (hx, hy) = (0.5 * span * theta.cos(), 0.5 * span * theta.sin());
            [
                lat.nearest_node([cx - hx, cy - hy]),
                lat.nearest_node([cx + hx, cy + hy]),
            ]
        }
        (None, None) => {
            return Err((
                "nodes".into(),
                "required (or give a placement: center, orientation, span; or an offset)".into(),
            ))
        }
    };
    check_pair(&lat, pair, "nodes")
}

/// The checks every resolved pair must pass; errors name `field`.
fn check_pair(
    lat: &Lattice,
    pair: [usize; 2],
    field: &str,
) -> Result<[usize; 2], (String, String)> {
    let [a, b] = pair;
    if a == b {
        return Err((field.into(), "the two nodes must be distinct".into()));
    }
    let sep = lat.min_image(a, b);
    // The minimum image must be unique, or the dipole's direction is undefined.
    let (hx, hy) = (lat.width() / 2.0 - 1e-9, lat.height() / 2.0 - 1e-9);
    if sep[0].abs() >= hx || sep[1].abs() >= hy {
        return Err((
            field.into(),
            format!(
                "nodes {a} and {b} are half a box or more apart; their separation is ambiguous under periodic boundaries"
            ),
        ));
    }
    Ok(pair)
}
