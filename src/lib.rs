//! gpu-dem: a GPU-compute bonded-particle DEM engine (2D, PFC2D-style linear contacts, contact
//! bonds and parallel bonds) with a CPU reference path.
//!
//! Data flows one way: scene -> specimen -> solver (cpu | gpu) -> lab test -> measurements ->
//! outputs. See ARCHITECTURE.md.

pub mod calibrate;
pub mod cli;
pub mod lab;
pub mod material;
pub mod measured;
pub mod physics;
pub mod plot;
pub mod render;
pub mod report;
pub mod scene;
pub mod solver;
pub mod specimen;
pub mod state;
pub mod vtk;
