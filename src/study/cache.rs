//! "Never twice": an in-process cache of sub-solves, keyed by the SHA-256 of
//! everything that determines a solve — the network actually built (its
//! present bonds), the loaded dipoles (node pairs, forces, kinds), `mu`,
//! `kappa`, the loading, the resolved solver settings, whether per-step
//! states are recorded, and the code version.
//!
//! On a full lattice (no bond missing) every solve is translation invariant,
//! so the key is taken in a canonical frame (the first loaded node moved to
//! node 0) and a hit in another frame is the stored solve translated: the
//! energies are the very same numbers, the displacement field is permuted by
//! the lattice shift. This is what makes "dipole 2 alone" free on `p = 1`.

use std::collections::HashMap;

use serde::Serialize;

use crate::lattice::Network;
use crate::observer::Observer;
use crate::scene::{solve_dipoles, SubSolve, SubSolver};
use crate::solver::Solution;
use crate::spec::SceneSpec;

/// The counts every study reports.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct CacheStats {
    /// Sub-solves the points asked for.
    pub solves_requested: usize,
    /// Sub-solves actually computed.
    pub solves_done: usize,
    /// `solves_requested - solves_done`.
    pub cache_hits: usize,
    /// Hits on the very same solve.
    pub exact_hits: usize,
    /// Hits on a translated solve (full lattice only).
    pub translated_hits: usize,
}

/// How one sub-solve of a point was obtained.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SolveRecord {
    /// Dipole indices of the solve (`[0, 1]` both, `[0]` dipole 1 alone, ...).
    pub dipoles: Vec<usize>,
    /// First 16 hex digits of the solve key.
    pub key: String,
    /// `solved`, `cache` (same solve) or `translated` (same solve, shifted).
    pub source: &'static str,
    /// Index of the point whose solve this is (itself when solved here).
    pub from_point: usize,
}

struct Entry {
    u: Vec<f64>,
    step_states: Vec<Vec<f64>>,
    solution: Solution,
    loaded_nodes: usize,
    hinged_nodes: usize,
    linkage_nodes: usize,
    corrected: Option<crate::energy::Energies>,
    point: usize,
    /// First loaded node of the solve as computed (its frame).
    origin: usize,
}

/// The cache, used as the scene's [`SubSolver`].
#[derive(Default)]
pub struct SolveCache {
    entries: HashMap<String, Entry>,
    pub stats: CacheStats,
    /// The point being run (recorded as provenance of new entries).
    pub point: usize,
    /// Records of the current point's solves (taken by the runner).
    pub records: Vec<SolveRecord>,
}

/// Maps nodes by the lattice translation taking node `a` to node 0.
pub(crate) struct Shift {
    l: usize,
    ia: i64,
    ja: i64,
}

impl Shift {
    pub(crate) fn to_origin(l: usize, a: usize) -> Shift {
        Shift {
            l,
            ia: (a % l) as i64,
            ja: (a / l) as i64,
        }
    }
    pub(crate) fn apply(&self, node: usize) -> usize {
        let l = self.l as i64;
        let (i, j) = ((node % self.l) as i64, (node / self.l) as i64);
        let j2 = (j - self.ja).rem_euclid(l);
        // Twice the x coordinate, shifted; then back to a column index.
        let x2 = 2 * i + (j % 2) - 2 * self.ia - (self.ja % 2) - (j2 % 2);
        debug_assert!(x2 % 2 == 0);
        let i2 = (x2 / 2).rem_euclid(l);
        (j2 * l + i2) as usize
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hash of the network's present bonds ("full" for the whole lattice).
pub fn network_tag(net: &Network) -> String {
    use sha2::Digest;
    if net.bonds.len() == net.lattice.lattice_bonds() {
        return format!("full:{}", net.lattice.l);
    }
    let mut h = sha2::Sha256::new();
    h.update((net.lattice.l as u64).to_le_bytes());
    for b in &net.bonds {
        h.update((b.id as u64).to_le_bytes());
    }
    format!("bonds:{}", hex(&h.finalize()))
}

/// The key of a sub-solve and, on a full lattice, the shift to its frame.
fn key(
    spec: &SceneSpec,
    net: &Network,
    tag: &str,
    pairs: &[[usize; 2]],
    which: &[usize],
) -> (String, Option<Shift>) {
    use sha2::Digest;
    let full = tag.starts_with("full:");
    let shift = full.then(|| Shift::to_origin(net.lattice.l, pairs[which[0]][0]));
    let dipoles: Vec<serde_json::Value> = which
        .iter()
        .map(|&k| {
            let [m, n] = pairs[k];
            let (m, n) = match &shift {
                Some(s) => (s.apply(m), s.apply(n)),
                None => (m, n),
            };
            let d = &spec.dipoles[k];
            serde_json::json!([m, n, d.force, d.kind.sign()])
        })
        .collect();
    let record_steps = spec.analysis.per_step && which.len() == spec.dipoles.len();
    let doc = serde_json::json!({
        "version": crate::VERSION,
        "network": tag,
        "mu": spec.network.mu,
        "kappa_tilde": spec.network.kappa_tilde,
        "dipoles": dipoles,
        "steps": spec.loading.steps,
        "solver": spec.solver.resolved(),
        "record_steps": record_steps,
    });
    let digest = sha2::Sha256::digest(doc.to_string().as_bytes());
    (hex(&digest), shift)
}

fn copy_solution(s: &Solution, u: Vec<f64>, step_states: Vec<Vec<f64>>) -> Solution {
    Solution {
        u,
        report: s.report.clone(),
        energies: s.energies,
        step_states,
    }
}

/// `out[shift(node)] = u[node]` (into the canonical frame) or the inverse.
fn permute(u: &[f64], shift: &Shift, into_frame: bool) -> Vec<f64> {
    let mut out = vec![0.0; u.len()];
    for node in 0..u.len() / 2 {
        let t = shift.apply(node);
        let (from, to) = if into_frame { (node, t) } else { (t, node) };
        out[2 * to] = u[2 * from];
        out[2 * to + 1] = u[2 * from + 1];
    }
    out
}

impl SolveCache {
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of distinct solves held.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

impl SubSolver for SolveCache {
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
        let tag = network_tag(net);
        let (key, shift) = key(spec, net, &tag, pairs, which);
        self.stats.solves_requested += 1;
        let short = key[..16].to_string();
        if let Some(e) = self.entries.get(&key) {
            self.stats.cache_hits += 1;
            let (u, steps, source) = match &shift {
                Some(s) => {
                    let u = permute(&e.u, s, false);
                    let st = e.step_states.iter().map(|v| permute(v, s, false)).collect();
                    let moved = pairs[which[0]][0] != e.origin;
                    (u, st, if moved { "translated" } else { "cache" })
                }
                None => (e.u.clone(), e.step_states.clone(), "cache"),
            };
            if source == "translated" {
                self.stats.translated_hits += 1;
            } else {
                self.stats.exact_hits += 1;
            }
            self.records.push(SolveRecord {
                dipoles: which.to_vec(),
                key: short,
                source,
                from_point: e.point,
            });
            return SubSolve {
                solution: copy_solution(&e.solution, u, steps),
                loaded_nodes: e.loaded_nodes,
                hinged_nodes: e.hinged_nodes,
                linkage_nodes: e.linkage_nodes,
                corrected: e.corrected,
            };
        }
        let sub = solve_dipoles(spec, net, pairs, which, obs, solve_index, solves);
        self.stats.solves_done += 1;
        // A solve stopped by request is not a result: never reuse it.
        let stopped = sub
            .solution
            .report
            .reason
            .as_deref()
            .is_some_and(|r| r.contains("stop"));
        if !stopped {
            let (u, steps) = match &shift {
                Some(s) => (
                    permute(&sub.solution.u, s, true),
                    sub.solution
                        .step_states
                        .iter()
                        .map(|v| permute(v, s, true))
                        .collect(),
                ),
                None => (sub.solution.u.clone(), sub.solution.step_states.clone()),
            };
            self.entries.insert(
                key,
                Entry {
                    u,
                    step_states: steps,
                    solution: copy_solution(&sub.solution, Vec::new(), Vec::new()),
                    loaded_nodes: sub.loaded_nodes,
                    hinged_nodes: sub.hinged_nodes,
                    linkage_nodes: sub.linkage_nodes,
                    corrected: sub.corrected,
                    point: self.point,
                    origin: pairs[which[0]][0],
                },
            );
        }
        self.records.push(SolveRecord {
            dipoles: which.to_vec(),
            key: short,
            source: "solved",
            from_point: self.point,
        });
        sub
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::Lattice;

    #[test]
    fn shift_is_a_lattice_translation() {
        let lat = Lattice::new(8);
        for a in [0, 1, 9, 13, 27, 63] {
            let s = Shift::to_origin(8, a);
            assert_eq!(s.apply(a), 0);
            let mut seen = [false; 64];
            for n in 0..64 {
                let t = s.apply(n);
                assert!(!seen[t]);
                seen[t] = true;
                // Neighbours stay neighbours in the same direction.
                for d in 0..6 {
                    assert_eq!(s.apply(lat.neighbour(n, d)), lat.neighbour(t, d));
                }
            }
        }
    }
}
