//! Triangular solves with a supernodal Cholesky factor (faer's layout:
//! per supernode a column-major block, its diagonal block on top, then the
//! rows of its pattern), for `L L^T` and `L D L^T`, in the factor's own
//! precision, and a numeric `L D L^T` for sparse factors of narrow
//! supernodes (`sparse::OWN_LDLT_FLOPS`). `sparse::Cholesky` permutes
//! around them.

use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;

use crate::factor::Values;

/// The arithmetic of a factor's solves: each runs in its factor's own
/// precision, the f32 copy's in f32 (twice the lanes per vector; its
/// rounding is far below a stale factor's error).
pub(crate) trait Real:
    Copy
    + Default
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::Mul<Output = Self>
    + std::ops::Div<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::DivAssign
{
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
}
impl Real for f64 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
}
impl Real for f32 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
}

/// `sum a_i b_i` in eight fixed lanes (the same rounding on every machine).
#[inline(always)]
fn lane_dot<T: Real>(a: &[T], b: &[T]) -> T {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    let mut acc = [T::default(); 8];
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (&x, &y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// `x <- F^-1 x` over a supernodal analysis, `x` in elimination order,
/// `w` scratch, in `T`'s arithmetic. faer's own solve calls a general
/// triangular solve and a general product per supernode, made for wide
/// ones; these lattices' are narrow (at L = 64 45-50 % of them four
/// columns or fewer). Here `[x_top; x_pattern]` is gathered into `w` and the
/// columns are taken four at a time, so each panel is one pass over `w`
/// (forward: the rows below updated by four columns at once; backward:
/// four dot products at once). At L = 64 and 128 it takes 0.78-0.99x
/// faer's time in f64 and 0.82-1.08x in f32 (`f32_table`); the diluted
/// standard scenes' wall time 0.88-0.94x.
pub(crate) fn supernodal_solve<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { supernodal_solve_avx2(sn, ldlt, l, x, w) };
    }
    supernodal_solve_body(sn, ldlt, l, x, w)
}

/// The same body compiled for AVX2 (no FMA: products and sums round as in
/// the portable one, so both give the same bits).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn supernodal_solve_avx2<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
) {
    supernodal_solve_body(sn, ldlt, l, x, w)
}

/// [`supernodal_solve`] with the supernodes of a [`Split`]: its groups'
/// halves run at once, `b`'s on the helper thread if it is free
/// ([`crate::pair`]), and give the same bits either way. `xb` and `wb` are
/// `b`'s own copy of `x`'s rows and its scratch. True if the helper ran a
/// half.
#[allow(clippy::too_many_arguments)]
pub(crate) fn split_solve<T: Real + Send + Sync>(
    sn: &SymbolicSupernodalCholesky<u32>,
    split: &Split,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
    xb: &mut Vec<f64>,
    wb: &mut Vec<T>,
) -> bool {
    // `b` sees its own rows and sums its updates of `top`'s from zero.
    xb.resize(x.len(), 0.0);
    for &(c0, c1) in &split.b_cols {
        xb[c0 as usize..c1 as usize].copy_from_slice(&x[c0 as usize..c1 as usize]);
    }
    for &(c0, c1) in &split.top_cols {
        xb[c0 as usize..c1 as usize].fill(0.0);
    }
    let forward = crate::pair::join(
        || pass(sn, ldlt, l, x, w, &split.a, false),
        || pass(sn, ldlt, l, xb, wb, &split.b, false),
    );
    for &(c0, c1) in &split.b_cols {
        x[c0 as usize..c1 as usize].copy_from_slice(&xb[c0 as usize..c1 as usize]);
    }
    for &(c0, c1) in &split.top_cols {
        for c in c0 as usize..c1 as usize {
            x[c] += xb[c];
        }
    }
    pass(sn, ldlt, l, x, w, &split.top, false);
    pass(sn, ldlt, l, x, w, &split.top, true);
    for &(c0, c1) in &split.top_cols {
        xb[c0 as usize..c1 as usize].copy_from_slice(&x[c0 as usize..c1 as usize]);
    }
    let backward = crate::pair::join(
        || pass(sn, ldlt, l, x, w, &split.a, true),
        || pass(sn, ldlt, l, xb, wb, &split.b, true),
    );
    for &(c0, c1) in &split.b_cols {
        x[c0 as usize..c1 as usize].copy_from_slice(&xb[c0 as usize..c1 as usize]);
    }
    forward || backward
}

/// One half of a solve over the supernodes `order` (ascending): forward
/// in that order, or backward in reverse.
fn pass<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
    order: &[u32],
    backward: bool,
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { pass_avx2(sn, ldlt, l, x, w, order, backward) };
    }
    pass_body(sn, ldlt, l, x, w, order, backward)
}

/// [`pass`] compiled for AVX2, as [`supernodal_solve_avx2`].
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn pass_avx2<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
    order: &[u32],
    backward: bool,
) {
    pass_body(sn, ldlt, l, x, w, order, backward)
}

#[inline(always)]
fn pass_body<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
    order: &[u32],
    backward: bool,
) {
    let order = order.iter().map(|&s| s as usize);
    if backward {
        backward_body(sn, ldlt, l, x, w, order.rev())
    } else {
        forward_body(sn, ldlt, l, x, w, order)
    }
}

#[inline(always)]
fn supernodal_solve_body<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
) {
    forward_body(sn, ldlt, l, x, w, 0..sn.n_supernodes());
    backward_body(sn, ldlt, l, x, w, (0..sn.n_supernodes()).rev());
}

/// A supernode's columns, pattern and values.
#[inline(always)]
fn block<'a, T>(
    sn: &'a SymbolicSupernodalCholesky<u32>,
    l: &'a [T],
    s: usize,
) -> (usize, usize, &'a [u32], &'a [T]) {
    let start = sn.supernode_begin()[s] as usize;
    let ncols = sn.supernode_end()[s] as usize - start;
    let pattern =
        &sn.row_idx()[sn.col_ptr_for_row_idx()[s] as usize..][..sn.nnz_per_super()[s] as usize];
    let vals = &l[sn.col_ptr_for_val()[s] as usize..sn.col_ptr_for_val()[s + 1] as usize];
    (start, ncols, pattern, vals)
}

/// The forward half (`L y = x`, and `D`) over the supernodes `order`, in
/// which each comes after its descendants: each scatters its update into
/// its pattern's rows of `x`.
#[inline(always)]
fn forward_body<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
    order: impl Iterator<Item = usize>,
) {
    for s in order {
        let (start, ncols, pattern, vals) = block(sn, l, s);
        let nrows = ncols + pattern.len();
        w.clear();
        w.extend(x[start..start + ncols].iter().map(|&v| T::from_f64(v)));
        w.resize(nrows, T::default());
        let col = |j: usize| &vals[j * nrows..(j + 1) * nrows];
        let mut j = 0;
        while j < ncols {
            let b = (ncols - j).min(COLS);
            // The triangle of the panel's columns, then the rows below it
            // updated by all of them at once (one pass over `w`).
            for jj in j..j + b {
                let c = col(jj);
                if !ldlt {
                    w[jj] /= c[jj];
                }
                let wj = w[jj];
                for ii in jj + 1..j + b {
                    w[ii] -= c[ii] * wj;
                }
            }
            let rest = j + b..nrows;
            if b == COLS {
                let (c0, c1, c2, c3) = (col(j), col(j + 1), col(j + 2), col(j + 3));
                let (w0, w1, w2, w3) = (w[j], w[j + 1], w[j + 2], w[j + 3]);
                for i in rest {
                    w[i] -= (c0[i] * w0 + c1[i] * w1) + (c2[i] * w2 + c3[i] * w3);
                }
            } else if b == 2 {
                // Two-dof supernodes: one pass, each row rounded as in two.
                let (c0, c1) = (col(j), col(j + 1));
                let (w0, w1) = (w[j], w[j + 1]);
                for i in rest {
                    w[i] = (w[i] - c0[i] * w0) - c1[i] * w1;
                }
            } else {
                for jj in j..j + b {
                    let (c, wj) = (col(jj), w[jj]);
                    for i in rest.clone() {
                        w[i] -= c[i] * wj;
                    }
                }
            }
            j += b;
        }
        for (&r, &v) in pattern.iter().zip(&w[ncols..]) {
            x[r as usize] += v.to_f64();
        }
        for j in 0..ncols {
            let v = if ldlt {
                w[j] / vals[j * nrows + j]
            } else {
                w[j]
            };
            x[start + j] = v.to_f64();
        }
    }
}

/// The backward half (`L^T x = y`) over the supernodes `order`, in which
/// each comes after its ancestors: each reads its pattern's rows of `x`
/// and writes its own columns alone.
#[inline(always)]
fn backward_body<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
    order: impl Iterator<Item = usize>,
) {
    for s in order {
        let (start, ncols, pattern, vals) = block(sn, l, s);
        let nrows = ncols + pattern.len();
        w.clear();
        w.extend(x[start..start + ncols].iter().map(|&v| T::from_f64(v)));
        w.extend(pattern.iter().map(|&r| T::from_f64(x[r as usize])));
        let col = |j: usize| &vals[j * nrows..(j + 1) * nrows];
        let mut e = ncols;
        while e > 0 {
            let b = e.min(COLS);
            let j = e - b;
            // The rows below the panel against all its columns at once,
            // then the panel's triangle.
            if b == COLS {
                let d = lane_dot4(
                    [
                        &col(j)[e..],
                        &col(j + 1)[e..],
                        &col(j + 2)[e..],
                        &col(j + 3)[e..],
                    ],
                    &w[e..],
                );
                for k in 0..COLS {
                    w[j + k] -= d[k];
                }
            } else {
                for jj in j..e {
                    let d = lane_dot(&col(jj)[e..], &w[e..]);
                    w[jj] -= d;
                }
            }
            for jj in (j..e).rev() {
                let c = col(jj);
                let mut wj = w[jj] - lane_dot(&c[jj + 1..e], &w[jj + 1..e]);
                if !ldlt {
                    wj /= c[jj];
                }
                w[jj] = wj;
            }
            e = j;
        }
        for (v, &y) in x[start..start + ncols].iter_mut().zip(&w[..ncols]) {
            *v = y.to_f64();
        }
    }
}

/// The rows of supernode `s`'s block below its diagonal (ascending).
pub(crate) fn pattern(sn: &SymbolicSupernodalCholesky<u32>, s: usize) -> &[u32] {
    &sn.row_idx()[sn.col_ptr_for_row_idx()[s] as usize..][..sn.nnz_per_super()[s] as usize]
}

/// The supernode of each column of `sn`'s factor.
pub(crate) fn owners(sn: &SymbolicSupernodalCholesky<u32>) -> Vec<u32> {
    let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
    let mut owner = vec![0u32; end.last().map_or(0, |&e| e as usize)];
    for s in 0..sn.n_supernodes() {
        owner[begin[s] as usize..end[s] as usize].fill(s as u32);
    }
    owner
}

/// A factor's supernodes split for two threads (Geist and Ng's
/// subtree-to-subcube mapping, for two): two groups of disjoint subtrees of
/// the supernodal elimination tree, `a` and `b`, and the supernodes above
/// them, `top`. In the forward half `a` and `b` touch no common row but
/// `top`'s: `b` sums its updates of them apart and they are added after, so
/// the bits depend on the split, never on whether a second thread ran it.
/// In the backward half both read `top` and write their own columns.
#[derive(Debug, Clone)]
pub(crate) struct Split {
    /// Each group's supernodes in ascending order (descendants first).
    pub a: Vec<u32>,
    pub b: Vec<u32>,
    pub top: Vec<u32>,
    /// Column ranges of `b`'s and `top`'s supernodes.
    b_cols: Vec<(u32, u32)>,
    top_cols: Vec<(u32, u32)>,
    /// The work in each part, as estimated (factor values for a solve's
    /// split, flops for a factorisation's).
    pub work: [u64; 3],
}

impl Split {
    /// The split of `sn` for its solves: [`Split::with_work`] in factor
    /// values (a solve's work is about proportional).
    pub fn new(sn: &SymbolicSupernodalCholesky<u32>, gain: f64) -> Option<Split> {
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        let work = (0..sn.n_supernodes())
            .map(|s| {
                let ncols = (end[s] - begin[s]) as u64;
                ncols * (ncols + sn.nnz_per_super()[s] as u64)
            })
            .collect();
        Split::with_work(sn, &owners(sn), work, gain)
    }

    /// The split whose estimated time, `max(a, b) + top` in `work` (per
    /// supernode), is least; None if that is not below `gain` times the
    /// whole. `owner` is [`owners`]`(sn)`.
    pub fn with_work(
        sn: &SymbolicSupernodalCholesky<u32>,
        owner: &[u32],
        work: Vec<u64>,
        gain: f64,
    ) -> Option<Split> {
        let ns = sn.n_supernodes();
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        // A supernode's parent holds its pattern's first row (its nearest
        // ancestor); parents come after their children.
        let mut parent = vec![NONE; ns];
        let mut children: Vec<Vec<u32>> = vec![Vec::new(); ns];
        for s in 0..ns {
            let rows = sn.nnz_per_super()[s] as usize;
            if rows > 0 {
                let r = sn.row_idx()[sn.col_ptr_for_row_idx()[s] as usize];
                parent[s] = owner[r as usize];
                children[parent[s] as usize].push(s as u32);
            }
        }
        let mut subtree = work.clone();
        for s in 0..ns {
            if parent[s] != NONE {
                subtree[parent[s] as usize] += subtree[s];
            }
        }
        let total: u64 = work.iter().sum();
        // Expand the heaviest subtree of the frontier into its children
        // until the top alone costs more than the best split so far.
        let mut frontier: Vec<u32> = (0..ns as u32)
            .filter(|&s| parent[s as usize] == NONE)
            .collect();
        let mut top_work = 0u64;
        // (cost, the frontier's supernodes in group b, those in a)
        let mut best: Option<(u64, Vec<u32>, Vec<u32>)> = None;
        loop {
            // Greedy: heaviest first into the lighter group.
            frontier.sort_by_key(|&s| std::cmp::Reverse((subtree[s as usize], s)));
            let mut bins = [0u64; 2];
            let (mut ga, mut gb) = (Vec::new(), Vec::new());
            for &s in &frontier {
                if bins[1] < bins[0] {
                    bins[1] += subtree[s as usize];
                    gb.push(s);
                } else {
                    bins[0] += subtree[s as usize];
                    ga.push(s);
                }
            }
            let cost = bins[0].max(bins[1]) + top_work;
            if best.as_ref().is_none_or(|b| cost < b.0) {
                best = Some((cost, ga, gb));
            }
            let best_cost = best.as_ref().map_or(u64::MAX, |b| b.0);
            let Some(&h) = frontier.first() else { break };
            if children[h as usize].is_empty() || top_work >= best_cost {
                break;
            }
            frontier.remove(0);
            top_work += work[h as usize];
            frontier.extend_from_slice(&children[h as usize]);
        }
        let (cost, roots_a, roots_b) = best?;
        if roots_b.is_empty() || cost as f64 >= gain * total as f64 {
            return None;
        }
        // Groups: 0 a, 1 b, 2 top; a supernode takes its parent's group
        // unless it is a root of one (visited parents first).
        let mut group = vec![2u8; ns];
        for &s in &roots_a {
            group[s as usize] = 0;
        }
        for &s in &roots_b {
            group[s as usize] = 1;
        }
        for s in (0..ns).rev() {
            if group[s] == 2 && parent[s] != NONE && group[parent[s] as usize] != 2 {
                group[s] = group[parent[s] as usize];
            }
        }
        let mut split = Split {
            a: Vec::new(),
            b: Vec::new(),
            top: Vec::new(),
            b_cols: Vec::new(),
            top_cols: Vec::new(),
            work: [0; 3],
        };
        for s in 0..ns {
            let g = group[s];
            split.work[g as usize] += work[s];
            let cols = (begin[s], end[s]);
            match g {
                0 => split.a.push(s as u32),
                1 => {
                    split.b.push(s as u32);
                    split.b_cols.push(cols);
                }
                _ => {
                    split.top.push(s as u32);
                    split.top_cols.push(cols);
                }
            }
        }
        Some(split)
    }
}

/// Columns of a supernode's panel in [`supernodal_solve`].
const COLS: usize = 4;

/// Four dot products of `a[k]` with one `b` in one pass over `b`, each in
/// four fixed lanes. Each column has its own accumulator array: with one
/// `[[T; 4]; 4]` the compiler vectorised across the columns, with shuffles.
/// The same bits in less time (with the two-column forward update fused):
/// one f32 solve of the L = 64 p = 0.8 rest factor in `f32_table`
/// (nested dissection, best of 5), sparsified 0.379 -> 0.338-0.342 ms,
/// exact 0.634 -> 0.603-0.619; in a scratch timing of 3000 solves (AMD-ordered
/// sparsified, min of 7) 0.32 -> 0.29 ms.
#[inline(always)]
fn lane_dot4<T: Real>(a: [&[T]; 4], b: &[T]) -> [T; 4] {
    let n = b.len();
    let [a0, a1, a2, a3] = a.map(|a| &a[..n]);
    let (mut s0, mut s1, mut s2, mut s3) = (
        [T::default(); 4],
        [T::default(); 4],
        [T::default(); 4],
        [T::default(); 4],
    );
    let body = n - n % 4;
    for ((((bc, c0), c1), c2), c3) in b[..body]
        .chunks_exact(4)
        .zip(a0.chunks_exact(4))
        .zip(a1.chunks_exact(4))
        .zip(a2.chunks_exact(4))
        .zip(a3.chunks_exact(4))
    {
        for q in 0..4 {
            s0[q] += c0[q] * bc[q];
        }
        for q in 0..4 {
            s1[q] += c1[q] * bc[q];
        }
        for q in 0..4 {
            s2[q] += c2[q] * bc[q];
        }
        for q in 0..4 {
            s3[q] += c3[q] * bc[q];
        }
    }
    let mut out = [s0, s1, s2, s3].map(|v| (v[0] + v[2]) + (v[1] + v[3]));
    for (k, ak) in [a0, a1, a2, a3].iter().enumerate() {
        for q in body..n {
            out[k] += ak[q] * b[q];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
    use faer::linalg::cholesky::llt::factor::LltRegularization;
    use faer::sparse::linalg::cholesky::{
        factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholeskyRaw, SymmetricOrdering,
    };
    use faer::sparse::linalg::SupernodalThreshold;
    use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
    use faer::{Conj, MatMut, Par, Side};

    /// `a`, `b` and `top` cover every supernode once, each as the
    /// subtrees of its roots: no supernode of `a` or `b` has an ancestor in
    /// the other, `top` none outside `top`, and the estimate gains.
    fn split_is_a_partition_into_subtrees(sn: &SymbolicSupernodalCholesky<u32>, s: &Split) {
        let ns = sn.n_supernodes();
        let mut group = vec![u8::MAX; ns];
        for (g, list) in [&s.a, &s.b, &s.top].into_iter().enumerate() {
            assert!(list.windows(2).all(|p| p[0] < p[1]));
            for &k in list {
                assert_eq!(group[k as usize], u8::MAX, "supernode {k} twice");
                group[k as usize] = g as u8;
            }
        }
        assert!(group.iter().all(|&g| g != u8::MAX));
        let owner = |c: u32| {
            (0..ns)
                .find(|&t| sn.supernode_begin()[t] <= c && c < sn.supernode_end()[t])
                .unwrap()
        };
        for k in 0..ns {
            let pattern = &sn.row_idx()[sn.col_ptr_for_row_idx()[k] as usize..]
                [..sn.nnz_per_super()[k] as usize];
            for &r in pattern {
                let g = group[owner(r)];
                assert!(
                    g == group[k] || g == 2,
                    "supernode {k} of group {} reaches group {g}",
                    group[k]
                );
            }
        }
        assert!(!s.a.is_empty() && !s.b.is_empty());
        let total: u64 = s.work.iter().sum();
        assert!(s.work[0].max(s.work[1]) + s.work[2] < total);
    }

    /// [`split_solve`] on one thread and on two (the helper taking `b`'s
    /// halves): the same bits, and those of the unsplit solve up to
    /// rounding.
    fn split_solves_as_one_thread<T: Real + Send + Sync>(
        sn: &SymbolicSupernodalCholesky<u32>,
        split: &Split,
        ldlt: bool,
        l: &[T],
        rhs: &[f64],
        unsplit: &[f64],
    ) {
        let solve = |threads: usize| {
            let (mut x, mut w, mut xb, mut wb) = (rhs.to_vec(), vec![], vec![], vec![]);
            let _busy: Vec<_> = (0..if threads == 1 { 64 } else { 0 })
                .map(|_| crate::pair::Running::enter())
                .collect();
            crate::pair::FORCE.with(|f| f.set(threads == 2));
            let mut helped = false;
            for _ in 0..200 {
                x.copy_from_slice(rhs);
                helped = split_solve(sn, split, ldlt, l, &mut x, &mut w, &mut xb, &mut wb);
                if helped || threads == 1 {
                    break;
                }
            }
            crate::pair::FORCE.with(|f| f.set(false));
            (x, helped)
        };
        let ((one, helped1), (two, helped2)) = (solve(1), solve(2));
        assert!(!helped1);
        assert!(
            helped2 || crate::pair::cores() < 2,
            "the helper never ran a half"
        );
        assert!(one
            .iter()
            .zip(&two)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        let big = unsplit.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let apart = one
            .iter()
            .zip(unsplit)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
            / big;
        let eps = if std::mem::size_of::<T>() == 4 {
            1e-5
        } else {
            1e-13
        };
        assert!(apart < eps, "ldlt {ldlt}: split {apart} from unsplit");
    }

    /// `supernodal_solve` against faer's own supernodal solve, on a scalar
    /// grid Laplacian (AMD gives supernodes of every width mod 4, one
    /// panel and less): the same solution in f64 for `L L^T` and for
    /// `L D L^T` of an indefinite shift, and from f32 values as close to
    /// it as faer's f32 solve; the portable body and the AVX2 one give the
    /// same bits. (The permutations around it are checked by
    /// `sparse::tests::cholesky_solves_the_assembled_system`.)
    #[test]
    fn supernodal_solve_matches_faers_on_every_panel_shape() {
        use faer::sparse::linalg::cholesky::supernodal::{SupernodalLdltRef, SupernodalLltRef};
        let side = 24;
        let n = side * side;
        let (mut col_ptr, mut row_idx) = (vec![0u32], Vec::new());
        for c in 0..n {
            let (x, y) = (c % side, c / side);
            row_idx.push(c as u32);
            if x + 1 < side {
                row_idx.push(c as u32 + 1);
            }
            if y + 1 < side {
                row_idx.push((c + side) as u32);
            }
            col_ptr.push(row_idx.len() as u32);
        }
        let sym = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        let symbolic =
            factorize_symbolic_cholesky(sym, Side::Lower, SymmetricOrdering::Amd, params).unwrap();
        let SymbolicCholeskyRaw::Supernodal(sn) = symbolic.raw() else {
            panic!("not supernodal");
        };
        let widths: Vec<u32> = (0..sn.n_supernodes())
            .map(|s| sn.supernode_end()[s] - sn.supernode_begin()[s])
            .collect();
        for r in 0..4 {
            assert!(widths.iter().any(|&w| w > 4 && w % 4 == r), "{widths:?}");
        }
        assert!(widths.iter().any(|&w| w < 4));
        let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let mut stack = MemBuffer::new(sn.solve_in_place_scratch::<f64>(1, Par::Seq));
        let mut stack32 = MemBuffer::new(sn.solve_in_place_scratch::<f32>(1, Par::Seq));
        let mut buf = MemBuffer::new(
            symbolic
                .factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default())
                .or(symbolic.factorize_numeric_ldlt_scratch::<f64>(Par::Seq, Default::default())),
        );
        // 4 on the diagonal, -1 off it, shifted: definite, or with the
        // grid's lowest modes negative. The solves act in faer's AMD order,
        // both alike.
        for (ldlt, shift) in [(false, 0.01), (true, -0.05)] {
            let vals: Vec<f64> = (0..n)
                .flat_map(|c| {
                    let k = (col_ptr[c + 1] - col_ptr[c]) as usize;
                    std::iter::once(4.0 + shift).chain(std::iter::repeat_n(-1.0, k - 1))
                })
                .collect();
            let mat = SparseColMatRef::new(sym, &vals);
            let mut l = vec![0.0; symbolic.len_val()];
            let stack_f = MemStack::new(&mut buf);
            if ldlt {
                let reg = LdltRegularization::default();
                symbolic
                    .factorize_numeric_ldlt(
                        &mut l,
                        mat,
                        Side::Lower,
                        reg,
                        Par::Seq,
                        stack_f,
                        Default::default(),
                    )
                    .unwrap();
            } else {
                let reg = LltRegularization::default();
                symbolic
                    .factorize_numeric_llt(
                        &mut l,
                        mat,
                        Side::Lower,
                        reg,
                        Par::Seq,
                        stack_f,
                        Default::default(),
                    )
                    .unwrap();
            }
            let l32: Vec<f32> = l.iter().map(|&v| v as f32).collect();
            let mut want = rhs.clone();
            let mut want32: Vec<f32> = rhs.iter().map(|&v| v as f32).collect();
            let x = MatMut::from_column_major_slice_mut(&mut want[..], n, 1);
            let x32 = MatMut::from_column_major_slice_mut(&mut want32[..], n, 1);
            let (st, st32) = (MemStack::new(&mut stack), MemStack::new(&mut stack32));
            if ldlt {
                SupernodalLdltRef::new(sn, &l).solve_in_place_with_conj(Conj::No, x, Par::Seq, st);
                SupernodalLdltRef::new(sn, &l32).solve_in_place_with_conj(
                    Conj::No,
                    x32,
                    Par::Seq,
                    st32,
                );
            } else {
                SupernodalLltRef::new(sn, &l).solve_in_place_with_conj(Conj::No, x, Par::Seq, st);
                SupernodalLltRef::new(sn, &l32).solve_in_place_with_conj(
                    Conj::No,
                    x32,
                    Par::Seq,
                    st32,
                );
            }
            let (mut got, mut got32) = (rhs.clone(), rhs.clone());
            supernodal_solve(sn, ldlt, &l, &mut got, &mut Vec::new());
            supernodal_solve(sn, ldlt, &l32, &mut got32, &mut Vec::new());
            // The portable body gives the same bits as the AVX2 one.
            let (mut portable, mut portable32) = (rhs.clone(), rhs.clone());
            supernodal_solve_body(sn, ldlt, &l, &mut portable, &mut Vec::new());
            supernodal_solve_body(sn, ldlt, &l32, &mut portable32, &mut Vec::new());
            assert!(portable
                .iter()
                .zip(&got)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            assert!(portable32
                .iter()
                .zip(&got32)
                .all(|(a, b)| a.to_bits() == b.to_bits()));
            let big = want.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let off = |x: &mut dyn Iterator<Item = f64>| {
                x.zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max) / big
            };
            let ours = off(&mut got.iter().copied());
            assert!(ours < 1e-11, "ldlt {ldlt}: {ours}");
            // Split in two: the same bits on one thread and on two (the
            // helper taking `b`'s halves), close to the unsplit solution.
            let split = Split::new(sn, 1.0).expect("a grid's tree splits");
            split_is_a_partition_into_subtrees(sn, &split);
            split_solves_as_one_thread(sn, &split, ldlt, &l, &rhs, &got);
            split_solves_as_one_thread(sn, &split, ldlt, &l32, &rhs, &got32);
            let (ours32, faers32) = (
                off(&mut got32.iter().copied()),
                off(&mut want32.iter().map(|&v| v as f64)),
            );
            // f32 rounding grows with the condition number; ours is of the
            // order of faer's.
            assert!(
                ours32 < 3.0 * faers32.max(1e-7),
                "ldlt {ldlt}: {ours32}, faer's {faers32}"
            );
        }
    }
}

/// Scratch of [`supernodal_ldlt`], kept with the factor (one analysis).
#[derive(Default)]
pub(crate) struct LdltScratch {
    /// Row -> its row in the supernode being factored.
    pos: Vec<u32>,
    /// Column -> its supernode.
    owner: Vec<u32>,
    /// Per supernode: the first of the descendants whose next row lies in
    /// it, and the next such descendant of the same list.
    head: Vec<u32>,
    link: Vec<u32>,
    /// Per supernode: its first pattern row not yet used by an update.
    next: Vec<u32>,
    /// One column of a descendant's update.
    col: Vec<f64>,
    /// A descendant's rows in the target times its pivots.
    scaled: Vec<f64>,
    /// The one-thread update order, for [`supernodal_ldlt_split`].
    order: Option<LdltOrder>,
    /// The helper thread's `pos`, `scaled` and `col` there.
    second: Option<Box<LdltScratch>>,
}

const NONE: u32 = u32::MAX;

/// `out[t] = sum_k L[row + t, k] f[k]` for `R` rows of a descendant's block
/// (`dn` rows per column, column-major), summed in registers in column
/// order (as one pass per column would round).
#[inline(always)]
fn rows_times<const R: usize>(l: &[f64], dn: usize, row: usize, f: &[f64], out: &mut [f64]) {
    let mut acc = [0.0f64; R];
    for (k, &fk) in f.iter().enumerate() {
        let src = &l[k * dn + row..][..R];
        for t in 0..R {
            acc[t] += src[t] * fk;
        }
    }
    out[..R].copy_from_slice(&acc);
}

/// Numeric `L D L^T` without pivoting over `sn`, of the lower triangle
/// `(a_ptr, a_idx, a_val)` (CSC, in elimination order), into `l` in faer's
/// layout: unit `L` below each supernode's diagonal, `D` on it. A pivot
/// of magnitude `<= floor` is set to `floor` with its sign (+ for zero), as
/// faer's dynamic regularisation without signs (delta = epsilon = floor).
/// Returns false on a zero or non-finite pivot.
///
/// Left-looking, each descendant's update one target column at a time
/// (eight rows summed over its columns in registers), the supernode's own
/// block by plain loops: for sparse factors of narrow supernodes (the
/// solver's patches: ~750 dofs, ~110 supernodes of ~7 columns) faer's
/// general kernels cost more in dispatch than in flops. Plain products
/// and sums (no FMA): the same bits on every machine.
///
/// With `split`, by [`supernodal_ldlt_split`] (the same bits).
#[allow(clippy::too_many_arguments)]
pub(crate) fn supernodal_ldlt(
    sn: &SymbolicSupernodalCholesky<u32>,
    split: Option<&Split>,
    a_ptr: &[u32],
    a_idx: &[u32],
    a_val: &[f64],
    floor: f64,
    l: &mut [f64],
    w: &mut LdltScratch,
) -> bool {
    if let Some(split) = split {
        return supernodal_ldlt_split(sn, split, a_ptr, a_idx, a_val, floor, l, w).0;
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above).
        return unsafe { supernodal_ldlt_avx2(sn, a_ptr, a_idx, a_val, floor, l, w) };
    }
    supernodal_ldlt_body(sn, a_ptr, a_idx, a_val, floor, l, w)
}

/// The same body compiled for AVX2 (no FMA: the same bits as the portable
/// one).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn supernodal_ldlt_avx2(
    sn: &SymbolicSupernodalCholesky<u32>,
    a_ptr: &[u32],
    a_idx: &[u32],
    a_val: &[f64],
    floor: f64,
    l: &mut [f64],
    w: &mut LdltScratch,
) -> bool {
    supernodal_ldlt_body(sn, a_ptr, a_idx, a_val, floor, l, w)
}

#[inline(always)]
fn supernodal_ldlt_body(
    sn: &SymbolicSupernodalCholesky<u32>,
    a_ptr: &[u32],
    a_idx: &[u32],
    a_val: &[f64],
    floor: f64,
    l: &mut [f64],
    w: &mut LdltScratch,
) -> bool {
    let begin = sn.supernode_begin();
    let end = sn.supernode_end();
    let val_ptr = sn.col_ptr_for_val();
    let ns = sn.n_supernodes();
    let n = a_ptr.len() - 1;
    w.pos.resize(n, 0);
    // A scratch serves one analysis (its factor's): the map once.
    if w.owner.len() != n {
        w.owner = owners(sn);
    }
    w.head.clear();
    w.head.resize(ns, NONE);
    w.link.resize(ns, NONE);
    w.next.resize(ns, 0);
    for s in 0..ns {
        let (b, e) = (begin[s] as usize, end[s] as usize);
        let ws = e - b;
        let pat = pattern(sn, s);
        let nrows = ws + pat.len();
        let (done, rest) = l.split_at_mut(val_ptr[s] as usize);
        let blk = &mut rest[..nrows * ws];
        start_block(blk, b, e, pat, (a_ptr, a_idx, a_val), &mut w.pos);
        // Updates from the descendants with rows in [b, e).
        let mut d = w.head[s];
        while d != NONE {
            let du = d as usize;
            let follow = w.link[du];
            let wd = (end[du] - begin[du]) as usize;
            let dpat = pattern(sn, du);
            let dblk = &done[val_ptr[du] as usize..][..(wd + dpat.len()) * wd];
            let q0 = w.next[du] as usize;
            let q1 = q0 + dpat[q0..].iter().take_while(|&&r| (r as usize) < e).count();
            let up = Update {
                dblk,
                wd,
                dpat,
                q0,
                q1,
            };
            up.apply(blk, nrows, b, &w.pos, &mut w.scaled, &mut w.col);
            w.next[du] = q1 as u32;
            if q1 < dpat.len() {
                let t = w.owner[dpat[q1] as usize] as usize;
                w.link[du] = w.head[t];
                w.head[t] = d;
            }
            d = follow;
        }
        if !own_columns(blk, ws, nrows, floor) {
            return false;
        }
        if !pat.is_empty() {
            w.next[s] = 0;
            let t = w.owner[pat[0] as usize] as usize;
            w.link[s] = w.head[t];
            w.head[t] = s as u32;
        }
    }
    true
}

/// Zeroes supernode `[b, e)`'s block (`pat` its rows below), points `pos`
/// at its rows, and adds the matrix's columns `a` into it.
#[inline(always)]
fn start_block(
    blk: &mut [f64],
    b: usize,
    e: usize,
    pat: &[u32],
    (a_ptr, a_idx, a_val): (&[u32], &[u32], &[f64]),
    pos: &mut [u32],
) {
    let ws = e - b;
    let nrows = ws + pat.len();
    blk.fill(0.0);
    for k in 0..ws {
        pos[b + k] = k as u32;
    }
    for (k, &r) in pat.iter().enumerate() {
        pos[r as usize] = (ws + k) as u32;
    }
    for j in b..e {
        let c = (j - b) * nrows;
        for p in a_ptr[j] as usize..a_ptr[j + 1] as usize {
            blk[c + pos[a_idx[p] as usize] as usize] += a_val[p];
        }
    }
}

/// A finished descendant's update of one target: its block `dblk` (`wd`
/// columns, rows `dpat` below them), and the rows `q0..q1` of `dpat`
/// that lie in the target.
struct Update<'b> {
    dblk: &'b [f64],
    wd: usize,
    dpat: &'b [u32],
    q0: usize,
    q1: usize,
}

impl Update<'_> {
    /// Subtracts the update from the target's block (`nrows` rows, first
    /// column `b`; `pos` at its rows), one target column at a time.
    #[inline(always)]
    fn apply(
        &self,
        blk: &mut [f64],
        nrows: usize,
        b: usize,
        pos: &[u32],
        scaled: &mut Vec<f64>,
        col: &mut Vec<f64>,
    ) {
        let Update {
            dblk,
            wd,
            dpat,
            q0,
            q1,
        } = *self;
        let dn = wd + dpat.len();
        // scaled[jq * wd + k] = L_d[row q0 + jq, k] D_d[k].
        scaled.clear();
        scaled.resize((q1 - q0) * wd, 0.0);
        for k in 0..wd {
            let (c, dk) = (&dblk[k * dn + wd..][..dpat.len()], dblk[k * dn + k]);
            for jq in q0..q1 {
                scaled[(jq - q0) * wd + k] = c[jq] * dk;
            }
        }
        for jq in q0..q1 {
            let len = dpat.len() - jq;
            col.clear();
            col.resize(len, 0.0);
            let sc = &scaled[(jq - q0) * wd..][..wd];
            // Eight rows at a time, then four, then one.
            let top = wd + jq;
            let mut i = 0;
            while i + 8 <= len {
                rows_times::<8>(dblk, dn, top + i, sc, &mut col[i..]);
                i += 8;
            }
            while i + 4 <= len {
                rows_times::<4>(dblk, dn, top + i, sc, &mut col[i..]);
                i += 4;
            }
            while i < len {
                rows_times::<1>(dblk, dn, top + i, sc, &mut col[i..]);
                i += 1;
            }
            let c = (dpat[jq] as usize - b) * nrows;
            for (&r, &v) in dpat[jq..].iter().zip(col.iter()) {
                blk[c + pos[r as usize] as usize] -= v;
            }
        }
    }
}

/// The supernode's own `ws` columns of its block (`nrows` rows),
/// right-looking; false on a zero or non-finite pivot.
#[inline(always)]
fn own_columns(blk: &mut [f64], ws: usize, nrows: usize, floor: f64) -> bool {
    for k in 0..ws {
        let ck = k * nrows;
        let mut dk = blk[ck + k];
        if dk.abs() <= floor {
            dk = if dk < 0.0 { -floor } else { floor };
        }
        if dk == 0.0 || !dk.is_finite() {
            return false;
        }
        blk[ck + k] = dk;
        for j in k + 1..ws {
            let f = blk[ck + j] / dk;
            let (left, right) = blk.split_at_mut(j * nrows);
            let src = &left[ck + j..ck + nrows];
            for (o, &v) in right[j..nrows].iter_mut().zip(src) {
                *o -= v * f;
            }
        }
        for v in &mut blk[ck + k + 1..ck + nrows] {
            *v /= dk;
        }
    }
    true
}

/// The updates each supernode receives in [`supernodal_ldlt`], in the
/// order that function applies them (its lists of descendants are
/// last-in first-out, so not ascending): `(d, q0, q1)`, descendant `d`'s
/// pattern rows `q0..q1`. It depends on the structure alone.
pub(crate) struct LdltOrder {
    ptr: Vec<u32>,
    upd: Vec<[u32; 3]>,
}

impl LdltOrder {
    /// `supernodal_ldlt`'s list walk without the arithmetic.
    fn new(sn: &SymbolicSupernodalCholesky<u32>, owner: &[u32]) -> LdltOrder {
        let ns = sn.n_supernodes();
        let end = sn.supernode_end();
        let (mut head, mut link, mut next) = (vec![NONE; ns], vec![NONE; ns], vec![0u32; ns]);
        let mut ptr = Vec::with_capacity(ns + 1);
        let mut upd = Vec::new();
        ptr.push(0);
        for s in 0..ns {
            let e = end[s] as usize;
            let mut d = head[s];
            while d != NONE {
                let du = d as usize;
                let follow = link[du];
                let dpat = pattern(sn, du);
                let q0 = next[du] as usize;
                let q1 = q0 + dpat[q0..].iter().take_while(|&&r| (r as usize) < e).count();
                upd.push([d, q0 as u32, q1 as u32]);
                next[du] = q1 as u32;
                if q1 < dpat.len() {
                    let t = owner[dpat[q1] as usize] as usize;
                    link[du] = head[t];
                    head[t] = d;
                }
                d = follow;
            }
            let pat = pattern(sn, s);
            if !pat.is_empty() {
                let t = owner[pat[0] as usize] as usize;
                link[s] = head[t];
                head[t] = s as u32;
            }
            ptr.push(upd.len() as u32);
        }
        LdltOrder { ptr, upd }
    }

    fn of(&self, s: usize) -> &[[u32; 3]] {
        &self.upd[self.ptr[s] as usize..self.ptr[s + 1] as usize]
    }
}

/// [`supernodal_ldlt`] with `split`'s groups `a` and `b` factored at once
/// (`b` on the helper thread where one is free), then its top. Each
/// supernode receives the same updates in the same order as on one thread
/// ([`LdltOrder`]), so the factor has the same bits. Returns whether it
/// succeeded, and whether the helper ran `b`.
///
/// Measured (`fibernet solve`, 9 interleaved runs): L = 64 p = 0.48
/// kappa_tilde 1e-6, whose factor (200K values) splits into groups of
/// 1.8M and 1.5M flops and a top of 2.1M (estimated 0.72 of one
/// thread's), `factor_ms` 177 -> 146 (fastest), wall 568 -> 514 ms
/// (median), results identical. The patches' factors (~25K values) split
/// from 20K or 10K values showed no gain above the host's noise, so the
/// split starts at the faer path's 100K.
#[allow(clippy::too_many_arguments)]
pub(crate) fn supernodal_ldlt_split(
    sn: &SymbolicSupernodalCholesky<u32>,
    split: &Split,
    a_ptr: &[u32],
    a_idx: &[u32],
    a_val: &[f64],
    floor: f64,
    l: &mut [f64],
    w: &mut LdltScratch,
) -> (bool, bool) {
    assert_eq!(l.len(), sn.len_val());
    let n = a_ptr.len() - 1;
    if w.owner.len() != n {
        w.owner = owners(sn);
    }
    let LdltScratch {
        pos,
        owner,
        col,
        scaled,
        order,
        second,
        ..
    } = w;
    let order = &*order.get_or_insert_with(|| LdltOrder::new(sn, owner));
    let second = second.get_or_insert_with(Default::default);
    pos.resize(n, 0);
    second.pos.resize(n, 0);
    let a = (a_ptr, a_idx, a_val);
    let values = Values(l.as_mut_ptr());
    let mut mine = (pos, scaled, col);
    let mut theirs = (&mut second.pos, &mut second.scaled, &mut second.col);
    // SAFETY (all three runs): `l` holds `sn.len_val()` values; `a` and
    // `b` are disjoint unions of whole subtrees, so each supernode's
    // descendants are in its own group, before it, and no supernode of
    // one group is read or written by the other; the top runs after both.
    let (mut ra, mut rb) = (true, true);
    let helped = crate::pair::join(
        || ra = unsafe { ldlt_group(sn, order, &split.a, a, floor, values, &mut mine) },
        || rb = unsafe { ldlt_group(sn, order, &split.b, a, floor, values, &mut theirs) },
    );
    if !(ra && rb) {
        return (false, helped);
    }
    let rt = unsafe { ldlt_group(sn, order, &split.top, a, floor, values, &mut mine) };
    (rt, helped)
}

/// One thread's scratch of [`ldlt_group`]: `pos`, `scaled`, `col`.
type GroupScratch<'b> = (&'b mut Vec<u32>, &'b mut Vec<f64>, &'b mut Vec<f64>);

/// The supernodes `group` (ascending) of [`supernodal_ldlt_split`].
///
/// # Safety
/// `l` points to `sn.len_val()` values; every descendant of a supernode
/// of `group` is before it in `group` or finished, and no other thread
/// reads or writes the blocks of `group`'s supernodes meanwhile.
#[allow(clippy::too_many_arguments)]
unsafe fn ldlt_group(
    sn: &SymbolicSupernodalCholesky<u32>,
    order: &LdltOrder,
    group: &[u32],
    a: (&[u32], &[u32], &[f64]),
    floor: f64,
    l: Values,
    w: &mut GroupScratch,
) -> bool {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked just above); the rest is the
        // caller's.
        return unsafe { ldlt_group_avx2(sn, order, group, a, floor, l, w) };
    }
    unsafe { ldlt_group_body(sn, order, group, a, floor, l, w) }
}

/// The same body compiled for AVX2 (no FMA: the same bits).
///
/// # Safety
/// As [`ldlt_group`]'s, on a CPU with AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[allow(clippy::too_many_arguments)]
unsafe fn ldlt_group_avx2(
    sn: &SymbolicSupernodalCholesky<u32>,
    order: &LdltOrder,
    group: &[u32],
    a: (&[u32], &[u32], &[f64]),
    floor: f64,
    l: Values,
    w: &mut GroupScratch,
) -> bool {
    unsafe { ldlt_group_body(sn, order, group, a, floor, l, w) }
}

/// # Safety
/// As [`ldlt_group`]'s.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
unsafe fn ldlt_group_body(
    sn: &SymbolicSupernodalCholesky<u32>,
    order: &LdltOrder,
    group: &[u32],
    a: (&[u32], &[u32], &[f64]),
    floor: f64,
    l: Values,
    (pos, scaled, col): &mut GroupScratch,
) -> bool {
    let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
    let val_ptr = sn.col_ptr_for_val();
    for &s in group {
        let s = s as usize;
        let (b, e) = (begin[s] as usize, end[s] as usize);
        let ws = e - b;
        let pat = pattern(sn, s);
        let nrows = ws + pat.len();
        // SAFETY: s's block, written by this thread alone (caller).
        let blk =
            unsafe { std::slice::from_raw_parts_mut(l.0.add(val_ptr[s] as usize), nrows * ws) };
        start_block(blk, b, e, pat, a, pos);
        for &[d, q0, q1] in order.of(s) {
            let du = d as usize;
            let wd = (end[du] - begin[du]) as usize;
            let dpat = pattern(sn, du);
            // SAFETY: a finished descendant's block, disjoint from s's;
            // nothing writes it any more (caller).
            let dblk = unsafe {
                std::slice::from_raw_parts(l.0.add(val_ptr[du] as usize), (wd + dpat.len()) * wd)
            };
            let up = Update {
                dblk,
                wd,
                dpat,
                q0: q0 as usize,
                q1: q1 as usize,
            };
            up.apply(blk, nrows, b, pos, scaled, col);
        }
        if !own_columns(blk, ws, nrows, floor) {
            return false;
        }
    }
    true
}
