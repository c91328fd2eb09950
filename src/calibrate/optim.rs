//! Small derivative-free optimisers over log-parameters (no dependency):
//!
//! * [`levenberg_marquardt`]: Gauss-Newton with Levenberg-Marquardt damping on the weighted
//!   residuals (z-scores), a finite-difference Jacobian (central, forward or mixed, as asked)
//!   evaluated as one parallel batch, Broyden
//!   rank-one updates after each step (no new Jacobian unless two steps in a row fail). In log
//!   space the DEM responses are close to power laws (E scales with the stiffnesses, strengths with
//!   the bond strengths), so the local log-linear model is a good response surface and a few
//!   iterations suffice.
//! * [`nelder_mead`]: the classic simplex on the sum of squared residuals, for objectives without
//!   a residual structure or as a check.
//!
//! Both take a batch evaluator `f(points) -> residual vectors` (None: the evaluation failed).

use serde::Serialize;

/// A batch of points to residual vectors.
pub type BatchFn<'a> = dyn FnMut(&[Vec<f64>]) -> Vec<Option<Vec<f64>>> + 'a;

/// Options of the optimisers.
#[derive(Debug, Clone, Serialize)]
pub struct OptOptions {
    /// Stop when every |residual| is at most this (residuals are z-scores).
    pub z_tol: f64,
    /// Most iterations (LM steps or Nelder-Mead iterations).
    pub max_iter: usize,
    /// Most points evaluated.
    pub max_evals: usize,
    /// Forward-difference step in log space (0.1 = 10.5%).
    pub fd_step: f64,
    /// Largest step in log space per iteration (ln 2: at most a factor 2).
    pub max_step: f64,
    /// Central differences (2n points per Jacobian) instead of forward ones (n points). A DEM
    /// strength can respond on one side only (raising a bond's strength changes nothing while
    /// another bond is the weakest link; lowering it does), which a forward difference misses.
    pub central: bool,
    /// Per-parameter choice of central differences (same length as `x`): where given it
    /// replaces `central` column by column, so that only the parameters that can respond on one
    /// side (bond strengths) pay for two points. Empty: `central` for every column.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub central_columns: Vec<bool>,
    /// Box bounds on `x` (same length as `x`, or empty: unbounded). A step is projected into
    /// the box; a parameter at a bound that the step pushes outward is held for that step.
    pub lower: Vec<f64>,
    pub upper: Vec<f64>,
}

impl Default for OptOptions {
    fn default() -> Self {
        OptOptions {
            z_tol: 0.5,
            max_iter: 8,
            max_evals: 60,
            fd_step: 0.1,
            max_step: std::f64::consts::LN_2,
            central: false,
            central_columns: Vec::new(),
            lower: Vec::new(),
            upper: Vec::new(),
        }
    }
}

/// One evaluated point.
#[derive(Debug, Clone, Serialize)]
pub struct TracePoint {
    pub x: Vec<f64>,
    pub residuals: Option<Vec<f64>>,
    pub objective: f64,
    /// What the point was: "start", "jacobian", "step", "simplex", ...
    pub role: String,
}

/// Result of an optimisation.
#[derive(Debug, Clone, Serialize)]
pub struct OptResult {
    pub x: Vec<f64>,
    pub residuals: Vec<f64>,
    pub objective: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub stop_reason: String,
    pub trace: Vec<TracePoint>,
    /// Levenberg-Marquardt's last Jacobian of the residuals (rows: residuals, columns: `x`), with
    /// the Broyden updates of the accepted and rejected steps after it; empty for Nelder-Mead.
    #[serde(skip)]
    pub jacobian: Vec<Vec<f64>>,
}

/// Sum of squared residuals (infinite for a failed evaluation).
pub fn objective(r: &Option<Vec<f64>>) -> f64 {
    match r {
        Some(v) if v.iter().all(|x| x.is_finite()) => v.iter().map(|x| x * x).sum(),
        _ => f64::INFINITY,
    }
}

impl OptOptions {
    fn lo(&self, j: usize) -> f64 {
        self.lower.get(j).copied().unwrap_or(f64::NEG_INFINITY)
    }
    fn hi(&self, j: usize) -> f64 {
        self.upper.get(j).copied().unwrap_or(f64::INFINITY)
    }
    /// Whether column `j` of the Jacobian takes central differences.
    pub fn central_at(&self, j: usize) -> bool {
        self.central_columns.get(j).copied().unwrap_or(self.central)
    }
    /// Points one finite-difference Jacobian of `n` columns evaluates (at most: a column on a
    /// bound takes one point).
    pub fn jacobian_points(&self, n: usize) -> usize {
        (0..n).map(|j| if self.central_at(j) { 2 } else { 1 }).sum()
    }
    /// `x` projected into the box.
    pub fn project(&self, x: &[f64]) -> Vec<f64> {
        x.iter().enumerate().map(|(j, v)| v.max(self.lo(j)).min(self.hi(j))).collect()
    }
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |a, x| a.max(x.abs()))
}

/// Solves the symmetric positive definite system A x = b (Cholesky; None if not positive).
fn solve_spd(a: &[Vec<f64>], b: &[f64]) -> Option<Vec<f64>> {
    let n = b.len();
    let mut l = vec![vec![0.0; n]; n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = vec![0.0; n];
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    Some(x)
}

struct Recorder<'a, 'b> {
    f: &'a mut BatchFn<'b>,
    trace: Vec<TracePoint>,
}

impl Recorder<'_, '_> {
    /// Evaluates a batch and traces it. A point whose residuals are not all finite (a job that ran
    /// but measured no E, say) counts as failed, as one that did not evaluate: a NaN residual in a
    /// Jacobian point would otherwise reach the step, where projection into the box turns NaN
    /// into the lower bound.
    fn eval(&mut self, xs: Vec<Vec<f64>>, role: &str) -> Vec<Option<Vec<f64>>> {
        let rs = (self.f)(&xs);
        for (x, r) in xs.into_iter().zip(rs.iter()) {
            self.trace.push(TracePoint {
                objective: objective(r),
                x,
                residuals: r.clone(),
                role: role.into(),
            });
        }
        rs.into_iter().map(|r| r.filter(|v| v.iter().all(|x| x.is_finite()))).collect()
    }
}

/// Finite-difference Jacobian around `x` with residuals `r` (one batch): per column (see
/// [`OptOptions::central_at`]) forward differences (backward where `x + h` leaves the box), or
/// central ones clipped to the box (a one-sided difference where `x` sits on a bound). A failed
/// point gives a zero column (the parameter is then not moved by Gauss-Newton).
fn jacobian(rec: &mut Recorder, x: &[f64], r: &[f64], o: &OptOptions) -> Vec<Vec<f64>> {
    let n = x.len();
    let h = o.fd_step;
    // per column: the points (up to two) and their offsets
    let mut pts: Vec<Vec<f64>> = Vec::new();
    let mut cols: Vec<Vec<(usize, f64)>> = Vec::new();
    for j in 0..n {
        let up = (x[j] + h).min(o.hi(j));
        let down = (x[j] - h).max(o.lo(j));
        let mut offs = Vec::new();
        if o.central_at(j) {
            for v in [up, down] {
                if v != x[j] {
                    offs.push(v);
                }
            }
        } else if up > x[j] {
            offs.push(up);
        } else if down < x[j] {
            offs.push(down);
        }
        let mut c = Vec::new();
        for v in offs {
            let mut p = x.to_vec();
            p[j] = v;
            c.push((pts.len(), v - x[j]));
            pts.push(p);
        }
        cols.push(c);
    }
    let rs = rec.eval(pts, "jacobian");
    let m = r.len();
    let mut jac = vec![vec![0.0; n]; m];
    for (j, c) in cols.iter().enumerate() {
        // the points that evaluated; where only one did, the centre `(0, r)` is the other end
        let mut got: Vec<(f64, &[f64])> = c.iter().filter_map(|(k, d)| rs[*k].as_deref().map(|v| (*d, v))).collect();
        if got.len() == 1 {
            got.push((0.0, r));
        }
        if let [(da, a), (db, b)] = got[..] {
            for i in 0..m {
                jac[i][j] = (a[i] - b[i]) / (da - db);
            }
        }
    }
    jac
}

/// Gauss-Newton / LM step: solves (J^T J + lambda diag) d = -J^T r over the parameters that are
/// not held; a parameter on a bound whose step points out of the box is held and the system
/// solved again. None: singular.
fn lm_step(jac: &[Vec<f64>], r: &[f64], lambda: f64, x: &[f64], o: &OptOptions) -> Option<Vec<f64>> {
    let n = x.len();
    let m = r.len();
    let mut active: Vec<bool> = vec![true; n];
    loop {
        let idx: Vec<usize> = (0..n).filter(|&p| active[p]).collect();
        let k = idx.len();
        let mut d = vec![0.0; n];
        if k == 0 {
            return Some(d);
        }
        let mut a = vec![vec![0.0; k]; k];
        let mut g = vec![0.0; k];
        for i in 0..m {
            for (pa, &p) in idx.iter().enumerate() {
                g[pa] += jac[i][p] * r[i];
                for (qa, &q) in idx.iter().enumerate() {
                    a[pa][qa] += jac[i][p] * jac[i][q];
                }
            }
        }
        let dmax = (0..k).map(|p| a[p][p]).fold(0.0, f64::max).max(1e-12);
        for p in 0..k {
            a[p][p] += lambda * a[p][p] + 1e-9 * dmax;
        }
        let neg_g: Vec<f64> = g.iter().map(|v| -v).collect();
        let sol = solve_spd(&a, &neg_g)?;
        let mut changed = false;
        for (pa, &p) in idx.iter().enumerate() {
            d[p] = sol[pa];
            let out = (x[p] >= o.hi(p) && d[p] > 0.0) || (x[p] <= o.lo(p) && d[p] < 0.0);
            if out {
                active[p] = false;
                changed = true;
            }
        }
        if !changed {
            return Some(d);
        }
    }
}

/// Moves `(x, r, obj)` to the best evaluated point of `trace` when it is better (lower objective).
/// A Jacobian point is a real evaluation: where it beats the point it was computed at (a
/// parameter with a one-sided or strongly curved response), the optimiser goes on from it with
/// the same Jacobian, a first-order estimate there too, instead of discarding it.
fn adopt_best(trace: &[TracePoint], x: &mut Vec<f64>, r: &mut Vec<f64>, obj: &mut f64) -> bool {
    let best = trace
        .iter()
        .filter(|t| t.objective.is_finite())
        .min_by(|a, b| a.objective.total_cmp(&b.objective));
    match best {
        Some(b) if b.objective < *obj => {
            x.clone_from(&b.x);
            r.clone_from(b.residuals.as_ref().expect("a finite objective has residuals"));
            *obj = b.objective;
            true
        }
        _ => false,
    }
}

/// Levenberg-Marquardt over `x` (log-parameters) from `x0`. The result is the best point it
/// evaluated (Jacobian points included).
pub fn levenberg_marquardt(f: &mut BatchFn, x0: &[f64], o: &OptOptions) -> OptResult {
    levenberg_marquardt_from(f, x0, None, o)
}

/// [`levenberg_marquardt`] whose first Jacobian is `jac0` (rows: residuals, columns: `x`) instead
/// of a finite-difference one, when its shape fits: a fit that starts where an earlier fit of a
/// closely related objective ended reuses that fit's Jacobian and spends no evaluations on
/// differences. Steps are still judged by real evaluations, and two failed steps in a row take a
/// fresh finite-difference Jacobian as usual.
pub fn levenberg_marquardt_from(f: &mut BatchFn, x0: &[f64], jac0: Option<&[Vec<f64>]>, o: &OptOptions) -> OptResult {
    let x0 = &o.project(x0)[..];
    let n = x0.len();
    let mut rec = Recorder { f, trace: Vec::new() };
    let r0 = rec.eval(vec![x0.to_vec()], "start").pop().unwrap();
    let Some(mut r) = r0.filter(|v| v.iter().all(|x| x.is_finite())) else {
        return OptResult {
            x: x0.to_vec(),
            residuals: Vec::new(),
            objective: f64::INFINITY,
            iterations: 0,
            evaluations: 1,
            stop_reason: "the start point failed to evaluate".into(),
            trace: rec.trace,
            jacobian: Vec::new(),
        };
    };
    let mut x = x0.to_vec();
    let mut obj = objective(&Some(r.clone()));
    if n == 0 || max_abs(&r) <= o.z_tol {
        let reason = if n == 0 { "no free parameters" } else { "start within tolerance" };
        return OptResult {
            x,
            residuals: r,
            objective: obj,
            iterations: 0,
            evaluations: 1,
            stop_reason: reason.into(),
            trace: rec.trace,
            jacobian: Vec::new(),
        };
    }
    let m = r.len();
    let warm = jac0.filter(|j| j.len() == m && j.iter().all(|row| row.len() == n && row.iter().all(|v| v.is_finite())));
    let (mut jac, mut adopted) = match warm {
        Some(j) => (j.to_vec(), 0),
        None => {
            let j = jacobian(&mut rec, &x, &r, o);
            (j, usize::from(adopt_best(&rec.trace, &mut x, &mut r, &mut obj)))
        }
    };
    let mut lambda = 1e-3;
    let mut fails = 0usize;
    let mut it = 0usize;
    let mut stop_reason;
    loop {
        if max_abs(&r) <= o.z_tol {
            stop_reason = format!("converged: every |z| <= {}", o.z_tol);
            break;
        }
        if it >= o.max_iter {
            stop_reason = format!("iteration limit ({})", o.max_iter);
            break;
        }
        if rec.trace.len() >= o.max_evals {
            stop_reason = format!("evaluation limit ({})", o.max_evals);
            break;
        }
        it += 1;
        let Some(mut d) = lm_step(&jac, &r, lambda, &x, o) else {
            stop_reason = "singular normal equations".into();
            break;
        };
        let dm = max_abs(&d);
        if dm > o.max_step {
            for v in d.iter_mut() {
                *v *= o.max_step / dm;
            }
        }
        // project into the box; `d` becomes the step actually taken
        let xn = o.project(&x.iter().zip(&d).map(|(a, b)| a + b).collect::<Vec<f64>>());
        d = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        if max_abs(&d) < 1e-4 {
            stop_reason = if x.iter().enumerate().any(|(j, v)| *v <= o.lo(j) || *v >= o.hi(j)) {
                "step below 1e-4 (log units) with parameters on their bounds".into()
            } else {
                "step below 1e-4 (log units)".into()
            };
            break;
        }
        let rn = rec.eval(vec![xn.clone()], "step").pop().unwrap();
        let on = objective(&rn);
        if let Some(rn) = rn.as_ref().filter(|_| on.is_finite()) {
            // Broyden: J += ((rn - r - J d) d^T) / (d^T d)
            let dd: f64 = d.iter().map(|v| v * v).sum();
            for i in 0..m {
                let jd: f64 = (0..n).map(|p| jac[i][p] * d[p]).sum();
                let u = (rn[i] - r[i] - jd) / dd;
                for p in 0..n {
                    jac[i][p] += u * d[p];
                }
            }
        }
        if on < obj {
            x = xn;
            r = rn.unwrap();
            obj = on;
            lambda = (lambda / 3.0).max(1e-6);
            fails = 0;
        } else {
            lambda = (lambda * 5.0).max(1e-2);
            fails += 1;
            let jac_points = o.jacobian_points(n);
            if fails >= 2 && rec.trace.len() + jac_points < o.max_evals {
                jac = jacobian(&mut rec, &x, &r, o);
                if adopt_best(&rec.trace, &mut x, &mut r, &mut obj) {
                    adopted += 1;
                    fails = 0;
                }
            }
            if fails >= 4 {
                stop_reason = "no improvement in 4 steps".into();
                break;
            }
        }
    }
    if warm.is_some() {
        stop_reason += "; first Jacobian carried over from the previous fit";
    }
    if adopted > 0 {
        stop_reason += &format!("; {adopted} Jacobian point(s) taken as better than the point they were computed at");
    }
    let evaluations = rec.trace.len();
    OptResult {
        x,
        residuals: r,
        objective: obj,
        iterations: it,
        evaluations,
        stop_reason,
        trace: rec.trace,
        jacobian: jac,
    }
}

/// Nelder-Mead on the sum of squared residuals from `x0` with an initial simplex of edge `step`.
pub fn nelder_mead(f: &mut BatchFn, x0: &[f64], step: f64, o: &OptOptions) -> OptResult {
    let n = x0.len();
    let mut rec = Recorder { f, trace: Vec::new() };
    let x0 = o.project(x0);
    let mut pts: Vec<Vec<f64>> = vec![x0.clone()];
    for j in 0..n {
        let mut p = x0.clone();
        // the first simplex stays in the box: step down where stepping up leaves it
        p[j] = if x0[j] + step <= o.hi(j) { x0[j] + step } else { (x0[j] - step).max(o.lo(j)) };
        pts.push(p);
    }
    let rs = rec.eval(pts.clone(), "simplex");
    let mut simplex: Vec<(Vec<f64>, Option<Vec<f64>>, f64)> = pts
        .into_iter()
        .zip(rs)
        .map(|(p, r)| {
            let o = objective(&r);
            (p, r, o)
        })
        .collect();
    let mut it = 0usize;
    let stop_reason;
    loop {
        simplex.sort_by(|a, b| a.2.total_cmp(&b.2));
        if let Some(r) = &simplex[0].1 {
            if max_abs(r) <= o.z_tol {
                stop_reason = format!("converged: every |z| <= {}", o.z_tol);
                break;
            }
        }
        if it >= o.max_iter {
            stop_reason = format!("iteration limit ({})", o.max_iter);
            break;
        }
        if rec.trace.len() >= o.max_evals {
            stop_reason = format!("evaluation limit ({})", o.max_evals);
            break;
        }
        let size = simplex
            .iter()
            .skip(1)
            .map(|s| s.0.iter().zip(&simplex[0].0).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max))
            .fold(0.0, f64::max);
        if size < 1e-3 || n == 0 {
            stop_reason = "simplex collapsed".into();
            break;
        }
        it += 1;
        let worst = simplex[n].clone();
        let mut c = vec![0.0; n];
        for s in &simplex[..n] {
            for k in 0..n {
                c[k] += s.0[k] / n as f64;
            }
        }
        let along = |t: f64| -> Vec<f64> { (0..n).map(|k| c[k] + t * (worst.0[k] - c[k])).collect() };
        let mut ev = |p: Vec<f64>, role: &str| {
            let p = o.project(&p);
            let r = rec.eval(vec![p.clone()], role).pop().unwrap();
            let o = objective(&r);
            (p, r, o)
        };
        let refl = ev(along(-1.0), "reflect");
        if refl.2 < simplex[0].2 {
            let exp = ev(along(-2.0), "expand");
            simplex[n] = if exp.2 < refl.2 { exp } else { refl };
        } else if refl.2 < simplex[n - 1].2 {
            simplex[n] = refl;
        } else {
            let con = if refl.2 < worst.2 {
                ev(along(-0.5), "contract")
            } else {
                ev(along(0.5), "contract")
            };
            if con.2 < worst.2.min(refl.2) {
                simplex[n] = con;
            } else {
                // shrink towards the best, as one batch
                let best = simplex[0].0.clone();
                let pts: Vec<Vec<f64>> = simplex[1..]
                    .iter()
                    .map(|s| s.0.iter().zip(&best).map(|(a, b)| b + 0.5 * (a - b)).collect())
                    .collect();
                let rs = rec.eval(pts.clone(), "shrink");
                for (k, (p, r)) in pts.into_iter().zip(rs).enumerate() {
                    let o = objective(&r);
                    simplex[k + 1] = (p, r, o);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.2.total_cmp(&b.2));
    let best = simplex.swap_remove(0);
    let evaluations = rec.trace.len();
    OptResult {
        x: best.0,
        residuals: best.1.unwrap_or_default(),
        objective: best.2,
        iterations: it,
        evaluations,
        stop_reason,
        trace: rec.trace,
        jacobian: Vec::new(),
    }
}
