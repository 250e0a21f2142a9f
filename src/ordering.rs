//! Fill-reducing orderings of the Hessian's *node* graph: approximate
//! minimum degree (faer's AMD) and a geometric nested dissection of the
//! periodic triangular lattice.
//!
//! Every element couples nodes at most two lattice steps apart: bonds join
//! neighbours, bending triplets `j-i-k` join `j` and `k` two steps apart
//! along a lattice direction. In index coordinates (column `i`, row `j` of
//! node `j*L + i`) two coupled nodes differ by at most 2 in each (minimum
//! image), so two consecutive rows (or columns) separate what lies on either
//! side. Dipoles may couple any two nodes; they only add a little fill.
//!
//! Nested dissection: the torus is cut into two cylinders by two rings
//! across the rows (the first where it is thinnest, the second within L/8
//! of opposite it), and each cylinder into a rectangle by a ring across the
//! columns. A rectangle (in unwrapped coordinates) is split across its
//! longer physical side near its median, at the cut (within an eighth of
//! the extent) with the fewest coupled vertices, recursively; pieces of at
//! most [`LEAF`] nodes are ordered by AMD on their induced subgraph.
//! Sub-domains come first, separators last. A separator is a minimum vertex
//! cover of the couplings across the cut (König, from a maximum matching),
//! so it is two rows thick where bending triplets reach across and one
//! where they do not (the sparsified pattern, diluted networks). Only the
//! nodes present take part, so the same code orders diluted networks and
//! reduced systems (unloaded components and pinned nodes dropped).
//!
//! Measured (bench reduced systems: centre dipole, seed 1, kappa~ = 1e-6;
//! `cargo test --release --lib -- --ignored --nocapture ordering_table`;
//! one numeric factorisation, `Par::Seq`, 2-core machine shared with other
//! jobs, so times are +-20%; Gflop is [`crate::sparse::Cholesky::factor_flops`]):
//!
//! | L | p | pattern | AMD nnz | ND nnz | AMD Gflop | ND Gflop | AMD ms | ND ms |
//! |---|---|---|---|---|---|---|---|---|
//! | 32 | 1 | exact | 441K | 394K | 0.09 | 0.06 | 10.3 | 7.9 |
//! | 32 | 1 | sparsified | 143K | 156K | 0.01 | 0.01 | 2.4 | 2.2 |
//! | 32 | 0.8 | exact | 224K | 249K | 0.03 | 0.03 | 4.4 | 4.4 |
//! | 32 | 0.8 | sparsified | 55K | 71K | 0.00 | 0.00 | 2-5 | 3.3 |
//! | 64 | 1 | exact | 2.73M | 2.10M | 1.17 | 0.58 | 110 | 61 |
//! | 64 | 1 | sparsified | 711K | 756K | 0.09 | 0.09 | 15.0 | 14.3 |
//! | 64 | 0.8 | exact | 1.25M | 1.32M | 0.27 | 0.27 | 32.9 | 32.9 |
//! | 64 | 0.8 | sparsified | 439K | 530K | 0.04 | 0.05 | 8.5 | 10.1 |
//! | 128 | 1 | exact | 15.7M | 10.5M | 13.2 | 5.23 | 1070 | 460 |
//! | 128 | 1 | sparsified | 3.39M | 3.56M | 0.76 | 0.72 | 93 | 89 |
//! | 128 | 0.8 | exact | 6.60M | 6.37M | 2.83 | 2.34 | 273 | 232 |
//! | 128 | 0.8 | sparsified | 2.22M | 2.46M | 0.43 | 0.41 | 58 | 60 |
//! | 256 | 1 | exact | 85.9M | 50.4M | 146.6 | 44.8 | 11390 | 3640 |
//! | 256 | 1 | sparsified | 16.1M | 16.4M | 6.51 | 5.89 | 599 | 531 |
//! | 256 | 0.8 | exact | 33.2M | 30.2M | 28.6 | 20.5 | 2140 | 1590 |
//! | 256 | 0.8 | sparsified | 10.9M | 11.3M | 4.25 | 3.46 | 396 | 354 |
//!
//! Towards rigidity AMD wins clearly (Gflop AMD/ND, `leaf_table` with
//! `FIBERNET_ORDER_P`): L = 256 exact p = 0.7 13.9/12.6, p = 0.6 3.5/6.4,
//! p = 0.5 0.52/2.4; sparsified p = 0.7 1.9/2.6, p = 0.6 0.66/1.55 — sparse,
//! tree-like networks have cheap low-degree eliminations that geometric
//! separators cut through. So no rule by size alone holds, and `Auto`
//! analyses both.
//!
//! Fill alone misleads (ND can have more nonzeros and fewer operations:
//! denser, larger supernodes); the operation count follows the time, so
//! [`crate::sparse::Ordering::Auto`] keeps the ordering with fewer flops.
//! Ordering plus symbolic analysis costs 10-20 ms at L = 128 and
//! 0.2-0.35 s at L = 256 per ordering. The leaf size hardly matters
//! (8..256 within 1% of flops); the two-ring top level beats a single
//! row-and-column cross by ~6% on p = 1.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::sparse::SymbolicSparseColMatRef;

/// Symmetric node graph in compressed form (both triangles, no diagonal,
/// sorted neighbour lists).
pub struct NodeGraph {
    pub ptr: Vec<u32>,
    pub adj: Vec<u32>,
}

impl NodeGraph {
    pub fn len(&self) -> usize {
        self.ptr.len() - 1
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Neighbours per node (0 for an empty graph).
    pub fn mean_degree(&self) -> f64 {
        self.adj.len() as f64 / self.len().max(1) as f64
    }
    pub(crate) fn neighbours(&self, v: usize) -> &[u32] {
        &self.adj[self.ptr[v] as usize..self.ptr[v + 1] as usize]
    }
}

/// AMD ordering of the whole graph: `perm[k]` is the node eliminated `k`-th.
pub fn amd(g: &NodeGraph) -> Result<Vec<u32>, String> {
    let nn = g.len();
    if nn == 0 {
        return Ok(Vec::new());
    }
    // AMD orders the pattern of A + A^T; give it the full pattern with the
    // diagonal (faer's AMD ignores the diagonal).
    let mut ptr = Vec::with_capacity(nn + 1);
    let mut idx = Vec::with_capacity(g.adj.len() + nn);
    ptr.push(0u32);
    for v in 0..nn {
        let nb = g.neighbours(v);
        let split = nb.partition_point(|&u| (u as usize) < v);
        idx.extend_from_slice(&nb[..split]);
        idx.push(v as u32);
        idx.extend_from_slice(&nb[split..]);
        ptr.push(idx.len() as u32);
    }
    let graph = SymbolicSparseColMatRef::new_checked(nn, nn, &ptr, None, &idx);
    let mut perm = vec![0u32; nn];
    let mut perm_inv = vec![0u32; nn];
    let mut buf = MemBuffer::new(faer::sparse::linalg::amd::order_scratch::<u32>(
        nn,
        idx.len(),
    ));
    faer::sparse::linalg::amd::order(
        &mut perm,
        &mut perm_inv,
        graph,
        Default::default(),
        MemStack::new(&mut buf),
    )
    .map_err(|e| format!("AMD ordering failed: {e:?}"))?;
    Ok(perm)
}

/// Operations of a column Cholesky factorisation of a node-paired matrix
/// on graph `g` (two dofs a node) eliminated in node order `perm`: the sum
/// over dof columns of (entries below the diagonal)^2, from the node
/// structure of L. Each row's structure is the union of elimination-tree
/// paths from its neighbours (Liu), so this costs O(nnz(L) / 4), a few
/// times less than a symbolic factorisation: enough to compare orders.
pub fn cholesky_flops(g: &NodeGraph, perm: &[u32]) -> f64 {
    let nn = g.len();
    let mut inv = vec![0u32; nn];
    for (k, &v) in perm.iter().enumerate() {
        inv[v as usize] = k as u32;
    }
    const NONE: u32 = u32::MAX;
    let mut parent = vec![NONE; nn];
    let mut mark = vec![NONE; nn];
    // Node rows below the diagonal of each node column.
    let mut below = vec![0u64; nn];
    for i in 0..nn {
        mark[i] = i as u32;
        for &v in g.neighbours(perm[i] as usize) {
            let mut k = inv[v as usize];
            if k as usize >= i {
                continue;
            }
            while mark[k as usize] != i as u32 {
                mark[k as usize] = i as u32;
                below[k as usize] += 1;
                if parent[k as usize] == NONE {
                    parent[k as usize] = i as u32;
                    break;
                }
                k = parent[k as usize];
            }
        }
    }
    // Node column with c node rows below: dof columns with 2c + 1 and 2c.
    below
        .iter()
        .map(|&c| {
            let c = 2.0 * c as f64;
            (c + 1.0) * (c + 1.0) + c * c
        })
        .sum()
}

/// Default largest piece ordered by AMD instead of being dissected further.
pub const LEAF: usize = 16;

/// Geometric nested dissection of the graph `g` whose vertex `v` is lattice
/// node `node[v]` of the periodic `l x l` triangular lattice. Returns the
/// elimination order (`perm[k]` is the vertex eliminated `k`-th).
pub fn nested_dissection(
    g: &NodeGraph,
    node: &[u32],
    l: usize,
    leaf: usize,
) -> Result<Vec<u32>, String> {
    let nn = g.len();
    assert_eq!(node.len(), nn);
    let leaf = leaf.max(1);
    if nn <= leaf || l < 8 {
        return amd(g);
    }
    let l32 = l as u32;
    let col: Vec<u32> = node.iter().map(|&v| v % l32).collect();
    let row: Vec<u32> = node.iter().map(|&v| v / l32).collect();
    // The last separator: a ring across the rows where it is thinnest.
    let mut alive = vec![true; nn];
    let mut sep = Vec::new();
    let r = ring_cut(g, &row, l, &mut alive, &mut sep, None);
    let mut nd = Dissect {
        g,
        x: vec![0; nn],
        y: row.iter().map(|&j| (j + l32 - r) % l32).collect(),
        perm: Vec::with_capacity(nn),
        mark: vec![u32::MAX; nn],
        local: vec![0; nn],
        in_sep: vec![false; nn],
        stamp: vec![0; nn],
        calls: 0,
        leaf,
        pieces: 0,
    };
    // A second ring, about opposite the first, splits the torus into two
    // cylinders; a ring across the columns opens each into a rectangle.
    let opposite = (r as usize + l / 2) % l;
    let r2 = ring_cut(g, &row, l, &mut alive, &mut sep, Some((opposite, l / 8)));
    let h = (r2 + l32 - r) % l32;
    let cylinders: Vec<Vec<bool>> = vec![
        (0..nn).map(|v| alive[v] && nd.y[v] < h).collect(),
        (0..nn).map(|v| alive[v] && nd.y[v] >= h).collect(),
    ];
    sep.sort_unstable();
    for mut cyl in cylinders {
        let mut csep = Vec::new();
        let c = ring_cut(g, &col, l, &mut cyl, &mut csep, None);
        for v in 0..nn {
            nd.x[v] = (col[v] + l32 - c) % l32;
        }
        let rest: Vec<u32> = (0..nn as u32).filter(|&v| cyl[v as usize]).collect();
        nd.recurse(rest)?;
        csep.sort_unstable();
        nd.perm.extend_from_slice(&csep);
    }
    nd.perm.extend_from_slice(&sep);
    debug_assert_eq!(nd.perm.len(), nn);
    Ok(nd.perm)
}

/// Cuts the periodic coordinate `coord` (0..l) open along the line between
/// `r - 1` and `r`: moves into `sep` the live vertices on one side of the
/// line that are coupled across it (minimum image), choosing the line and
/// side with the fewest such vertices. Returns `r`.
fn ring_cut(
    g: &NodeGraph,
    coord: &[u32],
    l: usize,
    alive: &mut [bool],
    sep: &mut Vec<u32>,
    window: Option<(usize, usize)>,
) -> u32 {
    let half = (l / 2) as i64;
    // Reach of each vertex across lines above (`up`) and below (`down`) it.
    let mut up = vec![0u32; coord.len()];
    let mut down = vec![0u32; coord.len()];
    for v in 0..coord.len() {
        if !alive[v] {
            continue;
        }
        for &u in g.neighbours(v) {
            if !alive[u as usize] {
                continue;
            }
            let mut d = coord[u as usize] as i64 - coord[v] as i64;
            d = (d + half).rem_euclid(l as i64) - half;
            if d > 0 {
                up[v] = up[v].max(d as u32);
            } else if d < 0 {
                down[v] = down[v].max((-d) as u32);
            }
        }
    }
    // Line r lies between r-1 and r: vertex v at j counts below the lines
    // j+1..=j+up, above the lines j-down+1..=j.
    let mut below = vec![0usize; l];
    let mut above = vec![0usize; l];
    for v in 0..coord.len() {
        let j = coord[v] as usize;
        for t in 0..up[v] as usize {
            below[(j + 1 + t) % l] += 1;
        }
        for t in 0..down[v] as usize {
            above[(j + l - t) % l] += 1;
        }
    }
    let lines: Vec<usize> = match window {
        Some((c, w)) => (c + l - w..=c + l + w).map(|r| r % l).collect(),
        None => (0..l).collect(),
    };
    let (_, side_above, r) = lines
        .into_iter()
        .flat_map(|r| [(below[r], false, r), (above[r], true, r)])
        .min()
        .expect("l > 0");
    for v in 0..coord.len() {
        let j = coord[v] as usize;
        let cut = if side_above {
            (j + l - r) % l < down[v] as usize
        } else {
            (r + l - j - 1) % l < up[v] as usize
        };
        if alive[v] && cut {
            alive[v] = false;
            sep.push(v as u32);
        }
    }
    r as u32
}

struct Dissect<'a> {
    g: &'a NodeGraph,
    /// Unwrapped column and row of each vertex.
    x: Vec<u32>,
    y: Vec<u32>,
    perm: Vec<u32>,
    /// Scratch: piece id of each vertex, local index in its piece.
    mark: Vec<u32>,
    local: Vec<u32>,
    /// Vertices of a separator (set once: separators leave the recursion).
    in_sep: Vec<bool>,
    stamp: Vec<u32>,
    calls: u32,
    leaf: usize,
    pieces: u32,
}

impl Dissect<'_> {
    /// Orders the vertices `vs`: each half of a bisection, then its
    /// separator.
    fn recurse(&mut self, vs: Vec<u32>) -> Result<(), String> {
        if vs.len() <= self.leaf {
            return self.leaf_amd(&vs);
        }
        let id = self.pieces;
        self.pieces += 1;
        let (mut x0, mut x1, mut y0, mut y1) = (u32::MAX, 0, u32::MAX, 0);
        for &v in &vs {
            self.mark[v as usize] = id;
            let (x, y) = (self.x[v as usize], self.y[v as usize]);
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
        // Split across the longer physical extent (rows are sqrt(3)/2 apart).
        let across_x = (x1 - x0) as f64 >= (y1 - y0) as f64 * crate::lattice::SQRT3_2;
        let (lo, hi) = if across_x { (x0, x1) } else { (y0, y1) };
        if hi == lo {
            return self.leaf_amd(&vs);
        }
        let coord: &[u32] = if across_x { &self.x } else { &self.y };
        let span = (hi - lo + 1) as usize;
        // Cut s (between s-1 and s, lo < s <= hi): the vertices below it
        // coupled across it (`left[s]`) or above it (`right[s]`) separate
        // the two sides; difference arrays over s.
        let mut left = vec![0i64; span + 1];
        let mut right = vec![0i64; span + 1];
        let mut count = vec![0usize; span];
        for &v in &vs {
            let c = coord[v as usize];
            count[(c - lo) as usize] += 1;
            let (mut cmin, mut cmax) = (c, c);
            for &u in self.g.neighbours(v as usize) {
                if self.mark[u as usize] == id {
                    cmin = cmin.min(coord[u as usize]);
                    cmax = cmax.max(coord[u as usize]);
                }
            }
            // Below every cut in (c, cmax], above every cut in (cmin, c].
            left[(c + 1 - lo) as usize] += 1;
            left[(cmax + 1 - lo) as usize] -= 1;
            right[(cmin + 1 - lo) as usize] += 1;
            right[(c + 1 - lo) as usize] -= 1;
        }
        for k in 1..=span {
            left[k] += left[k - 1];
            right[k] += right[k - 1];
        }
        // Balance by vertex count: the median cut, then the thinnest
        // separator within an eighth of the extent of it.
        let mut acc = 0;
        let mut mid = lo + 1;
        for k in 0..span {
            acc += count[k];
            if 2 * acc >= vs.len() {
                mid = (lo + k as u32 + 1).clamp(lo + 1, hi);
                break;
            }
        }
        let w = (span as u32 / 8).max(1);
        let first = mid.saturating_sub(w).max(lo + 1);
        let last = (mid + w).min(hi);
        let (_, _, s) = (first..=last)
            .map(|s| {
                let k = (s - lo) as usize;
                (left[k].min(right[k]), s.abs_diff(mid), s)
            })
            .min()
            .expect("lo < hi");
        // The separator: a minimum vertex cover of the edges across the cut
        // (never larger than either one-sided boundary).
        let below: Vec<u32> = vs
            .iter()
            .copied()
            .filter(|&v| {
                coord[v as usize] < s
                    && self
                        .g
                        .neighbours(v as usize)
                        .iter()
                        .any(|&u| self.mark[u as usize] == id && coord[u as usize] >= s)
            })
            .collect();
        let cover = self.min_cover(&below, id, across_x, s);
        let coord: &[u32] = if across_x { &self.x } else { &self.y };
        let (mut a, mut b, mut sep) = (Vec::new(), Vec::new(), Vec::new());
        for &v in &vs {
            if self.in_sep[v as usize] {
                sep.push(v);
            } else if coord[v as usize] < s {
                a.push(v);
            } else {
                b.push(v);
            }
        }
        debug_assert_eq!(sep.len(), cover);
        drop(vs);
        self.recurse(a)?;
        self.recurse(b)?;
        self.perm.extend_from_slice(&sep);
        Ok(())
    }

    /// Marks (`in_sep`) a minimum vertex cover of the bipartite graph of
    /// region-`id` edges from `below` (coordinate `< s`) to vertices at
    /// `>= s`, by König's theorem from a maximum matching (augmenting
    /// paths). Returns its size.
    fn min_cover(&mut self, below: &[u32], id: u32, across_x: bool, s: u32) -> usize {
        let coord: &[u32] = if across_x { &self.x } else { &self.y };
        // Local numbering of the vertices above the cut, in `local` (valid
        // where `stamp` is this call's).
        self.calls += 1;
        let call = self.calls;
        let nu = below.len();
        let mut above: Vec<u32> = Vec::new();
        let mut adj_ptr = vec![0usize];
        let mut adj: Vec<usize> = Vec::new();
        for &v in below {
            for &u in self.g.neighbours(v as usize) {
                let u = u as usize;
                if self.mark[u] == id && coord[u] >= s {
                    if self.stamp[u] != call {
                        self.stamp[u] = call;
                        self.local[u] = above.len() as u32;
                        above.push(u as u32);
                    }
                    adj.push(self.local[u] as usize);
                }
            }
            adj_ptr.push(adj.len());
        }
        let nv = above.len();
        let mut mate_u = vec![usize::MAX; nu];
        let mut mate_v = vec![usize::MAX; nv];
        let mut seen = vec![usize::MAX; nv];
        for start in 0..nu {
            // Iterative DFS for an augmenting path from `start`.
            let mut stack: Vec<(usize, usize)> = vec![(start, adj_ptr[start])];
            while let Some(&mut (u, ref mut e)) = stack.last_mut() {
                if *e == adj_ptr[u + 1] {
                    stack.pop();
                    continue;
                }
                let v = adj[*e];
                *e += 1;
                if seen[v] == start {
                    continue;
                }
                seen[v] = start;
                if mate_v[v] == usize::MAX {
                    // Augment along the stack.
                    let mut v = v;
                    for &(u, _) in stack.iter().rev() {
                        let next = mate_u[u];
                        mate_u[u] = v;
                        mate_v[v] = u;
                        v = next;
                    }
                    break;
                }
                let w = mate_v[v];
                stack.push((w, adj_ptr[w]));
            }
        }
        // Alternating reachability from unmatched below vertices.
        let mut zu = vec![false; nu];
        let mut zv = vec![false; nv];
        let mut queue: Vec<usize> = (0..nu).filter(|&u| mate_u[u] == usize::MAX).collect();
        for &u in &queue {
            zu[u] = true;
        }
        while let Some(u) = queue.pop() {
            for &v in &adj[adj_ptr[u]..adj_ptr[u + 1]] {
                if !zv[v] {
                    zv[v] = true;
                    let w = mate_v[v];
                    if w != usize::MAX && !zu[w] {
                        zu[w] = true;
                        queue.push(w);
                    }
                }
            }
        }
        // Cover: below vertices not reached, above vertices reached.
        let mut size = 0;
        for (k, &v) in below.iter().enumerate() {
            self.in_sep[v as usize] = !zu[k];
            size += !zu[k] as usize;
        }
        for (k, &v) in above.iter().enumerate() {
            self.in_sep[v as usize] = zv[k];
            size += zv[k] as usize;
        }
        size
    }

    /// AMD on the subgraph induced by `vs`.
    fn leaf_amd(&mut self, vs: &[u32]) -> Result<(), String> {
        if vs.len() <= 2 {
            self.perm.extend_from_slice(vs);
            return Ok(());
        }
        let id = self.pieces;
        self.pieces += 1;
        for (k, &v) in vs.iter().enumerate() {
            self.mark[v as usize] = id;
            self.local[v as usize] = k as u32;
        }
        let mut ptr = vec![0u32];
        let mut adj = Vec::new();
        for &v in vs {
            let start = adj.len();
            for &u in self.g.neighbours(v as usize) {
                if self.mark[u as usize] == id {
                    adj.push(self.local[u as usize]);
                }
            }
            adj[start..].sort_unstable();
            ptr.push(adj.len() as u32);
        }
        let sub = NodeGraph { ptr, adj };
        let p = amd(&sub)?;
        self.perm.extend(p.iter().map(|&k| vs[k as usize]));
        Ok(())
    }
}

/// Checks that `perm` is a permutation of `0..n`.
pub fn is_permutation(perm: &[u32], n: usize) -> bool {
    let mut seen = vec![false; n];
    perm.len() == n
        && perm
            .iter()
            .all(|&k| (k as usize) < n && !std::mem::replace(&mut seen[k as usize], true))
}
