// common.wgsl: data layout shared by every gpu-dem kernel (prepended to each kernel together
// with laws.wgsl). Host mirrors: src/solver/gpu/layout.rs (same field order, all 4-byte scalars).
//
// Positions are double-single numbers (hi + lo, both f32) in a per-member frame chosen by the
// host so that every coordinate lies in [1.25 S, 1.75 S] with S a power of two: all hi parts of
// a member share one binade, so `hi_j - hi_i` is exact (Sterbenz) and pair separations keep the
// full precision of the small parts. See docs/GPU.md, "Precision".

const WG: u32 = 64u;
const MAX_WALLS: u32 = 4u;

// ctl[] words (atomic u32)
const CTL_STEP: u32 = 0u;        // step index (since upload) of the step being computed
const CTL_STEP_NEXT: u32 = 1u;
const CTL_FORCE_REBUILD: u32 = 2u;
const CTL_REBUILD: u32 = 3u;     // 1 while this step rebuilds the contact lists
// word 4: unused (one overflow word for all members before the per-member words below)
const CTL_EVENTS: u32 = 5u;      // number of break events appended
// word 6: unused (one blow-up word for all members before the per-member words below)
const CTL_REBUILDS: u32 = 7u;
const CTL_MAXD: u32 = 8u;        // + member: max squared displacement since rebuild (f32 bits)
// then, per member m of n: CTL_MAXD + n + m its first blow-up step (0xffffffff: none), and
// CTL_MAXD + 2 n + m its overflow bits (bit 0: out slots, bit 1: in slots); host mirror:
// layout.rs ctl_len.

struct Params {
    n_particles: u32,
    n_bonds: u32,
    n_members: u32,
    n_walls: u32,
    cap_out: u32,
    cap_in: u32,
    n_cells: u32,
    n_args: u32,
    // 1.0, read at run time: multiplying by it hides the compensation terms of the
    // double-single arithmetic from algebraic simplification ((a + b) - a -> b) in driver
    // compilers that treat WGSL float ops as inexact (Mesa NIR does).
    one: f32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

struct PState {
    hx: f32, hy: f32, lx: f32, ly: f32,
    vx: f32, vy: f32, w: f32, theta: f32,
    fx: f32, fy: f32, m: f32,
    rhx: f32, rhy: f32, rlx: f32, rly: f32,
    pad: f32,
}

struct PProp {
    radius: f32,
    mass: f32,
    inertia: f32,
    kn_ball: f32,
    friction: f32,
    member: u32,
    radius_lo: f32, // radius - f32(radius): wall overlaps use the double-single radius
    rolling: f32,   // rolling-resistance coefficient of the kind (additive-rolling; 0 = none)
}

struct Member {
    dt: f32, alpha: f32, kappa: f32, gravity: f32,
    skin: f32, cell: f32, gx0h: f32, gy0h: f32,
    gx0l: f32, gy0l: f32, nx: u32, ny: u32,
    cell_off: u32, p0: u32, p1: u32, w0: u32,
    nw: u32, frozen: u32, pad1: u32, pad2: u32, // frozen 1: the member rests (kernels skip it)
}

struct Wall {
    kind: u32, member: u32, slot: u32, pad0: u32,
    hx: f32, hy: f32, lx: f32, ly: f32,
    nx: f32, ny: f32, radius: f32, friction: f32,
    rhx: f32, rhy: f32, rlx: f32, rly: f32,
    fx: f32, fy: f32, pad1: f32, pad2: f32,
}

struct BondP {
    i: u32, j: u32,
    kn: f32, ks: f32, mu: f32,
    cb_normal_n: f32, cb_shear_n: f32,
    pb_radius_m: f32, pb_area_m2: f32, pb_inertia_m4: f32,
    pb_kn_area_n_m: f32, pb_ks_area_n_m: f32, pb_kn_inertia_nm_rad: f32,
    pb_normal_strength_pa: f32, pb_shear_strength_pa: f32,
    s0hx: f32, s0hy: f32, s0lx: f32, s0ly: f32,
    d_up: f32, u0: f32,
    rolling_mu: f32, kr: f32, r_bar_m: f32,
}

struct BondS {
    flags: u32, // bit 0: contact bond intact, bit 1: parallel bond intact
    cs_fs: f32,
    pb_fn: f32,
    pb_fs: f32,
    pb_m: f32,
    cs_mr: f32, // rolling moment of the contact part once frictional
    pad1: f32, pad2: f32,
}

struct Slot {
    j: u32,
    fs: f32,
    mr: f32, // rolling moment on j
    pad: f32,
}

struct Res {
    fx_on_j: f32,
    fy_on_j: f32,
    m_on_i: f32,
    m_on_j: f32,
}

struct Event {
    step: u32,
    bond: u32,
    bit: u32,
    x: f32,
    y: f32,
    pad: u32,
}

// a + b for |a| >= |b| (Fast2Sum): returns (s, e) with s + e == a + b exactly. `one` must be
// 1.0 loaded at run time (Params.one), so the compiler cannot fold (s - a) into b.
fn fast_two_sum(a: f32, b: f32, one: f32) -> vec2<f32> {
    let s = a + b;
    let e = b - (s * one - a);
    return vec2<f32>(s, e);
}

// (h, l) + d, renormalised. h is a frame coordinate (|h| >> |l + d|).
fn ds_add(h: f32, l: f32, d: f32, one: f32) -> vec2<f32> {
    return fast_two_sum(h, l + d, one);
}

// (ah + al) - (bh + bl) for two coordinates of one frame: the hi difference is exact.
fn ds_diff(ah: f32, al: f32, bh: f32, bl: f32) -> f32 {
    return (ah - bh) + (al - bl);
}

fn is_finite(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7f800000u) != 0x7f800000u;
}
