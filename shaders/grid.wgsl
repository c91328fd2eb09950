// grid.wgsl: cell-list build on the GPU (run only on rebuild steps, through indirect dispatch).
// clear_cells -> cell_count (cell of each particle, per-cell counts with atomics, rebuild
// snapshot) -> [scan.wgsl: exclusive scan of the counts, in place] -> scatter -> cell_sort
// (insertion sort of each cell's segment by particle index, so the order inside a cell is the
// index order, as the CPU's stable counting sort, whatever the thread timing).
// Cells of member m are cell_off .. cell_off + nx*ny; the grid is fixed at upload and positions
// are clamped into it (a clamped pair within one cell size still lands in adjacent cells).

@group(0) @binding(0) var<storage, read_write> params: Params;
@group(0) @binding(1) var<storage, read_write> members: array<Member>;
@group(0) @binding(2) var<storage, read_write> ps: array<PState>;
@group(0) @binding(3) var<storage, read_write> pp: array<PProp>;
@group(0) @binding(4) var<storage, read_write> cells: array<atomic<u32>>; // counts, then starts (n_cells + 1)
@group(0) @binding(5) var<storage, read_write> fill: array<atomic<u32>>;
@group(0) @binding(6) var<storage, read_write> cell_of: array<u32>;
@group(0) @binding(7) var<storage, read_write> sorted: array<u32>;

// grid.rs `cell_index`, with the frame offset of the grid origin in double-single.
fn cell_coord(h: f32, l: f32, x0h: f32, x0l: f32, cell: f32, n: u32) -> u32 {
    let t = floor(ds_diff(h, l, x0h, x0l) / cell);
    let c = u32(max(t, 0.0));
    return min(c, n - 1u);
}

@compute @workgroup_size(64)
fn clear_cells(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if c > params.n_cells {
        return;
    }
    atomicStore(&cells[c], 0u);
    atomicStore(&fill[c], 0u);
}

@compute @workgroup_size(64)
fn cell_count(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_particles {
        return;
    }
    let m = members[pp[i].member];
    if m.frozen != 0u {
        // a frozen member's particles stay out of the cells (its contacts are not rebuilt)
        return;
    }
    let s = ps[i];
    let cx = cell_coord(s.hx, s.lx, m.gx0h, m.gx0l, m.cell, m.nx);
    let cy = cell_coord(s.hy, s.ly, m.gy0h, m.gy0l, m.cell, m.ny);
    let c = m.cell_off + cy * m.nx + cx;
    cell_of[i] = c;
    atomicAdd(&cells[c], 1u);
    ps[i].rhx = s.hx;
    ps[i].rhy = s.hy;
    ps[i].rlx = s.lx;
    ps[i].rly = s.ly;
}

@compute @workgroup_size(64)
fn scatter(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.n_particles {
        return;
    }
    if members[pp[i].member].frozen != 0u {
        return;
    }
    let c = cell_of[i];
    let k = atomicAdd(&fill[c], 1u);
    sorted[atomicLoad(&cells[c]) + k] = i;
}

@compute @workgroup_size(64)
fn cell_sort(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if c >= params.n_cells {
        return;
    }
    let a = atomicLoad(&cells[c]);
    let b = atomicLoad(&cells[c + 1u]);
    for (var k = a + 1u; k < b; k++) {
        let v = sorted[k];
        var q = k;
        while q > a && sorted[q - 1u] > v {
            sorted[q] = sorted[q - 1u];
            q--;
        }
        sorted[q] = v;
    }
}
