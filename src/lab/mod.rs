//! The virtual laboratory: three-point bending and uniaxial compression as reusable procedures.
//!
//! Both tests share one loop ([`Loading`], driven by [`run_loading`] for one solver and by
//! [`run_loading_ensemble`] for many GPU ensemble members): advance K steps, read back the driven
//! wall's force and a few positions, record a curve sample, keep a snapshot at the peak, stop on
//! failure.

pub mod bending;
pub mod checkpoint;
pub mod compression;
pub mod job;
pub mod measure;
pub mod rate;

use crate::solver::gpu::GpuEnsemble;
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

/// Samples between the loading loop's checks of particle speed and energy (each downloads the
/// state on the GPU path).
const CHECK_EVERY_SAMPLES: usize = 200;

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
    /// The state at the peak and at the end (the state before loading when
    /// [`LoadingParams::snapshots`] is off).
    pub peak_system: System,
    pub end_system: System,
    pub stop: StopReason,
    /// The break events a force drop needed to count as the failure
    /// ([`LoadingParams::min_break_events`]).
    pub min_break_events: usize,
    /// The run reached its travel cap with the force still at or above the stop fraction of the
    /// peak: no failure within the cap, so its strength (the largest force reached) is a lower
    /// bound of the specimen's.
    pub no_failure_within_cap: bool,
    /// Bounding box of the specimen and walls before loading (xmin, ymin, xmax, ymax), m.
    pub initial_bounds: [f64; 4],
    pub steps: u64,
    pub wall_seconds: f64,
}

/// Work the driven wall has done on the specimen over a curve, J per unit thickness: the
/// probe's force along the loading direction integrated over the wall's travel (trapezoids
/// between the samples; the wall moves along that direction, the other walls stand still).
pub fn wall_work_j(curve: &[Sample]) -> f64 {
    curve
        .windows(2)
        .map(|w| 0.5 * (w[0].force_n + w[1].force_n) * (w[1].travel_m - w[0].travel_m))
        .sum()
}

/// The energy balance of a loading at one of its samples, J per unit thickness.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnergyAt {
    pub step: u64,
    /// Work of the driven wall up to this sample ([`wall_work_j`]).
    pub wall_work_j: f64,
    /// Kinetic energy and intact-bond strain energy ([`System::energy`]).
    pub kinetic_j: f64,
    pub bond_strain_j: f64,
}

/// [`EnergyAt`] the peak snapshot and at the end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnergyBalance {
    pub peak: Option<EnergyAt>,
    pub end: Option<EnergyAt>,
}

impl LoadingRun {
    /// The energy balance at the peak snapshot and at the end state (None where that state is not
    /// a sample of the curve; a run without snapshots keeps the state before loading for both,
    /// sample 0, with no work done). The kinetic share of the wall's work at the peak measures
    /// how quasi-static the test is.
    pub fn energy_balance(&self) -> EnergyBalance {
        let at = |sys: &System| {
            let k = self.curve.iter().position(|s| s.step == sys.step)?;
            let e = sys.energy();
            Some(EnergyAt {
                step: sys.step,
                wall_work_j: wall_work_j(&self.curve[..=k]),
                kinetic_j: e.kinetic_j,
                bond_strain_j: e.bond_strain_j,
            })
        };
        EnergyBalance {
            peak: at(&self.peak_system),
            end: at(&self.end_system),
        }
    }
}

/// Break events per bond across a bending beam's mid-span section that a failure needs (when
/// fewer than the fraction of all bonds): a crack through the beam breaks both parts of each bond
/// it crosses (contact and parallel bond) on a path longer than the straight section. The
/// failures measured broke more: 6.3 times the section's bonds on a quick CoX90-WC10 beam, 18 to
/// 25 times on the tests' 12 x 3 mm beams. At 1 the tests' small beams with a hidden weak WC
/// interface or porosity stopped at drops they would have recovered from (two diagnosis scenarios
/// named other causes); at 4 their guard is the fraction of all bonds, as before (docs/LAB.md).
pub const SECTION_EVENTS_PER_BOND: usize = 4;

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
    /// A force drop ends the test only once the force has stayed below the stop fraction of the
    /// peak over this much travel of the driven wall, m (0: at the first sample below it). A
    /// drop that recovers within it (a stiff additive cluster at a platen shedding its bonds,
    /// then the specimen loading on) is no failure; a drop that lasts gives the same peak, and
    /// so the same strength and modulus, as with 0, only a longer curve.
    pub drop_hold_travel_m: f64,
    /// A failure needs at least this many break events (an elastic transient is no failure)...
    pub min_broken: usize,
    /// ... and at least this fraction of the bond count (a local load drop, such as a stiff
    /// additive cluster at a platen shedding its contact bonds, is no failure of the specimen),
    /// both counted from the sample where the force first reached half the peak: bonds so weak
    /// that they break as the loading starts are no part of the failure.
    pub min_broken_fraction: f64,
    /// A bending test's mid-span x, m: there the failure is a crack through the beam's height,
    /// and the fraction above is capped at [`SECTION_EVENTS_PER_BOND`] times the number of bonds
    /// that cross the vertical line at this x in the specimen as loaded. A crack's bond count
    /// grows with the beam's height in particle diameters, the bond count with their square: 5%
    /// of a quick beam's 26,500 bonds is twice what its crack broke, so a broken quick beam ran
    /// on to the travel cap. `None` (compression): the fraction alone.
    pub section_x_m: Option<f64>,
    /// Speeds above this (m/s) mean particles are flying off.
    pub max_particle_speed_m_s: f64,
    /// The specimen's kinetic plus bond strain energy ([`System::energy`]) above this multiple
    /// of its energy at the start plus the work the driven wall has done on it means the energy
    /// is growing: a numerical instability, since damping, friction and breaking bonds only
    /// take energy out.
    pub max_energy_ratio: f64,
    /// Keep the state at the peak and at the end (for crack images and VTK). Off, the run's
    /// `peak_system` and `end_system` are the state before loading and no sample downloads the
    /// state for them: the calibration's jobs need only the curve, and a GPU ensemble then
    /// downloads the state only for the checks of particle speed and energy (every 200 samples)
    /// and for the energy check at each member's stop.
    pub snapshots: bool,
    pub quiet: bool,
    pub label: String,
}

impl LoadingParams {
    /// A wall driven straight down at `speed_m_s` with the lab defaults: the speed ramps up over
    /// the first 1% of the travel cap (see [`LoadingParams::with_ramp`]), a failure needs 10 break
    /// events and as many as 5% of the bonds since the force first reached half the peak, and
    /// particles faster than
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
            drop_hold_travel_m: 0.0,
            min_broken: 10,
            min_broken_fraction: 0.05,
            section_x_m: None,
            max_particle_speed_m_s: 1e3 * speed_m_s.max(1e-3) + 50.0,
            max_energy_ratio: 2.0,
            snapshots: true,
            quiet,
            label: label.into(),
        }
    }

    /// A bending test: the failure guard is capped at the bonds crossing the section at
    /// `mid_x_m` (see [`LoadingParams::section_x_m`]).
    pub fn with_section(mut self, mid_x_m: f64) -> LoadingParams {
        self.section_x_m = Some(mid_x_m);
        self
    }

    /// The break events a failure needs in `sys` (the specimen as loaded, before the first
    /// step): [`LoadingParams::min_broken`], and the fraction of the bond count, capped in
    /// bending at [`SECTION_EVENTS_PER_BOND`] times the bonds whose particles' centres lie on
    /// either side of the mid-span line (every bond counts, intact or not, so the count does not
    /// depend on the state).
    pub fn min_break_events(&self, sys: &crate::state::System) -> usize {
        let mut by_fraction = (self.min_broken_fraction * sys.bonds.len() as f64).ceil() as usize;
        if let Some(x) = self.section_x_m {
            let p = &sys.particles;
            let crossing = sys.bonds.iter().filter(|b| (p.x[b.i as usize] < x) != (p.x[b.j as usize] < x)).count();
            by_fraction = by_fraction.min(SECTION_EVENTS_PER_BOND * crossing);
        }
        self.min_broken.max(by_fraction)
    }

    /// The speed ramp over `ramp_travel_m` of travel; 0 keeps the default, 1% of the travel cap
    /// (the scenes' `bending.ramp_travel_m` and `compression.ramp_strain`).
    pub fn with_ramp(mut self, ramp_travel_m: f64) -> LoadingParams {
        if ramp_travel_m > 0.0 {
            self.ramp_travel_m = ramp_travel_m;
        }
        self
    }

    /// The travel over which a force drop has to last to end the test, m (the scenes'
    /// `bending.drop_hold_m` and `compression.drop_hold_strain`; 0: the first sample below the
    /// stop fraction ends it).
    pub fn with_drop_hold(mut self, drop_hold_travel_m: f64) -> LoadingParams {
        self.drop_hold_travel_m = drop_hold_travel_m;
        self
    }
}

/// Reads the test's displacement measure from the positions of a few particles (called at each
/// sample; the GPU path reads back only those, with the walls).
pub trait Probe {
    /// The particles the measure needs.
    fn particles(&self) -> Vec<usize>;
    /// The displacement from the positions of [`Probe::particles`], in that order.
    fn displacement(&mut self, positions: &[[f64; 2]], travel_m: f64) -> f64;
    /// Force along the loading direction from the driven wall's force vector.
    fn force(&self, wall_force: [f64; 2]) -> f64;
    /// The displacement read from a full state.
    fn displacement_in(&mut self, sys: &System, travel_m: f64) -> f64 {
        let pos = sys.particles.positions_of(&self.particles());
        self.displacement(&pos, travel_m)
    }
}

/// What the loading loop needs of a running specimen between two advances: a whole [`Solver`]
/// ([`SolverRig`]) or one member of a GPU ensemble ([`MemberRig`]), which the caller advances.
pub trait Rig {
    fn wall_forces(&mut self) -> Vec<[f64; 2]>;
    fn wall_positions(&mut self) -> Vec<[f64; 2]>;
    fn set_wall_velocity(&mut self, wall: usize, v: [f64; 2]);
    fn take_break_events(&mut self) -> Vec<BreakEvent>;
    fn system(&mut self) -> Result<&System, SolverError>;
    fn watch(&mut self, particles: &[usize]);
    fn positions_of(&mut self, particles: &[usize]) -> Result<Vec<[f64; 2]>, SolverError>;
    fn steps(&self) -> u64;
    fn system_time(&self) -> f64;
}

/// A [`Solver`] as a [`Rig`].
pub struct SolverRig<'a>(pub &'a mut dyn Solver);

impl Rig for SolverRig<'_> {
    fn wall_forces(&mut self) -> Vec<[f64; 2]> {
        self.0.wall_forces()
    }
    fn wall_positions(&mut self) -> Vec<[f64; 2]> {
        self.0.wall_positions()
    }
    fn set_wall_velocity(&mut self, wall: usize, v: [f64; 2]) {
        self.0.set_wall_velocity(wall, v)
    }
    fn take_break_events(&mut self) -> Vec<BreakEvent> {
        self.0.take_break_events()
    }
    fn system(&mut self) -> Result<&System, SolverError> {
        Ok(self.0.system())
    }
    fn watch(&mut self, particles: &[usize]) {
        self.0.watch(particles)
    }
    fn positions_of(&mut self, particles: &[usize]) -> Result<Vec<[f64; 2]>, SolverError> {
        Ok(self.0.positions_of(particles))
    }
    fn steps(&self) -> u64 {
        self.0.steps()
    }
    fn system_time(&self) -> f64 {
        self.0.system_time()
    }
}

/// Member `m` of a [`GpuEnsemble`] as a [`Rig`] (its state downloads once per sample for all
/// members).
pub struct MemberRig<'a> {
    pub ensemble: &'a mut GpuEnsemble,
    pub m: usize,
}

impl Rig for MemberRig<'_> {
    fn wall_forces(&mut self) -> Vec<[f64; 2]> {
        self.ensemble.wall_forces(self.m)
    }
    fn wall_positions(&mut self) -> Vec<[f64; 2]> {
        self.ensemble.wall_positions(self.m)
    }
    fn set_wall_velocity(&mut self, wall: usize, v: [f64; 2]) {
        self.ensemble.set_wall_velocity(self.m, wall, v)
    }
    fn take_break_events(&mut self) -> Vec<BreakEvent> {
        self.ensemble.take_break_events(self.m)
    }
    fn system(&mut self) -> Result<&System, SolverError> {
        self.ensemble.system(self.m)
    }
    fn watch(&mut self, particles: &[usize]) {
        self.ensemble.watch(self.m, particles)
    }
    fn positions_of(&mut self, particles: &[usize]) -> Result<Vec<[f64; 2]>, SolverError> {
        self.ensemble.positions_of(self.m, particles)
    }
    fn steps(&self) -> u64 {
        self.ensemble.engine.members[self.m].sys.step
    }
    fn system_time(&self) -> f64 {
        self.ensemble.engine.members[self.m].sys.time_s
    }
}

/// The loading loop of one specimen as a state machine: [`Loading::begin`], then after each
/// advance of `sample_every` steps [`Loading::sample`] until it returns a stop, then
/// [`Loading::finish`]. [`run_loading`] drives one solver with it, [`run_loading_ensemble`] many
/// ensemble members in the same dispatches.
pub struct Loading {
    lp: LoadingParams,
    probe: Box<dyn Probe>,
    watched: Vec<usize>,
    t0: std::time::Instant,
    start: [f64; 2],
    speed: f64,
    t_start: f64,
    ramp_time: f64,
    dt_guess: f64,
    last_fr: f64,
    curve: Vec<Sample>,
    events: Vec<BreakEvent>,
    peak_index: usize,
    peak_system: System,
    /// Kinetic plus bond strain energy at the start, J.
    energy0_j: f64,
    min_events: usize,
    initial_bounds: [f64; 4],
    last_snapshot: usize,
    pending_snapshot: bool,
    step0: u64,
    bar: indicatif::ProgressBar,
    /// Plain progress lines when stderr is not a terminal ([`crate::progress`]).
    log: crate::progress::LineLog,
    stop: Option<StopReason>,
    /// Wall seconds of the loading before this process took it up (a resumed run's earlier parts).
    prior_seconds: f64,
}

impl Loading {
    fn ramp(&self, t: f64) -> f64 {
        // linear ramp: v(t) = v t / T, travel during the ramp = v T / 2 = ramp_travel
        if self.ramp_time > 0.0 {
            ((t - self.t_start) / self.ramp_time).clamp(0.0, 1.0)
        } else {
            1.0
        }
    }

    /// Starts the driven wall (at the first point of its speed ramp) and records sample 0.
    pub fn begin(rig: &mut dyn Rig, lp: LoadingParams, probe: Box<dyn Probe>) -> Result<Loading, SolverError> {
        let t0 = std::time::Instant::now();
        let start = rig.wall_positions()[lp.driven_wall];
        let speed = (lp.velocity[0].powi(2) + lp.velocity[1].powi(2)).sqrt();
        let t_start = rig.system_time();
        let ramp_time = if speed > 0.0 { 2.0 * lp.ramp_travel_m / speed } else { 0.0 };
        let peak_system = rig.system()?.clone();
        let dt_guess = peak_system.settings.dt_s;
        let min_events = lp.min_break_events(&peak_system);
        let initial_bounds = crate::render::scene_bounds(&peak_system);
        let watched = probe.particles();
        rig.watch(&watched);
        let bar = if lp.quiet {
            indicatif::ProgressBar::hidden()
        } else {
            let b = indicatif::ProgressBar::new(1000);
            b.set_style(indicatif::ProgressStyle::with_template("{spinner} {prefix} [{elapsed_precise}] {bar:30} {msg}").unwrap());
            b.set_prefix(lp.label.clone());
            b
        };
        let log = crate::progress::LineLog::new(lp.quiet);
        let mut l = Loading {
            t0,
            start,
            speed,
            t_start,
            ramp_time,
            dt_guess,
            last_fr: 0.0,
            curve: vec![Sample {
                step: rig.steps(),
                time_s: 0.0,
                travel_m: 0.0,
                displacement_m: 0.0,
                force_n: 0.0,
                broken: 0,
            }],
            events: Vec::new(),
            peak_index: 0,
            energy0_j: peak_system.energy().total_j(),
            peak_system,
            min_events,
            initial_bounds,
            last_snapshot: 0,
            pending_snapshot: false,
            step0: rig.steps(),
            bar,
            log,
            stop: None,
            prior_seconds: 0.0,
            probe,
            watched,
            lp,
        };
        l.last_fr = l.ramp(t_start + 0.5 * dt_guess * l.lp.sample_every as f64);
        rig.set_wall_velocity(l.lp.driven_wall, [l.lp.velocity[0] * l.last_fr, l.lp.velocity[1] * l.last_fr]);
        Ok(l)
    }

    /// The loop's state between samples, for a checkpoint ([`checkpoint`]).
    pub fn state(&self) -> checkpoint::LoadingState {
        checkpoint::LoadingState {
            curve: self.curve.clone(),
            events: self.events.clone(),
            peak_index: self.peak_index,
            peak_system: checkpoint::SystemState::capture(&self.peak_system),
            last_snapshot: self.last_snapshot,
            pending_snapshot: self.pending_snapshot,
            last_fr: self.last_fr,
            loading_seconds: self.prior_seconds + self.t0.elapsed().as_secs_f64(),
        }
    }

    /// Puts back [`Loading::state`] of this run into a loop begun on the same prepared system
    /// before loading (so the energy at the start is the uninterrupted run's); the solver's state
    /// is put back separately ([`checkpoint`]).
    pub fn restore(&mut self, st: checkpoint::LoadingState) -> Result<(), String> {
        if st.peak_index >= st.curve.len() || st.last_snapshot >= st.curve.len() {
            return Err("the loop's peak or snapshot is not a sample of its curve".into());
        }
        st.peak_system.apply(&mut self.peak_system)?;
        self.curve = st.curve;
        self.events = st.events;
        self.peak_index = st.peak_index;
        self.last_snapshot = st.last_snapshot;
        self.pending_snapshot = st.pending_snapshot;
        self.last_fr = st.last_fr;
        self.prior_seconds = st.loading_seconds;
        self.t0 = std::time::Instant::now();
        Ok(())
    }

    /// Ends the loop without a result (an interrupted run: its checkpoint goes on).
    pub fn abandon(self) {
        self.bar.finish_and_clear();
    }

    /// A progress line now (when stderr is not a terminal, [`crate::progress`]), such as a
    /// checkpoint written.
    pub fn note(&mut self, text: &str) {
        self.log.line(&format!("{}: {text}", self.lp.label));
    }

    /// Steps between samples.
    pub fn sample_every(&self) -> u64 {
        self.lp.sample_every
    }

    /// The stop, once reached.
    pub fn stopped(&self) -> Option<StopReason> {
        self.stop
    }

    /// Reads one sample after an advance; returns the stop once the run is over (force drop after
    /// the peak, or the displacement cap), and errors on a blow-up.
    pub fn sample(&mut self, rig: &mut dyn Rig) -> Result<Option<StopReason>, SolverError> {
        let lp = &self.lp;
        self.events.extend(rig.take_break_events());
        let pos = rig.wall_positions()[lp.driven_wall];
        let travel = ((pos[0] - self.start[0]).powi(2) + (pos[1] - self.start[1]).powi(2)).sqrt();
        let f = self.probe.force(rig.wall_forces()[lp.driven_wall]);
        let disp = self.probe.displacement(&rig.positions_of(&self.watched)?, travel);
        let steps = rig.steps() - self.step0;
        let sys_time = rig.system_time();
        let fr = self.ramp(sys_time + 0.5 * self.dt_guess * lp.sample_every as f64);
        if fr != self.last_fr {
            rig.set_wall_velocity(lp.driven_wall, [lp.velocity[0] * fr, lp.velocity[1] * fr]);
            self.last_fr = fr;
        }
        self.curve.push(Sample {
            step: rig.steps(),
            time_s: sys_time,
            travel_m: travel,
            displacement_m: disp,
            force_n: f,
            broken: self.events.len(),
        });
        let k = self.curve.len() - 1;
        if !f.is_finite() {
            return Err(SolverError::BlowUp {
                step: rig.steps(),
                what: "the wall force is not finite".into(),
                cause: crate::solver::BLOW_UP_CAUSE.into(),
            });
        }
        if f > self.curve[self.peak_index].force_n {
            self.peak_index = k;
            self.pending_snapshot = true;
        }
        // snapshot at the peak, at most every 10 samples while the force rises
        if lp.snapshots && self.pending_snapshot && (k - self.last_snapshot >= 10 || f < self.curve[self.peak_index].force_n) {
            self.peak_system = rig.system()?.clone();
            self.last_snapshot = k;
            self.pending_snapshot = false;
        }
        if k.is_multiple_of(CHECK_EVERY_SAMPLES) {
            self.check_energy(rig)?;
            let sys = rig.system()?;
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
        let peak = self.curve[self.peak_index].force_n;
        let broken = self.events.len();
        self.log.tick(|| {
            format!(
                "{}: {steps} steps, travel {:.4} mm of {:.4}, F {f:.4e} N, peak {peak:.4e} N, {broken} broken bonds",
                lp.label,
                travel * 1e3,
                lp.max_travel_m * 1e3
            )
        });
        self.bar.set_position(((travel / lp.max_travel_m) * 1000.0) as u64);
        self.bar
            .set_message(format!("F {:.3e} N  peak {:.3e} N  broken {}  steps {}", f, peak, self.events.len(), steps));
        if peak > 0.0
            && k > self.peak_index
            && f < lp.stop_force_fraction * peak
            // the total bounds the count since half the peak, which scans the curve: test it first
            && self.events.len() >= self.min_events
            && self.breaks_since_half_peak(k) >= self.min_events
            && travel - self.drop_start_travel(k) >= lp.drop_hold_travel_m
        {
            self.stop = Some(StopReason::ForceDrop);
        } else if travel >= lp.max_travel_m || self.speed == 0.0 {
            self.stop = Some(StopReason::DisplacementCap);
        }
        if self.stop.is_some() && !k.is_multiple_of(CHECK_EVERY_SAMPLES) {
            // a blow-up can break bonds and drop the force like a failure: no stop without the
            // check (the periodic checks above had it on this sample)
            self.check_energy(rig)?;
        }
        Ok(self.stop)
    }

    /// The energy balance: the specimen's kinetic plus bond strain energy may not exceed
    /// [`LoadingParams::max_energy_ratio`] x (its energy at the start + the driven wall's work).
    /// In the lab runs measured the ratio stays below 0.9 (the rest is in unbonded and wall
    /// contacts, or was dissipated).
    fn check_energy(&self, rig: &mut dyn Rig) -> Result<(), SolverError> {
        // the driven wall's work so far, read off the curve: a resumed run's is the uninterrupted run's
        let work = wall_work_j(&self.curve);
        // nothing to compare with before the wall has done work (the other checks still stand),
        // and no check where it is switched off
        if !(work > 0.0 && self.lp.max_energy_ratio.is_finite()) {
            return Ok(());
        }
        let budget = self.energy0_j + work;
        let sys = rig.system()?;
        let e = sys.energy();
        if e.total_j() <= self.lp.max_energy_ratio * budget {
            return Ok(());
        }
        Err(SolverError::BlowUp {
            step: sys.step,
            what: format!(
                "the specimen's energy is growing: kinetic {:.3e} J plus bond strain {:.3e} J is {:.3e} times the energy put in (at the start {:.3e} J, work of the driven wall {:.3e} J; limit {})",
                e.kinetic_j,
                e.bond_strain_j,
                e.total_j() / budget,
                self.energy0_j,
                work,
                self.lp.max_energy_ratio
            ),
            cause: crate::solver::BLOW_UP_CAUSE.into(),
        })
    }

    /// Travel of the driven wall at the first sample of the present drop: the samples from there
    /// to `k` are all below the stop fraction of the peak (read off the curve, so a resumed run
    /// decides as an uninterrupted one).
    fn drop_start_travel(&self, k: usize) -> f64 {
        let limit = self.lp.stop_force_fraction * self.curve[self.peak_index].force_n;
        let mut j = k;
        while j > self.peak_index + 1 && self.curve[j - 1].force_n < limit {
            j -= 1;
        }
        self.curve[j].travel_m
    }

    /// Break events from the sample where the force first reached half the present peak to
    /// sample `k`: the breaks on the way up to the peak and after it, not those of bonds that
    /// went as the loading started (read off the curve's running count of breaks).
    fn breaks_since_half_peak(&self, k: usize) -> usize {
        let half = 0.5 * self.curve[self.peak_index].force_n;
        let k0 = self.curve.iter().position(|s| s.force_n >= half).unwrap_or(self.peak_index);
        let before = if k0 == 0 { 0 } else { self.curve[k0 - 1].broken };
        self.curve[k].broken - before
    }

    /// Stops the driven wall and returns the run (call after [`Loading::sample`] returned a stop).
    pub fn finish(mut self, rig: &mut dyn Rig) -> Result<LoadingRun, SolverError> {
        self.bar.finish_and_clear();
        if self.log.enabled() {
            let last = self.curve.last().expect("sample 0");
            let why = match self.stop {
                Some(StopReason::ForceDrop) => "the force dropped after the peak",
                Some(StopReason::DisplacementCap) | None => "the travel cap",
            };
            self.log.line(&format!(
                "{}: stopped at {} steps ({why}), peak {:.4e} N, {} broken bonds",
                self.lp.label,
                last.step - self.step0,
                self.curve[self.peak_index].force_n,
                self.events.len()
            ));
        }
        rig.set_wall_velocity(self.lp.driven_wall, [0.0, 0.0]);
        let end_system = if self.lp.snapshots { rig.system()?.clone() } else { self.peak_system.clone() };
        if self.lp.snapshots && self.peak_system.step < self.curve[self.peak_index].step && self.pending_snapshot {
            self.peak_system = end_system.clone();
        }
        let no_failure_within_cap = self.stop != Some(StopReason::ForceDrop)
            && self.curve.last().expect("sample 0").force_n >= self.lp.stop_force_fraction * self.curve[self.peak_index].force_n;
        Ok(LoadingRun {
            curve: self.curve,
            events: self.events,
            peak_index: self.peak_index,
            peak_system: self.peak_system,
            end_system,
            stop: self.stop.unwrap_or(StopReason::DisplacementCap),
            min_break_events: self.min_events,
            no_failure_within_cap,
            initial_bounds: self.initial_bounds,
            steps: rig.steps() - self.step0,
            wall_seconds: self.prior_seconds + self.t0.elapsed().as_secs_f64(),
        })
    }
}

/// Runs a displacement-controlled loading to failure.
pub fn run_loading(solver: &mut dyn Solver, lp: LoadingParams, probe: Box<dyn Probe>) -> Result<LoadingRun, SolverError> {
    let mut l = Loading::begin(&mut SolverRig(solver), lp, probe)?;
    loop {
        solver.advance(l.sample_every())?;
        if l.sample(&mut SolverRig(solver))?.is_some() {
            break;
        }
    }
    l.finish(&mut SolverRig(solver))
}

/// Runs the loadings of all members of an ensemble together: every member advances in the same
/// dispatches, each with its own loop state, walls and stop. A member that has stopped is frozen
/// (`GpuEnsemble::freeze`: its walls halted, its kernels' threads return at once) while the
/// others go on. All loadings must sample at the same interval. Returns one result per member: a
/// member's own blow-up (in its loop's checks or on the device, which names the member) or
/// contact-slot overflow is that member's error alone, and only an error of the device itself
/// ends all members still running. `wall_seconds` of each run is the whole ensemble's wall time.
pub fn run_loading_ensemble(ensemble: &mut GpuEnsemble, loadings: Vec<(LoadingParams, Box<dyn Probe>)>) -> Vec<Result<LoadingRun, SolverError>> {
    assert_eq!(loadings.len(), ensemble.len(), "one loading per ensemble member");
    let Some(every) = loadings.first().map(|l| l.0.sample_every) else {
        return Vec::new();
    };
    assert!(loadings.iter().all(|l| l.0.sample_every == every), "ensemble loadings must share sample_every");
    let t0 = std::time::Instant::now();
    let mut states: Vec<Option<Result<Loading, SolverError>>> = Vec::new();
    for (m, (lp, probe)) in loadings.into_iter().enumerate() {
        states.push(Some(Loading::begin(&mut MemberRig { ensemble: &mut *ensemble, m }, lp, probe)));
    }
    let mut done: Vec<Option<Result<LoadingRun, SolverError>>> = (0..states.len()).map(|_| None).collect();
    // a member whose begin failed ends at once, and rests
    for (m, st) in states.iter_mut().enumerate() {
        if matches!(st, Some(Err(_))) {
            if let Some(Err(e)) = st.take() {
                done[m] = Some(Err(e));
                ensemble.freeze(m);
            }
        }
    }
    while states.iter().any(|s| s.is_some()) {
        if let Err(e) = ensemble.advance(every) {
            // the device's error: every member still running stops with it
            let text = e.to_string();
            for (m, st) in states.iter_mut().enumerate() {
                if st.take().is_some() {
                    done[m] = Some(Err(SolverError::Gpu(format!("in an ensemble of {} members: {text}", done.len()))));
                }
            }
            break;
        }
        for m in 0..states.len() {
            let Some(Ok(l)) = states[m].as_mut() else { continue };
            // a member's own blow-up or overflow ends that member alone (the device froze it)
            if let Some(e) = ensemble.take_failure(m) {
                states[m] = None;
                done[m] = Some(Err(match e {
                    SolverError::BlowUp { step, what, cause } => SolverError::BlowUp {
                        step,
                        what: format!("member {m} of an ensemble of {}: {what}", done.len()),
                        cause,
                    },
                    other => other,
                }));
                continue;
            }
            let wall = l.lp.driven_wall;
            match l.sample(&mut MemberRig { ensemble: &mut *ensemble, m }) {
                Ok(None) => {}
                Ok(Some(_)) => {
                    let Some(Ok(l)) = states[m].take() else { unreachable!() };
                    done[m] = Some(l.finish(&mut MemberRig { ensemble: &mut *ensemble, m }));
                    if ensemble.engine.opts.rest_stopped {
                        ensemble.freeze(m);
                    }
                }
                Err(e) => {
                    states[m] = None;
                    ensemble.set_wall_velocity(m, wall, [0.0, 0.0]);
                    if ensemble.engine.opts.rest_stopped {
                        ensemble.freeze(m);
                    }
                    done[m] = Some(Err(e));
                }
            }
        }
    }
    let wall = t0.elapsed().as_secs_f64();
    done.into_iter()
        .map(|d| {
            d.expect("every member ends").map(|mut r| {
                r.wall_seconds = wall;
                r
            })
        })
        .collect()
}
