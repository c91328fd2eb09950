//! The lab tests on the GPU path against the CPU reference path at coarse resolution: TRS, UCS and
//! E agree within 1%, broken-bond counts are close. Runs on lavapipe in CI (no skipping there).
//!
//! Bonded-particle failure is chaotic: the f32 GPU forces and the f64 CPU forces round differently,
//! crack paths drift apart after the first breaks, and one specimen's peak can differ by about 1.5%
//! (measured at 0.8 m/s, seed 1). The strength is therefore compared as the mean over two seeds,
//! which halves the variance of that drift; E, read before the first break, is compared per seed.
//! The loading speeds are faster than the quasi-static defaults to keep lavapipe's share of the
//! CI budget small: parity concerns the two backends on the same problem, not rate effects.

use gpu_dem::lab::job::{self, Test};
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::solver::gpu::{open_device_for_tests, GpuOptions, GpuSolver};

fn both(test: Test, sets: &[String], seed: u64, ctx: &std::sync::Arc<gpu_dem::solver::gpu::GpuContext>) -> (job::JobOutput, job::JobOutput) {
    let ls = load_scene("coX100", sets, None).unwrap();
    let c = ctx.clone();
    let gpu = move |sys: gpu_dem::state::System| -> Result<Box<dyn gpu_dem::solver::Solver>, gpu_dem::solver::SolverError> {
        Ok(Box::new(GpuSolver::with_context(c.clone(), sys, GpuOptions::default())?))
    };
    let g = job::run_job(&ls, test, Resolution::Coarse, seed, &gpu, true).unwrap();
    let c = job::run_job(&ls, test, Resolution::Coarse, seed, &job::cpu_factory, true).unwrap();
    (c, g)
}

fn check(test: Test, sets: &[String]) {
    let Some(ctx) = open_device_for_tests() else { return };
    let mut sc = 0.0;
    let mut sg = 0.0;
    for seed in [1, 2] {
        let (c, g) = both(test, sets, seed, &ctx);
        let (ec, eg) = (c.measured.e_gpa(), g.measured.e_gpa());
        let (bc, bg) = (c.run.events.len() as f64, g.run.events.len() as f64);
        eprintln!(
            "{test:?} seed {seed}: strength cpu {:.2} gpu {:.2} MPa; E cpu {ec:.3} gpu {eg:.3} GPa; broken cpu {bc} gpu {bg}; backend {}",
            c.measured.strength_mpa(),
            g.measured.strength_mpa(),
            g.backend_name
        );
        assert!(g.backend_name.starts_with("gpu"), "{}", g.backend_name);
        assert!((eg - ec).abs() / ec < 0.01, "{test:?} seed {seed}: E {eg} vs {ec}");
        assert!((bg - bc).abs() / bc < 0.1, "{test:?} seed {seed}: broken bonds {bg} vs {bc}");
        sc += c.measured.strength_mpa();
        sg += g.measured.strength_mpa();
    }
    assert!((sg - sc).abs() / sc < 0.01, "{test:?}: mean strength gpu {} vs cpu {} MPa", sg / 2.0, sc / 2.0);
}

#[test]
fn coarse_compression_gpu_matches_cpu() {
    check(Test::Compression, &["compression.speed_m_s=0.4".into()]);
}

#[test]
fn coarse_bending_gpu_matches_cpu() {
    check(Test::Bending, &["bending.speed_m_s=0.8".into()]);
}
