//! Hexagonal packing with normal springs only: plane modulus E = 2 kn / (sqrt(3) t) and Poisson
//! ratio 1/3 (a triangular lattice of central springs), measured by quasi-static compression
//! between frictionless platens with a strain gauge on the specimen.

use crate::common;
use common::*;
use gpu_dem::lab::compression;
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::solver::Solver;
use gpu_dem::specimen::hexagonal::hexagonal_particles;

#[test]
fn hexagonal_lattice_modulus_and_poisson_ratio() {
    let mut t = table();
    // normal springs only: no parallel bond, practically no shear stiffness, unbreakable glue
    for pm in t.pair.iter_mut() {
        pm.parallel_bond_modulus_pa = 0.0;
        pm.contact_bond_normal_strength_pa = 1e20;
        pm.contact_bond_shear_strength_pa = 1e20;
    }
    t.kappa = 1e9;
    let r = 50e-6;
    let (cols, rows) = (24, 28);
    let p = hexagonal_particles(cols, rows, r, &t);
    let mut sys = bonded_system(p, &t, 0.01, 0.7);
    sys.settings.kappa = t.kappa;
    let g = compression::add_platens(&mut sys, 0.0);
    sys.set_time_step(0.5, false);
    let kn = sys.bond_params[0].kn;
    let e_closed = 2.0 * kn / 3f64.sqrt();
    let probe_sys = sys.clone();
    let p0 = &probe_sys.particles;
    // gauges: bands 3 rows in from each edge, away from the platens and free sides
    let dy = r * 3f64.sqrt();
    let top: Vec<usize> = (0..p0.len()).filter(|&i| (p0.y[i] - (r + dy * (rows - 4) as f64)).abs() < 0.1 * r).collect();
    let bottom: Vec<usize> = (0..p0.len()).filter(|&i| (p0.y[i] - (r + dy * 3.0)).abs() < 0.1 * r).collect();
    let x_lo = p0.x.iter().cloned().fold(f64::INFINITY, f64::min);
    let x_hi = p0.x.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let mid_rows = |i: usize| p0.y[i] > r + dy * 5.0 && p0.y[i] < r + dy * (rows - 6) as f64;
    let left: Vec<usize> = (0..p0.len()).filter(|&i| mid_rows(i) && p0.x[i] < x_lo + 2.5 * r).collect();
    let right: Vec<usize> = (0..p0.len()).filter(|&i| mid_rows(i) && p0.x[i] > x_hi - 2.5 * r).collect();
    let mean =
        |s: &CpuSolver, v: &[usize], y: bool| v.iter().map(|&i| if y { s.sys.particles.y[i] } else { s.sys.particles.x[i] }).sum::<f64>() / v.len() as f64;
    let mut s = CpuSolver::new(sys);
    let h0 = mean(&s, &top, true) - mean(&s, &bottom, true);
    let w0 = mean(&s, &right, false) - mean(&s, &left, false);
    // squeeze by about 1e-4 strain with a slow ramp, then hold until static
    let total = 1e-4 * g.height_m;
    let ramp_steps = 20_000u64;
    let v = total / (ramp_steps as f64 * s.sys.settings.dt_s);
    s.set_wall_velocity(compression::TOP_PLATEN, [0.0, -v]);
    s.advance(ramp_steps).unwrap();
    s.set_wall_velocity(compression::TOP_PLATEN, [0.0, 0.0]);
    s.advance(30_000).unwrap();
    let f = s.wall_forces()[compression::TOP_PLATEN][1];
    let f_bottom = s.wall_forces()[compression::BOTTOM_PLATEN][1];
    assert!(rel(-f_bottom, f) < 1e-3, "static: top {f} vs bottom {f_bottom}");
    let width = w0 + 2.0 * r; // the loaded width is the lattice's full width
    let stress = f / width;
    let ey = (h0 - (mean(&s, &top, true) - mean(&s, &bottom, true))) / h0;
    let ex = ((mean(&s, &right, false) - mean(&s, &left, false)) - w0) / w0;
    let e = stress / ey;
    let nu = ex / ey;
    eprintln!("E {e:.4e} vs closed form {e_closed:.4e}; nu {nu:.4}");
    assert!(rel(e, e_closed) < 0.03, "E {e} vs 2 kn / sqrt(3) = {e_closed}");
    assert!((nu - 1.0 / 3.0).abs() < 0.03, "Poisson ratio {nu} vs 1/3");
}
