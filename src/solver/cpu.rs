//! The CPU reference solver: f64, leapfrog (PFC's central difference), parallel with rayon and
//! deterministic: every interaction writes its own slot, then each particle gathers its slots in
//! a fixed order (no order-dependent float sums), so results do not depend on the thread count.

use super::grid::CellGrid;
use super::{Solver, SolverError};
use crate::physics::{self, contact, contact_bond, damping, parallel_bond, rolling, BreakMode, PairResultant};
use crate::state::{Bond, BondParams, BondPart, BreakEvent, StrengthUse, System, Wall};
use rayon::prelude::*;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};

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
    /// Rolling moment on j, N m (0 unless the pair has rolling resistance).
    pub mr: f64,
}

/// A wall-particle contact candidate with its shear history.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallContact {
    pub p: u32,
    pub fs: f64,
}

/// Bonds per parallel task of the bond pass.
const BOND_CHUNK: usize = 1024;
/// Particles per parallel task of the gather-and-integrate pass.
const PARTICLE_CHUNK: usize = 256;
/// Pairs whose kinematics the bond and contact passes compute ahead of their laws.
const KIN_CHUNK: usize = 32;

/// `max` that keeps a NaN (`f64::max` drops it), so a NaN displacement reaches the blow-up check.
#[inline]
fn nan_max(a: f64, b: f64) -> f64 {
    if a.is_nan() || b.is_nan() {
        f64::NAN
    } else {
        a.max(b)
    }
}

/// Unbonded contacts per parallel task of the force pass.
const CONTACT_CHUNK: usize = 2048;

/// `0..len` in consecutive ranges of `size` (the last one shorter), as parallel tasks.
fn chunk_ranges(len: usize, size: usize) -> impl IndexedParallelIterator<Item = (usize, usize)> {
    (0..len.div_ceil(size)).into_par_iter().map(move |c| (c * size, ((c + 1) * size).min(len)))
}

/// Raw pointers to one step's arrays, shared by the threads of its passes. Each pass writes the
/// slots of its own index range only, and reads what no pass of the same phase writes.
#[derive(Clone, Copy)]
struct StepView {
    n: usize,
    nb: usize,
    nc: usize,
    dt: f64,
    alpha: f64,
    kappa: f64,
    gravity: f64,
    packed: *mut [f64; 6],
    bonds: *mut Bond,
    bond_params: *const BondParams,
    bond_out: *mut PairResultant,
    bond_flags: *mut u8,
    break_at: *mut [f64; 2],
    contacts: *mut Contact,
    contact_out: *mut PairResultant,
    bond_csr: *const Csr,
    contact_csr: *const Csr,
    x: *mut f64,
    y: *mut f64,
    vx: *mut f64,
    vy: *mut f64,
    w: *mut f64,
    theta: *mut f64,
    fx: *mut f64,
    fy: *mut f64,
    moment: *mut f64,
    radius: *const f64,
    mass: *const f64,
    inertia: *const f64,
    kn_ball: *const f64,
    friction: *const f64,
    kind: *const u8,
    rolling: *const [f64; 3],
    ref_x: *const f64,
    ref_y: *const f64,
    wall_acc: *mut [f64; 3],
    /// Per-particle force and moment sums of the step, or null: with one thread the pair passes
    /// add each pair's resultant to its two particles as they go (see [`CpuSolver::acc`]) and
    /// the integration reads the sums instead of gathering the pair slots.
    acc: *mut [f64; 3],
    /// The run's strength use ([`CpuSolver::track_strength_use`]), or null: noted by the bond
    /// pass, so only a one-thread team has it.
    su: *mut StrengthUse,
    /// Per bond, [`strength_reciprocals`] (read where `su` is set), and the pair type whose loads
    /// are not noted ([`CpuSolver::track_strength_use`]).
    inv_strength: *const [f64; 4],
    su_skip: u8,
    walls: *const Wall,
    nw: usize,
    wall_contacts: *mut Vec<WallContact>,
    wall_force: *mut [f64; 2],
}
// SAFETY: the passes write disjoint slots (see the type's docs) and the view lives no longer
// than the borrow of the solver it was taken from.
unsafe impl Send for StepView {}
unsafe impl Sync for StepView {}

impl StepView {
    /// The pairs `lo..hi` (`pair(n)` gives pair n's particles) in runs of [`KIN_CHUNK`]: each run's
    /// kinematics first, in three loops (the centre offsets, then every square root and reciprocal
    /// of the run in a plain loop over arrays that the compiler turns into packed instructions, two
    /// pairs per instruction, then the rest, into a buffer), and then `law(n, kinematics)` for each pair of the run
    /// (the branchy bond or contact laws, which no longer wait on their pair's square root and
    /// division). The kinematics are those of [`physics::pair_kinematics`] bit for bit (IEEE square
    /// root and division are exact roundings, packed or not).
    #[inline]
    unsafe fn pair_runs(&self, lo: usize, hi: usize, pair: impl Fn(usize) -> (usize, usize), mut law: impl FnMut(usize, &physics::PairKinematics)) {
        let mut kin = [physics::PairKinematics::default(); KIN_CHUNK];
        let mut start = lo;
        while start < hi {
            let len = (hi - start).min(KIN_CHUNK);
            let mut d = [[0.0f64; 2]; KIN_CHUNK];
            let mut d2 = [1.0f64; KIN_CHUNK];
            for k in 0..len {
                let (i, j) = pair(start + k);
                let (a, b) = (&*self.packed.add(i), &*self.packed.add(j));
                let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                d[k] = [dx, dy];
                d2[k] = dx * dx + dy * dy;
            }
            let mut dist = [0.0f64; KIN_CHUNK];
            let mut inv = [0.0f64; KIN_CHUNK];
            for k in 0..KIN_CHUNK {
                dist[k] = d2[k].sqrt();
                inv[k] = 1.0 / dist[k];
            }
            for (k, o) in kin.iter_mut().enumerate().take(len) {
                let (i, j) = pair(start + k);
                let (a, b) = (&*self.packed.add(i), &*self.packed.add(j));
                *o = physics::pair_kinematics_at(d[k][0], d[k][1], dist[k], inv[k], a[5], b[5], b[2] - a[2], b[3] - a[3], a[4], b[4]);
            }
            for (k, o) in kin.iter().enumerate().take(len) {
                law(start + k, o);
            }
            start += len;
        }
    }

    /// Bonded pairs `lo..hi`: forces into their slots, break flags (and where they broke);
    /// returns how many bonds have flags.
    unsafe fn bonds(&self, lo: usize, hi: usize) -> u32 {
        if self.su.is_null() {
            self.bonds_with::<false>(lo, hi, &mut StrengthUse::default())
        } else {
            self.bonds_with::<true>(lo, hi, &mut *self.su)
        }
    }

    /// [`StepView::bonds`], noting the strength tests in `su` when `TRACK`.
    #[inline(always)]
    unsafe fn bonds_with<const TRACK: bool>(&self, lo: usize, hi: usize, su: &mut StrengthUse) -> u32 {
        let mut any = 0u32;
        let ends = |bi: usize| {
            let b = &*self.bonds.add(bi);
            (b.i as usize, b.j as usize)
        };
        self.pair_runs(lo, hi, ends, |bi, k| {
            let b = &mut *self.bonds.add(bi);
            let noted = TRACK && b.pair != self.su_skip;
            let inv = if noted { &*self.inv_strength.add(bi) } else { &[0.0; 4] };
            let (r, f) = bonded_pair_step_with::<TRACK>(b, &*self.bond_params.add(bi), k, self.dt, su, noted, inv);
            *self.bond_out.add(bi) = r;
            self.scatter(b.i as usize, b.j as usize, &r);
            *self.bond_flags.add(bi) = f;
            if f != 0 {
                let a = &*self.packed.add(b.i as usize);
                *self.break_at.add(bi) = [a[0] + k.arm_i_m * k.nx, a[1] + k.arm_i_m * k.ny];
                any += 1;
            }
        });
        any
    }

    /// Unbonded contacts `lo..hi`: forces into their slots, shear histories updated.
    unsafe fn contacts(&self, lo: usize, hi: usize) {
        let ends = |ci: usize| {
            let c = &*self.contacts.add(ci);
            (c.i as usize, c.j as usize)
        };
        self.pair_runs(lo, hi, ends, |ci, k| self.contact(ci, k));
    }

    /// One unbonded contact's force into its slot, its shear history updated.
    #[inline]
    unsafe fn contact(&self, ci: usize, k: &physics::PairKinematics) {
        let c = &mut *self.contacts.add(ci);
        let (i, j) = (c.i as usize, c.j as usize);
        let kn = contact::series_stiffness(*self.kn_ball.add(i), *self.kn_ball.add(j));
        let mu = contact::pair_friction(*self.friction.add(i), *self.friction.add(j));
        let roll = &*self.rolling;
        let mu_r = rolling::pair_rolling(roll[*self.kind.add(i) as usize], roll[*self.kind.add(j) as usize]);
        // the effective radius only where it is used (a division per contact and step)
        let rbar = if mu_r > 0.0 {
            rolling::effective_radius(*self.radius.add(i), *self.radius.add(j))
        } else {
            0.0
        };
        let r = unbonded_contact_step(&mut c.fs, &mut c.mr, kn, kn / self.kappa, mu, mu_r, rbar, k, self.dt);
        *self.contact_out.add(ci) = r;
        self.scatter(i, j, &r);
    }

    /// Particle `i`'s force and moment before any pair's are added: its weight. The gather and
    /// the one-thread sums both start from it (the sums' bit-for-bit equality needs the same
    /// start).
    #[inline]
    unsafe fn sum_start(&self, i: usize) -> [f64; 3] {
        [0.0, self.gravity * *self.mass.add(i), 0.0]
    }

    /// Adds pair (i, j)'s resultant to the particles' sums when the view has them: the operations
    /// the gather of [`StepView::integrate_chunk`] does for the pair's entries, in the same order
    /// per particle (the pair passes visit pairs in index order, bonds before contacts, as a
    /// particle's entries are listed), so the sums are the gather's bit for bit.
    #[inline]
    unsafe fn scatter(&self, i: usize, j: usize, r: &PairResultant) {
        if self.acc.is_null() {
            return;
        }
        let a = &mut *self.acc.add(i);
        a[0] -= r.fx_on_j;
        a[1] -= r.fy_on_j;
        a[2] += r.m_on_i;
        let a = &mut *self.acc.add(j);
        a[0] += r.fx_on_j;
        a[1] += r.fy_on_j;
        a[2] += r.m_on_j;
    }

    /// All wall contacts, sequentially in candidate order, into the per-particle accumulators.
    unsafe fn walls(&self) {
        for wi in 0..self.nw {
            let wall = &*self.walls.add(wi);
            let mut total = [0.0f64; 2];
            for wc in (*self.wall_contacts.add(wi)).iter_mut() {
                let i = wc.p as usize;
                let r = *self.radius.add(i);
                let (ov, nx, ny) = wall.overlap(*self.x.add(i), *self.y.add(i), r);
                let (fx, fy, m) = wall_contact_step(
                    &mut wc.fs,
                    ov,
                    nx,
                    ny,
                    r,
                    *self.vx.add(i) - wall.vx,
                    *self.vy.add(i) - wall.vy,
                    *self.w.add(i),
                    *self.kn_ball.add(i),
                    self.kappa,
                    wall.friction,
                    self.dt,
                );
                let a = &mut *self.wall_acc.add(i);
                a[0] += fx;
                a[1] += fy;
                a[2] += m;
                total[0] -= fx;
                total[1] -= fy;
            }
            *self.wall_force.add(wi) = total;
        }
    }

    /// Gathers and integrates particles `lo..hi`; returns their largest squared displacement
    /// since the last rebuild (NaN if one is NaN).
    unsafe fn integrate(&self, lo: usize, hi: usize) -> f64 {
        let mut maxd2 = 0.0f64;
        let mut start = lo;
        while start < hi {
            let end = (start + PARTICLE_CHUNK).min(hi);
            maxd2 = nan_max(maxd2, self.integrate_chunk(start, end));
            start = end;
        }
        maxd2
    }

    /// In two loops: gather the chunk's forces into a small buffer (the variable-length part),
    /// then integrate it (straight-line code whose iterations the core overlaps).
    unsafe fn integrate_chunk(&self, lo: usize, hi: usize) -> f64 {
        let mut acc = [[0.0f64; 3]; PARTICLE_CHUNK];
        if !self.acc.is_null() {
            // the pair passes summed the forces; reset the sums for the next step
            for (i, a) in (lo..hi).zip(acc.iter_mut()) {
                let s = &mut *self.acc.add(i);
                let wa = &*self.wall_acc.add(i);
                *a = [s[0] + wa[0], s[1] + wa[1], s[2] + wa[2]];
                *s = self.sum_start(i);
            }
        } else {
            self.gather_chunk(lo, hi, &mut acc);
        }
        self.integrate_gathered(lo, hi, &acc)
    }

    /// The forces and moments of particles `lo..hi` from their pair slots, in fixed order (bonds
    /// by index, then contacts by index), plus their wall forces.
    unsafe fn gather_chunk(&self, lo: usize, hi: usize, acc: &mut [[f64; 3]; PARTICLE_CHUNK]) {
        let (bond_csr, contact_csr) = (&*self.bond_csr, &*self.contact_csr);
        let bond_out = std::slice::from_raw_parts(self.bond_out, self.nb);
        let contact_out = std::slice::from_raw_parts(self.contact_out, self.nc);
        for (i, a) in (lo..hi).zip(acc.iter_mut()) {
            let [mut fx, mut fy, mut m] = self.sum_start(i);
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
            let wa = &*self.wall_acc.add(i);
            *a = [fx + wa[0], fy + wa[1], m + wa[2]];
        }
    }

    /// Integrates particles `lo..hi` under their forces and moments `acc`; returns their largest
    /// squared displacement since the last rebuild.
    #[inline]
    unsafe fn integrate_gathered(&self, lo: usize, hi: usize, acc: &[[f64; 3]; PARTICLE_CHUNK]) -> f64 {
        let (dt, alpha) = (self.dt, self.alpha);
        let mut maxd2 = 0.0f64;
        for (i, &[fx, fy, m]) in (lo..hi).zip(acc.iter()) {
            let (mass, pvx, pvy, pw) = (*self.mass.add(i), *self.vx.add(i), *self.vy.add(i), *self.w.add(i));
            let fx_d = fx + damping::local_damping(fx, pvx, alpha);
            let fy_d = fy + damping::local_damping(fy, pvy, alpha);
            let m_d = m + damping::local_damping(m, pw, alpha);
            let vx = pvx + fx_d / mass * dt;
            let vy = pvy + fy_d / mass * dt;
            let w = pw + m_d / *self.inertia.add(i) * dt;
            let x = *self.x.add(i) + vx * dt;
            let y = *self.y.add(i) + vy * dt;
            *self.x.add(i) = x;
            *self.y.add(i) = y;
            *self.vx.add(i) = vx;
            *self.vy.add(i) = vy;
            *self.w.add(i) = w;
            *self.theta.add(i) += w * dt;
            *self.fx.add(i) = fx;
            *self.fy.add(i) = fy;
            *self.moment.add(i) = m;
            *self.packed.add(i) = [x, y, vx, vy, w, *self.radius.add(i)];
            let (ddx, ddy) = (x - *self.ref_x.add(i), y - *self.ref_y.add(i));
            maxd2 = nan_max(maxd2, ddx * ddx + ddy * ddy);
        }
        maxd2
    }
}

/// A barrier for the solver's thread team. Waiters spin for a few microseconds (a step's passes
/// are that short), then yield their core (so a team that shares its cores with other work still
/// progresses), then, after `YIELD_FOR`, sleep until the barrier opens (a team whose solver sits
/// idle between runs costs nothing). `wait` returns false once a thread of the team panicked.
struct SpinBarrier {
    n: usize,
    count: AtomicUsize,
    generation: AtomicUsize,
    sleepers: AtomicUsize,
    poisoned: AtomicBool,
    lock: std::sync::Mutex<()>,
    wake: std::sync::Condvar,
}

/// How long a waiter at the team's barrier spins before it starts yielding its core.
const SPIN_FOR: std::time::Duration = std::time::Duration::from_micros(50);
/// How long it yields before it sleeps.
const YIELD_FOR: std::time::Duration = std::time::Duration::from_millis(2);

impl SpinBarrier {
    fn new(n: usize) -> SpinBarrier {
        SpinBarrier {
            n,
            count: AtomicUsize::new(0),
            generation: AtomicUsize::new(0),
            sleepers: AtomicUsize::new(0),
            poisoned: AtomicBool::new(false),
            lock: std::sync::Mutex::new(()),
            wake: std::sync::Condvar::new(),
        }
    }

    fn poison(&self) {
        self.poisoned.store(true, Ordering::SeqCst);
        let _l = self.lock.lock().unwrap_or_else(|e| e.into_inner());
        self.wake.notify_all();
    }

    fn wait(&self) -> bool {
        let g = self.generation.load(Ordering::SeqCst);
        if self.count.fetch_add(1, Ordering::SeqCst) + 1 == self.n {
            self.count.store(0, Ordering::SeqCst);
            self.generation.fetch_add(1, Ordering::SeqCst);
            if self.sleepers.load(Ordering::SeqCst) > 0 {
                let _l = self.lock.lock().unwrap_or_else(|e| e.into_inner());
                self.wake.notify_all();
            }
            return !self.poisoned.load(Ordering::SeqCst);
        }
        let open = || self.generation.load(Ordering::SeqCst) != g || self.poisoned.load(Ordering::SeqCst);
        let start = std::time::Instant::now();
        while !open() {
            for _ in 0..64 {
                std::hint::spin_loop();
            }
            let waited = start.elapsed();
            if waited > YIELD_FOR {
                // announce the sleep, then re-check under the lock: a releaser that opened the
                // barrier before seeing the announcement is seen here, one after it notifies
                let mut l = self.lock.lock().unwrap_or_else(|e| e.into_inner());
                self.sleepers.fetch_add(1, Ordering::SeqCst);
                while !open() {
                    l = self.wake.wait(l).unwrap_or_else(|e| e.into_inner());
                }
                self.sleepers.fetch_sub(1, Ordering::SeqCst);
                break;
            } else if waited > SPIN_FOR {
                std::thread::yield_now();
            }
        }
        !self.poisoned.load(Ordering::SeqCst)
    }
}

/// Poisons the barrier when its thread unwinds, so the rest of the team stops waiting.
struct PoisonOnPanic<'a>(&'a SpinBarrier);
impl Drop for PoisonOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.poison();
        }
    }
}

/// What the team's threads share.
struct Team {
    threads: usize,
    view: std::cell::UnsafeCell<Option<StepView>>,
    stop: AtomicBool,
    broke: Vec<AtomicU32>,
    maxd2: Vec<AtomicU64>,
    barrier: SpinBarrier,
}
// SAFETY: `view` is written by the leader only while the workers wait at the barrier.
unsafe impl Sync for Team {}

impl Team {
    fn share(&self, len: usize, t: usize) -> (usize, usize) {
        (len * t / self.threads, len * (t + 1) / self.threads)
    }
    /// Thread `t`'s share of the force passes; returns how many of its bonds have break flags.
    /// SAFETY: `v` is a view published for this step.
    unsafe fn phase_a(&self, v: &StepView, t: usize) -> u32 {
        let (lo, hi) = self.share(v.nb, t);
        let b = v.bonds(lo, hi);
        let (lo, hi) = self.share(v.nc, t);
        v.contacts(lo, hi);
        b
    }
    /// Thread `t`'s share of the gather-and-integrate pass; returns its largest displacement^2.
    /// SAFETY: as for `phase_a`, after every thread finished it.
    unsafe fn phase_b(&self, v: &StepView, t: usize) -> f64 {
        let (lo, hi) = self.share(v.n, t);
        v.integrate(lo, hi)
    }
    /// The loop of worker `t`: one step per opening of the barrier, until told to stop.
    fn work(&self, t: usize) {
        let _guard = PoisonOnPanic(&self.barrier);
        loop {
            if !self.barrier.wait() || self.stop.load(Ordering::SeqCst) {
                return;
            }
            // SAFETY: the leader published the view before the barrier opened and leaves it and
            // the solver alone until the step's last barrier
            let v = unsafe { (*self.view.get()).expect("a published step") };
            self.broke[t].store(unsafe { self.phase_a(&v, t) }, Ordering::Relaxed);
            if !self.barrier.wait() {
                return;
            }
            self.maxd2[t].store(unsafe { self.phase_b(&v, t) }.to_bits(), Ordering::Relaxed);
            if !self.barrier.wait() {
                return;
            }
        }
    }
}

/// The solver's worker threads (the thread that calls `advance` is the team's leader, thread 0).
/// They live as long as the solver, so the OS settles them on their own cores once; dropping
/// the handle stops and joins them.
struct TeamThreads {
    team: std::sync::Arc<Team>,
    handles: Vec<std::thread::JoinHandle<()>>,
}

impl TeamThreads {
    fn start(threads: usize) -> TeamThreads {
        let team = std::sync::Arc::new(Team {
            threads,
            view: std::cell::UnsafeCell::new(None),
            stop: AtomicBool::new(false),
            broke: (0..threads).map(|_| AtomicU32::new(0)).collect(),
            maxd2: (0..threads).map(|_| AtomicU64::new(0)).collect(),
            barrier: SpinBarrier::new(threads),
        });
        let handles = (1..threads)
            .map(|t| {
                let team = team.clone();
                std::thread::Builder::new()
                    .name(format!("gpu-dem-cpu-{t}"))
                    .spawn(move || team.work(t))
                    .expect("spawning a thread of the CPU solver's team")
            })
            .collect();
        TeamThreads { team, handles }
    }
}

impl Drop for TeamThreads {
    fn drop(&mut self) {
        self.team.stop.store(true, Ordering::SeqCst);
        self.team.barrier.wait();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

const BROKE_CB_T: u8 = 1;
const BROKE_CB_S: u8 = 2;
const BROKE_PB_T: u8 = 4;
const BROKE_PB_S: u8 = 8;

/// The reciprocals of a bond's strengths in the form its tests compare loads with, in
/// [`StrengthUse`]'s column order: the contact bond's normal and shear strength forces, the
/// parallel bond's normal strength times `A I` and shear strength times `A`. A strength that is
/// not positive and finite gives infinity (a run with it is never reused).
pub fn strength_reciprocals(bp: &BondParams) -> [f64; 4] {
    let g = &bp.pb;
    let inv = |x: f64| if x > 0.0 && x.is_finite() { 1.0 / x } else { f64::INFINITY };
    [
        inv(bp.cb_normal_n),
        inv(bp.cb_shear_n),
        inv(bp.pb_normal_strength_pa * g.area_m2 * g.inertia_m4),
        inv(bp.pb_shear_strength_pa * g.area_m2),
    ]
}

/// Forces of one bonded pair; updates its state and returns the resultant and break flags.
#[inline]
pub fn bonded_pair_step(b: &mut Bond, bp: &BondParams, k: &physics::PairKinematics, dt: f64) -> (PairResultant, u8) {
    bonded_pair_step_with::<false>(b, bp, k, dt, &mut StrengthUse::default(), false, &[0.0; 4])
}

/// [`bonded_pair_step`], when `TRACK` marking in `su` the tests that break the bond and, when
/// `noted` too, noting its strength tests' loads, each times the reciprocal of its strength in
/// `inv` ([`strength_reciprocals`]); the same forces and decisions bit for bit (the notes only
/// read them).
#[inline(always)]
fn bonded_pair_step_with<const TRACK: bool>(
    b: &mut Bond,
    bp: &BondParams,
    k: &physics::PairKinematics,
    dt: f64,
    su: &mut StrengthUse,
    noted: bool,
    inv: &[f64; 4],
) -> (PairResultant, u8) {
    let mut flags = 0u8;
    // a pair whose bonds have both broken takes its contact about `broken_ref_m` (the same value
    // as `overlap_ref_m` by default)
    let both_broken = !b.cb_intact && !b.pb_intact;
    let u = k.overlap_m - if both_broken { bp.broken_ref_m } else { bp.overlap_ref_m };
    if both_broken && u <= 0.0 {
        b.cs_fs = 0.0;
        b.cs_mr = 0.0;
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
        let check = contact_bond::contact_bond_check(fn_c, fs_c, bp.cb_normal_n, bp.cb_shear_n);
        if TRACK && noted {
            // the shear is noted even where the tension broke the bond (and the shear test did
            // not run): a larger record only makes reuse stricter
            su.note(b.pair, 0, -fn_c * inv[0]);
            su.note(b.pair, 1, fs_c.abs() * inv[1]);
        }
        if let Some(mode) = check {
            if TRACK {
                su.broke(b.pair, StrengthUse::test_of(BondPart::Contact, mode));
            }
            b.cb_intact = false;
            let (f1, f2) = contact_bond::after_contact_bond_break(mode, fn_c, fs_c, bp.mu);
            fn_c = f1;
            fs_c = f2;
            flags |= if mode == BreakMode::Tensile { BROKE_CB_T } else { BROKE_CB_S };
        }
    }
    b.cs_fs = fs_c;
    // rolling resistance of the contact part once it is frictional (in compression, no contact bond)
    let mr = if !b.cb_intact && u > 0.0 && bp.rolling_mu > 0.0 {
        rolling::rolling_moment(b.cs_mr, bp.kr, k.wrel_rad_s * dt, bp.rolling_mu, bp.r_bar_m, fn_c).0
    } else {
        0.0
    };
    b.cs_mr = mr;
    // parallel bond
    let (mut pfn, mut pfs, mut pm) = (0.0, 0.0, 0.0);
    if b.pb_intact {
        let (a, s, m) = parallel_bond::parallel_bond_increment(&bp.pb, b.pb_fn, b.pb_fs, b.pb_m, k.vn_m_s, k.vs_m_s, k.wrel_rad_s, dt);
        let check = parallel_bond::parallel_bond_break(&bp.pb, a, s, m, bp.pb_normal_strength_pa, bp.pb_shear_strength_pa);
        if TRACK && noted {
            // the screen's products: the tensile stress times A I, the shear stress times A
            let g = &bp.pb;
            su.note(b.pair, 2, (m.abs() * g.radius_m * g.area_m2 - a * g.inertia_m4) * inv[2]);
            su.note(b.pair, 3, s.abs() * inv[3]);
        }
        if let Some(mode) = check {
            if TRACK {
                su.broke(b.pair, StrengthUse::test_of(BondPart::Parallel, mode));
            }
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
    (physics::pair_resultant(k, fn_c + pfn, fs_c + pfs, pm + mr), flags)
}

/// Forces of one unbonded ball-ball contact (linear, Coulomb, rolling resistance `mu_r` when
/// positive); updates its shear and rolling histories.
#[allow(clippy::too_many_arguments)]
#[inline]
pub fn unbonded_contact_step(
    fs: &mut f64,
    mr: &mut f64,
    kn: f64,
    ks: f64,
    mu: f64,
    mu_r: f64,
    r_bar: f64,
    k: &physics::PairKinematics,
    dt: f64,
) -> PairResultant {
    if k.overlap_m <= 0.0 {
        *fs = 0.0;
        *mr = 0.0;
        return PairResultant::default();
    }
    let fn_c = contact::linear_normal_force(kn, k.overlap_m, false);
    let (f, _) = contact::shear_force_coulomb(*fs, ks, k.vs_m_s * dt, mu, fn_c, false);
    *fs = f;
    if mu_r > 0.0 {
        *mr = rolling::rolling_moment(*mr, rolling::rolling_stiffness(ks, r_bar), k.wrel_rad_s * dt, mu_r, r_bar, fn_c).0;
    }
    physics::pair_resultant(k, fn_c, f, *mr)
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

/// [`CpuSolver::dynamics`]: the solver's state between steps beyond its system.
#[derive(Debug, Clone, PartialEq)]
pub struct CpuDynamics {
    pub contacts: Vec<Contact>,
    pub wall_contacts: Vec<Vec<WallContact>>,
    pub ref_x: Vec<f64>,
    pub ref_y: Vec<f64>,
    pub wall_ref: Vec<[f64; 2]>,
    pub max_disp2: f64,
    pub rmax_m: f64,
    pub rebuilds: u64,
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
    /// Per-particle force and moment sums of a one-thread team's step: each starts the step at
    /// (0, gravity x mass, 0), the pair passes add their resultants to it as they go, and the
    /// integration reads it and resets it. The same sums, in the same order, as the gather of the
    /// pair slots that the other paths do (one pass over the pairs instead of two for one thread;
    /// several threads would race on a particle's sums).
    acc: Vec<[f64; 3]>,
    /// Where each bond that broke in the current step broke (its contact point), m.
    break_at: Vec<[f64; 2]>,
    /// The worker threads of `advance` (started by its first call with more than one thread).
    team: Option<TeamThreads>,
    /// The run's strength use, when asked for ([`CpuSolver::track_strength_use`]), and whether
    /// every step so far noted it (only a one-thread team's bond pass does).
    strength_use: Option<Box<StrengthUse>>,
    strength_use_complete: bool,
    /// Per bond, [`strength_reciprocals`] while the strength use is noted (else empty), and the
    /// pair type whose loads are not noted.
    inv_strength: Vec<[f64; 4]>,
    strength_use_skip: u8,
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
            acc: Vec::new(),
            break_at: vec![[0.0; 2]; nb],
            team: None,
            strength_use: None,
            strength_use_complete: false,
            inv_strength: Vec::new(),
            strength_use_skip: 0,
            sys,
        };
        s.rebuild();
        s
    }

    /// Notes from now on how close the run comes to each bond strength ([`StrengthUse`];
    /// [`Solver::strength_use`] returns it). Every break marks its pair type's test. The bond
    /// pass notes the loads of every test of every bond at every step, except for the pair type
    /// with the most bonds (the matrix, which any failure of the specimen breaks: noting it would
    /// cost the most and serve the least), whose record stays at 1, the bound that a test that
    /// never broke a bond gives (its load stayed below its strength). The strengths are those of
    /// the bond parameters at the call. Only a solver of one thread notes it: with more, the
    /// passes would race on the record, and [`Solver::strength_use`] returns None. The forces and
    /// decisions are the same bit for bit.
    pub fn track_strength_use(&mut self) {
        self.inv_strength = self.sys.bond_params.iter().map(strength_reciprocals).collect();
        let mut count = [0usize; 6];
        for b in &self.sys.bonds {
            count[b.pair as usize] += 1;
        }
        let skip = (0..6).max_by_key(|&p| (count[p], std::cmp::Reverse(p))).unwrap_or(0);
        self.strength_use_skip = skip as u8;
        let mut su = StrengthUse::default();
        su.0[skip] = [1.0; 4];
        for (b, inv) in self.sys.bonds.iter().zip(&self.inv_strength) {
            for (t, x) in inv.iter().enumerate() {
                if x.is_infinite() {
                    su.broke(b.pair, t);
                }
            }
        }
        self.strength_use = Some(Box::new(su));
        self.strength_use_complete = true;
    }

    /// The solver's own state between steps, beyond its system: the contact candidates with their
    /// shear histories, the wall candidates, and the positions at the last rebuild (which decide
    /// the next one). With the system, all a run needs to go on bit for bit
    /// ([`CpuSolver::restore_dynamics`]; the checkpoints of `crate::lab::checkpoint`).
    pub fn dynamics(&self) -> CpuDynamics {
        CpuDynamics {
            contacts: self.contacts.clone(),
            wall_contacts: self.wall_contacts.clone(),
            ref_x: self.ref_x.clone(),
            ref_y: self.ref_y.clone(),
            wall_ref: self.wall_ref.clone(),
            max_disp2: self.max_disp2,
            rmax_m: self.rmax_m,
            rebuilds: self.rebuilds,
        }
    }

    /// Puts back [`CpuSolver::dynamics`] of a run of this same system (after its own state has
    /// been put back into `sys`): the derived arrays (the contacts' index, the packed kinematics)
    /// follow. Errors when the shapes do not fit this solver's system.
    pub fn restore_dynamics(&mut self, d: CpuDynamics) -> Result<(), String> {
        let n = self.sys.particles.len();
        if d.ref_x.len() != n || d.ref_y.len() != n {
            return Err(format!("{} rebuild positions for {n} particles", d.ref_x.len()));
        }
        if d.wall_contacts.len() != self.sys.walls.len() || d.wall_ref.len() != self.sys.walls.len() {
            return Err(format!("{} wall lists for {} walls", d.wall_contacts.len(), self.sys.walls.len()));
        }
        let bad = |i: u32| i as usize >= n;
        if d.contacts.iter().any(|c| bad(c.i) || bad(c.j) || c.i >= c.j) || !d.contacts.windows(2).all(|w| (w[0].i, w[0].j) < (w[1].i, w[1].j)) {
            return Err("the contact list is not sorted pairs of this system's particles".into());
        }
        if d.wall_contacts.iter().flatten().any(|w| bad(w.p)) {
            return Err("a wall contact names a particle this system does not have".into());
        }
        self.contact_csr = Csr::build(n, d.contacts.iter().map(|c| (c.i, c.j)));
        self.contact_out = vec![PairResultant::default(); d.contacts.len()];
        self.contacts = d.contacts;
        self.wall_contacts = d.wall_contacts;
        self.ref_x = d.ref_x;
        self.ref_y = d.ref_y;
        self.wall_ref = d.wall_ref;
        self.max_disp2 = d.max_disp2;
        self.rmax_m = d.rmax_m;
        self.rebuilds = d.rebuilds;
        self.packed = pack(&self.sys.particles);
        self.wall_acc = vec![[0.0; 3]; n];
        self.events.clear();
        Ok(())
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
            let (fs, mr) = if oi < old.len() && old[oi].i == i && old[oi].j == j {
                (old[oi].fs, old[oi].mr)
            } else {
                (0.0, 0.0)
            };
            new.push(Contact { i, j, fs, mr });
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

    /// Serial work before a step: the packed copy follows hand edits, the contact lists are
    /// rebuilt when a particle or wall has moved far enough.
    fn pre_step(&mut self) {
        if self.packed.len() != self.sys.particles.len() {
            self.packed = pack(&self.sys.particles);
            self.wall_acc = vec![[0.0; 3]; self.sys.particles.len()];
        }
        if self.break_at.len() != self.sys.bonds.len() {
            self.break_at = vec![[0.0; 2]; self.sys.bonds.len()];
        }
        if self.needs_rebuild() {
            self.rebuild();
        }
    }

    /// Raw views of the step's arrays for the parallel passes; valid until `self` is next used.
    fn view(&mut self) -> StepView {
        let s = &self.sys.settings;
        let p = &mut self.sys.particles;
        StepView {
            n: p.len(),
            nb: self.sys.bonds.len().min(self.bond_out.len()),
            nc: self.contacts.len(),
            dt: s.dt_s,
            alpha: s.damping,
            kappa: s.kappa,
            gravity: s.gravity_y,
            packed: self.packed.as_mut_ptr(),
            bonds: self.sys.bonds.as_mut_ptr(),
            bond_params: self.sys.bond_params.as_ptr(),
            bond_out: self.bond_out.as_mut_ptr(),
            bond_flags: self.bond_flags.as_mut_ptr(),
            break_at: self.break_at.as_mut_ptr(),
            contacts: self.contacts.as_mut_ptr(),
            contact_out: self.contact_out.as_mut_ptr(),
            bond_csr: &self.bond_csr,
            contact_csr: &self.contact_csr,
            x: p.x.as_mut_ptr(),
            y: p.y.as_mut_ptr(),
            vx: p.vx.as_mut_ptr(),
            vy: p.vy.as_mut_ptr(),
            w: p.w.as_mut_ptr(),
            theta: p.theta.as_mut_ptr(),
            fx: p.fx.as_mut_ptr(),
            fy: p.fy.as_mut_ptr(),
            moment: p.moment.as_mut_ptr(),
            radius: p.radius.as_ptr(),
            mass: p.mass.as_ptr(),
            inertia: p.inertia.as_ptr(),
            kn_ball: p.kn_ball.as_ptr(),
            friction: p.friction.as_ptr(),
            kind: p.kind.as_ptr(),
            rolling: &self.sys.settings.rolling_mu,
            ref_x: self.ref_x.as_ptr(),
            ref_y: self.ref_y.as_ptr(),
            wall_acc: self.wall_acc.as_mut_ptr(),
            acc: std::ptr::null_mut(),
            su: std::ptr::null_mut(),
            inv_strength: self.inv_strength.as_ptr(),
            su_skip: self.strength_use_skip,
            walls: self.sys.walls.as_ptr(),
            nw: self.sys.walls.len(),
            wall_contacts: self.wall_contacts.as_mut_ptr(),
            wall_force: self.wall_force.as_mut_ptr(),
        }
    }

    /// Serial work after a step's passes: break events, the blow-up checks, wall motion and the
    /// clock. `broke` counts bonds with break flags, `maxd2` is the largest squared displacement
    /// since the last rebuild.
    fn post_step(&mut self, broke: u32, maxd2: f64) -> Result<(), SolverError> {
        let step_no = self.sys.step;
        let time = self.sys.time_s;
        let sys = &mut self.sys;
        if broke > 0 {
            for (bi, (&fl, b)) in self.bond_flags.iter().zip(sys.bonds.iter()).enumerate() {
                if fl == 0 {
                    continue;
                }
                let [cx, cy] = self.break_at[bi];
                for (bit, part, mode) in [
                    (BROKE_CB_T, BondPart::Contact, BreakMode::Tensile),
                    (BROKE_CB_S, BondPart::Contact, BreakMode::Shear),
                    (BROKE_PB_T, BondPart::Parallel, BreakMode::Tensile),
                    (BROKE_PB_S, BondPart::Parallel, BreakMode::Shear),
                ] {
                    if fl & bit != 0 {
                        self.events.push(BreakEvent::of_bond(bi, b, part, mode, step_no, time, [cx, cy]));
                    }
                }
            }
        }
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
        let dt = sys.settings.dt_s;
        for wall in sys.walls.iter_mut() {
            let (dx, dy) = (wall.vx * dt, wall.vy * dt);
            wall.translate(dx, dy);
        }
        sys.step += 1;
        sys.time_s += dt;
        Ok(())
    }

    /// One time step, its passes on rayon's pool:
    /// 1. bonded pairs and 2. unbonded contacts, one slot each, side by side (one fork-join for
    ///    both: for small specimens the wait at the end of a pass costs more than its work);
    /// 3. walls (few contacts), sequential, into per-particle accumulators;
    /// 4. per particle, in one pass: gather the slots in fixed order, add the wall forces,
    ///    integrate (leapfrog with local damping).
    pub fn step(&mut self) -> Result<(), SolverError> {
        self.pre_step();
        self.strength_use_complete = false;
        let v = self.view();
        let (n, nb, nc) = (v.n, v.nb, v.nc);
        let v = &v;
        // SAFETY (all passes): the view was taken just now and `self` is not touched until
        // `post_step`; each task writes the slots of its own index range only.
        let (broke, ()) = rayon::join(
            || chunk_ranges(nb, BOND_CHUNK).map(|(lo, hi)| unsafe { v.bonds(lo, hi) }).sum::<u32>(),
            || chunk_ranges(nc, CONTACT_CHUNK).for_each(|(lo, hi)| unsafe { v.contacts(lo, hi) }),
        );
        unsafe { v.walls() };
        let maxd2 = chunk_ranges(n, PARTICLE_CHUNK)
            .map(|(lo, hi)| unsafe { v.integrate(lo, hi) })
            .reduce(|| 0.0, nan_max);
        self.post_step(broke, maxd2)
    }

    /// `n` steps by the solver's team of `threads` threads (this one and `threads - 1` workers
    /// that live as long as the solver), each with a static share of the bonds, contacts and
    /// particles, meeting at a spinning barrier three times a step. It does exactly the
    /// arithmetic of [`CpuSolver::step`]; only which thread does which slot differs, so the
    /// results are the same bit for bit. A thread pool's workers fall asleep between passes this
    /// short and are woken for the next (a futex wake-up and a context switch, twice a step); a
    /// team that spins through the gaps does not. With one thread it is a plain loop.
    fn advance_team(&mut self, steps: u64, threads: usize) -> Result<(), SolverError> {
        if self.team.as_ref().map(|t| t.team.threads) != Some(threads) {
            self.team = None;
            self.team = Some(TeamThreads::start(threads));
        }
        let team = self.team.as_ref().expect("just started").team.clone();
        let _guard = PoisonOnPanic(&team.barrier);
        let lost = || panic!("a thread of the CPU solver's team panicked");
        for s in 0..steps {
            self.pre_step();
            let mut v = self.view();
            if threads == 1 {
                if s == 0 {
                    // the sums' start values (later steps' are set by the integration)
                    self.acc.clear();
                    // SAFETY: the view's mass pointer covers every particle index
                    self.acc.extend((0..self.sys.particles.len()).map(|i| unsafe { v.sum_start(i) }));
                }
                v.acc = self.acc.as_mut_ptr();
                if let Some(su) = self.strength_use.as_mut() {
                    if self.inv_strength.len() >= v.nb {
                        v.su = &mut **su;
                    } else {
                        self.strength_use_complete = false;
                    }
                }
            } else {
                self.strength_use_complete = false;
            }
            // SAFETY: the workers wait at the barrier and read the view only after it opens;
            // until the step's last barrier this thread touches `self` through the view only
            // (its share of the passes, and the walls pass, whose state no worker touches)
            unsafe { *team.view.get() = Some(v) };
            if !team.barrier.wait() {
                lost();
            }
            let broke0 = unsafe { team.phase_a(&v, 0) };
            unsafe { v.walls() };
            if !team.barrier.wait() {
                lost();
            }
            let maxd2_0 = unsafe { team.phase_b(&v, 0) };
            if !team.barrier.wait() {
                lost();
            }
            let broke = broke0 + team.broke[1..].iter().map(|b| b.load(Ordering::Relaxed)).sum::<u32>();
            let maxd2 = team.maxd2[1..].iter().map(|m| f64::from_bits(m.load(Ordering::Relaxed))).fold(maxd2_0, nan_max);
            self.post_step(broke, maxd2)?;
        }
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
        // from outside any pool: a team of as many threads as the solver's pool has (1: this
        // thread alone, no pool at all); from inside a pool's worker (solvers side by side on
        // its workers), with more than one thread: on the pool
        let threads = self.pool.as_ref().map_or_else(rayon::current_num_threads, |p| p.current_num_threads()).max(1);
        if threads == 1 || rayon::current_thread_index().is_none() {
            return self.advance_team(n, threads);
        }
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
    fn strength_use(&self) -> Option<StrengthUse> {
        self.strength_use.as_deref().filter(|_| self.strength_use_complete).copied()
    }
}
