//! A lab test as one call: scene -> specimen -> solver -> loading -> measurements. Used by the
//! command line and by calibration (which runs thousands of these without writing files).

use super::{bending, compression, run_loading, run_loading_ensemble, LoadingParams, LoadingRun, Probe};
use crate::scene::{LoadedScene, Resolution};
use crate::solver::cpu::CpuSolver;
use crate::solver::gpu::{GpuContext, GpuEnsemble, GpuOptions, GpuSolver};
use crate::solver::Solver;
use crate::specimen::{self, SpecimenShape, SpecimenStats};
use serde::Serialize;

/// Which backend runs a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    Cpu,
    Gpu,
}

/// Which test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Test {
    Bending,
    Compression,
}

impl Test {
    /// `bending` or `compression`.
    pub fn name(self) -> &'static str {
        match self {
            Test::Bending => "bending",
            Test::Compression => "compression",
        }
    }
    /// The specimen the test loads.
    pub fn shape(self) -> SpecimenShape {
        match self {
            Test::Bending => SpecimenShape::Bending,
            Test::Compression => SpecimenShape::Compression,
        }
    }
    /// The strength it measures: `TRS` or `UCS`.
    pub fn strength_name(self) -> &'static str {
        match self {
            Test::Bending => "TRS",
            Test::Compression => "UCS",
        }
    }
    /// The scene field of its travel cap, with the value `scene` gives it.
    pub fn travel_cap(self, scene: &crate::scene::Scene) -> String {
        match self {
            Test::Bending => format!("bending.max_deflection_m = {} m", scene.bending.max_deflection_m),
            Test::Compression => format!("compression.max_strain = {}", scene.compression.max_strain),
        }
    }
}

/// Measurements of either test.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum Measured {
    Bending(bending::BendingResult),
    Compression(compression::CompressionResult),
}

impl Measured {
    /// TRS (bending) or UCS (compression), MPa.
    pub fn strength_mpa(&self) -> f64 {
        match self {
            Measured::Bending(b) => b.trs_mpa,
            Measured::Compression(c) => c.ucs_mpa,
        }
    }
    pub fn e_gpa(&self) -> f64 {
        match self {
            Measured::Bending(b) => b.e_gpa,
            Measured::Compression(c) => c.e_gpa,
        }
    }
}

/// A finished job.
pub struct JobOutput {
    pub test: Test,
    pub measured: Measured,
    pub run: LoadingRun,
    pub specimen: SpecimenStats,
    pub backend_name: String,
    pub dt_s: f64,
    /// The mass density scaling added, as a fraction of the specimen's own (0 without scaling).
    pub added_mass: f64,
    pub genesis_seconds: f64,
    /// How close the run came to each bond strength, when its solver noted it
    /// ([`crate::solver::Solver::strength_use`]).
    pub strength_use: Option<crate::state::StrengthUse>,
}

impl JobOutput {
    /// Peak force, N.
    pub fn measured_peak(&self) -> f64 {
        match &self.measured {
            Measured::Bending(b) => b.peak_force_n,
            Measured::Compression(c) => c.peak_force_n,
        }
    }
}

/// Job errors.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error(transparent)]
    Genesis(#[from] specimen::GenesisError),
    #[error(transparent)]
    Solver(#[from] crate::solver::SolverError),
    /// Bad input of a command that runs jobs (a flag's value), or a job's error with its context.
    #[error("{0}")]
    Input(String),
    /// A checkpoint that cannot be written, read or used (the message names the file).
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("solver.dt_s = {dt_s:.3e} s (from {file} or --set) is above the critical time step {critical_s:.3e} s of this specimen (sqrt(m / k) of its stiffest particle): the run would blow up. Use a step at most the critical one, or leave solver.dt_s at 0 for solver.dt_safety x critical")]
    TimeStep { file: String, dt_s: f64, critical_s: f64 },
}

/// Makes a solver for a system on a backend.
pub type SolverFactory = dyn Fn(crate::state::System) -> Result<Box<dyn Solver>, crate::solver::SolverError>;

/// The CPU factory.
pub fn cpu_factory(sys: crate::state::System) -> Result<Box<dyn Solver>, crate::solver::SolverError> {
    Ok(Box::new(CpuSolver::new(sys)))
}

/// A factory of GPU solvers on an open device.
pub fn gpu_factory(ctx: std::sync::Arc<GpuContext>) -> Box<SolverFactory> {
    Box::new(move |sys: crate::state::System| -> Result<Box<dyn Solver>, crate::solver::SolverError> {
        Ok(Box::new(GpuSolver::with_context(ctx.clone(), sys, GpuOptions::default())?))
    })
}

/// Runs `f(0)`, `f(1)`, ..., `f(n - 1)` on `workers` tasks of the current rayon pool, each task
/// taking the next index from one counter, so that the jobs start in index order (put the long
/// ones first and the short ones fill the cores at the end); the results in index order, none of
/// them depending on which task ran it.
pub fn run_in_order<T: Send + Sync>(n: usize, workers: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    use std::sync::atomic::{AtomicUsize, Ordering};
    let next = AtomicUsize::new(0);
    let done: Vec<std::sync::OnceLock<T>> = (0..n).map(|_| std::sync::OnceLock::new()).collect();
    rayon::scope(|sc| {
        for _ in 0..workers.min(n) {
            sc.spawn(|_| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                if k >= n {
                    break;
                }
                let _ = done[k].set(f(k));
            });
        }
    });
    done.into_iter().map(|d| d.into_inner().expect("every job ran")).collect()
}

/// Runs one test of a scene at a resolution with a seed.
pub fn run_job(ls: &LoadedScene, test: Test, resolution: Resolution, seed: u64, factory: &SolverFactory, quiet: bool) -> Result<JobOutput, JobError> {
    build_and_prepare(ls, test, resolution, seed, quiet)?.run(factory)
}

/// Builds a job's specimen (genesis, timed) and prepares its test on it.
fn build_and_prepare(ls: &LoadedScene, test: Test, resolution: Resolution, seed: u64, quiet: bool) -> Result<PreparedJob, JobError> {
    let t0 = std::time::Instant::now();
    let sp = specimen::build_with_progress(ls, test.shape(), resolution, seed, quiet)?;
    let genesis_seconds = t0.elapsed().as_secs_f64();
    prepare(ls, test, sp.system, sp.stats, quiet, genesis_seconds)
}

/// The geometry a test measures with.
enum Geometry {
    Bending(bending::BendingGeometry),
    Compression(compression::CompressionGeometry),
}

/// A specimen with its test's walls and time step, loading parameters and probe: ready for a
/// solver ([`PreparedJob::run`]) or for a GPU ensemble ([`run_prepared_ensemble`]).
pub struct PreparedJob {
    pub test: Test,
    pub system: crate::state::System,
    pub loading: LoadingParams,
    pub probe: Box<dyn Probe>,
    geometry: Geometry,
    compliance_per_gpa: f64,
    /// The bending E fit's force window (the scene's `bending.e_fit_from_n`/`e_fit_to_n`).
    e_fit_window_n: Option<[f64; 2]>,
    specimen: SpecimenStats,
    genesis_seconds: f64,
    /// The mass density scaling added (a fraction of the specimen's).
    added_mass: f64,
}

/// Adds the test's walls to a built specimen, sets the time step and makes its loading.
pub fn prepare(
    ls: &LoadedScene,
    test: Test,
    mut sys: crate::state::System,
    stats: SpecimenStats,
    quiet: bool,
    genesis_seconds: f64,
) -> Result<PreparedJob, JobError> {
    let s = &ls.scene;
    let added_mass;
    let (geometry, loading, probe): (Geometry, LoadingParams, Box<dyn Probe>) = match test {
        Test::Bending => {
            let g = bending::add_rollers(&mut sys, s.bending.span_m, s.bending.roller_radius_m, s.bending.roller_friction);
            if let Some(f) = s.bending.load_roller_friction {
                sys.walls[bending::LOAD_ROLLER].friction = f;
            }
            added_mass = prepare_time_step(ls, &mut sys)?;
            let lp = LoadingParams::downward(
                bending::LOAD_ROLLER,
                s.bending.speed_m_s,
                s.bending.sample_every,
                s.bending.stop_force_fraction,
                s.bending.max_deflection_m,
                quiet,
                &format!("bending {}", s.name),
            )
            .with_ramp(s.bending.ramp_travel_m)
            .with_drop_hold(s.bending.drop_hold_m)
            .with_section(g.mid_x_m);
            let probe = Box::new(bending::BendingProbe::new(&sys, &g));
            (Geometry::Bending(g), lp, probe)
        }
        Test::Compression => {
            let g = compression::add_platens(&mut sys, s.compression.platen_friction);
            added_mass = prepare_time_step(ls, &mut sys)?;
            let lp = LoadingParams::downward(
                compression::TOP_PLATEN,
                s.compression.speed_m_s,
                s.compression.sample_every,
                s.compression.stop_force_fraction,
                s.compression.max_strain * g.height_m,
                quiet,
                &format!("compression {}", s.name),
            )
            .with_ramp(s.compression.ramp_strain * g.height_m)
            .with_drop_hold(s.compression.drop_hold_strain * g.height_m);
            let probe = Box::new(compression::GaugeProbe::new(&sys, &g).map_err(JobError::Input)?);
            (Geometry::Compression(g), lp, probe)
        }
    };
    // the loop checks the stop rules and the cap once per sample: a sample longer than half the
    // cap would drive the wall far past it before the first check
    let speed = (loading.velocity[0].powi(2) + loading.velocity[1].powi(2)).sqrt();
    let per_sample = loading.sample_every as f64 * sys.settings.dt_s * speed;
    if per_sample > 0.5 * loading.max_travel_m {
        let field = match test {
            Test::Bending => "bending.sample_every",
            Test::Compression => "compression.sample_every",
        };
        return Err(JobError::Input(format!(
            "{field} = {}: one sample is {per_sample:.3e} m of travel at this time step ({:.3e} s), more than half the travel cap ({}), so the stop rules and the cap would be checked fewer than twice; sample more often",
            loading.sample_every,
            sys.settings.dt_s,
            test.travel_cap(s)
        )));
    }
    Ok(PreparedJob {
        test,
        system: sys,
        loading,
        probe,
        geometry,
        compliance_per_gpa: s.extensions.machine_compliance_per_gpa,
        e_fit_window_n: s.bending.e_fit_window_n(),
        specimen: stats,
        genesis_seconds,
        added_mass,
    })
}

/// A prepared job's measurements once its loading has run.
struct Finisher {
    test: Test,
    geometry: Geometry,
    compliance_per_gpa: f64,
    e_fit_window_n: Option<[f64; 2]>,
    specimen: SpecimenStats,
    genesis_seconds: f64,
    dt_s: f64,
    added_mass: f64,
}

impl Finisher {
    fn finish(self, run: LoadingRun, backend_name: String) -> JobOutput {
        let measured = match &self.geometry {
            Geometry::Bending(g) => Measured::Bending(bending::evaluate(&run, g, self.compliance_per_gpa, self.e_fit_window_n)),
            Geometry::Compression(g) => Measured::Compression(compression::evaluate(&run, g, self.compliance_per_gpa)),
        };
        JobOutput {
            test: self.test,
            measured,
            run,
            specimen: self.specimen,
            backend_name,
            dt_s: self.dt_s,
            added_mass: self.added_mass,
            genesis_seconds: self.genesis_seconds,
            strength_use: None,
        }
    }
}

impl PreparedJob {
    fn split(self) -> (crate::state::System, LoadingParams, Box<dyn Probe>, Finisher) {
        let dt_s = self.system.settings.dt_s;
        (
            self.system,
            self.loading,
            self.probe,
            Finisher {
                test: self.test,
                geometry: self.geometry,
                compliance_per_gpa: self.compliance_per_gpa,
                e_fit_window_n: self.e_fit_window_n,
                specimen: self.specimen,
                genesis_seconds: self.genesis_seconds,
                dt_s,
                added_mass: self.added_mass,
            },
        )
    }

    /// Runs the loading on a solver made by `factory` and measures the curve.
    pub fn run(self, factory: &SolverFactory) -> Result<JobOutput, JobError> {
        let (sys, lp, probe, fin) = self.split();
        let mut solver = factory(sys)?;
        let run = run_loading(solver.as_mut(), lp, probe)?;
        let mut out = fin.finish(run, solver.backend_name());
        out.strength_use = solver.strength_use();
        Ok(out)
    }
}

/// Where and how often a checkpointed job saves its state ([`run_job_checkpointed`]).
#[derive(Debug, Clone)]
pub struct CheckpointSettings {
    pub path: std::path::PathBuf,
    /// Steps between checkpoints (rounded up to whole samples; 0: none; None on a resume: the
    /// interval the checkpoint was written at).
    pub every_steps: Option<u64>,
    pub resume: bool,
    /// Return after this many checkpoints, as an interrupted run would (for tests).
    pub stop_after: Option<usize>,
}

/// The header a checkpoint of this job carries (and a resume must match); `prepared` gives the
/// specimen's fingerprint (None: left empty, for the checks before genesis).
pub fn checkpoint_header(
    ls: &LoadedScene,
    test: Test,
    resolution: Resolution,
    seed: u64,
    prepared: Option<&crate::state::System>,
) -> super::checkpoint::CheckpointHeader {
    use super::checkpoint::{json_hash, system_hash};
    super::checkpoint::CheckpointHeader {
        gpu_dem: env!("CARGO_PKG_VERSION").to_string(),
        build: super::checkpoint::build_id(),
        test: test.name().to_string(),
        scene_file: ls.path.display().to_string(),
        scene_hash: json_hash(&ls.scene),
        materials_hash: json_hash(&ls.materials),
        seed,
        resolution: resolution.name().to_string(),
        specimen_hash: prepared.map(system_hash).unwrap_or_default(),
        step: prepared.map_or(0, |p| p.step),
        every_steps: 0,
    }
}

/// [`run_job`] on the CPU path with checkpoints: writes the run's state to `ck.path` every
/// `ck.every_steps` steps and, with `ck.resume`, goes on from the state saved there. The
/// checkpoint is read and its header checked before genesis (all but the specimen's
/// fingerprint, which is checked once the specimen is built again: genesis and the preparation
/// are deterministic). The same curve and results as an uninterrupted run, bit for bit, and the
/// checkpoint left in place (remove it once the results are written). None when the run stopped
/// after `ck.stop_after` checkpoints.
pub fn run_job_checkpointed(
    ls: &LoadedScene,
    test: Test,
    resolution: Resolution,
    seed: u64,
    quiet: bool,
    ck: &CheckpointSettings,
) -> Result<Option<(JobOutput, Option<super::checkpoint::Resumed>)>, JobError> {
    let resume_from = if ck.resume {
        let saved = super::checkpoint::Checkpoint::read(&ck.path).map_err(JobError::Checkpoint)?;
        checkpoint_header(ls, test, resolution, seed, None).check_resume(&saved.header, false, &ck.path)?;
        Some(saved)
    } else {
        None
    };
    let every_steps = ck.every_steps.or(resume_from.as_ref().map(|c| c.header.every_steps)).unwrap_or(0);
    let job = build_and_prepare(ls, test, resolution, seed, quiet)?;
    let mut header = checkpoint_header(ls, test, resolution, seed, Some(&job.system));
    header.every_steps = every_steps;
    let plan = super::checkpoint::CheckpointPlan {
        path: ck.path.clone(),
        every_steps,
        resume_from,
        header,
        stop_after: ck.stop_after,
    };
    let (sys, lp, probe, fin) = job.split();
    let mut solver = CpuSolver::new(sys);
    let backend = crate::solver::Solver::backend_name(&solver);
    match super::checkpoint::run_loading_checkpointed(&mut solver, lp, probe, plan)? {
        super::checkpoint::Outcome::Finished(run, resumed) => Ok(Some((fin.finish(*run, backend), resumed))),
        super::checkpoint::Outcome::Interrupted(_) => Ok(None),
    }
}

/// Runs prepared jobs as the members of one GPU ensemble (all must sample at the same interval:
/// the same test of scenes that agree on its `sample_every`). One result per job, in order; see
/// [`crate::lab::run_loading_ensemble`] for how errors are attributed. Each result's
/// `run.wall_seconds` is the ensemble's wall time.
pub fn run_prepared_ensemble(ctx: std::sync::Arc<GpuContext>, jobs: Vec<PreparedJob>) -> Result<Vec<Result<JobOutput, JobError>>, JobError> {
    run_prepared_ensemble_with(ctx, jobs, GpuOptions::default())
}

/// [`run_prepared_ensemble`] with the ensemble's options.
pub fn run_prepared_ensemble_with(
    ctx: std::sync::Arc<GpuContext>,
    jobs: Vec<PreparedJob>,
    opts: GpuOptions,
) -> Result<Vec<Result<JobOutput, JobError>>, JobError> {
    let mut systems = Vec::new();
    let mut loadings = Vec::new();
    let mut finishers = Vec::new();
    for j in jobs {
        let (sys, lp, probe, fin) = j.split();
        systems.push(sys);
        loadings.push((lp, probe));
        finishers.push(fin);
    }
    let mut ens = GpuEnsemble::with_context(ctx, systems, opts)?;
    let name = format!("{} (ensemble of {})", ens.backend_name(), ens.len());
    let runs = run_loading_ensemble(&mut ens, loadings);
    Ok(runs
        .into_iter()
        .zip(finishers)
        .map(|(r, fin)| r.map(|run| fin.finish(run, name.clone())).map_err(JobError::from))
        .collect())
}

/// Runs a test on an already built specimen (calibration reuses specimens).
pub fn run_on_specimen(
    ls: &LoadedScene,
    test: Test,
    sys: crate::state::System,
    stats: SpecimenStats,
    factory: &SolverFactory,
    quiet: bool,
    genesis_seconds: f64,
) -> Result<JobOutput, JobError> {
    prepare(ls, test, sys, stats, quiet, genesis_seconds)?.run(factory)
}

/// Time step from the scene: fixed `solver.dt_s`, or safety x critical (with density scaling,
/// adding at most `solver.max_added_mass`). A fixed step above the specimen's critical step is an
/// error (it would blow up). Returns the mass density scaling added, as a fraction of the
/// specimen's total mass (0 when it is off or a fixed step is set).
pub fn prepare_time_step(ls: &LoadedScene, sys: &mut crate::state::System) -> Result<f64, JobError> {
    let v = &ls.scene.solver;
    if v.dt_s > 0.0 {
        let critical_s = sys.critical_time_step();
        if v.dt_s > critical_s {
            return Err(JobError::TimeStep {
                file: ls.path.display().to_string(),
                dt_s: v.dt_s,
                critical_s,
            });
        }
        sys.settings.dt_s = v.dt_s;
        Ok(0.0)
    } else {
        let before: f64 = sys.particles.mass.iter().sum();
        sys.set_time_step_limited(v.dt_safety, v.density_scaling, v.max_added_mass);
        let after: f64 = sys.particles.mass.iter().sum();
        Ok(if before > 0.0 { after / before - 1.0 } else { 0.0 })
    }
}
