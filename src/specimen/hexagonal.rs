//! Regular hexagonal (triangular) packing of equal disks, for verification against closed forms
//! (plane modulus E = 2 kn / (sqrt(3) t), Poisson ratio 1/3 for normal springs only).

use crate::material::{Kind, MaterialTable};
use crate::state::Particles;

/// Equal disks of radius `r` in `rows` rows of `cols` disks; odd rows are shifted by r. The lattice
/// starts at (r, r). Rows are horizontal, so every disk touches two neighbours in its row and up
/// to four in the rows above and below.
pub fn hexagonal_particles(cols: usize, rows: usize, r: f64, table: &MaterialTable) -> Particles {
    let mut p = Particles::default();
    let dy = r * 3f64.sqrt();
    for row in 0..rows {
        let off = if row % 2 == 1 { r } else { 0.0 };
        for c in 0..cols {
            p.push(r + off + 2.0 * r * c as f64, r + dy * row as f64, r, Kind::Co, table);
        }
    }
    p
}

/// Columns and rows of the largest hexagonal packing of radius `r` that fits a w x h box.
pub fn fit_box(w: f64, h: f64, r: f64) -> (usize, usize) {
    let cols = (((w - r) / (2.0 * r)).floor() as usize).max(1);
    let rows = (((h - 2.0 * r) / (r * 3f64.sqrt())).floor() as usize + 1).max(1);
    (cols, rows)
}
