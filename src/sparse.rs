//! The Hessian's sparsity pattern, assembly into it, and its Cholesky factor.
//!
//! Symbolic once, numeric many: the pattern (lower triangle, CSC) and each
//! element's scatter positions are built once per problem; every assembly
//! only writes values. The symbolic factorisation (fill-reducing ordering,
//! supernodes) is likewise done once and reused by every numeric
//! factorisation.
//!
//! Ordering ([`Ordering`], [`crate::ordering`]): node-level AMD or a
//! geometric nested dissection of the periodic lattice; by default both are
//! analysed and the one with fewer flops kept (nested dissection wins the
//! exact p = 1 Hessian from L = 32 on, 3.3x fewer flops at L = 256; AMD
//! often wins small diluted and sparsified systems; table in
//! [`crate::ordering`]). Measured and not adopted: faer's simplicial
//! factorisation (3-20x slower than supernodal except the sparsest small
//! systems, where its automatic choice took it and lost 3x: we force
//! supernodal) and `Par::rayon(2)` (feature `rayon`, out of tree: 25-45%
//! *slower* than `Par::Seq` at every L from 32 to 256 on this shared 2-core
//! machine at load ~3, e.g. L = 256 p = 1 exact 3.50 s against 4.39 s;
//! parallelism stays across jobs). Two threads factor by subtrees instead
//! ([`crate::factor`]: faer's loop, faer's bits).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LdltRef, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

use crate::energy::Model;
use crate::ordering::{self, NodeGraph};
use crate::supernodal::{split_solve, supernodal_ldlt, supernodal_solve, LdltScratch, Split};

const NONE: u32 = u32::MAX;

/// Lower-triangular CSC pattern over the free dofs, with scatter maps.
#[derive(Clone)]
pub struct Pattern {
    /// Number of free dofs.
    pub n: usize,
    pub col_ptr: Vec<u32>,
    pub row_idx: Vec<u32>,
    /// For element `e`, `local[offset[e]..offset[e+1]]` and the same range
    /// of `pos` hold the local entry (row-major index, below 36) and the
    /// value position of each local Hessian entry that lands in the lower
    /// triangle: assembly loops over these alone (half the entries, no
    /// test per entry). Two arrays, 5 bytes an entry instead of 8: every
    /// assembly reads them all (L = 64 p = 1: 381K entries a pattern).
    local: Vec<u8>,
    pos: Vec<u32>,
    offset: Vec<usize>,
    /// Value positions of the four end-node diagonals (j's and k's dofs) of
    /// each dropped triplet, `dropped.start` first (NONE where pinned).
    dropped_diag: Vec<[u32; 4]>,
    /// Element range of the bending triplets whose end-to-end (j, k)
    /// coupling this pattern drops (empty for the exact pattern).
    dropped: std::ops::Range<usize>,
    /// Lattice node of free node `k` (dofs `2k, 2k+1`); empty when the free
    /// dofs do not come in node pairs.
    node_of: Vec<u32>,
    /// Lattice side `L` (the model has `L^2` nodes), 0 if not square.
    side: usize,
    /// The pattern without the dipoles' own couplings: what the ordering
    /// reads, so that it is a function of the network alone and every
    /// placement of dipoles on one network shares it ([`shared`]).
    net_col_ptr: Vec<u32>,
    net_row_idx: Vec<u32>,
    /// Columns `2k, 2k + 1` have the same rows below their diagonal block
    /// ([`Pattern::matvec`] takes them together).
    paired: bool,
    /// The elements for an assembly by two threads, if large enough.
    halves: Option<Halves>,
}

/// Assembly by two threads: the values of columns below `col` (positions
/// below `col_ptr[col]`) by one, the rest by the other, each over the
/// elements with entries in its part, in element order, writing its own
/// part alone. Each value sums the same terms in the same order as one
/// thread's assembly: the same bits.
#[derive(Debug, Clone)]
struct Halves {
    col: usize,
    /// Elements with a free dof below `col`, and with one from `col` on.
    lists: [Vec<u32>; 2],
}

/// `|B|_F` of a triplet's (j, k) block in its local Hessian `h`.
#[inline]
fn dropped_norm(h: &[f64]) -> f64 {
    let b2: f64 = (0..2)
        .flat_map(|a| (4..6).map(move |b| (a, b)))
        .map(|(a, b)| h[6 * a + b] * h[6 * a + b])
        .sum();
    b2.sqrt()
}

/// Patterns of fewer dofs are assembled by one thread (the patches', and
/// below L ~ 46): no split below this was measured.
const HALVES_MIN_DOFS: usize = 4096;

impl Halves {
    /// The split column that balances the two lists' lengths (an even one:
    /// a node's two dofs stay together), from each element's smallest and
    /// largest column. An element's columns are its free dofs (each has its
    /// diagonal entry among the element's, whatever a sparsified pattern
    /// drops), so the span is read off its nodes, not its entries.
    fn new(p: &Pattern, model: &Model, dof: &[u32]) -> Option<Halves> {
        if p.n < HALVES_MIN_DOFS {
            return None;
        }
        let mut span: Vec<Option<(u32, u32)>> = Vec::with_capacity(p.offset.len() - 1);
        for el in model.element_nodes() {
            let (mut lo, mut hi) = (NONE, 0);
            for &node in el.as_slice() {
                for d in [dof[2 * node], dof[2 * node + 1]] {
                    if d != NONE {
                        lo = lo.min(d);
                        hi = hi.max(d);
                    }
                }
            }
            span.push((lo != NONE).then_some((lo, hi)));
        }
        debug_assert_eq!(span.len(), p.offset.len() - 1);
        // lo[c]: elements whose smallest column is below c; hi[c]: whose
        // largest is at least c.
        let (mut lo, mut hi) = (vec![0usize; p.n + 1], vec![0usize; p.n + 1]);
        for &(a, b) in span.iter().flatten() {
            lo[a as usize + 1] += 1;
            hi[b as usize] += 1;
        }
        for c in 0..p.n {
            lo[c + 1] += lo[c];
        }
        for c in (0..p.n).rev() {
            hi[c] += hi[c + 1];
        }
        let col = (0..=p.n).step_by(2).min_by_key(|&c| lo[c].max(hi[c]))?;
        let mut lists = [Vec::new(), Vec::new()];
        for (e, s) in span.iter().enumerate() {
            if let Some((a, b)) = *s {
                if (a as usize) < col {
                    lists[0].push(e as u32);
                }
                if b as usize >= col {
                    lists[1].push(e as u32);
                }
            }
        }
        Some(Halves { col, lists })
    }
}

/// The lattice side `L` of a model of `L^2` nodes, 0 if not square.
fn lattice_side(model: &Model) -> usize {
    let side = (model.nodes as f64).sqrt().round() as usize;
    if side * side == model.nodes {
        side
    } else {
        0
    }
}

/// A counting sort of the entries `for_each(f)` visits (it calls
/// `f(row, column, slot)` for each, and must visit the same ones each time)
/// by column, over `n` columns: `(count, bucket)`, column `c`'s
/// `(row, slot)` pairs being `bucket[count[c]..count[c + 1]]` in visiting
/// order. Two passes, no search per entry.
fn bucket_by_column(
    n: usize,
    for_each: impl Fn(&mut dyn FnMut(u32, u32, u32)),
) -> (Vec<u32>, Vec<(u32, u32)>) {
    let mut count = vec![0u32; n + 1];
    for_each(&mut |_, c, _| count[c as usize + 1] += 1);
    for c in 0..n {
        count[c + 1] += count[c];
    }
    let mut fill = count.clone();
    let mut bucket = vec![(0u32, 0u32); count[n] as usize];
    for_each(&mut |r, c, slot| {
        bucket[fill[c as usize] as usize] = (r, slot);
        fill[c as usize] += 1;
    });
    (count, bucket)
}

/// The lattice node of each free node `k` if the free dofs come in node
/// pairs (2k, 2k+1), as `Problem::new` numbers them; the node-level
/// orderings and pattern build rely on it, and fall back to dof-level AMD
/// and build otherwise.
fn node_pairs(model: &Model, dof: &[u32], n: usize) -> Option<Vec<u32>> {
    if n % 2 != 0 {
        return None;
    }
    let mut node_of = vec![NONE; n / 2];
    for node in 0..model.nodes {
        let (a, b) = (dof[2 * node], dof[2 * node + 1]);
        if a == NONE && b == NONE {
            continue;
        }
        if a % 2 != 0 || b != a.wrapping_add(1) || (a / 2) as usize >= node_of.len() {
            return None;
        }
        node_of[(a / 2) as usize] = node as u32;
    }
    (!node_of.contains(&NONE)).then_some(node_of)
}

impl Pattern {
    /// The exact Hessian's pattern. `dof[k]` is the free-dof index of full
    /// dof `k`, or `u32::MAX` if fixed.
    pub fn new(model: &Model, dof: &[u32], n: usize) -> Pattern {
        Self::build(model, dof, n, false)
    }

    /// A sparser pattern for preconditioning: bending triplets keep their
    /// couplings along bonds but drop the end-to-end (j, k) block, which is
    /// what quadruples the Cholesky fill. [`Pattern::assemble`] compensates
    /// each dropped block `B` by adding `|B|_F` to both ends' diagonals, so
    /// the approximation stays positive semidefinite (it is `H` plus the PSD
    /// matrix `[[|B| I, -B], [-B^T, |B| I]]`).
    pub fn sparsified(model: &Model, dof: &[u32], n: usize) -> Pattern {
        Self::build(model, dof, n, true)
    }

    fn build(model: &Model, dof: &[u32], n: usize, sparsify: bool) -> Pattern {
        let mut p = match node_pairs(model, dof, n) {
            Some(node_of) => Self::build_by_nodes(model, dof, n, sparsify, node_of),
            None => Self::build_by_dofs(model, dof, n, sparsify),
        };
        p.paired = p.columns_paired();
        p.halves = Halves::new(&p, model, dof);
        p
    }

    /// Whether each column pair `2k, 2k + 1` is `[2k, 2k + 1, rest]` and
    /// `[2k + 1, rest]` with the same `rest`.
    fn columns_paired(&self) -> bool {
        let col = |c: usize| &self.row_idx[self.col_ptr[c] as usize..self.col_ptr[c + 1] as usize];
        self.n % 2 == 0
            && (0..self.n / 2).all(|k| {
                let (a, b) = (col(2 * k), col(2 * k + 1));
                a.len() == b.len() + 1
                    && a[..2] == [2 * k as u32, 2 * k as u32 + 1]
                    && b[0] == 2 * k as u32 + 1
                    && a[2..] == b[1..]
            })
    }

    /// [`Pattern::build`] for free dofs in node pairs (every solve's, from
    /// `Problem::new`, and every patch's): the same pattern, bucketed by
    /// node pairs instead of dof pairs, then each node block expanded into
    /// its 2x2 dof entries, a quarter of the entries to sort and mark.
    /// Newton on L = 64 p = 1 kappa_tilde 1e-6 builds two patterns: its
    /// `symbolic_ms` fell from ~20 to ~13.5 ms (6 runs each), the solve
    /// from ~86 to ~80 ms.
    fn build_by_nodes(
        model: &Model,
        dof: &[u32],
        n: usize,
        sparsify: bool,
        node_of: Vec<u32>,
    ) -> Pattern {
        let nn = n / 2;
        let nb = model.bonds.len();
        let dropped = if sparsify {
            nb..nb + model.triplets.len()
        } else {
            0..0
        };
        let first_dipole = nb + model.triplets.len();
        let free = |node: usize| {
            let d = dof[2 * node];
            if d == NONE {
                NONE
            } else {
                d / 2
            }
        };
        // Node slots: element e's local node pairs (a, b), row-major, from
        // `noff[e]`. `for_blocks(f)` calls `f(row node, column node, slot)`
        // for every kept lower-triangle block (a sparsified triplet (j, i, k)
        // skips j with k, local nodes 0 and 2).
        let for_blocks = |f: &mut dyn FnMut(u32, u32, u32)| {
            let mut slot = 0u32;
            for (e, el) in model.element_nodes().enumerate() {
                let nodes = el.as_slice();
                let m = nodes.len();
                let mut local = [NONE; 3];
                for (k, &node) in nodes.iter().enumerate() {
                    local[k] = free(node);
                }
                let drop = dropped.contains(&e);
                for a in 0..m {
                    for b in 0..m {
                        let (r, c) = (local[a], local[b]);
                        let skip = drop && a + b == 2 && a != b;
                        if r != NONE && c != NONE && r >= c && !skip {
                            f(r, c, slot);
                        }
                        slot += 1;
                    }
                }
            }
        };
        let mut noff = Vec::with_capacity(model.elements() + 1);
        noff.push(0usize);
        for el in model.element_nodes() {
            let m = el.as_slice().len();
            noff.push(noff.last().unwrap() + m * m);
        }
        let dipole_slots = noff[first_dipole];
        let (count, bucket) = bucket_by_column(nn, for_blocks);
        // Per node column: its rows (itself first), each slot's index among
        // them, whether any element / any network element touches it, and
        // the network part's rows.
        let mut nptr = Vec::with_capacity(nn + 1);
        let mut nrows = Vec::with_capacity(bucket.len() / 2 + nn);
        let mut net_nptr = Vec::with_capacity(nn + 1);
        let mut net_nrows = Vec::with_capacity(bucket.len() / 2 + nn);
        let mut touched = vec![false; nn];
        let mut net_touched = vec![false; nn];
        let mut index_of_slot = vec![NONE; *noff.last().unwrap()];
        nptr.push(0u32);
        net_nptr.push(0u32);
        let mut seen = vec![NONE; nn];
        let mut mark = vec![NONE; nn];
        let mut rows = Vec::new();
        let mut net_rows = Vec::new();
        for c in 0..nn {
            let column = &bucket[count[c] as usize..count[c + 1] as usize];
            touched[c] = !column.is_empty();
            rows.clear();
            rows.push(c as u32);
            seen[c] = c as u32;
            let mut has_dipole = false;
            for &(r, slot) in column {
                let dipole = slot as usize >= dipole_slots;
                has_dipole |= dipole;
                net_touched[c] |= !dipole;
                if seen[r as usize] != c as u32 {
                    seen[r as usize] = c as u32;
                    rows.push(r);
                }
            }
            rows[1..].sort_unstable();
            net_rows.clear();
            net_rows.push(c as u32);
            if has_dipole {
                net_rows.extend(
                    column
                        .iter()
                        .filter(|&&(r, slot)| (slot as usize) < dipole_slots && r != c as u32)
                        .map(|&(r, _)| r),
                );
                net_rows[1..].sort_unstable();
                net_rows.dedup();
            } else {
                net_rows.extend_from_slice(&rows[1..]);
            }
            for (k, &r) in rows.iter().enumerate() {
                mark[r as usize] = k as u32;
            }
            for &(r, slot) in column {
                index_of_slot[slot as usize] = mark[r as usize];
            }
            nrows.extend_from_slice(&rows);
            nptr.push(nrows.len() as u32);
            net_nrows.extend_from_slice(&net_rows);
            net_nptr.push(net_nrows.len() as u32);
        }
        // Dof column 2C + j: its own diagonal, 2C + 1 below it (j = 0, if
        // an element touches C), then 2R, 2R + 1 for each row node R > C.
        let expand = |ptr: &[u32], rows: &[u32], touched: &[bool]| {
            let mut col_ptr = Vec::with_capacity(n + 1);
            let mut row_idx = Vec::with_capacity(4 * rows.len());
            col_ptr.push(0u32);
            for c in 0..nn {
                let below = &rows[ptr[c] as usize + 1..ptr[c + 1] as usize];
                for j in 0..2u32 {
                    let d = 2 * c as u32 + j;
                    row_idx.push(d);
                    if j == 0 && touched[c] {
                        row_idx.push(d + 1);
                    }
                    for &r in below {
                        row_idx.push(2 * r);
                        row_idx.push(2 * r + 1);
                    }
                    col_ptr.push(row_idx.len() as u32);
                }
            }
            (col_ptr, row_idx)
        };
        let (col_ptr, row_idx) = expand(&nptr, &nrows, &touched);
        let (net_col_ptr, net_row_idx) = expand(&net_nptr, &net_nrows, &net_touched);
        // A dof entry (2R + i, 2C + j) of an element sits in column 2C + j
        // at i - j (R = C) or 2 - j + 2 (k - 1) + i, k being R's index in
        // node column C.
        // Exactly: a kept off-diagonal node block scatters its four dof
        // entries, a diagonal one its lower three (the guess of two per
        // block it replaces was short, and the vectors grew at every build).
        let entries: usize = (0..nn)
            .map(|c| {
                bucket[count[c] as usize..count[c + 1] as usize]
                    .iter()
                    .map(|&(r, _)| if r as usize == c { 3 } else { 4 })
                    .sum::<usize>()
            })
            .sum();
        let (mut local_of, mut pos) = (Vec::with_capacity(entries), Vec::with_capacity(entries));
        let mut offset = Vec::with_capacity(noff.len());
        offset.push(0usize);
        let mut dropped_diag = Vec::with_capacity(dropped.len());
        for (e, el) in model.element_nodes().enumerate() {
            let nodes = el.as_slice();
            let m = nodes.len();
            let nd = 2 * m as u32;
            let mut local = [NONE; 3];
            for (k, &node) in nodes.iter().enumerate() {
                local[k] = free(node);
            }
            let ks = &index_of_slot[noff[e]..noff[e] + m * m];
            // Row-major over the local dofs (a = 2 na + i, b = 2 nb + j).
            for na in 0..m {
                for i in 0..2u32 {
                    let a = 2 * na as u32 + i;
                    for nb in 0..m {
                        let k = ks[na * m + nb];
                        if k == NONE {
                            continue; // pinned, above the diagonal, or dropped
                        }
                        let c = local[nb];
                        for j in 0..2u32 {
                            if k == 0 && i < j {
                                continue;
                            }
                            let within = if k == 0 {
                                i - j
                            } else {
                                2 - j + 2 * (k - 1) + i
                            };
                            let p = col_ptr[(2 * c + j) as usize] + within;
                            local_of.push((a * nd + 2 * nb as u32 + j) as u8);
                            pos.push(p);
                        }
                    }
                }
            }
            offset.push(pos.len());
            if dropped.contains(&e) {
                dropped_diag.push([0, 1, 4, 5].map(|a| {
                    let c = local[a / 2];
                    if c == NONE {
                        NONE
                    } else {
                        col_ptr[(2 * c + a as u32 % 2) as usize]
                    }
                }));
            }
        }
        debug_assert_eq!(pos.len(), entries);
        let side = lattice_side(model);
        Pattern {
            n,
            col_ptr,
            row_idx,
            local: local_of,
            pos,
            offset,
            dropped_diag,
            dropped,
            node_of,
            paired: false,
            halves: None,
            side,
            net_col_ptr,
            net_row_idx,
        }
    }

    /// [`Pattern::build`] for any numbering of the free dofs.
    fn build_by_dofs(model: &Model, dof: &[u32], n: usize, sparsify: bool) -> Pattern {
        let nb = model.bonds.len();
        let dropped = if sparsify {
            nb..nb + model.triplets.len()
        } else {
            0..0
        };
        // Dipoles come last in `element_nodes`.
        let first_dipole = nb + model.triplets.len();
        // Every lower-triangle local entry, bucketed by column with a
        // counting sort (two passes over the elements); each column's rows
        // and each slot's position then come from dense markers instead of
        // a search per entry (L = 64 p = 1: 18 -> 6 ms per pattern, a
        // tenth of a final-load solve). `for_entries(f)` calls
        // `f(row, column, slot)` for every kept entry.
        let for_entries = |f: &mut dyn FnMut(u32, u32, u32)| {
            let mut slot = 0u32;
            for (e, el) in model.element_nodes().enumerate() {
                let nodes = el.as_slice();
                let nd = 2 * nodes.len();
                let mut local = [NONE; 6];
                for (k, &node) in nodes.iter().enumerate() {
                    local[2 * k] = dof[2 * node];
                    local[2 * k + 1] = dof[2 * node + 1];
                }
                // A sparsified triplet (j, i, k) skips j's dofs 0-1 with k's 4-5.
                let drop = dropped.contains(&e);
                for a in 0..nd {
                    let r = local[a];
                    for b in 0..nd {
                        let c = local[b];
                        let skip = drop && ((a < 2 && b >= 4) || (a >= 4 && b < 2));
                        if r != NONE && c != NONE && r >= c && !skip {
                            f(r, c, slot);
                        }
                        slot += 1;
                    }
                }
            }
        };
        let mut offset = Vec::with_capacity(model.bonds.len() + model.triplets.len() + 1);
        offset.push(0usize);
        for el in model.element_nodes() {
            let nd = 2 * el.as_slice().len();
            offset.push(offset.last().unwrap() + nd * nd);
        }
        let dipole_slots = offset[first_dipole];
        let mut full = vec![NONE; *offset.last().unwrap()];
        let (count, bucket) = bucket_by_column(n, for_entries);
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(bucket.len() / 2 + n);
        let mut net_col_ptr = Vec::with_capacity(n + 1);
        let mut net_row_idx = Vec::with_capacity(bucket.len() / 2 + n);
        col_ptr.push(0u32);
        net_col_ptr.push(0u32);
        // `seen[r] == c` marks row r as met in column c (duplicates are
        // ~3 in 4 entries, so dedup before sorting).
        let mut seen = vec![NONE; n];
        let mut mark = vec![NONE; n];
        let mut rows = Vec::new();
        let mut net_rows = Vec::new();
        for c in 0..n {
            let column = &bucket[count[c] as usize..count[c + 1] as usize];
            rows.clear();
            rows.push(c as u32);
            seen[c] = c as u32;
            let mut has_dipole = false;
            for &(r, slot) in column {
                has_dipole |= slot as usize >= dipole_slots;
                if seen[r as usize] != c as u32 {
                    seen[r as usize] = c as u32;
                    rows.push(r);
                }
            }
            rows.sort_unstable();
            net_rows.clear();
            if has_dipole {
                net_rows.push(c as u32);
                net_rows.extend(
                    column
                        .iter()
                        .filter(|&&(_, slot)| (slot as usize) < dipole_slots)
                        .map(|&(r, _)| r),
                );
                net_rows.sort_unstable();
                net_rows.dedup();
            } else {
                net_rows.extend_from_slice(&rows);
            }
            let base = row_idx.len() as u32;
            for (k, &r) in rows.iter().enumerate() {
                mark[r as usize] = base + k as u32;
            }
            // Every row looked up here was just marked: no reset needed.
            for &(r, slot) in column {
                full[slot as usize] = mark[r as usize];
            }
            row_idx.extend_from_slice(&rows);
            col_ptr.push(row_idx.len() as u32);
            net_row_idx.extend_from_slice(&net_rows);
            net_col_ptr.push(net_row_idx.len() as u32);
        }
        let cap = row_idx.len() * 4;
        let (mut local_of, mut pos) = (Vec::with_capacity(cap), Vec::with_capacity(cap));
        let mut compact = Vec::with_capacity(offset.len());
        compact.push(0usize);
        for e in 0..offset.len() - 1 {
            for (local, &p) in full[offset[e]..offset[e + 1]].iter().enumerate() {
                if p != NONE {
                    local_of.push(local as u8);
                    pos.push(p);
                }
            }
            compact.push(pos.len());
        }
        let dropped_diag = dropped
            .clone()
            .map(|e| [0, 1, 4, 5].map(|a| full[offset[e] + 6 * a + a]))
            .collect();
        let offset = compact;
        let node_of = node_pairs(model, dof, n).unwrap_or_default();
        let side = lattice_side(model);
        Pattern {
            n,
            col_ptr,
            row_idx,
            local: local_of,
            pos,
            offset,
            dropped_diag,
            dropped,
            node_of,
            paired: false,
            halves: None,
            side,
            net_col_ptr,
            net_row_idx,
        }
    }

    /// The node graph (both triangles, no diagonal) of a node-paired
    /// pattern.
    fn node_graph(&self) -> NodeGraph {
        let nn = self.n / 2;
        // The distinct lower neighbours `r > v` of each node `v` (from both
        // of its columns, each node once, then sorted); the adjacency is
        // then filled without sorting: a node's upper neighbours arrive in
        // increasing order, and its sorted lower ones follow them.
        let mut mark = vec![u32::MAX; nn];
        let mut lower_ptr = Vec::with_capacity(nn + 1);
        let mut lower = Vec::new();
        let mut degree = vec![0u32; nn];
        lower_ptr.push(0u32);
        for v in 0..nn {
            for c in [2 * v, 2 * v + 1] {
                for &r in &self.net_row_idx
                    [self.net_col_ptr[c] as usize..self.net_col_ptr[c + 1] as usize]
                {
                    let rn = (r / 2) as usize;
                    if rn != v && mark[rn] != v as u32 {
                        mark[rn] = v as u32;
                        lower.push(rn as u32);
                    }
                }
            }
            let mine = &mut lower[lower_ptr[v] as usize..];
            // Rows are sorted per column, the two columns' union need not be.
            mine.sort_unstable();
            degree[v] += mine.len() as u32;
            for &r in mine.iter() {
                degree[r as usize] += 1;
            }
            lower_ptr.push(lower.len() as u32);
        }
        let mut ptr = Vec::with_capacity(nn + 1);
        ptr.push(0u32);
        for v in 0..nn {
            ptr.push(ptr[v] + degree[v]);
        }
        let mut fill: Vec<u32> = ptr[..nn].to_vec();
        let mut adj = vec![0u32; ptr[nn] as usize];
        for v in 0..nn {
            for &r in &lower[lower_ptr[v] as usize..lower_ptr[v + 1] as usize] {
                adj[fill[r as usize] as usize] = v as u32;
                fill[r as usize] += 1;
            }
        }
        for v in 0..nn {
            let mine = &lower[lower_ptr[v] as usize..lower_ptr[v + 1] as usize];
            let at = fill[v] as usize;
            adj[at..at + mine.len()].copy_from_slice(mine);
        }
        NodeGraph { ptr, adj }
    }

    /// [`Pattern::node_graph`], or an error if the free dofs are not node
    /// pairs.
    fn checked_node_graph(&self) -> Result<NodeGraph, String> {
        if self.node_of.is_empty() && self.n > 0 {
            return Err("free dofs are not node pairs".into());
        }
        Ok(self.node_graph())
    }

    /// The node elimination order of `ordering` (for a node-paired
    /// pattern), with `Auto` meaning nested dissection where it applies.
    pub fn node_order(&self, ordering: Ordering) -> Result<Vec<u32>, String> {
        let g = self.checked_node_graph()?;
        match ordering {
            Ordering::Amd => ordering::amd(&g),
            Ordering::NestedDissection | Ordering::Auto => {
                ordering::nested_dissection(&g, &self.node_of, self.side, ordering::LEAF)
            }
        }
    }

    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Assembles the Hessian of `model` at `(u, t)` into `values`.
    pub fn assemble(&self, model: &Model, u: &[f64], t: f64, values: &mut [f64]) {
        self.assemble_signed(model, u, t, values, 1.0);
    }

    /// [`Pattern::assemble`] with dropped blocks compensated by `sign`,
    /// by two threads where the pattern has [`Halves`].
    fn assemble_signed(&self, model: &Model, u: &[f64], t: f64, values: &mut [f64], sign: f64) {
        if let Some(h) = &self.halves {
            let cut = self.col_ptr[h.col] as usize;
            let (lo, hi) = values.split_at_mut(cut);
            let part = |list: &[u32], part: &mut [f64], base: usize| {
                part.fill(0.0);
                model.for_each_hessian_of(list, u, t, |e, h| {
                    self.add_element_part(e, h, part, base, sign)
                });
            };
            crate::pair::join(|| part(&h.lists[0], lo, 0), || part(&h.lists[1], hi, cut));
            return;
        }
        values.iter_mut().for_each(|v| *v = 0.0);
        model.for_each_hessian(u, t, |e, h| self.add_element(e, h, values, sign));
    }

    /// Assembles a matrix the Hessian dominates: on a sparsified pattern
    /// each dropped block's `|B|_F` is *subtracted* from both ends'
    /// diagonals, giving `H` minus the PSD `[[|B| I, B], [B^T, |B| I]]`;
    /// on the exact pattern, `H` itself. A plain Cholesky of it succeeding
    /// proves `H` positive definite.
    pub fn assemble_below(&self, model: &Model, u: &[f64], t: f64, values: &mut [f64]) {
        self.assemble_signed(model, u, t, values, -1.0);
    }

    /// Assembles a matrix the Hessian dominates *without bending* (on a
    /// sparsified pattern): the bonds' and dipoles' Hessians, and for each
    /// bending triplet minus its bound `c` times the path Laplacian of its
    /// nodes ([`Model::bend_floors`]), which has no end-to-end coupling.
    /// Where stretching alone holds the network (a complete lattice), its
    /// Cholesky proves `H` positive definite even at strong bending, where
    /// [`Pattern::assemble_below`]'s bound fails: its `|B|_F ~ kappa` per
    /// triplet on the diagonals exceeds the softest mode (L = 64 p = 1 at
    /// kappa_tilde 1e-3), while `c ~ kappa theta` on a Laplacian barely
    /// touches the long waves. Returns false (the values are then no
    /// bound) if a triplet's bound is not finite (a bond of length 0).
    pub fn assemble_stretch_below(
        &self,
        model: &Model,
        u: &[f64],
        t: f64,
        values: &mut [f64],
    ) -> bool {
        values.iter_mut().for_each(|v| *v = 0.0);
        model.for_each_pair_hessian(u, t, |e, h| self.scatter_element(e, h, values));
        let mut finite = true;
        let nb = model.bonds.len();
        // The path Laplacian of (j, i, k), node by node.
        const PATH: [[f64; 3]; 3] = [[1.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 1.0]];
        let mut h6 = [0.0; 36];
        model.bend_floors(u, |k, c| {
            finite &= c.is_finite();
            for (a, row) in PATH.iter().enumerate() {
                for (b, &m) in row.iter().enumerate() {
                    for p in 0..2 {
                        h6[6 * (2 * a + p) + 2 * b + p] = -c * m;
                    }
                }
            }
            self.scatter_element(nb + k, &h6, values);
        });
        finite
    }

    /// Assembles into two patterns of the same model at once (each local
    /// Hessian is computed once).
    pub fn assemble_two(
        &self,
        values: &mut [f64],
        other: &Pattern,
        other_values: &mut [f64],
        model: &Model,
        u: &[f64],
        t: f64,
    ) {
        // Both split at the same column: an element's entries fall on the
        // same side in both (its diagonal entries are in both patterns).
        if let (Some(h), Some(_)) = (&self.halves, &other.halves) {
            let (cut, other_cut) = (self.col_ptr[h.col] as usize, other.col_ptr[h.col] as usize);
            let (lo, hi) = values.split_at_mut(cut);
            let (olo, ohi) = other_values.split_at_mut(other_cut);
            let part =
                |list: &[u32], part: &mut [f64], base: usize, opart: &mut [f64], obase: usize| {
                    part.fill(0.0);
                    opart.fill(0.0);
                    model.for_each_hessian_of(list, u, t, |e, h| {
                        self.add_element_part(e, h, part, base, 1.0);
                        other.add_element_part(e, h, opart, obase, 1.0);
                    });
                };
            crate::pair::join(
                || part(&h.lists[0], lo, 0, olo, 0),
                || part(&h.lists[1], hi, cut, ohi, other_cut),
            );
            return;
        }
        values.iter_mut().for_each(|v| *v = 0.0);
        other_values.iter_mut().for_each(|v| *v = 0.0);
        model.for_each_hessian(u, t, |e, h| {
            self.add_element(e, h, values, 1.0);
            other.add_element(e, h, other_values, 1.0);
        });
    }

    /// Adds element `e`'s local Hessian `h` into `values`, a dropped
    /// block's `|B|_F` onto its diagonals with the sign `compensate`.
    #[inline]
    fn add_element(&self, e: usize, h: &[f64], values: &mut [f64], compensate: f64) {
        self.add_element_part(e, h, values, 0, compensate);
    }

    /// [`Pattern::add_element`] into `part`, the values from position
    /// `base` on, skipping the entries outside it.
    #[inline]
    fn add_element_part(
        &self,
        e: usize,
        h: &[f64],
        part: &mut [f64],
        base: usize,
        compensate: f64,
    ) {
        for (local, p) in self.entries(e) {
            if let Some(v) = part.get_mut((p as usize).wrapping_sub(base)) {
                *v += h[local as usize];
            }
        }
        if self.dropped.contains(&e) {
            // ±|B|_F of the dropped (j, k) block onto both diagonals.
            let fro = compensate * dropped_norm(h);
            for p in self.dropped_diag[e - self.dropped.start] {
                if p != NONE {
                    if let Some(v) = part.get_mut((p as usize).wrapping_sub(base)) {
                        *v += fro;
                    }
                }
            }
        }
    }

    /// Adds element `e`'s local Hessian `h` into `values`, the entries
    /// this pattern keeps.
    #[inline]
    fn scatter_element(&self, e: usize, h: &[f64], values: &mut [f64]) {
        for (local, p) in self.entries(e) {
            values[p as usize] += h[local as usize];
        }
    }

    /// Element `e`'s `(local entry, value position)` pairs.
    #[inline]
    fn entries(&self, e: usize) -> impl Iterator<Item = (u8, u32)> + '_ {
        let r = self.offset[e]..self.offset[e + 1];
        self.local[r.clone()]
            .iter()
            .copied()
            .zip(self.pos[r].iter().copied())
    }

    /// `y = H x` for the symmetric matrix whose lower triangle is `values`.
    /// Each column's diagonal is its first entry (`build`), so the inner
    /// loop has no test; slices fix the bounds once per column (at L = 256
    /// p = 0.8 this product was ~8 % of the solve's perf samples).
    pub fn matvec(&self, values: &[f64], x: &[f64], y: &mut [f64]) {
        let n = self.n;
        let (x, y) = (&x[..n], &mut y[..n]);
        y.fill(0.0);
        if self.paired {
            // A node's two columns in one pass over their shared rows (half
            // the index and `y` traffic): each sum in the same order as
            // column by column, so the same bits. L = 64 p = 0.8 kappa_tilde
            // 1e-6: `solve_ms` 85.7 -> 80.2 (min of 7).
            for c in (0..n).step_by(2) {
                let (lo, mid, hi) = (
                    self.col_ptr[c] as usize,
                    self.col_ptr[c + 1] as usize,
                    self.col_ptr[c + 2] as usize,
                );
                let (x0, x1) = (x[c], x[c + 1]);
                let v01 = values[lo + 1];
                let mut acc0 = values[lo] * x0;
                y[c + 1] += v01 * x0;
                acc0 += v01 * x1;
                let mut acc1 = values[mid] * x1;
                let rows = &self.row_idx[mid + 1..hi];
                let (v0, v1) = (&values[lo + 2..mid], &values[mid + 1..hi]);
                for ((&r, &a), &b) in rows.iter().zip(v0).zip(v1) {
                    let r = r as usize;
                    let xr = x[r];
                    y[r] = (y[r] + a * x0) + b * x1;
                    acc0 += a * xr;
                    acc1 += b * xr;
                }
                y[c] += acc0;
                y[c + 1] += acc1;
            }
            return;
        }
        for c in 0..n {
            let (lo, hi) = (self.col_ptr[c] as usize, self.col_ptr[c + 1] as usize);
            debug_assert_eq!(self.row_idx[lo] as usize, c);
            let xc = x[c];
            let mut acc = values[lo] * xc;
            for (&r, &v) in self.row_idx[lo + 1..hi].iter().zip(&values[lo + 1..hi]) {
                let r = r as usize;
                y[r] += v * xc;
                acc += v * x[r];
            }
            y[c] += acc;
        }
    }

    /// Value positions of the diagonal entries: each column's first
    /// (`build`).
    fn diag(&self) -> &[u32] {
        &self.col_ptr[..self.n]
    }

    /// Largest diagonal entry (the scale for regularisation).
    pub fn max_diag(&self, values: &[f64]) -> f64 {
        self.diag()
            .iter()
            .map(|&p| values[p as usize].abs())
            .fold(0.0, f64::max)
    }

    /// Adds `shift` to every diagonal entry.
    pub fn shift_diag(&self, values: &mut [f64], shift: f64) {
        for &p in self.diag() {
            values[p as usize] += shift;
        }
    }
}

/// Below this many dofs [`Ordering::Auto`] is AMD without trying nested
/// dissection (L = 32: one numeric factorisation saves ~2 ms of 10, about
/// what the second ordering and symbolic analysis cost).
const AUTO_MIN_DOFS: usize = 4096;

/// [`Ordering::Auto`] keeps AMD without trying nested dissection on a node
/// graph sparser than this mean degree (neighbours per node; a complete
/// lattice's exact pattern has 12, p = 0.67 ~6.8, p = 0.8 ~8.7) for a
/// system of `n` dofs: sparse, tree-like networks have cheap low-degree
/// eliminations that geometric separators cut through, and the larger the
/// lattice the denser the network from which dissection wins. Nested
/// dissection's flops over AMD's on exact patterns (`degree_table`, seeds
/// 1-2): below degree 7.3 1.04-1.75x at L = 32-128, from 7.9 0.57-1.10x;
/// at L = 256 1.07-1.14x at degree 6.5-6.8 and 0.70-0.97x from 7.1. The
/// dissection and the flop counts cost 4.1-4.7 ms of a solve's
/// `symbolic_ms` at L = 64 (p = 0.67 kappa_tilde 1e-2: 4.1 of the 6.5 ms
/// ordering in a 12.7 ms `symbolic_ms`), a third of a numeric
/// factorisation, for nothing below these degrees.
/// Above L = 256 (unmeasured) both are always tried.
fn sparse_degree(n: usize) -> f64 {
    match n {
        n if n <= 2 * 128 * 128 => 7.5,
        n if n <= 2 * 256 * 256 => 6.9,
        _ => 0.0,
    }
}

/// The ordering [`Ordering::Auto`] keeps on a complete lattice's exact
/// pattern of `n` dofs, without analysing the other one: nested dissection
/// from `AUTO_MIN_DOFS` on (there it had 0.33-0.67x AMD's flops at every L
/// measured, 20-96: `FIBERNET_ORDER_P=1 ... --ignored leaf_table`), AMD
/// below, as `Auto` itself.
pub fn complete_lattice_ordering(n: usize) -> Ordering {
    if n < AUTO_MIN_DOFS {
        Ordering::Amd
    } else {
        Ordering::NestedDissection
    }
}

/// A fill-reducing ordering of the factor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Ordering {
    /// Both below, keeping the one with the smaller factor (the default).
    #[default]
    Auto,
    /// Approximate minimum degree on the node graph.
    Amd,
    /// Geometric nested dissection of the periodic lattice
    /// ([`crate::ordering::nested_dissection`]).
    NestedDissection,
}

/// The largest buffer [`HugeBuf`] puts on huge pages. Huge pages come from
/// the kernel's large free blocks, and in a VM that reports free memory to
/// its host (this machine: Firecracker, free page reporting at order 11)
/// those are the blocks the host has taken back: touching them first waits
/// for the host to back them again. Fresh processes here (`mmap`, `madvise`,
/// `memset`, 4 s apart): up to 32 MiB, huge pages 3.7-4.4 GB/s against
/// 0.5-2.3 GB/s for 4 KiB pages; from 64 MiB, 100-120 MB/s against
/// 1.0-1.3 GB/s. Smaller buffers can be cold too, less often: one of four
/// L = 96 p = 1 solves (a 14.5 MB factor) took 142 ms in its
/// factorisation against 22-33 ms; over eight interleaved runs the advice
/// still gave the lower median there (23 against 26 ms). A solve's wall time (min of 3 interleaved runs, advising
/// every buffer -> this bound; same counts): L = 256 p = 0.8 kappa_tilde
/// 1e-6 21.2 -> 18.2 s (the sparsified factor and the final check's exact
/// one, 30M nonzeros), p = 1 3.50 -> 2.14 s, L = 128 p = 0.8 1.84 ->
/// 1.51 s; L = 64 unchanged (its factors are under 6 MB).
const HUGE_PAGES_MAX: usize = 32 << 20;

/// A zeroed buffer of `len` values for a factor, backed by transparent
/// huge pages where it can be (Linux, where they are on `madvise`): a
/// factor's values are written once per factorisation, and their first
/// touch otherwise takes a page fault per 4 KiB, which in a virtual machine
/// cost ~6 % of an L = 64 p = 1 kappa_tilde 1e-2 solve (`perf`: 41 of its
/// 691 samples in the factor's page faults). From 2 MiB up to
/// [`HUGE_PAGES_MAX`] it is allocated on a 2 MiB boundary in whole 2 MiB
/// pages ([`huge_layout`]) and advised before its first touch: advice on a
/// vector could cover only the whole pages inside its allocation, which
/// starts off the boundary (of the 5.2 MB f32 copy of an L = 64 p = 0.8
/// factor, one or two pages, and its 4 KiB faults were 773 of that solve's
/// 3100; with this buffer the solve's page faults went 4469 -> 3181).
/// Other sizes are allocated as a vector's would be. Advice only: nothing
/// changes where it is declined.
pub(crate) struct HugeBuf<T: Copy> {
    ptr: std::ptr::NonNull<T>,
    len: usize,
    layout: std::alloc::Layout,
}

// SAFETY: a HugeBuf owns its values alone, as a Vec does.
unsafe impl<T: Copy + Send> Send for HugeBuf<T> {}
// SAFETY: shared access only reads, as for a Vec.
unsafe impl<T: Copy + Sync> Sync for HugeBuf<T> {}

/// Types whose all-zero bits are a value (0.0): what [`HugeBuf::zeroed`]
/// may hold.
pub(crate) trait ZeroBits: Copy {}
impl ZeroBits for f32 {}
impl ZeroBits for f64 {}

impl<T: ZeroBits> HugeBuf<T> {
    /// `len` values of all-zero bits (0.0).
    pub(crate) fn zeroed(len: usize) -> Self {
        let size = len * std::mem::size_of::<T>();
        if size == 0 {
            return HugeBuf {
                ptr: std::ptr::NonNull::dangling(),
                len,
                layout: std::alloc::Layout::new::<()>(),
            };
        }
        let huge = huge_layout(size).filter(|_| cfg!(target_os = "linux"));
        let layout = huge
            .or_else(|| std::alloc::Layout::array::<T>(len).ok())
            .expect("a factor's size fits a layout");
        let huge = huge.is_some();
        // SAFETY: the layout's size is not zero. Off huge pages, a zeroed
        // allocation (a large one is the kernel's zero pages, untouched
        // until the factorisation writes them).
        let raw = unsafe {
            if huge {
                std::alloc::alloc(layout)
            } else {
                std::alloc::alloc_zeroed(layout)
            }
        };
        let Some(ptr) = std::ptr::NonNull::new(raw as *mut T) else {
            std::alloc::handle_alloc_error(layout)
        };
        if huge {
            #[cfg(target_os = "linux")]
            // SAFETY: advice on pages of this allocation alone; it reads and
            // writes no memory and its failure is harmless.
            unsafe {
                libc::madvise(raw as *mut libc::c_void, layout.size(), libc::MADV_HUGEPAGE);
            }
            // SAFETY: `raw` holds `size` writable bytes; zero bits are a
            // value of `T` (`ZeroBits`). The first touch, after the advice.
            unsafe { std::ptr::write_bytes(raw, 0, size) };
        }
        HugeBuf { ptr, len, layout }
    }
}

impl<T: Copy> Drop for HugeBuf<T> {
    fn drop(&mut self) {
        if self.layout.size() > 0 {
            // SAFETY: allocated in `zeroed` with this layout.
            unsafe { std::alloc::dealloc(self.ptr.as_ptr() as *mut u8, self.layout) };
        }
    }
}

impl<T: Copy> std::ops::Deref for HugeBuf<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        // SAFETY: `len` initialised values at `ptr` (or none, dangling).
        unsafe { std::slice::from_raw_parts(self.ptr.as_ptr(), self.len) }
    }
}

impl<T: Copy> std::ops::DerefMut for HugeBuf<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        // SAFETY: as for `deref`, and `&mut self` is unique.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.as_ptr(), self.len) }
    }
}

/// The layout of a [`HugeBuf`] of `size` bytes on huge pages: whole 2 MiB
/// pages on a 2 MiB boundary, from one page up to [`HUGE_PAGES_MAX`].
fn huge_layout(size: usize) -> Option<std::alloc::Layout> {
    const HUGE: usize = 2 << 20;
    (HUGE..=HUGE_PAGES_MAX)
        .contains(&size)
        .then(|| std::alloc::Layout::from_size_align(size.next_multiple_of(HUGE), HUGE).ok())
        .flatten()
}

/// A node elimination order expanded to dofs (node `v` owns `2v, 2v+1`):
/// `(fwd, inv)`.
fn expand(perm: &[u32], n: usize) -> (Vec<u32>, Vec<u32>) {
    let mut fwd = vec![0u32; n];
    let mut inv = vec![0u32; n];
    for (k, &node) in perm.iter().enumerate() {
        for x in 0..2 {
            fwd[2 * k + x] = 2 * node + x as u32;
        }
    }
    for (k, &f) in fwd.iter().enumerate() {
        inv[f as usize] = k as u32;
    }
    (fwd, inv)
}

/// `x <- F^-1 x` for the factor values `l` over `symbolic`, `L D L^T` if
/// `ldlt` else `L L^T`: one body for the f64 factor and its f32 copy.
fn solve_factor<T: faer::traits::ComplexField>(
    symbolic: &SymbolicCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: MatMut<'_, T>,
    stack: &mut MemStack,
) {
    if ldlt {
        LdltRef::<'_, u32, T>::new(symbolic, l).solve_in_place_with_conj(
            Conj::No,
            x,
            Par::Seq,
            stack,
        );
    } else {
        LltRef::<'_, u32, T>::new(symbolic, l).solve_in_place_with_conj(
            Conj::No,
            x,
            Par::Seq,
            stack,
        );
    }
}

/// A symbolic analysis and how a matrix over its pattern enters it.
pub struct Analysis {
    symbolic: SymbolicCholesky<u32>,
    ordering: Ordering,
    /// With a node order, the pattern permuted into elimination order once
    /// (the symbolic analysis is of it, unpermuted), so that a numeric
    /// factorisation only moves values: faer would otherwise permute the
    /// matrix, indices and all, every time (~4 % of a near-rigid solve).
    permuted: Option<Permuted>,
    /// The supernodes split for two threads' solves, where that pays.
    split: Option<Split>,
    /// The supernodes split for two threads' factorisations, where that
    /// pays (only with `permuted`: the split factorisation reads the
    /// matrix in elimination order).
    plan: Option<crate::factor::Plan>,
}

/// A lower CSC pattern in elimination order.
struct Permuted {
    /// Dof at elimination position `k`.
    fwd: Vec<u32>,
    col_ptr: Vec<u32>,
    row_idx: Vec<u32>,
    /// Position in the permuted values of each original value.
    dest: Vec<u32>,
}

impl Permuted {
    /// The values of `p` (as [`Permuted::new`] took it) in this order.
    fn permute(&self, values: &[f64], out: &mut [f64]) {
        for (&v, &d) in values.iter().zip(&self.dest) {
            out[d as usize] = v;
        }
    }

    /// `p`'s lower triangle with dof `fwd[k]` renumbered `k` (entry (r, c)
    /// goes to (inv[r], inv[c]), swapped into the lower triangle), rows
    /// sorted within each column.
    fn new(p: &Pattern, fwd: Vec<u32>, inv: &[u32]) -> Permuted {
        let n = p.n;
        let nnz = p.row_idx.len();
        let target = |c: usize, k: usize| {
            let (a, b) = (inv[p.row_idx[k] as usize], inv[c]);
            (a.min(b), a.max(b))
        };
        // Two counting passes and no sort: the entries bucketed by target
        // row, then dealt out row by row into their target columns, so
        // each column's rows arrive ascending. (Sorting each column took
        // twice as long: L = 64 exact patterns, best of 30, p = 1 1.85 ->
        // 0.96 ms, p = 0.8 1.42 -> 0.75, p = 0.67 1.10 -> 0.60.)
        let mut col_ptr = vec![0u32; n + 1];
        let mut row_ptr = vec![0u32; n + 1];
        for c in 0..n {
            for k in p.col_ptr[c] as usize..p.col_ptr[c + 1] as usize {
                let (col, row) = target(c, k);
                col_ptr[col as usize + 1] += 1;
                row_ptr[row as usize + 1] += 1;
            }
        }
        for c in 0..n {
            col_ptr[c + 1] += col_ptr[c];
            row_ptr[c + 1] += row_ptr[c];
        }
        // By target row: (target column, source entry).
        let mut by_row = vec![(0u32, 0u32); nnz];
        for c in 0..n {
            for k in p.col_ptr[c] as usize..p.col_ptr[c + 1] as usize {
                let (col, row) = target(c, k);
                let at = &mut row_ptr[row as usize];
                by_row[*at as usize] = (col, k as u32);
                *at += 1;
            }
        }
        // `row_ptr[r]` is now where row r's bucket ends.
        let mut next = col_ptr.clone();
        let mut row_idx = vec![0u32; nnz];
        let mut dest = vec![0u32; nnz];
        let mut start = 0;
        for (row, &end) in row_ptr[..n].iter().enumerate() {
            for &(col, k) in &by_row[start..end as usize] {
                let at = &mut next[col as usize];
                row_idx[*at as usize] = row as u32;
                dest[k as usize] = *at;
                *at += 1;
            }
            start = end as usize;
        }
        Permuted {
            fwd,
            col_ptr,
            row_idx,
            dest,
        }
    }
}

/// The elimination order a symbolic factorisation is given.
enum Order<'a> {
    /// faer's AMD on the dof graph.
    Amd,
    /// A node order (expanded to dofs): the ordering tables' analyses.
    #[cfg_attr(not(test), allow(dead_code))]
    Nodes(&'a [u32]),
    /// The pattern is already in elimination order.
    Identity,
}

/// The analysis of `p`: in the node order `perm`, on `p` permuted once
/// ([`Permuted`]); without one (dofs not in node pairs), faer's AMD.
fn analysis(p: &Pattern, perm: Option<&[u32]>, ordering: Ordering) -> Result<Analysis, String> {
    let Some(perm) = perm else {
        let symbolic = symbolic_of(p.n, &p.col_ptr, &p.row_idx, Order::Amd)?;
        return Ok(Analysis {
            split: split_of(&symbolic),
            symbolic,
            ordering: Ordering::Amd,
            permuted: None,
            plan: None,
        });
    };
    let (fwd, inv) = expand(perm, p.n);
    let permuted = Permuted::new(p, fwd, &inv);
    // Unpermuted, faer's symbolic analysis reads the *upper* triangle (it
    // only converts when it permutes); the numeric one reads the lower.
    let (col_ptr, row_idx) = transpose(p.n, &permuted.col_ptr, &permuted.row_idx);
    let symbolic = symbolic_of(p.n, &col_ptr, &row_idx, Order::Identity)?;
    Ok(Analysis {
        split: split_of(&symbolic),
        plan: plan_of(&symbolic),
        symbolic,
        ordering,
        permuted: Some(permuted),
    })
}

/// Factors of fewer values are solved by one thread (the patches' and
/// small networks'): a hand-off to another thread took 12-20 us here (a
/// channel round trip), and no split below this was measured to pay.
const SPLIT_MIN_VALUES: usize = 100_000;
/// A split serves if its estimated time is below this share of one
/// thread's ([`Split::new`]).
const SPLIT_GAIN: f64 = 0.8;

/// Factorisations of fewer values are made by one thread, as solves are.
/// Not tuned: `split_factor_table` shows a gain below it too (L = 24
/// p = 0.8 sparsified, 46K values), not tried in the solver.
const FACTOR_SPLIT_MIN_VALUES: usize = 100_000;
/// A factorisation's split serves if its estimated time is below this
/// share of one thread's ([`crate::factor::Plan::new`]). The estimate (in
/// flops) is pessimistic: at 0.8, as for the solves, all but one of
/// `split_factor_table`'s eight L = 64 factors went unsplit (estimates
/// 0.79-0.89), where two threads took 0.75-0.85 of one's time (before the
/// column cuts).
const FACTOR_SPLIT_GAIN: f64 = 0.95;

fn plan_of(symbolic: &SymbolicCholesky<u32>) -> Option<crate::factor::Plan> {
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) => Some(crate::factor::Plan::new(
            sn,
            (symbolic.len_val() >= FACTOR_SPLIT_MIN_VALUES).then_some(FACTOR_SPLIT_GAIN),
        )),
        _ => None,
    }
}

fn split_of(symbolic: &SymbolicCholesky<u32>) -> Option<Split> {
    match symbolic.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) if symbolic.len_val() >= SPLIT_MIN_VALUES => {
            Split::new(sn, SPLIT_GAIN)
        }
        _ => None,
    }
}

/// The transpose of an `n x n` CSC pattern (rows come out sorted).
fn transpose(n: usize, col_ptr: &[u32], row_idx: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let mut ptr = vec![0u32; n + 1];
    for &r in row_idx {
        ptr[r as usize + 1] += 1;
    }
    for c in 0..n {
        ptr[c + 1] += ptr[c];
    }
    let mut next = ptr.clone();
    let mut idx = vec![0u32; row_idx.len()];
    for c in 0..n {
        for &r in &row_idx[col_ptr[c] as usize..col_ptr[c + 1] as usize] {
            idx[next[r as usize] as usize] = c as u32;
            next[r as usize] += 1;
        }
    }
    (ptr, idx)
}

fn symbolic_of(
    n: usize,
    col_ptr: &[u32],
    row_idx: &[u32],
    order: Order,
) -> Result<SymbolicCholesky<u32>, String> {
    let sym = SymbolicSparseColMatRef::new_checked(n, n, col_ptr, None, row_idx);
    // Always supernodal: faer's automatic choice picks simplicial for the
    // sparsest (small, diluted) systems, which then factor ~3x slower
    // (L = 32, p = 0.8, sparsified: 4.5 ms against 1.3 ms); elsewhere
    // supernodal is 3-20x faster and is what the choice picks anyway.
    let params = CholeskySymbolicParams {
        supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
        ..Default::default()
    };
    let res = match order {
        Order::Nodes(perm) => {
            let (fwd, inv) = expand(perm, n);
            let perm = faer::perm::PermRef::new_checked(&fwd, &inv, n);
            factorize_symbolic_cholesky(sym, Side::Lower, SymmetricOrdering::Custom(perm), params)
        }
        Order::Amd => factorize_symbolic_cholesky(sym, Side::Lower, SymmetricOrdering::Amd, params),
        Order::Identity => {
            factorize_symbolic_cholesky(sym, Side::Lower, SymmetricOrdering::Identity, params)
        }
    };
    res.map_err(|e| format!("symbolic factorisation failed: {e:?}"))
}

/// Symbolic analyses shared across solves in this process. Off unless
/// switched on ([`share_symbolic`]): the service and `fibernet sweep` turn
/// it on; `solve` and `bench` leave it off, so each measurement pays its
/// own analysis. Two stores: whole analyses keyed by the whole pattern
/// (repeats, load-independent sweeps: force, kappa, solver settings), and
/// node orders keyed by the pattern's network part (every dipole placement
/// on one network, e.g. a study's pair solves), after which one symbolic
/// analysis remains. Both keys include what the ordering reads (node map,
/// lattice side, requested ordering), orders are decided on the network
/// part alone and analyses are deterministic: a hit changes no number.
pub mod shared {
    use super::{Analysis, Ordering, Pattern};
    use std::sync::atomic::{AtomicBool, AtomicU64, Ordering as Mem};
    use std::sync::{Arc, Mutex};

    /// What a stored value is found by: sizes, the requested ordering, and
    /// the CSC arrays and node map it was computed from.
    type Key = (usize, usize, Ordering, Vec<u32>, Vec<u32>, Vec<u32>);

    /// Entries kept per store (least recently used dropped first): a study
    /// touches a few networks at a time, and each costs about its factor's
    /// structure in memory.
    const CAPACITY: usize = 16;

    /// A small LRU map from [`Key`] to shared values, with a hit count.
    struct Store<V> {
        entries: Mutex<Vec<(Key, Arc<V>)>>,
        hits: AtomicU64,
        misses: AtomicU64,
    }

    impl<V> Store<V> {
        const fn new() -> Self {
            Store {
                entries: Mutex::new(Vec::new()),
                hits: AtomicU64::new(0),
                misses: AtomicU64::new(0),
            }
        }

        fn clear(&self) {
            self.entries
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clear();
        }

        /// The value for `key`, computed by `make` (outside the lock:
        /// concurrent workers on different networks must not wait for each
        /// other) when absent or when sharing is off.
        fn get_or_insert(
            &self,
            key: impl Fn() -> Key,
            matches: impl Fn(&Key) -> bool,
            make: impl FnOnce() -> Result<V, String>,
        ) -> Result<Arc<V>, String> {
            if !ON.load(Mem::SeqCst) {
                return make().map(Arc::new);
            }
            {
                let mut entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
                if let Some(i) = entries.iter().position(|(k, _)| matches(k)) {
                    let e = entries.remove(i);
                    let value = e.1.clone();
                    entries.push(e);
                    self.hits.fetch_add(1, Mem::SeqCst);
                    return Ok(value);
                }
            }
            let value = Arc::new(make()?);
            self.misses.fetch_add(1, Mem::SeqCst);
            let mut entries = self.entries.lock().unwrap_or_else(|e| e.into_inner());
            if !entries.iter().any(|(k, _)| matches(k)) {
                if entries.len() == CAPACITY {
                    entries.remove(0);
                }
                entries.push((key(), value.clone()));
            }
            Ok(value)
        }
    }

    static ON: AtomicBool = AtomicBool::new(false);
    /// Whole analyses, keyed by the whole pattern.
    static ANALYSES: Store<Analysis> = Store::new();
    /// Node orders, keyed by the network part of a pattern: every placement
    /// of dipoles on one network (a study's pair solves) shares one.
    static ORDERS: Store<(Vec<u32>, Ordering)> = Store::new();

    /// Turns sharing on or off (off clears the stores).
    pub fn share_symbolic(on: bool) {
        ON.store(on, Mem::SeqCst);
        if !on {
            ANALYSES.clear();
            ORDERS.clear();
        }
    }

    /// Whole-analysis `(hits, misses)` since the process started (misses
    /// count only analyses done while sharing is on).
    pub fn stats() -> (u64, u64) {
        (
            ANALYSES.hits.load(Mem::SeqCst),
            ANALYSES.misses.load(Mem::SeqCst),
        )
    }

    /// Node-order hits since the process started.
    pub fn ordering_hits() -> u64 {
        ORDERS.hits.load(Mem::SeqCst)
    }

    fn key_of(p: &Pattern, ordering: Ordering, col_ptr: &[u32], row_idx: &[u32]) -> Key {
        (
            p.n,
            p.side,
            ordering,
            col_ptr.to_vec(),
            row_idx.to_vec(),
            p.node_of.clone(),
        )
    }

    fn same(k: &Key, p: &Pattern, ordering: Ordering, col_ptr: &[u32], row_idx: &[u32]) -> bool {
        k.0 == p.n
            && k.1 == p.side
            && k.2 == ordering
            && k.3 == col_ptr
            && k.4 == row_idx
            && k.5 == p.node_of
    }

    pub(super) fn get_or_insert(
        p: &Pattern,
        ordering: Ordering,
        analyse: impl FnOnce() -> Result<Analysis, String>,
    ) -> Result<Arc<Analysis>, String> {
        ANALYSES.get_or_insert(
            || key_of(p, ordering, &p.col_ptr, &p.row_idx),
            |k| same(k, p, ordering, &p.col_ptr, &p.row_idx),
            analyse,
        )
    }

    pub(super) fn ordering_or_insert(
        p: &Pattern,
        ordering: Ordering,
        choose: impl FnOnce() -> Result<(Vec<u32>, Ordering), String>,
    ) -> Result<Arc<(Vec<u32>, Ordering)>, String> {
        ORDERS.get_or_insert(
            || key_of(p, ordering, &p.net_col_ptr, &p.net_row_idx),
            |k| same(k, p, ordering, &p.net_col_ptr, &p.net_row_idx),
            choose,
        )
    }
}

/// See [`Cholesky::factor_flops`].
fn flops(s: &SymbolicCholesky<u32>) -> f64 {
    match s.raw() {
        SymbolicCholeskyRaw::Supernodal(sn) => (0..sn.n_supernodes())
            .map(|k| {
                let w = (sn.supernode_end()[k] - sn.supernode_begin()[k]) as f64;
                let m = sn.supernode(k).pattern().len() as f64;
                w * w * w / 3.0 + m * w * w + m * m * w
            })
            .sum(),
        SymbolicCholeskyRaw::Simplicial(si) => si
            .col_ptr()
            .windows(2)
            .map(|c| {
                let c = (c[1] - c[0]) as f64 - 1.0;
                c * c
            })
            .sum(),
    }
}

/// The matrix `values` over `p` as the analysis takes it: permuted into
/// `scratch` when the analysis is of the permuted pattern.
/// The numeric factorisation by [`crate::factor`] where the analysis has
/// a split for it: whether it succeeded; None where it does not serve.
fn split_factor(
    an: &Analysis,
    mat: SparseColMatRef<'_, u32, f64>,
    kind: crate::factor::Kind,
    l: &mut [f64],
    w: &mut [crate::factor::Scratch; 2],
) -> Option<bool> {
    let plan = an.plan.as_ref()?;
    let SymbolicCholeskyRaw::Supernodal(sn) = an.symbolic.raw() else {
        return None;
    };
    an.permuted.as_ref()?;
    let sym = mat.symbolic();
    crate::factor::factor(
        sn,
        plan,
        sym.col_ptr(),
        sym.row_idx(),
        mat.val(),
        kind,
        l,
        w,
    )
    .map(|(r, _)| r.is_ok())
}

fn matrix<'b>(
    an: &'b Analysis,
    p: &'b Pattern,
    values: &'b [f64],
    scratch: &'b mut [f64],
) -> SparseColMatRef<'b, u32, f64> {
    match &an.permuted {
        Some(pm) => {
            pm.permute(values, scratch);
            let sym =
                SymbolicSparseColMatRef::new_checked(p.n, p.n, &pm.col_ptr, None, &pm.row_idx);
            SparseColMatRef::new(sym, scratch)
        }
        None => {
            let sym = SymbolicSparseColMatRef::new_checked(p.n, p.n, &p.col_ptr, None, &p.row_idx);
            SparseColMatRef::new(sym, values)
        }
    }
}

/// Flops per factor nonzero below which `factor_abs` is ours
/// ([`supernodal_ldlt`]), not faer's: sparse factors of narrow supernodes,
/// where faer's general kernels cost more in dispatch than in flops
/// (`own_ldlt_table`: ours 0.67-0.80x faer's time at 21-31 flops per
/// nonzero, 1.05-1.66x from 52). The solver's patches on L = 64
/// kappa_tilde 1e-6 (~750 dofs, ~110 supernodes of ~7 columns, ~25K factor
/// nonzeros at p = 0.67, ~26 flops each): 0.18 ms a factorisation against
/// faer's 0.24 (p = 0.48, ~370 dofs: 0.043 against 0.069).
const OWN_LDLT_FLOPS: f64 = 40.0;

/// Whether `factor_abs` of a permuted analysis is ours ([`OWN_LDLT_FLOPS`]).
fn own_ldlt(symbolic: &SymbolicCholesky<u32>) -> bool {
    flops(symbolic) < OWN_LDLT_FLOPS * symbolic.len_val() as f64
}

/// A reusable sparse Cholesky factor over one pattern.
pub struct Cholesky {
    /// Shared with every factor of the same pattern ([`shared`]).
    analysis: std::sync::Arc<Analysis>,
    l_values: HugeBuf<f64>,
    /// The matrix's values in elimination order, and the right-hand side
    /// ([`Permuted`]).
    permuted_values: Vec<f64>,
    permuted_rhs: Vec<f64>,
    factor_buf: MemBuffer,
    solve_buf: MemBuffer,
    /// True when `l_values` holds a valid factor.
    pub valid: bool,
    /// The factor is `L |D| L^T` ([`Cholesky::factor_abs`]), not `L L^T`.
    ldlt: bool,
    /// Positions in `l_values` of the negative pivots `factor_abs` counted
    /// (beyond its floor; those at the floor are flipped too but are zero
    /// modes), with their flipped values.
    negative_pivots: Vec<(usize, f64)>,
    /// An f32 copy of the factor for [`Cholesky::solve_single`],
    /// made on first use (`single_valid`).
    l_single: HugeBuf<f32>,
    /// Scratch of the supernodal solves ([`supernodal_solve`]) in each
    /// precision.
    solve_scratch: Vec<f64>,
    solve_scratch_single: Vec<f32>,
    /// The second thread's copy of the right-hand side and its scratch
    /// ([`split_solve`]).
    split_x: Vec<f64>,
    split_scratch: Vec<f64>,
    split_scratch_single: Vec<f32>,
    single_valid: bool,
    /// `factor_abs` by [`supernodal_ldlt`] instead of faer's
    /// ([`OWN_LDLT_FLOPS`]).
    own_ldlt: bool,
    ldlt_scratch: LdltScratch,
    /// The two threads' scratch of a split factorisation.
    factor_scratch: [crate::factor::Scratch; 2],
}

/// How a numeric factorisation went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FactorKind {
    /// Plain Cholesky succeeded: the matrix is positive definite.
    Exact,
    /// Pivots at or below the threshold were replaced (a modified Cholesky):
    /// the matrix is singular or indefinite; the factor is of a nearby
    /// positive definite matrix.
    Regularised,
}

impl Cholesky {
    /// The factor with the default ordering ([`Ordering::Auto`]).
    pub fn new(p: &Pattern) -> Result<Cholesky, String> {
        Self::with_ordering(p, Ordering::Auto)
    }

    /// The factor with a given fill-reducing ordering. Orderings act on
    /// nodes, not dofs: each node's two dofs stay adjacent, which gives
    /// denser supernodes and less fill than ordering the dof graph. `Auto`
    /// computes the AMD and the nested-dissection symbolic factorisations
    /// (cheap next to one numeric factorisation) and keeps the one with
    /// fewer operations ([`Cholesky::factor_flops`]).
    pub fn with_ordering(p: &Pattern, ordering: Ordering) -> Result<Cholesky, String> {
        let analysis = shared::get_or_insert(p, ordering, || Self::analyse(p, ordering))?;
        Ok(Self::from_analysis(p, analysis))
    }

    /// The factor with AMD, its analysis neither taken from nor put in the
    /// shared store: the solver's patches (`solver::patch`) are many small
    /// one-off patterns that would only crowd out the networks' entries.
    pub fn unshared_amd(p: &Pattern) -> Result<Cholesky, String> {
        let order = if p.node_of.is_empty() {
            None
        } else {
            Some(p.node_order(Ordering::Amd)?)
        };
        let analysis = analysis(p, order.as_deref(), Ordering::Amd)?;
        Ok(Self::from_analysis(p, std::sync::Arc::new(analysis)))
    }

    fn from_analysis(p: &Pattern, analysis: std::sync::Arc<Analysis>) -> Cholesky {
        let symbolic = &analysis.symbolic;
        let factor_buf = MemBuffer::new(
            symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .or(symbolic.factorize_numeric_ldlt_scratch::<f64>(Par::Seq, Default::default())),
        );
        let solve_buf = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        let l_values = HugeBuf::zeroed(symbolic.len_val());
        let permuted = analysis.permuted.is_some();
        let own_ldlt = permuted && own_ldlt(symbolic);
        Cholesky {
            l_values,
            permuted_values: vec![0.0; if permuted { p.nnz() } else { 0 }],
            // Also faer's own AMD order's (`solve_with`).
            permuted_rhs: vec![0.0; p.n],
            analysis,
            factor_buf,
            solve_buf,
            valid: false,
            ldlt: false,
            negative_pivots: Vec::new(),
            l_single: HugeBuf::zeroed(0),
            solve_scratch: Vec::new(),
            solve_scratch_single: Vec::new(),
            split_x: Vec::new(),
            split_scratch: Vec::new(),
            split_scratch_single: Vec::new(),
            single_valid: false,
            own_ldlt,
            ldlt_scratch: LdltScratch::default(),
            factor_scratch: Default::default(),
        }
    }

    /// The ordering and symbolic analysis of `p` (see [`Cholesky::with_ordering`]).
    fn analyse(p: &Pattern, ordering: Ordering) -> Result<Analysis, String> {
        if p.node_of.is_empty() {
            return analysis(p, None, Ordering::Amd);
        }
        let order = shared::ordering_or_insert(p, ordering, || Self::choose(p, ordering))?;
        analysis(p, Some(&order.0), order.1)
    }

    /// The node order for `p`, decided on its network part alone (the
    /// dipoles' couplings add a little fill, never change the choice), so
    /// that it is the same whether or not it came from the shared store.
    fn choose(p: &Pattern, ordering: Ordering) -> Result<(Vec<u32>, Ordering), String> {
        Ok(match ordering {
            // Small systems: AMD alone (a second symbolic analysis
            // costs about what nested dissection saves there).
            Ordering::Auto if p.n < AUTO_MIN_DOFS => (p.node_order(Ordering::Amd)?, Ordering::Amd),
            Ordering::Auto => {
                let g = p.checked_node_graph()?;
                if g.mean_degree() < sparse_degree(p.n) {
                    return Ok((ordering::amd(&g)?, Ordering::Amd));
                }
                // Both orders and their counts at once, on two threads
                // where a core is free (each a function of the graph alone).
                let (mut amd, mut nd) = (None, None);
                crate::pair::join(
                    || {
                        amd = Some(ordering::amd(&g).map(|o| {
                            let f = ordering::cholesky_flops(&g, &o);
                            (o, f)
                        }))
                    },
                    || {
                        nd = Some(
                            ordering::nested_dissection(&g, &p.node_of, p.side, ordering::LEAF)
                                .map(|o| {
                                    let f = ordering::cholesky_flops(&g, &o);
                                    (o, f)
                                }),
                        )
                    },
                );
                let (amd, amd_flops) = amd.expect("ran")?;
                match nd.expect("ran") {
                    // Fewer operations (the estimate tracks the numeric
                    // time; fill differs less), counted on the node graph
                    // (the two symbolic analyses it replaces took 13 ms at
                    // L = 64, p = 1; a solve's symbolic time fell 49 -> 40 ms).
                    Ok((nd, nd_flops)) if nd_flops < amd_flops => (nd, Ordering::NestedDissection),
                    _ => (amd, Ordering::Amd),
                }
            }
            o => (p.node_order(o)?, o),
        })
    }

    /// The ordering in use (never `Auto`).
    pub fn ordering(&self) -> Ordering {
        self.analysis.ordering
    }

    /// Floating-point operations of one numeric factorisation (estimate from
    /// the symbolic structure: per supernode of `w` columns and `m` rows
    /// below it, `w^3/3 + m w^2 + m^2 w`; per simplicial column with `c`
    /// entries below the diagonal, `c^2`).
    pub fn factor_flops(&self) -> f64 {
        flops(&self.analysis.symbolic)
    }

    /// Nonzeros of the factor.
    pub fn factor_nnz(&self) -> usize {
        self.analysis.symbolic.len_val()
    }

    /// Numeric factorisation of `values` (lower triangle over `p`). With
    /// `regularise = Some(eps)`, pivots `<= eps` are replaced by `eps`
    /// instead of failing. Returns None when plain Cholesky fails.
    pub fn factor(
        &mut self,
        p: &Pattern,
        values: &[f64],
        regularise: Option<f64>,
    ) -> Option<FactorKind> {
        let mat = matrix(&self.analysis, p, values, &mut self.permuted_values);
        let reg = match regularise {
            Some(eps) => LltRegularization {
                dynamic_regularization_delta: eps,
                dynamic_regularization_epsilon: eps,
            },
            None => LltRegularization::default(),
        };
        self.negative_pivots.clear();
        self.single_valid = false;
        let kind = crate::factor::Kind::Llt {
            delta: reg.dynamic_regularization_delta,
            epsilon: reg.dynamic_regularization_epsilon,
        };
        let ok = split_factor(
            &self.analysis,
            mat,
            kind,
            &mut self.l_values,
            &mut self.factor_scratch,
        )
        .unwrap_or_else(|| {
            self.analysis
                .symbolic
                .factorize_numeric_llt::<f64>(
                    &mut self.l_values,
                    mat,
                    Side::Lower,
                    reg,
                    Par::Seq,
                    MemStack::new(&mut self.factor_buf),
                    Default::default(),
                )
                .is_ok()
        });
        self.valid = ok;
        self.ldlt = false;
        match (ok, regularise) {
            (true, None) => Some(FactorKind::Exact),
            (true, Some(_)) => Some(FactorKind::Regularised),
            (false, _) => None,
        }
    }

    /// A positive definite factor of an indefinite `values`: `L D L^T`
    /// without pivoting, pivots of magnitude `<= eps` set to `eps`, then
    /// every pivot replaced by its absolute value. `L |D| L^T` keeps the
    /// stiff directions of `H` and turns its negative curvature into
    /// positive, so `-(L|D|L^T)^-1 g` descends along every unstable mode
    /// in proportion to how unstable it is, from one factorisation (a
    /// shift search costs several, and a shift as large as the most
    /// negative eigenvalue blurs every softer mode). By Sylvester's law the
    /// number of negative pivots is the number of negative eigenvalues
    /// (up to the `eps` floor): it is returned, or None if the
    /// factorisation failed (non-finite pivots from growth).
    pub fn factor_abs(&mut self, p: &Pattern, values: &[f64], eps: f64) -> Option<usize> {
        self.single_valid = false;
        let own = match (&self.analysis.permuted, self.analysis.symbolic.raw()) {
            (Some(pm), SymbolicCholeskyRaw::Supernodal(sn)) if self.own_ldlt => {
                pm.permute(values, &mut self.permuted_values);
                let split = self.analysis.plan.as_ref().and_then(|p| p.split.as_ref());
                Some(supernodal_ldlt(
                    sn,
                    split,
                    &pm.col_ptr,
                    &pm.row_idx,
                    &self.permuted_values,
                    eps,
                    &mut self.l_values,
                    &mut self.ldlt_scratch,
                ))
            }
            _ => None,
        };
        let ok = own.unwrap_or_else(|| {
            let mat = matrix(&self.analysis, p, values, &mut self.permuted_values);
            let kind = crate::factor::Kind::Ldlt {
                delta: eps,
                epsilon: eps,
            };
            if let Some(ok) = split_factor(
                &self.analysis,
                mat,
                kind,
                &mut self.l_values,
                &mut self.factor_scratch,
            ) {
                return ok;
            }
            let reg = LdltRegularization {
                dynamic_regularization_signs: None,
                dynamic_regularization_delta: eps,
                dynamic_regularization_epsilon: eps,
            };
            self.analysis
                .symbolic
                .factorize_numeric_ldlt::<f64>(
                    &mut self.l_values,
                    mat,
                    Side::Lower,
                    reg,
                    Par::Seq,
                    MemStack::new(&mut self.factor_buf),
                    Default::default(),
                )
                .is_ok()
        });
        self.valid = false;
        self.ldlt = true;
        let SymbolicCholeskyRaw::Supernodal(sn) = self.analysis.symbolic.raw() else {
            return None;
        };
        if !ok {
            return None;
        }
        // D is the diagonal of each supernode's (column-major) top block.
        let mut negative = 0;
        self.negative_pivots.clear();
        let val_ptr = sn.col_ptr_for_val();
        for s in 0..sn.n_supernodes() {
            let ncols = sn.supernode_end()[s] as usize - sn.supernode_begin()[s] as usize;
            let nrows = ncols + sn.supernode(s).pattern().len();
            let block = &mut self.l_values[val_ptr[s] as usize..val_ptr[s + 1] as usize];
            for j in 0..ncols {
                let d = &mut block[j * nrows + j];
                if !d.is_finite() {
                    return None;
                }
                if *d < 0.0 {
                    // Pivots at the floor are zero modes, not instabilities.
                    *d = -*d;
                    if *d > 100.0 * eps {
                        negative += 1;
                        self.negative_pivots
                            .push((val_ptr[s] as usize + j * nrows + j, *d));
                    }
                }
            }
        }
        // A non-finite entry of L reaches a later pivot (row i of column k
        // adds L_ik^2 D_k to pivot i), so checking D suffices.
        self.valid = true;
        Some(negative)
    }

    /// Solves in place with the current `L|D|L^T` factor with the
    /// components of its negative pivots removed (`|D|^-1` taken as 0 there:
    /// `1/inf`): the Newton step within the stable part of `H`.
    pub fn solve_stable(&mut self, rhs: &mut [f64]) {
        debug_assert!(self.ldlt || self.negative_pivots.is_empty());
        for &(k, _) in &self.negative_pivots {
            self.l_values[k] = f64::INFINITY;
        }
        self.solve(rhs);
        for &(k, d) in &self.negative_pivots {
            self.l_values[k] = d;
        }
    }

    /// Solves in place with an f32 copy of the current factor, made on
    /// first use, in f32 arithmetic: half the traffic and twice the lanes
    /// (L = 64 p = 1, exact pattern: 1.15 -> 0.83 ms, solutions ~3e-6
    /// apart, the copy ~4 ms once; `f32_table`). For a stale factor
    /// serving as a preconditioner, whose rounding is far below its
    /// staleness.
    pub fn solve_single(&mut self, rhs: &mut [f64]) {
        debug_assert!(self.valid);
        if !self.single_valid {
            if self.l_single.len() != self.l_values.len() {
                self.l_single = HugeBuf::zeroed(self.l_values.len());
            }
            for (s, &x) in self.l_single.iter_mut().zip(self.l_values.iter()) {
                *s = x as f32;
            }
            self.single_valid = true;
        }
        self.solve_with(rhs, true);
    }

    /// Solves in place with the current factor.
    pub fn solve(&mut self, rhs: &mut [f64]) {
        debug_assert!(self.valid);
        self.solve_with(rhs, false);
    }

    /// `rhs <- F^-1 rhs` with the f64 factor or its f32 copy (`single`).
    fn solve_with(&mut self, rhs: &mut [f64], single: bool) {
        let n = rhs.len();
        let symbolic = &self.analysis.symbolic;
        let sn = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sn) => Some(sn),
            // Not built (`symbolic_of` forces supernodal); faer's solve
            // would apply its own permutation, and its f64 factor serve both.
            SymbolicCholeskyRaw::Simplicial(_) => None,
        };
        // Elimination order: ours (a node order, the pattern permuted
        // once), faer's (its AMD on dofs; our solves do not apply it), or
        // none.
        let fwd: Option<&[u32]> = match (&self.analysis.permuted, sn) {
            (Some(pm), _) => Some(&pm.fwd),
            (None, Some(_)) => symbolic.perm().map(|p| p.arrays().0),
            (None, None) => None,
        };
        let x = match fwd {
            Some(fwd) => {
                for (x, &f) in self.permuted_rhs.iter_mut().zip(fwd) {
                    *x = rhs[f as usize];
                }
                &mut self.permuted_rhs[..]
            }
            None => &mut rhs[..],
        };
        let split = self.analysis.split.as_ref();
        match (sn, split) {
            (Some(sn), Some(split)) if single => {
                let (w, wb) = (
                    &mut self.solve_scratch_single,
                    &mut self.split_scratch_single,
                );
                split_solve(
                    sn,
                    split,
                    self.ldlt,
                    &self.l_single,
                    x,
                    w,
                    &mut self.split_x,
                    wb,
                );
            }
            (Some(sn), Some(split)) => {
                let (w, wb) = (&mut self.solve_scratch, &mut self.split_scratch);
                split_solve(
                    sn,
                    split,
                    self.ldlt,
                    &self.l_values,
                    x,
                    w,
                    &mut self.split_x,
                    wb,
                );
            }
            (Some(sn), None) if single => {
                let w = &mut self.solve_scratch_single;
                supernodal_solve(sn, self.ldlt, &self.l_single, x, w);
            }
            (Some(sn), None) => {
                supernodal_solve(sn, self.ldlt, &self.l_values, x, &mut self.solve_scratch)
            }
            (None, _) => {
                let x = MatMut::from_column_major_slice_mut(x, n, 1);
                let stack = MemStack::new(&mut self.solve_buf);
                solve_factor(symbolic, self.ldlt, &self.l_values, x, stack);
            }
        }
        if let Some(fwd) = fwd {
            for (&x, &f) in self.permuted_rhs.iter().zip(fwd) {
                rhs[f as usize] = x;
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::energy::Dipole;
    use crate::lattice::{Lattice, Network};

    #[test]
    fn factor_buffers_take_whole_huge_pages_up_to_the_bound() {
        const H: usize = 2 << 20;
        // Whole pages on a page boundary, from one page up to the bound,
        // and not beyond (a cold first touch, see `HUGE_PAGES_MAX`).
        assert_eq!(huge_layout(H - 1), None);
        for (size, rounded) in [(H, H), (H + 8, 2 * H), (3 * H - 8, 3 * H)] {
            let l = huge_layout(size).unwrap();
            assert_eq!((l.size(), l.align()), (rounded, H));
        }
        assert_eq!(huge_layout(HUGE_PAGES_MAX).unwrap().size(), HUGE_PAGES_MAX);
        assert_eq!(huge_layout(HUGE_PAGES_MAX + 8), None);
        // Zeroed, of the asked length, on the boundary where huge; small,
        // empty and too large ones are plain allocations.
        for len in [0, 1, 1000, H / 8 + 3, (HUGE_PAGES_MAX + H) / 8] {
            let mut b = HugeBuf::<f64>::zeroed(len);
            assert_eq!(b.len(), len);
            assert!(b.iter().all(|&x| x.to_bits() == 0));
            let huge = huge_layout(8 * len).is_some() && cfg!(target_os = "linux");
            assert_eq!(huge, b.as_ptr() as usize % H == 0 && len > 0, "len {len}");
            if let Some(x) = b.last_mut() {
                *x = 1.0;
            }
        }
        let f = HugeBuf::<f32>::zeroed(H / 4);
        assert_eq!((f.len(), f.as_ptr() as usize % H), (H / 4, 0));
    }

    /// An 8x8 lattice with every node free, displaced so triplets are bent.
    fn model() -> (Model, Vec<u32>, Vec<f64>) {
        let lat = Lattice::new(8);
        let net = Network::from_present(lat, vec![true; 3 * 64]);
        let d = vec![Dipole::new(
            &lat,
            lat.index(2, 3),
            lat.index(6, 3),
            0.4,
            1.0,
        )];
        let m = Model::new(&net, 1.0, 0.05, d, |_| true);
        let dof: Vec<u32> = (0..128).collect();
        let u: Vec<f64> = (0..128)
            .map(|k| 0.03 * ((k * 37 % 11) as f64 - 5.0) / 5.0)
            .collect();
        (m, dof, u)
    }

    /// [`model`] with node 0 pinned (a reduced system, as a solve has):
    /// `(model, dof, free dofs, u)`.
    fn pinned_model() -> (Model, Vec<u32>, usize, Vec<f64>) {
        let (m, _, u) = model();
        let dof: Vec<u32> = (0..128u32)
            .map(|k| if k < 2 { u32::MAX } else { k - 2 })
            .collect();
        (m, dof, 126, u)
    }

    /// Every field of two patterns, compared.
    fn assert_same_pattern(a: &Pattern, b: &Pattern, what: &str) {
        assert_eq!(a.n, b.n, "{what}: n");
        assert_eq!(a.col_ptr, b.col_ptr, "{what}: col_ptr");
        assert_eq!(a.row_idx, b.row_idx, "{what}: row_idx");
        assert_eq!(a.local, b.local, "{what}: local");
        assert_eq!(a.pos, b.pos, "{what}: pos");
        assert_eq!(a.offset, b.offset, "{what}: offset");
        assert_eq!(a.dropped_diag, b.dropped_diag, "{what}: dropped_diag");
        assert_eq!(a.dropped, b.dropped, "{what}: dropped");
        assert_eq!(a.node_of, b.node_of, "{what}: node_of");
        assert_eq!(a.side, b.side, "{what}: side");
        assert_eq!(a.net_col_ptr, b.net_col_ptr, "{what}: net_col_ptr");
        assert_eq!(a.net_row_idx, b.net_row_idx, "{what}: net_row_idx");
    }

    /// The node-pair build is the dof-pair build, faster: on complete,
    /// diluted and reduced systems, with pinned nodes, two dipoles (one
    /// across unbonded nodes, one sharing a node with a bond-less
    /// neighbourhood after dilution) and in both patterns.
    #[test]
    fn building_by_node_pairs_gives_the_dof_level_pattern() {
        let mut cases = Vec::new();
        let (m, dof, _) = model();
        cases.push(("8x8 all free".to_string(), m, dof, 128));
        let (m, dof, n, _) = pinned_model();
        cases.push(("8x8 node 0 pinned".to_string(), m, dof, n));
        for (l, p) in [(16, 1.0), (24, 0.8), (32, 0.45), (20, 0.3)] {
            let (m, dof, n) = reduced(l, p);
            cases.push((format!("reduced L = {l} p = {p}"), m, dof, n));
        }
        // Two dipoles on a diluted network, every node free, the second
        // between nodes 7 columns and 3 rows apart (no bond, no triplet).
        let spec: crate::spec::NetworkSpec =
            serde_json::from_value(serde_json::json!({"size": 16, "p": 0.5, "seed": 3})).unwrap();
        let (net, _) = Network::build(&spec, &[[40, 44]]);
        let lat = net.lattice;
        let far = lat.index(11, 5);
        let d = vec![
            Dipole::new(&lat, 40, 44, 0.4, 1.0),
            Dipole::new(&lat, 44, far, 0.4, -1.0),
        ];
        let m = Model::new(&net, 1.0, 1e-2, d, |_| true);
        let dof: Vec<u32> = (0..2 * lat.nodes() as u32).collect();
        cases.push(("two dipoles, p = 0.5".to_string(), m, dof, 2 * lat.nodes()));
        for (what, m, dof, n) in &cases {
            for sparsify in [false, true] {
                let by_nodes = Pattern::build(m, dof, *n, sparsify);
                assert!(!by_nodes.node_of.is_empty(), "{what}: built by node pairs");
                let by_dofs = Pattern::build_by_dofs(m, dof, *n, sparsify);
                assert_same_pattern(
                    &by_nodes,
                    &by_dofs,
                    &format!("{what} sparsified {sparsify}"),
                );
            }
        }
    }

    #[test]
    fn sparsified_hessian_dominates_the_exact_one() {
        let (m, dof, u) = model();
        let exact = Pattern::new(&m, &dof, 128);
        let sparse = Pattern::sparsified(&m, &dof, 128);
        assert!(sparse.nnz() < exact.nnz());
        let (mut h, mut p) = (vec![0.0; exact.nnz()], vec![0.0; sparse.nnz()]);
        // At rest every local Hessian is PSD, so P - H must be PSD.
        let zero = vec![0.0; 128];
        exact.assemble(&m, &zero, 0.0, &mut h);
        sparse.assemble(&m, &zero, 0.0, &mut p);
        let (mut hx, mut px) = (vec![0.0; 128], vec![0.0; 128]);
        for s in 0..20 {
            let x: Vec<f64> = (0..128)
                .map(|k| (((k + 7 * s) * 2654435761usize) % 1000) as f64 / 500.0 - 1.0)
                .collect();
            exact.matvec(&h, &x, &mut hx);
            sparse.matvec(&p, &x, &mut px);
            let (xhx, xpx): (f64, f64) = (
                x.iter().zip(&hx).map(|(a, b)| a * b).sum(),
                x.iter().zip(&px).map(|(a, b)| a * b).sum(),
            );
            assert!(xpx >= xhx - 1e-12 * xhx.abs(), "x.Px {xpx} < x.Hx {xhx}");
        }
        // At any state, deformed and loaded too: Lo <= H <= P, where Lo is
        // the dominated assembly (the Hessian check's certificate), and
        // both gaps are real (the dropped blocks are not zero).
        // So is St, the assembly without bending (the check's certificate
        // on complete lattices).
        let (mut lo, mut st) = (vec![0.0; sparse.nnz()], vec![0.0; sparse.nnz()]);
        exact.assemble(&m, &u, 1.0, &mut h);
        sparse.assemble(&m, &u, 1.0, &mut p);
        sparse.assemble_below(&m, &u, 1.0, &mut lo);
        assert!(sparse.assemble_stretch_below(&m, &u, 1.0, &mut st));
        let (mut lx, mut sx) = (vec![0.0; 128], vec![0.0; 128]);
        let (mut gap_lo, mut gap_p, mut gap_st) = (0.0f64, 0.0f64, 0.0f64);
        for s in 0..20 {
            let x: Vec<f64> = (0..128)
                .map(|k| (((k + 11 * s) * 2654435761usize) % 1000) as f64 / 500.0 - 1.0)
                .collect();
            exact.matvec(&h, &x, &mut hx);
            sparse.matvec(&p, &x, &mut px);
            sparse.matvec(&lo, &x, &mut lx);
            sparse.matvec(&st, &x, &mut sx);
            let q = |y: &[f64]| -> f64 { x.iter().zip(y).map(|(a, b)| a * b).sum() };
            let (xhx, xpx, xlx, xsx) = (q(&hx), q(&px), q(&lx), q(&sx));
            let tol = 1e-12 * xhx.abs();
            assert!(xpx >= xhx - tol, "deformed: x.Px {xpx} < x.Hx {xhx}");
            assert!(xlx <= xhx + tol, "deformed: x.Lo x {xlx} > x.Hx {xhx}");
            assert!(xsx <= xhx + tol, "deformed: x.St x {xsx} > x.Hx {xhx}");
            gap_lo = gap_lo.max(xhx - xlx);
            gap_p = gap_p.max(xpx - xhx);
            gap_st = gap_st.max(xhx - xsx);
        }
        assert!(
            gap_lo > 1e-6 && gap_p > 1e-6 && gap_st > 1e-6,
            "gaps {gap_lo} {gap_p} {gap_st}"
        );
        // On the exact pattern nothing is dropped: the bound is H itself.
        let mut hb = vec![0.0; exact.nnz()];
        exact.assemble_below(&m, &u, 1.0, &mut hb);
        assert_eq!(hb, h);
        // Away from rest the exact pattern's matvec equals the element sum.
        exact.assemble(&m, &u, 1.0, &mut h);
        let x: Vec<f64> = (0..128).map(|k| (k as f64).sin()).collect();
        exact.matvec(&h, &x, &mut hx);
        let mut y = vec![0.0; 128];
        let els: Vec<_> = m.element_nodes().collect();
        m.for_each_hessian(&u, 1.0, |e, loc| {
            let nodes = els[e].as_slice();
            let nd = 2 * nodes.len();
            for a in 0..nd {
                for b in 0..nd {
                    y[2 * nodes[a / 2] + a % 2] += loc[nd * a + b] * x[2 * nodes[b / 2] + b % 2];
                }
            }
        });
        let err = hx
            .iter()
            .zip(&y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-12, "assembled matvec differs by {err}");
        // Both columns of a node in one pass give the column-by-column bits
        // (on the exact pattern and the sparsified one).
        for pat in [&exact, &sparse] {
            assert!(pat.paired);
            let mut vals = vec![0.0; pat.nnz()];
            pat.assemble(&m, &u, 1.0, &mut vals);
            let (mut a, mut b) = (vec![0.0; 128], vec![0.0; 128]);
            pat.matvec(&vals, &x, &mut a);
            let mut by_column = pat.clone();
            by_column.paired = false;
            by_column.matvec(&vals, &x, &mut b);
            assert!(a.iter().zip(&b).all(|(p, q)| p.to_bits() == q.to_bits()));
        }
    }

    #[test]
    fn the_dominated_bound_certifies_only_definite_hessians() {
        // The Hessian check's certificate: a plain Cholesky of the dominated
        // sparsified assembly succeeding must mean H's own succeeds. Both
        // are shifted by -sigma, up past H's smallest eigenvalue, so that
        // the scan meets all three cases the check can see.
        let (m, dof, n, u) = pinned_model();
        let exact = Pattern::new(&m, &dof, n);
        let sparse = Pattern::sparsified(&m, &dof, n);
        let (mut h, mut lo) = (vec![0.0; exact.nnz()], vec![0.0; sparse.nnz()]);
        exact.assemble(&m, &u, 0.3, &mut h);
        sparse.assemble_below(&m, &u, 0.3, &mut lo);
        // The same for the bound without bending, on this complete lattice.
        let mut st = vec![0.0; sparse.nnz()];
        assert!(sparse.assemble_stretch_below(&m, &u, 0.3, &mut st));
        let mut ch = Cholesky::new(&exact).unwrap();
        let mut cl = Cholesky::with_ordering(&sparse, Ordering::Amd).unwrap();
        let (mut hs, mut ls, mut ss) = (h.clone(), lo.clone(), st.clone());
        let (mut seen, mut seen_st) = ([0usize; 3], [0usize; 3]);
        for k in 0..200 {
            let sigma = 0.01 * k as f64 - 0.5;
            hs.copy_from_slice(&h);
            ls.copy_from_slice(&lo);
            ss.copy_from_slice(&st);
            exact.shift_diag(&mut hs, -sigma);
            sparse.shift_diag(&mut ls, -sigma);
            sparse.shift_diag(&mut ss, -sigma);
            let h_pd = ch.factor(&exact, &hs, None) == Some(FactorKind::Exact);
            let lo_pd = cl.factor(&sparse, &ls, None) == Some(FactorKind::Exact);
            let st_pd = cl.factor(&sparse, &ss, None) == Some(FactorKind::Exact);
            assert!(
                !lo_pd || h_pd,
                "sigma {sigma}: bound certified an indefinite H"
            );
            assert!(
                !st_pd || h_pd,
                "sigma {sigma}: bound without bending certified an indefinite H"
            );
            seen[usize::from(h_pd) + usize::from(lo_pd)] += 1;
            seen_st[usize::from(h_pd) + usize::from(st_pd)] += 1;
        }
        // Neither definite; H only (the bound is one-sided); both. The
        // bound without bending is tight enough here that no shift of this
        // scan's step falls between the two.
        assert!(seen.iter().all(|&c| c > 0), "cases seen {seen:?}");
        assert!(seen_st[0] > 0 && seen_st[2] > 0, "cases seen {seen_st:?}");
    }

    /// The Hessian of `m` at `(u, t)` over `pat`; shifted by -0.05 of its
    /// largest diagonal entry (indefinite); and with dof 7 decoupled and
    /// without stiffness (singular: its pivot is exactly zero, set to the
    /// floor).
    fn ldlt_cases(pat: &Pattern, m: &Model, u: &[f64], t: f64) -> [Vec<f64>; 3] {
        let mut h = vec![0.0; pat.nnz()];
        pat.assemble(m, u, t, &mut h);
        let mut shifted = h.clone();
        pat.shift_diag(&mut shifted, -0.05 * pat.max_diag(&h));
        let mut singular = h.clone();
        for c in 0..pat.n {
            for k in pat.col_ptr[c] as usize..pat.col_ptr[c + 1] as usize {
                if c == 7 || pat.row_idx[k] == 7 {
                    singular[k] = 0.0;
                }
            }
        }
        [h, shifted, singular]
    }

    /// `supernodal_ldlt` gives faer's `L D L^T` on definite, indefinite
    /// and singular Hessians, small and patch-sized (measured: within
    /// 8.4e-15 of the largest entry at 8 x 8, 2.2e-11 at L = 24, where 27
    /// pivots are negative before any shift).
    #[test]
    fn own_ldlt_matches_faers() {
        let mut cases = Vec::new();
        let (m, dof, n, u) = pinned_model();
        cases.push(("8 x 8", m, dof, n, u, 0.3));
        // A diluted network near rigidity, off equilibrium (~1000 dofs,
        // about a patch's).
        let (m, dof, n) = reduced(24, 0.67);
        let u: Vec<f64> = (0..2 * m.nodes)
            .map(|k| 0.05 * (k as f64 * 0.37).cos())
            .collect();
        cases.push(("L = 24 p = 0.67", m, dof, n, u, 1.0));
        for (name, m, dof, n, u, t) in cases {
            let pat = Pattern::new(&m, &dof, n);
            let [h, shifted, singular] = ldlt_cases(&pat, &m, &u, t);
            let eps = 1e-12 * pat.max_diag(&h);
            for (what, vals) in [
                ("as is", &h),
                ("shifted", &shifted),
                ("singular", &singular),
            ] {
                let mut faer_ = Cholesky::unshared_amd(&pat).unwrap();
                faer_.own_ldlt = false;
                let mut own = Cholesky::unshared_amd(&pat).unwrap();
                own.own_ldlt = true;
                let a = faer_.factor_abs(&pat, vals, eps);
                let b = own.factor_abs(&pat, vals, eps);
                assert_eq!(a, b, "{name}, {what}: negative pivots");
                // At patch size every case takes the indefinite path.
                assert!(a.is_some_and(|k| k > 0) || what == "as is" || name == "8 x 8");
                let big = faer_.l_values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                let diff = faer_
                    .l_values
                    .iter()
                    .zip(own.l_values.iter())
                    .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
                assert!(
                    diff <= 1e-10 * big,
                    "{name}, {what}: factors differ by {diff:e} of {big:e}"
                );
            }
        }
    }

    /// Our `L D L^T` with two groups at once and the top after
    /// (`supernodal_ldlt_split`) has one thread's bits, by the helper or
    /// not, on definite, indefinite and singular Hessians, and fails where
    /// one thread fails (a NaN entry). A second call reuses the scratch and
    /// its cached update order.
    #[test]
    fn own_ldlt_in_halves_gives_one_threads_bits() {
        use crate::supernodal::supernodal_ldlt_split;
        for (l, p) in [(24, 0.67), (32, 0.5), (32, 0.8)] {
            let (m, dof, n) = reduced(l, p);
            let u: Vec<f64> = (0..2 * m.nodes)
                .map(|k| 0.05 * (k as f64 * 0.37).cos())
                .collect();
            let pat = Pattern::new(&m, &dof, n);
            let [h, shifted, singular] = ldlt_cases(&pat, &m, &u, 1.0);
            let eps = 1e-12 * pat.max_diag(&h);
            let mut broken = h.clone();
            broken[pat.col_ptr[n / 2] as usize] = f64::NAN;
            let c = Cholesky::unshared_amd(&pat).unwrap();
            let (Some(pm), SymbolicCholeskyRaw::Supernodal(sn)) =
                (&c.analysis.permuted, c.analysis.symbolic.raw())
            else {
                panic!("a permuted supernodal analysis");
            };
            let split = crate::factor::Plan::new(sn, Some(1.0))
                .split
                .expect("a split");
            assert!(!split.a.is_empty() && !split.b.is_empty() && !split.top.is_empty());
            for (what, vals) in [
                ("as is", &h),
                ("shifted", &shifted),
                ("singular", &singular),
                ("broken", &broken),
            ] {
                let mut a = vec![0.0; pat.nnz()];
                pm.permute(vals, &mut a);
                let mut one = vec![0.0; sn.len_val()];
                let mut w1 = LdltScratch::default();
                let ok = supernodal_ldlt(
                    sn,
                    None,
                    &pm.col_ptr,
                    &pm.row_idx,
                    &a,
                    eps,
                    &mut one,
                    &mut w1,
                );
                assert_eq!(ok, what != "broken", "L = {l} p = {p} {what}");
                for threads in [1, 2] {
                    let _busy: Vec<_> = (0..if threads == 1 { 64 } else { 0 })
                        .map(|_| crate::pair::Running::enter())
                        .collect();
                    crate::pair::FORCE.with(|f| f.set(threads == 2));
                    let mut w = LdltScratch::default();
                    let mut runs = 0;
                    let mut helped_once = false;
                    for _ in 0..200 {
                        let mut two = vec![7.0; sn.len_val()];
                        let (got, helped) = supernodal_ldlt_split(
                            sn,
                            &split,
                            &pm.col_ptr,
                            &pm.row_idx,
                            &a,
                            eps,
                            &mut two,
                            &mut w,
                        );
                        assert!(threads == 2 || !helped);
                        let at = format!("L = {l} p = {p} {what}, {threads} threads");
                        assert_eq!(got, ok, "{at}");
                        if ok {
                            let same = two
                                .iter()
                                .zip(&one)
                                .all(|(x, y)| x.to_bits() == y.to_bits());
                            assert!(same, "{at}: bits differ");
                        }
                        runs += 1;
                        helped_once |= helped;
                        // (A failing group may end before the helper
                        // takes the other.)
                        let done = threads == 1 || !ok || crate::pair::cores() < 2;
                        if runs >= 2 && (helped_once || done) {
                            break;
                        }
                    }
                    crate::pair::FORCE.with(|f| f.set(false));
                    assert!(
                        helped_once || threads == 1 || !ok || crate::pair::cores() < 2,
                        "the helper never ran group b"
                    );
                }
            }
        }
    }

    /// faer's `L D L^T` against ours by system size: the data behind
    /// [`OWN_LDLT_FLOPS`] (`cargo test --release --lib -- --ignored
    /// --nocapture own_ldlt_table`; reduced systems at rest, exact
    /// pattern, AMD, best of 20).
    #[test]
    #[ignore]
    fn own_ldlt_table() {
        println!("| L | p | dofs | factor nnz | Mflop | faer ms | ours ms |");
        println!("|---|---|---|---|---|---|---|");
        for (l, p) in [
            (16, 0.8),
            (24, 0.67),
            (32, 0.48),
            (32, 0.67),
            (32, 0.8),
            (64, 0.44),
            (64, 0.48),
            (64, 0.55),
            (64, 0.6),
            (64, 0.67),
        ] {
            let (m, dof, n) = reduced(l, p);
            let pat = Pattern::new(&m, &dof, n);
            let u = vec![0.0; 2 * m.nodes];
            let mut h = vec![0.0; pat.nnz()];
            pat.assemble(&m, &u, 1.0, &mut h);
            let eps = 1e-12 * pat.max_diag(&h);
            let mut best = [f64::INFINITY; 2];
            let mut c = Cholesky::unshared_amd(&pat).unwrap();
            for (k, own) in [false, true].into_iter().enumerate() {
                c.own_ldlt = own;
                for _ in 0..20 {
                    let t0 = std::time::Instant::now();
                    c.factor_abs(&pat, &h, eps);
                    best[k] = best[k].min(t0.elapsed().as_secs_f64() * 1e3);
                }
            }
            println!(
                "| {l} | {p} | {n} | {} | {:.1} | {:.3} | {:.3} |",
                c.factor_nnz(),
                c.factor_flops() * 1e-6,
                best[0],
                best[1]
            );
        }
    }

    #[test]
    fn abs_ldlt_counts_negative_eigenvalues_and_always_descends() {
        let (m, dof, n, u) = pinned_model();
        let pat = Pattern::new(&m, &dof, n);
        let mut h = vec![0.0; pat.nnz()];
        pat.assemble(&m, &u, 0.3, &mut h);
        let dense = faer::Mat::<f64>::from_fn(n, n, |r, c| {
            let (r, c) = (r.max(c), r.min(c));
            (pat.col_ptr[c] as usize..pat.col_ptr[c + 1] as usize)
                .find(|&k| pat.row_idx[k] as usize == r)
                .map_or(0.0, |k| h[k])
        });
        let eig = dense.self_adjoint_eigenvalues(Side::Lower).unwrap();
        let mut chol = Cholesky::new(&pat).unwrap();
        let eps = 1e-12 * pat.max_diag(&h);
        let b: Vec<f64> = (0..n).map(|k| (k as f64 * 0.7).cos()).collect();
        let residual = |vals: &[f64], x: &[f64]| {
            let mut hx = vec![0.0; n];
            pat.matvec(vals, x, &mut hx);
            hx.iter()
                .zip(&b)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        // Positive definite: the factor is of H itself.
        assert!(eig[0] > 0.0);
        assert_eq!(chol.factor_abs(&pat, &h, eps), Some(0));
        let mut x = b.clone();
        chol.solve(&mut x);
        assert!(residual(&h, &x) < 1e-9, "residual {}", residual(&h, &x));
        // Shifted between the k-th and (k+1)-th eigenvalues: exactly k
        // negative pivots (Sylvester), and a positive definite factor whose
        // step is a descent direction for every gradient.
        for k in [1, 3, 7] {
            let sigma = 0.5 * (eig[k - 1] + eig[k]);
            let mut hs = h.clone();
            pat.shift_diag(&mut hs, -sigma);
            assert_eq!(chol.factor_abs(&pat, &hs, eps), Some(k), "shift {sigma}");
            // The step minus its stable part (`solve_stable`) lies in the
            // k-dimensional span of the negative pivots' columns.
            let mut unstable = faer::Mat::<f64>::zeros(n, 10);
            for s in 0..10 {
                let g: Vec<f64> = (0..n)
                    .map(|i| (((i + 13 * s) * 2654435761usize) % 1000) as f64 / 500.0 - 1.0)
                    .collect();
                let mut d = g.clone();
                chol.solve(&mut d);
                let gd: f64 = g.iter().zip(&d).map(|(a, b)| a * b).sum();
                assert!(gd > 0.0, "g.M^-1 g = {gd} with {k} negative eigenvalues");
                let mut stable = g.clone();
                chol.solve_stable(&mut stable);
                let gs: f64 = g.iter().zip(&stable).map(|(a, b)| a * b).sum();
                assert!(gs >= 0.0 && gs < gd, "stable part {gs} of {gd}");
                for i in 0..n {
                    unstable[(i, s)] = d[i] - stable[i];
                }
                // The factor is intact afterwards.
                let mut again = g.clone();
                chol.solve(&mut again);
                assert_eq!(again, d);
            }
            let sv = unstable.singular_values().unwrap();
            assert!(sv[k - 1] > 1e-6 * sv[0], "{k}: {sv:?}");
            assert!(sv[k] < 1e-10 * sv[0], "{k}: {sv:?}");
        }
        // The plain Cholesky of the same indefinite matrix fails.
        let mut hs = h.clone();
        pat.shift_diag(&mut hs, -0.5 * (eig[0] + eig[1]));
        assert_eq!(chol.factor(&pat, &hs, None), None);
    }

    #[test]
    fn cholesky_solves_the_assembled_system() {
        let (m, _, u) = model();
        // Translation pinned by node 0 (free dofs in node pairs: the node
        // order, on the pattern permuted once), or by dofs 0 and 3 (pairs
        // broken: faer's own AMD and permutation).
        for (pinned, paired) in [([0u32, 1], true), ([0, 3], false)] {
            let mut next = 0;
            let dof: Vec<u32> = (0..128u32)
                .map(|k| {
                    if pinned.contains(&k) {
                        u32::MAX
                    } else {
                        next += 1;
                        next - 1
                    }
                })
                .collect();
            let pat = Pattern::new(&m, &dof, 126);
            assert_eq!(pat.node_of.is_empty(), !paired);
            let mut h = vec![0.0; pat.nnz()];
            pat.assemble(&m, &u, 0.3, &mut h);
            let mut chol = Cholesky::new(&pat).unwrap();
            assert_eq!(chol.analysis.permuted.is_some(), paired);
            let b: Vec<f64> = (0..126).map(|k| (k as f64 * 0.7).cos()).collect();
            let solved = |chol: &mut Cholesky, single: bool| {
                let mut x = b.clone();
                if single {
                    chol.solve_single(&mut x);
                } else {
                    chol.solve(&mut x);
                }
                let mut hx = vec![0.0; 126];
                pat.matvec(&h, &x, &mut hx);
                hx.iter()
                    .zip(&b)
                    .map(|(a, b)| (a - b).abs())
                    .fold(0.0, f64::max)
            };
            // Each factor kind, in f64 and from its f32 copy (renewed with
            // the factor: a stale copy of the other kind would not solve).
            assert_eq!(chol.factor(&pat, &h, None), Some(FactorKind::Exact));
            let err = solved(&mut chol, false);
            assert!(err < 1e-9, "paired {paired}: residual {err}");
            let err = solved(&mut chol, true);
            assert!(err < 1e-5, "paired {paired}, f32: residual {err}");
            assert_eq!(chol.factor_abs(&pat, &h, 1e-14), Some(0));
            let err = solved(&mut chol, false);
            assert!(err < 1e-9, "paired {paired}, L|D|L^T: residual {err}");
            let err = solved(&mut chol, true);
            assert!(err < 1e-5, "paired {paired}, L|D|L^T f32: residual {err}");
        }
    }

    /// The node-graph operation count is that of the dof pattern's
    /// elimination, done densely, in AMD and nested-dissection order.
    #[test]
    fn node_graph_is_the_patterns_node_adjacency() {
        for (l, p) in [(12, 1.0), (16, 0.7), (16, 0.5)] {
            let (m, dof, n) = reduced(l, p);
            for pat in [Pattern::new(&m, &dof, n), Pattern::sparsified(&m, &dof, n)] {
                let mut want = vec![std::collections::BTreeSet::new(); n / 2];
                for c in 0..n {
                    for k in pat.net_col_ptr[c] as usize..pat.net_col_ptr[c + 1] as usize {
                        let (r, c) = (pat.net_row_idx[k] as usize / 2, c / 2);
                        if r != c {
                            want[r].insert(c as u32);
                            want[c].insert(r as u32);
                        }
                    }
                }
                let g = pat.node_graph();
                assert_eq!(g.len(), n / 2);
                for (v, w) in want.iter().enumerate() {
                    assert_eq!(
                        g.neighbours(v),
                        w.iter().copied().collect::<Vec<_>>().as_slice(),
                        "node {v}"
                    );
                }
            }
        }
    }

    #[test]
    fn node_graph_flops_count_the_eliminations_fill() {
        let (m, dof, n) = reduced(16, 0.8);
        let pat = Pattern::new(&m, &dof, n);
        let g = pat.node_graph();
        let amd = crate::ordering::amd(&g).unwrap();
        let nd = crate::ordering::nested_dissection(&g, &pat.node_of, pat.side, 4).unwrap();
        for perm in [amd, nd] {
            let (_, inv) = expand(&perm, n);
            let mut a = vec![vec![false; n]; n];
            for c in 0..n {
                for k in pat.net_col_ptr[c] as usize..pat.net_col_ptr[c + 1] as usize {
                    let (i, j) = (inv[pat.net_row_idx[k] as usize] as usize, inv[c] as usize);
                    a[i][j] = true;
                    a[j][i] = true;
                }
            }
            let mut dense = 0.0;
            for j in 0..n {
                let below: Vec<usize> = (j + 1..n).filter(|&i| a[i][j]).collect();
                dense += (below.len() * below.len()) as f64;
                for &r in &below {
                    for &c in &below {
                        a[r][c] = true;
                    }
                }
            }
            assert_eq!(crate::ordering::cholesky_flops(&g, &perm), dense);
        }
    }

    /// The reduced system of the bench scenes: the centre dipole's loaded
    /// component of an `l x l` network at occupation `p`, its lowest node
    /// pinned (as `scene::run` does).
    fn reduced(l: usize, p: f64) -> (Model, Vec<u32>, usize) {
        reduced_seeded(l, p, 1)
    }

    /// [`reduced`] on the network of `seed`.
    pub(crate) fn reduced_seeded(l: usize, p: f64, seed: u64) -> (Model, Vec<u32>, usize) {
        let spec: crate::spec::NetworkSpec =
            serde_json::from_value(serde_json::json!({"size": l, "p": p, "seed": seed})).unwrap();
        let c = (l / 2) * l + l / 2;
        let (net, _) = Network::build(&spec, &[[c, c + 4]]);
        let (label, _) = net.components();
        let keep = |v: usize| label[v] == label[c];
        let lat = net.lattice;
        let d = vec![Dipole::new(&lat, c, c + 4, 0.1, 1.0)];
        let m = Model::new(&net, 1.0, 1e-6, d, keep);
        let pin = (0..lat.nodes()).find(|&v| keep(v)).unwrap();
        let mut dof = vec![u32::MAX; 2 * lat.nodes()];
        let mut n = 0u32;
        for v in 0..lat.nodes() {
            if keep(v) && v != pin {
                dof[2 * v] = n;
                dof[2 * v + 1] = n + 1;
                n += 2;
            }
        }
        (m, dof, n as usize)
    }

    /// The split factorisation ([`crate::factor`]) gives the bits of
    /// faer's own supernodal factorisation, on one thread and on two (the
    /// helper made to take group `b` and halves of the top's blocks'
    /// gathers), for `L L^T` of a definite matrix, with and without a
    /// floor (one its pivots stay above: on the indefinite ones faer's
    /// floored `L L^T` failed), `L D L^T` of an indefinite one, and fails where
    /// faer's plain `L L^T` fails: exact and sparsified patterns, AMD and
    /// nested dissection, at a displaced state.
    #[test]
    fn split_factor_gives_faers_bits() {
        use crate::factor::{factor, Kind, Plan};
        use faer::sparse::linalg::cholesky::supernodal as fs;
        if !(std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")) {
            return; // `factor` declines; faer's own serves.
        }
        for (l, p, sparsified, ordering) in [
            (24, 1.0, false, Ordering::NestedDissection),
            (32, 0.8, false, Ordering::Amd),
            (32, 0.67, true, Ordering::Amd),
            (32, 0.6, false, Ordering::NestedDissection),
        ] {
            let (m, dof, n) = reduced(l, p);
            let pat = Pattern::build(&m, &dof, n, sparsified);
            let u: Vec<f64> = (0..dof.len())
                .map(|k| 0.03 * (k as f64 * 0.71).sin())
                .collect();
            let mut h = vec![0.0; pat.nnz()];
            pat.assemble(&m, &u, 1.0, &mut h);
            let scale = pat.max_diag(&h);
            let chol = Cholesky::with_ordering(&pat, ordering).unwrap();
            let an = &chol.analysis;
            let SymbolicCholeskyRaw::Supernodal(sn) = an.symbolic.raw() else {
                panic!("not supernodal");
            };
            let pm = an.permuted.as_ref().unwrap();
            let plan = Plan::new(sn, Some(1.0));
            assert!(plan.split.is_some() && plan.cuts() > 0);
            let mut buf = MemBuffer::new(
                fs::factorize_supernodal_numeric_llt_scratch::<u32, f64>(
                    sn,
                    Par::Seq,
                    Default::default(),
                )
                .or(fs::factorize_supernodal_numeric_ldlt_scratch::<u32, f64>(
                    sn,
                    Par::Seq,
                    Default::default(),
                )),
            );
            let (definite, indefinite) = (0.5 * scale, -0.05 * scale);
            let floor = 1e-3 * scale;
            let cases = [
                (
                    "llt definite",
                    definite,
                    Kind::Llt {
                        delta: 0.0,
                        epsilon: 0.0,
                    },
                ),
                (
                    "llt indefinite",
                    indefinite,
                    Kind::Llt {
                        delta: 0.0,
                        epsilon: 0.0,
                    },
                ),
                (
                    "llt floored",
                    definite,
                    Kind::Llt {
                        delta: floor,
                        epsilon: floor,
                    },
                ),
                (
                    "ldlt indefinite",
                    indefinite,
                    Kind::Ldlt {
                        delta: floor,
                        epsilon: floor,
                    },
                ),
            ];
            for (name, shift, kind) in cases {
                let mut v = h.clone();
                pat.shift_diag(&mut v, shift);
                let mut pv = vec![0.0; v.len()];
                pm.permute(&v, &mut pv);
                let sym =
                    SymbolicSparseColMatRef::new_checked(n, n, &pm.col_ptr, None, &pm.row_idx);
                let mat = SparseColMatRef::new(sym, &pv);
                let mut theirs = vec![0.0; sn.len_val()];
                let stack = MemStack::new(&mut buf);
                let expect = match kind {
                    Kind::Llt { delta, epsilon } => fs::factorize_supernodal_numeric_llt(
                        &mut theirs,
                        mat,
                        LltRegularization {
                            dynamic_regularization_delta: delta,
                            dynamic_regularization_epsilon: epsilon,
                        },
                        sn,
                        Par::Seq,
                        stack,
                        Default::default(),
                    )
                    .map(|i| i.dynamic_regularization_count)
                    .map_err(|_| ()),
                    Kind::Ldlt { delta, epsilon } => fs::factorize_supernodal_numeric_ldlt(
                        &mut theirs,
                        mat,
                        LdltRegularization {
                            dynamic_regularization_signs: None,
                            dynamic_regularization_delta: delta,
                            dynamic_regularization_epsilon: epsilon,
                        },
                        sn,
                        Par::Seq,
                        stack,
                        Default::default(),
                    )
                    .map(|i| i.dynamic_regularization_count)
                    .map_err(|_| ()),
                };
                match name {
                    "llt indefinite" => assert!(expect.is_err(), "{name}: faer succeeded"),
                    "llt definite" => assert_eq!(expect, Ok(0)),
                    "llt floored" => assert!(expect.is_ok()),
                    _ => {
                        // D on each supernode's diagonal: some negative.
                        let negative = (0..sn.n_supernodes()).any(|s| {
                            let w = (sn.supernode_end()[s] - sn.supernode_begin()[s]) as usize;
                            let rows = w + sn.nnz_per_super()[s] as usize;
                            let at = sn.col_ptr_for_val()[s] as usize;
                            (0..w).any(|j| theirs[at + j * rows + j] < 0.0)
                        });
                        assert!(expect.is_ok() && negative, "{name}: {expect:?}");
                    }
                }
                for threads in [1, 2] {
                    let _busy: Vec<_> = (0..if threads == 1 { 64 } else { 0 })
                        .map(|_| crate::pair::Running::enter())
                        .collect();
                    crate::pair::FORCE.with(|f| f.set(threads == 2));
                    let mut ours = vec![f64::NAN; sn.len_val()];
                    let mut w = Default::default();
                    let mut got = None;
                    for _ in 0..200 {
                        let (r, helped) = factor(
                            sn,
                            &plan,
                            &pm.col_ptr,
                            &pm.row_idx,
                            &pv,
                            kind,
                            &mut ours,
                            &mut w,
                        )
                        .expect("the kernel serves");
                        assert!(threads == 2 || !helped);
                        // (A failing factorisation may end `a` before the
                        // helper takes `b`.)
                        let failed = r.is_err();
                        got = Some(r);
                        if helped || failed || threads == 1 || crate::pair::cores() < 2 {
                            break;
                        }
                        got = None;
                    }
                    crate::pair::FORCE.with(|f| f.set(false));
                    let got = got.expect("the helper never ran group b");
                    let at = format!("L = {l} p = {p} sparsified {sparsified} {ordering:?} {name}, {threads} threads");
                    assert_eq!(got, expect, "{at}");
                    if got.is_ok() {
                        let same = ours
                            .iter()
                            .zip(&theirs)
                            .filter(|(a, b)| a.to_bits() == b.to_bits())
                            .count();
                        assert_eq!(same, theirs.len(), "{at}: values differ");
                    }
                }
            }
        }
    }

    /// The split factorisations' time (`L D L^T` of the rest Hessian,
    /// shifted; the default ordering; best of 15) with the helper thread,
    /// unsplit, and faer's own, with the split's estimated shares
    /// (`... --ignored --nocapture split_factor_table`).
    #[test]
    #[ignore]
    fn split_factor_table() {
        use crate::factor::{factor, Kind, Plan};
        println!("| L | p | pattern | factor nnz | Mflop | a / b / top | two threads ms | unsplit | faer's |");
        println!("|---|---|---|---|---|---|---|---|---|");
        for (l, p) in [
            (12, 0.8),
            (16, 0.8),
            (24, 0.8),
            (32, 0.8),
            (48, 0.8),
            (64, 1.0),
            (64, 0.8),
            (64, 0.67),
            (64, 0.6),
            (96, 0.8),
            (128, 0.8),
        ] {
            for sparsified in [false, true] {
                let (pat, h, shift) = rest_system(l, p, sparsified);
                let mut chol = Cholesky::with_ordering(&pat, Ordering::Auto).unwrap();
                let an = chol.analysis.clone();
                let SymbolicCholeskyRaw::Supernodal(sn) = an.symbolic.raw() else {
                    continue;
                };
                let plans = [Plan::new(sn, Some(1.0)), Plan::new(sn, None)];
                let pm = an.permuted.as_ref().unwrap();
                let mut pv = vec![0.0; h.len()];
                pm.permute(&h, &mut pv);
                let kind = Kind::Ldlt {
                    delta: shift,
                    epsilon: shift,
                };
                let mut l_values = vec![0.0; sn.len_val()];
                let mut w = Default::default();
                let mut best = [f64::INFINITY; 3];
                for _ in 0..15 {
                    for (k, plan) in plans.iter().enumerate() {
                        crate::pair::FORCE.with(|f| f.set(k == 0));
                        let t0 = std::time::Instant::now();
                        factor(
                            sn,
                            plan,
                            &pm.col_ptr,
                            &pm.row_idx,
                            &pv,
                            kind,
                            &mut l_values,
                            &mut w,
                        )
                        .unwrap()
                        .0
                        .unwrap();
                        best[k] = best[k].min(t0.elapsed().as_secs_f64() * 1e3);
                        crate::pair::FORCE.with(|f| f.set(false));
                    }
                    // faer's own, on the same analysis.
                    let t0 = std::time::Instant::now();
                    let mat = matrix(&an, &pat, &h, &mut chol.permuted_values);
                    an.symbolic
                        .factorize_numeric_ldlt::<f64>(
                            &mut chol.l_values,
                            mat,
                            Side::Lower,
                            LdltRegularization {
                                dynamic_regularization_signs: None,
                                dynamic_regularization_delta: shift,
                                dynamic_regularization_epsilon: shift,
                            },
                            Par::Seq,
                            MemStack::new(&mut chol.factor_buf),
                            Default::default(),
                        )
                        .unwrap();
                    best[2] = best[2].min(t0.elapsed().as_secs_f64() * 1e3);
                }
                let [wa, wb, wt] = plans[0].split.as_ref().map_or([0.0; 3], |split| {
                    let tot = split.work.iter().sum::<u64>() as f64;
                    split.work.map(|v| v as f64 / tot)
                });
                println!(
                    "| {l} | {p} | {} | {} | {:.1} | {wa:.2} / {wb:.2} / {wt:.2} | {:.3} | {:.3} | {:.3} |",
                    if sparsified { "sparsified" } else { "exact" },
                    sn.len_val(),
                    chol.factor_flops() * 1e-6,
                    best[0],
                    best[1],
                    best[2]
                );
            }
        }
    }

    /// Assembly by two threads ([`Halves`]) gives the bits of one
    /// thread's, for the exact and sparsified patterns alone, together
    /// (`assemble_two`) and as bounds (`assemble_below`), at a displaced
    /// state; each element with entries is in a list, and each list is
    /// well short of all.
    #[test]
    fn assembly_in_halves_gives_one_threads_bits() {
        let (m, dof, n) = reduced_seeded(48, 0.8, 3);
        let u: Vec<f64> = (0..2 * m.nodes)
            .map(|k| 0.02 * ((k * 37 % 13) as f64 - 6.0) / 6.0)
            .collect();
        let (exact, sparse) = (Pattern::new(&m, &dof, n), Pattern::sparsified(&m, &dof, n));
        let one = |p: &Pattern| Pattern {
            halves: None,
            ..p.clone()
        };
        let (exact1, sparse1) = (one(&exact), one(&sparse));
        crate::pair::FORCE.with(|f| f.set(true));
        for p in [&exact, &sparse] {
            let h = p.halves.as_ref().expect("halves");
            // Each list holds exactly the elements with an entry on its
            // side of the cut, read off their entries.
            let mut col_of = vec![0u32; p.nnz()];
            for c in 0..p.n {
                col_of[p.col_ptr[c] as usize..p.col_ptr[c + 1] as usize].fill(c as u32);
            }
            let ne = p.offset.len() - 1;
            let entries = |e: usize| &p.pos[p.offset[e]..p.offset[e + 1]];
            let side = |e: usize, below: bool| {
                entries(e)
                    .iter()
                    .any(|&q| (col_of[q as usize] < h.col as u32) == below)
            };
            for (list, below) in [(&h.lists[0], true), (&h.lists[1], false)] {
                let want: Vec<u32> = (0..ne)
                    .filter(|&e| side(e, below))
                    .map(|e| e as u32)
                    .collect();
                assert_eq!(list, &want);
            }
            let with_entries = (0..ne).filter(|&e| !entries(e).is_empty());
            let all = with_entries.count();
            assert!(
                h.lists.iter().all(|l| l.len() < all * 6 / 10),
                "{} {} of {all}",
                h.lists[0].len(),
                h.lists[1].len()
            );
        }
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for (two, one) in [(&exact, &exact1), (&sparse, &sparse1)] {
            let (mut a, mut b) = (vec![f64::NAN; two.nnz()], vec![0.0; two.nnz()]);
            two.assemble(&m, &u, 0.7, &mut a);
            one.assemble(&m, &u, 0.7, &mut b);
            assert_eq!(bits(&a), bits(&b));
            two.assemble_below(&m, &u, 0.7, &mut a);
            one.assemble_below(&m, &u, 0.7, &mut b);
            assert_eq!(bits(&a), bits(&b));
        }
        let (mut a, mut a2) = (vec![f64::NAN; exact.nnz()], vec![f64::NAN; sparse.nnz()]);
        let (mut b, mut b2) = (vec![0.0; exact.nnz()], vec![0.0; sparse.nnz()]);
        exact.assemble_two(&mut a, &sparse, &mut a2, &m, &u, 0.7);
        exact1.assemble_two(&mut b, &sparse1, &mut b2, &m, &u, 0.7);
        crate::pair::FORCE.with(|f| f.set(false));
        assert_eq!((bits(&a), bits(&a2)), (bits(&b), bits(&b2)));
    }

    /// `Permuted::new` against its definition: each entry (r, c) goes to
    /// (inv[r], inv[c]) swapped into the lower triangle, columns sorted by
    /// row, `dest` naming each source entry's place; under AMD, nested
    /// dissection and a scrambled order (dipoles' far couplings included).
    #[test]
    fn permuted_patterns_are_the_renumbered_lower_triangle_sorted() {
        for (l, p, sparsified) in [(16, 1.0, false), (24, 0.8, false), (24, 0.8, true)] {
            let (m, dof, n) = reduced(l, p);
            let pat = Pattern::build(&m, &dof, n, sparsified);
            let nodes = n / 2;
            let scrambled: Vec<u32> = (0..nodes as u64)
                .map(|k| ((k * 7919 + 13) % nodes as u64) as u32)
                .collect();
            assert!(crate::ordering::is_permutation(&scrambled, nodes));
            for perm in [
                pat.node_order(Ordering::Amd).unwrap(),
                pat.node_order(Ordering::NestedDissection).unwrap(),
                scrambled,
            ] {
                let (fwd, inv) = expand(&perm, n);
                let got = Permuted::new(&pat, fwd, &inv);
                let mut want: Vec<(u32, u32, usize)> = Vec::new();
                for c in 0..n {
                    for k in pat.col_ptr[c] as usize..pat.col_ptr[c + 1] as usize {
                        let (a, b) = (inv[pat.row_idx[k] as usize], inv[c]);
                        want.push((a.min(b), a.max(b), k));
                    }
                }
                want.sort_unstable();
                let mut col_ptr = vec![0u32; n + 1];
                for &(col, _, _) in &want {
                    col_ptr[col as usize + 1] += 1;
                }
                for c in 0..n {
                    col_ptr[c + 1] += col_ptr[c];
                }
                let row_idx: Vec<u32> = want.iter().map(|&(_, r, _)| r).collect();
                let mut dest = vec![u32::MAX; want.len()];
                for (at, &(_, _, k)) in want.iter().enumerate() {
                    dest[k] = at as u32;
                }
                assert_eq!(got.col_ptr, col_ptr, "L={l} p={p}");
                assert_eq!(got.row_idx, row_idx, "L={l} p={p}");
                assert_eq!(got.dest, dest, "L={l} p={p}");
            }
        }
    }

    #[test]
    fn orderings_are_permutations_of_full_and_reduced_systems() {
        for (l, p) in [(16, 1.0), (32, 1.0), (32, 0.7), (32, 0.45), (24, 0.8)] {
            let (m, dof, n) = reduced(l, p);
            for sparsified in [false, true] {
                let pat = Pattern::build(&m, &dof, n, sparsified);
                for o in [Ordering::Amd, Ordering::NestedDissection] {
                    let perm = pat.node_order(o).unwrap();
                    assert!(
                        crate::ordering::is_permutation(&perm, n / 2),
                        "L={l} p={p} {o:?}"
                    );
                }
            }
        }
        // Every node free on the 8x8 lattice (no pin, small L).
        let (m, dof, _) = model();
        let pat = Pattern::new(&m, &dof, 128);
        let perm = pat.node_order(Ordering::NestedDissection).unwrap();
        assert!(crate::ordering::is_permutation(&perm, 64));
    }

    #[test]
    fn nested_dissection_factor_solves_and_beats_amd_on_l64() {
        let (m, dof, n) = reduced(64, 1.0);
        let pat = Pattern::new(&m, &dof, n);
        let nd = Cholesky::with_ordering(&pat, Ordering::NestedDissection).unwrap();
        let amd = Cholesky::with_ordering(&pat, Ordering::Amd).unwrap();
        assert!(
            nd.factor_nnz() < amd.factor_nnz(),
            "ND fill {} >= AMD fill {}",
            nd.factor_nnz(),
            amd.factor_nnz()
        );
        let auto = Cholesky::new(&pat).unwrap();
        assert_eq!(auto.ordering(), Ordering::NestedDissection);
        // Solve on a diluted network at rest (PSD: shifted to be definite).
        let (m, dof, n) = reduced(32, 0.8);
        let pat = Pattern::new(&m, &dof, n);
        let mut h = vec![0.0; pat.nnz()];
        pat.assemble(&m, &vec![0.0; dof.len()], 0.0, &mut h);
        let shift = 1e-4 * pat.max_diag(&h);
        pat.shift_diag(&mut h, shift);
        let mut chol = Cholesky::with_ordering(&pat, Ordering::NestedDissection).unwrap();
        assert_eq!(chol.ordering(), Ordering::NestedDissection);
        assert_eq!(chol.factor(&pat, &h, None), Some(FactorKind::Exact));
        let b: Vec<f64> = (0..n).map(|k| (k as f64 * 0.7).cos()).collect();
        let mut x = b.clone();
        chol.solve(&mut x);
        let mut hx = vec![0.0; n];
        pat.matvec(&h, &x, &mut hx);
        let err = hx
            .iter()
            .zip(&b)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(err < 1e-9, "residual {err}");
    }

    /// A comma-separated list from the environment variable `name`, else
    /// `default` (the measurement tables' knobs).
    fn env_list<T: std::str::FromStr>(name: &str, default: &str) -> Vec<T>
    where
        T::Err: std::fmt::Debug,
    {
        std::env::var(name)
            .unwrap_or_else(|_| default.into())
            .split(',')
            .map(|s| s.parse().unwrap())
            .collect()
    }

    /// Fill and one numeric factorisation, AMD against nested dissection
    /// (`cargo test --release --lib -- --ignored --nocapture ordering_table`;
    /// `FIBERNET_ORDER_L=32,64` picks the sizes).
    #[test]
    #[ignore]
    fn ordering_table() {
        let sizes: Vec<usize> = env_list("FIBERNET_ORDER_L", "32,64,128,256");
        println!("| L | p | pattern | dofs | ordering | order ms | symbolic ms | factor nnz | Gflop | numeric ms |");
        println!("|---|---|---|---|---|---|---|---|---|---|");
        for &l in &sizes {
            for p in [1.0, 0.8] {
                let (m, dof, n) = reduced(l, p);
                for sparsified in [false, true] {
                    let pat = Pattern::build(&m, &dof, n, sparsified);
                    let mut h = vec![0.0; pat.nnz()];
                    pat.assemble(&m, &vec![0.0; dof.len()], 0.0, &mut h);
                    let scale = pat.max_diag(&h);
                    for o in [Ordering::Amd, Ordering::NestedDissection] {
                        let t0 = std::time::Instant::now();
                        let perm = pat.node_order(o).unwrap();
                        let t_order = t0.elapsed().as_secs_f64() * 1e3;
                        let t0 = std::time::Instant::now();
                        let mut chol = Cholesky::with_ordering(&pat, o).unwrap();
                        let t_sym = t0.elapsed().as_secs_f64() * 1e3 - t_order;
                        drop(perm);
                        let reps = if l >= 256 {
                            1
                        } else if l >= 128 {
                            2
                        } else {
                            5
                        };
                        let mut best = f64::INFINITY;
                        for _ in 0..reps {
                            let t0 = std::time::Instant::now();
                            chol.factor(&pat, &h, Some(1e-12 * scale)).unwrap();
                            best = best.min(t0.elapsed().as_secs_f64() * 1e3);
                        }
                        println!(
                            "| {l} | {p} | {} | {n} | {o:?} | {t_order:.1} | {t_sym:.1} | {} | {:.2} | {best:.1} |",
                            if sparsified { "sparsified" } else { "exact" },
                            chol.factor_nnz(),
                            chol.factor_flops() * 1e-9
                        );
                    }
                }
            }
        }
    }

    /// `Auto` takes AMD alone on a sparse network (where nested dissection
    /// would cost more flops) and the cheaper of both on a dense one.
    #[test]
    fn auto_orders_sparse_networks_by_amd_alone_and_dense_ones_by_the_cheaper() {
        for (p, sparse) in [(0.55, true), (0.7, true), (0.9, false), (0.8, false)] {
            let (m, dof, n) = reduced(64, p);
            let pat = Pattern::new(&m, &dof, n);
            let g = pat.node_graph();
            let degree = g.mean_degree();
            assert_eq!(
                degree < sparse_degree(n),
                sparse,
                "p = {p}: degree {degree}"
            );
            let amd = ordering::cholesky_flops(&g, &ordering::amd(&g).unwrap());
            let nd = ordering::cholesky_flops(
                &g,
                &ordering::nested_dissection(&g, &pat.node_of, pat.side, ordering::LEAF).unwrap(),
            );
            let chosen = Cholesky::new(&pat).unwrap().ordering();
            let cheaper = if nd < amd {
                Ordering::NestedDissection
            } else {
                Ordering::Amd
            };
            assert_eq!(chosen, cheaper, "p = {p}: AMD {amd:e} ND {nd:e} flops");
        }
    }

    /// AMD against nested dissection by the node graph's mean degree: the
    /// data behind `sparse_degree` (`cargo test --release --lib --
    /// --ignored --nocapture degree_table`; `FIBERNET_ORDER_L`,
    /// `FIBERNET_ORDER_P`, seeds 1-2, exact patterns).
    #[test]
    #[ignore]
    fn degree_table() {
        let sizes: Vec<usize> = env_list("FIBERNET_ORDER_L", "32,64,128,256");
        let ps: Vec<f64> = env_list("FIBERNET_ORDER_P", "0.55,0.6,0.63,0.65,0.67,0.7,0.75,0.8");
        println!("| L | p | seed | mean degree | AMD Mflop | ND Mflop | ND / AMD |");
        println!("|---|---|---|---|---|---|---|");
        for &l in &sizes {
            for &p in &ps {
                for seed in [1u64, 2] {
                    let (m, dof, n) = reduced_seeded(l, p, seed);
                    let pat = Pattern::build(&m, &dof, n, false);
                    let g = pat.node_graph();
                    let amd = ordering::amd(&g).unwrap();
                    let nd =
                        ordering::nested_dissection(&g, &pat.node_of, pat.side, ordering::LEAF)
                            .unwrap();
                    let (fa, fn_) = (
                        ordering::cholesky_flops(&g, &amd),
                        ordering::cholesky_flops(&g, &nd),
                    );
                    println!(
                        "| {l} | {p} | {seed} | {:.3} | {:.1} | {:.1} | {:.2} |",
                        g.mean_degree(),
                        fa * 1e-6,
                        fn_ * 1e-6,
                        fn_ / fa
                    );
                }
            }
        }
    }

    /// Leaf size of the nested dissection against fill and flops (symbolic
    /// only; `cargo test --release --lib -- --ignored --nocapture leaf_table`).
    #[test]
    #[ignore]
    fn leaf_table() {
        let sizes: Vec<usize> = env_list("FIBERNET_ORDER_L", "64,128,256");
        let ps: Vec<f64> = env_list("FIBERNET_ORDER_P", "1,0.8");
        println!("| L | p | pattern | ordering | leaf | factor nnz | Gflop |");
        println!("|---|---|---|---|---|---|---|");
        for &l in &sizes {
            for &p in &ps {
                let (m, dof, n) = reduced(l, p);
                for sparsified in [false, true] {
                    let pat = Pattern::build(&m, &dof, n, sparsified);
                    let name = if sparsified { "sparsified" } else { "exact" };
                    let g = pat.node_graph();
                    let s = symbolic_of(
                        pat.n,
                        &pat.col_ptr,
                        &pat.row_idx,
                        Order::Nodes(&ordering::amd(&g).unwrap()),
                    )
                    .unwrap();
                    println!(
                        "| {l} | {p} | {name} | AMD | - | {} | {:.2} |",
                        s.len_val(),
                        flops(&s) * 1e-9
                    );
                    let leaves: Vec<usize> =
                        env_list("FIBERNET_ORDER_LEAF", "8,16,32,48,64,128,256");
                    for &leaf in &leaves {
                        let perm =
                            ordering::nested_dissection(&g, &pat.node_of, pat.side, leaf).unwrap();
                        let s = symbolic_of(pat.n, &pat.col_ptr, &pat.row_idx, Order::Nodes(&perm))
                            .unwrap();
                        println!(
                            "| {l} | {p} | {name} | ND | {leaf} | {} | {:.2} |",
                            s.len_val(),
                            flops(&s) * 1e-9
                        );
                    }
                }
            }
        }
    }

    /// The rest Hessian of `reduced(l, p)` in its exact or sparsified
    /// pattern, shifted by 1e-8 of its largest diagonal (the rest state has
    /// near-zero modes): the system the factorisation tables time.
    fn rest_system(l: usize, p: f64, sparsified: bool) -> (Pattern, Vec<f64>, f64) {
        let (m, dof, n) = reduced(l, p);
        let pat = Pattern::build(&m, &dof, n, sparsified);
        let mut h = vec![0.0; pat.nnz()];
        pat.assemble(&m, &vec![0.0; dof.len()], 0.0, &mut h);
        let shift = 1e-8 * pat.max_diag(&h);
        pat.shift_diag(&mut h, shift);
        (pat, h, shift)
    }

    /// [`Cholesky::solve`] against [`Cholesky::solve_single`] (the f32 copy
    /// Newton preconditions from when a factor is stale), nested
    /// dissection, with the copy's one-off cost, the f32 solution's
    /// relative difference, and faer's own solves of the same factors
    /// (`... --ignored --nocapture f32_table`).
    #[test]
    #[ignore]
    fn f32_table() {
        println!("| L | p | pattern | factor nnz | factor ms | f32 copy ms | solve ms f64 | f32 | faer's f64 | f32 | f32 difference |");
        println!("|---|---|---|---|---|---|---|---|---|---|---|");
        for l in [64usize, 128] {
            for p in [1.0, 0.8, 0.67] {
                for sparsified in [false, true] {
                    let (pat, h, shift) = rest_system(l, p, sparsified);
                    let mut chol =
                        Cholesky::with_ordering(&pat, Ordering::NestedDissection).unwrap();
                    let t0 = std::time::Instant::now();
                    chol.factor(&pat, &h, Some(shift)).unwrap();
                    let factor_ms = t0.elapsed().as_secs_f64() * 1e3;
                    let rhs: Vec<f64> = (0..pat.n)
                        .map(|i| ((i * 7919) % 101) as f64 / 101.0 - 0.5)
                        .collect();
                    let (mut x, mut x32) = (rhs.clone(), rhs.clone());
                    let t0 = std::time::Instant::now();
                    chol.solve_single(&mut x32);
                    let first_ms = t0.elapsed().as_secs_f64() * 1e3;
                    let (mut s64, mut s32) = (f64::INFINITY, f64::INFINITY);
                    let (mut f64_ms, mut f32_ms) = (f64::INFINITY, f64::INFINITY);
                    let mut stack = MemBuffer::new(
                        chol.analysis
                            .symbolic
                            .solve_in_place_scratch::<f64>(1, Par::Seq),
                    );
                    let (mut y, mut y32) = (rhs.clone(), vec![0f32; pat.n]);
                    for _ in 0..5 {
                        // faer's solves of the same factors (timed only).
                        y.copy_from_slice(&rhs);
                        let t0 = std::time::Instant::now();
                        let m = MatMut::from_column_major_slice_mut(&mut y[..], pat.n, 1);
                        let st = MemStack::new(&mut stack);
                        solve_factor(&chol.analysis.symbolic, chol.ldlt, &chol.l_values, m, st);
                        f64_ms = f64_ms.min(t0.elapsed().as_secs_f64() * 1e3);
                        y32.iter_mut().zip(&rhs).for_each(|(a, &b)| *a = b as f32);
                        let t0 = std::time::Instant::now();
                        let m = MatMut::from_column_major_slice_mut(&mut y32[..], pat.n, 1);
                        let st = MemStack::new(&mut stack);
                        solve_factor(&chol.analysis.symbolic, chol.ldlt, &chol.l_single, m, st);
                        f32_ms = f32_ms.min(t0.elapsed().as_secs_f64() * 1e3);
                        x.copy_from_slice(&rhs);
                        let t0 = std::time::Instant::now();
                        chol.solve(&mut x);
                        s64 = s64.min(t0.elapsed().as_secs_f64() * 1e3);
                        x32.copy_from_slice(&rhs);
                        let t0 = std::time::Instant::now();
                        chol.solve_single(&mut x32);
                        s32 = s32.min(t0.elapsed().as_secs_f64() * 1e3);
                    }
                    let big = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                    let diff = x
                        .iter()
                        .zip(&x32)
                        .map(|(a, b)| (a - b).abs())
                        .fold(0.0, f64::max);
                    let name = if sparsified { "sparsified" } else { "exact" };
                    println!(
                        "| {l} | {p} | {name} | {} | {factor_ms:.2} | {:.2} | {s64:.3} | {s32:.3} | {f64_ms:.3} | {f32_ms:.3} | {:.2e} |",
                        chol.factor_nnz(),
                        first_ms - s32,
                        diff / big
                    );
                }
            }
        }
    }

    /// The split solves' time (f32, AMD, best of 5 runs of 100 solves) with
    /// the helper thread, on one thread, and unsplit, with the split's
    /// shares of the factor's values (`... --ignored --nocapture
    /// split_table`).
    #[test]
    #[ignore]
    fn split_table() {
        use crate::supernodal::split_solve;
        println!("| L | p | pattern | factor nnz | a / b / top | two threads ms | one thread | unsplit |");
        println!("|---|---|---|---|---|---|---|---|");
        for l in [64usize, 128] {
            for p in [1.0, 0.8, 0.67] {
                for sparsified in [false, true] {
                    let (pat, h, shift) = rest_system(l, p, sparsified);
                    let mut chol = Cholesky::with_ordering(&pat, Ordering::Amd).unwrap();
                    chol.factor(&pat, &h, Some(shift)).unwrap();
                    let mut x: Vec<f64> = (0..pat.n).map(|i| ((i * 7919) % 101) as f64).collect();
                    chol.solve_single(&mut x);
                    let a = chol.analysis.clone();
                    let SymbolicCholeskyRaw::Supernodal(sn) = a.symbolic.raw() else {
                        panic!("not supernodal")
                    };
                    let Some(split) = a.split.as_ref() else {
                        println!(
                            "| {l} | {p} | {sparsified} | {} | no split |",
                            chol.factor_nnz()
                        );
                        continue;
                    };
                    let (mut w, mut xb, mut wb) = (Vec::new(), Vec::new(), Vec::new());
                    let mut t = [f64::INFINITY; 3];
                    for _ in 0..5 {
                        for (k, t) in t.iter_mut().enumerate() {
                            let _busy: Vec<_> = (0..if k == 1 { 64 } else { 0 })
                                .map(|_| crate::pair::Running::enter())
                                .collect();
                            let t0 = std::time::Instant::now();
                            for _ in 0..100 {
                                if k == 2 {
                                    supernodal_solve(sn, chol.ldlt, &chol.l_single, &mut x, &mut w);
                                } else {
                                    let l = &chol.l_single;
                                    split_solve(
                                        sn, split, chol.ldlt, l, &mut x, &mut w, &mut xb, &mut wb,
                                    );
                                }
                            }
                            *t = t.min(t0.elapsed().as_secs_f64() * 10.0);
                        }
                    }
                    let tot = split.work.iter().sum::<u64>() as f64;
                    let [wa, wb_, wt] = split.work.map(|v| v as f64 / tot);
                    let name = if sparsified { "sparsified" } else { "exact" };
                    println!(
                        "| {l} | {p} | {name} | {} | {wa:.2} / {wb_:.2} / {wt:.2} | {:.3} | {:.3} | {:.3} |",
                        chol.factor_nnz(),
                        t[0],
                        t[1],
                        t[2]
                    );
                }
            }
        }
    }

    /// Simplicial against supernodal numeric factorisation, nested
    /// dissection (`... --ignored --nocapture kind_table`). Also writes each
    /// system to `$FIBERNET_DUMP/` (when set) as little-endian u32/f64
    /// arrays for an out-of-tree `Par::rayon` comparison.
    #[test]
    #[ignore]
    fn kind_table() {
        let sizes: Vec<usize> = env_list("FIBERNET_ORDER_L", "32,64,128");
        let dump = std::env::var("FIBERNET_DUMP").ok();
        println!("| L | p | pattern | ordering | kind | factor nnz | numeric ms |");
        println!("|---|---|---|---|---|---|---|");
        for &l in &sizes {
            for p in [1.0, 0.8] {
                for sparsified in [false, true] {
                    let (pat, h, shift) = rest_system(l, p, sparsified);
                    let name = if sparsified { "sparsified" } else { "exact" };
                    for o in [Ordering::Amd, Ordering::NestedDissection] {
                        let perm = pat.node_order(o).unwrap();
                        if let (Some(dir), Ordering::NestedDissection) = (&dump, o) {
                            let (fwd, _) = expand(&perm, pat.n);
                            let mut bytes = Vec::new();
                            for part in [&pat.col_ptr, &pat.row_idx, &fwd] {
                                bytes.extend_from_slice(&(part.len() as u64).to_le_bytes());
                                part.iter()
                                    .for_each(|x| bytes.extend_from_slice(&x.to_le_bytes()));
                            }
                            bytes.extend_from_slice(&(h.len() as u64).to_le_bytes());
                            h.iter()
                                .for_each(|x| bytes.extend_from_slice(&x.to_le_bytes()));
                            std::fs::write(format!("{dir}/L{l}_p{p}_{name}.bin"), bytes).unwrap();
                        }
                        for (kind, thr) in [
                            ("auto", SupernodalThreshold::AUTO),
                            ("simplicial", SupernodalThreshold::FORCE_SIMPLICIAL),
                            ("supernodal", SupernodalThreshold::FORCE_SUPERNODAL),
                        ] {
                            if kind == "simplicial" && l > 128 {
                                continue; // 20x slower already at L = 128
                            }
                            let sym = SymbolicSparseColMatRef::new_checked(
                                pat.n,
                                pat.n,
                                &pat.col_ptr,
                                None,
                                &pat.row_idx,
                            );
                            let (fwd, inv) = expand(&perm, pat.n);
                            let pr = faer::perm::PermRef::new_checked(&fwd, &inv, pat.n);
                            let params = faer::sparse::linalg::cholesky::CholeskySymbolicParams {
                                supernodal_flop_ratio_threshold: thr,
                                ..Default::default()
                            };
                            let s = factorize_symbolic_cholesky(
                                sym,
                                Side::Lower,
                                SymmetricOrdering::Custom(pr),
                                params,
                            )
                            .unwrap();
                            let kind = match (kind, s.raw()) {
                                ("auto", SymbolicCholeskyRaw::Supernodal(_)) => "auto=supernodal",
                                ("auto", _) => "auto=simplicial",
                                (k, _) => k,
                            };
                            let mut buf = MemBuffer::new(s.factorize_numeric_llt_scratch::<f64>(
                                Par::Seq,
                                Default::default(),
                            ));
                            let mut lv = vec![0.0; s.len_val()];
                            let mat = SparseColMatRef::new(sym, &h);
                            let reps = if l >= 128 { 2 } else { 7 };
                            let mut best = f64::INFINITY;
                            for _ in 0..reps {
                                let t0 = std::time::Instant::now();
                                s.factorize_numeric_llt::<f64>(
                                    &mut lv,
                                    mat,
                                    Side::Lower,
                                    LltRegularization {
                                        dynamic_regularization_delta: shift,
                                        dynamic_regularization_epsilon: shift,
                                    },
                                    Par::Seq,
                                    MemStack::new(&mut buf),
                                    Default::default(),
                                )
                                .unwrap();
                                best = best.min(t0.elapsed().as_secs_f64() * 1e3);
                            }
                            println!(
                                "| {l} | {p} | {name} | {o:?} | {kind} | {} | {best:.2} |",
                                s.len_val()
                            );
                        }
                    }
                }
            }
        }
    }
}
