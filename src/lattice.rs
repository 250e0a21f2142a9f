//! The periodic triangular lattice and the diluted network on it (SPEC.md §1).
//!
//! Node `(i, j)` has index `j*L + i` and reference position
//! `(i + (j mod 2)/2, j sqrt(3)/2)`. Lattice bond `3*node + d` joins `node` to
//! its neighbour in direction `d` (0, 60, 120 degrees), so every bond has one
//! id and the bond table needs no search. Geometry is kept as *reference*
//! vectors (exact unit vectors, minimum image applied once); the energy works
//! on displacements from the reference, so the periodic wrap never enters a
//! hot loop.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

use crate::spec::{Dilution, NetworkSpec};

pub const SQRT3_2: f64 = 0.866_025_403_784_438_6;

/// Name and version of the dilution RNG, recorded with every result.
pub const RNG_NAME: &str = "ChaCha8 (rand_chacha 0.3, seed_from_u64), u = (next_u64 >> 11) * 2^-53";

/// Geometry of an `L x L` periodic triangular lattice.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Lattice {
    pub l: usize,
}

impl Lattice {
    pub fn new(l: usize) -> Self {
        Lattice { l }
    }
    pub fn nodes(&self) -> usize {
        self.l * self.l
    }
    /// Number of lattice bonds, `3 L^2`.
    pub fn lattice_bonds(&self) -> usize {
        3 * self.nodes()
    }
    pub fn width(&self) -> f64 {
        self.l as f64
    }
    pub fn height(&self) -> f64 {
        self.l as f64 * SQRT3_2
    }
    pub fn coords(&self, node: usize) -> (usize, usize) {
        (node % self.l, node / self.l)
    }
    pub fn index(&self, i: isize, j: isize) -> usize {
        let l = self.l as isize;
        (j.rem_euclid(l) * l + i.rem_euclid(l)) as usize
    }
    /// Reference position of a node.
    pub fn position(&self, node: usize) -> [f64; 2] {
        let (i, j) = self.coords(node);
        [i as f64 + 0.5 * (j % 2) as f64, j as f64 * SQRT3_2]
    }
    /// Unit vector of direction `d` (0..6, multiples of 60 degrees).
    pub fn direction(d: usize) -> [f64; 2] {
        const C: [[f64; 2]; 6] = [
            [1.0, 0.0],
            [0.5, SQRT3_2],
            [-0.5, SQRT3_2],
            [-1.0, 0.0],
            [-0.5, -SQRT3_2],
            [0.5, -SQRT3_2],
        ];
        C[d % 6]
    }
    /// Neighbour of `node` in direction `d` (0..6).
    pub fn neighbour(&self, node: usize, d: usize) -> usize {
        let (i, j) = self.coords(node);
        let (i, j, odd) = (i as isize, j as isize, (j % 2) as isize);
        let (di, dj) = match d % 6 {
            0 => (1, 0),
            1 => (odd, 1),
            2 => (odd - 1, 1),
            3 => (-1, 0),
            4 => (odd - 1, -1),
            _ => (odd, -1),
        };
        self.index(i + di, j + dj)
    }
    /// The lattice bond joining two nodes, if they are neighbours.
    pub fn bond_between(&self, a: usize, b: usize) -> Option<usize> {
        (0..3).find_map(|d| {
            if self.neighbour(a, d) == b {
                Some(3 * a + d)
            } else if self.neighbour(b, d) == a {
                Some(3 * b + d)
            } else {
                None
            }
        })
    }
    /// Endpoints of lattice bond `id`.
    pub fn bond_nodes(&self, id: usize) -> (usize, usize) {
        let a = id / 3;
        (a, self.neighbour(a, id % 3))
    }
    /// Minimum-image vector from `a` to `b` in the reference state.
    pub fn min_image(&self, a: usize, b: usize) -> [f64; 2] {
        self.wrap(sub(self.position(b), self.position(a)))
    }
    /// Wraps a vector into the minimum image. Rows shift with `j mod 2`, but the
    /// box vectors are still `(L, 0)` and `(0, L sqrt3/2)` because L is even.
    pub fn wrap(&self, v: [f64; 2]) -> [f64; 2] {
        let (w, h) = (self.width(), self.height());
        [v[0] - w * (v[0] / w).round(), v[1] - h * (v[1] / h).round()]
    }
    /// The node whose reference position is nearest to `x` (periodic).
    pub fn nearest_node(&self, x: [f64; 2]) -> usize {
        let j0 = (x[1] / SQRT3_2).round() as isize;
        let mut best = (f64::INFINITY, 0);
        for j in j0 - 1..=j0 + 1 {
            let shift = 0.5 * j.rem_euclid(2) as f64;
            let i0 = (x[0] - shift).round() as isize;
            for i in i0 - 1..=i0 + 1 {
                let node = self.index(i, j);
                let d = self.wrap(sub(self.position(node), x));
                let d2 = d[0] * d[0] + d[1] * d[1];
                if d2 < best.0 - 1e-12 {
                    best = (d2, node);
                }
            }
        }
        best.1
    }
}

pub fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

/// A bond present in the network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bond {
    /// Lattice bond id (`3*i + dir`).
    pub id: usize,
    pub i: usize,
    pub j: usize,
    /// Direction 0..3 from `i` to `j`.
    pub dir: usize,
}

/// A bending triplet `(j, i, k)`: `i` the centre, `j` and `k` its two
/// neighbours along one lattice line. In the reference state
/// `r_j - r_i = e_dir` and `r_k - r_i = -e_dir`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Triplet {
    pub j: usize,
    pub i: usize,
    pub k: usize,
    pub dir: usize,
}

/// A diluted network: which lattice bonds are present, and its triplets.
#[derive(Debug, Clone)]
pub struct Network {
    pub lattice: Lattice,
    pub present: Vec<bool>,
    pub bonds: Vec<Bond>,
    pub triplets: Vec<Triplet>,
}

/// How the network was made, for the result's provenance.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BuildInfo {
    pub protected_bonds: usize,
    pub diluted_bonds: usize,
    pub pruned_bonds: usize,
}

impl Network {
    /// The network a spec describes. `dipoles` are the resolved node pairs:
    /// they set the protected bonds and are never pruned.
    pub fn build(spec: &NetworkSpec, dipoles: &[[usize; 2]]) -> (Network, BuildInfo) {
        let lat = Lattice::new(spec.size);
        let nb = lat.lattice_bonds();
        let mut present = vec![true; nb];
        let mut info = BuildInfo::default();
        if let Some(removed) = &spec.removed_bonds {
            for &[a, b] in removed {
                if let Some(id) = lat.bond_between(a, b) {
                    present[id] = false;
                }
            }
            info.diluted_bonds = present.iter().filter(|p| !**p).count();
            return (Network::from_present(lat, present), info);
        }
        let protected = protected_bonds(&lat, dipoles, spec.protect_radius);
        info.protected_bonds = protected.iter().filter(|p| **p).count();
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
        match spec.dilution {
            Dilution::Independent => {
                // One draw per bond in id order, protected or not, so that the
                // network away from a dipole does not depend on where it sits.
                for (id, keep) in present.iter_mut().enumerate() {
                    let u = uniform(&mut rng);
                    if u >= spec.p && !protected[id] {
                        *keep = false;
                    }
                }
            }
            Dilution::ExactCount => {
                let mut pool: Vec<usize> = (0..nb).filter(|&id| !protected[id]).collect();
                let target = ((1.0 - spec.p) * nb as f64).round() as usize;
                let target = target.min(pool.len());
                // Partial Fisher–Yates: the first `target` entries are the removed set.
                for k in 0..target {
                    let r = k + below(&mut rng, (pool.len() - k) as u64) as usize;
                    pool.swap(k, r);
                    present[pool[k]] = false;
                }
            }
        }
        info.diluted_bonds = present.iter().filter(|p| !**p).count();
        if spec.prune_dangling {
            info.pruned_bonds = prune_dangling(&lat, &mut present, dipoles);
        }
        (Network::from_present(lat, present), info)
    }

    /// The network with exactly these lattice bonds present.
    pub fn from_present(lattice: Lattice, present: Vec<bool>) -> Network {
        let mut bonds = Vec::new();
        for (id, &p) in present.iter().enumerate() {
            if p {
                let (i, j) = lattice.bond_nodes(id);
                bonds.push(Bond {
                    id,
                    i,
                    j,
                    dir: id % 3,
                });
            }
        }
        let mut triplets = Vec::new();
        for i in 0..lattice.nodes() {
            for dir in 0..3 {
                let j = lattice.neighbour(i, dir);
                let k = lattice.neighbour(i, dir + 3);
                if present[3 * i + dir] && present[3 * k + dir] {
                    triplets.push(Triplet { j, i, k, dir });
                }
            }
        }
        Network {
            lattice,
            present,
            bonds,
            triplets,
        }
    }

    /// Number of present bonds at each node.
    pub fn degrees(&self) -> Vec<u32> {
        let mut deg = vec![0u32; self.lattice.nodes()];
        for b in &self.bonds {
            deg[b.i] += 1;
            deg[b.j] += 1;
        }
        deg
    }

    /// The removed bonds as node pairs `[a, b]` (a < b), the export form that
    /// `network.removed_bonds` accepts.
    pub fn removed_bonds(&self) -> Vec<[usize; 2]> {
        (0..self.present.len())
            .filter(|&id| !self.present[id])
            .map(|id| {
                let (a, b) = self.lattice.bond_nodes(id);
                [a.min(b), a.max(b)]
            })
            .collect()
    }

    /// Connected components of the bond graph: a label per node (isolated
    /// nodes get their own), and the number of components.
    pub fn components(&self) -> (Vec<u32>, usize) {
        let n = self.lattice.nodes();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(p: &mut [u32], mut x: u32) -> u32 {
            while p[x as usize] != x {
                p[x as usize] = p[p[x as usize] as usize];
                x = p[x as usize];
            }
            x
        }
        for b in &self.bonds {
            let (ra, rb) = (find(&mut parent, b.i as u32), find(&mut parent, b.j as u32));
            if ra != rb {
                parent[ra.max(rb) as usize] = ra.min(rb);
            }
        }
        let mut label = vec![u32::MAX; n];
        let mut count = 0u32;
        let mut out = vec![0u32; n];
        for x in 0..n {
            let r = find(&mut parent, x as u32) as usize;
            if label[r] == u32::MAX {
                label[r] = count;
                count += 1;
            }
            out[x] = label[r];
        }
        (out, count as usize)
    }
}

/// `u` in [0, 1) from the top 53 bits: defined here, not by a crate, so it
/// cannot change under us.
fn uniform(rng: &mut ChaCha8Rng) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform integer in [0, n) by rejection (no modulo bias).
fn below(rng: &mut ChaCha8Rng, n: u64) -> u64 {
    let zone = u64::MAX - (u64::MAX % n);
    loop {
        let x = rng.next_u64();
        if x < zone {
            return x % n;
        }
    }
}

/// Bonds with both ends within `radius` of some dipole's segment.
pub fn protected_bonds(lat: &Lattice, dipoles: &[[usize; 2]], radius: f64) -> Vec<bool> {
    let mut out = vec![false; lat.lattice_bonds()];
    if radius <= 0.0 {
        return out;
    }
    let r2 = (radius + 1e-9) * (radius + 1e-9);
    for &[m, n] in dipoles {
        let a = lat.position(m);
        let seg = lat.min_image(m, n);
        let seg_len2 = seg[0] * seg[0] + seg[1] * seg[1];
        let near = |node: usize| {
            // Distance from the node to the segment a..a+seg, minimum image about a.
            let v = lat.wrap(sub(lat.position(node), a));
            let t = ((v[0] * seg[0] + v[1] * seg[1]) / seg_len2).clamp(0.0, 1.0);
            let d = [v[0] - t * seg[0], v[1] - t * seg[1]];
            d[0] * d[0] + d[1] * d[1] <= r2
        };
        let reach = (seg_len2.sqrt() + radius).ceil() as isize + 2;
        let (ci, cj) = lat.coords(m);
        for dj in -reach..=reach {
            for di in -reach..=reach {
                let node = lat.index(ci as isize + di, cj as isize + dj);
                if !near(node) {
                    continue;
                }
                for d in 0..3 {
                    if near(lat.neighbour(node, d)) {
                        out[3 * node + d] = true;
                    }
                }
            }
        }
    }
    out
}

/// Removes, until none is left, every bond at a node with exactly one bond
/// (dipole nodes excepted: they carry load). Returns how many were removed.
fn prune_dangling(lat: &Lattice, present: &mut [bool], dipoles: &[[usize; 2]]) -> usize {
    let n = lat.nodes();
    let mut keep_node = vec![false; n];
    for &[a, b] in dipoles {
        keep_node[a] = true;
        keep_node[b] = true;
    }
    let incident = |node: usize| -> [usize; 6] {
        let mut ids = [0usize; 6];
        for (d, id) in ids.iter_mut().enumerate() {
            *id = if d < 3 {
                3 * node + d
            } else {
                3 * lat.neighbour(node, d) + (d - 3)
            };
        }
        ids
    };
    let mut deg = vec![0u8; n];
    for node in 0..n {
        deg[node] = incident(node).iter().filter(|&&id| present[id]).count() as u8;
    }
    let mut stack: Vec<usize> = (0..n).filter(|&v| deg[v] == 1 && !keep_node[v]).collect();
    let mut removed = 0;
    while let Some(v) = stack.pop() {
        if deg[v] != 1 || keep_node[v] {
            continue;
        }
        let Some(id) = incident(v).into_iter().find(|&id| present[id]) else {
            continue;
        };
        present[id] = false;
        removed += 1;
        let (a, b) = lat.bond_nodes(id);
        let other = if a == v { b } else { a };
        deg[v] -= 1;
        deg[other] -= 1;
        if deg[other] == 1 && !keep_node[other] {
            stack.push(other);
        }
    }
    removed
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neighbours_are_unit_distance_and_consistent() {
        let lat = Lattice::new(6);
        for node in 0..lat.nodes() {
            for d in 0..6 {
                let nb = lat.neighbour(node, d);
                let v = lat.min_image(node, nb);
                let e = Lattice::direction(d);
                assert!((v[0] - e[0]).abs() < 1e-12 && (v[1] - e[1]).abs() < 1e-12);
                assert_eq!(lat.neighbour(nb, (d + 3) % 6), node);
            }
        }
    }

    #[test]
    fn full_lattice_counts() {
        let net = Network::from_present(Lattice::new(8), vec![true; 3 * 64]);
        assert_eq!(net.bonds.len(), 3 * 64);
        assert_eq!(net.triplets.len(), 3 * 64);
        assert!(net.degrees().iter().all(|&d| d == 6));
        assert_eq!(net.components().1, 1);
    }

    #[test]
    fn dilution_is_reproducible_and_near_p() {
        let spec = NetworkSpec {
            size: 64,
            p: 0.8,
            seed: 7,
            kappa_tilde: 1e-6,
            mu: 1.0,
            dilution: Dilution::Independent,
            protect_radius: 0.0,
            prune_dangling: false,
            removed_bonds: None,
        };
        let (a, _) = Network::build(&spec, &[]);
        let (b, _) = Network::build(&spec, &[]);
        assert_eq!(a.present, b.present);
        let frac = a.bonds.len() as f64 / (3.0 * 4096.0);
        // 12288 Bernoulli(0.8) draws: std 0.0036.
        assert!((frac - 0.8).abs() < 0.015, "fraction {frac}");
        let exact = NetworkSpec {
            dilution: Dilution::ExactCount,
            ..spec.clone()
        };
        let (c, _) = Network::build(&exact, &[]);
        assert_eq!(c.bonds.len(), 12288 - (0.2f64 * 12288.0).round() as usize);
    }

    #[test]
    fn pruning_leaves_no_dangling_bond_and_export_round_trips() {
        let spec = NetworkSpec {
            size: 32,
            p: 0.5,
            seed: 3,
            kappa_tilde: 0.0,
            mu: 1.0,
            dilution: Dilution::Independent,
            protect_radius: 1.0,
            prune_dangling: true,
            removed_bonds: None,
        };
        let dip = [[lat_idx(32, 10, 10), lat_idx(32, 14, 10)]];
        let (net, info) = Network::build(&spec, &dip);
        assert!(info.pruned_bonds > 0);
        let deg = net.degrees();
        for (v, &d) in deg.iter().enumerate() {
            assert!(d != 1 || v == dip[0][0] || v == dip[0][1]);
        }
        // Protected strip around the dipole is intact.
        let prot = protected_bonds(&net.lattice, &dip, 1.0);
        assert_eq!(prot.iter().filter(|p| **p).count(), info.protected_bonds);
        assert!(prot.iter().zip(&net.present).all(|(p, q)| !p || *q));
        let again = NetworkSpec {
            removed_bonds: Some(net.removed_bonds()),
            ..spec
        };
        let (net2, _) = Network::build(&again, &dip);
        assert_eq!(net.present, net2.present);
    }

    fn lat_idx(l: usize, i: usize, j: usize) -> usize {
        j * l + i
    }

    #[test]
    fn default_protection_is_a_triangulated_strip() {
        let lat = Lattice::new(16);
        let prot = protected_bonds(&lat, &[[lat.index(4, 8), lat.index(8, 8)]], 1.0);
        // 7 nodes on the row (the segment plus one cap node at each end, at
        // distance exactly 1), 6 on each neighbouring row: 6 + 5 + 5 row
        // bonds and 2 * 12 bonds between rows.
        assert_eq!(prot.iter().filter(|p| **p).count(), 16 + 24);
    }
}
