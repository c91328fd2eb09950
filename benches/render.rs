//! Wall time of the offscreen outputs on the paper's full-size bending specimen (30 x 6 mm,
//! about 91k particles, coX90-WC10 so that two materials are drawn): the specimen PNG, the
//! crack-pattern PNG with a crack of broken bonds across the lower 70% of mid-span, and the two
//! VTK files (particles, bonds).
//!
//! Run: `cargo bench --bench render`. Prints one line per output (median and best of
//! `GPU_DEM_BENCH_REPS` repetitions, default 3); figures go to docs/BENCHMARKS.md with the machine
//! named. The pictures are written under target/bench-render/ to be looked at.

use gpu_dem::lab::bending;
use gpu_dem::physics::BreakMode;
use gpu_dem::render::{self, View};
use gpu_dem::scene::{load_scene, Resolution};
use gpu_dem::specimen::{self, SpecimenShape};
use gpu_dem::state::{BondPart, BreakEvent, System};
use gpu_dem::vtk;
use std::path::Path;
use std::time::Instant;

fn reps() -> usize {
    std::env::var("GPU_DEM_BENCH_REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(3).max(1)
}

/// Median and best wall time of `f` over [`reps`] repetitions.
fn time(mut f: impl FnMut()) -> (f64, f64) {
    let mut secs: Vec<f64> = (0..reps())
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect();
    secs.sort_by(f64::total_cmp);
    (secs[secs.len() / 2], secs[0])
}

/// Breaks both bonds of every pair that crosses x = `xc` below `y_top`, with a parallel-bond
/// tensile event and a contact-bond event (tensile in the lower half of the crack, shear above).
fn crack(sys: &mut System, xc: f64, y_bottom: f64, y_top: f64) -> Vec<BreakEvent> {
    let y_split = y_bottom + 0.5 * (y_top - y_bottom);
    let mut events = Vec::new();
    for (k, b) in sys.bonds.iter_mut().enumerate() {
        let p = &sys.particles;
        let (i, j) = (b.i as usize, b.j as usize);
        let (xm, ym) = (0.5 * (p.x[i] + p.x[j]), 0.5 * (p.y[i] + p.y[j]));
        if ym > y_top || (p.x[i] - xc) * (p.x[j] - xc) >= 0.0 {
            continue;
        }
        b.cb_intact = false;
        b.pb_intact = false;
        let ev = |part, mode| BreakEvent::of_bond(k, b, part, mode, 1, 0.0, [xm, ym]);
        let contact_mode = if ym < y_split { BreakMode::Tensile } else { BreakMode::Shear };
        events.push(ev(BondPart::Parallel, BreakMode::Tensile));
        events.push(ev(BondPart::Contact, contact_mode));
    }
    events
}

fn main() {
    let dir = Path::new("target/bench-render");
    std::fs::create_dir_all(dir).expect("output folder");
    let ls = load_scene("coX90wc10", &[], None).expect("scene");
    let t0 = Instant::now();
    let sp = specimen::build(&ls, SpecimenShape::Bending, Resolution::Full, 1).expect("specimen");
    let mut sys = sp.system;
    bending::add_rollers(&mut sys, ls.scene.bending.span_m, ls.scene.bending.roller_radius_m, 0.0);
    // the specimen's extent (particles only, the rollers are walls)
    let b = sys.bounds();
    let events = crack(&mut sys, 0.5 * (b[0] + b[2]), b[1], b[1] + 0.7 * (b[3] - b[1]));
    println!(
        "full-size bending specimen coX90-WC10: {} particles, {} bonds, {} break events (genesis {:.1} s)",
        sys.particles.len(),
        sys.bonds.len(),
        events.len(),
        t0.elapsed().as_secs_f64()
    );
    let view = View::fit(&sys);
    let (m, best) = time(|| render::specimen_png_in_view(&sys, &view, &dir.join("specimen.png"), "specimen").expect("specimen png"));
    println!("  specimen PNG: {m:.3} s (median of {}; best {best:.3} s)", reps());
    let (m, best) = time(|| render::crack_png_in_view(&sys, &events, &view, &dir.join("crack.png"), "crack pattern").expect("crack png"));
    println!("  crack-pattern PNG: {m:.3} s (median of {}; best {best:.3} s)", reps());
    let (m, best) = time(|| {
        vtk::write_particles_vtk(&sys, &dir.join("particles.vtk")).expect("particles vtk");
        vtk::write_bonds_vtk(&sys, &events, &dir.join("bonds.vtk")).expect("bonds vtk");
    });
    println!("  VTK, particles and bonds: {m:.3} s (median of {}; best {best:.3} s)", reps());
}
