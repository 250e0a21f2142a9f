//! Newton's method with a sparse Cholesky factor that is reused.
//!
//! A numeric factorisation is the expensive part (~25 ms at L = 64), so the
//! solver keeps one factor for as long as it is useful:
//! - each load step starts from a tangent predictor `du = -K^-1 dg/dt dt`
//!   solved with the factor in hand (the first Newton step from rest is
//!   exactly this);
//! - a Newton direction is the PCG solution of `H d = -g` preconditioned by
//!   the (possibly stale) factor; a fresh factor makes PCG exact in one step;
//! - the factor is renewed when PCG with it needs more iterations than a
//!   factorisation is worth (then within the same Newton iteration), breaks
//!   down (H indefinite along the search), the line search damps the step,
//!   a step did not quarter the residual, or the last stale factor failed
//!   and nothing renewed it (the next is not tried: in a nonlinear stretch
//!   they fail alike).
//!
//! Indefinite or singular Hessians (compressed bonds, floppy modes when
//! p is below rigidity) are factored, with bending, as `L |D| L^T` (LDL^T
//! without pivoting, tiny pivots floored, every pivot made positive): its
//! negative pivots count H's negative eigenvalues, and while there are any
//! the step is `-(L|D|L^T)^-1 g`, which descends along each unstable mode
//! from one factorisation. Without bending (kappa = 0) a Cholesky whose
//! tiny pivots are floored. Negative curvature met by PCG under a fresh
//! factor without negative pivots (below the floor), or a failed step, falls
//! back to `H + shift I`, the shift remembered and decayed by 3 per
//! iteration (IPOPT's inertia correction).
//! Nodes that buckle alone (all bonds on one line, their own block of H
//! indefinite) are moved to their own minimum before each iteration, without
//! a factorisation (`relax`). After an iteration that did not quarter the
//! residual, the patches around the largest forces are solved alone first
//! (`patch`: nonlinear elimination of a local nonlinearity the global
//! quadratic model misses).
//! Steepest descent is the last resort. A stall at the dipole-collapse
//! threshold is reported as the collapse.

use std::time::Instant;

use super::patch::{self, Patches};
use super::relax::Relax;
use super::spectral::Spectral;
use super::{
    admissible, dot, energy_noise, ms, rel_change, residual, Problem, StepEnd, StepOut, StepSolver,
    Timings, Tracker,
};
use crate::sparse::{Cholesky, FactorKind, Ordering, Pattern};
use crate::spec::ResolvedSolver;

/// PCG iterations a fresh factor is given (at least twice `refresh`).
const MAX_PCG: usize = 25;
/// PCG iterations beyond `refresh` after which a stale factor is given up
/// for a fresh one within the same Newton iteration: past this a
/// factorisation is cheaper than the iterations still to come (L = 64
/// p = 0.6 kappa 1e-6: letting it run to `MAX_PCG` and using the partial
/// direction cost 145 Newton iterations and 1861 PCG iterations, giving up
/// at 8 cost 91 and 1003).
///
/// What a stale factor leaves (L = 64 p = 0.67 kappa_tilde 1e-2, every
/// eigenvalue of each factored Hessian against the one factored before it,
/// dense, seven pairs): a bulk within [0.77, 1.33] and two outliers, one
/// small (4e-7 to 0.18) and one large (67 to 1.1e4), both on the same two
/// neighbouring nodes in every pair. PCG to 1e-8 relative on those pairs
/// (a random right-hand side): 8-18 iterations; 5-8 with the two outliers'
/// exact vectors deflated; 7-11 with the previous pair's. Measured and not adopted:
/// deflated PCG (Saad et al. 2000) with `W` the Ritz vectors of the
/// outlying Ritz values of the PCG runs before (from CG's own
/// coefficients, kept across load steps and factorisations). On that scene
/// it took 5-6 factorisations instead of 10, but 16-17 iterations instead
/// of 13: the stale steps have no geodesic correction and land at
/// 1e-10 to 1e-9, one iteration short, where a fresh exact factor's land
/// below the tolerance. On the 30 kappa_tilde 1e-2 scenes of the L = 32 and
/// 64 grid: 1323 instead of 1333 factorisations, 1302 instead of 1292
/// iterations (most factorisations there are near rigidity, where the
/// exact factor is never reused); the 90-scene grid 1.000x the time. No
/// outliers at all on p = 0.8 at 1e-2 (Ritz values within [0.75, 1.31]),
/// where stale PCG takes 2-7 iterations.
const STALE_EXTRA: usize = 2;

/// PCG iterations (or half of `refresh`, if more) after which a stale
/// factor must have cut the residual to `STALE_PROGRESS` of its start, or
/// is given up early. At L = 256 (refresh ~22) a probe at 3 gave up
/// factors that would have converged: p = 0.8 went from 88 factorisations
/// to over 118 (60 s, unconverged); at half of refresh it is 88 again. On
/// the L = 64 standard scenes (p = 1 ... 0.48, kappa_tilde 1e-6, 1e-4,
/// 1e-2, seed 1) 2 of the 169 stale solves that converged were above 0.5
/// at their third iteration, and 79 of the 120 that failed, which then ran
/// 3-5 more iterations for nothing (p = 0.6, kappa_tilde = 1e-6: 48 of 226).
const STALE_PROBE: usize = 3;
const STALE_PROGRESS: f64 = 0.5;
/// ...or, at the same probe, if its rate so far (taken as linear) would
/// reach the target only after more than this many times its limit.
/// Over the L = 64 standard scenes and near-rigid grid (842 stale solves,
/// 340 converged), 1.5 gives up 137 that were bound to fail, saving 657 of
/// their PCG iterations (p = 0.6, kappa_tilde 1e-6: 178 -> 138, solve time
/// 247 -> 196 ms of a 1 s solve), against 7 that would have converged; at
/// L = 256 (p = 1 and 0.8, probe 11) it gives up none. CG converges
/// superlinearly, hence the slack.
const STALE_SLACK: f64 = 1.5;
/// PCG iterations (or the stale probe, if more) after which a *fresh*
/// factor that [`pcg_hopeless`] says will not converge within its limit is
/// given up too: its direction then serves as a limit-run's would (line
/// search, or the exact pattern or a smaller shift, as for a failure at the
/// limit), without the iterations up to `MAX_PCG` that would not converge.
/// Near rigidity a fresh sparsified or shifted factor often fails so (L = 64
/// p = 0.6 kappa_tilde 1e-6, load step 1: four such solves ran their 25
/// iterations each).
/// Measured (`fibernet solve`, iterations / factorisations / PCG
/// iterations, against no fresh probe): the 20 bench seeds (L = 64
/// kappa_tilde 1e-6, p = 0.35-0.67, seeds 1-4) 3296 / 3402 / 19388 ->
/// 3283 / 3380 / 12647, 0.92x the time (p = 0.48 seed 1 98 / 101 / 200 ->
/// 100 / 102 / 62, 0.85x over 9 interleaved runs); the 55-scene grid at
/// kappa_tilde 1e-6 1686 / 1599 / 5151 -> 1684 / 1604 / 4969, at 1e-4 and
/// 1e-2 unchanged; L = 256 p = 0.8 unchanged. At `refresh` (6-7 at L = 64),
/// 8 and 12 the seeds took 3185, 3049 and 3403 iterations, the grid 1743,
/// 1704 and 1712 (factorisations 1672, 1634, 1637): of those tried, 10 alone
/// took fewer iterations than no probe on both sets.
const FRESH_PROBE: usize = 10;
/// The longest run of load steps that factor their first iterate outright
/// after stale starts failed ([`Newton::starts`]).
const START_BACKOFF: u32 = 8;

/// Which load steps factor their first iterate outright
/// ([`Newton::starts`]).
#[derive(Debug, Default)]
struct Starts {
    /// Load steps still to start fresh.
    fresh: u32,
    /// The length of the last run of fresh starts (0 after a stale start
    /// that served).
    run: u32,
    /// PCG iterations of the first and the latest stale start that served
    /// since the factor was made.
    first: Option<usize>,
    latest: Option<usize>,
}

impl Starts {
    /// Whether this load step starts fresh (counting it off the run).
    fn take_fresh(&mut self) -> bool {
        let due = self.fresh > 0;
        self.fresh = self.fresh.saturating_sub(1);
        due
    }

    /// A stale start served (converged, at most `refresh` PCG iterations)
    /// or did not: the next load steps start fresh, twice as many as the
    /// last run if that run's retry failed too.
    fn record(&mut self, served: bool, iterations: usize) {
        if served {
            self.run = 0;
            self.first.get_or_insert(iterations);
            self.latest = Some(iterations);
        } else {
            self.run = (2 * self.run).clamp(1, START_BACKOFF);
            self.fresh = self.run;
        }
    }

    /// A new factor: stale starts are counted from it.
    fn factored(&mut self) {
        self.first = None;
        self.latest = None;
    }

    /// Whether to factor at this load step's start although a stale start
    /// would still serve: the stale starts' PCG iterations have grown by a
    /// rise since the factor was made, and a new one would save at least
    /// that in each of the `steps` load steps left (this one included),
    /// more than [`AMORTISE`] factorisations' worth (`refresh` PCG
    /// iterations each). A stale start alone is judged by its own load
    /// step ([`Starts::record`]), which refactors only once one stale
    /// solve costs more than a factorisation.
    fn amortised(&self, steps: usize, refresh: usize) -> bool {
        if no_amortise() {
            return false;
        }
        match (self.first, self.latest) {
            (Some(a), Some(b)) if b > a => (b - a) * steps > AMORTISE * refresh,
            _ => false,
        }
    }
}

/// Factorisations' worth of PCG iterations that the load steps left must
/// save for [`Starts::amortised`] to refactor. Measured (`fibernet
/// solve`, iterations / factorisations / PCG iterations): on the 55-scene
/// grid it changes two scenes, both at kappa_tilde 1e-2. L = 64 p = 0.67
/// (a standard scene) refactors at t = 0.4 instead of 0.9 for 13 / 3 / 70
/// -> 13 / 3 / 60 (median of 15 interleaved runs 104.9 -> 91.8 ms);
/// p = 0.7 seed 1 14 / 2 / 71 -> 14 / 3 / 54 (100.4 -> 98.7 ms). The 20
/// bench seeds, the 18 kappa = 0 scenes and the L = 128 and 256 scaling
/// points keep their counts. With 1 instead, five more scenes (p = 0.7 and
/// 0.75 at 1e-2) took a factorisation more for 8-20 fewer PCG iterations
/// and were no faster (an earlier session's measurement).
const AMORTISE: usize = 2;

/// Whether a test turned [`Starts::amortised`] off.
fn no_amortise() -> bool {
    #[cfg(test)]
    if NO_AMORTISE.with(|c| c.get()) {
        return true;
    }
    false
}

#[cfg(test)]
thread_local! {
    /// Load steps refactor only as [`Starts::record`] says (the amortised
    /// refresh's test).
    static NO_AMORTISE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// [`FRESH_PROBE`], or None where a test turned it off.
fn fresh_probe() -> Option<usize> {
    #[cfg(test)]
    if NO_FRESH_PROBE.with(|c| c.get()) {
        return None;
    }
    Some(FRESH_PROBE)
}

#[cfg(test)]
thread_local! {
    /// Fresh factors run PCG to their limit (the probe's test).
    static NO_FRESH_PROBE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// How a PCG solve ended.
struct Pcg {
    iterations: usize,
    converged: bool,
    negative_curvature: bool,
}
/// Relative pivot threshold of the modified Cholesky.
const REG_REL: f64 = 1e-12;
/// Power iterations that isolate a saddle's unstable direction.
const SADDLE_POWER: usize = 20;
/// Largest diagonal shift, relative to the bending prefactor `kappa`, of a
/// factor the geodesic acceleration may be solved with
/// ([`Newton::acceleration`]). Below it `(H + shift)^-1` is `H^-1` to
/// within a hundredth along every mode at least as stiff as one bent
/// member (`~kappa`); the modes softer still are what the shift is for.
/// Measured (`fibernet solve`, against unshifted factors only; counts
/// exact, times follow them):
/// - the hard case L = 64 p = 0.44 kappa_tilde 1e-2: 1408 -> 354
///   iterations (1473 -> 401 factorisations; 10.4 -> 2.3 s timed at a
///   bound of 0.1, which gives the same counts), the same energy to 13
///   digits. Its last load step had crept for 700 iterations,
///   the line search cutting each long floppy step to 1/64;
/// - 16 near-rigid scenes at kappa_tilde 1e-2 (L = 32 and 64, p = 0.44 and
///   0.48, seeds 1-4): 0.85x and 0.67x iterations at L = 32 and 64, 0.86x
///   and 0.71x factorisations (geometric means), the same energies;
/// - 40 at kappa_tilde 1e-6 (L = 32 and 64, p = 0.44-0.55, seeds 1-8):
///   0.94x and 0.84x iterations, 0.94x and 0.87x factorisations, all
///   converged; 14 ended in another minimum, 8 lower and 6 higher, by at
///   most 1.8e-10 in total energy;
/// - at kappa_tilde 1e-4 and 1e-6 for p = 0.6-0.8 (40 scenes) and on the
///   12 standard scenes: the same counts.
///
/// At 0.1 (the bench run at `923d931`) the same at 1e-2, but at L = 64
/// kappa_tilde 1e-6 1.00x iterations and 1.13x factorisations (6479 ->
/// 9428 in all, against 5240 at 0.01); unbounded, much the same as 0.1.
const ACC_SHIFT: f64 = 0.01;

/// Smallest `Newton::refresh`: one sparsified factorisation costs about as
/// much as this many PCG iterations at L = 64 (measured).
const REFRESH: usize = 6;
/// Factorisation flops per PCG-iteration flop that one PCG iteration's
/// *time* is worth: dense supernodal kernels run ~4x more flops per second
/// than the triangular solves and matvec (L = 64: flop ratio 18-27, time
/// ratio ~6). The ratio grows with L (L = 256: ~90), so a fixed refresh
/// count refactored too eagerly there.
const FLOPS_PER_PCG_TIME: f64 = 4.0;
/// How much more one fresh-factor iteration with the exact pattern may cost
/// than one with the sparsified pattern before the switch to it is
/// declined ([`Newton::use_exact`]). Above 1: the exact factor
/// also serves the next iterations better as a stale preconditioner, which
/// the one-iteration estimate does not count. Measured (`fibernet solve`,
/// against switching whenever the fresh sparsified factor needed more PCG
/// iterations than a factorisation is worth): L = 128 p = 0.8
/// kappa_tilde 1e-6 4.8 -> 2.4 s, the same 55 iterations (the exact
/// pattern costs 3.4x there, so it stays sparsified); on 40 scenes at
/// L = 64 (p = 0.6-0.8, kappa_tilde 1e-6 and 1e-4, seeds 1-4), where it
/// costs ~2x, 1.01x iterations, 1.09x factorisations and 0.98x the time.
/// With 1 instead (switch only when cheaper outright) that grid took 1.08x
/// iterations and 1.32x factorisations.
const EXACT_WORTH: f64 = 2.5;
/// kappa_tilde from which the exact Hessian is factored from the start:
/// the sparsified factor drops each triplet's end-to-end block, an error
/// of relative size ~kappa_tilde, and above this it preconditioned too
/// poorly to keep. Measured at L = 64, seed 1: at kappa_tilde >= 3e-3 every
/// scene (p = 1, 0.8, 0.6) gave it up by its fourth iteration, and starting
/// exact saved 5-20 % (p = 1, 1e-2: 490 -> 388 ms); at 1e-3 it served
/// p = 1 throughout, and starting exact cost 30 % more (312 -> 411 ms).
const SPARSIFY_BELOW: f64 = 2e-3;
/// Patches solved alone per Newton iteration at most, each around the
/// largest force left (L = 64 kappa_tilde 1e-6, radius 8: one patch left
/// p = 0.67 at 207 iterations and p = 0.48 at 156, four at 149 and 111).
const PATCHES: usize = 4;
/// Steps of the stability probe ([`Newton::unstable`]). On 16 complete
/// lattices under strong dipoles (L = 32 and 64, f = 1-3, kappa_tilde 1e-6
/// and 1e-2) 5, 6, 8 or 40 steps gave the same iterations, factorisations and
/// energies on every scene; with 3 one stayed on a saddle.
const PROBE: usize = 6;
/// Converged states the load-step predictor extrapolates through (degree
/// up to `HISTORY - 1`; see [`extrapolate`]). Along a smooth path the error
/// of a degree-k extrapolation is O(dt^(k+1)): at L = 64 p = 0.8
/// kappa_tilde 1e-2 the residual at the start of load step 6 is 2.2e-5 from
/// three states, 1.9e-6 from four and 3.3e-7 from five, and from step 4 on
/// one Newton iteration lands within 1e-10 (20 -> 13 iterations; p = 1
/// 17 -> 14, L = 96 17 -> 14, E_int 18 -> 14). Across a buckling the
/// polynomial is poor; the tangent predictor, or the rejection of a higher
/// energy, takes over. Beyond degree 4 while the corrections shrink, from up
/// to ten states instead of five: there load steps 7-10 start at residual
/// 2.8e-8 to 4.5e-9 instead of 4.2e-7 to 9.5e-7, and the solve takes 49
/// PCG iterations instead of 59. Iterations / factorisations / PCG
/// iterations: the 12 standard scenes 428 / 333 / 1175 -> 427 / 332 / 1133,
/// the 90-scene grid 7126 / 7418 / 33143 -> 7088 / 7381 / 33105, 90
/// complete lattices 1589 / 198 / 5435 -> 1513 / 193 / 5013.
const HISTORY: usize = 10;
/// Share of the force tolerance that PCG's linear residual must reach on
/// every dof ([`Newton::pcg`]). Against the 2-norm test alone (a tenth of
/// the tolerance), both with the predictor of [`extrapolate`]
/// (iterations / factorisations / PCG iterations): the 12 standard scenes
/// 427 / 332 / 1133 -> 427 / 330 / 1082; the 90-scene grid (L = 32 and 64,
/// p = 0.44-0.8, kappa_tilde 1e-6 to 1e-2) 7088 / 7381 / 33105 -> 6937 /
/// 7226 / 29979; 90 complete lattices 1513 / 193 / 5013 -> 1535 / 200 /
/// 4525; the standard scenes at force_tol 1e-6 and 1e-8 (24) 985 / 889 /
/// 2353 against the old predictor and stop -> 877 / 830 / 2904. At 0.5:
/// 424 / 331 / 1062, 6918 / 7188 / 30088 and 820 / 738 / 2101; timed (sum
/// of each scene's fastest of 3 `fibernet solve` runs), the standard scenes
/// 3479 -> 3495 ms and the 24 loose ones 7967 -> 7583 ms, that gain from
/// two near-rigid paths that changed (one 1030 -> 376 ms, another
/// 1392 -> 1733 ms): no case for moving off 0.3, which the bench ran.
const LINEAR_FLOOR: f64 = 0.3;
/// Degree the predictor takes whenever it has the points; beyond it only
/// while the corrections shrink ([`extrapolate`]).
const BASE_DEGREE: usize = 4;
/// Iterations without halving the residual after which a step is stalled.
const STALL: usize = 40;
/// Largest node move of the unstable part of an `L|D|L^T` step (units r0).
/// Measured on the two near-rigid grids (L = 64, 32 scenes; L = 32, 24),
/// against no cap (25 + 17 converged): 0.5 converged 25 + 18 and cut
/// iterations on the scenes both converge by 3.6 % and 4.8 %; 0.2 and 1.0
/// converged 26 + 17 and cut 2 % / 2.7 % and 0 % / 0.5 % (0.2 cost p = 0.6
/// 5-25 %); 0.05 lost a scene at L = 32.
const UNSTABLE_MOVE: f64 = 0.5;
/// An `L|D|L^T` step the line search cut below this length is *cut*; after
/// `CUT_STEPS` cut in a row Newton takes damped steps (see
/// [`Newton::damped_step`]). Near rigidity at small bending a buckling
/// network can creep: along its nearly flat floppy modes `|D|^-1` is huge,
/// the quadratic model fails a few percent along the step, and every step
/// is cut to 1/32-1/128 while the energy falls by ~1e-13 per iteration
/// (L = 64 p = 0.44 seed 3, kappa_tilde 1e-6: 175 such steps, out of
/// iterations in load step 1).
/// Measured (`fibernet solve` per scene, against no damping) on two
/// near-rigid grids at kappa_tilde 1e-6 (L = 32 p = 0.44, 0.48, 0.55 and
/// L = 64 p = 0.44, 0.48 seeds 1-4; L = 32 p = 0.44, 0.48 and L = 64
/// p = 0.44, 0.48, 0.52 seeds 5-8): 39 of 40 converged against 28, and
/// where both converged 0.88x and 0.98x the iterations (geometric means).
/// It never starts on the 40 scenes at L = 64 p = 0.6-0.8 (kappa_tilde
/// 1e-6 and 1e-4) but on three at p = 0.67, within 3 % of their iterations
/// there, nor on the bench's standard scenes. 4 and 16 in a row, or a cut
/// at 1/4, did as well within the grids' scatter (39-40 converged); one
/// in a row (cut at 1/32) and no exit at a quartered residual (see
/// `step`) cost 1.14x the iterations and lost a scene that converged
/// without damping.
const CUT_ALPHA: f64 = 0.125;
const CUT_STEPS: usize = 8;
/// Largest node move of one negative-curvature probe (units r0).
const MAX_MOVE: f64 = 0.05;
/// Smallest and first diagonal shifts, relative to the largest diagonal.
const SHIFT_MIN: f64 = 1e-10;
const SHIFT_FIRST: f64 = 1e-4;
/// Armijo constant.
const C1: f64 = 1e-4;
/// Smallest cosine between consecutive Newton displacements, and furthest
/// extrapolation in chords, of a [`Newton::slide`]. At 0.95 and 0.999
/// iterations on the near-rigid grids and validation set were within 2 %
/// of 0.99's (0.98x-1.01x), each with one scene fewer converged at L = 32.
const SLIDE_COS: f64 = 0.99;
const SLIDE_MAX: f64 = 64.0;

pub struct Newton<'a> {
    p: &'a Problem<'a>,
    /// A complete lattice (stretching alone holds it): the final check
    /// tries a bound without bending first.
    complete: bool,
    /// That check's own sparsified pattern, values and factor, where the
    /// solve made none (strong bending): made by the other thread during
    /// setup (`Newton::new`), else on first use.
    bound: Option<(Pattern, Vec<f64>, Cholesky)>,
    /// The exact pattern's analysis is put off until a factor is wanted
    /// ([`Newton::ensure_chol`]).
    exact_pending: bool,
    tol: f64,
    max_it: usize,
    predictor: bool,
    /// The exact Hessian: PCG's operator and the final definiteness check.
    pattern: Pattern,
    values: Vec<f64>,
    /// The sparsified Hessian the factor is of, while it serves (see
    /// [`Pattern::sparsified`]); None once the exact pattern took over.
    pre: Option<(Pattern, Vec<f64>)>,
    /// Factor of `pre` if present, else of the exact Hessian.
    chol: Option<Cholesky>,
    setup_error: Option<String>,
    /// The factor was computed at the current iterate (PCG exact).
    fresh: bool,
    refactor_next: bool,
    /// The last stale factor failed PCG and was not renewed since: the
    /// next iterate is factored outright (in a nonlinear stretch consecutive
    /// attempts fail alike, and each costs about one factorisation). A
    /// factor renewed after the failure is tried at the next iterate like
    /// any other (if that step quartered the residual): on the standard
    /// L = 64 scenes forcing a second factorisation there cost p = 0.6
    /// kappa_tilde 1e-2 20 factorisations instead of 12 (210 -> 176 ms)
    /// and p = 0.48 kappa_tilde 1e-6 131 instead of 107 (935 -> 763 ms);
    /// 114 near-rigid and diluted grid scenes (L = 32 and 64): 0.89-0.98x
    /// factorisations per grid, 0.99-1.04x the time (run interleaved; runs
    /// with identical counts varied by up to 30 % on this host).
    stale_failed: bool,
    /// Which load steps factor their first iterate outright. A stale
    /// factor that failed PCG at a load step's first iteration, or needed
    /// more PCG iterations there than a factorisation is worth (`refresh`),
    /// starts a run of them: one step, then twice as many each time the
    /// stale try after a run fails again (up to [`START_BACKOFF`]); a stale
    /// start that serves ends the doubling. Load steps along one stretch of
    /// the path start alike, and each failed try cost up to `refresh + 2`
    /// PCG iterations (L = 64 p = 0.8 kappa_tilde 1e-6, seed 1: 4 of its 6
    /// stale starts failed, 3 of them at 8, and the 2 that served took 7
    /// and 8). Measured (`fibernet solve`, counts):
    /// - one fresh start after each failure (`4d7f422`), against none: the
    ///   L = 32/64 grid's 60 scenes at kappa_tilde 1e-2 and 1e-4 with the
    ///   12 standard ones 12918 -> 12611 PCG iterations, its 30 at 1e-6
    ///   21962 -> 21707; iterations 7557 -> 7554, factorisations 7753 ->
    ///   7751, all 102 converged as before; L = 64 p = 0.8 kappa_tilde
    ///   1e-6 189 -> 165 PCG iterations (259 -> 244 ms);
    /// - these runs, costly starts counted too, against that (iterations /
    ///   factorisations / PCG iterations): the 12 standard scenes 427 / 330
    ///   / 1082 -> 426 / 330 / 1056, p = 0.8 at 1e-6 36 / 18 / 160 -> 35 /
    ///   18 / 147 (226.5 -> 216.1 ms, min of 9 interleaved); the 90-scene
    ///   grid 6937 / 7226 / 29979 -> 6935 / 7233 / 29822; 32 scenes at
    ///   p = 0.6-0.9, kappa_tilde 1e-4 and 1e-6, seeds 2-5, 1586 / 1125 /
    ///   5440 -> 1582 / 1133 / 5305; all converged as before; L = 128
    ///   p = 0.8 and 0.67 at kappa_tilde 1e-6 and 1e-2 the same counts.
    starts: Starts,
    /// Levenberg-Marquardt shift of the damped steps; 0 while Newton's own
    /// steps serve (see [`Self::damped_step`]).
    damping: f64,
    /// `L|D|L^T` steps cut below `CUT_ALPHA` in a row.
    cut_steps: usize,
    /// Damped steps in a row that the line search took whole.
    whole_damped: usize,
    /// Last converged states `(t, u)`, oldest first (at most `HISTORY`).
    history: Vec<(f64, Vec<f64>)>,
    /// This load step started from the extrapolation of the path.
    extrapolated: bool,
    /// The last load step started from the extrapolation and converged in
    /// one iteration: the path is smooth, the tangent predictor is skipped.
    smooth: bool,
    /// The iterates after the last `path_len` Newton steps of this load
    /// step, oldest first (at most three), for [`Self::slide`]; a step of
    /// another kind empties it. The buffers are kept: near rigidity it is
    /// emptied most iterations.
    path: Vec<Vec<f64>>,
    path_len: usize,
    /// PCG iterations with a stale factor beyond which it is renewed.
    refresh: usize,
    /// The exact factor may serve stale (see [`stale_worth`]); always
    /// while the factor is of the sparsified pattern.
    stale_worth: bool,
    /// Diagonal shift of the current factor (0 unless H was indefinite).
    shift: f64,
    /// Last shift that made the factor definite, decaying while it is not
    /// needed (IPOPT's inertia-correction memory): an indefinite region
    /// costs ~1 factorisation per iteration instead of a fresh shift search.
    shift_memory: f64,
    /// The sparsified values are of the current iterate.
    pre_current: bool,
    /// Negative pivots of the current factor when it is `L|D|L^T`.
    negatives: usize,
    /// Energies at the iterate the last line search accepted: the next
    /// iteration, which starts there, takes them (a line search is always
    /// followed by one, and `step` clears them on entry).
    accepted: Option<crate::energy::Energies>,
    /// Unshifted factors are `L|D|L^T` (with bending; see `refactor`).
    abs: bool,
    /// The exact pattern's ordering: `Auto`, or on a complete lattice the
    /// one it would keep ([`crate::sparse::complete_lattice_ordering`]).
    exact_ordering: Ordering,
    /// Flops and nonzeros of the exact pattern's factor, once analysed
    /// (see [`Self::use_exact`]).
    exact_cost: Option<(f64, usize)>,
    shifted: Vec<f64>,
    /// The nodes that can buckle alone, relaxed before each iteration.
    relax: Relax,
    /// The network's patches, solved alone where Newton's model fails;
    /// built when first needed (a rigid network never needs one, and at
    /// L = 256 its incidence lists take ~10 MB).
    patches: Option<Patches>,
    /// The rest Hessian's exact inverse on a complete lattice (see
    /// [`Spectral`]): while present, PCG's preconditioner in place of any
    /// factor, and no factorisation is made. Dropped for good the first
    /// time PCG with it fails (a buckling, a large deformation), when the
    /// factors take over as elsewhere.
    spectral: Option<Spectral>,
    /// The stability probe's start vector while the spectral inverse serves.
    probe: Vec<f64>,
    // Scratch, sized once.
    g: Vec<f64>,
    gr: Vec<f64>,
    d: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
    pv: Vec<f64>,
    hp: Vec<f64>,
    trial: Vec<f64>,
    acc: Vec<f64>,
    g2: Vec<f64>,
    g3: Vec<f64>,
    dfull: Vec<f64>,
}

impl<'a> Newton<'a> {
    pub fn new(p: &'a Problem<'a>, s: &ResolvedSolver, timings: &mut Timings) -> Self {
        let t0 = Instant::now();
        // With bending, factor the sparsified Hessian: ~4x less fill, and PCG
        // against the exact one absorbs the difference.
        // ...unless bending is strong enough that it would not serve.
        let sparsify = p.model.kappa < SPARSIFY_BELOW * p.model.mu;
        // The sparsified pattern is ordered by AMD alone: nested dissection
        // saves it at most ~10 % of a factorisation (L = 256), less than its
        // second ordering and analyses cost below that (measured in
        // `sparse::tests::ordering_table`).
        let (mut pattern, mut spectral, mut sparsified, mut pre_chol) = (None, None, None, None);
        let mut bound = None;
        if !p.model.triplets.is_empty() && sparsify {
            // The exact pattern and the spectral inverse on one thread, the
            // sparsified pattern and its analysis on the other, where a core
            // is free (each a function of the model alone).
            crate::pair::join(
                || {
                    pattern = Some(Pattern::new(p.model, &p.dof, p.n_free));
                    spectral = Some(Spectral::new(p.model, &p.dof));
                },
                || {
                    let q = Pattern::sparsified(p.model, &p.dof, p.n_free);
                    if p.n_free > 0 {
                        pre_chol = Some(Cholesky::with_ordering(&q, Ordering::Amd));
                    }
                    sparsified = Some(q);
                },
            );
        }
        let spectral = spectral.unwrap_or_else(|| Spectral::new(p.model, &p.dof));
        if pattern.is_none() && spectral.is_some() && s.check_minimum && p.n_free > 0 {
            // A complete lattice at strong bending: the final check's first
            // bound (`check_minimum`, `Bound::WithoutBending`) on the
            // sparsified pattern, built and analysed on the other thread
            // meanwhile rather than after the solve.
            crate::pair::join(
                || pattern = Some(Pattern::new(p.model, &p.dof, p.n_free)),
                || bound = own_bound(p),
            );
        }
        let pattern = pattern.unwrap_or_else(|| Pattern::new(p.model, &p.dof, p.n_free));
        let pre = sparsified.map(|q| {
            let v = vec![0.0; q.nnz()];
            (q, v)
        });
        // On a complete lattice the exact pattern's ordering is known
        // without comparing both (AMD's analysis was ~5 % of an L = 64
        // p = 1 kappa_tilde 1e-2 solve).
        let exact_ordering = match &spectral {
            Some(_) => crate::sparse::complete_lattice_ordering(pattern.n),
            None => Ordering::Auto,
        };
        // On a complete lattice at strong bending the spectral inverse
        // serves and the final check needs only its own sparsified bound
        // (`check_minimum`): the exact analysis waits until a factor is
        // wanted, which on most such scenes is never (39 of 54 complete
        // lattices at kappa_tilde 1e-2 to 1, L = 16-48, f = 0.4-2).
        let exact_pending = spectral.is_some() && pre.is_none() && p.n_free > 0;
        let (chol, setup_error) = if p.n_free > 0 && !exact_pending {
            let first = match (&pre, pre_chol) {
                (Some(_), Some(c)) => c,
                (Some((q, _)), None) => Cholesky::with_ordering(q, Ordering::Amd),
                (None, _) => Cholesky::with_ordering(&pattern, exact_ordering),
            };
            match first {
                Ok(c) => (Some(c), None),
                Err(e) => (None, Some(e)),
            }
        } else {
            (None, None)
        };
        timings.symbolic_ms += ms(t0);
        let n = p.n_free;
        let full = 2 * p.model.nodes;
        let refresh = refresh_for(chol.as_ref(), &pattern);
        let stale_worth = pre.is_some() || stale_worth(chol.as_ref(), &pattern);
        Newton {
            p,
            tol: s.force_tol.unwrap_or(1e-10),
            max_it: s.max_iterations,
            predictor: s.predictor,
            values: vec![0.0; pattern.nnz()],
            pattern,
            pre,
            chol,
            setup_error,
            fresh: false,
            refactor_next: true,
            stale_failed: false,
            starts: Starts::default(),
            damping: 0.0,
            cut_steps: 0,
            whole_damped: 0,
            shift: 0.0,
            shift_memory: 0.0,
            negatives: 0,
            accepted: None,
            pre_current: false,
            abs: !p.model.triplets.is_empty(),
            exact_ordering,
            exact_cost: None,
            complete: spectral.is_some(),
            bound,
            exact_pending,
            shifted: Vec::new(),
            relax: Relax::new(p.model, |a| p.dof[2 * a] != u32::MAX),
            patches: None,
            probe: spectral
                .as_ref()
                .map_or(Vec::new(), |s| s.probe_start(p.model)),
            spectral,
            refresh,
            stale_worth,
            history: Vec::new(),
            extrapolated: false,
            smooth: false,
            path: Vec::new(),
            path_len: 0,
            g: vec![0.0; full],
            gr: vec![0.0; n],
            d: vec![0.0; n],
            r: vec![0.0; n],
            z: vec![0.0; n],
            pv: vec![0.0; n],
            hp: vec![0.0; n],
            trial: vec![0.0; full],
            acc: vec![0.0; n],
            g2: vec![0.0; full],
            g3: vec![0.0; full],
            dfull: vec![0.0; full],
        }
    }

    /// Assembles H at (u, t) into `values`, and the sparsified one if
    /// `with_pre` (only a factorisation reads it; PCG needs the exact one).
    fn assemble(&mut self, u: &[f64], t: f64, with_pre: bool, timings: &mut Timings) {
        let t0 = Instant::now();
        match self.pre.as_mut() {
            Some((q, v)) if with_pre => {
                self.pattern
                    .assemble_two(&mut self.values, q, v, self.p.model, u, t);
            }
            _ => self.pattern.assemble(self.p.model, u, t, &mut self.values),
        }
        self.pre_current = with_pre;
        timings.assembly_ms += ms(t0);
    }

    /// The sparsified Hessian at the current iterate, if it serves and was
    /// not assembled there yet.
    fn assemble_pre(&mut self, u: &[f64], t: f64, timings: &mut Timings) {
        if self.pre_current {
            return;
        }
        let t0 = Instant::now();
        if let Some((q, v)) = self.pre.as_mut() {
            q.assemble(self.p.model, u, t, v);
        }
        self.pre_current = true;
        timings.assembly_ms += ms(t0);
    }

    /// Makes the exact pattern's analysis if it was put off. False if that
    /// fails (the error then ends the next load step).
    fn ensure_chol(&mut self, timings: &mut Timings) -> bool {
        if self.exact_pending {
            self.exact_pending = false;
            let t0 = Instant::now();
            match Cholesky::with_ordering(&self.pattern, self.exact_ordering) {
                Ok(c) => {
                    self.chol = Some(c);
                    self.refresh = refresh_for(self.chol.as_ref(), &self.pattern);
                    self.stale_worth = stale_worth(self.chol.as_ref(), &self.pattern);
                }
                Err(e) => self.setup_error = Some(e),
            }
            timings.symbolic_ms += ms(t0);
        }
        self.chol.is_some()
    }

    /// Gives up the spectral inverse for factors; keeps it if no factor
    /// can be made ([`Newton::ensure_chol`]).
    fn drop_spectral(&mut self, timings: &mut Timings) -> bool {
        if !self.ensure_chol(timings) {
            return false;
        }
        self.spectral = None;
        true
    }

    /// A factorisation is due before the next PCG solve (never while the
    /// spectral inverse serves).
    fn factor_due(&self) -> bool {
        self.spectral.is_none()
            && (self.refactor_next || !self.chol.as_ref().is_some_and(|c| c.valid))
    }

    /// Drops the sparsified preconditioner for the exact Hessian's factor
    /// (when bending carries the structure, near rigidity). With `k`, the
    /// PCG iterations a fresh sparsified factor needed (infinite: it
    /// failed), only if that pays ([`exact_pays`]): at large L the exact
    /// pattern's fill grows faster than the sparsified one's. The exact
    /// analysis is made once, when first asked; a declined factor is
    /// dropped (at L = 256 it would hold 30M nonzeros), its counts kept.
    /// If the analysis fails, the sparsified factor stays and the error is
    /// kept for the next load step to report.
    fn use_exact(&mut self, k: Option<f64>, timings: &mut Timings) {
        let Some(sparse) = self.chol.as_ref().filter(|_| self.pre.is_some()) else {
            return;
        };
        let sparse = (sparse.factor_flops(), sparse.factor_nnz());
        let hnnz = self.pattern.nnz();
        let pays = |exact| k.is_none_or(|k| exact_pays(sparse, exact, hnnz, k));
        if self.exact_cost.is_some_and(|e| !pays(e)) {
            return;
        }
        let t0 = Instant::now();
        match Cholesky::with_ordering(&self.pattern, self.exact_ordering) {
            Ok(c) => {
                let exact = (c.factor_flops(), c.factor_nnz());
                self.exact_cost = Some(exact);
                let pays = pays(exact);
                tracing::trace!(target: "fibernet::newton", k, pays, "exact pattern?");
                if pays {
                    self.pre = None;
                    self.chol = Some(c);
                    self.refresh = refresh_for(self.chol.as_ref(), &self.pattern);
                    self.stale_worth = stale_worth(self.chol.as_ref(), &self.pattern);
                    self.refactor_next = true;
                }
            }
            Err(e) => self.setup_error = Some(e),
        }
        timings.symbolic_ms += ms(t0);
    }

    /// Factors the assembled `values` plus `shift` on the diagonal. With no
    /// shift: `L|D|L^T` (pivots that are zero to roundoff, floppy modes,
    /// raised to a small floor; negative ones counted in `negatives` and
    /// flipped). With a shift: plain Cholesky, the shift grown until it
    /// succeeds. Returns the factorisations spent.
    fn refactor(&mut self, shift: f64, timings: &mut Timings) -> usize {
        let t0 = Instant::now();
        let chol = self.chol.as_mut().expect("factor exists");
        let (pattern, values) = factored(&self.pre, &self.pattern, &self.values);
        let scale = pattern.max_diag(values).max(1e-300);
        let mut count = 1;
        let mut shift = shift;
        loop {
            self.negatives = 0;
            let ok = if shift > 0.0 {
                self.shifted.clear();
                self.shifted.extend_from_slice(values);
                pattern.shift_diag(&mut self.shifted, shift);
                chol.factor(pattern, &self.shifted, None).is_some()
            } else {
                // With bending, `L|D|L^T`: floppy modes are lifted, so its
                // negative pivots are buckling members, not roundoff. Without
                // (kappa = 0) exact zero modes give pivots of random sign at
                // roundoff level: the floored Cholesky (measured on the
                // L = 64 hard grid: at kappa = 0 `L|D|L^T` took 2.3-5.3x the
                // iterations; with bending 0.6-0.8x on most scenes, one
                // 2.9x, and p = 0.48 kappa 1e-6 converged only with it).
                // Either way the floored Cholesky if `L|D|L^T` breaks down.
                let abs = self
                    .abs
                    .then(|| chol.factor_abs(pattern, values, REG_REL * scale))
                    .flatten();
                self.negatives = abs.unwrap_or(0);
                abs.is_some()
                    || chol
                        .factor(pattern, values, Some(REG_REL * scale))
                        .is_some()
            };
            if ok || count > 16 {
                break;
            }
            // Grow fast from nothing, gently from a remembered shift.
            let grow = if self.shift_memory > 0.0 { 8.0 } else { 100.0 };
            shift = (grow * shift).max(SHIFT_MIN * scale);
            count += 1;
        }
        self.shift = shift;
        if shift > 0.0 {
            self.shift_memory = shift;
        }
        timings.factor_ms += ms(t0);
        self.fresh = true;
        self.refactor_next = false;
        self.stale_failed = false;
        self.starts.factored();
        count
    }

    fn shift_scale(&self) -> f64 {
        let (pattern, values) = factored(&self.pre, &self.pattern, &self.values);
        pattern.max_diag(values).max(1e-300)
    }

    /// The shift for a factorisation in this iteration: the remembered one
    /// decays by 3 per iteration, to 0 below `SHIFT_MIN`.
    fn propose_shift(&mut self) -> f64 {
        let s = self.shift_memory / 3.0;
        if s < SHIFT_MIN * self.shift_scale() {
            self.shift_memory = 0.0;
            0.0
        } else {
            s
        }
    }

    /// The first shift once H is found indefinite: a third of the last one
    /// that worked (the refactor grows it if that fails), else `SHIFT_FIRST`.
    fn propose_first(&self) -> f64 {
        let scale = self.shift_scale();
        if self.shift_memory > 0.0 {
            (self.shift_memory / 3.0).max(SHIFT_MIN * scale)
        } else {
            SHIFT_FIRST * scale
        }
    }

    /// Truncated PCG for `H d = -g` (reduced), preconditioned by the factor.
    /// Stops at relative residual `eta`, at `limit` iterations, or on
    /// negative curvature; the iterate is a descent direction in every case
    /// but the first-iteration breakdown.
    fn pcg(&mut self, eta: f64, limit: usize, timings: &mut Timings) -> Pcg {
        let t0 = Instant::now();
        // None only while the spectral inverse serves (`ensure_chol`).
        let mut chol = self.chol.as_mut();
        let n = self.pattern.n;
        for k in 0..n {
            self.d[k] = 0.0;
            self.r[k] = -self.gr[k];
        }
        let bnorm = dot(&self.r, &self.r).sqrt();
        let mut res = Pcg {
            iterations: 0,
            converged: bnorm == 0.0,
            negative_curvature: false,
        };
        if bnorm == 0.0 {
            timings.solve_ms += ms(t0);
            return res;
        }
        // A stale factor only preconditions, and the sparsified one, fresh
        // or stale, is of an approximation of H (error ~kappa_tilde): PCG
        // corrects either, so their f32 copies serve, at half the memory
        // traffic of the triangular solves, which are memory-bound (at
        // L = 256 p = 0.8 kappa_tilde 1e-6 one took 26 ms against ~170 ms
        // per factorisation; 541 of them were 14 of the 32 s). Only a fresh
        // exact factor, whose solve is the Newton step, stays f64.
        // Measured (`fibernet solve`) against f32 for stale factors at
        // kappa_tilde >= `SPARSIFY_BELOW` only: that scene 32.9 -> 26.4 s
        // (78 / 61 -> 77 / 61 iterations / factorisations); 40 scenes at
        // L = 64 (p = 0.6-0.8, kappa_tilde 1e-6 and 1e-4, seeds 1-4) 0.87x
        // the time, 0.99x iterations, 1.00x factorisations. Near rigidity
        // it moves paths without a gain in time: 20 scenes at kappa_tilde
        // 1e-6 (L = 32, p = 0.44-0.55; L = 64, p = 0.44-0.48; seeds 1-4),
        // with `EXACT_WORTH`, 1.00x the time, 1.08x iterations, the same
        // 10 converged. (At strong bending, stale only, against f64: L = 64
        // kappa_tilde 1e-2, p = 1 353 -> 308 ms, p = 0.8 346 -> 291, the
        // same iterations.)
        let single = self.pre.is_some() || !self.fresh;
        let mut spectral = self.spectral.as_mut();
        let mut precondition = |z: &mut [f64]| {
            if let Some(s) = spectral.as_mut() {
                s.apply(z)
            } else {
                let chol = chol.as_mut().expect("a factor or the spectral inverse");
                if single {
                    chol.solve_single(z)
                } else {
                    chol.solve(z)
                }
            }
        };
        self.z.copy_from_slice(&self.r);
        precondition(&mut self.z);
        self.pv.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        // Relative to the gradient, or absolutely below a tenth of the
        // force tolerance: the last Newton step need not be solved to
        // 1e-10 relative when 1e-2 already lands inside the tolerance. The
        // tolerance is on each node's force, so the absolute test is also
        // passed once no component of the linear residual exceeds
        // `LINEAR_FLOOR` of it (over sqrt 2: a node's two): the 2-norm sums
        // the residual over every node and asked for about one PCG
        // iteration per load step more than the tolerance needs (L = 64
        // p = 0.8 kappa_tilde 1e-2: 49 -> 41 in ten load steps).
        let target = (eta * bnorm).max(0.1 * self.tol);
        let floor = LINEAR_FLOOR * self.tol / std::f64::consts::SQRT_2;
        let probe = (self.refresh / 2).max(STALE_PROBE);
        let probe = if self.fresh {
            fresh_probe().map_or(usize::MAX, |p| p.max(probe))
        } else {
            probe
        };
        while res.iterations < limit {
            self.pattern.matvec(&self.values, &self.pv, &mut self.hp);
            let php = dot(&self.pv, &self.hp);
            if !(php > 0.0) {
                res.negative_curvature = true;
                break;
            }
            res.iterations += 1;
            let alpha = rz / php;
            for k in 0..n {
                self.d[k] += alpha * self.pv[k];
                self.r[k] -= alpha * self.hp[k];
            }
            let rnorm = dot(&self.r, &self.r).sqrt();
            if rnorm <= target || max_abs(&self.r) <= floor {
                res.converged = true;
                break;
            }
            // A factor, stale or fresh, that has not halved the residual by
            // now, or whose rate would not reach the target in time, will
            // not converge within its limit: stop paying for it.
            if res.iterations == probe && pcg_hopeless(rnorm / bnorm, target / bnorm, probe, limit)
            {
                break;
            }
            self.z.copy_from_slice(&self.r);
            precondition(&mut self.z);
            let rz_new = dot(&self.r, &self.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for k in 0..n {
                self.pv[k] = self.z[k] + beta * self.pv[k];
            }
        }
        timings.solve_ms += ms(t0);
        res
    }

    /// Whether H (as last assembled) is unstable, as far as `PROBE` steps of
    /// PCG preconditioned by the spectral inverse can tell, on `H x = b`
    /// from the probe's fixed start: its coefficients are the Lanczos
    /// tridiagonal of `H0^-1 H` on the Krylov space of `b`, whose pivots
    /// are the curvatures `p.Hp` PCG meets. No negative one in `PROBE` steps
    /// means those Ritz values are positive; a negative one leaves its
    /// direction in `pv`. While the spectral inverse serves, no factor has
    /// shown H's inertia, and a symmetric load keeps an antisymmetric
    /// buckling mode out of every Newton solve's Krylov space: without the
    /// probe the path stays on the unstable branch until the final check.
    fn unstable(&mut self, timings: &mut Timings) -> bool {
        let Some(spectral) = self.spectral.as_mut() else {
            return false;
        };
        let t0 = Instant::now();
        let n = self.pattern.n;
        self.r.copy_from_slice(&self.probe);
        self.z.copy_from_slice(&self.r);
        spectral.apply(&mut self.z);
        self.pv.copy_from_slice(&self.z);
        let mut rz = dot(&self.r, &self.z);
        let mut negative = false;
        for step in 0..PROBE {
            self.pattern.matvec(&self.values, &self.pv, &mut self.hp);
            let php = dot(&self.pv, &self.hp);
            if !(php > 0.0) {
                negative = true;
                break;
            }
            // The last curvature is known: no next direction is needed.
            if step + 1 == PROBE {
                break;
            }
            let alpha = rz / php;
            for k in 0..n {
                self.r[k] -= alpha * self.hp[k];
            }
            self.z.copy_from_slice(&self.r);
            spectral.apply(&mut self.z);
            let rz_new = dot(&self.r, &self.z);
            let beta = rz_new / rz;
            rz = rz_new;
            for k in 0..n {
                self.pv[k] = self.z[k] + beta * self.pv[k];
            }
        }
        timings.solve_ms += ms(t0);
        negative
    }

    /// Line search along the negative-curvature direction `pv` (sign chosen
    /// for descent, scaled to move no node more than `MAX_MOVE`), trying
    /// longer steps while the energy keeps falling.
    fn curvature_step(
        &mut self,
        u: &mut [f64],
        t: f64,
        e0: &crate::energy::Energies,
        timings: &mut Timings,
    ) -> Option<()> {
        let t0 = Instant::now();
        let n = self.pattern.n;
        let gp = dot(&self.gr, &self.pv);
        let sign = if gp > 0.0 { -1.0 } else { 1.0 };
        let mut big: f64 = 0.0;
        for c in self.pv.chunks_exact(2) {
            big = big.max(c[0].hypot(c[1]));
        }
        if !(big > 0.0 && big.is_finite()) {
            return None;
        }
        for k in 0..n {
            self.d[k] = sign * self.pv[k] * MAX_MOVE / big;
        }
        let f0 = e0.objective();
        let noise = energy_noise(e0);
        let (trial, p, d) = (&mut self.trial, self.p, &self.d);
        let base: &[f64] = u;
        let mut eval = |alpha: f64| {
            trial.copy_from_slice(base);
            p.scatter_add(d, alpha, trial);
            admissible(p.model, trial, t).map(|e| (e.objective(), ()))
        };
        // Backtrack until the energy falls, then extend while it keeps falling.
        let mut alpha = 1.0;
        let mut start = None;
        for _ in 0..30 {
            match eval(alpha) {
                Some((f, ())) if f < f0 - noise => {
                    start = Some((alpha, f));
                    break;
                }
                _ => alpha *= 0.5,
            }
        }
        let moved = start.map(|s| extend_while_falling(s, f64::INFINITY, eval).0);
        if let Some(alpha) = moved {
            p.scatter_add(d, alpha, u);
        }
        timings.energy_ms += ms(t0);
        moved.map(|_| ())
    }

    /// After a Newton step: if the last three iterates lie on a straight
    /// enough path, jumps ahead along it (quadratic in chord length) by 1,
    /// 2, 4, ... of its last chord while the energy falls; the next Newton
    /// step corrects across the valley. Near rigidity Newton can crawl down
    /// a long narrow valley (a floppy linkage swinging) for a hundred
    /// iterations, one factorisation each, every step cut to about half
    /// and all nearly parallel (L = 64 p = 0.67 kappa_tilde 1e-6 seed 1,
    /// load step 8: 166 iterations, consecutive displacements at cosine
    /// 0.9998; the quadratic 4 chords ahead had fallen as far as 3.5 more
    /// Newton steps would). Chords that turn or shrink (the quadratic tail)
    /// are left alone.
    /// Measured (`fibernet solve` on each spec, against no slide): near-rigid
    /// grids (L = 64, 32 scenes; L = 32, 24) 0.97x and 0.88x iterations
    /// (geometric mean where both converge; 21 fewer, 2 more), converged
    /// 26 -> 26 and 16 -> 19; 24 validation scenes (L = 64, p = 0.6-0.8,
    /// kappa_tilde 1e-6 and 1e-4, seeds 5-8) 0.97x; the L = 64 standard
    /// scenes p = 0.67 and 0.48 at kappa_tilde 1e-6 475 -> 394 and 381 -> 357
    /// iterations, the others unchanged or one fewer.
    fn slide(&mut self, u: &mut [f64], t: f64, timings: &mut Timings) {
        if self.path_len == 3 {
            self.path.rotate_left(1);
            self.path[2].copy_from_slice(u);
        } else if self.path_len < self.path.len() {
            self.path[self.path_len].copy_from_slice(u);
            self.path_len += 1;
        } else {
            self.path.push(u.to_vec());
            self.path_len += 1;
        }
        let Some(e1) = self.accepted else { return };
        let [x0, x1, x2] = &self.path[..self.path_len] else {
            return;
        };
        let Some(h) = slide_chords([x0, x1, x2]) else {
            return;
        };
        let t0 = Instant::now();
        let (p, trial) = (self.p, &mut self.trial);
        let mut eval = |m: f64| {
            path_ahead([x0, x1, x2], h, m, trial);
            admissible(p.model, trial, t).map(|e| (e.objective(), e))
        };
        let f1 = e1.objective();
        if let Some((f, e)) = eval(1.0).filter(|(f, _)| *f < f1 - energy_noise(&e1)) {
            let (m, further) = extend_while_falling((1.0, f), SLIDE_MAX, eval);
            path_ahead([x0, x1, x2], h, m, u);
            self.accepted = Some(further.unwrap_or(e));
            tracing::trace!(target: "fibernet::newton", chords = m, chord = h.1, "slide");
        }
        timings.energy_ms += ms(t0);
    }

    /// Keeps the last `HISTORY` converged states for extrapolation.
    fn remember(&mut self, u: &[f64], t: f64) {
        if self.history.len() == HISTORY {
            self.history.remove(0);
        }
        self.history.push((t, u.to_vec()));
    }

    fn extrapolate(&self, t: f64) -> Option<Vec<f64>> {
        extrapolate(&self.history, 2 * self.p.model.nodes, t)
    }

    /// Splits the `L|D|L^T` step `d` into its stable part (the Newton step
    /// with the negative pivots' components removed) and the rest, along
    /// the unstable modes, and scales the rest down so that it moves no node
    /// more than `UNSTABLE_MOVE`. Along a barely negative mode `1/|D|` is
    /// huge, and the line search used to cut the whole step, stable part
    /// included, to a few percent at the start of every load step.
    fn cap_unstable_part(&mut self, timings: &mut Timings) {
        let t0 = Instant::now();
        for k in 0..self.pattern.n {
            self.z[k] = -self.gr[k];
        }
        self.chol
            .as_mut()
            .expect("factor")
            .solve_stable(&mut self.z);
        let big = self
            .d
            .iter()
            .zip(&self.z)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        if big > UNSTABLE_MOVE {
            let s = UNSTABLE_MOVE / big;
            for (d, &z) in self.d.iter_mut().zip(&self.z) {
                *d = z + s * (*d - z);
            }
        }
        timings.solve_ms += ms(t0);
    }

    /// After a whole `L|D|L^T` step was accepted, moves on along its
    /// unstable part `w` (see [`Self::cap_unstable_part`]), doubling while
    /// the energy falls and no node moves more than `UNSTABLE_MOVE` in all.
    /// Away from a saddle along a mode of curvature `-|lambda|` the step
    /// there is `|g_w| / |lambda|`, the distance already travelled: alone it
    /// only doubles the distance per iteration (one factorisation each):
    /// in load step 1 of L = 64 p = 0.8 kappa_tilde 1e-6 (seed 1) a buckling
    /// member took 10 iterations to leave its saddle.
    /// Measured (`fibernet solve` on each spec, against no extension):
    /// L = 64, kappa_tilde 1e-6 and 1e-4, p = 0.6-0.8, seeds 5-8 (24
    /// scenes): 11 took fewer factorisations, 6 more; geometric mean 0.94x
    /// iterations and 0.90x factorisations (p = 0.8: 0.72x; p = 0.6 and 0.7:
    /// 1.0x). On the near-rigid grids (p = 0.35-0.67, L = 64 and 32), where
    /// paths are chaotic: 1.00x iterations, 0.99x factorisations, one scene
    /// gained at L = 64 and one lost to the iteration cap at L = 32.
    fn extend_unstable_part(&mut self, u: &mut [f64], t: f64, timings: &mut Timings) {
        let t0 = Instant::now();
        let Some(e1) = self.accepted else { return };
        // `z` still holds the stable part from `cap_unstable_part`: the line
        // search in between reads `d` alone (no acceleration under
        // `L|D|L^T`, see `acceleration`).
        debug_assert!(self.negatives > 0);
        let mut big: f64 = 0.0;
        for k in 0..self.pattern.n {
            self.acc[k] = self.d[k] - self.z[k];
            big = big.max(self.acc[k].abs());
        }
        if !(big > 0.0) {
            return;
        }
        let (trial, p, w) = (&mut self.trial, self.p, &self.acc);
        let base: &[f64] = u;
        let (alpha, e) =
            extend_while_falling((1.0, e1.objective()), UNSTABLE_MOVE / big, |alpha| {
                trial.copy_from_slice(base);
                p.scatter_add(w, alpha - 1.0, trial);
                admissible(p.model, trial, t).map(|e| (e.objective(), e))
            });
        if let Some(e) = e {
            p.scatter_add(w, alpha - 1.0, u);
            self.accepted = Some(e);
        }
        timings.energy_ms += ms(t0);
    }

    /// Starts damped steps after an `L|D|L^T` step cut to `alpha`: the
    /// shift that would have shortened the step's floppy part by `alpha`.
    /// Along a mode of curvature `c` the step is `g/c`, and `(H + s)^-1`
    /// makes it `g/(c + s)`, which is `alpha g/c` at `s = c (1/alpha - 1)`;
    /// `c` is estimated as `|g| / |d|`, the direction's dominant stiffness.
    fn start_damping(&mut self, alpha: f64) {
        let gn = dot(&self.gr, &self.gr).sqrt();
        let dn = dot(&self.d, &self.d).sqrt().max(1e-300);
        self.damping = gn / dn * (1.0 / alpha - 1.0);
        self.whole_damped = 0;
    }

    /// A Levenberg-Marquardt step `-(H + s)^-1 g` with the fresh factor of
    /// `H + s` (`s = self.shift`, at least `self.damping`), line searched;
    /// false if it does not descend (damping is then off). The floppy modes
    /// move by `g/s`, no longer by `g/c`, while the stiff ones keep their
    /// Newton step; a full step relaxes the shift by 4, a cut one raises it
    /// by twice the cut. Damping ends after two full steps in a row, below
    /// `SHIFT_MIN`, or at a quartered residual (see `step`). Why: see
    /// `CUT_ALPHA`.
    fn damped_step(
        &mut self,
        u: &mut [f64],
        t: f64,
        e0: &crate::energy::Energies,
        timings: &mut Timings,
    ) -> bool {
        self.direct(timings);
        let gd = dot(&self.gr, &self.d);
        let alpha = (gd < 0.0)
            .then(|| self.line_search(u, t, e0, gd, timings))
            .flatten();
        let used = self.shift;
        let Some(alpha) = alpha else {
            self.damping = 0.0;
            return false;
        };
        self.damping = if alpha == 1.0 {
            used / 4.0
        } else {
            used * 2.0 / alpha
        };
        self.whole_damped = if alpha == 1.0 {
            self.whole_damped + 1
        } else {
            0
        };
        // Two whole steps in a row: the model holds again, so Newton's own
        // steps (on L = 32 p = 0.67 seed 2 damping to the end of the
        // creep took 101 iterations, this 74; no change on the grids of
        // `CUT_ALPHA`).
        if self.damping < SHIFT_MIN * self.shift_scale() || self.whole_damped >= 2 {
            self.damping = 0.0;
        }
        tracing::trace!(target: "fibernet::newton", alpha, shift = used, next = self.damping, "damped step");
        self.path_len = 0;
        self.refactor_next = true;
        self.fresh = false;
        true
    }

    /// `d = -F^-1 g` with the current factor, or with the spectral inverse
    /// while it serves (then only the tangent predictor asks).
    fn direct(&mut self, timings: &mut Timings) {
        let t0 = Instant::now();
        for k in 0..self.pattern.n {
            self.d[k] = -self.gr[k];
        }
        match self.spectral.as_mut() {
            Some(s) => s.apply(&mut self.d),
            None => self.chol.as_mut().expect("factor").solve(&mut self.d),
        }
        timings.solve_ms += ms(t0);
    }

    /// Geodesic acceleration `acc = -H^-1 T[d, d]`, `T` the energy's third
    /// derivative: the path `u + a d + a^2/2 acc` keeps the gradient zero to
    /// second order in `a`, so along a floppy linkage it follows the
    /// members' arcs instead of stretching them (Transtrum & Sethna's
    /// geodesic acceleration). Only with a fresh exact factor of a definite
    /// H, or of H plus a shift below [`ACC_SHIFT`] `kappa`: with the
    /// sparsified or `L|D|L^T` factor, or a larger shift, the correction is
    /// not of H and misleads (measured: on L = 64 p = 0.8 kappa_tilde 1e-6
    /// under `L|D|L^T` it stalled the first load step; with the sparsified
    /// factor, shifts up to 0.1 kappa allowed, p = 0.67 at 1e-6 took 132
    /// factorisations instead of 91 to a higher minimum).
    fn acceleration(&mut self, u: &[f64], t: f64) -> bool {
        let exact = self.fresh
            && self.pre.is_none()
            && self.negatives == 0
            && self.shift <= ACC_SHIFT * self.p.model.kappa;
        if !exact || !self.chol.as_ref().is_some_and(|c| c.valid) {
            return false;
        }
        self.dfull.iter_mut().for_each(|x| *x = 0.0);
        self.p.scatter_add(&self.d, 1.0, &mut self.dfull);
        super::gradient_curvature(
            self.p.model,
            (u, t),
            &self.dfull,
            &self.g,
            &mut self.trial,
            &mut self.g2,
            &mut self.g3,
        );
        self.p.gather(&self.g3, &mut self.acc);
        self.acc.iter_mut().for_each(|x| *x = -*x);
        self.chol.as_mut().expect("factor").solve(&mut self.acc);
        self.acc.iter().all(|x| x.is_finite())
    }

    /// Backtracking Armijo line search along the reduced direction `d`.
    /// Returns the accepted step length, or None; the energies at the new
    /// `u` are kept in `self.accepted` (the next iteration starts there).
    fn line_search(
        &mut self,
        u: &mut [f64],
        t: f64,
        e0: &crate::energy::Energies,
        gd: f64,
        timings: &mut Timings,
    ) -> Option<f64> {
        let t0 = Instant::now();
        let f0 = e0.objective();
        let noise = energy_noise(e0);
        let mut alpha = 1.0;
        let mut out = None;
        // Measured on 56 near-rigid scenes (L = 32 and 64, p = 0.35-0.8,
        // four to six seeds, most at kappa_tilde 1e-6): 16 % and 2.5 %
        // fewer iterations where both converge, one more converged on each
        // grid.
        let curved = self.acceleration(u, t);
        for _ in 0..40 {
            self.trial.copy_from_slice(u);
            self.p.scatter_add(&self.d, alpha, &mut self.trial);
            if curved {
                self.p
                    .scatter_add(&self.acc, 0.5 * alpha * alpha, &mut self.trial);
            }
            let accept = admissible(self.p.model, &self.trial, t)
                .filter(|e| e.objective() <= f0 + C1 * alpha * gd + noise);
            if let Some(e) = accept {
                u.copy_from_slice(&self.trial);
                self.accepted = Some(e);
                tracing::trace!(
                    target: "fibernet::newton",
                    alpha,
                    curved,
                    max_step = self.d.iter().fold(0.0f64, |m, x| m.max(x.abs())),
                    "line search"
                );
                out = Some(alpha);
                break;
            }
            alpha *= 0.5;
        }
        timings.energy_ms += ms(t0);
        out
    }
}

/// Doubles the step length from `start = (alpha, objective)` while the
/// objective keeps falling and `alpha <= max_alpha`, for at most 8
/// doublings. `eval` gives the objective at a length and what to keep of it
/// (None: not admissible). Returns the last length that lowered it, with
/// its payload (None: `start` was best).
fn extend_while_falling<T>(
    start: (f64, f64),
    max_alpha: f64,
    mut eval: impl FnMut(f64) -> Option<(f64, T)>,
) -> (f64, Option<T>) {
    let (mut alpha, mut best) = start;
    let mut kept = None;
    for _ in 0..8 {
        let next = 2.0 * alpha;
        if !(next <= max_alpha) {
            break;
        }
        match eval(next) {
            Some((f, x)) if f < best => {
                (alpha, best) = (next, f);
                kept = Some(x);
            }
            _ => break,
        }
    }
    (alpha, kept)
}

/// The chord lengths `(|x1 - x0|, |x2 - x1|)` of three consecutive
/// iterates if they may be extrapolated: consecutive chords within
/// `SLIDE_COS` of parallel and the last not below half the one before (a
/// converging tail shrinks faster).
fn slide_chords([x0, x1, x2]: [&[f64]; 3]) -> Option<(f64, f64)> {
    let (mut s00, mut s11, mut s01) = (0.0, 0.0, 0.0);
    for ((a, b), c) in x0.iter().zip(x1).zip(x2) {
        let (d0, d1) = (b - a, c - b);
        s00 += d0 * d0;
        s11 += d1 * d1;
        s01 += d0 * d1;
    }
    let (h0, h1) = (s00.sqrt(), s11.sqrt());
    (h0 > 0.0 && h1 >= 0.5 * h0 && s01 >= SLIDE_COS * h0 * h1).then_some((h0, h1))
}

/// Writes to `out` the point `m` last chords past `x2` on the quadratic
/// through `x0, x1, x2` at chord-length parameters `0, h0, h0 + h1`
/// (Lagrange form).
fn path_ahead(x: [&[f64]; 3], (h0, h1): (f64, f64), m: f64, out: &mut [f64]) {
    let (tb, tc) = (h0, h0 + h1);
    let tau = tc + m * h1;
    let l0 = (tau - tb) * (tau - tc) / (tb * tc);
    let l1 = -tau * (tau - tc) / (tb * h1);
    let l2 = tau * (tau - tb) / (tc * h1);
    for (i, o) in out.iter_mut().enumerate() {
        *o = l0 * x[0][i] + l1 * x[1][i] + l2 * x[2][i];
    }
}

/// Whether a PCG solve at relative residual `q` after `probe` iterations
/// should be given up: it has not halved the residual, or at its rate so
/// far (taken as linear) it would reach `target` only after more than
/// `STALE_SLACK` times its `limit`.
fn pcg_hopeless(q: f64, target: f64, probe: usize, limit: usize) -> bool {
    if q > STALE_PROGRESS {
        return true;
    }
    // q^(k / probe) = target at k = probe ln(target) / ln(q).
    q > target && probe as f64 * (target.ln() / q.ln()) > STALE_SLACK * limit as f64
}

/// PCG iterations worth one factorisation of `chol`, from the operation
/// counts (deterministic, unlike timing): factorisation flops over those of
/// one PCG iteration (two triangular solves, one matvec with `exact`).
fn refresh_for(chol: Option<&Cholesky>, exact: &Pattern) -> usize {
    let Some(c) = chol else { return REFRESH };
    (factor_worth(c, exact).round() as usize).clamp(REFRESH, 50)
}

/// PCG iterations one factorisation of `chol` is worth, unclamped.
fn factor_worth(c: &Cholesky, exact: &Pattern) -> f64 {
    let per_iteration = pcg_iteration_flops(c.factor_nnz(), exact.nnz());
    c.factor_flops() / per_iteration.max(1.0) / FLOPS_PER_PCG_TIME
}

/// Whether the exact pattern's factor `chol` is worth reusing stale: not
/// when one factorisation costs fewer PCG iterations than a stale solve
/// takes before it can be judged ([`STALE_PROBE`]), for then the fresh
/// factor and its one PCG iteration cost less than the stale solve even
/// when it converges, and far less than a failed one and the refactoring
/// after it. Such are the sparse networks near their rigidity threshold
/// (L = 64 p = 0.48, ~1.6; p = 0.6 ~5.1). On p = 0.48 at kappa_tilde 1e-2
/// all 20 stale solves had failed, each after three or more iterations.
/// Measured (`fibernet solve`, interleaved, min of 2) on the
/// 90-scene grid of L = 32 and 64, p = 0.44-0.8, kappa_tilde 1e-6 to 1e-2,
/// seeds 1-3 at L = 32 and 1-2 at L = 64: 0.975x the time (L = 32 0.94x),
/// 1.02x factorisations, 0.90x PCG iterations, all 90 still converged; the
/// L = 64 standard scenes at p = 0.48 the same iteration and factorisation
/// counts, 87 -> 22 PCG iterations at kappa_tilde 1e-2.
fn stale_worth(chol: Option<&Cholesky>, exact: &Pattern) -> bool {
    chol.is_none_or(|c| factor_worth(c, exact) >= STALE_PROBE as f64)
}

/// Lagrange extrapolation to load `t` of a path of `n`-vectors through its
/// newest points: the converged states `history` (oldest first, at most
/// `HISTORY`), preceded by the rest state (0 at t = 0) while there are
/// fewer than `HISTORY` of them. Linear at the second load step, degree
/// [`BASE_DEGREE`] from the fifth on, and higher (one point more each) only
/// while its correction to the last is smaller than the one before: the
/// states are converged to a tolerance, not exact, and a degree-k
/// extrapolation one step ahead multiplies their errors by up to
/// 2^(k+1) - 1 (the sum of its |weights|), so its corrections shrink while
/// the path's curvature dominates and grow once that noise does.
fn extrapolate(history: &[(f64, Vec<f64>)], n: usize, t: f64) -> Option<Vec<f64>> {
    let rest = (history.len() < HISTORY).then(|| (0.0, vec![0.0; n]));
    let pts: Vec<&(f64, Vec<f64>)> = rest.iter().chain(history).collect();
    if pts.len() < 2 {
        return None;
    }
    let pts = &pts[pts.len().saturating_sub(HISTORY)..];
    let newest = |k: usize| lagrange(&pts[pts.len() - k - 1..], n, t);
    let top = pts.len() - 1;
    let k0 = top.min(BASE_DEGREE);
    let mut x = newest(k0);
    if top > k0 {
        let mut last = max_change(&x, &newest(k0 - 1));
        for k in k0 + 1..=top {
            let y = newest(k);
            let c = max_change(&y, &x);
            if !(c < last) {
                break;
            }
            (x, last) = (y, c);
        }
    }
    Some(x)
}

/// The polynomial through `pts` at `t`.
fn lagrange(pts: &[&(f64, Vec<f64>)], n: usize, t: f64) -> Vec<f64> {
    let mut x = vec![0.0; n];
    for (a, (_, ua)) in pts.iter().enumerate() {
        let w: f64 = (0..pts.len())
            .filter(|&b| b != a)
            .map(|b| (t - pts[b].0) / (pts[a].0 - pts[b].0))
            .product();
        for (xi, ui) in x.iter_mut().zip(ua) {
            *xi += w * ui;
        }
    }
    x
}

fn max_change(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()))
}

fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

/// Flops of one PCG iteration: two triangular solves with a factor of
/// `factor_nnz` nonzeros and one product with the exact Hessian's
/// `hessian_nnz` (the cost model of [`refresh_for`] and [`exact_pays`]).
fn pcg_iteration_flops(factor_nnz: usize, hessian_nnz: usize) -> f64 {
    4.0 * factor_nnz as f64 + 4.0 * hessian_nnz as f64
}

/// Whether an iteration with a fresh exact factor (its factorisation and
/// ~2 PCG iterations) costs less than [`EXACT_WORTH`] times one with a
/// fresh sparsified factor that needs `k` PCG iterations. Factors are given
/// as (flops, nonzeros); `hnnz` is the exact Hessian's, which every PCG
/// iteration multiplies by. Costs in PCG-iteration flops, as in
/// [`refresh_for`].
fn exact_pays(sparse: (f64, usize), exact: (f64, usize), hnnz: usize, k: f64) -> bool {
    let cost = |(flops, fnnz): (f64, usize), k: f64| {
        flops / FLOPS_PER_PCG_TIME + k * pcg_iteration_flops(fnnz, hnnz)
    };
    cost(exact, 2.0) < EXACT_WORTH * cost(sparse, k)
}

/// The final check's own sparsified pattern, values and factor (AMD), for
/// a solve that factors no sparsified Hessian (`Newton::bound`); None if
/// its ordering fails.
fn own_bound(p: &Problem) -> Option<(Pattern, Vec<f64>, Cholesky)> {
    let q = Pattern::sparsified(p.model, &p.dof, p.n_free);
    let c = Cholesky::with_ordering(&q, Ordering::Amd).ok()?;
    let v = vec![0.0; q.nnz()];
    Some((q, v, c))
}

/// The matrix the factor is of: the sparsified Hessian while it serves,
/// else the exact one (fields, not `&self`, so the factor can be borrowed
/// mutably beside it).
fn factored<'b>(
    pre: &'b Option<(Pattern, Vec<f64>)>,
    pattern: &'b Pattern,
    values: &'b [f64],
) -> (&'b Pattern, &'b [f64]) {
    match pre {
        Some((q, v)) => (q, v),
        None => (pattern, values),
    }
}

/// A matrix the Hessian dominates, on the sparsified pattern, for the final
/// check ([`Newton::bound_holds`]).
#[derive(Debug, Clone, Copy)]
enum Bound {
    /// Bonds and dipoles, each triplet's negative part bounded by a path
    /// Laplacian ([`Pattern::assemble_stretch_below`]): for complete
    /// lattices, which stretching alone holds.
    WithoutBending,
    /// Each dropped end-to-end block's `|B|_F` off its ends' diagonals
    /// ([`Pattern::assemble_below`]).
    KeepingBending,
}

impl Newton<'_> {
    /// Whether a plain Cholesky of the `kind` bound at `u` succeeds (which
    /// proves H positive definite), on the sparsified pattern: the solve's
    /// own, whose factor it overwrites, or where the solve has none (a
    /// complete lattice at strong bending) the check's own, analysed here
    /// on first use (`WithoutBending` only). None if it was not tried.
    fn bound_holds(
        &mut self,
        kind: Bound,
        u: &[f64],
        t: f64,
        timings: &mut Timings,
    ) -> Option<bool> {
        let model = self.p.model;
        let own = self.pre.is_none();
        if own && matches!(kind, Bound::WithoutBending) && self.bound.is_none() {
            let t0 = Instant::now();
            self.bound = own_bound(self.p);
            timings.symbolic_ms += ms(t0);
        }
        let (q, v, chol) = match (own, kind) {
            (true, Bound::WithoutBending) => {
                let (q, v, c) = self.bound.as_mut()?;
                (&*q, v, c)
            }
            (true, Bound::KeepingBending) => return None,
            (false, _) => {
                let (q, v) = self.pre.as_mut()?;
                (&*q, v, self.chol.as_mut()?)
            }
        };
        let t0 = Instant::now();
        let finite = match kind {
            Bound::WithoutBending => q.assemble_stretch_below(model, u, t, v),
            Bound::KeepingBending => {
                q.assemble_below(model, u, t, v);
                true
            }
        };
        timings.assembly_ms += ms(t0);
        let t0 = Instant::now();
        let pd = finite && chol.factor(q, v, None) == Some(FactorKind::Exact);
        timings.factor_ms += ms(t0);
        if !own {
            // The factor is of neither H nor its sparsified approximation.
            self.pre_current = false;
            self.refactor_next = true;
            self.fresh = false;
            self.negatives = 0;
        }
        Some(pd)
    }
}

impl StepSolver for Newton<'_> {
    fn step(
        &mut self,
        u: &mut [f64],
        t_prev: f64,
        t: f64,
        tr: &mut Tracker,
        timings: &mut Timings,
    ) -> StepOut {
        let mut out = StepOut::default();
        self.accepted = None;
        self.path_len = 0;
        if let Some(e) = &self.setup_error {
            out.end = StepEnd::Failed(e.clone());
            return out;
        }
        let model = self.p.model;
        // Predictors, the lower energy wins: polynomial extrapolation of the
        // converged path (exact states, degree up to `HISTORY - 1`), and
        // the tangent K du/dt = -dg/dt solved with the factor in hand (the
        // only one available at the second step). Along a smooth path the
        // extrapolation wins every step; once it has started a step that
        // then converged in one iteration, the tangent (a gradient, an
        // energy and a back-substitution, the last 1.0-1.4 ms alone at
        // L = 64 p = 1 in `f32_table`) is not computed until a step takes
        // more (L = 96 p = 1: 6 of 10 skipped, solve time 119-162 -> 96-99
        // ms of ~300, the same iterations and energies). On buckling paths
        // the tangent wins most steps and is computed.
        self.extrapolated = false;
        if self.predictor && t_prev > 0.0 && t > t_prev {
            // The winner's energies start the first iteration (not
            // evaluated again there).
            let mut best_e = model.energies_split(u, t);
            let mut best_u: Option<Vec<f64>> = None;
            if let Some(x) = self.extrapolate(t) {
                if let Some(e) =
                    admissible(model, &x, t).filter(|e| e.objective() < best_e.objective())
                {
                    best_e = e;
                    best_u = Some(x);
                    self.extrapolated = true;
                }
            }
            let skip_tangent = self.smooth && self.extrapolated;
            let solvable = self.spectral.is_some() || self.chol.as_ref().is_some_and(|c| c.valid);
            if !skip_tangent && solvable {
                model.gradient_dt(u, &mut self.g);
                self.p.gather(&self.g, &mut self.gr);
                let dt = t - t_prev;
                self.gr.iter_mut().for_each(|x| *x *= dt);
                self.direct(timings);
                self.trial.copy_from_slice(u);
                self.p.scatter_add(&self.d, 1.0, &mut self.trial);
                if let Some(e) =
                    admissible(model, &self.trial, t).filter(|e| e.objective() < best_e.objective())
                {
                    best_e = e;
                    best_u = Some(self.trial.clone());
                    self.extrapolated = false;
                }
            }
            tracing::trace!(target: "fibernet::newton", extrapolated = self.extrapolated, tangent = !skip_tangent, "predictor");
            if let Some(x) = best_u {
                u.copy_from_slice(&x);
            }
            self.accepted = Some(best_e);
            self.fresh = false;
        }
        // Load steps left, this one included (for `Starts::amortised`).
        let steps_left = if t > t_prev {
            ((1.0 - t_prev) / (t - t_prev)).round() as usize
        } else {
            0
        };
        let mut best = (f64::INFINITY, 0usize);
        // Objective at the start of the current stall window.
        let mut window_f = f64::INFINITY;
        let mut prev_rmax = f64::INFINITY;
        loop {
            // Buckled-alone nodes leave their saddles here, without a
            // factorisation (see `relax`).
            let t0 = Instant::now();
            let moved = self.relax.sweep(model, u);
            timings.energy_ms += ms(t0);
            if moved > 0 {
                tracing::trace!(target: "fibernet::newton", moved, "relaxed nodes");
                self.accepted = None;
                self.path_len = 0;
                self.refactor_next = true;
            }
            model.gradient_split(u, t, &mut self.g);
            let (mut rmax, _) = residual(&self.g, self.p.loaded_nodes);
            // The line search evaluated the energies at this very `u`.
            let mut e0 = self
                .accepted
                .take()
                .unwrap_or_else(|| model.energies_split(u, t));
            // The last step did not quarter the residual: Newton's model
            // failed somewhere. Solve the patches around the largest forces
            // alone first (see `patch`), while that leaves the residual
            // above a quarter.
            if out.iterations > 0 && rmax > self.tol && rmax > 0.25 * prev_rmax {
                let t0 = Instant::now();
                let steps_before = out.patch_steps;
                let mut centers = Vec::with_capacity(PATCHES);
                while centers.len() < PATCHES && rmax > 0.25 * prev_rmax {
                    // A pinned node's force is the sum of all the free ones
                    // (translation invariance): no patch around it can
                    // lower it, so the centre is the worst free node.
                    let w = worst_free_node(&self.g, &self.p.dof);
                    if centers.contains(&w) {
                        break;
                    }
                    centers.push(w);
                    let p = self.p;
                    let patches = self.patches.get_or_insert_with(|| {
                        let cap = patch::SHARE * (p.n_free / 2) as f64;
                        Patches::new(model, patch::RADIUS, cap as usize, |a| {
                            p.dof[2 * a] != u32::MAX
                        })
                    });
                    let done = patches.eliminate(model, u, t, w, &self.g, self.tol);
                    tracing::trace!(target: "fibernet::newton", node = w, nodes = done.nodes, steps = done.steps, "patch");
                    if done.steps == 0 {
                        break;
                    }
                    model.gradient_split(u, t, &mut self.g);
                    rmax = residual(&self.g, self.p.loaded_nodes).0;
                    out.patch_steps += done.steps;
                }
                if out.patch_steps > steps_before {
                    self.path_len = 0;
                    e0 = model.energies_split(u, t);
                }
                timings.patch_ms += ms(t0);
            }
            if tr.tick_e(out.iterations, rmax, e0.objective()) {
                out.end = StepEnd::Failed("stopped by request".into());
                return out;
            }
            if !rmax.is_finite() {
                out.end = StepEnd::Failed("non-finite residual force".into());
                return out;
            }
            if rmax <= self.tol
                && self.spectral.is_some()
                && t < 1.0
                && self.unstable(timings)
                && self.drop_spectral(timings)
            {
                // A saddle: leave it along the negative curvature found,
                // and let the factors, which show H's inertia, take over.
                tracing::debug!(target: "fibernet::newton", t, "probe: unstable, spectral preconditioner dropped");
                self.refactor_next = true;
                self.p.gather(&self.g, &mut self.gr);
                if self.curvature_step(u, t, &e0, timings).is_some() {
                    self.path_len = 0;
                    out.iterations += 1;
                    continue;
                }
            }
            if rmax <= self.tol {
                self.remember(u, t);
                self.smooth = self.extrapolated && out.iterations <= 1;
                // `g` and `e0` are of this very `u`: the step's reported state.
                let (max_force, rms_force) = residual(&self.g, self.p.loaded_nodes);
                out.state = Some((e0, max_force, rms_force));
                return out;
            }
            // Stall detector: neither a halving of the residual nor an energy
            // drop above roundoff in STALL iterations means we are at the
            // conditioning/roundoff floor; say so instead of burning the
            // iteration budget. Energy still falling is progress: near
            // rigidity at small bending the path to the minimum along a
            // floppy linkage takes hundreds of iterations whose residual
            // wanders, and they do arrive (L = 64 p = 0.35-0.67
            // kappa_tilde = 1e-6: 600-3100 iterations in all).
            let f_now = e0.objective();
            let falling = window_f - f_now > energy_noise(&e0);
            // The residual halved or the energy fell over the last window.
            let mut progressed = falling;
            if rmax < 0.5 * best.0 {
                best = (rmax, out.iterations);
                window_f = f_now;
                progressed = true;
            } else if out.iterations >= best.1 + STALL {
                if falling {
                    best.1 = out.iterations;
                    window_f = f_now;
                } else {
                    out.end = StepEnd::Failed(super::near_collapse(model, u).unwrap_or_else(|| {
                        let node = super::worst_node(&self.g);
                        format!("stalled at residual {rmax:.3e}, largest at node {node} (no progress in {STALL} iterations, energy flat to roundoff: ill-conditioned, near-floppy network)")
                    }));
                    return out;
                }
            }
            if out.iterations >= self.max_it {
                let node = super::worst_node(&self.g);
                // Still converging unless stalled as the detector above
                // defines it: the residual halved within `STALL`
                // iterations, or the energy still falls. (The residual
                // halving one iteration before the limit, with the energy
                // flat at roundoff near the tolerance, is convergence.)
                let why = if progressed || out.iterations < best.1 + STALL {
                    "still converging: near-floppy networks can take hundreds of iterations per load step; a larger solver.max_iterations may reach the tolerance".to_string()
                } else {
                    format!("energy flat to roundoff since iteration {}: ill-conditioned, near-floppy network", best.1)
                };
                out.end = StepEnd::Failed(format!(
                    "iteration limit {} reached with residual {rmax:.3e}, largest at node {node} ({why})",
                    self.max_it
                ));
                return out;
            }
            if let Some(why) = super::collapsed(model, u) {
                out.end = StepEnd::Failed(why);
                return out;
            }
            self.p.gather(&self.g, &mut self.gr);
            // The iteration log, for studying a hard network
            // (`RUST_LOG=fibernet::newton=trace fibernet solve ...`).
            tracing::trace!(
                target: "fibernet::newton",
                t,
                iteration = out.iterations,
                residual = rmax,
                worst_node = super::worst_node(&self.g),
                energy = e0.objective(),
                negative_pivots = self.negatives,
                "newton"
            );
            // A step that did not cut the residual by 4 left the quadratic
            // regime: H has changed, the old factor would fail PCG anyway.
            if out.iterations > 0 && rmax > 0.25 * prev_rmax {
                self.refactor_next = true;
            }
            // Damped steps that quartered the residual (or a new load
            // step, where `prev_rmax` is infinite): Newton's own again.
            if self.damping > 0.0 && rmax < 0.25 * prev_rmax {
                self.damping = 0.0;
            }
            prev_rmax = rmax;
            if !self.stale_worth && self.spectral.is_none() {
                self.refactor_next = true;
            }
            if !self.factor_due() && std::mem::take(&mut self.stale_failed) {
                self.refactor_next = true;
            }
            if out.iterations == 0
                && t_prev > 0.0
                && (self.starts.take_fresh() || self.starts.amortised(steps_left, self.refresh))
            {
                self.refactor_next = true;
            }
            self.assemble(u, t, self.factor_due(), timings);
            // Forcing term: loose far away, tight near the solution, so the
            // outer iteration stays quadratic without oversolving.
            let eta = rmax.clamp(1e-14, 1e-2);
            // The shift to factor with if a factorisation is due: the
            // remembered one, decaying, while H was recently indefinite.
            let mut shift = self.propose_shift();
            if self.damping > 0.0 {
                shift = shift.max(self.damping);
                self.refactor_next = true;
            }
            let mut tries = 0;
            loop {
                tries += 1;
                if self.factor_due() {
                    self.assemble_pre(u, t, timings);
                    out.factorizations += self.refactor(shift, timings);
                }
                let fresh = self.fresh;
                if self.damping > 0.0 && fresh && self.shift > 0.0 {
                    if self.damped_step(u, t, &e0, timings) {
                        out.damped_steps += 1;
                        break;
                    }
                    // Not even a damped step descends: Newton's own.
                    self.refactor_next = true;
                    shift = 0.0;
                    continue;
                }
                if fresh && self.negatives > 0 {
                    // H has negative eigenvalues (buckling members): the
                    // step `-(L|D|L^T)^-1 g` descends along them, a Newton
                    // step elsewhere. PCG against H would only stop at the
                    // first negative curvature. A failed line search falls
                    // back to the shifted factor.
                    self.direct(timings);
                    self.cap_unstable_part(timings);
                    let gd = dot(&self.gr, &self.d);
                    let alpha = (gd < 0.0)
                        .then(|| self.line_search(u, t, &e0, gd, timings))
                        .flatten();
                    if let Some(alpha) = alpha {
                        if alpha == 1.0 {
                            self.extend_unstable_part(u, t, timings);
                        }
                        self.cut_steps = if alpha < CUT_ALPHA {
                            self.cut_steps + 1
                        } else {
                            0
                        };
                        if self.cut_steps >= CUT_STEPS {
                            self.start_damping(alpha);
                        }
                        self.path_len = 0;
                        self.refactor_next = true;
                        self.fresh = false;
                        break;
                    }
                    shift = self.propose_first();
                    self.refactor_next = true;
                    self.negatives = 0;
                    continue;
                }
                let spectral = self.spectral.is_some();
                let limit = if spectral {
                    MAX_PCG
                } else if fresh {
                    MAX_PCG.max(2 * self.refresh)
                } else {
                    self.refresh + STALE_EXTRA
                };
                let pcg = self.pcg(eta, limit, timings);
                out.linear_iterations += pcg.iterations;
                tracing::trace!(
                    target: "fibernet::newton",
                    fresh,
                    iterations = pcg.iterations,
                    converged = pcg.converged,
                    negative_curvature = pcg.negative_curvature,
                    shift = self.shift,
                    sparsified = self.pre.is_some(),
                    limit,
                    "pcg"
                );
                if spectral
                    && (!pcg.converged || pcg.negative_curvature)
                    && self.drop_spectral(timings)
                {
                    // H has left H0's neighbourhood (or is indefinite):
                    // factors from now on.
                    tracing::debug!(target: "fibernet::newton", iterations = pcg.iterations, negative_curvature = pcg.negative_curvature, "spectral preconditioner dropped");
                    self.refactor_next = true;
                    if tries < 12 {
                        continue;
                    }
                }
                // A factor that needs many PCG iterations costs more than a
                // new one (one factorisation ~ `refresh` back-substitutions).
                if !fresh && pcg.iterations > self.refresh {
                    self.refactor_next = true;
                }
                if pcg.negative_curvature && fresh && pcg.iterations == 0 {
                    // Negative curvature along the preconditioned gradient
                    // under a fresh factor: the direction is (mostly) the
                    // unstable mode itself, a compressed 2-coordinated node
                    // buckling, say: follow it rather than damp it away.
                    if let Some(()) = self.curvature_step(u, t, &e0, timings) {
                        self.path_len = 0;
                        self.refactor_next = true;
                        self.fresh = false;
                        break;
                    }
                }
                if pcg.negative_curvature && fresh && self.shift == 0.0 && tries < 12 {
                    // H is indefinite and the pivot floor hid it (the
                    // direction would be huge along the hidden mode): factor
                    // H + shift, the smallest definite one found.
                    shift = self.propose_first();
                    self.refactor_next = true;
                    continue;
                }
                if pcg.iterations == 0 && !pcg.converged {
                    if !fresh && tries < 12 {
                        self.refactor_next = true;
                        continue;
                    }
                    // A fresh, shifted factor: its own direction descends.
                    self.direct(timings);
                }
                if !pcg.converged && fresh && self.shift > 0.0 && !pcg.negative_curvature {
                    // H is definite along the whole search but the shifted
                    // factor preconditions it poorly: the shift is too big.
                    self.shift_memory /= 30.0;
                    self.refactor_next = true;
                }
                // (While the spectral inverse serves no factor is stale, and
                // `refresh` prices nothing.)
                if !fresh && !spectral && out.iterations == 0 && t_prev > 0.0 {
                    self.starts.record(
                        pcg.converged && pcg.iterations <= self.refresh,
                        pcg.iterations,
                    );
                }
                if !pcg.converged && !fresh {
                    // The stale factor is no longer a good preconditioner:
                    // renew it now rather than step along a poor direction.
                    self.refactor_next = true;
                    self.stale_failed = true;
                    if !pcg.negative_curvature && tries < 12 {
                        continue;
                    }
                } else if self.pre.is_some()
                    && self.shift == 0.0
                    && (!pcg.converged || (fresh && pcg.iterations > self.refresh))
                {
                    // Even fresh, the sparsified factor preconditions poorly
                    // (fails, or costs more PCG iterations than a
                    // factorisation is worth — and staleness is not why, so
                    // renewing it would not help): bending matters here.
                    // Factor the exact Hessian, which can then be reused,
                    // unless that costs more still (large L: its fill grows
                    // faster than the sparsified one's).
                    let k = if pcg.converged {
                        pcg.iterations as f64
                    } else {
                        f64::INFINITY
                    };
                    self.use_exact(Some(k), timings);
                }
                let gd = dot(&self.gr, &self.d);
                if gd < 0.0 {
                    if let Some(alpha) = self.line_search(u, t, &e0, gd, timings) {
                        let f = self
                            .accepted
                            .as_ref()
                            .map_or(e0.objective(), |e| e.objective());
                        out.rel_energy_change = rel_change(f, e0.objective());
                        // A damped step from a stale factor: renew it.
                        if alpha < 1.0 && !fresh {
                            self.refactor_next = true;
                        }
                        self.fresh = false;
                        self.slide(u, t, timings);
                        break;
                    }
                }
                if !fresh && tries < 12 && self.drop_spectral(timings) {
                    self.refactor_next = true;
                    continue;
                }
                // Steepest descent as the last resort, scaled to a unit step.
                let gn = dot(&self.gr, &self.gr).sqrt().max(1e-300);
                for k in 0..self.pattern.n {
                    self.d[k] = -self.gr[k] / gn * rmax.min(1.0);
                }
                let gd = dot(&self.gr, &self.d);
                if self.line_search(u, t, &e0, gd, timings).is_some() {
                    self.path_len = 0;
                    self.refactor_next = true;
                    self.fresh = false;
                    break;
                }
                out.end = StepEnd::Failed(super::near_collapse(model, u).unwrap_or_else(|| {
                    let node = super::worst_node(&self.g);
                    format!("line search stalled at residual {rmax:.3e}, largest at node {node} (energy flat to roundoff)")
                }));
                return out;
            }
            out.iterations += 1;
        }
    }

    fn escape_saddle(&mut self, u: &mut [f64], t: f64, timings: &mut Timings) -> (bool, usize) {
        if !self.ensure_chol(timings) || self.setup_error.is_some() {
            return (false, 0);
        }
        // A saddle: H is indefinite, H0 no longer preconditions it.
        self.spectral = None;
        self.assemble(u, t, false, timings);
        // Without bending the floored Cholesky may lift the unstable pivot
        // out of sight: factor `H + s I`, s growing until definite, instead.
        let shift = if self.abs { 0.0 } else { self.propose_first() };
        let facts = self.refactor(shift, timings);
        if !self.chol.as_ref().is_some_and(|c| c.valid) {
            return (false, facts);
        }
        // Power iteration on `I - F^-1 H`: with F = L|D|L^T its eigenvalues
        // are ~2 on H's negative modes (the flipped pivots), ~1 on floored
        // zero modes and ~0 elsewhere; with F = H + s I it is inverse
        // iteration, `s / (lambda + s)`, largest on the most negative mode.
        // Either way a few products isolate the unstable direction, which
        // is then followed as a buckling mode is.
        let n = self.pattern.n;
        for (k, x) in self.pv.iter_mut().enumerate() {
            *x = super::fixed_uniform(k as u64);
        }
        let t0 = Instant::now();
        let chol = self.chol.as_mut().expect("factor");
        for _ in 0..SADDLE_POWER {
            self.pattern.matvec(&self.values, &self.pv, &mut self.hp);
            self.z.copy_from_slice(&self.hp);
            chol.solve(&mut self.z);
            let mut big: f64 = 0.0;
            for k in 0..n {
                self.pv[k] -= self.z[k];
                big = big.max(self.pv[k].abs());
            }
            if !(big > 0.0 && big.is_finite()) {
                break;
            }
            self.pv.iter_mut().for_each(|x| *x /= big);
        }
        self.pattern.matvec(&self.values, &self.pv, &mut self.hp);
        // Rayleigh quotient of the direction (largest component 1).
        let curvature = dot(&self.pv, &self.hp) / dot(&self.pv, &self.pv).max(1e-300);
        timings.solve_ms += ms(t0);
        // The curvature step picks its sign from the gradient.
        self.p.model.gradient_split(u, t, &mut self.g);
        self.p.gather(&self.g, &mut self.gr);
        tracing::debug!(
            target: "fibernet::newton",
            curvature,
            shift = self.shift,
            negative_pivots = self.negatives,
            "saddle: unstable direction"
        );
        let moved = curvature < 0.0 && {
            let e0 = self.p.model.energies_split(u, t);
            self.curvature_step(u, t, &e0, timings).is_some()
        };
        self.refactor_next = true;
        self.fresh = false;
        (moved, facts)
    }

    fn tighten(&mut self) -> bool {
        let tight = self.tol > super::SADDLE_TOL;
        self.tol = self.tol.min(super::SADDLE_TOL);
        tight
    }

    fn system(&self) -> Option<super::LinearSystem> {
        // The solve's factor, or the check's where the solve needed none.
        let chol = self.chol.as_ref().or(self.bound.as_ref().map(|b| &b.2));
        chol.map(|c| super::LinearSystem {
            dofs: self.pattern.n,
            hessian_nnz: self.pattern.nnz(),
            factor_nnz: c.factor_nnz(),
        })
    }

    fn check_minimum(
        &mut self,
        u: &[f64],
        t: f64,
        timings: &mut Timings,
    ) -> (Option<super::HessianCheck>, usize) {
        let mut count = 0;
        // First matrices H dominates, on the sparsified pattern: a plain
        // Cholesky of one succeeding proves H positive definite at a third
        // of the fill, with no exact analysis (L = 64 p = 1 kappa_tilde
        // 1e-6: ~11 ms against ~77 ms). On a complete lattice, first the
        // one without bending (stretching alone holds it); it fails near a
        // dipole strong enough that bending keeps compressed members
        // straight: on 90 complete lattices (L = 16-48, kappa_tilde 1e-4 to
        // 1, f = 0.4-2, both kinds) it saved a factorisation on 20 (where
        // the other failed) and cost one or two on 17, all at f = 2; the
        // results were identical. The one that keeps bending can fail where
        // H's margin is below its own, of the order of the bending
        // stiffness (L = 256 p = 0.8 kappa_tilde 1e-6, say; on a complete
        // lattice from kappa_tilde ~1e-3, at L = 48 already at 1e-4). Then
        // H itself decides.
        let bounds: &[Bound] = if self.complete {
            &[Bound::WithoutBending, Bound::KeepingBending]
        } else {
            &[Bound::KeepingBending]
        };
        for &kind in bounds {
            if let Some(pd) = self.bound_holds(kind, u, t, timings) {
                count += 1;
                if pd {
                    let check = super::HessianCheck {
                        positive_definite: true,
                        positive_semidefinite: true,
                    };
                    return (Some(check), count);
                }
            }
        }
        self.use_exact(None, timings);
        if self.pre.is_some() || !self.ensure_chol(timings) {
            return (None, count);
        }
        self.assemble(u, t, false, timings);
        let t0 = Instant::now();
        let chol = self.chol.as_mut().expect("factor");
        let pd = chol.factor(&self.pattern, &self.values, None) == Some(FactorKind::Exact);
        count += 1;
        let psd = pd || {
            count += 1;
            let scale = self.pattern.max_diag(&self.values).max(1e-300);
            self.shifted.clone_from(&self.values);
            self.pattern.shift_diag(&mut self.shifted, 1e-10 * scale);
            chol.factor(&self.pattern, &self.shifted, None).is_some()
        };
        timings.factor_ms += ms(t0);
        (
            Some(super::HessianCheck {
                positive_definite: pd,
                positive_semidefinite: psd,
            }),
            count,
        )
    }
}

/// The free node carrying the largest residual force.
fn worst_free_node(g: &[f64], dof: &[u32]) -> usize {
    super::worst_node_among(g, |k| dof[2 * k] != u32::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The L = 64 scene of `p` and `kappa_tilde` (seed 1, the centre
    /// dipole) solved with a feature on and with it off (`off` set during
    /// the second solve), both asserted converged: `(on, off)`.
    fn with_and_without(
        p: f64,
        kappa_tilde: f64,
        off: &'static std::thread::LocalKey<std::cell::Cell<bool>>,
    ) -> (crate::scene::SceneResult, crate::scene::SceneResult) {
        let spec = crate::spec::from_value(serde_json::json!({
            "network": {"size": 64, "p": p, "seed": 1, "kappa_tilde": kappa_tilde},
            "dipoles": [{"nodes": [2080, 2084]}]
        }))
        .unwrap();
        let run = |disabled: bool| {
            off.with(|c| c.set(disabled));
            let out = crate::scene::run(&spec, &mut crate::observer::NoObserver);
            off.with(|c| c.set(false));
            out.result
        };
        let (on, no) = (run(false), run(true));
        for r in [&on, &no] {
            assert!(
                r.solver.converged && r.solver.max_force <= 1e-10,
                "{:?}",
                r.solver.reason
            );
        }
        let (a, b) = (on.energy.elastic, no.energy.elastic);
        assert!((a - b).abs() <= 1e-9 * b.abs(), "{a} against {b}");
        (on, no)
    }

    /// On a near-rigid scene where fresh sparsified and shifted factors fail
    /// PCG at its limit, giving them up at [`FRESH_PROBE`] saves PCG
    /// iterations and ends in the same minimum.
    #[test]
    fn fresh_factors_that_cannot_converge_are_given_up() {
        let (with, without) = with_and_without(0.48, 1e-6, &NO_FRESH_PROBE);
        assert!(
            2 * with.solver.linear_iterations < without.solver.linear_iterations,
            "{} against {}",
            with.solver.linear_iterations,
            without.solver.linear_iterations
        );
    }

    /// Stale starts that fail start runs of fresh ones, 1, 2, 4, 8, 8
    /// steps long while each retry fails; one that serves ends the doubling.
    #[test]
    fn failed_stale_starts_double_the_fresh_runs() {
        // The stale tries in turn: whether each served.
        let mut s = Starts::default();
        let mut fresh_runs = Vec::new();
        let mut outcomes = [false, false, false, false, false, true, false].into_iter();
        let mut run = 0;
        for _ in 0..60 {
            if s.take_fresh() {
                run += 1;
                continue;
            }
            if run > 0 {
                fresh_runs.push(run);
                run = 0;
            }
            let Some(served) = outcomes.next() else { break };
            s.record(served, 0);
        }
        // After the fifth failure the run stays at 8; the success at the
        // sixth try resets it, so the seventh failure starts a run of 1.
        assert_eq!(fresh_runs, [1, 2, 4, 8, 8, 1]);
    }

    /// The amortised refresh weighs the rise of served stale starts since
    /// the factor, times the load steps left, against twice `refresh`; a
    /// failed start leaves the count as it was, a new factor starts it
    /// afresh.
    #[test]
    fn stale_starts_that_grow_are_refactored_for_the_steps_left() {
        let mut s = Starts::default();
        assert!(!s.amortised(10, 8), "no stale start yet");
        s.record(true, 3);
        assert!(!s.amortised(10, 8), "one start: no rise");
        s.record(true, 6);
        // A rise of 3: 3 x 6 = 18 > 16, 3 x 5 = 15 is not.
        assert!(s.amortised(6, 8));
        assert!(!s.amortised(5, 8));
        assert!(!s.amortised(6, 9), "3 x 6 = 18 is not above 2 x 9");
        // A failed start is not a served one's count.
        s.record(false, 25);
        assert!(s.amortised(6, 8));
        assert!(!s.amortised(5, 8));
        s.factored();
        assert!(!s.amortised(100, 1), "counted from the new factor");
        s.record(true, 4);
        s.record(true, 2);
        assert!(!s.amortised(100, 1), "fewer iterations: no rise");
    }

    /// On a scene whose stale starts grow by the middle of the path, the
    /// amortised refresh factors earlier (as many factorisations in all)
    /// for fewer PCG iterations, and ends in the same minimum.
    #[test]
    fn an_amortised_refresh_saves_pcg_iterations() {
        let (with, without) = with_and_without(0.67, 1e-2, &NO_AMORTISE);
        assert_eq!(with.solver.factorizations, without.solver.factorizations);
        assert!(
            with.solver.linear_iterations < without.solver.linear_iterations,
            "{} against {}",
            with.solver.linear_iterations,
            without.solver.linear_iterations
        );
    }

    /// A complete `l x l` lattice under a dipole of force `f` along a
    /// row, node 0 pinned, solved by Newton with every load step's state
    /// kept: `(model, dof, solution)`.
    fn complete_solve(
        l: usize,
        kappa: f64,
        f: f64,
    ) -> (crate::energy::Model, Vec<u32>, super::super::Solution) {
        use crate::energy::{Dipole, Model};
        use crate::lattice::{Lattice, Network};
        let lat = Lattice::new(l);
        let net = Network::from_present(lat, vec![true; 3 * l * l]);
        let c = (l / 2) * l + l / 2;
        let d = vec![Dipole::new(&lat, c, c + 4, f, 1.0)];
        let model = Model::new(&net, 1.0, kappa, d, |_| true);
        let mut problem = Problem::new(&model, |v| v != 0, l * l);
        problem.record_steps = true;
        let settings = crate::spec::SolverSpec::default().resolved();
        let sol = super::super::solve(
            &problem,
            &settings,
            10,
            &mut crate::observer::NoObserver,
            0,
            1,
        );
        let dof = problem.dof.clone();
        (model, dof, sol)
    }

    /// Whether the Hessian at `(u, t)` is positive definite (plain Cholesky).
    fn definite(model: &crate::energy::Model, dof: &[u32], u: &[f64], t: f64) -> bool {
        let n = dof.iter().filter(|&&d| d != u32::MAX).count();
        let pat = Pattern::new(model, dof, n);
        let mut h = vec![0.0; pat.nnz()];
        pat.assemble(model, u, t, &mut h);
        let mut chol = Cholesky::new(&pat).unwrap();
        chol.factor(&pat, &h, None) == Some(FactorKind::Exact)
    }

    #[test]
    fn complete_lattices_are_solved_with_one_factorisation_the_final_checks() {
        // The spectral inverse preconditions every load step; the final
        // definiteness check is the one factorisation.
        for kappa in [1e-6, 1e-2] {
            let (_, _, sol) = complete_solve(16, kappa, 0.4);
            let r = &sol.report;
            assert!(r.converged && r.max_force <= 1e-10, "{:?}", r.reason);
            assert_eq!(r.factorizations, 1, "kappa_tilde {kappa}");
            assert_eq!(r.hessian.as_ref().map(|h| h.positive_definite), Some(true));
        }
    }

    #[test]
    fn no_load_step_of_a_complete_lattice_ends_on_a_saddle() {
        // f = 1.5 buckles the symmetric path before the final load (at
        // L = 32, kappa_tilde 1e-6, from load step 9 on). Every Newton solve's Krylov
        // space is symmetric, so PCG alone never sees the antisymmetric
        // mode: without the probe, steps 9 and 10 converged onto the
        // saddle (the final check then found it, too late for step 9).
        let (model, dof, sol) = complete_solve(32, 1e-6, 1.5);
        assert!(sol.report.converged, "{:?}", sol.report.reason);
        assert!(
            sol.report.factorizations > 1,
            "the probe found no instability"
        );
        for (k, u) in sol.step_states.iter().enumerate() {
            let t = (k + 1) as f64 / 10.0;
            assert!(
                definite(&model, &dof, u, t),
                "load step {} ends on a saddle",
                k + 1
            );
        }
    }

    #[test]
    fn exact_factors_serve_stale_only_where_a_factorisation_costs_more_than_a_probe() {
        // The exact pattern (and so the cost model) does not depend on the
        // bending stiffness.
        let worth = |l: usize, p: f64| {
            let (model, dof, n) = crate::sparse::tests::reduced_seeded(l, p, 1);
            let pat = Pattern::new(&model, &dof, n);
            let chol = Cholesky::new(&pat).unwrap();
            (factor_worth(&chol, &pat), stale_worth(Some(&chol), &pat))
        };
        // Near the rigidity threshold a factorisation costs less than the
        // probe's iterations; in denser networks several times more.
        let (w, stale) = worth(64, 0.48);
        assert!(!stale, "p = 0.48: a factorisation worth {w} PCG iterations");
        for p in [0.6, 0.8, 1.0] {
            let (w, stale) = worth(64, p);
            assert!(stale, "p = {p}: a factorisation worth {w} PCG iterations");
        }
    }

    #[test]
    fn the_exact_pattern_is_taken_only_where_it_pays() {
        // About the numbers of L = 64 p = 0.67 (the exact pattern ~2x the
        // sparsified cost) and L = 128 p = 0.8 (~3.4x) at kappa_tilde 1e-6.
        let (s64, e64, h64) = ((1.6e7, 348_000), (9.5e7, 696_784), 67_060);
        assert!(exact_pays(s64, e64, h64, 7.0));
        let (s128, e128, h128) = ((3.70e8, 2_112_264), (2.3e9, 6_371_920), 332_862);
        assert!(!exact_pays(s128, e128, h128, 10.0));
        // A sparsified factor that fails PCG is given up at any price...
        assert!(exact_pays(s128, e128, h128, f64::INFINITY));
        // ...and one that needs many iterations, once they cost more.
        assert!(exact_pays(s128, e128, h128, 200.0));
        // Cost is monotone in k: there is one threshold.
        let first = (1..400)
            .map(f64::from)
            .find(|&k| exact_pays(s128, e128, h128, k))
            .unwrap();
        assert!((first as usize..400).all(|k| exact_pays(s128, e128, h128, k as f64)));
    }

    #[test]
    fn the_predictor_extrapolates_through_the_rest_state_to_degree_four() {
        // A path with u(0) = 0: components t, t^2, t^3 and t^4.
        let path = |t: f64| (1..=4).map(|k| t.powi(k)).collect::<Vec<f64>>();
        let mut history = Vec::new();
        assert!(extrapolate(&history, 4, 0.1).is_none());
        for step in 1..=4 {
            let t = 0.1 * step as f64;
            history.push((t, path(t)));
            let next = t + 0.1;
            let x = extrapolate(&history, 4, next).unwrap();
            // Points: the rest state and `step` states.
            for (k, (a, b)) in x.iter().zip(path(next)).enumerate() {
                let e = (a - b).abs();
                if k < step {
                    assert!(e < 1e-12, "step {step}: t^{} off by {e}", k + 1);
                } else {
                    assert!(e > 1e-8, "step {step}: t^{} exact at degree {step}", k + 1);
                }
            }
        }
    }

    /// Beyond degree 4 the predictor goes on while its corrections shrink:
    /// a smooth path is followed to higher degree, but converged states'
    /// errors, which a high degree amplifies, stop it.
    #[test]
    fn the_predictor_raises_its_degree_only_while_it_gains() {
        let path = |t: f64| vec![t.exp() - 1.0, (2.0 * t).sin()];
        let fixed = |history: &[(f64, Vec<f64>)], k: usize, t: f64| {
            let pts: Vec<&(f64, Vec<f64>)> = history[history.len() - k - 1..].iter().collect();
            lagrange(&pts, 2, t)
        };
        let error = |x: &[f64], t: f64| max_change(x, &path(t));
        for noise in [0.0, 1e-6] {
            let mut history = Vec::new();
            for step in 1..=9 {
                let t = 0.1 * step as f64;
                // States off the path by +-noise, alternating: the worst
                // case for an extrapolation's weights.
                let sign = if step % 2 == 0 { 1.0 } else { -1.0 };
                history.push((t, path(t).iter().map(|v| v + sign * noise).collect()));
            }
            let next = 1.0;
            let adaptive = error(&extrapolate(&history, 2, next).unwrap(), next);
            let four = error(&fixed(&history, 4, next), next);
            let top = error(&fixed(&history, 8, next), next);
            if noise == 0.0 {
                // Exact states: the higher degree is better, and taken.
                assert!(
                    adaptive < 0.05 * four,
                    "{adaptive} against degree 4's {four}"
                );
            } else {
                // Degree 8 multiplies the noise by up to 511; the predictor
                // stops before that.
                assert!(top > 100.0 * noise, "degree 8 off by {top}");
                assert!(adaptive < 0.2 * top, "{adaptive} against degree 8's {top}");
                assert!(
                    adaptive < 1.5 * four,
                    "{adaptive} against degree 4's {four}"
                );
            }
        }
    }

    #[test]
    fn extension_doubles_while_the_objective_falls() {
        let parabola = |a: f64| Some(((a - 5.0) * (a - 5.0), a));
        // 16 at 1, then 9 at 2, 1 at 4, 9 at 8: stops at 4 with its payload.
        assert_eq!(
            extend_while_falling((1.0, 16.0), f64::INFINITY, parabola),
            (4.0, Some(4.0))
        );
        // The cap on the length.
        assert_eq!(
            extend_while_falling((1.0, 16.0), 3.0, parabola),
            (2.0, Some(2.0))
        );
        // Rising at once: the start stands.
        assert_eq!(
            extend_while_falling((1.0, 0.0), f64::INFINITY, parabola),
            (1.0, None)
        );
        // An inadmissible length (collapse, NaN) ends the search before it.
        let fenced = |a: f64| (a < 4.0).then_some((-a, ()));
        assert_eq!(
            extend_while_falling((1.0, -1.0), f64::INFINITY, fenced).0,
            2.0
        );
        // At most 8 doublings, however far it keeps falling.
        let falling = |a: f64| Some((-a, ()));
        assert_eq!(
            extend_while_falling((1.0, -1.0), f64::INFINITY, falling).0,
            256.0
        );
    }

    #[test]
    fn slide_continues_smooth_paths_and_leaves_turns_and_tails() {
        fn as3(x: &[Vec<f64>; 3]) -> [&[f64]; 3] {
            [&x[0], &x[1], &x[2]]
        }
        let mut out = vec![0.0; 3];
        // Unequal steps along a line are continued exactly.
        let line = |s: f64| vec![1.0 + 0.6 * s, -2.0 + 0.8 * s, 0.5];
        let x = [line(0.0), line(1.0), line(2.5)];
        let h = slide_chords(as3(&x)).expect("a straight path");
        assert!((h.0 - 1.0).abs() < 1e-14 && (h.1 - 1.5).abs() < 1e-14);
        for m in [1.0, 4.0] {
            path_ahead(as3(&x), h, m, &mut out);
            let want = line(2.5 + 1.5 * m);
            assert!(out.iter().zip(&want).all(|(a, b)| (a - b).abs() < 1e-12));
        }
        // An arc (radius 20, unit steps: chords at cosine 0.9988) is
        // followed to third order, error ~ tau (tau - 1) (tau - 2) / (6 R^2)
        // = 0.05 at tau = 6; continuing the last chord straight leaves it at
        // second (~0.5).
        let arc = |s: f64| {
            vec![
                20.0 * (s / 20.0).sin(),
                20.0 * (1.0 - (s / 20.0).cos()),
                0.0,
            ]
        };
        let x = [arc(0.0), arc(1.0), arc(2.0)];
        let h = slide_chords(as3(&x)).expect("a gently curved path");
        path_ahead(as3(&x), h, 4.0, &mut out);
        let want = arc(6.0);
        let err = |y: &[f64]| {
            y.iter()
                .zip(&want)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt()
        };
        let straight: Vec<f64> = (0..3)
            .map(|i| x[2][i] + 4.0 * (x[2][i] - x[1][i]))
            .collect();
        assert!(
            err(&out) < 0.06 && err(&out) < 0.2 * err(&straight),
            "{} vs {}",
            err(&out),
            err(&straight)
        );
        // Turning (a zigzag across a valley), shrinking (Newton's converging
        // tail), reversing or standing still: no slide.
        let at = |pts: [[f64; 3]; 3]| pts.map(|p| p.to_vec());
        for pts in [
            [[0.0, 0.0, 0.0], [1.0, 0.2, 0.0], [2.0, 0.0, 0.0]],
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.4, 0.0, 0.0]],
            [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
            [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]],
        ] {
            assert_eq!(slide_chords(as3(&at(pts))), None, "{pts:?}");
        }
    }

    /// Stale solves recorded on L = 64 p = 0.6 kappa_tilde = 1e-6 (limit 8,
    /// probe 3): relative residual at the probe and the target.
    #[test]
    fn stale_probe_gives_up_only_solves_too_slow_to_finish() {
        // Converged at iteration 8: 0.015 after 3 reaches 4.1e-5 by ~7.
        assert!(!pcg_hopeless(1.5e-2, 4.1e-5, 3, 8));
        // Failed at 8 with 0.039: 0.16 after 3 would need ~15.
        assert!(pcg_hopeless(1.6e-1, 1.1e-4, 3, 8));
        // Not halved: given up whatever the target.
        assert!(pcg_hopeless(0.6, 0.55, 3, 8));
        // Already below the target (PCG stops before asking).
        assert!(!pcg_hopeless(1e-6, 1e-5, 3, 8));
        // The slack: a projection of 9-12 iterations is still run out.
        let q: f64 = 0.1;
        let needs = |target: f64| 3.0 * target.ln() / q.ln();
        assert!(needs(1e-4) <= STALE_SLACK * 8.0 && !pcg_hopeless(q, 1e-4, 3, 8));
        assert!(needs(1e-5) > STALE_SLACK * 8.0 && pcg_hopeless(q, 1e-5, 3, 8));
    }

    #[test]
    fn patches_centre_on_the_worst_free_node_not_a_pinned_one() {
        // Node 1 is pinned (its dofs fixed): its force, the sum of the free
        // ones', is the largest but no patch can lower it.
        let g = [0.1, 0.0, 3.0, -4.0, 0.0, 0.5, -0.2, 0.2];
        let dof = [0, 1, u32::MAX, u32::MAX, 2, 3, 4, 5];
        assert_eq!(super::super::worst_node(&g), 1);
        assert_eq!(worst_free_node(&g, &dof), 2);
    }
}
