//! The rate study: specimens loaded to failure at several speeds, to show which loading speed
//! is quasi-static for a scene, a material table and a resolution (docs/LAB.md, "Loading speed
//! and damping: the rate study").
//!
//! A bonded-particle specimen loaded too fast reads too strong. The scene's default speeds were
//! chosen from such a study of CoX100 with the paper's parameters; another material (a
//! calibrated table, other strengths) or another resolution may need another speed, and this is
//! how a user shows it. Every speed runs on the same specimens (one genesis per seed, common
//! random numbers), so the differences between rows are the rate's and not the packing's: the
//! change of a speed is the mean over the specimens of each specimen's own relative change. Each
//! run is the result that `gpu-dem bending --set bending.speed_m_s=V --seed S` (or `compression`)
//! gives, bit for bit.

use super::job::{self, JobError, JobOutput, SolverFactory, Test};
use super::measure::PropStats;
use crate::scene::{LoadedScene, Resolution};
use crate::solver::cpu::CpuSolver;
use crate::specimen;
use serde::Serialize;

/// One speed of a study.
#[derive(Debug, Clone, Serialize)]
pub struct RateRow {
    pub speed_m_s: f64,
    /// TRS (bending) or UCS (compression), MPa: the mean over the specimens, their sample
    /// standard deviation (0 for one) and each specimen's value, in the order of the seeds.
    pub strength_mpa: f64,
    pub strength_sd_mpa: f64,
    pub strengths_mpa: Vec<f64>,
    /// Means over the specimens.
    pub e_gpa: f64,
    pub peak_force_n: f64,
    /// Sums over the specimens.
    pub steps: u64,
    pub wall_seconds: f64,
    pub broken_tensile: usize,
    pub broken_shear: usize,
    /// Relative change of the strength against the next slower speed, %, the mean over the
    /// specimens of each one's change (none for the slowest).
    pub change_to_slower_pct: Option<f64>,
    /// The same against the slowest speed, %, and the standard error of that mean (0 for one
    /// specimen): what the decision reads.
    pub change_to_slowest_pct: f64,
    pub change_to_slowest_se_pct: f64,
}

/// A finished study (rate.json).
#[derive(Debug, Clone, Serialize)]
pub struct RateStudy {
    pub test: Test,
    pub scene: String,
    pub composition: String,
    pub resolution: String,
    /// The specimens' seeds.
    pub seeds: Vec<u64>,
    pub backend: String,
    /// Of the first specimen.
    pub particles: usize,
    pub bonds: usize,
    pub damping: f64,
    pub tolerance_pct: f64,
    /// Fastest first.
    pub rows: Vec<RateRow>,
    /// The fastest speed whose strength, and that of every slower speed, lies within
    /// `tolerance_pct` of the slowest speed's (the mean change over the specimens): quasi-static
    /// by the study. None when no speed but
    /// the slowest qualifies (the study has not shown any speed to be quasi-static).
    pub quasi_static_speed_m_s: Option<f64>,
    /// The scene's own speed for this test, m/s, and whether the study shows it quasi-static
    /// (it must be one of the speeds, at or below the quasi-static one).
    pub scene_speed_m_s: f64,
    pub scene_speed_shown: bool,
    pub verdict: String,
    pub wall_seconds: f64,
}

/// The decision of a study from its changes to the slowest speed (%, `speeds` and `changes`
/// fastest first, the slowest's 0): the fastest speed at which it and every slower speed change
/// by at most `tol_pct`. None with fewer than two speeds or when only the slowest qualifies.
pub fn quasi_static_speed(speeds: &[f64], changes: &[f64], tol_pct: f64) -> Option<f64> {
    let n = speeds.len();
    if n < 2 || changes.len() != n {
        return None;
    }
    let mut best = None;
    for k in (0..n - 1).rev() {
        if changes[k].is_finite() && changes[k].abs() <= tol_pct {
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
    /// The CPU path, `threads` runs at a time, one single-threaded solver each (bit for bit the
    /// results of any thread count).
    Cpu { threads: usize },
    /// A solver factory (a GPU device): one run after another.
    Factory(&'a SolverFactory, String),
}

/// One speed's run with its output, for the files of the command.
pub struct RateRun {
    pub speed_m_s: f64,
    pub seed: u64,
    pub output: JobOutput,
}

/// Runs the study: one specimen per seed of `seeds`, `test` at every speed of `speeds` on each,
/// and the decision at `tol_pct` %. `progress` gets a line per finished run.
#[allow(clippy::too_many_arguments)]
pub fn run_rate_study(
    ls: &LoadedScene,
    test: Test,
    resolution: Resolution,
    seeds: &[u64],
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
    if seeds.is_empty() || (1..seeds.len()).any(|k| seeds[..k].contains(&seeds[k])) {
        return Err(JobError::Input(format!("a rate study needs one or more distinct seeds, got {seeds:?}")));
    }
    let specimens = seeds
        .iter()
        .map(|&seed| specimen::build(ls, test.shape(), resolution, seed))
        .collect::<Result<Vec<_>, _>>()?;
    let genesis_seconds = t0.elapsed().as_secs_f64();
    let scene_at = |v: f64| -> LoadedScene {
        let mut l = ls.clone();
        match test {
            Test::Bending => l.scene.bending.speed_m_s = v,
            Test::Compression => l.scene.compression.speed_m_s = v,
        }
        l
    };
    // job j: speed j / n_seeds, specimen j % n_seeds
    let ns = seeds.len();
    let run_one = |j: usize, factory: &SolverFactory| -> Result<JobOutput, JobError> {
        let (v, sp) = (speeds[j / ns], &specimens[j % ns]);
        let out = job::prepare(&scene_at(v), test, sp.system.clone(), sp.stats.clone(), true, genesis_seconds)
            .and_then(|j| j.run(factory))
            .map_err(|e| JobError::Input(format!("the run at {v} m/s, seed {}: {e}", seeds[j % ns])))?;
        if out.run.no_failure_within_cap {
            // its largest force is a lower bound of the strength: two such runs agreeing says
            // nothing about the rate
            return Err(JobError::Input(format!(
                "the run at {v} m/s, seed {}: no failure within the travel cap ({}), so its {} would be a lower bound, not a value to compare across speeds; raise the cap with --set",
                seeds[j % ns],
                test.travel_cap(&ls.scene),
                test.strength_name()
            )));
        }
        progress(&format!(
            "speed {v} m/s, seed {}: {} {:.2} MPa, E {:.2} GPa, {} steps, {:.1} s",
            seeds[j % ns],
            test.strength_name(),
            out.measured.strength_mpa(),
            out.measured.e_gpa(),
            out.run.steps,
            out.run.wall_seconds
        ));
        Ok(out)
    };
    let jobs = speeds.len() * ns;
    let (outputs, backend_name): (Vec<JobOutput>, String) = match backend {
        RateBackend::Factory(f, name) => ((0..jobs).map(|j| run_one(j, f)).collect::<Result<_, _>>()?, name),
        RateBackend::Cpu { threads } => {
            let single = |sys: crate::state::System| -> Result<Box<dyn crate::solver::Solver>, crate::solver::SolverError> {
                Ok(Box::new(CpuSolver::with_threads(sys, Some(1))))
            };
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads.max(1))
                .build()
                .map_err(|e| JobError::Input(format!("starting {threads} worker threads: {e}")))?;
            // the slowest speeds take longest: they start first
            let mut outs = pool.install(|| job::run_in_order(jobs, threads, |k| run_one(jobs - 1 - k, &single)));
            outs.reverse();
            let outs = outs.into_iter().collect::<Result<Vec<_>, _>>()?;
            (outs, "cpu (reference path)".into())
        }
    };
    let strength = |i: usize, s: usize| outputs[i * ns + s].measured.strength_mpa();
    let slow = speeds.len() - 1;
    // each specimen's relative change against a slower speed, averaged over the specimens
    let changes = |i: usize, r: usize| -> Vec<f64> { (0..ns).map(|s| 100.0 * (strength(i, s) - strength(r, s)) / strength(r, s)).collect() };
    let rows: Vec<RateRow> = (0..speeds.len())
        .map(|i| {
            let outs = &outputs[i * ns..(i + 1) * ns];
            let st = PropStats::from_values((0..ns).map(|s| strength(i, s)).collect());
            let change = PropStats::from_values(changes(i, slow));
            let mean = |v: Vec<f64>| PropStats::from_values(v).mean;
            let tensile: usize = outs
                .iter()
                .map(|o| o.run.events.iter().filter(|e| e.mode == crate::physics::BreakMode::Tensile).count())
                .sum();
            let total: usize = outs.iter().map(|o| o.run.events.len()).sum();
            RateRow {
                speed_m_s: speeds[i],
                strength_mpa: st.mean,
                strength_sd_mpa: st.seed_std,
                strengths_mpa: st.values,
                e_gpa: mean(outs.iter().map(|o| o.measured.e_gpa()).collect()),
                peak_force_n: mean(outs.iter().map(|o| o.measured_peak()).collect()),
                steps: outs.iter().map(|o| o.run.steps).sum(),
                wall_seconds: outs.iter().map(|o| o.run.wall_seconds).sum(),
                broken_tensile: tensile,
                broken_shear: total - tensile,
                change_to_slower_pct: (i < slow).then(|| mean(changes(i, i + 1))),
                change_to_slowest_pct: change.mean,
                change_to_slowest_se_pct: change.std_error,
            }
        })
        .collect();
    let qs = quasi_static_speed(&speeds, &rows.iter().map(|r| r.change_to_slowest_pct).collect::<Vec<_>>(), tol_pct);
    let scene_speed = match test {
        Test::Bending => ls.scene.bending.speed_m_s,
        Test::Compression => ls.scene.compression.speed_m_s,
    };
    let scene_speed_shown = qs.is_some_and(|q| scene_speed <= q) && speeds.contains(&scene_speed);
    let what = test.strength_name();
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
        seeds: seeds.to_vec(),
        backend: backend_name,
        particles: specimens[0].stats.particles,
        bonds: specimens[0].stats.bonds,
        damping: ls.scene.solver.damping,
        tolerance_pct: tol_pct,
        rows,
        quasi_static_speed_m_s: qs,
        scene_speed_m_s: scene_speed,
        scene_speed_shown,
        verdict,
        wall_seconds: t0.elapsed().as_secs_f64(),
    };
    let runs = outputs
        .into_iter()
        .enumerate()
        .map(|(j, o)| RateRun {
            speed_m_s: speeds[j / ns],
            seed: seeds[j % ns],
            output: o,
        })
        .collect();
    Ok((study, runs))
}

/// The study as a Markdown table with its verdict (rate.md).
pub fn markdown(s: &RateStudy) -> String {
    let what = s.test.strength_name();
    let seeds: Vec<String> = s.seeds.iter().map(|x| x.to_string()).collect();
    let specimens = if s.seeds.len() == 1 {
        format!("seed {}; one specimen at every speed", seeds[0])
    } else {
        format!(
            "seeds {}; the same {} specimens at every speed, changes are the mean of each specimen's own (+- standard error)",
            seeds.join(", "),
            s.seeds.len()
        )
    };
    let mut m = format!(
        "# Rate study: {:?} of {} ({}), {} resolution\n\n{specimens}. {} particles, {} bonds (first specimen), local damping {}, backend {}. Tolerance {}% of the slowest speed's {what}.\n\n",
        s.test, s.scene, s.composition, s.resolution, s.particles, s.bonds, s.damping, s.backend, s.tolerance_pct
    );
    m += &format!(
        "| speed (m/s) | {what} (MPa) | change to the next slower | change to the slowest | E (GPa) | steps | broken (tensile / shear) | wall (s) |\n"
    );
    m += "|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    let multi = s.seeds.len() > 1;
    for r in &s.rows {
        m += &format!(
            "| {} | {} | {} | {} | {:.2} | {} | {} / {} | {:.1} |\n",
            r.speed_m_s,
            if multi {
                format!("{:.2} +- {:.2}", r.strength_mpa, r.strength_sd_mpa)
            } else {
                format!("{:.2}", r.strength_mpa)
            },
            r.change_to_slower_pct.map(|c| format!("{c:+.2}%")).unwrap_or_else(|| "-".into()),
            if multi {
                format!("{:+.2}% +- {:.2}", r.change_to_slowest_pct, r.change_to_slowest_se_pct)
            } else {
                format!("{:+.2}%", r.change_to_slowest_pct)
            },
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
