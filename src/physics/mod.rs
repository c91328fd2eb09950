//! The laws, written once as pure functions. The CPU solver calls them; `shaders/laws.wgsl`
//! mirrors them function by function (same names), and tests compare the two.
//!
//! Conventions (2D disks of unit thickness t = 1 m, PFC2D):
//! - For a pair (i, j), `n` is the unit vector from i to j, `t = (-n_y, n_x)`.
//! - Normal forces are positive in compression; the force on j is `Fn n + Fs t`, on i its negative.
//! - Overlap `U = R_i + R_j - d` is positive when the disks interpenetrate.

pub mod contact;
pub mod contact_bond;
pub mod damping;
pub mod parallel_bond;
pub mod rolling;
pub mod timestep;

/// Thickness of the 2D disks, m (PFC2D convention: unit thickness).
pub const THICKNESS_M: f64 = 1.0;

/// Break mode of a bond.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BreakMode {
    Tensile,
    Shear,
}

/// Relative kinematics of a pair at its contact point.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PairKinematics {
    /// Unit normal from i to j.
    pub nx: f64,
    pub ny: f64,
    /// Centre distance, m.
    pub dist_m: f64,
    /// Overlap U = R_i + R_j - d, m (negative: gap).
    pub overlap_m: f64,
    /// Relative normal velocity of j's contact point w.r.t. i's along n, m/s (positive: separating).
    pub vn_m_s: f64,
    /// Relative shear velocity along t, m/s.
    pub vs_m_s: f64,
    /// Relative angular velocity w_j - w_i, rad/s.
    pub wrel_rad_s: f64,
    /// Lever arms from the centres to the contact point, m (R - U/2).
    pub arm_i_m: f64,
    pub arm_j_m: f64,
}

/// Kinematics of pair (i, j) from relative position `(dx, dy) = x_j - x_i` and velocities.
///
/// The contact point lies on the line of centres at distance `R_i - U/2` from i. The velocity of
/// a material point at offset r from a disk centre is `v + w x r`, with `w x r = w (-r_y, r_x)`.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn pair_kinematics(dx: f64, dy: f64, r_i: f64, r_j: f64, dvx: f64, dvy: f64, w_i: f64, w_j: f64) -> PairKinematics {
    let dist = (dx * dx + dy * dy).sqrt();
    pair_kinematics_at(dx, dy, dist, 1.0 / dist, r_i, r_j, dvx, dvy, w_i, w_j)
}

/// [`pair_kinematics`] with the centre distance `dist = sqrt(dx^2 + dy^2)` and its reciprocal
/// `inv = 1 / dist` given, for a caller that takes the square roots and divisions of many pairs
/// at once (the CPU solver's pair passes); the same values bit for bit.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn pair_kinematics_at(dx: f64, dy: f64, dist: f64, inv: f64, r_i: f64, r_j: f64, dvx: f64, dvy: f64, w_i: f64, w_j: f64) -> PairKinematics {
    let nx = dx * inv;
    let ny = dy * inv;
    let overlap = r_i + r_j - dist;
    let arm_i = r_i - 0.5 * overlap;
    let arm_j = r_j - 0.5 * overlap;
    // contact-point velocity difference: dv + w_j x (-arm_j n) - w_i x (arm_i n)
    // w x (a n) = a w (-n_y, n_x) = a w t, so the rotational part is -(w_j arm_j + w_i arm_i) t.
    let vn = dvx * nx + dvy * ny;
    let vs = -dvx * ny + dvy * nx - (w_j * arm_j + w_i * arm_i);
    PairKinematics {
        nx,
        ny,
        dist_m: dist,
        overlap_m: overlap,
        vn_m_s: vn,
        vs_m_s: vs,
        wrel_rad_s: w_j - w_i,
        arm_i_m: arm_i,
        arm_j_m: arm_j,
    }
}

/// Resultant of one pair interaction: force on j (the force on i is its negative) and the
/// moments on i and on j.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PairResultant {
    pub fx_on_j: f64,
    pub fy_on_j: f64,
    pub m_on_i: f64,
    pub m_on_j: f64,
}

/// Turns (normal, shear) force on j and a bond moment into a [`PairResultant`].
///
/// The shear force `Fs t` acts on j at the contact point, offset `-arm_j n` from j's centre:
/// moment `(-arm_j n) x (Fs t) = -arm_j Fs`; on i the force `-Fs t` at offset `arm_i n` gives
/// `-arm_i Fs`. A bond moment M acts as +M on j and -M on i.
#[inline]
pub fn pair_resultant(k: &PairKinematics, fn_n: f64, fs_n: f64, moment_nm: f64) -> PairResultant {
    PairResultant {
        fx_on_j: fn_n * k.nx - fs_n * k.ny,
        fy_on_j: fn_n * k.ny + fs_n * k.nx,
        m_on_i: -k.arm_i_m * fs_n - moment_nm,
        m_on_j: -k.arm_j_m * fs_n + moment_nm,
    }
}
