//! GPU step rate (bonded particle-steps per second) against N, on hexagonal bonded packings of
//! 1e3 .. 1e6 particles. On a machine without a GPU the adapter is lavapipe (llvmpipe, Vulkan,
//! device type Cpu): those figures measure the CPU emulation of the kernels and are correctness
//! figures, not GPU performance. Run: `cargo bench --bench gpu_step` (harness = false).
//! `GPU_STEP_MAX_N` caps N (default 1e6); `GPU_STEP_STEPS` sets the timed steps (default 200).

use gpu_dem::material::Kind;
use gpu_dem::scene::load_scene;
use gpu_dem::solver::gpu::{open_device, GpuOptions, GpuSolver};
use gpu_dem::solver::Solver;
use gpu_dem::specimen::{bonds, hexagonal};
use gpu_dem::state::{BondScale, Settings, System};
use std::sync::Arc;
use std::time::Instant;

fn hex_system(n_target: usize) -> System {
    let ls = load_scene("coX100", &["specimen.packing=Hexagonal".into()], None).expect("scene (run from the repo root)");
    let r = ls.scene.specimen.mean_radius_m;
    let cols = ((n_target as f64 * 5.0).sqrt() as usize).max(2); // aspect 5:1, like the beam
    let rows = n_target.div_ceil(cols).max(2);
    let mut p = hexagonal::hexagonal_particles(cols, rows, r, &ls.table);
    for i in 0..p.len() {
        p.set_kind(i, Kind::Co, &ls.table);
    }
    let pairs = bonds::near_pairs(&p, ls.scene.specimen.bond_gap_ratio);
    let (b, bp) = bonds::install_bonds(&p, &pairs, &ls.table, &BondScale::default());
    let mut sys = System {
        particles: p,
        bonds: b,
        bond_params: bp,
        walls: Vec::new(),
        settings: Settings {
            damping: 0.7,
            dt_s: 1e-8,
            skin_m: 0.3 * r,
            kappa: ls.table.kappa,
            gravity_y: 0.0,
            rolling_mu: [0.0; 3],
        },
        step: 0,
        time_s: 0.0,
    };
    sys.set_time_step(0.8, true);
    let mut rng = 12345u64;
    for i in 0..sys.particles.len() {
        // small random velocities so the bonds work
        rng = rng.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        sys.particles.vx[i] = ((rng >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 1e-3;
    }
    sys
}

fn main() {
    let max_n: usize = std::env::var("GPU_STEP_MAX_N")
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .map(|v| v as usize)
        .unwrap_or(1_000_000);
    let steps: u64 = std::env::var("GPU_STEP_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(200);
    let ctx = match open_device(false) {
        Ok(c) => Arc::new(c),
        Err(e) => {
            eprintln!("no adapter: {e}");
            return;
        }
    };
    let label = ctx.describe();
    let software = ctx.info.device_type == wgpu::DeviceType::Cpu;
    println!(
        "gpu_step on {label}{}",
        if software {
            " -- software adapter: correctness figures, not GPU performance"
        } else {
            ""
        }
    );
    println!("{:>9} {:>9} {:>7} {:>10} {:>16}", "particles", "bonds", "steps", "seconds", "particle-steps/s");
    for n in [1_000usize, 10_000, 100_000, 1_000_000] {
        if n > max_n {
            break;
        }
        let sys = hex_system(n);
        let (np, nb) = (sys.particles.len(), sys.bonds.len());
        let mut g = match GpuSolver::with_context(ctx.clone(), sys, GpuOptions::default()) {
            Ok(g) => g,
            Err(e) => {
                println!("{np:>9} {nb:>9}  not run: {e}");
                continue;
            }
        };
        g.advance(10).expect("warm-up");
        let steps_n = if n >= 1_000_000 { steps.min(50) } else { steps };
        let t = Instant::now();
        g.advance(steps_n).expect("run");
        let s = t.elapsed().as_secs_f64();
        println!("{np:>9} {nb:>9} {steps_n:>7} {s:>10.3} {:>16.3e}", (np as f64 * steps_n as f64) / s);
    }
}
