//! Small numerical helpers of the diagnosis: weighted linear least squares with a Gaussian prior,
//! the chi-square distribution, AICc and seeded normal deviates.

/// Solves `A x = b` (A symmetric positive definite, n small) by Gaussian elimination with partial
/// pivoting; also returns the inverse of A. None when A is singular or holds a value that is not
/// finite.
pub fn solve_with_inverse(a: &[Vec<f64>], b: &[f64]) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
    let n = b.len();
    if a.iter().flatten().chain(b).any(|v| !v.is_finite()) {
        return None;
    }
    let mut m: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let mut r = a[i].clone();
            r.extend((0..n).map(|j| if i == j { 1.0 } else { 0.0 }));
            r.push(b[i]);
            r
        })
        .collect();
    for c in 0..n {
        let p = (c..n).max_by(|&i, &j| m[i][c].abs().total_cmp(&m[j][c].abs()))?;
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
    solve_or_null(&n, &g)
}

/// The normal equations' solution, or where they are singular the null fit (x = 0, covariance 0);
/// where they hold a value that is not finite (a NaN value or Jacobian entry), NaN throughout, so
/// the fit reads as failed instead of as a null fit of no uncertainty.
fn solve_or_null(n: &[Vec<f64>], g: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let k = g.len();
    solve_with_inverse(n, g).unwrap_or_else(|| {
        // None: singular, or (checked again only here) a value that is not finite
        let fill = if n.iter().flatten().chain(g).all(|v| v.is_finite()) { 0.0 } else { f64::NAN };
        (vec![fill; k], vec![vec![fill; k]; k])
    })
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

/// Akaike weights `exp(-(AICc_i - AICc_min) / 2) / sum`, one per model; all 0 where no model has
/// a finite AICc (every fit has n <= k + 1, so none can be compared), instead of the NaN of
/// `inf - inf`. A model of infinite or NaN AICc (a fit that failed) beside finite ones gets weight
/// 0 and leaves the others' weights as they would be without it.
pub fn akaike_weights(aicc: &[f64]) -> Vec<f64> {
    let a: Vec<f64> = aicc.iter().map(|&x| if x.is_nan() { f64::INFINITY } else { x }).collect();
    let amin = a.iter().cloned().fold(f64::INFINITY, f64::min);
    if !amin.is_finite() {
        return vec![0.0; aicc.len()];
    }
    let w: Vec<f64> = a.iter().map(|x| (-(x - amin) / 2.0).exp()).collect();
    let sum: f64 = w.iter().sum();
    w.into_iter().map(|x| x / sum).collect()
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

/// The uncertainty of a set of residuals: the standard deviation of each row and, where the rows'
/// errors are correlated (simulated means over packings shared by several rows), their full
/// covariance. Without a covariance every method is the weighted (diagonal) form, with the
/// arithmetic of [`lstsq`]; with one it is generalised least squares on the rows asked for.
#[derive(Debug, Clone)]
pub struct Noise {
    /// Standard deviation of each row (the square root of the covariance's diagonal).
    pub u: Vec<f64>,
    /// Full covariance (rows x rows), None for independent rows.
    pub cov: Option<Vec<Vec<f64>>>,
    /// Lower Cholesky factor of `cov` (draws correlated deviates).
    chol: Option<Vec<Vec<f64>>>,
}

/// Lower Cholesky factor of a symmetric matrix; None unless it is positive definite.
pub fn cholesky(a: &[Vec<f64>]) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let s: f64 = a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s <= 0.0 || !s.is_finite() {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    Some(l)
}

impl Noise {
    /// Independent rows of standard deviations `u`.
    pub fn diagonal(u: Vec<f64>) -> Noise {
        Noise { u, cov: None, chol: None }
    }

    /// Rows with covariance `cov`; None unless it is positive definite.
    pub fn full(cov: Vec<Vec<f64>>) -> Option<Noise> {
        let chol = cholesky(&cov)?;
        let u = (0..cov.len()).map(|i| cov[i][i].sqrt()).collect();
        Some(Noise {
            u,
            cov: Some(cov),
            chol: Some(chol),
        })
    }

    /// The inverse of the covariance restricted to `rows` (indexed like `rows`).
    fn weight(&self, cov: &[Vec<f64>], rows: &[usize]) -> Vec<Vec<f64>> {
        let m = rows.len();
        let sub: Vec<Vec<f64>> = rows.iter().map(|&i| rows.iter().map(|&j| cov[i][j]).collect()).collect();
        match solve_with_inverse(&sub, &vec![0.0; m]) {
            Some((_, inv)) => inv,
            None => (0..m).map(|a| (0..m).map(|b| if a == b { 1.0 / sub[a][a] } else { 0.0 }).collect()).collect(),
        }
    }

    /// r^T C^-1 r over `rows` (C the covariance restricted to them); with independent rows the
    /// sum of (r_i / u_i)^2.
    pub fn chi2(&self, r: &[f64], rows: &[usize]) -> f64 {
        match &self.cov {
            None => rows.iter().map(|&i| (r[i] / self.u[i]).powi(2)).sum(),
            Some(c) => {
                let w = self.weight(c, rows);
                let mut s = 0.0;
                for (a, &i) in rows.iter().enumerate() {
                    for (b, &j) in rows.iter().enumerate() {
                        s += r[i] * w[a][b] * r[j];
                    }
                }
                s
            }
        }
    }

    /// The chi-square of the rows `f` given the rows `t`: (r_f - m)^T V^-1 (r_f - m) with
    /// m = C_ft C_tt^-1 r_t the conditional mean of the rows' errors and
    /// V = C_ff - C_ft C_tt^-1 C_tf their conditional covariance (a held-out composition's rows
    /// judged by what the rows fitted say of their correlated errors). Without a covariance, or
    /// with no correlation between f and t, the chi-square of f alone.
    pub fn conditional_chi2(&self, r: &[f64], f: &[usize], t: &[usize]) -> f64 {
        let c = match &self.cov {
            None => return self.chi2(r, f),
            Some(c) => c,
        };
        if f.iter().all(|&i| t.iter().all(|&j| c[i][j] == 0.0)) {
            return self.chi2(r, f);
        }
        let wt = self.weight(c, t);
        let (nf, nt) = (f.len(), t.len());
        // C_ft W_tt
        let cw: Vec<Vec<f64>> = f
            .iter()
            .map(|&i| (0..nt).map(|b| (0..nt).map(|a| c[i][t[a]] * wt[a][b]).sum()).collect())
            .collect();
        let d: Vec<f64> = (0..nf).map(|a| r[f[a]] - (0..nt).map(|b| cw[a][b] * r[t[b]]).sum::<f64>()).collect();
        let v: Vec<Vec<f64>> = (0..nf)
            .map(|a| {
                (0..nf)
                    .map(|b| c[f[a]][f[b]] - (0..nt).map(|k| cw[a][k] * c[t[k]][f[b]]).sum::<f64>())
                    .collect()
            })
            .collect();
        match solve_with_inverse(&v, &d) {
            Some((x, _)) => d.iter().zip(&x).map(|(a, b)| a * b).sum(),
            None => self.chi2(r, f),
        }
    }

    /// [`lstsq`] with this noise: minimises (A x - y)^T C^-1 (A x - y) + sum_j (x_j / prior_j)^2 over
    /// the rows in `rows`. Returns x and its covariance.
    pub fn lstsq(&self, a: &[Vec<f64>], y: &[f64], prior: &[f64], rows: &[usize]) -> (Vec<f64>, Vec<Vec<f64>>) {
        let c = match &self.cov {
            None => return lstsq(a, y, &self.u, prior, rows),
            Some(c) => c,
        };
        let k = prior.len();
        if k == 0 {
            return (Vec::new(), Vec::new());
        }
        let w = self.weight(c, rows);
        // W A and W y over the rows
        let m = rows.len();
        let wa: Vec<Vec<f64>> = (0..m)
            .map(|r| (0..k).map(|p| (0..m).map(|s| w[r][s] * a[rows[s]][p]).sum()).collect())
            .collect();
        let wy: Vec<f64> = (0..m).map(|r| (0..m).map(|s| w[r][s] * y[rows[s]]).sum()).collect();
        let mut n = vec![vec![0.0; k]; k];
        let mut g = vec![0.0; k];
        for (r, &i) in rows.iter().enumerate() {
            for p in 0..k {
                g[p] += a[i][p] * wy[r];
                for q in 0..k {
                    n[p][q] += a[i][p] * wa[r][q];
                }
            }
        }
        for p in 0..k {
            n[p][p] += 1.0 / (prior[p] * prior[p]);
        }
        solve_or_null(&n, &g)
    }

    /// One draw of the rows' errors: u_i z_i, or L z with L the Cholesky factor of the covariance.
    pub fn sample(&self, rng: &mut Normal) -> Vec<f64> {
        let n = self.u.len();
        match &self.chol {
            None => (0..n).map(|i| self.u[i] * rng.sample()).collect(),
            Some(l) => {
                let z: Vec<f64> = (0..n).map(|_| rng.sample()).collect();
                (0..n).map(|i| (0..=i).map(|j| l[i][j] * z[j]).sum()).collect()
            }
        }
    }
}
