//! Steps 1-3 of genesis: random disks, radius growth and balancing in walls, stress release,
//! floater deletion.

use crate::material::{Kind, MaterialTable};
use crate::physics::contact;
use crate::solver::cpu::CpuSolver;
use crate::solver::SolverError;
use crate::state::{Particles, Settings, System, Wall, WallShape};
use rand::Rng;

/// Result of steps 1-3.
pub struct Packed {
    pub particles: Particles,
    pub steps: u64,
    pub unbalanced_force_ratio: f64,
    pub locked_in_stress_pa: f64,
    pub floaters_deleted: usize,
}

/// Parameters of the random genesis.
pub struct GenesisParams {
    pub width_m: f64,
    pub height_m: f64,
    pub mean_radius_m: f64,
    pub radius_ratio: f64,
    pub porosity: f64,
    pub balance_force_ratio: f64,
    pub floater_min_contacts: u32,
    pub contact_gap_ratio: f64,
    pub kappa: f64,
    /// 0: uniform random positions; > 0: jittered hexagonal sites (fraction of the spacing).
    pub lattice_jitter: f64,
}

/// R_min and R_max for a mean radius and ratio (uniform distribution).
pub fn radius_range(mean: f64, ratio: f64) -> (f64, f64) {
    let rmin = 2.0 * mean / (1.0 + ratio);
    (rmin, ratio * rmin)
}

/// Number of disks of radii uniform in [rmin, rmax] that give `porosity` in a w x h box.
pub fn disk_count(w: f64, h: f64, rmin: f64, rmax: f64, porosity: f64) -> usize {
    disk_count_unrounded(w, h, rmin, rmax, porosity).round() as usize
}

/// [`disk_count`] before rounding (infinite where the disks are too small for an f64 area).
pub fn disk_count_unrounded(w: f64, h: f64, rmin: f64, rmax: f64, porosity: f64) -> f64 {
    let mean_r2 = (rmin * rmin + rmin * rmax + rmax * rmax) / 3.0;
    (1.0 - porosity) * w * h / (std::f64::consts::PI * mean_r2)
}

fn box_walls(w: f64, h: f64) -> Vec<Wall> {
    let mk = |name: &str, px, py, nx, ny| Wall {
        name: name.into(),
        shape: WallShape::Line { px, py, nx, ny },
        vx: 0.0,
        vy: 0.0,
        friction: 0.0,
    };
    vec![
        mk("bottom", 0.0, 0.0, 0.0, 1.0),
        mk("top", 0.0, h, 0.0, -1.0),
        mk("left", 0.0, 0.0, 1.0, 0.0),
        mk("right", w, 0.0, -1.0, 0.0),
    ]
}

/// Mean isotropic stress of the packing from its contacts, Pa: p = (1 / 2A) sum Fn d.
fn mean_stress(s: &CpuSolver, area: f64) -> (f64, f64) {
    let p = &s.sys.particles;
    let mut sum = 0.0;
    let mut ov_ratio = 0.0;
    let ov = s.contact_overlaps();
    for &(i, j, o) in &ov {
        let (i, j) = (i as usize, j as usize);
        let kn = contact::series_stiffness(p.kn_ball[i], p.kn_ball[j]);
        let d = p.radius[i] + p.radius[j] - o;
        sum += kn * o * d;
        ov_ratio += o / (p.radius[i] + p.radius[j]);
    }
    (sum / (2.0 * area), if ov.is_empty() { 0.0 } else { ov_ratio / ov.len() as f64 })
}

fn set_radii(s: &mut CpuSolver, target: &[f64], scale: f64, table: &MaterialTable) {
    let p = &mut s.sys.particles;
    for i in 0..p.len() {
        p.radius[i] = target[i] * scale;
        p.set_kind(i, Kind::Co, table);
        p.vx[i] = 0.0;
        p.vy[i] = 0.0;
        p.w[i] = 0.0;
    }
    s.sys.set_time_step(0.5, false);
    s.rebuild();
}

/// Runs until the unbalanced-force ratio is below `ratio` (checked every 100 steps) or `cap`.
fn balance(s: &mut CpuSolver, ratio: f64, cap: u64) -> Result<(u64, f64), SolverError> {
    let mut n = 0;
    let mut r = f64::INFINITY;
    while n < cap {
        for _ in 0..100 {
            s.step()?;
        }
        n += 100;
        r = s.unbalanced_force_ratio();
        if r < ratio {
            break;
        }
    }
    Ok((n, r))
}

/// Steps 1-3 of the paper's genesis, with the Co modulus for every particle (kinds are assigned
/// at step 4).
pub fn pack_random<R: Rng>(g: &GenesisParams, rng: &mut R, table: &MaterialTable) -> Result<Packed, SolverError> {
    let (rmin, rmax) = radius_range(g.mean_radius_m, g.radius_ratio);
    let n = disk_count(g.width_m, g.height_m, rmin, rmax, g.porosity);
    let radii: Vec<f64> = (0..n).map(|_| if rmax > rmin { rng.random_range(rmin..rmax) } else { rmin }).collect();
    let mut p = Particles::default();
    if g.lattice_jitter > 0.0 {
        // sites of a hexagonal lattice holding at least n disks, a random n of them used, each
        // displaced by up to `lattice_jitter` lattice spacings
        let mut a = (2.0 * g.width_m * g.height_m / (3f64.sqrt() * n as f64)).sqrt();
        let mut sites = Vec::new();
        for _ in 0..200 {
            sites.clear();
            let dy = a * 3f64.sqrt() / 2.0;
            let ny = ((g.height_m - 2.0 * rmax) / dy).floor() as usize + 1;
            let nx = ((g.width_m - 2.0 * rmax) / a).floor() as usize + 1;
            for r in 0..ny {
                for c in 0..nx {
                    let x = rmax + c as f64 * a + if r % 2 == 1 { 0.5 * a } else { 0.0 };
                    if x <= g.width_m - rmax {
                        sites.push((x, rmax + r as f64 * dy));
                    }
                }
            }
            if sites.len() >= n {
                break;
            }
            a *= 0.998;
        }
        let n_sites = sites.len();
        let keep = rand::seq::index::sample(rng, n_sites, n.min(n_sites)).into_vec();
        let mut keep = keep;
        keep.sort_unstable();
        for (k, &s) in keep.iter().enumerate() {
            let (x, y) = sites[s];
            let jx = rng.random_range(-1.0..1.0) * g.lattice_jitter * a;
            let jy = rng.random_range(-1.0..1.0) * g.lattice_jitter * a;
            let x = (x + jx).clamp(rmax, g.width_m - rmax);
            let y = (y + jy).clamp(rmax, g.height_m - rmax);
            p.push(x, y, radii[k], Kind::Co, table);
        }
    } else {
        for &r in &radii {
            let x = rng.random_range(rmax..(g.width_m - rmax));
            let y = rng.random_range(rmax..(g.height_m - rmax));
            p.push(x, y, r, Kind::Co, table);
        }
    }
    let sys = System {
        particles: p,
        bonds: Vec::new(),
        bond_params: Vec::new(),
        walls: box_walls(g.width_m, g.height_m),
        settings: Settings {
            damping: 0.7,
            dt_s: 1e-9,
            skin_m: 0.3 * rmin,
            kappa: g.kappa,
            gravity_y: 0.0,
            rolling_mu: [0.0; 3],
        },
        step: 0,
        time_s: 0.0,
    };
    let mut s = CpuSolver::new(sys);
    let mut steps = 0u64;
    // step 2: radius growth in stages
    // from random positions the disks must first come together; from lattice sites they are
    // nearly in place
    let stages: &[f64] = if g.lattice_jitter > 0.0 {
        &[0.97, 1.0]
    } else {
        &[0.55, 0.7, 0.8, 0.87, 0.9, 0.92, 0.935, 0.95, 0.96, 0.97, 0.98, 0.99, 1.0]
    };
    for &scale in stages {
        set_radii(&mut s, &radii, scale, table);
        let (k, r) = balance(&mut s, 2e-2, 1500)?;
        steps += k;
        if std::env::var("GPU_DEM_DEBUG").is_ok() {
            let (st, ov) = mean_stress(&s, g.width_m * g.height_m);
            eprintln!(
                "growth scale {scale}: steps {k} ufr {r:.3e} stress {st:.3e} Pa mean overlap {ov:.3e} contacts {}",
                s.contact_overlaps().len()
            );
        }
    }
    let (k, ufr) = balance(&mut s, g.balance_force_ratio, 6000)?;
    steps += k;
    // The packing is now at the target porosity, with overlaps where it is below the densest
    // packing's (the default 0.08, README "Genesis"). Its stress is reported; the bonds installed
    // at step 4 take the current overlap as their reference, so the bonded specimen starts
    // force-free.
    let area = g.width_m * g.height_m;
    let (locked, _) = mean_stress(&s, area);
    // step 3: delete floaters (fewer than `floater_min_contacts` contacts, walls counted),
    // repeatedly, since a deletion can make new floaters
    let mut p = s.sys.particles.clone();
    let walls = s.sys.walls.clone();
    let mut deleted = 0usize;
    loop {
        let pairs = super::bonds::near_pairs(&p, g.contact_gap_ratio);
        let mut cnt = vec![0u32; p.len()];
        for &(i, j) in &pairs {
            cnt[i as usize] += 1;
            cnt[j as usize] += 1;
        }
        for i in 0..p.len() {
            for w in &walls {
                let (ov, _, _) = w.overlap(p.x[i], p.y[i], p.radius[i]);
                if ov > -g.contact_gap_ratio * p.radius[i] {
                    cnt[i] += 1;
                }
            }
        }
        let keep: Vec<bool> = cnt.iter().map(|&c| c >= g.floater_min_contacts).collect();
        let gone = keep.iter().filter(|k| !**k).count();
        if gone == 0 {
            break;
        }
        deleted += gone;
        p.retain(&keep);
    }
    for i in 0..p.len() {
        p.vx[i] = 0.0;
        p.vy[i] = 0.0;
        p.w[i] = 0.0;
        p.theta[i] = 0.0;
    }
    Ok(Packed {
        particles: p,
        steps,
        unbalanced_force_ratio: ufr,
        locked_in_stress_pa: locked,
        floaters_deleted: deleted,
    })
}

/// Sorts particles row-major by cells of about two diameters (memory locality for the solvers).
pub fn spatial_sort(p: &mut Particles) {
    let rmax = p.radius.iter().cloned().fold(0.0, f64::max);
    let grid = crate::solver::grid::CellGrid::build(&p.x, &p.y, 4.0 * rmax);
    let order: Vec<usize> = grid.sorted.iter().map(|&i| i as usize).collect();
    macro_rules! perm {
        ($($f:ident),*) => {$( p.$f = order.iter().map(|&i| p.$f[i]).collect(); )*};
    }
    perm!(x, y, vx, vy, w, theta, radius, mass, inertia, kn_ball, friction, kind, fx, fy, moment);
}
