//! Three-point bending (paper Section 3.3, Figure 6b): a 30 x 6 mm beam on two supporting rollers
//! 25 mm apart, loaded at mid-span by a third roller driven down at constant speed.
//!
//! Deflection is measured on the specimen, not from roller travel: the mean vertical displacement
//! of the bottom-fibre particles at mid-span minus that of the bottom-fibre particles above the
//! supports, so that indentation at the rollers does not enter the modulus. Roller travel is
//! recorded beside it in the curve.

use super::{measure, LoadingRun, Probe};
use crate::state::{System, Wall, WallShape};
use serde::Serialize;

/// Wall indices of the bending set-up.
pub const LOAD_ROLLER: usize = 0;
pub const LEFT_SUPPORT: usize = 1;
pub const RIGHT_SUPPORT: usize = 2;

/// Geometry of a bending test, m.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BendingGeometry {
    pub span_m: f64,
    pub height_m: f64,
    pub thickness_m: f64,
    pub roller_radius_m: f64,
    pub mid_x_m: f64,
    /// Mean particle centre x at set-up, m: the reference of the beam's lateral shift.
    pub mean_x_m: f64,
}

/// Mean particle centre x of a system, m: where the beam is along the rollers' line.
pub fn mean_x(sys: &System) -> f64 {
    let p = &sys.particles;
    p.x.iter().sum::<f64>() / p.len().max(1) as f64
}

/// Adds the three rollers to a specimen lying in [0, length] x [0, height].
pub fn add_rollers(sys: &mut System, span: f64, roller_r: f64, friction: f64) -> BendingGeometry {
    let b = sys.bounds();
    let mid = 0.5 * (b[0] + b[2]);
    let p = &sys.particles;
    // place each roller touching the nearest particle surface below/above its x
    let touch = |x0: f64, below: bool| -> f64 {
        let mut best = if below { f64::INFINITY } else { f64::NEG_INFINITY };
        for i in 0..p.len() {
            let dx = p.x[i] - x0;
            let rr = roller_r + p.radius[i];
            if dx.abs() < rr {
                let dy = (rr * rr - dx * dx).sqrt();
                if below {
                    best = best.min(p.y[i] - dy);
                } else {
                    best = best.max(p.y[i] + dy);
                }
            }
        }
        best
    };
    let mk = |name: &str, cx: f64, cy: f64| Wall {
        name: name.into(),
        shape: WallShape::Circle { cx, cy, radius: roller_r },
        vx: 0.0,
        vy: 0.0,
        friction,
    };
    let top = touch(mid, false);
    let left = touch(mid - 0.5 * span, true);
    let right = touch(mid + 0.5 * span, true);
    sys.walls = vec![
        mk("loading roller", mid, top),
        mk("left support", mid - 0.5 * span, left),
        mk("right support", mid + 0.5 * span, right),
    ];
    BendingGeometry {
        span_m: span,
        height_m: b[3] - b[1],
        thickness_m: crate::physics::THICKNESS_M,
        roller_radius_m: roller_r,
        mid_x_m: mid,
        mean_x_m: mean_x(sys),
    }
}

/// Deflection probe: bottom-fibre particles at mid-span and above the supports.
pub struct BendingProbe {
    mid: Vec<usize>,
    supports: Vec<usize>,
    y0_mid: f64,
    y0_sup: f64,
}

impl BendingProbe {
    pub fn new(sys: &System, g: &BendingGeometry) -> BendingProbe {
        let p = &sys.particles;
        let b = sys.bounds();
        let rmean = p.radius.iter().sum::<f64>() / p.len().max(1) as f64;
        let band = 2.5 * rmean;
        let pick = |xc: f64| -> Vec<usize> {
            (0..p.len())
                .filter(|&i| (p.x[i] - xc).abs() < band && p.y[i] - p.radius[i] < b[1] + 1.5 * rmean)
                .collect()
        };
        let mid = pick(g.mid_x_m);
        let mut supports = pick(g.mid_x_m - 0.5 * g.span_m);
        supports.extend(pick(g.mid_x_m + 0.5 * g.span_m));
        let mean = |v: &[usize]| v.iter().map(|&i| p.y[i]).sum::<f64>() / v.len().max(1) as f64;
        BendingProbe {
            y0_mid: mean(&mid),
            y0_sup: mean(&supports),
            mid,
            supports,
        }
    }
}

impl Probe for BendingProbe {
    fn particles(&self) -> Vec<usize> {
        self.mid.iter().chain(&self.supports).copied().collect()
    }
    fn displacement(&mut self, pos: &[[f64; 2]], _travel: f64) -> f64 {
        let (mid, sup) = pos.split_at(self.mid.len());
        let mean = |v: &[[f64; 2]]| v.iter().map(|q| q[1]).sum::<f64>() / v.len().max(1) as f64;
        (self.y0_mid - mean(mid)) - (self.y0_sup - mean(sup))
    }
    fn force(&self, wf: [f64; 2]) -> f64 {
        wf[1]
    }
}

/// Results of a bending test.
#[derive(Debug, Clone, Serialize)]
pub struct BendingResult {
    pub trs_mpa: f64,
    pub e_gpa: f64,
    pub peak_force_n: f64,
    pub deflection_at_peak_m: f64,
    pub travel_at_peak_m: f64,
    /// How far the beam has slid sideways on the rollers by the peak snapshot, m (the mean
    /// particle x there minus at set-up; positive to +x). Frictionless rollers leave the beam
    /// free to slide; a friction at the loading roller pins it (`bending.load_roller_friction`,
    /// docs/LAB.md, "The beam slides on frictionless rollers"). None in a run without snapshots.
    pub lateral_shift_at_peak_m: Option<f64>,
    pub slope_fit: Option<measure::LineFit>,
    pub e_definition: String,
    pub deflection_definition: String,
}

/// Evaluates a finished run. `e_fit_window_n` fits E over the pre-peak samples between two
/// forces (N) instead of the default window.
pub fn evaluate(run: &LoadingRun, g: &BendingGeometry, compliance_per_gpa: f64, e_fit_window_n: Option<[f64; 2]>) -> BendingResult {
    let xs: Vec<f64> = run.curve.iter().map(|s| s.displacement_m).collect();
    let ys: Vec<f64> = run.curve.iter().map(|s| s.force_n).collect();
    let pk = &run.curve[run.peak_index];
    // the linear part ends where bonds start to break: fit between 10% and 60% of the force at
    // the first break (before the peak); a curve without such a part falls back to 10-50% of
    // the peak force
    let broke = run.curve.iter().position(|s| s.broken > 0).filter(|&k| k <= run.peak_index);
    let first_break = broke.unwrap_or(run.peak_index);
    let (fit, e_definition) = match e_fit_window_n {
        Some([lo, hi]) => {
            let fit = measure::fit_between(&xs, &ys, run.peak_index, lo, hi);
            let text = format!(
                "E = L^3 m / (4 b h^3), m = least-squares slope of force against mid-span deflection over the pre-peak samples between {lo:.4e} N and {hi:.4e} N (the scene's bending.e_fit_from_n and e_fit_to_n){}",
                if fit.is_none() { ": fewer than 3 samples in that window, E is not measured" } else { "" }
            );
            (fit, text)
        }
        None => match measure::fit_pre_peak(&xs, &ys, first_break, 0.1, 0.6) {
            Some(f) if broke.is_some() => (Some(f), format!("E = L^3 m / (4 b h^3), m = least-squares slope of force against mid-span deflection over the linear part before the first bond break: samples between 10% and 60% of the force at the first break ({:.4e} N)", ys[first_break])),
            Some(f) => (Some(f), format!("E = L^3 m / (4 b h^3), m = least-squares slope of force against mid-span deflection over the samples between 10% and 60% of the peak force ({:.4e} N; no bond broke by the peak)", ys[first_break])),
            None => (
                measure::fit_pre_peak(&xs, &ys, run.peak_index, 0.1, 0.5),
                "E = L^3 m / (4 b h^3), m = least-squares slope of force against mid-span deflection over the pre-peak samples between 10% and 50% of the peak force (no linear part before the first break was resolved)".to_string(),
            ),
        },
    };
    let e = fit
        .map(|f| measure::bending_modulus_pa(f.slope, g.span_m, g.thickness_m, g.height_m) / 1e9)
        .unwrap_or(f64::NAN);
    BendingResult {
        trs_mpa: measure::trs_pa(pk.force_n, g.span_m, g.thickness_m, g.height_m) / 1e6,
        e_gpa: measure::apparent_modulus_gpa(e, compliance_per_gpa),
        peak_force_n: pk.force_n,
        deflection_at_peak_m: pk.displacement_m,
        travel_at_peak_m: pk.travel_m,
        lateral_shift_at_peak_m: (run.peak_system.step != run.curve[0].step).then(|| mean_x(&run.peak_system) - g.mean_x_m),
        slope_fit: fit,
        e_definition,
        deflection_definition: "mid-span bottom-fibre deflection relative to the bottom fibre above the supports (mean of particles within 2.5 mean radii)"
            .into(),
    }
}
