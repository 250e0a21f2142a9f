//! From a validated spec to a result: build the network once, set up each
//! solve on the part of the network that carries load, solve, analyse.
//! Only the observables the spec's `analysis` asks for are computed (the
//! strain clusters always are: they are part of every result).

use serde::Serialize;

use crate::analysis::clusters::{ClusterReport, ClusterSets as Sets, StepClusters};
use crate::analysis::decay::DecayReport;
use crate::analysis::histogram::HistogramReport;
use crate::analysis::interaction::{InteractionReport, InteractionSets, SolveState};
use crate::analysis::{self, Fields, StepField};
use crate::energy::{Dipole, Model};
use crate::hinge;
use crate::lattice::{BuildInfo, Network, RNG_NAME};
use crate::observer::Observer;
use crate::solver::{self, EnergyReport, Problem, Solution, SolveReport};
use crate::spec::{DipoleKind, SceneSpec};

/// Provenance recorded with every result: same spec + same build => same numbers.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Provenance {
    pub version: &'static str,
    /// The commit the binary was built from, if known ([`crate::COMMIT`]).
    pub commit: Option<&'static str>,
    /// What fixes the numbers exactly, git or not ([`crate::build_key`]):
    /// the sources' hash, compiler, target, profile and CPU features.
    pub build: String,
    /// SHA-256 of the canonical spec.
    pub spec_hash: String,
    pub rng: &'static str,
    pub seed: u64,
}

/// Network statistics (compare `mean_coordination` with `6 p`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct NetworkStats {
    pub size: usize,
    pub nodes: usize,
    pub lattice_bonds: usize,
    pub bonds: usize,
    pub triplets: usize,
    pub mean_coordination: f64,
    pub expected_coordination: f64,
    pub protected_bonds: usize,
    pub diluted_bonds: usize,
    pub pruned_bonds: usize,
    pub components: usize,
    pub isolated_nodes: usize,
    /// Nodes of the components that carry a dipole.
    pub loaded_nodes: usize,
    /// Of those, nodes hinged off the load path (a part joined at a single
    /// node, no fibre straight through it): at rest at every equilibrium,
    /// not solved, moved rigidly with their hinge.
    pub hinged_nodes: usize,
    /// Of those, nodes of linkages on the load path (two or more nodes in a
    /// row with two bonds each and no fibre straight through them): a
    /// mechanism that carries no force, not solved, placed with its bars at
    /// rest length between its anchors. 0 where the scene was solved again
    /// with them, one having been drawn taut (`solver.discarded`).
    pub linkage_nodes: usize,
}

/// A dipole as solved.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DipoleReport {
    pub nodes: [usize; 2],
    pub force: f64,
    pub kind: DipoleKind,
    /// `|l0|`, reference separation (units r0).
    pub rest_length: f64,
    /// `|l|` at full load.
    pub length: f64,
}

/// The result document (CONTRACT.md names).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SceneResult {
    pub fibernet: Provenance,
    pub spec: SceneSpec,
    pub network: NetworkStats,
    pub dipoles: Vec<DipoleReport>,
    pub energy: EnergyReport,
    /// Energies to O(f^3) (linear method with `solver.order: 3`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub energy_corrected: Option<EnergyReport>,
    pub solver: SolveReport,
    /// Strain clusters of the final state (of the solve with all dipoles).
    pub clusters: ClusterReport,
    /// Present when `analysis.decay` was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decay: Option<DecayReport>,
    /// Present when `analysis.histogram` was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub histogram: Option<HistogramReport>,
    /// Present when `interaction` was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub interaction: Option<InteractionReport>,
    /// Strain field and displacements, when `analysis.fields` was asked for.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fields: Option<Fields>,
}

pub use crate::analysis::clusters::ClusterSets;
/// Per-bond strain of the final state (defined with the analyses).
pub use crate::analysis::StrainField;

/// Everything a scene produced: the result document plus the fields that
/// are served separately (too large to sit in every result).
pub struct Outcome {
    pub result: SceneResult,
    pub strains: StrainField,
    /// Final displacement, 2 per node.
    pub displacement: Vec<f64>,
    /// Tensile and compressive node sets of the final state.
    pub clusters: ClusterSets,
    /// Node classes (common, gained, shielded) of an interaction scene.
    pub interaction_sets: Option<InteractionSets>,
}

/// Serialises a result the one way both the CLI and the service use, so
/// their documents are byte-for-byte the same.
pub fn to_json(result: &SceneResult) -> String {
    serde_json::to_string_pretty(result).expect("result serialises")
}

/// The network of a spec and its resolved dipole node pairs.
pub fn build_network(spec: &SceneSpec) -> (Network, BuildInfo, Vec<[usize; 2]>) {
    let pairs =
        crate::placement::resolve_all(spec.network.size, &spec.dipoles).expect("validated spec");
    let (net, info) = Network::build(&spec.network, &pairs);
    (net, info, pairs)
}

/// One solve of some of the scene's dipoles on the shared network.
pub struct SubSolve {
    pub solution: Solution,
    pub loaded_nodes: usize,
    pub hinged_nodes: usize,
    pub linkage_nodes: usize,
    /// Third-order energies at full load (linear method, `solver.order: 3`).
    pub corrected: Option<crate::energy::Energies>,
}

/// What one solve is posed on: the model of the loaded part of `net`
/// and which of its nodes move.
struct Setup {
    model: Model,
    /// Component of each node, and which components carry a dipole.
    label: Vec<u32>,
    ncomp: usize,
    loaded: Vec<bool>,
    /// A dipole whose nodes lie in different components.
    split: Option<usize>,
    path: Option<hinge::LoadPath>,
    /// Linkages on the load path, left out of the solve (see `hinge`).
    linkages: Vec<hinge::Linkage>,
    /// Solved, unpinned nodes.
    free: Vec<bool>,
    loaded_nodes: usize,
}

impl Setup {
    /// With `linkages`, the load path's linkages are left out of the solve.
    fn new(
        spec: &SceneSpec,
        net: &Network,
        pairs: &[[usize; 2]],
        which: &[usize],
        linkages: bool,
    ) -> Setup {
        let lat = net.lattice;
        let mu = spec.network.mu;
        let kappa = spec.network.kappa_tilde * mu; // r0 = 1
        let dipoles: Vec<Dipole> = which
            .iter()
            .map(|&k| {
                let d = &spec.dipoles[k];
                Dipole::new(&lat, pairs[k][0], pairs[k][1], d.force, d.kind.sign())
            })
            .collect();
        // Only components that carry a dipole take part; the rest stay at rest.
        let (label, ncomp) = net.components();
        let mut loaded = vec![false; ncomp];
        for d in &dipoles {
            loaded[label[d.m] as usize] = true;
            loaded[label[d.n] as usize] = true;
        }
        let split = dipoles.iter().position(|d| label[d.m] != label[d.n]);
        let mut model = Model::new(net, mu, kappa, dipoles, |node| loaded[label[node] as usize]);
        // Parts hinged off the load path are at rest at every equilibrium: not
        // solved, moved with their hinge afterwards (see `hinge`).
        let path = (split.is_none() && !model.dipoles.is_empty()).then(|| hinge::load_path(&model));
        if let Some(path) = &path {
            let on = |v: usize| path.kept[v];
            model.bonds.retain(|b| on(b.i) && on(b.j));
            model.triplets.retain(|t| on(t.i) && on(t.j) && on(t.k));
        }
        // Linkages carry no force at any equilibrium: placed afterwards.
        // Not without bending: there the hard case L = 32 p = 0.67 ran into
        // the iteration limit in its first load step without its six
        // linkage nodes (450 iterations with them; not understood).
        let linkages = match &path {
            Some(p) if linkages && kappa > 0.0 => hinge::linkages(&model, &p.kept),
            _ => Vec::new(),
        };
        let mut cut = vec![false; lat.nodes()];
        for k in &linkages {
            for &v in k.nodes() {
                cut[v as usize] = true;
            }
        }
        if !linkages.is_empty() {
            model.bonds.retain(|b| !cut[b.i] && !cut[b.j]);
        }
        // The load path lies within the loaded components.
        let keep = |node: usize| {
            !cut[node]
                && match &path {
                    Some(p) => p.kept[node],
                    None => loaded[label[node] as usize],
                }
        };
        // Pin the lowest solved node of each loaded component: periodic
        // translation is a zero mode of every component.
        let mut pinned = vec![false; ncomp];
        let mut is_pinned = vec![false; lat.nodes()];
        let mut loaded_nodes = 0;
        for node in 0..lat.nodes() {
            let c = label[node] as usize;
            if loaded[c] {
                loaded_nodes += 1;
                if !pinned[c] && keep(node) {
                    pinned[c] = true;
                    is_pinned[node] = true;
                }
            }
        }
        let free = (0..lat.nodes()).map(|n| keep(n) && !is_pinned[n]).collect();
        Setup {
            model,
            label,
            ncomp,
            loaded,
            split,
            path,
            linkages,
            free,
            loaded_nodes,
        }
    }

    fn problem(&self) -> Problem<'_> {
        Problem::new(&self.model, |n| self.free[n], self.loaded_nodes)
    }
}

/// Wall time (ms, best of three) of one numeric Cholesky factorisation of
/// the exact reduced Hessian of the scene with all its dipoles at the
/// displacement `u` and full load: the floor of a direct method, against
/// which the bench sets each Newton solve (whatever Newton factors itself).
/// None when nothing is solved.
pub fn exact_factor_ms(spec: &SceneSpec, u: &[f64]) -> Option<f64> {
    let (net, _, pairs) = build_network(spec);
    let all: Vec<usize> = (0..spec.dipoles.len()).collect();
    let setup = Setup::new(spec, &net, &pairs, &all, true);
    let problem = setup.problem();
    if problem.n_free == 0 || u.len() != 2 * setup.model.nodes {
        return None;
    }
    let pattern = crate::sparse::Pattern::new(&setup.model, &problem.dof, problem.n_free);
    let mut values = vec![0.0; pattern.nnz()];
    pattern.assemble(&setup.model, u, 1.0, &mut values);
    let mut chol = crate::sparse::Cholesky::new(&pattern).ok()?;
    let eps = 1e-12 * pattern.max_diag(&values).max(1e-300);
    (0..3)
        .map(|_| {
            let t0 = std::time::Instant::now();
            // L|D|L^T always completes: a saddle's factor costs the same.
            chol.factor_abs(&pattern, &values, eps);
            t0.elapsed().as_secs_f64() * 1e3
        })
        .reduce(f64::min)
}

/// Solves `net` loaded by the dipoles `which` (indices into `spec.dipoles`).
pub fn solve_dipoles(
    spec: &SceneSpec,
    net: &Network,
    pairs: &[[usize; 2]],
    which: &[usize],
    obs: &mut dyn Observer,
    solve_index: usize,
    solves: usize,
) -> SubSolve {
    solve_posed(spec, net, pairs, which, obs, solve_index, solves, true)
}

/// [`solve_dipoles`], the load path's linkages left out if `linkages`.
/// Where one cannot be placed at rest length afterwards (its anchors drew it
/// taut, so it would carry force), the scene is solved again with them.
#[allow(clippy::too_many_arguments)]
fn solve_posed(
    spec: &SceneSpec,
    net: &Network,
    pairs: &[[usize; 2]],
    which: &[usize],
    obs: &mut dyn Observer,
    solve_index: usize,
    solves: usize,
    linkages: bool,
) -> SubSolve {
    let lat = net.lattice;
    let setup = Setup::new(spec, net, pairs, which, linkages);
    let (label, ncomp, loaded, split, path) = (
        &setup.label,
        setup.ncomp,
        &setup.loaded,
        setup.split,
        &setup.path,
    );
    let loaded_nodes = setup.loaded_nodes;
    let mut problem = setup.problem();
    // Per-step observables come from the solve with all dipoles.
    problem.record_steps = spec.analysis.per_step && which.len() == spec.dipoles.len();
    // The solve made again with the linkages (below) is the second attempt.
    problem.attempt = usize::from(!linkages);
    let settings = spec.solver.resolved();
    let mut solution = if let Some(k) = split {
        // Each part would feel a net force: no equilibrium exists.
        let mut s = solver::solve(&problem, &settings, 0, obs, solve_index, solves);
        s.report.converged = false;
        s.report.reason = Some(format!(
            "dipole {k}'s nodes lie in different connected components: the network cannot resist the load"
        ));
        s
    } else {
        solver::solve(
            &problem,
            &settings,
            spec.loading.steps,
            obs,
            solve_index,
            solves,
        )
    };
    // Report displacements with zero mean per loaded component (the pin is
    // an arbitrary choice; the mean-free field is canonical).
    let mean_free = |u: &mut [f64]| {
        let mut sum = vec![[0.0f64; 3]; ncomp];
        for node in 0..lat.nodes() {
            let c = label[node] as usize;
            if loaded[c] {
                sum[c][0] += u[2 * node];
                sum[c][1] += u[2 * node + 1];
                sum[c][2] += 1.0;
            }
        }
        for node in 0..lat.nodes() {
            let c = label[node] as usize;
            if loaded[c] {
                u[2 * node] -= sum[c][0] / sum[c][2];
                u[2 * node + 1] -= sum[c][1] / sum[c][2];
            }
        }
    };
    if !setup.linkages.is_empty() {
        let stopped = solution
            .report
            .reason
            .as_deref()
            .is_some_and(|r| r.contains("stopped by request"));
        let linear = settings.method == crate::spec::Method::Linear;
        let placed = |u: &mut [f64]| setup.linkages.iter().all(|k| k.place(u, linear));
        let ok = placed(&mut solution.u) && solution.step_states.iter_mut().all(|u| placed(u));
        // A failure with every linkage slack is the network's own: they
        // carried no force on the way there either.
        if !stopped && !ok {
            tracing::debug!(
                target: "fibernet::solver",
                converged = solution.report.converged,
                placed = ok,
                "solving again with the load path's linkages"
            );
            let r = &solution.report;
            let discarded = crate::solver::Discarded {
                converged: r.converged,
                iterations: r.iterations,
                factorizations: r.factorizations,
                wall_ms: r.wall_ms,
            };
            let mut again = solve_posed(spec, net, pairs, which, obs, solve_index, solves, false);
            again.solution.report.discarded = Some(discarded);
            return again;
        }
    }
    // Linear order 3: energies to O(f^3) from the same linear state (not
    // for a solve discarded above; linkage bars, elongated at second order
    // only, add O(f^4)).
    let corrected = (settings.order == Some(3) && solution.report.converged)
        .then(|| {
            crate::analysis::interaction::third_order::correct_linear(&problem, &solution.u)
                .map(|c| c.corrected)
        })
        .flatten();
    let follow = |u: &mut [f64]| {
        if let Some(path) = &path {
            for (v, &h) in path.follows.iter().enumerate() {
                if h != u32::MAX {
                    u[2 * v] = u[2 * h as usize];
                    u[2 * v + 1] = u[2 * h as usize + 1];
                }
            }
        }
    };
    follow(&mut solution.u);
    mean_free(&mut solution.u);
    for u in &mut solution.step_states {
        follow(u);
        mean_free(u);
    }
    SubSolve {
        solution,
        loaded_nodes,
        hinged_nodes: path.as_ref().map_or(0, |p| p.hinged),
        linkage_nodes: setup.linkages.iter().map(|k| k.nodes().len()).sum(),
        corrected,
    }
}

/// Strain of every present bond at displacement `u` (stretch energies with
/// `mu = 1`; the scene uses [`analysis::strains`] with its own `mu`).
pub fn strains(net: &Network, u: &[f64]) -> StrainField {
    analysis::strains(net, 1.0, u)
}

/// Where a scene's sub-solves come from: [`solve_dipoles`] itself
/// ([`Direct`]), or a cache that reuses identical (or, on a full lattice,
/// translated) solves: a study's, or [`run`]'s for an interaction scene's
/// lone solves (`LoneCache`). Must return what `solve_dipoles` would (a
/// translated solve: to its roundoff).
pub trait SubSolver {
    fn solve(
        &mut self,
        spec: &SceneSpec,
        net: &Network,
        pairs: &[[usize; 2]],
        which: &[usize],
        obs: &mut dyn Observer,
        solve_index: usize,
        solves: usize,
    ) -> SubSolve;
}

/// Every sub-solve is solved (what [`run`] uses for a scene without
/// `interaction`).
pub struct Direct;

impl SubSolver for Direct {
    fn solve(
        &mut self,
        spec: &SceneSpec,
        net: &Network,
        pairs: &[[usize; 2]],
        which: &[usize],
        obs: &mut dyn Observer,
        solve_index: usize,
        solves: usize,
    ) -> SubSolve {
        solve_dipoles(spec, net, pairs, which, obs, solve_index, solves)
    }
}

/// An interaction scene's sub-solves in [`run`]: the lone ones through a
/// [`crate::study::SolveCache`], so that on a full lattice "dipole 2 alone",
/// usually "dipole 1 alone" translated, is not solved again (the same
/// energies, the field shifted); the solve of all dipoles directly, as by
/// [`Direct`] (nothing in one scene asks for it again, so the cache would
/// only copy its field and load steps).
struct LoneCache(crate::study::SolveCache);

impl SubSolver for LoneCache {
    fn solve(
        &mut self,
        spec: &SceneSpec,
        net: &Network,
        pairs: &[[usize; 2]],
        which: &[usize],
        obs: &mut dyn Observer,
        solve_index: usize,
        solves: usize,
    ) -> SubSolve {
        if which.len() == spec.dipoles.len() {
            solve_dipoles(spec, net, pairs, which, obs, solve_index, solves)
        } else {
            self.0
                .solve(spec, net, pairs, which, obs, solve_index, solves)
        }
    }
}

/// Sub-solves made before [`run_with`] asks for them: the solve of all
/// dipoles and each lone one, in the order asked.
struct Made {
    all: Option<SubSolve>,
    lone: [Option<SubSolve>; 2],
}

impl SubSolver for Made {
    fn solve(
        &mut self,
        spec: &SceneSpec,
        net: &Network,
        pairs: &[[usize; 2]],
        which: &[usize],
        obs: &mut dyn Observer,
        solve_index: usize,
        solves: usize,
    ) -> SubSolve {
        let made = match which {
            w if w.len() == spec.dipoles.len() => self.all.take(),
            &[k] if k < 2 => self.lone[k].take(),
            _ => None,
        };
        made.unwrap_or_else(|| solve_dipoles(spec, net, pairs, which, obs, solve_index, solves))
    }
}

/// One observer for two solves at once.
struct Shared<'a, 'o>(&'a std::sync::Mutex<&'o mut (dyn Observer + Send)>);

impl Observer for Shared<'_, '_> {
    fn progress(&mut self, p: &crate::observer::Progress) -> crate::observer::Flow {
        self.0.lock().unwrap_or_else(|e| e.into_inner()).progress(p)
    }
}

/// Peak memory of solving `spec`, over-estimated: 16 MB and 8 KB a node
/// (the bench's scaling runs peak at 5.2-6.7 KB a node from L = 128 up:
/// L = 256 p = 0.8 439 MB; L = 512 p = 0.67 at kappa_tilde 1e-6, 1.37 GB),
/// twice with `interaction`, whose lone solves may run beside the pair.
pub fn memory_estimate(spec: &SceneSpec) -> u64 {
    let nodes = (spec.network.size * spec.network.size) as u64;
    let one = (16 << 20) + 8192 * nodes;
    if spec.interaction {
        2 * one
    } else {
        one
    }
}

/// Runs a validated scene. An interaction scene's lone solves go through
/// `LoneCache`, on a thread of their own beside the solve of both dipoles
/// where a core is free ([`crate::pair::busy`]; each solve then on one
/// thread): the same numbers, as each solve is the same alone.
pub fn run(spec: &SceneSpec, obs: &mut (dyn Observer + Send)) -> Outcome {
    if !spec.interaction {
        return run_with(spec, obs, &mut Direct);
    }
    run_interaction(spec, obs).0
}

/// [`run`] of an interaction scene; also whether the lone solves ran on a
/// thread of their own.
fn run_interaction(spec: &SceneSpec, obs: &mut (dyn Observer + Send)) -> (Outcome, bool) {
    // Not while other work fills the cores (the service counts this job in
    // it too; a job on another worker, a sweep's threads): then the three
    // solves in turn.
    let busy = !crate::pair::enabled() || crate::pair::busy() >= crate::pair::cores();
    let built = build_network(spec);
    if built.2.len() != 2 || busy {
        let out = run_built(
            spec,
            built,
            obs,
            &mut LoneCache(crate::study::SolveCache::new()),
        );
        return (out, false);
    }
    let (net, pairs) = (&built.0, &built.2);
    let shared = std::sync::Mutex::new(obs);
    // Dipole 2 alone is dipole 1 alone (translated, on a full lattice): then
    // it is served from that solve, after it, as in turn. Else it is solved
    // by whichever thread is free first (the same solve either way).
    let follows = crate::study::cache::same_solve(spec, net, pairs, &[0], &[1]);
    let second = std::sync::Mutex::new(None);
    let taken = std::sync::atomic::AtomicBool::new(false);
    // Dipole 2 alone by the first thread free (a solve of its own: no cache
    // could serve it).
    let take_second = || {
        if !taken.swap(true, std::sync::atomic::Ordering::SeqCst) {
            let sub = solve_dipoles(spec, net, pairs, &[1], &mut Shared(&shared), 2, 3);
            *second.lock().unwrap_or_else(|e| e.into_inner()) = Some(sub);
        }
    };
    let (mut all, mut first) = (None, None);
    // A thread of its own, not `pair`'s helper: that one serves solves'
    // short halves, and would be taken for seconds.
    std::thread::scope(|s| {
        let lone = s.spawn(|| {
            let _busy = crate::pair::Busy::enter();
            if !follows {
                let first = solve_dipoles(spec, net, pairs, &[0], &mut Shared(&shared), 1, 3);
                take_second();
                return first;
            }
            let mut cache = LoneCache(crate::study::SolveCache::new());
            let first = cache.solve(spec, net, pairs, &[0], &mut Shared(&shared), 1, 3);
            let sub = cache.solve(spec, net, pairs, &[1], &mut Shared(&shared), 2, 3);
            *second.lock().unwrap_or_else(|e| e.into_inner()) = Some(sub);
            first
        });
        all = Some(solve_dipoles(
            spec,
            net,
            pairs,
            &[0, 1],
            &mut Shared(&shared),
            0,
            3,
        ));
        if !follows {
            take_second();
        }
        first = Some(match lone.join() {
            Ok(sub) => sub,
            Err(panic) => std::panic::resume_unwind(panic),
        });
    });
    let mut made = Made {
        all,
        lone: [
            first,
            second.into_inner().unwrap_or_else(|e| e.into_inner()),
        ],
    };
    let obs = shared.into_inner().unwrap_or_else(|e| e.into_inner());
    (run_built(spec, built, obs, &mut made), true)
}

/// Runs a validated scene, taking its sub-solves from `solver`.
pub fn run_with(spec: &SceneSpec, obs: &mut dyn Observer, solver: &mut dyn SubSolver) -> Outcome {
    run_built(spec, build_network(spec), obs, solver)
}

/// [`run_with`] on the scene's network as built ([`build_network`]).
pub(crate) fn run_built(
    spec: &SceneSpec,
    (net, info, pairs): (Network, BuildInfo, Vec<[usize; 2]>),
    obs: &mut dyn Observer,
    solver: &mut dyn SubSolver,
) -> Outcome {
    let all: Vec<usize> = (0..spec.dipoles.len()).collect();
    let solves = if spec.interaction { 3 } else { 1 };
    let main = solver.solve(spec, &net, &pairs, &all, obs, 0, solves);
    let deg = net.degrees();
    let (_, ncomp) = net.components();
    let lengths = main.solution_lengths(&net, &pairs);
    let mu = spec.network.mu;
    let centre = analysis::dipole_centre(&net.lattice, &pairs);
    let result_without_analyses = |clusters| SceneResult {
        fibernet: Provenance {
            version: crate::VERSION,
            commit: crate::COMMIT,
            build: crate::build_key(),
            spec_hash: spec.hash(),
            rng: RNG_NAME,
            seed: spec.network.seed,
        },
        spec: spec.clone(),
        network: NetworkStats {
            size: net.lattice.l,
            nodes: net.lattice.nodes(),
            lattice_bonds: net.lattice.lattice_bonds(),
            bonds: net.bonds.len(),
            triplets: net.triplets.len(),
            mean_coordination: 2.0 * net.bonds.len() as f64 / net.lattice.nodes() as f64,
            expected_coordination: 6.0 * spec.network.p,
            protected_bonds: info.protected_bonds,
            diluted_bonds: info.diluted_bonds,
            pruned_bonds: info.pruned_bonds,
            components: ncomp - deg.iter().filter(|&&d| d == 0).count(),
            isolated_nodes: deg.iter().filter(|&&d| d == 0).count(),
            loaded_nodes: main.loaded_nodes,
            hinged_nodes: main.hinged_nodes,
            linkage_nodes: main.linkage_nodes,
        },
        dipoles: spec
            .dipoles
            .iter()
            .zip(&pairs)
            .zip(&lengths)
            .map(|((d, p), (l0, l))| DipoleReport {
                nodes: *p,
                force: d.force,
                kind: d.kind,
                rest_length: *l0,
                length: *l,
            })
            .collect(),
        energy: main.solution.energies.into(),
        energy_corrected: main.corrected.map(Into::into),
        solver: main.solution.report.clone(),
        clusters,
        decay: None,
        histogram: None,
        interaction: None,
        fields: None,
    };
    let strains = analysis::strains(&net, mu, &main.solution.u);
    let th = spec.analysis.strain_threshold;
    let (clusters, sets) = analysis::clusters::analyse(&net, &strains, th, centre, &pairs);
    let mut result = result_without_analyses(clusters);
    if let Some(d) = &spec.analysis.decay {
        result.decay = Some(analysis::decay::decay(&net.lattice, &strains, centre, d));
    }
    if let Some(h) = &spec.analysis.histogram {
        result.histogram = Some(analysis::histogram::histograms(
            &net.lattice,
            &strains,
            th,
            centre,
            h,
        ));
    }
    let mut interaction_sets = None;
    if spec.interaction && pairs.len() == 2 {
        let both = SolveState {
            elastic: main.solution.energies.elastic(),
            elastic_corrected: main.corrected.map(|e| e.elastic()),
            sets: sets.clone(),
            lengths: [lengths[0].1, lengths[1].1],
            converged: main.solution.report.converged,
        };
        let mut alone = |k: usize, obs: &mut dyn Observer| {
            let sub = solver.solve(spec, &net, &pairs, &[k], obs, k + 1, solves);
            let field = analysis::strains(&net, mu, &sub.solution.u);
            let l = sub.solution_lengths(&net, &pairs);
            SolveState {
                elastic: sub.solution.energies.elastic(),
                elastic_corrected: sub.corrected.map(|e| e.elastic()),
                sets: Sets {
                    tensile: analysis::clusters::cluster_nodes(
                        &net,
                        &field,
                        th,
                        analysis::clusters::Kind::Tensile,
                    ),
                    compressive: analysis::clusters::cluster_nodes(
                        &net,
                        &field,
                        th,
                        analysis::clusters::Kind::Compressive,
                    ),
                },
                lengths: [l[0].1, l[1].1],
                converged: sub.solution.report.converged,
            }
        };
        let first = alone(0, obs);
        let second = alone(1, obs);
        let lat = &net.lattice;
        let separation = lat.wrap([
            analysis::dipole_midpoint(lat, pairs[1])[0]
                - analysis::dipole_midpoint(lat, pairs[0])[0],
            analysis::dipole_midpoint(lat, pairs[1])[1]
                - analysis::dipole_midpoint(lat, pairs[0])[1],
        ]);
        let (report, classes) =
            analysis::interaction::interaction(&both, &first, &second, lat.nodes(), separation);
        result.interaction = Some(report);
        interaction_sets = Some(classes);
    }
    let steps = &main.solution.report.steps;
    let mut step_fields = Vec::new();
    for (log, u) in steps.iter().zip(&main.solution.step_states) {
        let field = analysis::strains(&net, mu, u);
        let (c, _) = analysis::clusters::analyse(&net, &field, th, centre, &pairs);
        result.clusters.steps.push(StepClusters {
            step: log.step,
            load: log.load,
            force: spec.dipoles.iter().map(|d| log.load * d.force).collect(),
            tensile: c.tensile,
            compressive: c.compressive,
        });
        if spec.analysis.fields {
            step_fields.push(StepField {
                step: log.step,
                load: log.load,
                eps: field.eps,
                displacement: analysis::node_pairs(u),
            });
        }
    }
    if spec.analysis.fields {
        result.fields = Some(Fields {
            strains: strains.clone(),
            displacement: analysis::node_pairs(&main.solution.u),
            steps: step_fields,
        });
    }
    Outcome {
        result,
        strains,
        displacement: main.solution.u,
        clusters: sets,
        interaction_sets,
    }
}

impl SubSolve {
    /// `(|l0|, |l|)` of each dipole pair at this solve's final state.
    fn solution_lengths(&self, net: &Network, pairs: &[[usize; 2]]) -> Vec<(f64, f64)> {
        let u = &self.solution.u;
        pairs
            .iter()
            .map(|&[m, n]| {
                let l0 = net.lattice.min_image(m, n);
                let l = [
                    l0[0] + u[2 * n] - u[2 * m],
                    l0[1] + u[2 * n + 1] - u[2 * m + 1],
                ];
                (l0[0].hypot(l0[1]), l[0].hypot(l[1]))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An interaction scene whose lone solves ran on the other thread, beside
    /// the solve of both dipoles, gives the very result of the three solves
    /// in turn: on a full lattice (dipole 2 alone is dipole 1 alone
    /// translated) and on a diluted one (three solves).
    #[test]
    fn lone_solves_beside_the_pair_give_the_result_in_turn() {
        for p in [1.0, 0.85] {
            let spec = crate::spec::parse(
                &serde_json::json!({
                    "network": { "size": 16, "p": p, "kappa_tilde": 1e-4 },
                    "dipoles": [ { "center": 134 }, { "offset": { "of": 0, "d_x": 6 } } ],
                    "interaction": true
                })
                .to_string(),
            )
            .unwrap();
            let mut helped = false;
            // The cores may be busy with other tests: try again.
            let mut par = None;
            for _ in 0..100 {
                let (out, h) = run_interaction(&spec, &mut crate::observer::NoObserver);
                par = Some(out);
                helped = h;
                if h || crate::pair::cores() < 2 {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            let par = par.unwrap();
            assert!(
                helped || crate::pair::cores() < 2,
                "p = {p}: never on two threads"
            );
            let seq = run_with(
                &spec,
                &mut crate::observer::NoObserver,
                &mut LoneCache(crate::study::SolveCache::new()),
            );
            let timeless = |o: &Outcome| {
                let mut v = serde_json::to_value(&o.result).unwrap();
                v["solver"].as_object_mut().unwrap().remove("wall_ms");
                v["solver"].as_object_mut().unwrap().remove("timings");
                for st in v["solver"]["steps"].as_array_mut().unwrap() {
                    st.as_object_mut().unwrap().remove("wall_ms");
                }
                v
            };
            assert!(par.result.interaction.as_ref().unwrap().converged);
            assert_eq!(timeless(&par), timeless(&seq), "p = {p}");
            assert_eq!(par.displacement, seq.displacement);
        }
    }
}
