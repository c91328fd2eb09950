//! Calibration: CSV validation, parameters and ties, the optimisers, the evaluator's specimen
//! reuse, and recovery of known parameters from synthetic data made by the engine itself (at a
//! small, fast configuration: 12 x 3 mm beams and 3 x 3 mm blocks at coarse resolution).

use gpu_dem::calibrate::eval::{apply_materials, Case, EvalSettings, Evaluator, StrengthNoting};
use gpu_dem::calibrate::optim::{levenberg_marquardt, levenberg_marquardt_from, nelder_mead, OptOptions};
use gpu_dem::calibrate::params::{Param, ParamSet, Tie};
use gpu_dem::calibrate::{self, report, CalibrationConfig, Strategy};
use gpu_dem::lab::job::{self, Test};
use gpu_dem::material::{pair_index, Composition, Kind};
use gpu_dem::measured::{self, parse_measured, MeasuredSet, Property};
use gpu_dem::scene::{load_materials, load_scene, Resolution};
use gpu_dem::specimen::{self, SpecimenShape};
use std::path::Path;

const HEADER: &str = "composition,cox_wt,wc_wt,ni_wt,property,mean,std,specimens,source\n";

fn err_of(text: &str) -> measured::MeasuredError {
    parse_measured(text, "my.csv").unwrap_err()
}

#[test]
fn bundled_data_parse() {
    let m = measured::load_measured(Path::new("data/chen2018-measured.csv")).unwrap();
    assert_eq!(m.rows.len(), 14);
    assert_eq!(m.compositions().len(), 6);
    let r = m
        .find(
            &Composition {
                cox_wt: 100.0,
                wc_wt: 0.0,
                ni_wt: 0.0,
            },
            Property::Trs,
        )
        .unwrap();
    assert_eq!((r.mean, r.std, r.line), (1120.0, Some(38.0), 2));
    let t8 = m
        .find(
            &Composition {
                cox_wt: 80.0,
                wc_wt: 10.0,
                ni_wt: 10.0,
            },
            Property::Trs,
        )
        .unwrap();
    assert_eq!(t8.std, None);
    let s = measured::load_simulated(Path::new("data/chen2018-simulated.csv")).unwrap();
    assert_eq!(s.len(), 14);
    // the shipped copy is the reference file
    let shared = Path::new("/work/shared/reference/chen2018-measured.csv");
    if shared.is_file() {
        assert_eq!(
            std::fs::read_to_string(shared).unwrap(),
            std::fs::read_to_string("data/chen2018-measured.csv").unwrap()
        );
    }
}

#[test]
fn csv_errors_name_file_line_and_column() {
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,x\nCoX100,100,0,0,hardness,5,1,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (3, Some("property")));
    let s = e.to_string();
    assert!(
        s.starts_with("my.csv:3: column `property`:") && s.contains("unknown property `hardness`"),
        "{s}"
    );

    let e = err_of("composition,cox_wt,wc_wt,property,mean,std\nCoX100,100,0,trs_mpa,1,1\n");
    assert_eq!((e.line, e.column.as_deref()), (1, Some("ni_wt")));
    assert!(e.to_string().contains("missing column"), "{e}");

    // a misspelt optional column is an error, not a column dropped without a word
    let e = err_of("composition,cox_wt,wc_wt,ni_wt,property,mean,std,specimen\nCoX100,100,0,0,trs_mpa,1,1,10\n");
    assert_eq!((e.line, e.column.as_deref()), (1, Some("specimen")));
    assert!(e.to_string().contains("unknown column") && e.to_string().contains("specimens"), "{e}");
    // a file that cannot be read has no line to name
    let e = gpu_dem::measured::load_measured(std::path::Path::new("/nonexistent/m.csv")).unwrap_err();
    assert!(e.to_string().starts_with("/nonexistent/m.csv: cannot read"), "{e}");

    let e = err_of(&format!("{HEADER}CoX95-WC5,95,6,0,trs_mpa,1015,79,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (2, Some("cox_wt")));
    assert!(e.to_string().contains("sums to 101"), "{e}");

    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,11x0,38,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (2, Some("mean")));
    assert!(e.to_string().contains("`11x0` is not a number"), "{e}");

    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,abc,10,x\n"));
    assert_eq!(e.column.as_deref(), Some("std"));
    let e = err_of(&format!("{HEADER}CoX100,1e2,0,zero,trs_mpa,1120,1,10,x\n"));
    assert_eq!(e.column.as_deref(), Some("ni_wt"));
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,x\nCoX100,100,0,0,trs_mpa,1100,38,10,y\n"));
    assert_eq!((e.line, e.column.as_deref()), (3, Some("property")));
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38\n"));
    assert_eq!(e.line, 2);
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,-5,38,10,x\n"));
    assert_eq!(e.column.as_deref(), Some("mean"));
    let e = err_of("");
    assert!(e.to_string().contains("header"), "{e}");
    // a quote left open would take the rows after it into one field: an error on its line
    let e = err_of(&format!(
        "{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,\"Table 7\nCoX100,100,0,0,ucs_mpa,1681,80,10,x\n"
    ));
    assert_eq!(e.line, 2);
    assert!(e.to_string().starts_with("my.csv:2:") && e.to_string().contains("not closed"), "{e}");
    // quoted fields closed on their line, doubled quotes inside them included, are fine
    let m = parse_measured(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,\"Table 7, \"\"TRS\"\"\"\n"), "q.csv").unwrap();
    assert_eq!(m.rows[0].source, "Table 7, \"TRS\"");
    // a quote inside an unquoted field is a character of it
    let m = parse_measured(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,Fig. 3 0.25\" bar\n"), "q.csv").unwrap();
    assert_eq!(m.rows[0].source, "Fig. 3 0.25\" bar");
    // empty std is allowed (not published), blank lines and # comments are skipped
    let m = parse_measured(&format!("# my lab\n{HEADER}\nX,90,5,5,trs_mpa,1035,,10,Table 8\n"), "ok.csv").unwrap();
    assert_eq!((m.rows[0].std, m.rows[0].line), (None, 4));
    // a byte-order mark before the first line (a comment here) is no part of it
    let m = parse_measured(&format!("\u{feff}# my lab\n{HEADER}X,90,5,5,trs_mpa,1035,,10,Table 8\n"), "bom.csv").unwrap();
    assert_eq!((m.rows[0].composition_name.as_str(), m.rows[0].line), ("X", 3));
    // lines ended by a lone CR (as old Mac programs save them) are counted as lines, comments too
    let cr = HEADER.replace('\n', "\r");
    let e = err_of(&format!(
        "# lab\r{cr}CoX100,100,0,0,trs_mpa,1120,38,10,a\rCoX100,100,0,0,trs_mpa,1120,38,10,a\r"
    ));
    assert_eq!((e.line, e.column.as_deref()), (4, Some("property")));
    assert!(e.to_string().contains("already given on line 3"), "{e}");
    let e = err_of(&format!("{cr}CoX100,100,0,0,trs_mpa,1120,38,10,a\r\r\nCoX100,100,0,0,ucs_mpa,-5,80,10,a\r"));
    assert_eq!((e.line, e.column.as_deref()), (4, Some("mean")));
    // a quote left open on the last line, where the reader would close it at the end of the file
    let e = err_of(&format!(
        "{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,a\nCoX97-WC3,97,3,0,trs_mpa,1054,85,10,\"Table 7"
    ));
    assert_eq!(e.line, 3);
    assert!(e.to_string().starts_with("my.csv:3:") && e.to_string().contains("not closed"), "{e}");
    // a file that is not UTF-8 (a Latin-1 u-umlaut in `source` on line 3) names the line
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("csv-latin1");
    std::fs::create_dir_all(&dir).unwrap();
    let f = dir.join("latin1.csv");
    let mut bytes = format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,a\nCoX100,100,0,0,ucs_mpa,1681,80,10,M").into_bytes();
    bytes.extend([0xfc, b'l', b'l', b'e', b'r', b'\n']);
    std::fs::write(&f, bytes).unwrap();
    let e = measured::load_measured(&f).unwrap_err();
    assert_eq!(e.line, 3, "{e}");
    assert!(e.to_string().contains("latin1.csv:3: not valid UTF-8 (byte 36 of the line, 0xfc)"), "{e}");
}

/// Values a measured or simulated file may not hold: a zero std (leave it empty where the source
/// gives none), a mean of no specimens, two names for one composition, a file of no rows, and a
/// simulated value that is not positive.
#[test]
fn csv_values_that_are_no_measurement_are_refused() {
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,0,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (2, Some("std")));
    assert!(e.to_string().contains("must be > 0"), "{e}");
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,0,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (2, Some("specimens")));
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,x\nOther,100,0,0,ucs_mpa,1681,80,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (3, Some("composition")));
    assert!(e.to_string().contains("Other is the composition named CoX100 on line 2"), "{e}");
    let sim_header = "composition,cox_wt,wc_wt,ni_wt,property,simulated,source\n";
    let e = measured::parse_simulated(sim_header, "sim.csv").unwrap_err();
    assert!(e.to_string().contains("no data rows"), "{e}");
    let e = measured::parse_simulated(&format!("{sim_header}CoX100,100,0,0,trs_mpa,-5,x\n"), "sim.csv").unwrap_err();
    assert_eq!((e.line, e.column.as_deref()), (2, Some("simulated")));
    assert!(measured::parse_simulated(&format!("{sim_header}CoX100,100,0,0,trs_mpa,1050,x\n"), "sim.csv").is_ok());
    // a value in another unit: an E in MPa, a strength in kPa, a spread above the mean
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,e_gpa,13800,800,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (2, Some("mean")));
    assert!(
        e.to_string()
            .contains("13800 GPa for e_gpa is more than any metal matrix reaches (at most 2000 GPa)"),
        "{e}"
    );
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120000,38000,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (2, Some("mean")));
    let e = err_of(&format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,5000,10,x\n"));
    assert_eq!((e.line, e.column.as_deref()), (2, Some("std")));
    assert!(e.to_string().contains("larger than the mean 1120"), "{e}");
    let e = measured::parse_simulated(&format!("{sim_header}CoX100,100,0,0,ucs_mpa,1.7e9,x\n"), "sim.csv").unwrap_err();
    assert_eq!((e.line, e.column.as_deref()), (2, Some("simulated")));
    // the largest values allowed are accepted
    assert!(parse_measured(&format!("{HEADER}CoX100,100,0,0,e_gpa,2000,2000,10,x\n"), "ok.csv").is_ok());
}

#[test]
fn nothing_is_written_on_a_bad_file() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("calibrate-bad-csv");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.csv");
    std::fs::write(&bad, format!("{HEADER}CoX100,100,0,0,trs,1120,38,10,x\n")).unwrap();
    let out = dir.join("out").join("m.ron");
    let a = gpu_dem::calibrate::cli::CalibrateArgs {
        measured: bad.clone(),
        strategy: Strategy::Stepwise,
        optimizer: calibrate::Optimizer::Lm,
        materials: None,
        out: Some(out.clone()),
        hold_out: None,
        free: vec![],
        hold: vec![],
        z_tol: 0.5,
        max_iter: 1,
        max_evals: 1,
        fd_step: 0.1,
        jacobian: gpu_dem::calibrate::cli::JacobianScheme::Central,
        bound_factor: 10.0,
        bound: vec![],
        std_fallback: 0.05,
        no_baseline: true,
        reference: None,
        via: None,
        via_rounds: 1,
        via_jacobian: gpu_dem::calibrate::cli::ViaJacobian::Fresh,
        via_start: gpu_dem::calibrate::cli::ViaStart::Fit,
        eval: Default::default(),
    };
    let e = gpu_dem::calibrate::cli::run_calibrate(&a).unwrap_err().to_string();
    assert!(e.contains("bad.csv:2: column `property`"), "{e}");
    assert!(!dir.join("out").exists());
    // a bad flag on a good file: the same, nothing runs or is written
    for (bound, factor, msg) in [
        (vec!["pairs.Co-Co.contact_bond_strength_pa=5:1".to_string()], 10.0, "--bound pairs.Co-Co"),
        (vec![], 0.5, "--bound-factor 0.5"),
    ] {
        let b = gpu_dem::calibrate::cli::CalibrateArgs {
            measured: "data/chen2018-measured.csv".into(),
            bound: bound.clone(),
            bound_factor: factor,
            ..a.clone()
        };
        let e = gpu_dem::calibrate::cli::run_calibrate(&b).unwrap_err().to_string();
        assert!(e.contains(msg), "{e}");
        assert!(!dir.join("out").exists());
    }
    // a --hold that does not fit the plan fails before anything runs
    for (hold, free, msg) in [
        (
            "particles.Ni.modulus_pa@R2",
            vec![],
            "--hold particles.Ni.modulus_pa@R2: not a free parameter of step R2",
        ),
        ("particles.WC.modulus_pa@R9", vec![], "--hold particles.WC.modulus_pa@R9: no step R9"),
        (
            "extensions.additive_porosity_per_wt.wc",
            vec!["extensions.additive_porosity_per_wt.wc@R2".to_string()],
            "the same parameter is given to --free",
        ),
    ] {
        let b = gpu_dem::calibrate::cli::CalibrateArgs {
            measured: "data/chen2018-measured.csv".into(),
            hold: vec![hold.to_string()],
            free,
            ..a.clone()
        };
        let e = gpu_dem::calibrate::cli::run_calibrate(&b).unwrap_err().to_string();
        assert!(e.contains(msg), "{e}");
        assert!(!dir.join("out").exists());
    }
    // --via-start check needs a corrected fit after it
    let b = gpu_dem::calibrate::cli::CalibrateArgs {
        measured: "data/chen2018-measured.csv".into(),
        via: Some(Resolution::Coarse),
        via_rounds: 0,
        via_start: gpu_dem::calibrate::cli::ViaStart::Check,
        ..a.clone()
    };
    let e = gpu_dem::calibrate::cli::run_calibrate(&b).unwrap_err().to_string();
    assert!(e.contains("--via-start check: needs --via-rounds 1"), "{e}");
    assert!(!dir.join("out").exists());
    // --via must be cheaper than --resolution (default coarse)
    let b = gpu_dem::calibrate::cli::CalibrateArgs {
        measured: "data/chen2018-measured.csv".into(),
        via: Some(Resolution::Quick),
        ..a.clone()
    };
    let e = gpu_dem::calibrate::cli::run_calibrate(&b).unwrap_err().to_string();
    assert!(e.contains("--via quick: must be a cheaper resolution than --resolution coarse"), "{e}");
    assert!(!dir.join("out").exists());
    // validate too
    let v = gpu_dem::calibrate::cli::ValidateArgs {
        materials: "scenes/materials.ron".into(),
        measured: bad,
        report: None,
        hold_out: None,
        out: Some(dir.join("out").join("v")),
        std_fallback: 0.05,
        reference: None,
        eval: Default::default(),
    };
    assert!(gpu_dem::calibrate::cli::run_validate(&v).is_err());
    assert!(!dir.join("out").exists());
}

#[test]
fn composition_argument() {
    let c = measured::parse_composition("cox=85,wc=10,ni=5").unwrap();
    assert_eq!((c.cox_wt, c.wc_wt, c.ni_wt), (85.0, 10.0, 5.0));
    assert_eq!(measured::parse_composition("cox=100").unwrap().wc_wt, 0.0);
    assert!(measured::parse_composition("cox=85,wc=10").unwrap_err().contains("sums to 95"));
    assert!(measured::parse_composition("cox=85,w=15").unwrap_err().contains("unknown component"));
    assert!(measured::parse_composition("cox=8a5,wc=15").is_err());
}

#[test]
fn params_ties_and_materials_file() {
    let (m, _) = load_materials(Path::new("scenes/materials.ron")).unwrap();
    let start = ParamSet::new(m.clone());
    let mut p = start.clone();
    let cc = Param::ContactBondStrength(pair_index(Kind::Co, Kind::Co));
    let cw = Param::ContactBondStrength(pair_index(Kind::WC, Kind::Co));
    assert_eq!(Param::parse("pairs.WC-Co.contact_bond_strength_pa").unwrap(), cw);
    assert_eq!(Param::parse(&Param::ParallelBondStrength.name()).unwrap(), Param::ParallelBondStrength);
    assert_eq!(
        Param::parse("extensions.interface_strength_factor.wc").unwrap(),
        Param::Scene("extensions.interface_strength_factor.wc".into())
    );
    assert!(Param::parse("particles.Fe.modulus_pa").is_err());
    p.set(&cc, 9e7);
    assert_eq!(p.materials.pairs["Co-Co"].contact_bond_shear_strength_pa, 9e7);
    p.set(&Param::ParallelBondStrength, 4.5e8);
    assert!(p
        .materials
        .pairs
        .values()
        .all(|x| x.parallel_bond_normal_strength_pa == 4.5e8 && x.parallel_bond_shear_strength_pa == 4.5e8));
    // one pair's parallel-bond tensile and shear strengths move alone; the shared scale still
    // multiplies them afterwards
    let pwn = Param::PairParallelBondNormalStrength(pair_index(Kind::Co, Kind::WC));
    let pws = Param::PairParallelBondShearStrength(pair_index(Kind::Co, Kind::WC));
    assert_eq!(Param::parse("pairs.WC-Co.parallel_bond_normal_strength_pa").unwrap(), pwn);
    assert_eq!(Param::parse(&pws.name()).unwrap(), pws);
    assert!(Param::parse("pairs.Co-WC.friction").is_err());
    let mut q = p.clone();
    q.set(&pwn, 2.0e8);
    q.set(&pws, 6.0e8);
    assert_eq!((q.get(&pwn), q.get(&pws)), (2.0e8, 6.0e8));
    assert_eq!(q.materials.pairs["Co-WC"].parallel_bond_normal_strength_pa, 2.0e8);
    assert_eq!(q.materials.pairs["Co-Co"].parallel_bond_shear_strength_pa, 4.5e8);
    q.set(&Param::ParallelBondStrength, 9.0e8);
    assert_eq!((q.get(&pwn), q.get(&pws)), (4.0e8, 1.2e9));
    // a tie follows the fitted ratio (1.5 x)
    Tie::new(cw.clone(), std::slice::from_ref(&cc), "test").apply(&mut p, &start);
    assert!((p.get(&cw) - 1.5e8).abs() < 1.0);
    p.set(&Param::Scene("extensions.interface_strength_factor.wc".into()), 0.8);
    assert_eq!(p.override_strings(), vec!["extensions.interface_strength_factor.wc=8e-1".to_string()]);
    // the calibrated file loads back as a material table
    let text = report::materials_ron(&p.materials, &["test".into()]).unwrap();
    let back: gpu_dem::material::Materials = ron::from_str(&text).unwrap();
    assert_eq!(back, p.materials);
}

#[test]
fn optimisers_find_a_known_minimum() {
    // residuals of a power law in log space: r_i = (a_i . exp(x) - y_i) / s, minimum at x*
    let xs = [0.4f64, -0.3, 0.2];
    let model = |x: &[f64]| -> Vec<f64> {
        let e: Vec<f64> = x.iter().map(|v| v.exp()).collect();
        let t: Vec<f64> = xs.iter().map(|v| v.exp()).collect();
        let f = |e: &[f64]| vec![e[0] * e[2].powf(0.2), e[1] * e[0].powf(0.3), e[2], e[0] + e[1]];
        f(&e).iter().zip(f(&t)).map(|(a, b)| (a - b) / (0.02 * b)).collect()
    };
    let mut batch = |pts: &[Vec<f64>]| pts.iter().map(|p| Some(model(p))).collect::<Vec<_>>();
    let o = OptOptions {
        z_tol: 0.05,
        max_iter: 30,
        max_evals: 200,
        ..Default::default()
    };
    let r = levenberg_marquardt(&mut batch, &[0.0, 0.0, 0.0], &o);
    assert!(r.residuals.iter().all(|z| z.abs() <= 0.05), "{r:?}");
    for (x, want) in r.x.iter().zip(&xs) {
        assert!((x - want).abs() < 0.01, "{:?}", r.x);
    }
    assert!(r.evaluations < 20, "{}", r.evaluations);
    let o = OptOptions {
        z_tol: 0.2,
        max_iter: 400,
        max_evals: 800,
        ..Default::default()
    };
    let r = nelder_mead(&mut batch, &[0.0, 0.0, 0.0], 0.2, &o);
    assert!(r.residuals.iter().all(|z| z.abs() <= 0.2), "{}", r.stop_reason);
    // a failing evaluation is not accepted
    let mut failing = |pts: &[Vec<f64>]| pts.iter().map(|p| if p[0] > 0.05 { None } else { Some(model(p)) }).collect::<Vec<_>>();
    let r = levenberg_marquardt(
        &mut failing,
        &[0.0, 0.0, 0.0],
        &OptOptions {
            max_iter: 5,
            ..Default::default()
        },
    );
    assert!(r.x[0] <= 0.05);
    // a point that evaluates to a NaN residual (a job with no E) counts as failed too: its column
    // is left out and the other parameters move (with the NaN in the Jacobian every step went to
    // the lower bounds and was refused, and the fit stayed at its start)
    let mut nan_at = |pts: &[Vec<f64>]| {
        pts.iter()
            .map(|p| {
                let mut r = model(p);
                if p[1] > 0.05 {
                    r[3] = f64::NAN;
                }
                Some(r)
            })
            .collect::<Vec<_>>()
    };
    let o = OptOptions {
        max_iter: 3,
        lower: vec![-5.0; 3],
        upper: vec![5.0; 3],
        ..Default::default()
    };
    let r = levenberg_marquardt(&mut nan_at, &[0.0, 0.0, 0.0], &o);
    assert!(
        r.x.iter().all(|v| v.is_finite() && v.abs() <= 2f64.ln() * o.max_iter as f64 + 1e-12),
        "{:?}",
        r.x
    );
    assert!(r.x[1] <= 0.05 && r.objective.is_finite(), "{r:?}");
    let start = gpu_dem::calibrate::optim::objective(&Some(model(&[0.0, 0.0, 0.0])));
    assert!(r.objective < 0.5 * start, "objective {} from {start}: {r:?}", r.objective);
}

/// Levenberg-Marquardt keeps the best point it evaluated: here the forward-difference point lowers
/// the objective (1 -> 0.49) while the Gauss-Newton step from the start overshoots into a steep wall
/// (objective 81), and with the budget spent the result is the difference point, not the start.
#[test]
fn levenberg_marquardt_keeps_a_better_jacobian_point() {
    let model = |x: &[f64]| vec![1.0 - 2.0 * x[0] + 100.0 * (x[0] - 0.2).max(0.0).powi(2)];
    let mut batch = |pts: &[Vec<f64>]| pts.iter().map(|p| Some(model(p))).collect::<Vec<_>>();
    let o = OptOptions {
        z_tol: 0.01,
        max_iter: 1,
        max_evals: 3,
        fd_step: 0.15,
        ..Default::default()
    };
    let r = levenberg_marquardt(&mut batch, &[0.0], &o);
    assert_eq!(r.evaluations, 3, "{r:?}");
    let step = r.trace.iter().find(|t| t.role == "step").expect("a step point");
    assert!(step.objective > 1.0, "the step should overshoot: {step:?}");
    assert_eq!(r.x, vec![0.15], "{r:?}");
    assert!((r.objective - 0.49).abs() < 1e-12, "{r:?}");
    assert!(r.stop_reason.contains("Jacobian point"), "{}", r.stop_reason);
}

/// A fit given its first Jacobian spends no evaluations on differences: on linear residuals
/// r = A x - b with the exact A it converges in the two damped Gauss-Newton steps the Levenberg
/// term leaves (the start and two steps), and the returned Jacobian is A (the Broyden update of
/// an exact secant is zero). Without it the fit takes n difference points; a Jacobian of the
/// wrong shape is not used.
#[test]
fn levenberg_marquardt_starts_from_a_given_jacobian() {
    let a = vec![vec![2.0, 0.5, 0.0], vec![0.0, 1.0, -1.0], vec![1.0, 1.0, 1.0], vec![0.3, 0.0, 4.0]];
    let xs = [0.3f64, -0.2, 0.1];
    let b: Vec<f64> = a.iter().map(|row| row.iter().zip(&xs).map(|(p, q)| p * q).sum()).collect();
    let model = |x: &[f64]| -> Vec<f64> {
        a.iter()
            .zip(&b)
            .map(|(row, bi)| row.iter().zip(x).map(|(p, q)| p * q).sum::<f64>() - bi)
            .collect()
    };
    let mut batch = |pts: &[Vec<f64>]| pts.iter().map(|p| Some(model(p))).collect::<Vec<_>>();
    let o = OptOptions {
        z_tol: 1e-6,
        max_iter: 5,
        max_evals: 20,
        ..Default::default()
    };
    let warm = levenberg_marquardt_from(&mut batch, &[0.0; 3], Some(&a), &o);
    assert_eq!(warm.evaluations, 3, "{warm:?}");
    assert!(warm.trace.iter().all(|t| t.role != "jacobian"), "{warm:?}");
    assert!(warm.residuals.iter().all(|z| z.abs() <= 1e-6), "{warm:?}");
    assert!(warm.stop_reason.contains("carried over"), "{}", warm.stop_reason);
    for (row, want) in warm.jacobian.iter().zip(&a) {
        for (v, w) in row.iter().zip(want) {
            assert!((v - w).abs() < 1e-9, "{:?}", warm.jacobian);
        }
    }
    let cold = levenberg_marquardt(&mut batch, &[0.0; 3], &o);
    assert_eq!(cold.trace.iter().filter(|t| t.role == "jacobian").count(), 3, "{cold:?}");
    let wrong = vec![vec![1.0; 2]; 4];
    let r = levenberg_marquardt_from(&mut batch, &[0.0; 3], Some(&wrong), &o);
    assert_eq!(r.trace.iter().filter(|t| t.role == "jacobian").count(), 3, "{r:?}");
    assert!(!r.stop_reason.contains("carried over"), "{}", r.stop_reason);
}

#[test]
fn central_differences_see_a_one_sided_response() {
    // a strength that only acts once it is the weakest link: raising it (x > 0) changes nothing,
    // lowering it does. The data want x = -0.5.
    let model = |x: &[f64]| vec![(x[0].min(0.0) + 0.5) / 0.05];
    let mut batch = |pts: &[Vec<f64>]| pts.iter().map(|p| Some(model(p))).collect::<Vec<_>>();
    let base = OptOptions {
        z_tol: 0.1,
        max_iter: 10,
        max_evals: 40,
        ..Default::default()
    };
    // forward differences see a zero slope at the start and cannot move
    let fwd = levenberg_marquardt(&mut batch, &[0.0], &base);
    assert_eq!(fwd.x[0], 0.0, "{fwd:?}");
    assert!(fwd.residuals[0].abs() > 5.0);
    let central = OptOptions { central: true, ..base.clone() };
    let r = levenberg_marquardt(&mut batch, &[0.0], &central);
    assert!(r.residuals[0].abs() <= 0.1, "{r:?}");
    assert!((r.x[0] + 0.5).abs() <= 0.1 * 0.05 + 1e-12, "{:?}", r.x);
    // the Jacobian used two points per parameter
    let n = r.trace.iter().filter(|t| t.role == "jacobian").count();
    assert!(n >= 2 && n % 2 == 0, "{n} Jacobian points");
}

#[test]
fn mixed_differences_take_two_points_only_where_a_response_can_be_one_sided() {
    // x[0] a smooth (linear) parameter, x[1] a strength acting on one side only; the data want
    // x = (0.3, -0.5)
    let model = |x: &[f64]| vec![(x[0] - 0.3) / 0.1, (x[1].min(0.0) + 0.5) / 0.05];
    let mut batch = |pts: &[Vec<f64>]| pts.iter().map(|p| Some(model(p))).collect::<Vec<_>>();
    let o = OptOptions {
        z_tol: 0.1,
        max_iter: 10,
        max_evals: 40,
        central_columns: vec![false, true],
        ..Default::default()
    };
    assert_eq!(o.jacobian_points(2), 3);
    assert!(!o.central_at(0) && o.central_at(1));
    let r = levenberg_marquardt(&mut batch, &[0.0, 0.0], &o);
    // the first Jacobian: one forward point for x[0], two for x[1]
    let first: Vec<&Vec<f64>> = r.trace.iter().skip(1).take_while(|t| t.role == "jacobian").map(|t| &t.x).collect();
    assert_eq!(first.len(), 3, "{r:?}");
    assert_eq!(first[0], &vec![0.1, 0.0]);
    assert_eq!((first[1][1] > 0.0, first[2][1] < 0.0), (true, true), "{first:?}");
    // it sees both responses and meets the data
    assert!(r.residuals.iter().all(|z| z.abs() <= 0.1), "{r:?}");
    assert!((r.x[0] - 0.3).abs() < 0.02 && (r.x[1] + 0.5).abs() < 0.01, "{:?}", r.x);
    // an empty list means `central` for every column
    let all = OptOptions {
        central: true,
        ..Default::default()
    };
    assert_eq!(all.jacobian_points(3), 6);
    assert_eq!(OptOptions::default().jacobian_points(3), 3);
    // which parameters count as one-sided
    for (name, one_sided) in [
        ("pairs.Co-Co.contact_bond_strength_pa", true),
        ("pairs.*.parallel_bond_strength_pa", true),
        ("pairs.Co-WC.parallel_bond_normal_strength_pa", true),
        ("pairs.Co-WC.parallel_bond_shear_strength_pa", true),
        ("extensions.interface_strength_factor.wc", true),
        ("particles.Co.modulus_pa", false),
        ("particles.WC.friction", false),
        ("pairs.*.parallel_bond_modulus_pa", false),
        ("extensions.additive_porosity_per_wt.wc", false),
    ] {
        assert_eq!(Param::parse(name).unwrap().one_sided(), one_sided, "{name}");
    }
}

#[test]
fn held_parameters_leave_the_plan() {
    let m = measured::load_measured(Path::new("data/chen2018-measured.csv")).unwrap();
    let cfg0 = CalibrationConfig::default();
    let rows = calibrate::kept_rows(&m, &cfg0.hold_out);
    let base = calibrate::plan(&rows, &cfg0).unwrap();
    let pbn = Param::parse("pairs.Co-WC.parallel_bond_normal_strength_pa").unwrap();
    let r2 = |steps: &[calibrate::StepPlan]| steps.iter().find(|s| s.name == "R2").unwrap().clone();
    assert!(r2(&base).free.contains(&pbn));
    // held in R2: out of its free list, listed as held with the reason
    let cfg = CalibrationConfig {
        hold: vec![(pbn.clone(), Some("R2".into()))],
        ..Default::default()
    };
    let held = calibrate::plan(&rows, &cfg).unwrap();
    let s = r2(&held);
    assert!(!s.free.contains(&pbn));
    assert_eq!(s.free.len() + 1, r2(&base).free.len());
    assert!(
        s.held.iter().any(|h| h.parameter == pbn.name() && h.reason == calibrate::HOLD_REASON),
        "{:?}",
        s.held
    );
    // the other steps are as planned
    for (a, b) in base.iter().zip(&held).filter(|(a, _)| a.name != "R2") {
        assert_eq!(a.free, b.free, "{}", a.name);
    }
    // without a step: every step that frees it (R1 frees the Co modulus)
    let co = Param::ParticleModulus(Kind::Co);
    let cfg = CalibrationConfig {
        hold: vec![(co.clone(), None)],
        ..Default::default()
    };
    let held = calibrate::plan(&rows, &cfg).unwrap();
    assert!(held.iter().all(|s| !s.free.contains(&co)));
    // the joint strategy's one step takes it too
    let cfg = CalibrationConfig {
        strategy: Strategy::Joint,
        hold: vec![(pbn.clone(), None)],
        ..Default::default()
    };
    let joint = calibrate::plan(&rows, &cfg).unwrap();
    assert!(joint.len() == 1 && !joint[0].free.contains(&pbn));
    // joint on every composition (no hold-out): R4 has data, and its held Ni-WC parallel-bond
    // strengths follow the Co-WC and Co-Ni ratios as in stepwise, instead of staying at the
    // paper's values; freed with --free, the tie goes
    let all = calibrate::kept_rows(&m, &[]);
    let ni_wc = Param::parse("pairs.Ni-WC.parallel_bond_normal_strength_pa").unwrap();
    let joint_cfg = CalibrationConfig {
        strategy: Strategy::Joint,
        hold_out: Vec::new(),
        ..Default::default()
    };
    let joint = calibrate::plan(&all, &joint_cfg).unwrap();
    assert!(
        joint[0].ties.iter().any(|t| t.target == ni_wc),
        "{:?}",
        joint[0].ties.iter().map(|t| t.target.name()).collect::<Vec<_>>()
    );
    assert!(joint[0].held.iter().any(|h| h.parameter == ni_wc.name()));
    let freed = calibrate::plan(
        &all,
        &CalibrationConfig {
            extra_free: vec![(ni_wc.clone(), None)],
            ..joint_cfg.clone()
        },
    )
    .unwrap();
    assert!(freed[0].free.contains(&ni_wc) && !freed[0].ties.iter().any(|t| t.target == ni_wc));
    // with the Table 8 compositions held out the joint plan's ties are those of the steps without
    // data, as before
    let table8 = calibrate::plan(
        &rows,
        &CalibrationConfig {
            strategy: Strategy::Joint,
            ..Default::default()
        },
    )
    .unwrap();
    let stepwise = calibrate::plan(&rows, &cfg0).unwrap();
    let want: Vec<String> = stepwise
        .iter()
        .flat_map(|s| if s.targets.is_empty() { s.init_ties.clone() } else { s.ties.clone() })
        .map(|t| t.target.name())
        .collect();
    let got: Vec<String> = table8[0].ties.iter().map(|t| t.target.name()).collect();
    assert_eq!(got, want);
    // the default box is a factor 10 around the start, or around `bounds_centre` where given
    // (a multi-fidelity correction fit starts at the previous fit and keeps the start's box)
    let paper = ParamSet::new(gpu_dem::scene::load_scene("coX100.ron", &[], None).unwrap().materials);
    let mut moved = paper.clone();
    moved.set(&co, 3.0 * paper.get(&co));
    let c0 = CalibrationConfig::default();
    assert_eq!(calibrate::bounds_of(&co, &moved, &c0), (0.3 * paper.get(&co), 30.0 * paper.get(&co)));
    let kept = CalibrationConfig {
        bounds_centre: Some(paper.clone()),
        ..Default::default()
    };
    assert_eq!(calibrate::bounds_of(&co, &moved, &kept), (0.1 * paper.get(&co), 10.0 * paper.get(&co)));
    // errors name the flag
    let cfg = CalibrationConfig {
        hold: vec![(pbn, Some("R1".into()))],
        ..Default::default()
    };
    let e = calibrate::plan(&rows, &cfg).unwrap_err().to_string();
    assert!(
        e.contains("--hold pairs.Co-WC.parallel_bond_normal_strength_pa@R1: not a free parameter of step R1 (free: R1: "),
        "{e}"
    );
}

#[test]
fn optimisers_respect_bounds() {
    // minimum at x0 = 0.4, outside the box [-1, 0.2]: the fit ends on the bound, never beyond
    let xs = [0.4f64, -0.3];
    let model = |x: &[f64]| -> Vec<f64> {
        let e: Vec<f64> = x.iter().map(|v| v.exp()).collect();
        let t: Vec<f64> = xs.iter().map(|v| v.exp()).collect();
        vec![(e[0] - t[0]) / 0.02, (e[1] - t[1]) / 0.02, (e[0] * e[1] - t[0] * t[1]) / 0.02]
    };
    let mut batch = |pts: &[Vec<f64>]| pts.iter().map(|p| Some(model(p))).collect::<Vec<_>>();
    for central in [false, true] {
        let o = OptOptions {
            z_tol: 0.05,
            max_iter: 30,
            max_evals: 200,
            central,
            lower: vec![-1.0, -1.0],
            upper: vec![0.2, 1.0],
            ..Default::default()
        };
        let r = levenberg_marquardt(&mut batch, &[0.0, 0.0], &o);
        for t in &r.trace {
            assert!(t.x[0] <= 0.2 && t.x[0] >= -1.0 && t.x[1] <= 1.0 && t.x[1] >= -1.0, "{:?}", t.x);
        }
        assert_eq!(r.x[0], 0.2, "central {central}: {r:?}");
        // the other parameter is fitted with x0 on its bound (the best x1 is then above -0.3)
        let start = gpu_dem::calibrate::optim::objective(&Some(model(&[0.0, 0.0])));
        assert!(r.objective < 0.5 * start, "{} vs {start}", r.objective);
        // a start outside the box is projected into it
        let r = levenberg_marquardt(&mut batch, &[0.5, 0.0], &o);
        assert!(r.trace[0].x[0] == 0.2, "{:?}", r.trace[0].x);
        let nm = nelder_mead(&mut batch, &[0.0, 0.0], 0.3, &OptOptions { max_iter: 60, ..o.clone() });
        for t in &nm.trace {
            assert!(t.x[0] <= 0.2 && t.x[0] >= -1.0, "{:?}", t.x);
        }
        assert!((nm.x[0] - 0.2).abs() < 0.02, "{:?}", nm.x);
    }
}

#[test]
fn bounds_and_friction_parameters_parse() {
    use gpu_dem::calibrate::cli::parse_bound;
    assert_eq!(Param::parse("particles.WC.friction").unwrap(), Param::ParticleFriction(Kind::WC));
    assert!(Param::parse("particles.WC.density_kg_m3").unwrap_err().contains("modulus_pa and friction"));
    let (p, lo, hi) = parse_bound("particles.WC.modulus_pa=1e11:1e12").unwrap();
    assert_eq!((p, lo, hi), (Param::ParticleModulus(Kind::WC), 1e11, 1e12));
    for (bad, msg) in [
        ("particles.WC.modulus_pa", "expected PARAM=LO:HI"),
        ("particles.WC.modulus_pa=1e11", "expected LO:HI"),
        ("particles.WC.modulus_pa=x:1e12", "lower bound `x` is not a number"),
        ("particles.WC.modulus_pa=2:1", "below the upper"),
        ("particles.XX.modulus_pa=1:2", "unknown particle kind"),
    ] {
        let e = parse_bound(bad).unwrap_err().to_string();
        assert!(e.contains(msg) && e.contains("--bound"), "{bad}: {e}");
    }
    // the default bounds: friction in [0.01, 1], moduli and strengths within the factor
    let wc = Param::ParticleFriction(Kind::WC);
    assert_eq!(wc.default_bounds(0.05, 10.0), (0.01, 1.0));
    assert_eq!(Param::ParticleModulus(Kind::WC).default_bounds(8e11, 10.0), (8e10, 8e12));
    let (lo, hi) = Param::ParticleModulus(Kind::WC).default_bounds(8e11, f64::INFINITY);
    assert!(lo == 0.0 && hi.is_infinite());
    // friction moves on a linear scale, moduli and strengths on a log scale
    assert!((wc.value_at(0.05, 0.15) - 0.2).abs() < 1e-15);
    assert!((wc.coordinate_of(0.05, 1.0) - 0.95).abs() < 1e-15);
    let e = Param::ParticleModulus(Kind::WC);
    assert!((e.value_at(8e11, (0.5f64).ln()) - 4e11).abs() < 1.0);
    assert!((e.coordinate_of(8e11, 8e10) - (0.1f64).ln()).abs() < 1e-12);
    assert_eq!(e.coordinate_of(8e11, 0.0), f64::NEG_INFINITY);
    // the table value moves, and R2 frees the WC friction where it has UCS data (and not without)
    let (m, _) = load_materials(Path::new("scenes/materials.ron")).unwrap();
    let mut ps = ParamSet::new(m);
    assert_eq!(ps.get(&wc), 0.05);
    ps.set(&wc, 0.4);
    assert_eq!((ps.get(&wc), ps.materials.particles["WC"].friction), (0.4, 0.4));
    let data = measured::load_measured(Path::new("data/chen2018-measured.csv")).unwrap();
    let rows: Vec<_> = data.rows.iter().collect();
    let steps = calibrate::paper_steps(&rows, 0.05);
    assert!(steps[1].free.contains(&wc), "{:?}", steps[1].free);
    let no_ucs: Vec<_> = data.rows.iter().filter(|r| r.property != Property::Ucs).collect();
    let steps = calibrate::paper_steps(&no_ucs, 0.05);
    assert!(!steps[1].free.contains(&wc));
    assert!(steps[1]
        .held
        .iter()
        .any(|h| h.parameter == "particles.WC.friction" && h.reason.contains("no UCS")));
}

fn small_sets() -> Vec<String> {
    gpu_dem::calibrate::eval::small_specimen_sets()
}

#[test]
fn reused_specimen_matches_a_fresh_run() {
    // same materials: a cached specimen with materials re-applied gives the same result as run_job
    let ls = load_scene("coX95wc5.ron", &small_sets(), None).unwrap();
    let sp = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 3).unwrap();
    let mut sys = sp.system.clone();
    apply_materials(&mut sys, &ls);
    assert_eq!(sys.bond_params, sp.system.bond_params);
    let a = job::run_on_specimen(&ls, Test::Compression, sys, sp.stats.clone(), &job::cpu_factory, true, 0.0).unwrap();
    let b = job::run_job(&ls, Test::Compression, Resolution::Coarse, 3, &job::cpu_factory, true).unwrap();
    assert_eq!(a.measured.strength_mpa(), b.measured.strength_mpa());
    // through the evaluator (cache, single-threaded solvers, parallel jobs)
    let ev = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![3], 2)).unwrap();
    let case = Case {
        name: "CoX95-WC5".into(),
        composition: ls.scene.composition,
        properties: vec![Property::Ucs, Property::E],
    };
    let r = ev.evaluate(&[ParamSet::new(ls.materials.clone())], std::slice::from_ref(&case));
    assert_eq!(r[0][0].properties[&Property::Ucs].mean, b.measured.strength_mpa());
    assert_eq!(r[0][0].properties[&Property::E].mean, b.measured.e_gpa());
    assert_eq!(ev.simulations(), 1);
    // one batch of items with their own cases: the same job three times (the same point twice, and
    // a point that differs only in the Ni modulus, which CoX95-WC5 does not use) runs once and every
    // item gets its values; an item with no cases gets none
    let ev2 = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![3], 2)).unwrap();
    let p0 = ParamSet::new(ls.materials.clone());
    let mut pn = p0.clone();
    pn.set(&Param::ParticleModulus(Kind::Ni), 1e10);
    let cs = std::slice::from_ref(&case);
    let r = ev2.evaluate_each(&[(&p0, cs), (&p0, &[]), (&pn, cs), (&p0, cs)]);
    assert_eq!(ev2.simulations(), 1);
    assert_eq!(r.iter().map(Vec::len).collect::<Vec<_>>(), [1, 0, 1, 1]);
    for k in [0, 2, 3] {
        assert_eq!(r[k][0].properties[&Property::Ucs].mean, b.measured.strength_mpa());
        assert_eq!(r[k][0].properties[&Property::E].mean, b.measured.e_gpa());
    }
    // a second evaluation of the same point is a cache hit; a changed WC modulus is not
    ev.evaluate(&[ParamSet::new(ls.materials.clone())], std::slice::from_ref(&case));
    assert_eq!(ev.simulations(), 1);
    let mut p = ParamSet::new(ls.materials.clone());
    p.set(&Param::ParticleModulus(Kind::Ni), 1e10); // no Ni in CoX95-WC5: still a hit
    ev.evaluate(&[p.clone()], std::slice::from_ref(&case));
    assert_eq!(ev.simulations(), 1);
    p.set(&Param::ParticleModulus(Kind::WC), 4e11);
    ev.evaluate(&[p], std::slice::from_ref(&case));
    assert_eq!(ev.simulations(), 2);
    // a load-train compliance changes no run, only the modulus read from it: a point that differs
    // in it alone is a cache hit with 1/E_app = 1/E + c, and equals a lab run with the compliance
    let c = 0.04;
    let mut pc = ParamSet::new(ls.materials.clone());
    pc.set(&Param::Scene("extensions.machine_compliance_per_gpa".into()), c);
    let r = ev.evaluate(&[pc], std::slice::from_ref(&case));
    assert_eq!(ev.simulations(), 2);
    assert_eq!(r[0][0].properties[&Property::Ucs].mean, b.measured.strength_mpa());
    let e_app = r[0][0].properties[&Property::E].mean;
    assert_eq!(e_app, 1.0 / (1.0 / b.measured.e_gpa() + c));
    let lc = load_scene(
        "coX95wc5.ron",
        &[small_sets(), vec![format!("extensions.machine_compliance_per_gpa={c}")]].concat(),
        None,
    )
    .unwrap();
    let bc = job::run_job(&lc, Test::Compression, Resolution::Coarse, 3, &job::cpu_factory, true).unwrap();
    assert_eq!(e_app, bc.measured.e_gpa());
    assert_eq!(bc.measured.strength_mpa(), b.measured.strength_mpa());
}

/// `--e-from bending`: e_gpa is the beam's formula modulus, read from the bending runs that the
/// TRS takes anyway, so a case of TRS and E runs no compression block; the default reads it from
/// the block. Each equals the plain lab test of the same specimen (the small beam and block, loaded
/// to failure: the evaluator refuses a beam unfailed at its cap).
#[test]
fn e_from_bending_reads_the_beams_modulus() {
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let beam = job::run_job(&ls, Test::Bending, Resolution::Coarse, 2, &job::cpu_factory, true).unwrap();
    let block = job::run_job(&ls, Test::Compression, Resolution::Coarse, 2, &job::cpu_factory, true).unwrap();
    assert!(beam.measured.e_gpa().is_finite() && block.measured.e_gpa().is_finite());
    assert_ne!(beam.measured.e_gpa(), block.measured.e_gpa());
    let case = Case {
        name: "CoX100".into(),
        composition: ls.scene.composition,
        properties: vec![Property::Trs, Property::E],
    };
    let p0 = ParamSet::new(ls.materials.clone());
    let mut st = EvalSettings::new(Resolution::Coarse, vec![2], 2);
    st.e_from_bending = true;
    assert_eq!(st.test_of(Property::E), Test::Bending);
    assert!(st.e_source().contains("bending"));
    let ev = Evaluator::new(ls.clone(), ls.materials.clone(), st).unwrap();
    let r = ev.evaluate(std::slice::from_ref(&p0), std::slice::from_ref(&case));
    assert_eq!(ev.simulations(), 1, "one beam, no block");
    assert_eq!(r[0][0].properties[&Property::E].mean, beam.measured.e_gpa());
    assert_eq!(r[0][0].properties[&Property::Trs].mean, beam.measured.strength_mpa());
    let ev = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![2], 2)).unwrap();
    let r = ev.evaluate(std::slice::from_ref(&p0), std::slice::from_ref(&case));
    assert_eq!(ev.simulations(), 2, "a beam and a block");
    assert_eq!(r[0][0].properties[&Property::E].mean, block.measured.e_gpa());
    // a calibration of E on beams loaded faster than the quasi-static speed says what it reads
    let mut fast = EvalSettings::new(Resolution::Coarse, vec![2], 2);
    fast.e_from_bending = true;
    let note = calibrate::e_speed_note(&fast, &ls.scene, [Property::Trs, Property::E]).unwrap();
    assert!(note.contains("loaded at 0.4 m/s") && note.contains("start-up transient"), "{note}");
    assert_eq!(calibrate::e_speed_note(&fast, &ls.scene, [Property::Trs, Property::Ucs]), None);
    let slow = load_scene("coX100.ron", &[], None).unwrap();
    assert_eq!(calibrate::e_speed_note(&fast, &slow.scene, [Property::E]), None);
    fast.e_from_bending = false;
    assert_eq!(calibrate::e_speed_note(&fast, &ls.scene, [Property::E]), None);
    // predict takes the source from a calibration report
    let v = predict_cox100_with_report(
        "e-from-bending",
        serde_json::json!({"resolution": "coarse", "seeds": [2], "e_from_bending": true, "threads": 2}),
        "e",
    );
    assert_eq!(v["settings"]["e_from_bending"], serde_json::json!(true));
    let mean = v["properties"][0]["mean"].as_f64().unwrap();
    let want = beam.measured.e_gpa();
    assert!((mean - want).abs() <= 1e-9 * want, "predicted E {mean}, the beam's {want}");
}

fn synthetic_set(rows: &[(Composition, Property, f64)], rel_std: f64) -> MeasuredSet {
    let mut text = HEADER.to_string();
    for (c, p, v) in rows {
        text += &format!(
            "{},{},{},{},{},{},{},10,synthetic\n",
            c.label(),
            c.cox_wt,
            c.wc_wt,
            c.ni_wt,
            p.key(),
            v,
            rel_std * v
        );
    }
    parse_measured(&text, "synthetic.csv").unwrap()
}

/// CoX100 with its three properties.
fn cox100_case() -> (Composition, Case) {
    let c100 = Composition {
        cox_wt: 100.0,
        wc_wt: 0.0,
        ni_wt: 0.0,
    };
    let case = Case {
        name: "CoX100".into(),
        composition: c100,
        properties: vec![Property::Trs, Property::Ucs, Property::E],
    };
    (c100, case)
}

/// Measured rows made by `ev` at `truth` (3% standard deviations).
fn synthetic_data(ev: &Evaluator, truth: &ParamSet, c: Composition, case: &Case) -> (Vec<(Composition, Property, f64)>, MeasuredSet) {
    let r = ev.evaluate(std::slice::from_ref(truth), std::slice::from_ref(case)).remove(0).remove(0);
    assert!(r.error.is_none(), "{:?}", r.error);
    let rows: Vec<_> = Property::ALL.iter().map(|p| (c, *p, r.properties[p].mean)).collect();
    let data = synthetic_set(&rows, 0.03);
    (rows, data)
}

#[test]
fn recovers_known_parameters_from_synthetic_data() {
    let t0 = std::time::Instant::now();
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let paper = ParamSet::new(ls.materials.clone());
    let cc = Param::ContactBondStrength(pair_index(Kind::Co, Kind::Co));
    let co = Param::ParticleModulus(Kind::Co);
    let pb = Param::ParallelBondStrength;
    // the truth: R1's three parameters moved from the paper's values
    let mut truth = paper.clone();
    truth.set(&cc, 1.4 * paper.get(&cc));
    truth.set(&pb, 1.25 * paper.get(&pb));
    truth.set(&co, 0.8 * paper.get(&co));
    let settings = EvalSettings::new(Resolution::Coarse, vec![1, 2], 2);
    let ev = Evaluator::new(ls.clone(), paper.materials.clone(), settings).unwrap();
    let (c100, case) = cox100_case();
    let (_, data) = synthetic_data(&ev, &truth, c100, &case);
    // calibrate from the paper's values (the truth perturbed by 1/1.4, 1/1.25, 1/0.8)
    let cfg = CalibrationConfig {
        baseline: false,
        opt: OptOptions {
            z_tol: 0.25,
            max_iter: 8,
            max_evals: 16,
            fd_step: 0.1,
            ..Default::default()
        },
        ..Default::default()
    };
    let cal = calibrate::calibrate(&ev, &paper, &data, &[], &cfg).unwrap();
    eprintln!("{}", report::calibration_markdown(&cal, Path::new("synthetic.ron")));
    let ratios: Vec<(String, f64)> = [&co, &cc, &pb].iter().map(|p| (p.name(), cal.result.get(p) / truth.get(p))).collect();
    eprintln!("recovered / truth: {ratios:?}");
    // every target within 2% (|z| <= 0.25 of a 3% sigma is asked for; the landscape of a small
    // brittle specimen has steps, so the optimiser may stop just outside)
    for t in &cal.targets {
        assert!(t.error_pct.abs() <= 2.0, "{} {}: {:.2}%", t.composition, t.property.key(), t.error_pct);
    }
    // the identified parameters are recovered (the start was 20-25% off): the Co modulus (E) and
    // the parallel-bond strength (TRS, UCS). The Co-Co contact-bond strength is not identified
    // by these data in this engine: the contact bond, five times weaker than the parallel bond
    // beside it, breaks early and hardly moves the peak loads (docs/CALIBRATION.md); it is only
    // required not to run away.
    for ((name, got), tol) in ratios.iter().zip([0.05, 2.0, 0.15]) {
        assert!((got - 1.0).abs() <= tol, "{name}: {got:.3} of the truth");
    }
    assert!(ratios[1].1 > 0.5 && ratios[1].1 < 2.0, "{ratios:?}");
    // R2-R4 had no data: their parameters follow the fitted ratios
    let ni = cal.result.get(&Param::ParticleModulus(Kind::Ni)) / paper.get(&Param::ParticleModulus(Kind::Ni));
    assert!((ni - cal.result.get(&co) / paper.get(&co)).abs() < 1e-9);
    assert!(cal.notes.iter().any(|n| n.contains("no calibration data for R2")));
    eprintln!("synthetic recovery: {} simulations, {:.1} s", cal.simulations, t0.elapsed().as_secs_f64());
}

#[test]
fn mixed_differences_in_a_calibration_step() {
    // R1 on synthetic CoX100 data (one seed of each test, the small specimens): with
    // `mixed_differences` the step's first Jacobian takes two points for each of its two
    // strengths and one for the Co modulus, and the report says which
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let paper = ParamSet::new(ls.materials.clone());
    let co = Param::ParticleModulus(Kind::Co);
    let mut truth = paper.clone();
    truth.set(&co, 0.8 * paper.get(&co));
    let settings = EvalSettings::new(Resolution::Coarse, vec![1], 1);
    let ev = Evaluator::new(ls.clone(), paper.materials.clone(), settings).unwrap();
    let (c100, case) = cox100_case();
    let (_, data) = synthetic_data(&ev, &truth, c100, &case);
    let cfg = CalibrationConfig {
        baseline: false,
        mixed_differences: true,
        opt: OptOptions {
            z_tol: 0.25,
            max_iter: 1,
            max_evals: 8,
            fd_step: 0.1,
            ..Default::default()
        },
        ..Default::default()
    };
    let cal = calibrate::calibrate(&ev, &paper, &data, &[], &cfg).unwrap();
    let r1 = &cal.steps[0];
    let kinds: Vec<(String, String)> = r1.free.iter().cloned().zip(r1.differences.iter().cloned()).collect();
    for (p, d) in &kinds {
        let want = if p == &co.name() { "forward" } else { "central" };
        assert_eq!(d, want, "{kinds:?}");
    }
    let first = r1.trace.iter().skip(1).take_while(|t| t.role == "jacobian").count();
    assert_eq!(first, 5, "{:?}", r1.trace.iter().map(|t| &t.role).collect::<Vec<_>>());
    let md = report::calibration_markdown(&cal, Path::new("mixed.ron"));
    assert!(
        md.contains("- Jacobian differences: ") && md.contains(&format!("{} forward", co.name())),
        "{md}"
    );
    // the step then moved towards the truth's modulus
    assert!(cal.result.get(&co) < paper.get(&co), "{}", cal.result.get(&co) / paper.get(&co));
}

/// A step whose start point does not evaluate (here every beam reaches a 20 um travel cap
/// unbroken, so TRS is no value) fits nothing: its parameters are reported as not fitted, with
/// the reason, not as `fitted (R1)`.
#[test]
fn a_step_whose_start_fails_is_not_reported_fitted() {
    let mut sets = small_sets();
    sets.extend(["bending.max_deflection_m=2e-5".to_string(), "bending.ramp_travel_m=1e-6".to_string()]);
    let ls = load_scene("coX100.ron", &sets, None).unwrap();
    let paper = ParamSet::new(ls.materials.clone());
    let ev = Evaluator::new(ls.clone(), paper.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![1], 2)).unwrap();
    let data = parse_measured(
        &format!("{HEADER}CoX100,100,0,0,trs_mpa,1120,38,10,x\nCoX100,100,0,0,ucs_mpa,1690,50,10,x\nCoX100,100,0,0,e_gpa,13.8,0.5,10,x\n"),
        "start.csv",
    )
    .unwrap();
    let cfg = CalibrationConfig {
        baseline: false,
        opt: OptOptions {
            max_iter: 1,
            max_evals: 4,
            ..Default::default()
        },
        ..Default::default()
    };
    let cal = calibrate::calibrate(&ev, &paper, &data, &[], &cfg).unwrap();
    let r1 = &cal.steps[0];
    assert!(!r1.fitted && r1.stop_reason.contains("start point failed"), "{}", r1.stop_reason);
    let co = Param::ParticleModulus(Kind::Co).name();
    let st = &cal.parameters.iter().find(|p| p.parameter == co).expect("the Co modulus row").status;
    assert!(st.starts_with("not fitted (R1)"), "{st}");
    assert!(cal.notes.iter().any(|n| n.starts_with("R1: not fitted")), "{:?}", cal.notes);
    assert_eq!(cal.result.get(&Param::ParticleModulus(Kind::Co)), paper.get(&Param::ParticleModulus(Kind::Co)));
}

#[test]
fn validate_and_predict_run_on_held_out_rows() {
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let ev = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![1], 2)).unwrap();
    let m = measured::load_measured(Path::new("data/chen2018-measured.csv")).unwrap();
    let refs = measured::load_simulated(Path::new("data/chen2018-simulated.csv")).unwrap();
    // exclude everything but the Table 8 rows
    let exclude: Vec<String> = m
        .compositions()
        .into_iter()
        .map(|(n, _)| n)
        .filter(|n| !calibrate::PAPER_HOLD_OUT.contains(&n.as_str()))
        .collect();
    let v = calibrate::validate(&ev, &ParamSet::new(ls.materials.clone()), &m, &exclude, &refs, 0.05);
    assert_eq!(v.rows.len(), 2);
    assert!(v
        .rows
        .iter()
        .all(|r| r.property == Property::Trs && r.simulated > 0.0 && r.within_1std.is_none()));
    assert_eq!(v.rows[0].reference_simulated, Some(1110.0));
    assert!((v.rows[0].reference_error_pct.unwrap() - 7.246).abs() < 0.01);
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("calibrate-validate");
    let files = report::write_validation(&v, &dir.join("validation")).unwrap();
    assert!(files.iter().all(|f| f.is_file()), "{files:?}");
    // `--out X.md` names the same files as `--out X`
    let files_md = report::write_validation(&v, &dir.join("validation.md")).unwrap();
    assert_eq!(files, files_md);
    // a name with a dot keeps it: X.validation.md -> X.validation.json / .md / .validation-strength.png
    let dotted = report::write_validation(&v, &dir.join("paper.validation.md")).unwrap();
    let names: Vec<String> = dotted.iter().map(|f| f.file_name().unwrap().to_string_lossy().to_string()).collect();
    for want in ["paper.validation.json", "paper.validation.md", "paper.validation.validation-strength.png"] {
        assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
    }
    let p = calibrate::predict(
        &ev,
        &ParamSet::new(ls.materials.clone()),
        &measured::parse_composition("cox=85,wc=10,ni=5").unwrap(),
        &[Property::Trs, Property::E],
    );
    assert!(p.error.is_none());
    assert_eq!(p.properties.len(), 2);
    assert!(report::prediction_text(&p).contains("CoX85-WC10-Ni5"));
}

/// A calibration's fitted scene values (from `--free` scene paths) are part of its model:
/// `predict` (and `validate`, the same settings code) applies them from the report, after the
/// report's protocol overrides, and an explicit `--set` of the same path wins.
#[test]
fn fitted_scene_values_of_a_report_are_applied() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fitted-sets");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy("scenes/materials.ron", dir.join("m.ron")).unwrap();
    let report = |fitted: &[&str]| {
        serde_json::json!({
            "settings": {"resolution": "coarse", "seeds": [1], "threads": 1},
            "scene": "coX100.ron",
            "scene_sets": calibrate::eval::small_specimen_sets(),
            "fitted_sets": fitted,
            "fit_compositions": ["CoX100"],
        })
        .to_string()
    };
    std::fs::write(dir.join("fitted.json"), report(&["extensions.additive_porosity_per_wt.wc=0.01"])).unwrap();
    std::fs::write(dir.join("plain.json"), report(&[])).unwrap();
    let e_of = |rep: &str, extra: &[String]| -> f64 {
        let out = dir.join(format!("{rep}-{}.json", extra.len()));
        let st = std::process::Command::new(crate::common::gpu_dem_exe())
            .arg("predict")
            .arg("--materials")
            .arg(dir.join("m.ron"))
            .arg("--report")
            .arg(dir.join(format!("{rep}.json")))
            .args(["--composition", "cox=90,wc=10", "--properties", "e", "--quiet", "--out"])
            .arg(&out)
            .args(extra)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
        let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        v["properties"][0]["mean"].as_f64().unwrap()
    };
    let plain = e_of("plain", &[]);
    let fitted = e_of("fitted", &[]);
    // 10% extra porosity at 10 wt% WC: the modulus falls
    assert!(fitted < 0.97 * plain, "E {fitted} with the fitted porosity, {plain} without");
    // an explicit --set of the same path wins over the fitted value; flags replace the report's
    // protocol overrides, so the specimen sizes are given again
    let mut flags: Vec<String> = Vec::new();
    for s in calibrate::eval::small_specimen_sets() {
        flags.push("--set".into());
        flags.push(s);
    }
    flags.push("--set".into());
    flags.push("extensions.additive_porosity_per_wt.wc=0".into());
    assert_eq!(e_of("fitted", &flags), plain);
}

/// `gpu-dem predict` of the CoX100 UCS with the paper's materials and a calibration report holding
/// `settings` (small specimens), in the folder `name`; its JSON output.
fn predict_cox100_ucs_with_report(name: &str, settings: serde_json::Value) -> serde_json::Value {
    predict_cox100_with_report(name, settings, "ucs")
}

fn predict_cox100_with_report(name: &str, settings: serde_json::Value, properties: &str) -> serde_json::Value {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy("scenes/materials.ron", dir.join("m.ron")).unwrap();
    let rep = serde_json::json!({
        "settings": settings,
        "scene": "coX100.ron",
        "scene_sets": calibrate::eval::small_specimen_sets(),
        "fit_compositions": ["CoX100"],
    });
    std::fs::write(dir.join("m.report.json"), rep.to_string()).unwrap();
    let out = dir.join("p.json");
    let st = std::process::Command::new(crate::common::gpu_dem_exe())
        .arg("predict")
        .arg("--materials")
        .arg(dir.join("m.ron"))
        .args(["--composition", "cox=100", "--properties", properties, "--quiet", "--out"])
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    v
}

/// Compression specimens can have their own seeds (`--compression-seeds`): the blocks of a
/// property come from those seeds, the beams from `seeds`, each seed the same specimen as in any
/// other evaluator (common random numbers), and a report's compression seeds reach predict.
#[test]
fn compression_seeds_are_their_own() {
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let mut settings = EvalSettings::new(Resolution::Coarse, vec![1, 2], 2);
    settings.compression_seeds = vec![1, 2, 3, 4];
    assert_eq!(settings.seeds_of(Test::Bending), &[1, 2]);
    assert_eq!(settings.seeds_of_property(Property::Ucs), &[1, 2, 3, 4]);
    let ev = Evaluator::new(ls.clone(), ls.materials.clone(), settings).unwrap();
    let case = |properties: Vec<Property>| Case {
        name: "CoX100".into(),
        composition: ls.scene.composition,
        properties,
    };
    let point = [ParamSet::new(ls.materials.clone())];
    let r = ev.evaluate(&point, &[case(vec![Property::Trs, Property::Ucs, Property::E])]);
    let props = &r[0][0].properties;
    assert_eq!(props[&Property::Trs].values.len(), 2);
    assert_eq!(props[&Property::Ucs].values.len(), 4);
    assert_eq!(props[&Property::E].values.len(), 4);
    assert_eq!(ev.simulations(), 6);
    // the same blocks as an evaluator with four seeds for both tests
    let ev4 = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![1, 2, 3, 4], 2)).unwrap();
    let r4 = ev4.evaluate(&point, &[case(vec![Property::Ucs])]);
    assert_eq!(r4[0][0].properties[&Property::Ucs].values, props[&Property::Ucs].values);
    // predict takes them from a calibration report
    let v = predict_cox100_ucs_with_report(
        "compression-seeds",
        serde_json::json!({"resolution": "coarse", "seeds": [1, 2], "compression_seeds": [1, 2, 3, 4], "threads": 2}),
    );
    assert_eq!(v["settings"]["compression_seeds"], serde_json::json!([1, 2, 3, 4]));
    let mean = v["properties"][0]["mean"].as_f64().unwrap();
    let want = props[&Property::Ucs].mean;
    assert!((mean - want).abs() <= 1e-9 * want, "predicted UCS {mean}, evaluator {want}");
}

/// `--seed-scheme per-composition`: each composition's specimens come from seeds of its own
/// (`composition_seed`, a hash of the seed and the wt%), the same specimen as a shared-seed
/// evaluator's on the mapped seed, different for two compositions; a report's setting reaches
/// predict.
#[test]
fn seeds_per_composition_give_each_composition_its_specimens() {
    use gpu_dem::calibrate::eval::composition_seed;
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let co = Composition {
        cox_wt: 100.0,
        wc_wt: 0.0,
        ni_wt: 0.0,
    };
    let wc = Composition {
        cox_wt: 90.0,
        wc_wt: 10.0,
        ni_wt: 0.0,
    };
    let co_noisy = Composition {
        cox_wt: 100.0 - 1e-10,
        wc_wt: 1e-10,
        ni_wt: 0.0,
    };
    assert_eq!(composition_seed(1, &co), composition_seed(1, &co_noisy));
    let mapped = [1, 2].map(|s| composition_seed(s, &co));
    assert_ne!(mapped[0], mapped[1]);
    assert_ne!(composition_seed(1, &co), composition_seed(1, &wc));
    assert!(!mapped.contains(&1) && !mapped.contains(&2));
    let mut settings = EvalSettings::new(Resolution::Coarse, vec![1, 2], 2);
    settings.per_composition_seeds = true;
    assert!(settings.seeds_text().ends_with("per composition"), "{}", settings.seeds_text());
    assert_eq!(settings.specimen_seeds(Test::Compression, &co), mapped.to_vec());
    let case = |composition: Composition| Case {
        name: "c".into(),
        composition,
        properties: vec![Property::Ucs],
    };
    let point = [ParamSet::new(ls.materials.clone())];
    let ev = Evaluator::new(ls.clone(), ls.materials.clone(), settings).unwrap();
    let own_stats = ev.evaluate(&point, &[case(co)])[0][0].properties[&Property::Ucs].clone();
    let own = own_stats.values.clone();
    // the same blocks as a shared-seed evaluator on the mapped seeds; others than on seeds 1, 2
    let on_mapped = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, mapped.to_vec(), 2)).unwrap();
    assert_eq!(on_mapped.evaluate(&point, &[case(co)])[0][0].properties[&Property::Ucs].values, own);
    let shared = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![1, 2], 2)).unwrap();
    let v12 = shared.evaluate(&point, &[case(co)])[0][0].properties[&Property::Ucs].values.clone();
    assert!(v12.iter().zip(&own).all(|(a, b)| a != b), "seeds 1, 2 {v12:?}, per composition {own:?}");
    // predict takes the setting from a calibration report
    let v = predict_cox100_ucs_with_report(
        "seeds-per-composition",
        serde_json::json!({"resolution": "coarse", "seeds": [1, 2], "per_composition_seeds": true, "threads": 2}),
    );
    assert_eq!(v["settings"]["per_composition_seeds"], serde_json::json!(true));
    let mean = v["properties"][0]["mean"].as_f64().unwrap();
    let want = own_stats.mean;
    assert!((mean - want).abs() <= 1e-9 * want, "predicted UCS {mean}, evaluator {want}");
}

/// The calibration notes the targets whose seed standard error exceeds half their sigma (the
/// paper's CoX97-WC3 UCS at two coarse seeds: seed sd 252 MPa, SE 178, sigma 82).
#[test]
fn seed_noise_is_noted() {
    let row = |p: Property, mean: f64, sigma: f64, seeds: Vec<f64>| {
        let t = calibrate::Target {
            composition_name: "CoX97-WC3".into(),
            composition: measured::parse_composition("cox=97,wc=3").unwrap(),
            property: p,
            mean,
            std: Some(sigma),
            sigma,
        };
        calibrate::compare(&t, Some(&calibrate::eval::PropStats::from_values(seeds)), None, None, "R2")
    };
    let ucs = row(Property::Ucs, 1713.0, 82.0, vec![1533.0, 1889.0]);
    let trs = row(Property::Trs, 1054.0, 85.0, vec![1070.0, 1110.0]);
    let one = row(Property::E, 13.9, 0.9, vec![13.0]);
    let n = calibrate::seed_noise_note(&[ucs.clone(), trs.clone(), one]).expect("a note");
    assert!(n.contains("CoX97-WC3 ucs_mpa") && !n.contains("trs_mpa") && !n.contains("e_gpa"), "{n}");
    assert!(calibrate::seed_noise_note(&[trs]).is_none());
}

/// The multi-fidelity tests' problem: CoX100 data made by the quick model (small specimens, two
/// seeds) at Co modulus x0.8 and parallel-bond strength x1.25, quick and coarse evaluators, and
/// the fits' settings.
struct FidelityCase {
    paper: ParamSet,
    truth: ParamSet,
    fine: Evaluator,
    cheap: Evaluator,
    case: Case,
    rows: Vec<(Composition, Property, f64)>,
    data: MeasuredSet,
    cfg: CalibrationConfig,
}

fn fidelity_case() -> FidelityCase {
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let paper = ParamSet::new(ls.materials.clone());
    let mut truth = paper.clone();
    let (co, pb) = (Param::ParticleModulus(Kind::Co), Param::ParallelBondStrength);
    truth.set(&pb, 1.25 * paper.get(&pb));
    truth.set(&co, 0.8 * paper.get(&co));
    let fine = Evaluator::new(ls.clone(), paper.materials.clone(), EvalSettings::new(Resolution::Quick, vec![1, 2], 2)).unwrap();
    let cheap = Evaluator::new(ls.clone(), paper.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![1, 2], 2)).unwrap();
    let (c100, case) = cox100_case();
    let (rows, data) = synthetic_data(&fine, &truth, c100, &case);
    let cfg = CalibrationConfig {
        baseline: false,
        opt: OptOptions {
            z_tol: 0.5,
            max_iter: 4,
            max_evals: 12,
            fd_step: 0.1,
            ..Default::default()
        },
        ..Default::default()
    };
    FidelityCase {
        paper,
        truth,
        fine,
        cheap,
        case,
        rows,
        data,
        cfg,
    }
}

/// Multi-fidelity (`--via`): synthetic data made at the quick resolution, the optimiser on coarse
/// specimens of the same seeds, each fit checked at quick. The reported values are the quick
/// ones at the result, the round-0 ratios are quick / coarse at the first fit's point, and the
/// corrected fit meets data (within the paper's 10%) that the coarse fit alone misses by 15% or more.
#[test]
fn multi_fidelity_fits_the_fine_model_through_the_cheap_one() {
    let t0 = std::time::Instant::now();
    let fc = fidelity_case();
    let co = Param::ParticleModulus(Kind::Co);
    let sims_truth = fc.fine.simulations();
    let cal = calibrate::fidelity::calibrate_via(&fc.fine, &fc.cheap, &fc.paper, &fc.data, &[], &fc.cfg, 2).unwrap();
    eprintln!("{}", report::calibration_markdown(&cal, Path::new("synthetic.ron")));
    let fl = cal.fidelity.as_ref().expect("a multi-fidelity log");
    assert_eq!(cal.settings.resolution, Resolution::Quick);
    assert_eq!((fl.fine_resolution.as_str(), fl.cheap_resolution.as_str()), ("quick", "coarse"));
    // the reported values are the quick model's at the result (a cache hit, bit for bit)
    let again = fc
        .fine
        .evaluate(std::slice::from_ref(&cal.result), std::slice::from_ref(&fc.case))
        .remove(0)
        .remove(0);
    for t in &cal.targets {
        assert_eq!(t.simulated, again.properties[&t.property].mean, "{}", t.property.key());
    }
    // round 0's ratios are quick / coarse at the first coarse fit's point
    let r0 = &fl.rounds[0];
    assert_eq!(r0.factors.len(), 3);
    for x in &r0.factors {
        assert_eq!(x.factor, x.fine / x.cheap);
    }
    // quick evaluations: the truth, then one per round
    assert_eq!(fl.fine_simulations - sims_truth, 4 * fl.rounds.len(), "two beams and two blocks per check");
    assert_eq!(cal.simulations, fc.fine.simulations() + fc.cheap.simulations());
    // by default every corrected fit takes finite differences at its start
    assert!(!fl.carried_jacobians);
    let corrected: Vec<_> = cal.steps.iter().filter(|s| s.fitted && s.name.contains("correction")).collect();
    assert_eq!(corrected.len(), fl.rounds.len() - 1, "one corrected R1 per round after the first");
    for s in &corrected {
        assert!(!s.stop_reason.contains("carried over"), "{}: {}", s.name, s.stop_reason);
        assert_eq!(s.trace.get(1).map(|t| t.role.as_str()), Some("jacobian"), "{}", s.name);
    }
    // the resolution bias is real: the coarse fit alone misses the quick data, the correction meets it
    let worst0 = r0
        .factors
        .iter()
        .map(|x| (x.fine / fc.rows.iter().find(|r| r.1 == x.property).unwrap().2 - 1.0).abs())
        .fold(0.0, f64::max);
    eprintln!(
        "coarse fit alone: worst quick error {:.1}%; rounds {:?}",
        100.0 * worst0,
        fl.rounds.iter().map(|r| r.fine_objective).collect::<Vec<_>>()
    );
    // (measured: the coarse fit alone 31% off in E, quick objective 122; after two corrections
    // every quick value within 9%, objective 8.9: the quick / coarse TRS ratio of these small
    // beams moves with the parameters, 1.007, 0.916, 0.857 at the three points)
    assert!(worst0 > 0.15, "the coarse fit alone was already within 15%: {worst0}");
    assert!(fl.chosen_round >= 1);
    assert!(fl.rounds[fl.chosen_round].fine_objective < fl.rounds[0].fine_objective / 5.0);
    for t in &cal.targets {
        assert!(t.error_pct.abs() <= 10.0, "{} {}: {:.2}%", t.composition, t.property.key(), t.error_pct);
    }
    let e = cal.result.get(&co) / fc.truth.get(&co);
    assert!((e - 1.0).abs() <= 0.1, "Co modulus {e:.3} of the truth");
    eprintln!("multi-fidelity: {} simulations, {:.1} s", cal.simulations, t0.elapsed().as_secs_f64());
    carried_jacobian_correction_meets_the_data(&fc);
    start_checked_correction_meets_the_data(&fc);
}

/// `carry_jacobians`: the corrected fit starts from the first fit's last Jacobian, its rows
/// rescaled by the quick / coarse ratios, and spends no simulations on differences at its start;
/// the correction still meets the quick data (one round, the data and start of the test above,
/// on its evaluators: the truth, the first fit and its quick check are cache hits).
fn carried_jacobian_correction_meets_the_data(fc: &FidelityCase) {
    let cfg = CalibrationConfig {
        carry_jacobians: true,
        ..fc.cfg.clone()
    };
    let cal = calibrate::fidelity::calibrate_via(&fc.fine, &fc.cheap, &fc.paper, &fc.data, &[], &cfg, 1).unwrap();
    let fl = cal.fidelity.as_ref().expect("a multi-fidelity log");
    let first = cal.steps.iter().find(|s| s.fitted).expect("a first fit");
    let corrected = cal.steps.iter().find(|s| s.fitted && s.name.contains("correction")).expect("a corrected fit");
    assert_eq!(first.trace.get(1).map(|t| t.role.as_str()), Some("jacobian"), "{:?}", first.trace);
    assert!(corrected.stop_reason.contains("carried over"), "{}", corrected.stop_reason);
    assert_eq!(corrected.trace.get(1).map(|t| t.role.as_str()), Some("step"), "{:?}", corrected.trace);
    assert!(cal.notes[0].contains("previous fit's Jacobians"), "{}", cal.notes[0]);
    assert!(fl.carried_jacobians);
    let md = report::calibration_markdown(&cal, Path::new("synthetic.ron"));
    assert!(md.contains("--via-jacobian carry"), "{md}");
    eprintln!(
        "carry: rounds {:?}, points {} then {}",
        fl.rounds.iter().map(|r| r.fine_objective).collect::<Vec<_>>(),
        first.evaluations,
        corrected.evaluations
    );
    assert!(fl.rounds[1].fine_objective < fl.rounds[0].fine_objective / 5.0, "{:?}", fl.rounds);
}

/// `via_check_start` (`--via-start check`): round 0 is the start table itself, checked at both
/// resolutions with no coarse fit; the first coarse fit is already the corrected one and meets
/// the quick data (the data and evaluators of the test above).
fn start_checked_correction_meets_the_data(fc: &FidelityCase) {
    // with a scene value free (one that CoX100 does not feel): the report gives its start
    let porosity = Param::parse("extensions.additive_porosity_per_wt.wc").unwrap();
    let cfg = CalibrationConfig {
        via_check_start: true,
        extra_free: vec![(porosity.clone(), Some("R1".into()))],
        ..fc.cfg.clone()
    };
    let e = calibrate::fidelity::calibrate_via(&fc.fine, &fc.cheap, &fc.paper, &fc.data, &[], &cfg, 0).unwrap_err();
    assert!(e.to_string().contains("--via-start check: needs --via-rounds 1"), "{e}");
    let cal = calibrate::fidelity::calibrate_via(&fc.fine, &fc.cheap, &fc.paper, &fc.data, &[], &cfg, 1).unwrap();
    let fl = cal.fidelity.as_ref().expect("a multi-fidelity log");
    assert!(fl.start_checked);
    assert_eq!(fl.rounds.len(), 2);
    // round 0 is the start table: its quick objective is the quick model's at the paper's values
    let quick0 = fc
        .fine
        .evaluate(std::slice::from_ref(&fc.paper), &calibrate::cases_for(&cal_targets(&fc.data)))
        .remove(0);
    let z0: Vec<f64> = cal_targets(&fc.data)
        .iter()
        .map(|t| (calibrate::lookup(&quick0, &t.composition, t.property).unwrap().mean - t.mean) / t.sigma)
        .collect();
    let obj0: f64 = z0.iter().map(|z| z * z).sum();
    assert!(
        (fl.rounds[0].fine_objective - obj0).abs() <= 1e-12 * obj0,
        "{} against {obj0}",
        fl.rounds[0].fine_objective
    );
    // every fitted step is a corrected one, and there is one per step with data
    let fitted: Vec<_> = cal.steps.iter().filter(|s| s.fitted).collect();
    assert_eq!(fitted.len(), 1, "{:?}", cal.steps.iter().map(|s| &s.name).collect::<Vec<_>>());
    assert!(fitted[0].name.contains("correction 1"), "{}", fitted[0].name);
    assert!(cal.notes[0].contains("round 0 checked the start table"), "{}", cal.notes[0]);
    let md = report::calibration_markdown(&cal, Path::new("synthetic.ron"));
    assert!(md.contains("--via-start check"), "{md}");
    let row = cal.parameters.iter().find(|c| c.parameter == porosity.name()).expect("the scene value's row");
    assert_eq!((row.before, row.after), (0.0, 0.0), "{row:?}");
    // a free value that starts at 0 cannot move on the log scale, and the notes say so
    let zero = format!("--free {} starts at 0", porosity.name());
    assert!(cal.notes.iter().any(|n| n.starts_with(&zero)), "{:?}", cal.notes);
    eprintln!(
        "start checked: rounds {:?}, {} simulations",
        fl.rounds.iter().map(|r| r.fine_objective).collect::<Vec<_>>(),
        cal.simulations
    );
    // measured: 124.4 at the start table, 26.9 after the one corrected fit. That is weaker than
    // the default's correction (122.0 to 10.3 above): the ratios here were measured at the
    // paper's values, 20-25% from the truth, and the quick / coarse ratio of these small
    // specimens moves with the parameters (UCS 1.13 at the start, 1.26 at the fitted point)
    assert_eq!(fl.chosen_round, 1);
    assert!(fl.rounds[1].fine_objective < fl.rounds[0].fine_objective / 3.0, "{:?}", fl.rounds);
}

fn cal_targets(m: &MeasuredSet) -> Vec<calibrate::Target> {
    let cfg = CalibrationConfig::default();
    calibrate::plan(&calibrate::kept_rows(m, &cfg.hold_out), &cfg)
        .unwrap()
        .into_iter()
        .flat_map(|s| s.targets)
        .collect()
}

/// A one-thread CPU solver that notes its strength use (as the evaluator's jobs run).
fn tracking_factory(sys: gpu_dem::state::System) -> Result<Box<dyn gpu_dem::solver::Solver>, gpu_dem::solver::SolverError> {
    let mut s = gpu_dem::solver::cpu::CpuSolver::with_threads(sys, Some(1));
    s.track_strength_use();
    Ok(Box::new(s))
}

/// The material field of strength test `t` (`PairMaterial::STRENGTH_FIELDS` order) of a pair.
fn strength_field(p: &mut gpu_dem::material::PairMaterial, t: usize) -> &mut f64 {
    match t {
        0 => &mut p.contact_bond_normal_strength_pa,
        1 => &mut p.contact_bond_shear_strength_pa,
        2 => &mut p.parallel_bond_normal_strength_pa,
        _ => &mut p.parallel_bond_shear_strength_pa,
    }
}

#[test]
fn strength_use_is_the_peak_load_over_strength_and_a_run_below_it_repeats_bit_for_bit() {
    use gpu_dem::material::PAIR_NAMES;
    use gpu_dem::state::BondStrengths;
    let ls = load_scene("coX95wc5.ron", &small_sets(), None).unwrap();
    let sp = specimen::build(&ls, SpecimenShape::Compression, Resolution::Coarse, 3).unwrap();
    let run = |ls: &gpu_dem::scene::LoadedScene, factory: &job::SolverFactory| {
        let mut sys = sp.system.clone();
        apply_materials(&mut sys, ls);
        job::run_on_specimen(ls, Test::Compression, sys, sp.stats.clone(), factory, true, 0.0).unwrap()
    };
    let a = run(&ls, &tracking_factory);
    let used = a.strength_use.expect("a one-thread solver that tracks gives its strength use");
    // noting changes nothing: the untracked solver (two threads) gives the same run bit for bit
    let plain = run(&ls, &job::cpu_factory);
    assert!(plain.strength_use.is_none());
    assert_eq!(plain.run.curve, a.run.curve);
    assert_eq!(plain.run.events, a.run.events);
    // a use is infinite exactly where the run broke a bond by that test
    let test_of_event = gpu_dem::state::StrengthUse::test_of;
    let mut broke = [[false; 4]; 6];
    for e in &a.run.events {
        broke[PAIR_NAMES.iter().position(|n| *n == e.pair).unwrap()][test_of_event(e.part, e.mode)] = true;
    }
    assert!(broke.iter().flatten().any(|b| *b), "the block fails");
    // the pair type with the most bonds (the matrix) is not noted: its unbroken tests keep the
    // bound 1 that an unbroken test gives
    let mut count = [0usize; 6];
    for b in &sp.system.bonds {
        count[b.pair as usize] += 1;
    }
    let skip = (0..6).max_by_key(|&p| (count[p], std::cmp::Reverse(p))).unwrap();
    assert_eq!(PAIR_NAMES[skip], "Co-Co");
    for (p, row) in used.0.iter().enumerate() {
        for (t, &x) in row.iter().enumerate() {
            assert_eq!(x.is_infinite(), broke[p][t], "{} test {t}: use {x}", PAIR_NAMES[p]);
            assert!(x >= 0.0);
            if p == skip && !broke[p][t] {
                assert_eq!(x, 1.0);
            }
            if count[p] == 0 {
                assert_eq!(x, 0.0, "no {} bonds", PAIR_NAMES[p]);
            }
        }
    }
    // the noted, unbroken test that came closest to its strength (a WC pair in this block)
    let (p, t) = (0..6)
        .filter(|&p| p != skip)
        .flat_map(|p| (0..4).map(move |t| (p, t)))
        .filter(|&(p, t)| used.0[p][t].is_finite())
        .max_by(|x, y| used.0[x.0][x.1].total_cmp(&used.0[y.0][y.1]))
        .unwrap();
    let u = used.0[p][t];
    eprintln!("strength use: {:?}; closest noted and unbroken: {} test {t} at {u}", used.0, PAIR_NAMES[p]);
    assert!(u > 0.5 && u < 1.0, "{} test {t}: use {u}", PAIR_NAMES[p]);
    let name = PAIR_NAMES[p];
    let with_strength = |f: f64| {
        let mut l = ls.clone();
        let pm = l.materials.pairs.get_mut(name).unwrap();
        let s = strength_field(pm, t);
        *s *= f;
        l.table = l.materials.table().unwrap();
        l
    };
    let strengths_of = |l: &gpu_dem::scene::LoadedScene| {
        let mut st = BondStrengths {
            pa: [[0.0; 4]; 6],
            factor: [1.0; 6],
        };
        for (k, n) in PAIR_NAMES.iter().enumerate() {
            if let Some(pm) = l.materials.pairs.get(*n) {
                st.pa[k] = pm.strengths_pa();
            }
        }
        st
    };
    // just above the peak use: the rule admits it and the run is the same bit for bit
    let above = with_strength(u * 1.001);
    assert!(used.admits(&strengths_of(&ls), &strengths_of(&above)));
    let b = run(&above, &tracking_factory);
    assert_eq!(b.run.curve, a.run.curve);
    assert_eq!(b.run.events, a.run.events);
    // just below it: not admitted, and that test now breaks a bond of that pair
    let below = with_strength(u * 0.999);
    assert!(!used.admits(&strengths_of(&ls), &strengths_of(&below)));
    let c = run(&below, &tracking_factory);
    assert!(
        c.run.events.iter().any(|e| e.pair == name && test_of_event(e.part, e.mode) == t),
        "a {name} bond breaks by test {t} at {u} x 0.999 of its strength"
    );
    assert_ne!(c.run.curve, a.run.curve);
    // an unbroken test of the matrix: a stronger bond is admitted and repeats the run, a weaker
    // one is not admitted
    if let Some(tm) = (0..4).find(|&tm| !broke[skip][tm]) {
        let mut l = ls.clone();
        *strength_field(l.materials.pairs.get_mut("Co-Co").unwrap(), tm) *= 1.001;
        l.table = l.materials.table().unwrap();
        assert!(used.admits(&strengths_of(&ls), &strengths_of(&l)));
        let d = run(&l, &tracking_factory);
        assert_eq!(d.run.curve, a.run.curve);
        let mut l = ls.clone();
        *strength_field(l.materials.pairs.get_mut("Co-Co").unwrap(), tm) *= 0.999;
        l.table = l.materials.table().unwrap();
        assert!(!used.admits(&strengths_of(&ls), &strengths_of(&l)));
    }
}

#[test]
fn evaluator_reuses_a_run_for_strengths_it_never_came_near() {
    use gpu_dem::calibrate::params::Param;
    let ls = load_scene("coX95wc5.ron", &small_sets(), None).unwrap();
    let case = Case {
        name: "CoX95-WC5".into(),
        composition: ls.scene.composition,
        properties: vec![Property::Ucs, Property::E],
    };
    let cs = std::slice::from_ref(&case);
    let settings = EvalSettings::new(Resolution::Coarse, vec![3], 2);
    // the WC-WC parallel bonds of this block stay far below their normal strength (the test
    // above prints the uses); with noting on, 1.2 x and 0.9 x it reuse the first run, and equal
    // fresh simulations
    let mut ev = Evaluator::new(ls.clone(), ls.materials.clone(), settings.clone()).unwrap();
    ev.set_strength_noting(StrengthNoting::Always);
    let p0 = ParamSet::new(ls.materials.clone());
    let r0 = ev.evaluate(std::slice::from_ref(&p0), cs);
    assert_eq!((ev.simulations(), ev.reused_runs()), (1, 0));
    let ww = Param::PairParallelBondNormalStrength(pair_index(Kind::WC, Kind::WC));
    let mut up = p0.clone();
    up.set(&ww, 1.2 * p0.get(&ww));
    let mut down = p0.clone();
    down.set(&ww, 0.9 * p0.get(&ww));
    let mut points = vec![up, down];
    for point in &points {
        let r = ev.evaluate(std::slice::from_ref(point), cs);
        let fresh = Evaluator::new(ls.clone(), ls.materials.clone(), settings.clone()).unwrap();
        let rf = fresh.evaluate(std::slice::from_ref(point), cs);
        assert_eq!(fresh.simulations(), 1);
        assert_eq!(r[0][0].properties, rf[0][0].properties);
        assert_eq!(r[0][0].properties, r0[0][0].properties);
    }
    assert_eq!((ev.simulations(), ev.reused_runs()), (1, 2));
    // without noting the record comes from the break events: the stronger bond is answered by
    // the first run, the weaker one is simulated (and, here, gives the same)
    let mut evb = Evaluator::new(ls.clone(), ls.materials.clone(), settings.clone()).unwrap();
    evb.set_strength_noting(StrengthNoting::Off);
    evb.evaluate(std::slice::from_ref(&p0), cs);
    let r = evb.evaluate(&points[..1], cs);
    assert_eq!((evb.simulations(), evb.reused_runs()), (1, 1));
    assert_eq!(r[0][0].properties, r0[0][0].properties);
    let r = evb.evaluate(&points[1..2], cs);
    assert_eq!((evb.simulations(), evb.reused_runs()), (2, 1));
    assert_eq!(r[0][0].properties, r0[0][0].properties);
    // a strength the run broke bonds at is simulated again, and gives other values
    let cc = pair_index(Kind::Co, Kind::Co);
    let mut weak = p0.clone();
    weak.set(&Param::ContactBondStrength(cc), 0.9 * p0.get(&Param::ContactBondStrength(cc)));
    points.push(weak);
    let r = ev.evaluate(&points[2..], cs);
    assert_eq!((ev.simulations(), ev.reused_runs()), (2, 2));
    assert_ne!(r[0][0].properties[&Property::Ucs].mean, r0[0][0].properties[&Property::Ucs].mean);
    // within one batch a job does not reuse another job of the same batch: what runs does not
    // depend on which finishes first
    let ev2 = Evaluator::new(ls.clone(), ls.materials.clone(), settings.clone()).unwrap();
    ev2.evaluate(&[p0.clone(), points[0].clone()], cs);
    assert_eq!((ev2.simulations(), ev2.reused_runs()), (2, 0));
    // by default the runs of a one-point batch note (a fit's start point, around which its
    // differences vary one parameter), those of larger batches do not: after p0 alone both
    // sides are answered, after p0 in a batch of two only the stronger side
    let evc = Evaluator::new(ls.clone(), ls.materials.clone(), settings.clone()).unwrap();
    evc.evaluate(std::slice::from_ref(&p0), cs);
    let r = evc.evaluate(&points[..2], cs);
    assert_eq!((evc.simulations(), evc.reused_runs()), (1, 2));
    assert!(r.iter().all(|row| row[0].properties == r0[0][0].properties));
    let evd = Evaluator::new(ls.clone(), ls.materials.clone(), settings).unwrap();
    evd.evaluate(&[p0, points[2].clone()], cs);
    evd.evaluate(&points[..2], cs);
    assert_eq!((evd.simulations(), evd.reused_runs()), (3, 1));
}

/// A calibration packs each specimen once with its start table and gives it each point's
/// materials after; a table it fitted records the start's packing particle (`genesis`), and an
/// evaluator that packs with that table (as `predict`, `validate` and the lab commands do)
/// builds the same specimens again and reads the fitted point's values bit for bit. Without the
/// record the fitted table packs with its own (softer) Co and reads other values. The record is
/// left out where the fitted Co is the start's, survives the materials file, and a bad entry is
/// refused by its field.
#[test]
fn a_fitted_table_packs_the_specimens_it_was_fitted_on() {
    let ls = load_scene("coX90wc10.ron", &small_sets(), None).unwrap();
    let start = ls.materials.clone();
    let mut fitted = ParamSet::new(start.clone());
    fitted.set(&Param::ParticleModulus(Kind::Co), 0.8 * start.particles["Co"].modulus_pa);
    fitted.set(&Param::ParticleModulus(Kind::WC), 0.7 * start.particles["WC"].modulus_pa);
    let case = Case {
        name: "CoX90-WC10".into(),
        composition: ls.scene.composition,
        properties: vec![Property::Trs, Property::Ucs, Property::E],
    };
    let settings = || EvalSettings::new(Resolution::Coarse, vec![1, 2], 2);
    let values = |reference: &gpu_dem::material::Materials, point: &ParamSet| {
        let ev = Evaluator::new(ls.clone(), reference.clone(), settings()).unwrap();
        let r = ev.evaluate(std::slice::from_ref(point), std::slice::from_ref(&case));
        assert!(r[0][0].error.is_none(), "{:?}", r[0][0].error);
        r[0][0].properties.iter().map(|(p, s)| (*p, s.values.clone())).collect::<Vec<_>>()
    };
    // the calibration's view of the fitted point: specimens of the start table
    let in_calibration = values(&start, &fitted);
    // the fitted table alone packs with its own Co: other specimens, other values
    assert_ne!(values(&fitted.materials, &fitted), in_calibration);
    // with the record, the same specimens and values
    let mut recorded = fitted.clone();
    let note = calibrate::record_genesis(&mut recorded.materials, &start).expect("a note");
    assert!(note.starts_with(calibrate::GENESIS_NOTE), "{note}");
    let g = recorded.materials.genesis.clone().expect("recorded");
    assert_eq!(g.particle, start.particles["Co"]);
    assert_eq!(g.contact_stiffness_ratio, start.contact_stiffness_ratio);
    assert_eq!(values(&recorded.materials, &recorded), in_calibration);
    // recording again (a fit started from a fitted table) keeps the first start's packing
    let mut again = recorded.clone();
    again.set(&Param::ParticleModulus(Kind::Co), 0.9 * start.particles["Co"].modulus_pa);
    calibrate::record_genesis(&mut again.materials, &recorded.materials);
    assert_eq!(again.materials.genesis, Some(g.clone()));
    // no record where the packing particle is the fitted table's own
    let mut same = ParamSet::new(start.clone());
    same.set(&Param::ParticleModulus(Kind::WC), 0.7 * start.particles["WC"].modulus_pa);
    assert!(calibrate::record_genesis(&mut same.materials, &start).is_none());
    assert!(same.materials.genesis.is_none());
    // the materials file keeps it, and loads back as the same table
    let text = report::materials_ron(&recorded.materials, &["test".to_string()]).unwrap();
    assert!(text.contains("genesis"), "{text}");
    let back: gpu_dem::material::Materials = ron::from_str(&text).unwrap();
    assert_eq!(back, recorded.materials);
    assert_eq!(back.table().unwrap().for_genesis().particle[Kind::Co as usize], start.particles["Co"]);
    // a bad entry is refused by its field
    let mut bad = recorded.materials.clone();
    bad.genesis.as_mut().unwrap().particle.modulus_pa = -1.0;
    assert_eq!(bad.table().unwrap_err().0, "genesis.particle.modulus_pa");
    bad.genesis.as_mut().unwrap().particle.modulus_pa = 1e10;
    bad.genesis.as_mut().unwrap().contact_stiffness_ratio = 0.0;
    assert_eq!(bad.table().unwrap_err().0, "genesis.contact_stiffness_ratio");
}

/// End to end through the commands: `calibrate` on CoX100 compression data that want a softer
/// Co than the paper's, then `predict` with the table it wrote (its report beside it gives the
/// protocol) reads the report's simulated UCS and E bit for bit, because the table's `genesis`
/// entry packs the specimens the calibration used.
#[test]
fn predict_with_a_calibrated_table_reads_its_report() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("calibrated-predict");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let ls = load_scene("coX100.ron", &small_sets(), None).unwrap();
    let ev = Evaluator::new(ls.clone(), ls.materials.clone(), EvalSettings::new(Resolution::Coarse, vec![1, 2], 2)).unwrap();
    let case = Case {
        name: "CoX100".into(),
        composition: ls.scene.composition,
        properties: vec![Property::Ucs, Property::E],
    };
    let r = ev.evaluate(&[ParamSet::new(ls.materials.clone())], std::slice::from_ref(&case));
    let (ucs, e) = (r[0][0].properties[&Property::Ucs].mean, r[0][0].properties[&Property::E].mean);
    let csv = format!(
        "{HEADER}CoX100,100,0,0,ucs_mpa,{ucs},{},5,synthetic\nCoX100,100,0,0,e_gpa,{},{},5,synthetic\n",
        0.05 * ucs,
        0.8 * e,
        0.02 * e
    );
    std::fs::write(dir.join("m.csv"), csv).unwrap();
    let table = dir.join("fit.ron");
    let csv_path = dir.join("m.csv").display().to_string();
    let sets = small_sets();
    let mut args = vec!["calibrate", "--measured", &csv_path, "--resolution", "coarse", "--seeds", "2"];
    args.extend(["--max-iter", "2", "--threads", "2", "--no-baseline", "--quiet"]);
    for s in &sets {
        args.extend(["--set", s.as_str()]);
    }
    let st = crate::common::gpu_dem_out(&args, &table);
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let fitted: gpu_dem::material::Materials = ron::from_str(&std::fs::read_to_string(&table).unwrap()).unwrap();
    assert!(fitted.particles["Co"].modulus_pa < 0.95 * ls.materials.particles["Co"].modulus_pa, "{fitted:?}");
    assert_eq!(fitted.genesis.as_ref().map(|g| &g.particle), Some(&ls.materials.particles["Co"]));
    let rep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("fit.report.json")).unwrap()).unwrap();
    let simulated = |key: &str| row_value(&rep["targets"], key, "simulated");
    let out = dir.join("p.json");
    let t = table.display().to_string();
    let st = crate::common::gpu_dem_out(
        &["predict", "--materials", &t, "--composition", "cox=100", "--properties", "ucs,e", "--quiet"],
        &out,
    );
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let p: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let predicted = |key: &str| row_value(&p["properties"], key, "mean");
    assert_eq!(predicted("ucs_mpa"), simulated("ucs_mpa"), "{p}");
    assert_eq!(predicted("e_gpa"), simulated("e_gpa"), "{p}");
}

/// `field` of the row of a JSON list whose `property` is `key`.
fn row_value(rows: &serde_json::Value, key: &str, field: &str) -> f64 {
    let row = rows.as_array().unwrap().iter().find(|t| t["property"] == key);
    row.and_then(|t| t[field].as_f64()).unwrap_or_else(|| panic!("no {field} of {key} in {rows}"))
}
