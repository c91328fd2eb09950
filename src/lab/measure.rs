//! Measurements from load curves: TRS, UCS and moduli.

use serde::Serialize;

/// Transverse rupture strength of three-point bending, Pa: `TRS = 3 F L / (2 b h^2)`.
pub fn trs_pa(force_n: f64, span_m: f64, thickness_m: f64, height_m: f64) -> f64 {
    3.0 * force_n * span_m / (2.0 * thickness_m * height_m * height_m)
}

/// Bending modulus from the force-deflection slope m (N/m), Pa: `E = L^3 m / (4 b h^3)`.
pub fn bending_modulus_pa(slope_n_m: f64, span_m: f64, thickness_m: f64, height_m: f64) -> f64 {
    span_m.powi(3) * slope_n_m / (4.0 * thickness_m * height_m.powi(3))
}

/// A least-squares line fit over part of a curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LineFit {
    pub slope: f64,
    pub intercept: f64,
    /// Range of the fit, as fractions of the reference force (the force at the sample the fit
    /// ends at: the first bond break or the peak).
    pub from_fraction: f64,
    pub to_fraction: f64,
    /// The same range in force, N: the fitted samples have `from_force_n <= y <= to_force_n`.
    pub from_force_n: f64,
    pub to_force_n: f64,
    pub points: usize,
    /// First and last x of the fitted points.
    pub x_from: f64,
    pub x_to: f64,
}

/// Fits y = a x + b over the pre-peak samples whose y lies between `lo` and `hi` times the peak.
pub fn fit_pre_peak(xs: &[f64], ys: &[f64], peak_index: usize, lo: f64, hi: f64) -> Option<LineFit> {
    let peak = ys[peak_index];
    fit_between(xs, ys, peak_index, lo * peak, hi * peak).map(|f| LineFit {
        from_fraction: lo,
        to_fraction: hi,
        ..f
    })
}

/// Fits y = a x + b over the samples up to `end_index` whose y lies in `[lo_y, hi_y]` (a window
/// in force); the fractions it reports are those of `ys[end_index]`.
pub fn fit_between(xs: &[f64], ys: &[f64], end_index: usize, lo_y: f64, hi_y: f64) -> Option<LineFit> {
    let pts: Vec<(f64, f64)> = (0..=end_index).filter(|&k| ys[k] >= lo_y && ys[k] <= hi_y).map(|k| (xs[k], ys[k])).collect();
    if pts.len() < 3 {
        return None;
    }
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let (sxx, sxy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + (p.0 - mx).powi(2), a.1 + (p.0 - mx) * (p.1 - my)));
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let reference = ys[end_index];
    let fraction = |y: f64| if reference > 0.0 { y / reference } else { f64::NAN };
    Some(LineFit {
        slope,
        intercept: my - slope * mx,
        from_fraction: fraction(lo_y),
        to_fraction: fraction(hi_y),
        from_force_n: lo_y,
        to_force_n: hi_y,
        points: pts.len(),
        x_from: pts[0].0,
        x_to: pts[pts.len() - 1].0,
    })
}

/// Secant modulus at a fraction of the peak on the rising branch: y/x at the first sample where
/// y reaches `fraction * peak` (linearly interpolated).
pub fn secant_at(xs: &[f64], ys: &[f64], peak_index: usize, fraction: f64) -> Option<(f64, f64, f64)> {
    let target = fraction * ys[peak_index];
    for k in 1..=peak_index {
        if ys[k] >= target {
            let t = (target - ys[k - 1]) / (ys[k] - ys[k - 1]);
            let x = xs[k - 1] + t * (xs[k] - xs[k - 1]);
            if x > 0.0 {
                return Some((target / x, x, target));
            }
        }
    }
    None
}

/// Apparent modulus with a load-train compliance c (1/GPa): `1/E_app = 1/E + c`
/// (the `machine-compliance` extension; c = 0 returns E).
pub fn apparent_modulus_gpa(e_gpa: f64, compliance_per_gpa: f64) -> f64 {
    if compliance_per_gpa <= 0.0 {
        e_gpa
    } else {
        1.0 / (1.0 / e_gpa + compliance_per_gpa)
    }
}

/// Mean and seed spread of one simulated property.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PropStats {
    pub mean: f64,
    /// Sample standard deviation over the seeds (0 with one seed).
    pub seed_std: f64,
    /// Standard error of the mean, seed_std / sqrt(n).
    pub std_error: f64,
    pub values: Vec<f64>,
}

impl PropStats {
    pub fn from_values(values: Vec<f64>) -> PropStats {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n.max(1.0);
        let var = if values.len() > 1 {
            values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)
        } else {
            0.0
        };
        let sd = var.sqrt();
        PropStats {
            mean,
            seed_std: sd,
            std_error: sd / n.max(1.0).sqrt(),
            values,
        }
    }
}
