//! The virtual laboratory: three-point bending and uniaxial compression as reusable procedures.
//!
//! Both tests share one loop ([`run_loading`]): advance K steps, read back the driven wall's force
//! and a few positions, record a curve sample, keep a snapshot at the peak, stop on failure.

pub mod bending;
pub mod compression;
pub mod job;
pub mod measure;

use crate::solver::{Solver, SolverError};
use crate::state::{BreakEvent, System};
use serde::Serialize;

/// One sample of a load curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Sample {
    pub step: u64,
    pub time_s: f64,
    /// Travel of the driven wall (loading roller / top platen), m.
    pub travel_m: f64,
    /// The test's displacement measure, m (bending: mid-span bottom-fibre deflection relative to
    /// the supports; compression: specimen shortening from a strain gauge, scaled to its height).
    pub displacement_m: f64,
    /// Force on the driven wall, N (per unit thickness b = 1 m).
    pub force_n: f64,
    /// Broken bonds so far (contact and parallel bonds counted separately).
    pub broken: usize,
}

/// How a loading run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// Force fell below the set fraction of the peak after the peak.
    ForceDrop,
    /// The displacement cap was reached.
    DisplacementCap,
}

/// What the loop returns.
pub struct LoadingRun {
    pub curve: Vec<Sample>,
    pub events: Vec<BreakEvent>,
    pub peak_index: usize,
    pub peak_system: System,
    pub end_system: System,
    pub stop: StopReason,
    /// Bounding box of the specimen and walls before loading (xmin, ymin, xmax, ymax), m.
    pub initial_bounds: [f64; 4],
    pub steps: u64,
    pub wall_seconds: f64,
}

/// Loop parameters.
pub struct LoadingParams {
    /// Index of the driven wall.
    pub driven_wall: usize,
    /// Velocity of the driven wall, m/s.
    pub velocity: [f64; 2],
    /// Steps between readbacks.
    pub sample_every: u64,
    pub stop_force_fraction: f64,
    pub max_travel_m: f64,
    /// The driven wall's speed ramps up linearly until it has travelled this far, m.
    pub ramp_travel_m: f64,
    /// A failure needs at least this many break events (an elastic transient is no failure)...
    pub min_broken: usize,
    /// ... and at least this fraction of the bond count (a local load drop, such as a stiff
    /// additive cluster at a platen shedding its contact bonds, is no failure of the specimen).
    pub min_broken_fraction: f64,
    /// Speeds above this (m/s) mean particles are flying off.
    pub max_particle_speed_m_s: f64,
    pub quiet: bool,
    pub label: String,
}

impl LoadingParams {
    /// A wall driven straight down at `speed_m_s` with the lab defaults: the speed ramps up over
    /// the first 1% of the travel cap, a failure needs 10 break events and as many as 5% of the
    /// bonds, and particles faster than
    /// 1000 x the loading speed + 50 m/s count as flying off.
    pub fn downward(
        driven_wall: usize,
        speed_m_s: f64,
        sample_every: u64,
        stop_force_fraction: f64,
        max_travel_m: f64,
        quiet: bool,
        label: &str,
    ) -> LoadingParams {
        LoadingParams {
            driven_wall,
            velocity: [0.0, -speed_m_s],
            sample_every,
            stop_force_fraction,
            max_travel_m,
            ramp_travel_m: 0.01 * max_travel_m,
            min_broken: 10,
            min_broken_fraction: 0.05,
            max_particle_speed_m_s: 1e3 * speed_m_s.max(1e-3) + 50.0,
            quiet,
            label: label.into(),
        }
    }
}

/// Reads the test's displacement measure from a system (called at each sample).
pub trait Probe {
    fn displacement(&mut self, solver: &mut dyn Solver, travel_m: f64) -> f64;
    /// Force along the loading direction from the driven wall's force vector.
    fn force(&self, wall_force: [f64; 2]) -> f64;
}

/// Runs a displacement-controlled loading to failure.
pub fn run_loading(solver: &mut dyn Solver, lp: &LoadingParams, probe: &mut dyn Probe) -> Result<LoadingRun, SolverError> {
    let t0 = std::time::Instant::now();
    let start = solver.wall_positions()[lp.driven_wall];
    let speed = (lp.velocity[0].powi(2) + lp.velocity[1].powi(2)).sqrt();
    // linear ramp: v(t) = v t / T, travel during the ramp = v T / 2 = ramp_travel
    let t_start = solver.system_time();
    let ramp_time = if speed > 0.0 { 2.0 * lp.ramp_travel_m / speed } else { 0.0 };
    let ramp = |t: f64| -> f64 {
        if ramp_time > 0.0 {
            ((t - t_start) / ramp_time).clamp(0.0, 1.0)
        } else {
            1.0
        }
    };
    let dt_guess = solver.system().settings.dt_s;
    let mut last_fr = ramp(t_start + 0.5 * dt_guess * lp.sample_every as f64);
    solver.set_wall_velocity(lp.driven_wall, [lp.velocity[0] * last_fr, lp.velocity[1] * last_fr]);
    let mut curve = vec![Sample {
        step: solver.steps(),
        time_s: 0.0,
        travel_m: 0.0,
        displacement_m: 0.0,
        force_n: 0.0,
        broken: 0,
    }];
    let mut events: Vec<BreakEvent> = Vec::new();
    let mut peak_index = 0usize;
    let mut peak_system = solver.system().clone();
    let min_events = lp.min_broken.max((lp.min_broken_fraction * peak_system.bonds.len() as f64).ceil() as usize);
    let initial_bounds = crate::render::scene_bounds(&peak_system);
    let mut last_snapshot = 0usize;
    let mut pending_snapshot = false;
    let step0 = solver.steps();
    let bar = if lp.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(1000);
        b.set_style(indicatif::ProgressStyle::with_template("{spinner} {prefix} [{elapsed_precise}] {bar:30} {msg}").unwrap());
        b.set_prefix(lp.label.clone());
        b
    };
    let stop;
    loop {
        solver.advance(lp.sample_every)?;
        events.extend(solver.take_break_events());
        let pos = solver.wall_positions()[lp.driven_wall];
        let travel = ((pos[0] - start[0]).powi(2) + (pos[1] - start[1]).powi(2)).sqrt();
        let f = probe.force(solver.wall_forces()[lp.driven_wall]);
        let disp = probe.displacement(solver, travel);
        let steps = solver.steps() - step0;
        let sys_time = solver.system_time();
        let fr = ramp(sys_time + 0.5 * dt_guess * lp.sample_every as f64);
        if fr != last_fr {
            solver.set_wall_velocity(lp.driven_wall, [lp.velocity[0] * fr, lp.velocity[1] * fr]);
            last_fr = fr;
        }
        curve.push(Sample {
            step: solver.steps(),
            time_s: sys_time,
            travel_m: travel,
            displacement_m: disp,
            force_n: f,
            broken: events.len(),
        });
        let k = curve.len() - 1;
        if !f.is_finite() {
            return Err(SolverError::BlowUp {
                step: solver.steps(),
                what: "the wall force is not finite".into(),
                cause: crate::solver::BLOW_UP_CAUSE.into(),
            });
        }
        if f > curve[peak_index].force_n {
            peak_index = k;
            pending_snapshot = true;
        }
        // snapshot at the peak, at most every 10 samples while the force rises
        if pending_snapshot && (k - last_snapshot >= 10 || f < curve[peak_index].force_n) {
            peak_system = solver.system().clone();
            last_snapshot = k;
            pending_snapshot = false;
        }
        if k % 200 == 0 {
            let sys = solver.system();
            let p = &sys.particles;
            let vmax = (0..p.len()).map(|i| p.vx[i].hypot(p.vy[i])).fold(0.0, f64::max);
            if vmax > lp.max_particle_speed_m_s {
                return Err(SolverError::BlowUp {
                    step: sys.step,
                    what: format!(
                        "a particle moves at {vmax:.3e} m/s (limit {:.3e}), particles are flying off",
                        lp.max_particle_speed_m_s
                    ),
                    cause: crate::solver::BLOW_UP_CAUSE.into(),
                });
            }
        }
        let peak = curve[peak_index].force_n;
        bar.set_position(((travel / lp.max_travel_m) * 1000.0) as u64);
        bar.set_message(format!("F {:.3e} N  peak {:.3e} N  broken {}  steps {}", f, peak, events.len(), steps));
        if peak > 0.0 && k > peak_index && f < lp.stop_force_fraction * peak && events.len() >= min_events {
            stop = StopReason::ForceDrop;
            break;
        }
        if travel >= lp.max_travel_m || speed == 0.0 {
            stop = StopReason::DisplacementCap;
            break;
        }
    }
    bar.finish_and_clear();
    solver.set_wall_velocity(lp.driven_wall, [0.0, 0.0]);
    let end_system = solver.system().clone();
    if peak_system.step < curve[peak_index].step && pending_snapshot {
        peak_system = end_system.clone();
    }
    Ok(LoadingRun {
        curve,
        events,
        peak_index,
        peak_system,
        end_system,
        stop,
        initial_bounds,
        steps: solver.steps() - step0,
        wall_seconds: t0.elapsed().as_secs_f64(),
    })
}
