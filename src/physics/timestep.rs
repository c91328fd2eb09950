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
