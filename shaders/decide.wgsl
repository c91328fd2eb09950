// decide.wgsl: once per step, one thread. Advances the step counter, decides whether the contact
// lists must be rebuilt (the CPU rule: 2 max|dx| >= skin or max|dx| + max|dwall| >= skin, per
// member; any member triggers a rebuild of all), and writes the indirect dispatch arguments of
// the rebuild kernels (full sizes, or zero workgroups).

@group(0) @binding(0) var<storage, read_write> params: Params;
@group(0) @binding(1) var<storage, read_write> members: array<Member>;
@group(0) @binding(2) var<storage, read_write> walls: array<Wall>;
@group(0) @binding(3) var<storage, read_write> ctl: array<atomic<u32>>;
@group(0) @binding(4) var<storage, read_write> args: array<u32>;
@group(0) @binding(5) var<storage, read_write> args_full: array<u32>;

@compute @workgroup_size(1)
fn decide() {
    let step = atomicLoad(&ctl[CTL_STEP_NEXT]);
    atomicStore(&ctl[CTL_STEP], step);
    atomicStore(&ctl[CTL_STEP_NEXT], step + 1u);
    var need = atomicLoad(&ctl[CTL_FORCE_REBUILD]) != 0u;
    for (var m = 0u; m < params.n_members; m++) {
        let mb = members[m];
        let dp = sqrt(bitcast<f32>(atomicLoad(&ctl[CTL_MAXD + m])));
        var dw = 0.0;
        for (var w = mb.w0; w < mb.w0 + mb.nw; w++) {
            let wl = walls[w];
            let dx = ds_diff(wl.hx, wl.lx, wl.rhx, wl.rlx);
            let dy = ds_diff(wl.hy, wl.ly, wl.rhy, wl.rly);
            dw = max(dw, sqrt(dx * dx + dy * dy));
        }
        if 2.0 * dp >= mb.skin || dp + dw >= mb.skin {
            need = true;
        }
        // the integrate kernel of this step sets it again (displacement from the rebuild position)
        atomicStore(&ctl[CTL_MAXD + m], 0u);
    }
    if need {
        for (var w = 0u; w < params.n_walls; w++) {
            walls[w].rhx = walls[w].hx;
            walls[w].rhy = walls[w].hy;
            walls[w].rlx = walls[w].lx;
            walls[w].rly = walls[w].ly;
        }
        atomicStore(&ctl[CTL_FORCE_REBUILD], 0u);
        atomicAdd(&ctl[CTL_REBUILDS], 1u);
    }
    atomicStore(&ctl[CTL_REBUILD], select(0u, 1u, need));
    for (var a = 0u; a < params.n_args; a++) {
        args[3u * a] = select(0u, args_full[3u * a], need);
        args[3u * a + 1u] = 1u;
        args[3u * a + 2u] = 1u;
    }
}
