//! Calibration (inversion) of the micro-parameters against measured TRS / UCS / E, validation on
//! held-out compositions and prediction of new ones. See docs/CALIBRATION.md.
//!
//! Layers:
//! * [`params`]: named parameters (material entries and arbitrary numeric scene values) and ties;
//! * [`eval`]: the evaluator (cached specimens, common random numbers, parallel jobs);
//! * [`optim`]: Levenberg-Marquardt and Nelder-Mead over log-parameters;
//! * this module: the paper's stepwise plan (R1..R4) and the joint fit, validation, prediction;
//! * [`report`]: materials file, JSON, Markdown and PNG outputs; [`cli`]: the commands.

pub mod cli;
pub mod eval;
pub mod fidelity;
pub mod optim;
pub mod params;
pub mod report;

use crate::material::{pair_index, Composition, Kind, Materials};
use crate::measured::{same_composition, MeasuredRow, MeasuredSet, Property, SimulatedRow};
use eval::{Case, CaseResult, Evaluator};
use optim::{OptOptions, OptResult};
use params::{apply_ties, Param, ParamSet, Tie};
use serde::Serialize;

/// How the parameters are fitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Strategy {
    /// The paper's sequence: R1 (Co, Co-Co, parallel bond) on CoX100, R2 (WC, Co-WC, WC-WC) on
    /// CoX-WC, R3 (Ni, Co-Ni, Ni-Ni) on CoX-Ni, R4 (Ni-WC) on CoX-WC-Ni.
    Stepwise,
    /// All free parameters at once on all calibration data.
    Joint,
}

/// Which optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Optimizer {
    /// Levenberg-Marquardt on the z-scores (finite-difference Jacobian + Broyden updates).
    Lm,
    /// Nelder-Mead simplex on the sum of squared z-scores.
    NelderMead,
}

/// The Table 8 compositions (validation in the paper), held out of fitting by default.
pub const PAPER_HOLD_OUT: [&str; 2] = ["CoX90-WC5-Ni5", "CoX80-WC10-Ni10"];

/// Moduli and strengths stay within this factor of the start table's values by default.
pub const DEFAULT_BOUND_FACTOR: f64 = 10.0;

/// The bounds of a free parameter (absolute values).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ParamBound {
    pub parameter: String,
    pub lower: f64,
    pub upper: f64,
    /// Where the fit ended: "lower", "upper" or "" (inside).
    pub at: String,
}

/// The bounds of `p` under `cfg`, given the calibration's start table.
pub fn bounds_of(p: &Param, start: &ParamSet, cfg: &CalibrationConfig) -> (f64, f64) {
    match cfg.bounds.iter().find(|(q, _, _)| q == p) {
        Some((_, lo, hi)) => (*lo, *hi),
        None => p.default_bounds(cfg.bounds_centre.as_ref().unwrap_or(start).get(p), cfg.bound_factor),
    }
}

/// Configuration of a calibration.
#[derive(Debug, Clone)]
pub struct CalibrationConfig {
    pub strategy: Strategy,
    pub optimizer: Optimizer,
    pub opt: OptOptions,
    /// Compositions (by the file's name or by the label `CoX90-WC5-Ni5`) never used in fitting.
    pub hold_out: Vec<String>,
    /// Extra free parameters (e.g. `Param::Scene("extensions.interface_strength_factor.wc")`),
    /// with the step that fits them in the stepwise strategy (None: the last step with data).
    pub extra_free: Vec<(Param, Option<String>)>,
    /// Parameters the plan would free that are held at their step's start value instead, with the
    /// step named (None: every step that frees it): a direction the data do not identify
    /// (docs/CALIBRATION.md, the Co-WC strengths) costs Jacobian points and lets the optimiser
    /// wander.
    pub hold: Vec<(Param, Option<String>)>,
    /// Levenberg-Marquardt: central differences for the parameters that can respond on one side
    /// only ([`Param::one_sided`]: the bond strengths) and forward ones for the rest, instead of
    /// `opt.central` for all.
    pub mixed_differences: bool,
    /// Relative sigma used where a row has no (or a zero) standard deviation.
    pub std_fallback_rel: f64,
    /// Also simulate every calibration composition at the start parameters (the "before" column).
    pub baseline: bool,
    /// One line per evaluated batch on stderr.
    pub progress: bool,
    /// Default bounds of moduli and strengths: within this factor of the start table's value
    /// (`Param::default_bounds`; infinite: unbounded).
    pub bound_factor: f64,
    /// Explicit bounds (absolute values) that replace the defaults of their parameters.
    pub bounds: Vec<(Param, f64, f64)>,
    /// First Jacobians for the Levenberg-Marquardt fits of the steps they name (a step whose
    /// free parameters and targets match uses it instead of finite differences): the corrected
    /// fits of a multi-fidelity calibration start from the previous fit's Jacobians.
    pub warm_jacobians: Vec<StepJacobian>,
    /// The table the default bounds (a factor `bound_factor` either way) are centred on; None:
    /// the calibration's start. The corrected fits of a multi-fidelity calibration start from the
    /// previous fit and keep the box of the original start table.
    pub bounds_centre: Option<ParamSet>,
    /// Multi-fidelity: each corrected fit starts from the previous fit's Jacobians (rescaled by
    /// the ratios) instead of finite differences.
    pub carry_jacobians: bool,
    /// Multi-fidelity: round 0 checks the start table itself at the fine resolution (its ratios
    /// correct the first cheap fit) instead of fitting the cheap model first. For a start table
    /// that is already a cheap-resolution calibration it spares one whole cheap fit.
    pub via_check_start: bool,
}

/// A step's Jacobian of the z-scores with respect to the optimiser coordinates of its free
/// parameters (log-ratios, or the change itself for a friction coefficient): rows in the order
/// of `targets`, columns in the order of `free`. The coordinates are offsets from the step's
/// start, so a Jacobian carries over to a fit that starts elsewhere.
#[derive(Debug, Clone)]
pub struct StepJacobian {
    pub step: String,
    pub free: Vec<String>,
    pub targets: Vec<Target>,
    pub rows: Vec<Vec<f64>>,
}

impl CalibrationConfig {
    /// Whether the Levenberg-Marquardt Jacobian takes central differences for `p`: the bond
    /// strengths alone under `mixed_differences`, otherwise `opt.central` for every parameter.
    pub fn central_for(&self, p: &Param) -> bool {
        if self.mixed_differences {
            p.one_sided()
        } else {
            self.opt.central
        }
    }
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        CalibrationConfig {
            strategy: Strategy::Stepwise,
            optimizer: Optimizer::Lm,
            opt: OptOptions::default(),
            hold_out: PAPER_HOLD_OUT.iter().map(|s| s.to_string()).collect(),
            extra_free: Vec::new(),
            hold: Vec::new(),
            mixed_differences: false,
            std_fallback_rel: 0.05,
            baseline: true,
            progress: false,
            bound_factor: DEFAULT_BOUND_FACTOR,
            bounds: Vec::new(),
            warm_jacobians: Vec::new(),
            bounds_centre: None,
            carry_jacobians: false,
            via_check_start: false,
        }
    }
}

/// A calibration target.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Target {
    pub composition_name: String,
    pub composition: Composition,
    pub property: Property,
    pub mean: f64,
    pub std: Option<f64>,
    /// The weight's sigma: std, or `std_fallback_rel x mean` where std is missing or zero.
    pub sigma: f64,
}

impl Target {
    /// The same composition (by name) and property; the measured values may differ.
    pub fn same_row(&self, other: &Target) -> bool {
        self.composition_name == other.composition_name && self.property == other.property
    }

    fn from_row(r: &MeasuredRow, fallback: f64) -> Target {
        let sigma = match r.std {
            Some(s) if s > 0.0 => s,
            _ => fallback * r.mean,
        };
        Target {
            composition_name: r.composition_name.clone(),
            composition: r.composition,
            property: r.property,
            mean: r.mean,
            std: r.std,
            sigma,
        }
    }
}

/// A held parameter and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Held {
    pub parameter: String,
    pub reason: String,
}

/// One step of a plan.
#[derive(Debug, Clone)]
pub struct StepPlan {
    pub name: String,
    pub description: String,
    pub targets: Vec<Target>,
    pub free: Vec<Param>,
    pub held: Vec<Held>,
    /// Ties applied while fitting (held parameters that follow the free ones).
    pub ties: Vec<Tie>,
    /// Ties applied before the step (its parameters start at start x ratios fitted so far); they
    /// are the final values when the step has no data.
    pub init_ties: Vec<Tie>,
}

/// Which step a composition belongs to: R1 CoX only, R2 with WC, R3 with Ni, R4 with both.
pub fn step_of(c: &Composition) -> usize {
    match (c.wc_wt > 0.0, c.ni_wt > 0.0) {
        (false, false) => 0,
        (true, false) => 1,
        (false, true) => 2,
        (true, true) => 3,
    }
}

fn cb(a: Kind, b: Kind) -> Param {
    Param::ContactBondStrength(pair_index(a, b))
}

/// Lists a tie's target as held (with the tie's reason) and hands the tie on.
fn held_tie(t: Tie, held: &mut Vec<Held>) -> Tie {
    held.push(Held {
        parameter: t.target.name(),
        reason: t.reason.clone(),
    });
    t
}

/// Why the additive steps hold a pair's parallel-bond shear strength (it stays free with `--free`).
const PB_SHEAR_HELD: &str = "the Co-WC parallel bonds did not break in shear in the R2 tests of the paper's data: a 16% change of their shear strength left every TRS, UCS and E unchanged, bit for bit (they fail in tension); free it with --free when a material breaks its bonds in shear";

fn pbn(a: Kind, b: Kind) -> Param {
    Param::PairParallelBondNormalStrength(pair_index(a, b))
}

fn pbs(a: Kind, b: Kind) -> Param {
    Param::PairParallelBondShearStrength(pair_index(a, b))
}

/// Is `name` one of the hold-out entries (by name or by label)?
pub fn is_held_out(hold_out: &[String], name: &str, c: &Composition) -> bool {
    hold_out.iter().any(|h| h == name || *h == c.label())
}

/// The names a calibration report lists as fitted: each case's name in the data file, and its
/// label (`CoX100`) where the name differs, so that `validate` leaves a fitted composition out
/// whatever another file calls it (it matches by name or label).
pub fn fit_composition_names(cases: &[eval::Case]) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for c in cases {
        for n in [c.name.clone(), c.composition.label()] {
            if !out.contains(&n) {
                out.push(n);
            }
        }
    }
    out
}

/// The entries of a hold-out list that match no composition of `measured`.
pub fn unmatched_hold_outs<'a>(hold_out: &'a [String], measured: &MeasuredSet) -> Vec<&'a String> {
    hold_out
        .iter()
        .filter(|h| {
            !measured
                .rows
                .iter()
                .any(|r| is_held_out(std::slice::from_ref(*h), &r.composition_name, &r.composition))
        })
        .collect()
}

/// The paper's stepwise plan for the calibration rows (hold-outs already removed).
pub fn paper_steps(rows: &[&MeasuredRow], fallback: f64) -> Vec<StepPlan> {
    use Kind::*;
    let mut steps = Vec::new();
    let defs: [(&str, &str); 4] = [
        ("R1", "Co particle, Co-Co contact bond and the parallel bond shared by all pairs, on CoX100"),
        ("R2", "WC particle, Co-WC and WC-WC contact and parallel bonds, on the CoX-WC compositions"),
        ("R3", "Ni particle, Co-Ni and Ni-Ni contact and parallel bonds, on the CoX-Ni compositions"),
        ("R4", "Ni-WC contact bond, on the CoX-WC-Ni compositions"),
    ];
    // (parameter, properties that identify it)
    let strength = [Property::Trs, Property::Ucs];
    for (k, (name, desc)) in defs.iter().enumerate() {
        let targets: Vec<Target> = rows
            .iter()
            .filter(|r| step_of(&r.composition) == k)
            .map(|r| Target::from_row(r, fallback))
            .collect();
        let props: Vec<Property> = targets.iter().map(|t| t.property).collect();
        let has = |ps: &[Property]| ps.iter().any(|p| props.contains(p));
        let mut free = Vec::new();
        let mut held = Vec::new();
        let mut ties = Vec::new();
        let mut init_ties = Vec::new();
        let cand = |p: Param, by: &[Property], why_missing: &str, free: &mut Vec<Param>, held: &mut Vec<Held>| {
            if has(by) {
                free.push(p);
            } else {
                held.push(Held {
                    parameter: p.name(),
                    reason: why_missing.into(),
                });
            }
        };
        match k {
            0 => {
                cand(cb(Co, Co), &[Property::Trs], "no TRS of CoX100 in the calibration data", &mut free, &mut held);
                cand(
                    Param::ParallelBondStrength,
                    &[Property::Ucs],
                    "no UCS of CoX100 in the calibration data",
                    &mut free,
                    &mut held,
                );
                cand(
                    Param::ParticleModulus(Co),
                    &[Property::E],
                    "no E of CoX100 in the calibration data",
                    &mut free,
                    &mut held,
                );
                held.push(Held {
                    parameter: Param::ParallelBondModulus.name(),
                    reason: "not identified by R1's data: E, TRS and UCS of CoX100 fix a stiffness scale, a strength scale and the tensile/compressive strength ratio; how the stiffness splits between the particle contacts (E_c) and the parallel bonds (E_bar, about 9% of a bond's normal stiffness at Table 6 values) would need a fourth measurement (e.g. Poisson's ratio), so E_bar keeps its start value and the Co modulus carries E".into(),
                });
            }
            1 | 2 => {
                // R2 (WC) and R3 (Ni): the same plan for one additive x
                let (x, label, start, tie_reason) = if k == 1 {
                    (
                        WC,
                        "CoX-WC",
                        "start: ",
                        "WC-WC bonds are at most 1.9% of all bonds (Table 1: 10 wt% WC), too few for TRS/UCS/E to identify their strength; it keeps the paper's WC-WC/Co-WC ratio",
                    )
                } else {
                    (
                        Ni,
                        "CoX-Ni",
                        "",
                        "Ni-Ni bonds are a few per cent of all bonds at most, too few to be identified; it keeps the paper's Ni-Ni/Co-Ni ratio",
                    )
                };
                init_ties.push(Tie::new(
                    Param::ParticleModulus(x),
                    &[Param::ParticleModulus(Co)],
                    &format!("{start}paper value x the Co modulus ratio of R1"),
                ));
                let cb_start = format!("{start}paper value x the Co-Co strength ratio of R1");
                init_ties.push(Tie::new(cb(Co, x), &[cb(Co, Co)], &cb_start));
                init_ties.push(Tie::new(cb(x, x), &[cb(Co, Co)], &cb_start));
                cand(
                    cb(Co, x),
                    &strength,
                    &format!("no TRS or UCS of a {label} composition in the calibration data"),
                    &mut free,
                    &mut held,
                );
                // the tensile strength of the Co-additive binder bridges, apart from the Co-Co ones
                cand(
                    pbn(Co, x),
                    &[Property::Trs],
                    &format!("no TRS of a {label} composition in the calibration data"),
                    &mut free,
                    &mut held,
                );
                held.push(Held {
                    parameter: pbs(Co, x).name(),
                    reason: PB_SHEAR_HELD.into(),
                });
                // the additive particle's friction (Table 5: WC 0.05): once bonds break, the
                // friction of the contacts at additive grains carries the compressive load
                cand(
                    Param::ParticleFriction(x),
                    &[Property::Ucs],
                    &format!("no UCS of a {label} composition in the calibration data"),
                    &mut free,
                    &mut held,
                );
                cand(
                    Param::ParticleModulus(x),
                    &[Property::E],
                    &format!("no E of a {label} composition in the calibration data"),
                    &mut free,
                    &mut held,
                );
                // the additive-additive bonds follow the Co-additive ones, each keeping its start ratio
                for (t, src) in [(cb(x, x), cb(Co, x)), (pbn(x, x), pbn(Co, x)), (pbs(x, x), pbs(Co, x))] {
                    ties.push(held_tie(Tie::new(t, &[src], tie_reason), &mut held));
                }
            }
            _ => {
                init_ties.push(Tie::new(
                    cb(Ni, WC),
                    &[cb(Co, WC), cb(Co, Ni)],
                    "paper value x the geometric mean of the Co-WC and Co-Ni strength ratios",
                ));
                for (t, a, b) in [(pbn(Ni, WC), pbn(Co, WC), pbn(Co, Ni)), (pbs(Ni, WC), pbs(Co, WC), pbs(Co, Ni))] {
                    init_ties.push(held_tie(
                        Tie::new(
                            t,
                            &[a, b],
                            "paper value x the geometric mean of the Co-WC and Co-Ni parallel-bond strength ratios (R4's data are few: the contact bond alone is fitted)",
                        ),
                        &mut held,
                    ));
                }
                cand(
                    cb(Ni, WC),
                    &[Property::Trs, Property::Ucs, Property::E],
                    "no data of a CoX-WC-Ni composition in the calibration data",
                    &mut free,
                    &mut held,
                );
            }
        }
        if targets.is_empty() {
            held.clear();
            for t in &init_ties {
                held.push(Held {
                    parameter: t.target.name(),
                    reason: format!("no calibration data for this step: {}", t.reason),
                });
            }
            free.clear();
            ties.clear();
        }
        steps.push(StepPlan {
            name: name.to_string(),
            description: desc.to_string(),
            targets,
            free,
            held,
            ties,
            init_ties,
        });
    }
    steps
}

/// The steps' names, for the errors of `--free` and `--hold`.
fn step_names(steps: &[StepPlan]) -> String {
    steps.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", ")
}

/// Reason recorded for a parameter held by [`CalibrationConfig::hold`].
pub const HOLD_REASON: &str = "held at the step's start value by --hold";

/// Takes the parameters of `cfg.hold` out of the free lists of their steps (and lists them as
/// held); an error names a parameter that is not free where the hold asks for it, or that
/// `--free` frees too.
fn apply_holds(steps: &mut [StepPlan], cfg: &CalibrationConfig) -> anyhow::Result<()> {
    let free_lists = |steps: &[StepPlan]| -> String {
        steps
            .iter()
            .filter(|s| !s.free.is_empty())
            .map(|s| format!("{}: {}", s.name, s.free.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")))
            .collect::<Vec<_>>()
            .join("; ")
    };
    for (p, at) in &cfg.hold {
        let flag = match at {
            Some(a) => format!("--hold {}@{a}", p.name()),
            None => format!("--hold {}", p.name()),
        };
        anyhow::ensure!(
            !cfg.extra_free.iter().any(|(q, _)| q == p),
            "{flag}: the same parameter is given to --free; hold it or free it, not both"
        );
        if let Some(a) = at {
            anyhow::ensure!(steps.iter().any(|s| &s.name == a), "{flag}: no step {a} (steps: {})", step_names(steps));
        }
        let mut found = false;
        for s in steps.iter_mut().filter(|s| at.as_ref().is_none_or(|a| &s.name == a)) {
            if let Some(k) = s.free.iter().position(|q| q == p) {
                s.free.remove(k);
                s.held.push(Held {
                    parameter: p.name(),
                    reason: HOLD_REASON.into(),
                });
                found = true;
            }
        }
        anyhow::ensure!(
            found,
            "{flag}: not a free parameter {} (free: {})",
            at.as_ref().map(|a| format!("of step {a}")).unwrap_or_else(|| "of any step".into()),
            free_lists(steps)
        );
    }
    Ok(())
}

/// Summary of one step's optimisation.
#[derive(Debug, Clone, Serialize)]
pub struct StepOutcome {
    pub name: String,
    pub description: String,
    pub compositions: Vec<String>,
    pub targets: usize,
    pub free: Vec<String>,
    pub held: Vec<Held>,
    pub fitted: bool,
    pub note: String,
    pub iterations: usize,
    /// Parameter points evaluated.
    pub evaluations: usize,
    pub objective_start: f64,
    pub objective_end: f64,
    pub stop_reason: String,
    /// The finite differences of the Levenberg-Marquardt Jacobian per free parameter (`central`
    /// or `forward`, in the order of `free`); empty for Nelder-Mead or a step not fitted.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub differences: Vec<String>,
    pub simulations: usize,
    pub wall_seconds: f64,
    /// The bounds of the free parameters and whether the fit ended on one.
    pub bounds: Vec<ParamBound>,
    /// Every evaluated point: the optimiser coordinates (log-ratios to the step's start; for a
    /// friction coefficient the change itself) and the z-scores.
    pub trace: Vec<optim::TracePoint>,
    /// The fit's last Jacobian (Levenberg-Marquardt only), for a following fit to start from.
    #[serde(skip)]
    pub jacobian: Option<StepJacobian>,
}

/// One composition and property: measured against simulated.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub composition: String,
    pub cox_wt: f64,
    pub wc_wt: f64,
    pub ni_wt: f64,
    pub property: Property,
    pub measured: f64,
    pub measured_std: Option<f64>,
    pub sigma: f64,
    pub simulated: f64,
    /// Standard deviation of the simulated value over the seeds.
    pub seed_std: f64,
    pub seed_values: Vec<f64>,
    pub error_pct: f64,
    /// (simulated - measured) / sigma.
    pub z: f64,
    pub within_10pct: bool,
    /// |z| <= 1 (only where the file gives a standard deviation).
    pub within_1std: Option<bool>,
    /// At the start parameters (calibration only, when the baseline was run).
    pub start_simulated: Option<f64>,
    /// A published simulated value (the paper's PFC2D), when given.
    pub reference_simulated: Option<f64>,
    pub reference_error_pct: Option<f64>,
    pub step: String,
}

/// A parameter before and after.
#[derive(Debug, Clone, Serialize)]
pub struct ParamChange {
    pub parameter: String,
    pub before: f64,
    pub after: f64,
    pub ratio: f64,
    pub status: String,
}

/// A finished calibration.
#[derive(Debug, Clone, Serialize)]
pub struct Calibration {
    pub strategy: Strategy,
    pub optimizer: Optimizer,
    pub measured_file: String,
    pub settings: eval::EvalSettings,
    pub scene: String,
    pub scene_sets: Vec<String>,
    /// Fitted scene values (`path=value`, from `--free` scene paths): part of the calibrated model
    /// but not of the materials file; `validate` and `predict` apply them from the report, the
    /// lab commands take them as `--set`.
    pub fitted_sets: Vec<String>,
    pub hold_out: Vec<String>,
    /// Compositions used in fitting (validate predicts the others).
    pub fit_compositions: Vec<String>,
    pub steps: Vec<StepOutcome>,
    pub targets: Vec<Comparison>,
    pub parameters: Vec<ParamChange>,
    pub simulations: usize,
    pub simulated_seconds: f64,
    pub wall_seconds: f64,
    pub notes: Vec<String>,
    /// A multi-fidelity calibration's rounds (`--via`); absent for a single-resolution one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fidelity: Option<fidelity::FidelityLog>,
    #[serde(skip)]
    pub start: ParamSet,
    #[serde(skip)]
    pub result: ParamSet,
}

/// Cases (one per composition) for a list of targets.
pub fn cases_for(targets: &[Target]) -> Vec<Case> {
    let mut cases: Vec<Case> = Vec::new();
    for t in targets {
        match cases.iter_mut().find(|c| same_composition(&c.composition, &t.composition)) {
            Some(c) => {
                if !c.properties.contains(&t.property) {
                    c.properties.push(t.property)
                }
            }
            None => cases.push(Case {
                name: t.composition_name.clone(),
                composition: t.composition,
                properties: vec![t.property],
            }),
        }
    }
    cases
}

/// Looks up a simulated property of a target in case results.
pub fn lookup<'a>(results: &'a [CaseResult], c: &Composition, p: Property) -> Option<&'a eval::PropStats> {
    results.iter().find(|r| same_composition(&r.composition, c)).and_then(|r| r.properties.get(&p))
}

/// z-scores of targets from case results (None if any is missing or a job failed).
fn residuals(targets: &[Target], results: &[CaseResult]) -> Option<Vec<f64>> {
    if results.iter().any(|r| r.error.is_some()) {
        return None;
    }
    targets
        .iter()
        .map(|t| lookup(results, &t.composition, t.property).map(|s| (s.mean - t.mean) / t.sigma))
        .collect()
}

/// The parameters a plan touches, in a stable order (for the before/after table).
fn all_params() -> Vec<Param> {
    let mut v = vec![
        Param::ParticleModulus(Kind::Co),
        Param::ParticleModulus(Kind::WC),
        Param::ParticleModulus(Kind::Ni),
        Param::ParticleFriction(Kind::WC),
        Param::ParticleFriction(Kind::Ni),
    ];
    for i in 0..6 {
        v.push(Param::ContactBondStrength(i));
    }
    v.push(Param::ParallelBondModulus);
    v.push(Param::ParallelBondStrength);
    for i in 0..6 {
        v.push(Param::PairParallelBondNormalStrength(i));
        v.push(Param::PairParallelBondShearStrength(i));
    }
    v
}

/// The rows of a measured set whose compositions are not in `exclude` (hold-out or fitted).
pub fn kept_rows<'a>(measured: &'a MeasuredSet, exclude: &[String]) -> Vec<&'a MeasuredRow> {
    measured
        .rows
        .iter()
        .filter(|r| !is_held_out(exclude, &r.composition_name, &r.composition))
        .collect()
}

/// The comparison rows of a calibration's targets at its result (`fin`), with the start values
/// (`baseline`) and published values beside; each row names its step (`step_names` in plan
/// order for the stepwise strategy).
fn comparisons(
    targets: &[Target],
    fin: &[CaseResult],
    baseline: Option<&[CaseResult]>,
    reference: &[SimulatedRow],
    strategy: Strategy,
    step_names: &[String],
) -> Vec<Comparison> {
    targets
        .iter()
        .map(|t| {
            let step = match strategy {
                Strategy::Joint => "joint".to_string(),
                Strategy::Stepwise => step_names.get(step_of(&t.composition)).cloned().unwrap_or_default(),
            };
            compare(
                t,
                lookup(fin, &t.composition, t.property),
                baseline.and_then(|b| lookup(b, &t.composition, t.property)).map(|s| s.mean),
                reference_value(reference, &t.composition, t.property),
                &step,
            )
        })
        .collect()
}

/// Builds one comparison row.
pub fn compare(t: &Target, sim: Option<&eval::PropStats>, start: Option<f64>, reference: Option<f64>, step: &str) -> Comparison {
    let (simulated, seed_std, seed_values) = match sim {
        Some(s) => (s.mean, s.seed_std, s.values.clone()),
        None => (f64::NAN, f64::NAN, Vec::new()),
    };
    let error_pct = 100.0 * (simulated - t.mean) / t.mean;
    let z = (simulated - t.mean) / t.sigma;
    Comparison {
        composition: t.composition_name.clone(),
        cox_wt: t.composition.cox_wt,
        wc_wt: t.composition.wc_wt,
        ni_wt: t.composition.ni_wt,
        property: t.property,
        measured: t.mean,
        measured_std: t.std,
        sigma: t.sigma,
        simulated,
        seed_std,
        seed_values,
        error_pct,
        z,
        within_10pct: error_pct.abs() <= 10.0,
        within_1std: t.std.filter(|s| *s > 0.0).map(|_| z.abs() <= 1.0),
        start_simulated: start,
        reference_simulated: reference,
        reference_error_pct: reference.map(|r| 100.0 * (r - t.mean) / t.mean),
        step: step.into(),
    }
}

/// The reference (published) simulated value of a composition and property.
pub fn reference_value(refs: &[SimulatedRow], c: &Composition, p: Property) -> Option<f64> {
    refs.iter()
        .find(|r| r.property == p && same_composition(&r.composition, c))
        .map(|r| r.simulated)
}

/// The same compositions and properties in the same order (their measured values may differ:
/// a multi-fidelity correction divides them by the resolution ratios).
fn same_rows(a: &[Target], b: &[Target]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(a, b)| a.same_row(b))
}

/// Fits the free parameters of one step; returns the best point and the optimiser's result.
fn fit_step(
    ev: &Evaluator,
    cur: &ParamSet,
    start: &ParamSet,
    free: &[Param],
    ties: &[Tie],
    targets: &[Target],
    cfg: &CalibrationConfig,
    warm: Option<&[Vec<f64>]>,
) -> (ParamSet, OptResult, Vec<ParamBound>) {
    let cases = cases_for(targets);
    let v0: Vec<f64> = free.iter().map(|p| cur.get(p)).collect();
    let point = |x: &[f64]| -> ParamSet {
        let mut ps = cur.clone();
        for (k, p) in free.iter().enumerate() {
            ps.set(p, p.value_at(v0[k], x[k]));
        }
        apply_ties(&mut ps, start, ties);
        ps
    };
    let t0 = std::time::Instant::now();
    let mut f = |xs: &[Vec<f64>]| -> Vec<Option<Vec<f64>>> {
        let pts: Vec<ParamSet> = xs.iter().map(|x| point(x)).collect();
        let out: Vec<Option<Vec<f64>>> = ev.evaluate(&pts, &cases).iter().map(|rs| residuals(targets, rs)).collect();
        if cfg.progress {
            for (x, r) in xs.iter().zip(&out) {
                let xs: Vec<String> = x
                    .iter()
                    .zip(free.iter().zip(&v0))
                    .map(|(v, (p, v0))| format!("{:.3}", p.value_at(*v0, *v) / v0))
                    .collect();
                let zs: Vec<String> = r.as_ref().map(|r| r.iter().map(|z| format!("{z:.2}")).collect()).unwrap_or_default();
                eprintln!(
                    "  [{:.0} s, {} sims] ratios [{}] z [{}] objective {:.3}",
                    t0.elapsed().as_secs_f64(),
                    ev.simulations(),
                    xs.join(", "),
                    zs.join(", "),
                    optim::objective(r)
                );
            }
        }
        out
    };
    // bounds in optimiser coordinates from this step's start (a start outside is projected into the box)
    let limits: Vec<(f64, f64)> = free.iter().map(|p| bounds_of(p, start, cfg)).collect();
    let mut opt = cfg.opt.clone();
    (opt.lower, opt.upper) = free
        .iter()
        .zip(&v0)
        .zip(&limits)
        .map(|((p, v), &(lo, hi))| {
            let lx = p.coordinate_of(*v, lo);
            (lx, p.coordinate_of(*v, hi).max(lx))
        })
        .unzip();
    opt.central_columns = free.iter().map(|p| cfg.central_for(p)).collect();
    let x0 = vec![0.0; free.len()];
    let r = match cfg.optimizer {
        Optimizer::Lm => optim::levenberg_marquardt_from(&mut f, &x0, warm, &opt),
        Optimizer::NelderMead => optim::nelder_mead(&mut f, &x0, 0.2, &opt),
    };
    let bounds = free
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let (lower, upper) = limits[k];
            let at = if r.x[k] <= opt.lower[k] {
                "lower"
            } else if r.x[k] >= opt.upper[k] {
                "upper"
            } else {
                ""
            };
            ParamBound {
                parameter: p.name(),
                lower,
                upper,
                at: at.into(),
            }
        })
        .collect();
    (point(&r.x), r, bounds)
}

/// The steps of a calibration of `rows` under `cfg`: the strategy's plan with `cfg.extra_free`
/// added and `cfg.hold` taken out. Errors name a `--free` or `--hold` that does not fit the plan;
/// `gpu-dem calibrate` calls this before anything runs.
pub fn plan(rows: &[&MeasuredRow], cfg: &CalibrationConfig) -> anyhow::Result<Vec<StepPlan>> {
    let mut steps = match cfg.strategy {
        Strategy::Stepwise => paper_steps(rows, cfg.std_fallback_rel),
        Strategy::Joint => {
            let st = paper_steps(rows, cfg.std_fallback_rel);
            let mut j = StepPlan {
                name: "joint".into(),
                description: "all free parameters at once on all calibration data".into(),
                targets: Vec::new(),
                free: Vec::new(),
                held: Vec::new(),
                ties: Vec::new(),
                init_ties: Vec::new(),
            };
            for s in &st {
                j.targets.extend(s.targets.iter().cloned());
                j.free.extend(s.free.iter().cloned());
                j.held.extend(s.held.iter().cloned());
                if s.targets.is_empty() {
                    // no data: the step's parameters follow the fitted ratios throughout
                    j.ties.extend(s.init_ties.iter().cloned());
                } else {
                    // a step with data ties its held parameters at its start in stepwise (R4's
                    // Ni-WC parallel bonds: the geometric mean of the Co-WC and Co-Ni ratios); in
                    // the one joint step they follow the fitted ratios throughout, set before the
                    // step's own ties, which may read them
                    for t in &s.init_ties {
                        if !s.free.contains(&t.target) && !s.ties.iter().any(|u| u.target == t.target) {
                            j.ties.push(t.clone());
                        }
                    }
                    j.ties.extend(s.ties.iter().cloned());
                    // their start: paper x the ratios of the start (= paper values)
                }
            }
            vec![j]
        }
    };
    // extra free parameters
    for (p, at) in &cfg.extra_free {
        let idx = match at {
            Some(name) => steps
                .iter()
                .position(|s| &s.name == name)
                .ok_or_else(|| anyhow::anyhow!("--free {}@{name}: no step {name} (steps: {})", p.name(), step_names(&steps)))?,
            None => steps.iter().rposition(|s| !s.targets.is_empty()).unwrap_or(0),
        };
        anyhow::ensure!(
            !steps[idx].targets.is_empty(),
            "--free {}: step {} has no calibration data",
            p.name(),
            steps[idx].name
        );
        anyhow::ensure!(
            !steps[idx].free.contains(p),
            "--free {}: already free in step {} (given twice, or free there by default)",
            p.name(),
            steps[idx].name
        );
        steps[idx].free.push(p.clone());
    }
    // a parameter freed with --free is no tie's target in its step any more (a tie would set it
    // from its sources at every evaluation, and the fit could not move it)
    for s in &mut steps {
        let free = s.free.clone();
        s.ties.retain(|t| !free.contains(&t.target));
    }
    apply_holds(&mut steps, cfg)?;
    for (k, (p, _, _)) in cfg.bounds.iter().enumerate() {
        anyhow::ensure!(!cfg.bounds[..k].iter().any(|(q, _, _)| q == p), "--bound {}: given twice", p.name());
        anyhow::ensure!(
            steps.iter().any(|s| s.free.contains(p)),
            "--bound {}: not a free parameter of any step ({}), so the bound would do nothing",
            p.name(),
            step_names(&steps)
        );
    }
    Ok(steps)
}

/// `start` with each free scene value (`cfg.extra_free`) that it does not hold set to the
/// scene's value: where a calibration of such a value starts.
pub fn with_scene_starts(start: &ParamSet, cfg: &CalibrationConfig, scene: &crate::scene::Scene) -> anyhow::Result<ParamSet> {
    let mut start = start.clone();
    for (p, _) in &cfg.extra_free {
        if let Param::Scene(path) = p {
            if !start.get(p).is_finite() {
                start.set(p, scene_value(scene, path)?);
            }
        }
    }
    Ok(start)
}

/// The note a calibration gives when its E data are compared with beams loaded faster than the
/// quasi-static default: the bending E is then fitted in the start-up transient.
pub fn e_speed_note(settings: &eval::EvalSettings, scene: &crate::scene::Scene, properties: impl IntoIterator<Item = Property>) -> Option<String> {
    let speed = scene.bending.speed_m_s;
    let quasi_static = crate::scene::BendingSpec::default().speed_m_s;
    let e_data = properties.into_iter().any(|p| p == Property::E);
    (settings.e_from_bending && e_data && speed > quasi_static).then(|| {
        format!(
            "e_gpa from the beams loaded at {speed} m/s: above the quasi-static {quasi_static} m/s the bending E is fitted in the start-up transient and reads low (docs/LAB.md, \"The speed ramp, the travel cap and the bending E\")"
        )
    })
}

/// Runs a calibration. `start` is the starting point (usually the paper's materials); the
/// evaluator's reference materials build the specimens. `reference` values (the paper's own
/// simulated values) only fill a column of the report.
pub fn calibrate(ev: &Evaluator, start: &ParamSet, measured: &MeasuredSet, reference: &[SimulatedRow], cfg: &CalibrationConfig) -> anyhow::Result<Calibration> {
    let t0 = std::time::Instant::now();
    let mut notes = Vec::new();
    for h in unmatched_hold_outs(&cfg.hold_out, measured) {
        notes.push(format!("hold-out `{h}` matches no composition of {}", measured.file));
    }
    let rows = kept_rows(measured, &cfg.hold_out);
    anyhow::ensure!(
        !rows.is_empty(),
        "{}: every row is held out (hold-out: {}), nothing to calibrate on",
        measured.file,
        cfg.hold_out.join(", ")
    );
    let start = with_scene_starts(start, cfg, &ev.base.scene)?;
    notes.extend(e_speed_note(&ev.settings, &ev.base.scene, rows.iter().map(|r| r.property)));
    // the optimiser moves moduli, strengths and scene values on a log scale (`v0 exp(x)`): one
    // that starts at 0 cannot move, and the report says so instead of calling it fitted
    for (p, _) in &cfg.extra_free {
        if !p.linear_scale() && start.get(p) == 0.0 {
            notes.push(format!(
                "--free {} starts at 0, where the optimiser's log scale cannot move it: it stays 0; give it a start above 0 (--set, or the materials file) to fit it",
                p.name()
            ));
        }
    }
    let steps = plan(&rows, cfg)?;
    // validate the scene parameters once
    if let Some(t) = rows.first() {
        ev.scene_for(&start, &t.composition_name, &t.composition).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let all_targets: Vec<Target> = rows.iter().map(|r| Target::from_row(r, cfg.std_fallback_rel)).collect();
    let all_cases = cases_for(&all_targets);
    let baseline = if cfg.baseline {
        Some(ev.evaluate(std::slice::from_ref(&start), &all_cases).remove(0))
    } else {
        None
    };
    let mut cur = start.clone();
    let mut outcomes = Vec::new();
    let mut status: std::collections::BTreeMap<String, String> = Default::default();
    for s in &steps {
        let ts = std::time::Instant::now();
        let sims0 = ev.simulations();
        apply_ties(&mut cur, &start, &s.init_ties);
        let comps: Vec<String> = cases_for(&s.targets).into_iter().map(|c| c.name).collect();
        for h in &s.held {
            status.entry(h.parameter.clone()).or_insert_with(|| format!("held ({})", s.name));
        }
        let mut out = StepOutcome {
            name: s.name.clone(),
            description: s.description.clone(),
            compositions: comps,
            targets: s.targets.len(),
            free: s.free.iter().map(|p| p.name()).collect(),
            held: s.held.clone(),
            fitted: false,
            note: String::new(),
            iterations: 0,
            evaluations: 0,
            objective_start: f64::NAN,
            objective_end: f64::NAN,
            stop_reason: String::new(),
            differences: Vec::new(),
            simulations: 0,
            wall_seconds: 0.0,
            bounds: Vec::new(),
            trace: Vec::new(),
            jacobian: None,
        };
        if cfg.progress {
            eprintln!(
                "step {}: {} targets, free: {}",
                s.name,
                s.targets.len(),
                s.free.iter().map(|p| p.name()).collect::<Vec<_>>().join(", ")
            );
        }
        if s.targets.is_empty() {
            out.note = format!(
                "no calibration data for {}: its parameters are the start values scaled by the ratios already fitted ({})",
                s.name,
                s.init_ties.iter().map(|t| t.describe()).collect::<Vec<_>>().join("; ")
            );
            notes.push(out.note.clone());
        } else if s.free.is_empty() {
            out.note = "no free parameter is identified by this step's data".into();
        } else {
            for p in &s.free {
                status.insert(p.name(), format!("fitted ({})", s.name));
            }
            for t in &s.ties {
                status.insert(t.target.name(), format!("tied ({}): {}", s.name, t.describe()));
            }
            let free_names: Vec<String> = s.free.iter().map(|p| p.name()).collect();
            let warm = cfg
                .warm_jacobians
                .iter()
                .find(|w| w.step == s.name && w.free == free_names && same_rows(&w.targets, &s.targets))
                .map(|w| &w.rows[..]);
            let (best, r, bounds) = fit_step(ev, &cur, &start, &s.free, &s.ties, &s.targets, cfg, warm);
            cur = best;
            // a step whose start point did not evaluate moved nothing: its parameters are not
            // fitted, whatever the plan meant them to be
            let start_failed = !r.objective.is_finite();
            if start_failed {
                for p in &s.free {
                    status.insert(p.name(), format!("not fitted ({}): {}", s.name, r.stop_reason));
                }
                notes.push(format!("{}: not fitted, {}; its parameters keep their start values", s.name, r.stop_reason));
            }
            if !r.jacobian.is_empty() {
                out.jacobian = Some(StepJacobian {
                    step: s.name.clone(),
                    free: free_names,
                    targets: s.targets.clone(),
                    rows: r.jacobian.clone(),
                });
            }
            for b in &bounds {
                if !b.at.is_empty() && !start_failed {
                    status.insert(b.parameter.clone(), format!("fitted ({}), at its {} bound", s.name, b.at));
                }
            }
            out.bounds = bounds;
            out.fitted = !start_failed;
            out.iterations = r.iterations;
            out.evaluations = r.evaluations;
            out.objective_start = r.trace.first().map(|t| t.objective).unwrap_or(f64::NAN);
            out.objective_end = r.objective;
            out.stop_reason = r.stop_reason.clone();
            if cfg.optimizer == Optimizer::Lm {
                out.differences = s
                    .free
                    .iter()
                    .map(|p| if cfg.central_for(p) { "central" } else { "forward" }.to_string())
                    .collect();
            }
            out.trace = r.trace;
        }
        out.simulations = ev.simulations() - sims0;
        out.wall_seconds = ts.elapsed().as_secs_f64();
        outcomes.push(out);
    }
    // final values of every calibration target (cache hits where nothing changed)
    let fin = ev.evaluate(std::slice::from_ref(&cur), &all_cases).remove(0);
    if let Some(e) = fin.iter().find_map(|r| r.error.clone()) {
        notes.push(format!("a simulation at the calibrated parameters failed: {e}"));
    }
    let step_names: Vec<String> = steps.iter().map(|s| s.name.clone()).collect();
    let targets = comparisons(&all_targets, &fin, baseline.as_deref(), reference, cfg.strategy, &step_names);
    if let Some(n) = seed_noise_note(&targets) {
        notes.push(n);
    }
    let mut plist = all_params();
    for (p, _) in &cfg.extra_free {
        plist.push(p.clone());
    }
    let parameters = plist
        .iter()
        .map(|p| {
            let (b, a) = (start.get(p), cur.get(p));
            ParamChange {
                parameter: p.name(),
                before: b,
                after: a,
                ratio: a / b,
                status: status.get(&p.name()).cloned().unwrap_or_else(|| "not calibrated".into()),
            }
        })
        .collect();
    let fitted_sets = fitted_sets_of(&cur);
    notes.extend(fitted_sets_note(&fitted_sets));
    notes.extend(record_genesis(&mut cur.materials, &ev.reference));
    let fit_compositions = fit_composition_names(&all_cases);
    Ok(Calibration {
        strategy: cfg.strategy,
        optimizer: cfg.optimizer,
        measured_file: measured.file.clone(),
        settings: ev.settings.clone(),
        scene: ev.base.path.display().to_string(),
        scene_sets: Vec::new(),
        fitted_sets,
        hold_out: cfg.hold_out.clone(),
        fit_compositions,
        steps: outcomes,
        targets,
        parameters,
        simulations: ev.simulations(),
        simulated_seconds: ev.simulated_seconds(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        notes,
        fidelity: None,
        start,
        result: cur,
    })
}

/// The fitted scene values of a point (`path=value`).
fn fitted_sets_of(ps: &ParamSet) -> Vec<String> {
    ps.overrides.iter().map(|(p, v)| format!("{p}={v}")).collect()
}

pub(crate) const FITTED_SETS_NOTE: &str = "fitted scene values, not in the materials file";

/// The note that tells where fitted scene values go (None without any).
fn fitted_sets_note(sets: &[String]) -> Option<String> {
    (!sets.is_empty()).then(|| {
        format!(
            "{FITTED_SETS_NOTE}: validate and predict apply them from this report; lab commands need `--set {}`",
            sets.join(" --set ")
        )
    })
}

pub(crate) const SEED_NOISE_NOTE: &str = "the seed standard error exceeds half the measurement sigma";

/// Targets whose seed standard error (seed sd / sqrt(seeds)) exceeds half their sigma: there the
/// simulated mean carries as much packing noise as the measurement allows error, and a fit follows
/// the specimens as much as the material. A note naming them, or `None`.
pub fn seed_noise_note(targets: &[Comparison]) -> Option<String> {
    let noisy: Vec<String> = targets
        .iter()
        .filter(|t| t.seed_values.len() >= 2)
        .filter_map(|t| {
            let se = t.seed_std / (t.seed_values.len() as f64).sqrt();
            (se > 0.5 * t.sigma).then(|| format!("{} {} (seed SE {se:.3e}, sigma {:.3e})", t.composition, t.property.key(), t.sigma))
        })
        .collect();
    if noisy.is_empty() {
        None
    } else {
        Some(format!(
            "{SEED_NOISE_NOTE} for {}: the fit follows these specimens as much as the material; use more seeds (`--compression-seeds N` for UCS and E: blocks are cheap) or a finer resolution",
            noisy.join(", ")
        ))
    }
}

/// A numeric value of a scene by its `--set` path.
pub fn scene_value(scene: &crate::scene::Scene, path: &str) -> anyhow::Result<f64> {
    let v = serde_json::to_value(scene)?;
    let mut cur = &v;
    for seg in path.split('.') {
        cur = cur.get(seg).ok_or_else(|| anyhow::anyhow!("free parameter `{path}`: no scene field `{seg}`"))?;
    }
    cur.as_f64()
        .ok_or_else(|| anyhow::anyhow!("free parameter `{path}` is not a number in the scene"))
}

/// A validation (or any prediction of measured rows).
#[derive(Debug, Clone, Serialize)]
pub struct Validation {
    pub measured_file: String,
    pub materials_file: String,
    pub settings: eval::EvalSettings,
    pub excluded: Vec<String>,
    /// Why the `excluded` compositions were not predicted ("used for fitting" unless the
    /// command named the compositions to predict).
    pub excluded_because: String,
    pub rows: Vec<Comparison>,
    pub simulations: usize,
    pub wall_seconds: f64,
    pub notes: Vec<String>,
}

/// [`Validation::excluded_because`] of the compositions a calibration report lists as fitted.
pub const EXCLUDED_AS_FITTED: &str = "used for fitting";

/// Predicts every row of `measured` whose composition is not in `exclude` (the fitted ones).
pub fn validate(ev: &Evaluator, ps: &ParamSet, measured: &MeasuredSet, exclude: &[String], reference: &[SimulatedRow], fallback: f64) -> Validation {
    let t0 = std::time::Instant::now();
    let rows = kept_rows(measured, exclude);
    let targets: Vec<Target> = rows.iter().map(|r| Target::from_row(r, fallback)).collect();
    let cases = cases_for(&targets);
    let res = if cases.is_empty() {
        Vec::new()
    } else {
        ev.evaluate(std::slice::from_ref(ps), &cases).remove(0)
    };
    let mut notes = Vec::new();
    for r in &res {
        if let Some(e) = &r.error {
            notes.push(format!("{}: {e}", r.name));
        }
    }
    if targets.is_empty() {
        notes.push("every composition of the file was used for fitting: nothing to validate".into());
    }
    let rows = targets
        .iter()
        .map(|t| {
            compare(
                t,
                lookup(&res, &t.composition, t.property),
                None,
                reference_value(reference, &t.composition, t.property),
                "validation",
            )
        })
        .collect();
    Validation {
        measured_file: measured.file.clone(),
        materials_file: String::new(),
        settings: ev.settings.clone(),
        excluded: exclude.to_vec(),
        excluded_because: EXCLUDED_AS_FITTED.into(),
        rows,
        simulations: ev.simulations(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        notes,
    }
}

/// A prediction of a new composition.
#[derive(Debug, Clone, Serialize)]
pub struct Prediction {
    pub composition: String,
    pub cox_wt: f64,
    pub wc_wt: f64,
    pub ni_wt: f64,
    pub materials_file: String,
    pub settings: eval::EvalSettings,
    pub properties: Vec<PredictedValue>,
    pub simulations: usize,
    pub wall_seconds: f64,
    pub error: Option<String>,
}

/// One predicted property with its seed spread.
#[derive(Debug, Clone, Serialize)]
pub struct PredictedValue {
    pub property: Property,
    pub unit: String,
    pub mean: f64,
    pub seed_std: f64,
    pub std_error: f64,
    pub seed_values: Vec<f64>,
}

/// Predicts properties of a composition.
pub fn predict(ev: &Evaluator, ps: &ParamSet, c: &Composition, props: &[Property]) -> Prediction {
    let t0 = std::time::Instant::now();
    let name = c.label();
    let case = Case {
        name: name.clone(),
        composition: *c,
        properties: props.to_vec(),
    };
    let r = ev.evaluate(std::slice::from_ref(ps), std::slice::from_ref(&case)).remove(0).remove(0);
    let properties = props
        .iter()
        .filter_map(|p| {
            r.properties.get(p).map(|s| PredictedValue {
                property: *p,
                unit: p.unit().into(),
                mean: s.mean,
                seed_std: s.seed_std,
                std_error: s.std_error,
                seed_values: s.values.clone(),
            })
        })
        .collect();
    Prediction {
        composition: name,
        cox_wt: c.cox_wt,
        wc_wt: c.wc_wt,
        ni_wt: c.ni_wt,
        materials_file: String::new(),
        settings: ev.settings.clone(),
        properties,
        simulations: ev.simulations(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        error: r.error,
    }
}

/// How the note of [`record_genesis`] begins.
pub const GENESIS_NOTE: &str = "the table's `genesis` entry records the start table's packing particle";

/// Records in a fitted table what its specimens were packed as, [`Materials::genesis`]: the
/// evaluator's reference (start) table's genesis particle, where it differs from the fitted
/// table's own Co and kappa, so that the fitted table builds the specimens it was fitted on
/// again. Returns the note the report makes of it.
pub fn record_genesis(fitted: &mut Materials, reference: &Materials) -> Option<String> {
    fitted.genesis = None;
    let g = reference.genesis_material();
    if g == fitted.genesis_material() {
        return None;
    }
    fitted.genesis = g;
    fitted.genesis.as_ref().map(|g| {
        format!(
            "{GENESIS_NOTE} (modulus {:.6e} Pa, density {} kg/m3, friction {}, kappa {}): the specimens were packed with it and given each point's materials after, and a scene using the table packs them so again",
            g.particle.modulus_pa, g.particle.density_kg_m3, g.particle.friction, g.contact_stiffness_ratio
        )
    })
}

/// Materials of a calibration result.
pub fn result_materials(c: &Calibration) -> &Materials {
    &c.result.materials
}
