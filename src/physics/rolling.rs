//! Rolling resistance at a frictional contact (Itasca PFC "rolling resistance linear" model;
//! Iwashita & Oda 1998; Ai, Chen, Rotter & Ooi 2011, Powder Technol. 206:269, model "A").
//!
//! An angular grain cannot roll over its neighbour freely: the contact carries a moment against
//! their relative rotation, elastic up to a limit set by the normal force,
//! `M_r <- M_r - k_r dtheta`, `|M_r| <= mu_r R_bar Fn`, with the effective radius
//! `R_bar = R_A R_B / (R_A + R_B)` and the rolling stiffness `k_r = k_s R_bar^2`. In 2D the
//! relative rotation increment is `dtheta = (w_j - w_i) dt`; the moment acts as `+M_r` on j and
//! `-M_r` on i (the parallel bond's convention). gpu-dem applies it only where a contact is
//! frictional (no intact contact bond) and in compression, so an intact specimen is untouched:
//! it is the `additive-rolling` extension (docs/DIAGNOSIS.md), a coefficient per particle kind.

/// Effective radius `R_bar = R_A R_B / (R_A + R_B)`, m.
#[inline]
pub fn effective_radius(r_a_m: f64, r_b_m: f64) -> f64 {
    r_a_m * r_b_m / (r_a_m + r_b_m)
}

/// Rolling stiffness `k_r = k_s R_bar^2`, N m / rad.
#[inline]
pub fn rolling_stiffness(ks_n_m: f64, r_bar_m: f64) -> f64 {
    ks_n_m * r_bar_m * r_bar_m
}

/// Rolling-resistance coefficient of a pair: the larger of the two (a contact that touches an
/// angular grain is resisted by that grain's shape).
#[inline]
pub fn pair_rolling(mu_r_a: f64, mu_r_b: f64) -> f64 {
    mu_r_a.max(mu_r_b)
}

/// Incremental rolling moment with its limit: `M <- M - k_r dtheta`, then
/// `|M| <= mu_r R_bar max(Fn, 0)`. Returns the new moment (on j) and whether it slipped.
#[inline]
pub fn rolling_moment(m_old_nm: f64, kr: f64, dtheta_rad: f64, mu_r: f64, r_bar_m: f64, fn_n: f64) -> (f64, bool) {
    let m = m_old_nm - kr * dtheta_rad;
    let limit = mu_r * r_bar_m * fn_n.max(0.0);
    if m.abs() > limit {
        (limit.copysign(m), true)
    } else {
        (m, false)
    }
}
