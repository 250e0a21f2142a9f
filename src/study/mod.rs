//! Studies: parameter sweeps over scenes, ensembles over seeds, shared
//! sub-solves, and the linear-response interaction map.
//!
//! A sweep spec is
//!
//! ```json
//! { "base": { <scene spec> },
//!   "axes": { "p": [..], "kappa_tilde": [..], "force": [..], "orientation": ["x", "y"],
//!             "seed": [..], "d_x": [..], "d_y": [..], "separation": [[d_x, d_y], ..] },
//!   "scenes": [ { <scene spec> }, .. ],
//!   "observables": ["e_int", "n_tensile", ..],
//!   "shared_network": true,
//!   "map": { "radius": 12, "order": 3 } }
//! ```
//!
//! Points are the cartesian product of the axes in the fixed order of
//! [`AXES`] (the first varies slowest), followed by the explicit `scenes`.
//! Each point is a full, validated [`SceneSpec`] (`fibernet solve` reproduces
//! it). `d_x`, `d_y` and `separation` place dipole 1 as an offset from
//! dipole 0 and imply `interaction: true`.
//!
//! **Shared network.** A separation sweep (or a map) on a randomly diluted
//! network keeps one realisation per (p, seed, ...): the network is built
//! once with dipole 0's protection only and written into every point as
//! `network.removed_bonds`, so "dipole 1 alone" is the same solve at every
//! separation (`"shared_network": false` builds each point's own network,
//! protected around both dipoles, as a lone scene would).

pub mod cache;
pub mod map;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde::Serialize;
use serde_json::{json, Map, Value};

use crate::observer::{Flow, Observer, Progress};
use crate::scene::{self, SceneResult};
use crate::spec::{self, Axis, DipoleSpec, OffsetSpec, Orientation, SceneSpec, SpecError};

pub use cache::{CacheStats, SolveCache, SolveRecord};

/// Axis names in expansion order (first = outermost loop).
pub const AXES: [&str; 8] = [
    "p",
    "kappa_tilde",
    "force",
    "orientation",
    "seed",
    "d_x",
    "d_y",
    "separation",
];

/// Axes that place dipole 1.
const SEPARATION_AXES: [&str; 3] = ["d_x", "d_y", "separation"];

/// Observables a row can carry (the default is all of them).
pub const OBSERVABLES: [&str; 17] = [
    "e_int",
    "delta_n_tensile",
    "delta_n_compressive",
    "delta_n_ratio_tensile",
    "delta_n_ratio_compressive",
    "delta_d",
    "distance",
    "energy_elastic",
    "energy_stretch",
    "energy_bend",
    "energy_dipole",
    "energy_total",
    "n_tensile",
    "n_compressive",
    "rg_tensile",
    "rg_compressive",
    "decay_slope",
];

/// Observables given only on request: the third-order energies of the
/// linear method with `solver.order: 3` (null otherwise).
pub const CORRECTED_OBSERVABLES: [&str; 4] = [
    "e_int_corrected",
    "energy_elastic_corrected",
    "energy_dipole_corrected",
    "energy_total_corrected",
];

/// Most points one sweep may expand into.
pub const MAX_POINTS: usize = 20_000;

/// The interaction map (linear response): every lattice offset of the test
/// dipole within `radius` of dipole 0.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct MapSpec {
    /// Units of r0.
    pub radius: f64,
    /// 3: also the third-order `e_int_corrected` per offset. (default: the
    /// base's `solver.order` when given, else 1)
    #[serde(skip_serializing_if = "Option::is_none")]
    pub order: Option<u8>,
}

/// One point of a sweep.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Point {
    pub index: usize,
    /// The axis values of this point, in axis order (`scene` for explicit scenes).
    pub axes: Map<String, Value>,
    pub spec: SceneSpec,
}

/// An expanded sweep.
#[derive(Debug, Clone)]
pub struct Sweep {
    pub points: Vec<Point>,
    /// Axes given, in expansion order.
    pub axis_order: Vec<&'static str>,
    pub observables: Vec<String>,
    pub map: Option<MapSpec>,
    /// Map base specs, one per network group (only with `map`).
    pub map_groups: Vec<Point>,
}

fn err(field: impl Into<String>, message: impl Into<String>) -> SpecError {
    SpecError::new(field, message)
}

/// Parses a sweep spec from JSON text (400-style error when not JSON).
pub fn parse(text: &str) -> Result<Sweep, SpecError> {
    let value: Value = serde_json::from_str(text).map_err(|e| SpecError {
        field: String::new(),
        message: format!("malformed JSON: {e}"),
        malformed: true,
    })?;
    from_value(value)
}

fn prefix(p: &str, mut e: SpecError) -> SpecError {
    e.field = if e.field.is_empty() {
        p.to_string()
    } else {
        format!("{p}.{}", e.field)
    };
    e
}

/// Which axis a point's validation error comes from.
fn axis_of_field(field: &str) -> Option<&'static str> {
    if field.starts_with("network.p") {
        Some("p")
    } else if field.starts_with("network.kappa_tilde") {
        Some("kappa_tilde")
    } else if field.starts_with("network.seed") {
        Some("seed")
    } else if field.ends_with(".force") {
        Some("force")
    } else if field.ends_with(".orientation") {
        Some("orientation")
    } else if field.starts_with("dipoles[1]") {
        Some("d_x")
    } else {
        None
    }
}

fn check_axis_value(name: &str, k: usize, v: &Value) -> Result<(), SpecError> {
    let field = format!("axes.{name}[{k}]");
    let num = |lo: f64, hi: f64| -> Result<(), SpecError> {
        match v.as_f64() {
            Some(x) if x.is_finite() && x >= lo && x <= hi => Ok(()),
            _ => Err(err(
                &field,
                format!(
                    "must be a number in [{}, {}], got {v}",
                    crate::spec::short(lo),
                    crate::spec::short(hi)
                ),
            )),
        }
    };
    match name {
        "p" => num(0.0, 1.0),
        "kappa_tilde" => num(0.0, 1e6),
        "force" => num(0.0, 1e6),
        "seed" => v
            .as_u64()
            .map(|_| ())
            .ok_or_else(|| err(&field, format!("must be a non-negative integer, got {v}"))),
        "d_x" | "d_y" => v
            .as_i64()
            .map(|_| ())
            .ok_or_else(|| err(&field, format!("must be an integer, got {v}"))),
        "separation" => match v.as_array() {
            Some(a) if a.len() == 2 && a.iter().all(|x| x.as_i64().is_some()) => Ok(()),
            _ => Err(err(
                &field,
                format!("must be a pair [d_x, d_y] of integers, got {v}"),
            )),
        },
        "orientation" => match v {
            Value::String(s) if s == "x" || s == "y" => Ok(()),
            Value::Number(n) if n.as_f64().is_some_and(f64::is_finite) => Ok(()),
            _ => Err(err(
                &field,
                format!("must be \"x\", \"y\" or degrees, got {v}"),
            )),
        },
        _ => unreachable!("checked axis name"),
    }
}

/// Sets one axis value on a spec.
fn apply(spec: &mut SceneSpec, base: &SceneSpec, name: &str, v: &Value) -> Result<(), String> {
    match name {
        "p" => spec.network.p = v.as_f64().expect("checked"),
        "kappa_tilde" => spec.network.kappa_tilde = v.as_f64().expect("checked"),
        "seed" => spec.network.seed = v.as_u64().expect("checked"),
        "force" => {
            let f = v.as_f64().expect("checked");
            spec.dipoles.iter_mut().for_each(|d| d.force = f);
        }
        "orientation" => {
            let o = match v {
                Value::String(s) if s == "x" => Orientation::Axis(Axis::X),
                Value::String(_) => Orientation::Axis(Axis::Y),
                _ => Orientation::Degrees(v.as_f64().expect("checked")),
            };
            let mut any = false;
            for d in spec.dipoles.iter_mut().filter(|d| d.center.is_some()) {
                d.orientation = Some(o);
                any = true;
            }
            if !any {
                return Err(
                    "needs a dipole in the placement form (center, orientation, span)".into(),
                );
            }
        }
        "d_x" | "d_y" | "separation" => {
            if base.dipoles.len() > 2 {
                return Err("separations need a base with one or two dipoles".into());
            }
            let template = base.dipoles.get(1).unwrap_or(&base.dipoles[0]);
            let mut off = spec
                .dipoles
                .get(1)
                .and_then(|d| d.offset.clone())
                .unwrap_or(OffsetSpec {
                    of: 0,
                    d_x: 0,
                    d_y: 0,
                    perpendicular: false,
                });
            off.of = 0;
            match name {
                "d_x" => off.d_x = v.as_i64().expect("checked"),
                "d_y" => off.d_y = v.as_i64().expect("checked"),
                _ => {
                    let a = v.as_array().expect("checked");
                    off.d_x = a[0].as_i64().expect("checked");
                    off.d_y = a[1].as_i64().expect("checked");
                }
            }
            let d1 = DipoleSpec {
                nodes: None,
                center: None,
                orientation: None,
                span: None,
                offset: Some(off),
                force: spec.dipoles.get(1).unwrap_or(&spec.dipoles[0]).force,
                kind: template.kind,
            };
            spec.dipoles.truncate(1);
            spec.dipoles.push(d1);
            spec.interaction = true;
        }
        _ => unreachable!(),
    }
    Ok(())
}

/// Parses and expands a sweep spec.
pub fn from_value(value: Value) -> Result<Sweep, SpecError> {
    let Value::Object(top) = value else {
        return Err(err("", "a sweep spec is a JSON object"));
    };
    for k in top.keys() {
        if ![
            "base",
            "axes",
            "scenes",
            "observables",
            "shared_network",
            "map",
        ]
        .contains(&k.as_str())
        {
            return Err(err(k.clone(), format!("unknown field `{k}`")));
        }
    }
    let base = match top.get("base") {
        Some(b) => Some(spec::from_value(b.clone()).map_err(|e| prefix("base", e))?),
        None => None,
    };
    let shared = match top.get("shared_network") {
        None => true,
        Some(Value::Bool(b)) => *b,
        Some(v) => return Err(err("shared_network", format!("must be a boolean, got {v}"))),
    };
    let observables: Vec<String> = match top.get("observables") {
        None => OBSERVABLES.iter().map(|s| s.to_string()).collect(),
        Some(Value::Array(a)) => {
            let mut out = Vec::new();
            for (k, v) in a.iter().enumerate() {
                match v.as_str() {
                    Some(s) if OBSERVABLES.contains(&s) || CORRECTED_OBSERVABLES.contains(&s) => {
                        out.push(s.to_string())
                    }
                    _ => {
                        return Err(err(
                            format!("observables[{k}]"),
                            format!(
                                "unknown observable {v}; known: {}, {}",
                                OBSERVABLES.join(", "),
                                CORRECTED_OBSERVABLES.join(", ")
                            ),
                        ))
                    }
                }
            }
            out
        }
        Some(_) => return Err(err("observables", "must be a list of observable names")),
    };
    let map = match top.get("map") {
        None => None,
        Some(Value::Object(m)) => {
            for k in m.keys() {
                if k != "radius" && k != "order" {
                    return Err(err(format!("map.{k}"), format!("unknown field `{k}`")));
                }
            }
            let order = match m.get("order") {
                None => None,
                Some(o) if o.as_u64() == Some(1) || o.as_u64() == Some(3) => {
                    Some(o.as_u64().expect("checked") as u8)
                }
                Some(o) => return Err(err("map.order", format!("must be 1 or 3, got {o}"))),
            };
            let r = m.get("radius").and_then(Value::as_f64);
            match r {
                Some(r) if r.is_finite() && r > 0.0 && r <= 256.0 => {
                    Some(MapSpec { radius: r, order })
                }
                _ => return Err(err("map.radius", "must be a number in (0, 256]")),
            }
        }
        Some(_) => return Err(err("map", "must be an object {\"radius\": R}")),
    };
    // Axes.
    let mut axes: Vec<(&'static str, Vec<Value>)> = Vec::new();
    if let Some(a) = top.get("axes") {
        let Value::Object(a) = a else {
            return Err(err(
                "axes",
                "must be an object of axis name -> list of values",
            ));
        };
        for k in a.keys() {
            if !AXES.contains(&k.as_str()) {
                return Err(err(
                    format!("axes.{k}"),
                    format!("unknown axis `{k}`; known: {}", AXES.join(", ")),
                ));
            }
        }
        if a.contains_key("separation") && (a.contains_key("d_x") || a.contains_key("d_y")) {
            return Err(err(
                "axes.separation",
                "give either separation pairs or d_x/d_y axes, not both",
            ));
        }
        for name in AXES {
            if let Some(v) = a.get(name) {
                let Some(vals) = v.as_array() else {
                    return Err(err(format!("axes.{name}"), "must be a list of values"));
                };
                if vals.is_empty() {
                    return Err(err(format!("axes.{name}"), "must not be empty"));
                }
                for (k, x) in vals.iter().enumerate() {
                    check_axis_value(name, k, x)?;
                }
                axes.push((name, vals.clone()));
            }
        }
        if base.is_none() && !axes.is_empty() {
            return Err(err("base", "axes need a base scene to vary"));
        }
    }
    let total: usize = axes.iter().map(|(_, v)| v.len()).product();
    let scenes = match top.get("scenes") {
        None => Vec::new(),
        Some(Value::Array(s)) => s.clone(),
        Some(_) => return Err(err("scenes", "must be a list of scene specs")),
    };
    let n_points = if base.is_some() { total } else { 0 } + scenes.len();
    if n_points > MAX_POINTS {
        return Err(err(
            "axes",
            format!("the sweep expands into {n_points} points, at most {MAX_POINTS}"),
        ));
    }
    if base.is_none() && scenes.is_empty() {
        return Err(err(
            "base",
            "a sweep needs a base scene (with axes) or scenes",
        ));
    }
    let has_sep = axes.iter().any(|(n, _)| SEPARATION_AXES.contains(n));
    let mut points = Vec::new();
    let mut map_groups = Vec::new();
    if let Some(base) = &base {
        if map.is_some() && !has_sep && base.dipoles.len() > 2 {
            return Err(err("map", "the map needs a base with one or two dipoles"));
        }
        // Shared networks: one per group of non-separation axis values.
        let mut networks: BTreeMap<String, Option<Vec<[usize; 2]>>> = BTreeMap::new();
        let mut group_seen = BTreeMap::new();
        for flat in 0..total {
            let mut idx = flat;
            let mut picks = vec![0; axes.len()];
            for (a, (_, vals)) in axes.iter().enumerate().rev() {
                picks[a] = idx % vals.len();
                idx /= vals.len();
            }
            let mut spec = base.clone();
            let mut axmap = Map::new();
            let mut group = Map::new();
            for (a, (name, vals)) in axes.iter().enumerate() {
                let v = &vals[picks[a]];
                apply(&mut spec, base, name, v)
                    .map_err(|m| err(format!("axes.{name}[{}]", picks[a]), m))?;
                axmap.insert(name.to_string(), v.clone());
                if !SEPARATION_AXES.contains(name) {
                    group.insert(name.to_string(), v.clone());
                }
            }
            let fail = |e: SpecError| {
                let ax = axis_of_field(&e.field)
                    .map(|n| {
                        if n == "d_x" && !axes.iter().any(|(a, _)| *a == "d_x") {
                            axes.iter()
                                .map(|(a, _)| *a)
                                .find(|a| SEPARATION_AXES.contains(a))
                                .unwrap_or(n)
                        } else {
                            n
                        }
                    })
                    .filter(|n| axes.iter().any(|(a, _)| a == n));
                match ax {
                    Some(n) => {
                        let k = axes.iter().position(|(a, _)| *a == n).expect("present");
                        err(
                            format!("axes.{n}[{}]", picks[k]),
                            format!(
                                "point {flat} ({}): {}: {}",
                                Value::Object(axmap.clone()),
                                e.field,
                                e.message
                            ),
                        )
                    }
                    None => err(
                        format!("axes (point {flat})"),
                        format!(
                            "{}: {}: {}",
                            Value::Object(axmap.clone()),
                            e.field,
                            e.message
                        ),
                    ),
                }
            };
            spec.validate().map_err(fail)?;
            let gkey = Value::Object(group.clone()).to_string();
            if shared
                && (has_sep || map.is_some())
                && spec.network.removed_bonds.is_none()
                && spec.network.p < 1.0
            {
                let removed = networks.entry(gkey.clone()).or_insert_with(|| {
                    let pairs =
                        crate::placement::resolve_all(spec.network.size, &spec.dipoles[..1])
                            .expect("validated");
                    let (net, _) = crate::lattice::Network::build(&spec.network, &pairs);
                    Some(net.removed_bonds())
                });
                spec.network.removed_bonds = removed.clone();
                spec.validate().map_err(fail)?;
            }
            if map.is_some() && !group_seen.contains_key(&gkey) {
                group_seen.insert(gkey, ());
                map_groups.push(Point {
                    index: map_groups.len(),
                    axes: group,
                    spec: spec.clone(),
                });
            }
            points.push(Point {
                index: flat,
                axes: axmap,
                spec,
            });
        }
        if map.is_some() && !has_sep && scenes.is_empty() {
            // A map alone: the points are the map's networks, not scenes to solve.
            points.clear();
        }
    }
    for (k, s) in scenes.into_iter().enumerate() {
        let spec = spec::from_value(s).map_err(|e| prefix(&format!("scenes[{k}]"), e))?;
        let mut axmap = Map::new();
        axmap.insert("scene".into(), json!(k));
        points.push(Point {
            index: points.len(),
            axes: axmap,
            spec,
        });
    }
    for (i, p) in points.iter_mut().enumerate() {
        p.index = i;
    }
    Ok(Sweep {
        points,
        axis_order: axes.iter().map(|(n, _)| *n).collect(),
        observables,
        map,
        map_groups,
    })
}

/// Mean, sample standard deviation (n - 1) and count.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Stat {
    pub mean: f64,
    /// Absent with fewer than two values.
    pub std: Option<f64>,
    pub count: usize,
}

/// Statistics of the finite values.
pub fn stat(values: &[f64]) -> Option<Stat> {
    let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let std = (v.len() > 1)
        .then(|| (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt());
    Some(Stat {
        mean,
        std,
        count: v.len(),
    })
}

/// One row of the results table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Row {
    pub index: usize,
    pub axes: Map<String, Value>,
    pub spec_hash: String,
    pub converged: bool,
    /// Requested observables (null when not defined for this point).
    pub values: BTreeMap<String, Option<f64>>,
    /// How each sub-solve was obtained.
    pub solves: Vec<SolveRecord>,
    pub wall_ms: f64,
}

/// Ensemble over seeds of one non-seed point.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Ensemble {
    pub axes: Map<String, Value>,
    /// Row indices of the members.
    pub rows: Vec<usize>,
    pub seeds: Vec<u64>,
    pub values: BTreeMap<String, Option<Stat>>,
}

/// Linear against nonlinear `E_int` at the same offset on the same network:
/// a map entry against a nonlinear row (`source: "map"`), or a linear row
/// against a nonlinear row of the same scene but for the solver
/// (`source: "row"`).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LinearCheck {
    pub source: &'static str,
    /// Map group (map checks).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub group: Option<usize>,
    /// The linear row (row checks).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub linear_row: Option<usize>,
    pub d_x: i64,
    pub d_y: i64,
    /// The nonlinear row.
    pub row: usize,
    pub method: &'static str,
    pub e_int_linear: f64,
    pub e_int_nonlinear: f64,
    /// `|lin - nonlin| / |nonlin|`.
    pub relative_difference: f64,
    /// The third-order linear value and its difference (order 3 only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub e_int_linear_corrected: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub relative_difference_corrected: Option<f64>,
}

fn check(
    linear: (f64, Option<f64>),
    nonlinear: f64,
    row: &Row,
    p: &Point,
    off: &OffsetSpec,
) -> LinearCheck {
    let rel = |e: f64| (e - nonlinear).abs() / nonlinear.abs().max(1e-300);
    LinearCheck {
        source: "map",
        group: None,
        linear_row: None,
        d_x: off.d_x,
        d_y: off.d_y,
        row: row.index,
        method: p.spec.solver.method.name(),
        e_int_linear: linear.0,
        e_int_nonlinear: nonlinear,
        relative_difference: rel(linear.0),
        e_int_linear_corrected: linear.1,
        relative_difference_corrected: linear.1.map(rel),
    }
}

/// The sweep result document.
#[derive(Debug, Clone, Serialize)]
pub struct SweepResult {
    pub fibernet: Value,
    pub points: usize,
    pub axis_order: Vec<&'static str>,
    pub observables: Vec<String>,
    pub rows: Vec<Row>,
    pub ensembles: Vec<Ensemble>,
    pub cache: CacheStats,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub maps: Vec<map::InteractionMap>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub linear_vs_nonlinear: Vec<LinearCheck>,
    /// Whether every point ran (false when stopped).
    pub complete: bool,
    pub wall_ms: f64,
}

fn observable(r: &SceneResult, name: &str) -> Option<f64> {
    let i = r.interaction.as_ref();
    match name {
        "e_int" => i.map(|i| i.energy),
        "delta_n_tensile" => i.map(|i| i.delta_n.tensile as f64),
        "delta_n_compressive" => i.map(|i| i.delta_n.compressive as f64),
        "delta_n_ratio_tensile" => i.and_then(|i| i.delta_n_ratio.tensile),
        "delta_n_ratio_compressive" => i.and_then(|i| i.delta_n_ratio.compressive),
        "delta_d" => i.map(|i| i.delta_d),
        "distance" => i.map(|i| i.distance),
        "energy_elastic" => Some(r.energy.elastic),
        "energy_stretch" => Some(r.energy.stretch),
        "energy_bend" => Some(r.energy.bend),
        "energy_dipole" => Some(r.energy.dipole),
        "energy_total" => Some(r.energy.total),
        "n_tensile" => Some(r.clusters.tensile.n as f64),
        "n_compressive" => Some(r.clusters.compressive.n as f64),
        "rg_tensile" => r.clusters.tensile.rg,
        "rg_compressive" => r.clusters.compressive.rg,
        "decay_slope" => r.decay.as_ref().and_then(|d| d.slope),
        "e_int_corrected" => i.and_then(|i| i.energy_corrected),
        "energy_elastic_corrected" => r.energy_corrected.map(|e| e.elastic),
        "energy_dipole_corrected" => r.energy_corrected.map(|e| e.dipole),
        "energy_total_corrected" => r.energy_corrected.map(|e| e.total),
        _ => None,
    }
}

/// Progress of a study, reported to its observer between and within points.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct StudyProgress {
    pub points_done: usize,
    pub points: usize,
    /// Points being solved now (two at once where a core is free).
    pub points_running: usize,
    pub cache: CacheStats,
}

/// What the runner tells the outside (service: persist progress, read cancel).
pub trait StudyObserver {
    /// Within a solve: `Flow::Stop` stops the study.
    fn solve_progress(&mut self, p: &Progress) -> Flow;
    /// After each point.
    fn point_done(&mut self, p: &StudyProgress);
    /// Before each point.
    fn point_started(&mut self, _: &StudyProgress) {}
}

/// No-op study observer.
pub struct Quiet;

impl StudyObserver for Quiet {
    fn solve_progress(&mut self, _: &Progress) -> Flow {
        Flow::Continue
    }
    fn point_done(&mut self, _: &StudyProgress) {}
}

/// A point's solve observer: the study's, shared by the points running.
struct Bridge<'a, 'o> {
    inner: &'a Mutex<&'o mut (dyn StudyObserver + Send)>,
    stopped: bool,
}

impl Observer for Bridge<'_, '_> {
    fn progress(&mut self, p: &Progress) -> Flow {
        let f = self
            .inner
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .solve_progress(p);
        if f == Flow::Stop {
            self.stopped = true;
        }
        f
    }
}

/// Marks a point ended when dropped (see [`cache::Store::ended`]); in a
/// panic, stops the study too.
struct Ending<'a> {
    store: &'a cache::Store,
    point: usize,
    complete: &'a AtomicBool,
}

impl Drop for Ending<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.complete.store(false, Ordering::SeqCst);
            self.store.stop();
        }
        self.store.ended(self.point);
    }
}

/// Runs a sweep: every point through one shared [`cache::Store`], then the
/// maps; its points on up to [`crate::pair::cores`] threads at once
/// ([`run_with`]).
pub fn run(sweep: &Sweep, obs: &mut (dyn StudyObserver + Send)) -> SweepResult {
    run_with(sweep, obs, crate::pair::cores())
}

/// [`run`] with up to `threads` points at once. A thread beyond the first
/// takes a point only while fewer than `threads` threads of work run in the
/// process ([`crate::pair::busy`]: in the service other workers may be
/// running jobs), so a sweep fills idle workers' cores and yields them,
/// point by point, to the jobs that come. Each solve then runs on one
/// thread: a point more gains more than `pair`'s helper does. No more
/// points run at once than the memory available holds ([`memory_threads`]).
pub fn run_with(
    sweep: &Sweep,
    obs: &mut (dyn StudyObserver + Send),
    threads: usize,
) -> SweepResult {
    let held = crate::pair::available_memory().map_or(threads, |m| memory_threads(sweep, m));
    if held < threads {
        tracing::info!(
            threads,
            held,
            "sweep points at once capped by the memory available"
        );
    }
    run_on(sweep, obs, threads.min(held), true).0
}

/// How many of the sweep's largest points `available` bytes hold at once
/// (at least one).
fn memory_threads(sweep: &Sweep, available: u64) -> usize {
    let most = sweep
        .points
        .iter()
        .chain(&sweep.map_groups)
        .map(|p| scene::memory_estimate(&p.spec))
        .max()
        .unwrap_or(1);
    ((available / most) as usize).max(1)
}

/// [`run_with`], the gate optional (`gate`); also returns the points the
/// threads beyond the first ran.
fn run_on(
    sweep: &Sweep,
    obs: &mut (dyn StudyObserver + Send),
    threads: usize,
    gate: bool,
) -> (SweepResult, usize) {
    let t0 = Instant::now();
    let store = Arc::new(cache::Store::default());
    let points = sweep.points.len() + sweep.map_groups.len();
    let next = AtomicUsize::new(0);
    // Points are taken, and their keys registered, one at a time, in order.
    let claim = Mutex::new(());
    let rows = Mutex::new(Vec::with_capacity(sweep.points.len()));
    let running = AtomicUsize::new(0);
    let complete = AtomicBool::new(true);
    let extra_points = AtomicUsize::new(0);
    let obs = Mutex::new(obs);
    // Takes points in index order until none is left or the study stops
    // (`extra`: on a thread beyond the first).
    let work = |extra: bool| loop {
        if extra && gate {
            while crate::pair::busy() >= threads {
                if next.load(Ordering::SeqCst) >= sweep.points.len()
                    || !complete.load(Ordering::SeqCst)
                {
                    return;
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
        }
        let taken = {
            let _one = claim.lock().unwrap_or_else(|e| e.into_inner());
            sweep
                .points
                .get(next.fetch_add(1, Ordering::SeqCst))
                .map(|p| {
                    let built = scene::build_network(&p.spec);
                    // (On one thread too: then no point waits, and the
                    // lookup of a key's owner is one map lookup.)
                    store.register(p.index, cache::asks(&p.spec, &built.0, &built.2));
                    (p, built)
                })
        };
        let Some((point, built)) = taken else {
            return;
        };
        let _busy = extra.then(crate::pair::Busy::enter);
        // The point ends however it ends: a panic stops the study, and no
        // point waits for this one's solves any more.
        let _ending = Ending {
            store: &store,
            point: point.index,
            complete: &complete,
        };
        if !complete.load(Ordering::SeqCst) {
            return;
        }
        // Each snapshot is taken under the observer's lock, so none is
        // reported after a later one.
        let report = |start: bool| {
            let mut o = obs.lock().unwrap_or_else(|e| e.into_inner());
            let running = if start {
                running.fetch_add(1, Ordering::SeqCst) + 1
            } else {
                running.fetch_sub(1, Ordering::SeqCst) - 1
            };
            let progress = StudyProgress {
                points_done: rows.lock().unwrap_or_else(|e| e.into_inner()).len(),
                points,
                points_running: running,
                cache: store.stats(),
            };
            if start {
                o.point_started(&progress);
            } else {
                o.point_done(&progress);
            }
        };
        report(true);
        let tp = Instant::now();
        let mut cache = SolveCache::on(store.clone(), point.index);
        let mut bridge = Bridge {
            inner: &obs,
            stopped: false,
        };
        let out = scene::run_built(&point.spec, built, &mut bridge, &mut cache);
        if bridge.stopped {
            running.fetch_sub(1, Ordering::SeqCst);
            complete.store(false, Ordering::SeqCst);
            store.stop();
            return;
        }
        if extra {
            extra_points.fetch_add(1, Ordering::SeqCst);
        }
        let r = &out.result;
        let converged = r.solver.converged && r.interaction.as_ref().is_none_or(|i| i.converged);
        rows.lock().unwrap_or_else(|e| e.into_inner()).push(Row {
            index: point.index,
            axes: point.axes.clone(),
            spec_hash: point.spec.hash(),
            converged,
            values: sweep
                .observables
                .iter()
                .map(|o| (o.clone(), observable(r, o)))
                .collect(),
            solves: cache.records,
            wall_ms: tp.elapsed().as_secs_f64() * 1e3,
        });
        report(false);
    };
    std::thread::scope(|s| {
        let _busy = crate::pair::Busy::enter();
        for _ in 1..threads.min(sweep.points.len()) {
            s.spawn(|| work(true));
        }
        work(false);
    });
    let obs = obs.into_inner().unwrap_or_else(|e| e.into_inner());
    let mut rows = rows.into_inner().unwrap_or_else(|e| e.into_inner());
    rows.sort_by_key(|r| r.index);
    let complete = complete.into_inner();
    let mut progress = StudyProgress {
        points_done: rows.len(),
        points,
        points_running: 0,
        cache: store.stats(),
    };
    let mut maps = Vec::new();
    if let Some(m) = &sweep.map {
        for g in &sweep.map_groups {
            if !complete {
                break;
            }
            let order = m.order.or(g.spec.solver.order).unwrap_or(1);
            progress.points_running = 1;
            obs.point_started(&progress);
            maps.push(map::interaction_map(g, m.radius, order));
            progress.points_running = 0;
            progress.points_done += 1;
            obs.point_done(&progress);
        }
    }
    let linear_vs_nonlinear = compare(sweep, &rows, &maps);
    let result = SweepResult {
        fibernet: json!({ "version": crate::VERSION, "kind": "sweep" }),
        points: sweep.points.len(),
        axis_order: sweep.axis_order.clone(),
        observables: sweep.observables.clone(),
        ensembles: ensembles(sweep, &rows),
        rows,
        cache: store.stats(),
        maps,
        linear_vs_nonlinear,
        complete,
        wall_ms: t0.elapsed().as_secs_f64() * 1e3,
    };
    (result, extra_points.into_inner())
}

/// Groups rows by every axis but `seed` (only when a seed axis is given).
pub fn ensembles(sweep: &Sweep, rows: &[Row]) -> Vec<Ensemble> {
    if !sweep.axis_order.contains(&"seed") {
        return Vec::new();
    }
    let mut order: Vec<String> = Vec::new();
    let mut groups: BTreeMap<String, Ensemble> = BTreeMap::new();
    for r in rows {
        let mut axes = r.axes.clone();
        let Some(seed) = axes.remove("seed") else {
            continue;
        };
        let key = Value::Object(axes.clone()).to_string();
        let e = groups.entry(key.clone()).or_insert_with(|| {
            order.push(key.clone());
            Ensemble {
                axes,
                rows: Vec::new(),
                seeds: Vec::new(),
                values: BTreeMap::new(),
            }
        });
        e.rows.push(r.index);
        e.seeds.push(seed.as_u64().unwrap_or(0));
    }
    order
        .into_iter()
        .map(|k| {
            let mut e = groups.remove(&k).expect("grouped");
            for o in &sweep.observables {
                let vals: Vec<f64> = e
                    .rows
                    .iter()
                    .filter_map(|&i| rows.iter().find(|r| r.index == i))
                    .filter_map(|r| r.values.get(o).copied().flatten())
                    .collect();
                e.values.insert(o.clone(), stat(&vals));
            }
            e
        })
        .collect()
}

/// Linear map values against the nonlinear rows at the same offset.
fn compare(sweep: &Sweep, rows: &[Row], maps: &[map::InteractionMap]) -> Vec<LinearCheck> {
    let mut out = Vec::new();
    for m in maps {
        let g = &sweep.map_groups[m.group];
        for r in rows {
            let p = &sweep.points[r.index];
            if p.spec.solver.method == spec::Method::Linear {
                continue;
            }
            let same_group = g.axes.iter().all(|(k, v)| p.axes.get(k) == Some(v));
            let Some(off) = p.spec.dipoles.get(1).and_then(|d| d.offset.as_ref()) else {
                continue;
            };
            if !same_group || off.perpendicular != m.perpendicular {
                continue;
            }
            let entry = m
                .entries
                .iter()
                .find(|e| e.d_x == off.d_x && e.d_y == off.d_y);
            let (Some(e), Some(Some(nl))) = (entry, r.values.get("e_int")) else {
                continue;
            };
            let Some(lin) = e.e_int else {
                continue;
            };
            let mut c = check((lin, e.e_int_corrected), *nl, r, p, off);
            c.group = Some(m.group);
            out.push(c);
        }
    }
    // Linear rows against nonlinear rows of the same scene.
    let strip = |p: &Point| {
        let mut s = p.spec.clone();
        s.solver = Default::default();
        s
    };
    for lr in rows {
        let lp = &sweep.points[lr.index];
        let Some(Some(lin)) = lr.values.get("e_int") else {
            continue;
        };
        if lp.spec.solver.method != spec::Method::Linear {
            continue;
        }
        let Some(off) = lp.spec.dipoles.get(1).and_then(|d| d.offset.as_ref()) else {
            continue;
        };
        let bare = strip(lp);
        for r in rows {
            let p = &sweep.points[r.index];
            if p.spec.solver.method == spec::Method::Linear || strip(p) != bare {
                continue;
            }
            let Some(Some(nl)) = r.values.get("e_int") else {
                continue;
            };
            let corr = lr.values.get("e_int_corrected").copied().flatten();
            let mut c = check((*lin, corr), *nl, r, p, off);
            c.source = "row";
            c.linear_row = Some(lr.index);
            out.push(c);
        }
    }
    out
}

/// Pretty JSON of a sweep result.
pub fn to_json(r: &SweepResult) -> String {
    serde_json::to_string_pretty(r).expect("sweep result serialises")
}

fn csv_cell(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Null => String::new(),
        other => other.to_string().replace(',', ";"),
    }
}

/// The rows as CSV: `index`, the axes, `converged`, the observables, then
/// how many sub-solves were solved and reused, and the point's spec hash.
pub fn to_csv(r: &SweepResult) -> String {
    rows_csv(&serde_json::to_value(r).expect("serialises"))
}

/// The ensembles as CSV: the non-seed axes, `seeds`, then `_mean`, `_std`
/// and `_count` of every observable.
pub fn ensembles_csv(r: &SweepResult) -> String {
    ensembles_csv_of(&serde_json::to_value(r).expect("serialises"))
}

fn strings(v: &Value) -> Vec<String> {
    v.as_array()
        .map(|a| {
            a.iter()
                .filter_map(|x| x.as_str().map(str::to_string))
                .collect()
        })
        .unwrap_or_default()
}

fn num_cell(v: &Value) -> String {
    v.as_f64().map(|x| format!("{x:e}")).unwrap_or_default()
}

/// [`to_csv`] of a stored sweep result document.
pub fn rows_csv(doc: &Value) -> String {
    let mut axes = strings(&doc["axis_order"]);
    let rows = doc["rows"].as_array().cloned().unwrap_or_default();
    if rows.iter().any(|r| r["axes"].get("scene").is_some()) {
        axes.push("scene".into());
    }
    let obs = strings(&doc["observables"]);
    let mut s = String::from("index,");
    for a in &axes {
        s.push_str(a);
        s.push(',');
    }
    s.push_str("converged");
    for o in &obs {
        s.push(',');
        s.push_str(o);
    }
    s.push_str(",solved,reused,spec_hash\n");
    for row in &rows {
        s.push_str(&row["index"].to_string());
        for a in &axes {
            s.push(',');
            s.push_str(&csv_cell(&row["axes"][a.as_str()]));
        }
        s.push(',');
        s.push_str(&row["converged"].to_string());
        for o in &obs {
            s.push(',');
            s.push_str(&num_cell(&row["values"][o.as_str()]));
        }
        let solves = row["solves"].as_array().cloned().unwrap_or_default();
        let solved = solves.iter().filter(|x| x["source"] == "solved").count();
        s.push_str(&format!(
            ",{solved},{},{}\n",
            solves.len() - solved,
            row["spec_hash"].as_str().unwrap_or("")
        ));
    }
    s
}

/// [`ensembles_csv`] of a stored sweep result document.
pub fn ensembles_csv_of(doc: &Value) -> String {
    let axes: Vec<String> = strings(&doc["axis_order"])
        .into_iter()
        .filter(|a| a != "seed")
        .collect();
    let obs = strings(&doc["observables"]);
    let mut s = axes.join(",");
    if !axes.is_empty() {
        s.push(',');
    }
    s.push_str("seeds");
    for o in &obs {
        s.push_str(&format!(",{o}_mean,{o}_std,{o}_count"));
    }
    s.push('\n');
    for e in doc["ensembles"].as_array().cloned().unwrap_or_default() {
        for a in &axes {
            s.push_str(&csv_cell(&e["axes"][a.as_str()]));
            s.push(',');
        }
        s.push_str(&e["seeds"].as_array().map_or(0, |a| a.len()).to_string());
        for o in &obs {
            let st = &e["values"][o.as_str()];
            s.push_str(&format!(
                ",{},{},{}",
                num_cell(&st["mean"]),
                num_cell(&st["std"]),
                st["count"].as_u64().unwrap_or(0)
            ));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stat_by_hand() {
        let s = stat(&[1.0, 2.0, 4.0]).unwrap();
        assert!((s.mean - 7.0 / 3.0).abs() < 1e-15);
        let var = ((1.0f64 - 7.0 / 3.0).powi(2)
            + (2.0f64 - 7.0 / 3.0).powi(2)
            + (4.0f64 - 7.0 / 3.0).powi(2))
            / 2.0;
        assert!((s.std.unwrap() - var.sqrt()).abs() < 1e-15);
        assert_eq!(s.count, 3);
        assert_eq!(stat(&[5.0]).unwrap().std, None);
        assert!(stat(&[]).is_none());
    }

    /// The result as JSON without its wall times.
    fn timeless(r: &SweepResult) -> Value {
        let mut v = serde_json::to_value(r).unwrap();
        v.as_object_mut().unwrap().remove("wall_ms");
        for row in v["rows"].as_array_mut().unwrap() {
            row.as_object_mut().unwrap().remove("wall_ms");
        }
        v
    }

    /// Points run on two or four threads give the very result of one
    /// thread: the same numbers, and every shared solve made by the same
    /// point (the first to ask), on diluted networks (one "dipole 1 alone"
    /// per seed) and on a full lattice (translated lone solves). Four
    /// threads on a two-core machine still interleave their points.
    #[test]
    fn points_on_more_threads_give_one_threads_result() {
        let base = |p: f64| {
            json!({ "network": { "size": 16, "p": p, "kappa_tilde": 1e-4 },
                    "dipoles": [ { "center": 134 } ] })
        };
        for (p, axes) in [
            (0.85, json!({ "seed": [1, 2], "d_x": [4, 5, 6] })),
            (1.0, json!({ "force": [0.2, 0.4], "d_x": [4, 5, 6] })),
        ] {
            let sweep = from_value(json!({ "base": base(p), "axes": axes })).unwrap();
            let mut log = Log::default();
            let (one, _) = run_on(&sweep, &mut log, 1, false);
            assert!(one.cache.cache_hits > 0, "p = {p}: nothing shared");
            let mut logs = vec![(1, log)];
            for threads in [2, 4] {
                let mut log = Log::default();
                let (more, extra) = run_on(&sweep, &mut log, threads, false);
                assert!(extra > 0, "p = {p}: no thread but the first ran a point");
                assert_eq!(
                    timeless(&one),
                    timeless(&more),
                    "p = {p}, {threads} threads"
                );
                logs.push((threads, log));
            }
            // Progress: points done never falls and ends at all of them;
            // points running says how many threads were solving.
            for (threads, log) in &logs {
                let done: Vec<usize> = log.0.iter().map(|p| p.points_done).collect();
                assert!(done.windows(2).all(|w| w[0] <= w[1]), "{done:?}");
                assert_eq!(done.last(), Some(&sweep.points.len()));
                let most = log.0.iter().map(|p| p.points_running).max().unwrap();
                let want = if *threads == 4 {
                    2..=4
                } else {
                    *threads..=*threads
                };
                assert!(want.contains(&most), "p = {p}: {most} running");
            }
        }
    }

    /// The largest point decides how many points the memory holds at
    /// once: 8 KB a node and 16 MB, twice for an interaction scene.
    #[test]
    fn points_at_once_are_as_many_as_the_memory_holds() {
        let scene = |l: usize| json!({ "network": { "size": l }, "dipoles": [ { "center": l * l / 2 + l / 2 } ] });
        let mixed: Sweep = from_value(json!({ "base": scene(16), "axes": { "force": [0.2, 0.4] },
                                              "scenes": [ scene(64), scene(32) ] }))
        .unwrap();
        let l64 = (16 << 20) + 8192 * 64 * 64;
        assert_eq!(memory_threads(&mixed, 10 * l64), 10);
        assert_eq!(memory_threads(&mixed, 10 * l64 - 1), 9);
        assert_eq!(memory_threads(&mixed, 1), 1);
        let pairs: Sweep = from_value(json!({ "base": {
            "network": { "size": 16 }, "interaction": true,
            "dipoles": [ { "center": 134 }, { "offset": { "of": 0, "d_x": 4 } } ] },
            "axes": { "force": [0.2, 0.4] } }))
        .unwrap();
        let pair16 = 2 * ((16 << 20) + 8192 * 16 * 16);
        assert_eq!(memory_threads(&pairs, 7 * pair16), 7);
        assert_eq!(memory_threads(&pairs, 7 * pair16 - 1), 6);
    }

    /// While other work fills the threads a sweep may use (jobs on other
    /// workers), it takes no thread beyond its first.
    #[test]
    fn more_threads_wait_while_the_workers_are_busy() {
        let sweep = from_value(json!({
            "base": { "network": { "size": 16 }, "dipoles": [ { "center": 134 } ] },
            "axes": { "force": [0.1, 0.2, 0.3, 0.4] }
        }))
        .unwrap();
        for threads in [2, 4] {
            let jobs: Vec<_> = (1..threads).map(|_| crate::pair::Busy::enter()).collect();
            let (r, extra) = run_on(&sweep, &mut Quiet, threads, true);
            drop(jobs);
            assert_eq!(extra, 0, "{threads} threads");
            assert_eq!(r.rows.len(), 4);
            assert!(r.complete);
        }
    }

    /// A point that panics stops the study and ends, so that no other
    /// point waits for its solves.
    #[test]
    fn a_panicking_point_ends_and_stops_the_study() {
        let store = cache::Store::default();
        store.register(0, vec!["a".into()]);
        let complete = AtomicBool::new(true);
        let r = std::panic::catch_unwind(|| {
            let _ending = Ending {
                store: &store,
                point: 0,
                complete: &complete,
            };
            panic!("a point's solve");
        });
        assert!(r.is_err());
        assert!(!complete.load(Ordering::SeqCst));
        assert!(!store.waits("a", 1));
        assert!(!store.waits("b", 1));
    }

    /// Every progress report, starts and ends alike.
    #[derive(Default)]
    struct Log(Vec<StudyProgress>);

    impl StudyObserver for Log {
        fn solve_progress(&mut self, _: &Progress) -> Flow {
            Flow::Continue
        }
        fn point_done(&mut self, p: &StudyProgress) {
            self.0.push(*p);
        }
        fn point_started(&mut self, p: &StudyProgress) {
            self.0.push(*p);
        }
    }
}
