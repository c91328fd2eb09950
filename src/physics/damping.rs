//! Cundall's local non-viscous damping (PFC2D "local damping").
//!
//! `F_d = -alpha |F| sign(v)`, applied per component (x, y, rotation) to the unbalanced force;
//! alpha = 0.7 is the usual value. It removes energy from accelerating motion without adding a
//! viscous stress proportional to the loading rate.

/// Damping force of one component: `-alpha |F| sign(v)` (zero when v = 0).
#[inline]
pub fn local_damping(force: f64, velocity: f64, alpha: f64) -> f64 {
    if velocity > 0.0 {
        -alpha * force.abs()
    } else if velocity < 0.0 {
        alpha * force.abs()
    } else {
        0.0
    }
}
