//! Insole recommendation (issue 7; docs/method.md sections 6-7): given a
//! patient's stance trials and a target on the insole - barefoot joint-angle
//! differences, search the stiffness plane for the (k_B, k_T) that meets it.
//!
//! # Target
//! A [`Target`] is a list of [`Constraint`]s, each on the insole - barefoot
//! difference of one joint and plane, **averaged over the listed phases**
//! (the mean of the per-phase differences of [`crate::insoles::PHASES`]),
//! degrees. Signs are docs/method.md section 7's: sagittal plantarflexion + /
//! dorsiflexion -, coronal eversion + / inversion -, transverse abduction + /
//! adduction -. So "increase forefoot adduction in P2-P3 by at least 2 deg"
//! is `{"joint": "midfoot_forefoot", "plane": "transverse", "phases": ["P2",
//! "P3"], "kind": "at_most", "value_deg": -2}` (more adduction is more
//! negative), or in the convenience form `{"joint": "midfoot_forefoot",
//! "phases": ["P2", "P3"], "direction": "increase_adduction",
//! "by_at_least_deg": 2}` (the plane follows from the direction).
//!
//! `within` takes `"value_deg": [lo, hi]`; without a value it is "within the
//! joint's range": +- the smallest half-width of the model's coordinate
//! ranges that act across that joint ([`joint_range_half_width_deg`]: ankle
//! and subtalar for tibia_calcaneus, the two midtarsal axes for
//! calcaneus_midfoot, the two TMT rays for midfoot_forefoot; +-15 deg in the
//! built-in model, whose ray ranges are +-15 deg). A change larger than that
//! half-width would carry a joint from the middle of its range past its end.
//!
//! # Objective: the maximum margin
//! A constraint's margin is how far the effect is inside it, degrees:
//! `effect - v` for at_least, `v - effect` for at_most,
//! `min(effect - lo, hi - effect)` for within. The score of a stiffness is
//! the smallest margin over the constraints, computed on the mean effect
//! over the trials (or, with [`RecommendOptions::require_every_trial`], the
//! smallest over trials too). The recommendation **maximises the score** in
//! the box: the stiffness that meets every constraint with the largest
//! safety margin, because the prediction is uncertain (the spread over
//! trials is of the order of a degree) and margin buys robustness. If the
//! best score is negative no stiffness in the box achieves the target and
//! the answer is [`Verdict::NoStiffnessAchieves`] with that closest
//! stiffness (smallest worst shortfall) and its shortfall per constraint.
//!
//! # Search
//! 1. Every grid point (default: the thesis' 54 combinations, k_B 10..90,
//!    k_T 1..6) is simulated for every trial ([`Prediction::simulate`]).
//! 2. From the best grid point, a compass (pattern) search in the box
//!    [`RecommendOptions::bending_range`] x [`RecommendOptions::torsion_range`]:
//!    the four points `(k_B +- s_B, k_T)`, `(k_B, k_T +- s_T)` are simulated
//!    (each a real simulation of every trial); the best one replaces the
//!    centre if it raises the score, otherwise both steps halve; until the
//!    steps are below [`RecommendOptions::min_step`] or
//!    [`RecommendOptions::max_refinement_points`] points were simulated.
//!    The score is a minimum of smooth functions, for which compass search
//!    converges to a stationary point (Torczon 1997, SIAM J. Optim. 7(1)); it
//!    is a local refinement of the grid's best point, not a global optimum.
//!
//! A simulation that fails at a point (e.g. the integrator's step underflow)
//! leaves that point out, recorded in [`Recommendation::search`] with its
//! error; only if every grid point fails is the answer an error.
//!
//! Known limits: the effect is the model's prediction (docs/method.md 6); the
//! spread is over the given trials only (no model-parameter uncertainty).

use crate::dynamics::LigamentParameters;
use crate::insoles::{
    AngleCurves, ControllerMode, Insole, PredictError, Prediction, StanceTrial, JOINTS, PLANES,
};
use crate::model::Model;
use serde::{Deserialize, Serialize};

/// insole - barefoot phase means `[joint][plane][phase]`, degrees (order of
/// [`JOINTS`], [`PLANES`], P1..P4).
pub type PhaseEffects = [[[f64; 4]; 3]; 3];

/// Errors of the recommendation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RecommendError {
    /// The target does not parse or is inconsistent.
    #[error("target: {0}")]
    Target(String),
    /// The options are unusable (empty box, empty grid, bad steps).
    #[error("options: {0}")]
    Options(String),
    /// No trials were given.
    #[error("no trials")]
    NoTrials,
    /// The caller asked to stop ([`recommend_with_progress`]).
    #[error("cancelled")]
    Cancelled,
    /// A simulation failed, at this stiffness (None: barefoot).
    #[error("simulation at {insole:?}: {source}")]
    Simulation {
        /// The insole (None: barefoot).
        insole: Option<Insole>,
        /// The prediction error.
        source: PredictError,
    },
}

/// Which side of the value a constraint keeps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConstraintKind {
    /// difference >= value.
    AtLeast,
    /// difference <= value.
    AtMost,
    /// lo <= difference <= hi.
    Within,
}

/// One validated constraint on the insole - barefoot difference, degrees.
/// Serialises to the explicit input form (`kind` and `value_deg`), so a
/// serialised [`Target`] parses back to itself.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(into = "ConstraintOut")]
pub struct Constraint {
    /// Joint name (`tibia_calcaneus`, `calcaneus_midfoot`, `midfoot_forefoot`).
    pub joint: String,
    /// Plane name (`sagittal`, `coronal`, `transverse`).
    pub plane: String,
    /// Phases averaged (`P1`..`P4`), sorted, no duplicates.
    pub phases: Vec<String>,
    /// The kind.
    pub kind: ConstraintKind,
    /// `[lo, hi]` in degrees; None is the open end (at_least: `[v, None]`,
    /// at_most: `[None, v]`).
    pub bounds_deg: [Option<f64>; 2],
    #[serde(skip)]
    joint_index: usize,
    #[serde(skip)]
    plane_index: usize,
    #[serde(skip)]
    phase_indices: Vec<usize>,
}

impl Constraint {
    /// The difference this constraint reads from `e`: the mean over its phases, degrees.
    pub fn effect_deg(&self, e: &PhaseEffects) -> f64 {
        let row = &e[self.joint_index][self.plane_index];
        let n = self.phase_indices.len().max(1) as f64;
        self.phase_indices
            .iter()
            .filter_map(|&p| row.get(p))
            .sum::<f64>()
            / n
    }

    /// Margin of `effect` inside the constraint, degrees (module docs); >= 0 means met.
    pub fn margin_deg(&self, effect: f64) -> f64 {
        let lo = self.bounds_deg[0].map_or(f64::INFINITY, |lo| effect - lo);
        let hi = self.bounds_deg[1].map_or(f64::INFINITY, |hi| hi - effect);
        lo.min(hi)
    }
}

/// The serialised form of a [`Constraint`].
#[derive(Serialize)]
struct ConstraintOut {
    joint: String,
    plane: String,
    phases: Vec<String>,
    kind: ConstraintKind,
    value_deg: serde_json::Value,
}

impl From<Constraint> for ConstraintOut {
    fn from(c: Constraint) -> ConstraintOut {
        let value_deg = match (c.kind, c.bounds_deg) {
            (ConstraintKind::Within, [lo, hi]) => serde_json::json!([lo, hi]),
            (ConstraintKind::AtLeast, [lo, _]) => serde_json::json!(lo),
            (ConstraintKind::AtMost, [_, hi]) => serde_json::json!(hi),
        };
        ConstraintOut {
            joint: c.joint,
            plane: c.plane,
            phases: c.phases,
            kind: c.kind,
            value_deg,
        }
    }
}

/// A value: one number, or `[lo, hi]` for within.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum RawValue {
    One(f64),
    Range([f64; 2]),
}

/// The JSON form of a constraint (see module docs).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConstraint {
    joint: String,
    #[serde(default)]
    plane: Option<String>,
    phases: Vec<String>,
    #[serde(default)]
    kind: Option<ConstraintKind>,
    #[serde(default)]
    value_deg: Option<RawValue>,
    #[serde(default)]
    direction: Option<String>,
    #[serde(default)]
    by_at_least_deg: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTarget {
    constraints: Vec<RawConstraint>,
}

/// A validated target: `{"constraints": [...]}` (module docs). Deserialising
/// validates; a `within` without a value uses the built-in model's joint
/// range ([`Target::from_json_for_model`] takes another model's ranges).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "serde_json::Value")]
pub struct Target {
    /// The constraints, all to be met.
    pub constraints: Vec<Constraint>,
}

impl TryFrom<serde_json::Value> for Target {
    type Error = RecommendError;
    fn try_from(v: serde_json::Value) -> Result<Target, RecommendError> {
        Target::from_value(v, &crate::model::builtin())
    }
}

/// The directions of the convenience form: (name, plane, sign of the change).
const DIRECTIONS: [(&str, usize, f64); 6] = [
    ("increase_plantarflexion", 0, 1.0),
    ("increase_dorsiflexion", 0, -1.0),
    ("increase_eversion", 1, 1.0),
    ("increase_inversion", 1, -1.0),
    ("increase_abduction", 2, 1.0),
    ("increase_adduction", 2, -1.0),
];

/// Coordinates acting across each joint of [`JOINTS`] (built-in model names).
const JOINT_COORDINATES: [&[&str]; 3] = [
    &["ankle_angle", "subtalar_angle"],
    &["midtarsal_ap", "midtarsal_oblique"],
    &["tmt_ray1", "tmt_ray5"],
];

/// Half-width of the narrowest coordinate range acting across `joint`
/// (index into [`JOINTS`]) in `model`, degrees; None if the model lacks them.
pub fn joint_range_half_width_deg(model: &Model, joint: usize) -> Option<f64> {
    let names = JOINT_COORDINATES.get(joint)?;
    names
        .iter()
        .filter_map(|n| model.coordinates().iter().find(|c| c.name == *n))
        .map(|c| 0.5 * (c.range[1] - c.range[0]).to_degrees())
        .filter(|w| w.is_finite() && *w > 0.0)
        .reduce(f64::min)
}

fn finite(v: f64, what: &str) -> Result<f64, RecommendError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(RecommendError::Target(format!("{what} must be finite")))
    }
}

impl Target {
    /// Parses and validates a target from JSON text (module docs), using the
    /// built-in model for `within` without a value.
    pub fn from_json(text: &str) -> Result<Target, RecommendError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| RecommendError::Target(e.to_string()))?;
        Target::from_value(v, &crate::model::builtin())
    }

    /// As [`Target::from_json`], with `model`'s coordinate ranges.
    pub fn from_json_for_model(text: &str, model: &Model) -> Result<Target, RecommendError> {
        let v: serde_json::Value =
            serde_json::from_str(text).map_err(|e| RecommendError::Target(e.to_string()))?;
        Target::from_value(v, model)
    }

    /// Validates a JSON value (module docs).
    pub fn from_value(v: serde_json::Value, model: &Model) -> Result<Target, RecommendError> {
        let raw: RawTarget =
            serde_json::from_value(v).map_err(|e| RecommendError::Target(e.to_string()))?;
        if raw.constraints.is_empty() {
            return Err(RecommendError::Target("no constraints".into()));
        }
        let constraints = raw
            .constraints
            .into_iter()
            .enumerate()
            .map(|(i, c)| {
                validate(c, model)
                    .map_err(|e| RecommendError::Target(format!("constraint {i}: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Target { constraints })
    }
}

fn validate(c: RawConstraint, model: &Model) -> Result<Constraint, String> {
    let joint_index = JOINTS
        .iter()
        .position(|(_, n)| *n == c.joint)
        .ok_or_else(|| {
            format!(
                "unknown joint '{}' (tibia_calcaneus, calcaneus_midfoot, midfoot_forefoot)",
                c.joint
            )
        })?;
    let mut phase_indices = Vec::new();
    for p in &c.phases {
        let k = match p.as_str() {
            "P1" => 0,
            "P2" => 1,
            "P3" => 2,
            "P4" => 3,
            _ => return Err(format!("unknown phase '{p}' (P1..P4)")),
        };
        if phase_indices.contains(&k) {
            return Err(format!("phase '{p}' listed twice"));
        }
        phase_indices.push(k);
    }
    if phase_indices.is_empty() {
        return Err("no phases".into());
    }
    phase_indices.sort_unstable();
    let phases = phase_indices
        .iter()
        .map(|k| format!("P{}", k + 1))
        .collect();
    let plane_of = |name: &str| {
        PLANES
            .iter()
            .position(|(_, n)| *n == name)
            .ok_or_else(|| format!("unknown plane '{name}' (sagittal, coronal, transverse)"))
    };
    let (plane_index, kind, bounds) = match (&c.direction, c.kind) {
        (Some(_), Some(_)) => return Err("give either kind or direction, not both".into()),
        (Some(d), None) => {
            if c.value_deg.is_some() {
                return Err("direction takes by_at_least_deg, not value_deg".into());
            }
            let (_, plane, sign) = DIRECTIONS.iter().find(|(n, _, _)| n == d).ok_or_else(|| {
                format!(
                    "unknown direction '{d}' ({})",
                    DIRECTIONS.map(|(n, _, _)| n).join(", ")
                )
            })?;
            if let Some(p) = &c.plane {
                if plane_of(p)? != *plane {
                    return Err(format!("direction '{d}' is not in plane '{p}'"));
                }
            }
            let by = c.by_at_least_deg.ok_or("direction needs by_at_least_deg")?;
            if !by.is_finite() || by < 0.0 {
                return Err("by_at_least_deg must be finite and >= 0".into());
            }
            if *sign > 0.0 {
                (*plane, ConstraintKind::AtLeast, [Some(by), None])
            } else {
                (*plane, ConstraintKind::AtMost, [None, Some(-by)])
            }
        }
        (None, None) => return Err("needs kind (at_least, at_most, within) or direction".into()),
        (None, Some(kind)) => {
            if c.by_at_least_deg.is_some() {
                return Err("by_at_least_deg goes with direction".into());
            }
            let plane = plane_of(c.plane.as_deref().ok_or("needs plane")?)?;
            let bounds = match (kind, &c.value_deg) {
                (ConstraintKind::AtLeast, Some(RawValue::One(v))) => [
                    Some(finite(*v, "value_deg").map_err(|e| e.to_string())?),
                    None,
                ],
                (ConstraintKind::AtMost, Some(RawValue::One(v))) => [
                    None,
                    Some(finite(*v, "value_deg").map_err(|e| e.to_string())?),
                ],
                (ConstraintKind::Within, Some(RawValue::Range([lo, hi]))) => {
                    if !lo.is_finite() || !hi.is_finite() || lo > hi {
                        return Err("within needs finite [lo, hi] with lo <= hi".into());
                    }
                    [Some(*lo), Some(*hi)]
                }
                (ConstraintKind::Within, None) => {
                    let w = joint_range_half_width_deg(model, joint_index).ok_or_else(|| {
                        format!(
                            "the model has no coordinate ranges for '{}'; give value_deg [lo, hi]",
                            c.joint
                        )
                    })?;
                    [Some(-w), Some(w)]
                }
                (ConstraintKind::Within, Some(RawValue::One(_))) => {
                    return Err("within needs value_deg [lo, hi]".into())
                }
                (_, Some(RawValue::Range(_))) => {
                    return Err("at_least / at_most need one number value_deg".into())
                }
                (_, None) => return Err("needs value_deg".into()),
            };
            (plane, kind, bounds)
        }
    };
    Ok(Constraint {
        joint: c.joint,
        plane: PLANES
            .get(plane_index)
            .map(|(_, n)| n.to_string())
            .unwrap_or_default(),
        phases,
        kind,
        bounds_deg: bounds,
        joint_index,
        plane_index,
        phase_indices,
    })
}

/// Options of [`recommend`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RecommendOptions {
    /// Starting grid (default: the thesis' 54 combinations k_B 10..90 step 10,
    /// k_T 1..6 step 1; docs/method.md 6). Points outside the box are dropped.
    pub grid: Vec<Insole>,
    /// k_B box, N m/rad (default [10, 90], the thesis' tested range).
    pub bending_range: [f64; 2],
    /// k_T box, N m/rad (default [1, 6], the thesis' tested range).
    pub torsion_range: [f64; 2],
    /// First compass steps (s_B, s_T), N m/rad (default half the thesis grid
    /// spacing: [5, 0.5]).
    pub initial_step: [f64; 2],
    /// Stop when both steps are below these, N m/rad (default [0.5, 0.05]:
    /// a tenth of the thesis grid spacing, finer than an insole is printed).
    pub min_step: [f64; 2],
    /// At most this many refinement points simulated (default 24).
    pub max_refinement_points: usize,
    /// Score on the worst trial instead of the mean effect (default false).
    pub require_every_trial: bool,
    /// Controller mode of the simulations (default passive, thesis 6.3.8).
    pub controller: ControllerMode,
    /// Worker threads for the simulations (default 1; >= 1).
    pub threads: usize,
}

/// Most grid points one recommendation simulates (a 20 x 20 grid; the default has 54).
pub const MAX_GRID_POINTS: usize = 400;
/// Most refinement points one recommendation simulates.
pub const MAX_REFINEMENT_POINTS: usize = 200;
/// Most worker threads.
pub const MAX_THREADS: usize = 64;

/// The body of `POST /v1/patients/{id}/insole-recommendation`:
/// `{"target": {"constraints": [...]}, "options": {...}}` (options optional,
/// every field of [`RecommendOptions`] optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecommendationRequest {
    /// The target.
    pub target: Target,
    /// Search options (defaults: the thesis' 54-point grid, the thesis box).
    #[serde(default)]
    pub options: RecommendOptions,
}

/// The thesis' 54 combinations k_B 10..90 x k_T 1..6.
pub fn thesis_54() -> Vec<Insole> {
    crate::insoles::thesis_69()
        .into_iter()
        .filter(|i| i.bending > 0.0 && i.torsion > 0.0)
        .collect()
}

impl Default for RecommendOptions {
    fn default() -> Self {
        RecommendOptions {
            grid: thesis_54(),
            bending_range: [10.0, 90.0],
            torsion_range: [1.0, 6.0],
            initial_step: [5.0, 0.5],
            min_step: [0.5, 0.05],
            max_refinement_points: 24,
            require_every_trial: false,
            controller: ControllerMode::Passive,
            threads: 1,
        }
    }
}

/// The answer's verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The recommended stiffness meets every constraint (on the mean effect,
    /// or on every trial with `require_every_trial`).
    Achieved,
    /// No stiffness in the box achieves the target; `stiffness` is the
    /// closest one (the largest worst margin) and each constraint's
    /// `shortfall_deg` says by how much it misses.
    NoStiffnessAchieves,
}

/// Spread of one quantity over the trials, degrees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Mean over trials.
    pub mean: f64,
    /// Sample standard deviation (n - 1); 0 for one trial.
    pub sd: f64,
    /// Smallest over trials.
    pub min: f64,
    /// Largest over trials.
    pub max: f64,
}

impl Spread {
    fn of(v: &[f64]) -> Spread {
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let sd = if v.len() > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        } else {
            0.0
        };
        Spread {
            mean,
            sd,
            min: v.iter().copied().fold(f64::INFINITY, f64::min),
            max: v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// One constraint at the recommended stiffness.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ConstraintResult {
    /// The constraint.
    pub constraint: Constraint,
    /// Its effect (mean over its phases) over the trials, degrees.
    pub effect_deg: Spread,
    /// Per trial, in input order, degrees.
    pub per_trial_deg: Vec<f64>,
    /// Margin of the mean effect, degrees (>= 0: met).
    pub margin_deg: f64,
    /// The mean effect meets it.
    pub met: bool,
    /// Every trial's effect meets it.
    pub met_by_every_trial: bool,
    /// How far the mean effect misses it, degrees (0 when met).
    pub shortfall_deg: f64,
}

/// One simulated point of the search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchPoint {
    /// k_B, N m/rad.
    pub bending: f64,
    /// k_T, N m/rad.
    pub torsion: f64,
    /// Score (smallest margin), degrees; None if a simulation failed.
    pub score_deg: Option<f64>,
    /// `grid` or `refinement`.
    pub stage: String,
    /// The failure, if a simulation at this point failed (the point is then
    /// left out of the search).
    pub error: Option<String>,
}

/// The recommendation (JSON body of `POST /v1/patients/{id}/insole-recommendation`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Recommendation {
    /// Achieved, or no stiffness in range achieves the target.
    pub verdict: Verdict,
    /// A sentence for the clinician.
    pub message: String,
    /// The recommended (or, if not achieved, closest) stiffness, N m/rad.
    pub stiffness: Insole,
    /// Its score: the smallest margin over constraints, degrees.
    pub score_deg: f64,
    /// Every constraint met by every trial.
    pub every_trial_meets: bool,
    /// Per constraint.
    pub constraints: Vec<ConstraintResult>,
    /// The predicted effect `{JOINT: {PLANE: {P1..P4: Spread}}}`, degrees.
    pub effect: serde_json::Value,
    /// Number of trials.
    pub trials: usize,
    /// Every simulated point, in order.
    pub search: Vec<SearchPoint>,
}

/// What the search asks of a patient: the effects of one insole on every trial.
pub trait EffectModel: Sync {
    /// Number of trials.
    fn trial_count(&self) -> usize;
    /// insole - barefoot phase means per trial, degrees.
    fn effects(&self, insole: Insole) -> Result<Vec<PhaseEffects>, RecommendError>;
}

/// A patient's trials prepared for simulation: the reference torques and
/// barefoot phase means of each trial, computed once.
pub struct SimulatedPatient<'a> {
    trials: &'a [StanceTrial],
    predictions: Vec<Prediction<'a>>,
    barefoot: Vec<PhaseEffects>,
    mode: ControllerMode,
}

fn simulate_phase_means(
    p: &Prediction<'_>,
    model: &Model,
    insole: Option<Insole>,
    mode: ControllerMode,
) -> Result<PhaseEffects, RecommendError> {
    p.simulate(insole, mode)
        .and_then(|r| AngleCurves::from_frames(model, &r.q))
        .map(|c| c.phase_means())
        .map_err(|source| RecommendError::Simulation { insole, source })
}

impl<'a> SimulatedPatient<'a> {
    /// Prepares `trials` (default ligaments) and simulates each barefoot.
    pub fn new(
        trials: &'a [StanceTrial],
        mode: ControllerMode,
    ) -> Result<SimulatedPatient<'a>, RecommendError> {
        if trials.is_empty() {
            return Err(RecommendError::NoTrials);
        }
        let predictions = trials
            .iter()
            .map(|t| {
                Prediction::new(t, LigamentParameters::default()).map_err(|source| {
                    RecommendError::Simulation {
                        insole: None,
                        source,
                    }
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let barefoot = predictions
            .iter()
            .zip(trials)
            .map(|(p, t)| simulate_phase_means(p, &t.model, None, mode))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SimulatedPatient {
            trials,
            predictions,
            barefoot,
            mode,
        })
    }

    /// Barefoot phase means per trial, degrees.
    pub fn barefoot(&self) -> &[PhaseEffects] {
        &self.barefoot
    }
}

impl EffectModel for SimulatedPatient<'_> {
    fn trial_count(&self) -> usize {
        self.predictions.len()
    }
    fn effects(&self, insole: Insole) -> Result<Vec<PhaseEffects>, RecommendError> {
        self.predictions
            .iter()
            .zip(&self.barefoot)
            .zip(self.trials)
            .map(|((p, bare), t)| {
                let pm = simulate_phase_means(p, &t.model, Some(insole), self.mode)?;
                let mut d = [[[0.0; 4]; 3]; 3];
                for j in 0..3 {
                    for q in 0..3 {
                        for k in 0..4 {
                            d[j][q][k] = pm[j][q][k] - bare[j][q][k];
                        }
                    }
                }
                Ok(d)
            })
            .collect()
    }
}

/// Recommends a stiffness for `trials` (one patient, one or several trials
/// and legs) meeting `target` (module docs). Simulates barefoot once per
/// trial, then the grid and the refinement.
pub fn recommend(
    trials: &[StanceTrial],
    target: &Target,
    options: &RecommendOptions,
) -> Result<Recommendation, RecommendError> {
    check_options(options)?;
    let patient = SimulatedPatient::new(trials, options.controller)?;
    recommend_with(&patient, target, options)
}

/// Progress of [`recommend_with_progress`]: called with (points simulated,
/// most points the search may simulate) before each point (a point is one
/// simulation of every trial; barefoot counts as one); returning false
/// stops the search with [`RecommendError::Cancelled`].
pub type ProgressFn<'a> = &'a (dyn Fn(usize, usize) -> bool + Sync);

/// An [`EffectModel`] that reports progress and stops on request.
struct Watched<'a> {
    inner: &'a dyn EffectModel,
    done: std::sync::atomic::AtomicUsize,
    total: usize,
    report: ProgressFn<'a>,
}

impl EffectModel for Watched<'_> {
    fn trial_count(&self) -> usize {
        self.inner.trial_count()
    }
    fn effects(&self, insole: Insole) -> Result<Vec<PhaseEffects>, RecommendError> {
        use std::sync::atomic::Ordering;
        if !(self.report)(self.done.load(Ordering::Relaxed), self.total) {
            return Err(RecommendError::Cancelled);
        }
        let r = self.inner.effects(insole);
        self.done.fetch_add(1, Ordering::Relaxed);
        r
    }
}

/// As [`recommend`], reporting progress and stopping when `report` returns
/// false (checked before barefoot and before each point).
pub fn recommend_with_progress(
    trials: &[StanceTrial],
    target: &Target,
    options: &RecommendOptions,
    report: ProgressFn<'_>,
) -> Result<Recommendation, RecommendError> {
    check_options(options)?;
    let total = 1 + options.grid.len() + options.max_refinement_points;
    if !report(0, total) {
        return Err(RecommendError::Cancelled);
    }
    let patient = SimulatedPatient::new(trials, options.controller)?;
    recommend_with_progress_on(&patient, 1, target, options, report)
}

/// The search of [`recommend_with_progress`] on any [`EffectModel`];
/// `done` points were simulated before (1: the barefoot runs).
pub fn recommend_with_progress_on(
    model: &dyn EffectModel,
    done: usize,
    target: &Target,
    options: &RecommendOptions,
    report: ProgressFn<'_>,
) -> Result<Recommendation, RecommendError> {
    check_options(options)?;
    let total = 1 + options.grid.len() + options.max_refinement_points;
    let watched = Watched {
        inner: model,
        done: std::sync::atomic::AtomicUsize::new(done),
        total,
        report,
    };
    let r = recommend_with(&watched, target, options)?;
    report(total, total);
    Ok(r)
}

/// Stops the search when a point was cancelled (not a failed simulation).
fn cancelled(evals: &[Result<Vec<PhaseEffects>, RecommendError>]) -> Result<(), RecommendError> {
    if evals
        .iter()
        .any(|e| matches!(e, Err(RecommendError::Cancelled)))
    {
        Err(RecommendError::Cancelled)
    } else {
        Ok(())
    }
}

fn check_options(o: &RecommendOptions) -> Result<(), RecommendError> {
    let ok_range =
        |r: [f64; 2]| r[0].is_finite() && r[1].is_finite() && r[0] >= 0.0 && r[0] <= r[1];
    if !ok_range(o.bending_range) || !ok_range(o.torsion_range) {
        return Err(RecommendError::Options(
            "ranges must be finite [lo, hi] with 0 <= lo <= hi".into(),
        ));
    }
    // Bounds on the work one request may ask for (an HTTP body sets these).
    if o.grid.len() > MAX_GRID_POINTS
        || o.max_refinement_points > MAX_REFINEMENT_POINTS
        || o.threads > MAX_THREADS
    {
        return Err(RecommendError::Options(format!(
            "at most {MAX_GRID_POINTS} grid points, {MAX_REFINEMENT_POINTS} refinement points, {MAX_THREADS} threads"
        )));
    }
    let pos = |s: [f64; 2]| s.iter().all(|v| v.is_finite() && *v > 0.0);
    if !pos(o.initial_step) || !pos(o.min_step) {
        return Err(RecommendError::Options(
            "steps must be finite and > 0".into(),
        ));
    }
    Ok(())
}

fn inside(o: &RecommendOptions, i: &Insole) -> bool {
    i.bending >= o.bending_range[0]
        && i.bending <= o.bending_range[1]
        && i.torsion >= o.torsion_range[0]
        && i.torsion <= o.torsion_range[1]
}

fn score(target: &Target, effects: &[PhaseEffects], every_trial: bool) -> f64 {
    target
        .constraints
        .iter()
        .map(|c| {
            let per: Vec<f64> = effects.iter().map(|e| c.effect_deg(e)).collect();
            if every_trial {
                per.iter()
                    .map(|v| c.margin_deg(*v))
                    .fold(f64::INFINITY, f64::min)
            } else {
                c.margin_deg(Spread::of(&per).mean)
            }
        })
        .fold(f64::INFINITY, f64::min)
}

/// Evaluates `points` over `threads` workers, results in input order.
fn evaluate_all(
    model: &dyn EffectModel,
    points: &[Insole],
    threads: usize,
) -> Vec<Result<Vec<PhaseEffects>, RecommendError>> {
    let threads = threads.max(1).min(points.len().max(1));
    let next = std::sync::atomic::AtomicUsize::new(0);
    let mut results: Vec<Option<Result<Vec<PhaseEffects>, RecommendError>>> =
        (0..points.len()).map(|_| None).collect();
    std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        let Some(p) = points.get(i) else { break };
                        mine.push((i, model.effects(*p)));
                    }
                    mine
                })
            })
            .collect();
        for h in handles {
            if let Ok(list) = h.join() {
                for (i, r) in list {
                    if let Some(slot) = results.get_mut(i) {
                        *slot = Some(r);
                    }
                }
            }
        }
    });
    results
        .into_iter()
        .map(|r| {
            r.unwrap_or_else(|| {
                Err(RecommendError::Options(
                    "a simulation thread panicked".into(),
                ))
            })
        })
        .collect()
}

/// Scores evaluated points into `seen` and `search`; a failed simulation is
/// recorded (score None, its error) and left out of the search.
#[allow(clippy::too_many_arguments)]
fn record(
    target: &Target,
    every: bool,
    stage: &str,
    points: &[Insole],
    evals: Vec<Result<Vec<PhaseEffects>, RecommendError>>,
    seen: &mut Vec<(Insole, Vec<PhaseEffects>, f64)>,
    search: &mut Vec<SearchPoint>,
    first_error: &mut Option<RecommendError>,
) {
    for (p, e) in points.iter().zip(evals) {
        let (score_deg, error) = match e {
            Ok(e) => {
                let sc = score(target, &e, every);
                seen.push((*p, e, sc));
                (Some(sc), None)
            }
            Err(err) => {
                let msg = err.to_string();
                first_error.get_or_insert(err);
                (None, Some(msg))
            }
        };
        search.push(SearchPoint {
            bending: p.bending,
            torsion: p.torsion,
            score_deg,
            stage: stage.into(),
            error,
        });
    }
}

/// The search of [`recommend`] on any [`EffectModel`] (module docs).
pub fn recommend_with(
    model: &dyn EffectModel,
    target: &Target,
    options: &RecommendOptions,
) -> Result<Recommendation, RecommendError> {
    check_options(options)?;
    if model.trial_count() == 0 {
        return Err(RecommendError::NoTrials);
    }
    let grid: Vec<Insole> = options
        .grid
        .iter()
        .copied()
        .filter(|i| inside(options, i))
        .collect();
    if grid.is_empty() {
        return Err(RecommendError::Options(
            "no grid point inside the stiffness box".into(),
        ));
    }
    let every = options.require_every_trial;
    let mut search = Vec::new();
    let mut seen: Vec<(Insole, Vec<PhaseEffects>, f64)> = Vec::new();
    let mut first_error = None;
    let evals = evaluate_all(model, &grid, options.threads);
    cancelled(&evals)?;
    record(
        target,
        every,
        "grid",
        &grid,
        evals,
        &mut seen,
        &mut search,
        &mut first_error,
    );
    // Best grid point (first on ties: the grid's order).
    let mut best: Option<(Insole, Vec<PhaseEffects>, f64)> = None;
    for p in &seen {
        if best.as_ref().is_none_or(|b| p.2 > b.2) {
            best = Some(p.clone());
        }
    }
    let Some((mut centre, mut centre_effects, mut centre_score)) = best else {
        return Err(first_error.unwrap_or(RecommendError::Options("nothing simulated".into())));
    };
    let mut step = options.initial_step;
    let mut refined = 0usize;
    let clamp = |v: f64, r: [f64; 2]| v.clamp(r[0], r[1]);
    while (step[0] >= options.min_step[0] || step[1] >= options.min_step[1])
        && refined < options.max_refinement_points
    {
        let mut cand = Vec::new();
        for (db, dt) in [
            (step[0], 0.0),
            (-step[0], 0.0),
            (0.0, step[1]),
            (0.0, -step[1]),
        ] {
            let p = Insole {
                bending: clamp(centre.bending + db, options.bending_range),
                torsion: clamp(centre.torsion + dt, options.torsion_range),
            };
            let known = search.iter().any(|q| {
                (q.bending - p.bending).abs() < 1e-9 && (q.torsion - p.torsion).abs() < 1e-9
            }) || cand.iter().any(|q: &Insole| q == &p);
            if !known && refined + cand.len() < options.max_refinement_points {
                cand.push(p);
            }
        }
        let evals = evaluate_all(model, &cand, options.threads);
        cancelled(&evals)?;
        refined += cand.len();
        record(
            target,
            every,
            "refinement",
            &cand,
            evals,
            &mut seen,
            &mut search,
            &mut first_error,
        );
        // The best of the centre's four neighbours, simulated now or before.
        let mut improved = false;
        for (p, e, s) in &seen {
            let db = (p.bending - centre.bending).abs();
            let dt = (p.torsion - centre.torsion).abs();
            let neighbour = (db > 0.0 && db <= step[0] + 1e-9 && dt < 1e-9)
                || (dt > 0.0 && dt <= step[1] + 1e-9 && db < 1e-9);
            if neighbour && *s > centre_score + 1e-9 {
                centre = *p;
                centre_effects = e.clone();
                centre_score = *s;
                improved = true;
            }
        }
        if !improved {
            step = [step[0] * 0.5, step[1] * 0.5];
        }
    }
    Ok(report(
        target,
        centre,
        &centre_effects,
        centre_score,
        search,
    ))
}

fn report(
    target: &Target,
    stiffness: Insole,
    effects: &[PhaseEffects],
    score_deg: f64,
    search: Vec<SearchPoint>,
) -> Recommendation {
    let constraints: Vec<ConstraintResult> = target
        .constraints
        .iter()
        .map(|c| {
            let per: Vec<f64> = effects.iter().map(|e| c.effect_deg(e)).collect();
            let spread = Spread::of(&per);
            let margin = c.margin_deg(spread.mean);
            ConstraintResult {
                constraint: c.clone(),
                met: margin >= 0.0,
                met_by_every_trial: per.iter().all(|v| c.margin_deg(*v) >= 0.0),
                shortfall_deg: (-margin).max(0.0),
                margin_deg: margin,
                per_trial_deg: per,
                effect_deg: spread,
            }
        })
        .collect();
    let every_trial_meets = constraints.iter().all(|c| c.met_by_every_trial);
    let verdict = if score_deg >= 0.0 {
        Verdict::Achieved
    } else {
        Verdict::NoStiffnessAchieves
    };
    let message = match verdict {
        Verdict::Achieved => format!(
            "k_B = {:.1} N m/rad, k_T = {:.2} N m/rad meets the target with a margin of {:.2} deg{}",
            stiffness.bending,
            stiffness.torsion,
            score_deg,
            if every_trial_meets {
                " in every trial"
            } else {
                " on the mean (not in every trial)"
            }
        ),
        Verdict::NoStiffnessAchieves => format!(
            "no stiffness in range achieves this; the closest is k_B = {:.1} N m/rad, k_T = {:.2} N m/rad, missing by up to {:.2} deg",
            stiffness.bending, stiffness.torsion, -score_deg
        ),
    };
    let mut jm = serde_json::Map::new();
    for (j, (_, jn)) in JOINTS.iter().enumerate() {
        let mut pm = serde_json::Map::new();
        for (p, (_, pn)) in PLANES.iter().enumerate() {
            let mut phm = serde_json::Map::new();
            for k in 0..4 {
                let v: Vec<f64> = effects.iter().map(|e| e[j][p][k]).collect();
                phm.insert(
                    format!("P{}", k + 1),
                    serde_json::to_value(Spread::of(&v)).unwrap_or(serde_json::Value::Null),
                );
            }
            pm.insert(pn.to_string(), serde_json::Value::Object(phm));
        }
        jm.insert(jn.to_string(), serde_json::Value::Object(pm));
    }
    Recommendation {
        verdict,
        message,
        stiffness,
        score_deg,
        every_trial_meets,
        constraints,
        effect: serde_json::Value::Object(jm),
        trials: effects.len(),
        search,
    }
}
