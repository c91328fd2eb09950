//! Parallel bond (Potyondy & Cundall 2004, Int. J. Rock Mech. Min. Sci. 41:1329, §2.2; Itasca
//! PFC2D 3.1 "parallel bond").
//!
//! A finite patch of elastic cement of half-width `R_bar = lambda min(R_A, R_B)`, area
//! `A = 2 R_bar t`, second moment `I = (2/3) R_bar^3 t`, normal and shear stiffness per area
//! `kn_bar = E_bar / (R_A + R_B)`, `ks_bar = kn_bar / kappa_bar`. Its force and moment are
//! incremental, set to zero when the bond forms:
//! `dFn = kn_bar A dUn`, `dFs = -ks_bar A dUs`, `dM = -kn_bar I dtheta`.
//! Maximum stresses `sigma_max = -Fn/A + |M| R_bar / I`, `tau_max = |Fs| / A`; it breaks in
//! tension when `sigma_max >= sigma_c` and in shear when `tau_max >= tau_c` (tension first).

use super::{BreakMode, THICKNESS_M};

/// Geometry and stiffness of one parallel bond.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParallelBondGeometry {
    pub radius_m: f64,
    pub area_m2: f64,
    pub inertia_m4: f64,
    /// Normal stiffness kn_bar A, N/m.
    pub kn_area_n_m: f64,
    /// Shear stiffness ks_bar A, N/m.
    pub ks_area_n_m: f64,
    /// Bending stiffness kn_bar I, N m/rad.
    pub kn_inertia_nm_rad: f64,
}

/// Parallel-bond geometry from the two radii, `lambda`, `E_bar` and `kappa_bar`.
#[inline]
pub fn parallel_bond_geometry(r_a_m: f64, r_b_m: f64, lambda: f64, modulus_pa: f64, kappa_bar: f64) -> ParallelBondGeometry {
    let r = lambda * r_a_m.min(r_b_m);
    let area = 2.0 * r * THICKNESS_M;
    let inertia = 2.0 / 3.0 * r * r * r * THICKNESS_M;
    let kn = modulus_pa / (r_a_m + r_b_m);
    let ks = kn / kappa_bar;
    ParallelBondGeometry {
        radius_m: r,
        area_m2: area,
        inertia_m4: inertia,
        kn_area_n_m: kn * area,
        ks_area_n_m: ks * area,
        kn_inertia_nm_rad: kn * inertia,
    }
}

/// One incremental update of the bond force and moment over a step of length `dt`, from the
/// relative normal velocity `vn` (positive separating, so `dUn = -vn dt`), the relative shear
/// velocity `vs` (`dUs = vs dt`) and the relative rotation rate `w_j - w_i`
/// (`dtheta = (w_j - w_i) dt`). Returns the new (Fn, Fs, M).
#[inline]
pub fn parallel_bond_increment(
    g: &ParallelBondGeometry,
    fn_n: f64,
    fs_n: f64,
    m_nm: f64,
    vn_m_s: f64,
    vs_m_s: f64,
    wrel_rad_s: f64,
    dt_s: f64,
) -> (f64, f64, f64) {
    (
        fn_n - g.kn_area_n_m * vn_m_s * dt_s,
        fs_n - g.ks_area_n_m * vs_m_s * dt_s,
        m_nm - g.kn_inertia_nm_rad * wrel_rad_s * dt_s,
    )
}

/// Maximum tensile and shear stresses (Pa): `sigma_max = -Fn/A + |M| R_bar / I`,
/// `tau_max = |Fs| / A`.
#[inline]
pub fn parallel_bond_stresses(g: &ParallelBondGeometry, fn_n: f64, fs_n: f64, m_nm: f64) -> (f64, f64) {
    (-fn_n / g.area_m2 + m_nm.abs() * g.radius_m / g.inertia_m4, fs_n.abs() / g.area_m2)
}

/// Break check: tension first, then shear.
#[inline]
pub fn parallel_bond_check(sigma_max_pa: f64, tau_max_pa: f64, normal_strength_pa: f64, shear_strength_pa: f64) -> Option<BreakMode> {
    if sigma_max_pa >= normal_strength_pa {
        Some(BreakMode::Tensile)
    } else if tau_max_pa >= shear_strength_pa {
        Some(BreakMode::Shear)
    } else {
        None
    }
}

/// Relative margin of the screen in [`parallel_bond_break`]: far above the few units of
/// 2^-53 that the rounding of either formulation can reach, far below any physical margin.
const SCREEN_MARGIN: f64 = 1e-9;

/// The break decision of [`parallel_bond_check`] applied to [`parallel_bond_stresses`], bit for
/// bit the same, at lower cost: the stresses take three divisions per bond and step, while
/// almost every bond is far from both strengths. Multiplied through by `A I > 0`, the tensile
/// criterion reads `-Fn I + |M| R_bar A >= sigma_c A I` and the shear one `|Fs| >= tau_c A`;
/// with those products (no division) a bond is passed as intact only when both sides differ by
/// more than [`SCREEN_MARGIN`] of the magnitudes involved, which no rounding of the division
/// form can bridge. Every other bond (near a strength, or any non-finite value) takes the
/// division form itself, so the decision never differs from it.
#[inline]
pub fn parallel_bond_break(g: &ParallelBondGeometry, fn_n: f64, fs_n: f64, m_nm: f64, normal_strength_pa: f64, shear_strength_pa: f64) -> Option<BreakMode> {
    let t_fn = fn_n * g.inertia_m4;
    let t_m = m_nm.abs() * g.radius_m * g.area_m2;
    let lhs = (t_m - t_fn) + SCREEN_MARGIN * (t_fn.abs() + t_m);
    let rhs = normal_strength_pa * g.area_m2 * g.inertia_m4;
    let s_lhs = fs_n.abs() * (1.0 + SCREEN_MARGIN);
    let s_rhs = shear_strength_pa * g.area_m2;
    if lhs < rhs - SCREEN_MARGIN * rhs.abs() && s_lhs < s_rhs - SCREEN_MARGIN * s_rhs.abs() {
        return None;
    }
    let (sig, tau) = parallel_bond_stresses(g, fn_n, fs_n, m_nm);
    parallel_bond_check(sig, tau, normal_strength_pa, shear_strength_pa)
}
