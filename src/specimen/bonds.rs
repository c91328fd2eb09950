//! Step 4 of genesis: bonds on near-touching pairs and additive particles.

use crate::material::{pair_index, Kind, MaterialTable};
use crate::solver::grid::CellGrid;
use crate::state::{bond_params, Bond, BondParams, BondScale, Particles};
use rand::seq::SliceRandom;
use rand::Rng;

/// Pairs (i < j, sorted) whose gap `d - R_i - R_j` is below `gap_ratio * min(R_i, R_j)`.
pub fn near_pairs(p: &Particles, gap_ratio: f64) -> Vec<(u32, u32)> {
    let rmax = p.radius.iter().cloned().fold(0.0, f64::max);
    let grid = CellGrid::build(&p.x, &p.y, 2.0 * rmax * (1.0 + gap_ratio.max(0.0)) + 1e-12);
    let mut out = Vec::new();
    for i in 0..p.len() {
        let mut js = Vec::new();
        grid.for_each_near(grid.cell_of[i], |j| {
            let j = j as usize;
            if j <= i {
                return;
            }
            let d = ((p.x[j] - p.x[i]).powi(2) + (p.y[j] - p.y[i]).powi(2)).sqrt();
            let gap = d - p.radius[i] - p.radius[j];
            if gap < gap_ratio * p.radius[i].min(p.radius[j]) {
                js.push(j as u32);
            }
        });
        js.sort_unstable();
        out.extend(js.into_iter().map(|j| (i as u32, j)));
    }
    out
}

/// Replaces Co particles by additives: `counts = [Co, WC, Ni]`. With `cluster_size <= 1` the
/// additive particles are drawn independently (the paper's random replacement); otherwise they
/// are placed in clusters grown over neighbour pairs, of mean size `cluster_size`.
pub fn assign_kinds<R: Rng>(p: &mut Particles, counts: [usize; 3], cluster_size: f64, pairs: &[(u32, u32)], rng: &mut R, table: &MaterialTable) {
    let n = p.len();
    for i in 0..n {
        p.set_kind(i, Kind::Co, table);
    }
    let mut is_co = vec![true; n];
    if cluster_size <= 1.0 {
        let mut idx: Vec<usize> = (0..n).collect();
        idx.shuffle(rng);
        let mut it = idx.into_iter();
        for (kind, count) in [(Kind::WC, counts[1]), (Kind::Ni, counts[2])] {
            for i in it.by_ref().take(count) {
                p.set_kind(i, kind, table);
            }
        }
        return;
    }
    // neighbour lists
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    for &(i, j) in pairs {
        adj[i as usize].push(j);
        adj[j as usize].push(i);
    }
    for (kind, count) in [(Kind::WC, counts[1]), (Kind::Ni, counts[2])] {
        let mut placed = 0usize;
        let mut guard = 0usize;
        while placed < count && guard < 100 * n + 100 {
            guard += 1;
            let seed = rng.random_range(0..n);
            if !is_co[seed] {
                continue;
            }
            // cluster size drawn uniformly in [1, 2 s - 1] (mean s)
            let hi = (2.0 * cluster_size - 1.0).round().max(1.0) as usize;
            let target = rng.random_range(1..=hi).min(count - placed);
            let mut frontier = vec![seed];
            let mut got = 0usize;
            while let Some(c) = frontier.pop() {
                if got >= target {
                    break;
                }
                if !is_co[c] {
                    continue;
                }
                is_co[c] = false;
                p.set_kind(c, kind, table);
                got += 1;
                let mut nb: Vec<usize> = adj[c].iter().map(|&x| x as usize).filter(|&x| is_co[x]).collect();
                nb.shuffle(rng);
                frontier.extend(nb);
            }
            placed += got;
        }
    }
}

/// Bonds (contact bond + parallel bond, both intact, forces zero) on the given pairs.
pub fn install_bonds(p: &Particles, pairs: &[(u32, u32)], table: &MaterialTable, scale: &BondScale) -> (Vec<Bond>, Vec<BondParams>) {
    let mut bonds = Vec::with_capacity(pairs.len());
    let mut params = Vec::with_capacity(pairs.len());
    for &(i, j) in pairs {
        let (iu, ju) = (i as usize, j as usize);
        bonds.push(Bond {
            i,
            j,
            pair: pair_index(Kind::from_index(p.kind[iu]), Kind::from_index(p.kind[ju])) as u8,
            cb_intact: true,
            pb_intact: true,
            cs_fs: 0.0,
            pb_fn: 0.0,
            pb_fs: 0.0,
            pb_m: 0.0,
        });
        params.push(bond_params(p, iu, ju, table, scale));
    }
    (bonds, params)
}
