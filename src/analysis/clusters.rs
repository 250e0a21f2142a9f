//! Tensile and compressive strain clusters (paper Figs. 2-5, S1-S3).
//!
//! A node is in the tensile (compressive) cluster when at least one of its
//! bonds has `eps > eps_th` (`eps < -eps_th`). Its connected components link
//! nodes by such bonds. Size is the node count `N` and the radius of
//! gyration `Rg = sqrt(mean |r_i - r_c|^2)`; shape is `Rg^2 / (N r0^2)`,
//! `sqrt(3)/(4 pi) = 0.1378` for a compact disk.

use serde::Serialize;

use super::{offset_from, StrainField};
use crate::lattice::{Lattice, Network};

/// Components listed in a report, largest first (the rest are only counted:
/// a diluted network can have hundreds of two-node clusters).
pub const LISTED_COMPONENTS: usize = 10;

/// The node sets of both clusters, sorted node indices (served apart from
/// the result: they can be large).
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct ClusterSets {
    pub tensile: Vec<usize>,
    pub compressive: Vec<usize>,
}

/// Size and shape of a node set.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Gyration {
    pub n: usize,
    /// Radius of gyration, units r0 (absent for an empty set).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rg: Option<f64>,
    /// `Rg^2 / (N r0^2)` (absent for an empty set).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shape: Option<f64>,
}

/// One connected component of a cluster.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Component {
    pub n: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rg: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shape: Option<f64>,
    /// Indices of the dipoles with a node in this component.
    pub dipoles: Vec<usize>,
}

/// One cluster (tensile or compressive).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClusterStats {
    /// Node count `N` of the whole cluster.
    pub n: usize,
    /// `Rg` of the whole cluster, positions unwrapped about the dipole centre.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rg: Option<f64>,
    /// `Rg^2 / (N r0^2)` of the whole cluster.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shape: Option<f64>,
    /// Bonds beyond the threshold.
    pub bonds: usize,
    /// Number of connected components.
    pub components: usize,
    /// The component containing the first dipole's node(s), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub dipole_component: Option<Component>,
    /// The largest components (at most [`LISTED_COMPONENTS`]), largest first.
    pub largest: Vec<Component>,
}

/// Both clusters of one state.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ClusterReport {
    /// `eps_th`.
    pub threshold: f64,
    /// The centre positions are unwrapped about (the dipole centre).
    pub center: [f64; 2],
    pub tensile: ClusterStats,
    pub compressive: ClusterStats,
    /// The clusters after every load step, when `analysis.per_step` asked.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub steps: Vec<StepClusters>,
}

/// Both clusters after one load step.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct StepClusters {
    /// Load step, 1-based.
    pub step: usize,
    /// Load factor `t` of the step (force = t f).
    pub load: f64,
    /// Force of each dipole at this step.
    pub force: Vec<f64>,
    pub tensile: ClusterStats,
    pub compressive: ClusterStats,
}

/// Which side of the threshold.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Tensile,
    Compressive,
}

impl Kind {
    fn strained(self, eps: f64, th: f64) -> bool {
        match self {
            Kind::Tensile => eps > th,
            Kind::Compressive => eps < -th,
        }
    }
}

/// The node set of one cluster, sorted.
pub fn cluster_nodes(net: &Network, field: &StrainField, th: f64, kind: Kind) -> Vec<usize> {
    let mut member = vec![false; net.lattice.nodes()];
    for (b, &e) in net.bonds.iter().zip(&field.eps) {
        if kind.strained(e, th) {
            member[b.i] = true;
            member[b.j] = true;
        }
    }
    (0..member.len()).filter(|&i| member[i]).collect()
}

/// Both node sets.
pub fn cluster_sets(net: &Network, field: &StrainField, th: f64) -> ClusterSets {
    ClusterSets {
        tensile: cluster_nodes(net, field, th, Kind::Tensile),
        compressive: cluster_nodes(net, field, th, Kind::Compressive),
    }
}

/// `N`, `Rg`, shape of `nodes`, reference positions unwrapped by minimum
/// image about `centre`.
pub fn gyration(lat: &Lattice, nodes: &[usize], centre: [f64; 2]) -> Gyration {
    let pts: Vec<[f64; 2]> = nodes
        .iter()
        .map(|&i| offset_from(lat, centre, lat.position(i)))
        .collect();
    gyration_of(&pts)
}

fn gyration_of(pts: &[[f64; 2]]) -> Gyration {
    let n = pts.len();
    if n == 0 {
        return Gyration {
            n,
            rg: None,
            shape: None,
        };
    }
    let k = n as f64;
    let c = pts
        .iter()
        .fold([0.0, 0.0], |a, p| [a[0] + p[0] / k, a[1] + p[1] / k]);
    let rg2 = pts
        .iter()
        .map(|p| (p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2))
        .sum::<f64>()
        / k;
    Gyration {
        n,
        rg: Some(rg2.sqrt()),
        shape: Some(rg2 / k),
    }
}

/// The full statistics of one cluster. `dipoles` are the node pairs, for
/// marking the components that carry them.
pub fn cluster_stats(
    net: &Network,
    field: &StrainField,
    th: f64,
    kind: Kind,
    centre: [f64; 2],
    dipoles: &[[usize; 2]],
) -> (ClusterStats, Vec<usize>) {
    let lat = &net.lattice;
    let nodes = cluster_nodes(net, field, th, kind);
    let whole = gyration(lat, &nodes, centre);
    // Adjacency over the strained bonds only, with each bond's reference
    // vector, so a component is unwrapped by walking it (exact even for a
    // component far from the dipole or wider than half the box).
    let mut adj: Vec<Vec<(usize, [f64; 2])>> = vec![Vec::new(); lat.nodes()];
    let mut bonds = 0;
    for (b, &e) in net.bonds.iter().zip(&field.eps) {
        if kind.strained(e, th) {
            bonds += 1;
            let v = Lattice::direction(b.dir);
            adj[b.i].push((b.j, v));
            adj[b.j].push((b.i, [-v[0], -v[1]]));
        }
    }
    let mut label = vec![usize::MAX; lat.nodes()];
    let mut comps: Vec<(Vec<[f64; 2]>, Vec<usize>)> = Vec::new();
    let mut pos = vec![[0.0f64; 2]; lat.nodes()];
    for &start in &nodes {
        if label[start] != usize::MAX {
            continue;
        }
        let id = comps.len();
        let mut members = vec![start];
        let mut pts = vec![[0.0, 0.0]];
        label[start] = id;
        pos[start] = [0.0, 0.0];
        let mut head = 0;
        while head < members.len() {
            let a = members[head];
            head += 1;
            for &(b, v) in &adj[a] {
                if label[b] == usize::MAX {
                    label[b] = id;
                    pos[b] = [pos[a][0] + v[0], pos[a][1] + v[1]];
                    members.push(b);
                    pts.push(pos[b]);
                }
            }
        }
        comps.push((pts, members));
    }
    let mut listed: Vec<(usize, Component)> = comps
        .iter()
        .enumerate()
        .map(|(id, (pts, _))| {
            let g = gyration_of(pts);
            let on: Vec<usize> = dipoles
                .iter()
                .enumerate()
                .filter(|(_, p)| p.iter().any(|&x| label[x] == id))
                .map(|(k, _)| k)
                .collect();
            (
                id,
                Component {
                    n: g.n,
                    rg: g.rg,
                    shape: g.shape,
                    dipoles: on,
                },
            )
        })
        .collect();
    let dipole_component = dipoles.first().and_then(|p| {
        let id = p.iter().map(|&x| label[x]).find(|&l| l != usize::MAX)?;
        Some(listed[id].1.clone())
    });
    // Largest first; ties by first node index, so the order is deterministic.
    listed.sort_by_key(|(id, c)| (std::cmp::Reverse(c.n), comps[*id].1[0]));
    let components = listed.len();
    listed.truncate(LISTED_COMPONENTS);
    (
        ClusterStats {
            n: whole.n,
            rg: whole.rg,
            shape: whole.shape,
            bonds,
            components,
            dipole_component,
            largest: listed.into_iter().map(|(_, c)| c).collect(),
        },
        nodes,
    )
}

/// Both clusters of a state, and their node sets.
pub fn analyse(
    net: &Network,
    field: &StrainField,
    th: f64,
    centre: [f64; 2],
    dipoles: &[[usize; 2]],
) -> (ClusterReport, ClusterSets) {
    let (tensile, t) = cluster_stats(net, field, th, Kind::Tensile, centre, dipoles);
    let (compressive, c) = cluster_stats(net, field, th, Kind::Compressive, centre, dipoles);
    (
        ClusterReport {
            threshold: th,
            center: centre,
            tensile,
            compressive,
            steps: Vec::new(),
        },
        ClusterSets {
            tensile: t,
            compressive: c,
        },
    )
}
