// walls.wgsl: one workgroup per wall. Sums the per-particle wall forces of the wall's member in a
// fixed order (each of 256 threads sums a fixed strided subset in index order, then a fixed tree
// in workgroup memory), stores the total, then moves the wall by v dt (double-single).

@group(0) @binding(0) var<storage, read_write> params: Params;
@group(0) @binding(1) var<storage, read_write> members: array<Member>;
@group(0) @binding(2) var<storage, read_write> walls: array<Wall>;
@group(0) @binding(3) var<storage, read_write> wall_vel: array<vec2<f32>>;
@group(0) @binding(4) var<storage, read_write> wstate: array<vec4<f32>>;

var<workgroup> sx: array<f32, 256>;
var<workgroup> sy: array<f32, 256>;
var<workgroup> range: vec3<u32>;

@compute @workgroup_size(256)
fn wall_reduce(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid3: vec3<u32>) {
    let w = wid.x;
    let lid = lid3.x;
    if lid == 0u {
        let m = members[walls[w].member];
        range = vec3<u32>(m.p0, m.p1, walls[w].slot * params.n_particles);
    }
    let rg = workgroupUniformLoad(&range);
    var ax = 0.0;
    var ay = 0.0;
    for (var p = rg.x + lid; p < rg.y; p += 256u) {
        let f = wstate[rg.z + p];
        ax += f.y;
        ay += f.z;
    }
    sx[lid] = ax;
    sy[lid] = ay;
    for (var st = 128u; st > 0u; st >>= 1u) {
        workgroupBarrier();
        if lid < st {
            sx[lid] += sx[lid + st];
            sy[lid] += sy[lid + st];
        }
    }
    workgroupBarrier();
    if lid == 0u {
        walls[w].fx = sx[0];
        walls[w].fy = sy[0];
        let dt = members[walls[w].member].dt;
        let v = wall_vel[w];
        let px = ds_add(walls[w].hx, walls[w].lx, v.x * dt, params.one);
        let py = ds_add(walls[w].hy, walls[w].ly, v.y * dt, params.one);
        walls[w].hx = px.x;
        walls[w].lx = px.y;
        walls[w].hy = py.x;
        walls[w].ly = py.y;
    }
}
