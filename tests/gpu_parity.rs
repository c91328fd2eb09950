//! GPU vs CPU parity on lavapipe (or any adapter): integer stages exactly, laws to a few f32
//! ULP, a short bonded run within a justified tolerance, run-to-run bit-identity, the
//! double-single position precision, and ensembles (a member equals its solo run bit for bit).
//! Without an adapter: SKIP outside CI, failure in CI (CI=true).

use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::solver::cpu::{self, CpuSolver};
use gpu_dem::solver::gpu::{self, laws, scan, GpuContext, GpuEnsemble, GpuOptions, GpuSolver};
use gpu_dem::solver::grid::{exclusive_scan, CellGrid};
use gpu_dem::solver::Solver;
use gpu_dem::specimen::{self, SpecimenShape};
use gpu_dem::state::{System, Wall, WallShape};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::{Arc, OnceLock};

fn ctx() -> Option<Arc<GpuContext>> {
    static C: OnceLock<Option<Arc<GpuContext>>> = OnceLock::new();
    C.get_or_init(gpu::open_device_for_tests).clone()
}

/// Coarse random bending specimen of coX100 (seed 7), time step set (density scaling).
fn random_specimen() -> System {
    static S: OnceLock<System> = OnceLock::new();
    S.get_or_init(|| {
        let ls = load_scene("coX100", &[], None).expect("scene (run from the repo root)");
        let mut sys = specimen::build(&ls, SpecimenShape::Bending, Resolution::Coarse, 7).expect("genesis").system;
        sys.set_time_step(0.8, true);
        sys
    })
    .clone()
}

fn hex_specimen() -> System {
    static S: OnceLock<System> = OnceLock::new();
    S.get_or_init(|| {
        let ls = load_scene("coX100", &["specimen.packing=Hexagonal".into()], None).expect("scene");
        let mut sys = specimen::build(&ls, SpecimenShape::Bending, Resolution::Coarse, 1).expect("genesis").system;
        sys.set_time_step(0.8, true);
        sys
    })
    .clone()
}

/// Platens just off the bounding box (bottom fixed, top moving down at `v`). The small gaps
/// (1.23e-8 m, 1e-8 m) keep the first contacts clear of the degenerate overlap 0 +- rounding,
/// where Cundall's damping (sign of a velocity that is 0 +- rounding) would make either path's
/// result depend on the last bit of a position.
fn add_platens(sys: &mut System, v: f64) {
    let mut b = sys.bounds();
    b[3] += 1.23e-8;
    b[1] -= 1e-8;
    sys.walls.push(Wall {
        name: "bottom".into(),
        shape: WallShape::Line {
            px: 0.5 * (b[0] + b[2]),
            py: b[1],
            nx: 0.0,
            ny: 1.0,
        },
        vx: 0.0,
        vy: 0.0,
        friction: 0.5,
    });
    sys.walls.push(Wall {
        name: "top".into(),
        shape: WallShape::Line {
            px: 0.5 * (b[0] + b[2]),
            py: b[3],
            nx: 0.0,
            ny: -1.0,
        },
        vx: 0.0,
        vy: -v,
        friction: 0.5,
    });
}

fn ulp_diff(a: f32, b: f32) -> u64 {
    if a == b {
        return 0;
    }
    let key = |x: f32| {
        let i = x.to_bits() as i32;
        if i < 0 {
            (i32::MIN as i64) - i as i64
        } else {
            i as i64
        }
    };
    (key(a) - key(b)).unsigned_abs()
}

// ---------------------------------------------------------------- integer stages

#[test]
fn scan_matches_cpu_on_awkward_lengths() {
    let Some(c) = ctx() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for n in [1usize, 255, 256, 257, 511, 512, 513, 100003, 262145] {
        let v: Vec<u32> = (0..n).map(|_| rng.random_range(0..7)).collect();
        let mut want = v.clone();
        exclusive_scan(&mut want);
        let got = scan::exclusive_scan_gpu(&c, &v).unwrap();
        assert_eq!(got, want, "scan of length {n}");
    }
}

#[test]
fn cells_counts_sorted_order_and_candidates_match_cpu() {
    let Some(c) = ctx() else { return };
    let sys = random_specimen();
    let opts = GpuOptions {
        grid_margin_cells: 0,
        ..Default::default()
    };
    let mut g = GpuSolver::with_context(c, sys.clone(), opts).unwrap();
    g.advance(1).unwrap(); // the first step rebuilds from the upload positions
    let p = &sys.particles;
    let rmax = p.radius.iter().cloned().fold(0.0, f64::max);
    let grid = CellGrid::build(&p.x, &p.y, 2.0 * rmax + sys.settings.skin_m);
    let (cell_of, start, sorted) = g.engine.read_cells().unwrap();
    assert_eq!(g.engine.n_cells, grid.nx * grid.ny);
    assert_eq!(cell_of, grid.cell_of, "cell ids");
    assert_eq!(start, grid.start, "scanned counts (cell starts)");
    assert_eq!(sorted, grid.sorted, "sorted order");
    let cpu = CpuSolver::new(sys.clone());
    let want: Vec<(u32, u32)> = cpu.contacts().iter().map(|c| (c.i, c.j)).collect();
    let got: Vec<(u32, u32)> = g.engine.read_contacts().unwrap().iter().map(|c| (c.0, c.1)).collect();
    eprintln!("{} particles, {} cells, {} unbonded candidates", p.len(), start.len() - 1, want.len());
    assert_eq!(got, want, "unbonded contact candidates");
}

/// Random velocities of the order that breaks a parallel bond in one step: the break flags and
/// events of the first step equal the CPU's.
#[test]
fn broken_bond_flags_match_cpu() {
    let Some(c) = ctx() else { return };
    let mut sys = random_specimen();
    let dt = sys.settings.dt_s;
    let bp = &sys.bond_params[0];
    let v_break = bp.pb_normal_strength_pa / (bp.pb.kn_area_n_m / bp.pb.area_m2) / dt;
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for i in 0..sys.particles.len() {
        sys.particles.vx[i] = rng.random_range(-0.25..0.25) * v_break;
        sys.particles.vy[i] = rng.random_range(-0.25..0.25) * v_break;
        sys.particles.w[i] = rng.random_range(-0.25..0.25) * v_break / sys.particles.radius[i];
    }
    let mut cpu = CpuSolver::new(sys.clone());
    let mut g = GpuSolver::with_context(c, sys, GpuOptions::default()).unwrap();
    cpu.advance(1).unwrap();
    g.advance(1).unwrap();
    let cs = &cpu.system().bonds;
    let gs = g.engine.read_bond_state().unwrap();
    let want: Vec<u32> = cs.iter().map(|b| b.cb_intact as u32 | (b.pb_intact as u32) << 1).collect();
    let got: Vec<u32> = gs.iter().map(|s| s.flags).collect();
    let broken = want.iter().filter(|&&f| f != 3).count();
    eprintln!("{} of {} bonds broke a part in step 1", broken, want.len());
    assert!(broken > want.len() / 10 && broken < want.len(), "the test should break some bonds, not all");
    assert_eq!(got, want, "intact flags after one step");
    let key = |e: &gpu_dem::state::BreakEvent| (e.step, e.bond, e.i, e.j, e.pair, e.part as u8, e.mode as u8);
    let ce: Vec<_> = cpu.take_break_events().iter().map(key).collect();
    let ge: Vec<_> = g.take_break_events().iter().map(key).collect();
    assert_eq!(ge, ce, "break events");
}

// ---------------------------------------------------------------- laws

/// Each WGSL law against its Rust original evaluated in f64 on the same (f32) inputs, rounded to
/// f32. Bound: 4 ULP of the output, where the output's magnitude is not the result of a
/// cancellation (for the sums, the ULP is taken of the largest term instead).
#[test]
fn laws_match_cpu_within_a_few_ulp() {
    use gpu_dem::physics::{self, contact, contact_bond, damping, parallel_bond, rolling, PairKinematics};
    let Some(c) = ctx() else { return };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut cases: Vec<(u32, Vec<f32>)> = Vec::new();
    let mut want: Vec<Vec<(f64, f64)>> = Vec::new(); // (value, scale of the largest term)
    let f = |x: f32| x as f64;
    for _ in 0..400 {
        let r = |rng: &mut ChaCha8Rng, a: f64, b: f64| rng.random_range(a..b) as f32;
        // pair kinematics of a typical pair
        let (ri, rj) = (r(&mut rng, 1e-4, 2e-4), r(&mut rng, 1e-4, 2e-4));
        let ang = r(&mut rng, 0.0, std::f64::consts::TAU);
        let d = (f(ri) + f(rj)) * (1.0 + rng.random_range(-1e-3..1e-3));
        let (dx, dy) = ((d * (ang as f64).cos()) as f32, (d * (ang as f64).sin()) as f32);
        let (dvx, dvy, wi, wj) = (
            r(&mut rng, -1e-2, 1e-2),
            r(&mut rng, -1e-2, 1e-2),
            r(&mut rng, -50.0, 50.0),
            r(&mut rng, -50.0, 50.0),
        );
        let xs = vec![dx, dy, ri, rj, dvx, dvy, wi, wj];
        let k = physics::pair_kinematics(f(dx), f(dy), f(ri), f(rj), f(dvx), f(dvy), f(wi), f(wj));
        let vscale = f(dvx).abs() + f(dvy).abs() + (f(wi) * k.arm_i_m).abs() + (f(wj) * k.arm_j_m).abs();
        cases.push((laws::fid::PAIR_KINEMATICS, xs.clone()));
        want.push(vec![
            (k.nx, 1.0),
            (k.ny, 1.0),
            (k.dist_m, k.dist_m),
            (k.overlap_m, f(ri) + f(rj)),
            (k.vn_m_s, vscale),
            (k.vs_m_s, vscale),
            (k.wrel_rad_s, f(wi).abs() + f(wj).abs()),
            (k.arm_i_m, k.arm_i_m),
            (k.arm_j_m, k.arm_j_m),
        ]);
        // resultant
        let (fnn, fss, mm) = (r(&mut rng, -1e3, 1e3), r(&mut rng, -1e3, 1e3), r(&mut rng, -0.1, 0.1));
        let mut xr = xs.clone();
        xr.extend([fnn, fss, mm]);
        let pr = physics::pair_resultant(&k, f(fnn), f(fss), f(mm));
        let fsc = f(fnn).abs() + f(fss).abs();
        let msc = k.arm_i_m.max(k.arm_j_m) * f(fss).abs() + f(mm).abs();
        cases.push((laws::fid::PAIR_RESULTANT, xr));
        want.push(vec![(pr.fx_on_j, fsc), (pr.fy_on_j, fsc), (pr.m_on_i, msc), (pr.m_on_j, msc)]);
        // scalar laws
        let (ka, kb) = (r(&mut rng, 1e9, 1e12), r(&mut rng, 1e9, 1e12));
        let s = contact::series_stiffness(f(ka), f(kb));
        cases.push((laws::fid::SERIES_STIFFNESS, vec![ka, kb]));
        want.push(vec![(s, s)]);
        let ov = r(&mut rng, -1e-6, 1e-6);
        let bonded = rng.random_bool(0.5);
        let lf = contact::linear_normal_force(f(ka), f(ov), bonded);
        cases.push((laws::fid::LINEAR_NORMAL_FORCE, vec![ka, ov, bonded as u8 as f32]));
        want.push(vec![(lf, lf.abs())]);
        let (fs0, ks, dus, mu, fnc) = (
            r(&mut rng, -1e3, 1e3),
            r(&mut rng, 1e9, 1e11),
            r(&mut rng, -1e-8, 1e-8),
            r(&mut rng, 0.1, 0.9),
            r(&mut rng, -1e3, 2e3),
        );
        let (sf, slip) = contact::shear_force_coulomb(f(fs0), f(ks), f(dus), f(mu), f(fnc), bonded);
        cases.push((laws::fid::SHEAR_FORCE_COULOMB, vec![fs0, ks, dus, mu, fnc, bonded as u8 as f32]));
        want.push(vec![(sf, f(fs0).abs() + (f(ks) * f(dus)).abs()), (slip as u8 as f64, 1.0)]);
        let (cn, cs) = (r(&mut rng, 0.0, 1e3), r(&mut rng, 0.0, 1e3));
        let mode = |m: Option<physics::BreakMode>| match m {
            None => 0.0,
            Some(physics::BreakMode::Tensile) => 1.0,
            Some(physics::BreakMode::Shear) => 2.0,
        };
        cases.push((laws::fid::CONTACT_BOND_CHECK, vec![fnc, fs0, cn, cs]));
        want.push(vec![(mode(contact_bond::contact_bond_check(f(fnc), f(fs0), f(cn), f(cs))), 1.0)]);
        let md = if rng.random_bool(0.5) {
            physics::BreakMode::Tensile
        } else {
            physics::BreakMode::Shear
        };
        let ab = contact_bond::after_contact_bond_break(md, f(fnc), f(fs0), f(mu));
        cases.push((laws::fid::AFTER_CONTACT_BOND_BREAK, vec![mode(Some(md)) as f32, fnc, fs0, mu]));
        want.push(vec![(ab.0, ab.0.abs()), (ab.1, ab.1.abs())]);
        let (lam, e, kb2) = (r(&mut rng, 0.5, 1.0), r(&mut rng, 1e9, 1e11), r(&mut rng, 1.0, 3.0));
        let g = parallel_bond::parallel_bond_geometry(f(ri), f(rj), f(lam), f(e), f(kb2));
        cases.push((laws::fid::PARALLEL_BOND_GEOMETRY, vec![ri, rj, lam, e, kb2]));
        want.push(vec![
            (g.radius_m, g.radius_m),
            (g.area_m2, g.area_m2),
            (g.inertia_m4, g.inertia_m4),
            (g.kn_area_n_m, g.kn_area_n_m),
            (g.ks_area_n_m, g.ks_area_n_m),
            (g.kn_inertia_nm_rad, g.kn_inertia_nm_rad),
        ]);
        let g32 = [
            g.radius_m as f32,
            g.area_m2 as f32,
            g.inertia_m4 as f32,
            g.kn_area_n_m as f32,
            g.ks_area_n_m as f32,
            g.kn_inertia_nm_rad as f32,
        ];
        let gg = parallel_bond::ParallelBondGeometry {
            radius_m: f(g32[0]),
            area_m2: f(g32[1]),
            inertia_m4: f(g32[2]),
            kn_area_n_m: f(g32[3]),
            ks_area_n_m: f(g32[4]),
            kn_inertia_nm_rad: f(g32[5]),
        };
        let dtt = r(&mut rng, 1e-9, 1e-7);
        let inc = parallel_bond::parallel_bond_increment(&gg, f(fnn), f(fss), f(mm), f(dvx), f(dvy), f(wi), f(dtt));
        let mut xi = g32.to_vec();
        xi.extend([fnn, fss, mm, dvx, dvy, wi, dtt]);
        cases.push((laws::fid::PARALLEL_BOND_INCREMENT, xi));
        want.push(vec![
            (inc.0, f(fnn).abs() + (gg.kn_area_n_m * f(dvx) * f(dtt)).abs()),
            (inc.1, f(fss).abs() + (gg.ks_area_n_m * f(dvy) * f(dtt)).abs()),
            (inc.2, f(mm).abs() + (gg.kn_inertia_nm_rad * f(wi) * f(dtt)).abs()),
        ]);
        let st = parallel_bond::parallel_bond_stresses(&gg, f(fnn), f(fss), f(mm));
        let mut xs2 = g32.to_vec();
        xs2.extend([fnn, fss, mm]);
        cases.push((laws::fid::PARALLEL_BOND_STRESSES, xs2));
        want.push(vec![
            (st.0, (f(fnn) / gg.area_m2).abs() + f(mm).abs() * gg.radius_m / gg.inertia_m4),
            (st.1, st.1),
        ]);
        let (sn, ss) = (r(&mut rng, 1e6, 1e9), r(&mut rng, 1e6, 1e9));
        cases.push((laws::fid::PARALLEL_BOND_CHECK, vec![st.0 as f32, st.1 as f32, sn, ss]));
        want.push(vec![(
            mode(parallel_bond::parallel_bond_check(f(st.0 as f32), f(st.1 as f32), f(sn), f(ss))),
            1.0,
        )]);
        let alpha = r(&mut rng, 0.0, 1.0);
        let vv = if rng.random_bool(0.1) { 0.0 } else { dvx };
        let ld = damping::local_damping(f(fnn), f(vv), f(alpha));
        cases.push((laws::fid::LOCAL_DAMPING, vec![fnn, vv, alpha]));
        want.push(vec![(ld, ld.abs())]);
        // wall contact
        let (wov, wnx) = (r(&mut rng, -1e-7, 1e-6), r(&mut rng, -1.0, 1.0));
        let wny = (1.0 - wnx * wnx).sqrt();
        let (kball, kap, wmu) = (r(&mut rng, 1e10, 1e12), r(&mut rng, 1.0, 3.0), r(&mut rng, 0.1, 0.9));
        let mut wfs = f(fs0);
        let wr = cpu::wall_contact_step(&mut wfs, f(wov), f(wnx), f(wny), f(ri), f(dvx), f(dvy), f(wi), f(kball), f(kap), f(wmu), f(dtt));
        cases.push((laws::fid::WALL_CONTACT_STEP, vec![fs0, wov, wnx, wny, ri, dvx, dvy, wi, kball, kap, wmu, dtt]));
        let fsc = f(fs0).abs() + f(kball) / f(kap) * vscale * f(dtt);
        let wsc = fsc + f(kball) * f(wov).abs();
        want.push(vec![(wfs, fsc), (wr.0, wsc), (wr.1, wsc), (wr.2, fsc * f(ri))]);
        // unbonded contact, with rolling resistance in 90% of the cases
        let mur = if rng.random_bool(0.1) { 0.0 } else { r(&mut rng, 0.01, 1.0) };
        let rbar = rolling::effective_radius(f(ri), f(rj)) as f32;
        let mr0 = r(&mut rng, -1.0, 1.0) * f(mur) as f32 * rbar * f(ka) as f32 * 1e-7;
        let mut xu = vec![fs0, mr0, ka, (f(ka) / f(kap)) as f32, wmu, mur, rbar];
        xu.extend(xs.iter().cloned());
        xu.push(dtt);
        // kn / kappa and R_bar rounded to f32 on the way in; compare against those
        let (mut ufs2, mut umr2) = (f(fs0), f(mr0));
        let ur2 = cpu::unbonded_contact_step(&mut ufs2, &mut umr2, f(ka), f(xu[3]), f(wmu), f(mur), f(rbar), &k, f(dtt));
        let kr = rolling::rolling_stiffness(f(xu[3]), f(rbar));
        cases.push((laws::fid::UNBONDED_CONTACT_STEP, xu));
        // the overlap R_i + R_j - d is a cancellation: its error is an ULP of R_i + R_j
        let usc = ufs2.abs() + f(ka) * (f(ri) + f(rj));
        // the rolling limit mu_r R_bar Fn carries the overlap's error into M_r
        let msc = f(mr0).abs() + kr * (f(wi).abs() + f(wj).abs()) * f(dtt) + f(mur) * f(rbar) * usc;
        // the Coulomb limit mu Fn carries the overlap's error into Fs
        want.push(vec![
            (ufs2, f(fs0).abs() + f(ka) * vscale * f(dtt) + f(wmu) * usc),
            (ur2.fx_on_j, usc),
            (ur2.fy_on_j, usc),
            (ur2.m_on_i, usc * k.arm_i_m + msc),
            (ur2.m_on_j, usc * k.arm_j_m + msc),
            (umr2, msc),
        ]);
        // rolling resistance on its own: effective radius, stiffness, pair coefficient, moment
        let (mo, dth, fnr, mub) = (
            r(&mut rng, -1e-3, 1e-3),
            r(&mut rng, -1e-6, 1e-6),
            r(&mut rng, -1e2, 1e3),
            r(&mut rng, 0.0, 1.0),
        );
        cases.push((laws::fid::ROLLING_MOMENT, vec![mo, ks, dth, mur, ri, rj, fnr, mub]));
        let rb = rolling::effective_radius(f(ri), f(rj));
        let krr = rolling::rolling_stiffness(f(ks), rb);
        let mu_pair = rolling::pair_rolling(f(mur), f(mub));
        let (mrr, _) = rolling::rolling_moment(f(mo), krr, f(dth), mu_pair, rb, f(fnr));
        want.push(vec![
            (rb, rb),
            (krr, krr),
            (mu_pair, mu_pair.max(1e-30)),
            (mrr, f(mo).abs() + (krr * f(dth)).abs() + mu_pair * rb * f(fnr).abs()),
        ]);
        let sfv = contact_bond::strength_force(f(sn), f(ri), f(rj));
        cases.push((laws::fid::STRENGTH_FORCE, vec![sn, ri, rj]));
        want.push(vec![(sfv, sfv)]);
        let _: Option<PairKinematics> = None;
    }
    let got = laws::eval(&c, &cases).unwrap();
    let mut worst = std::collections::BTreeMap::new();
    for (ci, ((fidv, _), w)) in cases.iter().zip(&want).enumerate() {
        for (o, &(v, scale)) in w.iter().enumerate() {
            let g = got[ci][o];
            // ULP of the scale: |g - v| in units of ulp(scale) (f32)
            let ulp = (scale.abs() as f32).max(f32::MIN_POSITIVE);
            let unit = f32::from_bits(ulp.to_bits() & 0x7f80_0000) as f64 * f32::EPSILON as f64;
            let err = (g as f64 - v).abs() / unit;
            let e = worst.entry((*fidv, o)).or_insert(0.0f64);
            *e = e.max(err);
            // 4 ULP, except the parallel-bond geometry, whose bending stiffness
            // kn_bar I = E / (R_A + R_B) x 2/3 (lambda min R)^3 chains eight f32 roundings (4.5 ULP
            // seen on one of the random cases)
            let tol = if *fidv == laws::fid::PARALLEL_BOND_GEOMETRY { 8.0 } else { 4.0 };
            if v.abs() >= scale.abs() * 0.5 {
                // no cancellation: also compare as f32 ULPs directly
                assert!(
                    ulp_diff(g, v as f32) as f64 <= tol || err <= tol,
                    "law {fidv} output {o}: gpu {g} cpu {v} ({} ulp)",
                    ulp_diff(g, v as f32)
                );
            }
            assert!(err <= tol, "law {fidv} output {o}: gpu {g} cpu {v}: {err:.1} ulp of the term scale {scale}");
        }
    }
    eprintln!("worst error per (law, output) in ULP of the term scale: {worst:?}");
}

// ---------------------------------------------------------------- forces from identical state

/// Per-bond resultants of the first step from the same state: GPU f32 vs CPU f64
/// (`cpu::bonded_pair_step`), within 8 f32 ULP of the largest term entering the resultant
/// (inputs are rounded to f32 once: the relative velocities are differences of f32 values).
#[test]
fn bond_forces_match_cpu_from_identical_state() {
    let Some(c) = ctx() else { return };
    let mut sys = random_specimen();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for i in 0..sys.particles.len() {
        sys.particles.vx[i] = rng.random_range(-1.0..1.0) * 1e-3;
        sys.particles.vy[i] = rng.random_range(-1.0..1.0) * 1e-3;
        sys.particles.w[i] = rng.random_range(-1.0..1.0);
    }
    // preload the bonds so every term is non-zero; every other bond has lost its contact bond,
    // is pressed (U - U_ref = R_bar / 1000) and has rolling resistance with a preloaded moment
    // (up to 1.2 x its limit, so some are clamped)
    for (k, (b, bp)) in sys.bonds.iter_mut().zip(sys.bond_params.iter_mut()).enumerate() {
        b.pb_fn = rng.random_range(-1.0..1.0);
        b.pb_fs = rng.random_range(-1.0..1.0);
        b.pb_m = rng.random_range(-1e-5..1e-5);
        b.cs_fs = rng.random_range(-1.0..1.0);
        if k % 2 == 0 {
            b.cb_intact = false;
            bp.overlap_ref_m -= 1e-3 * bp.r_bar_m;
            // the default broken-pair law: the same reference after the bonds break
            bp.broken_ref_m = bp.overlap_ref_m;
            bp.rolling_mu = 0.3;
            let limit = bp.rolling_mu * bp.r_bar_m * bp.kn * 1e-3 * bp.r_bar_m;
            b.cs_mr = rng.random_range(-1.2..1.2) * limit;
        }
    }
    let mut g = GpuSolver::with_context(c, sys.clone(), GpuOptions::default()).unwrap();
    g.advance(1).unwrap();
    let out = g.engine.read_bond_out().unwrap();
    let p = &sys.particles;
    let mut worst = 0.0f64;
    for (k, (b, bp)) in sys.bonds.iter().zip(&sys.bond_params).enumerate() {
        let (i, j) = (b.i as usize, b.j as usize);
        let kin = gpu_dem::physics::pair_kinematics(
            p.x[j] - p.x[i],
            p.y[j] - p.y[i],
            p.radius[i],
            p.radius[j],
            p.vx[j] - p.vx[i],
            p.vy[j] - p.vy[i],
            p.w[i],
            p.w[j],
        );
        let mut bb = *b;
        let (r, _) = cpu::bonded_pair_step(&mut bb, bp, &kin, sys.settings.dt_s);
        // scale: the largest term entering the resultant (the relative velocities are
        // differences, so their rounding is relative to the velocities themselves)
        let vscale = (p.vx[j] - p.vx[i]).abs() + (p.vy[j] - p.vy[i]).abs() + (p.w[i] * kin.arm_i_m).abs() + (p.w[j] * kin.arm_j_m).abs();
        let dt = sys.settings.dt_s;
        // (the pressed contact's normal force kn (U - U_ref) is a difference of f32 positions: an
        // ULP of R_i + R_j times kn)
        let pressed = if b.cb_intact {
            0.0
        } else {
            bp.kn * (1e-3 * bp.r_bar_m + (p.radius[i] + p.radius[j]) * 4.0 * f32::EPSILON as f64)
        };
        let fterms = b.pb_fn.abs() + b.pb_fs.abs() + b.cs_fs.abs() + pressed + (bp.pb.kn_area_n_m + bp.pb.ks_area_n_m + bp.ks) * vscale * dt;
        let fs = (r.fx_on_j.abs().max(r.fy_on_j.abs())).max(fterms) as f32;
        let rolling_terms = b.cs_mr.abs() + bp.kr * (p.w[j] - p.w[i]).abs() * dt + bp.rolling_mu * bp.r_bar_m * pressed;
        let mterms = b.pb_m.abs() + bp.pb.kn_inertia_nm_rad * (p.w[j] - p.w[i]).abs() * dt + kin.arm_i_m.max(kin.arm_j_m) * fterms + rolling_terms;
        let ms = (r.m_on_i.abs().max(r.m_on_j.abs())).max(mterms) as f32;
        let unit = |s: f32| f32::from_bits(s.to_bits() & 0x7f80_0000) as f64 * f32::EPSILON as f64;
        for (gv, cv, sc) in [
            (out[k].fx_on_j, r.fx_on_j, fs),
            (out[k].fy_on_j, r.fy_on_j, fs),
            (out[k].m_on_i, r.m_on_i, ms),
            (out[k].m_on_j, r.m_on_j, ms),
        ] {
            let e = (gv as f64 - cv).abs() / unit(sc);
            worst = worst.max(e);
        }
    }
    eprintln!("bond resultants: worst error {worst:.2} ULP of the bond's force / moment magnitude");
    assert!(worst <= 8.0, "worst {worst} ULP");
}

// ---------------------------------------------------------------- runs

fn platen_run_system() -> System {
    let mut sys = random_specimen();
    add_platens(&mut sys, 0.05);
    sys
}

/// A 400-step platen compression of the bonded random specimen on both paths. Tolerance: the
/// GPU runs the same algorithm in f32 (positions in double-single), so the two paths differ by
/// f32 rounding of forces (~1e-7 relative per operation) that grows through the dynamics; we
/// require the top platen force within 1e-3 relative of the CPU's (checked every 50 steps, as
/// the lab reads it) and the displacement of every particle within 1e-3 of the largest
/// displacement.
#[test]
fn short_bonded_run_tracks_cpu() {
    let Some(c) = ctx() else { return };
    let sys = platen_run_system();
    let mut cpu = CpuSolver::new(sys.clone());
    let mut g = GpuSolver::with_context(c, sys.clone(), GpuOptions::default()).unwrap();
    let mut worst_f = 0.0f64;
    for _ in 0..8 {
        cpu.advance(50).unwrap();
        g.advance(50).unwrap();
        let (fc, fg) = (cpu.wall_forces(), g.wall_forces());
        let rel = (fg[1][1] - fc[1][1]).abs() / fc[1][1].abs().max(1e-30);
        eprintln!(
            "step {}: top platen cpu {:e} gpu {:e} rel {rel:.2e}; bottom cpu {:e} gpu {:e}",
            cpu.steps(),
            fc[1][1],
            fg[1][1],
            fc[0][1],
            fg[0][1]
        );
        worst_f = worst_f.max(rel);
        assert_eq!(g.steps(), cpu.steps());
        let (pc, pg) = (cpu.wall_positions(), g.wall_positions());
        assert!((pc[1][1] - pg[1][1]).abs() < 1e-12, "wall position {} vs {}", pc[1][1], pg[1][1]);
    }
    let cs = cpu.system().clone();
    let gs = g.system().clone();
    let (p0, pc, pg) = (&sys.particles, &cs.particles, &gs.particles);
    let mut dmax = 0.0f64;
    let mut emax = 0.0f64;
    for i in 0..p0.len() {
        dmax = dmax.max((pc.x[i] - p0.x[i]).hypot(pc.y[i] - p0.y[i]));
        emax = emax.max((pg.x[i] - pc.x[i]).hypot(pg.y[i] - pc.y[i]));
    }
    eprintln!(
        "400 steps: top platen force cpu {:.6e} N gpu {:.6e} N, worst relative difference {:.2e}; max displacement {:.3e} m, max position difference {:.3e} m ({:.2e} of it)",
        cpu.wall_forces()[1][1],
        g.wall_forces()[1][1],
        worst_f,
        dmax,
        emax,
        emax / dmax
    );
    assert!(cpu.wall_forces()[1][1].abs() > 0.0);
    assert!(worst_f < 1e-3, "platen force relative difference {worst_f}");
    assert!(emax < 1e-3 * dmax, "position difference {emax} vs displacement {dmax}");
    assert_eq!(cs.intact_counts(), gs.intact_counts());
}

/// Rolling resistance on the GPU: two pressed Co disks, translation pinned, spun in opposite
/// senses (pure rolling), as the CPU closed-form test in tests/physics_laws.rs. Elastic
/// (mu_r 1e6): the spin oscillates at Omega = sqrt(2 k_r / I); saturated (mu_r 1e-4): the moment
/// sits at mu_r R_bar Fn and the spin decays. Over half a period (about 1,600 steps) the GPU
/// spin tracks the CPU's within 1e-4 of the start spin (f32 rounding of the moment, ~1e-7 per
/// step, accumulating), and the elastic GPU run reaches the closed-form turning point.
#[test]
fn rolling_pair_matches_cpu() {
    use gpu_dem::material::Kind;
    use gpu_dem::physics::{contact, rolling};
    let Some(c) = ctx() else { return };
    let ls = load_scene("coX100", &[], None).unwrap();
    let (r, overlap, w0) = (24e-6, 1e-7, 50.0);
    for mu_r in [1e6, 1e-4] {
        let mut p = gpu_dem::state::Particles::default();
        p.push(0.0, 0.0, r, Kind::Co, &ls.table);
        p.push(2.0 * r - overlap, 0.0, r, Kind::Co, &ls.table);
        for i in 0..2 {
            p.mass[i] = 1e30;
        }
        p.w[0] = -w0;
        p.w[1] = w0;
        let inertia = p.inertia[0];
        let kn = contact::series_stiffness(p.kn_ball[0], p.kn_ball[1]);
        let kr = rolling::rolling_stiffness(kn / ls.table.kappa, rolling::effective_radius(r, r));
        let omega = (2.0 * kr / inertia).sqrt();
        let sys = System {
            particles: p,
            bonds: Vec::new(),
            bond_params: Vec::new(),
            walls: Vec::new(),
            settings: gpu_dem::state::Settings {
                damping: 0.0,
                dt_s: 0.002 / omega,
                skin_m: 0.2 * r,
                kappa: ls.table.kappa,
                gravity_y: 0.0,
                rolling_mu: [mu_r, 0.0, 0.0],
            },
            step: 0,
            time_s: 0.0,
        };
        let quarter = (std::f64::consts::FRAC_PI_2 / 0.002).round() as u64;
        let mut cpu = CpuSolver::new(sys.clone());
        let mut g = GpuSolver::with_context(c.clone(), sys, GpuOptions::default()).unwrap();
        let mut worst = 0.0f64;
        for _ in 0..10 {
            cpu.advance(quarter / 5).unwrap();
            g.advance(quarter / 5).unwrap();
            let (wc, wg) = (cpu.system().particles.w[1], g.system().particles.w[1]);
            worst = worst.max((wg - wc).abs() / w0);
        }
        let wg = g.system().particles.w[1];
        eprintln!(
            "rolling pair, mu_r {mu_r}: GPU spin {wg:.6} rad/s after half a period, CPU {:.6}; worst difference {worst:.2e} of w0",
            cpu.system().particles.w[1]
        );
        assert!(worst < 1e-4, "GPU spin differs from the CPU's by {worst} of w0");
        if mu_r > 1.0 {
            // half a period of theta'' = -Omega^2 theta: the spin has reversed, w = -w0
            assert!((wg + w0).abs() < 5e-3 * w0, "elastic: spin {wg} after half a period, want {}", -w0);
        } else {
            assert!(wg < w0 && wg > -w0, "saturated: spin {wg}");
        }
    }
}

fn state_bits(g: &mut GpuSolver) -> (Vec<u32>, Vec<u32>, Vec<u64>) {
    let ps = g.engine.read_pstate().unwrap();
    let bs = g.engine.read_bond_state().unwrap();
    let wf = g.wall_forces();
    (
        bytemuck::cast_slice::<_, u32>(&ps).to_vec(),
        bytemuck::cast_slice::<_, u32>(&bs).to_vec(),
        wf.iter().flat_map(|f| [f[0].to_bits(), f[1].to_bits()]).collect(),
    )
}

/// Two GPU runs of the same input are bit-identical (no float atomics, fixed-order gathers).
#[test]
fn two_gpu_runs_are_bit_identical() {
    let Some(c) = ctx() else { return };
    let sys = platen_run_system();
    let mut a = GpuSolver::with_context(c.clone(), sys.clone(), GpuOptions::default()).unwrap();
    let mut b = GpuSolver::with_context(
        c,
        sys,
        GpuOptions {
            steps_per_submit: 37,
            ..Default::default()
        },
    )
    .unwrap();
    a.advance(300).unwrap();
    for _ in 0..6 {
        b.advance(50).unwrap();
    }
    assert!(state_bits(&mut a) == state_bits(&mut b), "runs differ");
}

/// A member of an ensemble gives bit for bit the result of its solo run (and members with
/// different settings do not disturb each other).
#[test]
fn ensemble_members_equal_solo_runs() {
    let Some(c) = ctx() else { return };
    let a = platen_run_system();
    let mut b = hex_specimen();
    add_platens(&mut b, 0.02);
    b.settings.damping = 0.5;
    let mut solo_a = GpuSolver::with_context(c.clone(), a.clone(), GpuOptions::default()).unwrap();
    let mut solo_b = GpuSolver::with_context(c.clone(), b.clone(), GpuOptions::default()).unwrap();
    let mut ens = GpuEnsemble::with_context(c, vec![a, b], GpuOptions::default()).unwrap();
    for _ in 0..4 {
        solo_a.advance(50).unwrap();
        solo_b.advance(50).unwrap();
        ens.advance(50).unwrap();
        assert_eq!(ens.wall_forces(0), solo_a.wall_forces());
        assert_eq!(ens.wall_forces(1), solo_b.wall_forces());
    }
    ens.set_wall_velocity(1, 1, [0.0, 0.03]);
    solo_b.set_wall_velocity(1, [0.0, 0.03]);
    ens.advance(50).unwrap();
    solo_a.advance(50).unwrap();
    solo_b.advance(50).unwrap();
    assert_eq!(ens.wall_forces(1), solo_b.wall_forces());
    assert_eq!(ens.wall_positions(1), solo_b.wall_positions());
    let sa = solo_a.system().clone();
    let sb = solo_b.system().clone();
    assert!(ens.system(0).unwrap().particles == sa.particles, "member 0 particles differ from its solo run");
    assert!(ens.system(1).unwrap().particles == sb.particles, "member 1 particles differ from its solo run");
    assert!(ens.system(1).unwrap().bonds == sb.bonds, "member 1 bonds differ from its solo run");
}

/// The bits of member `m`'s particle positions and velocities (NaN compares by its bits).
fn member_bits(ens: &mut GpuEnsemble, m: usize) -> Vec<u64> {
    let p = ens.system(m).unwrap().particles.clone();
    p.x.iter().chain(&p.y).chain(&p.vx).chain(&p.vy).chain(&p.w).map(|v| v.to_bits()).collect()
}

/// A member that fails (overflows its contact slots, or blows up) stops alone: the device names
/// it, with the error its solo run gives in the same advance, and freezes it, while the other
/// members go on bit for bit as their solo runs. A member frozen on purpose (a test
/// that has ended) rests: its state and walls stay as they are, and the others are not disturbed.
#[test]
fn a_members_blow_up_stops_that_member_alone() {
    let Some(c) = ctx() else { return };
    let a = platen_run_system();
    // eight times the stable step and a kick: its particles pile up beyond their contact slots
    let mut b = hex_specimen();
    add_platens(&mut b, 0.02);
    b.settings.dt_s *= 8.0;
    b.particles.vx[0] = 1.0;
    // one particle moving by twice its radius per step: a blow-up
    let mut e = hex_specimen();
    add_platens(&mut e, 0.01);
    e.particles.vy[5] = 2.0 * e.particles.radius[5] / e.settings.dt_s;
    let mut d = hex_specimen();
    add_platens(&mut d, 0.03);
    // the same contact slots for every run (by default they follow the upload's packing, which
    // differs between the solo runs and the ensemble)
    let opts = GpuOptions {
        cap_out: Some(8),
        cap_in: Some(8),
        ..Default::default()
    };
    let mut solo_a = GpuSolver::with_context(c.clone(), a.clone(), opts).unwrap();
    let mut solo_d = GpuSolver::with_context(c.clone(), d.clone(), opts).unwrap();
    let mut solo_fail = Vec::new();
    for (what, sys) in [("overflow", &b), ("blow-up", &e)] {
        let mut solo = GpuSolver::with_context(c.clone(), sys.clone(), opts).unwrap();
        let fail = (0..6).find_map(|round| solo.advance(50).err().map(|e| (round, e.to_string())));
        let fail = fail.unwrap_or_else(|| panic!("the {what} member should fail within 300 steps"));
        eprintln!("solo {what} in advance {}: {}", fail.0, fail.1);
        let expect = if what == "overflow" { "contact slot capacity" } else { "numerical blow-up" };
        assert!(fail.1.contains(expect), "{what}: {}", fail.1);
        let again = solo.advance(50).err().map(|e| e.to_string());
        assert_eq!(again.as_ref(), Some(&fail.1), "a failed solo run fails again");
        solo_fail.push(Some(fail));
    }
    let mut ens = GpuEnsemble::with_context(c, vec![a, b, e, d], opts).unwrap();
    let mut ens_fail = vec![None, None];
    for round in 0..6 {
        ens.advance(50).unwrap();
        solo_a.advance(50).unwrap();
        solo_d.advance(50).unwrap();
        assert_eq!(ens.wall_forces(0), solo_a.wall_forces(), "advance {round}: member 0");
        assert_eq!(ens.wall_forces(3), solo_d.wall_forces(), "advance {round}: member 3");
        assert!(ens.take_failure(0).is_none() && ens.take_failure(3).is_none());
        for m in [1, 2] {
            if let Some(e) = ens.take_failure(m) {
                assert!(ens_fail[m - 1].is_none(), "a failure is reported once");
                ens_fail[m - 1] = Some((round, e.to_string()));
            }
        }
    }
    assert_eq!(ens_fail, solo_fail, "the members' failures as their solo runs'");
    let sa = solo_a.system().clone();
    assert!(ens.system(0).unwrap().particles == sa.particles, "member 0 differs from its solo run");
    let sd = solo_d.system().clone();
    assert!(ens.system(3).unwrap().particles == sd.particles, "member 3 differs from its solo run");
    // the failed members rest
    let frozen = [member_bits(&mut ens, 1), member_bits(&mut ens, 2)];
    ens.advance(50).unwrap();
    solo_a.advance(50).unwrap();
    assert!(
        [member_bits(&mut ens, 1), member_bits(&mut ens, 2)] == frozen,
        "a failed member moved after its failure"
    );
    // a member frozen on purpose rests too, its walls with it; the others go on as before
    ens.freeze(3);
    let (rest, walls) = (member_bits(&mut ens, 3), ens.wall_positions(3));
    let step = ens.system(3).unwrap().step;
    for _ in 0..2 {
        ens.advance(50).unwrap();
        solo_a.advance(50).unwrap();
        assert_eq!(ens.wall_forces(0), solo_a.wall_forces());
    }
    assert!(member_bits(&mut ens, 3) == rest, "the frozen member moved");
    assert_eq!(ens.wall_positions(3), walls, "the frozen member's walls moved");
    assert_eq!(ens.system(3).unwrap().step, step, "the frozen member's clock ran on");
    let sa = solo_a.system().clone();
    assert!(
        ens.system(0).unwrap().particles == sa.particles,
        "member 0 differs from its solo run after the freeze"
    );
    assert!(ens.system(0).unwrap().bonds == sa.bonds);
}

/// Watched particles (`watch.wgsl`) read back with the walls give the positions a full download
/// gives, bit for bit, after several advances, for a solver and for two
/// ensemble members with different lists; unwatched particles fall back to the download.
#[test]
fn watched_positions_equal_downloaded_ones() {
    let Some(c) = ctx() else { return };
    let a = platen_run_system();
    let mut b = hex_specimen();
    add_platens(&mut b, 0.02);
    let wa: Vec<usize> = (0..a.particles.len()).step_by(7).collect();
    let wb: Vec<usize> = (0..b.particles.len()).rev().step_by(5).collect();
    let mut solo = GpuSolver::with_context(c.clone(), a.clone(), GpuOptions::default()).unwrap();
    solo.watch(&wa);
    let mut ens = GpuEnsemble::with_context(c, vec![a, b], GpuOptions::default()).unwrap();
    ens.watch(0, &wa);
    ens.watch(1, &wb);
    for round in 0..3 {
        solo.advance(100).unwrap();
        ens.advance(100).unwrap();
        let w_solo = solo.positions_of(&wa);
        let w0 = ens.positions_of(0, &wa).unwrap();
        let w1 = ens.positions_of(1, &wb).unwrap();
        let p = solo.system().particles.clone();
        let d_solo: Vec<[f64; 2]> = wa.iter().map(|&i| [p.x[i], p.y[i]]).collect();
        assert!(w_solo == d_solo, "round {round}: watched positions differ from the download");
        assert!(w0 == d_solo, "round {round}: member 0 watched positions differ from its solo run");
        let p1 = ens.system(1).unwrap().particles.clone();
        let d1: Vec<[f64; 2]> = wb.iter().map(|&i| [p1.x[i], p1.y[i]]).collect();
        assert!(w1 == d1, "round {round}: member 1 watched positions differ from its download");
    }
    // particles that are not the watched list come from the download
    let other = [1usize, 2, 3];
    let p = solo.system().particles.clone();
    assert_eq!(solo.positions_of(&other), other.iter().map(|&i| [p.x[i], p.y[i]]).collect::<Vec<_>>());
}

// ---------------------------------------------------------------- precision

/// A free particle at x = 3e-2 m moving 1e-10 m per step for 20,000 steps: plain f32 positions
/// (resolution ~2e-9 m there) would not move at all; the double-single positions track the f64
/// CPU within 1e-15 m.
#[test]
fn double_single_positions_keep_small_steps() {
    let Some(c) = ctx() else { return };
    let ls = load_scene("coX100", &[], None).unwrap();
    let mut p = gpu_dem::state::Particles::default();
    p.push(0.0301, 0.0051, 1e-4, gpu_dem::material::Kind::Co, &ls.table);
    p.push(0.0001, 0.0001, 1e-4, gpu_dem::material::Kind::Co, &ls.table);
    let dt = 1e-8;
    p.vx[0] = 1e-2; // 1e-10 m per step
    p.vy[0] = -3e-3;
    let sys = System {
        particles: p,
        bonds: vec![],
        bond_params: vec![],
        walls: vec![],
        settings: gpu_dem::state::Settings {
            damping: 0.7,
            dt_s: dt,
            skin_m: 1e-5,
            kappa: 2.0,
            gravity_y: 0.0,
            rolling_mu: [0.0; 3],
        },
        step: 0,
        time_s: 0.0,
    };
    let mut cpu = CpuSolver::new(sys.clone());
    let mut g = GpuSolver::with_context(c, sys.clone(), GpuOptions::default()).unwrap();
    cpu.advance(20_000).unwrap();
    g.advance(20_000).unwrap();
    let (xc, yc) = (cpu.system().particles.x[0], cpu.system().particles.y[0]);
    let gs = g.system();
    let (xg, yg) = (gs.particles.x[0], gs.particles.y[0]);
    let naive = {
        let mut x = sys.particles.x[0] as f32;
        for _ in 0..20_000 {
            x += (1e-2f32) * (dt as f32);
        }
        x as f64
    };
    eprintln!(
        "moved {:.3e} m: gpu error ({:.2e}, {:.2e}) m; plain f32 accumulation error {:.2e} m",
        xc - sys.particles.x[0],
        xg - xc,
        yg - yc,
        naive - xc
    );
    // velocity is f32 (relative rounding 6e-8 of 2e-6 m of travel ~ 1e-13 m); positions add nothing
    assert!((xg - xc).abs() < 2e-13 && (yg - yc).abs() < 2e-13);
    assert!((naive - xc).abs() > 1e-7, "plain f32 should lose the motion");
}

/// A time step 50 times the stable one blows the specimen up: both paths stop with a blow-up
/// error instead of running on (the GPU flags a non-finite position or a one-step move of more
/// than a radius on the device; the CPU a move of more than the largest radius).
#[test]
fn too_large_a_time_step_is_a_blow_up_error_on_both_paths() {
    let Some(c) = ctx() else { return };
    let mut sys = platen_run_system();
    sys.settings.dt_s *= 50.0;
    for i in 0..sys.particles.len() {
        sys.particles.vx[i] = if i % 2 == 0 { 1.0 } else { -1.0 };
    }
    let cpu_err = CpuSolver::new(sys.clone()).advance(400).expect_err("CPU must report the blow-up");
    let mut g = GpuSolver::with_context(c, sys, GpuOptions::default()).unwrap();
    let gpu_err = g.advance(400).expect_err("GPU must report the blow-up");
    // a particle thrown 3 radii in one step, at the stable step: still finite, but contacts are
    // skipped over; both paths stop
    let mut sys = platen_run_system();
    let dt = sys.settings.dt_s;
    sys.particles.vx[0] = 3.0 * sys.particles.radius[0] / dt;
    let cpu_jump = CpuSolver::new(sys.clone()).advance(2).expect_err("CPU must report the jump");
    let mut g = GpuSolver::with_context(ctx().unwrap(), sys, GpuOptions::default()).unwrap();
    let gpu_jump = g.advance(2).expect_err("GPU must report the jump");
    for (path, e) in [
        ("cpu", cpu_err.to_string()),
        ("gpu", gpu_err.to_string()),
        ("cpu jump", cpu_jump.to_string()),
        ("gpu jump", gpu_jump.to_string()),
    ] {
        assert!(e.contains("blow-up at step") && e.contains("time step too large"), "{path}: {e}");
    }
}

/// The lab loop's energy check on the GPU path: the coarse beam at 1.5 x its critical step
/// (`physics_laws::growing_energy_in_a_loading_is_a_blow_up_error` on the CPU path) is a blow-up
/// error there too, not a result. On lavapipe (CI) the energy check on the downloaded state
/// fires first (step 100); another device's f32 rounding may let the device's one-step move
/// check fire first, so there either is accepted.
#[test]
fn growing_energy_in_a_loading_is_a_blow_up_error_on_the_gpu() {
    let Some(c) = ctx() else { return };
    let lavapipe = c.describe().contains("llvmpipe");
    let gpu = gpu_dem::lab::job::gpu_factory(c);
    let err = crate::common::unstable_beam(gpu.as_ref(), 2.0)
        .err()
        .expect("the unstable beam must be an error")
        .to_string();
    assert!(err.contains("blow-up at step") && err.contains("time step too large"), "{err}");
    assert!(err.contains("energy is growing") || !lavapipe, "{err}");
}

/// A scene too big for the adapter is an error naming the limit, what needs it and both numbers,
/// before anything is allocated: the check on constructed limits (no adapter needed) and through
/// the engine on this adapter with one limit lowered.
#[test]
fn a_scene_too_big_for_the_adapter_names_the_limit() {
    use gpu::engine::{check_limits, Needs, STORAGE_BUFFERS_PER_STAGE};
    // the full-size bending beam (91,399 particles, 258,274 bonds) with 16 contact slots each way
    let (_, scan_len) = scan::plan(40_000 + 1);
    let full = Needs {
        particles: 91_399,
        bonds: 258_274,
        cells: 40_000,
        scan_len,
        cap_out: 16,
        cap_in: 16,
        wall_slots: 3,
    };
    let mut lim = wgpu::Limits {
        max_storage_buffers_per_shader_stage: STORAGE_BUFFERS_PER_STAGE,
        ..wgpu::Limits::default()
    };
    check_limits(&lim, &full).expect("the full beam fits WebGPU's default buffer limits");
    let msg = |lim: &wgpu::Limits, needs: &Needs| match check_limits(lim, needs) {
        Err(gpu_dem::solver::SolverError::Gpu(m)) => m,
        other => panic!("expected a limit error, got {other:?}"),
    };
    // WebGPU's default of 8 storage buffers per stage is too few for the widest kernels
    let m = msg(&wgpu::Limits::default(), &full);
    assert!(m.contains("max_storage_buffers_per_shader_stage = 8") && m.contains("needs 14"), "{m}");
    // the largest buffer of the full beam names itself and its size
    let slots = full.slot_bytes();
    assert_eq!(slots, 2 * 91_399 * 16 * 16);
    let biggest = full.buffers().iter().map(|b| b.1).max().unwrap();
    lim.max_storage_buffer_binding_size = biggest - 1;
    let m = msg(&lim, &full);
    assert!(m.starts_with("scene too big for this adapter"), "{m}");
    assert!(
        m.contains("max_storage_buffer_binding_size") && m.contains(&format!("= {}", biggest - 1)),
        "{m}"
    );
    assert!(m.contains(&format!("needs {biggest}")), "{m}");
    lim.max_storage_buffer_binding_size = u64::MAX;
    lim.max_buffer_size = slots - 1;
    let m = msg(&lim, &full);
    assert!(m.contains("max_buffer_size") && m.contains("buffer (bytes)"), "{m}");
    // more particles than one dispatch of 65,535 workgroups of 64 can cover
    let lim = wgpu::Limits {
        max_storage_buffers_per_shader_stage: STORAGE_BUFFERS_PER_STAGE,
        max_storage_buffer_binding_size: u64::MAX,
        max_buffer_size: u64::MAX,
        ..wgpu::Limits::default()
    };
    let huge = Needs {
        particles: 65_535 * 64 + 1,
        ..full
    };
    let m = msg(&lim, &huge);
    assert!(
        m.contains("max_compute_workgroups_per_dimension = 65535") && m.contains("particle dispatch"),
        "{m}"
    );
    // through the engine: this adapter with its binding size lowered below the coarse beam's
    // contact slots refuses the upload with the same error
    let Some(c) = ctx() else { return };
    let sys = random_specimen();
    let small = GpuContext {
        adapter: c.adapter.clone(),
        device: c.device.clone(),
        queue: c.queue.clone(),
        info: c.info.clone(),
        limits: wgpu::Limits {
            max_storage_buffer_binding_size: 4096,
            ..c.limits.clone()
        },
    };
    let e = GpuSolver::with_context(Arc::new(small), sys.clone(), GpuOptions::default())
        .err()
        .expect("a limit error");
    let m = e.to_string();
    assert!(m.contains("max_storage_buffer_binding_size = 4096") && m.contains(" buffer (bytes)"), "{m}");
    // and with the adapter's own limits the same beam uploads
    GpuSolver::with_context(c, sys, GpuOptions::default()).expect("the coarse beam fits this adapter");
}

/// `extensions.broken_pair_contact = Touching` is a law of the CPU path only: the GPU path
/// refuses a system built with it, naming the setting, instead of running the other law.
#[test]
fn the_gpu_path_refuses_the_touching_broken_pair_law() {
    let Some(c) = ctx() else { return };
    let ls = load_scene("coX100", &["extensions.broken_pair_contact=Touching".into()], None).expect("scene");
    let mut sys = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 1).expect("genesis").system;
    assert!(sys.bond_params.iter().any(|b| b.broken_ref_m != b.overlap_ref_m), "no pair bonded across a gap");
    sys.set_time_step(0.8, true);
    let e = GpuSolver::with_context(c, sys, GpuOptions::default()).err().expect("refused").to_string();
    assert!(e.contains("extensions.broken_pair_contact = Touching") && e.contains("--backend cpu"), "{e}");
}
