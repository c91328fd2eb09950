//! The integration tests, one module per file beside this one, built as a single test binary:
//! one link instead of fifteen, and the tests of all files share one pool of test threads, so a
//! long test of one file overlaps the tests of the others instead of running after them.
//!
//! One file: `cargo test --release --test suite diagnose::`; one test:
//! `cargo test --release --test suite diagnose::finds_machine_compliance -- --exact`.

mod common;

mod calibrate;
mod calibrate_cli;
mod checkpoint;
mod determinism;
mod diagnose;
mod extensions;
mod genesis;
mod gpu_lab_parity;
mod gpu_parity;
mod gpu_shaders;
mod lab_elastic;
mod lab_failure;
mod lattice;
mod outputs;
mod physics_laws;
mod scene_errors;
