//! The plots of one sweep, drawn from its result document (and its spec, for
//! the base scene) exactly as the service stores them: `E_int` against
//! separation, cluster `N` and `Rg` against force, and the linear-response
//! interaction map as a heat map. Like [`super::job`] it reads through
//! `serde_json::Value`: a sweep without the data for a plot has no such
//! plot, and [`SweepDocs::picture`] says why.
//!
//! Where a sweep has a `seed` axis the points are its ensembles (mean, error
//! bars of one sample standard deviation over seeds), else its rows. The
//! axes a plot does not draw along (say `p` in a `p` x separation sweep)
//! split the points into one labelled series per value.

use serde_json::{Map, Value};

use super::plots::{self, ClusterPoint, Group};
use super::svg::value;
use crate::placement;
use crate::spec::OffsetSpec;

/// Every picture a sweep can have, by name (`NAME.svg`).
pub const PICTURES: [&str; 3] = ["interaction", "clusters", "map"];

/// A point of the interaction plot: `(d, E_int mean, std)`.
type SeparationPoint = (f64, f64, f64);

/// Axes that place dipole 1 (drawn along by the interaction plot).
const SEPARATION_AXES: [&str; 3] = ["d_x", "d_y", "separation"];

/// Picture settings from a query string.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SweepQuery {
    /// `tensile` (default) or `compressive`, for the cluster-size plot.
    pub kind: Option<String>,
    /// Which interaction map (network group), default 0.
    pub map: Option<usize>,
    /// PNG scale.
    pub scale: Option<f64>,
}

impl SweepQuery {
    /// Parses `kind=compressive&map=1&scale=2`; unknown keys and bad values
    /// are ignored.
    pub fn parse(q: &str) -> SweepQuery {
        let mut out = SweepQuery::default();
        for pair in q.split('&') {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            match k {
                "kind" => out.kind = Some(v.to_string()),
                "map" => out.map = v.parse().ok(),
                "scale" => out.scale = v.parse().ok().filter(|x: &f64| x.is_finite() && *x > 0.0),
                _ => {}
            }
        }
        out
    }

    fn kind(&self) -> &'static str {
        match self.kind.as_deref() {
            Some("compressive") => "compressive",
            _ => "tensile",
        }
    }
}

/// The documents of a sweep that has results.
#[derive(Debug, Clone)]
pub struct SweepDocs {
    pub result: Value,
    /// The sweep spec (may be `Null`).
    pub spec: Value,
}

fn f64_of(v: &Value) -> Option<f64> {
    v.as_f64().filter(|x| x.is_finite())
}

fn label_of(axes: &Map<String, Value>) -> String {
    axes.iter()
        .map(|(k, v)| match v.as_f64() {
            Some(x) => format!("{k} = {}", value(x)),
            None => format!("{k} = {}", v.to_string().trim_matches('"')),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// One plotted entry: a row or an ensemble.
struct Entry<'a> {
    axes: &'a Map<String, Value>,
    /// Observable -> (mean or value, std).
    values: &'a Map<String, Value>,
    ensemble: bool,
}

impl Entry<'_> {
    fn get(&self, name: &str) -> Option<(f64, Option<f64>)> {
        let v = self.values.get(name)?;
        if self.ensemble {
            Some((f64_of(&v["mean"])?, f64_of(&v["std"])))
        } else {
            Some((f64_of(v)?, None))
        }
    }
}

impl SweepDocs {
    /// From the stored documents.
    pub fn from_json(result: &str, spec: Option<&str>) -> Result<SweepDocs, String> {
        let result: Value =
            serde_json::from_str(result).map_err(|e| format!("sweep result document: {e}"))?;
        if !result.is_object() {
            return Err("sweep result document is not an object".into());
        }
        let spec = spec
            .and_then(|s| serde_json::from_str(s).ok())
            .unwrap_or(Value::Null);
        Ok(SweepDocs { result, spec })
    }

    fn axis_order(&self) -> Vec<&str> {
        self.result["axis_order"]
            .as_array()
            .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
            .unwrap_or_default()
    }

    fn observables(&self) -> Vec<&str> {
        self.result["observables"]
            .as_array()
            .map(|a| a.iter().filter_map(|v| v.as_str()).collect())
            .unwrap_or_default()
    }

    /// Ensembles when the sweep has a seed axis, else rows.
    fn entries(&self) -> Vec<Entry<'_>> {
        static EMPTY: std::sync::OnceLock<Map<String, Value>> = std::sync::OnceLock::new();
        let empty = EMPTY.get_or_init(Map::new);
        let ens = self.result["ensembles"]
            .as_array()
            .filter(|a| !a.is_empty());
        let (list, ensemble) = match ens {
            Some(a) => (a, true),
            None => match self.result["rows"].as_array() {
                Some(a) => (a, false),
                None => return Vec::new(),
            },
        };
        list.iter()
            .map(|e| Entry {
                axes: e["axes"].as_object().unwrap_or(empty),
                values: e["values"].as_object().unwrap_or(empty),
                ensemble,
            })
            .collect()
    }

    /// The network size of the base scene, when known.
    fn size(&self) -> Option<u64> {
        self.spec.pointer("/base/network/size")?.as_u64()
    }

    fn title(&self, what: &str) -> String {
        let mut t = what.to_string();
        if let Some(l) = self.size() {
            t.push_str(&format!(" — L = {l}"));
        }
        if let Some(n) = self
            .result
            .pointer("/ensembles/0/seeds")
            .and_then(|s| s.as_array())
            .map(|s| s.len())
            .filter(|n| *n > 1)
        {
            t.push_str(&format!(", {n} seeds"));
        }
        if self.result["complete"] == false {
            t.push_str(" (partial)");
        }
        t
    }

    /// The separation of dipole 1 from dipole 0 of an entry: the
    /// `distance` observable, else the offset from the axes (with the base
    /// scene's dipole-1 offset for the axes not swept).
    fn distance(&self, e: &Entry) -> Option<f64> {
        if let Some((d, _)) = e.get("distance") {
            return Some(d);
        }
        if !SEPARATION_AXES.iter().any(|a| e.axes.contains_key(*a)) {
            return None;
        }
        let base = self.spec.pointer("/base/dipoles/1/offset");
        let int = |v: Option<&Value>| v.and_then(|v| v.as_i64());
        let mut off = OffsetSpec {
            of: 0,
            d_x: int(base.and_then(|b| b.get("d_x"))).unwrap_or(0),
            d_y: int(base.and_then(|b| b.get("d_y"))).unwrap_or(0),
            perpendicular: base
                .and_then(|b| b.get("perpendicular"))
                .and_then(|v| v.as_bool())
                .unwrap_or(false),
        };
        if let Some(x) = int(e.axes.get("d_x")) {
            off.d_x = x;
        }
        if let Some(y) = int(e.axes.get("d_y")) {
            off.d_y = y;
        }
        if let Some(s) = e.axes.get("separation").and_then(|s| s.as_array()) {
            off.d_x = int(s.first())?;
            off.d_y = int(s.get(1))?;
        }
        let v = placement::offset_vector(&off);
        Some(v[0].hypot(v[1]))
    }

    /// Groups entries by their axes other than `drop` (and `seed`, `scene`).
    fn groups<'a, P>(
        &self,
        entries: &'a [Entry<'a>],
        drop: &[&str],
        point: impl Fn(&Entry<'a>) -> Option<P>,
    ) -> Vec<Group<P>> {
        let mut out: Vec<(Value, Group<P>)> = Vec::new();
        for e in entries {
            let Some(p) = point(e) else { continue };
            let key: Map<String, Value> = e
                .axes
                .iter()
                .filter(|(k, _)| !drop.contains(&k.as_str()) && *k != "seed" && *k != "scene")
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect();
            let kv = Value::Object(key.clone());
            match out.iter_mut().find(|(k, _)| *k == kv) {
                Some((_, g)) => g.points.push(p),
                None => out.push((
                    kv,
                    Group {
                        label: label_of(&key),
                        points: vec![p],
                    },
                )),
            }
        }
        let mut groups: Vec<Group<P>> = out.into_iter().map(|(_, g)| g).collect();
        if groups.len() == 1 {
            groups[0].label.clear();
        }
        groups
    }

    fn unconverged_note(&self) -> Vec<String> {
        let n = self.result["rows"]
            .as_array()
            .map(|r| r.iter().filter(|r| r["converged"] == false).count())
            .unwrap_or(0);
        if n > 0 {
            vec![format!("{n} row(s) not converged")]
        } else {
            vec![]
        }
    }

    fn interaction_groups(&self) -> Result<Vec<Group<SeparationPoint>>, String> {
        if !self.observables().contains(&"e_int") {
            return Err("its observables do not include e_int".into());
        }
        let entries = self.entries();
        let groups = self.groups(&entries, &SEPARATION_AXES, |e| {
            let (m, s) = e.get("e_int")?;
            Some((self.distance(e)?, m, s.unwrap_or(0.0)))
        });
        if groups.is_empty() {
            return Err("no point has both E_int and a separation".into());
        }
        Ok(groups)
    }

    fn cluster_groups(&self, kind: &str) -> Result<Vec<Group<ClusterPoint>>, String> {
        if !self.axis_order().contains(&"force") {
            return Err("it has no force axis".into());
        }
        let (n_name, rg_name) = (format!("n_{kind}"), format!("rg_{kind}"));
        let obs = self.observables();
        if !obs.contains(&n_name.as_str()) && !obs.contains(&rg_name.as_str()) {
            return Err(format!(
                "its observables include neither {n_name} nor {rg_name}"
            ));
        }
        let entries = self.entries();
        let groups = self.groups(&entries, &["force"], |e| {
            let force = f64_of(e.axes.get("force")?)?;
            let n = e.get(&n_name);
            let rg = e.get(&rg_name);
            if n.is_none() && rg.is_none() {
                return None;
            }
            Some(ClusterPoint {
                force,
                n: n.map_or(f64::NAN, |v| v.0),
                n_std: n.and_then(|v| v.1),
                rg: rg.map_or(f64::NAN, |v| v.0),
                rg_std: rg.and_then(|v| v.1),
            })
        });
        if groups.is_empty() {
            return Err(format!("no point has {n_name} or {rg_name}"));
        }
        Ok(groups)
    }

    /// Number of interaction maps (network groups).
    pub fn maps(&self) -> usize {
        self.result["maps"].as_array().map_or(0, |m| m.len())
    }

    /// The names of the pictures this sweep has.
    pub fn available(&self) -> Vec<&'static str> {
        PICTURES
            .iter()
            .copied()
            .filter(|n| match *n {
                "interaction" => self.interaction_groups().is_ok(),
                "clusters" => self.cluster_groups("tensile").is_ok(),
                "map" => self.maps() > 0,
                _ => false,
            })
            .collect()
    }

    /// One picture by name, or why this sweep does not have it.
    pub fn picture(&self, name: &str, q: &SweepQuery) -> Result<String, String> {
        match name {
            "interaction" => {
                let groups = self.interaction_groups()?;
                Ok(plots::interaction_plot_groups(
                    &groups,
                    &self.title("E_int against separation"),
                    &self.unconverged_note(),
                ))
            }
            "clusters" => {
                let kind = q.kind();
                let groups = self.cluster_groups(kind)?;
                Ok(plots::cluster_size_plot_groups(
                    &groups,
                    &self.title(&format!("{kind} cluster size against force")),
                    &self.unconverged_note(),
                ))
            }
            "map" => {
                let maps = self.result["maps"].as_array().filter(|m| !m.is_empty());
                let Some(maps) = maps else {
                    return Err("it has no interaction map (its spec has no `map`)".into());
                };
                let k = q.map.unwrap_or(0);
                let m = maps.get(k).ok_or_else(|| {
                    format!("it has {} interaction map(s), not map {k}", maps.len())
                })?;
                Ok(self.heat_map(m))
            }
            _ => Err(format!("there is no sweep picture called {name}")),
        }
    }

    fn heat_map(&self, m: &Value) -> String {
        let entries = m["entries"].as_array().cloned().unwrap_or_default();
        let cell = |e: &Value| Some((e["d_x"].as_i64()?, e["d_y"].as_i64()?));
        let mut xs: Vec<i64> = entries
            .iter()
            .filter_map(|e| cell(e).map(|c| c.0))
            .collect();
        let mut ys: Vec<i64> = entries
            .iter()
            .filter_map(|e| cell(e).map(|c| c.1))
            .collect();
        xs.sort_unstable();
        xs.dedup();
        ys.sort_unstable();
        ys.dedup();
        let mut grid = vec![vec![None; xs.len()]; ys.len()];
        for e in &entries {
            let Some((x, y)) = cell(e) else { continue };
            let (Ok(i), Ok(j)) = (xs.binary_search(&x), ys.binary_search(&y)) else {
                continue;
            };
            grid[j][i] = f64_of(&e["e_int"]);
        }
        let mut what = format!(
            "interaction map (linear), radius {}",
            value(m["radius"].as_f64().unwrap_or(0.0))
        );
        if m["perpendicular"] == true {
            what.push_str(", perpendicular");
        }
        if let Some(axes) = m["axes"].as_object().filter(|a| !a.is_empty()) {
            what.push_str(&format!(", {}", label_of(axes)));
        }
        if m["singular"] == true {
            what.push_str(" (singular: unreliable)");
        }
        let f = |v: &[i64]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
        plots::heat_map(
            &f(&xs),
            &f(&ys),
            &grid,
            &self.title(&what),
            "d_x (lattice columns)",
            "d_y (lattice rows)",
            "E_int",
        )
    }
}
