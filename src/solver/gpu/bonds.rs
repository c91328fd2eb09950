//! Host side of `shaders/bonds.wgsl`: one thread per bonded pair, state in the bond buffer,
//! break events appended through an integer atomic counter. Bindings: params, members, pstate,
//! pprop, bond params, bond state, bond_out, events, ctl.

use super::{GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/bonds.wgsl");
pub const ENTRIES: &[&str] = &["bond_forces"];
pub const BINDINGS: u32 = 9;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "bonds", SOURCE, ENTRIES, BINDINGS)
}
