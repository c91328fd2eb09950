//! [`GpuSolver`] (one system, the [`Solver`] trait) and [`GpuEnsemble`] (many independent
//! systems advancing in the same dispatches, each with its own walls and readback).

use super::engine::Engine;
pub use super::engine::GpuOptions;
use super::{open_device, GpuContext};
use crate::solver::{Solver, SolverError};
use crate::state::{BreakEvent, System};
use std::sync::Arc;

/// The GPU solver of one system.
pub struct GpuSolver {
    pub engine: Engine,
    synced: bool,
    /// A download that failed in [`Solver::system`] (which cannot return it): the next
    /// [`Solver::advance`] returns it, so a run does not go on from a stale host state.
    download_error: Option<SolverError>,
}

impl GpuSolver {
    /// Opens the best adapter (hardware first, else software) and uploads the system.
    pub fn new(system: System) -> Result<GpuSolver, SolverError> {
        let ctx = Arc::new(open_device(false)?);
        Self::with_context(ctx, system, GpuOptions::default())
    }

    /// Uploads the system to an open device.
    pub fn with_context(ctx: Arc<GpuContext>, system: System, opts: GpuOptions) -> Result<GpuSolver, SolverError> {
        Ok(GpuSolver {
            engine: Engine::new(ctx, vec![system], opts)?,
            synced: true,
            download_error: None,
        })
    }
}

impl Solver for GpuSolver {
    fn advance(&mut self, n: u64) -> Result<(), SolverError> {
        if let Some(e) = self.download_error.take() {
            return Err(e);
        }
        // the system's blow-up or overflow stays in the engine (not taken), so every later
        // advance returns it again (the engine froze the system)
        if self.engine.members[0].failure.is_none() {
            self.synced = false;
            self.engine.advance(n)?;
        }
        match &self.engine.members[0].failure {
            Some(e) => Err(e.clone()),
            None => Ok(()),
        }
    }
    fn wall_forces(&mut self) -> Vec<[f64; 2]> {
        self.engine.members[0].wall_force.clone()
    }
    fn wall_positions(&mut self) -> Vec<[f64; 2]> {
        self.engine.members[0].wall_pos.clone()
    }
    fn set_wall_velocity(&mut self, wall: usize, v: [f64; 2]) {
        self.engine.set_wall_velocity(0, wall, v);
    }
    fn take_break_events(&mut self) -> Vec<BreakEvent> {
        std::mem::take(&mut self.engine.members[0].events)
    }
    fn system(&mut self) -> &System {
        if !self.synced {
            if let Err(e) = self.engine.download() {
                eprintln!("gpu download failed: {e}");
                self.download_error.get_or_insert(e);
            }
            self.synced = true;
        }
        &self.engine.members[0].sys
    }
    fn watch(&mut self, particles: &[usize]) {
        self.engine.set_watch(0, particles);
    }
    fn positions_of(&mut self, particles: &[usize]) -> Vec<[f64; 2]> {
        if self.engine.members[0].watch == particles {
            return self.engine.members[0].watch_pos.clone();
        }
        self.system().particles.positions_of(particles)
    }
    fn steps(&self) -> u64 {
        self.engine.members[0].sys.step
    }
    fn system_time(&self) -> f64 {
        self.engine.members[0].sys.time_s
    }
    fn backend_name(&self) -> String {
        self.engine.ctx.describe()
    }
}

/// Many independent systems (different seeds, compositions or parameter sets) advanced together.
pub struct GpuEnsemble {
    pub engine: Engine,
    synced: bool,
}

impl GpuEnsemble {
    pub fn new(systems: Vec<System>) -> Result<GpuEnsemble, SolverError> {
        let ctx = Arc::new(open_device(false)?);
        Self::with_context(ctx, systems, GpuOptions::default())
    }
    pub fn with_context(ctx: Arc<GpuContext>, systems: Vec<System>, opts: GpuOptions) -> Result<GpuEnsemble, SolverError> {
        Ok(GpuEnsemble {
            engine: Engine::new(ctx, systems, opts)?,
            synced: true,
        })
    }
    /// Number of members.
    pub fn len(&self) -> usize {
        self.engine.members.len()
    }
    pub fn is_empty(&self) -> bool {
        self.engine.members.is_empty()
    }
    /// Advances every member that is not frozen `n` steps (each with its own time step). An
    /// error is the device's, for all members; a member's own blow-up or contact-slot overflow
    /// freezes that member alone and waits in [`GpuEnsemble::take_failure`].
    pub fn advance(&mut self, n: u64) -> Result<(), SolverError> {
        self.synced = false;
        self.engine.advance(n)
    }
    /// Member `m`'s own failure in the advances since the last call (it is frozen since).
    pub fn take_failure(&mut self, m: usize) -> Option<SolverError> {
        self.engine.take_failure(m)
    }
    /// Lets member `m` rest (see `Engine::freeze`): a member whose test has ended stops costing
    /// the others' dispatches its work.
    pub fn freeze(&mut self, m: usize) {
        self.engine.freeze(m);
    }
    /// Force on each wall of member `m` in the last step, N.
    pub fn wall_forces(&self, m: usize) -> Vec<[f64; 2]> {
        self.engine.members[m].wall_force.clone()
    }
    pub fn wall_positions(&self, m: usize) -> Vec<[f64; 2]> {
        self.engine.members[m].wall_pos.clone()
    }
    pub fn set_wall_velocity(&mut self, m: usize, wall: usize, v: [f64; 2]) {
        self.engine.set_wall_velocity(m, wall, v);
    }
    /// Break events of member `m` since the last call (bond and particle indices are the member's own).
    pub fn take_break_events(&mut self, m: usize) -> Vec<BreakEvent> {
        std::mem::take(&mut self.engine.members[m].events)
    }
    /// Watches particles of member `m` (see [`Solver::watch`]).
    pub fn watch(&mut self, m: usize, particles: &[usize]) {
        self.engine.set_watch(m, particles);
    }
    /// Positions of particles of member `m`: read back with the walls when they are its watched
    /// ones, otherwise from a download.
    pub fn positions_of(&mut self, m: usize, particles: &[usize]) -> Result<Vec<[f64; 2]>, SolverError> {
        if self.engine.members[m].watch == particles {
            return Ok(self.engine.members[m].watch_pos.clone());
        }
        Ok(self.system(m)?.particles.positions_of(particles))
    }
    /// Member `m`'s state, downloaded.
    pub fn system(&mut self, m: usize) -> Result<&System, SolverError> {
        if !self.synced {
            self.engine.download()?;
            self.synced = true;
        }
        Ok(&self.engine.members[m].sys)
    }
    pub fn steps(&self) -> u64 {
        self.engine.steps()
    }
    pub fn backend_name(&self) -> String {
        self.engine.ctx.describe()
    }
}
