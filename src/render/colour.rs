//! Colour maps.
//!
//! The diverging map is symmetric about zero by construction: tension
//! (positive) runs from the neutral grey through light blue to dark blue,
//! and compression (negative) is the *same* ramp with the red and blue
//! channels swapped, so `diverging(-t)` is exactly the mirrored pair of
//! `diverging(t)` (equal green, red and blue exchanged) and `diverging(0)` is
//! a neutral grey. The blue ramp keeps green low, so the swapped ramp is a
//! clear red (as the paper draws compression).

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// `#rrggbb`.
    pub fn hex(self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.0, self.1, self.2)
    }
    /// The same colour with red and blue exchanged.
    pub fn swap_rb(self) -> Rgb {
        Rgb(self.2, self.1, self.0)
    }
}

/// The colour of zero strain.
pub const NEUTRAL: Rgb = Rgb(214, 214, 214);

/// The tension ramp `(t, [r, g, b])`, `t` in `[0, 1]`.
const TENSION: [(f64, [f64; 3]); 5] = [
    (0.0, [214.0, 214.0, 214.0]),
    (0.15, [170.0, 190.0, 232.0]),
    (0.45, [80.0, 125.0, 215.0]),
    (0.75, [25.0, 60.0, 175.0]),
    (1.0, [10.0, 25.0, 120.0]),
];

/// Colour of a normalised strain `t` (clamped to `[-1, 1]`): positive is
/// tension (blue), negative compression (red).
pub fn diverging(t: f64) -> Rgb {
    let t = if t.is_nan() { 0.0 } else { t.clamp(-1.0, 1.0) };
    let c = ramp(&TENSION, t.abs());
    if t < 0.0 {
        c.swap_rb()
    } else {
        c
    }
}

/// A perceptually ordered sequential map (viridis anchors), `t` in `[0, 1]`.
pub fn sequential(t: f64) -> Rgb {
    const V: [(f64, [f64; 3]); 6] = [
        (0.0, [68.0, 1.0, 84.0]),
        (0.2, [65.0, 68.0, 135.0]),
        (0.4, [42.0, 120.0, 142.0]),
        (0.6, [34.0, 168.0, 132.0]),
        (0.8, [122.0, 209.0, 81.0]),
        (1.0, [253.0, 231.0, 37.0]),
    ];
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    ramp(&V, t)
}

fn ramp(stops: &[(f64, [f64; 3])], t: f64) -> Rgb {
    let mut k = 0;
    while k + 2 < stops.len() && t > stops[k + 1].0 {
        k += 1;
    }
    let (t0, a) = stops[k];
    let (t1, b) = stops[k + 1];
    let s = ((t - t0) / (t1 - t0)).clamp(0.0, 1.0);
    let ch = |i: usize| (a[i] + s * (b[i] - a[i])).round().clamp(0.0, 255.0) as u8;
    Rgb(ch(0), ch(1), ch(2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ends_and_zero() {
        assert_eq!(diverging(0.0), NEUTRAL);
        assert_eq!(diverging(1.0), Rgb(10, 25, 120));
        assert_eq!(diverging(-1.0), Rgb(120, 25, 10));
        assert_eq!(diverging(5.0), diverging(1.0));
    }
}
