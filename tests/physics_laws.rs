//! The laws against closed forms: bonded pair in tension and bending, energy conservation,
//! Coulomb slip.

use crate::common;
use common::*;
use gpu_dem::physics::{contact, parallel_bond, BreakMode};
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::solver::Solver;
use gpu_dem::state::BondPart;

/// Two bonded disks pulled apart at constant speed: while both bonds hold, the force grows with
/// slope kn + kn_bar A; the contact bond breaks in tension at its strength 2 R t sigma_cb, then the
/// parallel bond alone (slope kn_bar A) breaks in tension at sigma_c A.
#[test]
fn bonded_pair_in_tension() {
    let t = table();
    let r = 24e-6;
    let mut p = pair(r, 0.0, &t);
    pin(&mut p, 0);
    pin(&mut p, 1);
    let v = 0.1;
    p.vx[1] = v;
    let mut sys = bonded_system(p, &t, 0.01, 0.0);
    assert_eq!(sys.bonds.len(), 1);
    let bp = sys.bond_params[0];
    let dt = 1e-9;
    sys.settings.dt_s = dt;
    let k_total = bp.kn + bp.pb.kn_area_n_m;
    let mut s = CpuSolver::new(sys);
    let mut trace = Vec::new();
    let mut events = Vec::new();
    for _ in 0..200_000 {
        s.step().unwrap();
        events.extend(s.take_break_events());
        // force on particle 0 (pulled towards +x by the bond) and the separation
        let sep = s.sys.particles.x[1] - s.sys.particles.x[0] - 2.0 * r;
        trace.push((sep, s.sys.particles.fx[0], s.sys.bonds[0].cb_intact, s.sys.bonds[0].pb_intact));
        if !s.sys.bonds[0].pb_intact {
            break;
        }
    }
    // slope while both bonds hold. The force of step n uses the displacement accumulated up to the
    // start of the step, i.e. the separation before the position update: sep_n - v dt.
    let both: Vec<_> = trace.iter().filter(|x| x.2 && x.3).collect();
    assert!(both.len() > 100);
    let (a, b) = (both[10], both[both.len() - 10]);
    let slope = (b.1 - a.1) / (b.0 - a.0);
    assert!(rel(slope, k_total) < 1e-6, "slope {slope} vs kn + kn_bar A = {k_total}");
    // contact bond breaks in tension when the contact's tensile force reaches its strength
    assert_eq!(events[0].part, BondPart::Contact);
    assert_eq!(events[0].mode, BreakMode::Tensile);
    let cb_strength = 6.0e7 * 2.0 * r;
    let sep_cb = cb_strength / bp.kn;
    let sep_at = trace[events[0].step as usize].0 - v * dt;
    assert!(rel(sep_at, sep_cb) < 1e-3, "contact bond broke at {sep_at}, expected {sep_cb}");
    // parallel bond alone: slope kn_bar A, then a tensile break at sigma_c A
    let pb_only: Vec<_> = trace.iter().filter(|x| !x.2 && x.3).collect();
    let (a, b) = (pb_only[10], pb_only[pb_only.len() - 10]);
    let slope = (b.1 - a.1) / (b.0 - a.0);
    assert!(rel(slope, bp.pb.kn_area_n_m) < 1e-6, "pb slope {slope} vs {}", bp.pb.kn_area_n_m);
    assert_eq!(events.len(), 2);
    assert_eq!(events[1].part, BondPart::Parallel);
    assert_eq!(events[1].mode, BreakMode::Tensile);
    // the parallel bond is incremental: the step's increment is v dt, the same as the position update
    let sep_pb = 3.0e8 * bp.pb.area_m2 / bp.pb.kn_area_n_m;
    let sep_at = trace[events[1].step as usize].0;
    assert!(rel(sep_at, sep_pb) < 1e-3, "parallel bond broke at {sep_at}, expected {sep_pb}");
    // after both broke, the pair carries nothing
    let last = trace.last().unwrap();
    assert_eq!(last.1, 0.0);
}

/// Bending a bonded pair: counter-rotating the two disks (no shear at the contact for equal radii)
/// gives a bond moment M = -kn_bar I dtheta; it breaks in tension when |M| R_bar / I reaches sigma_c.
#[test]
fn bonded_pair_bending_moment_stiffness() {
    let t = table();
    let r = 24e-6;
    let mut p = pair(r, 0.0, &t);
    pin(&mut p, 0);
    pin(&mut p, 1);
    let w = 1000.0;
    p.w[0] = -w;
    p.w[1] = w;
    let mut sys = bonded_system(p, &t, 0.01, 0.0);
    let dt = 1e-9;
    sys.settings.dt_s = dt;
    let bp = sys.bond_params[0];
    let mut s = CpuSolver::new(sys);
    let n = 5000;
    for _ in 0..n {
        s.step().unwrap();
    }
    let dtheta = 2.0 * w * dt * n as f64;
    // the increment of each step is w dt from the half-step velocity, so n steps have used n w dt
    let dtheta_used = dtheta;
    let m_expected = -bp.pb.kn_inertia_nm_rad * dtheta_used;
    let m1 = s.sys.particles.moment[1];
    assert!(rel(m1, m_expected) < 1e-9, "moment {m1} vs -kn_bar I dtheta {m_expected}");
    assert!(rel(s.sys.particles.moment[0], -m_expected) < 1e-9);
    assert!(s.sys.particles.fx[1].abs() < 1e-6 * m_expected.abs() / r, "no force in pure bending");
    // keep rotating until the parallel bond breaks in tension at sigma_c = |M| R / I
    let mut ev = Vec::new();
    for _ in 0..2_000_000 {
        s.step().unwrap();
        ev.extend(s.take_break_events().into_iter().filter(|e| e.part == BondPart::Parallel));
        if !ev.is_empty() {
            break;
        }
    }
    assert_eq!(ev[0].mode, BreakMode::Tensile);
    let steps = ev[0].step as f64 + 1.0; // steps are counted from 0
    let m_break = bp.pb.kn_inertia_nm_rad * 2.0 * w * dt * steps;
    let sigma = m_break * bp.pb.radius_m / bp.pb.inertia_m4;
    assert!(rel(sigma, 3.0e8) < 1e-3, "broke at sigma {sigma}");
    // geometry: I = 2/3 R^3 t, A = 2 R t
    assert!(rel(bp.pb.inertia_m4, 2.0 / 3.0 * r.powi(3)) < 1e-12);
    assert!(rel(bp.pb.area_m2, 2.0 * r) < 1e-12);
}

/// A head-on and an oblique collision of unbonded, frictionless disks without damping conserve
/// kinetic energy (linear springs, leapfrog): after the contact the energy is back to its start.
#[test]
fn elastic_collision_conserves_energy() {
    let t = table();
    let r = 24e-6;
    for (dy, label) in [(0.0, "head-on"), (0.6 * r, "oblique")] {
        let mut p = pair(r, 2e-6, &t);
        p.y[1] = dy;
        p.friction[0] = 0.0;
        p.friction[1] = 0.0;
        p.vx[0] = 0.5;
        p.vx[1] = -0.5;
        let mut sys = bonded_system(p, &t, -1.0, 0.0); // gap ratio -1: no bonds
        assert!(sys.bonds.is_empty());
        let m = sys.particles.mass[0];
        let kn = contact::series_stiffness(sys.particles.kn_ball[0], sys.particles.kn_ball[1]);
        sys.settings.dt_s = 0.05 * (m / kn).sqrt();
        let mut s = CpuSolver::new(sys);
        let e0 = s.kinetic_energy();
        let mut touched = false;
        for _ in 0..20_000 {
            s.step().unwrap();
            let p = &s.sys.particles;
            if p.fx[0] != 0.0 {
                touched = true;
            }
        }
        assert!(touched, "{label}: the disks never met");
        let e1 = s.kinetic_energy();
        assert!(rel(e1, e0) < 1e-3, "{label}: energy {e0} -> {e1}");
        // momentum is conserved exactly up to rounding
        let p = &s.sys.particles;
        let px = p.mass[0] * p.vx[0] + p.mass[1] * p.vx[1];
        assert!(px.abs() < 1e-12 * m, "{label}: momentum {px}");
    }
}

/// An unbonded contact sheared at constant normal overlap: the shear force grows with slope ks and
/// saturates at mu Fn (Coulomb slip).
#[test]
fn coulomb_slip_at_mu_fn() {
    let t = table();
    let r = 24e-6;
    let overlap = 1e-7;
    let mut p = pair(r, -overlap, &t);
    pin(&mut p, 0);
    pin(&mut p, 1);
    p.vy[1] = 0.1; // slide j along +y (the tangent t = (0, 1) for n = +x)
    let mut sys = bonded_system(p, &t, -1.0, 0.0);
    sys.settings.dt_s = 1e-9;
    let mut s = CpuSolver::new(sys);
    let kn = contact::series_stiffness(s.sys.particles.kn_ball[0], s.sys.particles.kn_ball[1]);
    let ks = kn / t.kappa;
    let mu = 0.8;
    let mut fy = Vec::new();
    for _ in 0..5000 {
        s.step().unwrap();
        // the shear force in the contact frame (along t)
        fy.push(s.contacts()[0].fs);
    }
    // early: elastic, slope -ks per unit tangential displacement (v dt per step)
    let slope = (fy[20] - fy[10]) / (10.0 * 0.1 * 1e-9);
    assert!(rel(-slope, ks) < 1e-6, "shear slope {slope} vs ks {ks}");
    // late: slipping at mu Fn (Fn = kn U, the overlap is constant up to the tiny y drift)
    let fs_end = fy.last().unwrap().abs();
    let fn_now = kn * (2.0 * r - ((s.sys.particles.x[1] - s.sys.particles.x[0]).powi(2) + (s.sys.particles.y[1] - s.sys.particles.y[0]).powi(2)).sqrt());
    // Fn here is from the positions after the last update (the step used those before it, the
    // overlap drifting by about 1e-5 relative per step as j slides), hence 1e-4
    assert!(rel(fs_end, mu * fn_now) < 1e-4, "slip force {fs_end} vs mu Fn {}", mu * fn_now);
    let _ = parallel_bond::parallel_bond_geometry;
}

/// The multiply-only screen of `parallel_bond_break` decides exactly as the division form
/// (`parallel_bond_check` of `parallel_bond_stresses`) on states spread from far below to far
/// above both strengths, on states within a few ULP of them, and on non-finite states.
#[test]
fn parallel_bond_screen_decides_as_the_division_form() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut near = 0usize;
    let mut broken = [0usize; 2];
    for n in 0..400_000 {
        let (ra, rb) = (rng.random_range(5e-6..60e-6), rng.random_range(5e-6..60e-6));
        let g = parallel_bond::parallel_bond_geometry(ra, rb, rng.random_range(0.3..1.5), 1.3e9, 1.0);
        let (sc, tc) = (rng.random_range(1e7..1e9), rng.random_range(1e7..1e9));
        // a target stress ratio: anywhere in [0, 2), or within a few ULP of 1
        let ratio = |rng: &mut rand_chacha::ChaCha8Rng| {
            if rng.random_range(0..3) == 0 {
                1.0 + rng.random_range(-8i32..=8) as f64 * f64::EPSILON
            } else {
                rng.random_range(0.0..2.0)
            }
        };
        // split the tensile stress between the normal force and the moment
        let share = [0.0, 1.0, rng.random_range(0.0..1.0)][rng.random_range(0..3)];
        let sigma = ratio(&mut rng) * sc;
        let fn_n = -(sigma * share) * g.area_m2;
        let m_nm = (sigma * (1.0 - share)) * g.inertia_m4 / g.radius_m * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let fs_n = ratio(&mut rng) * tc * g.area_m2 * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        let (fn_n, fs_n, m_nm) = match n % 1000 {
            0 => (f64::NAN, fs_n, m_nm),
            1 => (fn_n, f64::INFINITY, m_nm),
            2 => (fn_n, fs_n, f64::NEG_INFINITY),
            3 => (0.0, 0.0, 0.0),
            // compression well past the strength: never a tensile break
            4 => (1e3 * sc * g.area_m2, fs_n, 0.0),
            _ => (fn_n, fs_n, m_nm),
        };
        let (sig, tau) = parallel_bond::parallel_bond_stresses(&g, fn_n, fs_n, m_nm);
        let want = parallel_bond::parallel_bond_check(sig, tau, sc, tc);
        let got = parallel_bond::parallel_bond_break(&g, fn_n, fs_n, m_nm, sc, tc);
        assert_eq!(
            got, want,
            "state {n}: Fn {fn_n:e} Fs {fs_n:e} M {m_nm:e}, sigma {sig:e}/{sc:e}, tau {tau:e}/{tc:e}"
        );
        if (sig / sc - 1.0).abs() < 1e-12 || (tau / tc - 1.0).abs() < 1e-12 {
            near += 1;
        }
        match want {
            Some(BreakMode::Tensile) => broken[0] += 1,
            Some(BreakMode::Shear) => broken[1] += 1,
            None => {}
        }
    }
    // the sample reaches both sides of both strengths, and the ULP neighbourhood of each
    assert!(near > 50_000 && broken[0] > 50_000 && broken[1] > 20_000, "near {near}, broken {broken:?}");
}

/// A time step far above the critical one: the solver stops with a blow-up error naming the
/// step and the time step as the likely cause, instead of running on; the same pair at the
/// critical step's fraction runs on.
#[test]
fn too_large_a_time_step_is_a_blow_up_error() {
    let t = table();
    let r = 24e-6;
    let p = pair(r, -0.02 * r, &t);
    let sys = bonded_system(p, &t, 0.01, 0.7);
    let critical = sys.critical_time_step();
    assert!(critical.is_finite() && critical > 0.0);
    let mut ok = sys.clone();
    ok.settings.dt_s = 0.8 * critical;
    CpuSolver::new(ok).advance(2000).expect("a stable step runs");
    let mut bad = sys;
    bad.settings.dt_s = 50.0 * critical;
    bad.particles.vx[1] = 1.0;
    let err = CpuSolver::new(bad).advance(2000).expect_err("an unstable step must be an error");
    let msg = err.to_string();
    assert!(msg.contains("blow-up at step") && msg.contains("time step too large"), "{msg}");
}

/// Rolling resistance (physics::rolling) on an unbonded pair of equal disks pressed together and
/// spun in opposite senses (pure rolling: no slip at the contact point, so the shear spring stays
/// at zero) with their translation pinned: while elastic, the relative rotation is a harmonic
/// oscillator, theta'' = -2 k_r theta / I, so the moment peaks at k_r (2 w0) / Omega with
/// Omega = sqrt(2 k_r / I) a quarter period T / 4 = pi / (2 Omega) after the start, and the energy
/// (spin plus rolling spring) is conserved; with a small coefficient the moment saturates at
/// mu_r R_bar Fn.
#[test]
fn rolling_resistance_oscillates_then_saturates() {
    use gpu_dem::physics::rolling;
    let t = table();
    let r = 24e-6;
    let overlap = 1e-7;
    let w0 = 50.0;
    for (mu_r, elastic) in [(1e6, true), (1e-4, false)] {
        let mut p = pair(r, -overlap, &t);
        for i in 0..2 {
            p.mass[i] = 1e30;
            p.friction[i] = 0.8;
        }
        p.w[0] = -w0;
        p.w[1] = w0;
        let inertia = p.inertia[0];
        let mut sys = bonded_system(p, &t, -1.0, 0.0);
        sys.settings.rolling_mu = [mu_r, 0.0, 0.0];
        let kn = contact::series_stiffness(sys.particles.kn_ball[0], sys.particles.kn_ball[1]);
        let rbar = rolling::effective_radius(r, r);
        let kr = rolling::rolling_stiffness(kn / t.kappa, rbar);
        let omega = (2.0 * kr / inertia).sqrt();
        let dt = 0.002 / omega;
        sys.settings.dt_s = dt;
        let mut s = CpuSolver::new(sys);
        let quarter = (std::f64::consts::FRAC_PI_2 / omega / dt).round() as usize;
        let (mut mmax, mut at, mut e_err) = (0.0f64, 0usize, 0.0f64);
        let e0 = inertia * w0 * w0;
        for n in 1..=2 * quarter {
            s.step().unwrap();
            let c = s.contacts()[0];
            assert_eq!(c.fs, 0.0, "pure rolling must not load the shear spring");
            if c.mr.abs() > mmax {
                mmax = c.mr.abs();
                at = n;
            }
            // spin at the half step, spring at the full step: compare at the mean spin
            let p = &s.sys.particles;
            let e = 0.5 * inertia * (p.w[0] * p.w[0] + p.w[1] * p.w[1]) + 0.5 * c.mr * c.mr / kr;
            e_err = e_err.max(rel(e, e0));
        }
        if elastic {
            let want = kr * 2.0 * w0 / omega;
            assert!(rel(mmax, want) < 2e-3, "peak moment {mmax} vs k_r 2 w0 / Omega {want}");
            assert!(
                (at as f64 - quarter as f64).abs() <= 0.01 * quarter as f64,
                "peak at step {at}, quarter period {quarter}"
            );
            assert!(e_err < 5e-3, "energy drift {e_err}");
        } else {
            let fnn = kn * overlap;
            let want = mu_r * rbar * fnn;
            assert!(rel(mmax, want) < 1e-9, "saturated moment {mmax} vs mu_r R_bar Fn {want}");
            // slipping in rolling dissipates: the spin has slowed
            let p = &s.sys.particles;
            assert!(p.w[1] < w0, "spin {} did not slow", p.w[1]);
        }
    }
}

/// The density-scaling target under a limit on the added mass, against its closed form: N soft
/// particles (mass 1, stiffness 1) and one stiff one (mass 1, stiffness k). Scaling to a step t
/// leaves the soft ones (t < 1) and gives the stiff one the mass k t^2, so the total stays within
/// (1 + c)(N + 1) up to t = sqrt(((1 + c)(N + 1) - N) / k).
#[test]
fn limited_density_scaling_target_meets_its_closed_form() {
    use gpu_dem::physics::timestep::limited_target;
    let (n, k) = (99usize, 400.0_f64);
    let mut mass = vec![1.0; n + 1];
    let mut kt = vec![1.0; n + 1];
    kt[n] = k;
    let inertia = mass.clone();
    let kr = vec![0.0; n + 1];
    let dt_min = (1.0 / k).sqrt();
    for c in [0.0, 0.01, 0.1, 0.5] {
        let t = limited_target(&mass, &inertia, &kt, &kr, dt_min, 1.0, c);
        let closed = (((1.0 + c) * (n as f64 + 1.0) - n as f64) / k).sqrt();
        assert!((t - closed).abs() <= 1e-12 * closed, "c {c}: {t} against {closed}");
    }
    // a limit the median step already meets: the median step itself
    assert_eq!(limited_target(&mass, &inertia, &kt, &kr, dt_min, 1.0, 10.0), 1.0);
    // the rotational inertia is limited as well: the stiff particle's rotation alone binds here
    let kr2: Vec<f64> = (0..=n).map(|i| if i == n { k } else { 0.0 }).collect();
    mass[n] = 1e6; // no translational scaling needed
    let t = limited_target(&mass, &inertia, &vec![0.0; n + 1], &kr2, dt_min, 1.0, 0.1);
    let closed = ((1.1 * (n as f64 + 1.0) - n as f64) / k).sqrt();
    assert!((t - closed).abs() <= 1e-12 * closed, "{t} against {closed}");
}

/// On a coarse CoX90-WC10 beam the scenes' default (`solver.max_added_mass` 0.1) holds the mass that
/// density scaling adds to 10% of the beam's (the unlimited rule adds more than twice the beam's),
/// at a step between the unscaled and the unlimited one; `max_added_mass=100` is the unlimited
/// rule bit for bit; CoX100, where scaling to the median adds about 3%, is not changed by the limit.
#[test]
fn density_scaling_adds_at_most_the_scenes_mass_limit() {
    use gpu_dem::lab::job::{prepare_time_step, Test};
    use gpu_dem::scene::{load_scene, Resolution};
    let prepared = |scene: &str, sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let ls = load_scene(scene, &sets, None).unwrap();
        let sp = gpu_dem::specimen::build(&ls, Test::Bending.shape(), Resolution::Coarse, 1).unwrap();
        let mut sys = sp.system;
        let m_real: f64 = sys.particles.mass.iter().sum();
        let added = prepare_time_step(&ls, &mut sys).unwrap();
        let m: f64 = sys.particles.mass.iter().sum();
        let i: f64 = sys.particles.inertia.iter().sum();
        // what result.json reports as `density_scaling_added_mass`
        assert!((added - (m / m_real - 1.0)).abs() < 1e-12, "{added}");
        (sys.settings.dt_s, m, i, sys.particles.mass.clone())
    };
    let (dt0, m0, i0, _) = prepared("coX90wc10", &["solver.density_scaling=false"]);
    let (dt, m, i, _) = prepared("coX90wc10", &[]);
    let (dt_free, m_free, _, masses_free) = prepared("coX90wc10", &[gpu_dem::calibrate::eval::UNLIMITED_DENSITY_SCALING]);
    assert!(m <= 1.1 * m0 && m > 1.0999 * m0, "added mass {}", m / m0 - 1.0);
    assert!(i <= 1.1 * i0, "added inertia {}", i / i0 - 1.0);
    assert!(m_free > 2.0 * m0, "the unlimited rule adds {}", m_free / m0 - 1.0);
    assert!(dt > 1.5 * dt0 && dt < 0.6 * dt_free, "steps {dt0:e} < {dt:e} < {dt_free:e}");
    let (dt_legacy, masses_legacy) = {
        let ls = load_scene("coX90wc10", &[], None).unwrap();
        let mut sys = gpu_dem::specimen::build(&ls, Test::Bending.shape(), Resolution::Coarse, 1).unwrap().system;
        (sys.set_time_step(ls.scene.solver.dt_safety, true), sys.particles.mass.clone())
    };
    assert_eq!(dt_free.to_bits(), dt_legacy.to_bits());
    assert_eq!(masses_free, masses_legacy);
    let (dt_co, m_co, _, _) = prepared("coX100", &[]);
    let (dt_co_free, m_co_free, _, _) = prepared("coX100", &[gpu_dem::calibrate::eval::UNLIMITED_DENSITY_SCALING]);
    assert_eq!((dt_co.to_bits(), m_co.to_bits()), (dt_co_free.to_bits(), m_co_free.to_bits()));
}

/// Energy conservation of a bonded lattice: the coarse hexagonal beam of CoX100 (every neighbour
/// bonded, 2,539 particles), free (no walls), undamped, at its physical density, set vibrating
/// with a smooth transverse velocity `v_y = A sin(2 pi x / L)`. Kinetic energy turns into the
/// strain energy of the contact springs and parallel bonds and back; their sum, taken at the
/// step of the last force evaluation (`System::energy`), stays constant to the leapfrog's
/// error, which falls as dt^2: run over the same time at 0.8 and 0.4 of the critical step, the
/// worst deviation falls by about four.
#[test]
fn undamped_bonded_lattice_conserves_energy() {
    let ls = gpu_dem::scene::load_scene("coX100", &["specimen.packing=Hexagonal".into()], None).unwrap();
    let mut base = gpu_dem::specimen::build(&ls, gpu_dem::specimen::SpecimenShape::Bending, gpu_dem::scene::Resolution::Coarse, 1)
        .unwrap()
        .system;
    base.walls.clear();
    base.settings.damping = 0.0;
    let [x0, _, x1, _] = base.bounds();
    let len = x1 - x0;
    let amp = 0.02;
    for i in 0..base.particles.len() {
        base.particles.vy[i] = amp * (2.0 * std::f64::consts::PI * (base.particles.x[i] - x0) / len).sin();
    }
    let n_bonds = base.bonds.len();
    assert!(n_bonds > 2 * base.particles.len(), "{n_bonds} bonds");
    let run = |safety: f64, samples: usize, every: u64| {
        let mut sys = base.clone();
        sys.set_time_step(safety, false);
        let mut s = CpuSolver::with_threads(sys, Some(1));
        let energy = |s: &mut CpuSolver| {
            let e = s.system().energy();
            (e.kinetic_j, e.bond_strain_j)
        };
        let (ke0, u0) = energy(&mut s);
        assert!(u0 < 1e-9 * ke0, "the specimen starts force-free: U {u0} J against KE {ke0} J");
        let e0 = ke0 + u0;
        let (mut ke_min, mut u_max, mut worst) = (ke0, 0.0f64, 0.0f64);
        for _ in 0..samples {
            s.advance(every).unwrap();
            let (ke, u) = energy(&mut s);
            ke_min = ke_min.min(ke);
            u_max = u_max.max(u);
            worst = worst.max(((ke + u) - e0).abs() / e0);
        }
        let (cb, pb) = s.system().intact_counts();
        assert_eq!((cb, pb), (n_bonds, n_bonds), "no bond may break");
        eprintln!(
            "safety {safety}: E0 {e0:.4e} J; KE down to {:.3} of it, U up to {:.3}; worst energy error {worst:.2e}",
            ke_min / e0,
            u_max / e0
        );
        (ke_min / e0, u_max / e0, worst)
    };
    let (ke_min, u_max, coarse) = run(0.8, 160, 50);
    let (_, _, fine) = run(0.4, 160, 100);
    // the energy did move between the two forms (the test sees the springs, not a drifting body)
    assert!(ke_min < 0.7 && u_max > 0.3, "KE min {ke_min}, U max {u_max} of E0");
    // (measured: 5.1e-5 at 0.8, 1.1e-5 at 0.4)
    assert!(coarse < 2e-4, "energy error {coarse:.2e} at 0.8 of the critical step");
    assert!(fine < coarse / 3.0, "energy error {coarse:.2e} at 0.8, {fine:.2e} at 0.4: not second order");
}

/// A time step above the critical one that the solver's own checks do not catch at once (1.5 x
/// the critical step: no particle moves by a radius in one step before the loading stops) makes
/// a coarse coX100 beam's energy grow several hundred times past the wall's work within 150
/// steps; the bonds break, the force drops and, without the energy balance, the run ends as a
/// "failure" with a TRS a fraction of the stable one. The lab loop's energy check (run before
/// every stop and every 200 samples) makes it a blow-up error naming the step and the likely cause.
#[test]
fn growing_energy_in_a_loading_is_a_blow_up_error() {
    let unstable = |ratio: f64| unstable_beam(&gpu_dem::lab::job::cpu_factory, ratio);
    let err = unstable(2.0).err().expect("the unstable beam must be an error").to_string();
    assert!(
        err.contains("blow-up at step") && err.contains("energy is growing") && err.contains("time step too large"),
        "{err}"
    );
    // the same run without the energy check ends as a failure, and a wrong one
    let unchecked = unstable(f64::INFINITY).expect("without the check the run reports a result");
    let trs = unchecked.measured.strength_mpa();
    eprintln!("unchecked: {} steps, TRS {trs:.1} MPa; checked: {err}", unchecked.run.steps);
    assert!(unchecked.run.steps < 1_000 && trs < 300.0, "{} steps, TRS {trs} MPa", unchecked.run.steps);
}

/// A pair bonded across a gap (0.05 R), its bonds broken, pushed to a gap of 0.02 R: with the
/// default reference (`Installation`) its contact pushes back with kn (U - U_ref) = kn 0.03 R
/// while the disks do not touch; with `extensions.broken_pair_contact = Touching` (PFC2D's linear
/// contact) it carries nothing until they touch, then kn U. A pair bonded with overlap keeps its
/// reference either way (no force jump when its bonds break).
#[test]
fn a_broken_pair_bonded_across_a_gap_pushes_only_once_touching() {
    use gpu_dem::specimen::bonds::{install_bonds, near_pairs};
    use gpu_dem::state::BondScale;
    let t = table();
    let r = 24e-6;
    let force_at = |touching: bool, gap0: f64, gap: f64| -> f64 {
        let mut p = pair(r, gap0, &t);
        pin(&mut p, 0);
        pin(&mut p, 1);
        let scale = BondScale {
            touching_after_break: touching,
            ..Default::default()
        };
        let mut sys = bonded_system(p, &t, 0.1, 0.0);
        let (bonds, params) = install_bonds(&sys.particles, &near_pairs(&sys.particles, 0.1), &t, &scale);
        assert_eq!(bonds.len(), 1);
        (sys.bonds, sys.bond_params) = (bonds, params);
        sys.bonds[0].cb_intact = false;
        sys.bonds[0].pb_intact = false;
        sys.particles.x[1] = 2.0 * r + gap;
        let kn = sys.bond_params[0].kn;
        let mut s = CpuSolver::new(sys);
        s.step().unwrap();
        // force on particle 1 along +x, over kn
        s.sys.particles.fx[1] / kn
    };
    // bonded across a gap of 0.05 R, now 0.02 R apart
    let (g0, g) = (0.05 * r, 0.02 * r);
    assert!(rel(force_at(false, g0, g), g0 - g) < 1e-9, "{}", force_at(false, g0, g));
    assert_eq!(force_at(true, g0, g), 0.0);
    // pushed into an overlap of 0.01 R: kn U with Touching, kn (U - U_ref) by default
    assert!(rel(force_at(true, g0, -0.01 * r), 0.01 * r) < 1e-9, "{}", force_at(true, g0, -0.01 * r));
    assert!(rel(force_at(false, g0, -0.01 * r), 0.06 * r) < 1e-9);
    // bonded with an overlap of 0.01 R: the same reference either way
    let o = -0.01 * r;
    assert_eq!(force_at(true, o, -0.02 * r).to_bits(), force_at(false, o, -0.02 * r).to_bits());
    assert!(rel(force_at(true, o, -0.02 * r), 0.01 * r) < 1e-9);
}

/// Cundall's local damping on a bonded pair oscillating along its axis (one disk pinned, the
/// other started from rest position with a speed): the force is reduced by alpha where it drives
/// the motion and raised where it opposes it, so each half-cycle's amplitude is the last times
/// sqrt((1 - alpha) / (1 + alpha)) (energy balance of the two quarter-cycles), and the first
/// amplitude is v0 / omega / sqrt(1 + alpha).
#[test]
fn local_damping_decays_by_its_closed_form_ratio() {
    let t = unbreakable(table());
    let r = 24e-6;
    for alpha in [0.1, 0.3, 0.7] {
        let mut p = pair(r, 0.0, &t);
        pin(&mut p, 0);
        let v0 = 0.01;
        p.vx[1] = v0;
        let mut sys = bonded_system(p, &t, 0.01, alpha);
        let bp = sys.bond_params[0];
        let k = bp.kn + bp.pb.kn_area_n_m;
        let m = sys.particles.mass[1];
        let omega = (k / m).sqrt();
        // 4000 steps per period: the damping force flips with the velocity's sign within a step,
        // an error of order one step per half-cycle (2% at 600 steps per period and alpha 0.7)
        let dt = 2.0 * std::f64::consts::PI / omega / 4000.0;
        sys.settings.dt_s = dt;
        let x0 = sys.particles.x[1];
        let mut s = CpuSolver::new(sys);
        // the extremes of the displacement, by sign changes of the velocity
        let mut extremes = Vec::new();
        let mut last_v = v0;
        for _ in 0..20_000 {
            s.step().unwrap();
            let v = s.sys.particles.vx[1];
            if v.signum() != last_v.signum() && last_v != 0.0 {
                extremes.push((s.sys.particles.x[1] - x0).abs());
            }
            last_v = v;
            if extremes.len() == 4 {
                break;
            }
        }
        assert_eq!(extremes.len(), 4, "alpha {alpha}: {extremes:?}");
        let a1 = v0 / omega / (1.0 + alpha).sqrt();
        assert!(rel(extremes[0], a1) < 0.01, "alpha {alpha}: first amplitude {} vs {a1}", extremes[0]);
        let ratio = ((1.0 - alpha) / (1.0 + alpha)).sqrt();
        for w in extremes.windows(2) {
            assert!(rel(w[1] / w[0], ratio) < 0.01, "alpha {alpha}: ratio {} vs {ratio} ({extremes:?})", w[1] / w[0]);
        }
    }
}

/// Two bonded disks (both pinned) sheared at constant speed across their axis: the contact bond
/// breaks in shear when its shear force k_s y reaches its shear strength (a force, 2 R t tau_cb),
/// the parallel bond in shear when |F_s| / A = k_s_bar y reaches tau_c; after the contact bond's
/// break its shear force is held to the Coulomb limit mu F_n, here 0 (the disks do not overlap).
/// The parallel bond's shear strength is lowered to 2e7 Pa so that it breaks at y = 1.9 um, 4% of
/// the pair's diameter, where the axis has turned by 0.04 rad (with the paper's 3e8 Pa it breaks at
/// 28 um, 31 degrees of turn, where shear along the turning tangent is no longer y).
#[test]
fn bonded_pair_in_shear_breaks_at_its_shear_strengths() {
    use gpu_dem::material::{pair_index, Kind};
    let mut t = table();
    t.pair[pair_index(Kind::Co, Kind::Co)].parallel_bond_shear_strength_pa = 2e7;
    let r = 24e-6;
    let mut p = pair(r, 0.0, &t);
    pin(&mut p, 0);
    pin(&mut p, 1);
    let v = 0.1;
    p.vy[1] = v;
    let mut sys = bonded_system(p, &t, 0.01, 0.0);
    let bp = sys.bond_params[0];
    let dt = 1e-9;
    sys.settings.dt_s = dt;
    let mut s = CpuSolver::new(sys);
    let mut events = Vec::new();
    let mut after_cb = Vec::new();
    for _ in 0..100_000 {
        s.step().unwrap();
        events.extend(s.take_break_events());
        let b = s.sys.bonds[0];
        if !b.cb_intact {
            after_cb.push(b.cs_fs);
        }
        if !b.pb_intact {
            break;
        }
    }
    assert_eq!(events.len(), 2, "{events:?}");
    let y_at = |e: &gpu_dem::state::BreakEvent| v * dt * e.step as f64;
    // the shear displacement at each break against its closed form (to the step: v dt = 1e-10 m)
    let cb = events.iter().find(|e| e.part == BondPart::Contact).expect("a contact-bond break");
    let pb = events.iter().find(|e| e.part == BondPart::Parallel).expect("a parallel-bond break");
    assert_eq!((cb.mode, pb.mode), (BreakMode::Shear, BreakMode::Shear), "{events:?}");
    let y_cb = bp.cb_shear_n / bp.ks;
    let y_pb = bp.pb_shear_strength_pa * bp.pb.area_m2 / bp.pb.ks_area_n_m;
    assert!(rel(y_at(cb), y_cb) < 2e-3, "contact bond broke at y = {}, expected {y_cb}", y_at(cb));
    assert!(rel(y_at(pb), y_pb) < 2e-3, "parallel bond broke at y = {}, expected {y_pb}", y_at(pb));
    // Coulomb after the break: no overlap, no shear force
    assert!(
        !after_cb.is_empty() && after_cb.iter().all(|&f| f == 0.0),
        "{:?}",
        &after_cb[..after_cb.len().min(5)]
    );
}
