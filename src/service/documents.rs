//! Turning a core `Outcome` into the stored documents. The core owns the
//! physics; this is only wire format, plus two stop-gaps noted below.

use serde_json::{json, Value};

use crate::lattice::Lattice;
use crate::scene::Outcome;
use crate::spec::SceneSpec;

use super::db::Interaction;

/// The strain field document: `{"bonds": [[a, b], ...], "eps": [...]}`.
pub fn strains_json(outcome: &Outcome) -> String {
    serde_json::to_string(&outcome.strains).expect("strains serialise")
}

/// Cluster node sets, as the core computed them (`Outcome::clusters`):
/// `{"strain_threshold", "tensile": [...], "compressive": [...]}`, plus the
/// node classes (`"interaction": {...}`) of a two-dipole scene.
pub fn clusters_json(spec: &SceneSpec, outcome: &Outcome) -> String {
    let mut doc = json!({
        "strain_threshold": spec.analysis.strain_threshold,
        "tensile": outcome.clusters.tensile,
        "compressive": outcome.clusters.compressive,
    });
    if let Some(sets) = &outcome.interaction_sets {
        doc["interaction"] = serde_json::to_value(sets).expect("node classes serialise");
    }
    doc.to_string()
}

/// The interaction row of a result, when it has an `interaction` object.
/// Read through `Value` on purpose: that part of the result is young, and a
/// missing or renamed field must give a NULL column, not a failed job.
pub fn interaction_row(job_id: &str, spec: &SceneSpec, result_json: &str) -> Option<Interaction> {
    let v: Value = serde_json::from_str(result_json).ok()?;
    let int = v.get("interaction")?.as_object()?;
    let num = |path: &[&str]| -> Option<f64> {
        let mut cur = int.get(path[0])?;
        for k in &path[1..] {
            cur = cur.get(k)?;
        }
        cur.as_f64()
    };
    let l = spec.network.size;
    let pairs: Vec<[usize; 2]> = v
        .get("dipoles")
        .and_then(|d| d.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|d| {
                    let n = d.get("nodes")?.as_array()?;
                    Some([n.first()?.as_u64()? as usize, n.get(1)?.as_u64()? as usize])
                })
                .collect()
        })
        .unwrap_or_default();
    let (mut d_x, mut d_y, mut distance, mut orientation) = (None, None, None, None);
    if pairs.len() == 2 && pairs.iter().flatten().all(|&n| n < l * l) {
        let lat = Lattice::new(l);
        let [a1, b1] = pairs[0];
        let [a2, b2] = pairs[1];
        let ax1 = lat.min_image(a1, b1);
        let ax2 = lat.min_image(a2, b2);
        let base = lat.min_image(a1, a2);
        // centre2 - centre1 = (a2 - a1) + (ax2 - ax1) / 2, then re-wrapped.
        let d = lat.wrap([
            base[0] + 0.5 * (ax2[0] - ax1[0]),
            base[1] + 0.5 * (ax2[1] - ax1[1]),
        ]);
        d_x = Some(d[0]);
        d_y = Some(d[1]);
        distance = Some(d[0].hypot(d[1]));
        orientation = Some(ax1[1].atan2(ax1[0]).to_degrees());
    }
    Some(Interaction {
        job_id: job_id.to_string(),
        size: l as i64,
        p: spec.network.p,
        kappa_tilde: spec.network.kappa_tilde,
        seed: spec.network.seed as i64,
        d_x,
        d_y,
        distance,
        orientation,
        e_int: num(&["energy"]),
        dn_tensile: num(&["delta_n", "tensile"]),
        dn_compressive: num(&["delta_n", "compressive"]),
        dd: num(&["delta_d"]),
        created_at: String::new(),
    })
}
