//! The `diagnose` and `synth` commands (clap argument structs and runners, wired into
//! `src/cli.rs` as subcommands).

use super::{parse_hidden, parse_label, report, synth, DiagnoseConfig, Diagnoser};
use crate::calibrate::cli::EvalArgs;
use crate::measured;
use crate::scene::{load_scene, Resolution};
use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

/// `gpu-dem diagnose`.
#[derive(Args, Debug, Clone)]
pub struct DiagnoseArgs {
    /// Measured values (CSV: composition,cox_wt,wc_wt,ni_wt,property,mean,std,specimens,source).
    #[arg(long)]
    pub measured: PathBuf,
    /// Start material table (default: the base scene's, i.e. the paper's Tables 5 and 6).
    #[arg(long)]
    pub materials: Option<PathBuf>,
    /// Output folder (report.json, report.md, residuals.png). Default: a new folder
    /// runs/diagnose-NNN.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Compositions never fitted (names of the file or labels like CoX90-WC5-Ni5), comma-separated,
    /// or `none`; the fitted base and extended models predict them at the end. Default: the
    /// paper's Table 8 (CoX90-WC5-Ni5, CoX80-WC10-Ni10).
    #[arg(long)]
    pub hold_out: Option<String>,
    /// Only these candidates (comma-separated; default: the whole library).
    #[arg(long, value_delimiter = ',')]
    pub candidates: Vec<String>,
    /// Minimum delta AICc to name a cause.
    #[arg(long, allow_negative_numbers = true, default_value_t = 4.0)]
    pub min_delta_aicc: f64,
    /// Minimum relative reduction of the held-out error to name a cause.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.15)]
    pub min_gain: f64,
    /// Bootstrap replicates of the null (thresholds).
    #[arg(long, default_value_t = 400)]
    pub bootstrap: usize,
    /// Chord refinements with direct runs at the fitted points.
    #[arg(long, default_value_t = 1)]
    pub refine: usize,
    /// Rounds of re-linearisation of the baseline and of the candidates passing the AICc screen
    /// before the decision (direct runs at their fits; docs/DIAGNOSIS.md). 0: the start surrogate
    /// decides.
    #[arg(long, default_value_t = 2)]
    pub relinearise: usize,
    /// Rounds after the first re-linearise only the candidates within this AICc of the best one
    /// (and those nested with them); `inf`: every candidate every round.
    #[arg(long, allow_negative_numbers = true, default_value_t = 100.0)]
    pub relinearise_keep_aicc: f64,
    /// Uncertainties with the seed covariance across rows: rows simulated on the same specimens
    /// (the shared seeds' packings serve every composition; UCS and E come from the same blocks)
    /// get correlated seed errors, estimated from the seed values at the start point, and the
    /// fits, AICc, held-out error and bootstrap null use it (generalised least squares). Off: the
    /// rows are independent.
    #[arg(long)]
    pub seed_covariance: bool,
    /// Forward-difference step of the base parameters (log units).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.15)]
    pub fd_step: f64,
    /// Specimens per row where the file gives none (standard error = std / sqrt(specimens)).
    #[arg(long, default_value_t = 10)]
    pub specimens_fallback: u32,
    /// Multi-fidelity: fit on this cheaper resolution's specimens (coarse < quick < full) against
    /// the measurements mapped by the --resolution / cheap factors of the start point, then check
    /// the fits at --resolution, whose runs give the reported residuals and held-out predictions
    /// (docs/DIAGNOSIS.md).
    #[arg(long, value_enum)]
    pub via: Option<Resolution>,
    /// With --via: rounds of mapping; each round after the first maps the measurements with the
    /// factors at the previous round's decision (the named cause's fit, or the base model's) and
    /// runs the cheap diagnosis and the fine check again.
    #[arg(long, default_value_t = 1, requires = "via", value_parser = clap::value_parser!(u64).range(1..=5))]
    pub via_rounds: u64,
    #[command(flatten)]
    pub eval: EvalArgs,
}

/// `gpu-dem synth`.
#[derive(Args, Debug, Clone)]
pub struct SynthArgs {
    /// Hidden effect: NAME=VALUE[,NAME=VALUE], NAME a candidate (weak-interface=0.7 is the WC
    /// factor; volume-fraction=1 switches the count convention) or a numeric scene path.
    #[arg(long, default_value = "")]
    pub hide: String,
    /// Compositions (labels, comma-separated). Default: CoX100,CoX95-WC5,CoX90-WC10.
    #[arg(long, value_delimiter = ',')]
    pub compositions: Vec<String>,
    /// Measurement noise per specimen, % of the mean. The file's std is this noise together
    /// with the packing scatter of the simulated specimens (with several seeds), the scatter a
    /// laboratory reports. At most 100.
    #[arg(long, allow_negative_numbers = true, default_value_t = 5.0)]
    pub noise_pct: f64,
    /// Specimens per row (the mean carries measurement noise of noise / sqrt(specimens)).
    #[arg(long, default_value_t = 10)]
    pub specimens: u32,
    /// Seed of the measurement noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Materials of the truth (default: the base scene's).
    #[arg(long)]
    pub materials: Option<PathBuf>,
    /// Output CSV.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub eval: EvalArgs,
}

/// A diagnoser from the evaluation flags.
pub fn diagnoser(e: &EvalArgs, materials: Option<&std::path::Path>) -> Result<Diagnoser> {
    let scene = e.scene.clone().unwrap_or_else(|| "coX100.ron".into());
    let ls = load_scene(&scene, &e.sets, materials).map_err(|x| anyhow::anyhow!("{x}"))?;
    let settings = crate::calibrate::cli::eval_settings(e, None, &[], &[], false)?;
    let reference = ls.materials.clone();
    Diagnoser::new(ls, reference, settings)
}

/// Checks the hidden effect's scene values on the base scene (`scene`) of every composition
/// before any simulation: an error names the `--hide` value and the field.
fn check_hidden(scene: &crate::scene::Scene, hidden: &super::Hidden, comps: &[crate::material::Composition]) -> Result<()> {
    for (path, v) in &hidden.overrides {
        let set = format!("{path}={v}");
        let mut base = scene.clone();
        for c in comps {
            base.composition = *c;
            let s = crate::scene::apply_overrides(&base, std::slice::from_ref(&set)).map_err(|x| anyhow::anyhow!("--hide {path}={v}: {}", x.message))?;
            if let Err((f, m)) = s.validate() {
                anyhow::bail!("--hide {path}={v}: field `{f}` ({}): {m}", c.label());
            }
        }
    }
    Ok(())
}

/// Runs `gpu-dem diagnose`.
pub fn run_diagnose(a: &DiagnoseArgs) -> Result<()> {
    anyhow::ensure!(
        a.relinearise_keep_aicc >= 0.0,
        "--relinearise-keep-aicc must be >= 0 (inf: every candidate every round), got {}",
        a.relinearise_keep_aicc
    );
    anyhow::ensure!(
        a.min_delta_aicc.is_finite() && a.min_delta_aicc >= 0.0,
        "--min-delta-aicc must be a finite number >= 0, not {}",
        a.min_delta_aicc
    );
    anyhow::ensure!(
        a.min_gain.is_finite() && a.min_gain >= 0.0 && a.min_gain < 1.0,
        "--min-gain must be a relative reduction in [0, 1), not {}",
        a.min_gain
    );
    let data = measured::load_measured(&a.measured).map_err(|e| anyhow::anyhow!("{e}"))?;
    crate::calibrate::cli::check_fd_step(a.fd_step)?;
    anyhow::ensure!(a.specimens_fallback >= 1, "--specimens-fallback must be at least 1");
    let hold_out: Vec<String> = match a.hold_out.as_deref() {
        // an explicit list must match the file (the default Table 8 need not)
        Some(list) => crate::calibrate::cli::explicit_hold_out(list, &data)?,
        None => crate::calibrate::PAPER_HOLD_OUT.iter().map(|s| s.to_string()).collect(),
    };
    let out = a.out.clone().unwrap_or_else(|| crate::report::new_run_dir("diagnose"));
    crate::report::check_out_path(&out, crate::report::OutKind::Folder).map_err(anyhow::Error::msg)?;
    let d = diagnoser(&a.eval, a.materials.as_deref())?;
    let cfg = DiagnoseConfig {
        fd_step: a.fd_step,
        specimens_fallback: a.specimens_fallback,
        min_delta_aicc: a.min_delta_aicc,
        min_gain: a.min_gain,
        bootstrap: a.bootstrap,
        refine: a.refine,
        relinearise: a.relinearise,
        relinearise_keep_aicc: a.relinearise_keep_aicc,
        only: a.candidates.clone(),
        hold_out,
        seed_covariance: a.seed_covariance,
        via_rounds: a.via_rounds as usize,
        progress: !a.eval.quiet,
        ..Default::default()
    };
    let r = match a.via {
        Some(v) => {
            let cheap = diagnoser(
                &EvalArgs {
                    resolution: Some(v),
                    ..a.eval.clone()
                },
                a.materials.as_deref(),
            )?;
            super::via::diagnose_via(&d, &cheap, &data, &cfg)?
        }
        None => d.diagnose(&data, &cfg)?,
    };
    let files = report::write_report(&r, &out).with_context(|| format!("writing {}", out.display()))?;
    println!("cause: {} (confidence {:.2}, held-out gain {:.0}%)", r.cause, r.confidence, 100.0 * r.gain);
    if let Some(v) = &r.fidelity {
        println!(
            "checked at {}: chi-square {:.1} (base) -> {:.1} ({}) on {} rows; {} + {} simulations",
            v.fine_resolution,
            v.baseline_chi2,
            v.extended_chi2,
            if v.extended_model.is_empty() { "no candidate" } else { &v.extended_model },
            v.n,
            v.fine_simulations,
            v.cheap_simulations
        );
        if v.rounds.len() > 1 {
            for x in &v.rounds {
                println!(
                    "  round {} (factors at the {}): {}, chi-square at {} {:.1} -> {:.1}",
                    x.round, x.factors_at, x.cause, v.fine_resolution, x.baseline_chi2, x.extended_chi2
                );
            }
        }
    }
    for p in &r.parameters {
        println!("  {} = {} +- {} {}", p.name, p.value, p.sd, p.unit);
    }
    if let Some(h) = &r.held_out {
        println!(
            "held out ({}): RMS error {:.1}% (base) -> {:.1}% ({}), RMS z {:.2} -> {:.2}",
            h.compositions.join(", "),
            h.baseline_rms_error_pct,
            h.extended_rms_error_pct,
            h.candidate,
            h.baseline_rms_z,
            h.extended_rms_z
        );
    }
    for f in files {
        println!("wrote {}", f.display());
    }
    Ok(())
}

/// Runs `gpu-dem synth`.
pub fn run_synth(a: &SynthArgs) -> Result<()> {
    let hidden = parse_hidden(&a.hide).map_err(|e| anyhow::anyhow!(e))?;
    let labels: Vec<String> = if a.compositions.is_empty() {
        vec!["CoX100".into(), "CoX95-WC5".into(), "CoX90-WC10".into()]
    } else {
        a.compositions.clone()
    };
    let comps = labels
        .iter()
        .map(|l| parse_label(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| anyhow::anyhow!(e))?;
    if let Some((i, j)) = (0..comps.len()).find_map(|j| (0..j).find(|&i| comps[i] == comps[j]).map(|i| (i, j))) {
        anyhow::bail!("--compositions names one composition twice (`{}` and `{}`)", labels[i], labels[j]);
    }
    anyhow::ensure!(
        a.noise_pct.is_finite() && (0.0..=100.0).contains(&a.noise_pct),
        "--noise-pct must be a number from 0 to 100 (% of the mean; measured data refuse a std above the mean), not {}",
        a.noise_pct
    );
    anyhow::ensure!(a.specimens >= 1, "--specimens must be at least 1 (specimens behind each row's mean)");
    // the diagnoser only loads the scene: nothing is simulated before the checks
    let d = diagnoser(&a.eval, a.materials.as_deref())?;
    check_hidden(&d.ev.base.scene, &hidden, &comps)?;
    if a.noise_pct == 0.0 {
        if let Some(p) = crate::measured::Property::ALL.iter().find(|p| d.ev.settings.seeds_of_property(**p).len() < 2) {
            anyhow::bail!(
                "--noise-pct 0 with one specimen seed for {}: its rows would report std 0, which is no measurement; add noise or seeds",
                p.key()
            );
        }
    }
    crate::report::check_out_path(&a.out, crate::report::OutKind::File).map_err(anyhow::Error::msg)?;
    let text = synth(&d, &comps, &hidden, a.noise_pct, a.specimens, a.seed)?;
    // the file must read back as measured data, checked before anything is written
    measured::parse_measured(&text, &a.out.display().to_string())
        .map_err(|e| anyhow::anyhow!("{e} (the synthetic data are not valid measured data; nothing was written)"))?;
    crate::report::write_atomic(&a.out, text.as_bytes()).with_context(|| format!("writing {}", a.out.display()))?;
    println!("wrote {} ({} rows)", a.out.display(), text.lines().count() - 1);
    Ok(())
}
