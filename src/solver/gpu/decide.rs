//! Host side of `shaders/decide.wgsl`: the per-step rebuild decision and indirect arguments.
//! Bindings: params, members, walls, ctl, args, args_full.

use super::{GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/decide.wgsl");
pub const ENTRIES: &[&str] = &["decide"];
pub const BINDINGS: u32 = 6;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "decide", SOURCE, ENTRIES, BINDINGS)
}
