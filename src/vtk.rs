//! Legacy VTK (version 3.0, ASCII) POLYDATA files for ParaView, written atomically through
//! [`crate::report::write_atomic`]. Coordinates are in m with z = 0.
//!
//! * [`write_particles_vtk`]: one point (and one VTK vertex cell, so ParaView shows them without
//!   a filter) per particle, with point data `kind` (0 Co, 1 WC, 2 Ni), `radius` (m), `velocity`
//!   (m/s), `force` (N), `angular_velocity` (rad/s) and `moment` (N m). Use the Glyph filter
//!   (sphere, scale by `radius`, factor 2) to see disks.
//! * [`write_bonds_vtk`]: the particle centres as points and one line cell per bonded pair, with
//!   cell data `contact_bond_intact`, `parallel_bond_intact` (0/1), `state` ([`bond_state`]),
//!   `pair` (index into [`crate::material::PAIR_NAMES`]), `break_mode` ([`break_mode_code`]: the
//!   last break of the pair) and, per part, `contact_bond_break_mode` and
//!   `parallel_bond_break_mode` (the same codes: a pair whose contact bond broke in shear and
//!   parallel bond in tension shows both).
//!
//! Non-finite values (which ASCII VTK readers cannot parse) are written as 0; the header line
//! records how many were replaced.

use crate::physics::BreakMode;
use crate::state::{Bond, BondPart, BreakEvent, System};
use std::fmt::Write as _;
use std::path::Path;

/// Bond state code: 0 intact, 1 contact bond broken, 2 parallel bond broken, 3 both broken.
pub fn bond_state(b: &Bond) -> u8 {
    (!b.cb_intact) as u8 + 2 * (!b.pb_intact) as u8
}

/// Break-mode code of a bond from the events (the last event of that bond wins):
/// 0 none, 1 tensile, 2 shear.
pub fn break_mode_code(m: Option<BreakMode>) -> u8 {
    match m {
        None => 0,
        Some(BreakMode::Tensile) => 1,
        Some(BreakMode::Shear) => 2,
    }
}

/// Writes floats with `{:e}` (shortest round-trip, parseable by C++ streams) and counts
/// non-finite values replaced by 0.
struct Out {
    s: String,
    replaced: usize,
}

impl Out {
    fn f(&mut self, v: f64) {
        if v.is_finite() {
            let _ = write!(self.s, "{v:e}");
        } else {
            self.replaced += 1;
            self.s.push('0');
        }
    }
    fn line3(&mut self, a: f64, b: f64, c: f64) {
        self.f(a);
        self.s.push(' ');
        self.f(b);
        self.s.push(' ');
        self.f(c);
        self.s.push('\n');
    }
    fn scalars_f(&mut self, name: &str, v: &[f64]) {
        let _ = write!(self.s, "SCALARS {name} double 1\nLOOKUP_TABLE default\n");
        for x in v {
            self.f(*x);
            self.s.push('\n');
        }
    }
    fn scalars_i(&mut self, name: &str, v: impl Iterator<Item = i64>) {
        let _ = write!(self.s, "SCALARS {name} int 1\nLOOKUP_TABLE default\n");
        for x in v {
            let _ = writeln!(self.s, "{x}");
        }
    }
    fn vectors(&mut self, name: &str, a: &[f64], b: &[f64]) {
        let _ = writeln!(self.s, "VECTORS {name} double");
        for (x, y) in a.iter().zip(b) {
            self.line3(*x, *y, 0.0);
        }
    }
    fn points(&mut self, sys: &System) {
        let p = &sys.particles;
        let _ = writeln!(self.s, "POINTS {} double", p.len());
        for i in 0..p.len() {
            self.line3(p.x[i], p.y[i], 0.0);
        }
    }
    /// The header comes last (it carries the replaced count): file = header + body.
    fn finish(self, what: &str, sys: &System) -> String {
        let header = format!(
            "# vtk DataFile Version 3.0\ngpu-dem {what} step {} time {:e} s (non-finite values replaced by 0: {})\nASCII\nDATASET POLYDATA\n",
            sys.step, sys.time_s, self.replaced
        );
        header + &self.s
    }
}

/// Particles as POLYDATA points with vertex cells and point data (see the module docs).
pub fn write_particles_vtk(sys: &System, path: &Path) -> std::io::Result<()> {
    let p = &sys.particles;
    let n = p.len();
    let mut o = Out {
        s: String::with_capacity(n * 200 + 1024),
        replaced: 0,
    };
    o.points(sys);
    let _ = writeln!(o.s, "VERTICES {n} {}", 2 * n);
    for i in 0..n {
        let _ = writeln!(o.s, "1 {i}");
    }
    let _ = writeln!(o.s, "POINT_DATA {n}");
    o.scalars_i("kind", p.kind.iter().map(|k| *k as i64));
    o.scalars_f("radius", &p.radius);
    o.vectors("velocity", &p.vx, &p.vy);
    o.vectors("force", &p.fx, &p.fy);
    o.scalars_f("angular_velocity", &p.w);
    o.scalars_f("moment", &p.moment);
    let text = o.finish("particles", sys);
    crate::report::write_atomic(path, text.as_bytes())
}

/// Bonds as POLYDATA lines between the current particle centres, with cell data (see the module
/// docs). `events` gives `break_mode` (pass `&[]` when there is no log: then it is 0 everywhere).
/// Bonds whose particle indices are out of range are an error (the file would be invalid).
pub fn write_bonds_vtk(sys: &System, events: &[BreakEvent], path: &Path) -> std::io::Result<()> {
    let n = sys.particles.len();
    let nb = sys.bonds.len();
    if let Some(b) = sys.bonds.iter().find(|b| b.i as usize >= n || b.j as usize >= n) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("bond ({}, {}) refers to a particle beyond {n}", b.i, b.j),
        ));
    }
    let mut last_mode: Vec<Option<BreakMode>> = vec![None; nb];
    let mut part_mode: [Vec<Option<BreakMode>>; 2] = [vec![None; nb], vec![None; nb]];
    for e in events {
        if let Some(m) = last_mode.get_mut(e.bond as usize) {
            *m = Some(e.mode);
            let k = if e.part == BondPart::Contact { 0 } else { 1 };
            part_mode[k][e.bond as usize] = Some(e.mode);
        }
    }
    let mut o = Out {
        s: String::with_capacity(n * 80 + nb * 40 + 1024),
        replaced: 0,
    };
    o.points(sys);
    let _ = writeln!(o.s, "LINES {nb} {}", 3 * nb);
    for b in &sys.bonds {
        let _ = writeln!(o.s, "2 {} {}", b.i, b.j);
    }
    let _ = writeln!(o.s, "CELL_DATA {nb}");
    o.scalars_i("contact_bond_intact", sys.bonds.iter().map(|b| b.cb_intact as i64));
    o.scalars_i("parallel_bond_intact", sys.bonds.iter().map(|b| b.pb_intact as i64));
    o.scalars_i("state", sys.bonds.iter().map(|b| bond_state(b) as i64));
    o.scalars_i("pair", sys.bonds.iter().map(|b| b.pair as i64));
    o.scalars_i("break_mode", last_mode.iter().map(|m| break_mode_code(*m) as i64));
    o.scalars_i("contact_bond_break_mode", part_mode[0].iter().map(|m| break_mode_code(*m) as i64));
    o.scalars_i("parallel_bond_break_mode", part_mode[1].iter().map(|m| break_mode_code(*m) as i64));
    let text = o.finish("bonds", sys);
    crate::report::write_atomic(path, text.as_bytes())
}
