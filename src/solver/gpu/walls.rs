//! Host side of `shaders/walls.wgsl`: fixed-order reduction of the wall forces (one workgroup
//! per wall) and wall motion. Bindings: params, members, walls, wall_vel, wstate.

use super::{GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/walls.wgsl");
pub const ENTRIES: &[&str] = &["wall_reduce"];
pub const BINDINGS: u32 = 5;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "walls", SOURCE, ENTRIES, BINDINGS)
}
