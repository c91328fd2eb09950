//! Calibration-style batches of lab tests: M specimens of one test (CoX100, coarse, seeds 1..M)
//! run three ways, in one process on one machine:
//! 1. the CPU path as the calibration evaluator runs it: one single-threaded `CpuSolver` per
//!    specimen, specimens in parallel on all cores;
//! 2. the GPU path one specimen after another (`GpuSolver`);
//! 3. one GPU ensemble: all M specimens advance in the same dispatches (`run_prepared_ensemble`).
//!
//! Prints wall seconds, the ratios, and the ensemble's useful share of member-steps (members that
//! stopped are frozen until the last one stops: their threads return at once). Specimens are built before the timing; the jobs keep no
//! peak and end snapshots, as the calibration's. On a machine
//! without a GPU the adapter is lavapipe (Vulkan on the CPU): figures there are correctness
//! figures, not GPU performance.
//!
//! It also runs the ensemble a second time with the stopped members integrated on instead of
//! frozen (`GpuOptions::rest_stopped = false`) and prints the two times.
//!
//! Run: `cargo bench --bench ensemble_lab`. `ENSEMBLE_LAB_M` (default 8), `ENSEMBLE_LAB_TEST`
//! (`compression`, default, or `bending`), `ENSEMBLE_LAB_SPEED` (m/s, default 0.4),
//! `ENSEMBLE_LAB_SKIP_SOLO` (set: no one-at-a-time GPU runs).

use gpu_dem::lab::job::{self, PreparedJob, Test};
use gpu_dem::scene::{load_scene, LoadedScene, Resolution};
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::solver::gpu::open_device;
use gpu_dem::specimen::{self, SpecimenShape};
use rayon::prelude::*;
use std::sync::Arc;
use std::time::Instant;

fn env<T: std::str::FromStr>(k: &str, d: T) -> T {
    std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(d)
}

fn main() {
    let m: usize = env("ENSEMBLE_LAB_M", 8);
    let speed: f64 = env("ENSEMBLE_LAB_SPEED", 0.4);
    let test = match std::env::var("ENSEMBLE_LAB_TEST").as_deref() {
        Ok("bending") => Test::Bending,
        _ => Test::Compression,
    };
    let (shape, key) = match test {
        Test::Bending => (SpecimenShape::Bending, "bending"),
        Test::Compression => (SpecimenShape::Compression, "compression"),
    };
    let ls: LoadedScene = load_scene("coX100", &[format!("{key}.speed_m_s={speed}")], None).expect("scene (run from the repo root)");
    let specimens: Vec<specimen::Specimen> = (1..=m as u64)
        .map(|s| specimen::build(&ls, shape, Resolution::Coarse, s).expect("specimen"))
        .collect();
    let prepared = |k: usize| -> PreparedJob {
        let sp = &specimens[k];
        let mut j = job::prepare(&ls, test, sp.system.clone(), sp.stats.clone(), true, 0.0).expect("prepare");
        // as the calibration's jobs: the values come from the curve, no peak and end snapshots
        j.loading.snapshots = false;
        j
    };
    let particles: usize = specimens.iter().map(|s| s.system.particles.len()).sum();
    let threads = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
    println!("{m} {key} specimens (CoX100, coarse, {speed} m/s), {particles} particles in all; {threads} CPU threads");

    let t = Instant::now();
    let cpu: Vec<job::JobOutput> = (0..m)
        .into_par_iter()
        .with_max_len(1)
        .map(|k| {
            let f = |sys: gpu_dem::state::System| -> Result<Box<dyn gpu_dem::solver::Solver>, gpu_dem::solver::SolverError> {
                Ok(Box::new(CpuSolver::with_threads(sys, Some(1))))
            };
            prepared(k).run(&f).expect("cpu run")
        })
        .collect();
    let t_cpu = t.elapsed().as_secs_f64();
    let steps: Vec<u64> = cpu.iter().map(|o| o.run.steps).collect();
    println!("cpu, {threads} specimens at a time: {t_cpu:.1} s; steps per specimen {steps:?}");

    let ctx = match open_device(false) {
        Ok(c) => Arc::new(c),
        Err(e) => {
            println!("no GPU adapter ({e}): GPU rows not measured");
            return;
        }
    };
    println!("adapter: {}", ctx.describe());
    let skip_solo = std::env::var("ENSEMBLE_LAB_SKIP_SOLO").is_ok();
    let t = Instant::now();
    let gpu = job::gpu_factory(ctx.clone());
    let solo: Vec<job::JobOutput> = if skip_solo {
        Vec::new()
    } else {
        (0..m).map(|k| prepared(k).run(gpu.as_ref()).expect("gpu run")).collect()
    };
    let t_solo = t.elapsed().as_secs_f64();
    if !skip_solo {
        println!("gpu, one specimen at a time: {t_solo:.1} s");
    }

    let t = Instant::now();
    let ens = job::run_prepared_ensemble(ctx.clone(), (0..m).map(prepared).collect()).expect("ensemble");
    let t_ens = t.elapsed().as_secs_f64();
    let ens: Vec<job::JobOutput> = ens.into_iter().map(|r| r.expect("member")).collect();
    // the same ensemble with the stopped members integrated on (their walls halted), as before
    // they were frozen: the same curves, and the time the frozen members save
    let t = Instant::now();
    let opts = gpu_dem::solver::gpu::GpuOptions {
        rest_stopped: false,
        ..Default::default()
    };
    let on = job::run_prepared_ensemble_with(ctx.clone(), (0..m).map(prepared).collect(), opts).expect("ensemble");
    let t_on = t.elapsed().as_secs_f64();
    let on: Vec<job::JobOutput> = on.into_iter().map(|r| r.expect("member")).collect();
    let same_on = ens.iter().zip(&on).all(|(e, s)| e.run.curve == s.run.curve);
    println!(
        "gpu, the same ensemble with stopped members integrated on: {t_on:.1} s (frozen / integrated on {:.2}); the same curves: {same_on}",
        t_ens / t_on
    );
    let same = skip_solo || ens.iter().zip(&solo).all(|(e, s)| e.run.curve == s.run.curve);
    let member_steps: Vec<u64> = ens.iter().map(|o| o.run.steps).collect();
    let longest = *member_steps.iter().max().unwrap_or(&1);
    let useful = member_steps.iter().sum::<u64>() as f64 / (longest as f64 * m as f64);
    println!(
        "gpu, one ensemble of {m}: {t_ens:.1} s; useful member-steps {:.0}%; members equal their solo runs: {same}",
        100.0 * useful
    );
    if skip_solo {
        println!("ratios: cpu / ensemble {:.2}", t_cpu / t_ens);
    } else {
        println!("ratios: cpu / ensemble {:.2}, gpu solo / ensemble {:.2}", t_cpu / t_ens, t_solo / t_ens);
    }
    let mean = |v: &[job::JobOutput]| v.iter().map(|o| o.measured.strength_mpa()).sum::<f64>() / v.len() as f64;
    println!("mean strength: cpu {:.1} MPa, gpu {:.1} MPa", mean(&cpu), mean(&ens));
}
