//! The scene spec: what a client asks fibernet to solve (CONTRACT.md).
//!
//! Parsing is strict (unknown fields are rejected) and every violation is
//! reported as a [`SpecError`] naming the offending field by its JSON path
//! (`network.p`, `dipoles[1].nodes`), so the CLI and the HTTP service give the
//! same message for the same mistake.

use serde::{Deserialize, Serialize};

/// Largest accepted lattice side. L = 512 is 262 144 nodes, about 0.5 M
/// unknowns; a Newton solve of that size needs a few GB, which is the most a
/// shared lab server should give one job.
pub const MAX_SIZE: usize = 512;
/// Most dipoles one scene may carry.
pub const MAX_DIPOLES: usize = 64;
/// Most load steps one scene may ask for.
pub const MAX_STEPS: usize = 1000;
/// Most iterations per load step any solver may be asked for.
pub const MAX_ITERATIONS: usize = 10_000_000;

/// A whole scene: network, dipoles, loading protocol, solver, analyses.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SceneSpec {
    pub network: NetworkSpec,
    pub dipoles: Vec<DipoleSpec>,
    #[serde(default)]
    pub loading: LoadingSpec,
    #[serde(default)]
    pub solver: SolverSpec,
    #[serde(default)]
    pub analysis: AnalysisSpec,
    /// With exactly two dipoles: also solve each alone and report the
    /// interaction (three solves). (default: false)
    #[serde(default)]
    pub interaction: bool,
}

/// How bonds are removed at random.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Dilution {
    /// One independent Bernoulli(p) draw per bond, in bond-index order.
    #[default]
    Independent,
    /// Remove exactly `round((1-p) 3 L^2)` unprotected bonds, chosen uniformly
    /// (as the paper's original C code does).
    ExactCount,
}

/// The network (SPEC.md §1).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// Lattice side `L` (nodes per row and number of rows); even, 4..=512.
    pub size: usize,
    /// Bond occupation probability, 0..=1. (default: 1.0)
    #[serde(default = "one")]
    pub p: f64,
    /// Seed of the dilution RNG (ChaCha8, rand_chacha 0.3). (default: 1)
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Bending-to-stretching ratio `kappa / (mu r0^2)`. (default: 1e-6, the
    /// paper's value for 10 µm actin fibres)
    #[serde(default = "default_kappa_tilde")]
    pub kappa_tilde: f64,
    /// Stretching modulus `mu` (energy / length^2). (default: 1.0)
    #[serde(default = "one")]
    pub mu: f64,
    /// Random dilution mode. (default: independent)
    #[serde(default)]
    pub dilution: Dilution,
    /// Bonds with both ends within this distance (units of r0) of a dipole's
    /// segment are never removed. The default 1.0 keeps a fully triangulated,
    /// hence rigid, strip around every dipole, so a dipole is never left on a
    /// floppy island. 0 protects nothing. (default: 1.0)
    #[serde(default = "one")]
    pub protect_radius: f64,
    /// Iteratively remove bonds whose end has no other bond (dipole nodes are
    /// never pruned). (default: true)
    #[serde(default = "yes")]
    pub prune_dangling: bool,
    /// Explicit network: the full lattice minus exactly these bonds (node
    /// index pairs). When given, `p`, `seed`, `dilution`, protection and
    /// pruning are not applied.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub removed_bonds: Option<Vec<[usize; 2]>>,
}

/// Contractile dipoles pull their nodes together, extensile ones apart.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum DipoleKind {
    #[default]
    Contractile,
    Extensile,
}

impl DipoleKind {
    /// `s` of SPEC.md §2: +1 contractile, -1 extensile.
    pub fn sign(self) -> f64 {
        match self {
            DipoleKind::Contractile => 1.0,
            DipoleKind::Extensile => -1.0,
        }
    }
}

/// Orientation of a placed dipole.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(
    untagged,
    expecting = "an orientation: \"x\", \"y\" or an angle in degrees"
)]
pub enum Orientation {
    /// `"x"` (along a row) or `"y"` (across rows, not a lattice direction).
    Axis(Axis),
    /// Angle in degrees from the x axis, snapped to the nearest node pair.
    Degrees(f64),
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "snake_case")]
pub enum Axis {
    X,
    Y,
}

/// One force dipole: either its two node indices, or a placement (centre,
/// orientation, span) that fibernet turns into node indices.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DipoleSpec {
    /// The two node indices `j*L + i`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub nodes: Option<[usize; 2]>,
    /// Placement form: the node nearest the dipole's midpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<usize>,
    /// Placement form: orientation. (default: "x")
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<Orientation>,
    /// Placement form: node spacing in units of r0. (default: 4)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub span: Option<f64>,
    /// Offset form: this dipole is an earlier one translated by a lattice
    /// vector (and optionally turned by 90 degrees).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<OffsetSpec>,
    /// Force magnitude `f` on each node at full load (units mu r0). (default: 0.4)
    #[serde(default = "default_force")]
    pub force: f64,
    /// (default: contractile)
    #[serde(default)]
    pub kind: DipoleKind,
}

/// A dipole placed relative to an earlier one (paper Figs. 8-11, S7, S8).
///
/// The translation is the lattice vector `(d_x + (d_y mod 2)/2, d_y sqrt3/2)`:
/// `d_x` lattice spacings along a row and `d_y` rows up. Even `d_y` moves a
/// dipole straight up; an odd `d_y` has no purely vertical lattice
/// translation, so it also moves half a spacing to the right.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OffsetSpec {
    /// Index of the earlier dipole this one is placed from. (default: 0)
    #[serde(default)]
    pub of: usize,
    /// Separation along x, in lattice spacings r0. (default: 0)
    #[serde(default)]
    pub d_x: i64,
    /// Separation along y, in rows (`sqrt3/2 r0` each). (default: 0)
    #[serde(default)]
    pub d_y: i64,
    /// Turn the copied dipole by 90 degrees about its centre, snapping its
    /// ends to the nearest nodes (keeps the span). (default: false)
    #[serde(default)]
    pub perpendicular: bool,
}

/// Incremental loading (SPEC.md §3).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LoadingSpec {
    /// Number of equal force increments up to full load; each step starts
    /// from the previous equilibrium. (default: 10, the paper's)
    #[serde(default = "default_steps")]
    pub steps: usize,
}

impl Default for LoadingSpec {
    fn default() -> Self {
        LoadingSpec {
            steps: default_steps(),
        }
    }
}

/// Equilibrium solver.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Sparse-Cholesky Newton with line search (default).
    #[default]
    Newton,
    /// Polak–Ribière nonlinear conjugate gradient (the paper's method).
    Cg,
    /// FIRE 2.0 damped dynamics.
    Fire,
    /// Linear response about the reference state: one factorisation, one
    /// back-substitution per load.
    Linear,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Newton => "newton",
            Method::Cg => "cg",
            Method::Fire => "fire",
            Method::Linear => "linear",
        }
    }
}

/// Which energy zero the CG energy-change rule divides by.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum EnergyZero {
    /// `E_d = f |l|`, the paper's convention (its 2e-6 rule was tuned on it).
    #[default]
    Absolute,
    /// `E_d = f (|l| - l0)`: zero in the reference state.
    Rest,
}

/// Solver settings. Absent fields take per-method defaults, resolved by
/// [`SolverSpec::resolved`] and recorded in every result.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields)]
pub struct SolverSpec {
    /// (default: newton)
    #[serde(default)]
    pub method: Method,
    /// Stop when `max_i |dE/dr_i| <= force_tol` (units mu r0). newton: if
    /// the final check finds negative curvature at a looser tolerance, the
    /// last load is solved on to 1e-10 (a state within a loose tolerance
    /// near rigidity need not be near an equilibrium). (default: 1e-10 for
    /// newton and fire; for cg, absent means the paper's energy rule)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_tol: Option<f64>,
    /// cg only: stop when the relative energy change of one iteration is
    /// below this (Numerical Recipes' frprmn rule). (default: 2e-6, the
    /// paper's, when `force_tol` is absent)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy_tol: Option<f64>,
    /// cg only: energy zero for the energy-change rule. (default: absolute)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy_zero: Option<EnergyZero>,
    /// Iteration cap per load step. (default: newton 1000, cg 200 000,
    /// fire 1 000 000)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<usize>,
    /// newton only: predict each load step along the tangent du/df from the
    /// previous equilibrium. (default: true)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predictor: Option<bool>,
    /// newton: after convergence, certify the state with a Cholesky of the
    /// exact Hessian (minimum, zero modes, or saddle). It costs one exact
    /// factorisation, often the largest single item of a short solve.
    /// (default: true)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check_minimum: Option<bool>,
    /// linear only: `1` reports the linear response (energies exact to
    /// O(f^2)); `3` also reports energies (`energy_corrected`,
    /// `interaction.energy_corrected`) to O(f^3) by the 2n+1 theorem, from
    /// the same linear displacement (one more factorisation and
    /// back-substitution). (default: 1)
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub order: Option<u8>,
}

/// Solver settings with every default filled in.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ResolvedSolver {
    pub method: Method,
    pub force_tol: Option<f64>,
    pub energy_tol: Option<f64>,
    pub energy_zero: EnergyZero,
    pub max_iterations: usize,
    pub predictor: bool,
    pub check_minimum: bool,
    /// Linear method only: 1 or 3 (absent for the others).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub order: Option<u8>,
}

impl SolverSpec {
    pub fn resolved(&self) -> ResolvedSolver {
        let m = self.method;
        let force_tol = match (m, self.force_tol) {
            (_, Some(t)) => Some(t),
            (Method::Cg, None) => None,
            (_, None) => Some(1e-10),
        };
        let energy_tol = match (m, self.energy_tol, force_tol) {
            (Method::Cg, Some(t), _) => Some(t),
            (Method::Cg, None, None) => Some(2e-6),
            _ => None,
        };
        let max_iterations = self.max_iterations.unwrap_or(match m {
            // Near rigidity a load step can creep for hundreds of
            // iterations and still arrive (L = 64 p = 0.44 kappa_tilde
            // 1e-2 seed 1: 711 in its last step); the stall test ends one
            // that makes no progress long before this.
            Method::Newton => 1000,
            Method::Linear => 200,
            Method::Cg => 200_000,
            Method::Fire => 1_000_000,
        });
        ResolvedSolver {
            method: m,
            force_tol,
            energy_tol,
            energy_zero: self.energy_zero.unwrap_or_default(),
            max_iterations,
            predictor: self.predictor.unwrap_or(true),
            check_minimum: self.check_minimum.unwrap_or(true),
            order: (m == Method::Linear).then(|| self.order.unwrap_or(1)),
        }
    }
}

/// Which observables to compute (only those asked for are computed). The
/// strain clusters are always computed: they are part of every result.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct AnalysisSpec {
    /// Strain threshold `eps_th` for clusters and histograms. (default: 0.003,
    /// the paper's)
    #[serde(default = "default_eps_th")]
    pub strain_threshold: f64,
    /// Put the per-bond strain field and the node displacements in the
    /// result document (large: 3 L^2 bonds). (default: false)
    #[serde(default)]
    pub fields: bool,
    /// Also report the clusters (and, with `fields`, the strain field and
    /// displacements) at every load step of the one solve, so growth with
    /// force needs no extra solves. (default: false)
    #[serde(default)]
    pub per_step: bool,
    /// Strain-energy decay in annuli (Fig. 6): `true` for the defaults or an
    /// object of annulus settings. (default: not computed)
    #[serde(
        default,
        deserialize_with = "toggle",
        skip_serializing_if = "Option::is_none"
    )]
    pub decay: Option<DecaySpec>,
    /// Strain histograms (Figs. 7, S5, S6): `true` for the defaults or an
    /// object of bin settings. (default: not computed)
    #[serde(
        default,
        deserialize_with = "toggle",
        skip_serializing_if = "Option::is_none"
    )]
    pub histogram: Option<HistogramSpec>,
}

impl Default for AnalysisSpec {
    fn default() -> Self {
        AnalysisSpec {
            strain_threshold: default_eps_th(),
            fields: false,
            per_step: false,
            decay: None,
            histogram: None,
        }
    }
}

/// Annuli of the strain-energy decay, centred on the dipole midpoint.
/// Annulus `k` spans `[R_min + k dR, R_min + (k+1) dR)`, for every annulus
/// whose outer radius is at most `R_max`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DecaySpec {
    /// Annulus width, units r0. (default: 2)
    #[serde(rename = "dR", default = "two")]
    pub d_r: f64,
    /// Inner radius of the first annulus, units r0. (default: 4)
    #[serde(rename = "R_min", default = "four")]
    pub r_min: f64,
    /// Largest outer radius, units r0. Annuli reaching beyond half the box
    /// are reported but not fitted. (default: 40, which needs L = 96)
    #[serde(rename = "R_max", default = "forty")]
    pub r_max: f64,
}

impl Default for DecaySpec {
    fn default() -> Self {
        DecaySpec {
            d_r: two(),
            r_min: four(),
            r_max: forty(),
        }
    }
}

/// Bins of the strain histograms, in `x = |eps| / eps_th`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HistogramSpec {
    /// Number of log-spaced bins between `min` and `max`. (default: 16, four
    /// per decade)
    #[serde(default = "default_bins")]
    pub bins: usize,
    /// Lower edge of the first log bin; smaller `x` go to the `below` bin.
    /// (default: 0.01, the paper's lowest-bin edge)
    #[serde(default = "default_hist_min")]
    pub min: f64,
    /// Upper edge of the last log bin; larger `x` go to the `above` bin.
    /// (default: 100)
    #[serde(default = "default_hist_max")]
    pub max: f64,
    /// Also histogram the compressed bonds. (default: false)
    #[serde(default)]
    pub compressive: bool,
}

impl Default for HistogramSpec {
    fn default() -> Self {
        HistogramSpec {
            bins: default_bins(),
            min: default_hist_min(),
            max: default_hist_max(),
            compressive: false,
        }
    }
}

/// `true` -> defaults, `false` -> off, an object -> those settings. A
/// visitor (not an untagged enum or a `Value` detour) so that an error inside
/// the object keeps its own message and field path.
fn toggle<'de, D, T>(de: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Default + Deserialize<'de>,
{
    struct Toggle<T>(std::marker::PhantomData<T>);
    impl<'de, T: Default + Deserialize<'de>> serde::de::Visitor<'de> for Toggle<T> {
        type Value = Option<T>;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("true, false or an object of settings")
        }
        fn visit_bool<E>(self, v: bool) -> Result<Option<T>, E> {
            Ok(v.then(T::default))
        }
        fn visit_unit<E>(self) -> Result<Option<T>, E> {
            Ok(None)
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(self, map: A) -> Result<Option<T>, A::Error> {
            T::deserialize(serde::de::value::MapAccessDeserializer::new(map)).map(Some)
        }
    }
    de.deserialize_any(Toggle(std::marker::PhantomData))
}

fn two() -> f64 {
    2.0
}
fn four() -> f64 {
    4.0
}
fn forty() -> f64 {
    40.0
}
fn default_bins() -> usize {
    16
}
fn default_hist_min() -> f64 {
    0.01
}
fn default_hist_max() -> f64 {
    100.0
}

fn one() -> f64 {
    1.0
}
fn yes() -> bool {
    true
}
fn default_seed() -> u64 {
    1
}
fn default_kappa_tilde() -> f64 {
    1e-6
}
fn default_force() -> f64 {
    0.4
}
fn default_steps() -> usize {
    10
}
fn default_eps_th() -> f64 {
    0.003
}

/// A bad spec: which field, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct SpecError {
    /// JSON path of the offending field, e.g. `network.p` or `dipoles[0].nodes`.
    pub field: String,
    pub message: String,
    /// True when the input was not JSON at all (HTTP 400 rather than 422).
    pub malformed: bool,
}

impl SpecError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        SpecError {
            field: field.into(),
            message: message.into(),
            malformed: false,
        }
    }
}

/// Parses and validates a spec from JSON text.
pub fn parse(text: &str) -> Result<SceneSpec, SpecError> {
    // Syntax first, so that "not JSON" and "JSON of the wrong shape" differ.
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| SpecError {
        field: String::new(),
        message: format!("malformed JSON: {e}"),
        malformed: true,
    })?;
    from_value(value)
}

/// What a JSON value is, for messages.
fn kind_of(v: &serde_json::Value) -> &'static str {
    use serde_json::Value::*;
    match v {
        Null => "null",
        Bool(_) => "a boolean",
        Number(_) => "a number",
        String(_) => "a string",
        Array(_) => "an array",
        Object(_) => "an object",
    }
}

/// The spec and its sections are objects. serde's derived structs would
/// also take an array, field by field in declaration order (`"network":
/// [64, 0.8]` as size and p): not a documented form, and too easy to get
/// wrong silently.
fn check_objects(value: &serde_json::Value) -> Result<(), SpecError> {
    let object = |field: &str, v: &serde_json::Value| match v {
        serde_json::Value::Object(_) => Ok(()),
        other => Err(SpecError::new(
            field,
            format!("must be an object, got {}", kind_of(other)),
        )),
    };
    if !value.is_object() {
        return Err(SpecError::new(
            "",
            format!(
                "a scene spec is a JSON object ({{\"network\": {{..}}, \"dipoles\": [..]}}), got {}",
                kind_of(value)
            ),
        ));
    }
    for section in ["network", "loading", "solver", "analysis"] {
        if let Some(v) = value.get(section) {
            object(section, v)?;
        }
    }
    if let Some(serde_json::Value::Array(dipoles)) = value.get("dipoles") {
        for (k, d) in dipoles.iter().enumerate() {
            object(&format!("dipoles[{k}]"), d)?;
            if let Some(o) = d.get("offset") {
                object(&format!("dipoles[{k}].offset"), o)?;
            }
        }
    }
    Ok(())
}

/// Parses and validates a spec from a JSON value.
pub fn from_value(value: serde_json::Value) -> Result<SceneSpec, SpecError> {
    check_objects(&value)?;
    let spec: SceneSpec = serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner().to_string();
        // A missing field is named by the message alone; the path is its
        // parent's.
        if let Some(name) = inner
            .strip_prefix("missing field `")
            .and_then(|r| r.split('`').next())
        {
            let field = match path.as_str() {
                "." => name.to_string(),
                p => format!("{p}.{name}"),
            };
            return SpecError::new(field, "required");
        }
        // Usually the path already ends in an unknown field's name, but not
        // inside hand-written deserialisers (e.g. `decay: true | {..}`).
        let unknown = inner
            .strip_prefix("unknown field `")
            .and_then(|r| r.split('`').next())
            .map(str::to_string);
        let field = match (path.as_str(), unknown) {
            (".", Some(name)) => name,
            (".", None) => String::new(),
            (p, Some(name)) if !p.ends_with(&name) => format!("{p}.{name}"),
            _ => path,
        };
        SpecError::new(field, inner)
    })?;
    spec.validate()?;
    Ok(spec)
}

fn finite_in(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), SpecError> {
    if !v.is_finite() || v < lo || v > hi {
        return Err(SpecError::new(
            field,
            format!(
                "must be a finite number in [{}, {}], got {}",
                short(lo),
                short(hi),
                short(v)
            ),
        ));
    }
    Ok(())
}

/// A number as a person would write it in a message: `1e308`, not 309
/// digits (`{}` prints every digit of a large `f64`), `0.4` as `0.4`.
pub(crate) fn short(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && a.is_finite() && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

impl SceneSpec {
    /// Checks every field the type system cannot.
    pub fn validate(&self) -> Result<(), SpecError> {
        let n = &self.network;
        if n.size < 4 || n.size % 2 != 0 || n.size > MAX_SIZE {
            return Err(SpecError::new(
                "network.size",
                format!("must be even and in [4, {MAX_SIZE}], got {}", n.size),
            ));
        }
        finite_in("network.p", n.p, 0.0, 1.0)?;
        finite_in("network.kappa_tilde", n.kappa_tilde, 0.0, 1e6)?;
        finite_in("network.mu", n.mu, 0.0, 1e12)?;
        if n.mu <= 0.0 {
            return Err(SpecError::new("network.mu", "must be positive"));
        }
        finite_in(
            "network.protect_radius",
            n.protect_radius,
            0.0,
            n.size as f64,
        )?;
        let nodes = n.size * n.size;
        if let Some(removed) = &n.removed_bonds {
            for (k, [a, b]) in removed.iter().enumerate() {
                let field = format!("network.removed_bonds[{k}]");
                if *a >= nodes || *b >= nodes {
                    return Err(SpecError::new(
                        field,
                        format!("node index out of range (network has {nodes} nodes)"),
                    ));
                }
                if crate::lattice::Lattice::new(n.size)
                    .bond_between(*a, *b)
                    .is_none()
                {
                    return Err(SpecError::new(
                        field,
                        format!("nodes {a} and {b} are not lattice neighbours"),
                    ));
                }
            }
        }
        if self.dipoles.is_empty() {
            return Err(SpecError::new("dipoles", "at least one dipole is required"));
        }
        if self.dipoles.len() > MAX_DIPOLES {
            return Err(SpecError::new(
                "dipoles",
                format!("at most {MAX_DIPOLES} dipoles, got {}", self.dipoles.len()),
            ));
        }
        for (k, d) in self.dipoles.iter().enumerate() {
            finite_in(&format!("dipoles[{k}].force"), d.force, 0.0, 1e6)?;
        }
        crate::placement::resolve_all(n.size, &self.dipoles)
            .map_err(|(k, f, m)| SpecError::new(format!("dipoles[{k}].{f}"), m))?;
        if self.loading.steps == 0 || self.loading.steps > MAX_STEPS {
            return Err(SpecError::new(
                "loading.steps",
                format!("must be in [1, {MAX_STEPS}], got {}", self.loading.steps),
            ));
        }
        let s = &self.solver;
        if let Some(t) = s.force_tol {
            if !(t.is_finite() && t > 0.0) {
                return Err(SpecError::new(
                    "solver.force_tol",
                    "must be a positive number",
                ));
            }
        }
        if let Some(t) = s.energy_tol {
            if !(t.is_finite() && t > 0.0) {
                return Err(SpecError::new(
                    "solver.energy_tol",
                    "must be a positive number",
                ));
            }
            if s.method != Method::Cg {
                return Err(SpecError::new(
                    "solver.energy_tol",
                    "only the cg method has an energy-change rule",
                ));
            }
        }
        if let Some(o) = s.order {
            if o != 1 && o != 3 {
                return Err(SpecError::new(
                    "solver.order",
                    format!("must be 1 or 3, got {o}"),
                ));
            }
            if s.method != Method::Linear {
                return Err(SpecError::new(
                    "solver.order",
                    "only the linear method has an order",
                ));
            }
        }
        if let Some(m) = s.max_iterations {
            if m == 0 || m > MAX_ITERATIONS {
                return Err(SpecError::new(
                    "solver.max_iterations",
                    format!("must be in [1, {MAX_ITERATIONS}], got {m}"),
                ));
            }
        }
        finite_in(
            "analysis.strain_threshold",
            self.analysis.strain_threshold,
            0.0,
            10.0,
        )?;
        if self.analysis.strain_threshold <= 0.0 {
            return Err(SpecError::new(
                "analysis.strain_threshold",
                "must be positive",
            ));
        }
        if let Some(d) = &self.analysis.decay {
            finite_in("analysis.decay.dR", d.d_r, 0.0, 1e4)?;
            if d.d_r <= 0.0 {
                return Err(SpecError::new("analysis.decay.dR", "must be positive"));
            }
            finite_in("analysis.decay.R_min", d.r_min, 0.0, 1e4)?;
            finite_in("analysis.decay.R_max", d.r_max, 0.0, 1e4)?;
            if d.r_max < d.r_min + d.d_r {
                return Err(SpecError::new(
                    "analysis.decay.R_max",
                    format!(
                        "must be at least R_min + dR = {} (room for one annulus)",
                        d.r_min + d.d_r
                    ),
                ));
            }
        }
        if let Some(h) = &self.analysis.histogram {
            if h.bins == 0 || h.bins > 1000 {
                return Err(SpecError::new(
                    "analysis.histogram.bins",
                    format!("must be in [1, 1000], got {}", h.bins),
                ));
            }
            finite_in("analysis.histogram.min", h.min, 0.0, 1e12)?;
            if h.min <= 0.0 {
                return Err(SpecError::new(
                    "analysis.histogram.min",
                    "must be positive (the bins are log-spaced)",
                ));
            }
            finite_in("analysis.histogram.max", h.max, 0.0, 1e12)?;
            if h.max <= h.min {
                return Err(SpecError::new(
                    "analysis.histogram.max",
                    "must be larger than analysis.histogram.min",
                ));
            }
        }
        if self.interaction && self.dipoles.len() != 2 {
            return Err(SpecError::new(
                "interaction",
                format!(
                    "the interaction analysis needs exactly two dipoles, got {}",
                    self.dipoles.len()
                ),
            ));
        }
        Ok(())
    }

    /// The canonical form: every default written out, keys in a fixed order.
    /// Two specs that mean the same scene have the same canonical text.
    pub fn canonical_json(&self) -> String {
        serde_json::to_string(self).expect("spec serialises")
    }

    /// SHA-256 of the canonical JSON, hex. Identifies a solve together with
    /// the code version.
    pub fn hash(&self) -> String {
        use sha2::Digest;
        let digest = sha2::Sha256::digest(self.canonical_json().as_bytes());
        digest.iter().map(|b| format!("{b:02x}")).collect()
    }
}
