//! Hexagonal packing of equal disks, measured by quasi-static compression between frictionless
//! platens with a strain gauge on the specimen, against the closed form of a triangular lattice
//! of bonds with normal stiffness kn and shear stiffness ks at their contact points (plane
//! strain energy of the homogeneous strain; the disks do not turn, each being a centre of
//! symmetry): plane modulus E = 2 sqrt(3) kn (kn + ks) / (t (3 kn + ks)) and Poisson ratio
//! nu = (kn - ks) / (3 kn + ks). With normal springs only (ks = 0) they are E = 2 kn / (sqrt(3) t)
//! and nu = 1/3.

use crate::common;
use common::*;
use gpu_dem::lab::compression;
use gpu_dem::material::MaterialTable;
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::solver::Solver;
use gpu_dem::specimen::hexagonal::hexagonal_particles;

/// A hexagonal block of the table's Co disks, every neighbour bonded, squeezed by about 1e-4
/// strain and held until static: its (E t, nu) from the gauges and the bonds' total normal and
/// shear stiffness (contact plus parallel bond).
fn measure_lattice(t: &MaterialTable) -> (f64, f64, f64, f64) {
    let r = 50e-6;
    let (cols, rows) = (24, 28);
    let p = hexagonal_particles(cols, rows, r, t);
    let mut sys = bonded_system(p, t, 0.01, 0.7);
    sys.settings.kappa = t.kappa;
    let g = compression::add_platens(&mut sys, 0.0);
    sys.set_time_step(0.5, false);
    let b = &sys.bond_params[0];
    assert!(
        sys.bond_params.iter().all(|q| q.kn == b.kn && q.ks == b.ks && q.pb == b.pb),
        "one bond type in an equal-disk lattice"
    );
    let (kn, ks) = pair_stiffness(b);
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
    (stress / ey, ex / ey, kn, ks)
}

/// Measures the lattice of table `t` and checks it against the closed form within `tol_e`
/// (relative) and `tol_nu` (absolute).
fn check_lattice(t: &MaterialTable, tol_e: f64, tol_nu: f64) {
    let (e, nu, kn, ks) = measure_lattice(t);
    let (e_closed, nu_closed) = lattice_closed_form(kn, ks);
    eprintln!("kn {kn:.4e} ks {ks:.4e} N/m: E {e:.4e} vs closed form {e_closed:.4e}; nu {nu:.4} vs {nu_closed:.4}");
    assert!(rel(e, e_closed) < tol_e, "E {e} vs the closed form {e_closed}");
    assert!((nu - nu_closed).abs() < tol_nu, "Poisson ratio {nu} vs {nu_closed}");
}

/// Normal springs only (no parallel bond, ks = kn / 1e9): E = 2 kn / (sqrt(3) t), nu = 1/3.
#[test]
fn hexagonal_lattice_modulus_and_poisson_ratio() {
    check_lattice(&springs_only(), 0.03, 0.03);
}

/// The paper's bonded model as it is (Tables 5-6: contact springs with ks = kn / kappa, a contact
/// bond and a parallel bond per pair, its shear stiffness ks_bar A = kn_bar A / kappa_bar), only
/// unbreakable: the shear stiffness of both parts enters the modulus and lowers the Poisson ratio,
/// the parallel bonds' bending stiffness does not (no disk turns). Measured 2026-12-24: E within
/// 0.06% and nu 0.1764 against 0.1765. Tolerances 1% on E and 0.005 on nu (the normal-spring
/// lattice above reads -0.5% and +0.0016 with the same gauges), tight enough that the test fails
/// if any one stiffness is lost: without the contact shear spring the closed form moves E by -17%
/// and nu to 0.317, without the parallel bond's shear spring by -1.5% and to 0.189, without its
/// normal stiffness by -7.6% and to 0.163.
#[test]
fn bonded_lattice_modulus_and_poisson_ratio_with_shear_springs() {
    let t = unbreakable(table());
    let b = &t.pair[0];
    assert!(
        t.kappa < 10.0 && b.parallel_bond_modulus_pa > 0.0,
        "the table's shear springs and parallel bonds are not negligible"
    );
    check_lattice(&t, 0.01, 0.005);
}
