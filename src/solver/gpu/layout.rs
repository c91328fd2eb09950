//! Host mirrors of the structs in `shaders/common.wgsl` (same field order; every field is a
//! 4-byte scalar, so `#[repr(C)]` matches the WGSL storage layout).

use bytemuck::{Pod, Zeroable};

pub const CTL_STEP: usize = 0;
pub const CTL_STEP_NEXT: usize = 1;
pub const CTL_FORCE_REBUILD: usize = 2;
pub const CTL_REBUILD: usize = 3;
pub const CTL_EVENTS: usize = 5;
pub const CTL_REBUILDS: usize = 7;
pub const CTL_MAXD: usize = 8;

/// Length of the control words of an engine of `n` members: after the fixed words, per member
/// its largest squared displacement since the rebuild ([`CTL_MAXD`] + m), the first step at which
/// it blew up ([`ctl_blowup`]) and its contact-slot overflow bits ([`ctl_overflow`]).
pub fn ctl_len(n: usize) -> usize {
    CTL_MAXD + 3 * n
}

/// Control word of member `m` (of `n`): its first blow-up step (u32::MAX: none).
pub fn ctl_blowup(n: usize, m: usize) -> usize {
    CTL_MAXD + n + m
}

/// Control word of member `m` (of `n`): its contact-slot overflow bits (bit 0: out slots, bit 1:
/// in slots). Words 4 and 6 are unused: one word for all members held these until 2026-12-25.
pub fn ctl_overflow(n: usize, m: usize) -> usize {
    CTL_MAXD + 2 * n + m
}
pub const MAX_WALLS: usize = 4;

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Params {
    pub n_particles: u32,
    pub n_bonds: u32,
    pub n_members: u32,
    pub n_walls: u32,
    pub cap_out: u32,
    pub cap_in: u32,
    pub n_cells: u32,
    pub n_args: u32,
    /// Always 1.0 (see `Params.one` in common.wgsl).
    pub one: f32,
    pub pad0: u32,
    pub pad1: u32,
    pub pad2: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct PState {
    pub hx: f32,
    pub hy: f32,
    pub lx: f32,
    pub ly: f32,
    pub vx: f32,
    pub vy: f32,
    pub w: f32,
    pub theta: f32,
    pub fx: f32,
    pub fy: f32,
    pub m: f32,
    pub rhx: f32,
    pub rhy: f32,
    pub rlx: f32,
    pub rly: f32,
    pub pad: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct PProp {
    pub radius: f32,
    pub mass: f32,
    pub inertia: f32,
    pub kn_ball: f32,
    pub friction: f32,
    pub member: u32,
    /// radius - (radius as f32): with `radius`, a double-single radius for wall overlaps.
    pub radius_lo: f32,
    /// Rolling-resistance coefficient of the particle's kind (`additive-rolling`; 0 = none).
    pub rolling: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Member {
    pub dt: f32,
    pub alpha: f32,
    pub kappa: f32,
    pub gravity: f32,
    pub skin: f32,
    pub cell: f32,
    pub gx0h: f32,
    pub gy0h: f32,
    pub gx0l: f32,
    pub gy0l: f32,
    pub nx: u32,
    pub ny: u32,
    pub cell_off: u32,
    pub p0: u32,
    pub p1: u32,
    pub w0: u32,
    pub nw: u32,
    /// 1: the member rests (its particles, bonds and contacts are skipped; see `Engine::freeze`).
    pub frozen: u32,
    pub pad1: u32,
    pub pad2: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct Wall {
    pub kind: u32,
    pub member: u32,
    pub slot: u32,
    pub pad0: u32,
    pub hx: f32,
    pub hy: f32,
    pub lx: f32,
    pub ly: f32,
    pub nx: f32,
    pub ny: f32,
    pub radius: f32,
    pub friction: f32,
    pub rhx: f32,
    pub rhy: f32,
    pub rlx: f32,
    pub rly: f32,
    pub fx: f32,
    pub fy: f32,
    pub pad1: f32,
    pub pad2: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct BondP {
    pub i: u32,
    pub j: u32,
    pub kn: f32,
    pub ks: f32,
    pub mu: f32,
    pub cb_normal_n: f32,
    pub cb_shear_n: f32,
    pub pb_radius_m: f32,
    pub pb_area_m2: f32,
    pub pb_inertia_m4: f32,
    pub pb_kn_area_n_m: f32,
    pub pb_ks_area_n_m: f32,
    pub pb_kn_inertia_nm_rad: f32,
    pub pb_normal_strength_pa: f32,
    pub pb_shear_strength_pa: f32,
    pub s0hx: f32,
    pub s0hy: f32,
    pub s0lx: f32,
    pub s0ly: f32,
    pub d_up: f32,
    pub u0: f32,
    pub rolling_mu: f32,
    pub kr: f32,
    pub r_bar_m: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct BondS {
    pub flags: u32,
    pub cs_fs: f32,
    pub pb_fn: f32,
    pub pb_fs: f32,
    pub pb_m: f32,
    pub cs_mr: f32,
    pub pad1: f32,
    pub pad2: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct Slot {
    pub j: u32,
    pub fs: f32,
    /// Rolling moment on j (0 unless the pair has rolling resistance).
    pub mr: f32,
    pub pad: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct Res {
    pub fx_on_j: f32,
    pub fy_on_j: f32,
    pub m_on_i: f32,
    pub m_on_j: f32,
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, PartialEq)]
pub struct Event {
    pub step: u32,
    pub bond: u32,
    pub bit: u32,
    pub x: f32,
    pub y: f32,
    pub pad: u32,
}

/// One level of the multi-level scan (`shaders/scan.wgsl`, `Level`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable)]
pub struct ScanLevel {
    pub off: u32,
    pub len: u32,
    pub off_next: u32,
    pub pad: u32,
}
