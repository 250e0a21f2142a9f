//! Turns a dipole spec (node indices, or centre + orientation + span) into
//! the two node indices it acts on, with the checks that make it well posed.

use crate::lattice::Lattice;
use crate::spec::{Axis, DipoleSpec, Orientation};

/// Default dipole span in units of r0 (the paper's `|l| = 4 r0`).
pub const DEFAULT_SPAN: f64 = 4.0;

/// The node pair of a dipole. Errors are `(field, message)` relative to the
/// dipole, e.g. `("nodes", "...")`.
pub fn resolve(size: usize, d: &DipoleSpec) -> Result<[usize; 2], (String, String)> {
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
                "required (or give the placement form: center, orientation, span)".into(),
            ))
        }
    };
    let [a, b] = pair;
    if a == b {
        return Err(("nodes".into(), "the two nodes must be distinct".into()));
    }
    let sep = lat.min_image(a, b);
    // The minimum image must be unique, or the dipole's direction is undefined.
    let (hx, hy) = (lat.width() / 2.0 - 1e-9, lat.height() / 2.0 - 1e-9);
    if sep[0].abs() >= hx || sep[1].abs() >= hy {
        return Err((
            "nodes".into(),
            format!(
                "nodes {a} and {b} are half a box or more apart; their separation is ambiguous under periodic boundaries"
            ),
        ));
    }
    Ok(pair)
}
