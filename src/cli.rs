//! Command line (clap): specimen, bending, compression, and the calibration commands.

use crate::lab::job::{self, Measured, Test};
use crate::report;
use crate::scene::{load_scene, LoadedScene, Resolution};
use crate::specimen::{self, SpecimenShape};
use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(name = "gpu-dem", version, about = "Bonded-particle DEM of metal matrices on the GPU (and a CPU reference path)")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// Which solver runs the simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// A hardware GPU if present, else the CPU path.
    Auto,
    /// Any wgpu adapter (software ones included).
    Gpu,
    /// The CPU reference path.
    Cpu,
}

/// A specimen seed: a whole number of at least 0 (a negative one is named as such, not taken for
/// an unknown flag).
fn parse_seed(s: &str) -> Result<u64, String> {
    s.trim().parse::<u64>().map_err(|_| format!("expected a whole number >= 0, got `{s}`"))
}

/// The scene, backend and output flags of every command that runs lab tests.
#[derive(Args, Debug, Clone)]
pub struct SceneFlags {
    /// Scene: a bare name (resolved against scenes/) or a path.
    #[arg(long, default_value = "coX100.ron")]
    pub scene: String,
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: BackendChoice,
    /// Seed of the specimen (default: the scene's).
    #[arg(long, allow_hyphen_values = true, value_parser = parse_seed)]
    pub seed: Option<u64>,
    /// Output folder (default: a new folder under runs/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar and no summary.
    #[arg(long)]
    pub quiet: bool,
    /// Override a scene value: --set path=value (repeatable), e.g. --set bending.speed_m_s=0.05
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// Material table to use instead of the scene's.
    #[arg(long)]
    pub materials: Option<PathBuf>,
}

impl SceneFlags {
    pub fn load(&self) -> Result<LoadedScene> {
        Ok(load_scene(&self.scene, &self.sets, self.materials.as_deref())?)
    }
    pub fn seed(&self, ls: &LoadedScene) -> u64 {
        self.seed.unwrap_or(ls.scene.seed)
    }
}

/// Flags shared by every simulation command.
#[derive(Args, Debug, Clone)]
pub struct Common {
    #[command(flatten)]
    pub run: SceneFlags,
    #[arg(long, value_enum, default_value = "full")]
    pub resolution: Resolution,
    /// Also write VTK files of particles and bonds at the snapshot times.
    #[arg(long)]
    pub vtk: bool,
    /// Crack-pattern images: which broken bonds to draw (`parallel`: the macro-cracks alone, for
    /// specimens where nearly every contact bond breaks). The legend counts all of them. Default:
    /// both. Not for `specimen` (a built specimen has no broken bonds).
    #[arg(long, value_enum)]
    pub crack_bonds: Option<crate::render::CrackBonds>,
    /// When stderr is not a terminal (a log file, nohup, CI), print a plain progress line to it at
    /// most every this many seconds (steps, travel, force, peak, broken bonds); 0: none. On a
    /// terminal the progress bar shows instead.
    #[arg(long, allow_negative_numbers = true, value_name = "SECONDS", default_value_t = crate::progress::DEFAULT_LOG_EVERY_S)]
    pub log_every: f64,
}

/// Checkpoints of a long run (the CPU path).
#[derive(Args, Debug, Clone, Default)]
pub struct CheckpointFlags {
    /// Save the run's whole state to OUT/checkpoint.bin every this many steps (atomically; the
    /// CPU path), so that an interrupted run can go on with --resume. Removed when the run ends.
    #[arg(long, value_name = "STEPS")]
    pub checkpoint_every: Option<u64>,
    /// Go on from OUT/checkpoint.bin: give the interrupted command again (the same scene, --set,
    /// --materials, --seed and --resolution, and --out naming its folder) with --resume. The
    /// results are those of an uninterrupted run, bit for bit.
    #[arg(long)]
    pub resume: bool,
}

impl Common {
    pub fn load(&self) -> Result<LoadedScene> {
        self.run.load()
    }
    pub fn seed(&self, ls: &LoadedScene) -> u64 {
        self.run.seed(ls)
    }
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Build a specimen and write its statistics (specimen.json) and a picture (specimen.png).
    Specimen {
        #[command(flatten)]
        common: Common,
        /// Which specimen: the bending beam or the compression block.
        #[arg(long, value_enum, default_value = "bending")]
        shape: ShapeArg,
    },
    /// Three-point bending: TRS and E, load curve, crack-pattern images.
    Bending {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        checkpoint: CheckpointFlags,
    },
    /// Uniaxial compression: UCS and E, load curve, crack-pattern images.
    Compression {
        #[command(flatten)]
        common: Common,
        #[command(flatten)]
        checkpoint: CheckpointFlags,
    },
    /// Fit the material table to measured TRS / UCS / E (writes a materials file and a report).
    Calibrate(crate::calibrate::cli::CalibrateArgs),
    /// Predict the compositions not used for fitting and report the errors.
    Validate(crate::calibrate::cli::ValidateArgs),
    /// TRS (and UCS, E) of a new composition with its seed spread.
    Predict(crate::calibrate::cli::PredictArgs),
    /// Show what the simulation gets wrong against measured data, name the cause, measure the gain.
    Diagnose(crate::diagnose::cli::DiagnoseArgs),
    /// Write a measured-data CSV produced by the engine with a hidden effect and noise.
    Synth(crate::diagnose::cli::SynthArgs),
    /// One specimen loaded to failure at several speeds: which loading speed is quasi-static
    /// for this scene, material table and resolution (rate.json, rate.md, rate.png).
    RateStudy(RateStudyArgs),
}

/// `gpu-dem rate-study`.
#[derive(Args, Debug, Clone)]
pub struct RateStudyArgs {
    #[command(flatten)]
    pub run: SceneFlags,
    /// Which test.
    #[arg(long, value_enum, default_value = "bending")]
    pub test: ShapeArg,
    #[arg(long, value_enum, default_value = "coarse")]
    pub resolution: Resolution,
    /// Loading speeds, m/s, comma-separated (at least two); every speed loads the same specimen.
    #[arg(long, allow_hyphen_values = true, value_delimiter = ',', default_value = "0.8,0.4,0.2,0.1,0.05")]
    pub speeds: Vec<f64>,
    /// A speed is quasi-static when the strength at it and at every slower speed lies within
    /// this many % of the slowest speed's.
    #[arg(long, allow_negative_numbers = true, default_value_t = 1.0)]
    pub tolerance_pct: f64,
    /// Specimens: seeds S, S+1, ..., S+N-1 from the seed (--seed or the scene's); every speed
    /// loads the same specimens, and a speed's change is the mean of each specimen's own.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    /// CPU path: runs at a time, one single-threaded solver each (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ShapeArg {
    Bending,
    Compression,
}

pub fn run(args: impl IntoIterator<Item = std::ffi::OsString>) -> Result<()> {
    let r = run_command(Cli::parse_from(args));
    // the folders this command reserved: removed where it failed before writing into them, kept
    // (and forgotten) where it succeeded
    report::release_reserved_dirs(r.is_err());
    r
}

fn run_command(cli: Cli) -> Result<()> {
    if let Command::Specimen { common, .. } | Command::Bending { common, .. } | Command::Compression { common, .. } = &cli.command {
        crate::progress::check_log_every(common.log_every).map_err(anyhow::Error::msg)?;
        crate::progress::set_log_every(common.log_every);
    }
    match cli.command {
        Command::Specimen { common, shape } => cmd_specimen(&common, shape),
        Command::Bending { common, checkpoint } => cmd_lab(&common, &checkpoint, Test::Bending),
        Command::Compression { common, checkpoint } => cmd_lab(&common, &checkpoint, Test::Compression),
        Command::Calibrate(a) => crate::calibrate::cli::run_calibrate(&a),
        Command::Validate(a) => crate::calibrate::cli::run_validate(&a),
        Command::Predict(a) => crate::calibrate::cli::run_predict(&a),
        Command::Diagnose(a) => crate::diagnose::cli::run_diagnose(&a),
        Command::Synth(a) => crate::diagnose::cli::run_synth(&a),
        Command::RateStudy(a) => cmd_rate_study(&a),
    }
}

fn cmd_specimen(c: &Common, shape: ShapeArg) -> Result<()> {
    if c.crack_bonds.is_some() {
        anyhow::bail!("--crack-bonds: not a `specimen` flag (a built specimen has no broken bonds; bending and compression take it)");
    }
    let ls = c.load()?;
    let seed = c.seed(&ls);
    let out = c.run.out.clone().unwrap_or_else(|| report::new_run_dir(&format!("specimen-{}", ls.scene.name)));
    report::check_out_path(&out, report::OutKind::Folder).map_err(anyhow::Error::msg)?;
    let t0 = std::time::Instant::now();
    let shape = match shape {
        ShapeArg::Bending => SpecimenShape::Bending,
        ShapeArg::Compression => SpecimenShape::Compression,
    };
    let sp = specimen::build_with_progress(&ls, shape, c.resolution, seed, c.run.quiet).context("building the specimen")?;
    let mut v = serde_json::to_value(&sp.stats)?;
    v["scene"] = ls.scene.name.clone().into();
    v["resolution"] = c.resolution.name().into();
    v["composition"] = ls.scene.composition.label().into();
    v["wall_seconds"] = t0.elapsed().as_secs_f64().into();
    // a folder used before: specimen.json, written last, marks a whole set
    report::remove_earlier_set(&out, "specimen.json", if c.vtk { &[] } else { &["particles.vtk", "bonds.vtk"] })?;
    report::remove_other_sets(&out, "specimen.json")?;
    crate::render::specimen_png(
        &sp.system,
        &out.join("specimen.png"),
        &format!(
            "{} specimen ({} resolution, seed {seed}): {} particles, {} bonds",
            ls.scene.composition.label(),
            c.resolution.name(),
            sp.stats.particles,
            sp.stats.bonds
        ),
    )?;
    if c.vtk {
        // the specimen as built: every bond intact
        crate::vtk::write_particles_vtk(&sp.system, &out.join("particles.vtk"))?;
        crate::vtk::write_bonds_vtk(&sp.system, &[], &out.join("bonds.vtk"))?;
    }
    report::write_json(&out.join("specimen.json"), &v)?;
    if !c.run.quiet {
        println!("{}", serde_json::to_string_pretty(&v)?);
        println!("wrote {}", out.join("specimen.json").display());
    }
    Ok(())
}

/// The GPU device `--backend` asks for: `gpu` any wgpu adapter, software ones (lavapipe)
/// included; `auto` a hardware GPU when one is present; `None` for the CPU path.
pub fn gpu_device(choice: BackendChoice) -> Result<Option<std::sync::Arc<crate::solver::gpu::GpuContext>>> {
    use crate::solver::gpu;
    let open = |require_hardware: bool| -> Result<Option<std::sync::Arc<gpu::GpuContext>>> {
        let ctx = gpu::open_device(require_hardware).map_err(|e| anyhow::anyhow!("--backend gpu: {e}"))?;
        Ok(Some(std::sync::Arc::new(ctx)))
    };
    match choice {
        BackendChoice::Cpu => Ok(None),
        BackendChoice::Gpu => open(false),
        BackendChoice::Auto if gpu::hardware_gpu_available() => open(true),
        BackendChoice::Auto => Ok(None),
    }
}

/// The backend a lab command runs a scene on: `auto` takes the CPU path for a scene whose laws the
/// GPU kernels do not have (`extensions.broken_pair_contact = Touching`), and `gpu` refuses such a
/// scene before its specimen is built.
pub fn backend_for(choice: BackendChoice, scene: &crate::scene::Scene) -> Result<BackendChoice> {
    if scene.extensions.broken_pair_contact != crate::scene::BrokenPairContact::Touching {
        return Ok(choice);
    }
    match choice {
        BackendChoice::Gpu => {
            anyhow::bail!("--backend gpu: extensions.broken_pair_contact = Touching is a law of the CPU path only; use --backend cpu (or auto)")
        }
        _ => Ok(BackendChoice::Cpu),
    }
}

/// Chooses the solver factory for `--backend` ([`gpu_device`]); returns it with a line saying
/// what was chosen.
pub fn solver_factory(choice: BackendChoice) -> Result<(Box<job::SolverFactory>, String)> {
    Ok(match gpu_device(choice)? {
        Some(ctx) => {
            let name = ctx.describe();
            (job::gpu_factory(ctx), name)
        }
        None if choice == BackendChoice::Cpu => (Box::new(job::cpu_factory), "cpu (reference path)".into()),
        None => (Box::new(job::cpu_factory), "cpu (auto: no hardware GPU found)".into()),
    })
}

pub(crate) fn curve_csv(run: &crate::lab::LoadingRun) -> String {
    let mut s = String::from("step,time_s,travel_m,displacement_m,force_n,broken_bonds\n");
    for c in &run.curve {
        s += &format!(
            "{},{:e},{:e},{:e},{:e},{}\n",
            c.step, c.time_s, c.travel_m, c.displacement_m, c.force_n, c.broken
        );
    }
    s
}

fn events_csv(run: &crate::lab::LoadingRun) -> String {
    let mut s = String::from("step,time_s,bond,i,j,pair,bond_part,mode,x_m,y_m\n");
    for e in &run.events {
        s += &format!(
            "{},{:e},{},{},{},{},{},{},{:e},{:e}\n",
            e.step,
            e.time_s,
            e.bond,
            e.i,
            e.j,
            e.pair,
            match e.part {
                crate::state::BondPart::Contact => "contact",
                crate::state::BondPart::Parallel => "parallel",
            },
            crate::state::mode_name(e.mode),
            e.x_m,
            e.y_m
        );
    }
    s
}

/// Broken bonds by mode and by pair.
pub fn broken_summary(run: &crate::lab::LoadingRun) -> (serde_json::Value, serde_json::Value, serde_json::Value) {
    use crate::physics::BreakMode;
    use crate::state::BondPart;
    let t = run.events.iter().filter(|e| e.mode == BreakMode::Tensile).count();
    let sh = run.events.len() - t;
    let mut by_pair = std::collections::BTreeMap::new();
    for e in &run.events {
        *by_pair.entry(e.pair.to_string()).or_insert(0usize) += 1;
    }
    let mut by_part = serde_json::Map::new();
    for (part, name) in [(BondPart::Contact, "contact_bond"), (BondPart::Parallel, "parallel_bond")] {
        let tt = run.events.iter().filter(|e| e.part == part && e.mode == BreakMode::Tensile).count();
        let ss = run.events.iter().filter(|e| e.part == part && e.mode == BreakMode::Shear).count();
        by_part.insert(name.into(), serde_json::json!({"tensile": tt, "shear": ss}));
    }
    (
        serde_json::json!({"tensile": t, "shear": sh}),
        serde_json::to_value(by_pair).unwrap(),
        serde_json::Value::Object(by_part),
    )
}

fn cmd_lab(c: &Common, ck: &CheckpointFlags, test: Test) -> Result<()> {
    let ls = c.load()?;
    let seed = c.seed(&ls);
    let tname = test.name();
    let checkpointed = ck.checkpoint_every.is_some() || ck.resume;
    if ck.checkpoint_every == Some(0) {
        anyhow::bail!("--checkpoint-every: must be at least 1 step");
    }
    if ck.resume && c.run.out.is_none() {
        anyhow::bail!("--resume: give --out DIR, the folder of the interrupted run (its checkpoint is DIR/checkpoint.bin)");
    }
    if checkpointed && c.run.backend == BackendChoice::Gpu {
        anyhow::bail!("--checkpoint-every / --resume: checkpoints are written by the CPU path only; use --backend cpu (or auto)");
    }
    let out = c.run.out.clone().unwrap_or_else(|| report::new_run_dir(&format!("{tname}-{}", ls.scene.name)));
    report::check_out_path(&out, report::OutKind::Folder).map_err(anyhow::Error::msg)?;
    let ck_path = out.join("checkpoint.bin");
    if ck.resume && !ck_path.is_file() {
        anyhow::bail!("--resume: {} does not exist (nothing to go on from)", ck_path.display());
    }
    if !ck.resume && ck.checkpoint_every.is_some() && ck_path.exists() {
        anyhow::bail!("{} exists: add --resume to go on from it, or remove it to start again", ck_path.display());
    }
    let t0 = std::time::Instant::now();
    let context = || format!("{tname} test of {}", ls.path.display());
    let (jo, resumed) = if checkpointed {
        if !c.run.quiet {
            eprintln!("backend: cpu (reference path; checkpoints to {})", ck_path.display());
        }
        let settings = job::CheckpointSettings {
            path: ck_path.clone(),
            every_steps: ck.checkpoint_every,
            resume: ck.resume,
            stop_after: None,
        };
        // the folder is made by the first checkpoint or the results (a run refused before either,
        // a time step above the critical one say, leaves none)
        report::remove_stale_temporaries(&ck_path);
        match job::run_job_checkpointed(&ls, test, c.resolution, seed, c.run.quiet, &settings).with_context(context)? {
            Some(r) => r,
            None => anyhow::bail!("the run stopped at a checkpoint"),
        }
    } else {
        let (factory, chosen) = solver_factory(backend_for(c.run.backend, &ls.scene)?)?;
        if !c.run.quiet {
            eprintln!("backend: {chosen}");
        }
        (
            job::run_job(&ls, test, c.resolution, seed, factory.as_ref(), c.run.quiet).with_context(context)?,
            None,
        )
    };
    // a resumed run's wall time counts its earlier loading too (not the earlier parts' genesis)
    let wall = t0.elapsed().as_secs_f64() + resumed.map_or(0.0, |r| r.earlier_loading_seconds);
    let run = &jo.run;
    let (broken, by_pair, by_part) = broken_summary(run);
    let n = jo.specimen.particles;
    let loading_seconds = run.wall_seconds;
    let mut v = serde_json::json!({
        "test": tname,
        "scene": ls.scene.name,
        "scene_file": ls.path.display().to_string(),
        "composition": ls.scene.composition.label(),
        "backend": jo.backend_name,
        "seed": seed,
        "resolution": c.resolution.name(),
        "particles": n,
        "bonds": jo.specimen.bonds,
        "peak_force_n": jo.measured_peak(),
        "broken_bonds": broken,
        "broken_bonds_by_pair": by_pair,
        "broken_bonds_by_part": by_part,
        "steps": run.steps,
        "time_step_s": jo.dt_s,
        "density_scaling_added_mass": jo.added_mass,
        "stop_reason": run.stop,
        "stop_min_break_events": run.min_break_events,
        "no_failure_within_cap": run.no_failure_within_cap,
        "wall_seconds": wall,
        "genesis_seconds": jo.genesis_seconds,
        "loading_seconds": loading_seconds,
        "particle_steps_per_s": (n as f64) * (run.steps as f64) / loading_seconds.max(1e-9),
        "specimen": jo.specimen,
        "energy": run.energy_balance(),
    });
    if checkpointed {
        // every_steps null on a resume without the flag: the checkpoint's own interval
        v["checkpoint"] = serde_json::json!({"every_steps": ck.checkpoint_every, "resumed": resumed});
    }
    match &jo.measured {
        Measured::Bending(b) => {
            v["trs_mpa"] = b.trs_mpa.into();
            v["e_gpa"] = b.e_gpa.into();
            v["deflection_at_peak_m"] = b.deflection_at_peak_m.into();
            v["travel_at_peak_m"] = b.travel_at_peak_m.into();
            v["lateral_shift_at_peak_m"] = serde_json::to_value(b.lateral_shift_at_peak_m)?;
            v["e_definition"] = b.e_definition.clone().into();
            v["deflection_definition"] = b.deflection_definition.clone().into();
            v["slope_fit"] = serde_json::to_value(b.slope_fit)?;
            v["speed_m_s"] = ls.scene.bending.speed_m_s.into();
        }
        Measured::Compression(m) => {
            v["ucs_mpa"] = m.ucs_mpa.into();
            v["e_gpa"] = m.e_gpa.into();
            v["strain_at_peak"] = m.strain_at_peak.into();
            v["travel_at_peak_m"] = m.travel_at_peak_m.into();
            v["e_definition"] = m.e_definition.clone().into();
            v["speed_m_s"] = ls.scene.compression.speed_m_s.into();
        }
    }
    std::fs::create_dir_all(&out)?;
    // a folder used before: its old result.json goes first, so that a failure while this set is
    // written never leaves the new curve beside the old result (result.json, written last, marks
    // a whole set), and the old VTK files go where this run writes none
    let stale: &[&str] = if c.vtk {
        &[]
    } else {
        &["particles_peak.vtk", "bonds_peak.vtk", "particles_end.vtk", "bonds_end.vtk"]
    };
    report::remove_earlier_set(&out, "result.json", stale)?;
    report::remove_other_sets(&out, "result.json")?;
    report::write_atomic(&out.join("curve.csv"), curve_csv(run).as_bytes())?;
    report::write_atomic(&out.join("broken_bonds.csv"), events_csv(run).as_bytes())?;
    write_pictures(&out, &ls, test, &jo, c.vtk, c.crack_bonds.unwrap_or_default())?;
    report::write_json(&out.join("result.json"), &v)?;
    if checkpointed {
        // the results are written: the checkpoint has done its work
        if ck_path.exists() {
            std::fs::remove_file(&ck_path).with_context(|| format!("removing {}", ck_path.display()))?;
        }
        report::remove_stale_temporaries(&ck_path);
    }
    if !c.run.quiet {
        print_summary(&v, &out, &test.travel_cap(&ls.scene));
    }
    Ok(())
}

/// The one-screen summary of a lab run's `result.json` fields; `cap` names its travel cap.
fn print_summary(v: &serde_json::Value, out: &std::path::Path, cap: &str) {
    let f = |k: &str| v.get(k).and_then(|x| x.as_f64()).unwrap_or(f64::NAN);
    println!(
        "{} of {} ({}), {} resolution, seed {}, backend {}",
        v["test"].as_str().unwrap_or(""),
        v["scene"].as_str().unwrap_or(""),
        v["composition"].as_str().unwrap_or(""),
        v["resolution"].as_str().unwrap_or(""),
        v["seed"],
        v["backend"].as_str().unwrap_or("")
    );
    println!(
        "  particles {}  bonds {}  porosity {:.4}  coordination {:.2}  under 3 bonds {}",
        v["particles"],
        v["bonds"],
        v["specimen"]["porosity"].as_f64().unwrap_or(0.0),
        v["specimen"]["coordination"].as_f64().unwrap_or(0.0),
        v["specimen"]["particles_under_3_bonds"]
    );
    if v.get("trs_mpa").is_some() {
        println!(
            "  TRS {:.1} MPa   E {:.2} GPa   peak force {:.4e} N   deflection at peak {:.4} mm",
            f("trs_mpa"),
            f("e_gpa"),
            f("peak_force_n"),
            f("deflection_at_peak_m") * 1e3
        );
        if let Some(d) = v["lateral_shift_at_peak_m"].as_f64() {
            println!("  the beam had slid {:+.3} mm sideways on the rollers by the peak", d * 1e3);
        }
    } else {
        println!(
            "  UCS {:.1} MPa   E {:.2} GPa   peak force {:.4e} N   strain at peak {:.4}",
            f("ucs_mpa"),
            f("e_gpa"),
            f("peak_force_n"),
            f("strain_at_peak")
        );
    }
    println!(
        "  broken bonds: tensile {}  shear {}   stopped on: {}",
        v["broken_bonds"]["tensile"],
        v["broken_bonds"]["shear"],
        v["stop_reason"].as_str().unwrap_or("?")
    );
    if v["no_failure_within_cap"].as_bool() == Some(true) {
        println!("  warning: the specimen had not failed at the travel cap ({cap}): the strength is the largest force reached, a lower bound; raise the cap");
    }
    println!(
        "  steps {}  dt {:.3e} s (density scaling +{:.1}% mass)  wall {:.1} s  {:.3e} particle-steps/s",
        v["steps"],
        f("time_step_s"),
        100.0 * f("density_scaling_added_mass"),
        f("wall_seconds"),
        f("particle_steps_per_s")
    );
    let peak = &v["energy"]["peak"];
    if let (Some(w), Some(k), Some(u)) = (peak["wall_work_j"].as_f64(), peak["kinetic_j"].as_f64(), peak["bond_strain_j"].as_f64()) {
        if w > 0.0 {
            println!(
                "  energy at the peak: wall work {w:.4e} J, kinetic {:.3}% of it, bond strain {:.1}%",
                100.0 * k / w,
                100.0 * u / w
            );
        }
    }
    println!("  output: {}", out.display());
}

/// The view of a lab run's crack pictures: the frame of [`crate::render::crack_frame`] (in
/// bending reaching out to the end's particles by at most the roller's travel; in compression
/// the specimen and platens before loading, so fragments ejected sideways do not shrink the
/// picture), with a margin of 3% of its larger side, which `View::from_box` pads by its own
/// `VIEW_PAD_FRACTION` of the larger side again (about 6% in all), 3000 pixels wide.
pub fn crack_view(test: Test, run: &crate::lab::LoadingRun) -> crate::render::View {
    let reach = match test {
        Test::Bending => run.curve.last().map_or(0.0, |s| s.travel_m.max(0.0)),
        Test::Compression => 0.0,
    };
    let b = crate::render::crack_frame(run.initial_bounds, run.end_system.bounds(), reach);
    let m = 0.03 * (b[2] - b[0]).max(b[3] - b[1]);
    crate::render::View::from_box([b[0] - m, b[1] - m, b[2] + m, b[3] + m], 3000, 2400)
}

/// The pictures of a lab run in `out`: `crack_peak.png`, `crack_end.png` (in [`crack_view`]),
/// `curve.png`, and with `vtk` the particles and bonds at the peak and at the end.
pub fn write_pictures(out: &std::path::Path, ls: &LoadedScene, test: Test, jo: &job::JobOutput, vtk: bool, bonds: crate::render::CrackBonds) -> Result<()> {
    use crate::{plot, render, vtk as vtkio};
    let run = &jo.run;
    let view = crack_view(test, run);
    let peak_step = run.peak_system.step;
    let at_peak: Vec<_> = run.events.iter().filter(|e| e.step <= peak_step).cloned().collect();
    let name = ls.scene.composition.label();
    let tname = match test {
        Test::Bending => "three-point bending",
        Test::Compression => "compression",
    };
    let which = bonds.title();
    let pk = &run.curve[run.peak_index];
    // the load state of a snapshot for its title: the force of the curve's sample at its step,
    // against the peak (the peak snapshot is taken at the peak's sample, or at the first sample
    // after it when the force fell before the next snapshot was due); the info line beside the
    // title gives the step
    let state = |step: u64| -> String {
        let f = run.curve.iter().rev().find(|s| s.step <= step).map_or(f64::NAN, |s| s.force_n);
        let pct = 100.0 * f / pk.force_n;
        if step == pk.step {
            format!("force {:.1} kN/m", f / 1e3)
        } else if step > pk.step && step < run.end_system.step {
            format!("force {:.1} kN/m, {pct:.2}% of the peak at step {}", f / 1e3, pk.step)
        } else {
            format!("force {:.1} kN/m, {pct:.1}% of the peak", f / 1e3)
        }
    };
    render::crack_png_of(
        &run.peak_system,
        &at_peak,
        &view,
        &out.join("crack_peak.png"),
        &format!("{name} {tname}: {which} at the peak ({})", state(peak_step)),
        bonds,
    )?;
    render::crack_png_of(
        &run.end_system,
        &run.events,
        &view,
        &out.join("crack_end.png"),
        &format!("{name} {tname}: {which} at the end ({})", state(run.end_system.step)),
        bonds,
    )?;
    match &jo.measured {
        Measured::Bending(b) => {
            let xs: Vec<f64> = run.curve.iter().map(|s| s.displacement_m * 1e3).collect();
            let ys: Vec<f64> = run.curve.iter().map(|s| s.force_n / 1e3).collect();
            // the fitted line drawn on from its window (a few per cent of the travel to the peak,
            // too short to see on the whole curve) to 80% of the peak force, where the curve's
            // departure from it shows
            let fit_label: String;
            let fit = if let Some(f) = b.slope_fit {
                let x_on = if f.slope > 0.0 {
                    ((0.8 * pk.force_n - f.intercept) / f.slope).max(f.x_to)
                } else {
                    f.x_to
                };
                fit_label = format!(
                    "linear fit for E over {}-{} mm, drawn on",
                    plot::fmt_sig(f.x_from * 1e3),
                    plot::fmt_sig(f.x_to * 1e3)
                );
                Some((
                    (f.x_from * 1e3, (f.slope * f.x_from + f.intercept) / 1e3),
                    (x_on * 1e3, (f.slope * x_on + f.intercept) / 1e3),
                    fit_label.as_str(),
                ))
            } else {
                None
            };
            plot::curve_png(
                &out.join("curve.png"),
                &format!("{name} three-point bending: TRS {:.0} MPa, E {:.2} GPa", b.trs_mpa, b.e_gpa),
                "mid-span deflection (mm)",
                "loading-roller force per unit thickness (kN/m)",
                &xs,
                &ys,
                ("mm", "kN/m"),
                Some((pk.displacement_m * 1e3, pk.force_n / 1e3)),
                fit,
            )?;
        }
        Measured::Compression(m) => {
            // over the measured specimen's size, as the UCS and E in the title (not the scene's nominal one)
            let (xs, ys) = crate::lab::compression::plot_points(run, m);
            let sec = crate::lab::measure::secant_at(&xs, &ys, run.peak_index, 0.5).map(|(_, x, y)| ((0.0, 0.0), (x, y), "secant to 50% of the peak (E)"));
            plot::curve_png(
                &out.join("curve.png"),
                &format!("{name} compression: UCS {:.0} MPa, E {:.2} GPa", m.ucs_mpa, m.e_gpa),
                "axial strain (%)",
                "axial stress (MPa)",
                &xs,
                &ys,
                ("%", "MPa"),
                Some((xs[run.peak_index], ys[run.peak_index])),
                sec,
            )?;
        }
    }
    if vtk {
        vtkio::write_particles_vtk(&run.peak_system, &out.join("particles_peak.vtk"))?;
        vtkio::write_bonds_vtk(&run.peak_system, &at_peak, &out.join("bonds_peak.vtk"))?;
        vtkio::write_particles_vtk(&run.end_system, &out.join("particles_end.vtk"))?;
        vtkio::write_bonds_vtk(&run.end_system, &run.events, &out.join("bonds_end.vtk"))?;
    }
    Ok(())
}

fn cmd_rate_study(a: &RateStudyArgs) -> Result<()> {
    use crate::lab::rate;
    let speeds = rate::sorted_speeds(&a.speeds).map_err(|e| anyhow::anyhow!("--speeds: {e}"))?;
    anyhow::ensure!(
        a.tolerance_pct.is_finite() && a.tolerance_pct > 0.0,
        "--tolerance-pct must be a positive number, got {}",
        a.tolerance_pct
    );
    if a.threads == Some(0) {
        anyhow::bail!("--threads must be at least 1");
    }
    anyhow::ensure!(a.seeds >= 1, "--seeds must be at least 1");
    crate::calibrate::cli::check_seed_count("--seeds", Some(usize::try_from(a.seeds).unwrap_or(usize::MAX)))?;
    let ls = a.run.load()?;
    let seed = a.run.seed(&ls);
    let seeds: Vec<u64> = (0..a.seeds)
        .map(|k| seed.checked_add(k))
        .collect::<Option<_>>()
        .ok_or_else(|| anyhow::anyhow!("--seed {seed} with --seeds {}: the seeds S..S+N-1 pass the largest seed, {}", a.seeds, u64::MAX))?;
    let test = match a.test {
        ShapeArg::Bending => Test::Bending,
        ShapeArg::Compression => Test::Compression,
    };
    let tname = test.name();
    let device = gpu_device(backend_for(a.run.backend, &ls.scene)?)?;
    let factory;
    let backend = match &device {
        Some(ctx) => {
            factory = job::gpu_factory(ctx.clone());
            rate::RateBackend::Factory(factory.as_ref(), ctx.describe())
        }
        None => rate::RateBackend::Cpu {
            threads: a.threads.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)),
        },
    };
    let out = a
        .run
        .out
        .clone()
        .unwrap_or_else(|| report::new_run_dir(&format!("rate-{tname}-{}", ls.scene.name)));
    report::check_out_path(&out, report::OutKind::Folder).map_err(anyhow::Error::msg)?;
    let quiet = a.run.quiet;
    if !quiet {
        eprintln!(
            "rate study: {tname} of {} at {} resolution, seeds {:?}, speeds {:?} m/s",
            ls.scene.name,
            a.resolution.name(),
            seeds,
            speeds
        );
    }
    let progress = move |line: &str| {
        if !quiet {
            eprintln!("  {line}");
        }
    };
    let (study, runs) = rate::run_rate_study(&ls, test, a.resolution, &seeds, &speeds, a.tolerance_pct, backend, &progress)
        .with_context(|| format!("rate study of {}", ls.path.display()))?;
    // every file is written only once every speed has run; a folder used before loses its earlier
    // study first (rate.json, written last, marks a whole one; its curves of other speeds go too)
    report::remove_earlier_set(&out, "rate.json", &["curve-*.csv"])?;
    report::remove_other_sets(&out, "rate.json")?;
    for r in &runs {
        let name = if seeds.len() == 1 {
            format!("curve-{}.csv", r.speed_m_s)
        } else {
            format!("curve-{}-s{}.csv", r.speed_m_s, r.seed)
        };
        report::write_atomic(&out.join(name), curve_csv(&r.output.run).as_bytes())?;
    }
    let what = format!("{} (MPa)", test.strength_name());
    let xs: Vec<f64> = study.rows.iter().map(|r| r.speed_m_s).collect();
    let ys: Vec<f64> = study.rows.iter().map(|r| r.strength_mpa).collect();
    crate::plot::rate_png(
        &out.join("rate.png"),
        &format!(
            "Rate study: {tname} of {}, {} resolution, {}",
            study.composition,
            study.resolution,
            if seeds.len() == 1 {
                format!("seed {seed}")
            } else {
                format!("seeds {}-{}", seeds[0], seeds[seeds.len() - 1])
            }
        ),
        &what,
        &xs,
        &ys,
        study.tolerance_pct,
        study.quasi_static_speed_m_s,
    )?;
    report::write_atomic(&out.join("rate.md"), rate::markdown(&study).as_bytes())?;
    report::write_json(&out.join("rate.json"), &study)?;
    if !quiet {
        print!("{}", rate::markdown(&study));
        println!("wrote {}", out.join("rate.json").display());
    }
    Ok(())
}
