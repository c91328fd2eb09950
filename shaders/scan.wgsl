// scan.wgsl: work-efficient (Blelloch) exclusive prefix sum of u32, any length.
// scan_block scans blocks of 512 elements in workgroup memory (256 threads, up-sweep then
// down-sweep) and writes each block's total to the next level; the host repeats it on the block
// totals until one block is left, then scan_add adds each scanned total back to its block,
// top level first. All sums are integer, so the result is exact and timing-independent.

struct Level {
    off: u32,      // first element of this level in data
    len: u32,      // elements in this level
    off_next: u32, // where the block totals go (the next level)
    pad: u32,
}

@group(0) @binding(0) var<storage, read_write> data: array<u32>;
@group(0) @binding(1) var<storage, read_write> level: Level;

const SCAN_BLOCK: u32 = 512u;
var<workgroup> tmp: array<u32, 512>;

@compute @workgroup_size(256)
fn scan_block(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let lid = lid3.x;
    let lv = level;
    let base = wid.x * SCAN_BLOCK;
    let a = base + 2u * lid;
    let b = a + 1u;
    tmp[2u * lid] = select(0u, data[lv.off + min(a, lv.len - 1u)], a < lv.len);
    tmp[2u * lid + 1u] = select(0u, data[lv.off + min(b, lv.len - 1u)], b < lv.len);
    var offset = 1u;
    for (var d = 256u; d > 0u; d >>= 1u) {
        workgroupBarrier();
        if lid < d {
            let ai = offset * (2u * lid + 1u) - 1u;
            let bi = offset * (2u * lid + 2u) - 1u;
            tmp[bi] += tmp[ai];
        }
        offset *= 2u;
    }
    workgroupBarrier();
    if lid == 0u {
        data[lv.off_next + wid.x] = tmp[SCAN_BLOCK - 1u];
        tmp[SCAN_BLOCK - 1u] = 0u;
    }
    for (var d = 1u; d < SCAN_BLOCK; d *= 2u) {
        offset >>= 1u;
        workgroupBarrier();
        if lid < d {
            let ai = offset * (2u * lid + 1u) - 1u;
            let bi = offset * (2u * lid + 2u) - 1u;
            let t = tmp[ai];
            tmp[ai] = tmp[bi];
            tmp[bi] += t;
        }
    }
    workgroupBarrier();
    if a < lv.len {
        data[lv.off + a] = tmp[2u * lid];
    }
    if b < lv.len {
        data[lv.off + b] = tmp[2u * lid + 1u];
    }
}

// data[off + k] += data[off_next + k / 512] (the scanned block totals)
@compute @workgroup_size(256)
fn scan_add(@builtin(global_invocation_id) gid: vec3<u32>) {
    let lv = level;
    let k = gid.x;
    if k >= lv.len {
        return;
    }
    data[lv.off + k] += data[lv.off_next + k / SCAN_BLOCK];
}
