//! From a validated spec to a result: build the network once, set up each
//! solve on the part of the network that carries load, solve, analyse.

use serde::Serialize;

use crate::energy::{Dipole, Model};
use crate::lattice::{BuildInfo, Network, RNG_NAME};
use crate::observer::Observer;
use crate::solver::{self, EnergyReport, Problem, Solution, SolveReport};
use crate::spec::{DipoleKind, SceneSpec};

/// Provenance recorded with every result: same spec + same version => same numbers.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Provenance {
    pub version: &'static str,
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
    /// Nodes of the components that carry a dipole (the solved part).
    pub loaded_nodes: usize,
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
    pub solver: SolveReport,
}

/// Per-bond strain of the final state.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StrainField {
    /// Node pairs of the present bonds, in bond-id order.
    pub bonds: Vec<[usize; 2]>,
    /// `eps = r/r0 - 1` per bond.
    pub eps: Vec<f64>,
}

/// Everything a scene produced: the result document plus the fields that
/// are served separately (too large to sit in every result).
pub struct Outcome {
    pub result: SceneResult,
    pub strains: StrainField,
    /// Final displacement, 2 per node.
    pub displacement: Vec<f64>,
}

/// Serialises a result the one way both the CLI and the service use, so
/// their documents are byte-for-byte the same.
pub fn to_json(result: &SceneResult) -> String {
    serde_json::to_string_pretty(result).expect("result serialises")
}

/// The network of a spec and its resolved dipole node pairs.
pub fn build_network(spec: &SceneSpec) -> (Network, BuildInfo, Vec<[usize; 2]>) {
    let pairs: Vec<[usize; 2]> = spec
        .dipoles
        .iter()
        .map(|d| crate::placement::resolve(spec.network.size, d).expect("validated spec"))
        .collect();
    let (net, info) = Network::build(&spec.network, &pairs);
    (net, info, pairs)
}

/// One solve of some of the scene's dipoles on the shared network.
pub struct SubSolve {
    pub solution: Solution,
    pub loaded_nodes: usize,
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
    let keep = |node: usize| loaded[label[node] as usize];
    let model = Model::new(net, mu, kappa, dipoles, keep);
    // Pin the lowest node of each loaded component: periodic translation is
    // a zero mode of every component.
    let mut pinned = vec![false; ncomp];
    let mut is_pinned = vec![false; lat.nodes()];
    let mut loaded_nodes = 0;
    for node in 0..lat.nodes() {
        let c = label[node] as usize;
        if loaded[c] {
            loaded_nodes += 1;
            if !pinned[c] {
                pinned[c] = true;
                is_pinned[node] = true;
            }
        }
    }
    let problem = Problem::new(&model, |n| keep(n) && !is_pinned[n], loaded_nodes);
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
    let mut sum = vec![[0.0f64; 3]; ncomp];
    for node in 0..lat.nodes() {
        let c = label[node] as usize;
        if loaded[c] {
            sum[c][0] += solution.u[2 * node];
            sum[c][1] += solution.u[2 * node + 1];
            sum[c][2] += 1.0;
        }
    }
    for node in 0..lat.nodes() {
        let c = label[node] as usize;
        if loaded[c] {
            solution.u[2 * node] -= sum[c][0] / sum[c][2];
            solution.u[2 * node + 1] -= sum[c][1] / sum[c][2];
        }
    }
    SubSolve {
        solution,
        loaded_nodes,
    }
}

/// Strain of every present bond at displacement `u`.
pub fn strains(net: &Network, u: &[f64]) -> StrainField {
    let mut bonds = Vec::with_capacity(net.bonds.len());
    let mut eps = Vec::with_capacity(net.bonds.len());
    for b in &net.bonds {
        let e0 = crate::lattice::Lattice::direction(b.dir);
        let d = [u[2 * b.j] - u[2 * b.i], u[2 * b.j + 1] - u[2 * b.i + 1]];
        let (_, dr) = crate::energy::stretch_of(e0, d);
        bonds.push([b.i, b.j]);
        eps.push(dr);
    }
    StrainField { bonds, eps }
}

/// Runs a validated scene.
pub fn run(spec: &SceneSpec, obs: &mut dyn Observer) -> Outcome {
    let (net, info, pairs) = build_network(spec);
    let all: Vec<usize> = (0..spec.dipoles.len()).collect();
    let solves = if spec.interaction { 3 } else { 1 };
    let main = solve_dipoles(spec, &net, &pairs, &all, obs, 0, solves);
    let deg = net.degrees();
    let (_, ncomp) = net.components();
    let lengths = main.solution_lengths(&net, &pairs);
    let result = SceneResult {
        fibernet: Provenance {
            version: crate::VERSION,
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
        solver: main.solution.report.clone(),
    };
    let strains = strains(&net, &main.solution.u);
    Outcome {
        result,
        strains,
        displacement: main.solution.u,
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
