// contacts.wgsl: unbonded contact candidates and their forces.
// Rebuild steps (indirect dispatch): save_contacts (keep last lists as "prev") -> find_contacts
// (per particle i: partners j > i in the 3x3 cells, within R_i + R_j + skin, not bonded, sorted
// by j, shear force carried from prev by matching j) -> link_incoming (each j gets references to
// the slots naming it) -> sort_incoming (those references sorted, so the order is fixed).
// Every step: contact_forces (one thread per particle i over its own slots, one result per slot).
// Slot storage: slots[0 .. N cap_out] current, slots[N cap_out .. 2 N cap_out] previous.
// pcount[3 i] = current count, [3 i + 1] previous count, [3 i + 2] incoming count.

@group(0) @binding(0) var<storage, read_write> params: Params;
@group(0) @binding(1) var<storage, read_write> members: array<Member>;
@group(0) @binding(2) var<storage, read_write> ps: array<PState>;
@group(0) @binding(3) var<storage, read_write> pp: array<PProp>;
@group(0) @binding(4) var<storage, read_write> cells: array<u32>;
@group(0) @binding(5) var<storage, read_write> cell_of: array<u32>;
@group(0) @binding(6) var<storage, read_write> sorted: array<u32>;
@group(0) @binding(7) var<storage, read_write> bond_off: array<u32>;
@group(0) @binding(8) var<storage, read_write> bond_partner: array<u32>;
@group(0) @binding(9) var<storage, read_write> slots: array<Slot>;
@group(0) @binding(10) var<storage, read_write> pcount: array<atomic<u32>>;
@group(0) @binding(11) var<storage, read_write> in_ref: array<u32>;
@group(0) @binding(12) var<storage, read_write> slot_out: array<Res>;
@group(0) @binding(13) var<storage, read_write> ctl: array<atomic<u32>>;

@compute @workgroup_size(64)
fn save_contacts(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_particles {
        return;
    }
    let cap = params.cap_out;
    let prev = params.n_particles * cap;
    let n = atomicLoad(&pcount[3u * i]);
    for (var k = 0u; k < n; k++) {
        slots[prev + i * cap + k] = slots[i * cap + k];
    }
    atomicStore(&pcount[3u * i + 1u], n);
    atomicStore(&pcount[3u * i + 2u], 0u);
}

fn is_bonded(i: u32, j: u32) -> bool {
    for (var e = bond_off[i]; e < bond_off[i + 1u]; e++) {
        if bond_partner[e] == j {
            return true;
        }
    }
    return false;
}

@compute @workgroup_size(64)
fn find_contacts(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_particles {
        return;
    }
    let cap = params.cap_out;
    let base = i * cap;
    let m = members[pp[i].member];
    if m.frozen != 0u {
        // not in the cells (grid.wgsl); its old lists stay, unused
        return;
    }
    let si = ps[i];
    let ri = pp[i].radius;
    let c = cell_of[i] - m.cell_off;
    let cx = c % m.nx;
    let cy = c / m.nx;
    var n = 0u;
    var over = false;
    for (var yy = max(cy, 1u) - 1u; yy <= min(cy + 1u, m.ny - 1u); yy++) {
        for (var xx = max(cx, 1u) - 1u; xx <= min(cx + 1u, m.nx - 1u); xx++) {
            let cc = m.cell_off + yy * m.nx + xx;
            for (var q = cells[cc]; q < cells[cc + 1u]; q++) {
                let j = sorted[q];
                if j <= i {
                    continue;
                }
                let sj = ps[j];
                let dx = ds_diff(sj.hx, sj.lx, si.hx, si.lx);
                let dy = ds_diff(sj.hy, sj.ly, si.hy, si.ly);
                let lim = ri + pp[j].radius + m.skin;
                if dx * dx + dy * dy < lim * lim && !is_bonded(i, j) {
                    if n < cap {
                        slots[base + n] = Slot(j, 0.0, 0.0, 0.0);
                        n++;
                    } else {
                        over = true;
                    }
                }
            }
        }
    }
    if over {
        atomicOr(&ctl[CTL_MAXD + 2u * params.n_members + pp[i].member], 1u);
    }
    // sort by j (insertion sort: few entries)
    for (var k = 1u; k < n; k++) {
        let v = slots[base + k].j;
        var q = k;
        while q > 0u && slots[base + q - 1u].j > v {
            slots[base + q].j = slots[base + q - 1u].j;
            q--;
        }
        slots[base + q].j = v;
    }
    // carry the shear force of pairs that stay candidates (both lists sorted by j)
    let prev = params.n_particles * cap + base;
    let np = atomicLoad(&pcount[3u * i + 1u]);
    var o = 0u;
    for (var k = 0u; k < n; k++) {
        let j = slots[base + k].j;
        while o < np && slots[prev + o].j < j {
            o++;
        }
        var fs = 0.0;
        var mr = 0.0;
        if o < np && slots[prev + o].j == j {
            fs = slots[prev + o].fs;
            mr = slots[prev + o].mr;
        }
        slots[base + k].fs = fs;
        slots[base + k].mr = mr;
    }
    atomicStore(&pcount[3u * i], n);
}

@compute @workgroup_size(64)
fn link_incoming(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_particles {
        return;
    }
    if members[pp[i].member].frozen != 0u {
        return;
    }
    let cap = params.cap_out;
    let n = atomicLoad(&pcount[3u * i]);
    for (var k = 0u; k < n; k++) {
        let j = slots[i * cap + k].j;
        let p = atomicAdd(&pcount[3u * j + 2u], 1u);
        if p < params.cap_in {
            in_ref[j * params.cap_in + p] = i * cap + k;
        } else {
            atomicOr(&ctl[CTL_MAXD + 2u * params.n_members + pp[j].member], 2u);
        }
    }
}

@compute @workgroup_size(64)
fn sort_incoming(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    if j >= params.n_particles {
        return;
    }
    let base = j * params.cap_in;
    let n = min(atomicLoad(&pcount[3u * j + 2u]), params.cap_in);
    for (var k = 1u; k < n; k++) {
        let v = in_ref[base + k];
        var q = k;
        while q > 0u && in_ref[base + q - 1u] > v {
            in_ref[base + q] = in_ref[base + q - 1u];
            q--;
        }
        in_ref[base + q] = v;
    }
}

@compute @workgroup_size(64)
fn contact_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_particles {
        return;
    }
    let cap = params.cap_out;
    let pi = pp[i];
    let m = members[pi.member];
    if m.frozen != 0u {
        return;
    }
    let si = ps[i];
    let n = atomicLoad(&pcount[3u * i]);
    for (var k = 0u; k < n; k++) {
        let s = i * cap + k;
        let j = slots[s].j;
        let sj = ps[j];
        let pj = pp[j];
        let kin = pair_kinematics(
            ds_diff(sj.hx, sj.lx, si.hx, si.lx),
            ds_diff(sj.hy, sj.ly, si.hy, si.ly),
            pi.radius, pj.radius,
            sj.vx - si.vx, sj.vy - si.vy, si.w, sj.w);
        let kn = series_stiffness(pi.kn_ball, pj.kn_ball);
        let mu = pair_friction(pi.friction, pj.friction);
        let mu_r = pair_rolling(pi.rolling, pj.rolling);
        var r_bar = 0.0; // the effective radius only where it is used (a division per slot and step)
        if mu_r > 0.0 {
            r_bar = effective_radius(pi.radius, pj.radius);
        }
        let r = unbonded_contact_step(slots[s].fs, slots[s].mr, kn, kn / m.kappa, mu, mu_r, r_bar, kin, m.dt);
        slots[s].fs = r.fs;
        slots[s].mr = r.mr;
        slot_out[s] = Res(r.r.fx_on_j, r.r.fy_on_j, r.r.m_on_i, r.r.m_on_j);
    }
}
