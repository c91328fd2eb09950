//! Outputs of a diagnosis: report.json, report.md and residuals PNGs in an output folder.

use super::Diagnosis;
use crate::measured::Property;
use crate::plot::{residuals_png, ResidualSeries};
use std::fmt::Write;
use std::path::{Path, PathBuf};

fn f(v: f64) -> String {
    if v.is_finite() {
        crate::plot::fmt_sig(v)
    } else {
        "-".into()
    }
}

/// The report in words.
pub fn markdown(d: &Diagnosis) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# Discrepancy diagnosis of {}\n", d.measured_file);
    if d.cause == "none" {
        let _ = writeln!(
            s,
            "**Cause: none.** No candidate improves on the base model by more than noise could produce (best: `{}`, delta AICc {}, held-out gain {:.0}%; thresholds {} and {:.0}%). Akaike weight of the base model: {:.2}.\n",
            d.best_candidate,
            f(d.candidates.iter().find(|c| c.name == d.best_candidate).map(|c| c.delta_aicc).unwrap_or(f64::NAN)),
            100.0 * d.best_gain,
            f(d.thresholds.delta_aicc),
            100.0 * d.thresholds.gain,
            d.confidence
        );
    } else {
        let ps: Vec<String> = d
            .parameters
            .iter()
            .map(|p| format!("{} = {} +- {} {}", p.name, f(p.value), f(p.sd), p.unit))
            .collect();
        let row = d.candidates.iter().find(|c| c.name == d.cause);
        let _ = writeln!(
            s,
            "**Cause: {}** ({}). Held-out error falls by {:.0}% against the base model on the same local model (RMS z {} -> {}; the baseline's own {}), AICc by {}; Akaike weight {:.2}.{}\n",
            d.cause,
            if ps.is_empty() { "switch".to_string() } else { ps.join(", ") },
            100.0 * d.gain,
            f(row.map(|c| c.reference_heldout_rms_z).unwrap_or(f64::NAN)),
            f(d.extended.as_ref().map(|e| e.heldout_rms_z).unwrap_or(f64::NAN)),
            f(d.baseline.heldout_rms_z),
            f(row.map(|c| c.delta_aicc).unwrap_or(f64::NAN)),
            d.confidence,
            if d.indistinguishable.is_empty() {
                String::new()
            } else {
                format!(" Not told apart from: {}.", d.indistinguishable.join(", "))
            }
        );
    }
    let b = &d.baseline;
    let _ = writeln!(
        s,
        "Base model: chi-square {} on {} degrees of freedom (p = {}): {}.\n",
        f(b.chi2),
        b.dof,
        f(b.p_value),
        noise_verdict(b.p_value)
    );
    let _ = writeln!(s, "Method: {}.\n", d.method);
    if let Some(v) = &d.fidelity {
        let _ = writeln!(
            s,
            "## Multi-fidelity\n\nThe fits and the selection of this report ran on {cheap} specimens against the measurements divided by the {fine} / {cheap} factors at the {}; the chi-squares, AICc, leave-one-out errors and content slopes are the {cheap} model's against those mapped values. The residual table and the held-out predictions are {fine} runs at the fits against the measurements themselves: chi-square {} for the base model and {} for `{}` on {} rows ({} on the mapped values: {} and {}). {} {fine} and {} {cheap} simulations ({} s wall of {fine} runs).\n\n| composition | property | {fine} | {cheap} | factor |\n|---|---|---|---|---|",
            v.factors_at,
            f(v.baseline_chi2),
            f(v.extended_chi2),
            if v.extended_model.is_empty() { "no candidate" } else { &v.extended_model },
            v.n,
            v.cheap_resolution,
            f(v.cheap_baseline_chi2),
            f(v.cheap_extended_chi2),
            v.fine_simulations,
            v.cheap_simulations,
            f(v.fine_wall_seconds),
            cheap = v.cheap_resolution,
            fine = v.fine_resolution,
        );
        for x in &v.factors {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.4} |",
                x.composition,
                x.property.key(),
                f(x.fine),
                f(x.cheap),
                x.factor
            );
        }
        let _ = writeln!(s);
        if v.rounds.len() > 1 {
            let _ = writeln!(
                s,
                "Rounds (each after the first maps with the factors at the previous round's decision):\n\n| round | factors at | factors | cause | best candidate | {fine} chi2 base | {fine} chi2 best | {cheap} chi2 base | {cheap} chi2 best |\n|---|---|---|---|---|---|---|---|---|",
                fine = v.fine_resolution,
                cheap = v.cheap_resolution
            );
            for x in &v.rounds {
                let _ = writeln!(
                    s,
                    "| {} | {} | {:.3}-{:.3} | {} | {} | {} | {} | {} | {} |",
                    x.round,
                    x.factors_at,
                    x.factor_range[0],
                    x.factor_range[1],
                    x.cause,
                    x.best_candidate,
                    f(x.baseline_chi2),
                    f(x.extended_chi2),
                    f(x.cheap_baseline_chi2),
                    f(x.cheap_extended_chi2)
                );
            }
            let _ = writeln!(s);
        }
    }
    let _ = writeln!(
        s,
        "## Candidates\n\nEach candidate's delta AICc and held-out gain are against its reference: the base model on the candidate's own local model (the candidate at its null values), which differs from the baseline's own once the candidate is re-linearised.\n\n| candidate | parameters | chi2 | AICc | reference AICc | delta AICc | held-out RMS z | reference held-out | gain | weight | passes |\n|---|---|---|---|---|---|---|---|---|---|---|"
    );
    let _ = writeln!(s, "| baseline | | {} | {} | | | {} | | | | |", f(b.chi2), f(b.aicc), f(b.heldout_rms_z));
    for c in &d.candidates {
        let ps: Vec<String> = c
            .parameters
            .iter()
            .map(|p| format!("{}={}+-{}", p.name.rsplit('.').next().unwrap_or(""), f(p.value), f(p.sd)))
            .collect();
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {:.0}% | {:.2} | {} |",
            c.name,
            ps.join(" "),
            f(c.fit.chi2),
            f(c.fit.aicc),
            f(c.reference_aicc),
            f(c.delta_aicc),
            f(c.fit.heldout_rms_z),
            f(c.reference_heldout_rms_z),
            100.0 * c.gain,
            c.akaike_weight,
            if c.passes { "yes" } else { "no" }
        );
    }
    let t = &d.thresholds;
    let _ = writeln!(
        s,
        "\nThresholds: delta AICc > {} (null 95%: {}), gain > {:.0}% (null 95%: {:.0}%); null false-positive rate {} over {} replicates (in sample). The screen on the start surrogate: delta AICc > {}, gain > {:.0}%.\n",
        f(t.delta_aicc),
        f(t.null_q95_delta_aicc),
        100.0 * t.gain,
        100.0 * t.null_q95_gain,
        f(t.null_false_positive_rate),
        t.bootstrap,
        f(t.screen_delta_aicc),
        100.0 * t.screen_gain
    );
    if let Some(c) = &d.surrogate_check {
        let _ = writeln!(
            s,
            "Surrogate check ({}): surrogate chi2 {}, direct {} before and {} after {} refinement(s); largest |direct - surrogate| {} sigma.\n",
            c.model,
            f(c.surrogate_chi2),
            f(c.direct_chi2_before_refinement),
            f(c.direct_chi2),
            c.refinements,
            f(c.max_abs_dz)
        );
    }
    let _ = writeln!(s, "## Residuals (simulated - measured)\n\n| composition | property | measured | +- SE | seed SE | baseline | z | extended | z |\n|---|---|---|---|---|---|---|---|---|");
    for r in &d.residuals {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {:.2} | {} | {:.2} |",
            r.composition,
            r.property.key(),
            f(r.measured),
            f(r.meas_se),
            f(r.seed_se),
            f(r.baseline),
            r.z_baseline,
            f(r.extended),
            r.z_extended
        );
    }
    if let Some(h) = &d.held_out {
        let _ = writeln!(
            s,
            "\n## Held-out compositions (never fitted)\n\n{}, predicted by the fitted base model and by the extended model (`{}`, the best candidate{}): RMS error {:.1}% -> {:.1}%, RMS z {} -> {} (gain {:.0}%); {} simulations.\n\n| composition | property | measured | +- SE | base model (+- seed sd) | error | z | extended (+- seed sd) | error | z |\n|---|---|---|---|---|---|---|---|---|---|",
            h.compositions.join(", "),
            h.candidate,
            if h.candidate == d.cause { ", named" } else { ", not named" },
            h.baseline_rms_error_pct,
            h.extended_rms_error_pct,
            f(h.baseline_rms_z),
            f(h.extended_rms_z),
            100.0 * h.gain,
            h.simulations
        );
        for r in &h.rows {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} +- {} | {:+.1}% | {:.2} | {} +- {} | {:+.1}% | {:.2} |",
                r.composition,
                r.property.key(),
                f(r.measured),
                f(r.meas_se),
                f(r.baseline),
                f(r.baseline_sd),
                r.baseline_error_pct,
                r.z_baseline,
                f(r.extended),
                f(r.extended_sd),
                r.extended_error_pct,
                r.z_extended
            );
        }
    }
    if !d.content_dependence.is_empty() {
        let _ = writeln!(
            s,
            "\n## Dependence on additive content (baseline residual, % per wt%)\n\n| property | additive | slope | SE | z |\n|---|---|---|---|---|"
        );
        for c in &d.content_dependence {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {:.1} |",
                c.property.key(),
                c.additive,
                f(c.slope_pct_per_wt),
                f(c.se),
                c.z
            );
        }
    }
    let _ = writeln!(s, "\n## Library\n");
    for c in &d.candidates {
        let _ = writeln!(s, "- **{}**: {}. Signature: {}.", c.name, c.basis, c.signature);
    }
    let _ = writeln!(
        s,
        "\nCost: {} simulations ({} s of simulation), {} s wall.",
        d.simulations,
        f(d.simulated_seconds),
        f(d.wall_seconds)
    );
    if let Some((ps, volume)) = &d.extended_set {
        let sets = model_sets(ps, *volume);
        let _ = writeln!(
            s,
            "\nFitted models (in the output folder): `baseline.materials.ron`; `extended.materials.ron` ({}) with {}, also listed in `extended.sets`. For example `gpu-dem validate --materials extended.materials.ron --measured FILE {}`.",
            d.best_candidate,
            if sets.is_empty() { "no scene overrides".to_string() } else { format!("`--set {}`", sets.join(" --set ")) },
            sets.iter().map(|x| format!("--set {x}")).collect::<Vec<_>>().join(" ")
        );
    }
    for n in &d.notes {
        let _ = writeln!(s, "\nNote: {n}");
    }
    s
}

/// Writes report.json, report.md and residuals.png (relative residual in % against additive
/// content, before = base model, after = the cause or the best candidate) into `dir`.
/// The `--set` lines of a fitted model (scene overrides, and the volume count convention).
pub fn model_sets(ps: &crate::calibrate::params::ParamSet, volume: bool) -> Vec<String> {
    let mut v: Vec<String> = ps.overrides.iter().map(|(p, x)| format!("{p}={x}")).collect();
    if volume {
        v.push("count_convention=Volume".into());
    }
    v
}

/// Writes report.json, report.md, residuals.png and the fitted models: baseline.materials.ron,
/// extended.materials.ron and extended.sets (one `--set` value per line), so that `validate`,
/// `predict` and every lab command can run them. Everything is rendered before the first file is
/// written, and each file is written atomically.
pub fn write_report(d: &Diagnosis, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let mut files: Vec<(PathBuf, Vec<u8>)> = vec![
        (dir.join("report.json"), serde_json::to_string_pretty(d)?.into_bytes()),
        (dir.join("report.md"), markdown(d).into_bytes()),
    ];
    let head = |what: &str| vec![format!("{what} fitted by `gpu-dem diagnose` on {}", d.measured_file)];
    if let Some(ps) = &d.baseline_set {
        files.push((
            dir.join("baseline.materials.ron"),
            crate::calibrate::report::materials_ron(&ps.materials, &head("base model"))?.into_bytes(),
        ));
    }
    if let Some((ps, volume)) = &d.extended_set {
        let mut h = head(&format!("base model + {}", d.best_candidate));
        h.push(format!("use with: --set {}", model_sets(ps, *volume).join(" --set ")));
        files.push((
            dir.join("extended.materials.ron"),
            crate::calibrate::report::materials_ron(&ps.materials, &h)?.into_bytes(),
        ));
        let mut sets = model_sets(ps, *volume).join("\n");
        sets.push('\n');
        files.push((dir.join("extended.sets"), sets.into_bytes()));
    }
    for (p, b) in &files {
        crate::report::write_atomic(p, b)?;
    }
    let (json, md) = (files[0].0.clone(), files[1].0.clone());
    let extra: Vec<PathBuf> = files[2..].iter().map(|f| f.0.clone()).collect();
    let png = dir.join("residuals.png");
    let mut series = Vec::new();
    for p in Property::ALL {
        let mut rs: Vec<_> = d.residuals.iter().filter(|r| r.property == p).collect();
        if rs.is_empty() {
            continue;
        }
        rs.sort_by(|a, b| (a.wc_wt + a.ni_wt).total_cmp(&(b.wc_wt + b.ni_wt)));
        let pct = |v: f64, m: f64| 100.0 * (v - m) / m;
        series.push(ResidualSeries {
            property: p.title().into(),
            before: rs.iter().map(|r| (r.wc_wt + r.ni_wt, pct(r.baseline, r.measured))).collect(),
            after: rs.iter().map(|r| (r.wc_wt + r.ni_wt, pct(r.extended, r.measured))).collect(),
        });
    }
    let after = if d.cause == "none" { d.best_candidate.clone() } else { d.cause.clone() };
    residuals_png(
        &png,
        &format!("residuals: base model (before) and {after} (after)"),
        "additive content, wt% (WC + Ni)",
        "simulated - measured, %",
        &series,
    )?;
    let mut out = vec![json, md, png];
    out.extend(extra);
    Ok(out)
}

/// Whether the residuals exceed the noise, in words, from the chi-square p-value: no verdict
/// where there is no p-value (no degrees of freedom left, as with as many parameters as rows).
pub fn noise_verdict(p_value: f64) -> &'static str {
    if p_value.is_nan() {
        "no test of the residuals against the noise (no degrees of freedom left)"
    } else if p_value < 0.05 {
        "the residuals exceed the noise"
    } else {
        "the residuals do not exceed the noise"
    }
}
