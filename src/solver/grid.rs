//! Uniform cell list by counting sort (O(N)), shared by contact detection and genesis.
//!
//! Cell size is at least the largest interaction range (2 R_max + skin), so every pair in range
//! lies in the same or an adjacent cell. Particles are sorted by cell with a stable counting
//! sort, so the order inside each cell is the particle index order, independent of threads.

/// Cell list over a rectangle.
#[derive(Debug, Clone, Default)]
pub struct CellGrid {
    pub x0: f64,
    pub y0: f64,
    pub cell_m: f64,
    pub nx: usize,
    pub ny: usize,
    /// `start[c]..start[c+1]` indexes `sorted` for cell c (exclusive prefix sum of counts).
    pub start: Vec<u32>,
    /// Particle indices sorted by cell.
    pub sorted: Vec<u32>,
    /// Cell of each particle.
    pub cell_of: Vec<u32>,
}

/// Cell index of a point (clamped into the grid).
#[inline]
pub fn cell_index(x: f64, y: f64, x0: f64, y0: f64, cell_m: f64, nx: usize, ny: usize) -> u32 {
    let cx = (((x - x0) / cell_m).floor().max(0.0) as usize).min(nx - 1);
    let cy = (((y - y0) / cell_m).floor().max(0.0) as usize).min(ny - 1);
    (cy * nx + cx) as u32
}

/// Exclusive prefix sum; returns the total.
pub fn exclusive_scan(v: &mut [u32]) -> u32 {
    let mut acc = 0u32;
    for e in v.iter_mut() {
        let c = *e;
        *e = acc;
        acc += c;
    }
    acc
}

impl CellGrid {
    /// Builds the grid over the particles' bounding box.
    pub fn build(x: &[f64], y: &[f64], cell_m: f64) -> CellGrid {
        let n = x.len();
        if n == 0 {
            return CellGrid {
                cell_m,
                nx: 1,
                ny: 1,
                start: vec![0, 0],
                ..Default::default()
            };
        }
        let (mut xmin, mut ymin, mut xmax, mut ymax) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for i in 0..n {
            xmin = xmin.min(x[i]);
            xmax = xmax.max(x[i]);
            ymin = ymin.min(y[i]);
            ymax = ymax.max(y[i]);
        }
        // A dense packing has about one cell per particle. Particles thrown far out (a blown-up
        // run) would ask for a grid of billions of cells: above 4 n + 1024 cells the cells are
        // enlarged instead (still at least the interaction range, so no pair is missed).
        let max_cells = (4 * n + 1024) as f64;
        let mut cell_m = cell_m;
        let cells = |c: f64| (((xmax - xmin) / c).floor() + 1.0) * (((ymax - ymin) / c).floor() + 1.0);
        if cells(cell_m) > max_cells {
            let wide = ((xmax - xmin) * (ymax - ymin) / max_cells).sqrt();
            cell_m = cell_m.max(wide);
            while cells(cell_m) > max_cells {
                cell_m *= 1.25;
            }
        }
        let nx = (((xmax - xmin) / cell_m).floor() as usize + 1).max(1);
        let ny = (((ymax - ymin) / cell_m).floor() as usize + 1).max(1);
        let cell_of: Vec<u32> = (0..n).map(|i| cell_index(x[i], y[i], xmin, ymin, cell_m, nx, ny)).collect();
        let mut counts = vec![0u32; nx * ny + 1];
        for &c in &cell_of {
            counts[c as usize] += 1;
        }
        exclusive_scan(&mut counts);
        let start = counts.clone();
        let mut fill = counts;
        let mut sorted = vec![0u32; n];
        for (i, &c) in cell_of.iter().enumerate() {
            sorted[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        CellGrid {
            x0: xmin,
            y0: ymin,
            cell_m,
            nx,
            ny,
            start,
            sorted,
            cell_of,
        }
    }

    /// Calls `f(j)` for every particle in the 3x3 cells around cell `c`, cells in row-major order.
    #[inline]
    pub fn for_each_near(&self, c: u32, mut f: impl FnMut(u32)) {
        let (cx, cy) = ((c as usize) % self.nx, (c as usize) / self.nx);
        for yy in cy.saturating_sub(1)..=(cy + 1).min(self.ny - 1) {
            for xx in cx.saturating_sub(1)..=(cx + 1).min(self.nx - 1) {
                let cc = yy * self.nx + xx;
                for k in self.start[cc]..self.start[cc + 1] {
                    f(self.sorted[k as usize]);
                }
            }
        }
    }
}
