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

/// The suite's tests run side by side (three test threads on the CI's two cores), and a CPU
/// solver's default team has one thread per core, whose threads meet at barriers three times a
/// step: with the cores taken by the other tests, a team's thread waits at each barrier for its
/// partner to be scheduled (a coarse checkpoint test beside two busy loops: 74.7 s wall and 33.0 s
/// of CPU with the default team, 24.3 s and 15.5 s with one thread). So, before `main`, the
/// global rayon pool of this binary (and of the commands its tests start) gets one thread unless
/// `RAYON_NUM_THREADS` is set. Tests that need a team or a pool give its size explicitly
/// (`CpuSolver::with_threads`, the evaluator's and the rate study's threads).
#[cfg(target_os = "linux")]
#[used]
#[unsafe(link_section = ".init_array")]
static ONE_THREAD_PER_SOLVER: extern "C" fn() = {
    extern "C" fn one_thread_per_solver() {
        if std::env::var_os("RAYON_NUM_THREADS").is_none() {
            // SAFETY: this runs before `main`, while the process has no other thread
            unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") };
        }
    }
    one_thread_per_solver
};

#[cfg(target_os = "linux")]
#[test]
fn the_suites_solvers_default_to_the_threads_rayon_num_threads_names() {
    let want: usize = std::env::var("RAYON_NUM_THREADS").expect("set before main").parse().expect("a thread count");
    // 0 is rayon's "one per core"
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    assert_eq!(rayon::current_num_threads(), if want == 0 { cores } else { want });
}
