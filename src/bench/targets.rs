//! Issue 6's targets, judged from a report's own rows, so that every run
//! states what it met (`bench.md`'s "Targets", `bench.json`'s `targets`)
//! rather than leaving it to whoever reads the tables. Derived, never
//! stored: a report read back is judged again by the same rules.

use serde::Serialize;

use super::report::median;
use super::{Report, Row};

/// Newton's speed over `cg` and `fire` at residual 1e-10 on L = 64 p = 1.
pub const COMPLETE_SPEEDUP: f64 = 20.0;
/// The same on the diluted L = 64 scenes.
pub const DILUTED_SPEEDUP: f64 = 100.0;
/// Newton's relative energy error at most this fraction of the paper
/// rule's.
pub const ACCURACY_GAIN: f64 = 1e4;
/// Newton's wall time over one exact factorisation, at most.
pub const FACTOR_RATIO: f64 = 12.0;
/// Newton's time against the number of unknowns, exponent at most.
pub const SCALING_EXPONENT: f64 = 1.5;

/// One target on one scene.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Target {
    /// Which target: `speedup_cg`, `speedup_fire`, `paper_rule_speed`,
    /// `paper_rule_accuracy`, `factor_ratio`, `scaling`.
    pub kind: &'static str,
    /// What is asked.
    pub target: String,
    pub scene: String,
    /// The measured value; a lower bound where `lower_bound` (the other
    /// solver did not converge within its budget or cap).
    pub value: Option<f64>,
    /// For a speed ratio, the same ratio with Newton's slowest and its
    /// fastest run in place of its median: how far the host's spread over
    /// Newton's runs alone moves the value (the other solver's time stays
    /// its median).
    pub spread: Option<(f64, f64)>,
    pub lower_bound: bool,
    /// `value` must be at least this (`at_most`: at most).
    pub threshold: f64,
    pub at_most: bool,
    /// Met or missed; `None` where nothing was measured, or a lower bound
    /// is below the threshold (the true value may be above it).
    pub met: Option<bool>,
}

impl Target {
    fn new(
        kind: &'static str,
        target: String,
        scene: &str,
        measured: Option<(f64, bool)>,
        threshold: f64,
    ) -> Target {
        Self::with_spread(
            kind,
            target,
            scene,
            measured.map(|(v, b)| (v, b, None)),
            threshold,
        )
    }

    /// [`Target::new`] for a speed ratio, with its spread over Newton's runs.
    fn with_spread(
        kind: &'static str,
        target: String,
        scene: &str,
        measured: Option<Measured>,
        threshold: f64,
    ) -> Target {
        let (value, lower_bound, spread) =
            measured.map_or((None, false, None), |(v, b, s)| (Some(v), b, s));
        let met = value.and_then(|v| match (v >= threshold, lower_bound) {
            (true, _) => Some(true),
            (false, false) => Some(false),
            (false, true) => None,
        });
        Target {
            kind,
            target,
            scene: scene.to_string(),
            value,
            spread,
            lower_bound,
            threshold,
            at_most: false,
            met,
        }
    }

    fn at_most(
        kind: &'static str,
        target: String,
        scene: &str,
        value: Option<f64>,
        threshold: f64,
    ) -> Target {
        Target {
            kind,
            target,
            scene: scene.to_string(),
            value,
            spread: None,
            lower_bound: false,
            threshold,
            at_most: true,
            met: value.map(|v| v <= threshold),
        }
    }
}

/// A measured value, whether it is a lower bound, and its spread over
/// Newton's runs ([`Target::spread`]).
type Measured = (f64, bool, Option<(f64, f64)>);

/// `(L, p)` of a standard single-dipole scene from its name (`L=64 p=0.8
/// k=1e-6`); `None` for interaction scenes and anything else.
fn standard(scene: &str) -> Option<(usize, f64)> {
    let mut parts = scene.split(' ');
    let l = parts.next()?.strip_prefix("L=")?.parse().ok()?;
    let p = parts.next()?.strip_prefix("p=")?.parse().ok()?;
    parts.next()?.strip_prefix("k=")?;
    parts.next().is_none().then_some((l, p))
}

/// The row that decides a cg or fire family's headline against newton: its
/// tightest tolerance, or, where that was not run because a looser one
/// failed, the failed one (a lower bound on the tighter one's time: each
/// of its load steps passes the looser tolerance on the way), with `true`.
pub fn headline<'r>(family: &[&'r Row]) -> Option<(&'r Row, bool)> {
    let by_tol = |a: &&&Row, b: &&&Row| a.force_tol.partial_cmp(&b.force_tol).expect("finite");
    let tight = family.iter().min_by(by_tol).copied()?;
    if tight.ran {
        return Some((tight, false));
    }
    let failed = family
        .iter()
        .filter(|x| x.ran && !x.converged)
        .max_by(by_tol);
    Some(failed.map_or((tight, false), |f| (*f, true)))
}

/// `other`'s time over newton's, whether it is a lower bound, and the same
/// over newton's slowest and fastest runs.
fn ratio(newton: &Row, other: Option<&Row>) -> Option<Measured> {
    let (tn, o) = (newton.time_ms?, other?);
    (o.ran && newton.converged).then_some(())?;
    let to = median(o)?;
    Some((
        to / tn.median,
        !o.converged,
        Some((to / tn.max, to / tn.min)),
    ))
}

/// Every target of issue 6 the report's rows measure.
pub fn judge(rep: &Report) -> Vec<Target> {
    let mut out = Vec::new();
    for r in &rep.references {
        let rows: Vec<&Row> = rep.rows.iter().filter(|x| x.scene == r.scene).collect();
        let Some(nt) = rows.iter().copied().find(|x| x.solver == "newton") else {
            continue;
        };
        let family =
            |f: &str| -> Vec<&Row> { rows.iter().copied().filter(|x| x.family == f).collect() };
        if let Some((64, p)) = standard(&r.scene) {
            let want = if p == 1.0 {
                COMPLETE_SPEEDUP
            } else {
                DILUTED_SPEEDUP
            };
            for (kind, name, fam) in [
                ("speedup_cg", "cg", "cg force_tol"),
                ("speedup_fire", "fire", "fire force_tol"),
            ] {
                let fam = family(fam);
                out.push(Target::with_spread(
                    kind,
                    format!("newton >= {want}x faster than {name} at the tightest force tolerance"),
                    &r.scene,
                    ratio(nt, headline(&fam).map(|h| h.0)),
                    want,
                ));
            }
        }
        let rule = rows.iter().copied().find(|x| x.solver == "cg 2e-6 |l|");
        out.push(Target::with_spread(
            "paper_rule_speed",
            "newton faster than cg with the paper's 2e-6 rule".into(),
            &r.scene,
            ratio(nt, rule).filter(|&(_, bound, _)| !bound),
            1.0,
        ));
        let gain = match (rule.and_then(|x| x.errors.rel_energy), nt.errors.rel_energy) {
            (Some(e), Some(n)) if nt.converged => Some((e / n.max(f64::MIN_POSITIVE), false)),
            _ => None,
        };
        out.push(Target::new(
            "paper_rule_accuracy",
            format!("newton's relative E_el error >= {ACCURACY_GAIN:e} times below the 2e-6 rule's (f|l|)"),
            &r.scene,
            gain,
            ACCURACY_GAIN,
        ));
        out.push(Target::at_most(
            "factor_ratio",
            format!("newton's time over one exact factorisation <= {FACTOR_RATIO}"),
            &r.scene,
            nt.factor_ratio.filter(|_| nt.converged),
            FACTOR_RATIO,
        ));
    }
    for f in &rep.scaling_fits {
        out.push(Target::at_most(
            "scaling",
            format!("newton's time ~ dofs^b with b <= {SCALING_EXPONENT}"),
            &format!("scaling p={}", f.p),
            f.time_vs_dofs.as_ref().map(|x| x.exponent),
            SCALING_EXPONENT,
        ));
    }
    out
}
