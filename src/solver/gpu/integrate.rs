//! Host side of `shaders/integrate.wgsl`: per-particle gather in fixed order, wall contacts,
//! leapfrog with local damping. Bindings: params, members, pstate, pprop, bond_off, bond_ent,
//! bond_out, pcount, in_ref, slot_out, walls, wall_vel, wstate, ctl.

use super::{GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/integrate.wgsl");
pub const ENTRIES: &[&str] = &["integrate"];
pub const BINDINGS: u32 = 14;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "integrate", SOURCE, ENTRIES, BINDINGS)
}
