//! The load path: which nodes of the loaded components can carry force.
//!
//! A part of the network joined to the rest at a single node, with no
//! bending triplet across that node, is a free body pinned there: moved
//! rigidly with its hinge it is at rest (zero energy, zero force on the
//! hinge), so it is at rest at *every* equilibrium and the rest's
//! equilibrium does not depend on it. Solving it anyway only adds zero
//! modes — its rotation about the hinge — that make the Hessian singular
//! and Newton crawl (a triangle hanging from one node stalled
//! L = 64 p = 0.44). Such parts are found as the blocks (biconnected
//! components) of the element graph — bonds, triplets (their two arm nodes
//! joined: a straight fibre through a node transmits a moment), dipoles —
//! that lie off every path between the dipoles' blocks.

use crate::energy::Model;

/// What [`load_path`] found.
pub struct LoadPath {
    /// The node is on the load path (solved).
    pub kept: Vec<bool>,
    /// For a node hinged off the load path: the load-path node it follows
    /// rigidly; `u32::MAX` otherwise.
    pub follows: Vec<u32>,
    /// Nodes hinged off (`follows` set).
    pub hinged: usize,
}

/// The load path of `model` (whose elements are those of the loaded
/// components).
pub fn load_path(model: &Model) -> LoadPath {
    let n = model.nodes;
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    let mut link = |a: usize, b: usize| {
        if a != b {
            adj[a].push(b as u32);
            adj[b].push(a as u32);
        }
    };
    for b in &model.bonds {
        link(b.i, b.j);
    }
    for t in &model.triplets {
        link(t.i, t.j);
        link(t.i, t.k);
        link(t.j, t.k);
    }
    for d in &model.dipoles {
        link(d.m, d.n);
    }
    for a in &mut adj {
        a.sort_unstable();
        a.dedup();
    }
    let blocks = blocks(&adj);
    // Block-cut tree: tree nodes 0..nb are blocks, nb + v the cut vertex v.
    let nb = blocks.len();
    let mut of_node: Vec<Vec<u32>> = vec![Vec::new(); n];
    for (b, nodes) in blocks.iter().enumerate() {
        for &v in nodes {
            of_node[v as usize].push(b as u32);
        }
    }
    let mut tree: Vec<Vec<usize>> = vec![Vec::new(); nb + n];
    for (v, bs) in of_node.iter().enumerate() {
        if bs.len() > 1 {
            for &b in bs {
                tree[b as usize].push(nb + v);
                tree[nb + v].push(b as usize);
            }
        }
    }
    // Terminals: each dipole's block (the one holding both its nodes).
    let mut terminal = vec![false; nb + n];
    for d in &model.dipoles {
        if let Some(&b) = of_node[d.m].iter().find(|b| of_node[d.n].contains(b)) {
            terminal[b as usize] = true;
        }
    }
    // The Steiner subtree of the terminals: strip non-terminal leaves.
    let mut degree: Vec<usize> = tree.iter().map(Vec::len).collect();
    let mut alive = vec![true; nb + n];
    for (x, nodes) in tree.iter().enumerate() {
        if nodes.is_empty() && !terminal[x] {
            alive[x] = false;
        }
    }
    let mut leaves: Vec<usize> = (0..nb + n)
        .filter(|&x| degree[x] == 1 && !terminal[x])
        .collect();
    while let Some(x) = leaves.pop() {
        alive[x] = false;
        for &y in &tree[x] {
            if alive[y] {
                degree[y] -= 1;
                if degree[y] == 1 && !terminal[y] {
                    leaves.push(y);
                }
            }
        }
    }
    let mut kept = vec![false; n];
    for (b, nodes) in blocks.iter().enumerate() {
        if alive[b] {
            for &v in nodes {
                kept[v as usize] = true;
            }
        }
    }
    // Each hinged-off branch meets the load path at exactly one node (the
    // block-cut tree is a tree): spread that node outwards.
    let mut follows = vec![u32::MAX; n];
    let mut queue: Vec<usize> = (0..n).filter(|&v| kept[v]).collect();
    let mut hinged = 0;
    let mut head = 0;
    while head < queue.len() {
        let v = queue[head];
        head += 1;
        let root = if kept[v] { v as u32 } else { follows[v] };
        for &w in &adj[v] {
            let w = w as usize;
            if !kept[w] && follows[w] == u32::MAX {
                follows[w] = root;
                hinged += 1;
                queue.push(w);
            }
        }
    }
    LoadPath {
        kept,
        follows,
        hinged,
    }
}

/// A linkage on the load path: two or more nodes in a row, each with two
/// bonds that are not straight and in no bending triplet or dipole, between
/// two other nodes (its anchors). So at any equilibrium each node's two bond
/// tensions,
/// which must balance, vanish: the linkage carries no force, and with `k`
/// nodes on `k + 1` bars it is a mechanism of `k - 1` degrees of freedom
/// (zero modes of H, at every state). Solving it anyway only adds those
/// zero modes, which make its nodes' path through the load steps arbitrary
/// (a factor's tiny pivot sets it), and that defeats the predictor's
/// extrapolation and the reuse of stale factors (L = 64 p = 0.6
/// kappa_tilde 1e-2: 13 factorisations with its ten linkage nodes, 5
/// without).
/// Like a hinged part it is left out of the solve and placed afterwards
/// ([`Linkage::place`]), at bars of rest length: which holds wherever its
/// anchors stay closer than its length (else the scene is solved with it).
#[derive(Debug, Clone, PartialEq)]
pub struct Linkage {
    /// Anchor, the linkage's nodes in order, anchor.
    pub path: Vec<u32>,
    /// Reference vector of bar `i`, `path[i] -> path[i + 1]`.
    pub e0: Vec<[f64; 2]>,
}

/// The linkages of `model` among the nodes `kept` (every bond of `model`
/// between two of them), none sharing a node but anchors.
pub fn linkages(model: &Model, kept: &[bool]) -> Vec<Linkage> {
    let n = model.nodes;
    let mut degree = vec![0u32; n];
    for b in &model.bonds {
        degree[b.i] += 1;
        degree[b.j] += 1;
    }
    let mut held = vec![false; n];
    for t in &model.triplets {
        for v in [t.i, t.j, t.k] {
            held[v] = true;
        }
    }
    for d in &model.dipoles {
        held[d.m] = true;
        held[d.n] = true;
    }
    let pin = |v: usize| kept[v] && degree[v] == 2 && !held[v];
    // Each such node's two neighbours, with the bar's reference vector
    // pointing away from it.
    let mut nb: Vec<Vec<(u32, [f64; 2])>> = vec![Vec::new(); n];
    for b in &model.bonds {
        if pin(b.i) {
            nb[b.i].push((b.j as u32, b.e0));
        }
        if pin(b.j) {
            nb[b.j].push((b.i as u32, [-b.e0[0], -b.e0[1]]));
        }
    }
    // Without bending (kappa = 0, no triplets) a node's two bonds may be
    // straight: such a node can carry tension (a string), so it ends a run.
    let bent = |ends: &[(u32, [f64; 2])]| {
        let [(_, a), (_, b)] = [ends[0], ends[1]];
        (a[0] * b[1] - a[1] * b[0]).abs() > 1e-9 * a[0].hypot(a[1]) * b[0].hypot(b[1])
    };
    for ends in &mut nb {
        if ends.len() != 2 || !bent(ends) {
            ends.clear();
        }
    }
    let pin = |v: usize| pin(v) && nb[v].len() == 2;
    // From `start` through `first`: the pin nodes in order, and the node
    // that ends the run (`start` itself on a ring).
    let walk = |start: usize, first: usize| {
        let (mut run, mut prev, mut cur) = (Vec::new(), start, first);
        while pin(cur) && cur != start {
            run.push(cur as u32);
            let next = nb[cur]
                .iter()
                .map(|&(w, _)| w as usize)
                .find(|&w| w != prev);
            let Some(next) = next else { break };
            (prev, cur) = (cur, next);
        }
        (run, cur)
    };
    let mut seen = vec![false; n];
    let mut out = Vec::new();
    for v in 0..n {
        if !pin(v) || seen[v] {
            continue;
        }
        let (left, a) = walk(v, nb[v][0].0 as usize);
        let (right, b) = walk(v, nb[v][1].0 as usize);
        let mut path: Vec<u32> = vec![a as u32];
        path.extend(left.iter().rev());
        path.push(v as u32);
        path.extend(&right);
        path.push(b as u32);
        for &w in &path[1..path.len() - 1] {
            seen[w as usize] = true;
        }
        // A ring, or a loop back to one anchor (off the load path, so not
        // here), or a lone pin node (two bars from fixed ends: rigid).
        if a == v || a == b || path.len() < 4 {
            continue;
        }
        let bar = |p: u32, q: u32| -> [f64; 2] {
            let from = |x: u32, y: u32| {
                nb[x as usize]
                    .iter()
                    .find(|&&(w, _)| w == y)
                    .map(|&(_, e)| e)
            };
            from(p, q)
                .or_else(|| from(q, p).map(|e| [-e[0], -e[1]]))
                .expect("consecutive nodes of a linkage share a bond")
        };
        let e0 = path.windows(2).map(|w| bar(w[0], w[1])).collect();
        out.push(Linkage { path, e0 });
    }
    out
}

impl Linkage {
    /// The linkage's nodes (its path without the anchors).
    pub fn nodes(&self) -> &[u32] {
        &self.path[1..self.path.len() - 1]
    }

    /// Places the linkage's nodes in `u` (full displacement) with every bar
    /// at its rest length, given its anchors' displacements: Gauss-Newton
    /// steps of least norm from the anchors' displacements interpolated
    /// along the path, so the placement is the same function of the anchors
    /// at every load step. With `linear`, the bars' linearised elongations
    /// are made zero instead (the linear response; one step). False if the
    /// bars cannot all reach their rest length (the anchors drew it taut).
    pub fn place(&self, u: &mut [f64], linear: bool) -> bool {
        let (a, b) = (
            self.path[0] as usize,
            *self.path.last().expect("anchors") as usize,
        );
        let k = self.path.len() - 2;
        let m = k + 1;
        for (j, &w) in self.nodes().iter().enumerate() {
            let s = (j + 1) as f64 / m as f64;
            for c in 0..2 {
                u[2 * w as usize + c] = u[2 * a + c] + s * (u[2 * b + c] - u[2 * a + c]);
            }
        }
        let at = |u: &[f64], i: usize| {
            [
                u[2 * self.path[i] as usize],
                u[2 * self.path[i] as usize + 1],
            ]
        };
        let (mut r, mut jv) = (vec![0.0; m], vec![[0.0; 2]; m]);
        // J J^T is tridiagonal: its diagonal and the entries beside it.
        let (mut diag, mut off) = (vec![0.0; m], vec![0.0; m]);
        for _ in 0..50 {
            // Bar i's residual (zero at rest length) and its gradient with
            // respect to its far node (minus that for its near one).
            let mut worst: f64 = 0.0;
            for i in 0..m {
                let (p, q, e) = (at(u, i), at(u, i + 1), self.e0[i]);
                let len0 = e[0].hypot(e[1]);
                let v = [e[0] + q[0] - p[0], e[1] + q[1] - p[1]];
                let d = [q[0] - p[0], q[1] - p[1]];
                (r[i], jv[i]) = if linear {
                    (
                        (e[0] * d[0] + e[1] * d[1]) / len0,
                        [e[0] / len0, e[1] / len0],
                    )
                } else {
                    // (|v|^2 - |e|^2) / 2|e| without cancellation.
                    let r = (2.0 * (e[0] * d[0] + e[1] * d[1]) + d[0] * d[0] + d[1] * d[1])
                        / (2.0 * len0);
                    (r, [v[0] / len0, v[1] / len0])
                };
                worst = worst.max(r[i].abs());
            }
            if worst <= 1e-14 {
                return true;
            }
            // J J^T over the linkage's own nodes (the anchors are held): bar
            // i moves node i (its near end) and i + 1 (its far end).
            for i in 0..m {
                let own = (i > 0) as u32 + (i + 1 < m) as u32;
                diag[i] = own as f64 * (jv[i][0] * jv[i][0] + jv[i][1] * jv[i][1]);
                if i + 1 < m {
                    off[i] = -(jv[i][0] * jv[i + 1][0] + jv[i][1] * jv[i + 1][1]);
                }
            }
            // Tridiagonal solve of G y = r (G positive definite while no two
            // neighbouring bars are parallel).
            let mut y = r.clone();
            for i in 1..m {
                if !(diag[i - 1] > 1e-300) {
                    return false;
                }
                let f = off[i - 1] / diag[i - 1];
                diag[i] -= f * off[i - 1];
                y[i] -= f * y[i - 1];
            }
            if !(diag[m - 1] > 1e-300) {
                return false;
            }
            for i in (0..m).rev() {
                let beside = if i + 1 < m { off[i] * y[i + 1] } else { 0.0 };
                y[i] = (y[i] - beside) / diag[i];
            }
            if !y.iter().all(|x| x.is_finite()) {
                return false;
            }
            // du = -J^T y: node j (1..=k) is bar j-1's far end, bar j's near.
            for j in 1..=k {
                let w = self.path[j] as usize;
                for c in 0..2 {
                    u[2 * w + c] -= jv[j - 1][c] * y[j - 1] - jv[j][c] * y[j];
                }
            }
        }
        false
    }
}

/// Biconnected components (node lists) of the graph `adj`, by Tarjan's
/// algorithm, iteratively (L = 256 is 65 536 nodes: no recursion).
fn blocks(adj: &[Vec<u32>]) -> Vec<Vec<u32>> {
    let n = adj.len();
    const NONE: u32 = u32::MAX;
    let mut disc = vec![NONE; n];
    let mut low = vec![0u32; n];
    let mut time = 0u32;
    let mut edges: Vec<(u32, u32)> = Vec::new();
    let mut out = Vec::new();
    let mut stack: Vec<(u32, u32, usize)> = Vec::new();
    let mut mark = vec![false; n];
    for root in 0..n {
        if disc[root] != NONE || adj[root].is_empty() {
            continue;
        }
        disc[root] = time;
        low[root] = time;
        time += 1;
        stack.push((root as u32, NONE, 0));
        while let Some(top) = stack.last_mut() {
            let (v, parent, i) = (top.0 as usize, top.1, top.2);
            if i < adj[v].len() {
                top.2 += 1;
                let w = adj[v][i];
                if w == parent {
                    continue;
                }
                let wu = w as usize;
                if disc[wu] == NONE {
                    disc[wu] = time;
                    low[wu] = time;
                    time += 1;
                    edges.push((v as u32, w));
                    stack.push((w, v as u32, 0));
                } else if disc[wu] < disc[v] {
                    low[v] = low[v].min(disc[wu]);
                    edges.push((v as u32, w));
                }
                continue;
            }
            stack.pop();
            let Some(&(u, _, _)) = stack.last() else {
                continue;
            };
            let u = u as usize;
            low[u] = low[u].min(low[v]);
            if low[v] >= disc[u] {
                // u separates v's subtree: its edges form one block.
                let mut block = Vec::new();
                while let Some((a, b)) = edges.pop() {
                    for x in [a, b] {
                        if !mark[x as usize] {
                            mark[x as usize] = true;
                            block.push(x);
                        }
                    }
                    if (a as usize, b as usize) == (u, v) {
                        break;
                    }
                }
                for &x in &block {
                    mark[x as usize] = false;
                }
                out.push(block);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(n: usize, e: &[(u32, u32)]) -> Vec<Vec<u32>> {
        let mut adj = vec![Vec::new(); n];
        for &(a, b) in e {
            adj[a as usize].push(b);
            adj[b as usize].push(a);
        }
        adj
    }

    fn sorted(mut b: Vec<Vec<u32>>) -> Vec<Vec<u32>> {
        for x in &mut b {
            x.sort_unstable();
        }
        b.sort();
        b
    }

    /// A base 0-4-3 (a straight fibre: one triplet at 4), a linkage 0-1-2-3
    /// of unit bars above it, and a lone two-bond node 5 below (a triangle
    /// with 0 and 4: rigid).
    fn linkage_model(arm_triplet: bool) -> Model {
        linkage_model_at(arm_triplet, 3f64.sqrt() / 2.0)
    }

    /// [`linkage_model`] with nodes 1 and 2 at height `h` (0: in line with
    /// the anchors, a straight string).
    fn linkage_model_at(arm_triplet: bool, h: f64) -> Model {
        let (x1, x2) = if h == 0.0 {
            (2.0 / 3.0, 4.0 / 3.0)
        } else {
            (0.5, 1.5)
        };
        let down = 3f64.sqrt() / 2.0;
        let pos = [
            [0.0, 0.0],
            [x1, h],
            [x2, h],
            [2.0, 0.0],
            [1.0, 0.0],
            [0.5, -down],
        ];
        let bond = |i: usize, j: usize| crate::energy::BondEl {
            i,
            j,
            e0: [pos[j][0] - pos[i][0], pos[j][1] - pos[i][1]],
        };
        let tri = |j: usize, i: usize, k: usize| crate::energy::TripletEl {
            j,
            i,
            k,
            e0: [pos[j][0] - pos[i][0], pos[j][1] - pos[i][1]],
        };
        let mut triplets = vec![tri(0, 4, 3)];
        if arm_triplet {
            // A fibre straight through 0 into the first bar: it holds it.
            triplets.push(tri(1, 0, 5));
        }
        Model {
            nodes: 6,
            mu: 1.0,
            kappa: 1e-2,
            bonds: vec![
                bond(0, 4),
                bond(4, 3),
                bond(0, 1),
                bond(1, 2),
                bond(2, 3),
                bond(5, 0),
                bond(5, 4),
            ],
            triplets,
            dipoles: Vec::new(),
        }
    }

    #[test]
    fn a_linkage_is_two_or_more_free_two_bond_nodes_between_anchors() {
        let found = linkages(&linkage_model(false), &[true; 6]);
        assert_eq!(found.len(), 1, "{found:?}");
        let k = &found[0];
        let path: Vec<u32> = if k.path[0] == 0 {
            k.path.clone()
        } else {
            k.path.iter().rev().copied().collect()
        };
        assert_eq!(
            path,
            vec![0, 1, 2, 3],
            "node 5 alone between two anchors is rigid"
        );
        // Each bar's reference vector runs along the path.
        for (w, e) in k.path.windows(2).zip(&k.e0) {
            let m = linkage_model(false);
            let b = m
                .bonds
                .iter()
                .find(|b| {
                    (b.i, b.j) == (w[0] as usize, w[1] as usize)
                        || (b.j, b.i) == (w[0] as usize, w[1] as usize)
                })
                .unwrap();
            let s = if b.i == w[0] as usize { 1.0 } else { -1.0 };
            assert_eq!([s * b.e0[0], s * b.e0[1]], *e);
        }
        // A triplet through node 1 holds the first bar: node 2 is left alone.
        assert!(linkages(&linkage_model(true), &[true; 6]).is_empty());
        // Without bending a straight run can carry tension: not a linkage.
        let mut straight = linkage_model_at(false, 0.0);
        straight.triplets.clear();
        assert!(linkages(&straight, &[true; 6]).is_empty());
        // Nodes off the load path are not part of one.
        let mut kept = [true; 6];
        kept[2] = false;
        assert!(linkages(&linkage_model(false), &kept).is_empty());
    }

    #[test]
    fn a_linkage_is_placed_at_rest_length_unless_drawn_taut() {
        let m = linkage_model(false);
        let k = &linkages(&m, &[true; 6])[0];
        let bar = |u: &[f64], i: usize| {
            let (p, q) = (k.path[i] as usize, k.path[i + 1] as usize);
            let e = k.e0[i];
            [
                e[0] + u[2 * q] - u[2 * p],
                e[1] + u[2 * q + 1] - u[2 * p + 1],
            ]
        };
        // The anchors drawn together and turned: slack, a placement exists.
        let mut u = vec![0.0; 12];
        (u[6], u[7]) = (-0.3, 0.1);
        (u[0], u[1]) = (0.05, -0.02);
        assert!(k.place(&mut u, false));
        for i in 0..3 {
            let v = bar(&u, i);
            assert!((v[0].hypot(v[1]) - 1.0).abs() < 1e-13, "bar {i}: {v:?}");
        }
        // The same anchors again give the very same placement.
        let mut again = u.clone();
        again[2..6].iter_mut().for_each(|x| *x = 0.7);
        assert!(k.place(&mut again, false));
        assert_eq!(u, again);
        // Linear: the bars' linearised elongations vanish.
        let mut ul = u.clone();
        assert!(k.place(&mut ul, true));
        for i in 0..3 {
            let (p, q, e) = (k.path[i] as usize, k.path[i + 1] as usize, k.e0[i]);
            let d = [ul[2 * q] - ul[2 * p], ul[2 * q + 1] - ul[2 * p + 1]];
            assert!((e[0] * d[0] + e[1] * d[1]).abs() < 1e-14, "bar {i}");
        }
        // Anchors 3.5 apart, three unit bars: taut, no placement.
        let mut taut = vec![0.0; 12];
        taut[6] = 1.5;
        assert!(!k.place(&mut taut, false));
    }

    #[test]
    fn blocks_of_two_triangles_on_a_path() {
        // Triangle 0-1-2, bridge 2-3, triangle 3-4-5, pendant 5-6.
        let adj = graph(
            7,
            &[
                (0, 1),
                (1, 2),
                (2, 0),
                (2, 3),
                (3, 4),
                (4, 5),
                (5, 3),
                (5, 6),
            ],
        );
        assert_eq!(
            sorted(blocks(&adj)),
            vec![vec![0, 1, 2], vec![2, 3], vec![3, 4, 5], vec![5, 6]]
        );
        // A cycle is one block; two disjoint edges are two.
        let ring = graph(5, &[(0, 1), (1, 2), (2, 3), (3, 4), (4, 0)]);
        assert_eq!(sorted(blocks(&ring)), vec![vec![0, 1, 2, 3, 4]]);
        let two = graph(4, &[(0, 1), (2, 3)]);
        assert_eq!(sorted(blocks(&two)), vec![vec![0, 1], vec![2, 3]]);
    }
}
