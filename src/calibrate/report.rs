//! Outputs of calibrate / validate / predict: the calibrated materials file (same RON schema as
//! scenes/materials.ron), JSON, Markdown and PNG. Everything is written atomically, and only after
//! all of it has been rendered in memory (a failure writes nothing).

use super::{Calibration, Comparison, Prediction, Validation};
use crate::material::Materials;
use crate::measured::Property;
use crate::plot::{self, ScatterPoint};
use crate::report::write_atomic;
use std::path::{Path, PathBuf};

/// A materials file as RON text with a comment header.
pub fn materials_ron(m: &Materials, header: &[String]) -> anyhow::Result<String> {
    let cfg = ron::ser::PrettyConfig::new().depth_limit(3).indentor("    ".to_string());
    let body = ron::ser::to_string_pretty(m, cfg)?;
    let mut s = String::new();
    for h in header {
        s += &format!("// {h}\n");
    }
    s += &body;
    s += "\n";
    // it must load back as a material table
    let back: Materials = ron::from_str(&s).map_err(|e| anyhow::anyhow!("calibrated materials do not parse back: {e}"))?;
    back.table().map_err(|(f, e)| anyhow::anyhow!("calibrated materials invalid: {f}: {e}"))?;
    Ok(s)
}

/// Paths of the files beside a materials file `X.ron`: `X.report.json`, `X.report.md`,
/// `X-strength.png`, `X-modulus.png`.
pub fn sidecar(materials: &Path, suffix: &str) -> PathBuf {
    let stem = materials
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| "materials".into());
    materials.with_file_name(format!("{stem}{suffix}"))
}

fn f(v: f64, d: usize) -> String {
    if v.is_finite() {
        format!("{v:.d$}")
    } else {
        "-".into()
    }
}

fn sci(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4e}")
    } else {
        "-".into()
    }
}

fn comparison_table(rows: &[Comparison], with_start: bool) -> String {
    let mut s = String::new();
    s += "| composition | property | measured | std | simulated | seed spread (sd) | error % | z | within 10% | within 1 std |";
    if with_start {
        s += " at start |";
    }
    s += " reference sim. | reference error % |\n|---|---|---|---|---|---|---|---|---|---|";
    if with_start {
        s += "---|";
    }
    s += "---|---|\n";
    for r in rows {
        let d = if r.property == Property::E { 2 } else { 0 };
        s += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            r.composition,
            r.property.key(),
            f(r.measured, d),
            r.measured_std.map(|v| f(v, d)).unwrap_or_else(|| "n/a".into()),
            f(r.simulated, d),
            f(r.seed_std, d),
            f(r.error_pct, 1),
            f(r.z, 2),
            if r.within_10pct { "yes" } else { "no" },
            match r.within_1std {
                Some(true) => "yes",
                Some(false) => "no",
                None => "n/a",
            }
        );
        if with_start {
            s += &format!(" {} |", r.start_simulated.map(|v| f(v, d)).unwrap_or_else(|| "-".into()));
        }
        s += &format!(
            " {} | {} |\n",
            r.reference_simulated.map(|v| f(v, d)).unwrap_or_else(|| "-".into()),
            r.reference_error_pct.map(|v| f(v, 1)).unwrap_or_else(|| "-".into())
        );
    }
    s
}

fn scatter_pngs(rows: &[Comparison], base: &Path, title: &str) -> anyhow::Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for (suffix, props, unit) in [
        ("-strength.png", vec![Property::Trs, Property::Ucs], "MPa"),
        ("-modulus.png", vec![Property::E], "GPa"),
    ] {
        let pts: Vec<ScatterPoint> = rows
            .iter()
            .filter(|r| props.contains(&r.property))
            .map(|r| ScatterPoint {
                label: format!("{} {}", r.composition, r.property.title()),
                measured: r.measured,
                measured_err: r.measured_std.unwrap_or(0.0),
                simulated: r.simulated,
                simulated_err: if r.seed_std.is_finite() { r.seed_std } else { 0.0 },
            })
            .collect();
        if pts.is_empty() {
            continue;
        }
        let what = if unit == "MPa" { "strength (TRS, UCS)" } else { "modulus E" };
        let p = sidecar(base, suffix);
        plot::scatter_errorbars_png(
            &p,
            &format!("{title}: {what}, simulated vs measured (bars: measured std, seed spread)"),
            &format!("measured ({unit})"),
            &format!("simulated ({unit})"),
            &pts,
        )?;
        out.push(p);
    }
    Ok(out)
}

fn summary_lines(rows: &[Comparison]) -> Vec<String> {
    let n = rows.len();
    let w10 = rows.iter().filter(|r| r.within_10pct).count();
    let with_std: Vec<&Comparison> = rows.iter().filter(|r| r.within_1std.is_some()).collect();
    let w1 = with_std.iter().filter(|r| r.within_1std == Some(true)).count();
    let missing = rows.iter().filter(|r| !r.simulated.is_finite()).count();
    let maxe = rows
        .iter()
        .filter(|r| r.error_pct.is_finite())
        .map(|r| r.error_pct.abs())
        .fold(f64::NAN, f64::max);
    let largest = if maxe.is_finite() {
        format!("largest |error| {maxe:.1}%")
    } else {
        "no simulated value".to_string()
    };
    let missing = if missing > 0 && missing < n {
        format!(" ({missing} of {n} without a simulated value: their runs failed, see the notes)")
    } else {
        String::new()
    };
    vec![format!(
        "{w10} of {n} within 10% ({largest}){missing}; {w1} of {} with a published std within one std",
        with_std.len()
    )]
}

/// Markdown of a calibration.
pub fn calibration_markdown(c: &Calibration, materials_path: &Path) -> String {
    let mut s = format!("# Calibration ({:?}, {:?})\n\n", c.strategy, c.optimizer);
    s += &format!(
        "- measured data: `{}`; held out (never fitted): {}\n",
        c.measured_file,
        if c.hold_out.is_empty() { "none".into() } else { c.hold_out.join(", ") }
    );
    s += &format!("- fitted on: {}\n", c.fit_compositions.join(", "));
    s += &format!(
        "- resolution {}, {} (common random numbers), on {}\n",
        c.settings.resolution.name(),
        c.settings.seeds_text(),
        c.settings.runs_on()
    );
    s += &format!(
        "- base scene `{}`; scene overrides: {}\n",
        c.scene,
        if c.scene_sets.is_empty() { "none".into() } else { c.scene_sets.join(" ") }
    );
    if !c.fitted_sets.is_empty() {
        s += &format!("- fitted scene values (applied after the overrides): {}\n", c.fitted_sets.join(" "));
    }
    s += &format!(
        "- {} simulations, {:.0} s of simulation (sum over jobs), {:.0} s wall\n",
        c.simulations, c.simulated_seconds, c.wall_seconds
    );
    s += &format!("- calibrated materials: `{}`\n", materials_path.display());
    for l in summary_lines(&c.targets) {
        s += &format!("- {l}\n");
    }
    s += &format!(
        "\nProperties: trs_mpa from three-point bending TRS; ucs_mpa from compression UCS; e_gpa from {}.\n\n## Targets\n\n",
        c.settings.e_source()
    );
    s += &comparison_table(&c.targets, true);
    s += "\n## Parameters\n\n| parameter | before | after | after/before | status |\n|---|---|---|---|---|\n";
    for p in &c.parameters {
        s += &format!(
            "| {} | {} | {} | {} | {} |\n",
            p.parameter,
            sci(p.before),
            sci(p.after),
            f(p.ratio, 3),
            p.status
        );
    }
    if let Some(fl) = &c.fidelity {
        s += &fidelity_markdown(fl);
    }
    s += "\n## Steps\n\n";
    for st in &c.steps {
        s += &format!("### {}: {}\n\n", st.name, st.description);
        s += &format!(
            "- compositions: {}; targets: {}\n",
            if st.compositions.is_empty() {
                "none".into()
            } else {
                st.compositions.join(", ")
            },
            st.targets
        );
        s += &format!("- free: {}\n", if st.free.is_empty() { "none".into() } else { st.free.join(", ") });
        if !st.bounds.is_empty() {
            let b: Vec<String> = st
                .bounds
                .iter()
                .map(|b| {
                    let at = if b.at.is_empty() {
                        String::new()
                    } else {
                        format!(" (ended at the {} bound)", b.at)
                    };
                    format!("{} in [{}, {}]{at}", b.parameter, fmt_bound(b.lower), fmt_bound(b.upper))
                })
                .collect();
            s += &format!("- bounds: {}\n", b.join("; "));
        }
        for h in &st.held {
            s += &format!("- held: {}: {}\n", h.parameter, h.reason);
        }
        if !st.differences.is_empty() {
            let d: Vec<String> = st.free.iter().zip(&st.differences).map(|(p, d)| format!("{p} {d}")).collect();
            s += &format!("- Jacobian differences: {}\n", d.join("; "));
        }
        if st.fitted {
            s += &format!(
                "- {} iterations, {} parameter points, {} simulations, {:.0} s; objective (sum of z^2) {} -> {}; stop: {}\n",
                st.iterations,
                st.evaluations,
                st.simulations,
                st.wall_seconds,
                f(st.objective_start, 3),
                f(st.objective_end, 3),
                st.stop_reason
            );
        }
        if !st.note.is_empty() {
            s += &format!("- note: {}\n", st.note);
        }
        s += "\n";
    }
    if !c.notes.is_empty() {
        s += "## Notes\n\n";
        for n in &c.notes {
            s += &format!("- {n}\n");
        }
    }
    s
}

/// The multi-fidelity rounds: objectives and the measured resolution ratios.
fn fidelity_markdown(fl: &super::fidelity::FidelityLog) -> String {
    let mut s = format!(
        "\n## Multi-fidelity\n\nFitted on {} specimens, checked at {}: {} {} and {} {} simulations. Result: round {}. {}\n\n",
        fl.cheap_resolution,
        fl.fine_resolution,
        fl.cheap_simulations,
        fl.cheap_resolution,
        fl.fine_simulations,
        fl.fine_resolution,
        fl.chosen_round,
        if fl.carried_jacobians {
            "The corrected fits started from the previous fit's Jacobians, rescaled by the ratios (`--via-jacobian carry`)."
        } else {
            "The corrected fits took finite differences at their start (`--via-jacobian fresh`)."
        }
    );
    if fl.start_checked {
        s += &format!(
            "Round 0 is the start table, checked at both resolutions without a {} fit (`--via-start check`); its {} objective is the start table's own.\n\n",
            fl.cheap_resolution, fl.cheap_resolution
        );
    }
    s += &format!(
        "| round | {} fit objective | {} objective | simulations | wall (s) |\n|---|---:|---:|---:|---:|\n",
        fl.cheap_resolution, fl.fine_resolution
    );
    for r in &fl.rounds {
        s += &format!(
            "| {} | {} | {} | {} | {:.0} |\n",
            r.round,
            f(r.cheap_objective, 3),
            f(r.fine_objective, 3),
            r.simulations,
            r.wall_seconds
        );
    }
    s += &format!(
        "\nRatios {} / {} at each round's point (the next fit's correction):\n\n| round | composition | property | {} | {} | ratio |\n|---|---|---|---:|---:|---:|\n",
        fl.fine_resolution, fl.cheap_resolution, fl.fine_resolution, fl.cheap_resolution
    );
    for r in &fl.rounds {
        for x in &r.factors {
            s += &format!(
                "| {} | {} | {} | {} | {} | {} |\n",
                r.round,
                x.composition,
                x.property.key(),
                f(x.fine, 2),
                f(x.cheap, 2),
                f(x.factor, 4)
            );
        }
    }
    s
}

/// Writes the calibrated materials file and its report; returns the paths written.
pub fn write_calibration(c: &Calibration, materials_path: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let header = vec![
        format!("Calibrated by `gpu-dem calibrate` ({:?}) on {}", c.strategy, c.measured_file),
        format!("fitted on: {}; held out: {}", c.fit_compositions.join(", "), c.hold_out.join(", ")),
        format!(
            "resolution {}, {}; report: {}",
            c.settings.resolution.name(),
            c.settings.seeds_text(),
            sidecar(materials_path, ".report.md").display()
        ),
    ];
    let ron_text = materials_ron(&c.result.materials, &header)?;
    let json = serde_json::to_string_pretty(c)? + "\n";
    let md = calibration_markdown(c, materials_path);
    // every file is written atomically (plot writes through report::write_atomic)
    let mut written = scatter_pngs(&c.targets, materials_path, "Calibration")?;
    let jp = sidecar(materials_path, ".report.json");
    let mp = sidecar(materials_path, ".report.md");
    write_atomic(&jp, json.as_bytes())?;
    write_atomic(&mp, md.as_bytes())?;
    write_atomic(materials_path, ron_text.as_bytes())?;
    written.extend([jp, mp, materials_path.to_path_buf()]);
    Ok(written)
}

/// Markdown of a validation.
pub fn validation_markdown(v: &Validation) -> String {
    let mut s = "# Validation\n\n".to_string();
    s += &format!("- materials `{}`; measured data `{}`\n", v.materials_file, v.measured_file);
    s += &format!(
        "- excluded ({}): {}\n",
        v.excluded_because,
        if v.excluded.is_empty() { "none".into() } else { v.excluded.join(", ") }
    );
    s += &format!(
        "- resolution {}, {}; {} simulations, {:.0} s wall\n",
        v.settings.resolution.name(),
        v.settings.seeds_text(),
        v.simulations,
        v.wall_seconds
    );
    for l in summary_lines(&v.rows) {
        s += &format!("- {l}\n");
    }
    s += "\n";
    s += &comparison_table(&v.rows, false);
    for n in &v.notes {
        s += &format!("\n- note: {n}");
    }
    s += "\n";
    s
}

/// A validation's `--out` less a `.md` or `.json` extension: the stem its files are named after.
fn validation_stem(out: &Path) -> PathBuf {
    match out.extension().and_then(|e| e.to_str()) {
        Some("md" | "json") => out.with_extension(""),
        _ => out.to_path_buf(),
    }
}

/// The JSON file [`write_validation`] writes for `out`.
pub fn validation_json_path(out: &Path) -> PathBuf {
    let stem = validation_stem(out);
    let name = stem.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "validation".into());
    stem.with_file_name(format!("{name}.json"))
}

/// Writes `<out>.json`, `<out>.md` and the PNGs (`<out>.validation-strength.png`, ...) of a validation
/// (out: a path without extension; a `.md` or `.json` one given by the user is dropped, so
/// `--out X.md` writes `X.md`, `X.json` and `X.validation-strength.png`).
pub fn write_validation(v: &Validation, out: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let json = serde_json::to_string_pretty(v)? + "\n";
    let md = validation_markdown(v);
    // appended, not replaced: `--out paper.validation.md` gives paper.validation.json
    let jp = validation_json_path(out);
    let out = validation_stem(out);
    let out = out.as_path();
    // `<out>.validation-strength.png`: not the calibration's `<out>-strength.png` beside it
    let stem = out.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_else(|| "validation".into());
    let mut written = scatter_pngs(&v.rows, &out.with_file_name(format!("{stem}.validation.ron")), "Validation")?;
    let mp = out.with_file_name(format!("{stem}.md"));
    write_atomic(&jp, json.as_bytes())?;
    write_atomic(&mp, md.as_bytes())?;
    written.extend([jp, mp]);
    Ok(written)
}

/// Text lines of a prediction.
pub fn prediction_text(p: &Prediction) -> String {
    let mut s = format!(
        "{} (CoX {} / WC {} / Ni {} wt%), {} resolution, {}, on {}:\n",
        p.composition,
        p.cox_wt,
        p.wc_wt,
        p.ni_wt,
        p.settings.resolution.name(),
        p.settings.seeds_text(),
        p.settings.runs_on()
    );
    for v in &p.properties {
        let d = if v.property == Property::E { 2 } else { 0 };
        s += &format!(
            "  {:<4} {} {} +- {} (seed sd; standard error {})\n",
            v.property.title(),
            f(v.mean, d),
            v.unit,
            f(v.seed_std, d),
            f(v.std_error, d)
        );
    }
    if let Some(e) = &p.error {
        s += &format!("  error: {e}\n");
    }
    s
}

fn fmt_bound(v: f64) -> String {
    if v.is_infinite() {
        if v > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        }
    } else if v != 0.0 && (v.abs() >= 1e4 || v.abs() < 1e-2) {
        format!("{v:.3e}")
    } else {
        format!("{v}")
    }
}
