//! Solvers: the CPU reference path (`cpu`) and the WGSL/wgpu path (`gpu`), behind one trait.

pub mod cpu;
pub mod gpu;
pub mod grid;

use crate::state::{BreakEvent, System};

/// The likely cause every blow-up error names (both backends and the lab loop).
pub const BLOW_UP_CAUSE: &str =
    "time step too large for the stiffest contact (check solver.dt_s, solver.dt_safety, solver.density_scaling), or an initial overlap too large";

/// Errors a run can stop with.
#[derive(Debug, Clone, thiserror::Error)]
pub enum SolverError {
    #[error("numerical blow-up at step {step}: {what}. Likely cause: {cause}")]
    BlowUp { step: u64, what: String, cause: String },
    #[error("GPU backend: {0}")]
    Gpu(String),
}

/// What both backends offer: advance, read back wall forces and break events, move walls.
pub trait Solver {
    /// Advances `n` steps.
    fn advance(&mut self, n: u64) -> Result<(), SolverError>;
    /// Force each wall received from the particles during the last step, N (per unit thickness).
    fn wall_forces(&mut self) -> Vec<[f64; 2]>;
    /// Current reference position of each wall (line point or roller centre), m.
    fn wall_positions(&mut self) -> Vec<[f64; 2]>;
    /// Sets a wall's velocity, m/s.
    fn set_wall_velocity(&mut self, wall: usize, v: [f64; 2]);
    /// Break events since the last call, in the order they happened.
    fn take_break_events(&mut self) -> Vec<BreakEvent>;
    /// The full state (downloaded from the device where needed).
    fn system(&mut self) -> &System;
    /// Asks for the positions of `particles` after every advance (a lab probe's particles): the
    /// GPU path then gathers and reads back only those with the walls. Call it while the state
    /// is current (before the first advance, or right after [`Solver::system`]).
    fn watch(&mut self, _particles: &[usize]) {}
    /// Positions of `particles`, m: read back with the walls when they are the watched ones,
    /// otherwise from the full state.
    fn positions_of(&mut self, particles: &[usize]) -> Vec<[f64; 2]> {
        self.system().particles.positions_of(particles)
    }
    /// Steps taken so far.
    fn steps(&self) -> u64;
    /// Simulated time so far, s.
    fn system_time(&self) -> f64;
    /// Name of the backend and adapter, for reports.
    fn backend_name(&self) -> String;
    /// How close the run came to each bond strength, when the solver was asked to note it and
    /// noted it in every step (`CpuSolver::track_strength_use`); None otherwise.
    fn strength_use(&self) -> Option<crate::state::StrengthUse> {
        None
    }
}
