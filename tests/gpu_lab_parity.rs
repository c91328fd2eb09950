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
use gpu_dem::solver::gpu::{open_device_for_tests, GpuOptions};

fn both(test: Test, sets: &[String], seed: u64, ctx: &std::sync::Arc<gpu_dem::solver::gpu::GpuContext>) -> (job::JobOutput, job::JobOutput) {
    let ls = load_scene("coX100", sets, None).unwrap();
    let gpu = job::gpu_factory(ctx.clone());
    let g = job::run_job(&ls, test, Resolution::Coarse, seed, gpu.as_ref(), true).unwrap();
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

/// Bending of a half-size coarse beam (15 x 3 mm, span 12.5 mm, 635 particles) at 0.4 m/s (like
/// the compression above: the two backends on the same problem; a quarter of the steps of the
/// quasi-static 0.1 m/s). E (read before the first break) agrees within 1%; the peak comes
/// after some 500 bond breaks whose order the rounding differences reshuffle, so single-specimen
/// TRS agrees only within a few percent (measured -1.2% for seed 1 at 0.4 m/s, +4.1% at 0.1 m/s;
/// 1.5% and 7.5% on the full coarse beam at 0.8 m/s). The CPU path moves by +7.2% and +14.2%
/// against itself when one particle is shifted by one ulp (the ignored test below), so the bound
/// here is 6%, and the 1% TRS criterion stays open (docs/GPU.md).
#[test]
fn coarse_bending_gpu_matches_cpu() {
    let sets = [
        "bending.length_m=0.015",
        "bending.height_m=0.003",
        "bending.span_m=0.0125",
        "bending.roller_radius_m=0.0005",
        "bending.speed_m_s=0.4",
    ];
    check(Test::Bending, &sets.map(String::from), &[1], 0.06);
}

/// How far the CPU path drifts from itself when one particle's position is moved by one ulp: the
/// yardstick for the bending-strength differences above. Run on demand:
/// `cargo test --release --test suite gpu_lab_parity:: -- --ignored --nocapture`.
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

/// A GPU ensemble of lab specimens gives each member its solo GPU run bit for bit: the same load
/// curve, break events and measurements, although the members stop at different steps (a member
/// that has stopped rests while the others go on). The calibration evaluator on GPU ensembles
/// returns the same values and caches them.
#[test]
fn ensemble_lab_members_equal_solo_gpu_runs() {
    use gpu_dem::calibrate::eval::{small_specimen_sets, Case, EvalSettings, Evaluator};
    use gpu_dem::calibrate::params::ParamSet;
    use gpu_dem::measured::Property;
    use gpu_dem::specimen::{self, SpecimenShape};
    let Some(ctx) = open_device_for_tests() else { return };
    let mut sets = small_specimen_sets();
    sets.push("compression.speed_m_s=0.4".into());
    let ls = load_scene("coX95wc5", &sets, None).unwrap();
    let prepared = |seed: u64| {
        let sp = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, seed).unwrap();
        job::prepare(&ls, Test::Compression, sp.system, sp.stats, true, 0.0).unwrap()
    };
    let gpu = job::gpu_factory(ctx.clone());
    let seeds = [1u64, 2];
    let solo: Vec<job::JobOutput> = seeds.iter().map(|&s| prepared(s).run(gpu.as_ref()).unwrap()).collect();
    let ens = job::run_prepared_ensemble(ctx.clone(), seeds.iter().map(|&s| prepared(s)).collect()).unwrap();
    for (k, (e, s)) in ens.iter().zip(&solo).enumerate() {
        let e = e.as_ref().unwrap();
        eprintln!(
            "member {k}: UCS {:.3} MPa, E {:.3} GPa, {} steps, {} breaks ({})",
            e.measured.strength_mpa(),
            e.measured.e_gpa(),
            e.run.steps,
            e.run.events.len(),
            e.backend_name
        );
        assert!(e.backend_name.contains("ensemble of 2"), "{}", e.backend_name);
        assert!(e.run.curve == s.run.curve, "member {k}: load curve differs from its solo run");
        assert!(e.run.events == s.run.events, "member {k}: break events differ from its solo run");
        assert_eq!(e.run.stop, s.run.stop);
        assert_eq!(e.measured.strength_mpa(), s.measured.strength_mpa());
        assert_eq!(e.measured.e_gpa(), s.measured.e_gpa());
    }
    let steps: Vec<u64> = solo.iter().map(|s| s.run.steps).collect();
    assert_ne!(
        steps[0], steps[1],
        "the members should stop at different steps for this test to exercise resting"
    );
    // without snapshots (the calibration's jobs): the same curves, and the ensemble downloads the
    // state only for the checks of particle speed and energy (every 200 samples) and for the
    // energy check at each member's stop, not for peaks and ends
    let mut systems = Vec::new();
    let mut loadings = Vec::new();
    for &seed in &seeds {
        let job::PreparedJob {
            system, mut loading, probe, ..
        } = prepared(seed);
        loading.snapshots = false;
        systems.push(system);
        loadings.push((loading, probe));
    }
    let mut plain = gpu_dem::solver::gpu::GpuEnsemble::with_context(ctx.clone(), systems, GpuOptions::default()).unwrap();
    let runs = gpu_dem::lab::run_loading_ensemble(&mut plain, loadings);
    let mut samples = 0;
    for (k, (r, s)) in runs.iter().zip(&solo).enumerate() {
        let r = r.as_ref().unwrap();
        assert!(r.curve == s.run.curve, "member {k} without snapshots: load curve differs from its solo run");
        samples = samples.max(r.curve.len() - 1);
    }
    eprintln!("without snapshots: {} downloads in {samples} samples", plain.engine.downloads);
    assert!(
        plain.engine.downloads <= samples / 200 + seeds.len(),
        "{} downloads in {samples} samples",
        plain.engine.downloads
    );
    // the evaluator on GPU ensembles
    let ev = Evaluator::new(
        ls.clone(),
        ls.materials.clone(),
        EvalSettings::new(Resolution::Coarse, seeds.to_vec(), 1).on_gpu(ctx, 8),
    )
    .unwrap();
    let case = Case {
        name: "CoX95-WC5".into(),
        composition: ls.scene.composition,
        properties: vec![Property::Ucs, Property::E],
    };
    let point = [ParamSet::new(ls.materials.clone())];
    let r = ev.evaluate(&point, std::slice::from_ref(&case));
    let ucs: Vec<f64> = solo.iter().map(|s| s.measured.strength_mpa()).collect();
    let e: Vec<f64> = solo.iter().map(|s| s.measured.e_gpa()).collect();
    assert_eq!(r[0][0].properties[&Property::Ucs].values, ucs);
    assert_eq!(r[0][0].properties[&Property::E].values, e);
    assert_eq!(ev.simulations(), 2);
    ev.evaluate(&point, &[case]);
    assert_eq!(ev.simulations(), 2, "a second evaluation of the same point is a cache hit");
}

/// `predict --backend gpu` runs its specimens as a GPU ensemble, says so in its output, and
/// predicts within 2% of the CPU path (small coarse blocks, two seeds; compression parity above).
#[test]
fn predict_runs_on_gpu_ensembles() {
    if open_device_for_tests().is_none() {
        return;
    }
    // a temporary folder, not cargo's target folder, which a copied suite does not have
    let dir = std::env::temp_dir().join(format!("gpu-dem-predict-gpu-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let run = |backend: &str| -> serde_json::Value {
        let out = dir.join(format!("{backend}.json"));
        let mut cmd = std::process::Command::new(crate::common::gpu_dem_exe());
        cmd.args([
            "predict",
            "--materials",
            "scenes/materials.ron",
            "--composition",
            "cox=100",
            "--properties",
            "ucs",
        ])
        .args(["--seeds", "2", "--backend", backend, "--quiet", "--out"])
        .arg(&out);
        for s in gpu_dem::calibrate::eval::small_specimen_sets() {
            cmd.arg("--set").arg(s);
        }
        let st = cmd.output().unwrap();
        assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
        let text = String::from_utf8_lossy(&st.stdout).to_string();
        eprintln!("{text}");
        if backend == "gpu" {
            assert!(text.contains("ensembles of up to 256"), "{text}");
        }
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap()
    };
    let g = run("gpu");
    let c = run("cpu");
    let _ = std::fs::remove_dir_all(&dir);
    assert!(g["settings"]["backend"].as_str().unwrap().starts_with("gpu"), "{}", g["settings"]);
    assert_eq!(c["settings"]["backend"], "cpu");
    let (ug, uc) = (g["properties"][0]["mean"].as_f64().unwrap(), c["properties"][0]["mean"].as_f64().unwrap());
    assert!((ug - uc).abs() / uc < 0.02, "UCS gpu {ug} cpu {uc} MPa");
}
