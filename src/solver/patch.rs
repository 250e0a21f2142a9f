//! Nonlinear elimination: the patch where Newton's model fails, solved
//! alone.
//!
//! Near rigidity at small bending, a load step's buckling leaves small
//! regions (a floppy linkage, a bent dangling chain) whose forces are far
//! from linear over the steps Newton takes. They limit the global step: the
//! line search damps it, or a full step lands where the residual did not
//! fall, and Newton walks on in steps of 1e-3 r0 while the residual wanders
//! (L = 64 p = 0.67 kappa_tilde 1e-6, load step 8: 116 iterations, each
//! with a fresh factorisation, the largest force within four nodes of one
//! spot for the last 70).
//! Here the objective is minimised over the nodes within [`RADIUS`] bonds
//! of the largest force, the rest held: Newton on that patch alone, with
//! its own small sparse factor, until its forces are well below those
//! outside ([`RATIO`]). The global iteration then meets a residual without
//! that spot's nonlinearity (nonlinear elimination, Lanzkron, Rose and
//! Wilkes 1996; Cai and Li 2011).
//! The patch is a [`Model`] of its own: the elements touching it, with the
//! nodes they reach outside it held. Its energy is the full objective's
//! up to a constant, so its line search is exact descent of the whole.

use crate::energy::{BondEl, Dipole, Model, TripletEl};
use crate::sparse::{Cholesky, Pattern};

/// Bonds from the largest force to the patch's edge, at most. Measured with
/// `fibernet solve` (L = 64, kappa_tilde 1e-6; iterations without
/// elimination -> radius 8 -> 12 -> 16, four patches per iteration):
/// p = 0.67 351 -> 149 -> 98 -> 86, p = 0.48 411 -> 111 -> 103 -> 106,
/// p = 0.6 92 -> 73 -> 58 -> 51; at 16 the patches' own cost outweighed
/// the iterations saved.
pub const RADIUS: usize = 12;
/// ...and at most this share of the free nodes (whole layers of bonds from
/// the centre are dropped until it is). Where a global factorisation is
/// cheap, a large patch costs more than the iterations it saves: at L = 32
/// radius 12 (40 % of the nodes) took p = 0.67 and 0.48 at kappa_tilde
/// 1e-6 from 221 and 428 iterations to 134 and 191, but from 672 and 475 ms
/// to 1537 and 894; radius 6 (12 %) 661 and 390 ms. At L = 64 radius 12 is
/// 11 % of the full lattice.
pub const SHARE: f64 = 0.125;
/// A patch is solved until its largest force is below this fraction of the
/// largest outside it (0.2 left p = 0.67 at 119 iterations, 0.05 at 98).
pub const RATIO: f64 = 0.05;
/// Newton steps per patch at most.
const LOCAL_STEPS: usize = 20;
/// Largest node move of one local step, in `r0`.
const LOCAL_MOVE: f64 = 0.1;
/// Relative pivot floor of the local `L|D|L^T` factor (as the global one).
const REG_REL: f64 = 1e-12;
/// Patches kept with their factors: the largest force often returns to a
/// spot it was at a few iterations before.
const CACHE: usize = 8;

/// What one elimination did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Eliminated {
    /// Local Newton steps taken (0: the patch was left as it was).
    pub steps: usize,
    /// Free nodes in the patch.
    pub nodes: usize,
}

/// The network's incidence, built once per solve, the patches kept, and
/// scratch.
pub struct Patches {
    /// Bond neighbours of each node (CSR).
    adj_ptr: Vec<u32>,
    adj: Vec<u32>,
    /// Elements touching each node (CSR): bond `e` as `e`, triplet `e` as
    /// `bonds + e`, dipole `e` as `bonds + triplets + e`.
    inc_ptr: Vec<u32>,
    inc: Vec<u32>,
    free: Vec<bool>,
    /// Bonds from a patch's centre to its edge, at most, and nodes in it
    /// at most.
    radius: usize,
    cap: usize,
    /// Scratch, `u32::MAX` between calls: bonds from the centre, and a
    /// node's index in the patch model being built.
    hops: Vec<u32>,
    local: Vec<u32>,
    /// Most recent last.
    cache: Vec<Local>,
}

/// A pass that calls its argument with every `(node, item)` pair.
type Pairs<'a> = dyn FnMut(&mut dyn FnMut(usize, u32)) + 'a;

/// One patch: its model, pattern and factor.
struct Local {
    center: usize,
    sub: Model,
    /// The full node each of `sub`'s nodes stands for; the first `free`
    /// move, the others are held.
    nodes: Vec<usize>,
    free: usize,
    pattern: Pattern,
    chol: Cholesky,
}

impl Patches {
    /// The incidence of `model`, for patches of at most `radius` bonds and
    /// `cap` nodes; `free(node)` says which nodes may move.
    pub fn new(model: &Model, radius: usize, cap: usize, free: impl Fn(usize) -> bool) -> Patches {
        let n = model.nodes;
        // A CSR from a pass that calls `f(node, item)` for every pair (made
        // twice: to count, then to fill).
        let csr = |pairs: &mut Pairs| {
            let mut ptr = vec![0u32; n + 1];
            pairs(&mut |a, _| ptr[a + 1] += 1);
            for a in 0..n {
                ptr[a + 1] += ptr[a];
            }
            let mut fill = ptr.clone();
            let mut out = vec![0u32; ptr[n] as usize];
            pairs(&mut |a, x| {
                out[fill[a] as usize] = x;
                fill[a] += 1;
            });
            (ptr, out)
        };
        let (adj_ptr, adj) = csr(&mut |f| {
            for b in &model.bonds {
                f(b.i, b.j as u32);
                f(b.j, b.i as u32);
            }
        });
        let nb = model.bonds.len();
        let nt = model.triplets.len();
        let (inc_ptr, inc) = csr(&mut |f| {
            for (e, b) in model.bonds.iter().enumerate() {
                f(b.i, e as u32);
                f(b.j, e as u32);
            }
            for (e, t) in model.triplets.iter().enumerate() {
                for a in [t.j, t.i, t.k] {
                    f(a, (nb + e) as u32);
                }
            }
            for (e, d) in model.dipoles.iter().enumerate() {
                f(d.m, (nb + nt + e) as u32);
                f(d.n, (nb + nt + e) as u32);
            }
        });
        Patches {
            adj_ptr,
            adj,
            inc_ptr,
            inc,
            free: (0..n).map(free).collect(),
            radius,
            cap,
            hops: vec![u32::MAX; n],
            local: vec![u32::MAX; n],
            cache: Vec::new(),
        }
    }

    /// Minimises the objective over the free nodes within `radius` bonds of
    /// `center`, the rest held, until the patch's largest force is below
    /// [`RATIO`] times the largest elsewhere (from `g`, the gradient at
    /// `u`) or half of `tol`. Every accepted local step lowers the
    /// objective; `u` changes only on the patch.
    pub fn eliminate(
        &mut self,
        model: &Model,
        u: &mut [f64],
        t: f64,
        center: usize,
        g: &[f64],
        tol: f64,
    ) -> Eliminated {
        let (patch, outside) = self.reach(center, g);
        let none = Eliminated {
            steps: 0,
            nodes: patch.len(),
        };
        if patch.is_empty() {
            return none;
        }
        let k = match self.cache.iter().position(|l| l.center == center) {
            Some(k) => {
                // Least recently used last out.
                let hit = self.cache.remove(k);
                self.cache.push(hit);
                self.cache.len() - 1
            }
            None => {
                let (sub, nodes) = self.restrict(model, &patch);
                let n = 2 * patch.len();
                let dof: Vec<u32> = (0..2 * nodes.len())
                    .map(|k| if k < n { k as u32 } else { u32::MAX })
                    .collect();
                let pattern = Pattern::new(&sub, &dof, n);
                let Ok(chol) = Cholesky::unshared_amd(&pattern) else {
                    return none;
                };
                if self.cache.len() == CACHE {
                    self.cache.remove(0);
                }
                self.cache.push(Local {
                    center,
                    sub,
                    nodes,
                    free: patch.len(),
                    pattern,
                    chol,
                });
                self.cache.len() - 1
            }
        };
        let steps = self.cache[k].solve(u, t, (RATIO * outside).max(0.5 * tol));
        Eliminated { steps, ..none }
    }

    /// The free nodes within `radius` bonds of `center` (breadth-first,
    /// through held nodes too; fewer bonds if that reaches more than `cap`
    /// nodes), and the largest force of `g` on the free nodes beyond.
    fn reach(&mut self, center: usize, g: &[f64]) -> (Vec<usize>, f64) {
        let mut reached = vec![center];
        self.hops[center] = 0;
        let mut layer = 0..1;
        for h in 1..=self.radius as u32 {
            let start = reached.len();
            for k in layer {
                let a = reached[k];
                for &b in &self.adj[self.adj_ptr[a] as usize..self.adj_ptr[a + 1] as usize] {
                    let b = b as usize;
                    if self.hops[b] == u32::MAX {
                        self.hops[b] = h;
                        reached.push(b);
                    }
                }
            }
            if reached.len() > self.cap {
                for &a in &reached[start..] {
                    self.hops[a] = u32::MAX;
                }
                reached.truncate(start);
                break;
            }
            if reached.len() == start {
                break;
            }
            layer = start..reached.len();
        }
        // Squared norms, one root: `hypot` per node was ~1 % of a near-rigid
        // solve (this scans the whole network for every patch).
        let mut outside: f64 = 0.0;
        for (a, c) in g.chunks_exact(2).enumerate() {
            if self.free[a] && self.hops[a] == u32::MAX {
                outside = outside.max(c[0] * c[0] + c[1] * c[1]);
            }
        }
        let outside = outside.sqrt();
        for &a in &reached {
            self.hops[a] = u32::MAX;
        }
        let patch = reached.into_iter().filter(|&a| self.free[a]).collect();
        (patch, outside)
    }

    /// The model of the elements touching `patch`, its nodes renumbered:
    /// the patch first (in order), then the held nodes those elements
    /// reach. Returns it with the node each of its nodes stands for.
    fn restrict(&mut self, model: &Model, patch: &[usize]) -> (Model, Vec<usize>) {
        let nb = model.bonds.len();
        let nt = model.triplets.len();
        let mut nodes: Vec<usize> = patch.to_vec();
        for (k, &a) in patch.iter().enumerate() {
            self.local[a] = k as u32;
        }
        let mut elements: Vec<u32> = Vec::new();
        for &a in patch {
            elements.extend_from_slice(
                &self.inc[self.inc_ptr[a] as usize..self.inc_ptr[a + 1] as usize],
            );
        }
        // In the full model's order: the sums run in a fixed order.
        elements.sort_unstable();
        elements.dedup();
        let local = &mut self.local;
        let mut id = |a: usize| {
            if local[a] == u32::MAX {
                local[a] = nodes.len() as u32;
                nodes.push(a);
            }
            local[a] as usize
        };
        let (mut bonds, mut triplets, mut dipoles) = (Vec::new(), Vec::new(), Vec::new());
        for &e in &elements {
            let e = e as usize;
            if e < nb {
                let b = model.bonds[e];
                bonds.push(BondEl {
                    i: id(b.i),
                    j: id(b.j),
                    ..b
                });
            } else if e < nb + nt {
                let t = model.triplets[e - nb];
                triplets.push(TripletEl {
                    j: id(t.j),
                    i: id(t.i),
                    k: id(t.k),
                    ..t
                });
            } else {
                let d = model.dipoles[e - nb - nt];
                dipoles.push(Dipole {
                    m: id(d.m),
                    n: id(d.n),
                    ..d
                });
            }
        }
        for &a in &nodes {
            self.local[a] = u32::MAX;
        }
        let sub = Model {
            nodes: nodes.len(),
            mu: model.mu,
            kappa: model.kappa,
            bonds,
            triplets,
            dipoles,
        };
        (sub, nodes)
    }
}

impl Local {
    /// Newton on the patch's free nodes, the others held, until their
    /// largest force is at most `target` (or no step descends). Steps
    /// descend along negative curvature through `L|D|L^T`, as the global
    /// ones. Returns the steps taken; `u` holds the result.
    fn solve(&mut self, u: &mut [f64], t: f64, target: f64) -> usize {
        let n = 2 * self.free;
        let sub = &self.sub;
        let mut x: Vec<f64> = self
            .nodes
            .iter()
            .flat_map(|&a| [u[2 * a], u[2 * a + 1]])
            .collect();
        let mut values = vec![0.0; self.pattern.nnz()];
        let mut g = vec![0.0; x.len()];
        let mut d = vec![0.0; n];
        let mut trial = x.clone();
        let mut steps = 0;
        // The objective at `x`: the accepted trial's, after the first step.
        let mut f0 = sub.energies(&x, t).objective();
        for _ in 0..LOCAL_STEPS {
            sub.gradient(&x, t, &mut g);
            let worst = g[..n]
                .chunks_exact(2)
                .fold(0.0f64, |m, c| m.max(c[0] * c[0] + c[1] * c[1]))
                .sqrt();
            if worst.is_nan() || worst <= target {
                break;
            }
            self.pattern.assemble(sub, &x, t, &mut values);
            let floor = REG_REL * self.pattern.max_diag(&values).max(1e-300);
            let factored = (sub.kappa > 0.0
                && self
                    .chol
                    .factor_abs(&self.pattern, &values, floor)
                    .is_some())
                || self
                    .chol
                    .factor(&self.pattern, &values, Some(floor))
                    .is_some();
            if !factored {
                break;
            }
            for (dk, gk) in d.iter_mut().zip(&g) {
                *dk = -gk;
            }
            self.chol.solve(&mut d);
            let big = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if !big.is_finite() {
                break;
            }
            if big > LOCAL_MOVE {
                d.iter_mut().for_each(|v| *v *= LOCAL_MOVE / big);
            }
            let gd: f64 = g[..n].iter().zip(&d).map(|(a, b)| a * b).sum();
            if gd >= 0.0 {
                break;
            }
            // The patch's objective is a sum over its few elements: its
            // roundoff is that of f0, not of the whole network's.
            let noise = 1e-14 * f0.abs();
            let mut alpha = 1.0;
            let mut accepted = None;
            for _ in 0..30 {
                for k in 0..n {
                    trial[k] = x[k] + alpha * d[k];
                }
                accepted = super::admissible(sub, &trial, t)
                    .map(|e| e.objective())
                    .filter(|&f| f <= f0 + 1e-4 * alpha * gd + noise);
                if accepted.is_some() {
                    break;
                }
                alpha *= 0.5;
            }
            let Some(f) = accepted else {
                break;
            };
            f0 = f;
            x[..n].copy_from_slice(&trial[..n]);
            steps += 1;
        }
        for (k, &a) in self.nodes[..self.free].iter().enumerate() {
            u[2 * a] = x[2 * k];
            u[2 * a + 1] = x[2 * k + 1];
        }
        steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::{Lattice, Network};
    use rand_chacha::ChaCha8Rng;
    use rand_core::{RngCore, SeedableRng};

    const L: usize = 12;

    /// An L = 12 lattice with every seventh bond cut, bending 1e-3, a
    /// contractile dipole on row 6 at load 1, and a seeded random
    /// displacement of size `amp` (off equilibrium everywhere).
    fn scene(amp: f64) -> (Model, Vec<f64>) {
        let lat = Lattice::new(L);
        let present = (0..lat.lattice_bonds()).map(|b| b % 7 != 3).collect();
        let net = Network::from_present(lat, present);
        let dipole = Dipole::new(&lat, 6 * L + 4, 6 * L + 8, 0.4, 1.0);
        let model = Model::new(&net, 1.0, 1e-3, vec![dipole], |_| true);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut uniform = || (rng.next_u64() >> 11) as f64 * 2f64.powi(-53) - 0.5;
        let u = (0..2 * model.nodes).map(|_| amp * uniform()).collect();
        (model, u)
    }

    fn force(g: &[f64], a: usize) -> f64 {
        g[2 * a].hypot(g[2 * a + 1])
    }

    #[test]
    fn a_patch_model_is_the_objective_over_the_patch() {
        let (model, u) = scene(0.05);
        // Node 0 held (a pinned node): never in a patch, even when reached.
        let mut patches = Patches::new(&model, 2, usize::MAX, |a| a != 0);
        let mut g = vec![0.0; 2 * model.nodes];
        model.gradient(&u, 1.0, &mut g);
        for center in [6 * L + 4, 1, 3 * L + 10] {
            let (patch, outside) = patches.reach(center, &g);
            assert!(patch.contains(&center) && !patch.contains(&0));
            // Within two bonds of the centre: at most the 19 nodes of a
            // full lattice's second shell.
            assert!(patch.len() > 4 && patch.len() <= 19, "{}", patch.len());
            let beyond = (1..model.nodes).filter(|a| !patch.contains(a));
            let want = beyond.map(|a| force(&g, a)).fold(0.0, f64::max);
            assert_eq!(outside, want);
            let (sub, nodes) = patches.restrict(&model, &patch);
            assert_eq!(&nodes[..patch.len()], &patch[..]);
            assert_eq!(sub.dipoles.len(), usize::from(center == 6 * L + 4));
            // The patch's forces are the full model's.
            let x: Vec<f64> = nodes
                .iter()
                .flat_map(|&a| [u[2 * a], u[2 * a + 1]])
                .collect();
            let mut gs = vec![0.0; x.len()];
            sub.gradient(&x, 1.0, &mut gs);
            for (k, &a) in patch.iter().enumerate() {
                for c in 0..2 {
                    let (mine, full) = (gs[2 * k + c], g[2 * a + c]);
                    assert!((mine - full).abs() <= 1e-14, "node {a}: {mine} vs {full}");
                }
            }
            // Moving the patch changes both objectives alike; elements
            // beyond it do not count.
            let mut rng = ChaCha8Rng::seed_from_u64(center as u64);
            let (mut u2, mut x2) = (u.clone(), x.clone());
            for (k, &a) in patch.iter().enumerate() {
                for c in 0..2 {
                    let d = 0.02 * ((rng.next_u64() >> 11) as f64 * 2f64.powi(-53) - 0.5);
                    u2[2 * a + c] += d;
                    x2[2 * k + c] += d;
                }
            }
            let full = model.energies(&u2, 1.0).objective() - model.energies(&u, 1.0).objective();
            let mine = sub.energies(&x2, 1.0).objective() - sub.energies(&x, 1.0).objective();
            assert!(full.abs() > 1e-6);
            assert!((full - mine).abs() <= 1e-9 * full.abs(), "{full} vs {mine}");
            assert!(sub.energies(&x, 1.0).objective() < model.energies(&u, 1.0).objective());
        }
    }

    #[test]
    fn a_patch_is_whole_layers_within_its_caps() {
        let (model, _) = scene(0.0);
        let g = vec![0.0; 2 * model.nodes];
        let center = 6 * L + 4;
        let layers = |radius, cap| {
            let mut patches = Patches::new(&model, radius, cap, |_| true);
            patches.reach(center, &g).0
        };
        let all: Vec<Vec<usize>> = (0..=6).map(|r| layers(r, usize::MAX)).collect();
        assert_eq!(all[0], vec![center]);
        for r in 1..=6 {
            assert!(all[r].len() > all[r - 1].len() && all[r].starts_with(&all[r - 1]));
        }
        // A cap between two layers' sizes keeps the smaller whole.
        for r in 1..=5 {
            let cap = (all[r].len() + all[r + 1].len()) / 2;
            assert_eq!(layers(12, cap), all[r]);
        }
        assert_eq!(layers(12, all[3].len()), all[3]);
    }

    #[test]
    fn elimination_descends_and_moves_only_the_patch() {
        let (model, mut u) = scene(0.02);
        let mut patches = Patches::new(&model, 3, usize::MAX, |a| a != 0);
        let mut g = vec![0.0; 2 * model.nodes];
        model.gradient(&u, 1.0, &mut g);
        let center = crate::solver::worst_node(&g);
        let (patch, outside) = patches.reach(center, &g);
        let before = u.clone();
        let f0 = model.energies(&u, 1.0).objective();
        let done = patches.eliminate(&model, &mut u, 1.0, center, &g, 1e-10);
        assert_eq!(done.nodes, patch.len());
        assert!(done.steps > 0);
        assert!(model.energies(&u, 1.0).objective() < f0);
        for a in 0..model.nodes {
            if !patch.contains(&a) {
                assert_eq!((u[2 * a], u[2 * a + 1]), (before[2 * a], before[2 * a + 1]));
            }
        }
        // Solved to the target: its forces well below those it started
        // among (the forces outside are those at the start).
        model.gradient(&u, 1.0, &mut g);
        let worst = patch.iter().map(|&a| force(&g, a)).fold(0.0, f64::max);
        assert!(worst <= RATIO * outside, "{worst} against {outside}");
        // Asked again about the same spot, the patch is the kept one.
        patches.eliminate(&model, &mut u, 1.0, center, &g, 1e-10);
        assert_eq!(patches.cache.len(), 1);
    }
}
