//! The bending and compression tests to failure at coarse resolution, at the default loading
//! speeds and at half of them (run side by side, one thread each; the half-speed beam, the longest
//! run, on two, so that it does not finish alone on one core after the others):
//! - quasi-static: halving the speed changes TRS and UCS by less than 2%;
//! - the coX100 beam peaks, breaks near mid-span with a crack that starts on the tensile (bottom)
//!   side, tensile breaks dominate, and the crack-pattern image is not blank.

use gpu_dem::lab::job::{self, Test};
use gpu_dem::physics::BreakMode;
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::state::BondPart;

/// The coX100 job on `threads` CPU threads (the results do not depend on the thread count:
/// tests/determinism.rs).
fn run(test: Test, sets: &[String], threads: usize) -> job::JobOutput {
    let ls = load_scene("coX100", sets, None).unwrap();
    let solver = move |sys: gpu_dem::state::System| -> Result<Box<dyn gpu_dem::solver::Solver>, gpu_dem::solver::SolverError> {
        Ok(Box::new(CpuSolver::with_threads(sys, Some(threads))))
    };
    job::run_job(&ls, test, Resolution::Coarse, 1, &solver, true).unwrap()
}

#[test]
fn coarse_bending_and_compression_are_quasi_static_and_break_as_a_lab_would_see() {
    let ls = load_scene("coX100", &[], None).unwrap();
    let vb = ls.scene.bending.speed_m_s;
    let vc = ls.scene.compression.speed_m_s;
    let (b1, b2, c1, c2) = std::thread::scope(|s| {
        let h1 = s.spawn(|| run(Test::Bending, &[], 1));
        let h2 = s.spawn(|| run(Test::Bending, &[format!("bending.speed_m_s={}", vb / 2.0)], 2));
        let c1 = run(Test::Compression, &[], 1);
        let c2 = run(Test::Compression, &[format!("compression.speed_m_s={}", vc / 2.0)], 1);
        (h1.join().unwrap(), h2.join().unwrap(), c1, c2)
    });
    let (t1, t2) = (b1.measured.strength_mpa(), b2.measured.strength_mpa());
    let (u1, u2) = (c1.measured.strength_mpa(), c2.measured.strength_mpa());
    eprintln!(
        "TRS {t1:.1} MPa at {vb} m/s, {t2:.1} MPa at {} m/s; UCS {u1:.1} at {vc}, {u2:.1} at {}",
        vb / 2.0,
        vc / 2.0
    );
    assert!(
        (t1 - t2).abs() / t2 < 0.02,
        "TRS changes {:.2}% when the roller speed halves",
        100.0 * (t1 - t2) / t2
    );
    assert!(
        (u1 - u2).abs() / u2 < 0.02,
        "UCS changes {:.2}% when the platen speed halves",
        100.0 * (u1 - u2) / u2
    );

    // the beam at the default speed
    let r = &b1.run;
    assert!(r.peak_index > 0 && r.peak_index < r.curve.len() - 1, "no peak inside the curve");
    assert_eq!(r.stop, gpu_dem::lab::StopReason::ForceDrop);
    let tensile = r.events.iter().filter(|e| e.mode == BreakMode::Tensile).count();
    let shear = r.events.len() - tensile;
    assert!(tensile > shear, "tensile {tensile} vs shear {shear}");
    // the macro-crack: parallel-bond breaks, near mid-span, the first ones on the bottom half
    let pb: Vec<_> = r.events.iter().filter(|e| e.part == BondPart::Parallel).collect();
    assert!(pb.len() >= 5, "only {} parallel bonds broke", pb.len());
    let mid = 0.5 * ls.scene.bending.length_m;
    let mut xs: Vec<f64> = pb.iter().map(|e| e.x_m).collect();
    xs.sort_by(|a, b| a.total_cmp(b));
    let median = xs[xs.len() / 2];
    assert!(
        (median - mid).abs() < 0.1 * ls.scene.bending.span_m,
        "crack at x = {median} m, mid-span {mid} m"
    );
    let h = ls.scene.bending.height_m;
    let first: Vec<f64> = pb.iter().take(3).map(|e| e.y_m).collect();
    assert!(
        first.iter().all(|&y| y < 0.5 * h),
        "first parallel-bond breaks at heights {first:?} (tensile side is y < {})",
        0.5 * h
    );
    // the crack-pattern image shows the breaks
    let dir = std::env::temp_dir().join(format!("gpu-dem-crack-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("crack_end.png");
    gpu_dem::render::crack_png(&r.end_system, &r.events, &path, "coX100 coarse").unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    let red = gpu_dem::render::break_colour(BreakMode::Tensile, BondPart::Parallel);
    let n_red = img.pixels().filter(|p| p.0 == red).count();
    assert!(n_red > 100, "the crack is not visible: {n_red} pixels of the parallel-bond tensile colour");
    // E from the linear part of the curve is positive and finite
    assert!(b1.measured.e_gpa() > 0.0 && b1.measured.e_gpa().is_finite());
    assert!(c1.measured.e_gpa() > 0.0 && c1.measured.e_gpa().is_finite());
}
