//! The rate study: one specimen loaded to failure at several speeds, to show which loading
//! speed is quasi-static for a scene, a material table and a resolution (docs/LAB.md, "Loading
//! speed and damping: the rate study").
//!
//! A bonded-particle specimen loaded too fast reads too strong. The scene's default speeds were
//! chosen from such a study of CoX100 with the paper's parameters; another material (a
//! calibrated table, other strengths) or another resolution may need another speed, and this is
//! how a user shows it. Every speed runs on the same specimen (one genesis, common random
//! numbers), so the differences between rows are the rate's and not the packing's; each row is
//! the result that `gpu-dem bending --set bending.speed_m_s=V` (or `compression`) gives on that
//! specimen, bit for bit.

use super::job::{self, JobError, JobOutput, SolverFactory, Test};
use crate::scene::{LoadedScene, Resolution};
use crate::solver::cpu::CpuSolver;
use crate::specimen::{self, SpecimenShape};
use serde::Serialize;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::OnceLock;

/// One speed of a study.
#[derive(Debug, Clone, Serialize)]
pub struct RateRow {
    pub speed_m_s: f64,
    /// TRS (bending) or UCS (compression), MPa.
    pub strength_mpa: f64,
    pub e_gpa: f64,
    pub peak_force_n: f64,
    pub steps: u64,
    pub wall_seconds: f64,
    pub broken_tensile: usize,
    pub broken_shear: usize,
    /// Relative change of the strength against the next slower speed, % (none for the slowest).
    pub change_to_slower_pct: Option<f64>,
    /// Relative change of the strength against the slowest speed, %.
    pub change_to_slowest_pct: f64,
}

/// A finished study (rate.json).
#[derive(Debug, Clone, Serialize)]
pub struct RateStudy {
    pub test: Test,
    pub scene: String,
    pub composition: String,
    pub resolution: String,
    pub seed: u64,
    pub backend: String,
    pub particles: usize,
    pub bonds: usize,
    pub damping: f64,
    pub tolerance_pct: f64,
    /// Fastest first.
    pub rows: Vec<RateRow>,
    /// The fastest speed whose strength, and that of every slower speed, lies within
    /// `tolerance_pct` of the slowest speed's: quasi-static by the study. None when no speed but
    /// the slowest qualifies (the study has not shown any speed to be quasi-static).
    pub quasi_static_speed_m_s: Option<f64>,
    /// The scene's own speed for this test, m/s, and whether the study shows it quasi-static
    /// (it must be one of the speeds, at or below the quasi-static one).
    pub scene_speed_m_s: f64,
    pub scene_speed_shown: bool,
    pub verdict: String,
    pub wall_seconds: f64,
}

/// The decision of a study from its strengths, `speeds` and `values` fastest first: the
/// fastest speed at which it and every slower speed read within `tol_pct` % of the slowest
/// speed's value. None with fewer than two speeds or when only the slowest qualifies.
pub fn quasi_static_speed(speeds: &[f64], values: &[f64], tol_pct: f64) -> Option<f64> {
    let n = speeds.len();
    if n < 2 || values.len() != n {
        return None;
    }
    let reference = values[n - 1];
    let mut best = None;
    for k in (0..n - 1).rev() {
        let change = 100.0 * (values[k] - reference) / reference;
        if change.is_finite() && change.abs() <= tol_pct {
            best = Some(speeds[k]);
        } else {
            break;
        }
    }
    best
}

/// Checks a list of speeds: finite, positive, distinct; returns them fastest first.
pub fn sorted_speeds(speeds: &[f64]) -> Result<Vec<f64>, String> {
    if speeds.len() < 2 {
        return Err(format!("a rate study needs at least two speeds, got {}", speeds.len()));
    }
    let mut v = speeds.to_vec();
    for s in &v {
        if !(s.is_finite() && *s > 0.0) {
            return Err(format!("every speed must be a positive number of m/s, got {s}"));
        }
    }
    v.sort_by(|a, b| b.total_cmp(a));
    if v.windows(2).any(|w| w[0] == w[1]) {
        return Err("the speeds must be distinct".into());
    }
    Ok(v)
}

/// Where the runs of a study go.
pub enum RateBackend<'a> {
    /// The CPU path, `threads` speeds at a time, one single-threaded solver each (bit for bit the
    /// results of any thread count).
    Cpu { threads: usize },
    /// A solver factory (a GPU device): one speed after another.
    Factory(&'a SolverFactory, String),
}

/// One speed's run with its output, for the files of the command.
pub struct RateRun {
    pub speed_m_s: f64,
    pub output: JobOutput,
}

/// Runs the study: one specimen, `test` at every speed of `speeds`, and the decision at
/// `tol_pct` %. `progress` gets a line per finished speed.
#[allow(clippy::too_many_arguments)]
pub fn run_rate_study(
    ls: &LoadedScene,
    test: Test,
    resolution: Resolution,
    seed: u64,
    speeds: &[f64],
    tol_pct: f64,
    backend: RateBackend,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(RateStudy, Vec<RateRun>), JobError> {
    let t0 = std::time::Instant::now();
    let speeds = sorted_speeds(speeds).map_err(JobError::Input)?;
    if !(tol_pct.is_finite() && tol_pct > 0.0) {
        return Err(JobError::Input(format!("the tolerance must be a positive %, got {tol_pct}")));
    }
    let shape = match test {
        Test::Bending => SpecimenShape::Bending,
        Test::Compression => SpecimenShape::Compression,
    };
    let sp = specimen::build(ls, shape, resolution, seed)?;
    let genesis_seconds = t0.elapsed().as_secs_f64();
    let scene_at = |v: f64| -> LoadedScene {
        let mut l = ls.clone();
        match test {
            Test::Bending => l.scene.bending.speed_m_s = v,
            Test::Compression => l.scene.compression.speed_m_s = v,
        }
        l
    };
    let run_one = |v: f64, factory: &SolverFactory| -> Result<JobOutput, JobError> {
        let out = job::prepare(&scene_at(v), test, sp.system.clone(), sp.stats.clone(), true, genesis_seconds)
            .and_then(|j| j.run(factory))
            .map_err(|e| JobError::Input(format!("the run at {v} m/s: {e}")))?;
        progress(&format!(
            "speed {v} m/s: {} {:.2} MPa, E {:.2} GPa, {} steps, {:.1} s",
            if test == Test::Bending { "TRS" } else { "UCS" },
            out.measured.strength_mpa(),
            out.measured.e_gpa(),
            out.run.steps,
            out.run.wall_seconds
        ));
        Ok(out)
    };
    let (outputs, backend_name): (Vec<JobOutput>, String) = match backend {
        RateBackend::Factory(f, name) => (speeds.iter().map(|&v| run_one(v, f)).collect::<Result<_, _>>()?, name),
        RateBackend::Cpu { threads } => {
            let single = |sys: crate::state::System| -> Result<Box<dyn crate::solver::Solver>, crate::solver::SolverError> {
                Ok(Box::new(CpuSolver::with_threads(sys, Some(1))))
            };
            let slots: Vec<OnceLock<Result<JobOutput, JobError>>> = speeds.iter().map(|_| OnceLock::new()).collect();
            // the slowest speeds take longest: they start first
            let next = AtomicUsize::new(0);
            let workers = threads.clamp(1, speeds.len());
            std::thread::scope(|s| {
                for _ in 0..workers {
                    s.spawn(|| loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        if k >= speeds.len() {
                            break;
                        }
                        let idx = speeds.len() - 1 - k;
                        let r = run_one(speeds[idx], &single);
                        let _ = slots[idx].set(r);
                    });
                }
            });
            let outs = slots
                .into_iter()
                .map(|c| c.into_inner().expect("every speed ran"))
                .collect::<Result<Vec<_>, _>>()?;
            (outs, "cpu (reference path)".into())
        }
    };
    let values: Vec<f64> = outputs.iter().map(|o| o.measured.strength_mpa()).collect();
    let slowest = *values.last().expect("two speeds at least");
    let rows: Vec<RateRow> = outputs
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let t = o.run.events.iter().filter(|e| e.mode == crate::physics::BreakMode::Tensile).count();
            RateRow {
                speed_m_s: speeds[k],
                strength_mpa: values[k],
                e_gpa: o.measured.e_gpa(),
                peak_force_n: o.measured_peak(),
                steps: o.run.steps,
                wall_seconds: o.run.wall_seconds,
                broken_tensile: t,
                broken_shear: o.run.events.len() - t,
                change_to_slower_pct: values.get(k + 1).map(|s| 100.0 * (values[k] - s) / s),
                change_to_slowest_pct: 100.0 * (values[k] - slowest) / slowest,
            }
        })
        .collect();
    let qs = quasi_static_speed(&speeds, &values, tol_pct);
    let scene_speed = match test {
        Test::Bending => ls.scene.bending.speed_m_s,
        Test::Compression => ls.scene.compression.speed_m_s,
    };
    let scene_speed_shown = qs.is_some_and(|q| scene_speed <= q) && speeds.contains(&scene_speed);
    let what = if test == Test::Bending { "TRS" } else { "UCS" };
    let verdict = match qs {
        Some(q) => format!(
            "quasi-static at {q} m/s and below: the {what} at every speed from {q} m/s down to the slowest, {} m/s, lies within {tol_pct}% of the slowest's. The scene's speed, {scene_speed} m/s, is {}",
            speeds[speeds.len() - 1],
            if scene_speed_shown { "shown quasi-static".to_string() } else if speeds.contains(&scene_speed) { "faster than that: not quasi-static by this study".to_string() } else { "not one of the speeds studied".to_string() }
        ),
        None => format!(
            "not shown: the {what} at {} m/s differs from the slowest speed's ({} m/s) by {:.2}%, more than {tol_pct}%; add slower speeds",
            speeds[speeds.len() - 2],
            speeds[speeds.len() - 1],
            rows[rows.len() - 2].change_to_slowest_pct
        ),
    };
    let study = RateStudy {
        test,
        scene: ls.scene.name.clone(),
        composition: ls.scene.composition.label(),
        resolution: resolution.name().into(),
        seed,
        backend: backend_name,
        particles: sp.stats.particles,
        bonds: sp.stats.bonds,
        damping: ls.scene.solver.damping,
        tolerance_pct: tol_pct,
        rows,
        quasi_static_speed_m_s: qs,
        scene_speed_m_s: scene_speed,
        scene_speed_shown,
        verdict,
        wall_seconds: t0.elapsed().as_secs_f64(),
    };
    let runs = speeds.iter().zip(outputs).map(|(&v, o)| RateRun { speed_m_s: v, output: o }).collect();
    Ok((study, runs))
}

/// The study as a Markdown table with its verdict (rate.md).
pub fn markdown(s: &RateStudy) -> String {
    let what = if s.test == Test::Bending { "TRS" } else { "UCS" };
    let mut m = format!(
        "# Rate study: {:?} of {} ({}), {} resolution, seed {}\n\n{} particles, {} bonds, local damping {}, backend {}; one specimen at every speed. Tolerance {}% of the slowest speed's {what}.\n\n",
        s.test, s.scene, s.composition, s.resolution, s.seed, s.particles, s.bonds, s.damping, s.backend, s.tolerance_pct
    );
    m += &format!(
        "| speed (m/s) | {what} (MPa) | change to the next slower | change to the slowest | E (GPa) | steps | broken (tensile / shear) | wall (s) |\n"
    );
    m += "|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for r in &s.rows {
        m += &format!(
            "| {} | {:.2} | {} | {:+.2}% | {:.2} | {} | {} / {} | {:.1} |\n",
            r.speed_m_s,
            r.strength_mpa,
            r.change_to_slower_pct.map(|c| format!("{c:+.2}%")).unwrap_or_else(|| "-".into()),
            r.change_to_slowest_pct,
            r.e_gpa,
            r.steps,
            r.broken_tensile,
            r.broken_shear,
            r.wall_seconds
        );
    }
    m += &format!("\n**{}**\n", s.verdict);
    if s.test == Test::Bending {
        m += "\nThe decision reads the TRS only: the bending E is fitted on the start of the curve, which a fast start-up transient distorts (docs/LAB.md), so its column shows that transient rather than the material.\n";
    }
    m
}
