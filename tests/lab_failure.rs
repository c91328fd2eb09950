//! The bending and compression tests to failure at coarse resolution, at the default loading
//! speeds and at half of them (run side by side, one thread each; the half-speed beam, the longest
//! run, on two, so that it does not finish alone on one core after the others):
//! - quasi-static: halving the speed changes TRS and UCS by less than 2%;
//! - the coX100 beam peaks, breaks near mid-span with a crack that starts on the tensile (bottom)
//!   side, tensile breaks dominate, and the crack-pattern image is not blank.

use gpu_dem::lab::job::{self, Test};
use gpu_dem::physics::BreakMode;
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::solver::cpu::CpuSolver;
use gpu_dem::state::BondPart;

/// The coX100 job on `threads` CPU threads (the results do not depend on the thread count:
/// tests/determinism.rs).
fn run(test: Test, sets: &[String], threads: usize) -> job::JobOutput {
    let ls = load_scene("coX100", sets, None).unwrap();
    let solver = move |sys: gpu_dem::state::System| -> Result<Box<dyn gpu_dem::solver::Solver>, gpu_dem::solver::SolverError> {
        Ok(Box::new(CpuSolver::with_threads(sys, Some(threads))))
    };
    job::run_job(&ls, test, Resolution::Coarse, 1, &solver, true).unwrap()
}

#[test]
fn coarse_bending_and_compression_are_quasi_static_and_break_as_a_lab_would_see() {
    let ls = load_scene("coX100", &[], None).unwrap();
    let vb = ls.scene.bending.speed_m_s;
    let vc = ls.scene.compression.speed_m_s;
    let (b1, b2, c1, c2) = std::thread::scope(|s| {
        let h1 = s.spawn(|| run(Test::Bending, &[], 1));
        let h2 = s.spawn(|| run(Test::Bending, &[format!("bending.speed_m_s={}", vb / 2.0)], 2));
        let c1 = run(Test::Compression, &[], 1);
        let c2 = run(Test::Compression, &[format!("compression.speed_m_s={}", vc / 2.0)], 1);
        (h1.join().unwrap(), h2.join().unwrap(), c1, c2)
    });
    let (t1, t2) = (b1.measured.strength_mpa(), b2.measured.strength_mpa());
    let (u1, u2) = (c1.measured.strength_mpa(), c2.measured.strength_mpa());
    eprintln!(
        "TRS {t1:.1} MPa at {vb} m/s, {t2:.1} MPa at {} m/s; UCS {u1:.1} at {vc}, {u2:.1} at {}",
        vb / 2.0,
        vc / 2.0
    );
    assert!(
        (t1 - t2).abs() / t2 < 0.02,
        "TRS changes {:.2}% when the roller speed halves",
        100.0 * (t1 - t2) / t2
    );
    assert!(
        (u1 - u2).abs() / u2 < 0.02,
        "UCS changes {:.2}% when the platen speed halves",
        100.0 * (u1 - u2) / u2
    );
    // the energy balance at the peak snapshot (the sample of the peak, or the first after it while
    // the crack runs): little of the wall's work is kinetic (measured: 7e-6 of the work in the
    // beam at the default speed, 7e-3 at half, whose snapshot came as the force fell), much of it
    // is in the beam's bonds (0.73 and 0.60; the block's bonds hold 0.19, the rest being in
    // unbonded and wall contacts, which the count leaves out, or dissipated), and nothing comes
    // from nowhere
    for (name, o) in [
        ("bending", &b1),
        ("bending at half speed", &b2),
        ("compression", &c1),
        ("compression at half speed", &c2),
    ] {
        // a value to compare across speeds only where the specimen failed: a capped run's
        // strength is the force at the cap
        assert!(!o.run.no_failure_within_cap, "{name}: no failure within the travel cap");
        let e = o.run.energy_balance().peak.expect("the peak snapshot is a sample");
        eprintln!(
            "{name}: at the peak, wall work {:.4e} J, kinetic {:.2e} of it, bond strain {:.3}",
            e.wall_work_j,
            e.kinetic_j / e.wall_work_j,
            e.bond_strain_j / e.wall_work_j
        );
        assert!(e.kinetic_j < 0.02 * e.wall_work_j, "{name}: kinetic energy {e:?}");
        assert!(e.bond_strain_j > 0.0 && e.bond_strain_j + e.kinetic_j < e.wall_work_j, "{name}: {e:?}");
        if name.starts_with("bending") {
            assert!(e.bond_strain_j > 0.3 * e.wall_work_j, "{name}: {e:?}");
        }
    }

    // the beam at the default speed
    let r = &b1.run;
    assert!(r.peak_index > 0 && r.peak_index < r.curve.len() - 1, "no peak inside the curve");
    assert_eq!(r.stop, gpu_dem::lab::StopReason::ForceDrop);
    let tensile = r.events.iter().filter(|e| e.mode == BreakMode::Tensile).count();
    let shear = r.events.len() - tensile;
    assert!(tensile > shear, "tensile {tensile} vs shear {shear}");
    // the macro-crack: parallel-bond breaks, near mid-span, the first ones on the bottom half
    let pb: Vec<_> = r.events.iter().filter(|e| e.part == BondPart::Parallel).collect();
    assert!(pb.len() >= 5, "only {} parallel bonds broke", pb.len());
    let mid = 0.5 * ls.scene.bending.length_m;
    let mut xs: Vec<f64> = pb.iter().map(|e| e.x_m).collect();
    xs.sort_by(|a, b| a.total_cmp(b));
    let median = xs[xs.len() / 2];
    assert!(
        (median - mid).abs() < 0.1 * ls.scene.bending.span_m,
        "crack at x = {median} m, mid-span {mid} m"
    );
    let h = ls.scene.bending.height_m;
    let first: Vec<f64> = pb.iter().take(3).map(|e| e.y_m).collect();
    assert!(
        first.iter().all(|&y| y < 0.5 * h),
        "first parallel-bond breaks at heights {first:?} (tensile side is y < {})",
        0.5 * h
    );
    // the crack-pattern image shows the breaks
    let dir = std::env::temp_dir().join(format!("gpu-dem-crack-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("crack_end.png");
    gpu_dem::render::crack_png(&r.end_system, &r.events, &path, "coX100 coarse").unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    let red = gpu_dem::render::break_colour(BreakMode::Tensile, BondPart::Parallel);
    let n_red = img.pixels().filter(|p| p.0 == red).count();
    assert!(n_red > 100, "the crack is not visible: {n_red} pixels of the parallel-bond tensile colour");
    // E from the linear part of the curve is positive and finite
    assert!(b1.measured.e_gpa() > 0.0 && b1.measured.e_gpa().is_finite());
    assert!(c1.measured.e_gpa() > 0.0 && c1.measured.e_gpa().is_finite());
}

/// The decision of a rate study on constructed changes: the fastest speed from which every
/// slower speed changes by at most the tolerance against the slowest, contiguous from the
/// slowest up.
#[test]
fn rate_study_decision_on_constructed_changes() {
    use gpu_dem::lab::rate::{quasi_static_speed, sorted_speeds};
    let v = [1.6, 0.8, 0.4, 0.2, 0.1];
    let c = [20.0, 5.0, 0.9, 0.5, 0.0];
    assert_eq!(quasi_static_speed(&v, &c, 1.0), Some(0.4));
    assert_eq!(quasi_static_speed(&v, &c, 0.6), Some(0.2));
    assert_eq!(quasi_static_speed(&v, &c, 0.4), None);
    assert_eq!(quasi_static_speed(&v, &c, 25.0), Some(1.6));
    // a fast speed that happens to read close to the slowest does not count past a slower one
    // that does not
    assert_eq!(quasi_static_speed(&[1.6, 0.8, 0.4, 0.2], &[0.2, 30.0, 0.1, 0.0], 1.0), Some(0.4));
    // falling strengths count by their size
    assert_eq!(quasi_static_speed(&[0.4, 0.2, 0.1], &[-2.0, -0.5, 0.0], 1.0), Some(0.2));
    assert_eq!(quasi_static_speed(&[0.1], &[0.0], 1.0), None);
    assert_eq!(sorted_speeds(&[0.1, 0.4, 0.2]).unwrap(), vec![0.4, 0.2, 0.1]);
    for (bad, what) in [
        (&[0.1][..], "at least two"),
        (&[0.1, -0.2][..], "positive"),
        (&[0.1, f64::NAN][..], "positive"),
        (&[0.1, 0.1][..], "distinct"),
    ] {
        let e = sorted_speeds(bad).unwrap_err();
        assert!(e.contains(what), "{bad:?}: {e}");
    }
}

/// A rate study whose runs reach the travel cap unbroken is refused, naming the cap: their
/// strengths are lower bounds, and two of them agreeing says nothing about the rate.
#[test]
fn rate_study_refuses_runs_that_reach_the_cap() {
    use gpu_dem::lab::rate::{run_rate_study, RateBackend};
    let ls = load_scene("coX100", &["compression.max_strain=0.002".to_string()], None).unwrap();
    let e = run_rate_study(
        &ls,
        Test::Compression,
        Resolution::Coarse,
        &[1],
        &[0.4, 0.2],
        2.0,
        RateBackend::Cpu { threads: 2 },
        &|_| {},
    )
    .err()
    .expect("capped runs are no rate study")
    .to_string();
    assert!(
        e.contains("no failure within the travel cap") && e.contains("compression.max_strain = 0.002"),
        "{e}"
    );
}

/// A rate study of the coarse compression block on two specimens: every run is the plain test
/// at that speed and seed (the same specimen and loading, bit for bit), a speed's change is the
/// mean of the specimens' own changes with its standard error, the fast speed reads stronger,
/// and the decision follows the rows. The command's files and its bad flags.
#[test]
fn rate_study_of_coarse_compression_is_the_plain_test_at_each_speed() {
    use gpu_dem::lab::rate::{quasi_static_speed, run_rate_study, RateBackend};
    let ls = load_scene("coX100", &[], None).unwrap();
    let (plain, (study, runs)) = std::thread::scope(|s| {
        let h = s.spawn(|| run(Test::Compression, &["compression.speed_m_s=0.4".to_string()], 1));
        let st = run_rate_study(
            &ls,
            Test::Compression,
            Resolution::Coarse,
            &[1, 2],
            &[0.4, 1.6, 0.1],
            2.0,
            RateBackend::Cpu { threads: 2 },
            &|_| {},
        )
        .unwrap();
        (h.join().unwrap(), st)
    });
    let speeds: Vec<f64> = study.rows.iter().map(|r| r.speed_m_s).collect();
    assert_eq!(speeds, vec![1.6, 0.4, 0.1]);
    assert_eq!(study.seeds, vec![1, 2]);
    // runs: speed-major, seeds in order; the 0.4 m/s run of seed 1 is the plain test
    let r = &runs[2];
    assert_eq!((r.speed_m_s, r.seed), (0.4, 1));
    let row = &study.rows[1];
    assert_eq!(row.strengths_mpa[0].to_bits(), plain.measured.strength_mpa().to_bits());
    assert_eq!(r.output.measured.e_gpa().to_bits(), plain.measured.e_gpa().to_bits());
    assert_eq!(r.output.run.steps, plain.run.steps);
    let curve = |r: &gpu_dem::lab::LoadingRun| r.curve.iter().map(|c| (c.step, c.force_n.to_bits())).collect::<Vec<_>>();
    assert_eq!(curve(&r.output.run), curve(&plain.run));
    assert_eq!(study.particles, plain.specimen.particles);
    // the rows' arithmetic from the per-specimen values
    let slow = &study.rows[2].strengths_mpa;
    for row in &study.rows {
        let ch: Vec<f64> = row.strengths_mpa.iter().zip(slow).map(|(a, b)| 100.0 * (a - b) / b).collect();
        let m = 0.5 * (ch[0] + ch[1]);
        assert!((row.change_to_slowest_pct - m).abs() <= 1e-12 * m.abs().max(1.0), "{row:?}");
        let se = (ch[0] - ch[1]).abs() / 2.0; // sd of two values / sqrt(2)
        assert!((row.change_to_slowest_se_pct - se).abs() <= 1e-12 * se.max(1.0), "{row:?}");
        assert_eq!(row.strength_mpa, 0.5 * (row.strengths_mpa[0] + row.strengths_mpa[1]));
    }
    assert_eq!(study.rows[2].change_to_slowest_pct, 0.0);
    assert_eq!(study.rows[2].change_to_slower_pct, None);
    // loading 16 times faster than the default reads stronger, on each specimen (docs/LAB.md:
    // +6 to +8%)
    for s in 0..2 {
        let (fast, slow) = (study.rows[0].strengths_mpa[s], study.rows[2].strengths_mpa[s]);
        assert!(fast > 1.03 * slow, "seed {}: UCS {fast} MPa at 1.6 m/s against {slow} at 0.1", s + 1);
    }
    assert!(study.rows[0].steps < study.rows[1].steps && study.rows[1].steps < study.rows[2].steps);
    let changes: Vec<f64> = study.rows.iter().map(|r| r.change_to_slowest_pct).collect();
    assert_eq!(study.quasi_static_speed_m_s, quasi_static_speed(&speeds, &changes, 2.0));
    assert_eq!(study.scene_speed_m_s, ls.scene.compression.speed_m_s);

    // the command: files only after every speed ran, bad flags named
    let dir = std::env::temp_dir().join(format!("gpu-dem-rate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let cmd = |args: &[&str]| std::process::Command::new(crate::common::gpu_dem_exe()).args(args).output().unwrap();
    let base = [
        "rate-study",
        "--test",
        "compression",
        "--resolution",
        "coarse",
        "--backend",
        "cpu",
        "--quiet",
        "--out",
    ];
    for (flag, value, expect) in [
        ("--speeds", "0.4", "--speeds"),
        ("--speeds", "0.4,-1", "--speeds"),
        ("--tolerance-pct", "0", "--tolerance-pct"),
        ("--seeds", "0", "--seeds"),
    ] {
        let mut a: Vec<&str> = base.to_vec();
        a.push(dir.to_str().unwrap());
        a.extend([flag, value]);
        if flag != "--speeds" {
            a.extend(["--speeds", "1.6,0.8"]);
        }
        let o = cmd(&a);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success() && err.contains(expect), "{flag} {value}: {err}");
        assert!(!dir.exists(), "{flag} {value} wrote {}", dir.display());
    }
    let mut a: Vec<&str> = base.to_vec();
    a.push(dir.to_str().unwrap());
    a.extend(["--speeds", "1.6,0.8", "--threads", "1"]);
    let o = cmd(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["rate.json", "rate.md", "rate.png", "curve-1.6.csv", "curve-0.8.csv"] {
        assert!(dir.join(f).exists(), "{f} not written");
    }
    let j: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("rate.json")).unwrap()).unwrap();
    // serde_json's default parser may round the last digit: the file's value within 1e-15
    let written = j["rows"][0]["strength_mpa"].as_f64().unwrap();
    let seed1 = study.rows[0].strengths_mpa[0];
    assert!((written - seed1).abs() <= 1e-15 * written, "{written} vs {seed1}");
    assert_eq!(j["test"], "compression");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The travel cap is a stop rule: with the speed ramp set (`compression.ramp_strain`), a test
/// capped early follows the longer test's load curve bit for bit up to its cap, so a short run of
/// a large specimen measures the same rise as the longer one. Left to its default (1% of the cap),
/// the ramp follows the cap and the curve is another one. The bending default's ramp is an
/// explicit 3e-5 m, the bits of 1% of the 3 mm cap that was the default before 2026-12-23 (so
/// tests that stopped before 3 mm are the runs they were), and a beam capped with
/// `bending.ramp_travel_m=3e-5` is the whole default test's start (docs/REPRODUCTION.md, the
/// full-size rise).
#[test]
fn a_travel_cap_with_the_ramp_set_is_a_stop_rule() {
    let set = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let (long, short, coupled) = std::thread::scope(|s| {
        let h = s.spawn(|| run(Test::Compression, &set(&["compression.max_strain=0.02", "compression.ramp_strain=0.004"]), 1));
        let short = run(Test::Compression, &set(&["compression.max_strain=0.01", "compression.ramp_strain=0.004"]), 1);
        let coupled = run(Test::Compression, &set(&["compression.max_strain=0.01"]), 1);
        (h.join().unwrap(), short, coupled)
    });
    let curve = |r: &gpu_dem::lab::LoadingRun| {
        r.curve
            .iter()
            .map(|c| (c.step, c.displacement_m.to_bits(), c.force_n.to_bits(), c.broken))
            .collect::<Vec<_>>()
    };
    let (l, s, c) = (curve(&long.run), curve(&short.run), curve(&coupled.run));
    assert!(s.len() > 20 && l.len() > s.len() + 20, "{} and {} samples", s.len(), l.len());
    assert_eq!(&l[..s.len()], &s[..], "the capped test left the longer test's curve");
    assert_eq!(short.run.stop, gpu_dem::lab::StopReason::DisplacementCap);
    // the default ramp (1% of the cap: 1e-4 of strain) is another loading history
    assert_ne!(c[5..10], s[5..10]);
    let ls = load_scene("coX100", &[], None).unwrap();
    let b = &ls.scene.bending;
    assert_eq!(b.max_deflection_m, 6e-3);
    assert_eq!(b.ramp_travel_m.to_bits(), 3e-5f64.to_bits());
    let old_default = gpu_dem::lab::LoadingParams::downward(0, b.speed_m_s, b.sample_every, b.stop_force_fraction, 3e-3, true, "x");
    assert_eq!(old_default.ramp_travel_m.to_bits(), 3e-5f64.to_bits());
    let lp = gpu_dem::lab::LoadingParams::downward(0, b.speed_m_s, b.sample_every, b.stop_force_fraction, b.max_deflection_m, true, "x");
    assert_eq!(lp.with_ramp(b.ramp_travel_m).ramp_travel_m.to_bits(), 3e-5f64.to_bits());
}

/// The bending E fit over a window in force (`bending.e_fit_from_n`, `e_fit_to_n`): the fit takes
/// exactly the pre-peak samples of the curve whose force lies in the window, its slope is their
/// least-squares slope (recomputed here from the curve with centred sums), E is `L^3 m / (4 b
/// h^3)`, and the window leaves the loading itself alone (the curve is the default run's bit for
/// bit, and so is the default E when the window is unset).
#[test]
fn a_bending_e_window_in_force_fits_exactly_those_samples() {
    let set = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let cap = ["bending.max_deflection_m=1e-4", "bending.ramp_travel_m=3e-5"];
    let (windowed, plain) = std::thread::scope(|s| {
        let h = s.spawn(|| {
            run(
                Test::Bending,
                &set(&[cap[0], cap[1], "bending.e_fit_from_n=8e3", "bending.e_fit_to_n=3.5e4"]),
                1,
            )
        });
        let plain = run(Test::Bending, &set(&cap), 1);
        (h.join().unwrap(), plain)
    });
    let bits = |r: &gpu_dem::lab::LoadingRun| r.curve.iter().map(|c| (c.displacement_m.to_bits(), c.force_n.to_bits())).collect::<Vec<_>>();
    assert_eq!(bits(&windowed.run), bits(&plain.run), "the fit window changed the loading");
    let (job::Measured::Bending(w), job::Measured::Bending(p)) = (&windowed.measured, &plain.measured) else {
        panic!("bending results expected")
    };
    let run = &windowed.run;
    let pts: Vec<(f64, f64)> = run.curve[..=run.peak_index]
        .iter()
        .filter(|c| (8e3..=3.5e4).contains(&c.force_n))
        .map(|c| (c.displacement_m, c.force_n))
        .collect();
    assert!(pts.len() >= 20, "{} samples in the window", pts.len());
    let n = pts.len() as f64;
    let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
    let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
    let slope = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum::<f64>() / pts.iter().map(|p| (p.0 - mx).powi(2)).sum::<f64>();
    let fit = w.slope_fit.expect("a fit");
    assert_eq!(fit.points, pts.len());
    assert_eq!((fit.from_force_n, fit.to_force_n), (8e3, 3.5e4));
    assert!((fit.slope - slope).abs() <= 1e-9 * slope, "{} vs {slope}", fit.slope);
    let b = &load_scene("coX100", &[], None).unwrap().scene.bending;
    // the beam's height is the packing's (from its bounds): read it back from TRS = 3 F L / (2 b h^2)
    let t = gpu_dem::physics::THICKNESS_M;
    let h = (3.0 * w.peak_force_n * b.span_m / (2.0 * t * w.trs_mpa * 1e6)).sqrt();
    assert!((h - b.height_m).abs() < 0.01 * b.height_m, "height {h}");
    let e_gpa = b.span_m.powi(3) * slope / (4.0 * t * h.powi(3)) / 1e9;
    assert!((w.e_gpa - e_gpa).abs() <= 1e-9 * e_gpa, "{} vs {e_gpa}", w.e_gpa);
    assert!(w.e_definition.contains("between 8.0000e3 N and 3.5000e4 N"), "{}", w.e_definition);
    // the default window: 10% to 60% of the force at the first break
    let fb = run.curve.iter().position(|c| c.broken > 0).unwrap_or(run.peak_index).min(run.peak_index);
    let pf = p.slope_fit.expect("a default fit");
    assert_eq!((pf.from_fraction, pf.to_fraction), (0.1, 0.6));
    assert_eq!(pf.to_force_n.to_bits(), (0.6 * run.curve[fb].force_n).to_bits());
    assert!(p.e_definition.contains("first bond break"), "{}", p.e_definition);
    assert_ne!(w.e_gpa, p.e_gpa);
    // the same curve with no break by the peak: the window is 10-60% of the peak force, and the
    // definition says so instead of naming a first break
    let (peak_force, peak_index) = (run.curve[run.peak_index].force_n, run.peak_index);
    let mut unbroken = windowed.run;
    for c in &mut unbroken.curve[..=peak_index] {
        c.broken = 0;
    }
    let g = gpu_dem::lab::bending::BendingGeometry {
        span_m: b.span_m,
        height_m: h,
        thickness_m: t,
        roller_radius_m: b.roller_radius_m,
        mid_x_m: 0.5 * b.length_m,
        mean_x_m: 0.5 * b.length_m,
    };
    let u = gpu_dem::lab::bending::evaluate(&unbroken, &g, 0.0, None);
    assert!(
        u.e_definition.contains("no bond broke by the peak") && !u.e_definition.contains("first bond break"),
        "{}",
        u.e_definition
    );
    assert_eq!(u.slope_fit.expect("a fit").to_force_n.to_bits(), (0.6 * peak_force).to_bits());
}

/// The stop rule's guard counts the breaks since the force first reached half the peak: with the
/// WC-WC pairs in effect unbonded (contact bond 1 MPa, parallel bond 1.3e7 Pa and 1 MPa) and the
/// carbide clustered (size 8, 10 wt% WC), about 9% of the bonds break in the first steps of
/// loading. Counted from the start they met the guard of 5%, and the first local force drop
/// ended the test at 12.6 MPa (E 122 GPa, step 750); counted from half the peak, the block is
/// loaded on to its failure. Both runs of this material take the same loading history up to the
/// old stop, so the new run's curve begins with the old one's.
#[test]
fn weak_bonds_broken_as_loading_starts_are_no_failure() {
    let text = std::fs::read_to_string("scenes/materials.ron").unwrap();
    let (a, b) = (text.find("\"WC-WC\"").unwrap(), text.find("\"Co-WC\"").unwrap());
    let wcwc = text[a..b]
        .replace("contact_bond_normal_strength_pa: 1.2e8", "contact_bond_normal_strength_pa: 1.0e6")
        .replace("contact_bond_shear_strength_pa: 1.2e8", "contact_bond_shear_strength_pa: 1.0e6")
        .replace("parallel_bond_modulus_pa: 1.3e9", "parallel_bond_modulus_pa: 1.3e7")
        .replace("parallel_bond_normal_strength_pa: 3.0e8", "parallel_bond_normal_strength_pa: 1.0e6")
        .replace("parallel_bond_shear_strength_pa: 3.0e8", "parallel_bond_shear_strength_pa: 1.0e6");
    assert_ne!(wcwc, text[a..b], "the WC-WC entry of scenes/materials.ron changed its spelling");
    let path = std::env::temp_dir().join(format!("gpu-dem-unbonded-wcwc-{}.ron", std::process::id()));
    std::fs::write(&path, format!("{}{}{}", &text[..a], wcwc, &text[b..])).unwrap();
    let sets: Vec<String> = [
        "composition.cox_wt=90",
        "composition.wc_wt=10",
        "extensions.additive_cluster_size=8",
        "compression.speed_m_s=0.4",
        "solver.max_added_mass=100",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let ls = load_scene("coX100", &sets, Some(&path)).unwrap();
    let _ = std::fs::remove_file(&path);
    let solver = crate::common::one_thread_solver;
    let out = job::run_job(&ls, Test::Compression, Resolution::Coarse, 1, &solver, true).unwrap();
    let r = &out.run;
    let bonds = r.peak_system.bonds.len();
    // breaks before the force first reached half the peak
    let half = 0.5 * r.curve[r.peak_index].force_n;
    let k0 = r.curve.iter().position(|c| c.force_n >= half).unwrap();
    let early = r.curve[k0 - 1].broken;
    // the first 5% of the bonds to break: the guard counted from the start was met by these
    let guard = (0.05 * bonds as f64).ceil() as usize;
    let wcwc_early = r.events[..guard].iter().filter(|e| e.pair == "WC-WC").count();
    eprintln!(
        "UCS {:.1} MPa, E {:.2} GPa, {} steps, {} of {bonds} bonds broke before half the peak, {wcwc_early} WC-WC in the first 5%, {} in all",
        out.measured.strength_mpa(),
        out.measured.e_gpa(),
        r.steps,
        early,
        r.events.len()
    );
    // the material does what the test is about: more than 5% of the bonds break at the start
    assert!(early as f64 > 0.05 * bonds as f64, "{early} of {bonds} broke early");
    assert!(
        wcwc_early * 10 >= guard * 9,
        "the first {guard} breaks are the weak WC-WC bonds: {wcwc_early} of them"
    );
    assert!(r.events[guard - 1].step < r.curve[k0].step / 10, "the first {guard} breaks came late");
    // and the block is loaded to a failure: a peak of hundreds of MPa, far past the early drop
    assert_eq!(r.stop, gpu_dem::lab::StopReason::ForceDrop);
    assert!(r.steps > 10 * 750, "stopped at step {}", r.steps);
    assert!(out.measured.strength_mpa() > 200.0, "UCS {} MPa", out.measured.strength_mpa());
    assert!(out.measured.e_gpa() > 5.0 && out.measured.e_gpa() < 40.0, "E {} GPa", out.measured.e_gpa());
}

/// A force drop that recovers is no failure once the stop rule asks the drop to last
/// (`compression.drop_hold_strain`). The coarse CoX90-WC10 block with the WC in clusters of about
/// 30 (seed 1; a 50-particle cluster sits at the top platen) peaks early at 1.08 MN, falls below
/// 0.7 of that as the stiff cluster sheds its bonds, then loads on to about four times the force:
/// with no hold the first drop ends it (179.4 MPa when measured), with a hold of 0.002 strain the
/// block is loaded to its failure (789.7 MPa). A drop that lasts gives the same peak with or
/// without the hold: the random block's strength, modulus and curve up to the first stop are the
/// same bits, the held curve only longer, and it ends at the first sample that has been below the
/// stop fraction over the hold.
#[test]
fn a_force_drop_that_recovers_is_no_failure_with_a_drop_hold() {
    let block = |extra: &[&str]| {
        let sets: Vec<String> = ["compression.speed_m_s=0.4", "solver.max_added_mass=100"]
            .iter()
            .chain(extra)
            .map(|s| s.to_string())
            .collect();
        let ls = load_scene("coX90wc10", &sets, None).unwrap();
        let solver = crate::common::one_thread_solver;
        let sp = gpu_dem::specimen::build(&ls, gpu_dem::specimen::SpecimenShape::Compression, Resolution::Coarse, 1).unwrap();
        let prepared = job::prepare(&ls, Test::Compression, sp.system, sp.stats, true, 0.0).unwrap();
        // the hold in travel, from the strain and the built block's height, as the job sets it
        let h = prepared.loading.drop_hold_travel_m;
        assert_eq!(h == 0.0, ls.scene.compression.drop_hold_strain == 0.0);
        (prepared.run(&solver).unwrap(), h)
    };
    let ucs = |o: &job::JobOutput| o.measured.strength_mpa();
    // the clustered block: a local drop, then the specimen loads on
    let (c0, _) = block(&["extensions.additive_cluster_size=30"]);
    let (c1, h) = block(&["extensions.additive_cluster_size=30", "compression.drop_hold_strain=0.002"]);
    eprintln!(
        "clustered block: UCS {:.1} MPa at step {} without a hold, {:.1} MPa at step {} with it",
        ucs(&c0),
        c0.run.steps,
        ucs(&c1),
        c1.run.steps
    );
    assert_eq!(c0.run.stop, gpu_dem::lab::StopReason::ForceDrop);
    assert_eq!(c1.run.stop, gpu_dem::lab::StopReason::ForceDrop);
    assert!(
        ucs(&c1) > 2.0 * ucs(&c0),
        "the hold did not carry the block past its local drop: {} against {} MPa",
        ucs(&c1),
        ucs(&c0)
    );
    // the held run takes the unheld one's loading history up to the unheld stop
    assert_eq!(&c1.run.curve[..c0.run.curve.len()], &c0.run.curve[..]);
    assert!(c1.run.peak_index >= c0.run.curve.len());
    // the random block: a drop that lasts; the same peak, the curve only longer
    let (r0, _) = block(&[]);
    let (r1, h1) = block(&["compression.drop_hold_strain=0.005"]);
    assert_eq!(ucs(&r1).to_bits(), ucs(&r0).to_bits());
    assert_eq!(r1.measured.e_gpa().to_bits(), r0.measured.e_gpa().to_bits());
    assert_eq!(r1.run.peak_index, r0.run.peak_index);
    assert_eq!(&r1.run.curve[..r0.run.curve.len()], &r0.run.curve[..]);
    assert!(r1.run.curve.len() > r0.run.curve.len());
    // it ended at the first sample below the fraction over the hold: every sample from the drop's
    // start is below it, the one before the start is not, and the sample before the end was short
    // of the hold
    for (run, hold) in [(&r1.run, h1), (&c1.run, h)] {
        let limit = 0.7 * run.curve[run.peak_index].force_n;
        let end = run.curve.len() - 1;
        let start = (run.peak_index + 1..=end).rev().take_while(|&j| run.curve[j].force_n < limit).last().unwrap();
        assert!(run.curve[start - 1].force_n >= limit);
        assert!(run.curve[end].travel_m - run.curve[start].travel_m >= hold);
        assert!(run.curve[end - 1].travel_m - run.curve[start].travel_m < hold);
    }
}

/// `bending.load_roller_friction` reaches the loading roller alone, and a bending result reports
/// how far the beam has slid sideways by its peak snapshot (a short capped run: the plumbing, not
/// the physics; the pinning itself is measured in docs/LAB.md and by the elastic beam of
/// tests/lab_elastic.rs).
#[test]
fn the_load_roller_friction_reaches_the_loading_roller_and_the_shift_is_reported() {
    use gpu_dem::lab::bending::{LEFT_SUPPORT, LOAD_ROLLER, RIGHT_SUPPORT};
    let sets = [
        "bending.max_deflection_m=2e-6",
        "bending.ramp_travel_m=1e-6",
        "bending.load_roller_friction=0.4",
    ]
    .map(String::from);
    let o = run(Test::Bending, &sets, 1);
    let w = &o.run.end_system.walls;
    assert_eq!((w[LOAD_ROLLER].friction, w[LEFT_SUPPORT].friction, w[RIGHT_SUPPORT].friction), (0.4, 0.0, 0.0));
    let gpu_dem::lab::job::Measured::Bending(b) = &o.measured else {
        panic!("not a bending result")
    };
    let shift = b.lateral_shift_at_peak_m.expect("a run with snapshots reports the shift");
    assert!(shift.is_finite() && shift.abs() < 1e-6, "shift {shift} m in 2 um of travel");
}
