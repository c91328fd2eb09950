//! The lab procedures against closed forms on a hexagonal lattice of normal springs
//! (E = 2 kn / (sqrt(3) t), nu = 1/3):
//! - compression between frictionless platens gives E;
//! - three-point bending gives E after the Timoshenko shear-deflection correction for L/h = 25/6.

use crate::common;
use common::*;
use gpu_dem::lab::{bending, compression, Probe};
use gpu_dem::material::MaterialTable;
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::solver::Solver;
use gpu_dem::specimen::hexagonal::{fit_box, hexagonal_particles};
use gpu_dem::state::System;

fn lattice(w: f64, h: f64, r: f64, t: &MaterialTable) -> System {
    let (c, rows) = fit_box(w, h, r);
    let mut sys = bonded_system(hexagonal_particles(c, rows, r, t), t, 0.01, 0.7);
    sys.settings.kappa = t.kappa;
    sys
}

#[test]
fn hex_block_compression_modulus_equals_lattice_modulus() {
    let t = springs_only();
    let r = 144e-6;
    let mut sys = lattice(6e-3, 6e-3, r, &t);
    let cols = fit_box(6e-3, 6e-3, r).0;
    let g = compression::add_platens(&mut sys, 0.0);
    sys.set_time_step(0.8, false);
    let e_lattice = 2.0 * sys.bond_params[0].kn / 3f64.sqrt();
    let mut s = CpuSolver::new(sys);
    // 0.1% strain at 0.02 m/s: about 15 longitudinal periods of the block
    let run = compression::run(&mut s, &g, 0.02, 50, 0.7, 1e-3 * g.height_m, true, "hex").unwrap();
    let m = compression::evaluate(&run, &g, 0.0);
    // the lab divides the platen force by the bounding-box width, 2 r cols + r for a lattice whose
    // odd rows are shifted by r; the lattice carries it on cols chains of width 2 r
    let e = m.e_gpa * 1e9 * g.width_m / (2.0 * r * cols as f64);
    eprintln!("compression E {e:.4e} vs lattice {e_lattice:.4e}");
    // tolerance 4%: the zig-zag free edges make the load-carrying width uncertain by about one
    // radius, 1/(2 cols) = 2.5% of it (measured: -2.9%; a static test away from the edges in
    // tests/lattice.rs agrees to 0.5%)
    assert!(rel(e, e_lattice) < 0.04, "E {e} vs 2 kn / sqrt(3) = {e_lattice}");
    // curve.png plots over the same measured size: its peak is the UCS, its secant the E
    let (xs, ys) = compression::plot_points(&run, &m);
    assert_eq!(ys[run.peak_index], m.ucs_mpa);
    let (slope, _, _) = gpu_dem::lab::measure::secant_at(&xs, &ys, run.peak_index, 0.5).unwrap();
    assert!(rel(slope / 10.0, m.e_gpa) < 1e-9, "plotted secant {} MPa per % vs E {} GPa", slope, m.e_gpa);
}

/// A block too short for the strain gauge's two bands (3 to 7 mean radii inside each face) is
/// refused by name; one just tall enough gets a positive gauge length.
#[test]
fn compression_gauge_needs_two_disjoint_bands() {
    let t = springs_only();
    let r = 144e-6;
    let mut short = lattice(6e-3, 10.0 * r, r, &t);
    let g = compression::add_platens(&mut short, 0.0);
    let e = compression::GaugeProbe::new(&short, &g).err().expect("a block 10 radii tall has no gauge");
    assert!(e.contains("14 mean radii") && e.contains("compression.height_m"), "{e}");
    let mut tall = lattice(6e-3, 20.0 * r, r, &t);
    let g = compression::add_platens(&mut tall, 0.0);
    let mut probe = compression::GaugeProbe::new(&tall, &g).expect("a block 20 radii tall has a gauge");
    let pos: Vec<[f64; 2]> = probe.particles().iter().map(|&i| [tall.particles.x[i], tall.particles.y[i]]).collect();
    assert_eq!(probe.displacement(&pos, 0.0), 0.0);
}

/// Three-point bending of the 30 x 6 mm hexagonal beam of table `t` (L/h = 25/6), loaded
/// statically: the formula's E from the slope between two held roller depths, and the lattice's
/// closed-form E and nu (tests/lattice.rs) with the Timoshenko shear-deflection factor.
///
/// On frictionless rollers the beam is free to slide sideways, and it does: the loading roller
/// touches one disk off its axis and pushes sideways with about 6% of its force. A slide of a few
/// disk diameters spoils the static readings (the same beam loaded four times as slowly slid
/// up to 70 um and read E 17% low). `load_friction` at the loading roller pins the beam (the top fibre
/// at mid-span does not move sideways in symmetric bending); it needs the contacts' shear
/// stiffness, which the normal-spring lattice lacks. Either way the beam's mean x must stay
/// within 5% of a radius of where it started, or the readings are not those of the test.
fn beam_bending(t: &MaterialTable, load_friction: f64) -> (f64, f64, f64) {
    let r = 144e-6;
    let mut sys = lattice(30e-3, 6e-3, r, t);
    let g = bending::add_rollers(&mut sys, 25e-3, 1e-3, 0.0);
    sys.walls[bending::LOAD_ROLLER].friction = load_friction;
    sys.set_time_step(0.8, false);
    let (kn, ks) = pair_stiffness(&sys.bond_params[0]);
    let (e_lattice, nu) = lattice_closed_form(kn, ks);
    let mut probe = bending::BendingProbe::new(&sys, &g);
    let mut s = CpuSolver::new(sys);
    // static loading: push the roller to two depths, hold until at rest, read force and deflection
    let dt = s.sys.settings.dt_s;
    let mut pts = Vec::new();
    let mut depth = 0.0;
    for target in [2e-6, 4e-6] {
        let steps = 20_000u64;
        let v = (target - depth) / (steps as f64 * dt);
        s.set_wall_velocity(bending::LOAD_ROLLER, [0.0, -v]);
        s.advance(steps).unwrap();
        s.set_wall_velocity(bending::LOAD_ROLLER, [0.0, 0.0]);
        s.advance(25_000).unwrap();
        depth = target;
        let f = probe.force(s.wall_forces()[bending::LOAD_ROLLER]);
        let d = probe.displacement_in(s.system(), depth);
        pts.push((d, f));
        let shift = bending::mean_x(s.system()) - g.mean_x_m;
        assert!(shift.abs() < 0.05 * r, "the beam slid {shift:.3e} m sideways at {target} m of roller travel");
    }
    let slope = (pts[1].1 - pts[0].1) / (pts[1].0 - pts[0].0);
    let e_formula = gpu_dem::lab::measure::bending_modulus_pa(slope, g.span_m, g.thickness_m, g.height_m);
    // Timoshenko: delta = F L^3 / (48 E I) + F L / (4 k G A); with E/G = 2 (1 + nu) and the
    // rectangular shear coefficient k = 10 (1 + nu) / (12 + 11 nu) (Cowper) the formula's E is
    // E / (1 + (E / (k G)) (h / L)^2)
    let k = 10.0 * (1.0 + nu) / (12.0 + 11.0 * nu);
    let factor = 1.0 + 2.0 * (1.0 + nu) / k * (g.height_m / g.span_m).powi(2);
    let e_expected = e_lattice / factor;
    eprintln!("bending: formula E {e_formula:.4e}, Timoshenko-corrected lattice E {e_expected:.4e} (factor {factor:.4}, nu {nu:.4}), lattice {e_lattice:.4e}");
    (e_formula, e_expected, e_lattice)
}

#[test]
fn hex_beam_bending_modulus_matches_timoshenko() {
    let (e_formula, e_expected, e_lattice) = beam_bending(&springs_only(), 0.0);
    // tolerance 5%: the beam is 24 rows deep, so its effective height is uncertain by about a
    // radius (1/48 of h enters cubed: ~3%), and the rollers load single particles
    assert!(rel(e_formula, e_expected) < 0.05, "bending E {e_formula} vs {e_expected}");
    assert!(rel(e_formula, e_lattice) > 0.08, "the shear correction matters at L/h = 25/6");
}

/// The same beam with the paper's bonded model (Tables 5-6, unbreakable): shear springs lower nu
/// to 0.1765 and with it the Timoshenko factor, and the disks turn (bending is not a homogeneous
/// strain), so the rotational terms of the shear kinematics and the parallel bonds' moments take
/// part, which the homogeneous lattice of tests/lattice.rs cannot see. The loading roller has a
/// friction of 0.5, which pins the beam. The same 5% tolerance; measured 2026-12-24: -4.6%, and
/// the same E to six digits loaded four times as slowly. It is the beam's discreteness (24 rows;
/// supports and roller load single disks): the same beam of disks of 72 and 48 um reads -3.8% and
/// -1.6%. With the disks' rotation left out of the contact-point shear velocity the lattice test
/// still passes (nu 0.1751) and this one reads E 2.17e11 Pa against 1.78e10.
#[test]
fn bonded_hex_beam_bending_modulus_matches_timoshenko() {
    let (e_formula, e_expected, _) = beam_bending(&unbreakable(table()), 0.5);
    assert!(rel(e_formula, e_expected) < 0.05, "bending E {e_formula} vs {e_expected}");
}

/// The failure guard of a bending test counts the bonds across the mid-span section. In a
/// hexagonal beam of R rows of C disks (odd rows shifted by a radius) a vertical line that passes
/// through no centre crosses one bond in each row and one diagonal between each pair of rows (the
/// two rows' centres, merged in x order, form a zigzag whose steps are the diagonal bonds):
/// 2R - 1 of the lattice's 3RC - 2R - 2C + 1 bonds. The guard is four events per such bond where
/// that is below 5% of the bonds (the 30 x 6 mm beam of 144 um disks), and 5% of the bonds where
/// that is fewer (a beam 8 disks long and 10 rows deep); compression keeps 5% of the bonds, and
/// neither goes below the 10 events of any failure.
#[test]
fn bending_failure_guard_counts_the_bonds_across_the_mid_span_section() {
    use gpu_dem::lab::LoadingParams;
    let t = table();
    let r = 144e-6;
    let guard = |cols: usize, rows: usize, section: bool| {
        let mut sys = bonded_system(hexagonal_particles(cols, rows, r, &t), &t, 0.01, 0.7);
        assert_eq!(
            sys.bonds.len(),
            3 * cols * rows - 2 * rows - 2 * cols + 1,
            "bonds of the {cols} x {rows} lattice"
        );
        let g = bending::add_rollers(&mut sys, 0.8 * 2.0 * r * cols as f64, 1e-3, 0.0);
        let lp = LoadingParams::downward(bending::LOAD_ROLLER, 0.1, 50, 0.6, 3e-3, true, "guard");
        let lp = if section { lp.with_section(g.mid_x_m) } else { lp };
        (lp.min_break_events(&sys), sys.bonds.len())
    };
    let five_pct = |bonds: usize| (0.05 * bonds as f64).ceil() as usize;
    let (cols, rows) = fit_box(30e-3, 6e-3, r);
    let (n, bonds) = guard(cols, rows, true);
    let per_bond = gpu_dem::lab::SECTION_EVENTS_PER_BOND;
    assert_eq!(per_bond, 4);
    assert!(per_bond * (2 * rows - 1) < five_pct(bonds), "{rows} rows, {bonds} bonds");
    assert_eq!(n, per_bond * (2 * rows - 1), "{cols} x {rows}");
    assert_eq!(guard(cols, rows, false).0, five_pct(bonds));
    let (n, bonds) = guard(8, 10, true);
    assert!(five_pct(bonds) < per_bond * (2 * 10 - 1) && five_pct(bonds) > 10, "{bonds} bonds");
    assert_eq!(n, five_pct(bonds));
    let (n, _) = guard(8, 4, true);
    assert_eq!(n, 10);
}
