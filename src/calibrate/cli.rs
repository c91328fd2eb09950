//! The `calibrate`, `validate` and `predict` commands (clap argument structs and runners; wired
//! into `src/cli.rs` as subcommands).

use super::eval::{EvalSettings, Evaluator};
use super::optim::OptOptions;
use super::params::{Param, ParamSet};
use super::{report, CalibrationConfig, Optimizer, Strategy, PAPER_HOLD_OUT};
use crate::cli::BackendChoice;
use crate::measured::{self, Property, SimulatedRow};
use crate::scene::{load_materials, load_scene, LoadedScene, Resolution};
use anyhow::{Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};

/// Evaluation flags shared by the three commands.
#[derive(Args, Debug, Clone, Default)]
pub struct EvalArgs {
    /// Base scene: its specimen, test and solver settings serve every composition (the
    /// composition is replaced). Default: coX100.ron (validate: the calibration's).
    #[arg(long)]
    pub scene: Option<String>,
    /// Resolution of the specimens (default: coarse; validate: the calibration's).
    #[arg(long, value_enum)]
    pub resolution: Option<Resolution>,
    /// Specimen seeds per composition and test: seeds 1..=N (default 3; validate: the
    /// calibration's). Every evaluation uses the same seeds (common random numbers).
    #[arg(long)]
    pub seeds: Option<usize>,
    /// Explicit seeds, comma-separated (instead of --seeds).
    #[arg(long, value_delimiter = ',')]
    pub seed_list: Vec<u64>,
    /// Compression specimens per composition: seeds 1..=N (default: as the bending ones, --seeds
    /// or --seed-list; validate: the calibration's). Blocks are cheap and scatter more in
    /// strength than beams: at coarse resolution 8 blocks cost about as much as one beam.
    #[arg(long)]
    pub compression_seeds: Option<usize>,
    /// Which test's modulus `e_gpa` is compared with: `compression` (the blocks' secant modulus
    /// at 50% of the peak) or `bending` (the beams' formula modulus from the force-deflection
    /// slope, the way a three-point bending test measures E, as the reference study's E_c was).
    /// Default: compression (validate and predict: the calibration's).
    #[arg(long, value_enum)]
    pub e_from: Option<EFrom>,
    /// Specimens of the compositions: `per-composition` gives each composition specimens of its
    /// own (seeds derived from the seed and the wt%), so that the simulation's packing error is
    /// independent across compositions, as a laboratory's specimens are; `shared` uses the same
    /// seeds for every composition (genesis packs first and assigns the kinds after, so the
    /// compositions share their packings: common random numbers across compositions, so that
    /// differences between compositions carry less packing noise, but correlated seed errors).
    /// Default: shared (validate, predict: the calibration's). docs/DIAGNOSIS.md compares the two.
    #[arg(long, value_enum)]
    pub seed_scheme: Option<SeedScheme>,
    /// Override a scene value for every composition: --set path=value (repeatable), e.g.
    /// --set bending.speed_m_s=0.4 (validate: the calibration's when none is given).
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// Worker threads, one simulation each (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Where the simulations run (default auto: GPU ensembles on a hardware GPU when present,
    /// else the CPU path on --threads workers; gpu: any wgpu adapter, lavapipe included).
    #[arg(long, value_enum)]
    pub backend: Option<BackendChoice>,
    /// On the GPU: at most this many specimens per ensemble (the uncached jobs of one test in
    /// one evaluation advance together in the same dispatches). Default 256.
    #[arg(long)]
    pub ensemble: Option<usize>,
    /// No progress lines.
    #[arg(long)]
    pub quiet: bool,
}

/// How the compositions' specimens are seeded (`--seed-scheme`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SeedScheme {
    /// The same seeds, hence the same packings, for every composition.
    Shared,
    /// Seeds of its own for every composition (`eval::composition_seed`).
    PerComposition,
}

/// `gpu-dem calibrate`.
#[derive(Args, Debug, Clone)]
pub struct CalibrateArgs {
    /// Measured values (CSV: composition,cox_wt,wc_wt,ni_wt,property,mean,std,specimens,source).
    #[arg(long)]
    pub measured: PathBuf,
    #[arg(long, value_enum, default_value = "stepwise")]
    pub strategy: Strategy,
    #[arg(long, value_enum, default_value = "lm")]
    pub optimizer: Optimizer,
    /// Starting material table (default: the base scene's, i.e. the paper's Tables 5 and 6).
    #[arg(long)]
    pub materials: Option<PathBuf>,
    /// Calibrated materials file to write (default: runs/calibrate-NNN/materials.ron); the
    /// report goes beside it (X.report.json, X.report.md, X-strength.png, X-modulus.png).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Compositions never used for fitting (names of the file or labels like CoX90-WC5-Ni5),
    /// comma-separated, or `none`. Default: the paper's Table 8 (CoX90-WC5-Ni5, CoX80-WC10-Ni10).
    #[arg(long)]
    pub hold_out: Option<String>,
    /// Extra free parameter (repeatable): a material parameter (particles.WC.modulus_pa,
    /// pairs.Co-WC.contact_bond_strength_pa, pairs.Co-WC.parallel_bond_normal_strength_pa, pairs.*.parallel_bond_modulus_pa, ...) or any numeric
    /// scene value (extensions.interface_strength_factor.wc); `@R2` picks the stepwise step
    /// (default: the last step with data).
    #[arg(long = "free", value_name = "PARAM[@STEP]")]
    pub free: Vec<String>,
    /// Hold a parameter the plan frees at its step's start value (repeatable; `@R2` picks the
    /// step, default every step that frees it), e.g. a strength the data do not identify:
    /// `--hold pairs.Co-WC.parallel_bond_normal_strength_pa@R2`.
    #[arg(long = "hold", value_name = "PARAM[@STEP]")]
    pub hold: Vec<String>,
    /// Stop when every |z| is at most this.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.5)]
    pub z_tol: f64,
    /// Most optimiser iterations per step.
    #[arg(long, default_value_t = 8)]
    pub max_iter: usize,
    /// Most parameter points per step.
    #[arg(long, default_value_t = 40)]
    pub max_evals: usize,
    /// Finite-difference step of the Jacobian in log space (for friction coefficients, which
    /// move on a linear scale, the step is in friction units).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.1)]
    pub fd_step: f64,
    /// Finite differences of the Levenberg-Marquardt Jacobian: central (2 points per free
    /// parameter; sees a strength that acts on one side only), forward (1 point), or mixed
    /// (central for the bond strengths, forward for moduli, friction and scene coefficients).
    #[arg(long, value_enum, default_value_t = JacobianScheme::Central)]
    pub jacobian: JacobianScheme,
    /// Moduli and strengths stay within this factor of the start table's values (friction in
    /// [0.01, 1]); `inf` lifts the default bounds.
    #[arg(long, allow_negative_numbers = true, default_value_t = crate::calibrate::DEFAULT_BOUND_FACTOR)]
    pub bound_factor: f64,
    /// Bounds of one parameter in absolute units, replacing its default (repeatable), e.g.
    /// `--bound particles.WC.modulus_pa=1e11:1e12`.
    #[arg(long = "bound", value_name = "PARAM=LO:HI")]
    pub bound: Vec<String>,
    /// Relative sigma for rows without a standard deviation.
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.05)]
    pub std_fallback: f64,
    /// Skip the simulations at the start parameters (the report's "at start" column).
    #[arg(long)]
    pub no_baseline: bool,
    /// Published simulated values to show beside (default: X-simulated.csv beside an
    /// X-measured.csv, when it exists).
    #[arg(long)]
    pub reference: Option<PathBuf>,
    /// Multi-fidelity: the optimiser runs on this cheaper resolution's specimens, corrected by
    /// the ratio of --resolution to it measured at each fitted point (one --resolution
    /// evaluation per round); every reported value is at --resolution.
    #[arg(long, value_enum)]
    pub via: Option<Resolution>,
    /// With --via: the most corrections (each one cheap fit and one check at --resolution).
    #[arg(long, default_value_t = 1, requires = "via")]
    pub via_rounds: usize,
    /// With --via: the corrected fits' first Jacobians. `fresh`: finite differences at their
    /// start, as any fit; `carry`: the previous fit's last Jacobians rescaled by the ratios (no
    /// differences until two steps in a row fail).
    #[arg(long, value_enum, default_value_t = ViaJacobian::Fresh, requires = "via")]
    pub via_jacobian: ViaJacobian,
    /// With --via: what round 0 is. `fit`: a first fit on the cheap resolution, then its check;
    /// `check`: the start table itself checked at both resolutions, so the first cheap fit is
    /// already corrected (for a start table that is a cheap-resolution calibration: one cheap
    /// fit fewer). Needs --via-rounds 1 or more.
    #[arg(long, value_enum, default_value_t = ViaStart::Fit, requires = "via")]
    pub via_start: ViaStart,
    #[command(flatten)]
    pub eval: EvalArgs,
}

/// Where a multi-fidelity calibration's corrected fits take their first Jacobian.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ViaJacobian {
    Fresh,
    Carry,
}

/// What round 0 of a multi-fidelity calibration is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ViaStart {
    Fit,
    Check,
}

/// Finite-difference scheme of the Jacobian.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum JacobianScheme {
    Central,
    Forward,
    Mixed,
}

/// Parses `--bound PARAM=LO:HI`.
pub fn parse_bound(s: &str) -> Result<(Param, f64, f64)> {
    let (p, r) = s
        .split_once('=')
        .ok_or_else(|| anyhow::anyhow!("--bound {s}: expected PARAM=LO:HI, e.g. particles.WC.modulus_pa=1e11:1e12"))?;
    let (lo, hi) = r.split_once(':').ok_or_else(|| anyhow::anyhow!("--bound {s}: expected LO:HI after `=`"))?;
    let num = |v: &str, what: &str| -> Result<f64> {
        v.trim()
            .parse::<f64>()
            .map_err(|_| anyhow::anyhow!("--bound {s}: {what} bound `{v}` is not a number"))
    };
    let (lo, hi) = (num(lo, "lower")?, num(hi, "upper")?);
    anyhow::ensure!(
        !lo.is_nan() && !hi.is_nan() && lo < hi,
        "--bound {s}: the lower bound must be below the upper one"
    );
    let p = Param::parse(p).map_err(|e| anyhow::anyhow!("--bound {s}: {e}"))?;
    Ok((p, lo, hi))
}

/// `gpu-dem validate`.
#[derive(Args, Debug, Clone)]
pub struct ValidateArgs {
    /// Calibrated material table.
    #[arg(long)]
    pub materials: PathBuf,
    /// Measured values (same CSV format as calibrate).
    #[arg(long)]
    pub measured: PathBuf,
    /// Calibration report (default: X.report.json beside the materials file X.ron). Its list of
    /// fitted compositions is excluded unless --hold-out names them; without a report, only
    /// --hold-out (default the paper's Table 8) is predicted.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// The compositions to predict (default: those the calibration report did not fit; without
    /// a report, the paper's Table 8). Naming fitted ones re-reads the fit on them (for example
    /// with more --seeds), and the report says so.
    #[arg(long)]
    pub hold_out: Option<String>,
    /// Output path without extension (default: X.validation beside the materials file).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.05)]
    pub std_fallback: f64,
    #[arg(long)]
    pub reference: Option<PathBuf>,
    #[command(flatten)]
    pub eval: EvalArgs,
}

/// `gpu-dem predict`.
#[derive(Args, Debug, Clone)]
pub struct PredictArgs {
    /// Material table (a calibrated one).
    #[arg(long)]
    pub materials: PathBuf,
    /// Composition in wt%: cox=85,wc=10,ni=5 (missing components are 0; must sum to 100).
    #[arg(long)]
    pub composition: String,
    /// Properties: trs, ucs, e (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "trs")]
    pub properties: Vec<String>,
    /// Calibration report whose scene, resolution, seeds and overrides to use (default:
    /// X.report.json beside the materials file, when it exists).
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Also write the prediction as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub eval: EvalArgs,
}

/// Settings a calibration report records (for validate / predict).
#[derive(Debug, Clone, Default)]
struct ReportSettings {
    scene: Option<String>,
    resolution: Option<Resolution>,
    seeds: Vec<u64>,
    compression_seeds: Vec<u64>,
    per_composition_seeds: bool,
    e_from_bending: bool,
    sets: Vec<String>,
    /// The calibration's fitted scene values (`path=value`): part of the model.
    fitted_sets: Vec<String>,
    fit_compositions: Vec<String>,
    found: Option<PathBuf>,
}

fn read_report(explicit: Option<&Path>, materials: &Path) -> Result<ReportSettings> {
    let path = match explicit {
        Some(p) => p.to_path_buf(),
        None => {
            let p = report::sidecar(materials, ".report.json");
            if !p.is_file() {
                return Ok(ReportSettings::default());
            }
            p
        }
    };
    let text = std::fs::read_to_string(&path).with_context(|| format!("reading the calibration report {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let file = path.display().to_string();
    let bad = |k: &str, what: &str| anyhow::anyhow!("{file}: `{k}` must be {what} (a calibration report written by gpu-dem calibrate)");
    let strs = |k: &str| -> Result<Vec<String>> {
        match v.get(k) {
            None => Ok(Vec::new()),
            Some(x) => x
                .as_array()
                .and_then(|a| a.iter().map(|s| s.as_str().map(String::from)).collect::<Option<Vec<_>>>())
                .ok_or_else(|| bad(k, "a list of strings")),
        }
    };
    let resolution = match v.pointer("/settings/resolution") {
        None => None,
        Some(x) => Some(match x.as_str() {
            Some("full") => Resolution::Full,
            Some("quick") => Resolution::Quick,
            Some("coarse") => Resolution::Coarse,
            _ => return Err(bad("settings.resolution", "one of \"full\", \"quick\", \"coarse\"")),
        }),
    };
    let seed_array = |k: &str, name: &str| -> Result<Vec<u64>> {
        match v.pointer(k) {
            None => Ok(Vec::new()),
            Some(x) => x
                .as_array()
                .and_then(|a| a.iter().map(|s| s.as_u64()).collect::<Option<Vec<_>>>())
                .ok_or_else(|| bad(name, "a list of whole, non-negative seeds")),
        }
    };
    let (seeds, compression_seeds) = (
        seed_array("/settings/seeds", "settings.seeds")?,
        seed_array("/settings/compression_seeds", "settings.compression_seeds")?,
    );
    let flag = |k: &str| -> Result<bool> {
        match v.pointer(&format!("/settings/{k}")) {
            None => Ok(false),
            Some(x) => x.as_bool().ok_or_else(|| bad(&format!("settings.{k}"), "true or false")),
        }
    };
    let (per_composition_seeds, e_from_bending) = (flag("per_composition_seeds")?, flag("e_from_bending")?);
    let scene = match v.get("scene") {
        None | Some(serde_json::Value::Null) => None,
        Some(x) => Some(x.as_str().map(String::from).ok_or_else(|| bad("scene", "a string"))?),
    };
    let (sets, fitted_sets, fit_compositions) = (strs("scene_sets")?, strs("fitted_sets")?, strs("fit_compositions")?);
    Ok(ReportSettings {
        per_composition_seeds,
        e_from_bending,
        scene,
        resolution,
        seeds,
        compression_seeds,
        sets,
        fitted_sets,
        fit_compositions,
        found: Some(path),
    })
}

/// Resolved evaluation settings.
struct Resolved {
    base: LoadedScene,
    settings: EvalSettings,
    sets: Vec<String>,
}

fn resolve(a: &EvalArgs, rep: &ReportSettings, materials: Option<&Path>) -> Result<Resolved> {
    let scene = a.scene.clone().or_else(|| rep.scene.clone()).unwrap_or_else(|| "coX100.ron".into());
    // the protocol: the flags, else the calibration's overrides; the calibration's fitted scene
    // values come after it (they are part of the model), the flags last (they win)
    let mut sets = if a.sets.is_empty() { rep.sets.clone() } else { Vec::new() };
    sets.extend(rep.fitted_sets.iter().cloned());
    sets.extend(a.sets.iter().cloned());
    let base = load_scene(&scene, &sets, materials)?;
    Ok(Resolved {
        base,
        settings: {
            let mut st = eval_settings(a, rep.resolution, &rep.seeds, &rep.compression_seeds, rep.per_composition_seeds)?;
            // without the flag, E comes from where the calibration took it
            if a.e_from.is_none() {
                st.e_from_bending = rep.e_from_bending;
            }
            st
        },
        sets,
    })
}

/// The test `e_gpa` comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum EFrom {
    Compression,
    Bending,
}

/// The most specimens per composition and test a flag may ask for.
pub(crate) const MAX_SEEDS: usize = 10_000;

/// A specimen count flag within 1..=MAX_SEEDS (0 is reported where it is used).
pub(crate) fn check_seed_count(flag: &str, n: Option<usize>) -> Result<()> {
    match n {
        Some(n) if n > MAX_SEEDS => anyhow::bail!("{flag} {n}: at most {MAX_SEEDS} specimens per composition and test"),
        _ => Ok(()),
    }
}

/// The evaluation settings of the flags, else of a calibration report (`resolution`, `seeds`,
/// `compression_seeds` as it recorded them; none and empty without one), else the defaults
/// (coarse, seeds 1-3, compression as bending, all cores). A bending seed flag without
/// `--compression-seeds` also drops the recorded compression seeds (both tests then share it).
/// `per_composition`: the seed scheme without `--seed-scheme` (the report's, or the command's).
pub(crate) fn eval_settings(
    a: &EvalArgs,
    resolution: Option<Resolution>,
    seeds: &[u64],
    compression_seeds: &[u64],
    per_composition: bool,
) -> Result<EvalSettings> {
    let seed_flag = a.seeds.is_some() || !a.seed_list.is_empty();
    anyhow::ensure!(
        a.seeds.is_none() || a.seed_list.is_empty(),
        "--seeds and --seed-list both given: name the specimens one way (--seeds N for seeds 1..=N, or --seed-list A,B,...)"
    );
    check_seed_count("--seeds", a.seeds)?;
    check_seed_count("--compression-seeds", a.compression_seeds)?;
    check_seed_count("--seed-list", (!a.seed_list.is_empty()).then_some(a.seed_list.len()))?;
    if let Some(d) = a.seed_list.iter().enumerate().find_map(|(i, s)| a.seed_list[..i].contains(s).then_some(*s)) {
        anyhow::bail!("--seed-list names seed {d} twice: a repeated specimen would understate the seed spread");
    }
    let seeds: Vec<u64> = if !a.seed_list.is_empty() {
        a.seed_list.clone()
    } else if let Some(n) = a.seeds {
        (1..=n as u64).collect()
    } else if !seeds.is_empty() {
        seeds.to_vec()
    } else {
        vec![1, 2, 3]
    };
    anyhow::ensure!(!seeds.is_empty(), "--seeds must be at least 1");
    let compression_seeds = match a.compression_seeds {
        Some(0) => anyhow::bail!("--compression-seeds must be at least 1"),
        Some(n) => (1..=n as u64).collect(),
        None if !seed_flag => compression_seeds.to_vec(),
        None => Vec::new(),
    };
    anyhow::ensure!(a.threads != Some(0), "--threads must be at least 1");
    let threads = a
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1))
        .max(1);
    let ensemble = a.ensemble.unwrap_or(256);
    anyhow::ensure!(ensemble >= 1, "--ensemble must be at least 1");
    let mut settings = EvalSettings::new(a.resolution.or(resolution).unwrap_or(Resolution::Coarse), seeds, threads);
    settings.compression_seeds = compression_seeds;
    settings.per_composition_seeds = match a.seed_scheme {
        Some(SeedScheme::Shared) => false,
        Some(SeedScheme::PerComposition) => true,
        None => per_composition,
    };
    settings.e_from_bending = a.e_from == Some(EFrom::Bending);
    Ok(match crate::cli::gpu_device(a.backend.unwrap_or(BackendChoice::Auto))? {
        Some(ctx) => settings.on_gpu(ctx, ensemble),
        None => settings,
    })
}

/// A comma-separated list; `none` is the empty list.
pub(crate) fn parse_list(s: &str) -> Vec<String> {
    if s.trim().eq_ignore_ascii_case("none") {
        return Vec::new();
    }
    s.split(',').map(|x| x.trim().to_string()).filter(|x| !x.is_empty()).collect()
}

fn reference_rows(explicit: Option<&Path>, measured: &Path) -> Result<Vec<SimulatedRow>> {
    let path = match explicit {
        Some(p) => p.to_path_buf(),
        None => {
            let name = measured.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
            if !name.contains("measured") {
                return Ok(Vec::new());
            }
            let p = measured.with_file_name(name.replace("measured", "simulated"));
            if !p.is_file() {
                return Ok(Vec::new());
            }
            p
        }
    };
    Ok(measured::load_simulated(&path)?)
}

/// Parses `--free PARAM[@STEP]`.
pub fn parse_free(s: &str) -> Result<(Param, Option<String>)> {
    parse_param_at("--free", s)
}

/// Parses `--hold PARAM[@STEP]`.
pub fn parse_hold(s: &str) -> Result<(Param, Option<String>)> {
    parse_param_at("--hold", s)
}

fn parse_param_at(flag: &str, s: &str) -> Result<(Param, Option<String>)> {
    let (p, step) = match s.rsplit_once('@') {
        Some((p, st)) => (p, Some(st.trim().to_string())),
        None => (s, None),
    };
    Ok((Param::parse(p).map_err(|e| anyhow::anyhow!("{flag} {s}: {e}"))?, step))
}

/// Runs `gpu-dem calibrate`.
pub fn run_calibrate(a: &CalibrateArgs) -> Result<()> {
    // everything is read and checked before anything runs or is written
    let measured = measured::load_measured(&a.measured)?;
    let reference = reference_rows(a.reference.as_deref(), &a.measured)?;
    let r = resolve(&a.eval, &ReportSettings::default(), a.materials.as_deref())?;
    let start = match &a.materials {
        Some(p) => load_materials(p)?.0,
        None => r.base.materials.clone(),
    };
    let extra_free = a.free.iter().map(|s| parse_free(s)).collect::<Result<Vec<_>>>()?;
    let hold = a.hold.iter().map(|s| parse_hold(s)).collect::<Result<Vec<_>>>()?;
    let bounds = a.bound.iter().map(|s| parse_bound(s)).collect::<Result<Vec<_>>>()?;
    anyhow::ensure!(
        a.bound_factor > 1.0,
        "--bound-factor {}: must be above 1 (inf: no default bounds)",
        a.bound_factor
    );
    check_fd_step(a.fd_step)?;
    check_std_fallback(a.std_fallback)?;
    anyhow::ensure!(a.z_tol.is_finite() && a.z_tol > 0.0, "--z-tol must be a finite tolerance > 0, not {}", a.z_tol);
    super::fidelity::ensure_rounds_after_start_check(a.via_start == ViaStart::Check, a.via_rounds)?;
    let hold_out = match a.hold_out.as_deref() {
        Some(list) => explicit_hold_out(list, &measured)?,
        None => PAPER_HOLD_OUT.iter().map(|s| s.to_string()).collect(),
    };
    let cfg = CalibrationConfig {
        strategy: a.strategy,
        optimizer: a.optimizer,
        opt: OptOptions {
            z_tol: a.z_tol,
            max_iter: a.max_iter,
            max_evals: a.max_evals,
            fd_step: a.fd_step,
            central: a.jacobian == JacobianScheme::Central,
            ..OptOptions::default()
        },
        hold_out,
        extra_free,
        hold,
        mixed_differences: a.jacobian == JacobianScheme::Mixed,
        std_fallback_rel: a.std_fallback,
        baseline: !a.no_baseline,
        progress: !a.eval.quiet,
        bound_factor: a.bound_factor,
        bounds,
        warm_jacobians: Vec::new(),
        bounds_centre: None,
        carry_jacobians: a.via_jacobian == ViaJacobian::Carry,
        via_check_start: a.via_start == ViaStart::Check,
    };
    // a --free or --hold that does not fit the plan fails here, before any simulation
    let rows = super::kept_rows(&measured, &cfg.hold_out);
    if !rows.is_empty() {
        super::plan(&rows, &cfg)?;
    }
    let cheap = match a.via {
        Some(v) => {
            super::fidelity::ensure_cheaper(v, r.settings.resolution)?;
            let mut s = r.settings.clone();
            s.resolution = v;
            Some(s)
        }
        None => None,
    };
    let out = a.out.clone().unwrap_or_else(|| crate::report::new_run_dir("calibrate").join("materials.ron"));
    crate::report::check_out_path(&out, crate::report::OutKind::File).map_err(anyhow::Error::msg)?;
    let mut ev = Evaluator::new(r.base.clone(), start.clone(), r.settings.clone())?;
    // with --via the fine evaluator checks the cheap fits' results, which never differ from each
    // other in strengths alone: no run of it could be reused
    ev.set_strength_reuse(cheap.is_none());
    if !a.eval.quiet {
        eprintln!(
            "calibrate ({:?}, {:?}): {} rows of {}, resolution {}, {}, {}",
            cfg.strategy,
            cfg.optimizer,
            measured.rows.len(),
            measured.file,
            r.settings.resolution.name(),
            r.settings.seeds_text(),
            r.settings.runs_on()
        );
        if let Some(c) = &cheap {
            eprintln!(
                "multi-fidelity: fitted on {} specimens, at most {} corrections",
                c.resolution.name(),
                a.via_rounds
            );
        }
    }
    let mut cev_reused = 0;
    let mut cal = match cheap {
        Some(c) => {
            let cev = Evaluator::new(r.base.clone(), start.clone(), c)?;
            let cal = super::fidelity::calibrate_via(&ev, &cev, &ParamSet::new(start), &measured, &reference, &cfg, a.via_rounds)?;
            cev_reused = cev.reused_runs();
            cal
        }
        None => super::calibrate(&ev, &ParamSet::new(start), &measured, &reference, &cfg)?,
    };
    cal.scene_sets = r.sets.clone();
    let written = report::write_calibration(&cal, &out)?;
    if !a.eval.quiet {
        print!("{}", summary_text(&cal.targets));
        println!("{} simulations, {:.0} s wall", cal.simulations, cal.wall_seconds);
        let reused = ev.reused_runs() + cev_reused;
        if reused > 0 {
            println!("{reused} jobs answered by earlier runs that differed from them only in bond strengths those runs never reached");
        }
        for n in &cal.notes {
            println!("note: {n}");
        }
        for w in written {
            println!("wrote {}", w.display());
        }
    }
    Ok(())
}

fn summary_text(rows: &[super::Comparison]) -> String {
    let mut s = String::new();
    for r in rows {
        s += &format!(
            "  {:<18} {:<8} measured {:>8.2}  simulated {:>8.2} +- {:<7.2} error {:>6.1}%  z {:>5.2}\n",
            r.composition,
            r.property.key(),
            r.measured,
            r.simulated,
            r.seed_std,
            r.error_pct,
            r.z
        );
    }
    s
}

/// An explicit `--hold-out` list, every name of which must match a composition of the file (the
/// default, the paper's Table 8, need not): a misspelt name would otherwise fit, or leave out of
/// the prediction, the rows the user meant to hold out.
pub fn explicit_hold_out(list: &str, measured: &measured::MeasuredSet) -> Result<Vec<String>> {
    let h = parse_list(list);
    if let Some(bad) = super::unmatched_hold_outs(&h, measured).first() {
        anyhow::bail!("--hold-out: `{bad}` matches no composition of {}", measured.file);
    }
    Ok(h)
}

/// `--fd-step` must be a finite step above 0 (at 0 every Jacobian column is empty).
pub fn check_fd_step(step: f64) -> Result<()> {
    anyhow::ensure!(step.is_finite() && step > 0.0, "--fd-step must be a finite step > 0, not {step}");
    Ok(())
}

/// `--std-fallback` must be a finite relative sigma above 0 (at 0 a row without a std has an infinite z).
pub fn check_std_fallback(rel: f64) -> Result<()> {
    anyhow::ensure!(rel.is_finite() && rel > 0.0, "--std-fallback must be a finite relative sigma > 0, not {rel}");
    Ok(())
}

/// Which compositions `validate` leaves out, why, and what the report should say about the
/// ones it predicts.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationExclusions {
    pub exclude: Vec<String>,
    /// [`super::Validation::excluded_because`].
    pub because: String,
    pub notes: Vec<String>,
}

/// The compositions `validate` leaves out. Without `--hold-out`: those the calibration report
/// lists as fitted (`fitted`), or without a report all but the paper's Table 8. With it: all but
/// the ones it names, fitted or not; predicting a fitted composition again (with more seeds,
/// say) re-reads the fit, and the report says so instead of calling it a validation.
pub fn validation_exclusions(fitted: Option<&[String]>, hold_out: Option<&str>, measured: &measured::MeasuredSet) -> ValidationExclusions {
    if let (Some(f), None) = (fitted, hold_out) {
        return ValidationExclusions {
            exclude: f.to_vec(),
            because: super::EXCLUDED_AS_FITTED.into(),
            notes: Vec::new(),
        };
    }
    let named = hold_out.is_some();
    let hold = hold_out
        .map(parse_list)
        .unwrap_or_else(|| PAPER_HOLD_OUT.iter().map(|s| s.to_string()).collect());
    let (mut exclude, mut refit) = (Vec::new(), Vec::new());
    for (n, c) in measured.compositions() {
        if !super::is_held_out(&hold, &n, &c) {
            exclude.push(n);
        } else if fitted.is_some_and(|f| super::is_held_out(f, &n, &c)) {
            refit.push(n);
        }
    }
    let notes = if refit.is_empty() {
        Vec::new()
    } else {
        vec![format!(
            "{} {} used for fitting (the calibration report): {} rows here re-read the fit on these specimens, they do not validate it",
            refit.join(", "),
            if refit.len() == 1 { "was" } else { "were" },
            if refit.len() == 1 { "its" } else { "their" }
        )]
    };
    ValidationExclusions {
        exclude,
        because: if named { "not named by --hold-out" } else { "not in the paper's Table 8" }.into(),
        notes,
    }
}

/// Runs `gpu-dem validate`.
pub fn run_validate(a: &ValidateArgs) -> Result<()> {
    let measured = measured::load_measured(&a.measured)?;
    check_std_fallback(a.std_fallback)?;
    if let Some(list) = a.hold_out.as_deref() {
        explicit_hold_out(list, &measured)?;
    }
    let reference = reference_rows(a.reference.as_deref(), &a.measured)?;
    let (materials, _) = load_materials(&a.materials)?;
    let rep = read_report(a.report.as_deref(), &a.materials)?;
    let r = resolve(&a.eval, &rep, Some(&a.materials))?;
    let fitted = rep.found.is_some().then_some(rep.fit_compositions.as_slice());
    let which = validation_exclusions(fitted, a.hold_out.as_deref(), &measured);
    if super::kept_rows(&measured, &which.exclude).is_empty() {
        anyhow::bail!(
            "{}: nothing to validate: every composition of the file is left out ({}); name the ones to predict with --hold-out",
            measured.file,
            which.because
        );
    }
    let out = a.out.clone().unwrap_or_else(|| report::sidecar(&a.materials, ".validation"));
    // the files are `<out>.json`, `<out>.md` and the PNGs beside them (report::write_validation)
    crate::report::check_out_path(&report::validation_json_path(&out), crate::report::OutKind::File).map_err(anyhow::Error::msg)?;
    let mut ev = Evaluator::new(r.base.clone(), materials.clone(), r.settings.clone())?;
    // one point: nothing to reuse across strengths
    ev.set_strength_reuse(false);
    let mut v = super::validate(&ev, &ParamSet::new(materials), &measured, &which.exclude, &reference, a.std_fallback);
    v.materials_file = a.materials.display().to_string();
    v.excluded_because = which.because;
    v.notes.splice(0..0, which.notes);
    // a validation none of whose runs gave a value is a failure, not a report of errors: nothing
    // is written
    if !v.rows.is_empty() && v.rows.iter().all(|r| !r.simulated.is_finite()) {
        let why = if v.notes.is_empty() {
            "no simulated value".to_string()
        } else {
            v.notes.join("; ")
        };
        anyhow::bail!("validation failed: every prediction's runs failed ({why}); nothing written");
    }
    let written = report::write_validation(&v, &out)?;
    if !a.eval.quiet {
        if let Some(p) = &rep.found {
            println!("settings and fitted compositions from {}", p.display());
        }
        print!("{}", summary_text(&v.rows));
        for n in &v.notes {
            println!("note: {n}");
        }
        for w in written {
            println!("wrote {}", w.display());
        }
    }
    Ok(())
}

/// Runs `gpu-dem predict`.
pub fn run_predict(a: &PredictArgs) -> Result<()> {
    let c = measured::parse_composition(&a.composition).map_err(|e| anyhow::anyhow!("--composition {}: {e}", a.composition))?;
    let mut props = Vec::new();
    for s in &a.properties {
        let p = Property::parse_short(s).ok_or_else(|| anyhow::anyhow!("--properties: unknown property `{s}` (expected trs, ucs, e)"))?;
        if !props.contains(&p) {
            props.push(p);
        }
    }
    let (materials, _) = load_materials(&a.materials)?;
    let rep = read_report(a.report.as_deref(), &a.materials)?;
    let r = resolve(&a.eval, &rep, Some(&a.materials))?;
    if let Some(out) = &a.out {
        crate::report::check_out_path(out, crate::report::OutKind::File).map_err(anyhow::Error::msg)?;
    }
    let mut ev = Evaluator::new(r.base.clone(), materials.clone(), r.settings.clone())?;
    // a composition the scene cannot build is an input error, refused before anything is written
    ev.scene_for(&ParamSet::new(materials.clone()), &c.label(), &c)
        .map_err(|e| anyhow::anyhow!("--composition {}: {e}", a.composition))?;
    // one point: nothing to reuse across strengths
    ev.set_strength_reuse(false);
    let mut p = super::predict(&ev, &ParamSet::new(materials), &c, &props);
    p.materials_file = a.materials.display().to_string();
    // a failed prediction's file is whole too: it records the refusal (`error`) and no values
    if let Some(out) = &a.out {
        crate::report::write_json(out, &p)?;
    }
    print!("{}", report::prediction_text(&p));
    if let Some(e) = &p.error {
        anyhow::bail!("prediction failed: {e}");
    }
    Ok(())
}
