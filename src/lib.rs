//! gpu-dem: a GPU-compute bonded-particle DEM engine (2D, PFC2D-style linear contacts, contact
//! bonds and parallel bonds) with a CPU reference path.
//!
//! Data flows one way: scene -> specimen -> solver (cpu | gpu) -> lab test -> measurements ->
//! outputs. See ARCHITECTURE.md.

// Range checks are written `!(x > 0.0)` on purpose: they reject NaN too. Kernels and laws take
// their physical arguments one by one (as their WGSL mirrors do), and index loops over several
// parallel arrays read better than zipped iterators.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::too_many_arguments, clippy::needless_range_loop)]

pub mod calibrate;
pub mod cli;
pub mod diagnose;
pub mod lab;
pub mod material;
pub mod measured;
pub mod physics;
pub mod plot;
pub mod progress;
pub mod render;
pub mod report;
pub mod scene;
pub mod solver;
pub mod specimen;
pub mod state;
pub mod vtk;
