//! Small numerical helpers of the diagnosis: weighted linear least squares with a Gaussian prior,
//! the chi-square distribution, AICc and seeded normal deviates.

/// Solves `A x = b` (A symmetric positive definite, n small) by Gaussian elimination with partial
/// pivoting; also returns the inverse of A. None when A is singular.
pub fn solve_with_inverse(a: &[Vec<f64>], b: &[f64]) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
    let n = b.len();
    let mut m: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let mut r = a[i].clone();
            r.extend((0..n).map(|j| if i == j { 1.0 } else { 0.0 }));
            r.push(b[i]);
            r
        })
        .collect();
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| m[i][c].abs().partial_cmp(&m[j][c].abs()).unwrap())?;
        if m[p][c].abs() < 1e-300 {
            return None;
        }
        m.swap(c, p);
        let d = m[c][c];
        for v in m[c].iter_mut() {
            *v /= d;
        }
        for r in 0..n {
            if r != c {
                let f = m[r][c];
                if f != 0.0 {
                    for k in 0..=2 * n {
                        m[r][k] -= f * m[c][k];
                    }
                }
            }
        }
    }
    let x = (0..n).map(|i| m[i][2 * n]).collect();
    let inv = (0..n).map(|i| m[i][n..2 * n].to_vec()).collect();
    Some((x, inv))
}

/// Weighted least squares with a zero-mean Gaussian prior on each unknown:
/// minimises sum_i ((A_i . x - y_i) / u_i)^2 + sum_j (x_j / prior_j)^2 over the rows in `rows`.
/// Returns x and its covariance.
pub fn lstsq(a: &[Vec<f64>], y: &[f64], u: &[f64], prior: &[f64], rows: &[usize]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let k = prior.len();
    if k == 0 {
        return (Vec::new(), Vec::new());
    }
    let mut n = vec![vec![0.0; k]; k];
    let mut g = vec![0.0; k];
    for &i in rows {
        let w = 1.0 / (u[i] * u[i]);
        for p in 0..k {
            g[p] += w * a[i][p] * y[i];
            for q in 0..k {
                n[p][q] += w * a[i][p] * a[i][q];
            }
        }
    }
    for p in 0..k {
        n[p][p] += 1.0 / (prior[p] * prior[p]);
    }
    solve_with_inverse(&n, &g).unwrap_or_else(|| (vec![0.0; k], vec![vec![0.0; k]; k]))
}

/// ln Gamma(x) (Lanczos, g = 7).
pub fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        return (std::f64::consts::PI / (std::f64::consts::PI * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Regularised upper incomplete gamma Q(s, x).
pub fn gamma_q(s: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let lg = ln_gamma(s);
    if x < s + 1.0 {
        // series for P
        let (mut sum, mut del, mut ap) = (1.0 / s, 1.0 / s, s);
        for _ in 0..1000 {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        1.0 - sum * (-x + s * x.ln() - lg).exp()
    } else {
        // continued fraction for Q (Lentz)
        let tiny = 1e-300;
        let mut b = x + 1.0 - s;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..1000 {
            let an = -(i as f64) * (i as f64 - s);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        (-x + s * x.ln() - lg).exp() * h
    }
}

/// P(chi^2_dof >= chi2): the chance that noise alone gives a chi-square at least this large.
pub fn chi2_p_value(chi2: f64, dof: usize) -> f64 {
    if dof == 0 {
        return f64::NAN;
    }
    gamma_q(dof as f64 / 2.0, chi2 / 2.0).clamp(0.0, 1.0)
}

/// AICc of a Gaussian fit with known sigmas: chi2 + 2k + 2k(k+1)/(n-k-1) (infinite when n <= k+1).
pub fn aicc(chi2: f64, n: usize, k: usize) -> f64 {
    let (n, kf) = (n as f64, k as f64);
    if n - kf - 1.0 <= 0.0 {
        return f64::INFINITY;
    }
    chi2 + 2.0 * kf + 2.0 * kf * (kf + 1.0) / (n - kf - 1.0)
}

/// Standard normal deviates from a seeded ChaCha8 stream (Box-Muller).
pub struct Normal {
    rng: rand_chacha::ChaCha8Rng,
    spare: Option<f64>,
}

impl Normal {
    pub fn new(seed: u64) -> Normal {
        use rand::SeedableRng;
        Normal {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            spare: None,
        }
    }
    pub fn sample(&mut self) -> f64 {
        use rand::Rng;
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1: f64 = 1.0 - self.rng.random::<f64>();
        let u2: f64 = self.rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let t = 2.0 * std::f64::consts::PI * u2;
        self.spare = Some(r * t.sin());
        r * t.cos()
    }
}

/// Weighted straight line y = a + b x: (b, se(b)). NaN when x does not vary.
pub fn weighted_slope(x: &[f64], y: &[f64], u: &[f64]) -> (f64, f64) {
    let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..x.len() {
        let w = 1.0 / (u[i] * u[i]);
        sw += w;
        sx += w * x[i];
        sy += w * y[i];
        sxx += w * x[i] * x[i];
        sxy += w * x[i] * y[i];
    }
    let d = sw * sxx - sx * sx;
    if x.len() < 2 || d.abs() < 1e-12 * sw * sxx.max(1e-300) {
        return (f64::NAN, f64::NAN);
    }
    ((sw * sxy - sx * sy) / d, (sw / d).sqrt())
}
