//! The pictures of one job, drawn from its documents (the result JSON, the
//! strain field, the cluster node sets) exactly as the service stores and
//! serves them, so `fibernet solve --svg` and `GET /v1/jobs/{id}/*.svg` draw
//! the same picture. Reading through `serde_json::Value` keeps the pictures
//! working while the analyses' documents grow: a missing part means a
//! missing picture, never a failed request.

use serde_json::Value;

use super::maps::{self, DipoleMark, MapInput, NodeMapOptions, StrainMapOptions};
use super::plots::{self, DecayData, HistogramBin};
use crate::lattice::Lattice;

/// Every picture a job can have, by name (`NAME.svg`).
pub const PICTURES: [&str; 5] = ["strain", "clusters", "interaction", "decay", "histogram"];

/// The documents of a finished job.
#[derive(Debug, Clone)]
pub struct JobDocs {
    pub result: Value,
    pub lattice: Lattice,
    pub bonds: Vec<[usize; 2]>,
    pub eps: Vec<f64>,
    /// Displacement, 2 per node, when known (else the reference network
    /// is drawn).
    pub displacement: Option<Vec<f64>>,
    pub tensile: Vec<usize>,
    pub compressive: Vec<usize>,
    /// The clusters document (may carry the two-dipole node classes).
    pub clusters: Value,
    pub threshold: f64,
    pub dipoles: Vec<DipoleMark>,
}

/// Picture settings from a query string.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PictureQuery {
    /// Half-width of a window about the dipole centre, r0.
    pub zoom: Option<f64>,
    /// Colour-scale saturation strain.
    pub clip: Option<f64>,
    /// Quantile of `|eps|` the scale saturates at (default 0.95).
    pub quantile: Option<f64>,
    /// `tensile` or `compressive` for the class map (default tensile).
    pub kind: Option<String>,
    /// Map width in pixels.
    pub width: Option<f64>,
    /// `false`: draw the reference network even when the displacement is
    /// known.
    pub deformed: Option<bool>,
    /// PNG only: pixels per SVG unit (default 1, see [`super::png`]).
    pub scale: Option<f64>,
}

impl PictureQuery {
    /// Parses `zoom=8&clip=0.01&...`; unknown keys and bad values are ignored.
    pub fn parse(q: &str) -> PictureQuery {
        let mut out = PictureQuery::default();
        for pair in q.split('&') {
            let (k, v) = pair.split_once('=').unwrap_or((pair, ""));
            let f = v.parse::<f64>().ok().filter(|x| x.is_finite() && *x > 0.0);
            match k {
                "zoom" => out.zoom = f,
                "clip" => out.clip = f,
                "quantile" => out.quantile = f.filter(|q| *q <= 1.0),
                "width" => out.width = f.map(|w| w.clamp(200.0, 4000.0)),
                "scale" => out.scale = f,
                "kind" => out.kind = Some(v.to_string()),
                "deformed" => out.deformed = Some(!matches!(v, "0" | "false" | "no")),
                _ => {}
            }
        }
        out
    }
}

fn usize_list(v: Option<&Value>) -> Option<Vec<usize>> {
    v?.as_array()?
        .iter()
        .map(|x| x.as_u64().map(|n| n as usize))
        .collect()
}

impl JobDocs {
    /// From the stored documents. `clusters` may be absent (then the sets
    /// are computed from the strains with the spec's threshold).
    pub fn from_json(
        result: &str,
        strains: &str,
        clusters: Option<&str>,
    ) -> Result<JobDocs, String> {
        let result: Value =
            serde_json::from_str(result).map_err(|e| format!("result document: {e}"))?;
        let strains: Value =
            serde_json::from_str(strains).map_err(|e| format!("strains document: {e}"))?;
        let clusters: Value = match clusters {
            Some(c) => serde_json::from_str(c).map_err(|e| format!("clusters document: {e}"))?,
            None => Value::Null,
        };
        let bonds: Vec<[usize; 2]> = strains
            .get("bonds")
            .and_then(|b| b.as_array())
            .ok_or("strains document has no bonds")?
            .iter()
            .map(|p| {
                let a = p.get(0)?.as_u64()? as usize;
                let b = p.get(1)?.as_u64()? as usize;
                Some([a, b])
            })
            .collect::<Option<_>>()
            .ok_or("bad bond pair in the strains document")?;
        let eps: Vec<f64> = strains
            .get("eps")
            .and_then(|b| b.as_array())
            .ok_or("strains document has no eps")?
            .iter()
            .map(|x| x.as_f64())
            .collect::<Option<_>>()
            .ok_or("bad strain in the strains document")?;
        // Displacement: in the result when `analysis.fields` was asked for.
        let displacement = result
            .pointer("/fields/displacement")
            .and_then(|d| d.as_array())
            .and_then(|d| {
                let mut u = Vec::with_capacity(2 * d.len());
                for p in d {
                    u.push(p.get(0)?.as_f64()?);
                    u.push(p.get(1)?.as_f64()?);
                }
                Some(u)
            });
        JobDocs::new(result, bonds, eps, displacement, clusters)
    }

    /// From parsed parts.
    pub fn new(
        result: Value,
        bonds: Vec<[usize; 2]>,
        eps: Vec<f64>,
        displacement: Option<Vec<f64>>,
        clusters: Value,
    ) -> Result<JobDocs, String> {
        let l = result
            .pointer("/spec/network/size")
            .or_else(|| result.pointer("/network/size"))
            .and_then(|v| v.as_u64())
            .ok_or("result document has no network size")? as usize;
        let lattice = Lattice::new(l);
        let nodes = lattice.nodes();
        if bonds.len() != eps.len() {
            return Err("strains document: bonds and eps differ in length".into());
        }
        if bonds.iter().flatten().any(|&n| n >= nodes) {
            return Err("strains document: node index out of range".into());
        }
        let displacement = displacement.filter(|u| u.len() == 2 * nodes);
        let threshold = result
            .pointer("/spec/analysis/strain_threshold")
            .and_then(|v| v.as_f64())
            .unwrap_or(0.003);
        let dipoles = result
            .get("dipoles")
            .and_then(|d| d.as_array())
            .map(|a| {
                a.iter()
                    .enumerate()
                    .filter_map(|(k, d)| {
                        let n = usize_list(d.get("nodes"))?;
                        if n.len() != 2 || n.iter().any(|&i| i >= nodes) {
                            return None;
                        }
                        let force = d.get("force").and_then(|f| f.as_f64()).unwrap_or(0.4);
                        let kind = d
                            .get("kind")
                            .and_then(|f| f.as_str())
                            .map(String::from)
                            .or_else(|| {
                                result
                                    .pointer(&format!("/spec/dipoles/{k}/kind"))
                                    .and_then(|v| v.as_str())
                                    .map(String::from)
                            });
                        let sign = if kind.as_deref() == Some("extensile") {
                            -1.0
                        } else {
                            1.0
                        };
                        Some(DipoleMark {
                            nodes: [n[0], n[1]],
                            force,
                            sign,
                        })
                    })
                    .collect()
            })
            .unwrap_or_default();
        let (tensile, compressive) = match (
            usize_list(clusters.get("tensile")),
            usize_list(clusters.get("compressive")),
        ) {
            (Some(t), Some(c)) => (t, c),
            _ => maps::cluster_nodes(nodes, &bonds, &eps, threshold),
        };
        Ok(JobDocs {
            result,
            lattice,
            bonds,
            eps,
            displacement,
            tensile,
            compressive,
            clusters,
            threshold,
            dipoles,
        })
    }

    fn input(&self, q: &PictureQuery) -> MapInput<'_> {
        MapInput {
            lattice: self.lattice,
            bonds: &self.bonds,
            displacement: if q.deformed == Some(false) {
                None
            } else {
                self.displacement.as_deref()
            },
            dipoles: &self.dipoles,
        }
    }

    /// The two-dipole node classes, from the clusters document
    /// (`interaction.{tensile,compressive}.{common,gained,shielded}`) or
    /// the result.
    fn classes(&self, kind: &str) -> Option<[Vec<usize>; 3]> {
        let base = ["/interaction", "/interaction_sets", "/classes"]
            .iter()
            .find_map(|p| self.clusters.pointer(p))
            .or_else(|| self.result.pointer("/interaction/classes"))?;
        let k = base.get(kind)?;
        Some([
            usize_list(k.get("common"))?,
            usize_list(k.get("gained"))?,
            usize_list(k.get("shielded"))?,
        ])
    }

    /// The names of the pictures this job has.
    pub fn available(&self) -> Vec<&'static str> {
        PICTURES
            .iter()
            .copied()
            .filter(|n| match *n {
                "interaction" => self.classes("tensile").is_some(),
                "decay" => self.result.pointer("/decay/annuli").is_some(),
                "histogram" => self.result.pointer("/histogram/tensile/bins").is_some(),
                _ => true,
            })
            .collect()
    }

    fn title(&self, what: &str) -> String {
        let net = |k: &str| {
            self.result
                .pointer(&format!("/spec/network/{k}"))
                .map(|v| v.to_string())
                .unwrap_or_else(|| "?".into())
        };
        format!(
            "{what} — L = {}, p = {}, κ̃ = {}, seed {}",
            self.lattice.l,
            net("p"),
            net("kappa_tilde"),
            net("seed")
        )
    }

    /// One picture by name, or `None` when this job does not have it.
    pub fn picture(&self, name: &str, q: &PictureQuery) -> Option<String> {
        let width = q.width.unwrap_or(860.0);
        match name {
            "strain" => Some(maps::strain_map(
                &self.input(q),
                &self.eps,
                &StrainMapOptions {
                    threshold: self.threshold,
                    clip_quantile: q.quantile.unwrap_or(0.95),
                    clip: q.clip,
                    zoom: q.zoom,
                    width_px: width,
                    title: Some(self.title("bond strain")),
                },
            )),
            "clusters" => Some(maps::cluster_map(
                &self.input(q),
                &self.tensile,
                &self.compressive,
                self.threshold,
                &NodeMapOptions {
                    zoom: q.zoom,
                    width_px: width,
                    title: Some(self.title(&format!(
                        "strain clusters |ε| > {}",
                        super::svg::value(self.threshold)
                    ))),
                    ..Default::default()
                },
            )),
            "interaction" => {
                let kind = match q.kind.as_deref() {
                    Some("compressive") => "compressive",
                    _ => "tensile",
                };
                let [c, g, s] = self.classes(kind)?;
                Some(maps::interaction_map(
                    &self.input(q),
                    &c,
                    &g,
                    &s,
                    &NodeMapOptions {
                        zoom: q.zoom,
                        width_px: width,
                        title: Some(self.title(&format!("{kind} cluster classes"))),
                        ..Default::default()
                    },
                ))
            }
            "decay" => {
                let annuli = self.result.pointer("/decay/annuli")?.as_array()?;
                let mut d = DecayData {
                    slope: self.result.pointer("/decay/slope").and_then(|v| v.as_f64()),
                    ..Default::default()
                };
                for a in annuli {
                    let (Some(r), Some(m)) = (
                        a.get("r_mid").and_then(|v| v.as_f64()),
                        a.get("mean_energy").and_then(|v| v.as_f64()),
                    ) else {
                        continue;
                    };
                    d.radius.push(r);
                    d.mean.push(m);
                    d.fitted
                        .push(a.get("fitted").and_then(|v| v.as_bool()).unwrap_or(true));
                }
                Some(plots::decay_plot(&d, &self.title("strain-energy decay")))
            }
            "histogram" => {
                let kind = match q.kind.as_deref() {
                    Some("compressive") => "compressive",
                    _ => "tensile",
                };
                let bins = self
                    .result
                    .pointer(&format!("/histogram/{kind}/bins"))?
                    .as_array()?;
                let bins: Vec<HistogramBin> = bins
                    .iter()
                    .filter_map(|b| {
                        Some(HistogramBin {
                            lo: b.get("lo")?.as_f64()?,
                            hi: b.get("hi")?.as_f64()?,
                            fraction: b.get("fraction")?.as_f64()?,
                            mean_distance: b.get("mean_distance").and_then(|v| v.as_f64()),
                        })
                    })
                    .collect();
                Some(plots::histogram_plot(
                    &bins,
                    &self.title(&format!("{kind} strain histogram")),
                ))
            }
            _ => None,
        }
    }

    /// Writes every available picture as `DIR/NAME.svg` (and, with `png`,
    /// `DIR/NAME.png` beside it); returns the paths.
    pub fn write_all(
        &self,
        dir: &std::path::Path,
        png: bool,
    ) -> Result<Vec<std::path::PathBuf>, String> {
        let io = |p: &std::path::Path, e: std::io::Error| format!("{}: {e}", p.display());
        std::fs::create_dir_all(dir).map_err(|e| io(dir, e))?;
        let mut out = Vec::new();
        let mut write = |file: &str, svg: String| -> Result<(), String> {
            let p = dir.join(format!("{file}.svg"));
            std::fs::write(&p, &svg).map_err(|e| io(&p, e))?;
            out.push(p);
            if png {
                let bytes =
                    super::png::svg_to_png(&svg, 1.0).map_err(|e| format!("{file}.png: {e}"))?;
                let p = dir.join(format!("{file}.png"));
                std::fs::write(&p, bytes).map_err(|e| io(&p, e))?;
                out.push(p);
            }
            Ok(())
        };
        let q = PictureQuery::default();
        for name in self.available() {
            if let Some(svg) = self.picture(name, &q) {
                write(name, svg)?;
            }
            if name == "strain" {
                let z = PictureQuery {
                    zoom: Some(12.0),
                    ..Default::default()
                };
                if let Some(svg) = self.picture(name, &z) {
                    write("strain_zoom", svg)?;
                }
            }
        }
        Ok(out)
    }
}

/// The documents of an in-process solve (the CLI), through the same JSON
/// the service stores.
pub fn docs_of_outcome(outcome: &crate::scene::Outcome) -> Result<JobDocs, String> {
    let result: Value = serde_json::from_str(&crate::scene::to_json(&outcome.result))
        .map_err(|e| format!("result document: {e}"))?;
    let mut clusters = serde_json::json!({
        "tensile": outcome.clusters.tensile,
        "compressive": outcome.clusters.compressive,
    });
    if let Some(sets) = &outcome.interaction_sets {
        clusters["interaction"] =
            serde_json::to_value(sets).map_err(|e| format!("node classes: {e}"))?;
    }
    JobDocs::new(
        result,
        outcome.strains.bonds.clone(),
        outcome.strains.eps.clone(),
        Some(outcome.displacement.clone()),
        clusters,
    )
}
