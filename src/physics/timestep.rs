//! Critical time step and density scaling.
//!
//! For a particle of mass m carrying translational stiffness k_t (sum over its contacts and
//! bonds of kn + kn_bar A) and rotational stiffness k_r (sum of ks arm^2 + kn_bar I), the
//! central-difference scheme is stable for `dt < sqrt(m / k_t)` and `dt < sqrt(I / k_r)`
//! (PFC2D 3.1 manual, "time step determination"). The step used is `safety * min_i dt_i`.
//!
//! Density scaling (for quasi-static runs): a particle whose own critical step is below the
//! target gets its mass and inertia raised to `m' = k_t dt_target^2`, `I' = k_r dt_target^2`, so
//! every particle runs at the target step. Only inertia changes; stiffnesses and strengths do not,
//! so the static equilibrium - and therefore a quasi-static result - is unchanged as long as
//! inertial forces stay small against contact forces, which the rate study shows.
//!
//! The target is the median particle's critical step, lowered where needed so that the scaling adds
//! at most a set fraction (`solver.max_added_mass`) of the specimen's total mass and of its total
//! rotational inertia ([`limited_target`]). Without that limit the stiff WC particles of the WC
//! compositions (E_c = 8e11 Pa against Co's 1.3e10) would triple a coarse CoX90-WC10 beam's mass, and
//! its lowest natural frequency would fall by a factor of 1.8: at the same loading speed such a beam
//! is further from equilibrium than the one the speed was shown quasi-static for (docs/LAB.md).

/// Critical step of one particle, s.
#[inline]
pub fn particle_critical_step(mass_kg: f64, inertia_kg_m2: f64, k_tran_n_m: f64, k_rot_nm_rad: f64) -> f64 {
    let mut dt = f64::INFINITY;
    if k_tran_n_m > 0.0 {
        dt = dt.min((mass_kg / k_tran_n_m).sqrt());
    }
    if k_rot_nm_rad > 0.0 {
        dt = dt.min((inertia_kg_m2 / k_rot_nm_rad).sqrt());
    }
    dt
}

/// Scaled (mass, inertia) so that the particle's critical step is at least `dt_target`.
#[inline]
pub fn density_scaled(mass_kg: f64, inertia_kg_m2: f64, k_tran_n_m: f64, k_rot_nm_rad: f64, dt_target_s: f64) -> (f64, f64) {
    let d2 = dt_target_s * dt_target_s;
    (mass_kg.max(k_tran_n_m * d2), inertia_kg_m2.max(k_rot_nm_rad * d2))
}

/// Total (mass, rotational inertia) after scaling every particle to at least `dt_target_s`.
fn scaled_totals(mass_kg: &[f64], inertia_kg_m2: &[f64], k_tran_n_m: &[f64], k_rot_nm_rad: &[f64], dt_target_s: f64) -> (f64, f64) {
    let mut m = 0.0;
    let mut i = 0.0;
    for k in 0..mass_kg.len() {
        let (mk, ik) = density_scaled(mass_kg[k], inertia_kg_m2[k], k_tran_n_m[k], k_rot_nm_rad[k], dt_target_s);
        m += mk;
        i += ik;
    }
    (m, i)
}

/// The density-scaling target step: `dt_wanted_s` (the median particle's critical step) when
/// scaling every particle to it adds at most `max_added` (a fraction) of the total mass and of the
/// total rotational inertia; otherwise the largest step between `dt_min_s` (the smallest
/// particle's critical step, where nothing is scaled) and `dt_wanted_s` that keeps both within
/// `max_added`, found by bisection (80 halvings, in a fixed order: the same inputs give the same
/// step). Both totals grow monotonically with the target, so the bisection brackets the answer.
pub fn limited_target(
    mass_kg: &[f64],
    inertia_kg_m2: &[f64],
    k_tran_n_m: &[f64],
    k_rot_nm_rad: &[f64],
    dt_min_s: f64,
    dt_wanted_s: f64,
    max_added: f64,
) -> f64 {
    let m0: f64 = mass_kg.iter().sum();
    let i0: f64 = inertia_kg_m2.iter().sum();
    let within = |t: f64| {
        let (m, i) = scaled_totals(mass_kg, inertia_kg_m2, k_tran_n_m, k_rot_nm_rad, t);
        m <= m0 * (1.0 + max_added) && i <= i0 * (1.0 + max_added)
    };
    if !(dt_wanted_s > dt_min_s) || within(dt_wanted_s) {
        return dt_wanted_s;
    }
    let (mut lo, mut hi) = (dt_min_s, dt_wanted_s);
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if within(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}
