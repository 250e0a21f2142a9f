//! The rest Hessian of a complete lattice, inverted by FFT: Newton's
//! preconditioner where every bond and triplet is present.
//!
//! There the rest Hessian `H0` (u = 0, no load) commutes with the lattice's
//! translations. Moving by one column, or by two rows, keeps a node's row
//! parity, so over the `L x L/2` cells of two nodes (column `i`, rows `2J`
//! and `2J + 1`) `H0` is a convolution. A 2D FFT turns it into one 4x4
//! Hermitian block per wavevector, each inverted once. Applying `H0^-1`
//! then takes four FFTs each way and a 4x4 product per cell, with no
//! factorisation. On a complete lattice under a dipole's load, `H` stays
//! close enough to `H0` that PCG needs as few iterations as with a stale
//! factor of `H` (L = 64 p = 1: 38 against 37 at kappa_tilde 1e-2).
//!
//! The model is checked to hold every lattice bond and triplet once, each
//! on its lattice line (one `mu`, one `kappa`: then it is translation
//! invariant), and the stencil is read off the element Hessians at one node
//! of each row parity, so the inverse is exact whenever it is built. A
//! diluted network, an element off the lattice, or anything pinned beyond
//! the one gauge node gets `None`, and the callers factor as before. Linear
//! response and the interaction map take it as `K^+` itself: `K` at rest
//! is `H0`.
//!
//! The reduced system pins one node (the translation gauge). Its exact
//! inverse solves the full, singular system for the free forces plus the
//! pinned node's reaction (minus their sum, so the total is zero and in
//! `H0`'s range), then moves the solution so the pinned node stays put.

use std::sync::Arc;

use rustfft::num_complex::Complex64 as C;
use rustfft::{Fft, FftPlanner};

use super::fixed_uniform;
use crate::energy::Model;
use crate::lattice::{sub, Lattice};

const NONE: u32 = u32::MAX;
/// Pivots of a 4x4 block below this, relative to the largest diagonal
/// entry of the stencil, mean `H0` is singular beyond the translations.
const PIVOT_MIN: f64 = 1e-12;

/// `H0^-1` on the free dofs of a complete lattice with one pinned node.
pub struct Spectral {
    l: usize,
    /// Cells along the two-row direction: `L / 2`.
    h: usize,
    dof: Vec<u32>,
    pinned: usize,
    /// Per wavevector `(m1, m2)`, at `m1 * h + m2`: the inverse of the
    /// 4x4 symbol, row-major over (row parity, component); the
    /// pseudo-inverse at `m = 0`, where the translations are its null space.
    inv: Vec<[C; 16]>,
    row: Arc<dyn Fft<f64>>,
    row_inv: Arc<dyn Fft<f64>>,
    col: Arc<dyn Fft<f64>>,
    col_inv: Arc<dyn Fft<f64>>,
    /// Four fields (field `2 * parity + component`), cells `J * L + i`.
    a: Vec<C>,
    /// The same transposed, cells `i * h + J`: the column FFTs' layout.
    b: Vec<C>,
    scratch: Vec<C>,
}

/// One node's stencil: `(key, block)` with key `(parity_q, dc, dJ)` of the
/// coupled node `q` packed, block row-major over the two components.
type Stencil = Vec<(u32, [f64; 4])>;

impl Spectral {
    /// The inverse for `model` with free-dof map `dof`, if the model is a
    /// complete lattice with exactly one pinned node.
    pub fn new(model: &Model, dof: &[u32]) -> Option<Spectral> {
        let nodes = model.nodes;
        let l = (nodes as f64).sqrt().round() as usize;
        if l < 4 || l % 2 != 0 || l * l != nodes || !complete(model, Lattice::new(l)) {
            return None;
        }
        let mut pinned = None;
        for node in 0..nodes {
            match (dof[2 * node] == NONE, dof[2 * node + 1] == NONE) {
                (false, false) => {}
                (true, true) if pinned.is_none() => pinned = Some(node),
                _ => return None,
            }
        }
        let pinned = pinned?;
        let h = l / 2;
        // One node of each row parity (the stencil is the same at every
        // node of that parity: one modulus each, every element present).
        let (even, odd) = (stencil(model, l, 0), stencil(model, l, l));
        let big = even
            .iter()
            .chain(&odd)
            .flat_map(|(_, b)| b.iter())
            .fold(0.0f64, |m, v| m.max(v.abs()));
        if !(big > 0.0 && big.is_finite()) {
            return None;
        }
        let inv = inverse_symbols(&even, &odd, l, h, big)?;
        let mut planner = FftPlanner::new();
        let (row, row_inv) = (planner.plan_fft_forward(l), planner.plan_fft_inverse(l));
        let (col, col_inv) = (planner.plan_fft_forward(h), planner.plan_fft_inverse(h));
        let need = [&row, &row_inv, &col, &col_inv]
            .iter()
            .map(|f| f.get_inplace_scratch_len())
            .max()
            .unwrap_or(0);
        Some(Spectral {
            l,
            h,
            dof: dof.to_vec(),
            pinned,
            inv,
            row,
            row_inv,
            col,
            col_inv,
            a: vec![C::default(); 4 * l * h],
            b: vec![C::default(); 4 * l * h],
            scratch: vec![C::default(); need],
        })
    }

    /// A fixed pseudo-random vector on the free dofs, weighted towards the
    /// dipoles (`1 / (1 + (d / 8)^2)` at distance `d` from the nearest
    /// dipole's midpoint): the start of the stability probe, which looks
    /// for the unstable modes a dipole's compression makes near it.
    pub fn probe_start(&self, model: &Model) -> Vec<f64> {
        let lat = Lattice::new(self.l);
        let mids: Vec<[f64; 2]> = (model.dipoles.iter())
            .map(|d| {
                let a = lat.position(d.m);
                [a[0] + 0.5 * d.l0[0], a[1] + 0.5 * d.l0[1]]
            })
            .collect();
        let n = self.dof.iter().filter(|&&d| d != NONE).count();
        let mut b = vec![0.0; n];
        for node in 0..self.l * self.l {
            let (dx, dy) = (self.dof[2 * node], self.dof[2 * node + 1]);
            if dx == NONE {
                continue;
            }
            let x = lat.position(node);
            let d2 = mids
                .iter()
                .map(|&m| {
                    let d = lat.wrap(sub(x, m));
                    d[0] * d[0] + d[1] * d[1]
                })
                .fold(f64::INFINITY, f64::min);
            let weight = if d2.is_finite() {
                1.0 / (1.0 + d2 / 64.0)
            } else {
                1.0
            };
            for (k, dof) in [(0, dx), (1, dy)] {
                b[dof as usize] = weight * fixed_uniform((2 * node + k) as u64);
            }
        }
        b
    }

    /// `r <- H0^-1 r` on the free dofs.
    pub fn apply(&mut self, r: &mut [f64]) {
        let (l, h) = (self.l, self.h);
        let cells = l * h;
        // Free forces, and the pinned node's reaction against their sum.
        let mut sum = [0.0; 2];
        for node in 0..l * l {
            let (f, cell) = field_cell(node, l, cells);
            let (dx, dy) = (self.dof[2 * node], self.dof[2 * node + 1]);
            let v = if dx == NONE {
                [0.0, 0.0]
            } else {
                [r[dx as usize], r[dy as usize]]
            };
            sum[0] += v[0];
            sum[1] += v[1];
            self.a[f + cell] = C::new(v[0], 0.0);
            self.a[f + cells + cell] = C::new(v[1], 0.0);
        }
        let (f, cell) = field_cell(self.pinned, l, cells);
        self.a[f + cell] = C::new(-sum[0], 0.0);
        self.a[f + cells + cell] = C::new(-sum[1], 0.0);

        self.row
            .process_with_scratch(&mut self.a, &mut self.scratch);
        // Cells `J * L + i` to `i * h + J`, and back below.
        transpose(&self.a, &mut self.b, h, l);
        self.col
            .process_with_scratch(&mut self.b, &mut self.scratch);
        for (k, m) in self.inv.iter().enumerate() {
            let x = [
                self.b[k],
                self.b[cells + k],
                self.b[2 * cells + k],
                self.b[3 * cells + k],
            ];
            for (row, out) in m.chunks_exact(4).enumerate() {
                self.b[row * cells + k] =
                    out[0] * x[0] + out[1] * x[1] + out[2] * x[2] + out[3] * x[3];
            }
        }
        self.col_inv
            .process_with_scratch(&mut self.b, &mut self.scratch);
        transpose(&self.b, &mut self.a, l, h);
        self.row_inv
            .process_with_scratch(&mut self.a, &mut self.scratch);

        let scale = 1.0 / cells as f64;
        let (f, cell) = field_cell(self.pinned, l, cells);
        let gauge = [self.a[f + cell].re, self.a[f + cells + cell].re];
        for node in 0..l * l {
            let (dx, dy) = (self.dof[2 * node], self.dof[2 * node + 1]);
            if dx == NONE {
                continue;
            }
            let (f, cell) = field_cell(node, l, cells);
            r[dx as usize] = (self.a[f + cell].re - gauge[0]) * scale;
            r[dy as usize] = (self.a[f + cells + cell].re - gauge[1]) * scale;
        }
    }
}

/// Offset of `node`'s x-component field (its y field follows, `cells`
/// on) and its cell.
fn field_cell(node: usize, l: usize, cells: usize) -> (usize, usize) {
    let (i, j) = (node % l, node / l);
    (2 * (j % 2) * cells, (j / 2) * l + i)
}

/// Each of the four `rows x cols` fields of `a`, transposed into `b`.
fn transpose(a: &[C], b: &mut [C], rows: usize, cols: usize) {
    let cells = rows * cols;
    for (a, b) in a.chunks_exact(cells).zip(b.chunks_exact_mut(cells)) {
        for r in 0..rows {
            for c in 0..cols {
                b[c * rows + r] = a[r * cols + c];
            }
        }
    }
}

/// Every lattice bond and (with bending) every triplet present once, each
/// element the lattice's own: then the model is translation invariant.
fn complete(model: &Model, lat: Lattice) -> bool {
    let nodes = lat.nodes();
    let bends = if model.kappa > 0.0 { 3 * nodes } else { 0 };
    if model.bonds.len() != 3 * nodes || model.triplets.len() != bends {
        return false;
    }
    // Each element's lattice id (None: not on its lattice line), each once.
    fn once(n: usize, mut ids: impl Iterator<Item = Option<usize>>) -> bool {
        let mut seen = vec![false; n];
        ids.all(|id| id.is_some_and(|id| !std::mem::replace(&mut seen[id], true)))
    }
    let dir = |e0: [f64; 2]| (0..6).find(|&d| Lattice::direction(d) == e0);
    let bond = |b: &crate::energy::BondEl| {
        let d = dir(b.e0).filter(|&d| lat.neighbour(b.i, d) == b.j)?;
        Some(if d < 3 { 3 * b.i + d } else { 3 * b.j + d - 3 })
    };
    let triplet = |t: &crate::energy::TripletEl| {
        let d = dir(t.e0)
            .filter(|&d| lat.neighbour(t.i, d) == t.j && lat.neighbour(t.i, d + 3) == t.k)?;
        Some(3 * t.i + d % 3)
    };
    once(3 * nodes, model.bonds.iter().map(bond))
        && once(3 * nodes, model.triplets.iter().map(triplet))
}

/// The rest-Hessian stencil of node `p` (its row of `H0` as offsets),
/// sorted by key, from the element Hessians at u = 0 and no load.
fn stencil(model: &Model, l: usize, p: usize) -> Stencil {
    let h = l / 2;
    let cell = |n: usize| ((n % l) as i64, ((n / l) / 2) as i64, (n / l) % 2);
    // The elements at `p` alone (dipoles carry no stiffness at no load).
    let local = Model {
        bonds: model
            .bonds
            .iter()
            .filter(|b| b.i == p || b.j == p)
            .copied()
            .collect(),
        triplets: (model.triplets.iter())
            .filter(|t| t.i == p || t.j == p || t.k == p)
            .copied()
            .collect(),
        dipoles: Vec::new(),
        nodes: model.nodes,
        mu: model.mu,
        kappa: model.kappa,
    };
    let mut out: Stencil = Vec::with_capacity(13);
    let u = vec![0.0; 2 * model.nodes];
    let mut elements = local.element_nodes();
    let (ip, jp, _) = cell(p);
    local.for_each_hessian(&u, 0.0, |_, hess| {
        let el = elements.next().expect("one node list per element");
        let nodes = el.as_slice();
        let m = 2 * nodes.len();
        let pp = nodes.iter().position(|&n| n == p).expect("element at p");
        for (qq, &nq) in nodes.iter().enumerate() {
            let (iq, jq, sq) = cell(nq);
            let dc = (iq - ip).rem_euclid(l as i64) as u32;
            let dj = (jq - jp).rem_euclid(h as i64) as u32;
            let key = (sq as u32 * l as u32 + dc) * h as u32 + dj;
            let block = [
                hess[2 * pp * m + 2 * qq],
                hess[2 * pp * m + 2 * qq + 1],
                hess[(2 * pp + 1) * m + 2 * qq],
                hess[(2 * pp + 1) * m + 2 * qq + 1],
            ];
            match out.iter_mut().find(|(k, _)| *k == key) {
                Some((_, b)) => b.iter_mut().zip(block).for_each(|(x, y)| *x += y),
                None => out.push((key, block)),
            }
        }
    });
    out.sort_by_key(|(k, _)| *k);
    out
}

/// The inverse 4x4 symbol at every wavevector from the stencils of the
/// two row parities (`even`, `odd`): `H(k)_ab = sum_d h_ab(d) e^{i k.d}`.
fn inverse_symbols(
    even: &Stencil,
    odd: &Stencil,
    l: usize,
    h: usize,
    big: f64,
) -> Option<Vec<[C; 16]>> {
    let tc: Vec<C> = (0..l)
        .map(|k| C::from_polar(1.0, 2.0 * std::f64::consts::PI * k as f64 / l as f64))
        .collect();
    let tj: Vec<C> = (0..h)
        .map(|k| C::from_polar(1.0, 2.0 * std::f64::consts::PI * k as f64 / h as f64))
        .collect();
    // Translations, the null space at m = 0: (1, 0, 1, 0) and (0, 1, 0, 1).
    let p = |a: usize, b: usize| if a % 2 == b % 2 { 0.5 } else { 0.0 };
    let mut inv = Vec::with_capacity(l * h);
    for m1 in 0..l {
        for m2 in 0..h {
            let mut s = [C::default(); 16];
            for (sa, st) in [(0usize, even), (1, odd)] {
                for &(key, block) in st {
                    let dj = key as usize % h;
                    let dc = (key as usize / h) % l;
                    let sb = key as usize / (h * l);
                    let phase = tc[(m1 * dc) % l] * tj[(m2 * dj) % h];
                    for ca in 0..2 {
                        for cb in 0..2 {
                            s[(2 * sa + ca) * 4 + 2 * sb + cb] += phase * block[2 * ca + cb];
                        }
                    }
                }
            }
            let zero = m1 == 0 && m2 == 0;
            if zero {
                // H0 annihilates the translations (each row sums to zero);
                // invert H0 + P on them and take P off again.
                let rows_vanish = (0..4).all(|a| {
                    let x: f64 = (0..2).map(|sb| s[a * 4 + 2 * sb].re).sum();
                    let y: f64 = (0..2).map(|sb| s[a * 4 + 2 * sb + 1].re).sum();
                    x.abs() <= 1e-10 * big && y.abs() <= 1e-10 * big
                });
                if !rows_vanish {
                    return None;
                }
                for a in 0..4 {
                    for b in 0..4 {
                        s[a * 4 + b] += p(a, b);
                    }
                }
            }
            let mut m = invert4(s, PIVOT_MIN * big)?;
            if zero {
                for a in 0..4 {
                    for b in 0..4 {
                        m[a * 4 + b] -= p(a, b);
                    }
                }
            }
            inv.push(m);
        }
    }
    Some(inv)
}

/// Gauss-Jordan inverse of a 4x4 complex matrix with partial pivoting;
/// None if a pivot falls to `min`.
fn invert4(mut a: [C; 16], min: f64) -> Option<[C; 16]> {
    let mut x = [C::default(); 16];
    for k in 0..4 {
        x[k * 4 + k] = C::new(1.0, 0.0);
    }
    for k in 0..4 {
        let piv = (k..4).max_by(|&i, &j| a[i * 4 + k].norm().total_cmp(&a[j * 4 + k].norm()))?;
        if !(a[piv * 4 + k].norm() > min) {
            return None;
        }
        for c in 0..4 {
            a.swap(k * 4 + c, piv * 4 + c);
            x.swap(k * 4 + c, piv * 4 + c);
        }
        let d = C::new(1.0, 0.0) / a[k * 4 + k];
        for c in 0..4 {
            a[k * 4 + c] *= d;
            x[k * 4 + c] *= d;
        }
        for r in 0..4 {
            if r != k {
                let f = a[r * 4 + k];
                for c in 0..4 {
                    let (ak, xk) = (a[k * 4 + c], x[k * 4 + c]);
                    a[r * 4 + c] -= f * ak;
                    x[r * 4 + c] -= f * xk;
                }
            }
        }
    }
    Some(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::Dipole;
    use crate::lattice::{Lattice, Network};
    use crate::sparse::Pattern;

    /// A complete `l x l` lattice under one dipole, node `pin` pinned:
    /// `(model, dof, free dofs)`.
    fn complete(l: usize, kappa: f64, pin: usize) -> (Model, Vec<u32>, usize) {
        let lat = Lattice::new(l);
        let net = Network::from_present(lat, vec![true; 3 * l * l]);
        let c = (l / 2) * l + l / 2;
        let d = vec![Dipole::new(
            &lat,
            c,
            lat.index(l as isize / 2 + 2, l as isize / 2),
            0.4,
            1.0,
        )];
        let m = Model::new(&net, 1.0, kappa, d, |_| true);
        let mut dof = vec![NONE; 2 * l * l];
        let mut n = 0u32;
        for v in 0..l * l {
            if v != pin {
                dof[2 * v] = n;
                dof[2 * v + 1] = n + 1;
                n += 2;
            }
        }
        (m, dof, n as usize)
    }

    fn pseudo_random(n: usize, salt: u64) -> Vec<f64> {
        (0..n as u64).map(|k| fixed_uniform(k + salt)).collect()
    }

    #[test]
    fn it_inverts_the_pinned_rest_hessian_exactly() {
        // L = 4 wraps a triplet's two ends onto one offset; kappa = 0 has
        // no triplets; the pinned node anywhere, on either row parity.
        for (l, kappa, pin) in [
            (4, 1e-2, 0),
            (6, 1e-6, 7),
            (8, 0.0, 13),
            (12, 1e-2, 30),
            (16, 1.0, 17),
        ] {
            let (m, dof, n) = complete(l, kappa, pin);
            let mut s = Spectral::new(&m, &dof).expect("complete lattice");
            let pat = Pattern::new(&m, &dof, n);
            let mut h0 = vec![0.0; pat.nnz()];
            pat.assemble(&m, &vec![0.0; 2 * l * l], 0.0, &mut h0);
            let r = pseudo_random(n, l as u64);
            let mut z = r.clone();
            s.apply(&mut z);
            let mut hz = vec![0.0; n];
            pat.matvec(&h0, &z, &mut hz);
            let err = hz
                .iter()
                .zip(&r)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let big = r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            assert!(
                err < 1e-9 * big,
                "L = {l} kappa {kappa}: |H0 z - r| = {err:e}"
            );
            // Symmetric, as PCG needs: x.(M y) = y.(M x).
            let x = pseudo_random(n, 99);
            let mut mx = x.clone();
            s.apply(&mut mx);
            let (a, b): (f64, f64) = (
                x.iter().zip(&z).map(|(p, q)| p * q).sum(),
                r.iter().zip(&mx).map(|(p, q)| p * q).sum(),
            );
            assert!((a - b).abs() <= 1e-9 * a.abs().max(b.abs()), "{a} {b}");
        }
    }

    #[test]
    fn it_declines_what_is_not_a_translation_invariant_pinned_lattice() {
        let (m, dof, _) = complete(8, 1e-2, 0);
        assert!(Spectral::new(&m, &dof).is_some());
        // One bond missing.
        let lat = Lattice::new(8);
        let mut present = vec![true; 3 * 64];
        present[3 * 20 + 1] = false;
        let net = Network::from_present(lat, present);
        let diluted = Model::new(&net, 1.0, 1e-2, Vec::new(), |_| true);
        assert!(Spectral::new(&diluted, &dof).is_none());
        // Nothing pinned, two pinned nodes, half a node pinned.
        let free: Vec<u32> = (0..128).collect();
        assert!(Spectral::new(&m, &free).is_none());
        let mut two = dof.clone();
        two[2 * 9] = NONE;
        two[2 * 9 + 1] = NONE;
        assert!(Spectral::new(&m, &two).is_none());
        let mut half = dof.clone();
        half[2 * 9] = NONE;
        assert!(Spectral::new(&m, &half).is_none());
        // One bond turned a little: the counts are complete, the stencil is
        // not the same at every node.
        let mut turned = m.clone();
        let [x, y] = turned.bonds[5].e0;
        let (c, s) = (0.05f64.cos(), 0.05f64.sin());
        turned.bonds[5].e0 = [c * x - s * y, s * x + c * y];
        assert!(Spectral::new(&turned, &dof).is_none());
    }
}
