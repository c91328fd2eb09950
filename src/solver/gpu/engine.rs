//! The device state of one or more independent systems ("members") advanced together: buffers,
//! upload, step encoding (many steps per command buffer), readback of the few numbers the host
//! needs (wall forces and positions, control words, break events) once per `advance`.
//!
//! Members are concatenated: particles, bonds and walls of member m occupy contiguous ranges and
//! carry their member id (particles directly, bonds through their particles, walls by field);
//! each member has its own frame, grid cells, time step and settings.

use super::layout::*;
use super::scan::ScanPass;
use super::{bonds, contacts, decide, grid, groups, integrate, scan, walls, watch, GpuContext, Kernel};
use crate::physics::BreakMode;
use crate::solver::grid::CellGrid;
use crate::solver::SolverError;
use crate::state::{BondPart, BreakEvent, System, WallShape};
use std::sync::Arc;

/// (cell of each particle, cell starts, particles sorted by cell), read back for parity tests.
pub type CellLists = (Vec<u32>, Vec<u32>, Vec<u32>);

/// Options of the GPU path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpuOptions {
    /// Extra grid cells on each side of the upload bounding box (particles leaving the grid are
    /// clamped into its edge cells, which stays correct, only slower).
    pub grid_margin_cells: usize,
    /// Steps encoded per command buffer.
    pub steps_per_submit: usize,
    /// Contact slots per particle (outgoing, incoming); None: from the upload packing.
    pub cap_out: Option<u32>,
    pub cap_in: Option<u32>,
    /// A lab ensemble freezes a member once its test has ended (`lab::run_loading_ensemble`);
    /// false leaves it integrated on with its walls halted, as before 2026-12-25 (for the bench's
    /// comparison). Members that fail are frozen either way.
    pub rest_stopped: bool,
}

impl Default for GpuOptions {
    fn default() -> Self {
        GpuOptions {
            grid_margin_cells: 2,
            steps_per_submit: 256,
            cap_out: None,
            cap_in: None,
            rest_stopped: true,
        }
    }
}

/// Host record of one member.
#[derive(Debug, Clone)]
pub struct MemberHost {
    pub p0: usize,
    pub n: usize,
    pub b0: usize,
    pub nb: usize,
    pub w0: usize,
    pub nw: usize,
    /// frame = world - off
    pub off: [f64; 2],
    /// Power-of-two frame scale S (coordinates lie in [1.25 S, 1.75 S]).
    pub scale: f64,
    /// Line walls: their point is moved along the line to near the specimen; world position
    /// reported = device position + off - shift.
    pub wall_shift: Vec<[f64; 2]>,
    pub grid: (f64, f64, usize, usize, f64),
    /// Host copy (downloaded on demand).
    pub sys: System,
    pub step0: u64,
    pub wall_force: Vec<[f64; 2]>,
    pub wall_pos: Vec<[f64; 2]>,
    pub events: Vec<BreakEvent>,
    pub fresh: bool,
    /// Watched particles (member-local indices): their positions are gathered on the device
    /// and read back with the walls after every advance (`watch.wgsl`).
    pub watch: Vec<usize>,
    /// Positions of the watched particles after the last advance, m (world frame).
    pub watch_pos: Vec<[f64; 2]>,
    /// Why this member stopped (a blow-up or a contact-slot overflow of its own), until taken
    /// ([`Engine::take_failure`]). A member that fails is frozen: the others go on.
    pub failure: Option<SolverError>,
}

/// World position of a particle's double-single frame position, m.
fn world_position(s: &PState, off: [f64; 2]) -> [f64; 2] {
    [s.hx as f64 + s.lx as f64 + off[0], s.hy as f64 + s.ly as f64 + off[1]]
}

fn split(v: f64) -> (f32, f32) {
    let h = v as f32;
    (h, (v - h as f64) as f32)
}

fn lim_err(limit_name: &str, what: &str, need: u64, limit: u64) -> SolverError {
    SolverError::Gpu(format!(
        "scene too big for this adapter: {what} needs {need}, above the adapter's {limit_name} = {limit}"
    ))
}

/// What an engine of a given size asks of the adapter: the sizes its buffers and dispatches grow
/// with. One formula per buffer, read by both [`check_limits`] and the allocation in
/// [`Engine::new`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Needs {
    /// Particles, bonds and grid cells of all members together.
    pub particles: usize,
    pub bonds: usize,
    pub cells: usize,
    /// Length of the scan buffer over the cell counts (`scan::plan(cells + 1).1`).
    pub scan_len: usize,
    /// Contact slots per particle (outgoing, incoming).
    pub cap_out: u32,
    pub cap_in: u32,
    /// Wall-contact slots per particle (the most walls of any member).
    pub wall_slots: usize,
}

impl Needs {
    fn n(&self) -> u64 {
        self.particles as u64
    }
    fn nb(&self) -> u64 {
        self.bonds as u64
    }
    /// Persistent contact slots: two generations (current and previous) of `cap_out` per particle.
    pub fn slot_bytes(&self) -> u64 {
        2 * self.n() * self.cap_out as u64 * std::mem::size_of::<Slot>() as u64
    }
    pub fn slot_out_bytes(&self) -> u64 {
        self.n() * self.cap_out as u64 * std::mem::size_of::<Res>() as u64
    }
    pub fn in_ref_bytes(&self) -> u64 {
        self.n() * self.cap_in as u64 * 4
    }
    pub fn wall_state_bytes(&self) -> u64 {
        (self.wall_slots.max(1) as u64) * self.n() * 16
    }
    pub fn cell_list_bytes(&self) -> u64 {
        self.scan_len as u64 * 4
    }
    pub fn bond_out_bytes(&self) -> u64 {
        self.nb() * std::mem::size_of::<Res>() as u64
    }
    /// Break events: at most two per bond (contact bond, parallel bond) and a margin.
    pub fn event_bytes(&self) -> u64 {
        (2 * self.nb() + 16) * std::mem::size_of::<Event>() as u64
    }
    /// Every storage buffer that grows with the scene, by name and size in bytes.
    pub fn buffers(&self) -> [(&'static str, u64); 10] {
        let (n, nb) = (self.n(), self.nb());
        [
            ("particle state", n * std::mem::size_of::<PState>() as u64),
            ("particle properties", n * std::mem::size_of::<PProp>() as u64),
            ("contact slots", self.slot_bytes()),
            ("contact results", self.slot_out_bytes()),
            ("incoming contact references", self.in_ref_bytes()),
            ("bond parameters", nb * std::mem::size_of::<BondP>() as u64),
            ("bond state", nb * std::mem::size_of::<BondS>() as u64),
            ("break events", self.event_bytes()),
            ("wall contact state", self.wall_state_bytes()),
            ("cell list", self.cell_list_bytes()),
        ]
    }
    /// Workgroups of 64 of each one-dimensional dispatch.
    pub fn dispatches(&self) -> [(&'static str, u64); 3] {
        [
            ("particle dispatch (workgroups of 64)", groups(self.particles, 64) as u64),
            ("bond dispatch (workgroups of 64)", groups(self.bonds, 64) as u64),
            ("cell dispatch (workgroups of 64)", groups(self.cells + 1, 64) as u64),
        ]
    }
}

/// Storage buffers bound at once by the widest kernels (contacts and integrate).
pub const STORAGE_BUFFERS_PER_STAGE: u32 = 14;

/// Checks a scene's needs against an adapter's limits: the first exceeded limit is an error that
/// names it, what needs it, how much, and the adapter's value.
pub fn check_limits(lim: &wgpu::Limits, needs: &Needs) -> Result<(), SolverError> {
    let wg_max = lim.max_compute_workgroups_per_dimension as u64;
    for (what, g) in needs.dispatches() {
        if g > wg_max {
            return Err(lim_err("max_compute_workgroups_per_dimension", &format!("the {what}"), g, wg_max));
        }
    }
    if lim.max_storage_buffers_per_shader_stage < STORAGE_BUFFERS_PER_STAGE {
        return Err(lim_err(
            "max_storage_buffers_per_shader_stage",
            "the integrate and contacts kernels (buffers)",
            STORAGE_BUFFERS_PER_STAGE as u64,
            lim.max_storage_buffers_per_shader_stage as u64,
        ));
    }
    for (what, s) in needs.buffers() {
        if s > lim.max_storage_buffer_binding_size {
            let have = lim.max_storage_buffer_binding_size;
            return Err(lim_err("max_storage_buffer_binding_size", &format!("the {what} buffer (bytes)"), s, have));
        }
        if s > lim.max_buffer_size {
            return Err(lim_err("max_buffer_size", &format!("the {what} buffer (bytes)"), s, lim.max_buffer_size));
        }
    }
    Ok(())
}

pub struct Engine {
    pub ctx: Arc<GpuContext>,
    pub members: Vec<MemberHost>,
    pub n: usize,
    pub nb: usize,
    pub nw: usize,
    pub cap_out: u32,
    pub cap_in: u32,
    pub n_cells: usize,
    pub opts: GpuOptions,
    steps: u64,
    k_decide: Kernel,
    k_grid: Kernel,
    k_scan: Kernel,
    k_contacts: Kernel,
    k_bonds: Kernel,
    k_integrate: Kernel,
    k_walls: Kernel,
    k_watch: Kernel,
    /// Gather list (global indices), output rows and bind group of the watched particles.
    watch: Option<(wgpu::Buffer, wgpu::Buffer, wgpu::BindGroup, usize)>,
    watch_dirty: bool,
    scan: ScanPass,
    bg_decide: wgpu::BindGroup,
    bg_grid: wgpu::BindGroup,
    bg_contacts: wgpu::BindGroup,
    bg_bonds: wgpu::BindGroup,
    bg_integrate: wgpu::BindGroup,
    bg_walls: wgpu::BindGroup,
    pub b_ps: wgpu::Buffer,
    pub b_walls: wgpu::Buffer,
    pub b_wall_vel: wgpu::Buffer,
    pub b_ctl: wgpu::Buffer,
    pub b_args: wgpu::Buffer,
    pub b_cells: wgpu::Buffer,
    pub b_cell_of: wgpu::Buffer,
    pub b_sorted: wgpu::Buffer,
    pub b_bs: wgpu::Buffer,
    pub b_bond_out: wgpu::Buffer,
    pub b_events: wgpu::Buffer,
    pub b_slots: wgpu::Buffer,
    pub b_pcount: wgpu::Buffer,
    pub b_in_ref: wgpu::Buffer,
    pub b_slot_out: wgpu::Buffer,
    pub b_wstate: wgpu::Buffer,
    wall_vel: Vec<[f32; 2]>,
    /// Full-state downloads so far ([`Engine::download`]).
    pub downloads: usize,
    /// The members' device records (the host copy of `b_members`; [`Engine::freeze`] writes one).
    gm: Vec<Member>,
    b_members: wgpu::Buffer,
    _keep: Vec<wgpu::Buffer>,
}

/// Compressed per-particle lists of (bond << 1 | role) and the partner index, as cpu.rs `Csr`.
fn bond_csr(n: usize, pairs: &[(u32, u32)]) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
    let mut counts = vec![0u32; n + 1];
    for &(i, j) in pairs {
        counts[i as usize] += 1;
        counts[j as usize] += 1;
    }
    crate::solver::grid::exclusive_scan(&mut counts);
    let offsets = counts.clone();
    let mut fill = counts;
    let mut ent = vec![0u32; offsets[n] as usize];
    let mut partner = vec![0u32; offsets[n] as usize];
    for (k, &(i, j)) in pairs.iter().enumerate() {
        ent[fill[i as usize] as usize] = (k as u32) << 1;
        partner[fill[i as usize] as usize] = j;
        fill[i as usize] += 1;
        ent[fill[j as usize] as usize] = ((k as u32) << 1) | 1;
        partner[fill[j as usize] as usize] = i;
        fill[j as usize] += 1;
    }
    (offsets, ent, partner)
}

/// Largest numbers of unbonded candidates (j > i and j < i) per particle within
/// R_i + R_j + 2 skin (twice the rebuild skin, for margin).
fn candidate_counts(sys: &System) -> (usize, usize) {
    let p = &sys.particles;
    let n = p.len();
    if n == 0 {
        return (0, 0);
    }
    let skin = 2.0 * sys.settings.skin_m;
    let rmax = p.radius.iter().cloned().fold(0.0, f64::max);
    let g = CellGrid::build(&p.x, &p.y, (2.0 * rmax + skin).max(1e-12));
    let mut partners: Vec<Vec<u32>> = vec![Vec::new(); n];
    for b in &sys.bonds {
        partners[b.i as usize].push(b.j);
        partners[b.j as usize].push(b.i);
    }
    let (mut out, mut inc) = (vec![0usize; n], vec![0usize; n]);
    for i in 0..n {
        g.for_each_near(g.cell_of[i], |j| {
            let j = j as usize;
            if j <= i {
                return;
            }
            let (dx, dy) = (p.x[j] - p.x[i], p.y[j] - p.y[i]);
            let lim = p.radius[i] + p.radius[j] + skin;
            if dx * dx + dy * dy < lim * lim && !partners[i].contains(&(j as u32)) {
                out[i] += 1;
                inc[j] += 1;
            }
        });
    }
    (out.into_iter().max().unwrap_or(0), inc.into_iter().max().unwrap_or(0))
}

impl Engine {
    pub fn new(ctx: Arc<GpuContext>, systems: Vec<System>, opts: GpuOptions) -> Result<Engine, SolverError> {
        if systems.is_empty() {
            return Err(SolverError::Gpu("no system to upload".into()));
        }
        let mut members = Vec::new();
        let (mut ps, mut pp, mut bp, mut bs, mut gw, mut gm) = (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut pairs: Vec<(u32, u32)> = Vec::new();
        let mut wall_vel = Vec::new();
        let (mut p0, mut b0, mut w0, mut cell_off) = (0usize, 0usize, 0usize, 0usize);
        let (mut max_out, mut max_in) = (0usize, 0usize);
        let mut max_slots = 0usize;
        for (mi, sys) in systems.into_iter().enumerate() {
            let p = &sys.particles;
            let n = p.len();
            if sys.walls.len() > MAX_WALLS {
                return Err(SolverError::Gpu(format!(
                    "member {mi}: {} walls, the GPU path supports at most {MAX_WALLS} per system",
                    sys.walls.len()
                )));
            }
            if sys.bond_params.len() != sys.bonds.len() {
                return Err(SolverError::Gpu(format!("member {mi}: bonds and bond_params differ in length")));
            }
            max_slots = max_slots.max(sys.walls.len());
            let (co, ci) = candidate_counts(&sys);
            max_out = max_out.max(co);
            max_in = max_in.max(ci);
            let rmax = p.radius.iter().cloned().fold(0.0, f64::max);
            let cell = (2.0 * rmax + sys.settings.skin_m).max(1e-12);
            let (gx0, gy0, gnx, gny) = grid::member_grid(&p.x, &p.y, cell, opts.grid_margin_cells);
            // frame: centre of the particles, extent over particles, walls and grid
            let b = if n > 0 { sys.bounds() } else { [0.0, 0.0, 1e-3, 1e-3] };
            let (cx, cy) = (0.5 * (b[0] + b[2]), 0.5 * (b[1] + b[3]));
            let mut ext = (b[2] - b[0]).max(b[3] - b[1]).max(gnx as f64 * cell).max(gny as f64 * cell);
            let mut shift = Vec::new();
            let mut wpos = Vec::new();
            for w in &sys.walls {
                match w.shape {
                    WallShape::Line { px, py, nx, ny } => {
                        let (tx, ty) = (-ny, nx);
                        let s = (cx - px) * tx + (cy - py) * ty;
                        let (qx, qy) = (px + s * tx, py + s * ty);
                        shift.push([qx - px, qy - py]);
                        wpos.push([qx, qy]);
                    }
                    WallShape::Circle { cx: wx, cy: wy, .. } => {
                        shift.push([0.0, 0.0]);
                        wpos.push([wx, wy]);
                    }
                }
            }
            for q in &wpos {
                ext = ext.max(2.0 * (q[0] - cx).abs()).max(2.0 * (q[1] - cy).abs());
            }
            let scale = (2.0 * ext.max(1e-6)).log2().ceil().exp2();
            let off = [cx - 1.5 * scale, cy - 1.5 * scale];
            for i in 0..n {
                let (hx, lx) = split(p.x[i] - off[0]);
                let (hy, ly) = split(p.y[i] - off[1]);
                ps.push(PState {
                    hx,
                    hy,
                    lx,
                    ly,
                    vx: p.vx[i] as f32,
                    vy: p.vy[i] as f32,
                    w: p.w[i] as f32,
                    theta: p.theta[i] as f32,
                    fx: p.fx[i] as f32,
                    fy: p.fy[i] as f32,
                    m: p.moment[i] as f32,
                    rhx: hx,
                    rhy: hy,
                    rlx: lx,
                    rly: ly,
                    pad: 0.0,
                });
                pp.push(PProp {
                    radius: p.radius[i] as f32,
                    radius_lo: (p.radius[i] - p.radius[i] as f32 as f64) as f32,
                    mass: p.mass[i] as f32,
                    inertia: p.inertia[i] as f32,
                    kn_ball: p.kn_ball[i] as f32,
                    friction: p.friction[i] as f32,
                    member: mi as u32,
                    rolling: sys.settings.rolling_mu[p.kind[i] as usize] as f32,
                });
            }
            for (k, (bd, prm)) in sys.bonds.iter().zip(&sys.bond_params).enumerate() {
                let (i, j) = (bd.i as usize, bd.j as usize);
                if i >= n || j >= n {
                    return Err(SolverError::Gpu(format!("member {mi}: bond {k} names a particle out of range")));
                }
                if prm.broken_ref_m.to_bits() != prm.overlap_ref_m.to_bits() {
                    return Err(SolverError::Gpu(
                        "extensions.broken_pair_contact = Touching is a law of the CPU path only (the kernels keep the installation reference); run it with --backend cpu".into(),
                    ));
                }
                let (si, sj) = (&ps[p0 + i], &ps[p0 + j]);
                let (s0hx, s0hy) = (sj.hx - si.hx, sj.hy - si.hy);
                let (s0lx, s0ly) = (sj.lx - si.lx, sj.ly - si.ly);
                // U - U_ref at upload exactly as the CPU computes it (cpu.rs `bonded_pair_step`);
                // the device adds the change since upload, from double-single differences
                let (dx, dy) = (p.x[j] - p.x[i], p.y[j] - p.y[i]);
                let d_up = (dx * dx + dy * dy).sqrt();
                let u0 = (p.radius[i] + p.radius[j] - d_up) - prm.overlap_ref_m;
                bp.push(BondP {
                    i: (p0 + i) as u32,
                    j: (p0 + j) as u32,
                    kn: prm.kn as f32,
                    ks: prm.ks as f32,
                    mu: prm.mu as f32,
                    cb_normal_n: prm.cb_normal_n as f32,
                    cb_shear_n: prm.cb_shear_n as f32,
                    pb_radius_m: prm.pb.radius_m as f32,
                    pb_area_m2: prm.pb.area_m2 as f32,
                    pb_inertia_m4: prm.pb.inertia_m4 as f32,
                    pb_kn_area_n_m: prm.pb.kn_area_n_m as f32,
                    pb_ks_area_n_m: prm.pb.ks_area_n_m as f32,
                    pb_kn_inertia_nm_rad: prm.pb.kn_inertia_nm_rad as f32,
                    pb_normal_strength_pa: prm.pb_normal_strength_pa as f32,
                    pb_shear_strength_pa: prm.pb_shear_strength_pa as f32,
                    s0hx,
                    s0hy,
                    s0lx,
                    s0ly,
                    d_up: d_up as f32,
                    u0: u0 as f32,
                    rolling_mu: prm.rolling_mu as f32,
                    kr: prm.kr as f32,
                    r_bar_m: prm.r_bar_m as f32,
                });
                bs.push(BondS {
                    flags: bd.cb_intact as u32 | (bd.pb_intact as u32) << 1,
                    cs_fs: bd.cs_fs as f32,
                    pb_fn: bd.pb_fn as f32,
                    pb_fs: bd.pb_fs as f32,
                    pb_m: bd.pb_m as f32,
                    cs_mr: bd.cs_mr as f32,
                    ..Default::default()
                });
                pairs.push(((p0 + i) as u32, (p0 + j) as u32));
            }
            for (k, w) in sys.walls.iter().enumerate() {
                let (hx, lx) = split(wpos[k][0] - off[0]);
                let (hy, ly) = split(wpos[k][1] - off[1]);
                let (kind, nx, ny, radius) = match w.shape {
                    WallShape::Line { nx, ny, .. } => (0u32, nx, ny, 0.0),
                    WallShape::Circle { radius, .. } => (1u32, 0.0, 0.0, radius),
                };
                gw.push(Wall {
                    kind,
                    member: mi as u32,
                    slot: k as u32,
                    hx,
                    hy,
                    lx,
                    ly,
                    nx: nx as f32,
                    ny: ny as f32,
                    radius: radius as f32,
                    friction: w.friction as f32,
                    rhx: hx,
                    rhy: hy,
                    rlx: lx,
                    rly: ly,
                    ..Default::default()
                });
                wall_vel.push([w.vx as f32, w.vy as f32]);
            }
            let (gxh, gxl) = split(gx0 - off[0]);
            let (gyh, gyl) = split(gy0 - off[1]);
            gm.push(Member {
                dt: sys.settings.dt_s as f32,
                alpha: sys.settings.damping as f32,
                kappa: sys.settings.kappa as f32,
                gravity: sys.settings.gravity_y as f32,
                skin: sys.settings.skin_m as f32,
                cell: cell as f32,
                gx0h: gxh,
                gy0h: gyh,
                gx0l: gxl,
                gy0l: gyl,
                nx: gnx as u32,
                ny: gny as u32,
                cell_off: cell_off as u32,
                p0: p0 as u32,
                p1: (p0 + n) as u32,
                w0: w0 as u32,
                nw: sys.walls.len() as u32,
                ..Default::default()
            });
            let nw = sys.walls.len();
            members.push(MemberHost {
                p0,
                n,
                b0,
                nb: sys.bonds.len(),
                w0,
                nw,
                off,
                scale,
                wall_shift: shift,
                grid: (gx0, gy0, gnx, gny, cell),
                step0: sys.step,
                wall_force: vec![[0.0; 2]; nw],
                wall_pos: sys.walls.iter().map(|w| w.position()).collect(),
                events: Vec::new(),
                fresh: true,
                watch: Vec::new(),
                watch_pos: Vec::new(),
                failure: None,
                sys,
            });
            p0 += n;
            b0 += members.last().unwrap().nb;
            w0 += nw;
            cell_off += gnx * gny;
        }
        let (n, nb, nw, n_cells) = (p0, b0, w0, cell_off);
        let cap_out = opts.cap_out.unwrap_or((max_out + max_out / 2 + 4).min(64) as u32);
        let cap_in = opts.cap_in.unwrap_or((max_in + max_in / 2 + 4).min(64) as u32);
        let (levels, scan_len) = scan::plan(n_cells + 1);
        let needs = Needs {
            particles: n,
            bonds: nb,
            cells: n_cells,
            scan_len,
            cap_out,
            cap_in,
            wall_slots: max_slots,
        };
        check_limits(&ctx.limits, &needs)?;
        // kernels
        let k_decide = decide::kernel(&ctx)?;
        let k_grid = grid::kernel(&ctx)?;
        let k_scan = scan::kernel(&ctx)?;
        let k_contacts = contacts::kernel(&ctx)?;
        let k_bonds = bonds::kernel(&ctx)?;
        let k_integrate = integrate::kernel(&ctx)?;
        let k_walls = walls::kernel(&ctx)?;
        let k_watch = watch::kernel(&ctx)?;
        // buffers
        let (bond_off, bond_ent, bond_partner) = bond_csr(n, &pairs);
        let scan_dispatches = {
            // the scan's dispatch list depends only on the levels
            let mut v: Vec<u32> = levels.iter().map(|l| groups(l.len as usize, scan::BLOCK)).collect();
            for k in (0..levels.len().saturating_sub(1)).rev() {
                v.push(groups(levels[k].len as usize, 256));
            }
            v
        };
        let mut args_full = vec![groups(n, 64), 1, 1, groups(n_cells + 1, 64), 1, 1];
        for g in &scan_dispatches {
            args_full.extend([*g, 1, 1]);
        }
        let n_args = (args_full.len() / 3) as u32;
        let params = Params {
            n_particles: n as u32,
            n_bonds: nb as u32,
            n_members: members.len() as u32,
            n_walls: nw as u32,
            cap_out,
            cap_in,
            n_cells: n_cells as u32,
            n_args,
            one: 1.0,
            ..Default::default()
        };
        let mut ctl = vec![0u32; ctl_len(members.len())];
        ctl[CTL_FORCE_REBUILD] = 1;
        for m in 0..members.len() {
            ctl[ctl_blowup(members.len(), m)] = u32::MAX;
        }
        let b_params = ctx.storage("params", std::slice::from_ref(&params));
        let b_members = ctx.storage("members", &gm);
        let b_ps = ctx.storage("pstate", &ps);
        let b_pp = ctx.storage("pprop", &pp);
        let b_walls = ctx.storage("walls", &gw);
        let b_wall_vel = ctx.storage("wall_vel", &wall_vel);
        let b_wstate = ctx.storage_zeroed("wstate", needs.wall_state_bytes());
        let b_ctl = ctx.storage("ctl", &ctl);
        let b_args = ctx.storage_usage("args", &vec![0u32; args_full.len()], wgpu::BufferUsages::INDIRECT);
        let b_args_full = ctx.storage("args_full", &args_full);
        let b_cells = ctx.storage_zeroed("cells", needs.cell_list_bytes());
        let b_fill = ctx.storage_zeroed("fill", (n_cells as u64 + 1) * 4);
        let b_cell_of = ctx.storage_zeroed("cell_of", n as u64 * 4);
        let b_sorted = ctx.storage_zeroed("sorted", n as u64 * 4);
        let b_bond_off = ctx.storage("bond_off", &bond_off);
        let b_bond_ent = ctx.storage("bond_ent", &bond_ent);
        let b_bond_partner = ctx.storage("bond_partner", &bond_partner);
        let b_bp = ctx.storage("bond params", &bp);
        let b_bs = ctx.storage("bond state", &bs);
        let b_bond_out = ctx.storage_zeroed("bond_out", needs.bond_out_bytes());
        let b_events = ctx.storage_zeroed("events", needs.event_bytes());
        let b_slots = ctx.storage_zeroed("slots", needs.slot_bytes());
        let b_pcount = ctx.storage_zeroed("pcount", 3 * n as u64 * 4);
        let b_in_ref = ctx.storage_zeroed("in_ref", needs.in_ref_bytes());
        let b_slot_out = ctx.storage_zeroed("slot_out", needs.slot_out_bytes());
        let bg_decide = k_decide.bind(&ctx, &[&b_params, &b_members, &b_walls, &b_ctl, &b_args, &b_args_full]);
        let bg_grid = k_grid.bind(&ctx, &[&b_params, &b_members, &b_ps, &b_pp, &b_cells, &b_fill, &b_cell_of, &b_sorted]);
        let bg_contacts = k_contacts.bind(
            &ctx,
            &[
                &b_params,
                &b_members,
                &b_ps,
                &b_pp,
                &b_cells,
                &b_cell_of,
                &b_sorted,
                &b_bond_off,
                &b_bond_partner,
                &b_slots,
                &b_pcount,
                &b_in_ref,
                &b_slot_out,
                &b_ctl,
            ],
        );
        let bg_bonds = k_bonds.bind(&ctx, &[&b_params, &b_members, &b_ps, &b_pp, &b_bp, &b_bs, &b_bond_out, &b_events, &b_ctl]);
        let bg_integrate = k_integrate.bind(
            &ctx,
            &[
                &b_params,
                &b_members,
                &b_ps,
                &b_pp,
                &b_bond_off,
                &b_bond_ent,
                &b_bond_out,
                &b_pcount,
                &b_in_ref,
                &b_slot_out,
                &b_walls,
                &b_wall_vel,
                &b_wstate,
                &b_ctl,
            ],
        );
        let bg_walls = k_walls.bind(&ctx, &[&b_params, &b_members, &b_walls, &b_wall_vel, &b_wstate]);
        let scan = ScanPass::new(&ctx, &k_scan, &b_cells, levels);
        Ok(Engine {
            ctx,
            members,
            n,
            nb,
            nw,
            cap_out,
            cap_in,
            n_cells,
            opts,
            steps: 0,
            k_decide,
            k_grid,
            k_scan,
            k_contacts,
            k_bonds,
            k_integrate,
            k_walls,
            k_watch,
            watch: None,
            watch_dirty: false,
            scan,
            bg_decide,
            bg_grid,
            bg_contacts,
            bg_bonds,
            bg_integrate,
            bg_walls,
            b_ps,
            b_walls,
            b_wall_vel,
            b_ctl,
            b_args,
            b_cells,
            b_cell_of,
            b_sorted,
            b_bs,
            b_bond_out,
            b_events,
            b_slots,
            b_pcount,
            b_in_ref,
            b_slot_out,
            b_wstate,
            wall_vel,
            downloads: 0,
            gm,
            b_members,
            _keep: vec![b_params, b_pp, b_args_full, b_fill, b_bond_off, b_bond_ent, b_bond_partner, b_bp],
        })
    }

    /// Steps taken since upload.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    fn encode_step(&self, pass: &mut wgpu::ComputePass) {
        let ind = |pass: &mut wgpu::ComputePass, k: &Kernel, e: &str, bg: &wgpu::BindGroup, slot: u64| {
            pass.set_pipeline(k.pipeline(e));
            pass.set_bind_group(0, bg, &[]);
            pass.dispatch_workgroups_indirect(&self.b_args, 12 * slot);
        };
        pass.set_pipeline(self.k_decide.pipeline("decide"));
        pass.set_bind_group(0, &self.bg_decide, &[]);
        pass.dispatch_workgroups(1, 1, 1);
        // rebuild (zero workgroups unless decide asked for it)
        ind(pass, &self.k_grid, "clear_cells", &self.bg_grid, 1);
        ind(pass, &self.k_grid, "cell_count", &self.bg_grid, 0);
        self.scan.encode(&self.k_scan, pass, Some((&self.b_args, 24)));
        ind(pass, &self.k_grid, "scatter", &self.bg_grid, 0);
        ind(pass, &self.k_grid, "cell_sort", &self.bg_grid, 1);
        for e in ["save_contacts", "find_contacts", "link_incoming", "sort_incoming"] {
            ind(pass, &self.k_contacts, e, &self.bg_contacts, 0);
        }
        // every step
        if self.nb > 0 {
            pass.set_pipeline(self.k_bonds.pipeline("bond_forces"));
            pass.set_bind_group(0, &self.bg_bonds, &[]);
            pass.dispatch_workgroups(groups(self.nb, 64), 1, 1);
        }
        if self.n > 0 {
            pass.set_pipeline(self.k_contacts.pipeline("contact_forces"));
            pass.set_bind_group(0, &self.bg_contacts, &[]);
            pass.dispatch_workgroups(groups(self.n, 64), 1, 1);
            pass.set_pipeline(self.k_integrate.pipeline("integrate"));
            pass.set_bind_group(0, &self.bg_integrate, &[]);
            pass.dispatch_workgroups(groups(self.n, 64), 1, 1);
        }
        if self.nw > 0 {
            pass.set_pipeline(self.k_walls.pipeline("wall_reduce"));
            pass.set_bind_group(0, &self.bg_walls, &[]);
            pass.dispatch_workgroups(self.nw as u32, 1, 1);
        }
    }

    /// Encodes and submits `n` steps (many per command buffer), then reads back the control
    /// words, the walls and the break events.
    pub fn advance(&mut self, n: u64) -> Result<(), SolverError> {
        let chunk = self.opts.steps_per_submit.max(1) as u64;
        let mut left = n;
        while left > 0 {
            let c = left.min(chunk);
            let mut enc = self.ctx.device.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("steps"),
                    timestamp_writes: None,
                });
                for _ in 0..c {
                    self.encode_step(&mut pass);
                }
            }
            left -= c;
            if left == 0 {
                if self.watch_dirty {
                    self.rebuild_watch();
                }
                if let Some((_, _, bg, nwatch)) = &self.watch {
                    let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("watch"),
                        timestamp_writes: None,
                    });
                    pass.set_pipeline(self.k_watch.pipeline("gather_watch"));
                    pass.set_bind_group(0, bg, &[]);
                    pass.dispatch_workgroups(groups(*nwatch, 64), 1, 1);
                }
            }
            self.ctx.queue.submit([enc.finish()]);
        }
        let start = self.steps;
        self.steps += n;
        for m in &mut self.members {
            m.fresh = false;
        }
        self.read_back(start)
    }

    /// Watches particles `idx` (local indices) of member `m`: after every advance their
    /// positions are in `members[m].watch_pos`. Set while the host copy is current (before the
    /// first advance or after a download): the positions start from it.
    pub fn set_watch(&mut self, m: usize, idx: &[usize]) {
        let mh = &mut self.members[m];
        mh.watch = idx.to_vec();
        mh.watch_pos = mh.sys.particles.positions_of(idx);
        self.watch_dirty = true;
    }

    fn rebuild_watch(&mut self) {
        self.watch_dirty = false;
        let idx: Vec<u32> = self.members.iter().flat_map(|m| m.watch.iter().map(move |&i| (m.p0 + i) as u32)).collect();
        self.watch = if idx.is_empty() {
            None
        } else {
            // the index buffer is padded to at least 4 entries (index 0), the output has as many rows
            let b_idx = self.ctx.storage("watch_idx", &idx);
            let rows = (b_idx.size() / 4) as usize;
            let b_out = self.ctx.storage_zeroed("watch_out", rows as u64 * 64);
            let bg = self.k_watch.bind(&self.ctx, &[&self.b_ps, &b_idx, &b_out]);
            Some((b_idx, b_out, bg, rows))
        };
    }

    fn read_back(&mut self, start: u64) -> Result<(), SolverError> {
        let nm = self.members.len();
        let nctl = ctl_len(nm) as u64 * 4;
        let nwatch: usize = self.members.iter().map(|m| m.watch.len()).sum();
        let mut ranges = vec![(&self.b_ctl, 0, nctl), (&self.b_walls, 0, self.nw as u64 * 80)];
        if let Some((_, b_out, _, _)) = &self.watch {
            ranges.push((b_out, 0, nwatch as u64 * 64));
        }
        let r = self.ctx.read_many(&ranges)?;
        let ctl: Vec<u32> = bytemuck::pod_collect_to_vec(&r[0]);
        let gw: Vec<Wall> = bytemuck::pod_collect_to_vec(&r[1]);
        if r.len() > 2 {
            let rows: Vec<PState> = bytemuck::pod_collect_to_vec(&r[2]);
            let mut k = 0;
            for m in &mut self.members {
                for (q, _) in m.watch.iter().enumerate() {
                    m.watch_pos[q] = world_position(&rows[k + q], m.off);
                }
                k += m.watch.len();
            }
        }
        for m in &mut self.members {
            for k in 0..m.nw {
                let w = &gw[m.w0 + k];
                m.wall_force[k] = [w.fx as f64, w.fy as f64];
                m.wall_pos[k] = [
                    w.hx as f64 + w.lx as f64 + m.off[0] - m.wall_shift[k][0],
                    w.hy as f64 + w.ly as f64 + m.off[1] - m.wall_shift[k][1],
                ];
            }
        }
        let ne = ctl[CTL_EVENTS] as usize;
        if ne > 0 {
            let ev: Vec<Event> = self.ctx.read(&self.b_events, ne)?;
            self.ctx.queue.write_buffer(&self.b_ctl, (CTL_EVENTS * 4) as u64, bytemuck::bytes_of(&0u32));
            let mut ev = ev;
            ev.sort_by_key(|e| (e.step, e.bond, e.bit));
            for e in ev {
                let b = e.bond as usize;
                let mi = self.members.partition_point(|m| m.b0 + m.nb <= b);
                let m = &mut self.members[mi];
                let lb = b - m.b0;
                let bond = &m.sys.bonds[lb];
                let (part, mode) = match e.bit {
                    1 => (BondPart::Contact, BreakMode::Tensile),
                    2 => (BondPart::Contact, BreakMode::Shear),
                    4 => (BondPart::Parallel, BreakMode::Tensile),
                    _ => (BondPart::Parallel, BreakMode::Shear),
                };
                let k = e.step as u64;
                let time_s = m.sys.time_s + (k as f64 - (start as f64)) * m.sys.settings.dt_s;
                m.events.push(BreakEvent::of_bond(
                    lb,
                    bond,
                    part,
                    mode,
                    m.step0 + k,
                    time_s,
                    [e.x as f64 + m.off[0], e.y as f64 + m.off[1]],
                ));
            }
        }
        // host-side step and time (same accumulation as the CPU)
        let n = self.steps - start;
        // a member frozen before this advance did not step (one failing in it did, to its end)
        for (m, _) in self.members.iter_mut().zip(&self.gm).filter(|(_, g)| g.frozen == 0) {
            for _ in 0..n {
                m.sys.time_s += m.sys.settings.dt_s;
            }
            m.sys.step += n;
        }
        // each member's own failure: it is frozen, and the others go on
        for m in 0..nm {
            if self.is_frozen(m) {
                continue;
            }
            let mh = &self.members[m];
            let over = ctl[ctl_overflow(nm, m)];
            let blow = ctl[ctl_blowup(nm, m)];
            let failure = if over != 0 {
                Some(SolverError::Gpu(format!(
                    "contact slot capacity exceeded ({} outgoing, {} incoming per particle; flags {over}): raise GpuOptions::cap_out/cap_in",
                    self.cap_out, self.cap_in
                )))
            } else if blow != u32::MAX {
                Some(SolverError::BlowUp {
                    step: mh.step0 + blow as u64,
                    what: "a particle position became NaN or infinite, or a particle moved by more than its radius in one step: particles are flying off (GPU)"
                        .into(),
                    cause: crate::solver::BLOW_UP_CAUSE.into(),
                })
            } else {
                None
            };
            if let Some(f) = failure {
                self.members[m].failure = Some(f);
                self.freeze(m);
            }
        }
        Ok(())
    }

    /// Member `m`'s failure since the last call, if it failed (see [`MemberHost::failure`]).
    pub fn take_failure(&mut self, m: usize) -> Option<SolverError> {
        self.members[m].failure.take()
    }

    /// Lets member `m` rest from the next step on: its walls stop, its particles leave the cell
    /// lists, and the bond, contact and integration kernels skip its bonds and particles (its
    /// state, step count and clock stay as they are). A member that has ended its test, or blown
    /// up, costs the others nothing more than early returns: members share no particles, cells or
    /// walls, so the others' steps are the same bit for bit.
    pub fn freeze(&mut self, m: usize) {
        if self.is_frozen(m) {
            return;
        }
        for w in 0..self.members[m].nw {
            self.set_wall_velocity(m, w, [0.0, 0.0]);
        }
        self.gm[m].frozen = 1;
        let size = std::mem::size_of::<Member>();
        self.ctx.queue.write_buffer(&self.b_members, (m * size) as u64, bytemuck::bytes_of(&self.gm[m]));
    }

    /// Whether member `m` rests ([`Engine::freeze`]; its device record's flag).
    pub fn is_frozen(&self, m: usize) -> bool {
        self.gm[m].frozen != 0
    }

    /// Sets wall `w` of member `m` moving at `v` (m/s) from the next step on.
    pub fn set_wall_velocity(&mut self, m: usize, w: usize, v: [f64; 2]) {
        let mh = &mut self.members[m];
        mh.sys.walls[w].vx = v[0];
        mh.sys.walls[w].vy = v[1];
        let g = mh.w0 + w;
        self.wall_vel[g] = [v[0] as f32, v[1] as f32];
        self.ctx
            .queue
            .write_buffer(&self.b_wall_vel, (g * 8) as u64, bytemuck::cast_slice(&self.wall_vel[g..g + 1]));
    }

    /// Downloads particles, bonds and walls into each member's host System.
    pub fn download(&mut self) -> Result<(), SolverError> {
        self.downloads += 1;
        let r = self
            .ctx
            .read_many(&[(&self.b_ps, 0, self.n as u64 * 64), (&self.b_bs, 0, self.nb as u64 * 32)])?;
        let ps: Vec<PState> = bytemuck::pod_collect_to_vec(&r[0]);
        let bs: Vec<BondS> = bytemuck::pod_collect_to_vec(&r[1]);
        for m in &mut self.members {
            let p = &mut m.sys.particles;
            for i in 0..m.n {
                let s = &ps[m.p0 + i];
                [p.x[i], p.y[i]] = world_position(s, m.off);
                p.vx[i] = s.vx as f64;
                p.vy[i] = s.vy as f64;
                p.w[i] = s.w as f64;
                p.theta[i] = s.theta as f64;
                p.fx[i] = s.fx as f64;
                p.fy[i] = s.fy as f64;
                p.moment[i] = s.m as f64;
            }
            for k in 0..m.nb {
                let s = &bs[m.b0 + k];
                let b = &mut m.sys.bonds[k];
                b.cb_intact = s.flags & 1 != 0;
                b.pb_intact = s.flags & 2 != 0;
                b.cs_fs = s.cs_fs as f64;
                b.pb_fn = s.pb_fn as f64;
                b.pb_fs = s.pb_fs as f64;
                b.pb_m = s.pb_m as f64;
                b.cs_mr = s.cs_mr as f64;
            }
            if !m.fresh {
                for k in 0..m.nw {
                    let [x, y] = m.wall_pos[k];
                    match &mut m.sys.walls[k].shape {
                        WallShape::Line { px, py, .. } => {
                            *px = x;
                            *py = y;
                        }
                        WallShape::Circle { cx, cy, .. } => {
                            *cx = x;
                            *cy = y;
                        }
                    }
                }
            }
        }
        Ok(())
    }

    // ---- diagnostics (tests, tools) ----

    /// Cell of each particle, cell starts (n_cells + 1) and particles sorted by cell, as left by
    /// the last rebuild.
    pub fn read_cells(&self) -> Result<CellLists, SolverError> {
        let r = self.ctx.read_many(&[
            (&self.b_cell_of, 0, self.n as u64 * 4),
            (&self.b_cells, 0, (self.n_cells as u64 + 1) * 4),
            (&self.b_sorted, 0, self.n as u64 * 4),
        ])?;
        Ok((
            bytemuck::pod_collect_to_vec(&r[0]),
            bytemuck::pod_collect_to_vec(&r[1]),
            bytemuck::pod_collect_to_vec(&r[2]),
        ))
    }

    /// Unbonded contact candidates (i, j, shear force), global indices, sorted by (i, j).
    pub fn read_contacts(&self) -> Result<Vec<(u32, u32, f32)>, SolverError> {
        let cap = self.cap_out as usize;
        let r = self.ctx.read_many(&[
            (&self.b_slots, 0, (self.n * cap * std::mem::size_of::<Slot>()) as u64),
            (&self.b_pcount, 0, 3 * self.n as u64 * 4),
        ])?;
        let slots: Vec<Slot> = bytemuck::pod_collect_to_vec(&r[0]);
        let pc: Vec<u32> = bytemuck::pod_collect_to_vec(&r[1]);
        let mut v = Vec::new();
        for i in 0..self.n {
            for k in 0..pc[3 * i] as usize {
                let s = slots[i * cap + k];
                v.push((i as u32, s.j, s.fs));
            }
        }
        Ok(v)
    }

    /// Raw bond state (flags bit 0: contact bond intact, bit 1: parallel bond intact).
    pub fn read_bond_state(&self) -> Result<Vec<BondS>, SolverError> {
        self.ctx.read(&self.b_bs, self.nb)
    }

    /// Per-bond resultants of the last step.
    pub fn read_bond_out(&self) -> Result<Vec<Res>, SolverError> {
        self.ctx.read(&self.b_bond_out, self.nb)
    }

    /// Raw particle state (double-single frame positions).
    pub fn read_pstate(&self) -> Result<Vec<PState>, SolverError> {
        self.ctx.read(&self.b_ps, self.n)
    }

    /// Number of contact-list rebuilds so far.
    pub fn rebuilds(&self) -> Result<u32, SolverError> {
        Ok(self.ctx.read::<u32>(&self.b_ctl, CTL_MAXD)?[CTL_REBUILDS])
    }
}
