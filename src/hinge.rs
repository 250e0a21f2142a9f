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
