//! Triangular solves with a supernodal Cholesky factor (faer's layout:
//! per supernode a column-major block, its diagonal block on top, then the
//! rows of its pattern), for `L L^T` and `L D L^T`, in the factor's own
//! precision, and a numeric `L D L^T` for sparse factors of narrow
//! supernodes (`sparse::OWN_LDLT_FLOPS`). `sparse::Cholesky` permutes
//! around them.

use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;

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

#[inline(always)]
fn supernodal_solve_body<T: Real>(
    sn: &SymbolicSupernodalCholesky<u32>,
    ldlt: bool,
    l: &[T],
    x: &mut [f64],
    w: &mut Vec<T>,
) {
    let begin = sn.supernode_begin();
    let end = sn.supernode_end();
    let ri_ptr = sn.col_ptr_for_row_idx();
    let val_ptr = sn.col_ptr_for_val();
    let nnz = sn.nnz_per_super();
    let row_idx = sn.row_idx();
    let block = |s: usize| {
        let start = begin[s] as usize;
        let ncols = end[s] as usize - start;
        let pattern = &row_idx[ri_ptr[s] as usize..][..nnz[s] as usize];
        let vals = &l[val_ptr[s] as usize..val_ptr[s + 1] as usize];
        (start, ncols, pattern, vals)
    };
    for s in 0..sn.n_supernodes() {
        let (start, ncols, pattern, vals) = block(s);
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
    for s in (0..sn.n_supernodes()).rev() {
        let (start, ncols, pattern, vals) = block(s);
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
pub(crate) fn supernodal_ldlt(
    sn: &SymbolicSupernodalCholesky<u32>,
    a_ptr: &[u32],
    a_idx: &[u32],
    a_val: &[f64],
    floor: f64,
    l: &mut [f64],
    w: &mut LdltScratch,
) -> bool {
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
    let ri_ptr = sn.col_ptr_for_row_idx();
    let val_ptr = sn.col_ptr_for_val();
    let nnz = sn.nnz_per_super();
    let row_idx = sn.row_idx();
    let ns = sn.n_supernodes();
    let n = a_ptr.len() - 1;
    w.pos.resize(n, 0);
    // A scratch serves one analysis (its factor's): the map once.
    if w.owner.len() != n {
        w.owner.resize(n, 0);
        for s in 0..ns {
            for c in begin[s]..end[s] {
                w.owner[c as usize] = s as u32;
            }
        }
    }
    w.head.clear();
    w.head.resize(ns, NONE);
    w.link.resize(ns, NONE);
    w.next.resize(ns, 0);
    let pattern = |s: usize| &row_idx[ri_ptr[s] as usize..][..nnz[s] as usize];
    for s in 0..ns {
        let (b, e) = (begin[s] as usize, end[s] as usize);
        let ws = e - b;
        let pat = pattern(s);
        let nrows = ws + pat.len();
        let (done, rest) = l.split_at_mut(val_ptr[s] as usize);
        let blk = &mut rest[..nrows * ws];
        blk.fill(0.0);
        for k in 0..ws {
            w.pos[b + k] = k as u32;
        }
        for (k, &r) in pat.iter().enumerate() {
            w.pos[r as usize] = (ws + k) as u32;
        }
        for j in b..e {
            let c = (j - b) * nrows;
            for p in a_ptr[j] as usize..a_ptr[j + 1] as usize {
                blk[c + w.pos[a_idx[p] as usize] as usize] += a_val[p];
            }
        }
        // Updates from the descendants with rows in [b, e).
        let mut d = w.head[s];
        while d != NONE {
            let du = d as usize;
            let follow = w.link[du];
            let (db, de) = (begin[du] as usize, end[du] as usize);
            let wd = de - db;
            let dpat = pattern(du);
            let dn = wd + dpat.len();
            let dblk = &done[val_ptr[du] as usize..][..dn * wd];
            let q0 = w.next[du] as usize;
            let mut q1 = q0;
            while q1 < dpat.len() && (dpat[q1] as usize) < e {
                q1 += 1;
            }
            // scaled[jq * wd + k] = L_d[row q0 + jq, k] D_d[k].
            w.scaled.clear();
            w.scaled.resize((q1 - q0) * wd, 0.0);
            for k in 0..wd {
                let (col, dk) = (&dblk[k * dn + wd..][..dpat.len()], dblk[k * dn + k]);
                for jq in q0..q1 {
                    w.scaled[(jq - q0) * wd + k] = col[jq] * dk;
                }
            }
            for jq in q0..q1 {
                let len = dpat.len() - jq;
                w.col.clear();
                w.col.resize(len, 0.0);
                let sc = &w.scaled[(jq - q0) * wd..][..wd];
                // Eight rows at a time, then four, then one.
                let top = wd + jq;
                let mut i = 0;
                while i + 8 <= len {
                    rows_times::<8>(dblk, dn, top + i, sc, &mut w.col[i..]);
                    i += 8;
                }
                while i + 4 <= len {
                    rows_times::<4>(dblk, dn, top + i, sc, &mut w.col[i..]);
                    i += 4;
                }
                while i < len {
                    rows_times::<1>(dblk, dn, top + i, sc, &mut w.col[i..]);
                    i += 1;
                }
                let c = (dpat[jq] as usize - b) * nrows;
                for (&r, &v) in dpat[jq..].iter().zip(&w.col) {
                    blk[c + w.pos[r as usize] as usize] -= v;
                }
            }
            w.next[du] = q1 as u32;
            if q1 < dpat.len() {
                let t = w.owner[dpat[q1] as usize] as usize;
                w.link[du] = w.head[t];
                w.head[t] = d;
            }
            d = follow;
        }
        // The supernode's own columns, right-looking.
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
        if !pat.is_empty() {
            w.next[s] = 0;
            let t = w.owner[pat[0] as usize] as usize;
            w.link[s] = w.head[t];
            w.head[t] = s as u32;
        }
    }
    true
}
