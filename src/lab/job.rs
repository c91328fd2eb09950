//! A lab test as one call: scene -> specimen -> solver -> loading -> measurements. Used by the
//! command line and by calibration (which runs thousands of these without writing files).

use super::{bending, compression, LoadingRun};
use crate::scene::{LoadedScene, Resolution};
use crate::solver::cpu::CpuSolver;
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
    pub genesis_seconds: f64,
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
    #[error("solver.dt_s = {dt_s:.3e} s (from {file} or --set) is above the critical time step {critical_s:.3e} s of this specimen (sqrt(m / k) of its stiffest particle): the run would blow up. Use a step at most the critical one, or leave solver.dt_s at 0 for solver.dt_safety x critical")]
    TimeStep { file: String, dt_s: f64, critical_s: f64 },
}

/// Makes a solver for a system on a backend.
pub type SolverFactory = dyn Fn(crate::state::System) -> Result<Box<dyn Solver>, crate::solver::SolverError>;

/// The CPU factory.
pub fn cpu_factory(sys: crate::state::System) -> Result<Box<dyn Solver>, crate::solver::SolverError> {
    Ok(Box::new(CpuSolver::new(sys)))
}

/// Runs one test of a scene at a resolution with a seed.
pub fn run_job(ls: &LoadedScene, test: Test, resolution: Resolution, seed: u64, factory: &SolverFactory, quiet: bool) -> Result<JobOutput, JobError> {
    let t0 = std::time::Instant::now();
    let shape = match test {
        Test::Bending => SpecimenShape::Bending,
        Test::Compression => SpecimenShape::Compression,
    };
    let sp = specimen::build_with_progress(ls, shape, resolution, seed, quiet)?;
    let genesis_seconds = t0.elapsed().as_secs_f64();
    run_on_specimen(ls, test, sp.system, sp.stats, factory, quiet, genesis_seconds)
}

/// Runs a test on an already built specimen (calibration reuses specimens).
pub fn run_on_specimen(
    ls: &LoadedScene,
    test: Test,
    mut sys: crate::state::System,
    stats: SpecimenStats,
    factory: &SolverFactory,
    quiet: bool,
    genesis_seconds: f64,
) -> Result<JobOutput, JobError> {
    let s = &ls.scene;
    let compliance = s.extensions.machine_compliance_per_gpa;
    match test {
        Test::Bending => {
            let g = bending::add_rollers(&mut sys, s.bending.span_m, s.bending.roller_radius_m, s.bending.roller_friction);
            prepare_time_step(ls, &mut sys)?;
            let dt = sys.settings.dt_s;
            let mut solver = factory(sys)?;
            let run = bending::run(
                solver.as_mut(),
                &g,
                s.bending.speed_m_s,
                s.bending.sample_every,
                s.bending.stop_force_fraction,
                s.bending.max_deflection_m,
                quiet,
                &format!("bending {}", s.name),
            )?;
            let m = bending::evaluate(&run, &g, compliance);
            Ok(JobOutput {
                test,
                measured: Measured::Bending(m),
                run,
                specimen: stats,
                backend_name: solver.backend_name(),
                dt_s: dt,
                genesis_seconds,
            })
        }
        Test::Compression => {
            let g = compression::add_platens(&mut sys, s.compression.platen_friction);
            prepare_time_step(ls, &mut sys)?;
            let dt = sys.settings.dt_s;
            let mut solver = factory(sys)?;
            let run = compression::run(
                solver.as_mut(),
                &g,
                s.compression.speed_m_s,
                s.compression.sample_every,
                s.compression.stop_force_fraction,
                s.compression.max_strain * g.height_m,
                quiet,
                &format!("compression {}", s.name),
            )?;
            let m = compression::evaluate(&run, &g, compliance);
            Ok(JobOutput {
                test,
                measured: Measured::Compression(m),
                run,
                specimen: stats,
                backend_name: solver.backend_name(),
                dt_s: dt,
                genesis_seconds,
            })
        }
    }
}

/// Time step from the scene: fixed `solver.dt_s`, or safety x critical (with density scaling).
/// A fixed step above the specimen's critical step is an error (it would blow up).
pub fn prepare_time_step(ls: &LoadedScene, sys: &mut crate::state::System) -> Result<(), JobError> {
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
    } else {
        sys.set_time_step(v.dt_safety, v.density_scaling);
    }
    Ok(())
}
