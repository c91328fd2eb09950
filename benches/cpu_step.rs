//! CPU step rate in bonded particle-steps per second, with 1 and 2 threads, on
//! - scenes/bench-hex17k.ron: 17,484 bonded disks compressed between platens, 5,000 steps at 5e-9 s;
//! - the full-size bending specimen of coX100 (about 91k particles), 2,000 steps under the rollers;
//! - `strength-use`: the calibration's one-thread jobs (coarse compression and bending of
//!   coX90wc10 at 0.4 m/s, to failure) with and without noting the strength use
//!   (`CpuSolver::track_strength_use`), in alternating rounds.
//!
//! Run: `cargo bench --bench cpu_step` (add `-- hex`, `-- bending` or `-- strength-use` for one of them).
//! Prints one line per case; figures go to docs/BENCHMARKS.md with the machine named.

use gpu_dem::lab::job::Test;
use gpu_dem::lab::{bending, compression, job};
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::solver::Solver;
use gpu_dem::specimen::{self, SpecimenShape};
use std::time::Instant;

/// Repetitions of each timed case (`GPU_DEM_BENCH_REPS`, default 3): the machine is a shared
/// virtual one, so each case is timed several times and the median and the best are printed.
fn reps() -> usize {
    std::env::var("GPU_DEM_BENCH_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(3).max(1)
}

/// Median and best rate (particle-steps/s) and the median wall time of `steps` steps.
fn rate(sys: gpu_dem::state::System, steps: u64, threads: usize) -> (f64, f64, f64) {
    let n = sys.particles.len() as f64;
    let mut secs: Vec<f64> = (0..reps())
        .map(|_| {
            // each repetition from the same initial state, so each times the same work
            let mut s = CpuSolver::with_threads(sys.clone(), Some(threads));
            s.advance(50).unwrap(); // warm-up
            let t0 = Instant::now();
            s.advance(steps).unwrap();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    secs.sort_by(f64::total_cmp);
    let med = secs[secs.len() / 2];
    (n * steps as f64 / med, n * steps as f64 / secs[0], med)
}

fn main() {
    let filter: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let want = |k: &str| filter.is_empty() || filter.iter().any(|f| k.contains(f.as_str()));
    println!("machine: {} cores", std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    if want("hex") {
        let ls = load_scene("bench-hex17k", &[], None).expect("scene");
        let sp = specimen::build(&ls, SpecimenShape::Compression, Resolution::Full, 1).unwrap();
        let mut sys = sp.system;
        compression::add_platens(&mut sys, 0.0);
        job::prepare_time_step(&ls, &mut sys).expect("time step");
        sys.walls[compression::TOP_PLATEN].vy = -ls.scene.compression.speed_m_s;
        println!(
            "bench-hex17k: {} particles, {} bonds, dt {:.1e} s",
            sys.particles.len(),
            sys.bonds.len(),
            sys.settings.dt_s
        );
        {
            // how much of the run the contact-list rebuilds take (they are timed within it)
            let mut s = CpuSolver::with_threads(sys.clone(), Some(1));
            s.advance(5000).unwrap();
            let r0 = s.rebuilds();
            let t0 = Instant::now();
            for _ in 0..20 {
                s.rebuild();
            }
            println!(
                "  contact-list rebuilds in 5000 steps: {}, one rebuild {:.2} ms (1 thread)",
                r0,
                t0.elapsed().as_secs_f64() / 20.0 * 1e3
            );
        }
        for threads in [1, 2] {
            let (r, best, secs) = rate(sys.clone(), 5000, threads);
            println!(
                "  cpu {threads} thread(s): 5000 steps in {secs:.2} s = {r:.3e} particle-steps/s (median of {}; best {best:.3e})",
                reps()
            );
        }
    }
    if want("scaling") {
        // bonded hexagonal packings of 1e3 .. 1e6 disks under a slowly moving top platen
        let ls = load_scene("bench-hex17k", &[], None).expect("scene");
        println!("scaling (hexagonal packings, 2 threads):");
        for n_target in [1_000usize, 10_000, 100_000, 1_000_000] {
            let cols = ((n_target as f64) / 2.0).sqrt().round() as usize;
            let rows = (n_target / cols).max(2);
            let p = gpu_dem::specimen::hexagonal::hexagonal_particles(cols, rows, 24e-6, &ls.table);
            let pairs = gpu_dem::specimen::bonds::near_pairs(&p, 0.01);
            let (bonds, params) = gpu_dem::specimen::bonds::install_bonds(&p, &pairs, &ls.table, &gpu_dem::state::BondScale::default());
            let mut sys = gpu_dem::state::System {
                particles: p,
                bonds,
                bond_params: params,
                walls: Vec::new(),
                settings: specimen::settings_for(&ls, 24e-6),
                step: 0,
                time_s: 0.0,
            };
            compression::add_platens(&mut sys, 0.0);
            sys.settings.dt_s = 5e-9;
            sys.walls[compression::TOP_PLATEN].vy = -1.0;
            let n = sys.particles.len();
            let nb = sys.bonds.len();
            let steps = (2e7 / n as f64).clamp(10.0, 2000.0) as u64;
            let (r, _, secs) = rate(sys, steps, 2);
            println!("  N {n:>8}  bonds {nb:>8}  {steps:>5} steps in {secs:.2} s = {r:.3e} particle-steps/s");
        }
    }
    if want("bending") {
        let ls = load_scene("coX100", &[], None).expect("scene");
        let t0 = Instant::now();
        let sp = specimen::build(&ls, SpecimenShape::Bending, Resolution::Full, 1).unwrap();
        println!(
            "full bending specimen coX100: {} particles, {} bonds, genesis {:.1} s",
            sp.stats.particles,
            sp.stats.bonds,
            t0.elapsed().as_secs_f64()
        );
        let mut sys = sp.system;
        bending::add_rollers(&mut sys, ls.scene.bending.span_m, ls.scene.bending.roller_radius_m, 0.0);
        job::prepare_time_step(&ls, &mut sys).expect("time step");
        sys.walls[bending::LOAD_ROLLER].vy = -ls.scene.bending.speed_m_s;
        for threads in [1, 2] {
            let (r, best, secs) = rate(sys.clone(), 2000, threads);
            println!(
                "  cpu {threads} thread(s): 2000 steps in {secs:.2} s = {r:.3e} particle-steps/s (median of {}; best {best:.3e})",
                reps()
            );
        }
    }
    if want("strength-use") {
        let sets = ["compression.speed_m_s=0.4".to_string(), "bending.speed_m_s=0.4".to_string()];
        let ls = load_scene("coX90wc10", &sets, None).expect("scene");
        println!(
            "strength use noted or not (one-thread jobs to failure, coarse coX90wc10, 0.4 m/s; medians of {}):",
            reps()
        );
        for (test, shape, name) in [
            (Test::Compression, SpecimenShape::Compression, "compression"),
            (Test::Bending, SpecimenShape::Bending, "bending"),
        ] {
            let sp = specimen::build(&ls, shape, Resolution::Coarse, 1).unwrap();
            let mut secs = [Vec::new(), Vec::new()];
            let mut strength = [0.0; 2];
            for _ in 0..reps() {
                for track in [false, true] {
                    let factory = move |sys| -> Result<Box<dyn Solver>, gpu_dem::solver::SolverError> {
                        let mut s = CpuSolver::with_threads(sys, Some(1));
                        if track {
                            s.track_strength_use();
                        }
                        Ok(Box::new(s))
                    };
                    let t0 = Instant::now();
                    let o = job::run_on_specimen(&ls, test, sp.system.clone(), sp.stats.clone(), &factory, true, 0.0).unwrap();
                    secs[track as usize].push(t0.elapsed().as_secs_f64());
                    strength[track as usize] = o.measured.strength_mpa();
                }
            }
            assert_eq!(strength[0], strength[1], "noting the strength use changes nothing");
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            let (off, on) = (med(&mut secs[0]), med(&mut secs[1]));
            println!(
                "  {name} ({} particles): {off:.2} s without, {on:.2} s noting it, ratio {:.3}",
                sp.stats.particles,
                on / off
            );
        }
    }
}
