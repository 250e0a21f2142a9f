//! Nonlinear Gauss-Seidel on the nodes that buckle alone.
//!
//! A node whose bonds all lie on one line (the middle node of a straight
//! fibre segment between crosslinks, or a dangling end) is held sideways only
//! by bending and by its bonds' tension. Compressed, it buckles: its own 2x2
//! block of H gets a negative eigenvalue, and every minimum has that node
//! moved off its line (a principal block of a positive definite H is
//! positive definite). Newton meets such nodes as negative pivots of
//! `L|D|L^T`, one global factorisation per iteration while they leave their
//! saddles one or two at a time (L = 256 p = 0.8 kappa_tilde 1e-6, load step
//! 1: 31 iterations for some 36 members).
//! Here each such node is moved to the minimum of the objective over its own
//! position, the rest held: two unknowns, a few local Newton steps, exact
//! energy descent, no factorisation.
//! Measured (`fibernet solve`, iterations / factorisations before -> after):
//! L = 256 p = 0.8 kappa_tilde 1e-6 107 / 91 -> 78 / 61, L = 128 64 / 40 ->
//! 55 / 28, L = 64 46 / 26 -> 39 / 20; L = 64 p = 0.67 and 0.48 at 1e-6
//! 394 / 371 -> 354 / 334 and 357 / 359 -> 276 / 279, p = 0.6 77 / 74 ->
//! 80 / 81; p = 1 and kappa_tilde 1e-2 unchanged; the near-rigid grids
//! (L = 64, 32 scenes; L = 32, 24) 0.95x and 1.00x iterations, 0.93x and
//! 1.00x factorisations, none lost; 24 validation scenes (p = 0.6-0.8,
//! kappa_tilde 1e-6 and 1e-4) 0.94x and 0.88x.
//!
//! Nodes with bonds in two directions are left out: with tension `T` in
//! each, their block is `(mu - T) sum n n^T + 2 T I`, whose lowest
//! eigenvalue for the weakest case (two bonds 60 or 120 degrees apart, where
//! `n1 n1^T + n2 n2^T` has eigenvalues 1/2 and 3/2) is `mu/2 + 3T/2`:
//! definite unless strains reach -1/3, far beyond this model's. Dipole nodes too (they
//! are protected and well coordinated, and the collapse check watches them).

use crate::energy::{Model, NodeElements, NodeTerms};

/// A candidate is relaxed when its block's lowest eigenvalue is below
/// `-UNSTABLE * mu` (far above roundoff, far below any bending stiffness).
const UNSTABLE: f64 = 1e-9;
/// Sweeps over the candidates at most (one node's move can unsettle a
/// neighbour on the same fibre); a sweep that moves none ends it.
const SWEEPS: usize = 3;
/// Local Newton steps per node at most.
const LOCAL_STEPS: usize = 30;
/// The largest move of one local step, in `r0`: buckling from the line
/// starts along the unstable direction with this length, then backtracks.
const LOCAL_MOVE: f64 = 0.2;

/// The nodes that can buckle alone, with their elements.
pub struct Relax {
    nodes: Vec<usize>,
    elements: Vec<NodeElements>,
}

impl Relax {
    /// The candidates among the nodes with `free(node)`.
    pub fn new(model: &Model, free: impl Fn(usize) -> bool) -> Relax {
        // Each node's first bond direction, and whether all its bonds are
        // parallel to it.
        let mut first: Vec<Option<[f64; 2]>> = vec![None; model.nodes];
        let mut on_line = vec![true; model.nodes];
        for b in &model.bonds {
            for a in [b.i, b.j] {
                let e = *first[a].get_or_insert(b.e0);
                on_line[a] &= (b.e0[0] * e[1] - b.e0[1] * e[0]).abs() < 1e-9;
            }
        }
        for d in &model.dipoles {
            on_line[d.m] = false;
            on_line[d.n] = false;
        }
        let nodes: Vec<usize> = (0..model.nodes)
            .filter(|&a| free(a) && first[a].is_some() && on_line[a])
            .collect();
        let elements = model.node_elements(&nodes);
        Relax { nodes, elements }
    }

    /// Moves every candidate whose block is unstable at `u` to a local
    /// minimum over its own position (sweeping in node order, so the result
    /// is deterministic). Returns the number of node moves (a node may move
    /// in more than one sweep); the objective fell by the sum of their drops.
    pub fn sweep(&self, model: &Model, u: &mut [f64]) -> usize {
        let mut moved = 0;
        for _ in 0..SWEEPS {
            let mut this = 0;
            for (&a, el) in self.nodes.iter().zip(&self.elements) {
                let here = model.node_terms(el, a, u);
                if lowest(here.hessian).0 < -UNSTABLE * model.mu
                    && relax_node(model, el, a, here, u)
                {
                    this += 1;
                }
            }
            moved += this;
            if this == 0 {
                break;
            }
        }
        moved
    }
}

/// Minimises node `a`'s terms over its displacement by Newton steps along
/// the eigenvectors of its 2x2 block (a negative eigenvalue: a step of
/// `LOCAL_MOVE` downhill along it), each capped at `LOCAL_MOVE` and halved
/// until the energy falls. `here` is the node's terms at `u`. Returns
/// whether the node moved.
fn relax_node(
    model: &Model,
    el: &NodeElements,
    a: usize,
    mut here: NodeTerms,
    u: &mut [f64],
) -> bool {
    let mut moved = false;
    for _ in 0..LOCAL_STEPS {
        let (l1, v1) = lowest(here.hessian);
        let v2 = [-v1[1], v1[0]];
        let l2 = here.hessian[0][0] + here.hessian[1][1] - l1;
        let g1 = here.gradient[0] * v1[0] + here.gradient[1] * v1[1];
        let g2 = here.gradient[0] * v2[0] + here.gradient[1] * v2[1];
        let c1 = if l1 > 0.0 {
            -g1 / l1
        } else if g1 > 0.0 {
            -LOCAL_MOVE
        } else {
            LOCAL_MOVE
        };
        let c2 = if l2 > 0.0 { -g2 / l2 } else { 0.0 };
        let mut d = [c1 * v1[0] + c2 * v2[0], c1 * v1[1] + c2 * v2[1]];
        let len = d[0].hypot(d[1]);
        if !(len.is_finite() && len > 1e-12) {
            break;
        }
        if len > LOCAL_MOVE {
            d = [d[0] * LOCAL_MOVE / len, d[1] * LOCAL_MOVE / len];
        }
        let x0 = [u[2 * a], u[2 * a + 1]];
        let floor = here.energy - 1e-15 * here.energy.abs();
        let mut alpha = 1.0;
        // The accepted trial's terms are the next step's `here`.
        let mut fell = None;
        for _ in 0..30 {
            u[2 * a] = x0[0] + alpha * d[0];
            u[2 * a + 1] = x0[1] + alpha * d[1];
            let there = model.node_terms(el, a, u);
            if there.energy < floor {
                fell = Some(there);
                break;
            }
            alpha *= 0.5;
        }
        let Some(there) = fell else {
            u[2 * a] = x0[0];
            u[2 * a + 1] = x0[1];
            break;
        };
        here = there;
        moved = true;
        if alpha * len.min(LOCAL_MOVE) < 1e-10 {
            break;
        }
    }
    moved
}

/// The lowest eigenvalue of a symmetric 2x2 matrix and its unit eigenvector.
fn lowest(h: [[f64; 2]; 2]) -> (f64, [f64; 2]) {
    let (a, b, c) = (h[0][0], h[0][1], h[1][1]);
    let mean = 0.5 * (a + c);
    let r = (0.25 * (a - c) * (a - c) + b * b).sqrt();
    let l = mean - r;
    // (a - l) x + b y = 0, or the axis of the smaller diagonal entry.
    let v = if b != 0.0 {
        [b, l - a]
    } else if a <= c {
        [1.0, 0.0]
    } else {
        [0.0, 1.0]
    };
    let n = v[0].hypot(v[1]);
    (l, [v[0] / n, v[1] / n])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::energy::{BondEl, TripletEl};

    /// Three nodes on a line, the middle one free, its neighbours held
    /// `2 - squeeze` apart: a compressed fibre segment with bending `kappa`.
    fn segment(squeeze: f64, kappa: f64) -> (Model, Vec<f64>) {
        let e0 = [1.0, 0.0];
        let model = Model {
            nodes: 3,
            mu: 1.0,
            kappa,
            bonds: vec![BondEl { i: 0, j: 1, e0 }, BondEl { i: 1, j: 2, e0 }],
            triplets: vec![TripletEl {
                j: 0,
                i: 1,
                k: 2,
                e0: [-1.0, 0.0],
            }],
            dipoles: vec![],
        };
        let u = vec![0.5 * squeeze, 0.0, 0.0, 0.0, -0.5 * squeeze, 0.0];
        (model, u)
    }

    #[test]
    fn a_compressed_segment_buckles_to_its_exact_shape() {
        // Ends 2 - s apart: the bonds regain their rest length with the
        // middle node off the line by sqrt(1 - (1 - s/2)^2), less a little
        // for bending, which resists the kink.
        let s = 0.02;
        let (model, mut u) = segment(s, 1e-6);
        let relax = Relax::new(&model, |a| a == 1);
        assert_eq!(relax.nodes, vec![1]);
        // On the line the sideways force is zero (a saddle): the node
        // leaves along the unstable direction as `lowest` orients it.
        let e_before = model.energies(&u, 0.0).objective();
        assert_eq!(relax.sweep(&model, &mut u), 1);
        let e_after = model.energies(&u, 0.0).objective();
        assert!(e_after < 0.01 * e_before, "{e_before} -> {e_after}");
        let h_free = (1.0 - (1.0 - s / 2.0).powi(2)).sqrt();
        assert!(u[2].abs() < 1e-9, "stays centred: {}", u[2]);
        assert!(
            (u[3].abs() - h_free).abs() < 1e-3 * h_free,
            "off the line by {} against {h_free}",
            u[3]
        );
        // A local minimum: no force on the node, a definite block.
        let el = &model.node_elements(&[1])[0];
        let there = model.node_terms(el, 1, &u);
        assert!(there.gradient[0].hypot(there.gradient[1]) < 1e-12);
        assert!(lowest(there.hessian).0 > 0.0);
        // Nothing left to do, and the ends were never touched.
        assert_eq!(relax.sweep(&model, &mut u), 0);
        assert_eq!((u[0], u[1], u[4], u[5]), (0.5 * s, 0.0, -0.5 * s, 0.0));
    }

    #[test]
    fn a_stable_segment_is_left_alone() {
        // Stretched, or compressed less than bending resists (kappa 0.1:
        // sideways stiffness ~ 2 kappa x 4 against the bonds' -2 mu s/2):
        // the block is definite and nothing moves.
        for (s, kappa) in [(-0.02, 1e-6), (0.02, 0.1)] {
            let (model, mut u) = segment(s, kappa);
            let before = u.clone();
            let relax = Relax::new(&model, |a| a == 1);
            assert_eq!(relax.sweep(&model, &mut u), 0, "squeeze {s} kappa {kappa}");
            assert_eq!(u, before);
        }
    }

    #[test]
    fn only_nodes_with_collinear_bonds_are_candidates() {
        // The 8x8 full lattice has none; diluted, its candidates are exactly
        // the nodes whose remaining bonds are parallel.
        let lat = crate::lattice::Lattice::new(8);
        let full = crate::lattice::Network::from_present(lat, vec![true; 3 * 64]);
        let model = Model::new(&full, 1.0, 1e-6, vec![], |_| true);
        assert!(Relax::new(&model, |_| true).nodes.is_empty());
        // Keep only node 9's bonds along x (and everything away from it).
        let mut present = vec![true; 3 * 64];
        let mut dirs = Vec::new();
        for b in &full.bonds {
            if b.i == 9 || b.j == 9 {
                let e = crate::lattice::Lattice::direction(b.dir);
                if e[1].abs() > 1e-12 {
                    present[b.id] = false;
                } else {
                    dirs.push(e);
                }
            }
        }
        assert_eq!(dirs.len(), 2);
        let net = crate::lattice::Network::from_present(lat, present);
        let model = Model::new(&net, 1.0, 1e-6, vec![], |_| true);
        let relax = Relax::new(&model, |_| true);
        assert_eq!(relax.nodes, vec![9]);
        assert!(Relax::new(&model, |a| a != 9).nodes.is_empty());
    }

    #[test]
    fn lowest_eigenpair_of_a_symmetric_2x2() {
        for h in [
            [[2.0, 0.5], [0.5, -1.0]],
            [[1.0, 0.0], [0.0, 3.0]],
            [[3.0, 0.0], [0.0, 1.0]],
            [[1e-9, -2.0], [-2.0, 1e-9]],
        ] {
            let (l, v) = lowest(h);
            let hv = [
                h[0][0] * v[0] + h[0][1] * v[1],
                h[1][0] * v[0] + h[1][1] * v[1],
            ];
            assert!((hv[0] - l * v[0]).abs() < 1e-12 && (hv[1] - l * v[1]).abs() < 1e-12);
            let tr = h[0][0] + h[1][1];
            let det = h[0][0] * h[1][1] - h[0][1] * h[1][0];
            assert!(l <= 0.5 * tr && (l * l - tr * l + det).abs() < 1e-12);
        }
    }
}
