//! The CPU reference solver: f64, leapfrog (PFC's central difference), parallel with rayon and
//! deterministic: every interaction writes its own slot, then each particle gathers its slots in
//! a fixed order (no order-dependent float sums), so results do not depend on the thread count.

use super::grid::CellGrid;
use super::{Solver, SolverError};
use crate::material::PAIR_NAMES;
use crate::physics::{self, contact, contact_bond, damping, parallel_bond, BreakMode, PairResultant};
use crate::state::{Bond, BondParams, BondPart, BreakEvent, System, Wall};
use rayon::prelude::*;

/// Compressed per-particle lists of (interaction index << 1 | role), role 0 = "i", 1 = "j".
#[derive(Debug, Clone, Default)]
struct Csr {
    offsets: Vec<u32>,
    entries: Vec<u32>,
}

impl Csr {
    fn build(n: usize, pairs: impl Iterator<Item = (u32, u32)> + Clone) -> Csr {
        let mut counts = vec![0u32; n + 1];
        for (i, j) in pairs.clone() {
            counts[i as usize] += 1;
            counts[j as usize] += 1;
        }
        super::grid::exclusive_scan(&mut counts);
        let offsets = counts.clone();
        let mut fill = counts;
        let mut entries = vec![0u32; offsets[n] as usize];
        for (k, (i, j)) in pairs.enumerate() {
            entries[fill[i as usize] as usize] = (k as u32) << 1;
            fill[i as usize] += 1;
            entries[fill[j as usize] as usize] = ((k as u32) << 1) | 1;
            fill[j as usize] += 1;
        }
        Csr { offsets, entries }
    }
    #[inline]
    fn of(&self, i: usize) -> &[u32] {
        &self.entries[self.offsets[i] as usize..self.offsets[i + 1] as usize]
    }
}

/// An unbonded ball-ball contact candidate (i < j) with its shear history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    pub i: u32,
    pub j: u32,
    pub fs: f64,
}

/// A wall-particle contact candidate with its shear history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallContact {
    pub p: u32,
    pub fs: f64,
}

/// Raw pointer wrapper for disjoint parallel writes (index i written by exactly one task).
#[derive(Clone, Copy)]
struct Out(*mut f64);
unsafe impl Send for Out {}
unsafe impl Sync for Out {}
impl Out {
    #[inline]
    unsafe fn set(self, i: usize, v: f64) {
        *self.0.add(i) = v;
    }
}

#[derive(Clone, Copy)]
struct PackedOut(*mut [f64; 6]);
unsafe impl Send for PackedOut {}
unsafe impl Sync for PackedOut {}
impl PackedOut {
    #[inline]
    unsafe fn set(self, i: usize, v: [f64; 6]) {
        *self.0.add(i) = v;
    }
}

/// Bonds per parallel task of the bond pass.
const BOND_CHUNK: usize = 1024;
/// Particles per parallel task of the gather-and-integrate pass.
const PARTICLE_CHUNK: usize = 256;

/// `max` that keeps a NaN (`f64::max` drops it), so a NaN displacement reaches the blow-up check.
#[inline]
fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

const BROKE_CB_T: u8 = 1;
const BROKE_CB_S: u8 = 2;
const BROKE_PB_T: u8 = 4;
const BROKE_PB_S: u8 = 8;

/// Forces of one bonded pair; updates its state and returns the resultant and break flags.
#[inline]
pub fn bonded_pair_step(b: &mut Bond, bp: &BondParams, k: &physics::PairKinematics, dt: f64) -> (PairResultant, u8) {
    let mut flags = 0u8;
    let u = k.overlap_m - bp.overlap_ref_m;
    if !b.cb_intact && !b.pb_intact && u <= 0.0 {
        b.cs_fs = 0.0;
        return (PairResultant::default(), 0);
    }
    // contact part: linear springs about the reference overlap, tension while the contact bond holds
    let mut fn_c = contact::linear_normal_force(bp.kn, u, b.cb_intact);
    let mut fs_c = if b.cb_intact || u > 0.0 {
        contact::shear_force_coulomb(b.cs_fs, bp.ks, k.vs_m_s * dt, bp.mu, fn_c, b.cb_intact).0
    } else {
        0.0
    };
    if b.cb_intact {
        if let Some(mode) = contact_bond::contact_bond_check(fn_c, fs_c, bp.cb_normal_n, bp.cb_shear_n) {
            b.cb_intact = false;
            let (f1, f2) = contact_bond::after_contact_bond_break(mode, fn_c, fs_c, bp.mu);
            fn_c = f1;
            fs_c = f2;
            flags |= if mode == BreakMode::Tensile { BROKE_CB_T } else { BROKE_CB_S };
        }
    }
    b.cs_fs = fs_c;
    // parallel bond
    let (mut pfn, mut pfs, mut pm) = (0.0, 0.0, 0.0);
    if b.pb_intact {
        let (a, s, m) = parallel_bond::parallel_bond_increment(&bp.pb, b.pb_fn, b.pb_fs, b.pb_m, k.vn_m_s, k.vs_m_s, k.wrel_rad_s, dt);
        if let Some(mode) = parallel_bond::parallel_bond_break(&bp.pb, a, s, m, bp.pb_normal_strength_pa, bp.pb_shear_strength_pa) {
            b.pb_intact = false;
            flags |= if mode == BreakMode::Tensile { BROKE_PB_T } else { BROKE_PB_S };
        } else {
            pfn = a;
            pfs = s;
            pm = m;
        }
    }
    b.pb_fn = pfn;
    b.pb_fs = pfs;
    b.pb_m = pm;
    (physics::pair_resultant(k, fn_c + pfn, fs_c + pfs, pm), flags)
}

/// Forces of one unbonded ball-ball contact (linear, Coulomb); updates its shear history.
#[inline]
pub fn unbonded_contact_step(fs: &mut f64, kn: f64, ks: f64, mu: f64, k: &physics::PairKinematics, dt: f64) -> PairResultant {
    if k.overlap_m <= 0.0 {
        *fs = 0.0;
        return PairResultant::default();
    }
    let fn_c = contact::linear_normal_force(kn, k.overlap_m, false);
    let (f, _) = contact::shear_force_coulomb(*fs, ks, k.vs_m_s * dt, mu, fn_c, false);
    *fs = f;
    physics::pair_resultant(k, fn_c, f, 0.0)
}

/// Force (fx, fy) and moment on a particle from a wall contact; updates the shear history.
/// The wall is rigid: kn = kn_ball, ks = kn / kappa.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn wall_contact_step(
    fs: &mut f64,
    overlap: f64,
    nx: f64,
    ny: f64,
    r: f64,
    dvx: f64,
    dvy: f64,
    w: f64,
    kn_ball: f64,
    kappa: f64,
    mu: f64,
    dt: f64,
) -> (f64, f64, f64) {
    if overlap <= 0.0 {
        *fs = 0.0;
        return (0.0, 0.0, 0.0);
    }
    let arm = r - overlap;
    // contact point velocity relative to the wall, along t = (-ny, nx): dv.t - w arm
    let vs = -dvx * ny + dvy * nx - w * arm;
    let fn_w = kn_ball * overlap;
    let (f, _) = contact::shear_force_coulomb(*fs, kn_ball / kappa, vs * dt, mu, fn_w, false);
    *fs = f;
    (fn_w * nx - f * ny, fn_w * ny + f * nx, -arm * f)
}

/// The CPU reference solver.
pub struct CpuSolver {
    pub sys: System,
    bond_csr: Csr,
    bond_partners: Csr,
    contacts: Vec<Contact>,
    contact_csr: Csr,
    wall_contacts: Vec<Vec<WallContact>>,
    bond_out: Vec<PairResultant>,
    bond_flags: Vec<u8>,
    contact_out: Vec<PairResultant>,
    ref_x: Vec<f64>,
    ref_y: Vec<f64>,
    wall_ref: Vec<[f64; 2]>,
    wall_force: Vec<[f64; 2]>,
    events: Vec<BreakEvent>,
    pool: Option<rayon::ThreadPool>,
    max_disp2: f64,
    /// Largest particle radius at the last rebuild, m.
    rmax_m: f64,
    rebuilds: u64,
    /// Packed copy of the kinematic state (x, y, vx, vy, w, r) per particle, so the pair loops
    /// read one cache line per particle instead of six arrays; refreshed by every integration.
    packed: Vec<[f64; 6]>,
    /// Wall forces and moments per particle of the current step (zero but for wall contacts).
    wall_acc: Vec<[f64; 3]>,
}

fn pack(p: &crate::state::Particles) -> Vec<[f64; 6]> {
    (0..p.len()).map(|i| [p.x[i], p.y[i], p.vx[i], p.vy[i], p.w[i], p.radius[i]]).collect()
}

impl CpuSolver {
    /// A solver on the global rayon pool.
    pub fn new(sys: System) -> CpuSolver {
        Self::with_threads(sys, None)
    }

    /// A solver on its own pool of `threads` threads (None: the global pool).
    pub fn with_threads(sys: System, threads: Option<usize>) -> CpuSolver {
        let n = sys.particles.len();
        let bond_csr = Csr::build(n, sys.bonds.iter().map(|b| (b.i, b.j)));
        let nb = sys.bonds.len();
        let nw = sys.walls.len();
        let mut s = CpuSolver {
            bond_partners: bond_csr.clone(),
            bond_csr,
            contacts: Vec::new(),
            contact_csr: Csr::default(),
            wall_contacts: vec![Vec::new(); nw],
            bond_out: vec![PairResultant::default(); nb],
            bond_flags: vec![0; nb],
            contact_out: Vec::new(),
            ref_x: Vec::new(),
            ref_y: Vec::new(),
            wall_ref: Vec::new(),
            wall_force: vec![[0.0; 2]; nw],
            events: Vec::new(),
            pool: threads.map(|t| rayon::ThreadPoolBuilder::new().num_threads(t).build().expect("thread pool")),
            max_disp2: 0.0,
            rmax_m: 0.0,
            rebuilds: 0,
            packed: pack(&sys.particles),
            wall_acc: vec![[0.0; 3]; sys.particles.len()],
            sys,
        };
        s.rebuild();
        s
    }

    /// How many times the contact lists were rebuilt.
    pub fn rebuilds(&self) -> u64 {
        self.rebuilds
    }

    /// Unbonded contact candidates (for tests and GPU parity).
    pub fn contacts(&self) -> &[Contact] {
        &self.contacts
    }

    /// Rebuilds unbonded contact candidates and wall candidates from a cell list, carrying the
    /// shear history of pairs that stay candidates (matched by particle ids).
    /// Also refreshes the packed kinematic copy from the system (call it after editing
    /// `sys.particles` by hand).
    pub fn rebuild(&mut self) {
        self.rebuilds += 1;
        self.packed = pack(&self.sys.particles);
        self.wall_acc = vec![[0.0; 3]; self.sys.particles.len()];
        let p = &self.sys.particles;
        let n = p.len();
        let skin = self.sys.settings.skin_m;
        let rmax = p.radius.iter().cloned().fold(0.0, f64::max);
        self.rmax_m = rmax;
        let cell = 2.0 * rmax + skin;
        let grid = CellGrid::build(&p.x, &p.y, cell.max(1e-12));
        let partners = &self.bond_partners;
        let bonds = &self.sys.bonds;
        let chunks: Vec<Vec<(u32, u32)>> = (0..n)
            .into_par_iter()
            .with_min_len(1024)
            .fold(Vec::new, |mut acc, i| {
                let (xi, yi, ri) = (p.x[i], p.y[i], p.radius[i]);
                let mut js: Vec<u32> = Vec::new();
                grid.for_each_near(grid.cell_of[i], |j| {
                    if (j as usize) <= i {
                        return;
                    }
                    let j = j as usize;
                    let (dx, dy) = (p.x[j] - xi, p.y[j] - yi);
                    let lim = ri + p.radius[j] + skin;
                    if dx * dx + dy * dy < lim * lim {
                        let bonded = partners.of(i).iter().any(|&e| {
                            let b = &bonds[(e >> 1) as usize];
                            b.i as usize == j || b.j as usize == j
                        });
                        if !bonded {
                            js.push(j as u32);
                        }
                    }
                });
                js.sort_unstable();
                acc.extend(js.into_iter().map(|j| (i as u32, j)));
                acc
            })
            .collect();
        // rayon's fold + collect keeps chunk order, so the concatenation is sorted by (i, j)
        let mut new: Vec<Contact> = Vec::with_capacity(chunks.iter().map(|c| c.len()).sum());
        let old = std::mem::take(&mut self.contacts);
        let mut oi = 0usize;
        for (i, j) in chunks.into_iter().flatten() {
            while oi < old.len() && (old[oi].i, old[oi].j) < (i, j) {
                oi += 1;
            }
            let fs = if oi < old.len() && old[oi].i == i && old[oi].j == j {
                old[oi].fs
            } else {
                0.0
            };
            new.push(Contact { i, j, fs });
        }
        debug_assert!(new.windows(2).all(|w| (w[0].i, w[0].j) < (w[1].i, w[1].j)));
        self.contact_csr = Csr::build(n, new.iter().map(|c| (c.i, c.j)));
        self.contact_out = vec![PairResultant::default(); new.len()];
        self.contacts = new;
        // walls
        for (w, wall) in self.sys.walls.iter().enumerate() {
            let old = std::mem::take(&mut self.wall_contacts[w]);
            let mut oi = 0usize;
            let mut list = Vec::new();
            for i in 0..n {
                let (ov, _, _) = wall.overlap(p.x[i], p.y[i], p.radius[i]);
                if ov > -skin {
                    while oi < old.len() && (old[oi].p as usize) < i {
                        oi += 1;
                    }
                    let fs = if oi < old.len() && old[oi].p as usize == i { old[oi].fs } else { 0.0 };
                    list.push(WallContact { p: i as u32, fs });
                }
            }
            self.wall_contacts[w] = list;
        }
        self.ref_x = p.x.clone();
        self.ref_y = p.y.clone();
        self.wall_ref = self.sys.walls.iter().map(|w| w.position()).collect();
        self.max_disp2 = 0.0;
    }

    fn needs_rebuild(&self) -> bool {
        let skin = self.sys.settings.skin_m;
        let dp = self.max_disp2.sqrt();
        let dw = self
            .sys
            .walls
            .iter()
            .zip(&self.wall_ref)
            .map(|(w, r)| {
                let p = w.position();
                ((p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2)).sqrt()
            })
            .fold(0.0, f64::max);
        2.0 * dp >= skin || dp + dw >= skin
    }

    /// One time step.
    pub fn step(&mut self) -> Result<(), SolverError> {
        if self.packed.len() != self.sys.particles.len() {
            self.packed = pack(&self.sys.particles);
            self.wall_acc = vec![[0.0; 3]; self.sys.particles.len()];
        }
        if self.needs_rebuild() {
            self.rebuild();
        }
        let dt = self.sys.settings.dt_s;
        let alpha = self.sys.settings.damping;
        let kappa = self.sys.settings.kappa;
        let gravity = self.sys.settings.gravity_y;
        let step_no = self.sys.step;
        let time = self.sys.time_s;
        let sys = &mut self.sys;
        let p = &sys.particles;
        let pk = &self.packed;
        let kin = |i: usize, j: usize| {
            let (a, b) = (&pk[i], &pk[j]);
            physics::pair_kinematics(b[0] - a[0], b[1] - a[1], a[5], b[5], b[2] - a[2], b[3] - a[3], a[4], b[4])
        };
        // 1. bonded pairs and 2. unbonded contacts, one slot each, side by side (one fork-join
        //    for both: for small specimens the wait at the end of a pass costs more than its work)
        //    (bonds in chunks with a plain inner loop: the pair step inlines into it)
        let (bond_out, bond_flags) = (&mut self.bond_out, &mut self.bond_flags);
        let (contacts, contact_out) = (&mut self.contacts, &mut self.contact_out);
        let (broke, ()) = rayon::join(
            || {
                sys.bonds
                    .par_chunks_mut(BOND_CHUNK)
                    .zip(sys.bond_params.par_chunks(BOND_CHUNK))
                    .zip(bond_out.par_chunks_mut(BOND_CHUNK).zip(bond_flags.par_chunks_mut(BOND_CHUNK)))
                    .map(|((bs, bps), (outs, fls))| {
                        let mut any = 0u32;
                        for (((b, bp), out), fl) in bs.iter_mut().zip(bps).zip(outs.iter_mut()).zip(fls.iter_mut()) {
                            let k = kin(b.i as usize, b.j as usize);
                            let (r, f) = bonded_pair_step(b, bp, &k, dt);
                            *out = r;
                            *fl = f;
                            any += (f != 0) as u32;
                        }
                        any
                    })
                    .sum::<u32>()
            },
            || {
                contacts.par_iter_mut().zip(contact_out.par_iter_mut()).with_min_len(2048).for_each(|(c, out)| {
                    let (i, j) = (c.i as usize, c.j as usize);
                    let k = kin(i, j);
                    let kn = contact::series_stiffness(p.kn_ball[i], p.kn_ball[j]);
                    let mu = contact::pair_friction(p.friction[i], p.friction[j]);
                    *out = unbonded_contact_step(&mut c.fs, kn, kn / kappa, mu, &k, dt);
                })
            },
        );
        if broke > 0 {
            for (bi, (&fl, b)) in self.bond_flags.iter().zip(sys.bonds.iter()).enumerate() {
                if fl == 0 {
                    continue;
                }
                let k = kin(b.i as usize, b.j as usize);
                let (cx, cy) = (p.x[b.i as usize] + k.arm_i_m * k.nx, p.y[b.i as usize] + k.arm_i_m * k.ny);
                for (bit, part, mode) in [
                    (BROKE_CB_T, BondPart::Contact, BreakMode::Tensile),
                    (BROKE_CB_S, BondPart::Contact, BreakMode::Shear),
                    (BROKE_PB_T, BondPart::Parallel, BreakMode::Tensile),
                    (BROKE_PB_S, BondPart::Parallel, BreakMode::Shear),
                ] {
                    if fl & bit != 0 {
                        self.events.push(BreakEvent {
                            step: step_no,
                            time_s: time,
                            bond: bi as u32,
                            i: b.i,
                            j: b.j,
                            pair: PAIR_NAMES[b.pair as usize],
                            part,
                            mode,
                            x_m: cx,
                            y_m: cy,
                        });
                    }
                }
            }
        }
        // 3. walls (few contacts): sequential, in candidate order, into per-particle accumulators
        let n = p.len();
        for (w, wall) in sys.walls.iter().enumerate() {
            let mut total = [0.0f64; 2];
            for wc in self.wall_contacts[w].iter_mut() {
                let i = wc.p as usize;
                let (ov, nx, ny) = wall.overlap(p.x[i], p.y[i], p.radius[i]);
                let (fx, fy, m) = wall_contact_step(
                    &mut wc.fs,
                    ov,
                    nx,
                    ny,
                    p.radius[i],
                    p.vx[i] - wall.vx,
                    p.vy[i] - wall.vy,
                    p.w[i],
                    p.kn_ball[i],
                    kappa,
                    wall.friction,
                    dt,
                );
                self.wall_acc[i][0] += fx;
                self.wall_acc[i][1] += fy;
                self.wall_acc[i][2] += m;
                total[0] -= fx;
                total[1] -= fy;
            }
            self.wall_force[w] = total;
        }
        // 4. per particle, in one pass: gather the slots in fixed order, add the wall forces,
        //    integrate (leapfrog with local damping)
        let p = &mut sys.particles;
        let ptr = [
            Out(p.x.as_mut_ptr()),
            Out(p.y.as_mut_ptr()),
            Out(p.vx.as_mut_ptr()),
            Out(p.vy.as_mut_ptr()),
            Out(p.w.as_mut_ptr()),
            Out(p.theta.as_mut_ptr()),
            Out(p.fx.as_mut_ptr()),
            Out(p.fy.as_mut_ptr()),
            Out(p.moment.as_mut_ptr()),
        ];
        let p = &sys.particles;
        let (rx, ry) = (&self.ref_x, &self.ref_y);
        let pkp = PackedOut(self.packed.as_mut_ptr());
        let (bond_csr, bond_out, contact_csr, contact_out) = (&self.bond_csr, &self.bond_out, &self.contact_csr, &self.contact_out);
        let wall_acc = &self.wall_acc;
        // in chunks, in two loops each: gather the chunk's forces into a small buffer (the
        // variable-length part), then integrate it (straight-line code whose iterations the
        // core overlaps); the arithmetic per particle is the same either way
        let chunks = n.div_ceil(PARTICLE_CHUNK);
        let maxd2 = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let (lo, hi) = (c * PARTICLE_CHUNK, ((c + 1) * PARTICLE_CHUNK).min(n));
                let mut acc = [[0.0f64; 3]; PARTICLE_CHUNK];
                for (i, a) in (lo..hi).zip(acc.iter_mut()) {
                    let (mut fx, mut fy, mut m) = (0.0, gravity * p.mass[i], 0.0);
                    for (csr, out) in [(bond_csr, bond_out), (contact_csr, contact_out)] {
                        for &e in csr.of(i) {
                            let r = &out[(e >> 1) as usize];
                            if e & 1 == 0 {
                                fx -= r.fx_on_j;
                                fy -= r.fy_on_j;
                                m += r.m_on_i;
                            } else {
                                fx += r.fx_on_j;
                                fy += r.fy_on_j;
                                m += r.m_on_j;
                            }
                        }
                    }
                    let wa = &wall_acc[i];
                    *a = [fx + wa[0], fy + wa[1], m + wa[2]];
                }
                let mut maxd2 = 0.0f64;
                for (i, &[fx, fy, m]) in (lo..hi).zip(acc.iter()) {
                    let fx_d = fx + damping::local_damping(fx, p.vx[i], alpha);
                    let fy_d = fy + damping::local_damping(fy, p.vy[i], alpha);
                    let m_d = m + damping::local_damping(m, p.w[i], alpha);
                    let vx = p.vx[i] + fx_d / p.mass[i] * dt;
                    let vy = p.vy[i] + fy_d / p.mass[i] * dt;
                    let w = p.w[i] + m_d / p.inertia[i] * dt;
                    let x = p.x[i] + vx * dt;
                    let y = p.y[i] + vy * dt;
                    // SAFETY: index i is written by this task only.
                    unsafe {
                        ptr[0].set(i, x);
                        ptr[1].set(i, y);
                        ptr[2].set(i, vx);
                        ptr[3].set(i, vy);
                        ptr[4].set(i, w);
                        ptr[5].set(i, p.theta[i] + w * dt);
                        ptr[6].set(i, fx);
                        ptr[7].set(i, fy);
                        ptr[8].set(i, m);
                        pkp.set(i, [x, y, vx, vy, w, p.radius[i]]);
                    }
                    let (ddx, ddy) = (x - rx[i], y - ry[i]);
                    maxd2 = nan_max(maxd2, ddx * ddx + ddy * ddy);
                }
                maxd2
            })
            .reduce(|| 0.0, nan_max);
        if !maxd2.is_finite() {
            return Err(SolverError::BlowUp {
                step: step_no,
                what: "a particle position became NaN or infinite".into(),
                cause: crate::solver::BLOW_UP_CAUSE.into(),
            });
        }
        // the contact lists are rebuilt before any particle has moved half the skin, so a larger
        // displacement than that plus the largest radius means one step moved a particle by more
        // than a radius: contacts are skipped over and the run is meaningless
        let half_skin = 0.5 * sys.settings.skin_m;
        let limit = half_skin + self.rmax_m;
        if maxd2 > limit * limit {
            return Err(SolverError::BlowUp {
                step: step_no,
                what: format!(
                    "a particle moved {:.3e} m in one step, more than the largest radius ({:.3e} m): particles are flying off",
                    maxd2.sqrt() - half_skin,
                    self.rmax_m
                ),
                cause: crate::solver::BLOW_UP_CAUSE.into(),
            });
        }
        self.max_disp2 = maxd2;
        for list in &self.wall_contacts {
            for wc in list {
                self.wall_acc[wc.p as usize] = [0.0; 3];
            }
        }
        for wall in sys.walls.iter_mut() {
            let (dx, dy) = (wall.vx * dt, wall.vy * dt);
            wall.translate(dx, dy);
        }
        sys.step += 1;
        sys.time_s += dt;
        Ok(())
    }

    /// Kinetic energy (translational + rotational) with the inertial masses, J.
    pub fn kinetic_energy(&self) -> f64 {
        let p = &self.sys.particles;
        (0..p.len())
            .map(|i| 0.5 * p.mass[i] * (p.vx[i] * p.vx[i] + p.vy[i] * p.vy[i]) + 0.5 * p.inertia[i] * p.w[i] * p.w[i])
            .sum()
    }

    /// Runs `f` on a worker thread of this solver's pool (or of the global one). The step's
    /// parallel passes then start from inside the pool; started from an outside thread, each
    /// pass would be handed to the pool and waited for (a futex wake-up and a context switch,
    /// three times a step), which cost small specimens more than their work.
    fn in_pool<R: Send>(&mut self, f: impl FnOnce(&mut Self) -> R + Send) -> R {
        match self.pool.take() {
            Some(pool) => {
                let r = pool.install(|| f(self));
                self.pool = Some(pool);
                r
            }
            None => {
                let mut out = None;
                rayon::scope(|_| out = Some(f(self)));
                out.expect("the scope ran its body")
            }
        }
    }

    /// Unbalanced-force ratio: mean |F| over particles / mean contact force magnitude.
    pub fn unbalanced_force_ratio(&self) -> f64 {
        let p = &self.sys.particles;
        let n = p.len().max(1) as f64;
        let mean_unbal: f64 = (0..p.len()).map(|i| (p.fx[i] * p.fx[i] + p.fy[i] * p.fy[i]).sqrt()).sum::<f64>() / n;
        let mut sum = 0.0;
        let mut cnt = 0usize;
        for r in self.bond_out.iter().chain(self.contact_out.iter()) {
            let f = (r.fx_on_j * r.fx_on_j + r.fy_on_j * r.fy_on_j).sqrt();
            if f > 0.0 {
                sum += f;
                cnt += 1;
            }
        }
        if cnt == 0 {
            return 0.0;
        }
        mean_unbal / (sum / cnt as f64)
    }

    /// Touching unbonded contacts (overlap > 0) per particle, bonds not counted.
    pub fn contact_overlaps(&self) -> Vec<(u32, u32, f64)> {
        let p = &self.sys.particles;
        self.contacts
            .iter()
            .filter_map(|c| {
                let (i, j) = (c.i as usize, c.j as usize);
                let d = ((p.x[j] - p.x[i]).powi(2) + (p.y[j] - p.y[i]).powi(2)).sqrt();
                let ov = p.radius[i] + p.radius[j] - d;
                (ov > 0.0).then_some((c.i, c.j, ov))
            })
            .collect()
    }

    /// Mutable access to walls (moving them between runs).
    pub fn walls_mut(&mut self) -> &mut Vec<Wall> {
        &mut self.sys.walls
    }
}

impl Solver for CpuSolver {
    fn advance(&mut self, n: u64) -> Result<(), SolverError> {
        self.in_pool(|s| {
            for _ in 0..n {
                s.step()?;
            }
            Ok(())
        })
    }
    fn wall_forces(&mut self) -> Vec<[f64; 2]> {
        self.wall_force.clone()
    }
    fn wall_positions(&mut self) -> Vec<[f64; 2]> {
        self.sys.walls.iter().map(|w| w.position()).collect()
    }
    fn set_wall_velocity(&mut self, wall: usize, v: [f64; 2]) {
        self.sys.walls[wall].vx = v[0];
        self.sys.walls[wall].vy = v[1];
    }
    fn take_break_events(&mut self) -> Vec<BreakEvent> {
        std::mem::take(&mut self.events)
    }
    fn system(&mut self) -> &System {
        &self.sys
    }
    fn steps(&self) -> u64 {
        self.sys.step
    }
    fn system_time(&self) -> f64 {
        self.sys.time_s
    }
    fn backend_name(&self) -> String {
        "cpu".into()
    }
}
