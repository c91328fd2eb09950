//! Particle, bond and wall state as plain arrays (structure of arrays for particles), shared by
//! both solvers. `System` is the host-side truth: the CPU solver steps it in place, the GPU
//! solver uploads it and downloads into it.

use crate::material::{pair_index, Kind, MaterialTable};
use crate::physics::{contact, contact_bond, parallel_bond, rolling, BreakMode};
use serde::Serialize;

/// Particles as structure of arrays, SI units. Velocities are at the half step (leapfrog).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Particles {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub vx: Vec<f64>,
    pub vy: Vec<f64>,
    /// Angular velocity, rad/s.
    pub w: Vec<f64>,
    /// Rotation angle, rad (for output only).
    pub theta: Vec<f64>,
    pub radius: Vec<f64>,
    /// Inertial (possibly density-scaled) mass, kg.
    pub mass: Vec<f64>,
    /// Inertial (possibly density-scaled) moment of inertia, kg m^2.
    pub inertia: Vec<f64>,
    /// Ball normal stiffness kn_ball = 2 t E_c, N/m.
    pub kn_ball: Vec<f64>,
    pub friction: Vec<f64>,
    pub kind: Vec<u8>,
    /// Unbalanced force and moment of the last step (before damping).
    pub fx: Vec<f64>,
    pub fy: Vec<f64>,
    pub moment: Vec<f64>,
}

impl Particles {
    pub fn len(&self) -> usize {
        self.x.len()
    }
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }
    /// Positions `[x, y]` of particles `idx`, in that order, m.
    pub fn positions_of(&self, idx: &[usize]) -> Vec<[f64; 2]> {
        idx.iter().map(|&i| [self.x[i], self.y[i]]).collect()
    }
    /// Appends a particle at rest with physical mass `rho pi R^2 t` and inertia `m R^2 / 2`.
    pub fn push(&mut self, x: f64, y: f64, r: f64, kind: Kind, table: &MaterialTable) {
        let pm = &table.particle[kind as usize];
        let mass = pm.density_kg_m3 * std::f64::consts::PI * r * r * crate::physics::THICKNESS_M;
        self.x.push(x);
        self.y.push(y);
        self.vx.push(0.0);
        self.vy.push(0.0);
        self.w.push(0.0);
        self.theta.push(0.0);
        self.radius.push(r);
        self.mass.push(mass);
        self.inertia.push(0.5 * mass * r * r);
        self.kn_ball.push(contact::ball_normal_stiffness(pm.modulus_pa));
        self.friction.push(pm.friction);
        self.kind.push(kind as u8);
        self.fx.push(0.0);
        self.fy.push(0.0);
        self.moment.push(0.0);
    }
    /// Re-assigns a particle's kind: stiffness, friction and physical mass follow.
    pub fn set_kind(&mut self, i: usize, kind: Kind, table: &MaterialTable) {
        let pm = &table.particle[kind as usize];
        let r = self.radius[i];
        let mass = pm.density_kg_m3 * std::f64::consts::PI * r * r * crate::physics::THICKNESS_M;
        self.kind[i] = kind as u8;
        self.mass[i] = mass;
        self.inertia[i] = 0.5 * mass * r * r;
        self.kn_ball[i] = contact::ball_normal_stiffness(pm.modulus_pa);
        self.friction[i] = pm.friction;
    }
    /// Keeps only the particles with `keep[i]`; returns the old -> new index map.
    pub fn retain(&mut self, keep: &[bool]) -> Vec<Option<u32>> {
        let mut map = vec![None; self.len()];
        let mut n = 0u32;
        for (i, k) in keep.iter().enumerate() {
            if *k {
                map[i] = Some(n);
                n += 1;
            }
        }
        macro_rules! filt {
            ($($f:ident),*) => {$(
                let v = std::mem::take(&mut self.$f);
                self.$f = v.into_iter().zip(keep).filter(|(_, k)| **k).map(|(x, _)| x).collect();
            )*};
        }
        filt!(x, y, vx, vy, w, theta, radius, mass, inertia, kn_ball, friction, kind, fx, fy, moment);
        map
    }
}

/// Which of the two bonds of a pair broke.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
pub enum BondPart {
    Contact,
    Parallel,
}

/// Constant parameters of a bonded pair (contact + contact bond + parallel bond).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BondParams {
    /// Contact normal and shear stiffness, N/m.
    pub kn: f64,
    pub ks: f64,
    /// Coulomb friction min(mu_A, mu_B).
    pub mu: f64,
    /// Reference overlap of the contact part, m: the overlap when the bond was installed. The
    /// contact's normal force is `kn (U - U_ref)` (with tension while the contact bond holds), so
    /// a specimen bonded in a dense packing starts force-free (as Yade's cohesive contacts and
    /// LAMMPS BPM bonds do); PFC2D 3.1 would keep the overlap force locked in.
    pub overlap_ref_m: f64,
    /// The reference once both bonds have broken, m: `overlap_ref_m`, or with the scene's
    /// `extensions.broken_pair_contact = Touching` `max(overlap_ref_m, 0)` (a pair bonded across a
    /// gap then pushes back only once its disks touch, as PFC2D's linear contact).
    pub broken_ref_m: f64,
    /// Contact-bond strengths as forces, N.
    pub cb_normal_n: f64,
    pub cb_shear_n: f64,
    pub pb: parallel_bond::ParallelBondGeometry,
    pub pb_normal_strength_pa: f64,
    pub pb_shear_strength_pa: f64,
    /// Rolling-resistance coefficient of the pair (`additive-rolling`; 0 = none) and the rolling
    /// stiffness `k_s R_bar^2`, N m/rad (physics::rolling).
    pub rolling_mu: f64,
    pub kr: f64,
    /// Effective radius `R_A R_B / (R_A + R_B)`, m (the rolling moment's lever).
    pub r_bar_m: f64,
}

/// The strength tests of a bond, in the order of [`StrengthUse`]'s columns: the contact bond's
/// normal and shear strength, the parallel bond's normal and shear strength.
pub const STRENGTH_TESTS: [&str; 4] = ["contact_bond_normal", "contact_bond_shear", "parallel_bond_normal", "parallel_bond_shear"];

/// The largest use of each bond strength over a run, per pair type (rows: index into
/// [`crate::material::PAIR_NAMES`]; columns: [`STRENGTH_TESTS`]): the load a test compares with
/// its strength over that strength (the contact bond's tensile normal force, its shear force,
/// the parallel bond's largest tensile stress `-Fn/A + |M| R/I`, its shear stress `|Fs|/A`), the
/// largest over every step of every intact bond of the pair type in the run (0 when there was
/// none); `INFINITY` once a test of that pair type broke a bond.
///
/// What it is for: the strengths enter a run only through these tests, so a run whose strengths
/// differ only where the recorded use stays below the new strength (`use x old / new < 1`,
/// with no break of that test) takes every decision of this one and is this run bit for bit
/// (`calibrate::eval::Evaluator` reuses it instead of simulating it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StrengthUse(pub [[f64; 4]; 6]);

impl StrengthUse {
    /// The column ([`STRENGTH_TESTS`]) of the test that breaks `part` in `mode`.
    #[inline(always)]
    pub fn test_of(part: BondPart, mode: BreakMode) -> usize {
        match (part, mode) {
            (BondPart::Contact, BreakMode::Tensile) => 0,
            (BondPart::Contact, BreakMode::Shear) => 1,
            (BondPart::Parallel, BreakMode::Tensile) => 2,
            (BondPart::Parallel, BreakMode::Shear) => 3,
        }
    }
    /// The record that a run's break events alone give, without noting any load: infinite for
    /// the tests that broke a bond (`events`), 1 for every other, the bound that a test that
    /// never broke a bond gives (its load stayed below its strength). It admits only stronger
    /// bonds of the unbroken tests, at no cost to the run.
    pub fn from_breaks(events: &[BreakEvent]) -> StrengthUse {
        let mut su = StrengthUse([[1.0; 4]; 6]);
        for e in events {
            let p = crate::material::PAIR_NAMES
                .iter()
                .position(|n| *n == e.pair)
                .expect("break events name pairs of PAIR_NAMES");
            su.broke(p as u8, Self::test_of(e.part, e.mode));
        }
        su
    }
    /// Notes a use `u` (load over strength) of test `t` of pair type `pair` (a maximum without a
    /// branch: the bond pass notes every test of every bond at every step).
    #[inline(always)]
    pub fn note(&mut self, pair: u8, t: usize, u: f64) {
        let slot = &mut self.0[pair as usize][t];
        *slot = if u > *slot { u } else { *slot };
    }
    /// Notes that test `t` of pair type `pair` broke a bond.
    #[inline(always)]
    pub fn broke(&mut self, pair: u8, t: usize) {
        self.0[pair as usize][t] = f64::INFINITY;
    }
    /// Whether a run with the strengths `new` takes every decision of the run this use was
    /// recorded in, with the strengths `old` (the runs otherwise the same): for every test whose
    /// strength differs, no break and `use x old / new` below `1 - 1e-9` (a margin far above the
    /// few ULP by which the recorded ratio and the tests' own arithmetic can differ).
    pub fn admits(&self, old: &BondStrengths, new: &BondStrengths) -> bool {
        (0..6).all(|p| {
            (0..4).all(|t| {
                if old.pa[p][t] == new.pa[p][t] && old.factor[p] == new.factor[p] {
                    return true;
                }
                let (a, b) = (old.effective(p, t), new.effective(p, t));
                a > 0.0 && b > 0.0 && a.is_finite() && b.is_finite() && self.0[p][t] * (a / b) < 1.0 - 1e-9
            })
        })
    }
}

/// The bond strengths of a run by pair type (rows as [`StrengthUse`]'s): the material table's
/// strengths in Pa (columns: [`STRENGTH_TESTS`]) and the factor the `weak-interface` extension
/// puts on each pair type's strengths (`BondScale::strength_factor`). A pair type that a run has
/// no bonds of has zeros and factor 1.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BondStrengths {
    pub pa: [[f64; 4]; 6],
    pub factor: [f64; 6],
}

impl BondStrengths {
    /// Strength `t` of pair type `p` with its factor.
    pub fn effective(&self, p: usize, t: usize) -> f64 {
        self.factor[p] * self.pa[p][t]
    }
}

/// A bonded pair (i < j), installed at genesis. It keeps acting as a frictional contact after
/// both its bonds have broken.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bond {
    pub i: u32,
    pub j: u32,
    /// Index into [`crate::material::PAIR_NAMES`].
    pub pair: u8,
    pub cb_intact: bool,
    pub pb_intact: bool,
    /// Shear force of the contact part, N (along t, on j).
    pub cs_fs: f64,
    /// Rolling moment of the contact part, N m (on j), once it is frictional.
    pub cs_mr: f64,
    /// Parallel-bond normal force, shear force and moment.
    pub pb_fn: f64,
    pub pb_fs: f64,
    pub pb_m: f64,
}

/// A broken bond, logged when it breaks.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BreakEvent {
    pub step: u64,
    pub time_s: f64,
    pub bond: u32,
    pub i: u32,
    pub j: u32,
    pub pair: &'static str,
    pub part: BondPart,
    pub mode: BreakMode,
    pub x_m: f64,
    pub y_m: f64,
}

impl BreakEvent {
    /// The event of bond `k` (`b`), broken in `part` and `mode` at step `step`, time `time_s`, at
    /// the point `at` (m).
    pub fn of_bond(k: usize, b: &Bond, part: BondPart, mode: BreakMode, step: u64, time_s: f64, at: [f64; 2]) -> BreakEvent {
        BreakEvent {
            step,
            time_s,
            bond: k as u32,
            i: b.i,
            j: b.j,
            pair: crate::material::PAIR_NAMES[b.pair as usize],
            part,
            mode,
            x_m: at[0],
            y_m: at[1],
        }
    }
}

/// Bond parameters of pair (i, j) from the material table.
pub fn bond_params(p: &Particles, i: usize, j: usize, table: &MaterialTable, extension: &BondScale) -> BondParams {
    let (ki, kj) = (Kind::from_index(p.kind[i]), Kind::from_index(p.kind[j]));
    let pm = &table.pair[pair_index(ki, kj)];
    let (ri, rj) = (p.radius[i], p.radius[j]);
    let kn = contact::series_stiffness(p.kn_ball[i], p.kn_ball[j]);
    let ks = kn / table.kappa;
    let r_bar = rolling::effective_radius(ri, rj);
    let s = extension.strength_factor(ki, kj);
    let overlap_ref_m = {
        let d = ((p.x[j] - p.x[i]).powi(2) + (p.y[j] - p.y[i]).powi(2)).sqrt();
        ri + rj - d
    };
    BondParams {
        kn,
        ks,
        mu: contact::pair_friction(p.friction[i], p.friction[j]),
        overlap_ref_m,
        broken_ref_m: if extension.touching_after_break {
            overlap_ref_m.max(0.0)
        } else {
            overlap_ref_m
        },
        cb_normal_n: s * contact_bond::strength_force(pm.contact_bond_normal_strength_pa, ri, rj),
        cb_shear_n: s * contact_bond::strength_force(pm.contact_bond_shear_strength_pa, ri, rj),
        pb: parallel_bond::parallel_bond_geometry(ri, rj, table.lambda, pm.parallel_bond_modulus_pa, table.kappa_bar),
        pb_normal_strength_pa: s * pm.parallel_bond_normal_strength_pa,
        pb_shear_strength_pa: s * pm.parallel_bond_shear_strength_pa,
        rolling_mu: rolling::pair_rolling(extension.rolling[ki as usize], extension.rolling[kj as usize]),
        kr: rolling::rolling_stiffness(ks, r_bar),
        r_bar_m: r_bar,
    }
}

/// The extensions that act on bonded pairs: strength scaling of bonds that touch an additive
/// particle (`weak-interface`) and the rolling resistance of their contact once frictional
/// (`additive-rolling`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BondScale {
    /// Factor on bond strengths of pairs touching WC / Ni (1.0 = the base model).
    pub wc: f64,
    pub ni: f64,
    /// Rolling-resistance coefficient by particle kind (index `Kind as usize`; 0 = none).
    pub rolling: [f64; 3],
    /// A pair whose bonds have both broken takes its contact about `max(U_ref, 0)` instead of
    /// `U_ref` ([`BondParams::broken_ref_m`]).
    pub touching_after_break: bool,
}

impl Default for BondScale {
    fn default() -> Self {
        BondScale {
            wc: 1.0,
            ni: 1.0,
            rolling: [0.0; 3],
            touching_after_break: false,
        }
    }
}

impl BondScale {
    pub fn strength_factor(&self, a: Kind, b: Kind) -> f64 {
        let mut f = 1.0;
        if a == Kind::WC || b == Kind::WC {
            f *= self.wc;
        }
        if a == Kind::Ni || b == Kind::Ni {
            f *= self.ni;
        }
        f
    }
}

/// Shape of a rigid wall.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum WallShape {
    /// Infinite line through (px, py) with unit normal (nx, ny) pointing into the particles.
    Line { px: f64, py: f64, nx: f64, ny: f64 },
    /// Rigid circular roller (does not rotate), particles outside it.
    Circle { cx: f64, cy: f64, radius: f64 },
}

/// A rigid wall with controlled velocity. Wall-particle contacts are linear with the ball's own
/// stiffness (a rigid wall in series with the ball: kn = kn_ball, ks = kn / kappa) and Coulomb
/// friction `friction`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Wall {
    pub name: String,
    pub shape: WallShape,
    pub vx: f64,
    pub vy: f64,
    pub friction: f64,
}

impl Wall {
    /// Overlap (m) and unit normal (from wall into particle) for a particle at (x, y) radius r.
    #[inline]
    pub fn overlap(&self, x: f64, y: f64, r: f64) -> (f64, f64, f64) {
        match self.shape {
            WallShape::Line { px, py, nx, ny } => (r - ((x - px) * nx + (y - py) * ny), nx, ny),
            WallShape::Circle { cx, cy, radius } => {
                let (dx, dy) = (x - cx, y - cy);
                let d = (dx * dx + dy * dy).sqrt();
                (r + radius - d, dx / d, dy / d)
            }
        }
    }
    pub fn translate(&mut self, dx: f64, dy: f64) {
        match &mut self.shape {
            WallShape::Line { px, py, .. } => {
                *px += dx;
                *py += dy;
            }
            WallShape::Circle { cx, cy, .. } => {
                *cx += dx;
                *cy += dy;
            }
        }
    }
    pub fn position(&self) -> [f64; 2] {
        match self.shape {
            WallShape::Line { px, py, .. } => [px, py],
            WallShape::Circle { cx, cy, .. } => [cx, cy],
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Local damping coefficient alpha.
    pub damping: f64,
    /// Time step, s.
    pub dt_s: f64,
    /// Contact-detection skin, m (pairs closer than R_i + R_j + skin are tracked).
    pub skin_m: f64,
    /// Contact shear-stiffness ratio kappa (for wall contacts and unbonded contacts).
    pub kappa: f64,
    /// Gravity is off in all lab tests (PFC default); kept for completeness, m/s^2.
    pub gravity_y: f64,
    /// Rolling-resistance coefficient by particle kind for unbonded contacts (index
    /// `Kind as usize`; all 0 = none; the `additive-rolling` extension).
    pub rolling_mu: [f64; 3],
}

/// Energy `f^2 / (2 k)` of a linear spring carrying `f` (a force or a moment); a spring of no
/// stiffness (a table without parallel bonds) carries nothing and stores nothing.
fn spring_energy(f: f64, k: f64) -> f64 {
    if k > 0.0 {
        f * f / (2.0 * k)
    } else {
        0.0
    }
}

/// Mechanical energy of a system ([`System::energy`]), J per unit thickness.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Energy {
    pub kinetic_j: f64,
    pub bond_strain_j: f64,
}

impl Energy {
    pub fn total_j(&self) -> f64 {
        self.kinetic_j + self.bond_strain_j
    }
}

/// The whole simulated system.
#[derive(Debug, Clone)]
pub struct System {
    pub particles: Particles,
    pub bonds: Vec<Bond>,
    pub bond_params: Vec<BondParams>,
    pub walls: Vec<Wall>,
    pub settings: Settings,
    pub step: u64,
    pub time_s: f64,
}

impl System {
    /// Number of intact contact bonds and parallel bonds.
    pub fn intact_counts(&self) -> (usize, usize) {
        let cb = self.bonds.iter().filter(|b| b.cb_intact).count();
        let pb = self.bonds.iter().filter(|b| b.pb_intact).count();
        (cb, pb)
    }

    /// Kinetic energy (with the inertial masses) and strain energy of the intact bonds, J per
    /// unit thickness, both at the step of the last force evaluation: the leapfrog's velocities
    /// are half a step ahead of its forces, so the velocities are taken back by half a step of
    /// the last forces and the positions by one step. The forces stored are the undamped ones,
    /// so with local damping the take-back of the velocities is approximate (by up to the
    /// damping coefficient of that half-step change, a small part of the kinetic energy in a
    /// quasi-static test); undamped it is exact. The strain energy counts the contact
    /// bond's normal spring about its reference overlap and its shear spring, and the parallel
    /// bond's normal force, shear force and moment; unbonded contacts and wall contacts are not
    /// counted. Undamped and unloaded, the sum is conserved to the leapfrog's error
    /// (`physics_laws::undamped_bonded_lattice_conserves_energy`); loaded, it cannot exceed the
    /// energy at the start plus the work the walls did (the lab loop's blow-up check).
    pub fn energy(&self) -> Energy {
        let p = &self.particles;
        // before the first step there is nothing to take back (no force, positions of step 0)
        let dt = if self.step == 0 { 0.0 } else { self.settings.dt_s };
        let kinetic_j = (0..p.len())
            .map(|i| {
                let vx = p.vx[i] - 0.5 * p.fx[i] / p.mass[i] * dt;
                let vy = p.vy[i] - 0.5 * p.fy[i] / p.mass[i] * dt;
                let w = p.w[i] - 0.5 * p.moment[i] / p.inertia[i] * dt;
                0.5 * p.mass[i] * (vx * vx + vy * vy) + 0.5 * p.inertia[i] * w * w
            })
            .sum();
        let bond_strain_j = self
            .bonds
            .iter()
            .zip(&self.bond_params)
            .map(|(b, bp)| {
                let mut e = 0.0;
                if b.cb_intact {
                    let (i, j) = (b.i as usize, b.j as usize);
                    let dx = (p.x[j] - p.vx[j] * dt) - (p.x[i] - p.vx[i] * dt);
                    let dy = (p.y[j] - p.vy[j] * dt) - (p.y[i] - p.vy[i] * dt);
                    let u = p.radius[i] + p.radius[j] - dx.hypot(dy) - bp.overlap_ref_m;
                    e += 0.5 * bp.kn * u * u + spring_energy(b.cs_fs, bp.ks);
                }
                if b.pb_intact {
                    e += spring_energy(b.pb_fn, bp.pb.kn_area_n_m) + spring_energy(b.pb_fs, bp.pb.ks_area_n_m) + spring_energy(b.pb_m, bp.pb.kn_inertia_nm_rad);
                }
                e
            })
            .sum();
        Energy { kinetic_j, bond_strain_j }
    }

    /// Translational and rotational stiffness carried by each particle (for the time step).
    pub fn particle_stiffness(&self) -> (Vec<f64>, Vec<f64>) {
        let n = self.particles.len();
        let mut kt = vec![0.0; n];
        let mut kr = vec![0.0; n];
        let p = &self.particles;
        for (b, bp) in self.bonds.iter().zip(&self.bond_params) {
            let (i, j) = (b.i as usize, b.j as usize);
            let k = bp.kn.max(bp.ks) + bp.pb.kn_area_n_m.max(bp.pb.ks_area_n_m);
            kt[i] += k;
            kt[j] += k;
            // the rolling spring once the contact is frictional (the pair's k_r where it has one)
            let roll = if bp.rolling_mu > 0.0 { bp.kr } else { 0.0 };
            kr[i] += bp.ks * p.radius[i] * p.radius[i] + bp.pb.kn_inertia_nm_rad + roll;
            kr[j] += bp.ks * p.radius[j] * p.radius[j] + bp.pb.kn_inertia_nm_rad + roll;
        }
        // one wall or unbonded contact with the particle's own stiffness (and, with rolling
        // resistance on, its rolling spring k_s R_bar^2, R_bar = R / 2 for a like partner)
        let roll = if self.settings.rolling_mu.iter().any(|&m| m > 0.0) { 1.25 } else { 1.0 };
        for i in 0..n {
            kt[i] += p.kn_ball[i];
            kr[i] += roll * p.kn_ball[i] / self.settings.kappa * p.radius[i] * p.radius[i];
        }
        (kt, kr)
    }

    /// Per-particle critical steps `sqrt(m / k)` with the stiffnesses they came from.
    fn particle_critical_steps(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        use crate::physics::timestep;
        let (kt, kr) = self.particle_stiffness();
        let p = &self.particles;
        let dts = (0..p.len())
            .map(|i| timestep::particle_critical_step(p.mass[i], p.inertia[i], kt[i], kr[i]))
            .collect();
        (dts, kt, kr)
    }

    /// Critical time step of the system as it is (no density scaling): the smallest
    /// per-particle `sqrt(m / k)`, s.
    pub fn critical_time_step(&self) -> f64 {
        self.particle_critical_steps().0.into_iter().fold(f64::INFINITY, f64::min)
    }

    /// Sets the time step to `safety * min_i dt_i`; with density scaling, first raises the inertia
    /// of particles whose critical step is below `safety`-free target `dt_target` (the median
    /// particle's critical step), then uses `safety * dt_target`. No limit on the mass added (the
    /// scenes' default limits it: [`System::set_time_step_limited`]). Returns the step, s.
    pub fn set_time_step(&mut self, safety: f64, density_scaling: bool) -> f64 {
        self.set_time_step_limited(safety, density_scaling, f64::INFINITY)
    }

    /// [`System::set_time_step`] with density scaling that adds at most `max_added_mass` (a
    /// fraction) of the total mass and of the total rotational inertia: the target is lowered below
    /// the median particle's step where needed (`physics::timestep::limited_target`). Returns the
    /// step, s.
    pub fn set_time_step_limited(&mut self, safety: f64, density_scaling: bool, max_added_mass: f64) -> f64 {
        use crate::physics::timestep;
        let (mut dts, kt, kr) = self.particle_critical_steps();
        let p = &mut self.particles;
        if density_scaling && !dts.is_empty() {
            let mut sorted = dts.clone();
            sorted.sort_by(|a, b| a.total_cmp(b));
            let median = sorted[sorted.len() / 2];
            let target = if max_added_mass.is_finite() {
                timestep::limited_target(&p.mass, &p.inertia, &kt, &kr, sorted[0], median, max_added_mass)
            } else {
                median
            };
            for i in 0..p.len() {
                let (m, inertia) = timestep::density_scaled(p.mass[i], p.inertia[i], kt[i], kr[i], target);
                p.mass[i] = m;
                p.inertia[i] = inertia;
                dts[i] = timestep::particle_critical_step(m, inertia, kt[i], kr[i]);
            }
        }
        let dt_crit = dts.iter().cloned().fold(f64::INFINITY, f64::min);
        self.settings.dt_s = safety * dt_crit;
        self.settings.dt_s
    }

    /// Bounding box (xmin, ymin, xmax, ymax) of the particles including radii.
    pub fn bounds(&self) -> [f64; 4] {
        let p = &self.particles;
        let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
        for i in 0..p.len() {
            b[0] = b[0].min(p.x[i] - p.radius[i]);
            b[1] = b[1].min(p.y[i] - p.radius[i]);
            b[2] = b[2].max(p.x[i] + p.radius[i]);
            b[3] = b[3].max(p.y[i] + p.radius[i]);
        }
        b
    }
}

/// Break mode as a short word.
pub fn mode_name(m: BreakMode) -> &'static str {
    match m {
        BreakMode::Tensile => "tensile",
        BreakMode::Shear => "shear",
    }
}
