// bonds.wgsl: one thread per bonded pair (contact + contact bond + parallel bond), cpu.rs
// `bonded_pair_step`. The result goes to the bond's own slot (gathered per particle by
// integrate.wgsl through the fixed bond CSR); breaks are appended to the event list through an
// integer atomic counter (the host sorts them by step, bond and part, the CPU's order).
// U - U_ref is computed without cancellation: with s0 the separation at upload and
// delta = s - s0 (exact hi parts), d - d_up = (2 s0.delta + delta.delta) / (d + d_up).

@group(0) @binding(0) var<storage, read_write> params: Params;
@group(0) @binding(1) var<storage, read_write> members: array<Member>;
@group(0) @binding(2) var<storage, read_write> ps: array<PState>;
@group(0) @binding(3) var<storage, read_write> pp: array<PProp>;
@group(0) @binding(4) var<storage, read_write> bp: array<BondP>;
@group(0) @binding(5) var<storage, read_write> bs: array<BondS>;
@group(0) @binding(6) var<storage, read_write> bond_out: array<Res>;
@group(0) @binding(7) var<storage, read_write> events: array<Event>;
@group(0) @binding(8) var<storage, read_write> ctl: array<atomic<u32>>;

fn bond_law(p: BondP) -> BondLaw {
    return BondLaw(p.kn, p.ks, p.mu, p.cb_normal_n, p.cb_shear_n,
        ParallelBondGeometry(p.pb_radius_m, p.pb_area_m2, p.pb_inertia_m4, p.pb_kn_area_n_m, p.pb_ks_area_n_m, p.pb_kn_inertia_nm_rad),
        p.pb_normal_strength_pa, p.pb_shear_strength_pa, p.rolling_mu, p.kr, p.r_bar_m);
}

fn push_event(step: u32, b: u32, bit: u32, x: f32, y: f32) {
    let k = atomicAdd(&ctl[CTL_EVENTS], 1u);
    if k < arrayLength(&events) {
        events[k] = Event(step, b, bit, x, y, 0u);
    }
}

@compute @workgroup_size(64)
fn bond_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if b >= params.n_bonds {
        return;
    }
    let p = bp[b];
    if members[pp[p.i].member].frozen != 0u {
        return;
    }
    let st = bs[b];
    let si = ps[p.i];
    let sj = ps[p.j];
    let pi = pp[p.i];
    let pj = pp[p.j];
    let dt = members[pi.member].dt;
    let dhx = sj.hx - si.hx;
    let dhy = sj.hy - si.hy;
    let dlx = sj.lx - si.lx;
    let dly = sj.ly - si.ly;
    let kin = pair_kinematics(dhx + dlx, dhy + dly, pi.radius, pj.radius,
        sj.vx - si.vx, sj.vy - si.vy, si.w, sj.w);
    let ex = (dhx - p.s0hx) + (dlx - p.s0lx);
    let ey = (dhy - p.s0hy) + (dly - p.s0ly);
    let s0x = p.s0hx + p.s0lx;
    let s0y = p.s0hy + p.s0ly;
    let u = p.u0 - (2.0 * (s0x * ex + s0y * ey) + (ex * ex + ey * ey)) / (kin.dist_m + p.d_up);
    let r = bonded_pair_step((st.flags & 1u) != 0u, (st.flags & 2u) != 0u, st.cs_fs, st.cs_mr, st.pb_fn, st.pb_fs, st.pb_m,
        bond_law(p), kin, u, dt);
    bs[b] = BondS(select(0u, 1u, r.cb_intact) | select(0u, 2u, r.pb_intact), r.cs_fs, r.pb_fn, r.pb_fs, r.pb_m, r.cs_mr, 0.0, 0.0);
    bond_out[b] = Res(r.r.fx_on_j, r.r.fy_on_j, r.r.m_on_i, r.r.m_on_j);
    if r.flags != 0u {
        let step = atomicLoad(&ctl[CTL_STEP]);
        // contact point x_i + arm_i n (frame coordinates)
        let x = si.hx + (si.lx + kin.arm_i_m * kin.nx);
        let y = si.hy + (si.ly + kin.arm_i_m * kin.ny);
        for (var bit = 1u; bit <= 8u; bit <<= 1u) {
            if (r.flags & bit) != 0u {
                push_event(step, b, bit, x, y);
            }
        }
    }
}
