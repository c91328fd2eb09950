// integrate.wgsl: one thread per particle. Gathers its interaction slots in a fixed order (bonds
// in CSR order, then incoming contacts sorted by partner, then its own contacts sorted by
// partner: the CPU's order), adds the walls of its member (cpu.rs `wall_contact_step`, each
// particle checks each wall; the force on the wall goes to a per-particle slot for the
// fixed-order reduction in walls.wgsl), then the leapfrog step with Cundall local damping.
// Positions advance as double-single numbers. A frozen member's particles rest (no force, no
// motion): a member that has ended, or blown up, costs its threads an early return. No float atomics: the only atomic is the max of
// the squared displacement since the last rebuild, an atomicMax on the bits of a non-negative
// f32 (order-independent).

@group(0) @binding(0) var<storage, read_write> params: Params;
@group(0) @binding(1) var<storage, read_write> members: array<Member>;
@group(0) @binding(2) var<storage, read_write> ps: array<PState>;
@group(0) @binding(3) var<storage, read_write> pp: array<PProp>;
@group(0) @binding(4) var<storage, read_write> bond_off: array<u32>;
@group(0) @binding(5) var<storage, read_write> bond_ent: array<u32>;
@group(0) @binding(6) var<storage, read_write> bond_out: array<Res>;
@group(0) @binding(7) var<storage, read_write> pcount: array<u32>;
@group(0) @binding(8) var<storage, read_write> in_ref: array<u32>;
@group(0) @binding(9) var<storage, read_write> slot_out: array<Res>;
@group(0) @binding(10) var<storage, read_write> walls: array<Wall>;
@group(0) @binding(11) var<storage, read_write> wall_vel: array<vec2<f32>>;
@group(0) @binding(12) var<storage, read_write> wstate: array<vec4<f32>>; // (fs, force on wall x, y, 0)
@group(0) @binding(13) var<storage, read_write> ctl: array<atomic<u32>>;

@compute @workgroup_size(64)
fn integrate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    let n_p = params.n_particles;
    if i >= n_p {
        return;
    }
    let pr = pp[i];
    let mb = members[pr.member];
    if mb.frozen != 0u {
        return;
    }
    var s = ps[i];
    var fx = 0.0;
    var fy = mb.gravity * pr.mass;
    var mo = 0.0;
    for (var e = bond_off[i]; e < bond_off[i + 1u]; e++) {
        let ent = bond_ent[e];
        let r = bond_out[ent >> 1u];
        if (ent & 1u) == 0u {
            fx -= r.fx_on_j;
            fy -= r.fy_on_j;
            mo += r.m_on_i;
        } else {
            fx += r.fx_on_j;
            fy += r.fy_on_j;
            mo += r.m_on_j;
        }
    }
    let n_in = min(pcount[3u * i + 2u], params.cap_in);
    for (var k = 0u; k < n_in; k++) {
        let r = slot_out[in_ref[i * params.cap_in + k]];
        fx += r.fx_on_j;
        fy += r.fy_on_j;
        mo += r.m_on_j;
    }
    let n_out = pcount[3u * i];
    for (var k = 0u; k < n_out; k++) {
        let r = slot_out[i * params.cap_out + k];
        fx -= r.fx_on_j;
        fy -= r.fy_on_j;
        mo += r.m_on_i;
    }
    // walls of this member, in wall order
    for (var w = mb.w0; w < mb.w0 + mb.nw; w++) {
        let wl = walls[w];
        let ws = wl.slot * n_p + i;
        var ov: f32;
        var nx: f32;
        var ny: f32;
        let dx = ds_diff(s.hx, s.lx, wl.hx, wl.lx);
        let dy = ds_diff(s.hy, s.ly, wl.hy, wl.ly);
        // overlap with the double-single radius: (R_hi - distance) is exact near contact
        if wl.kind == 0u {
            ov = (pr.radius - (dx * wl.nx + dy * wl.ny)) + pr.radius_lo;
            nx = wl.nx;
            ny = wl.ny;
        } else {
            let d = sqrt(dx * dx + dy * dy);
            ov = (pr.radius + wl.radius - d) + pr.radius_lo;
            nx = dx / d;
            ny = dy / d;
        }
        let v = wall_vel[w];
        let r = wall_contact_step(wstate[ws].x, ov, nx, ny, pr.radius, s.vx - v.x, s.vy - v.y, s.w,
            pr.kn_ball, mb.kappa, wl.friction, mb.dt);
        fx += r.fx;
        fy += r.fy;
        mo += r.m;
        wstate[ws] = vec4<f32>(r.fs, -r.fx, -r.fy, 0.0);
    }
    s.fx = fx;
    s.fy = fy;
    s.m = mo;
    // leapfrog with local damping (cpu.rs step 5)
    let dt = mb.dt;
    let fx_d = fx + local_damping(fx, s.vx, mb.alpha);
    let fy_d = fy + local_damping(fy, s.vy, mb.alpha);
    let m_d = mo + local_damping(mo, s.w, mb.alpha);
    s.vx = s.vx + fx_d / pr.mass * dt;
    s.vy = s.vy + fy_d / pr.mass * dt;
    s.w = s.w + m_d / pr.inertia * dt;
    let px = ds_add(s.hx, s.lx, s.vx * dt, params.one);
    let py = ds_add(s.hy, s.ly, s.vy * dt, params.one);
    s.hx = px.x;
    s.lx = px.y;
    s.hy = py.x;
    s.ly = py.y;
    s.theta = s.theta + s.w * dt;
    ps[i] = s;
    let ddx = ds_diff(s.hx, s.lx, s.rhx, s.rlx);
    let ddy = ds_diff(s.hy, s.ly, s.rhy, s.rly);
    let d2 = ddx * ddx + ddy * ddy;
    // a step that moves a particle by more than its radius skips over contacts: a blow-up
    let sx = s.vx * dt;
    let sy = s.vy * dt;
    if is_finite(d2) && sx * sx + sy * sy <= pr.radius * pr.radius {
        atomicMax(&ctl[CTL_MAXD + pr.member], bitcast<u32>(d2));
    } else {
        atomicMin(&ctl[CTL_MAXD + params.n_members + pr.member], atomicLoad(&ctl[CTL_STEP]));
    }
}
