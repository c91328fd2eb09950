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
/// are placed in compact clusters of mean size `cluster_size`.
///
/// Both draw one random permutation of the particles first. The random replacement takes its
/// first `counts[1]` entries for WC and the next `counts[2]` for Ni. The clustered placement
/// walks the same permutation for cluster seeds (skipping particles already taken) and grows
/// each cluster breadth-first over the neighbour pairs, neighbours taken in permutation order,
/// to a target size `1 + round(u_k (2 s - 2))` (uniform in [1, 2 s - 1], mean `s`) from the k-th
/// uniform draw `u_k` after the permutation. So the placement is continuous in `s` under common
/// random numbers: `s = 1` gives exactly the random replacement, and specimens of nearby sizes
/// share their cluster seeds (the diagnosis fits `s` through differences of such specimens).
pub fn assign_kinds<R: Rng>(p: &mut Particles, counts: [usize; 3], cluster_size: f64, pairs: &[(u32, u32)], rng: &mut R, table: &MaterialTable) {
    let n = p.len();
    for i in 0..n {
        p.set_kind(i, Kind::Co, table);
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(rng);
    if cluster_size <= 1.0 {
        let mut it = order.into_iter();
        for (kind, count) in [(Kind::WC, counts[1]), (Kind::Ni, counts[2])] {
            for i in it.by_ref().take(count) {
                p.set_kind(i, kind, table);
            }
        }
        return;
    }
    let mut rank = vec![0usize; n];
    for (k, &i) in order.iter().enumerate() {
        rank[i] = k;
    }
    // neighbour lists in permutation order
    let mut adj: Vec<Vec<u32>> = vec![Vec::new(); n];
    for &(i, j) in pairs {
        adj[i as usize].push(j);
        adj[j as usize].push(i);
    }
    for a in adj.iter_mut() {
        a.sort_by_key(|&x| rank[x as usize]);
    }
    let mut is_co = vec![true; n];
    let mut next_seed = 0usize;
    let mut queue = std::collections::VecDeque::new();
    for (kind, count) in [(Kind::WC, counts[1]), (Kind::Ni, counts[2])] {
        let mut placed = 0usize;
        while placed < count && next_seed < n {
            let seed = order[next_seed];
            next_seed += 1;
            if !is_co[seed] {
                continue;
            }
            let u: f64 = rng.random();
            let target = (1 + (u * (2.0 * cluster_size - 2.0)).round() as usize).min(count - placed);
            queue.clear();
            queue.push_back(seed);
            is_co[seed] = false;
            let mut got = 0usize;
            while let Some(c) = queue.pop_front() {
                p.set_kind(c, kind, table);
                got += 1;
                if got + queue.len() >= target {
                    // enough members queued: take them, add no more
                    continue;
                }
                for &x in &adj[c] {
                    let x = x as usize;
                    if is_co[x] && got + queue.len() < target {
                        is_co[x] = false;
                        queue.push_back(x);
                    }
                }
            }
            placed += got;
        }
    }
}

/// Cuts vacancies of total disk area `area_m2` (per unit thickness) into a packing: particles are
/// removed in the order of a random permutation drawn from its own stream (seeded by `seed`, so
/// the rest of genesis is unchanged) until the removed area reaches `area_m2` (to within half a
/// particle). Any kind may be removed, so the composition is kept on average. Specimens that
/// differ only in the extra porosity share their packing, and the vacancies of a smaller porosity
/// are a subset of those of a larger one (common random numbers across sizes). Returns the old ->
/// new index map of [`Particles::retain`].
pub fn cut_vacancies(p: &mut Particles, area_m2: f64, seed: u64) -> Vec<Option<u32>> {
    use rand::SeedableRng;
    let n = p.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x7661_6361_6e63_6965));
    let mut keep = vec![true; n];
    let mut removed_area = 0.0;
    for i in order {
        let a = std::f64::consts::PI * p.radius[i] * p.radius[i];
        if removed_area + 0.5 * a > area_m2 {
            break;
        }
        keep[i] = false;
        removed_area += a;
    }
    p.retain(&keep)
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
            cs_mr: 0.0,
            pb_fn: 0.0,
            pb_fs: 0.0,
            pb_m: 0.0,
        });
        params.push(bond_params(p, iu, ju, table, scale));
    }
    (bonds, params)
}
