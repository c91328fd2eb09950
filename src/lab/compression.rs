//! Uniaxial compression between two rigid platens (Figure 6a): the top platen is driven down at
//! constant speed, the bottom one is fixed. Stress = platen force / (width b); strain = the
//! specimen's shortening read by a strain gauge on it ([`GaugeProbe`]) / initial height. UCS = peak
//! stress; E = secant modulus at 50% of the peak (Potyondy & Cundall 2004). The scene's strains of
//! the loading (`compression.max_strain`, `ramp_strain`, `drop_hold_strain`) are platen travel /
//! initial height, which includes the platen contacts' compliance: `strain_at_peak` is the gauge's,
//! `travel_at_peak_m` the platen's.

use super::{measure, run_loading, LoadingParams, LoadingRun, Probe};
use crate::solver::Solver;
use crate::state::{System, Wall, WallShape};
use serde::Serialize;

pub const TOP_PLATEN: usize = 0;
pub const BOTTOM_PLATEN: usize = 1;

/// Geometry of a compression test, m.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct CompressionGeometry {
    pub width_m: f64,
    pub height_m: f64,
    pub thickness_m: f64,
}

/// Adds the two platens touching the specimen's top and bottom.
pub fn add_platens(sys: &mut System, friction: f64) -> CompressionGeometry {
    let b = sys.bounds();
    let mk = |name: &str, py: f64, ny: f64| Wall {
        name: name.into(),
        shape: WallShape::Line {
            px: 0.5 * (b[0] + b[2]),
            py,
            nx: 0.0,
            ny,
        },
        vx: 0.0,
        vy: 0.0,
        friction,
    };
    sys.walls = vec![mk("top platen", b[3], -1.0), mk("bottom platen", b[1], 1.0)];
    CompressionGeometry {
        width_m: b[2] - b[0],
        height_m: b[3] - b[1],
        thickness_m: crate::physics::THICKNESS_M,
    }
}

/// Strain-gauge probe: the distance between the mean heights of the particles in a top band and
/// a bottom band (centres 3 to 7 mean radii from the specimen's top and bottom, clear of the
/// layer the platens load point by point), as an extensometer on the specimen would read
/// it, so that platen-contact compliance does not enter E. Its displacement is scaled to the
/// specimen height: `(shortening of the gauge length) * H / L_gauge`, so strain = displacement / H.
pub struct GaugeProbe {
    top: Vec<usize>,
    bottom: Vec<usize>,
    gauge0: f64,
    height: f64,
}

impl GaugeProbe {
    /// The probe of a block, or why the block is too small for one: its two bands must hold
    /// particles and must not overlap (a block at least 14 mean radii tall), so that the gauge
    /// length is positive.
    pub fn new(sys: &System, g: &CompressionGeometry) -> Result<GaugeProbe, String> {
        let p = &sys.particles;
        let b = sys.bounds();
        let rmean = p.radius.iter().sum::<f64>() / p.len().max(1) as f64;
        let too_small = |why: &str| {
            Err(format!(
                "the compression block is {:.4e} m tall, {:.1} mean radii ({rmean:.3e} m): {why}. Its strain gauge needs two disjoint bands of particles 3 to 7 mean radii inside its top and bottom faces, so a block at least 14 mean radii tall; make compression.height_m larger or specimen.mean_radius_m smaller",
                g.height_m,
                g.height_m / rmean
            ))
        };
        if !(rmean > 0.0) || b[3] - 7.0 * rmean < b[1] + 7.0 * rmean {
            return too_small("the gauge's bands overlap");
        }
        let top: Vec<usize> = (0..p.len()).filter(|&i| p.y[i] > b[3] - 7.0 * rmean && p.y[i] < b[3] - 3.0 * rmean).collect();
        let bottom: Vec<usize> = (0..p.len()).filter(|&i| p.y[i] < b[1] + 7.0 * rmean && p.y[i] > b[1] + 3.0 * rmean).collect();
        if top.is_empty() || bottom.is_empty() {
            return too_small("a band of the gauge holds no particle");
        }
        let mut gp = GaugeProbe {
            top,
            bottom,
            gauge0: 0.0,
            height: g.height_m,
        };
        gp.gauge0 = gp.gauge(sys);
        if !(gp.gauge0 > 0.0) {
            return too_small("the gauge length is not positive");
        }
        Ok(gp)
    }
    fn gauge(&self, sys: &System) -> f64 {
        let p = &sys.particles;
        let mean = |v: &[usize]| v.iter().map(|&i| p.y[i]).sum::<f64>() / v.len().max(1) as f64;
        mean(&self.top) - mean(&self.bottom)
    }
}

impl Probe for GaugeProbe {
    fn particles(&self) -> Vec<usize> {
        self.top.iter().chain(&self.bottom).copied().collect()
    }
    fn displacement(&mut self, pos: &[[f64; 2]], _travel: f64) -> f64 {
        let (top, bottom) = pos.split_at(self.top.len());
        let mean = |v: &[[f64; 2]]| v.iter().map(|q| q[1]).sum::<f64>() / v.len().max(1) as f64;
        (self.gauge0 - (mean(top) - mean(bottom))) * self.height / self.gauge0
    }
    fn force(&self, wf: [f64; 2]) -> f64 {
        wf[1]
    }
}

/// Results of a compression test.
#[derive(Debug, Clone, Serialize)]
pub struct CompressionResult {
    pub ucs_mpa: f64,
    pub e_gpa: f64,
    pub peak_force_n: f64,
    /// The gauge's strain at the peak.
    pub strain_at_peak: f64,
    /// The top platen's travel at the peak, m (the scene's cap `compression.max_strain` is in
    /// this travel / height).
    pub travel_at_peak_m: f64,
    pub e_definition: String,
    /// The specimen's measured size that the stress and strain are taken over (its bounding box
    /// at set-up), for plots that must agree with the UCS and E.
    pub geometry: CompressionGeometry,
}

/// The stress-strain curve as `curve.png` plots it: strain in %, stress in MPa, over the
/// specimen's measured size (`m.geometry`), so its peak is the UCS and its secant at 50% of the
/// peak the E (before any compliance) of [`evaluate`].
pub fn plot_points(run: &LoadingRun, m: &CompressionResult) -> (Vec<f64>, Vec<f64>) {
    let h = m.geometry.height_m;
    let area = m.geometry.width_m * m.geometry.thickness_m;
    let xs = run.curve.iter().map(|s| s.displacement_m / h * 100.0).collect();
    let ys = run.curve.iter().map(|s| s.force_n / area / 1e6).collect();
    (xs, ys)
}

pub fn evaluate(run: &LoadingRun, g: &CompressionGeometry, compliance_per_gpa: f64) -> CompressionResult {
    let area = g.width_m * g.thickness_m;
    let xs: Vec<f64> = run.curve.iter().map(|s| s.displacement_m / g.height_m).collect();
    let ys: Vec<f64> = run.curve.iter().map(|s| s.force_n / area).collect();
    let pk = &run.curve[run.peak_index];
    let e = measure::secant_at(&xs, &ys, run.peak_index, 0.5).map(|(e, _, _)| e / 1e9).unwrap_or(f64::NAN);
    CompressionResult {
        ucs_mpa: pk.force_n / area / 1e6,
        e_gpa: measure::apparent_modulus_gpa(e, compliance_per_gpa),
        peak_force_n: pk.force_n,
        strain_at_peak: pk.displacement_m / g.height_m,
        travel_at_peak_m: pk.travel_m,
        geometry: *g,
        e_definition: "secant modulus at 50% of the peak stress (pre-peak) of platen stress against specimen strain; strain from a gauge between the mean heights of two particle bands 3 to 7 mean radii inside the top and bottom faces".into(),
    }
}

pub fn run(
    solver: &mut dyn Solver,
    g: &CompressionGeometry,
    speed_m_s: f64,
    sample_every: u64,
    stop_fraction: f64,
    max_travel_m: f64,
    quiet: bool,
    label: &str,
) -> Result<LoadingRun, crate::lab::job::JobError> {
    let lp = LoadingParams::downward(TOP_PLATEN, speed_m_s, sample_every, stop_fraction, max_travel_m, quiet, label);
    let probe = GaugeProbe::new(solver.system(), g).map_err(crate::lab::job::JobError::Input)?;
    Ok(run_loading(solver, lp, Box::new(probe))?)
}
