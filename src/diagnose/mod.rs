//! Discrepancy diagnosis: which model extension (if any) explains why the calibrated base model
//! misses measured TRS / UCS / E. See docs/DIAGNOSIS.md.
//!
//! * [`library`]: the candidate extensions (named, 0-2 parameters each, physical basis and
//!   signature);
//! * [`Diagnoser`]: the evaluators (the calibration's [`Evaluator`], common random numbers, reused
//!   specimens) and [`Diagnoser::diagnose`], the method: a local linear surrogate (one
//!   forward-difference Jacobian over the base and all candidate parameters), joint fits of base +
//!   candidate parameters, leave-one-composition-out error, AICc, a parametric-bootstrap null for
//!   the selection thresholds, then direct runs at the fitted points (with chord refinement);
//! * [`synth`]: synthetic measured data with a hidden effect; [`report`], [`cli`]: outputs and
//!   the `diagnose` / `synth` commands.

pub mod cli;
pub mod report;
pub mod stats;
pub mod via;

use crate::calibrate::eval::{Case, EvalSettings, Evaluator};
use crate::calibrate::params::{apply_ties, Param, ParamSet, Tie};
use crate::material::{pair_index, Composition, CountConvention, Kind, Materials};
use crate::measured::{same_composition, MeasuredSet, Property};
use crate::scene::LoadedScene;
use serde::Serialize;

/// One parameter of a candidate: a numeric scene path, moved in `x` coordinates (value = start x
/// exp(x) for `log`, start + x otherwise), clamped to [lo, hi].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CandParam {
    pub path: String,
    pub start: f64,
    /// Forward-difference step in x (also the size the linear surrogate is a secant over).
    pub step: f64,
    pub log: bool,
    pub lo: f64,
    pub hi: f64,
    /// Prior standard deviation in x (keeps the fits of small data sets regular).
    pub prior: f64,
    pub unit: String,
}

impl CandParam {
    pub fn value(&self, x: f64) -> f64 {
        let v = if self.log { self.start * x.exp() } else { self.start + x };
        v.clamp(self.lo, self.hi)
    }
    pub fn x_of(&self, v: f64) -> f64 {
        if self.log {
            (v / self.start).ln()
        } else {
            v - self.start
        }
    }
    fn x_bounds(&self) -> (f64, f64) {
        (self.x_of(self.lo), self.x_of(self.hi))
    }
}

/// A candidate extension of the base model.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Candidate {
    pub name: String,
    /// Continuous parameters (free together with the base parameters).
    pub params: Vec<CandParam>,
    /// A switch without a parameter (volume-fraction: `count_convention = Volume`).
    pub switch: bool,
    /// Changes compositions without additive (only machine-compliance): the others reuse the base
    /// model's values there.
    pub affects_pure: bool,
    pub basis: String,
    pub signature: String,
}

/// The candidate names, in the order of the library.
pub const CANDIDATES: [&str; 7] = [
    "volume-fraction",
    "additive-porosity",
    "weak-interface",
    "additive-clustering",
    "machine-compliance",
    "matrix-friction",
    "porosity-and-hardening",
];

/// The parameter of `additive-porosity` (also in `porosity-and-hardening`).
fn porosity_param(path: String) -> CandParam {
    CandParam {
        path,
        start: 0.0,
        step: 0.004,
        log: false,
        lo: 0.0,
        hi: 0.03,
        prior: 0.02,
        unit: "porosity per wt%".into(),
    }
}

/// The parameter of `matrix-friction` (also in `porosity-and-hardening`).
fn friction_param(path: String) -> CandParam {
    CandParam {
        path,
        start: 0.0,
        step: 0.03,
        log: false,
        lo: 0.0,
        hi: 0.2,
        prior: 0.1,
        unit: "relative friction rise per wt%".into(),
    }
}

fn per_additive(path: &str, has_wc: bool, has_ni: bool, mk: impl Fn(String) -> CandParam) -> Vec<CandParam> {
    let mut v = Vec::new();
    if has_wc {
        v.push(mk(format!("{path}.wc")));
    }
    if has_ni {
        v.push(mk(format!("{path}.ni")));
    }
    v
}

/// The candidate library for data with / without WC and Ni (a per-additive parameter exists only
/// for an additive present in the data).
pub fn library(has_wc: bool, has_ni: bool) -> Vec<Candidate> {
    let any = has_wc || has_ni;
    let mut out = vec![
        Candidate {
            name: "volume-fraction".into(),
            params: vec![],
            switch: true,
            affects_pure: false,
            basis: "the paper converts wt% to particle counts as if every particle weighed the same (additive share of the 70% Co); the density-correct (volume) count places fewer of the dense WC particles".into(),
            signature: "moves every property of additive compositions in proportion to the additive content: the additive effect (slope vs wt%) shrinks (WC: 8.3% instead of 14.3% of the particles at 10 wt%); no effect on CoX100".into(),
        },
        Candidate {
            name: "additive-porosity".into(),
            params: per_additive("extensions.additive_porosity_per_wt", has_wc, has_ni, porosity_param),
            switch: false,
            affects_pure: false,
            basis: "additive particles hinder densification in sintering: porosity rises with additive content".into(),
            signature: "lowers E, TRS and UCS together, linearly in additive wt%; nothing at CoX100".into(),
        },
        Candidate {
            name: "weak-interface".into(),
            params: per_additive("extensions.interface_strength_factor", has_wc, has_ni, |p| CandParam {
                path: p,
                start: 1.0,
                step: (0.7f64).ln(),
                log: true,
                lo: 0.05,
                hi: 2.0,
                prior: 1.0,
                unit: "strength factor".into(),
            }),
            switch: false,
            affects_pure: false,
            basis: "poor wetting / oxide films: bonds (contact and parallel) touching additive particles are weaker than the binder's".into(),
            signature: "lowers TRS (and UCS less) in proportion to the additive's bond fraction, i.e. growing with wt%; E untouched; nothing at CoX100".into(),
        },
        Candidate {
            name: "additive-clustering".into(),
            params: vec![CandParam {
                path: "extensions.additive_cluster_size".into(),
                start: 1.0,
                step: (4.0f64).ln(),
                log: true,
                lo: 1.0,
                hi: 50.0,
                prior: 2.0,
                unit: "particles per cluster".into(),
            }],
            switch: false,
            affects_pure: false,
            basis: "agglomerated additive powder: additive particles sit in clusters, raising additive-additive contacts".into(),
            signature: "changes strengths through more additive-additive bonds, growing with wt% (sign set by the additive-additive strength); E nearly untouched".into(),
        },
        Candidate {
            name: "machine-compliance".into(),
            params: vec![CandParam {
                path: "extensions.machine_compliance_per_gpa".into(),
                start: 0.0,
                step: 0.01,
                log: false,
                lo: 0.0,
                hi: 1.0,
                prior: 0.1,
                unit: "1/GPa".into(),
            }],
            switch: false,
            affects_pure: true,
            basis: "the load train deflects with the specimen: the measured modulus is apparent, 1/E_app = 1/E + c".into(),
            signature: "lowers E only, by the relative amount c E: independent of composition except through E itself; strengths untouched".into(),
        },
        Candidate {
            name: "matrix-friction".into(),
            params: per_additive("extensions.matrix_friction_per_wt", has_wc, has_ni, friction_param),
            switch: false,
            affects_pure: false,
            basis: "W and C dissolved from the carbide harden the Co during sintering, and hard fragments ride in sliding contacts: the fractured matrix resists sliding more, every contact's friction rising with additive content".into(),
            signature: "raises UCS only (compression fails by sliding on contacts whose bonds broke; bending breaks in tension first), growing with additive wt%; TRS and E untouched; nothing at CoX100".into(),
        },
        Candidate {
            name: "porosity-and-hardening".into(),
            params: per_additive("extensions.additive_porosity_per_wt", has_wc, has_ni, porosity_param)
                .into_iter()
                .chain(per_additive("extensions.matrix_friction_per_wt", has_wc, has_ni, friction_param))
                .collect(),
            switch: false,
            affects_pure: false,
            basis: "the additive does both in sintering: it hinders densification (additive-porosity) and hardens the matrix it dissolves in (matrix-friction); two parameters per additive".into(),
            signature: "lowers TRS and E with additive wt% while UCS falls less, stays or rises (the friction offsets the porosity in compression only); nothing at CoX100".into(),
        },
    ];
    if !any {
        out.retain(|c| c.name == "machine-compliance");
    }
    out
}

/// The best candidate after the nesting rule: `best` (the lowest AICc) stands against a passing
/// candidate nested in it (porosity-and-hardening holds additive-porosity's parameter) only if it
/// beats that simpler one by more than `th_aicc` in AICc and has the lower leave-one-out held-out
/// RMS z; otherwise its extra parameter is not earned and the simpler one (the lowest AICc among
/// such) is the best. The held-out errors are compared themselves, not the gains: a re-linearised
/// candidate's gain is taken against a reference of its own, so two gains need not share a
/// denominator.
pub fn nested_choice(best: usize, cands: &[Candidate], rows: &[CandidateRow], th_aicc: f64) -> usize {
    let by_aicc = |a: &usize, b: &usize| rows[*a].fit.aicc.partial_cmp(&rows[*b].fit.aicc).unwrap_or(std::cmp::Ordering::Equal);
    (0..cands.len())
        .filter(|&a| {
            nested(&cands[a], &cands[best])
                && rows[a].passes
                && (rows[a].fit.aicc - rows[best].fit.aicc <= th_aicc || rows[best].fit.heldout_rms_z >= rows[a].fit.heldout_rms_z)
        })
        .min_by(by_aicc)
        .unwrap_or(best)
}

/// The best candidate before the nesting rule: the lowest AICc among the candidates re-linearised
/// at their fits where any was, else the lowest of all. A candidate left on the start surrogate
/// keeps that surrogate's AICc, which can sit below a re-linearised candidate's (direct runs at the
/// fit often read a larger misfit than the surrogate predicted), though it cannot pass: it was left
/// there for not beating the baseline by the AICc threshold on the surrogate. Chosen by raw AICc,
/// it would hide a re-linearised candidate that passes, and the answer would be a false `none`.
/// NaN AICc values are never chosen.
pub fn best_candidate(aicc: &[f64], relinearised: &[bool]) -> Option<usize> {
    let any = relinearised.iter().any(|&r| r);
    (0..aicc.len())
        .filter(|&k| !aicc[k].is_nan() && (!any || relinearised[k]))
        .min_by(|&a, &b| aicc[a].total_cmp(&aicc[b]))
}

/// Whether candidate `a` is nested in `b`: `a`'s parameters are a strict subset of `b`'s (by scene
/// path; switches are never nested).
pub fn nested(a: &Candidate, b: &Candidate) -> bool {
    !a.switch && !b.switch && a.params.len() < b.params.len() && a.params.iter().all(|p| b.params.iter().any(|q| q.path == p.path))
}

/// Settings of a diagnosis.
#[derive(Debug, Clone, Serialize)]
pub struct DiagnoseConfig {
    /// Forward-difference step of the base parameters (log units).
    pub fd_step: f64,
    /// Prior standard deviation of the base parameters (log units).
    pub base_prior: f64,
    /// Relative std where a row has none.
    pub std_fallback_rel: f64,
    /// Specimens per measured row where the file gives none.
    pub specimens_fallback: u32,
    /// Minimum delta AICc (baseline - candidate) to name a cause (the bootstrap null's 95% quantile
    /// is used when larger).
    pub min_delta_aicc: f64,
    /// Minimum relative reduction of the held-out error (the null's 95% quantile when larger).
    pub min_gain: f64,
    /// Candidates within this AICc of the best one are reported as not told apart.
    pub tie_aicc: f64,
    /// Bootstrap replicates of the null (0: thresholds are the minima alone).
    pub bootstrap: usize,
    /// Chord (fixed-Jacobian Gauss-Newton) refinements with direct runs at the fitted points.
    pub refine: usize,
    /// Rounds of re-linearisation of the baseline and of the candidates that pass the AICc screen
    /// (direct runs at their fits; 0: the start surrogate decides).
    pub relinearise: usize,
    /// After a round of re-linearisation, the next rounds keep only the baseline, the candidates
    /// whose AICc is within this much of the best re-linearised candidate's, and the candidates
    /// nested with those (infinite: every candidate gets every round).
    pub relinearise_keep_aicc: f64,
    /// Direct runs at the baseline and best-candidate fits (false: the surrogate alone).
    pub direct: bool,
    /// Only these candidates (empty: the whole library).
    pub only: Vec<String>,
    /// Compositions never fitted (names of the file or labels): the fitted base and extended
    /// models predict them at the end (`Diagnosis::held_out`).
    pub hold_out: Vec<String>,
    /// Uncertainties with the seed covariance across rows: rows whose simulated means come from
    /// the same specimens (one packing serving several compositions, UCS and E from the same
    /// blocks) get correlated seed errors, estimated from the start point's seed values (see
    /// [`seed_covariance`]); false: independent rows.
    pub seed_covariance: bool,
    /// With `--via`: rounds of mapping (1: the factors of the start point; each further round
    /// maps again with the factors at the previous round's decision, the named cause's fit or the
    /// base model's, and runs the cheap diagnosis and the fine check again).
    pub via_rounds: usize,
    pub progress: bool,
}

impl Default for DiagnoseConfig {
    fn default() -> Self {
        DiagnoseConfig {
            fd_step: 0.15,
            base_prior: 1.0,
            std_fallback_rel: 0.05,
            specimens_fallback: 10,
            min_delta_aicc: 4.0,
            min_gain: 0.15,
            tie_aicc: 2.0,
            bootstrap: 400,
            refine: 1,
            relinearise: 2,
            relinearise_keep_aicc: 100.0,
            direct: true,
            only: Vec::new(),
            hold_out: Vec::new(),
            seed_covariance: false,
            via_rounds: 1,
            progress: false,
        }
    }
}

/// A measured row as the diagnosis uses it.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub composition: String,
    pub comp: Composition,
    pub property: Property,
    pub measured: f64,
    /// Standard error of the measured mean: std / sqrt(specimens).
    pub meas_se: f64,
}

/// The evaluators of a diagnosis (the base one and one with the volume count convention).
pub struct Diagnoser {
    pub ev: Evaluator,
    pub ev_volume: Evaluator,
    /// Start point of the base parameters (the materials the specimens are built with).
    pub start: ParamSet,
}

/// A parameter point: base x (log ratios), candidate and its x.
#[derive(Debug, Clone)]
pub struct Point {
    pub base: Vec<f64>,
    pub cand: Option<usize>,
    pub cx: Vec<f64>,
}

/// Simulated mean, seed standard deviation and the values of the seeds, per row.
pub type Sims = Vec<(f64, f64, Vec<f64>)>;

/// A re-linearisation run: model index, the candidate coordinate zeroed (None: the anchor), and the
/// model point to simulate.
type RelinJob = (usize, Option<usize>, (usize, Vec<f64>));

/// The base parameters freed for data with / without WC and Ni: the Co modulus (E scale), the
/// parallel-bond strength (strength scale), the Co-WC and Co-Ni contact-bond strengths (additive
/// strength); WC-WC, Ni-Ni, Ni-WC follow by ties. Held: the additive moduli (literature
/// constants), the Co-Co contact bond (not identified, docs/CALIBRATION.md), friction, density.
pub fn base_params(has_wc: bool, has_ni: bool) -> (Vec<Param>, Vec<Tie>) {
    let cb = |a, b| Param::ContactBondStrength(pair_index(a, b));
    let mut p = vec![Param::ParticleModulus(Kind::Co), Param::ParallelBondStrength];
    let mut t = Vec::new();
    if has_wc {
        p.push(cb(Kind::Co, Kind::WC));
        t.push(Tie::new(cb(Kind::WC, Kind::WC), &[cb(Kind::Co, Kind::WC)], "WC-WC follows Co-WC"));
    }
    if has_ni {
        p.push(cb(Kind::Co, Kind::Ni));
        t.push(Tie::new(cb(Kind::Ni, Kind::Ni), &[cb(Kind::Co, Kind::Ni)], "Ni-Ni follows Co-Ni"));
    }
    if has_wc && has_ni {
        t.push(Tie::new(
            cb(Kind::Ni, Kind::WC),
            &[cb(Kind::Co, Kind::WC), cb(Kind::Co, Kind::Ni)],
            "Ni-WC follows Co-WC and Co-Ni",
        ));
    }
    (p, t)
}

/// Fitted parameter with its uncertainty.
#[derive(Debug, Clone, Serialize)]
pub struct FittedParam {
    pub name: String,
    pub value: f64,
    pub sd: f64,
    /// value / start (base parameters) or NaN.
    pub ratio: f64,
    pub unit: String,
}

/// Fit quality of one model.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSummary {
    pub model: String,
    /// Parameters counted by AICc (a switch counts as one).
    pub k: usize,
    pub n: usize,
    pub chi2: f64,
    pub dof: usize,
    /// P(chi^2 >= observed) for noise alone.
    pub p_value: f64,
    pub aicc: f64,
    /// Leave-one-composition-out RMS of the z-scores of the held-out rows.
    pub heldout_rms_z: f64,
    /// Chi-square of direct runs at the fitted point (NaN where not run).
    pub direct_chi2: f64,
}

/// One candidate's row.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateRow {
    pub name: String,
    pub parameters: Vec<FittedParam>,
    pub fit: ModelSummary,
    /// AICc(reference) - AICc(candidate): positive is better. The reference is the base model on
    /// the candidate's local model (the start surrogate, or its re-linearised one; for a
    /// re-linearised switch, the baseline's own).
    pub delta_aicc: f64,
    /// 1 - heldout(candidate) / heldout(reference).
    pub gain: f64,
    /// The reference's AICc and leave-one-composition-out RMS z (the baseline's own are in
    /// [`Diagnosis::baseline`]; they differ for a re-linearised candidate).
    pub reference_aicc: f64,
    pub reference_heldout_rms_z: f64,
    pub akaike_weight: f64,
    /// Passes both thresholds.
    pub passes: bool,
    pub basis: String,
    pub signature: String,
}

/// Residual of one measured row before (baseline) and after (extended model).
#[derive(Debug, Clone, Serialize)]
pub struct ResidualRow {
    pub composition: String,
    pub wc_wt: f64,
    pub ni_wt: f64,
    pub property: Property,
    pub measured: f64,
    pub meas_se: f64,
    pub seed_se: f64,
    /// sqrt(meas_se^2 + seed_se^2).
    pub uncertainty: f64,
    pub baseline: f64,
    pub z_baseline: f64,
    pub extended: f64,
    pub z_extended: f64,
}

impl ResidualRow {
    /// The residuals of `baseline` and `extended` (simulated means) for a measured row, with the
    /// simulated mean's seed standard error: uncertainty `sqrt(meas_se^2 + seed_se^2)`.
    pub fn of(row: &Row, seed_se: f64, baseline: f64, extended: f64) -> ResidualRow {
        let u = (row.meas_se.powi(2) + seed_se.powi(2)).sqrt().max(1e-12);
        ResidualRow {
            composition: row.composition.clone(),
            wc_wt: row.comp.wc_wt,
            ni_wt: row.comp.ni_wt,
            property: row.property,
            measured: row.measured,
            meas_se: row.meas_se,
            seed_se,
            uncertainty: u,
            baseline,
            z_baseline: (baseline - row.measured) / u,
            extended,
            z_extended: (extended - row.measured) / u,
        }
    }
}

/// The note of a diagnosis whose held-out compositions were not predicted.
pub(crate) const NO_HELD_OUT_PREDICTION: &str = "no extended model: the held-out compositions were not predicted";

/// A held-out row (a composition never fitted) predicted by the fitted base and extended models.
#[derive(Debug, Clone, Serialize)]
pub struct HeldOutRow {
    pub composition: String,
    pub property: Property,
    pub measured: f64,
    pub meas_se: f64,
    pub baseline: f64,
    /// Seed standard deviation of the baseline prediction.
    pub baseline_sd: f64,
    pub baseline_error_pct: f64,
    /// (prediction - measured) / sqrt(meas_se^2 + (seed sd)^2 / seeds).
    pub z_baseline: f64,
    pub extended: f64,
    pub extended_sd: f64,
    pub extended_error_pct: f64,
    pub z_extended: f64,
}

/// Prediction of the held-out compositions (never fitted) by the two fitted models.
#[derive(Debug, Clone, Serialize)]
pub struct HeldOut {
    pub compositions: Vec<String>,
    /// The extended model's candidate (the best one, named or not).
    pub candidate: String,
    pub rows: Vec<HeldOutRow>,
    pub baseline_rms_error_pct: f64,
    pub extended_rms_error_pct: f64,
    pub baseline_rms_z: f64,
    pub extended_rms_z: f64,
    /// 1 - extended RMS z / baseline RMS z.
    pub gain: f64,
    pub simulations: usize,
}

/// Slope of the baseline residual (in % of the measured value) against an additive's wt%.
#[derive(Debug, Clone, Serialize)]
pub struct ContentSlope {
    pub property: Property,
    pub additive: String,
    pub slope_pct_per_wt: f64,
    pub se: f64,
    pub z: f64,
}

/// Selection thresholds.
#[derive(Debug, Clone, Serialize)]
pub struct Thresholds {
    /// The decision's thresholds: a named cause's delta AICc and gain must exceed them.
    pub delta_aicc: f64,
    pub gain: f64,
    /// 95% quantile under the decision's null (each candidate's reference true on the local model
    /// the candidate is judged on, Gaussian noise of the stated uncertainties) of the delta AICc of
    /// the candidate the decision would take as the best.
    pub null_q95_delta_aicc: f64,
    /// 95% quantile under the decision's null of that candidate's held-out gain.
    pub null_q95_gain: f64,
    /// Fraction of the decision's null replicates in which that candidate passes both thresholds
    /// (in sample: the thresholds are quantiles of the same replicates).
    pub null_false_positive_rate: f64,
    /// The screen's thresholds (the null on the start surrogate: the baseline there true, the
    /// largest delta AICc over the candidates): they choose the candidates re-linearised, and are
    /// the decision's where no candidate was.
    pub screen_delta_aicc: f64,
    pub screen_gain: f64,
    pub bootstrap: usize,
}

/// Check of the linear surrogate against direct runs at the extended fit.
#[derive(Debug, Clone, Serialize)]
pub struct SurrogateCheck {
    pub model: String,
    pub surrogate_chi2: f64,
    pub direct_chi2_before_refinement: f64,
    pub direct_chi2: f64,
    /// Largest |direct - surrogate| over the rows, in units of the row uncertainty.
    pub max_abs_dz: f64,
    pub refinements: usize,
}

/// The outcome of a diagnosis.
#[derive(Debug, Clone, Serialize)]
pub struct Diagnosis {
    /// A candidate name or `none`.
    pub cause: String,
    /// Akaike weight of the named cause among baseline + candidates (of the baseline for `none`).
    pub confidence: f64,
    /// Candidates that also pass and are within `tie_aicc` of the best.
    pub indistinguishable: Vec<String>,
    /// The cause's fitted parameters (empty for `none` or a switch).
    pub parameters: Vec<FittedParam>,
    pub baseline: ModelSummary,
    /// The best candidate (the cause when one is named).
    pub extended: Option<ModelSummary>,
    /// Relative reduction of the held-out error by the cause (0 for none); `best_gain` is the best
    /// candidate's even when it was not named.
    pub gain: f64,
    pub best_candidate: String,
    pub best_gain: f64,
    pub candidates: Vec<CandidateRow>,
    pub base_parameters: Vec<FittedParam>,
    pub base_parameters_extended: Vec<FittedParam>,
    pub thresholds: Thresholds,
    /// With `seed_covariance`: the pooled correlations of the seed errors of rows that share
    /// specimens (empty: the rows were taken as independent).
    pub seed_correlations: Vec<SeedCorrelation>,
    pub residuals: Vec<ResidualRow>,
    pub content_dependence: Vec<ContentSlope>,
    pub surrogate_check: Option<SurrogateCheck>,
    pub method: String,
    pub measured_file: String,
    pub settings: EvalSettings,
    pub simulations: usize,
    pub simulated_seconds: f64,
    pub wall_seconds: f64,
    pub notes: Vec<String>,
    /// The held-out compositions predicted by the fitted models (none held out, or no extended
    /// model: `None`).
    pub held_out: Option<HeldOut>,
    /// With `--via`: the fits ran on the cheaper resolution against the measurements mapped by
    /// the resolution factors at the last round's mapping point (the start point in the first),
    /// and this is their check at the resolution asked for
    /// ([`via::diagnose_via`]); the residuals and held-out rows above are then that resolution's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fidelity: Option<via::ViaCheck>,
    /// The fitted base model (materials and scene overrides) at its refined point.
    #[serde(skip)]
    pub baseline_set: Option<ParamSet>,
    /// The best candidate's fitted model, and whether it switches to the volume count convention.
    #[serde(skip)]
    pub extended_set: Option<(ParamSet, bool)>,
}

/// Seed standard errors of simulated row means: per property, the relative seed spread pooled
/// over the rows of that property (`sims[i].1 / sims[i].0`, root mean square) times the row's mean,
/// over the square root of the property's seed count; and whether some property has one seed
/// only, or no row with a finite, nonzero mean (its rows get 0: the spread is unknown). A row
/// whose mean is 0 or not finite gives no relative spread and gets 0 itself.
pub fn pooled_seed_se(rows: &[Row], sims: &[(f64, f64, Vec<f64>)], settings: &EvalSettings) -> (Vec<f64>, bool) {
    let n = rows.len();
    let mut seed_se = vec![0.0; n];
    let mut one_seed = false;
    for p in Property::ALL {
        let idx: Vec<usize> = (0..n).filter(|&i| rows[i].property == p).collect();
        let nseeds = settings.seeds_of_property(p).len();
        if idx.is_empty() {
            continue;
        }
        if nseeds < 2 {
            one_seed = true;
            continue;
        }
        // rows with a finite, nonzero mean and a finite spread give the relative spread; without
        // one the spread is unknown (as with one seed), not NaN for the whole property
        let rel: Vec<f64> = idx
            .iter()
            .filter(|&&i| sims[i].0.is_finite() && sims[i].0 != 0.0 && sims[i].1.is_finite())
            .map(|&i| (sims[i].1 / sims[i].0).powi(2))
            .collect();
        if rel.is_empty() {
            one_seed = true;
            continue;
        }
        let v = rel.iter().sum::<f64>() / rel.len() as f64;
        for &i in &idx {
            seed_se[i] = if sims[i].0.is_finite() {
                v.sqrt() * sims[i].0.abs() / (nseeds as f64).sqrt()
            } else {
                0.0
            };
        }
    }
    (seed_se, one_seed)
}

fn kinds_present(rows: &[Row]) -> (bool, bool) {
    (rows.iter().any(|r| r.comp.wc_wt > 0.0), rows.iter().any(|r| r.comp.ni_wt > 0.0))
}

/// Measured rows of a file with their standard errors.
pub fn rows_of(m: &MeasuredSet, cfg: &DiagnoseConfig) -> Vec<Row> {
    m.rows
        .iter()
        .map(|r| {
            let std = match r.std {
                Some(s) if s > 0.0 => s,
                _ => cfg.std_fallback_rel * r.mean,
            };
            let n = r.specimens.unwrap_or(cfg.specimens_fallback).max(1) as f64;
            Row {
                composition: r.composition_name.clone(),
                comp: r.composition,
                property: r.property,
                measured: r.mean,
                meas_se: std / n.sqrt(),
            }
        })
        .collect()
}

/// Cases (one per composition) for the rows.
pub fn cases_of(rows: &[Row]) -> Vec<Case> {
    let mut out: Vec<Case> = Vec::new();
    for r in rows {
        match out.iter_mut().find(|c| same_composition(&c.composition, &r.comp)) {
            Some(c) => {
                if !c.properties.contains(&r.property) {
                    c.properties.push(r.property)
                }
            }
            None => out.push(Case {
                name: r.composition.clone(),
                composition: r.comp,
                properties: vec![r.property],
            }),
        }
    }
    out
}

/// A linear model: design columns (indices into the Jacobian), an offset column, priors, bounds.
struct Model {
    name: String,
    cols: Vec<usize>,
    offset: Option<usize>,
    prior: Vec<f64>,
    bounds: Vec<(f64, f64)>,
    k: usize,
}

/// A local linear model: the Jacobian and the constant term (`pred = s0 + J x`).
#[derive(Clone)]
struct Local {
    jac: Vec<Vec<f64>>,
    s0: Vec<f64>,
}

#[derive(Clone)]
struct Fit {
    x: Vec<f64>,
    cov: Vec<Vec<f64>>,
    pred: Vec<f64>,
}

impl Diagnoser {
    /// Evaluators on the base scene (composition replaced per case) and on its volume-count twin.
    pub fn new(base: LoadedScene, reference: Materials, settings: EvalSettings) -> anyhow::Result<Diagnoser> {
        let mut vol = base.clone();
        vol.scene.count_convention = CountConvention::Volume;
        let start = ParamSet::new(reference.clone());
        Ok(Diagnoser {
            ev: Evaluator::new(base, reference.clone(), settings.clone())?,
            ev_volume: Evaluator::new(vol, reference, settings)?,
            start,
        })
    }

    pub fn simulations(&self) -> usize {
        self.ev.simulations() + self.ev_volume.simulations()
    }
    pub fn simulated_seconds(&self) -> f64 {
        self.ev.simulated_seconds() + self.ev_volume.simulated_seconds()
    }

    /// The parameter set of a point.
    pub fn param_set(&self, base: &[Param], ties: &[Tie], cands: &[Candidate], p: &Point) -> ParamSet {
        let mut ps = self.start.clone();
        for (q, x) in base.iter().zip(&p.base) {
            ps.set(q, self.start.get(q) * x.exp());
        }
        apply_ties(&mut ps, &self.start, ties);
        if let Some(c) = p.cand {
            for (cp, x) in cands[c].params.iter().zip(&p.cx) {
                ps.set(&Param::Scene(cp.path.clone()), cp.value(*x));
            }
        }
        ps
    }

    /// Simulates parameter sets for the rows: `(set, volume, pure)`; `volume` runs it on the
    /// volume-count evaluator; `pure` (for candidates that leave the pure binder untouched) is the
    /// set used for the compositions without additive instead (usually a cache hit).
    pub fn simulate_sets(&self, sets: &[(ParamSet, bool, Option<ParamSet>)], rows: &[Row]) -> Vec<Result<Sims, String>> {
        let cases = cases_of(rows);
        let is_pure = |c: &Composition| c.wc_wt == 0.0 && c.ni_wt == 0.0;
        let add_cases: Vec<Case> = cases.iter().filter(|c| !is_pure(&c.composition)).cloned().collect();
        let pure_cases: Vec<Case> = cases.iter().filter(|c| is_pure(&c.composition)).cloned().collect();
        // results per set: composition results gathered from several groups: (evaluator, split)
        // groups, then the pure compositions of the split sets. The groups of one evaluator run
        // as one parallel batch, the two evaluators side by side: one tail per batch, not per group.
        let mut got: Vec<Vec<crate::calibrate::eval::CaseResult>> = vec![Vec::new(); sets.len()];
        // (set index, point, cases) per evaluator, in the order the results are gathered
        let mut plan: [Vec<(usize, &ParamSet, &[Case])>; 2] = [Vec::new(), Vec::new()];
        for vol in [false, true] {
            for split in [false, true] {
                let cs: &[Case] = if split { &add_cases } else { &cases };
                if cs.is_empty() {
                    continue;
                }
                for (i, set) in sets.iter().enumerate() {
                    if set.1 == vol && set.2.is_some() == split {
                        plan[vol as usize].push((i, &set.0, cs));
                    }
                }
            }
        }
        if !pure_cases.is_empty() {
            for (i, set) in sets.iter().enumerate() {
                if let Some(p) = &set.2 {
                    plan[0].push((i, p, &pure_cases));
                }
            }
        }
        let run_plan = |ev: &Evaluator, pl: &[(usize, &ParamSet, &[Case])]| {
            let items: Vec<(&ParamSet, &[Case])> = pl.iter().map(|&(_, p, c)| (p, c)).collect();
            ev.evaluate_each(&items)
        };
        let (r_base, r_vol) = std::thread::scope(|sc| {
            let h = sc.spawn(|| run_plan(&self.ev_volume, &plan[1]));
            let r = run_plan(&self.ev, &plan[0]);
            (r, h.join().expect("volume-count evaluations"))
        });
        for (pl, res) in [(&plan[0], r_base), (&plan[1], r_vol)] {
            for (&(i, _, _), r) in pl.iter().zip(res) {
                got[i].extend(r);
            }
        }
        got.into_iter()
            .map(|r| {
                let mut sims = Vec::new();
                for row in rows {
                    let c = r
                        .iter()
                        .find(|c| same_composition(&c.composition, &row.comp))
                        .ok_or_else(|| format!("{}: not simulated", row.composition))?;
                    if let Some(e) = &c.error {
                        return Err(e.clone());
                    }
                    match c.properties.get(&row.property) {
                        Some(s) => sims.push((s.mean, s.seed_std, s.values.clone())),
                        None => return Err(format!("{}: no {}", row.composition, row.property.key())),
                    }
                }
                Ok(sims)
            })
            .collect()
    }

    /// The simulation request of a point (see [`Diagnoser::simulate_sets`]).
    fn request(&self, base: &[Param], ties: &[Tie], cands: &[Candidate], p: &Point) -> (ParamSet, bool, Option<ParamSet>) {
        let ps = self.param_set(base, ties, cands, p);
        match p.cand {
            Some(c) if !cands[c].affects_pure => {
                let q = Point {
                    base: p.base.clone(),
                    cand: None,
                    cx: vec![],
                };
                (ps, cands[c].switch, Some(self.param_set(base, ties, cands, &q)))
            }
            _ => (ps, false, None),
        }
    }

    /// Runs the diagnosis of a measured file.
    pub fn diagnose(&self, data: &MeasuredSet, cfg: &DiagnoseConfig) -> anyhow::Result<Diagnosis> {
        let t0 = std::time::Instant::now();
        let sims0 = self.simulations();
        let secs0 = self.simulated_seconds();
        let (rows, held): (Vec<Row>, Vec<Row>) = rows_of(data, cfg)
            .into_iter()
            .partition(|r| !crate::calibrate::is_held_out(&cfg.hold_out, &r.composition, &r.comp));
        anyhow::ensure!(!rows.is_empty(), "{}: no measured rows to fit (all held out)", data.file);
        let n = rows.len();
        let (has_wc, has_ni) = kinds_present(&rows);
        let (base, ties) = base_params(has_wc, has_ni);
        let mut cands = library(has_wc, has_ni);
        if !cfg.only.is_empty() {
            for o in &cfg.only {
                anyhow::ensure!(
                    CANDIDATES.contains(&o.as_str()),
                    "unknown candidate `{o}` (candidates: {})",
                    CANDIDATES.join(", ")
                );
            }
            cands.retain(|c| cfg.only.contains(&c.name));
        }
        let mut notes = Vec::new();
        let comps = cases_of(&rows);
        // a progress line on stderr: the stage just finished, simulations so far, wall time so far
        let say = |what: &str| {
            if cfg.progress {
                eprintln!(
                    "diagnose: {what} ({} simulations, {:.0} s)",
                    self.simulations() - sims0,
                    t0.elapsed().as_secs_f64()
                );
            }
        };
        // --- the Jacobian: start, base steps, candidate steps (one batch)
        let nb = base.len();
        let mut pts: Vec<Point> = vec![Point {
            base: vec![0.0; nb],
            cand: None,
            cx: vec![],
        }];
        let mut steps: Vec<f64> = Vec::new();
        for j in 0..nb {
            let mut b = vec![0.0; nb];
            b[j] = cfg.fd_step;
            pts.push(Point {
                base: b,
                cand: None,
                cx: vec![],
            });
            steps.push(cfg.fd_step);
        }
        // column index of every candidate parameter (or switch)
        let mut cand_cols: Vec<Vec<usize>> = Vec::new();
        for (ci, c) in cands.iter().enumerate() {
            let mut cols = Vec::new();
            if c.switch {
                cols.push(pts.len() - 1);
                pts.push(Point {
                    base: vec![0.0; nb],
                    cand: Some(ci),
                    cx: vec![],
                });
                steps.push(1.0);
            }
            for k in 0..c.params.len() {
                let mut cx = vec![0.0; c.params.len()];
                cx[k] = c.params[k].step;
                cols.push(pts.len() - 1);
                pts.push(Point {
                    base: vec![0.0; nb],
                    cand: Some(ci),
                    cx,
                });
                steps.push(c.params[k].step);
            }
            cand_cols.push(cols);
        }
        if cfg.progress {
            eprintln!("diagnose: {} rows, {} compositions, Jacobian of {} points", n, comps.len(), pts.len());
        }
        let sets: Vec<_> = pts.iter().map(|p| self.request(&base, &ties, &cands, p)).collect();
        // the start point alone first: it builds the shared specimens. (In one parallel batch, two
        // jobs needing the same unbuilt specimen can deadlock: genesis runs rayon inside the
        // evaluator's OnceLock, a waiting worker may steal the other job and wait on itself.)
        let _ = self.simulate_sets(&sets[..1], &rows);
        let res = self.simulate_sets(&sets, &rows);
        say("Jacobian simulated");
        let s0 = match &res[0] {
            Ok(s) => s.clone(),
            Err(e) => anyhow::bail!("simulation at the start point failed: {e}"),
        };
        let ncol = pts.len() - 1;
        // jac[i][col]
        let mut jac = vec![vec![0.0; ncol]; n];
        for col in 0..ncol {
            match &res[col + 1] {
                Ok(s) => {
                    for i in 0..n {
                        jac[i][col] = (s[i].0 - s0[i].0) / steps[col];
                    }
                }
                Err(e) => notes.push(format!("a Jacobian point failed ({e}); its column is zero")),
            }
        }
        // --- uncertainties: measurement SE + seed SE (pooled relative seed spread per property)
        let (seed_se, one_seed) = pooled_seed_se(&rows, &s0, &self.ev.settings);
        if one_seed {
            notes.push(
                "the seed spread of some property is unknown (one seed, or no simulated mean that is finite and not 0) and not part of its uncertainties"
                    .into(),
            );
        }
        let u: Vec<f64> = (0..n).map(|i| (rows[i].meas_se.powi(2) + seed_se[i].powi(2)).sqrt().max(1e-12)).collect();
        let (noise, seed_correlations) = if cfg.seed_covariance {
            let st = &self.ev.settings;
            let shares = |i: usize, j: usize| {
                let (ti, tj) = (st.test_of(rows[i].property), st.test_of(rows[j].property));
                ti == tj && st.specimen_seeds(ti, &rows[i].comp) == st.specimen_seeds(tj, &rows[j].comp)
            };
            seed_covariance(&rows, &s0, &seed_se, &u, shares, &mut notes)
        } else {
            (stats::Noise::diagonal(u.clone()), Vec::new())
        };
        let m: Vec<f64> = rows.iter().map(|r| r.measured).collect();
        let sv: Vec<f64> = s0.iter().map(|s| s.0).collect();
        // --- models
        let mut models = vec![Model {
            name: "baseline".into(),
            cols: (0..nb).collect(),
            offset: None,
            prior: vec![cfg.base_prior; nb],
            bounds: vec![(f64::NEG_INFINITY, f64::INFINITY); nb],
            k: nb,
        }];
        for (ci, c) in cands.iter().enumerate() {
            let mut md = Model {
                name: c.name.clone(),
                cols: (0..nb).collect(),
                offset: None,
                prior: vec![cfg.base_prior; nb],
                bounds: vec![(f64::NEG_INFINITY, f64::INFINITY); nb],
                k: nb + c.params.len(),
            };
            let mut cc = cand_cols[ci].iter();
            if c.switch {
                md.offset = cc.next().copied();
                md.k += 1;
            }
            for (p, &col) in c.params.iter().zip(cc) {
                md.cols.push(col);
                md.prior.push(p.prior);
                md.bounds.push(p.x_bounds());
            }
            models.push(md);
        }
        let all: Vec<usize> = (0..n).collect();
        let folds: Vec<Vec<usize>> = comps
            .iter()
            .map(|c| (0..n).filter(|&i| same_composition(&rows[i].comp, &c.composition)).collect())
            .collect();
        // local linear models: the start one (screening, null) and, after re-linearisation, one
        // per model anchored at direct runs near its fit
        let start_local = Local {
            jac: jac.clone(),
            s0: sv.clone(),
        };
        let mut locals: Vec<Local> = vec![start_local.clone(); models.len()];
        let fit_l = |md: &Model, lc: &Local, y: &[f64], on: &[usize]| -> Fit { fit_model(md, &lc.jac, &lc.s0, y, &noise, on) };
        let resid = |pred: &[f64], y: &[f64]| -> Vec<f64> { (0..n).map(|i| pred[i] - y[i]).collect() };
        let chi2_of = |pred: &[f64], y: &[f64]| -> f64 { noise.chi2(&resid(pred, y), &all) };
        let heldout = |md: &Model, lc: &Local, y: &[f64]| -> f64 {
            if folds.len() < 2 {
                return f64::NAN;
            }
            let mut s = 0.0;
            for f in &folds {
                let on: Vec<usize> = all.iter().copied().filter(|i| !f.contains(i)).collect();
                let ft = fit_l(md, lc, y, &on);
                if noise.cov.is_some() {
                    // the held-out composition's rows together, given the fitted rows: their
                    // errors are correlated with the held-out ones (shared specimens)
                    s += noise.conditional_chi2(&resid(&ft.pred, y), f, &on);
                } else {
                    for &i in f {
                        s += ((ft.pred[i] - y[i]) / u[i]).powi(2);
                    }
                }
            }
            (s / n as f64).sqrt()
        };
        let summarise = |md: &Model, lc: &Local, y: &[f64]| -> (Fit, ModelSummary) {
            let ft = fit_l(md, lc, y, &all);
            let chi2 = chi2_of(&ft.pred, y);
            let dof = n.saturating_sub(md.k);
            let s = ModelSummary {
                model: md.name.clone(),
                k: md.k,
                n,
                chi2,
                dof,
                p_value: stats::chi2_p_value(chi2, dof),
                aicc: stats::aicc(chi2, n, md.k),
                heldout_rms_z: heldout(md, lc, y),
                direct_chi2: f64::NAN,
            };
            (ft, s)
        };
        let screen: Vec<(Fit, ModelSummary)> = models.iter().map(|md| summarise(md, &start_local, &m)).collect();
        // --- the null: baseline true, Gaussian noise of the stated uncertainties
        let mut null_daicc = Vec::new();
        let mut null_gain = Vec::new();
        let mut rng = stats::Normal::new(20180);
        for _ in 0..cfg.bootstrap {
            let e = noise.sample(&mut rng);
            let y: Vec<f64> = (0..n).map(|i| screen[0].0.pred[i] + e[i]).collect();
            let b = summarise(&models[0], &start_local, &y).1;
            let mut best = (f64::NEG_INFINITY, 0.0);
            for md in &models[1..] {
                let s = summarise(md, &start_local, &y).1;
                let d = b.aicc - s.aicc;
                if d > best.0 {
                    best = (d, 1.0 - s.heldout_rms_z / b.heldout_rms_z);
                }
            }
            null_daicc.push(best.0);
            null_gain.push(best.1);
        }
        let q95 = |v: &mut Vec<f64>| -> f64 {
            // a NaN replicate (no held-out error) has no rank: left out instead of panicking
            v.retain(|x| !x.is_nan());
            if v.is_empty() {
                return f64::NAN;
            }
            // the order statistic floor(0.95 R) + 1 of R replicates (the 381st of 400: one rank
            // above the empirical quantile, on the side of fewer false alarms)
            v.sort_by(|a, b| a.total_cmp(b));
            v[((v.len() as f64 * 0.95) as usize).min(v.len() - 1)]
        };
        let nq_a = q95(&mut null_daicc.clone());
        let nq_g = q95(&mut null_gain.clone());
        let th_a = if nq_a.is_finite() { cfg.min_delta_aicc.max(nq_a) } else { cfg.min_delta_aicc };
        let th_g = if nq_g.is_finite() { cfg.min_gain.max(nq_g) } else { cfg.min_gain };
        let fpr_of = |da: &[f64], dg: &[f64], ta: f64, tg: f64| {
            if da.is_empty() {
                f64::NAN
            } else {
                da.iter().zip(dg).filter(|(a, g)| **a > ta && **g > tg).count() as f64 / da.len() as f64
            }
        };
        // --- re-linearisation: the baseline and every candidate that passes the AICc screen get a
        // local model anchored at a direct run at their fit, with secant columns for the candidate's
        // parameters (and its switch) taken between the fit and the fit without the candidate;
        // refit, repeat. The decision uses these local models.
        let point_of = |mi: usize, x: &[f64]| self.request(&base, &ties, &cands, &model_point(nb, mi, x));
        let run = |pts: &[(usize, Vec<f64>)]| -> Vec<Option<Vec<f64>>> {
            let sets: Vec<_> = pts.iter().map(|(mi, x)| point_of(*mi, x)).collect();
            self.simulate_sets(&sets, &rows)
                .into_iter()
                .map(|r| r.ok().map(|s| s.into_iter().map(|v| v.0).collect()))
                .collect()
        };
        let mut fits: Vec<(Fit, ModelSummary)> = screen.clone();
        let mut relin: Vec<usize> = Vec::new();
        if cfg.direct && cfg.relinearise > 0 {
            relin.push(0);
            for mi in 1..models.len() {
                if screen[0].1.aicc - screen[mi].1.aicc > th_a {
                    relin.push(mi);
                }
            }
            let mut pruned: Vec<usize> = Vec::new();
            for round in 0..cfg.relinearise {
                if round > 0 {
                    // far behind after a round: its later rounds cannot bring it back into the
                    // decision (every model is fitted on its own local model, so dropping one
                    // changes no other model's numbers)
                    let best = relin
                        .iter()
                        .copied()
                        .filter(|&mi| mi > 0)
                        .map(|mi| fits[mi].1.aicc)
                        .fold(f64::INFINITY, f64::min);
                    let near: Vec<usize> = relin
                        .iter()
                        .copied()
                        .filter(|&mi| mi == 0 || fits[mi].1.aicc <= best + cfg.relinearise_keep_aicc)
                        .collect();
                    let keep: Vec<usize> = relin
                        .iter()
                        .copied()
                        .filter(|&mi| {
                            near.contains(&mi)
                                || near
                                    .iter()
                                    .any(|&k| k > 0 && mi > 0 && (nested(&cands[mi - 1], &cands[k - 1]) || nested(&cands[k - 1], &cands[mi - 1])))
                        })
                        .collect();
                    pruned.extend(relin.iter().copied().filter(|mi| !keep.contains(mi)));
                    relin = keep;
                }
                // the models this round runs, after the pruning
                say(&format!(
                    "re-linearisation round {} of {} starts: {}",
                    round + 1,
                    cfg.relinearise,
                    relin.iter().map(|&mi| models[mi].name.clone()).collect::<Vec<_>>().join(", ")
                ));
                // (model, k, point): k = None the anchor, Some(j) the anchor without candidate coordinate j
                let mut jobs: Vec<RelinJob> = Vec::new();
                for &mi in &relin {
                    let x = fits[mi].0.x.clone();
                    jobs.push((mi, None, (mi, x.clone())));
                    if mi > 0 {
                        let c = &cands[mi - 1];
                        for k in 0..c.params.len() {
                            if x[nb + k].abs() > 1e-12 {
                                let mut x0 = x.clone();
                                x0[nb + k] = 0.0;
                                jobs.push((mi, Some(nb + k), (mi, x0)));
                            }
                        }
                    }
                }
                let res = run(&jobs.iter().map(|j| j.2.clone()).collect::<Vec<_>>());
                for &mi in &relin {
                    let k_anchor = jobs.iter().position(|j| j.0 == mi && j.1.is_none()).unwrap();
                    let Some(sa) = res[k_anchor].clone() else {
                        notes.push(format!("{}: a direct run at its fit failed; kept its previous local model", models[mi].name));
                        continue;
                    };
                    let x = jobs[k_anchor].2 .1.clone();
                    let mut lc = locals[mi].clone();
                    for (k, job) in jobs.iter().enumerate() {
                        if job.0 != mi {
                            continue;
                        }
                        if let (Some(j), Some(s0)) = (job.1, &res[k]) {
                            let col = models[mi].cols[j];
                            for i in 0..n {
                                lc.jac[i][col] = (sa[i] - s0[i]) / x[j];
                            }
                        }
                    }
                    // the anchor carries a switch: no offset column any more
                    models[mi].offset = None;
                    // anchor: pred(x) = sa, i.e. s0' = sa - J x over the model's columns
                    for i in 0..n {
                        let jx: f64 = models[mi].cols.iter().zip(&x).map(|(&c, xj)| lc.jac[i][c] * xj).sum();
                        lc.s0[i] = sa[i] - jx;
                    }
                    locals[mi] = lc;
                    fits[mi] = summarise(&models[mi], &locals[mi], &m);
                }
            }
            say("re-linearisation done");
            notes.push(format!(
                "re-linearised ({} round(s) of direct runs) at their fits: {}",
                cfg.relinearise,
                relin.iter().map(|&mi| models[mi].name.clone()).collect::<Vec<_>>().join(", ")
            ));
            if !pruned.is_empty() {
                notes.push(format!(
                    "re-linearised once only (AICc more than {} behind the best candidate after the first round): {}",
                    cfg.relinearise_keep_aicc,
                    pruned.iter().map(|&mi| models[mi].name.clone()).collect::<Vec<_>>().join(", ")
                ));
                relin.extend(pruned);
                relin.sort_unstable();
            }
        }
        // --- the decision's null: the screen's null above runs on the start surrogate, while a
        // re-linearised candidate is judged against the base model on its own local model and the
        // best is taken among the re-linearised candidates; here each candidate's reference is the
        // truth on the local model the candidate is judged on (common noise draws across the
        // candidates), and each replicate keeps the candidate the decision would take as the best
        //
        // Like with like: a candidate is compared with the base model on the same local model (a
        // candidate with its parameters at their null values is the base model). `judged_on(ci)`:
        // the candidate's local model and its reference's. A re-linearised candidate: the base
        // parameters fitted on its own local model; one that was not: the start surrogate's
        // baseline; a re-linearised switch (part of its anchor, no base-only model there): the
        // baseline's own local model.
        let judged_on = |ci: usize| -> (&Local, &Local) {
            if !relin.contains(&(ci + 1)) {
                (&start_local, &start_local)
            } else if cands[ci].switch {
                (&locals[ci + 1], &locals[0])
            } else {
                (&locals[ci + 1], &locals[ci + 1])
            }
        };
        // each candidate's reference fitted on the data (the start surrogate's baseline and the
        // baseline's own local model give `screen[0]` and `fits[0]` again)
        let references: Vec<(Fit, ModelSummary)> = (0..cands.len()).map(|ci| summarise(&models[0], judged_on(ci).1, &m)).collect();
        let any_relin = relin.iter().any(|&mi| mi > 0);
        let (th_a_dec, th_g_dec, nq_a_dec, nq_g_dec, fpr) = if any_relin && cfg.bootstrap > 0 {
            let judged: Vec<usize> = (0..cands.len()).filter(|&ci| relin.contains(&(ci + 1))).collect();
            let truth: Vec<&[f64]> = judged.iter().map(|&ci| references[ci].0.pred.as_slice()).collect();
            let mut rng = stats::Normal::new(20181);
            let (mut da, mut dg) = (Vec::new(), Vec::new());
            for _ in 0..cfg.bootstrap {
                let e = noise.sample(&mut rng);
                let mut best: Option<(f64, f64, f64)> = None; // (aicc, delta, gain)
                for (k, &ci) in judged.iter().enumerate() {
                    let (lc, lr) = judged_on(ci);
                    let y: Vec<f64> = (0..n).map(|i| truth[k][i] + e[i]).collect();
                    let b = summarise(&models[0], lr, &y).1;
                    let c = summarise(&models[ci + 1], lc, &y).1;
                    if !c.aicc.is_nan() && best.is_none_or(|(a, _, _)| c.aicc < a) {
                        best = Some((c.aicc, b.aicc - c.aicc, 1.0 - c.heldout_rms_z / b.heldout_rms_z));
                    }
                }
                if let Some((_, d, g)) = best {
                    da.push(d);
                    dg.push(g);
                }
            }
            let qa = q95(&mut da.clone());
            let qg = q95(&mut dg.clone());
            let ta = if qa.is_finite() { cfg.min_delta_aicc.max(qa) } else { cfg.min_delta_aicc };
            let tg = if qg.is_finite() { cfg.min_gain.max(qg) } else { cfg.min_gain };
            (ta, tg, qa, qg, fpr_of(&da, &dg, ta, tg))
        } else {
            (th_a, th_g, nq_a, nq_g, fpr_of(&null_daicc, &null_gain, th_a, th_g))
        };
        if any_relin && cfg.bootstrap > 0 {
            notes.push(format!(
                "thresholds of the decision, from its null on the local models the candidates are judged on: delta AICc {:.1}, gain {:.0}% (the screen's on the start surrogate: {:.1}, {:.0}%)",
                th_a_dec,
                100.0 * th_g_dec,
                th_a,
                100.0 * th_g
            ));
        }
        let thresholds = Thresholds {
            delta_aicc: th_a_dec,
            gain: th_g_dec,
            null_q95_delta_aicc: nq_a_dec,
            null_q95_gain: nq_g_dec,
            null_false_positive_rate: fpr,
            screen_delta_aicc: th_a,
            screen_gain: th_g,
            bootstrap: cfg.bootstrap,
        };
        // --- candidate rows and the decision
        let base_s = fits[0].1.clone();
        let no_aicc = fits.iter().all(|f| !f.1.aicc.is_finite());
        if no_aicc {
            notes.push(format!(
                "AICc is undefined for every model (the fitted data points are no more than the parameters plus one; the base model has {nb}), so no model can be compared with another: the cause is none and the Akaike weights are 0"
            ));
        }
        let scale_of = |s: &ModelSummary| if s.dof > 0 { (s.chi2 / s.dof as f64).max(1.0).sqrt() } else { 1.0 };
        let mut rows_out = Vec::new();
        for (ci, c) in cands.iter().enumerate() {
            let (ft, s) = &fits[ci + 1];
            let sc = scale_of(s);
            let parameters = c
                .params
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    let j = nb + k;
                    let x = ft.x[j];
                    let v = p.value(x);
                    let sx = ft.cov[j][j].max(0.0).sqrt() * sc;
                    FittedParam {
                        name: p.path.clone(),
                        value: v,
                        sd: if p.log { v * sx } else { sx },
                        ratio: f64::NAN,
                        unit: p.unit.clone(),
                    }
                })
                .collect();
            // like with like: against the reference on the candidate's local model (`judged_on`)
            let reference = &references[ci].1;
            let d = reference.aicc - s.aicc;
            let g = 1.0 - s.heldout_rms_z / reference.heldout_rms_z;
            rows_out.push(CandidateRow {
                name: c.name.clone(),
                parameters,
                fit: s.clone(),
                delta_aicc: d,
                gain: g,
                reference_aicc: reference.aicc,
                reference_heldout_rms_z: reference.heldout_rms_z,
                akaike_weight: pair_weights(reference.aicc, s.aicc)[1],
                passes: d > th_a_dec && g > th_g_dec,
                basis: c.basis.clone(),
                signature: c.signature.clone(),
            });
        }
        // the best candidate: the lowest AICc (the deltas have different references), among the
        // re-linearised candidates where there are any
        let aiccs: Vec<f64> = rows_out.iter().map(|r| r.fit.aicc).collect();
        let relinearised: Vec<bool> = (0..cands.len()).map(|ci| relin.contains(&(ci + 1))).collect();
        let best = best_candidate(&aiccs, &relinearised);
        let best = best.map(|b| nested_choice(b, &cands, &rows_out, th_a_dec));
        // the base model's weight against the best candidate, in the same pairwise comparison (1
        // with no candidate to weigh it against, 0 where no AICc is defined)
        let base_weight = match best {
            Some(b) => pair_weights(rows_out[b].reference_aicc, rows_out[b].fit.aicc)[0],
            None if no_aicc => 0.0,
            None => 1.0,
        };
        let named = best.filter(|&b| rows_out[b].passes);
        let indistinguishable: Vec<String> = match named {
            Some(b) => rows_out
                .iter()
                .enumerate()
                .filter(|(k, r)| *k != b && r.passes && (r.fit.aicc - rows_out[b].fit.aicc).abs() <= cfg.tie_aicc)
                .map(|(_, r)| r.name.clone())
                .collect(),
            None => Vec::new(),
        };
        // --- direct runs at the baseline fit and the best candidate's fit, chord refinement
        let mut direct_pts: Vec<(usize, Vec<f64>)> = vec![(0, fits[0].0.x.clone())];
        if let Some(b) = best {
            direct_pts.push((b + 1, fits[b + 1].0.x.clone()));
        }
        let chi2_direct = |s: &[f64]| -> f64 { chi2_of(s, &m) };
        let mut cur: Vec<Option<Vec<f64>>> = if cfg.direct { run(&direct_pts) } else { vec![None; direct_pts.len()] };
        if cfg.direct {
            say("direct runs at the fits");
        }
        let first_chi2: Vec<f64> = cur.iter().map(|s| s.as_ref().map(|s| chi2_direct(s)).unwrap_or(f64::NAN)).collect();
        let first = cur.clone();
        for step in 0..if cfg.direct { cfg.refine } else { 0 } {
            // chord step: solve the linear model for the remaining direct residual
            let mut trial = Vec::new();
            for (k, (mi, x)) in direct_pts.iter().enumerate() {
                let Some(s) = &cur[k] else {
                    trial.push((*mi, x.clone()));
                    continue;
                };
                let md = &models[*mi];
                // y' = m - s_direct + (pred at x): the linear model re-anchored at the direct values
                let y: Vec<f64> = (0..n).map(|i| m[i] - s[i] + fits[*mi].0.pred[i]).collect();
                let ft = fit_l(md, &locals[*mi], &y, &all);
                // x_new = x + (fit(y') - fit(m))
                let mut xn = x.clone();
                for j in 0..xn.len() {
                    xn[j] = x[j] + ft.x[j] - fits[*mi].0.x[j];
                    if let Some(&(lo, hi)) = md.bounds.get(j) {
                        xn[j] = xn[j].clamp(lo, hi);
                    }
                }
                trial.push((*mi, xn));
            }
            let tr = run(&trial);
            for k in 0..direct_pts.len() {
                let better = match (&tr[k], &cur[k]) {
                    (Some(a), Some(b)) => chi2_direct(a) < chi2_direct(b),
                    (Some(_), None) => true,
                    _ => false,
                };
                if better {
                    direct_pts[k] = trial[k].clone();
                    cur[k] = tr[k].clone();
                }
            }
            say(&format!("chord refinement {} of {}", step + 1, cfg.refine));
        }
        let base_direct = cur[0].clone().unwrap_or_else(|| fits[0].0.pred.clone());
        let mut baseline = base_s.clone();
        baseline.direct_chi2 = cur[0].as_ref().map(|s| chi2_direct(s)).unwrap_or(f64::NAN);
        let base_param_rows = |x: &[f64], cov: &[Vec<f64>], sc: f64| -> Vec<FittedParam> {
            base.iter()
                .enumerate()
                .map(|(j, p)| {
                    let v0 = self.start.get(p);
                    let v = v0 * x[j].exp();
                    FittedParam {
                        name: p.name(),
                        value: v,
                        sd: v * cov[j][j].max(0.0).sqrt() * sc,
                        ratio: x[j].exp(),
                        unit: p.unit().into(),
                    }
                })
                .collect()
        };
        let base_parameters = base_param_rows(&direct_pts[0].1, &fits[0].0.cov, scale_of(&base_s));
        let mut extended = None;
        let mut surrogate_check = None;
        let mut ext_direct = best.map(|b| fits[b + 1].0.pred.clone()).unwrap_or_else(|| base_direct.clone());
        let mut base_parameters_extended = Vec::new();
        let mut parameters = Vec::new();
        if let Some(b) = best {
            let k = 1;
            let xs = &direct_pts[k].1;
            let mut s = rows_out[b].fit.clone();
            s.direct_chi2 = cur[k].as_ref().map(|v| chi2_direct(v)).unwrap_or(f64::NAN);
            rows_out[b].fit.direct_chi2 = s.direct_chi2;
            let sc = scale_of(&s);
            base_parameters_extended = base_param_rows(xs, &fits[b + 1].0.cov, sc);
            // the refined values, the surrogate's uncertainties
            for (kk, p) in cands[b].params.iter().enumerate() {
                let v = p.value(xs[nb + kk]);
                rows_out[b].parameters[kk].sd *= if p.log { v / rows_out[b].parameters[kk].value.max(1e-300) } else { 1.0 };
                rows_out[b].parameters[kk].value = v;
            }
            if let Some(d) = &cur[k] {
                let sp = &fits[b + 1].0.pred;
                surrogate_check = Some(SurrogateCheck {
                    model: cands[b].name.clone(),
                    surrogate_chi2: s.chi2,
                    direct_chi2_before_refinement: first_chi2[k],
                    direct_chi2: s.direct_chi2,
                    max_abs_dz: first[k]
                        .as_ref()
                        .map(|d0| (0..n).map(|i| ((d0[i] - sp[i]) / u[i]).abs()).fold(0.0, f64::max))
                        .unwrap_or(f64::NAN),
                    refinements: cfg.refine,
                });
                ext_direct = d.clone();
            }
            if named.is_some() {
                parameters = rows_out[b].parameters.clone();
            }
            extended = Some(s);
        }
        // --- residual table and content dependence
        let residuals: Vec<ResidualRow> = (0..n).map(|i| ResidualRow::of(&rows[i], seed_se[i], base_direct[i], ext_direct[i])).collect();
        let mut content_dependence = Vec::new();
        for p in Property::ALL {
            for (add, f) in [("WC", 0usize), ("Ni", 1usize)] {
                let idx: Vec<usize> = (0..n).filter(|&i| rows[i].property == p).collect();
                let x: Vec<f64> = idx.iter().map(|&i| if f == 0 { rows[i].comp.wc_wt } else { rows[i].comp.ni_wt }).collect();
                if x.iter().all(|v| *v == x[0]) {
                    continue;
                }
                let y: Vec<f64> = idx.iter().map(|&i| 100.0 * (base_direct[i] - m[i]) / m[i]).collect();
                let uu: Vec<f64> = idx.iter().map(|&i| 100.0 * u[i] / m[i]).collect();
                let (b, se) = stats::weighted_slope(&x, &y, &uu);
                if b.is_finite() {
                    content_dependence.push(ContentSlope {
                        property: p,
                        additive: add.into(),
                        slope_pct_per_wt: b,
                        se,
                        z: b / se,
                    });
                }
            }
        }
        // the fitted tables record the packing of the specimens they were fitted on
        let set_of = |mi: usize, x: &[f64]| {
            let mut ps = self.param_set(&base, &ties, &cands, &model_point(nb, mi, x));
            crate::calibrate::record_genesis(&mut ps.materials, &self.ev.reference);
            ps
        };
        let baseline_set = Some(set_of(0, &direct_pts[0].1));
        let extended_set = best.map(|b| (set_of(direct_pts[1].0, &direct_pts[1].1), cands[b].switch));
        let (cause, confidence, gain) = match named {
            Some(b) => (rows_out[b].name.clone(), rows_out[b].akaike_weight, rows_out[b].gain),
            None => ("none".to_string(), base_weight, 0.0),
        };
        let held_out = match (&baseline_set, &extended_set, best) {
            (Some(bs), Some((es, vol)), Some(b)) if !held.is_empty() => {
                let h = self.predict_held_out(&held, bs, (es, *vol), &rows_out[b].name, &mut notes);
                say("held-out compositions predicted");
                Some(h)
            }
            _ => {
                if !held.is_empty() {
                    notes.push(NO_HELD_OUT_PREDICTION.into());
                }
                None
            }
        };
        Ok(Diagnosis {
            cause,
            confidence,
            indistinguishable,
            parameters,
            baseline,
            extended,
            gain,
            best_candidate: best.map(|b| rows_out[b].name.clone()).unwrap_or_default(),
            best_gain: best.map(|b| rows_out[b].gain).unwrap_or(f64::NAN),
            candidates: rows_out,
            base_parameters,
            base_parameters_extended,
            thresholds,
            seed_correlations,
            residuals,
            content_dependence,
            surrogate_check,
            method: format!(
                "local linear surrogate from one forward-difference Jacobian at the start point ({} simulated points); every candidate's parameters are fitted jointly with the base parameters ({}); held-out error: leave-one-composition-out RMS z; AICc with known uncertainties{}; thresholds: max(min, 95% quantile of a {}-replicate parametric bootstrap of the null); direct runs at the baseline and best-candidate fits with {} chord refinement(s)",
                pts.len(),
                base.iter().map(|p| p.name()).collect::<Vec<_>>().join(", "),
                if noise.cov.is_some() { " (generalised least squares with the seed covariance across rows)" } else { "" },
                cfg.bootstrap,
                cfg.refine
            ),
            measured_file: data.file.clone(),
            settings: self.ev.settings.clone(),
            simulations: self.simulations() - sims0,
            simulated_seconds: self.simulated_seconds() - secs0,
            wall_seconds: t0.elapsed().as_secs_f64(),
            notes,
            held_out,
            fidelity: None,
            baseline_set,
            extended_set,
        })
    }

    /// Predicts the held-out rows with the fitted base and extended models.
    pub(crate) fn predict_held_out(&self, held: &[Row], base: &ParamSet, ext: (&ParamSet, bool), name: &str, notes: &mut Vec<String>) -> HeldOut {
        let sims0 = self.simulations();
        let r = self.simulate_sets(&[(base.clone(), false, None), (ext.0.clone(), ext.1, None)], held);
        let nan = vec![(f64::NAN, f64::NAN, Vec::new()); held.len()];
        let mut get = |k: usize, what: &str| match &r[k] {
            Ok(s) => s.clone(),
            Err(e) => {
                notes.push(format!("held-out prediction by the {what} model failed: {e}"));
                nan.clone()
            }
        };
        let (sb, se) = (get(0, "base"), get(1, "extended"));
        // the seed standard error pooled per property over the held-out rows, as step 1 pools it
        // over the fitted ones (a row's own sd of two seeds has one degree of freedom, and a
        // chance-small one would inflate its z)
        let (pb, _) = pooled_seed_se(held, &sb, &self.ev.settings);
        let (pe, _) = pooled_seed_se(held, &se, &self.ev.settings);
        let z = |row: &Row, m: f64, seed_se: f64| (m - row.measured) / (row.meas_se.powi(2) + seed_se.powi(2)).sqrt().max(1e-12);
        let pct = |row: &Row, m: f64| 100.0 * (m - row.measured) / row.measured;
        let rows: Vec<HeldOutRow> = held
            .iter()
            .enumerate()
            .map(|(i, row)| HeldOutRow {
                composition: row.composition.clone(),
                property: row.property,
                measured: row.measured,
                meas_se: row.meas_se,
                baseline: sb[i].0,
                baseline_sd: sb[i].1,
                baseline_error_pct: pct(row, sb[i].0),
                z_baseline: z(row, sb[i].0, pb[i]),
                extended: se[i].0,
                extended_sd: se[i].1,
                extended_error_pct: pct(row, se[i].0),
                z_extended: z(row, se[i].0, pe[i]),
            })
            .collect();
        let rms = |v: Vec<f64>| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
        let base_z = rms(rows.iter().map(|r| r.z_baseline).collect());
        let ext_z = rms(rows.iter().map(|r| r.z_extended).collect());
        HeldOut {
            compositions: cases_of(held).into_iter().map(|c| c.name).collect(),
            candidate: name.to_string(),
            baseline_rms_error_pct: rms(rows.iter().map(|r| r.baseline_error_pct).collect()),
            extended_rms_error_pct: rms(rows.iter().map(|r| r.extended_error_pct).collect()),
            baseline_rms_z: base_z,
            extended_rms_z: ext_z,
            gain: 1.0 - ext_z / base_z,
            rows,
            simulations: self.simulations() - sims0,
        }
    }
}

/// Akaike weights of a candidate's reference (first) and the candidate (second) in their own
/// comparison: the two fitted on the same local model, the weights `exp(delta / 2)`-proportioned by
/// the candidate's delta AICc against that reference. Weights of models fitted on different local
/// models (the start surrogate's, a re-linearised one's) would not compare like with like.
pub fn pair_weights(reference_aicc: f64, candidate_aicc: f64) -> [f64; 2] {
    let w = stats::akaike_weights(&[reference_aicc, candidate_aicc]);
    [w[0], w[1]]
}

/// The pooled correlation of the seed errors of one kind of row pair (rows that share specimens).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SeedCorrelation {
    pub properties: [Property; 2],
    /// Both rows of the same composition (UCS and E of one set of blocks) or of two.
    pub same_composition: bool,
    /// Row pairs pooled.
    pub pairs: usize,
    pub correlation: f64,
}

/// The covariance of the rows' errors when simulated means share specimens. Row i's error is
/// its measurement SE (independent) plus its seed SE `seed_se`; two rows whose values come from
/// the same specimens (`shares`) have correlated seed errors. Their correlation is estimated from
/// the seed values at the start point, pooled over the row pairs of one kind (property pair, same
/// or different composition): rho = sum d_a d_b / sqrt(sum d_a^2 sum d_b^2), d the relative
/// deviation of a seed's value from its row's mean, sums over seeds and pairs. Cov_ij = rho
/// seed_se_i seed_se_j; the diagonal is u_i^2. A covariance that is not positive definite (a
/// poorly estimated rho) has its correlations halved until it is (said in `notes`).
pub fn seed_covariance(
    rows: &[Row],
    s0: &Sims,
    seed_se: &[f64],
    u: &[f64],
    shares: impl Fn(usize, usize) -> bool,
    notes: &mut Vec<String>,
) -> (stats::Noise, Vec<SeedCorrelation>) {
    let n = rows.len();
    let dev: Vec<Vec<f64>> = s0
        .iter()
        .map(|(mean, _, v)| {
            if v.len() < 2 || *mean == 0.0 {
                Vec::new()
            } else {
                v.iter().map(|x| x / mean - 1.0).collect()
            }
        })
        .collect();
    // (property a, property b, same composition) -> (sum d_a d_b, sum d_a^2, sum d_b^2, pairs)
    type PairKind = (Property, Property, bool);
    let mut groups: std::collections::BTreeMap<PairKind, (f64, f64, f64, usize)> = Default::default();
    let mut kind_of = vec![vec![None; n]; n];
    for i in 0..n {
        for j in i + 1..n {
            if dev[i].is_empty() || dev[i].len() != dev[j].len() || !shares(i, j) {
                continue;
            }
            let (a, b) = if rows[i].property <= rows[j].property { (i, j) } else { (j, i) };
            let key = (rows[a].property, rows[b].property, same_composition(&rows[i].comp, &rows[j].comp));
            let g = groups.entry(key).or_insert((0.0, 0.0, 0.0, 0));
            for (da, db) in dev[a].iter().zip(&dev[b]) {
                g.0 += da * db;
                g.1 += da * da;
                g.2 += db * db;
            }
            g.3 += 1;
            kind_of[i][j] = Some(key);
        }
    }
    let rho: std::collections::BTreeMap<_, f64> = groups
        .iter()
        .map(|(k, g)| {
            (
                *k,
                if g.1 > 0.0 && g.2 > 0.0 {
                    (g.0 / (g.1 * g.2).sqrt()).clamp(-0.99, 0.99)
                } else {
                    0.0
                },
            )
        })
        .collect();
    if groups.is_empty() {
        notes.push("seed covariance: no two rows share specimens with two or more seeds; the rows are independent".into());
        return (stats::Noise::diagonal(u.to_vec()), Vec::new());
    }
    let correlations: Vec<SeedCorrelation> = groups
        .iter()
        .map(|(k, g)| SeedCorrelation {
            properties: [k.0, k.1],
            same_composition: k.2,
            pairs: g.3,
            correlation: rho[k],
        })
        .collect();
    let mut shrink = 1.0;
    for _ in 0..12 {
        let mut c = vec![vec![0.0; n]; n];
        for i in 0..n {
            c[i][i] = u[i] * u[i];
            for j in i + 1..n {
                if let Some(k) = kind_of[i][j] {
                    let v = shrink * rho[&k] * seed_se[i] * seed_se[j];
                    c[i][j] = v;
                    c[j][i] = v;
                }
            }
        }
        if let Some(noise) = stats::Noise::full(c) {
            let correlations: Vec<SeedCorrelation> = correlations
                .into_iter()
                .map(|mut r| {
                    r.correlation *= shrink;
                    r
                })
                .collect();
            let list: Vec<String> = correlations
                .iter()
                .map(|r| {
                    let [a, b] = r.properties;
                    let w = if r.same_composition { "same composition" } else { "across compositions" };
                    format!("{}-{} {} {:.2} ({} pairs)", a.key(), b.key(), w, r.correlation, r.pairs)
                })
                .collect();
            notes.push(format!(
                "seed covariance across rows (pooled correlations of the seed errors): {}",
                list.join(", ")
            ));
            if shrink < 1.0 {
                notes.push(format!(
                    "seed covariance: the estimated correlations were scaled by {shrink} to make the covariance positive definite"
                ));
            }
            return (noise, correlations);
        }
        shrink *= 0.5;
    }
    notes.push("seed covariance: no positive-definite covariance found; the rows are taken as independent".into());
    (stats::Noise::diagonal(u.to_vec()), Vec::new())
}

/// The point of model `mi` (0 the baseline, else candidate `mi - 1`) at model coordinates `x`
/// (`nb` base parameters, then the candidate's).
fn model_point(nb: usize, mi: usize, x: &[f64]) -> Point {
    Point {
        base: x[..nb].to_vec(),
        cand: if mi == 0 { None } else { Some(mi - 1) },
        cx: x[nb..].to_vec(),
    }
}

/// Fits a linear model on the rows `on`: y - s0 - offset = A x (+ prior), with bounds on x
/// enforced by fixing a violating parameter at its bound and refitting the rest.
fn fit_model(md: &Model, jac: &[Vec<f64>], s0: &[f64], y: &[f64], noise: &stats::Noise, on: &[usize]) -> Fit {
    let n = s0.len();
    let k = md.cols.len();
    let mut fixed: Vec<Option<f64>> = vec![None; k];
    loop {
        let free: Vec<usize> = (0..k).filter(|&j| fixed[j].is_none()).collect();
        let a: Vec<Vec<f64>> = (0..n).map(|i| free.iter().map(|&j| jac[i][md.cols[j]]).collect()).collect();
        let rhs: Vec<f64> = (0..n)
            .map(|i| {
                let mut r = y[i] - s0[i] - md.offset.map(|c| jac[i][c]).unwrap_or(0.0);
                for j in 0..k {
                    if let Some(v) = fixed[j] {
                        r -= jac[i][md.cols[j]] * v;
                    }
                }
                r
            })
            .collect();
        let pr: Vec<f64> = free.iter().map(|&j| md.prior[j]).collect();
        let (xf, covf) = noise.lstsq(&a, &rhs, &pr, on);
        let mut x = vec![0.0; k];
        let mut cov = vec![vec![0.0; k]; k];
        for (a_, &j) in free.iter().enumerate() {
            x[j] = xf[a_];
            for (b_, &l) in free.iter().enumerate() {
                cov[j][l] = covf[a_][b_];
            }
        }
        for j in 0..k {
            if let Some(v) = fixed[j] {
                x[j] = v;
            }
        }
        let viol = free.iter().copied().find(|&j| x[j] < md.bounds[j].0 || x[j] > md.bounds[j].1);
        if let Some(j) = viol {
            fixed[j] = Some(x[j].clamp(md.bounds[j].0, md.bounds[j].1));
            continue;
        }
        let pred = (0..n)
            .map(|i| s0[i] + md.offset.map(|c| jac[i][c]).unwrap_or(0.0) + (0..k).map(|j| jac[i][md.cols[j]] * x[j]).sum::<f64>())
            .collect();
        return Fit { x, cov, pred };
    }
}

/// A hidden effect for synthetic data: scene overrides and / or the volume switch.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Hidden {
    pub overrides: Vec<(String, f64)>,
    pub volume: bool,
}

/// Parses `--hide NAME=VALUE[,NAME=VALUE]`: NAME is a candidate (its first parameter: the WC one
/// for per-additive candidates; `volume-fraction=1` switches the count convention) or a raw
/// numeric scene path (`extensions.interface_strength_factor.ni=0.8`).
pub fn parse_hidden(s: &str) -> Result<Hidden, String> {
    let mut h = Hidden::default();
    let mut seen_volume = false;
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (name, v) = part.split_once('=').ok_or_else(|| format!("--hide `{part}`: expected NAME=VALUE"))?;
        let v: f64 = v.trim().parse().map_err(|_| format!("--hide `{part}`: `{v}` is not a number"))?;
        if !v.is_finite() {
            return Err(format!("--hide `{part}`: the value must be a finite number"));
        }
        let name = name.trim();
        if name == "volume-fraction" {
            if seen_volume {
                return Err("--hide names volume-fraction twice".into());
            }
            seen_volume = true;
            h.volume = v != 0.0;
            continue;
        }
        let path = match library(true, true).into_iter().find(|c| c.name == name) {
            Some(c) => c.params[0].path.clone(),
            None if name.contains('.') => name.strip_prefix("scene.").unwrap_or(name).to_string(),
            None => return Err(format!("--hide `{name}`: not a candidate ({}) nor a scene path", CANDIDATES.join(", "))),
        };
        if h.overrides.iter().any(|(p, _)| *p == path) {
            return Err(format!("--hide `{name}`: {path} is hidden twice"));
        }
        h.overrides.push((path, v));
    }
    Ok(h)
}

/// Parses a composition label such as `CoX90-WC5-Ni5` or `cox=90,wc=5,ni=5`-free labels list.
pub fn parse_label(s: &str) -> Result<Composition, String> {
    let mut c = Composition {
        cox_wt: 0.0,
        wc_wt: 0.0,
        ni_wt: 0.0,
    };
    let mut seen = [false; 3];
    for part in s.trim().split('-') {
        let (k, field, num) = if let Some(r) = part.strip_prefix("CoX") {
            (0, &mut c.cox_wt, r)
        } else if let Some(r) = part.strip_prefix("WC") {
            (1, &mut c.wc_wt, r)
        } else if let Some(r) = part.strip_prefix("Ni") {
            (2, &mut c.ni_wt, r)
        } else {
            return Err(format!("composition `{s}`: expected labels like CoX90-WC5-Ni5"));
        };
        if std::mem::replace(&mut seen[k], true) {
            return Err(format!("composition `{s}`: {} given twice", ["CoX", "WC", "Ni"][k]));
        }
        *field = num.parse().map_err(|_| format!("composition `{s}`: `{num}` is not a number"))?;
    }
    c.validate().map_err(|(_, m)| format!("composition `{s}`: {m}"))?;
    Ok(c)
}

/// The std synthetic data report for `specimens` specimens whose mean carries measurement noise
/// `noise` / sqrt(specimens) and the packing error `seed_sd` / sqrt(`n_seeds`) of the simulated
/// mean: the std whose standard error std / sqrt(specimens) is that mean's whole error.
pub fn reported_std(noise: f64, seed_sd: f64, specimens: f64, n_seeds: f64) -> f64 {
    (noise * noise + seed_sd * seed_sd * specimens / n_seeds).sqrt()
}

/// Synthetic measured data: the engine at the start materials with the hidden effect, every
/// property of every composition, plus Gaussian measurement noise of `noise_pct` % of the mean
/// per specimen; the mean carries noise of noise / sqrt(specimens) (seeded). The reported std is
/// the specimen-to-specimen scatter a laboratory would report, so it holds both parts: the
/// measurement noise and the packing scatter of the evaluator's specimen seeds. With n seeds the
/// simulated mean carries packing error sd / sqrt(n), so the reported std is
/// sqrt(noise^2 + sd^2 specimens / n): its standard error std / sqrt(specimens) is then the
/// error the data point really carries (with one seed, sd = 0 and std is the noise alone).
/// Returns the CSV text.
pub fn synth(d: &Diagnoser, comps: &[Composition], hidden: &Hidden, noise_pct: f64, specimens: u32, seed: u64) -> anyhow::Result<String> {
    let rows: Vec<Row> = comps
        .iter()
        .flat_map(|c| {
            Property::ALL.iter().map(move |p| Row {
                composition: c.label(),
                comp: *c,
                property: *p,
                measured: 0.0,
                meas_se: 0.0,
            })
        })
        .collect();
    let mut ps = d.start.clone();
    for (p, v) in &hidden.overrides {
        ps.set(&Param::Scene(p.clone()), *v);
    }
    let r = d
        .simulate_sets(&[(ps, hidden.volume, None)], &rows)
        .remove(0)
        .map_err(|e| anyhow::anyhow!("synthetic data: {e}"))?;
    let mut rng = stats::Normal::new(seed);
    let mut text = String::from("composition,cox_wt,wc_wt,ni_wt,property,mean,std,specimens,source\n");
    let n_spec = specimens.max(1) as f64;
    for (row, (mean, seed_sd, _)) in rows.iter().zip(r) {
        let noise = noise_pct / 100.0 * mean;
        let n_seeds = d.ev.settings.seeds_of_property(row.property).len().max(1) as f64;
        let std = reported_std(noise, seed_sd, n_spec, n_seeds);
        let obs = mean + noise / n_spec.sqrt() * rng.sample();
        let c = &row.comp;
        text += &format!(
            "{},{},{},{},{},{},{},{},synthetic\n",
            row.composition,
            c.cox_wt,
            c.wc_wt,
            c.ni_wt,
            row.property.key(),
            format_args!("{obs:.6}"),
            format_args!("{std:.6}"),
            specimens
        );
    }
    Ok(text)
}
