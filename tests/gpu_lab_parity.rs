//! The lab tests on the GPU path against the CPU reference path at coarse resolution. Runs on
//! lavapipe in CI (no skipping there).
//!
//! Bonded-particle failure is chaotic: the f32 GPU forces and the f64 CPU forces round differently
//! and crack paths drift apart after the first breaks. E, read before the first break, is compared
//! per seed within 1%; strengths as stated per test. Compression runs faster than the quasi-static
//! default to keep lavapipe's share of the CI budget small: parity concerns the two backends on
//! the same problem, not rate effects.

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

/// Runs both backends on seeds `seeds`; asserts E within 1% per seed, broken-bond counts within
/// 10%, and the mean strength within `strength_tol`.
fn check(test: Test, sets: &[String], seeds: &[u64], strength_tol: f64) {
    let Some(ctx) = open_device_for_tests() else { return };
    let mut sc = 0.0;
    let mut sg = 0.0;
    for &seed in seeds {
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
    assert!(
        (sg - sc).abs() / sc < strength_tol,
        "{test:?}: mean strength gpu {} vs cpu {} MPa",
        sg / seeds.len() as f64,
        sc / seeds.len() as f64
    );
}

/// Compression at coarse resolution, two seeds: UCS within 1% (measured: -0.23% and +0.06%).
#[test]
fn coarse_compression_gpu_matches_cpu() {
    check(Test::Compression, &["compression.speed_m_s=0.4".into()], &[1, 2], 0.01);
}

/// Bending of a half-size coarse beam (15 x 3 mm, span 12.5 mm, 635 particles) at the
/// quasi-static default speed. E (read before the first break) agrees within 1%; the peak comes
/// after some 500 bond breaks whose order the rounding differences reshuffle, so single-specimen
/// TRS agrees only within a few percent (measured +4.1% for seed 1; 1.5% and 7.5% on the full
/// coarse beam at 0.8 m/s). The CPU path moves by +7.2% and +14.2% against itself when one particle
/// is shifted by one ulp (the ignored test below), so the bound here is 6%, and the 1% TRS
/// criterion stays open (docs/GPU.md).
#[test]
fn coarse_bending_gpu_matches_cpu() {
    let sets = [
        "bending.length_m=0.015",
        "bending.height_m=0.003",
        "bending.span_m=0.0125",
        "bending.roller_radius_m=0.0005",
    ];
    check(Test::Bending, &sets.map(String::from), &[1], 0.06);
}

/// How far the CPU path drifts from itself when one particle's position is moved by one ulp: the
/// yardstick for the bending-strength differences above. Run on demand:
/// `cargo test --release --test gpu_lab_parity -- --ignored --nocapture`.
#[test]
#[ignore]
fn cpu_bending_strength_under_a_one_ulp_perturbation() {
    use gpu_dem::lab::bending;
    use gpu_dem::specimen::{self, SpecimenShape};
    // GPU_DEM_CHAOS_FULL=1: the full coarse beam (30 x 6 mm) instead of the half-size one
    let sets: Vec<String> = if std::env::var("GPU_DEM_CHAOS_FULL").is_ok() {
        Vec::new()
    } else {
        [
            "bending.length_m=0.015",
            "bending.height_m=0.003",
            "bending.span_m=0.0125",
            "bending.roller_radius_m=0.0005",
        ]
        .map(String::from)
        .to_vec()
    };
    let ls = load_scene("coX100", &sets, None).unwrap();
    let seeds: &[u64] = if sets.is_empty() { &[1] } else { &[1, 2] };
    for &seed in seeds {
        let sp = specimen::build(&ls, SpecimenShape::Bending, Resolution::Coarse, seed).unwrap();
        let base = job::run_on_specimen(&ls, Test::Bending, sp.system.clone(), sp.stats.clone(), &job::cpu_factory, true, 0.0).unwrap();
        let mut sys = sp.system.clone();
        let k = sys.particles.len() / 2;
        sys.particles.x[k] = f64::from_bits(sys.particles.x[k].to_bits() + 1);
        let pert = job::run_on_specimen(&ls, Test::Bending, sys, sp.stats.clone(), &job::cpu_factory, true, 0.0).unwrap();
        let (a, b) = (base.measured.strength_mpa(), pert.measured.strength_mpa());
        eprintln!(
            "seed {seed}: TRS {a:.2} MPa, one ulp moved: {b:.2} MPa ({:+.2}%); E {:.3} vs {:.3} GPa",
            100.0 * (b - a) / a,
            base.measured.e_gpa(),
            pert.measured.e_gpa()
        );
        let _ = bending::LOAD_ROLLER;
    }
}
