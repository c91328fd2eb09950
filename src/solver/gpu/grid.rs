//! Host side of `shaders/grid.wgsl`: cell index per particle, per-cell counts (atomics), scatter
//! and the per-cell sort by particle index (the CPU's stable counting sort, `solver::grid`).
//! Bindings: params, members, pstate, pprop, cells (counts, then starts; followed by the scan's
//! upper levels), fill, cell_of, sorted.

use super::{GpuContext, Kernel, SolverError};

pub const SOURCE: &str = include_str!("../../../shaders/grid.wgsl");
pub const ENTRIES: &[&str] = &["clear_cells", "cell_count", "scatter", "cell_sort"];
pub const BINDINGS: u32 = 8;

pub fn kernel(ctx: &GpuContext) -> Result<Kernel, SolverError> {
    Kernel::new(ctx, "grid", SOURCE, ENTRIES, BINDINGS)
}

/// Grid of one member: origin (world, m), cell size, cells per row and column. The same formula
/// as `CellGrid::build` over the upload positions, widened by `margin` cells on each side.
pub fn member_grid(x: &[f64], y: &[f64], cell_m: f64, margin: usize) -> (f64, f64, usize, usize) {
    let (mut xmin, mut ymin, mut xmax, mut ymax) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for i in 0..x.len() {
        xmin = xmin.min(x[i]);
        xmax = xmax.max(x[i]);
        ymin = ymin.min(y[i]);
        ymax = ymax.max(y[i]);
    }
    if x.is_empty() {
        return (0.0, 0.0, 1, 1);
    }
    let nx = (((xmax - xmin) / cell_m).floor() as usize + 1).max(1) + 2 * margin;
    let ny = (((ymax - ymin) / cell_m).floor() as usize + 1).max(1) + 2 * margin;
    (xmin - margin as f64 * cell_m, ymin - margin as f64 * cell_m, nx, ny)
}
