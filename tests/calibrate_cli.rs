//! The calibrate / validate / predict argument structs parse as the subcommands will, and an
//! ignored runner drives the commands from an environment variable (used for the real
//! calibration recorded in docs/CALIBRATION.md):
//!
//! `GPU_DEM_CAL="calibrate --measured data/chen2018-measured.csv ..." cargo test --release --test suite calibrate_cli:: -- --ignored --nocapture`

use clap::{Parser, Subcommand};
use gpu_dem::calibrate::cli::{run_calibrate, run_predict, run_validate, validation_exclusions, CalibrateArgs, PredictArgs, ValidateArgs};

#[derive(Parser, Debug)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    Calibrate(CalibrateArgs),
    Validate(ValidateArgs),
    Predict(PredictArgs),
}

fn parse(args: &[&str]) -> Cli {
    Cli::try_parse_from(std::iter::once("gpu-dem").chain(args.iter().copied())).unwrap()
}

#[test]
fn subcommands_parse() {
    match parse(&[
        "calibrate",
        "--measured",
        "m.csv",
        "--strategy",
        "joint",
        "--resolution",
        "quick",
        "--out",
        "o.ron",
        "--set",
        "bending.speed_m_s=0.4",
        "--free",
        "extensions.interface_strength_factor.wc@R2",
        "--seeds",
        "2",
        "--compression-seeds",
        "8",
        "--backend",
        "gpu",
        "--ensemble",
        "64",
    ])
    .command
    {
        Cmd::Calibrate(a) => {
            assert_eq!(a.strategy, gpu_dem::calibrate::Strategy::Joint);
            assert_eq!(a.eval.seeds, Some(2));
            assert_eq!(a.eval.compression_seeds, Some(8));
            assert_eq!(a.eval.backend, Some(gpu_dem::cli::BackendChoice::Gpu));
            assert_eq!(a.eval.ensemble, Some(64));
            assert_eq!(a.eval.sets, vec!["bending.speed_m_s=0.4".to_string()]);
            assert_eq!(a.free.len(), 1);
        }
        _ => panic!(),
    }
    match parse(&["validate", "--materials", "x.ron", "--measured", "m.csv"]).command {
        Cmd::Validate(a) => assert!(a.report.is_none()),
        _ => panic!(),
    }
    match parse(&[
        "predict",
        "--materials",
        "x.ron",
        "--composition",
        "cox=85,wc=10,ni=5",
        "--properties",
        "trs,ucs,e",
    ])
    .command
    {
        Cmd::Predict(a) => {
            assert_eq!(a.properties, vec!["trs", "ucs", "e"]);
            assert_eq!(a.eval.backend, None, "default: auto");
            assert_eq!(a.eval.ensemble, None, "default: 256");
        }
        _ => panic!(),
    }
}

/// Which compositions `validate` predicts, and what its report calls the others: the report's
/// fitted ones by default, the named ones with --hold-out (a fitted one named is a re-reading of
/// the fit, and the notes say so), the paper's Table 8 without a report.
#[test]
fn validate_predicts_the_named_compositions_and_says_why_the_others_are_left_out() {
    let m = gpu_dem::measured::load_measured(std::path::Path::new("data/chen2018-measured.csv")).unwrap();
    let fitted: Vec<String> = ["CoX100", "CoX97-WC3", "CoX95-WC5", "CoX90-WC10"].iter().map(|s| s.to_string()).collect();
    let table8 = ["CoX90-WC5-Ni5".to_string(), "CoX80-WC10-Ni10".to_string()];

    let by_report = validation_exclusions(Some(&fitted), None, &m);
    assert_eq!(by_report.exclude, fitted);
    assert_eq!(by_report.because, "used for fitting");
    assert!(by_report.notes.is_empty());

    // the fitted rows re-read: Table 8 is left out because it was not named, not because it was fitted
    let reread = validation_exclusions(Some(&fitted), Some("CoX100,CoX90-WC10"), &m);
    assert_eq!(reread.exclude, vec!["CoX97-WC3", "CoX95-WC5", "CoX90-WC5-Ni5", "CoX80-WC10-Ni10"]);
    assert_eq!(reread.because, "not named by --hold-out");
    assert_eq!(reread.notes.len(), 1);
    assert!(reread.notes[0].starts_with("CoX100, CoX90-WC10 were used for fitting"), "{:?}", reread.notes);

    // a held-out composition named: a validation, no note
    let named = validation_exclusions(Some(&fitted), Some("CoX80-WC10-Ni10"), &m);
    assert!(named.exclude.contains(&"CoX90-WC5-Ni5".to_string()) && !named.exclude.contains(&"CoX80-WC10-Ni10".to_string()));
    assert!(named.notes.is_empty());

    // a composition fitted under another name ("Pure") is left out of a file that calls it
    // "CoX100-b": the report lists its label too
    let pure = gpu_dem::calibrate::eval::Case {
        name: "Pure".into(),
        composition: gpu_dem::material::Composition {
            cox_wt: 100.0,
            wc_wt: 0.0,
            ni_wt: 0.0,
        },
        properties: Vec::new(),
    };
    let names = gpu_dem::calibrate::fit_composition_names(&[pure]);
    assert_eq!(names, vec!["Pure", "CoX100"]);
    let renamed = gpu_dem::measured::parse_measured(
        "composition,cox_wt,wc_wt,ni_wt,property,mean,std,specimens,source\nCoX100-b,100,0,0,trs_mpa,1120,38,10,x\nCoX90-WC10,90,10,0,trs_mpa,1000,30,10,x\n",
        "other.csv",
    )
    .unwrap();
    let ex = validation_exclusions(Some(&names), None, &renamed);
    let kept = gpu_dem::calibrate::kept_rows(&renamed, &ex.exclude);
    assert_eq!(kept.iter().map(|r| r.composition_name.as_str()).collect::<Vec<_>>(), vec!["CoX90-WC10"]);
    // the paper's file: names are labels, the list is the names
    let paper_cases: Vec<_> = m
        .compositions()
        .into_iter()
        .map(|(name, composition)| gpu_dem::calibrate::eval::Case {
            name,
            composition,
            properties: Vec::new(),
        })
        .collect();
    assert_eq!(
        gpu_dem::calibrate::fit_composition_names(&paper_cases),
        m.compositions().into_iter().map(|(n, _)| n).collect::<Vec<_>>()
    );

    // no report: the paper's Table 8
    let bare = validation_exclusions(None, None, &m);
    assert_eq!(bare.exclude, fitted);
    assert_eq!(bare.because, "not in the paper's Table 8");
    assert!(bare.notes.is_empty());
    assert!(table8.iter().all(|c| !bare.exclude.contains(c)));
}

#[test]
#[ignore]
fn run_from_env() {
    let Ok(line) = std::env::var("GPU_DEM_CAL") else {
        eprintln!("GPU_DEM_CAL not set");
        return;
    };
    let args: Vec<&str> = line.split_whitespace().collect();
    let r = match parse(&args).command {
        Cmd::Calibrate(a) => run_calibrate(&a),
        Cmd::Validate(a) => run_validate(&a),
        Cmd::Predict(a) => run_predict(&a),
    };
    r.unwrap();
}

/// `validate` whose every run fails (a beam too thin to build at coarse resolution) is an error
/// that names the cause and writes nothing, instead of a report of 0 of N within 10%.
#[test]
fn validate_with_every_run_failed_is_an_error_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("gpu-dem-validate-fail-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("v");
    let o = crate::common::gpu_dem_out(
        &[
            "validate",
            "--materials",
            "scenes/materials.ron",
            "--measured",
            "data/chen2018-measured.csv",
            "--resolution",
            "coarse",
            "--seeds",
            "1",
            "--backend",
            "cpu",
            "--quiet",
            "--set",
            "bending.height_m=0.0003",
            "--set",
            "compression.height_m=0.0003",
            "--set",
            "compression.width_m=0.0003",
        ],
        &out,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a validation with no simulated value succeeded: {err}");
    assert!(err.contains("validation failed") && err.contains("nothing written"), "{err}");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 0, "files were written");
    let _ = std::fs::remove_dir_all(&dir);
}
