//! Linear contact model (PFC2D "linear"): normal and shear springs with Coulomb slip.
//!
//! Sources: Itasca PFC2D 3.1 manual (linear contact model); Potyondy & Cundall (2004) §2.
//! Ball stiffness from the particle modulus, `kn_ball = 2 t E_c`; the contact stiffness is the
//! series value `kn = kn_A kn_B / (kn_A + kn_B)`; `ks = kn / kappa`.

use super::THICKNESS_M;

/// Ball normal stiffness `kn_ball = 2 t E_c` (N/m), PFC2D.
#[inline]
pub fn ball_normal_stiffness(modulus_pa: f64) -> f64 {
    2.0 * THICKNESS_M * modulus_pa
}

/// Series stiffness of two springs: `k_a k_b / (k_a + k_b)`.
#[inline]
pub fn series_stiffness(k_a: f64, k_b: f64) -> f64 {
    k_a * k_b / (k_a + k_b)
}

/// Linear normal force `Fn = kn U` (N, positive in compression). Without a contact bond the
/// contact carries no tension (`Fn = 0` for a gap); with an intact contact bond it does.
#[inline]
pub fn linear_normal_force(kn: f64, overlap_m: f64, bonded: bool) -> f64 {
    if bonded || overlap_m > 0.0 {
        kn * overlap_m
    } else {
        0.0
    }
}

/// Incremental shear force with Coulomb slip: `Fs <- Fs - ks dUs`, then `|Fs| <= mu Fn`
/// (applied only when the contact is not bonded). Returns the new shear force and whether
/// it slipped. The shear force is stored as a scalar along the current tangent, so it turns
/// with the contact normal.
#[inline]
pub fn shear_force_coulomb(fs_old_n: f64, ks: f64, dus_m: f64, mu: f64, fn_n: f64, bonded: bool) -> (f64, bool) {
    let fs = fs_old_n - ks * dus_m;
    if bonded {
        return (fs, false);
    }
    let limit = mu * fn_n.max(0.0);
    if fs.abs() > limit {
        (limit.copysign(fs), true)
    } else {
        (fs, false)
    }
}

/// Coulomb friction of a pair, `min(mu_A, mu_B)` (the paper's and PFC's convention).
#[inline]
pub fn pair_friction(mu_a: f64, mu_b: f64) -> f64 {
    mu_a.min(mu_b)
}
