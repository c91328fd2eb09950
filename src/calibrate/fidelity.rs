//! Multi-fidelity calibration (`gpu-dem calibrate --via coarse`): the optimiser runs on a cheaper
//! resolution's specimens and the target resolution only corrects them.
//!
//! Output space mapping: at the cheap model's optimum the fine model (the resolution asked for)
//! is run once on every calibration target; the ratio fine / cheap of each simulated value is
//! the resolution's bias there. The cheap model is then fitted again against the measured values
//! divided by those ratios (their sigmas likewise, so every z-score is the corrected one), which
//! is the same as fitting `cheap x ratio` to the measurements, and the fine model checks the new
//! point. Each round costs one fine evaluation; the cheap fits start from the previous point, and
//! with `carry_jacobians` from the previous fit's Jacobians (a row of the corrected z-scores is the
//! old row times the ratio, so only the change of the ratio is applied), which spares their
//! finite differences. The fine point with the lowest objective is the result, and every
//! reported value is a fine one. With `via_check_start` round 0 is the start table itself,
//! checked at both resolutions without a cheap fit, so the first cheap fit is already a
//! corrected one.

use super::eval::{CaseResult, Evaluator};
use super::params::{Param, ParamSet};
use super::{calibrate, cases_for, lookup, optim, residuals};
use super::{Calibration, CalibrationConfig, ParamChange, StepJacobian, Target};
use crate::measured::{same_composition, MeasuredSet, Property, SimulatedRow};
use crate::scene::Resolution;
use serde::Serialize;

/// `--via cheap` must name a cheaper resolution than `--resolution fine` (coarse < quick < full):
/// the check of `calibrate --via` and `diagnose --via`.
pub fn ensure_cheaper(cheap: Resolution, fine: Resolution) -> anyhow::Result<()> {
    anyhow::ensure!(
        cheap.radius_scale() > fine.radius_scale(),
        "--via {}: must be a cheaper resolution than --resolution {} (coarse < quick < full)",
        cheap.name(),
        fine.name()
    );
    Ok(())
}

/// `--via-start check` needs a corrected fit after round 0's check: `rounds` of at least 1 (the
/// check of `calibrate --via` before anything runs, and of [`calibrate_via`]).
pub fn ensure_rounds_after_start_check(check_start: bool, rounds: usize) -> anyhow::Result<()> {
    anyhow::ensure!(
        !check_start || rounds >= 1,
        "--via-start check: needs --via-rounds 1 or more (round 0 only checks the start table; the corrected fits follow)"
    );
    Ok(())
}

/// The bias of the cheap model at one point for one target.
#[derive(Debug, Clone, Serialize)]
pub struct FidelityFactor {
    pub composition: String,
    pub property: Property,
    /// Fine (target-resolution) mean over the seeds.
    pub fine: f64,
    /// Cheap-resolution mean over the same seeds.
    pub cheap: f64,
    /// fine / cheap: the factor the next cheap fit applies.
    pub factor: f64,
}

/// One fine check of a point fitted on the cheap model.
#[derive(Debug, Clone, Serialize)]
pub struct FidelityRound {
    pub round: usize,
    /// Sum of z^2 of the fine values at the point.
    pub fine_objective: f64,
    /// Sum of z^2 the cheap fit reached (against the measurements it was given).
    pub cheap_objective: f64,
    pub factors: Vec<FidelityFactor>,
    /// Simulations of both models and wall time of this round (its cheap fit and fine check).
    pub simulations: usize,
    pub wall_seconds: f64,
}

/// What a multi-fidelity calibration did.
#[derive(Debug, Clone, Serialize)]
pub struct FidelityLog {
    pub cheap_resolution: String,
    pub fine_resolution: String,
    pub rounds: Vec<FidelityRound>,
    /// The round whose point is the result (lowest fine objective).
    pub chosen_round: usize,
    pub fine_simulations: usize,
    pub cheap_simulations: usize,
    /// The corrected fits started from the previous fit's Jacobians (`--via-jacobian carry`).
    pub carried_jacobians: bool,
    /// Round 0 was the start table, checked without a cheap fit (`--via-start check`).
    pub start_checked: bool,
}

/// A fine-checked point: its fine objective, round, parameters, fine results and the statuses of
/// the cheap fit that found it (None: the start table, checked without a fit).
type Checked = (f64, usize, ParamSet, Vec<CaseResult>, Option<Vec<ParamChange>>);

/// Status of every parameter when the start table, checked without a fit, is the result.
const START_STATUS: &str = "start value (the start table's fine check was the best point)";

/// The measured set with each fitted row divided by its factor (mean and std): what the cheap
/// model must reproduce for `cheap x factor` to meet the measurement.
fn mapped(measured: &MeasuredSet, factors: &[FidelityFactor], targets: &[Target]) -> MeasuredSet {
    let mut m = measured.clone();
    for r in &mut m.rows {
        let hit = factors
            .iter()
            .zip(targets)
            .find(|(_, t)| t.property == r.property && same_composition(&t.composition, &r.composition));
        if let Some((f, _)) = hit {
            r.mean /= f.factor;
            r.std = r.std.map(|s| s / f.factor);
        }
    }
    m
}

fn factors_at(targets: &[Target], fine: &[CaseResult], cheap: &[CaseResult]) -> Option<Vec<FidelityFactor>> {
    targets
        .iter()
        .map(|t| {
            let (f, c) = (lookup(fine, &t.composition, t.property)?, lookup(cheap, &t.composition, t.property)?);
            let factor = f.mean / c.mean;
            (factor.is_finite() && factor > 0.0).then(|| FidelityFactor {
                composition: t.composition_name.clone(),
                property: t.property,
                fine: f.mean,
                cheap: c.mean,
                factor,
            })
        })
        .collect()
}

/// The last Jacobians of `cal`'s fits, rescaled for the next fit: under the factor c a target's
/// z-score is (c f - m) / s, so its row of the Jacobian scales with c, here by the next fit's
/// factor over the one `cal` was fitted with (`applied`, in the order of `targets`).
fn carried_jacobians(cal: &Calibration, targets: &[Target], applied: &[f64], next: &[FidelityFactor]) -> Vec<StepJacobian> {
    cal.steps
        .iter()
        .filter_map(|s| s.jacobian.clone())
        .map(|mut j| {
            for (row, t) in j.rows.iter_mut().zip(&j.targets) {
                let k = targets.iter().position(|u| u.same_row(t));
                if let Some(k) = k {
                    let scale = next[k].factor / applied[k];
                    row.iter_mut().for_each(|v| *v *= scale);
                }
            }
            j
        })
        .collect()
}

/// Calibrates the fine evaluator's model by fitting the cheap one, corrected by fine runs:
/// `rounds` corrections at most (each one cheap fit and one fine check after the first cheap
/// fit's check), fewer when every fine |z| is within `cfg.opt.z_tol`. Both evaluators must use
/// the same scene, seeds and start table; only the resolution (or another cost setting) differs.
pub fn calibrate_via(
    fine: &Evaluator,
    cheap: &Evaluator,
    start: &ParamSet,
    measured: &MeasuredSet,
    reference: &[SimulatedRow],
    cfg: &CalibrationConfig,
    rounds: usize,
) -> anyhow::Result<Calibration> {
    ensure_rounds_after_start_check(cfg.via_check_start, rounds)?;
    let t0 = std::time::Instant::now();
    let targets: Vec<Target> = super::kept_rows(measured, &cfg.hold_out)
        .into_iter()
        .map(|r| Target::from_row(r, cfg.std_fallback_rel))
        .collect();
    let cases = cases_for(&targets);
    let baseline = if cfg.baseline {
        Some(fine.evaluate(std::slice::from_ref(start), &cases).remove(0))
    } else {
        None
    };
    // every cheap fit keeps the bounds of the start table (the corrected fits start elsewhere)
    let cheap_cfg = CalibrationConfig {
        baseline: false,
        bounds_centre: Some(cfg.bounds_centre.clone().unwrap_or_else(|| start.clone())),
        ..cfg.clone()
    };
    let (fine_name, cheap_name) = (fine.settings.resolution.name(), cheap.settings.resolution.name());
    // round 0's fit: none when the start table itself is checked
    let mut cal: Option<Calibration> = if cfg.via_check_start {
        None
    } else {
        Some(calibrate(cheap, start, measured, reference, &cheap_cfg)?)
    };
    let mut steps = Vec::new();
    // the notes on fitted scene values and seed noise are made again for the result (fine values)
    let own = |n: &String| !n.starts_with(super::FITTED_SETS_NOTE) && !n.starts_with(super::SEED_NOISE_NOTE) && !n.starts_with(super::GENESIS_NOTE);
    let mut notes: Vec<String> = cal.iter().flat_map(|c| c.notes.iter()).filter(|n| own(n)).cloned().collect();
    let mut log: Vec<FidelityRound> = Vec::new();
    let mut best: Option<Checked> = None;
    let sims = || fine.simulations() + cheap.simulations();
    let (mut round_t, mut round_sims) = (t0, 0);
    // the factors the current cheap fit was made with (none for the first)
    let mut applied = vec![1.0; targets.len()];
    for k in 0..=rounds {
        let tag = if k == 0 {
            cheap_name.to_string()
        } else {
            format!("{cheap_name}, correction {k}")
        };
        if let Some(c) = &cal {
            steps.extend(c.steps.iter().cloned().map(|mut s| {
                s.name = format!("{} ({tag})", s.name);
                s
            }));
        }
        let p = cal.as_ref().map(|c| c.result.clone()).unwrap_or_else(|| start.clone());
        let fr = fine.evaluate(std::slice::from_ref(&p), &cases).remove(0);
        let cr = cheap.evaluate(std::slice::from_ref(&p), &cases).remove(0);
        let z = residuals(&targets, &fr);
        let objective = optim::objective(&z);
        let cheap_objective = match &cal {
            Some(c) => c.steps.iter().filter(|s| s.fitted).map(|s| s.objective_end).sum::<f64>(),
            // the cheap model's own objective at the start table (nothing fitted)
            None => optim::objective(&residuals(&targets, &cr)),
        };
        let factors = factors_at(&targets, &fr, &cr);
        if cfg.progress {
            let what = if cal.is_some() {
                format!("the {tag} fit")
            } else {
                "the start table".to_string()
            };
            eprintln!(
                "{fine_name} check of {what}: objective {objective:.3} (the {cheap_name} objective {cheap_objective:.3}), {:.0} s",
                t0.elapsed().as_secs_f64()
            );
        }
        log.push(FidelityRound {
            round: k,
            fine_objective: objective,
            cheap_objective,
            factors: factors.clone().unwrap_or_default(),
            simulations: sims() - round_sims,
            wall_seconds: round_t.elapsed().as_secs_f64(),
        });
        (round_t, round_sims) = (std::time::Instant::now(), sims());
        if best.as_ref().is_none_or(|b| objective < b.0) {
            best = Some((objective, k, p.clone(), fr.clone(), cal.as_ref().map(|c| c.parameters.clone())));
        }
        let converged = z.is_some_and(|z| z.iter().all(|z| z.abs() <= cfg.opt.z_tol));
        if (converged && cal.is_some()) || k == rounds {
            break;
        }
        let Some(factors) = factors else {
            notes.push(format!(
                "a {fine_name} or {cheap_name} simulation failed at the round {k} point: no correction was made from it"
            ));
            break;
        };
        // the corrected fit starts where this one ended, and with `carry_jacobians` from its
        // Jacobians (rescaled): no finite differences at its start
        let next_cfg = CalibrationConfig {
            warm_jacobians: match &cal {
                Some(c) if cfg.carry_jacobians => carried_jacobians(c, &targets, &applied, &factors),
                _ => Vec::new(),
            },
            ..cheap_cfg.clone()
        };
        applied = factors.iter().map(|f| f.factor).collect();
        let c = calibrate(cheap, &p, &mapped(measured, &factors, &targets), reference, &next_cfg)?;
        for n in &c.notes {
            if !notes.contains(n) && own(n) {
                notes.push(n.clone());
            }
        }
        cal = Some(c);
    }
    let Some(cal) = cal else {
        anyhow::bail!("multi-fidelity: no {cheap_name} fit ran: a {fine_name} or {cheap_name} simulation at the start table failed");
    };
    let (objective, chosen, mut result, fin, statuses) = best.expect("round 0 ran");
    let genesis_note = super::record_genesis(&mut result.materials, &fine.reference);
    if let Some(e) = fin.iter().find_map(|r| r.error.clone()) {
        notes.push(format!("a simulation at the calibrated parameters failed: {e}"));
    }
    let statuses = statuses.unwrap_or_else(|| {
        cal.parameters
            .iter()
            .cloned()
            .map(|mut c| {
                c.status = START_STATUS.into();
                c
            })
            .collect()
    });
    let carry = if cfg.carry_jacobians {
        " (each corrected fit starting from the previous fit's Jacobians, rescaled by the ratios)"
    } else {
        ""
    };
    let first = if cfg.via_check_start {
        format!("round 0 checked the start table at both resolutions without a {cheap_name} fit; ")
    } else {
        String::new()
    };
    notes.insert(
        0,
        format!(
            "multi-fidelity: the optimiser ran on {cheap_name} specimens, each of its fits checked by one {fine_name} evaluation; \
             {first}the {cheap_name} values were corrected by the {fine_name}/{cheap_name} ratio measured at the previous point{carry}; \
             the result is the point of round {chosen} (the {fine_name} objective {objective:.3}); every value reported is {fine_name}"
        ),
    );
    let step_names: Vec<String> = cal.steps.iter().map(|s| s.name.clone()).collect();
    let rows = super::comparisons(&targets, &fin, baseline.as_deref(), reference, cfg.strategy, &step_names);
    notes.extend(super::seed_noise_note(&rows));
    let fitted_sets = super::fitted_sets_of(&result);
    notes.extend(super::fitted_sets_note(&fitted_sets));
    notes.extend(genesis_note);
    // a fitted scene value the start table does not hold starts at the scene's value
    let scene_start = super::with_scene_starts(start, cfg, &fine.base.scene)?;
    let parameters = statuses
        .into_iter()
        .map(|mut c| {
            if let Ok(p) = Param::parse(&c.parameter) {
                (c.before, c.after) = (scene_start.get(&p), result.get(&p));
                c.ratio = c.after / c.before;
            }
            c
        })
        .collect();
    Ok(Calibration {
        settings: fine.settings.clone(),
        fitted_sets,
        steps,
        targets: rows,
        parameters,
        simulations: sims(),
        simulated_seconds: fine.simulated_seconds() + cheap.simulated_seconds(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        notes,
        fidelity: Some(FidelityLog {
            cheap_resolution: cheap_name.into(),
            fine_resolution: fine_name.into(),
            rounds: log,
            chosen_round: chosen,
            fine_simulations: fine.simulations(),
            cheap_simulations: cheap.simulations(),
            carried_jacobians: cfg.carry_jacobians,
            start_checked: cfg.via_check_start,
        }),
        start: start.clone(),
        result,
        ..cal
    })
}
