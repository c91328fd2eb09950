//! The calibrate / validate / predict argument structs parse as the subcommands will, and an
//! ignored runner drives the commands from an environment variable (used for the real
//! calibration recorded in docs/CALIBRATION.md):
//!
//! `GPU_DEM_CAL="calibrate --measured data/chen2018-measured.csv ..." cargo test --release --test suite calibrate_cli:: -- --ignored --nocapture`

use clap::{Parser, Subcommand};
use gpu_dem::calibrate::cli::{run_calibrate, run_predict, run_validate, CalibrateArgs, PredictArgs, ValidateArgs};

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
