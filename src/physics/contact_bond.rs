//! Contact bond (PFC2D point glue at the contact).
//!
//! While intact the contact carries tension through its normal spring, does not slip and
//! transmits no moment. It breaks in tension when the tensile normal force reaches the normal
//! strength, and in shear when the shear force reaches the shear strength. After a tensile
//! break the contact forces are reset (a gap carries nothing; the shear force is zeroed); after a
//! shear break the forces are kept where Coulomb friction allows (`|Fs| <= mu Fn`).
//!
//! The paper gives strengths in Pa; PFC2D contact bonds take forces. We convert with the area
//! `2 R_min t` (`R_min = min(R_A, R_B)`, `t = 1 m`): `F = sigma 2 R_min t`.

use super::{BreakMode, THICKNESS_M};

/// Contact-bond strength in N from a strength in Pa: `F = sigma * 2 R_min t`.
#[inline]
pub fn strength_force(strength_pa: f64, r_a_m: f64, r_b_m: f64) -> f64 {
    strength_pa * 2.0 * r_a_m.min(r_b_m) * THICKNESS_M
}

/// Checks an intact contact bond with current forces (Fn positive in compression). Tension is
/// checked first: a bond loaded past both strengths breaks in tension.
#[inline]
pub fn contact_bond_check(fn_n: f64, fs_n: f64, normal_strength_n: f64, shear_strength_n: f64) -> Option<BreakMode> {
    if -fn_n >= normal_strength_n {
        Some(BreakMode::Tensile)
    } else if fs_n.abs() >= shear_strength_n {
        Some(BreakMode::Shear)
    } else {
        None
    }
}

/// Contact forces just after a break: returns (Fn, Fs) of the now unbonded contact.
#[inline]
pub fn after_contact_bond_break(mode: BreakMode, fn_n: f64, fs_n: f64, mu: f64) -> (f64, f64) {
    match mode {
        BreakMode::Tensile => (fn_n.max(0.0), 0.0),
        BreakMode::Shear => {
            let f = fn_n.max(0.0);
            let lim = mu * f;
            (f, if fs_n.abs() > lim { lim.copysign(fs_n) } else { fs_n })
        }
    }
}
