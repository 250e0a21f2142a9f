//! faer's supernodal numeric factorisations (`L L^T` and `L D L^T`) run by
//! groups of supernodes, so that two threads can factor disjoint subtrees
//! of the supernodal tree at once ([`Split`], [`crate::pair`]).
//!
//! faer's `factorize_supernodal_numeric_{llt,ldlt}` is left-looking: each
//! supernode gathers its own values, then the updates of its descendants
//! in ascending order, then factors its diagonal block and solves the
//! rows below it. A supernode reads only finished descendants and writes
//! only its own block, so groups that are unions of whole subtrees can be
//! factored at once, and the supernodes above them after. Each supernode
//! here does what faer's loop does, in the same order, through the same
//! kernels (faer's x86 gemm, `private_gemm_x86`, and faer's dense
//! factorisations and triangular solves): the same bits as faer's own
//! factorisation, on one thread or two (test
//! `split_factor_gives_faers_bits`). Where that kernel does not serve (no
//! AVX2 and FMA, not x86-64), [`factor`] declines and faer's function
//! serves.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::ldlt::factor::LdltRegularization;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::{MatMut, Par};

use crate::supernodal::Split;

const NONE: u32 = u32::MAX;

/// A supernode above the groups is gathered by two threads from this many
/// flops of work (its updates and own block): 9-50 us at the 4-23 GFlop/s
/// of whole unsplit factorisations in `split_factor_table`, against a
/// hand-off of 12-20 us. Not tuned.
const CUT_MIN_WORK: u64 = 200_000;

/// Which factorisation, with faer's dynamic regularisation (`delta`,
/// `epsilon`; zero for none, signs never given).
#[derive(Clone, Copy, Debug)]
pub(crate) enum Kind {
    Llt { delta: f64, epsilon: f64 },
    Ldlt { delta: f64, epsilon: f64 },
}

/// What a split factorisation needs besides faer's symbolic structure.
#[derive(Debug, Clone)]
pub(crate) struct Plan {
    /// The supernodes that update supernode `s`, ascending:
    /// `upd[upd_ptr[s]..upd_ptr[s + 1]]` (faer's private `row_major`).
    upd_ptr: Vec<u32>,
    upd: Vec<u32>,
    /// The groups two threads factor at once, if any.
    pub split: Option<Split>,
    /// For each supernode above the groups heavy enough to pay a hand-off,
    /// the column its block is cut at for two threads' gathers; else 0.
    cut: Vec<u32>,
    /// The widest supernode (the dense factorisations' scratch).
    max_cols: usize,
}

/// One thread's scratch.
#[derive(Default)]
pub(crate) struct Scratch {
    /// Row of the factor -> row within the current supernode's block.
    g2l: Vec<u32>,
    rows: Vec<u32>,
    cols: Vec<u32>,
    buf: Option<MemBuffer>,
}

impl Plan {
    /// The plan for `sn`, split if a split of its factorisation's work
    /// (each supernode's received updates and its own block, in flops) is
    /// estimated below `gain` times one thread's (`gain` None: unsplit).
    pub fn new(sn: &SymbolicSupernodalCholesky<u32>, gain: Option<f64>) -> Plan {
        let ns = sn.n_supernodes();
        let (begin, end) = (sn.supernode_begin(), sn.supernode_end());
        let owner = crate::supernodal::owners(sn);
        let pattern = |s| crate::supernodal::pattern(sn, s);
        // Patterns are sorted, so the rows a descendant has in one
        // supernode are consecutive; going through descendants in
        // ascending order lists each supernode's in ascending order.
        let mut upd_ptr = vec![0u32; ns + 1];
        for d in 0..ns {
            let mut last = NONE;
            for &r in pattern(d) {
                let s = owner[r as usize];
                if s != last {
                    upd_ptr[s as usize + 1] += 1;
                    last = s;
                }
            }
        }
        for s in 0..ns {
            upd_ptr[s + 1] += upd_ptr[s];
        }
        let mut next = upd_ptr.clone();
        let mut upd = vec![0u32; upd_ptr[ns] as usize];
        let mut work = vec![0u64; ns];
        for d in 0..ns {
            let dpat = pattern(d);
            let dcols = (end[d] - begin[d]) as u64;
            let mut k = 0;
            while k < dpat.len() {
                let s = owner[dpat[k] as usize] as usize;
                let mut mid = k;
                while mid < dpat.len() && owner[dpat[mid] as usize] as usize == s {
                    mid += 1;
                }
                upd[next[s] as usize] = d as u32;
                next[s] += 1;
                // Its update of s: the rows from s down times those in s.
                work[s] += (dpat.len() - k) as u64 * (mid - k) as u64 * dcols;
                k = mid;
            }
        }
        let mut max_cols = 0;
        for s in 0..ns {
            let c = (end[s] - begin[s]) as u64;
            max_cols = max_cols.max(c as usize);
            work[s] += c * c * c / 3 + c * c * pattern(s).len() as u64;
        }
        let mut cut = vec![0u32; ns];
        let split = gain.and_then(|g| Split::with_work(sn, &owner, work.clone(), g));
        if let Some(split) = &split {
            for &s in &split.top {
                let s = s as usize;
                let ncols = (end[s] - begin[s]) as usize;
                if work[s] < CUT_MIN_WORK || ncols < 2 {
                    continue;
                }
                // Column j of the block has `nrows - j` entries: halve
                // their sum.
                let nrows = ncols + pattern(s).len();
                let total: usize = (0..ncols).map(|j| nrows - j).sum();
                let mut sum = 0;
                let mut c = 0;
                while c < ncols - 1 && 2 * (sum + nrows - c) <= total {
                    sum += nrows - c;
                    c += 1;
                }
                cut[s] = c.max(1) as u32;
            }
        }
        Plan {
            upd_ptr,
            upd,
            split,
            cut,
            max_cols,
        }
    }
}

#[cfg(test)]
impl Plan {
    /// How many supernodes two threads gather.
    pub fn cuts(&self) -> usize {
        self.cut.iter().filter(|&&c| c > 0).count()
    }
}

/// The instruction set of faer's gemm kernel on this CPU, as faer picks
/// it; None where it has none (then faer's own factorisation serves).
#[cfg(target_arch = "x86_64")]
fn kernel() -> Option<private_gemm_x86::InstrSet> {
    if std::arch::is_x86_feature_detected!("avx512f") {
        Some(private_gemm_x86::InstrSet::Avx512)
    } else if std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
    {
        Some(private_gemm_x86::InstrSet::Avx256)
    } else {
        None
    }
}

/// The factor's values, shared by the two groups' threads: each writes
/// only its own supernodes' blocks and reads only finished ones (also
/// [`crate::supernodal::supernodal_ldlt_split`]'s).
#[derive(Clone, Copy)]
pub(crate) struct Values(pub(crate) *mut f64);
// SAFETY: the groups write disjoint blocks (see `Values`); `pair::join`
// returns only when both are done.
unsafe impl Send for Values {}
unsafe impl Sync for Values {}

/// Factors the lower triangle `(a_ptr, a_idx, a_val)` (CSC, in
/// elimination order) over `sn` into `l` (faer's layout), `plan`'s groups
/// `a` and `b` at once, then the supernodes above them. Returns Ok with
/// faer's dynamic-regularisation count, or Err where faer's factorisation
/// fails (a non-positive, or zero, pivot), and whether the helper thread
/// ran `b`; None where faer's kernel does not serve here (then nothing
/// was written).
#[allow(clippy::too_many_arguments)]
pub(crate) fn factor(
    sn: &SymbolicSupernodalCholesky<u32>,
    plan: &Plan,
    a_ptr: &[u32],
    a_idx: &[u32],
    a_val: &[f64],
    kind: Kind,
    l: &mut [f64],
    w: &mut [Scratch; 2],
) -> Option<(Result<usize, ()>, bool)> {
    #[cfg(target_arch = "x86_64")]
    {
        let feat = kernel()?;
        assert_eq!(l.len(), sn.len_val());
        let n = sn.nrows();
        let dense = faer::linalg::cholesky::ldlt::factor::cholesky_in_place_scratch::<f64>(
            plan.max_cols,
            Par::Seq,
            Default::default(),
        )
        .or(
            faer::linalg::cholesky::llt::factor::cholesky_in_place_scratch::<f64>(
                plan.max_cols,
                Par::Seq,
                Default::default(),
            ),
        );
        for s in w.iter_mut().take(if plan.split.is_some() { 2 } else { 1 }) {
            s.g2l.resize(n, NONE);
            if s.buf.is_none() {
                s.buf = Some(MemBuffer::new(dense));
            }
        }
        let values = Values(l.as_mut_ptr());
        let a = (a_ptr, a_idx, a_val);
        let [wa, wb] = w;
        let Some(split) = &plan.split else {
            let all = 0..sn.n_supernodes() as u32;
            // SAFETY: one thread, every supernode after its descendants.
            let r = unsafe { group(sn, plan, all, a, kind, values, wa, None, feat) };
            return Some((r, false));
        };
        // SAFETY (both groups): `a` and `b` are unions of whole subtrees,
        // disjoint, so each supernode's descendants are in its own group
        // and finished before it; `l` holds `sn.len_val()` values.
        let run = |order: &[u32], w: &mut Scratch| unsafe {
            group(
                sn,
                plan,
                order.iter().copied(),
                a,
                kind,
                values,
                w,
                None,
                feat,
            )
        };
        let (mut ra, mut rb) = (Ok(0), Ok(0));
        let helped = crate::pair::join(|| ra = run(&split.a, wa), || rb = run(&split.b, wb));
        // A failed group leaves the top's inputs unfinished: stop there.
        let (Ok(ca), Ok(cb)) = (ra, rb) else {
            return Some((Err(()), helped));
        };
        // SAFETY: every descendant of the top's supernodes is finished.
        let top = split.top.iter().copied();
        let rt = unsafe { group(sn, plan, top, a, kind, values, wa, Some(wb), feat) };
        return Some((rt.map(|ct| ca + cb + ct), helped));
    }
    #[allow(unreachable_code)]
    None
}

/// The supernodes `order` (ascending) one after another, each with its
/// columns cut between two threads where `plan` cuts them and `wb` (the
/// second thread's scratch) is given; stops at the first failed one.
///
/// # Safety
/// `l` points to `sn.len_val()` values; every supernode that updates one
/// in `order` is in `order` before it or finished, and no other thread
/// writes or reads the blocks of `order`'s supernodes meanwhile.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn group(
    sn: &SymbolicSupernodalCholesky<u32>,
    plan: &Plan,
    order: impl IntoIterator<Item = u32>,
    a: (&[u32], &[u32], &[f64]),
    kind: Kind,
    l: Values,
    w: &mut Scratch,
    mut wb: Option<&mut Scratch>,
    feat: private_gemm_x86::InstrSet,
) -> Result<usize, ()> {
    let mut count = 0;
    for s in order {
        count +=
            unsafe { supernode(sn, plan, s as usize, a, kind, l, w, wb.as_deref_mut(), feat)? };
    }
    Ok(count)
}

/// Supernode `s` as faer's loop does it (see the module doc): its
/// columns gathered, by two threads where `plan` cuts them, then its
/// block factored.
///
/// # Safety
/// As [`group`]'s, for `s`.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn supernode(
    sn: &SymbolicSupernodalCholesky<u32>,
    plan: &Plan,
    s: usize,
    a: (&[u32], &[u32], &[f64]),
    kind: Kind,
    l: Values,
    w: &mut Scratch,
    wb: Option<&mut Scratch>,
    feat: private_gemm_x86::InstrSet,
) -> Result<usize, ()> {
    let ncols = (sn.supernode_end()[s] - sn.supernode_begin()[s]) as usize;
    match wb.filter(|_| plan.cut[s] > 0) {
        Some(wb) => {
            let c = plan.cut[s] as usize;
            // SAFETY: the two gather disjoint columns of s's block.
            crate::pair::join(
                || unsafe { gather(sn, plan, s, 0..c, a, kind, l, w, feat) },
                || unsafe { gather(sn, plan, s, c..ncols, a, kind, l, wb, feat) },
            );
        }
        None => unsafe { gather(sn, plan, s, 0..ncols, a, kind, l, w, feat) },
    }
    unsafe { finish(sn, s, kind, l, w) }
}

/// The columns `cols` (within the supernode) of `s`'s block: its values
/// of the matrix, then the updates of its descendants, in faer's order.
/// Each entry takes the same operations whatever `cols` is.
///
/// # Safety
/// As [`group`]'s, for these columns of `s`.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
unsafe fn gather(
    sn: &SymbolicSupernodalCholesky<u32>,
    plan: &Plan,
    s: usize,
    cols: std::ops::Range<usize>,
    (a_ptr, a_idx, a_val): (&[u32], &[u32], &[f64]),
    kind: Kind,
    l: Values,
    w: &mut Scratch,
    feat: private_gemm_x86::InstrSet,
) {
    use private_gemm_x86::{Accum, DType, DstKind, IType};
    let begin = sn.supernode_begin();
    let end = sn.supernode_end();
    let val_ptr = sn.col_ptr_for_val();
    let pattern = |s| crate::supernodal::pattern(sn, s);
    let (s0, s1) = (begin[s] as usize, end[s] as usize);
    let pat = pattern(s);
    let ncols = s1 - s0;
    let nrows = ncols + pat.len();
    for (i, &r) in pat.iter().enumerate() {
        w.g2l[r as usize] = (ncols + i) as u32;
    }
    // SAFETY: these columns of s's block, which no other thread touches
    // (caller).
    let ls = unsafe {
        std::slice::from_raw_parts_mut(
            l.0.add(val_ptr[s] as usize + cols.start * nrows),
            cols.len() * nrows,
        )
    };
    // The block's first column in `ls` (the gemm addresses the block).
    let block = unsafe { l.0.add(val_ptr[s] as usize) };
    // faer zeroes the whole factor first; each block before its use is
    // the same.
    ls.fill(0.0);
    for j in s0 + cols.start..s0 + cols.end {
        let c = (j - s0 - cols.start) * nrows;
        for p in a_ptr[j] as usize..a_ptr[j + 1] as usize {
            let i = a_idx[p] as usize;
            if i < j {
                continue;
            }
            let ix = if i >= s1 { w.g2l[i] as usize } else { i - s0 };
            ls[c + ix] += a_val[p];
        }
    }
    let alpha = -1.0f64;
    for &d in &plan.upd[plan.upd_ptr[s] as usize..plan.upd_ptr[s + 1] as usize] {
        let d = d as usize;
        let dcols = (end[d] - begin[d]) as usize;
        let dpat = pattern(d);
        let drows = dcols + dpat.len();
        // SAFETY: a finished descendant's block (caller); read only.
        let ld = unsafe { l.0.add(val_ptr[d] as usize) } as *const f64;
        let start = dpat.partition_point(|&i| (i as usize) < s0);
        let mid = dpat[start..].partition_point(|&i| (i as usize) < s1);
        // d's columns in `cols`: positions [q0, q1) of its rows in s. Its
        // rows before q0 fall above the diagonal there: the product starts
        // at q0, as faer's does at 0.
        let in_s = &dpat[start..start + mid];
        let q0 = in_s.partition_point(|&i| (i as usize) < s0 + cols.start);
        let q1 = in_s.partition_point(|&i| (i as usize) < s0 + cols.end);
        let m = dpat.len() - start - q0;
        if m == 0 || q1 == q0 {
            continue;
        }
        w.rows.clear();
        w.rows.extend(in_s[q0..].iter().map(|&i| i - s0 as u32));
        w.rows
            .extend(dpat[start + mid..].iter().map(|&i| w.g2l[i as usize]));
        w.cols.clear();
        w.cols.extend(in_s[q0..q1].iter().map(|&i| i - s0 as u32));
        // Rows `start + q0..` of d's columns below its diagonal block.
        // SAFETY: within d's block.
        let lhs = unsafe { ld.add(dcols + start + q0) };
        let (diag, diag_stride) = match kind {
            Kind::Llt { .. } => (std::ptr::null(), 0),
            Kind::Ldlt { .. } => (ld, drows as isize + 1),
        };
        // SAFETY: as faer's `spicy_matmul` calls it for this update: the
        // block is `nrows x ncols` column-major, the index lists address
        // it (columns in `cols` alone), the lhs `m x dcols` and rhs
        // `dcols x (q1 - q0)` lie in d's block.
        unsafe {
            private_gemm_x86::gemm(
                DType::F64,
                IType::U32,
                feat,
                m,
                q1 - q0,
                dcols,
                block as *mut (),
                1,
                nrows as isize,
                w.rows.as_ptr() as *const (),
                w.cols.as_ptr() as *const (),
                DstKind::Lower,
                Accum::Add,
                lhs as *const (),
                1,
                drows as isize,
                false,
                diag as *const (),
                diag_stride,
                lhs as *const (),
                drows as isize,
                1,
                true,
                &alpha as *const f64 as *const (),
                1,
            );
        }
    }
    for &r in pat {
        w.g2l[r as usize] = NONE;
    }
}

/// `s`'s gathered block factored: its diagonal block, then the rows below.
///
/// # Safety
/// As [`group`]'s, for `s`, with its block gathered.
#[cfg(target_arch = "x86_64")]
unsafe fn finish(
    sn: &SymbolicSupernodalCholesky<u32>,
    s: usize,
    kind: Kind,
    l: Values,
    w: &mut Scratch,
) -> Result<usize, ()> {
    let val_ptr = sn.col_ptr_for_val();
    let ncols = (sn.supernode_end()[s] - sn.supernode_begin()[s]) as usize;
    let below = sn.nnz_per_super()[s] as usize;
    let nrows = ncols + below;
    let len = val_ptr[s + 1] as usize - val_ptr[s] as usize;
    // SAFETY: s's own block (caller).
    let ls = unsafe { std::slice::from_raw_parts_mut(l.0.add(val_ptr[s] as usize), len) };
    let blk = MatMut::from_column_major_slice_mut(ls, nrows, ncols);
    let (mut top, mut bot) = blk.split_at_row_mut(ncols);
    let stack = MemStack::new(w.buf.as_mut().expect("scratch"));
    let count = match kind {
        Kind::Llt { delta, epsilon } => {
            let reg = LltRegularization {
                dynamic_regularization_delta: delta,
                dynamic_regularization_epsilon: epsilon,
            };
            let info = faer::linalg::cholesky::llt::factor::cholesky_in_place(
                top.rb_mut(),
                reg,
                Par::Seq,
                stack,
                Default::default(),
            )
            .map_err(|_| ())?;
            faer::linalg::triangular_solve::solve_lower_triangular_in_place(
                top.rb().conjugate(),
                bot.rb_mut().transpose_mut(),
                Par::Seq,
            );
            info.dynamic_regularization_count
        }
        Kind::Ldlt { delta, epsilon } => {
            let reg = LdltRegularization {
                dynamic_regularization_signs: None,
                dynamic_regularization_delta: delta,
                dynamic_regularization_epsilon: epsilon,
            };
            let info = faer::linalg::cholesky::ldlt::factor::cholesky_in_place(
                top.rb_mut(),
                reg,
                Par::Seq,
                stack,
                Default::default(),
            )
            .map_err(|_| ())?;
            for j in 0..ncols {
                for i in 0..j {
                    top[(i, j)] = 0.0;
                }
            }
            faer::linalg::triangular_solve::solve_unit_lower_triangular_in_place(
                top.rb().conjugate(),
                bot.rb_mut().transpose_mut(),
                Par::Seq,
            );
            for j in 0..ncols {
                let d = top[(j, j)].recip();
                for i in 0..below {
                    bot[(i, j)] *= d;
                }
            }
            info.dynamic_regularization_count
        }
    };
    Ok(count)
}
