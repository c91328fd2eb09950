//! Checkpoints of a loading run on the CPU path: the whole state of a run between two samples,
//! written atomically every so many steps, from which an interrupted run goes on bit for bit.
//!
//! A checkpoint holds only what the run changed. Resuming builds the specimen again from the
//! scene (genesis is deterministic), prepares the same test, and then puts the saved state back:
//! the particles' motion, the bonds' forces and states, the walls, the solver's contact lists
//! with their shear histories and the positions at its last rebuild, and the loading loop's
//! curve, break events and peak snapshot. So the command that resumes must be the one that was
//! interrupted: the header records the test, the resolved scene and materials (as hashes), the
//! seed, the resolution and a fingerprint of the prepared specimen, and a resume that differs in
//! any of them is refused with the field named.
//!
//! File layout (little-endian): the magic `GPUDEMCK`, a format version (u32), the header as JSON
//! (u64 length + bytes), then the sections, each a u64 count followed by its values.

use super::job::JobError;
use super::{Loading, Sample};
use crate::physics::BreakMode;
use crate::solver::cpu::{Contact, CpuDynamics, CpuSolver, WallContact};
use crate::state::{BondPart, BreakEvent, System, WallShape};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"GPUDEMCK";
const FORMAT: u32 = 1;

/// What a checkpoint belongs to: a resume must match it field for field (but `step`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    /// The version of gpu-dem that wrote it.
    pub gpu_dem: String,
    /// [`build_id`] of the program that wrote it: a resume is bit for bit only on the same
    /// build.
    pub build: String,
    pub test: String,
    pub scene_file: String,
    /// FNV-1a 64 of the resolved scene (after --set) and of the material table, as JSON.
    pub scene_hash: String,
    pub materials_hash: String,
    pub seed: u64,
    pub resolution: String,
    /// FNV-1a 64 of the prepared specimen before loading: positions, radii, masses, bonds and
    /// all their parameters, walls, time step and solver settings (a change of genesis, or of a
    /// scene value that reaches the specimen, shows here; the program is checked by `build`).
    pub specimen_hash: String,
    /// The solver step the state is at.
    pub step: u64,
    /// The interval the run writes checkpoints at (a resume keeps it unless told otherwise).
    pub every_steps: u64,
}

impl CheckpointHeader {
    /// The first field in which `self` (this command) and `saved` differ, of those a resume must
    /// match (all but `scene_file`, `step` and `every_steps`; `specimen_hash` only when
    /// `with_specimen`). A program that cannot identify itself matches no checkpoint.
    pub fn mismatch(&self, saved: &CheckpointHeader, with_specimen: bool) -> Option<(&'static str, String, String)> {
        let mut pairs: Vec<(&'static str, String, String)> = vec![
            ("gpu_dem", self.gpu_dem.clone(), saved.gpu_dem.clone()),
            (
                "build (resume with the program that wrote the checkpoint)",
                self.build.clone(),
                saved.build.clone(),
            ),
            ("test", self.test.clone(), saved.test.clone()),
            ("scene_hash (the scene after --set)", self.scene_hash.clone(), saved.scene_hash.clone()),
            ("materials_hash", self.materials_hash.clone(), saved.materials_hash.clone()),
            ("seed", self.seed.to_string(), saved.seed.to_string()),
            ("resolution", self.resolution.clone(), saved.resolution.clone()),
        ];
        if with_specimen {
            pairs.push(("specimen_hash", self.specimen_hash.clone(), saved.specimen_hash.clone()));
        }
        if self.build == "unknown" || saved.build == "unknown" {
            return Some(("build (the program could not read its own executable)", self.build.clone(), saved.build.clone()));
        }
        pairs.into_iter().find(|(_, a, b)| a != b)
    }

    /// The error of a resume that does not belong to `saved` (read from `path`), if any.
    pub fn check_resume(&self, saved: &CheckpointHeader, with_specimen: bool, path: &Path) -> Result<(), JobError> {
        match self.mismatch(saved, with_specimen) {
            None => Ok(()),
            Some((field, now, was)) => Err(JobError::Checkpoint(format!(
                "{}: this checkpoint belongs to another run: {field} is {was} there and {now} for this command (resume with the interrupted run's program, scene, --set flags, materials, seed and resolution)",
                path.display()
            ))),
        }
    }
}

/// The running program's identity: [`fnv1a`] of its executable, as 16 hex digits ("unknown"
/// when it cannot be read). Read once.
pub fn build_id() -> String {
    static ID: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    ID.get_or_init(|| {
        std::env::current_exe()
            .and_then(std::fs::read)
            .map(|b| format!("{:016x}", fnv1a(&b)))
            .unwrap_or_else(|_| "unknown".into())
    })
    .clone()
}

/// 64-bit FNV-1a.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// [`fnv1a`] of a value's JSON, as 16 hex digits.
pub fn json_hash<T: Serialize>(v: &T) -> String {
    format!("{:016x}", fnv1a(serde_json::to_string(v).expect("scene values serialise").as_bytes()))
}

/// The fingerprint of a prepared system (see [`CheckpointHeader::specimen_hash`]).
pub fn system_hash(sys: &System) -> String {
    let mut w = Writer::default();
    let p = &sys.particles;
    for v in [&p.x, &p.y, &p.radius, &p.mass, &p.inertia, &p.kn_ball, &p.friction] {
        w.f64s(v);
    }
    w.bytes(&p.kind);
    w.u32s(&sys.bonds.iter().flat_map(|b| [b.i, b.j, b.pair as u32]).collect::<Vec<_>>());
    w.f64s(
        &sys.bond_params
            .iter()
            .flat_map(|bp| {
                [
                    bp.kn,
                    bp.ks,
                    bp.mu,
                    bp.overlap_ref_m,
                    bp.cb_normal_n,
                    bp.cb_shear_n,
                    bp.pb.radius_m,
                    bp.pb.area_m2,
                    bp.pb.inertia_m4,
                    bp.pb.kn_area_n_m,
                    bp.pb.ks_area_n_m,
                    bp.pb.kn_inertia_nm_rad,
                    bp.pb_normal_strength_pa,
                    bp.pb_shear_strength_pa,
                    bp.rolling_mu,
                    bp.kr,
                    bp.r_bar_m,
                ]
            })
            .collect::<Vec<_>>(),
    );
    w.f64s(&sys.walls.iter().flat_map(wall_values).collect::<Vec<_>>());
    let s = &sys.settings;
    w.f64s(&[s.damping, s.dt_s, s.skin_m, s.kappa, s.gravity_y]);
    w.f64s(&s.rolling_mu);
    format!("{:016x}", fnv1a(&w.0))
}

fn wall_values(w: &crate::state::Wall) -> [f64; 5] {
    let p = w.position();
    [p[0], p[1], w.vx, w.vy, w.friction]
}

/// Little-endian section writer.
#[derive(Default)]
struct Writer(Vec<u8>);

impl Writer {
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len() as u64);
        for x in v {
            self.0.extend_from_slice(&x.to_bits().to_le_bytes());
        }
    }
    fn u64s(&mut self, v: &[u64]) {
        self.u64(v.len() as u64);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn u32s(&mut self, v: &[u32]) {
        self.u64(v.len() as u64);
        for x in v {
            self.0.extend_from_slice(&x.to_le_bytes());
        }
    }
    fn bytes(&mut self, v: &[u8]) {
        self.u64(v.len() as u64);
        self.0.extend_from_slice(v);
    }
}

/// Little-endian section reader; every error says what was being read.
struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize, what: &str) -> Result<&[u8], String> {
        if self.b.len() - self.pos < n {
            return Err(format!("the file ends inside {what} (at byte {})", self.pos));
        }
        let s = &self.b[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().unwrap()))
    }
    fn count(&mut self, what: &str, size: usize) -> Result<usize, String> {
        let n = self.u64(what)? as usize;
        if n.checked_mul(size).is_none_or(|b| b > self.b.len() - self.pos) {
            return Err(format!(
                "the file ends inside {what} ({n} values announced, {} bytes left)",
                self.b.len() - self.pos
            ));
        }
        Ok(n)
    }
    fn f64s(&mut self, what: &str) -> Result<Vec<f64>, String> {
        let n = self.count(what, 8)?;
        Ok(self
            .take(8 * n, what)?
            .chunks_exact(8)
            .map(|c| f64::from_bits(u64::from_le_bytes(c.try_into().unwrap())))
            .collect())
    }
    fn u64s(&mut self, what: &str) -> Result<Vec<u64>, String> {
        let n = self.count(what, 8)?;
        Ok(self
            .take(8 * n, what)?
            .chunks_exact(8)
            .map(|c| u64::from_le_bytes(c.try_into().unwrap()))
            .collect())
    }
    fn u32s(&mut self, what: &str) -> Result<Vec<u32>, String> {
        let n = self.count(what, 4)?;
        Ok(self
            .take(4 * n, what)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
            .collect())
    }
    fn bytes(&mut self, what: &str) -> Result<Vec<u8>, String> {
        let n = self.count(what, 1)?;
        Ok(self.take(n, what)?.to_vec())
    }
}

/// What a run changed in a [`System`]: particle motion and forces, bond states, walls, clock.
#[derive(Debug, Clone, PartialEq)]
pub struct SystemState {
    /// x, y, vx, vy, w, theta, fx, fy, moment per particle.
    particles: [Vec<f64>; 9],
    /// cb_intact | pb_intact << 1 per bond.
    bond_flags: Vec<u8>,
    /// cs_fs, cs_mr, pb_fn, pb_fs, pb_m per bond.
    bond_forces: [Vec<f64>; 5],
    /// Position and velocity (x, y, vx, vy) per wall.
    walls: Vec<f64>,
    step: u64,
    time_s: f64,
}

impl SystemState {
    pub fn capture(sys: &System) -> SystemState {
        let p = &sys.particles;
        let b = &sys.bonds;
        SystemState {
            particles: [
                p.x.clone(),
                p.y.clone(),
                p.vx.clone(),
                p.vy.clone(),
                p.w.clone(),
                p.theta.clone(),
                p.fx.clone(),
                p.fy.clone(),
                p.moment.clone(),
            ],
            bond_flags: b.iter().map(|b| b.cb_intact as u8 | (b.pb_intact as u8) << 1).collect(),
            bond_forces: [
                b.iter().map(|b| b.cs_fs).collect(),
                b.iter().map(|b| b.cs_mr).collect(),
                b.iter().map(|b| b.pb_fn).collect(),
                b.iter().map(|b| b.pb_fs).collect(),
                b.iter().map(|b| b.pb_m).collect(),
            ],
            walls: sys
                .walls
                .iter()
                .flat_map(|w| {
                    let p = w.position();
                    [p[0], p[1], w.vx, w.vy]
                })
                .collect(),
            step: sys.step,
            time_s: sys.time_s,
        }
    }

    /// Puts the state into a system of the same specimen (same particle, bond and wall counts).
    pub fn apply(&self, sys: &mut System) -> Result<(), String> {
        let (n, nb, nw) = (sys.particles.len(), sys.bonds.len(), sys.walls.len());
        if self.particles.iter().any(|v| v.len() != n)
            || self.bond_flags.len() != nb
            || self.bond_forces.iter().any(|v| v.len() != nb)
            || self.walls.len() != 4 * nw
        {
            return Err(format!(
                "the saved state has {} particles, {} bonds and {} walls, this specimen {n}, {nb} and {nw}",
                self.particles[0].len(),
                self.bond_flags.len(),
                self.walls.len() / 4
            ));
        }
        let p = &mut sys.particles;
        for (dst, src) in [
            &mut p.x,
            &mut p.y,
            &mut p.vx,
            &mut p.vy,
            &mut p.w,
            &mut p.theta,
            &mut p.fx,
            &mut p.fy,
            &mut p.moment,
        ]
        .into_iter()
        .zip(&self.particles)
        {
            dst.copy_from_slice(src);
        }
        for (k, b) in sys.bonds.iter_mut().enumerate() {
            b.cb_intact = self.bond_flags[k] & 1 != 0;
            b.pb_intact = self.bond_flags[k] & 2 != 0;
            b.cs_fs = self.bond_forces[0][k];
            b.cs_mr = self.bond_forces[1][k];
            b.pb_fn = self.bond_forces[2][k];
            b.pb_fs = self.bond_forces[3][k];
            b.pb_m = self.bond_forces[4][k];
        }
        for (w, v) in sys.walls.iter_mut().zip(self.walls.chunks_exact(4)) {
            match &mut w.shape {
                WallShape::Line { px, py, .. } => (*px, *py) = (v[0], v[1]),
                WallShape::Circle { cx, cy, .. } => (*cx, *cy) = (v[0], v[1]),
            }
            (w.vx, w.vy) = (v[2], v[3]);
        }
        sys.step = self.step;
        sys.time_s = self.time_s;
        Ok(())
    }

    fn write(&self, w: &mut Writer) {
        for v in &self.particles {
            w.f64s(v);
        }
        w.bytes(&self.bond_flags);
        for v in &self.bond_forces {
            w.f64s(v);
        }
        w.f64s(&self.walls);
        w.u64s(&[self.step, self.time_s.to_bits()]);
    }

    fn read(r: &mut Reader) -> Result<SystemState, String> {
        let mut particles: [Vec<f64>; 9] = Default::default();
        for (v, name) in particles.iter_mut().zip(["x", "y", "vx", "vy", "w", "theta", "fx", "fy", "moment"]) {
            *v = r.f64s(&format!("particle {name}"))?;
        }
        let bond_flags = r.bytes("bond states")?;
        let mut bond_forces: [Vec<f64>; 5] = Default::default();
        for (v, name) in bond_forces.iter_mut().zip(["cs_fs", "cs_mr", "pb_fn", "pb_fs", "pb_m"]) {
            *v = r.f64s(&format!("bond {name}"))?;
        }
        let walls = r.f64s("walls")?;
        let clock = r.u64s("clock")?;
        if clock.len() != 2 {
            return Err("the clock section is not (step, time)".into());
        }
        Ok(SystemState {
            particles,
            bond_flags,
            bond_forces,
            walls,
            step: clock[0],
            time_s: f64::from_bits(clock[1]),
        })
    }
}

/// The loading loop's state (see [`Loading::state`]).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadingState {
    pub curve: Vec<Sample>,
    pub events: Vec<BreakEvent>,
    pub peak_index: usize,
    pub peak_system: SystemState,
    pub last_snapshot: usize,
    pub pending_snapshot: bool,
    pub last_fr: f64,
    /// Wall seconds of the loading so far (over every earlier part of the run).
    pub loading_seconds: f64,
}

/// A whole checkpoint.
pub struct Checkpoint {
    pub header: CheckpointHeader,
    pub system: SystemState,
    pub solver: CpuDynamics,
    pub loading: LoadingState,
}

fn part_code(p: BondPart) -> u8 {
    match p {
        BondPart::Contact => 0,
        BondPart::Parallel => 1,
    }
}

fn mode_code(m: BreakMode) -> u8 {
    match m {
        BreakMode::Tensile => 0,
        BreakMode::Shear => 1,
    }
}

impl Checkpoint {
    /// The file's bytes.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut w = Writer::default();
        w.0.extend_from_slice(MAGIC);
        w.0.extend_from_slice(&FORMAT.to_le_bytes());
        w.bytes(serde_json::to_string(&self.header).expect("header").as_bytes());
        self.system.write(&mut w);
        let d = &self.solver;
        w.u32s(&d.contacts.iter().flat_map(|c| [c.i, c.j]).collect::<Vec<_>>());
        w.f64s(&d.contacts.iter().flat_map(|c| [c.fs, c.mr]).collect::<Vec<_>>());
        w.u64(d.wall_contacts.len() as u64);
        for list in &d.wall_contacts {
            w.u32s(&list.iter().map(|c| c.p).collect::<Vec<_>>());
            w.f64s(&list.iter().map(|c| c.fs).collect::<Vec<_>>());
        }
        w.f64s(&d.ref_x);
        w.f64s(&d.ref_y);
        w.f64s(&d.wall_ref.iter().flatten().copied().collect::<Vec<_>>());
        w.f64s(&[d.max_disp2, d.rmax_m]);
        w.u64s(&[d.rebuilds]);
        let l = &self.loading;
        w.u64s(&l.curve.iter().flat_map(|s| [s.step, s.broken as u64]).collect::<Vec<_>>());
        w.f64s(
            &l.curve
                .iter()
                .flat_map(|s| [s.time_s, s.travel_m, s.displacement_m, s.force_n])
                .collect::<Vec<_>>(),
        );
        w.u64s(&l.events.iter().map(|e| e.step).collect::<Vec<_>>());
        w.u32s(&l.events.iter().flat_map(|e| [e.bond, e.i, e.j]).collect::<Vec<_>>());
        w.bytes(
            &l.events
                .iter()
                .flat_map(|e| {
                    [
                        crate::material::PAIR_NAMES.iter().position(|p| *p == e.pair).unwrap_or(0) as u8,
                        part_code(e.part),
                        mode_code(e.mode),
                    ]
                })
                .collect::<Vec<_>>(),
        );
        w.f64s(&l.events.iter().flat_map(|e| [e.time_s, e.x_m, e.y_m]).collect::<Vec<_>>());
        w.u64s(&[l.peak_index as u64, l.last_snapshot as u64, l.pending_snapshot as u64]);
        w.f64s(&[l.last_fr, l.loading_seconds]);
        l.peak_system.write(&mut w);
        let sum = fnv1a(&w.0);
        w.u64(sum);
        w.0
    }

    /// Reads a checkpoint's bytes; errors say what is wrong with the file.
    pub fn from_bytes(b: &[u8]) -> Result<Checkpoint, String> {
        if b.len() < 20 || &b[..8] != MAGIC {
            return Err("not a gpu-dem checkpoint (no GPUDEMCK magic)".into());
        }
        let format = u32::from_le_bytes(b[8..12].try_into().unwrap());
        if format != FORMAT {
            return Err(format!("checkpoint format {format}, this gpu-dem reads format {FORMAT}"));
        }
        // the last 8 bytes are the FNV-1a 64 of everything before them
        let body = &b[..b.len() - 8];
        let sum = u64::from_le_bytes(b[b.len() - 8..].try_into().unwrap());
        if fnv1a(body) != sum {
            return Err("the file is damaged or cut short (its checksum does not match its contents)".into());
        }
        let b = body;
        let mut r = Reader { b, pos: 12 };
        let header: CheckpointHeader = serde_json::from_slice(&r.bytes("the header")?).map_err(|e| format!("the header: {e}"))?;
        let system = SystemState::read(&mut r)?;
        let ends = r.u32s("contact pairs")?;
        let hist = r.f64s("contact histories")?;
        if ends.len() != hist.len() || ends.len() % 2 != 0 {
            return Err("contact pairs and histories differ in length".into());
        }
        let contacts = ends
            .chunks_exact(2)
            .zip(hist.chunks_exact(2))
            .map(|(e, h)| Contact {
                i: e[0],
                j: e[1],
                fs: h[0],
                mr: h[1],
            })
            .collect();
        let nw = r.u64("wall lists")? as usize;
        if nw > 64 {
            return Err(format!("{nw} wall lists"));
        }
        let mut wall_contacts = Vec::with_capacity(nw);
        for k in 0..nw {
            let ps = r.u32s(&format!("wall {k} contacts"))?;
            let fs = r.f64s(&format!("wall {k} histories"))?;
            if ps.len() != fs.len() {
                return Err(format!("wall {k}: contacts and histories differ in length"));
            }
            if !ps.windows(2).all(|w| w[0] < w[1]) {
                return Err(format!("wall {k}: its contacts are not in particle order"));
            }
            wall_contacts.push(ps.into_iter().zip(fs).map(|(p, fs)| WallContact { p, fs }).collect());
        }
        let ref_x = r.f64s("rebuild x")?;
        let ref_y = r.f64s("rebuild y")?;
        let wall_ref = r.f64s("rebuild walls")?;
        if wall_ref.len() % 2 != 0 {
            return Err("the walls' rebuild positions are not pairs".into());
        }
        let wall_ref = wall_ref.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        let dr = r.f64s("rebuild distances")?;
        let rebuilds = r.u64s("rebuild count")?;
        if dr.len() != 2 || rebuilds.len() != 1 {
            return Err("the rebuild section is malformed".into());
        }
        let solver = CpuDynamics {
            contacts,
            wall_contacts,
            ref_x,
            ref_y,
            wall_ref,
            max_disp2: dr[0],
            rmax_m: dr[1],
            rebuilds: rebuilds[0],
        };
        let ints = r.u64s("curve steps")?;
        let reals = r.f64s("curve values")?;
        if ints.len() % 2 != 0 || reals.len() != 2 * ints.len() {
            return Err("the curve's sections differ in length".into());
        }
        let curve = ints
            .chunks_exact(2)
            .zip(reals.chunks_exact(4))
            .map(|(i, f)| Sample {
                step: i[0],
                broken: i[1] as usize,
                time_s: f[0],
                travel_m: f[1],
                displacement_m: f[2],
                force_n: f[3],
            })
            .collect::<Vec<_>>();
        let steps = r.u64s("event steps")?;
        let ids = r.u32s("event bonds")?;
        let codes = r.bytes("event kinds")?;
        let vals = r.f64s("event values")?;
        let n = steps.len();
        if ids.len() != 3 * n || codes.len() != 3 * n || vals.len() != 3 * n {
            return Err("the break events' sections differ in length".into());
        }
        let mut events = Vec::with_capacity(n);
        for k in 0..n {
            let c = &codes[3 * k..3 * k + 3];
            let pair = *crate::material::PAIR_NAMES.get(c[0] as usize).ok_or("a break event's pair type is unknown")?;
            events.push(BreakEvent {
                step: steps[k],
                time_s: vals[3 * k],
                bond: ids[3 * k],
                i: ids[3 * k + 1],
                j: ids[3 * k + 2],
                pair,
                part: if c[1] == 0 { BondPart::Contact } else { BondPart::Parallel },
                mode: if c[2] == 0 { BreakMode::Tensile } else { BreakMode::Shear },
                x_m: vals[3 * k + 1],
                y_m: vals[3 * k + 2],
            });
        }
        let idx = r.u64s("loop counters")?;
        let fr = r.f64s("loop values")?;
        if idx.len() != 3 || fr.len() != 2 {
            return Err("the loop section is malformed".into());
        }
        let peak_system = SystemState::read(&mut r)?;
        if r.pos != b.len() {
            return Err(format!("{} bytes after the last section", b.len() - r.pos));
        }
        if curve.is_empty() || idx[0] as usize >= curve.len() {
            return Err("the peak is not a sample of the curve".into());
        }
        let last = curve[curve.len() - 1];
        if header.step != system.step || last.step != system.step || last.broken != events.len() {
            return Err(format!(
                "its parts disagree: header at step {}, state at step {}, last sample at step {} with {} broken bonds against {} break events",
                header.step,
                system.step,
                last.step,
                last.broken,
                events.len()
            ));
        }
        Ok(Checkpoint {
            header,
            system,
            solver,
            loading: LoadingState {
                curve,
                events,
                peak_index: idx[0] as usize,
                peak_system,
                last_snapshot: idx[1] as usize,
                pending_snapshot: idx[2] != 0,
                last_fr: fr[0],
                loading_seconds: fr[1],
            },
        })
    }

    /// Reads `path`; errors name the file.
    pub fn read(path: &Path) -> Result<Checkpoint, String> {
        let b = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
        Checkpoint::from_bytes(&b).map_err(|e| format!("{}: {e}", path.display()))
    }
}

/// When to write checkpoints, and where.
pub struct CheckpointPlan {
    pub path: PathBuf,
    /// Write one at the first sample at least this many steps after the last (0: never).
    pub every_steps: u64,
    /// Go on from this checkpoint (read from `path`; its header must match `header`).
    pub resume_from: Option<Checkpoint>,
    /// This run's header (its `step` is set at each write).
    pub header: CheckpointHeader,
    /// Return after writing this many checkpoints, as an interrupted run would (for tests).
    pub stop_after: Option<usize>,
}

/// Where a resumed run was taken up.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Resumed {
    pub at_step: u64,
    /// Wall seconds of the loading before the resume (this process's come on top).
    pub earlier_loading_seconds: f64,
}

/// How a checkpointed loading ended.
pub enum Outcome {
    /// The run, and where it was taken up when it was resumed.
    Finished(Box<super::LoadingRun>, Option<Resumed>),
    /// Stopped after [`CheckpointPlan::stop_after`] checkpoints, at this step.
    Interrupted(u64),
}

/// Runs a loading on the CPU solver with checkpoints: from the start, or (with
/// [`CheckpointPlan::resume_from`]) from the saved state, which must belong to this run. The
/// checkpoint file stays when the run finishes: the caller removes it once the run's results are
/// safely written.
pub fn run_loading_checkpointed(
    solver: &mut CpuSolver,
    lp: super::LoadingParams,
    probe: Box<dyn super::Probe>,
    plan: CheckpointPlan,
) -> Result<Outcome, JobError> {
    use super::SolverRig;
    let mut l = Loading::begin(&mut SolverRig(solver), lp, probe)?;
    let mut resumed = None;
    if let Some(ck) = plan.resume_from {
        plan.header.check_resume(&ck.header, true, &plan.path)?;
        let fail = |e: String| JobError::Checkpoint(format!("{}: {e}", plan.path.display()));
        ck.system.apply(&mut solver.sys).map_err(fail)?;
        solver.restore_dynamics(ck.solver).map_err(fail)?;
        resumed = Some(Resumed {
            at_step: ck.header.step,
            earlier_loading_seconds: ck.loading.loading_seconds,
        });
        l.restore(ck.loading).map_err(fail)?;
        l.note(&format!("resumed from {} at step {}", plan.path.display(), ck.header.step));
    }
    let mut last = solver.sys.step;
    let mut written = 0usize;
    loop {
        use crate::solver::Solver;
        solver.advance(l.sample_every())?;
        if l.sample(&mut SolverRig(solver))?.is_some() {
            break;
        }
        if plan.every_steps > 0 && solver.sys.step - last >= plan.every_steps {
            let mut header = plan.header.clone();
            header.step = solver.sys.step;
            let ck = Checkpoint {
                header,
                system: SystemState::capture(&solver.sys),
                solver: solver.dynamics(),
                loading: l.state(),
            };
            crate::report::write_atomic(&plan.path, &ck.to_bytes()).map_err(|e| JobError::Checkpoint(format!("{}: {e}", plan.path.display())))?;
            last = solver.sys.step;
            written += 1;
            l.note(&format!("checkpoint at step {last}"));
            if plan.stop_after.is_some_and(|k| written >= k) {
                l.abandon();
                return Ok(Outcome::Interrupted(last));
            }
        }
    }
    let run = l.finish(&mut SolverRig(solver))?;
    Ok(Outcome::Finished(Box::new(run), resumed))
}
