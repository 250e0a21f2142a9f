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
//!
//! A study's points share one [`Store`] and may run several at a time. Each
//! point registers the keys it will ask for before it runs; a solve is made
//! by the first point to register it, and a later point asking waits for
//! that one, so the numbers do not depend on scheduling.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};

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

/// What the points of a study share: the solves, the counts, and which
/// point solves what. Points may run on several threads at once; a solve is
/// always made by the first point (in index order) that asks for it, in that
/// point's frame, so a study's numbers and provenance do not depend on how
/// its points were scheduled.
#[derive(Default)]
pub struct Store {
    inner: Mutex<Inner>,
    /// Signalled when a solve is stored, a point ends, or the study stops.
    changed: Condvar,
    stop: AtomicBool,
}

#[derive(Default)]
struct Inner {
    entries: HashMap<String, Entry>,
    stats: CacheStats,
    /// The first point asking for each key ([`Store::register`]): the one
    /// that solves it.
    owners: HashMap<String, usize>,
    /// Points that have ended (indexed by point).
    ended: Vec<bool>,
}

impl Store {
    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn stats(&self) -> CacheStats {
        self.lock().stats
    }

    /// Point `point` will ask for `keys` ([`asks`]): it makes those that no
    /// earlier point asks for. Points are registered in index order, each
    /// before it runs.
    pub fn register(&self, point: usize, keys: Vec<String>) {
        let mut g = self.lock();
        for k in keys {
            g.owners.entry(k).or_insert(point);
        }
    }

    /// Point `point` has ended: nothing more will be stored for it.
    pub fn ended(&self, point: usize) {
        let mut g = self.lock();
        if g.ended.len() <= point {
            g.ended.resize(point + 1, false);
        }
        g.ended[point] = true;
        drop(g);
        self.changed.notify_all();
    }

    /// The study stops: no point waits for another any more.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
        self.changed.notify_all();
    }

    /// [`Store::must_wait`] as things stand (for tests).
    #[cfg(test)]
    pub(crate) fn waits(&self, key: &str, point: usize) -> bool {
        self.must_wait(&self.lock(), key, point)
    }

    /// Whether point `point` must wait before solving `key` itself: while
    /// the key's owner, an earlier point, may still store it (or, for a key
    /// no point registered, while any earlier point runs).
    fn must_wait(&self, g: &Inner, key: &str, point: usize) -> bool {
        if self.stop.load(Ordering::SeqCst) {
            return false;
        }
        let running = |j: usize| !g.ended.get(j).copied().unwrap_or(false);
        match g.owners.get(key) {
            Some(&o) => o < point && running(o),
            None => (0..point).any(running),
        }
    }
}

/// Whether the sub-solves of dipoles `a` and of `b` are one solve (the same,
/// or on a full lattice translated): the cache serves the later from the
/// earlier.
pub fn same_solve(
    spec: &SceneSpec,
    net: &Network,
    pairs: &[[usize; 2]],
    a: &[usize],
    b: &[usize],
) -> bool {
    let tag = network_tag(net);
    key(spec, net, &tag, pairs, a).0 == key(spec, net, &tag, pairs, b).0
}

/// The keys of the sub-solves a scene asks for: that of all its dipoles,
/// and with `interaction` and two dipoles each lone one's, as
/// [`crate::scene::run_with`] asks. A key missing here is still served
/// right, only later ([`Store::must_wait`]).
pub fn asks(spec: &SceneSpec, net: &Network, pairs: &[[usize; 2]]) -> Vec<String> {
    let tag = network_tag(net);
    let mut asks = vec![(0..spec.dipoles.len()).collect::<Vec<_>>()];
    if spec.interaction && pairs.len() == 2 {
        asks.push(vec![0]);
        asks.push(vec![1]);
    }
    asks.iter()
        .map(|which| key(spec, net, &tag, pairs, which).0)
        .collect()
}

/// The cache, used as the scene's [`SubSolver`]: one point's view of a
/// [`Store`] (its own, from [`SolveCache::new`], or a study's).
pub struct SolveCache {
    store: Arc<Store>,
    /// The point being run (recorded as provenance of new entries).
    pub point: usize,
    /// Records of the current point's solves (taken by the runner).
    pub records: Vec<SolveRecord>,
}

impl Default for SolveCache {
    fn default() -> Self {
        SolveCache::on(Arc::new(Store::default()), 0)
    }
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

    /// Point `point`'s view of `store`.
    pub fn on(store: Arc<Store>, point: usize) -> Self {
        SolveCache {
            store,
            point,
            records: Vec::new(),
        }
    }

    /// Number of distinct solves held.
    pub fn len(&self) -> usize {
        self.store.lock().entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A stored solve served to `pairs` and `which`: the same, or translated.
fn serve(
    e: &Entry,
    shift: &Option<Shift>,
    pairs: &[[usize; 2]],
    which: &[usize],
) -> (SubSolve, &'static str) {
    let (u, steps, source) = match shift {
        Some(s) => {
            let u = permute(&e.u, s, false);
            let st = e.step_states.iter().map(|v| permute(v, s, false)).collect();
            let moved = pairs[which[0]][0] != e.origin;
            (u, st, if moved { "translated" } else { "cache" })
        }
        None => (e.u.clone(), e.step_states.clone(), "cache"),
    };
    let sub = SubSolve {
        solution: copy_solution(&e.solution, u, steps),
        loaded_nodes: e.loaded_nodes,
        hinged_nodes: e.hinged_nodes,
        linkage_nodes: e.linkage_nodes,
        corrected: e.corrected,
    };
    (sub, source)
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
        let short = key[..16].to_string();
        let store = self.store.clone();
        let mut g = store.lock();
        g.stats.solves_requested += 1;
        loop {
            if let Some(e) = g.entries.get(&key) {
                let (sub, source) = serve(e, &shift, pairs, which);
                let from_point = e.point;
                g.stats.cache_hits += 1;
                if source == "translated" {
                    g.stats.translated_hits += 1;
                } else {
                    g.stats.exact_hits += 1;
                }
                self.records.push(SolveRecord {
                    dipoles: which.to_vec(),
                    key: short,
                    source,
                    from_point,
                });
                return sub;
            }
            if !store.must_wait(&g, &key, self.point) {
                break;
            }
            g = store.changed.wait(g).unwrap_or_else(|e| e.into_inner());
        }
        // Solved outside the lock: the other thread's point runs on.
        drop(g);
        let sub = solve_dipoles(spec, net, pairs, which, obs, solve_index, solves);
        // A solve stopped by request is not a result: never reuse it.
        let stopped = sub
            .solution
            .report
            .reason
            .as_deref()
            .is_some_and(|r| r.contains("stop"));
        let mut g = store.lock();
        g.stats.solves_done += 1;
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
            g.entries.insert(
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
        drop(g);
        store.changed.notify_all();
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

    /// A later point waits for a key's owner until the owner ends, for a
    /// key nobody registered until every earlier point ends, and never once
    /// the study stops; the owner itself and earlier points never wait.
    #[test]
    fn points_wait_only_for_an_earlier_owner_that_runs() {
        let store = Store::default();
        store.register(0, vec!["a".into()]);
        store.register(1, vec!["a".into(), "b".into()]);
        store.register(2, vec!["b".into()]);
        assert!(!store.waits("a", 0));
        assert!(store.waits("a", 1) && store.waits("a", 2));
        assert!(!store.waits("b", 1) && store.waits("b", 2));
        assert!(store.waits("c", 2));
        store.ended(0);
        assert!(!store.waits("a", 2) && store.waits("b", 2) && store.waits("c", 2));
        store.ended(1);
        assert!(!store.waits("b", 2) && !store.waits("c", 2));
        let store = Store::default();
        store.register(0, vec!["a".into()]);
        store.stop();
        assert!(!store.waits("a", 1));
    }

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
