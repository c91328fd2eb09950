//! Multi-fidelity diagnosis (`gpu-dem diagnose --via coarse`): the fits of the diagnosis run on a
//! cheaper resolution's specimens, and the resolution asked for maps the data and checks the
//! result.
//!
//! The method is the output space mapping of `calibrate --via` (`calibrate::fidelity`). First
//! round: at the start point both resolutions simulate every fitted row; each row's factor
//! `fine / cheap` is the cheap model's resolution bias there. The whole diagnosis (Jacobian, fits,
//! leave-one-composition-out errors, AICc, bootstrap null, direct runs) then runs on the cheap
//! model against the measurements divided by their factors, which is fitting `cheap x factor` to
//! the measurements. The mapped row's uncertainty is the measurement's standard error and the fine
//! start point's seed standard error together, divided by the factor: the mapped value carries the
//! fine specimens' packing error, while the cheap specimens' own enters the diagnosis as their seed
//! spread (counted a second time, although common random numbers cancel most of it between the
//! start point and the fits: the test is conservative).
//! Finally the fine model runs at the baseline and best-candidate fits: their residuals against
//! the measurements themselves replace the cheap ones in the report, and the held-out compositions
//! are predicted at the fine resolution.
//! Each further round (`DiagnoseConfig::via_rounds`) takes its factors, and the fine seed error of
//! the mapping, from the fine and cheap runs at the previous round's decision (the named cause's
//! fit, or the base model's) instead of the start point; the report is the last round's.

use super::{pooled_seed_se, rows_of, DiagnoseConfig, Diagnoser, Diagnosis, ResidualRow, Row, Sims};
use crate::calibrate::fidelity::FidelityFactor;
use crate::measured::MeasuredSet;
use serde::Serialize;

/// What the fine resolution said about a diagnosis fitted on the cheap one.
#[derive(Debug, Clone, Serialize)]
pub struct ViaCheck {
    pub cheap_resolution: String,
    pub fine_resolution: String,
    /// Per fitted row, fine / cheap at the point of the last round's mapping (the start point in
    /// the first round): the factors the measurements were divided by.
    pub factors: Vec<FidelityFactor>,
    /// Where the last round's factors were taken: `start point`, or `round K <model> fit`.
    pub factors_at: String,
    /// Every round of mapping, diagnosis and fine check, the last one the report's.
    pub rounds: Vec<ViaRound>,
    /// Fitted rows.
    pub n: usize,
    /// Chi-square of the fine runs at the baseline fit against the measurements (the residual
    /// table's uncertainties: measurement and fine seed standard errors).
    pub baseline_chi2: f64,
    /// The best candidate (named or not) whose fit the fine model ran; empty: none.
    pub extended_model: String,
    /// Chi-square of the fine runs at the best candidate's fit (NaN: no candidate).
    pub extended_chi2: f64,
    /// 1 - extended / baseline chi-square at the fine resolution (NaN: no candidate).
    pub chi2_reduction: f64,
    /// The cheap diagnosis's direct chi-squares against the mapped measurements, for comparison.
    pub cheap_baseline_chi2: f64,
    pub cheap_extended_chi2: f64,
    pub fine_simulations: usize,
    pub cheap_simulations: usize,
    /// Wall time of the fine runs (start point, checks, held-out predictions).
    pub fine_wall_seconds: f64,
}

/// One round of the multi-fidelity diagnosis.
#[derive(Debug, Clone, Serialize)]
pub struct ViaRound {
    pub round: usize,
    /// Where the round's factors were taken (see [`ViaCheck::factors_at`]).
    pub factors_at: String,
    /// Smallest and largest factor of the round.
    pub factor_range: [f64; 2],
    /// The cheap diagnosis's decision.
    pub cause: String,
    pub best_candidate: String,
    /// Fine chi-squares at the round's baseline and best-candidate fits (NaN: no candidate).
    pub baseline_chi2: f64,
    pub extended_chi2: f64,
    /// The cheap diagnosis's direct chi-squares against the round's mapped values.
    pub cheap_baseline_chi2: f64,
    pub cheap_extended_chi2: f64,
}

/// The measured set with the rows that have `map[j] = Some((factor, fine_se))` mapped to the
/// cheap model: mean / factor, and a standard error of sqrt(meas_se^2 + fine_se^2) / factor
/// (`meas_se` as [`rows_of`] reads it: std over the square root of the specimens, with the
/// config's fallbacks). The std is stored with the specimen count it was divided by, so that
/// [`rows_of`] on the result reads exactly that standard error. `map` runs parallel to the rows.
pub fn mapped_measurements(data: &MeasuredSet, cfg: &DiagnoseConfig, map: &[Option<(f64, f64)>]) -> MeasuredSet {
    let rows = rows_of(data, cfg);
    let mut m = data.clone();
    for ((r, row), mp) in m.rows.iter_mut().zip(&rows).zip(map) {
        if let Some((f, fine_se)) = *mp {
            let n = r.specimens.unwrap_or(cfg.specimens_fallback).max(1);
            let se = (row.meas_se.powi(2) + fine_se.powi(2)).sqrt() / f;
            r.mean /= f;
            r.std = Some(se * (n as f64).sqrt());
            r.specimens = Some(n);
        }
    }
    m
}

/// The diagnosis of `data` fitted on `cheap` and checked on `fine` (see the module docs). Both
/// diagnosers must be built on the same scene and materials, at two resolutions.
pub fn diagnose_via(fine: &Diagnoser, cheap: &Diagnoser, data: &MeasuredSet, cfg: &DiagnoseConfig) -> anyhow::Result<Diagnosis> {
    let t0 = std::time::Instant::now();
    let (fine0, cheap0) = (fine.simulations(), cheap.simulations());
    let (fine_secs0, cheap_secs0) = (fine.simulated_seconds(), cheap.simulated_seconds());
    let (fine_res, cheap_res) = (fine.ev.settings.resolution, cheap.ev.settings.resolution);
    crate::calibrate::fidelity::ensure_cheaper(cheap_res, fine_res)?;
    let say = |what: &str| {
        if cfg.progress {
            eprintln!("diagnose --via {}: {what} ({:.0} s)", cheap_res.name(), t0.elapsed().as_secs_f64());
        }
    };
    let all = rows_of(data, cfg);
    let held_of = |r: &Row| crate::calibrate::is_held_out(&cfg.hold_out, &r.composition, &r.comp);
    let fit: Vec<Row> = all.iter().filter(|r| !held_of(r)).cloned().collect();
    let held: Vec<Row> = all.iter().filter(|r| held_of(r)).cloned().collect();
    anyhow::ensure!(!fit.is_empty(), "{}: no measured rows to fit (all held out)", data.file);
    // the start point at both resolutions (the cheap one is the diagnosis's own start point: its
    // runs are the cache's when the diagnosis asks for them)
    let start = |d: &Diagnoser, what: &str| -> anyhow::Result<Sims> {
        let mut r = d.simulate_sets(&[(d.start.clone(), false, None)], &fit);
        r.pop()
            .expect("one set")
            .map_err(|e| anyhow::anyhow!("{what} start point ({}): {e}", d.ev.settings.resolution.name()))
    };
    let t_fine = std::time::Instant::now();
    let s_fine = start(fine, "fine")?;
    let mut fine_wall = t_fine.elapsed().as_secs_f64();
    say("start point at the fine resolution");
    let s_cheap = start(cheap, "cheap")?;
    let factors_of = |s_fine: &Sims, s_cheap: &Sims, at: &str| -> anyhow::Result<Vec<FidelityFactor>> {
        let mut factors = Vec::with_capacity(fit.len());
        for (i, r) in fit.iter().enumerate() {
            let f = s_fine[i].0 / s_cheap[i].0;
            anyhow::ensure!(
                f.is_finite() && f > 0.0,
                "{} {}: no resolution factor at the {at} (fine {}, cheap {})",
                r.composition,
                r.property.key(),
                s_fine[i].0,
                s_cheap[i].0
            );
            factors.push(FidelityFactor {
                composition: r.composition.clone(),
                property: r.property,
                fine: s_fine[i].0,
                cheap: s_cheap[i].0,
                factor: f,
            });
        }
        Ok(factors)
    };
    let rounds_asked = cfg.via_rounds.max(1);
    let mut factors = factors_of(&s_fine, &s_cheap, "start point")?;
    let mut factors_at = String::from("start point");
    let mut s_fine_map = s_fine;
    let mut history: Vec<ViaRound> = Vec::new();
    let mut round = 1;
    let (mut r, base_set, residuals, one_seed, has_ext) = loop {
        let (fine_se, _) = pooled_seed_se(&fit, &s_fine_map, &fine.ev.settings);
        // the fitted rows in file order take the factors in order; the held-out rows are left out
        // of the cheap diagnosis (the fine model predicts them below)
        let mut fitted = factors.iter().zip(&fine_se).map(|(f, se)| (f.factor, *se));
        let map: Vec<Option<(f64, f64)>> = all.iter().map(|r| if held_of(r) { None } else { fitted.next() }).collect();
        let mut mapped = mapped_measurements(data, cfg, &map);
        mapped.rows = mapped.rows.into_iter().zip(&map).filter_map(|(r, m)| m.map(|_| r)).collect();
        say(&format!("round {round}: measurements mapped to the cheap resolution at the {factors_at}"));
        let r = cheap.diagnose(&mapped, cfg)?;
        say(&format!("round {round}: cheap diagnosis done ({})", r.cause));
        let base_set = r.baseline_set.clone().ok_or_else(|| anyhow::anyhow!("the diagnosis gave no baseline fit"))?;
        let mut sets = vec![(base_set.clone(), false, None)];
        if let Some((es, vol)) = &r.extended_set {
            sets.push((es.clone(), *vol, None));
        }
        let t_fine = std::time::Instant::now();
        let res = fine.simulate_sets(&sets, &fit);
        fine_wall += t_fine.elapsed().as_secs_f64();
        let mut runs = Vec::with_capacity(res.len());
        for (i, x) in res.into_iter().enumerate() {
            let what = if i == 0 { "baseline" } else { "best-candidate" };
            runs.push(x.map_err(|e| anyhow::anyhow!("fine check of the {what} fit: {e}"))?);
        }
        let has_ext = runs.len() > 1;
        let (base_runs, ext_runs) = (&runs[0], if has_ext { &runs[1] } else { &runs[0] });
        let (seed_se, one_seed) = pooled_seed_se(&fit, base_runs, &fine.ev.settings);
        let residuals: Vec<ResidualRow> = (0..fit.len())
            .map(|i| ResidualRow::of(&fit[i], seed_se[i], base_runs[i].0, ext_runs[i].0))
            .collect();
        let chi2 = |ext: bool| residuals.iter().map(|x| if ext { x.z_extended } else { x.z_baseline }.powi(2)).sum::<f64>();
        let (baseline_chi2, extended_chi2) = (chi2(false), if has_ext { chi2(true) } else { f64::NAN });
        say(&format!("round {round}: fits checked at the fine resolution"));
        let range = factors
            .iter()
            .fold([f64::INFINITY, f64::NEG_INFINITY], |a, x| [a[0].min(x.factor), a[1].max(x.factor)]);
        history.push(ViaRound {
            round,
            factors_at: factors_at.clone(),
            factor_range: range,
            cause: r.cause.clone(),
            best_candidate: r.best_candidate.clone(),
            baseline_chi2,
            extended_chi2,
            cheap_baseline_chi2: r.baseline.direct_chi2,
            cheap_extended_chi2: r.extended.as_ref().map(|e| e.direct_chi2).unwrap_or(f64::NAN),
        });
        if round == rounds_asked {
            break (r, base_set, residuals, one_seed, has_ext);
        }
        // the next round maps at the decision's fit: the named cause's, or the base model's
        let named = has_ext && r.cause != "none";
        let (set, vol, model) = match (&r.extended_set, named) {
            (Some((es, vol)), true) => (es.clone(), *vol, r.cause.clone()),
            _ => (base_set.clone(), false, "base model".to_string()),
        };
        let at = format!("round {round} {model} fit");
        let s_cheap_fit = cheap
            .simulate_sets(&[(set, vol, None)], &fit)
            .pop()
            .expect("one set")
            .map_err(|e| anyhow::anyhow!("cheap run at the {at}: {e}"))?;
        s_fine_map = runs.swap_remove(if named { 1 } else { 0 });
        factors = factors_of(&s_fine_map, &s_cheap_fit, &at)?;
        factors_at = at;
        round += 1;
    };
    let mut notes = std::mem::take(&mut r.notes);
    notes.push(format!(
        "multi-fidelity: the fits ran on {} specimens against the measurements divided by the {} / {} factors at the {} (with the {} seed error added to their uncertainty; round {} of {}); the residuals and held-out predictions are {} runs at the fits",
        cheap_res.name(),
        fine_res.name(),
        cheap_res.name(),
        factors_at,
        fine_res.name(),
        history.len(),
        rounds_asked,
        fine_res.name()
    ));
    if one_seed {
        notes.push(format!(
            "one seed at {}: its seed spread is not part of the residual uncertainties",
            fine_res.name()
        ));
    }
    let t_fine = std::time::Instant::now();
    if !held.is_empty() {
        match &r.extended_set {
            Some((es, vol)) => {
                r.held_out = Some(fine.predict_held_out(&held, &base_set, (es, *vol), &r.best_candidate, &mut notes));
                say("held-out compositions predicted at the fine resolution");
            }
            None => notes.push(super::NO_HELD_OUT_PREDICTION.into()),
        }
    }
    fine_wall += t_fine.elapsed().as_secs_f64();
    // the report's chi-squares are the last round's
    let last = history.last().expect("at least one round").clone();
    r.notes = notes;
    r.residuals = residuals;
    r.fidelity = Some(ViaCheck {
        cheap_resolution: cheap_res.name().into(),
        fine_resolution: fine_res.name().into(),
        factors,
        factors_at,
        rounds: history,
        n: fit.len(),
        baseline_chi2: last.baseline_chi2,
        extended_model: if has_ext { r.best_candidate.clone() } else { String::new() },
        extended_chi2: last.extended_chi2,
        chi2_reduction: 1.0 - last.extended_chi2 / last.baseline_chi2,
        cheap_baseline_chi2: last.cheap_baseline_chi2,
        cheap_extended_chi2: last.cheap_extended_chi2,
        fine_simulations: fine.simulations() - fine0,
        cheap_simulations: cheap.simulations() - cheap0,
        fine_wall_seconds: fine_wall,
    });
    r.simulations = fine.simulations() - fine0 + cheap.simulations() - cheap0;
    r.simulated_seconds = fine.simulated_seconds() - fine_secs0 + cheap.simulated_seconds() - cheap_secs0;
    r.wall_seconds = t0.elapsed().as_secs_f64();
    Ok(r)
}
