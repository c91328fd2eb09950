//! Command line (clap): specimen, bending, compression, and the calibration commands.

use crate::report;
use crate::scene::{load_scene, LoadedScene, Resolution};
use crate::specimen::{self, SpecimenShape};
use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(name = "gpu-dem", version, about = "Bonded-particle DEM of metal matrices on the GPU (and a CPU reference path)")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

/// Which solver runs the simulation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BackendChoice {
    /// A hardware GPU if present, else the CPU path.
    Auto,
    /// Any wgpu adapter (software ones included).
    Gpu,
    /// The CPU reference path.
    Cpu,
}

/// Flags shared by every simulation command.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// Scene: a bare name (resolved against scenes/) or a path.
    #[arg(long, default_value = "coX100.ron")]
    pub scene: String,
    #[arg(long, value_enum, default_value = "auto")]
    pub backend: BackendChoice,
    #[arg(long, value_enum, default_value = "full")]
    pub resolution: Resolution,
    /// Seed of the specimen (default: the scene's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output folder (default: a new folder under runs/).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// No progress bar and no summary.
    #[arg(long)]
    pub quiet: bool,
    /// Override a scene value: --set path=value (repeatable), e.g. --set bending.speed_m_s=0.05
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub sets: Vec<String>,
    /// Material table to use instead of the scene's.
    #[arg(long)]
    pub materials: Option<PathBuf>,
    /// Also write VTK files of particles and bonds at the snapshot times.
    #[arg(long)]
    pub vtk: bool,
}

impl Common {
    pub fn load(&self) -> Result<LoadedScene> {
        Ok(load_scene(&self.scene, &self.sets, self.materials.as_deref())?)
    }
    pub fn seed(&self, ls: &LoadedScene) -> u64 {
        self.seed.unwrap_or(ls.scene.seed)
    }
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Build a specimen and write its statistics (specimen.json) and a picture (specimen.png).
    Specimen {
        #[command(flatten)]
        common: Common,
        /// Which specimen: the bending beam or the compression block.
        #[arg(long, value_enum, default_value = "bending")]
        shape: ShapeArg,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ShapeArg {
    Bending,
    Compression,
}

pub fn run(args: impl IntoIterator<Item = std::ffi::OsString>) -> Result<()> {
    let cli = Cli::parse_from(args);
    match cli.command {
        Command::Specimen { common, shape } => cmd_specimen(&common, shape),
    }
}

fn cmd_specimen(c: &Common, shape: ShapeArg) -> Result<()> {
    let ls = c.load()?;
    let seed = c.seed(&ls);
    let out = c.out.clone().unwrap_or_else(|| report::new_run_dir(&format!("specimen-{}", ls.scene.name)));
    let t0 = std::time::Instant::now();
    let shape = match shape {
        ShapeArg::Bending => SpecimenShape::Bending,
        ShapeArg::Compression => SpecimenShape::Compression,
    };
    let sp = specimen::build(&ls, shape, c.resolution, seed).context("building the specimen")?;
    let mut v = serde_json::to_value(&sp.stats)?;
    v["scene"] = ls.scene.name.clone().into();
    v["resolution"] = c.resolution.name().into();
    v["composition"] = ls.scene.composition.label().into();
    v["wall_seconds"] = t0.elapsed().as_secs_f64().into();
    report::write_json(&out.join("specimen.json"), &v)?;
    if !c.quiet {
        println!("{}", serde_json::to_string_pretty(&v)?);
        println!("wrote {}", out.join("specimen.json").display());
    }
    Ok(())
}
