// watch.wgsl: copies the state of the watched particles (the particles a lab probe reads: the
// bottom fibre of a beam, the gauge bands of a block) into a small buffer, once per advance, so
// that a load-curve sample reads back those rows with the walls instead of the whole state.

@group(0) @binding(0) var<storage, read_write> ps: array<PState>;
@group(0) @binding(1) var<storage, read_write> watch_idx: array<u32>;
@group(0) @binding(2) var<storage, read_write> watch_out: array<PState>;

@compute @workgroup_size(64)
fn gather_watch(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if k >= arrayLength(&watch_idx) {
        return;
    }
    watch_out[k] = ps[watch_idx[k]];
}
