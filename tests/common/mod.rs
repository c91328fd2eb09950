//! Helpers shared by the integration tests.
#![allow(dead_code)]

use gpu_dem::material::{Kind, MaterialTable};
use gpu_dem::scene::load_materials;
use gpu_dem::state::{BondScale, Particles, Settings, System};
use std::path::Path;

/// The paper's material table (scenes/materials.ron).
pub fn table() -> MaterialTable {
    load_materials(Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/materials.ron")))
        .unwrap()
        .1
}

/// `t` with every contact-bond and parallel-bond strength out of reach.
pub fn unbreakable(mut t: MaterialTable) -> MaterialTable {
    for pm in t.pair.iter_mut() {
        pm.contact_bond_normal_strength_pa = 1e20;
        pm.contact_bond_shear_strength_pa = 1e20;
        pm.parallel_bond_normal_strength_pa = 1e20;
        pm.parallel_bond_shear_strength_pa = 1e20;
    }
    t
}

/// Normal springs only: no parallel bond, no shear stiffness to speak of (kappa 1e9), unbreakable glue.
pub fn springs_only() -> MaterialTable {
    let mut t = unbreakable(table());
    for pm in t.pair.iter_mut() {
        pm.parallel_bond_modulus_pa = 0.0;
    }
    t.kappa = 1e9;
    t
}

/// The closed form of a triangular lattice of bonds with normal and shear stiffness at the contact
/// points (tests/lattice.rs): (E t, nu) from the bond stiffnesses kn, ks (N/m).
pub fn lattice_closed_form(kn: f64, ks: f64) -> (f64, f64) {
    (2.0 * 3f64.sqrt() * kn * (kn + ks) / (3.0 * kn + ks), (kn - ks) / (3.0 * kn + ks))
}

/// A bonded pair's total normal and shear stiffness (N/m): its contact spring and its parallel
/// bond side by side, what the lattice's closed form takes.
pub fn pair_stiffness(b: &gpu_dem::state::BondParams) -> (f64, f64) {
    (b.kn + b.pb.kn_area_n_m, b.ks + b.pb.ks_area_n_m)
}

/// A system from particles, with bonds on all near pairs (gap < gap_ratio R) and no walls.
pub fn bonded_system(p: Particles, table: &MaterialTable, gap_ratio: f64, damping: f64) -> System {
    let pairs = gpu_dem::specimen::bonds::near_pairs(&p, gap_ratio);
    let (bonds, params) = gpu_dem::specimen::bonds::install_bonds(&p, &pairs, table, &BondScale::default());
    let rmin = p.radius.iter().cloned().fold(f64::INFINITY, f64::min);
    System {
        particles: p,
        bonds,
        bond_params: params,
        walls: Vec::new(),
        settings: Settings {
            damping,
            dt_s: 1e-9,
            skin_m: 0.2 * rmin,
            kappa: table.kappa,
            gravity_y: 0.0,
            rolling_mu: [0.0; 3],
        },
        step: 0,
        time_s: 0.0,
    }
}

/// Two Co disks of radius r on the x axis, centres `gap + 2r` apart.
pub fn pair(r: f64, gap: f64, table: &MaterialTable) -> Particles {
    let mut p = Particles::default();
    p.push(0.0, 0.0, r, Kind::Co, table);
    p.push(2.0 * r + gap, 0.0, r, Kind::Co, table);
    p
}

/// Makes particle i kinematic (practically infinite mass and inertia).
pub fn pin(p: &mut Particles, i: usize) {
    p.mass[i] = 1e30;
    p.inertia[i] = 1e30;
}

/// Relative difference.
pub fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

/// The gpu-dem program the tests start: `GPU_DEM_EXE` where it is set (a suite binary copied to
/// another machine, where cargo's build path does not exist: `.ci/device-check`), otherwise the
/// one cargo built beside the suite.
pub fn gpu_dem_exe() -> std::path::PathBuf {
    std::env::var_os("GPU_DEM_EXE").map_or_else(|| env!("CARGO_BIN_EXE_gpu-dem").into(), Into::into)
}

/// A lab job's solver: the CPU path on one thread, whatever `RAYON_NUM_THREADS` says.
pub fn one_thread_solver(sys: System) -> Result<Box<dyn gpu_dem::solver::Solver>, gpu_dem::solver::SolverError> {
    Ok(Box::new(gpu_dem::solver::cpu::CpuSolver::with_threads(sys, Some(1))))
}

/// Runs the gpu-dem program with `args` and `--out out` in the working directory, the project
/// folder (cargo runs a test binary in the package root; `.ci/device-check` runs the copied suite in
/// the copied tree's root).
pub fn gpu_dem_out(args: &[&str], out: &Path) -> std::process::Output {
    std::process::Command::new(gpu_dem_exe()).args(args).arg("--out").arg(out).output().unwrap()
}

/// The coarse coX100 bending job (seed 1) at 1.5 x its critical time step, run on `factory` with
/// the lab loop's energy check at `max_energy_ratio` (`physics_laws::growing_energy_in_a_loading_is_a_blow_up_error`).
pub fn unstable_beam(factory: &gpu_dem::lab::job::SolverFactory, max_energy_ratio: f64) -> Result<gpu_dem::lab::job::JobOutput, gpu_dem::lab::job::JobError> {
    use gpu_dem::lab::job::{self, Test};
    let ls = gpu_dem::scene::load_scene("coX100", &[], None).unwrap();
    let sp = gpu_dem::specimen::build(&ls, gpu_dem::specimen::SpecimenShape::Bending, gpu_dem::scene::Resolution::Coarse, 1).unwrap();
    let mut j = job::prepare(&ls, Test::Bending, sp.system, sp.stats, true, 0.0).unwrap();
    j.system.settings.dt_s = 1.5 * j.system.critical_time_step();
    j.loading.max_energy_ratio = max_energy_ratio;
    j.run(factory)
}
