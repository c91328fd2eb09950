//! Host side of `shaders/watch.wgsl`: gathers the watched particles' state rows into a small
//! buffer after an advance (read back with the walls). Bindings: ps, watch_idx, watch_out.

use super::{GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/watch.wgsl");
pub const ENTRIES: &[&str] = &["gather_watch"];
pub const BINDINGS: u32 = 3;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "watch", SOURCE, ENTRIES, BINDINGS)
}
