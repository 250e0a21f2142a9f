//! Energy, gradient and Hessian of a loaded network (SPEC.md §2).
//!
//! State is the displacement `u` (2 per node, full length `2N`) from the
//! reference lattice. Every bond, triplet and dipole keeps its reference
//! vector, so `r_ij = e0 + u_j - u_i` needs no periodic wrap.
//!
//! Cancellation-free forms keep the energy accurate to ~1e-16 relative even
//! when strains are 1e-8: `r - r0 = (2 e0·d + |d|^2) / (r + r0)` for a bond
//! with `d = u_j - u_i`, and the same for the dipole length change. The
//! minimised objective uses `E_d' = s f (|l| - l0)` (zero at rest); the
//! reported `E_d = s f |l|` differs from it by a constant.

use crate::lattice::{Lattice, Network};

/// A dipole on two nodes, with its reference separation `m -> n`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dipole {
    pub m: usize,
    pub n: usize,
    /// Reference separation vector `r_n - r_m` (minimum image).
    pub l0: [f64; 2],
    /// `|l0|`.
    pub len0: f64,
    /// `s f`: +f contractile, -f extensile, at full load.
    pub sf: f64,
}

impl Dipole {
    pub fn new(lat: &Lattice, m: usize, n: usize, force: f64, sign: f64) -> Dipole {
        let l0 = lat.min_image(m, n);
        Dipole {
            m,
            n,
            l0,
            len0: (l0[0] * l0[0] + l0[1] * l0[1]).sqrt(),
            sf: sign * force,
        }
    }
}

/// Energy terms at one state.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Energies {
    pub stretch: f64,
    pub bend: f64,
    /// `sum s f (|l| - l0)` at the current load: the objective's dipole term.
    pub dipole_rest: f64,
    /// `sum s f l0` at the current load, so `E_d = dipole_rest + dipole_ref`.
    pub dipole_ref: f64,
}

impl Energies {
    pub fn elastic(&self) -> f64 {
        self.stretch + self.bend
    }
    /// `E_d = sum s f |l|` (SPEC.md's convention).
    pub fn dipole(&self) -> f64 {
        self.dipole_rest + self.dipole_ref
    }
    /// The minimised objective `E_s + E_b + E_d'`.
    pub fn objective(&self) -> f64 {
        self.stretch + self.bend + self.dipole_rest
    }
    /// `E_total = E_s + E_b + E_d`.
    pub fn total(&self) -> f64 {
        self.elastic() + self.dipole()
    }
}

/// A bond element: nodes `i -> j`, reference unit vector `e0`.
#[derive(Debug, Clone, Copy)]
pub struct BondEl {
    pub i: usize,
    pub j: usize,
    pub e0: [f64; 2],
}

/// A bending element `(j, i, k)` with reference direction `e0 = r_j - r_i`.
#[derive(Debug, Clone, Copy)]
pub struct TripletEl {
    pub j: usize,
    pub i: usize,
    pub k: usize,
    pub e0: [f64; 2],
}

/// What the energy needs: the elements of the loaded part of a network.
#[derive(Debug, Clone)]
pub struct Model {
    pub nodes: usize,
    pub mu: f64,
    /// `kappa / r0` with `r0 = 1`: the bending prefactor.
    pub kappa: f64,
    pub bonds: Vec<BondEl>,
    pub triplets: Vec<TripletEl>,
    pub dipoles: Vec<Dipole>,
}

/// Models of fewer nodes take their gradient and energies on one thread
/// ([`Model::gradient_split`], [`Model::energies_split`]): L = 64 and up
/// are split (L = 64 p = 0.8, best of 200 in one process: 171 -> 113 us a
/// gradient; the energies' split measured only as Newton's `energy_ms`).
/// Not measured below.
pub const GRADIENT_SPLIT_MIN_NODES: usize = 4096;

impl Model {
    /// The model of `net` restricted to elements whose nodes satisfy `keep`
    /// (the solver drops parts that carry no load: their energy is exactly 0).
    pub fn new(
        net: &Network,
        mu: f64,
        kappa: f64,
        dipoles: Vec<Dipole>,
        keep: impl Fn(usize) -> bool,
    ) -> Model {
        let bonds = net
            .bonds
            .iter()
            .filter(|b| keep(b.i) && keep(b.j))
            .map(|b| BondEl {
                i: b.i,
                j: b.j,
                e0: Lattice::direction(b.dir),
            })
            .collect();
        let triplets = if kappa > 0.0 {
            net.triplets
                .iter()
                .filter(|t| keep(t.i))
                .map(|t| TripletEl {
                    j: t.j,
                    i: t.i,
                    k: t.k,
                    e0: Lattice::direction(t.dir),
                })
                .collect()
        } else {
            Vec::new()
        };
        Model {
            nodes: net.lattice.nodes(),
            mu,
            kappa,
            bonds,
            triplets,
            dipoles,
        }
    }

    /// Number of elements (bonds, then triplets, then dipoles), the order
    /// in which [`Model::for_each_hessian`] visits them.
    pub fn elements(&self) -> usize {
        self.bonds.len() + self.triplets.len() + self.dipoles.len()
    }

    /// Node lists of every element in visiting order.
    pub fn element_nodes(&self) -> impl Iterator<Item = ElementNodes> + '_ {
        let b = self.bonds.iter().map(|b| ElementNodes::Two([b.i, b.j]));
        let t = self
            .triplets
            .iter()
            .map(|t| ElementNodes::Three([t.j, t.i, t.k]));
        let d = self.dipoles.iter().map(|d| ElementNodes::Two([d.m, d.n]));
        b.chain(t).chain(d)
    }

    /// Energies at displacement `u` and load factor `t` (dipole forces `t f`).
    pub fn energies(&self, u: &[f64], t: f64) -> Energies {
        let mut e = Energies {
            stretch: self.stretch_energy(u),
            bend: self.bend_energy(u),
            ..Energies::default()
        };
        self.add_dipole_energies(u, t, &mut e);
        e
    }

    /// [`Model::energies`] with the stretching and the bending sums on two
    /// threads where a core is free (`pair::join`), from
    /// [`GRADIENT_SPLIT_MIN_NODES`] nodes: each sum is one thread's, in
    /// element order, so the bits are the same. Newton's (its line
    /// searches); cg and fire keep one thread.
    pub fn energies_split(&self, u: &[f64], t: f64) -> Energies {
        if self.nodes < GRADIENT_SPLIT_MIN_NODES {
            return self.energies(u, t);
        }
        let (mut stretch, mut bend) = (0.0, 0.0);
        crate::pair::join(
            || stretch = self.stretch_energy(u),
            || bend = self.bend_energy(u),
        );
        let mut e = Energies {
            stretch,
            bend,
            ..Energies::default()
        };
        self.add_dipole_energies(u, t, &mut e);
        e
    }

    fn stretch_energy(&self, u: &[f64]) -> f64 {
        let mut s = 0.0;
        for b in &self.bonds {
            let (_, dr) = stretch_of(b.e0, disp(u, b.i, b.j));
            s += dr * dr;
        }
        0.5 * self.mu * s
    }

    fn bend_energy(&self, u: &[f64]) -> f64 {
        let mut bsum = 0.0;
        for tr in &self.triplets {
            let a = add(tr.e0, disp(u, tr.i, tr.j));
            let c = add(neg(tr.e0), disp(u, tr.i, tr.k));
            bsum += one_plus_cos(a, c);
        }
        self.kappa * bsum
    }

    fn add_dipole_energies(&self, u: &[f64], t: f64, e: &mut Energies) {
        for d in &self.dipoles {
            let (_, dl) = stretch_of_len(d.l0, d.len0, disp(u, d.m, d.n));
            e.dipole_rest += t * d.sf * dl;
            e.dipole_ref += t * d.sf * d.len0;
        }
    }

    /// Gradient of the objective into `g` (overwritten, length 2N).
    pub fn gradient(&self, u: &[f64], t: f64, g: &mut [f64]) {
        self.gradient_of::<false>(u, t, 0, g);
    }

    /// [`Model::gradient`] by two threads where a core is free
    /// (`pair::join`), from [`GRADIENT_SPLIT_MIN_NODES`] nodes: each writes
    /// the nodes on its side of a cut, over the elements with a node there
    /// in element order (an element across the cut is computed by both), so
    /// each entry sums the same terms in the same order: the same bits.
    /// Newton's; cg and fire keep one thread.
    pub fn gradient_split(&self, u: &[f64], t: f64, g: &mut [f64]) {
        if self.nodes < GRADIENT_SPLIT_MIN_NODES {
            return self.gradient(u, t, g);
        }
        self.gradient_cut(u, t, self.nodes / 2, g);
    }

    fn gradient_cut(&self, u: &[f64], t: f64, cut: usize, g: &mut [f64]) {
        let (lo, hi) = g.split_at_mut(2 * cut);
        crate::pair::join(
            || self.gradient_of::<true>(u, t, 0, lo),
            || self.gradient_of::<true>(u, t, cut, hi),
        );
    }

    /// The gradient's entries of nodes `first..first + g.len() / 2` into
    /// `g` (overwritten); `PART` false: of every node (`first` 0).
    #[inline]
    fn gradient_of<const PART: bool>(&self, u: &[f64], t: f64, first: usize, g: &mut [f64]) {
        g.iter_mut().for_each(|x| *x = 0.0);
        let end = first + g.len() / 2;
        let mine = |v: usize| !PART || (first <= v && v < end);
        let put = |g: &mut [f64], v: usize, x: [f64; 2]| {
            if mine(v) {
                acc(g, v - first, x);
            }
        };
        for b in &self.bonds {
            if !(mine(b.i) || mine(b.j)) {
                continue;
            }
            let v = add(b.e0, disp(u, b.i, b.j));
            let (r, dr) = stretch_of(b.e0, disp(u, b.i, b.j));
            let c = self.mu * dr / r;
            let f = [c * v[0], c * v[1]];
            put(g, b.i, neg(f));
            put(g, b.j, f);
        }
        for tr in &self.triplets {
            if !(mine(tr.j) || mine(tr.k) || mine(tr.i)) {
                continue;
            }
            let a = add(tr.e0, disp(u, tr.i, tr.j));
            let c = add(neg(tr.e0), disp(u, tr.i, tr.k));
            let (ga, gc) = bend_grad(a, c);
            let (ga, gc) = (scale(ga, self.kappa), scale(gc, self.kappa));
            put(g, tr.j, ga);
            put(g, tr.k, gc);
            put(g, tr.i, neg(add(ga, gc)));
        }
        for d in &self.dipoles {
            if !(mine(d.m) || mine(d.n)) {
                continue;
            }
            let l = add(d.l0, disp(u, d.m, d.n));
            let len = norm(l);
            let c = t * d.sf / len;
            let f = [c * l[0], c * l[1]];
            put(g, d.m, neg(f));
            put(g, d.n, f);
        }
    }

    /// Derivative of the gradient with respect to the load factor `t`
    /// (the load vector whose solve gives the tangent `du/dt`).
    pub fn gradient_dt(&self, u: &[f64], g: &mut [f64]) {
        g.iter_mut().for_each(|x| *x = 0.0);
        for d in &self.dipoles {
            let l = add(d.l0, disp(u, d.m, d.n));
            let c = d.sf / norm(l);
            scatter2(g, d.m, d.n, [c * l[0], c * l[1]]);
        }
    }

    /// `(x.K_s y, x.K_b y)`: the stretching and bending Hessians at rest as
    /// bilinear forms (the linear model's energies, and the third-order
    /// correction's terms).
    pub fn rest_forms(&self, x: &[f64], y: &[f64]) -> [f64; 2] {
        let zero = vec![0.0; x.len()];
        let mut out = [0.0; 2];
        self.for_each_elastic_product(&zero, y, |bend, dofs, hy| {
            out[bend as usize] += dofs.iter().zip(hy).map(|(&d, h)| x[d] * h).sum::<f64>();
        });
        out
    }

    /// Calls `f(bend, dofs, H_e x)` for every elastic element (bonds, then
    /// triplets with `bend`): its global dofs and its local Hessian at `u`
    /// times `x` — what quadratic forms and `H(u) x` are summed from.
    pub fn for_each_elastic_product(
        &self,
        u: &[f64],
        x: &[f64],
        mut f: impl FnMut(bool, &[usize], &[f64]),
    ) {
        let nb = self.bonds.len();
        let nel = nb + self.triplets.len();
        let els: Vec<ElementNodes> = self.element_nodes().collect();
        let (mut dofs, mut hx) = ([0usize; 6], [0.0; 6]);
        // t = 0: the dipole elements are skipped anyway.
        self.for_each_hessian(u, 0.0, |k, hk| {
            if k >= nel {
                return;
            }
            let nodes = els[k].as_slice();
            let nd = 2 * nodes.len();
            for a in 0..nd {
                dofs[a] = 2 * nodes[a / 2] + a % 2;
            }
            for a in 0..nd {
                hx[a] = (0..nd).map(|b| hk[nd * a + b] * x[dofs[b]]).sum();
            }
            f(k >= nb, &dofs[..nd], &hx[..nd]);
        });
    }

    /// Calls `f(element, local_hessian)` for every element in visiting order.
    /// Local Hessians are row-major over the element's node dofs
    /// (`2 x nodes` square: 4x4 for bonds and dipoles, 6x6 for triplets).
    pub fn for_each_hessian(&self, u: &[f64], t: f64, mut f: impl FnMut(usize, &[f64])) {
        self.bond_hessians(u, &mut f);
        let mut h6 = [0.0; 36];
        let e0 = self.bonds.len();
        for (k, tr) in self.triplets.iter().enumerate() {
            let a = add(tr.e0, disp(u, tr.i, tr.j));
            let c = add(neg(tr.e0), disp(u, tr.i, tr.k));
            triplet_hessian(&mut h6, a, c, self.kappa);
            f(e0 + k, &h6);
        }
        self.dipole_hessians(u, t, &mut f);
    }

    /// The Hessians of the bonds and dipoles alone, `f(element, local
    /// Hessian)` with element ids as in [`Model::for_each_hessian`].
    pub fn for_each_pair_hessian(&self, u: &[f64], t: f64, mut f: impl FnMut(usize, &[f64])) {
        self.bond_hessians(u, &mut f);
        self.dipole_hessians(u, t, &mut f);
    }

    /// [`Model::for_each_hessian`] over the elements `elements` alone
    /// (ascending ids), each Hessian computed as there.
    pub fn for_each_hessian_of(
        &self,
        elements: &[u32],
        u: &[f64],
        t: f64,
        mut f: impl FnMut(usize, &[f64]),
    ) {
        let (nb, nt) = (self.bonds.len(), self.triplets.len());
        let (mut h4, mut h6) = ([0.0; 16], [0.0; 36]);
        for &e in elements {
            let e = e as usize;
            if e < nb {
                self.bond_hessian(&self.bonds[e], u, &mut h4);
                f(e, &h4);
            } else if e < nb + nt {
                let tr = &self.triplets[e - nb];
                let a = add(tr.e0, disp(u, tr.i, tr.j));
                let c = add(neg(tr.e0), disp(u, tr.i, tr.k));
                triplet_hessian(&mut h6, a, c, self.kappa);
                f(e, &h6);
            } else {
                self.dipole_hessian(&self.dipoles[e - nb - nt], u, t, &mut h4);
                f(e, &h4);
            }
        }
    }

    #[inline(always)]
    fn bond_hessian(&self, b: &BondEl, u: &[f64], h4: &mut [f64; 16]) {
        let v = add(b.e0, disp(u, b.i, b.j));
        let (r, dr) = stretch_of(b.e0, disp(u, b.i, b.j));
        pair_block(h4, central_block(v, r, self.mu, self.mu * dr / r));
    }

    #[inline(always)]
    fn dipole_hessian(&self, d: &Dipole, u: &[f64], t: f64, h4: &mut [f64; 16]) {
        let l = add(d.l0, disp(u, d.m, d.n));
        let len = norm(l);
        // E = s f t |l|: a zero-rest-length "spring" of tension s f t.
        pair_block(h4, central_block(l, len, 0.0, t * d.sf / len));
    }

    #[inline]
    fn bond_hessians(&self, u: &[f64], f: &mut impl FnMut(usize, &[f64])) {
        let mut h4 = [0.0; 16];
        for (e, b) in self.bonds.iter().enumerate() {
            self.bond_hessian(b, u, &mut h4);
            f(e, &h4);
        }
    }

    #[inline]
    fn dipole_hessians(&self, u: &[f64], t: f64, f: &mut impl FnMut(usize, &[f64])) {
        let mut h4 = [0.0; 16];
        let e0 = self.bonds.len() + self.triplets.len();
        for (e, d) in self.dipoles.iter().enumerate() {
            self.dipole_hessian(d, u, t, &mut h4);
            f(e0 + e, &h4);
        }
    }

    /// For each bending triplet `k`, `f(k, c)` with `H_t >= -c T^T T` (its
    /// 6x6 Hessian at `u`, in the Loewner order), `T` the map from its
    /// nodes' displacements `(u_j, u_i, u_k)` to `(a, c) = (u_j - u_i,
    /// u_k - u_i)`: `T^T T` is the Laplacian of the path j-i-k (times the
    /// 2x2 identity), with no j-k coupling.
    ///
    /// Why: a triplet's energy is `kappa (1 + cos psi)`, `psi` the angle
    /// between `a = r_j - r_i` and `c = r_k - r_i`, so in `(a, c)` its
    /// Hessian is `G = kappa (-cos psi dpsi dpsi^T - sin psi d2psi)`, with
    /// `|dpsi|^2 = 1/|a|^2 + 1/|c|^2` and `d2psi` block diagonal with
    /// eigenvalues `±1/|a|^2`, `±1/|c|^2` (those of a polar angle's
    /// Hessian). The first term is PSD while the triplet is bent by less
    /// than a right angle (`cos psi <= 0`). So `G >= -c I` and `H_t = T^T G
    /// T >= -c T^T T`. Near straight, `c ~ kappa theta`.
    pub fn bend_floors(&self, u: &[f64], mut f: impl FnMut(usize, f64)) {
        for (k, tr) in self.triplets.iter().enumerate() {
            let a = add(tr.e0, disp(u, tr.i, tr.j));
            let c = add(neg(tr.e0), disp(u, tr.i, tr.k));
            let (la, lc) = (norm(a), norm(c));
            let cos = dot(a, c) / (la * lc);
            let sin = (a[0] * c[1] - a[1] * c[0]).abs() / (la * lc);
            let (ia, ic) = (1.0 / (la * la), 1.0 / (lc * lc));
            f(
                k,
                self.kappa * (cos.max(0.0) * (ia + ic) + sin * ia.max(ic)),
            );
        }
    }

    /// Current bond lengths, in [`Model::bonds`] order.
    pub fn bond_lengths<'m>(&'m self, u: &'m [f64]) -> impl Iterator<Item = f64> + 'm {
        self.bonds
            .iter()
            .map(|b| norm(add(b.e0, disp(u, b.i, b.j))))
    }

    /// Current dipole lengths `|l|`.
    pub fn dipole_lengths(&self, u: &[f64]) -> Vec<f64> {
        self.dipoles
            .iter()
            .map(|d| norm(add(d.l0, disp(u, d.m, d.n))))
            .collect()
    }
}

/// Nodes of one element.
#[derive(Debug, Clone, Copy)]
pub enum ElementNodes {
    Two([usize; 2]),
    Three([usize; 3]),
}

impl ElementNodes {
    pub fn as_slice(&self) -> &[usize] {
        match self {
            ElementNodes::Two(n) => n,
            ElementNodes::Three(n) => n,
        }
    }
}

#[inline]
fn disp(u: &[f64], i: usize, j: usize) -> [f64; 2] {
    [u[2 * j] - u[2 * i], u[2 * j + 1] - u[2 * i + 1]]
}
#[inline]
fn add(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] + b[0], a[1] + b[1]]
}
#[inline]
fn neg(a: [f64; 2]) -> [f64; 2] {
    [-a[0], -a[1]]
}
#[inline]
fn scale(a: [f64; 2], s: f64) -> [f64; 2] {
    [a[0] * s, a[1] * s]
}
#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}
#[inline]
fn norm(a: [f64; 2]) -> f64 {
    dot(a, a).sqrt()
}
#[inline]
fn acc(g: &mut [f64], n: usize, v: [f64; 2]) {
    g[2 * n] += v[0];
    g[2 * n + 1] += v[1];
}
/// Adds `-v` at `i` and `+v` at `j`.
#[inline]
fn scatter2(g: &mut [f64], i: usize, j: usize, v: [f64; 2]) {
    acc(g, i, neg(v));
    acc(g, j, v);
}

/// `(r, r - 1)` for a unit-rest-length bond `e0 + d`, without cancellation.
#[inline]
pub fn stretch_of(e0: [f64; 2], d: [f64; 2]) -> (f64, f64) {
    stretch_of_len(e0, 1.0, d)
}

/// `(r, r - len0)` for `l0 + d` with `|l0| = len0`, without cancellation.
#[inline]
fn stretch_of_len(l0: [f64; 2], len0: f64, d: [f64; 2]) -> (f64, f64) {
    let r = norm(add(l0, d));
    let num = 2.0 * dot(l0, d) + dot(d, d);
    (r, num / (r + len0))
}

/// `1 + a_hat . c_hat`, computed as `|a_hat + c_hat|^2 / 2` so that it is
/// accurate (not a difference of O(1) numbers) near straightness.
#[inline]
fn one_plus_cos(a: [f64; 2], c: [f64; 2]) -> f64 {
    let (la, lc) = (norm(a), norm(c));
    let s = [a[0] / la + c[0] / lc, a[1] / la + c[1] / lc];
    0.5 * dot(s, s)
}

/// Gradient of `a_hat . c_hat` with respect to `a` and `c`.
#[inline]
fn bend_grad(a: [f64; 2], c: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let (la, lc) = (norm(a), norm(c));
    let (ah, ch) = (scale(a, 1.0 / la), scale(c, 1.0 / lc));
    let f = dot(ah, ch);
    (
        scale([ch[0] - f * ah[0], ch[1] - f * ah[1]], 1.0 / la),
        scale([ah[0] - f * ch[0], ah[1] - f * ch[1]], 1.0 / lc),
    )
}

/// 2x2 Hessian of a central potential `phi(|v|)` with `phi'' = k` and
/// `phi'/|v| = tension_over_r`: `k vv^T/r^2 + (phi'/r)(I - vv^T/r^2)`.
#[inline]
fn central_block(v: [f64; 2], r: f64, k: f64, tension_over_r: f64) -> [[f64; 2]; 2] {
    let (x, y) = (v[0] / r, v[1] / r);
    let t = tension_over_r;
    [
        [k * x * x + t * (1.0 - x * x), (k - t) * x * y],
        [(k - t) * x * y, k * y * y + t * (1.0 - y * y)],
    ]
}

/// Two-node local Hessian `[[H, -H], [-H, H]]` for a pair potential.
#[inline]
fn pair_block(out: &mut [f64; 16], h: [[f64; 2]; 2]) {
    for p in 0..4 {
        for q in 0..4 {
            let s = if (p < 2) == (q < 2) { 1.0 } else { -1.0 };
            out[4 * p + q] = s * h[p % 2][q % 2];
        }
    }
}

/// Local 6x6 Hessian (nodes j, i, k) of `kappa (1 + a_hat . c_hat)`.
fn triplet_hessian(out: &mut [f64; 36], a: [f64; 2], c: [f64; 2], kappa: f64) {
    let (la, lc) = (norm(a), norm(c));
    let (ah, ch) = (scale(a, 1.0 / la), scale(c, 1.0 / lc));
    let f = dot(ah, ch);
    let w = [ch[0] - f * ah[0], ch[1] - f * ah[1]];
    let v = [ah[0] - f * ch[0], ah[1] - f * ch[1]];
    let mut haa = [[0.0; 2]; 2];
    let mut hcc = [[0.0; 2]; 2];
    let mut hac = [[0.0; 2]; 2];
    for p in 0..2 {
        for q in 0..2 {
            let id = if p == q { 1.0 } else { 0.0 };
            haa[p][q] =
                -kappa / (la * la) * (ah[p] * w[q] + w[p] * ah[q] + f * (id - ah[p] * ah[q]));
            hcc[p][q] =
                -kappa / (lc * lc) * (ch[p] * v[q] + v[p] * ch[q] + f * (id - ch[p] * ch[q]));
            // d(g_a)_p / d c_q
            hac[p][q] = kappa / (la * lc) * ((id - ch[p] * ch[q]) - ah[p] * v[q]);
        }
    }
    // Local node order (j, i, k); a = u_j - u_i, c = u_k - u_i, so the
    // blocks are (jj, jk, kk) = (haa, hac, hcc) and the i rows and columns
    // are minus the sums of the others. Written block by block (this was a
    // loop over the chain rule's coefficients, most of them 0, at ~8 % of
    // an L = 64 p = 1 solve); the sums keep its order, so the values are
    // the same bit for bit.
    for p in 0..2 {
        for q in 0..2 {
            let (aa, ac, ca, cc) = (haa[p][q], hac[p][q], hac[q][p], hcc[p][q]);
            let at = |x: usize, y: usize| 6 * (2 * x + p) + 2 * y + q;
            out[at(0, 0)] = aa;
            out[at(0, 1)] = -aa - ac;
            out[at(0, 2)] = ac;
            out[at(1, 0)] = -aa - ca;
            out[at(1, 1)] = aa + ac + ca + cc;
            out[at(1, 2)] = -ac - cc;
            out[at(2, 0)] = ca;
            out[at(2, 1)] = -ca - cc;
            out[at(2, 2)] = cc;
        }
    }
}

/// The elements touching one node: indices into [`Model::bonds`] and
/// [`Model::triplets`] (dipoles are left out: see [`Model::node_terms`]).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct NodeElements {
    pub bonds: Vec<u32>,
    pub triplets: Vec<u32>,
}

/// The objective as a function of one node's displacement alone, the rest
/// held: the sum of the terms that involve it, with its gradient and 2x2
/// Hessian with respect to that node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeTerms {
    pub energy: f64,
    pub gradient: [f64; 2],
    pub hessian: [[f64; 2]; 2],
}

impl Model {
    /// The bonds and triplets touching each node in `nodes`, in that order.
    pub fn node_elements(&self, nodes: &[usize]) -> Vec<NodeElements> {
        let mut slot = vec![u32::MAX; self.nodes];
        for (s, &a) in nodes.iter().enumerate() {
            slot[a] = s as u32;
        }
        let mut out = vec![NodeElements::default(); nodes.len()];
        for (e, b) in self.bonds.iter().enumerate() {
            for a in [b.i, b.j] {
                if let Some(el) = out.get_mut(slot[a] as usize) {
                    el.bonds.push(e as u32);
                }
            }
        }
        for (e, t) in self.triplets.iter().enumerate() {
            for a in [t.j, t.i, t.k] {
                if let Some(el) = out.get_mut(slot[a] as usize) {
                    el.triplets.push(e as u32);
                }
            }
        }
        out
    }

    /// The terms of node `a`'s elements `el` ([`Model::node_elements`]) at
    /// `u`. A dipole's node is not asked for: its term would be missing.
    pub fn node_terms(&self, el: &NodeElements, a: usize, u: &[f64]) -> NodeTerms {
        let mut out = NodeTerms {
            energy: 0.0,
            gradient: [0.0; 2],
            hessian: [[0.0; 2]; 2],
        };
        for &b in &el.bonds {
            let b = &self.bonds[b as usize];
            let v = add(b.e0, disp(u, b.i, b.j));
            let (r, dr) = stretch_of(b.e0, disp(u, b.i, b.j));
            out.energy += 0.5 * self.mu * dr * dr;
            let c = self.mu * dr / r;
            let s = if a == b.j { c } else { -c };
            out.gradient = add(out.gradient, scale(v, s));
            add_block(&mut out.hessian, central_block(v, r, self.mu, c));
        }
        let mut h6 = [0.0; 36];
        for &tr in &el.triplets {
            let tr = &self.triplets[tr as usize];
            let av = add(tr.e0, disp(u, tr.i, tr.j));
            let cv = add(neg(tr.e0), disp(u, tr.i, tr.k));
            out.energy += self.kappa * one_plus_cos(av, cv);
            let (ga, gc) = bend_grad(av, cv);
            // The node's slot in the local order (j, i, k).
            let (g, x) = if a == tr.j {
                (ga, 0)
            } else if a == tr.k {
                (gc, 2)
            } else {
                (neg(add(ga, gc)), 1)
            };
            out.gradient = add(out.gradient, scale(g, self.kappa));
            triplet_hessian(&mut h6, av, cv, self.kappa);
            let block = |p: usize, q: usize| h6[6 * (2 * x + p) + 2 * x + q];
            add_block(
                &mut out.hessian,
                [[block(0, 0), block(0, 1)], [block(1, 0), block(1, 1)]],
            );
        }
        out
    }
}

#[inline]
fn add_block(h: &mut [[f64; 2]; 2], k: [[f64; 2]; 2]) {
    for p in 0..2 {
        for q in 0..2 {
            h[p][q] += k[p][q];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{Dilution, NetworkSpec};
    use rand_chacha::ChaCha8Rng;
    use rand_core::{RngCore, SeedableRng};

    fn rand_unit(rng: &mut ChaCha8Rng) -> f64 {
        (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    /// A diluted 8x8 network with dipoles across the periodic boundary, and
    /// a random displacement of size `amp`.
    fn setup(amp: f64, kappa: f64) -> (Model, Vec<f64>) {
        let spec = NetworkSpec {
            size: 8,
            p: 0.8,
            seed: 11,
            kappa_tilde: kappa,
            mu: 1.3,
            dilution: Dilution::Independent,
            protect_radius: 0.0,
            prune_dangling: false,
            removed_bonds: None,
        };
        let lat = Lattice::new(8);
        // Dipole 1 wraps in x (7 -> 1 on row 3), dipole 2 wraps in y and is
        // not along a lattice line; dipole 3 is extensile.
        let d = vec![
            Dipole::new(&lat, lat.index(7, 3), lat.index(1, 3), 0.4, 1.0),
            Dipole::new(&lat, lat.index(2, 7), lat.index(3, 1), 0.3, 1.0),
            Dipole::new(&lat, lat.index(4, 4), lat.index(5, 5), 0.2, -1.0),
        ];
        let (net, _) = Network::build(&spec, &[]);
        assert!(net.triplets.iter().any(|t| {
            let (ti, tj) = lat.coords(t.i);
            ti == 0 || tj == 0 || ti == 7 || tj == 7
        }));
        let model = Model::new(&net, 1.3, kappa, d, |_| true);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let u = (0..2 * 64).map(|_| amp * rand_unit(&mut rng)).collect();
        (model, u)
    }

    /// The energies by two threads have one thread's bits.
    #[test]
    fn energies_split_give_one_threads_bits() {
        let (m, _, _) = crate::sparse::tests::reduced_seeded(64, 0.8, 1);
        let u: Vec<f64> = (0..2 * m.nodes)
            .map(|k| 0.03 * ((k * 37 % 13) as f64 - 6.0) / 6.0)
            .collect();
        assert!(m.nodes >= GRADIENT_SPLIT_MIN_NODES);
        let one = m.energies(&u, 0.7);
        crate::pair::FORCE.with(|f| f.set(true));
        let two = m.energies_split(&u, 0.7);
        crate::pair::FORCE.with(|f| f.set(false));
        let bits =
            |e: &Energies| [e.stretch, e.bend, e.dipole_rest, e.dipole_ref].map(f64::to_bits);
        assert_eq!(bits(&two), bits(&one));
        assert!(one.bend > 0.0 && one.stretch > 0.0);
    }

    /// The gradient by two threads has one thread's bits, at every cut
    /// (the ends, mid-row, and where the dipoles and elements wrap), with
    /// the helper made to take its half.
    #[test]
    fn gradient_split_gives_one_threads_bits() {
        let (m, u) = setup(0.05, 0.3);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let mut one = vec![f64::NAN; 2 * m.nodes];
        m.gradient(&u, 0.7, &mut one);
        crate::pair::FORCE.with(|f| f.set(true));
        for cut in [0, 1, 5, 8, 24, 31, 32, 57, 63, 64] {
            let mut two = vec![f64::NAN; 2 * m.nodes];
            m.gradient_cut(&u, 0.7, cut, &mut two);
            assert_eq!(bits(&two), bits(&one), "cut {cut}");
        }
        crate::pair::FORCE.with(|f| f.set(false));
    }

    #[test]
    fn gradient_matches_finite_differences() {
        for kappa in [0.0, 0.01, 0.7] {
            let (m, u) = setup(0.2, kappa);
            let t = 0.8;
            let mut g = vec![0.0; u.len()];
            m.gradient(&u, t, &mut g);
            let h = 1e-6;
            let mut worst: f64 = 0.0;
            let gmax = g.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            for k in 0..u.len() {
                let mut up = u.clone();
                let mut dn = u.clone();
                up[k] += h;
                dn[k] -= h;
                let fd =
                    (m.energies(&up, t).objective() - m.energies(&dn, t).objective()) / (2.0 * h);
                worst = worst.max((fd - g[k]).abs() / gmax);
            }
            assert!(
                worst < 1e-6,
                "kappa {kappa}: relative gradient error {worst}"
            );
        }
    }

    fn hess_vec(m: &Model, u: &[f64], t: f64, x: &[f64]) -> Vec<f64> {
        let mut y = vec![0.0; u.len()];
        let els: Vec<ElementNodes> = m.element_nodes().collect();
        m.for_each_hessian(u, t, |e, h| {
            let nodes = els[e].as_slice();
            let nd = 2 * nodes.len();
            for p in 0..nd {
                for q in 0..nd {
                    let (gp, gq) = (2 * nodes[p / 2] + p % 2, 2 * nodes[q / 2] + q % 2);
                    y[gp] += h[nd * p + q] * x[gq];
                }
            }
        });
        y
    }

    /// `u + h x`.
    fn along(u: &[f64], x: &[f64], h: f64) -> Vec<f64> {
        u.iter().zip(x).map(|(a, b)| a + h * b).collect()
    }

    /// `(plus - minus) / 2h`, a central difference.
    fn central(plus: &[f64], minus: &[f64], h: f64) -> Vec<f64> {
        plus.iter()
            .zip(minus)
            .map(|(a, b)| (a - b) / (2.0 * h))
            .collect()
    }

    /// Largest componentwise difference relative to the largest of `want`.
    fn rel_max_err(want: &[f64], got: &[f64]) -> f64 {
        let scale = want.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        assert!(scale > 0.0);
        want.iter()
            .zip(got)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f64, f64::max)
            / scale
    }

    #[test]
    fn hessian_vector_products_match_finite_differences() {
        for kappa in [0.0, 0.01, 0.7] {
            let (m, u) = setup(0.2, kappa);
            let t = 0.6;
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            for _ in 0..3 {
                let x: Vec<f64> = (0..u.len()).map(|_| rand_unit(&mut rng)).collect();
                let hv = hess_vec(&m, &u, t, &x);
                let h = 1e-6;
                let (up, dn) = (along(&u, &x, h), along(&u, &x, -h));
                let (mut gp, mut gm) = (vec![0.0; u.len()], vec![0.0; u.len()]);
                m.gradient(&up, t, &mut gp);
                m.gradient(&dn, t, &mut gm);
                let err = rel_max_err(&hv, &central(&gp, &gm, h));
                assert!(err < 1e-6, "kappa {kappa}: relative Hv error {err}");
            }
        }
    }

    #[test]
    fn third_derivative_along_a_direction_matches_hessian_differences() {
        // Newton's geodesic acceleration reads T[d, d] from second
        // differences of the gradient; here it is checked against first
        // differences of the analytic Hessian-vector product.
        for kappa in [0.0, 0.01, 0.7] {
            let (m, u) = setup(0.2, kappa);
            let t = 0.6;
            let mut rng = ChaCha8Rng::seed_from_u64(13);
            for amp in [1e-3, 0.3] {
                let d: Vec<f64> = (0..u.len()).map(|_| amp * rand_unit(&mut rng)).collect();
                let mut g0 = vec![0.0; u.len()];
                m.gradient(&u, t, &mut g0);
                let (mut at, mut scratch, mut td) =
                    (vec![0.0; u.len()], vec![0.0; u.len()], vec![0.0; u.len()]);
                crate::solver::gradient_curvature(
                    &m,
                    (&u, t),
                    &d,
                    &g0,
                    &mut at,
                    &mut scratch,
                    &mut td,
                );
                let h = 1e-5 / amp;
                let (up, dn) = (along(&u, &d, h), along(&u, &d, -h));
                let (hp, hm) = (hess_vec(&m, &up, t, &d), hess_vec(&m, &dn, t, &d));
                let err = rel_max_err(&central(&hp, &hm, h), &td);
                assert!(
                    err < 1e-6,
                    "kappa {kappa} |d| {amp}: relative T[d,d] error {err}"
                );
            }
        }
    }

    #[test]
    fn node_terms_are_the_objective_as_a_function_of_one_node() {
        // What the solver's node relaxation minimises: for every node off
        // the dipoles, moving it alone changes the objective exactly as its
        // terms say, and their gradient and Hessian are that node's rows of
        // the global ones (both finite-difference checked above).
        for kappa in [0.0, 0.01, 0.7] {
            let (m, u) = setup(0.2, kappa);
            let t = 0.7;
            let on_dipole = |a: usize| m.dipoles.iter().any(|d| d.m == a || d.n == a);
            let nodes: Vec<usize> = (0..m.nodes).filter(|&a| !on_dipole(a)).collect();
            assert!(nodes.len() > 50);
            let els = m.node_elements(&nodes);
            let mut g = vec![0.0; u.len()];
            m.gradient(&u, t, &mut g);
            let gmax = g.iter().fold(0.0f64, |a, b| a.max(b.abs()));
            let mut rng = ChaCha8Rng::seed_from_u64(21);
            for (&a, el) in nodes.iter().zip(&els) {
                let here = m.node_terms(el, a, &u);
                for p in 0..2 {
                    assert!((here.gradient[p] - g[2 * a + p]).abs() <= 1e-13 * gmax);
                    let mut x = vec![0.0; u.len()];
                    x[2 * a + p] = 1.0;
                    let col = hess_vec(&m, &u, t, &x);
                    for q in 0..2 {
                        let want = col[2 * a + q];
                        assert!(
                            (here.hessian[q][p] - want).abs() <= 1e-12 * want.abs().max(1.0),
                            "kappa {kappa} node {a}: H[{q}][{p}] {} vs {want}",
                            here.hessian[q][p]
                        );
                    }
                }
                let mut moved = u.clone();
                moved[2 * a] += 0.05 * rand_unit(&mut rng);
                moved[2 * a + 1] += 0.05 * rand_unit(&mut rng);
                let there = m.node_terms(el, a, &moved);
                let global = m.energies(&moved, t).objective() - m.energies(&u, t).objective();
                let local = there.energy - here.energy;
                assert!(
                    (global - local).abs() <= 1e-12 * (m.energies(&u, t).objective().abs() + 1e-3),
                    "kappa {kappa} node {a}: dE {global} vs terms {local}"
                );
            }
        }
    }

    #[test]
    fn local_hessians_are_symmetric() {
        let (m, u) = setup(0.3, 0.5);
        m.for_each_hessian(&u, 1.0, |_, h| {
            let nd = (h.len() as f64).sqrt() as usize;
            for p in 0..nd {
                for q in 0..nd {
                    assert!((h[nd * p + q] - h[nd * q + p]).abs() < 1e-12);
                }
            }
        });
    }

    #[test]
    fn bending_energy_is_kappa_theta_squared_over_two() {
        // One triplet bent by a small angle theta: E = 2 kappa sin^2(theta/2).
        let lat = Lattice::new(4);
        let net = Network::from_present(lat, vec![true; 48]);
        let mut m = Model::new(&net, 1.0, 0.3, vec![], |_| true);
        m.bonds.clear();
        m.triplets.truncate(1);
        let tr = m.triplets[0];
        let theta: f64 = 1e-4;
        let mut u = vec![0.0; 32];
        // Rotate r_k - r_i by theta about i.
        let c0 = neg(tr.e0);
        let c1 = [
            c0[0] * theta.cos() - c0[1] * theta.sin(),
            c0[0] * theta.sin() + c0[1] * theta.cos(),
        ];
        u[2 * tr.k] = c1[0] - c0[0];
        u[2 * tr.k + 1] = c1[1] - c0[1];
        let e = m.energies(&u, 0.0).bend;
        let exact = 2.0 * 0.3 * (theta / 2.0).sin().powi(2);
        assert!((e - exact).abs() / exact < 1e-9, "{e} vs {exact}");
        assert!((e - 0.3 * theta * theta / 2.0).abs() / e < 1e-6);
    }

    #[test]
    fn stretch_form_is_accurate_for_tiny_strains() {
        let e0 = [0.5, SQRT3_2_T];
        let eps = 1e-9;
        let (_, dr) = stretch_of(e0, scale(e0, eps));
        assert!((dr - eps).abs() < 1e-22);
    }
    const SQRT3_2_T: f64 = crate::lattice::SQRT3_2;

    /// `bend_floors`' bound: `H_t + c T^T T` is PSD for every triplet
    /// shape (near straight, bent past a right angle, bonds stretched and
    /// compressed), with `H_t`'s own negative eigenvalues met, and `c` is
    /// small near straight (~kappa theta), which is what makes it useful.
    #[test]
    fn bend_floor_bounds_the_triplet_hessian_from_below() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let kappa = 0.3;
        let e0 = [1.0, 0.0];
        let mut most_negative: f64 = 0.0;
        for case in 0..400 {
            // Deviation from straight: small for the first half.
            let theta = if case < 200 {
                1e-3 * rand_unit(&mut rng)
            } else {
                6.0 * rand_unit(&mut rng)
            };
            let (la, lc) = (
                1.0 + 0.8 * rand_unit(&mut rng),
                1.0 + 0.8 * rand_unit(&mut rng),
            );
            let phi = 6.0 * rand_unit(&mut rng);
            let a = [la * phi.cos(), la * phi.sin()];
            let c = [-lc * (phi + theta).cos(), -lc * (phi + theta).sin()];
            // Node order (j, i, k): u_i = 0, u_j = a - e0, u_k = c + e0.
            let u = [
                a[0] - e0[0],
                a[1] - e0[1],
                0.0,
                0.0,
                c[0] + e0[0],
                c[1] + e0[1],
            ];
            let m = Model {
                nodes: 3,
                mu: 1.0,
                kappa,
                bonds: vec![],
                triplets: vec![TripletEl {
                    j: 0,
                    i: 1,
                    k: 2,
                    e0,
                }],
                dipoles: vec![],
            };
            let mut h = [0.0; 36];
            let a2 = add(e0, disp(&u, 1, 0));
            let c2 = add(neg(e0), disp(&u, 1, 2));
            assert!((a2[0] - a[0]).abs() < 1e-12 && (c2[1] - c[1]).abs() < 1e-12);
            triplet_hessian(&mut h, a2, c2, kappa);
            let mut floor = f64::NAN;
            m.bend_floors(&u, |_, c| floor = c);
            if case < 200 {
                let bound = kappa * 1.1e-3 / (la.min(lc) * la.min(lc));
                assert!(floor <= bound, "near straight: c {floor} > {bound}");
            }
            const PATH: [[f64; 3]; 3] = [[1.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]];
            let ht = faer::Mat::<f64>::from_fn(6, 6, |r, q| h[6 * r + q]);
            let lifted = faer::Mat::<f64>::from_fn(6, 6, |r, q| {
                let m = if r % 2 == q % 2 {
                    PATH[r / 2][q / 2]
                } else {
                    0.0
                };
                h[6 * r + q] + floor * m
            });
            let low =
                |x: &faer::Mat<f64>| x.self_adjoint_eigenvalues(faer::Side::Lower).unwrap()[0];
            let scale = kappa / (la.min(lc) * la.min(lc));
            most_negative = most_negative.min(low(&ht) / scale);
            let l = low(&lifted);
            assert!(
                l >= -1e-12 * scale,
                "case {case}: H_t + c T^T T has eigenvalue {l}"
            );
        }
        // The bound had work to do: bent triplets' Hessians are indefinite.
        assert!(most_negative < -0.1, "most negative {most_negative}");
    }
}
