// laws.wgsl: the laws of src/physics (and the per-interaction steps of src/solver/cpu.rs),
// function by function with the same names, in f32. Tests: tests/gpu_parity.rs compares each
// function with its Rust original. Conventions as in src/physics/mod.rs.

const THICKNESS_M: f32 = 1.0;
const MODE_NONE: u32 = 0u;
const MODE_TENSILE: u32 = 1u;
const MODE_SHEAR: u32 = 2u;

const BROKE_CB_T: u32 = 1u;
const BROKE_CB_S: u32 = 2u;
const BROKE_PB_T: u32 = 4u;
const BROKE_PB_S: u32 = 8u;

// Rust's f32::copysign: magnitude of a, sign bit of b.
fn copysign(a: f32, b: f32) -> f32 {
    return bitcast<f32>((bitcast<u32>(a) & 0x7fffffffu) | (bitcast<u32>(b) & 0x80000000u));
}

// ---- physics/mod.rs ----

struct PairKinematics {
    nx: f32,
    ny: f32,
    dist_m: f32,
    overlap_m: f32,
    vn_m_s: f32,
    vs_m_s: f32,
    wrel_rad_s: f32,
    arm_i_m: f32,
    arm_j_m: f32,
}

fn pair_kinematics(dx: f32, dy: f32, r_i: f32, r_j: f32, dvx: f32, dvy: f32, w_i: f32, w_j: f32) -> PairKinematics {
    let dist = sqrt(dx * dx + dy * dy);
    let inv = 1.0 / dist;
    let nx = dx * inv;
    let ny = dy * inv;
    let overlap = r_i + r_j - dist;
    let arm_i = r_i - 0.5 * overlap;
    let arm_j = r_j - 0.5 * overlap;
    let vn = dvx * nx + dvy * ny;
    let vs = -dvx * ny + dvy * nx - (w_j * arm_j + w_i * arm_i);
    return PairKinematics(nx, ny, dist, overlap, vn, vs, w_j - w_i, arm_i, arm_j);
}

struct PairResultant {
    fx_on_j: f32,
    fy_on_j: f32,
    m_on_i: f32,
    m_on_j: f32,
}

fn pair_resultant(k: PairKinematics, fn_n: f32, fs_n: f32, moment_nm: f32) -> PairResultant {
    return PairResultant(
        fn_n * k.nx - fs_n * k.ny,
        fn_n * k.ny + fs_n * k.nx,
        -k.arm_i_m * fs_n - moment_nm,
        -k.arm_j_m * fs_n + moment_nm,
    );
}

// ---- physics/contact.rs ----

fn ball_normal_stiffness(modulus_pa: f32) -> f32 {
    return 2.0 * THICKNESS_M * modulus_pa;
}

fn series_stiffness(k_a: f32, k_b: f32) -> f32 {
    return k_a * k_b / (k_a + k_b);
}

fn linear_normal_force(kn: f32, overlap_m: f32, bonded: bool) -> f32 {
    if bonded || overlap_m > 0.0 {
        return kn * overlap_m;
    }
    return 0.0;
}

struct ShearResult {
    fs: f32,
    slipped: bool,
}

fn shear_force_coulomb(fs_old_n: f32, ks: f32, dus_m: f32, mu: f32, fn_n: f32, bonded: bool) -> ShearResult {
    let fs = fs_old_n - ks * dus_m;
    if bonded {
        return ShearResult(fs, false);
    }
    let limit = mu * max(fn_n, 0.0);
    if abs(fs) > limit {
        return ShearResult(copysign(limit, fs), true);
    }
    return ShearResult(fs, false);
}

fn pair_friction(mu_a: f32, mu_b: f32) -> f32 {
    return min(mu_a, mu_b);
}

// ---- physics/contact_bond.rs ----

fn strength_force(strength_pa: f32, r_a_m: f32, r_b_m: f32) -> f32 {
    return strength_pa * 2.0 * min(r_a_m, r_b_m) * THICKNESS_M;
}

fn contact_bond_check(fn_n: f32, fs_n: f32, normal_strength_n: f32, shear_strength_n: f32) -> u32 {
    if -fn_n >= normal_strength_n {
        return MODE_TENSILE;
    } else if abs(fs_n) >= shear_strength_n {
        return MODE_SHEAR;
    }
    return MODE_NONE;
}

// returns (Fn, Fs)
fn after_contact_bond_break(mode: u32, fn_n: f32, fs_n: f32, mu: f32) -> vec2<f32> {
    if mode == MODE_TENSILE {
        return vec2<f32>(max(fn_n, 0.0), 0.0);
    }
    let f = max(fn_n, 0.0);
    let lim = mu * f;
    return vec2<f32>(f, select(fs_n, copysign(lim, fs_n), abs(fs_n) > lim));
}

// ---- physics/parallel_bond.rs ----

struct ParallelBondGeometry {
    radius_m: f32,
    area_m2: f32,
    inertia_m4: f32,
    kn_area_n_m: f32,
    ks_area_n_m: f32,
    kn_inertia_nm_rad: f32,
}

fn parallel_bond_geometry(r_a_m: f32, r_b_m: f32, lambda: f32, modulus_pa: f32, kappa_bar: f32) -> ParallelBondGeometry {
    let r = lambda * min(r_a_m, r_b_m);
    let area = 2.0 * r * THICKNESS_M;
    let inertia = 2.0 / 3.0 * r * r * r * THICKNESS_M;
    let kn = modulus_pa / (r_a_m + r_b_m);
    let ks = kn / kappa_bar;
    return ParallelBondGeometry(r, area, inertia, kn * area, ks * area, kn * inertia);
}

// returns (Fn, Fs, M)
fn parallel_bond_increment(g: ParallelBondGeometry, fn_n: f32, fs_n: f32, m_nm: f32, vn_m_s: f32, vs_m_s: f32, wrel_rad_s: f32, dt_s: f32) -> vec3<f32> {
    return vec3<f32>(
        fn_n - g.kn_area_n_m * vn_m_s * dt_s,
        fs_n - g.ks_area_n_m * vs_m_s * dt_s,
        m_nm - g.kn_inertia_nm_rad * wrel_rad_s * dt_s,
    );
}

// returns (sigma_max, tau_max)
fn parallel_bond_stresses(g: ParallelBondGeometry, fn_n: f32, fs_n: f32, m_nm: f32) -> vec2<f32> {
    return vec2<f32>(-fn_n / g.area_m2 + abs(m_nm) * g.radius_m / g.inertia_m4, abs(fs_n) / g.area_m2);
}

fn parallel_bond_check(sigma_max_pa: f32, tau_max_pa: f32, normal_strength_pa: f32, shear_strength_pa: f32) -> u32 {
    if sigma_max_pa >= normal_strength_pa {
        return MODE_TENSILE;
    } else if tau_max_pa >= shear_strength_pa {
        return MODE_SHEAR;
    }
    return MODE_NONE;
}

// ---- physics/damping.rs ----

fn local_damping(force: f32, velocity: f32, alpha: f32) -> f32 {
    if velocity > 0.0 {
        return -alpha * abs(force);
    } else if velocity < 0.0 {
        return alpha * abs(force);
    }
    return 0.0;
}

// ---- physics/timestep.rs (host-side in the solver; mirrored for completeness) ----

fn particle_critical_step(mass_kg: f32, inertia_kg_m2: f32, k_tran_n_m: f32, k_rot_nm_rad: f32) -> f32 {
    var dt = bitcast<f32>(0x7f800000u);
    if k_tran_n_m > 0.0 {
        dt = min(dt, sqrt(mass_kg / k_tran_n_m));
    }
    if k_rot_nm_rad > 0.0 {
        dt = min(dt, sqrt(inertia_kg_m2 / k_rot_nm_rad));
    }
    return dt;
}

fn density_scaled(mass_kg: f32, inertia_kg_m2: f32, k_tran_n_m: f32, k_rot_nm_rad: f32, dt_target_s: f32) -> vec2<f32> {
    let d2 = dt_target_s * dt_target_s;
    return vec2<f32>(max(mass_kg, k_tran_n_m * d2), max(inertia_kg_m2, k_rot_nm_rad * d2));
}

// ---- physics/rolling.rs ----

fn effective_radius(r_a_m: f32, r_b_m: f32) -> f32 {
    return r_a_m * r_b_m / (r_a_m + r_b_m);
}

fn rolling_stiffness(ks_n_m: f32, r_bar_m: f32) -> f32 {
    return ks_n_m * r_bar_m * r_bar_m;
}

fn pair_rolling(mu_r_a: f32, mu_r_b: f32) -> f32 {
    return max(mu_r_a, mu_r_b);
}

fn rolling_moment(m_old_nm: f32, kr: f32, dtheta_rad: f32, mu_r: f32, r_bar_m: f32, fn_n: f32) -> f32 {
    let m = m_old_nm - kr * dtheta_rad;
    let limit = mu_r * r_bar_m * max(fn_n, 0.0);
    if abs(m) > limit {
        return copysign(limit, m);
    }
    return m;
}

// ---- solver/cpu.rs per-interaction steps ----

struct BondLaw {
    kn: f32,
    ks: f32,
    mu: f32,
    cb_normal_n: f32,
    cb_shear_n: f32,
    pb: ParallelBondGeometry,
    pb_normal_strength_pa: f32,
    pb_shear_strength_pa: f32,
    rolling_mu: f32,
    kr: f32,
    r_bar_m: f32,
}

struct BondStep {
    cb_intact: bool,
    pb_intact: bool,
    cs_fs: f32,
    cs_mr: f32,
    pb_fn: f32,
    pb_fs: f32,
    pb_m: f32,
    r: PairResultant,
    flags: u32,
}

// cpu.rs `bonded_pair_step`. `u` is U - U_ref, computed by the caller without cancellation
// (the CPU computes it as k.overlap_m - bp.overlap_ref_m in f64).
fn bonded_pair_step(cb_intact_in: bool, pb_intact_in: bool, cs_fs: f32, cs_mr: f32, pb_fn: f32, pb_fs: f32, pb_m: f32,
                    bp: BondLaw, k: PairKinematics, u: f32, dt: f32) -> BondStep {
    var out: BondStep;
    out.cb_intact = cb_intact_in;
    out.pb_intact = pb_intact_in;
    out.flags = 0u;
    if !cb_intact_in && !pb_intact_in && u <= 0.0 {
        out.cs_fs = 0.0;
        out.cs_mr = 0.0;
        out.pb_fn = pb_fn;
        out.pb_fs = pb_fs;
        out.pb_m = pb_m;
        out.r = PairResultant(0.0, 0.0, 0.0, 0.0);
        return out;
    }
    var fn_c = linear_normal_force(bp.kn, u, cb_intact_in);
    var fs_c = 0.0;
    if cb_intact_in || u > 0.0 {
        fs_c = shear_force_coulomb(cs_fs, bp.ks, k.vs_m_s * dt, bp.mu, fn_c, cb_intact_in).fs;
    }
    if cb_intact_in {
        let mode = contact_bond_check(fn_c, fs_c, bp.cb_normal_n, bp.cb_shear_n);
        if mode != MODE_NONE {
            out.cb_intact = false;
            let f = after_contact_bond_break(mode, fn_c, fs_c, bp.mu);
            fn_c = f.x;
            fs_c = f.y;
            out.flags |= select(BROKE_CB_S, BROKE_CB_T, mode == MODE_TENSILE);
        }
    }
    out.cs_fs = fs_c;
    var mr = 0.0;
    if !out.cb_intact && u > 0.0 && bp.rolling_mu > 0.0 {
        mr = rolling_moment(cs_mr, bp.kr, k.wrel_rad_s * dt, bp.rolling_mu, bp.r_bar_m, fn_c);
    }
    out.cs_mr = mr;
    var pfn = 0.0;
    var pfs = 0.0;
    var pm = 0.0;
    if pb_intact_in {
        let a = parallel_bond_increment(bp.pb, pb_fn, pb_fs, pb_m, k.vn_m_s, k.vs_m_s, k.wrel_rad_s, dt);
        let st = parallel_bond_stresses(bp.pb, a.x, a.y, a.z);
        let mode = parallel_bond_check(st.x, st.y, bp.pb_normal_strength_pa, bp.pb_shear_strength_pa);
        if mode != MODE_NONE {
            out.pb_intact = false;
            out.flags |= select(BROKE_PB_S, BROKE_PB_T, mode == MODE_TENSILE);
        } else {
            pfn = a.x;
            pfs = a.y;
            pm = a.z;
        }
    }
    out.pb_fn = pfn;
    out.pb_fs = pfs;
    out.pb_m = pm;
    out.r = pair_resultant(k, fn_c + pfn, fs_c + pfs, pm + mr);
    return out;
}

struct ContactStep {
    fs: f32,
    mr: f32,
    r: PairResultant,
}

// cpu.rs `unbonded_contact_step`
fn unbonded_contact_step(fs: f32, mr_in: f32, kn: f32, ks: f32, mu: f32, mu_r: f32, r_bar: f32, k: PairKinematics, dt: f32) -> ContactStep {
    if k.overlap_m <= 0.0 {
        return ContactStep(0.0, 0.0, PairResultant(0.0, 0.0, 0.0, 0.0));
    }
    let fn_c = linear_normal_force(kn, k.overlap_m, false);
    let f = shear_force_coulomb(fs, ks, k.vs_m_s * dt, mu, fn_c, false).fs;
    var mr = mr_in;
    if mu_r > 0.0 {
        mr = rolling_moment(mr_in, rolling_stiffness(ks, r_bar), k.wrel_rad_s * dt, mu_r, r_bar, fn_c);
    }
    return ContactStep(f, mr, pair_resultant(k, fn_c, f, mr));
}

struct WallStep {
    fs: f32,
    fx: f32,
    fy: f32,
    m: f32,
}

// cpu.rs `wall_contact_step`
fn wall_contact_step(fs: f32, overlap: f32, nx: f32, ny: f32, r: f32, dvx: f32, dvy: f32, w: f32,
                     kn_ball: f32, kappa: f32, mu: f32, dt: f32) -> WallStep {
    if overlap <= 0.0 {
        return WallStep(0.0, 0.0, 0.0, 0.0);
    }
    let arm = r - overlap;
    let vs = -dvx * ny + dvy * nx - w * arm;
    let fn_w = kn_ball * overlap;
    let f = shear_force_coulomb(fs, kn_ball / kappa, vs * dt, mu, fn_w, false).fs;
    return WallStep(f, fn_w * nx - f * ny, fn_w * ny + f * nx, -arm * f);
}
