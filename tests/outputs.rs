//! Output files: specimen and crack-pattern PNGs, charts, legacy VTK. The pictures are decoded
//! back and checked pixel by pixel against the named colours of `gpu_dem::render`.

use gpu_dem::material::Kind;
use gpu_dem::physics::BreakMode;
use gpu_dem::plot::{self, ResidualSeries, ScatterPoint};
use gpu_dem::render::{self, View};
use gpu_dem::scene::load_materials;
use gpu_dem::specimen::bonds::{install_bonds, near_pairs};
use gpu_dem::specimen::hexagonal::{fit_box, hexagonal_particles};
use gpu_dem::state::{BondPart, BondScale, BreakEvent, Settings, System, Wall, WallShape};
use gpu_dem::vtk;
use std::path::{Path, PathBuf};

fn out_dir(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join("outputs-test").join(name);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A hexagonal packing of `cols x rows` disks of radius `r` with some WC and Ni, bonded, with
/// two support rollers, a loading roller and a line wall under the specimen.
fn system(cols: usize, rows: usize, r: f64) -> System {
    let (_, table) = load_materials(Path::new("scenes/materials.ron")).unwrap();
    let mut p = hexagonal_particles(cols, rows, r, &table);
    for i in 0..p.len() {
        // a fixed pseudo-random scatter: ~14 % WC, ~8 % Ni
        let mut h = (i as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
        h = (h ^ (h >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        h = (h ^ (h >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        let h = (h ^ (h >> 31)) % 100;
        if h < 14 {
            p.set_kind(i, Kind::WC, &table);
        } else if h < 22 {
            p.set_kind(i, Kind::Ni, &table);
        }
    }
    let pairs = near_pairs(&p, 0.01);
    let (bonds, bond_params) = install_bonds(&p, &pairs, &table, &BondScale::default());
    let sys0 = System {
        particles: p,
        bonds,
        bond_params,
        walls: Vec::new(),
        settings: Settings {
            damping: 0.7,
            dt_s: 1e-9,
            skin_m: 1e-6,
            kappa: 2.5,
            gravity_y: 0.0,
            rolling_mu: [0.0; 3],
        },
        step: 1234,
        time_s: 1.234e-6,
    };
    let b = sys0.bounds();
    let (len, h) = (b[2] - b[0], b[3] - b[1]);
    let rr = 0.08 * h.max(len / 20.0);
    let wall = |name: &str, shape| Wall {
        name: name.into(),
        shape,
        vx: 0.0,
        vy: 0.0,
        friction: 0.0,
    };
    let walls = vec![
        wall(
            "support-left",
            WallShape::Circle {
                cx: b[0] + 0.1 * len,
                cy: b[1] - rr,
                radius: rr,
            },
        ),
        wall(
            "support-right",
            WallShape::Circle {
                cx: b[0] + 0.9 * len,
                cy: b[1] - rr,
                radius: rr,
            },
        ),
        wall(
            "load",
            WallShape::Circle {
                cx: b[0] + 0.5 * len,
                cy: b[3] + rr,
                radius: rr,
            },
        ),
        wall(
            "floor",
            WallShape::Line {
                px: b[0],
                py: b[1] - 2.0 * rr,
                nx: 0.0,
                ny: 1.0,
            },
        ),
    ];
    System { walls, ..sys0 }
}

/// Breaks both bonds of pair `k` and returns its events, logged at the pair's midpoint: a
/// parallel-bond tensile break and a contact-bond break in `contact_mode`.
fn break_pair(sys: &mut System, k: usize, contact_mode: BreakMode) -> [BreakEvent; 2] {
    let p = &sys.particles;
    let b = &mut sys.bonds[k];
    b.cb_intact = false;
    b.pb_intact = false;
    let (i, j) = (b.i as usize, b.j as usize);
    let at = [0.5 * (p.x[i] + p.x[j]), 0.5 * (p.y[i] + p.y[j])];
    let ev = |part, mode| BreakEvent::of_bond(k, b, part, mode, 1000, 1e-6, at);
    [ev(BondPart::Parallel, BreakMode::Tensile), ev(BondPart::Contact, contact_mode)]
}

/// Breaks every bond that crosses the curve x = `xc(y)` (both bonds of the pair), logs a parallel
/// tensile event and a contact event (tensile below `y_split`, shear above) for each, and moves
/// the particles right of the curve by `open` (the crack opens). Returns the events.
fn crack(sys: &mut System, xc: impl Fn(f64) -> f64, y_top: f64, y_split: f64, open: f64) -> Vec<BreakEvent> {
    let mut events = Vec::new();
    for k in 0..sys.bonds.len() {
        let p = &sys.particles;
        let (i, j) = (sys.bonds[k].i as usize, sys.bonds[k].j as usize);
        let ym = 0.5 * (p.y[i] + p.y[j]);
        if ym > y_top {
            continue;
        }
        let c = xc(ym);
        if (p.x[i] - c) * (p.x[j] - c) >= 0.0 {
            continue;
        }
        let mode = if ym < y_split { BreakMode::Tensile } else { BreakMode::Shear };
        events.extend(break_pair(sys, k, mode));
    }
    let p = &mut sys.particles;
    for i in 0..p.len() {
        if p.x[i] > xc(p.y[i]) {
            p.x[i] += open;
        }
    }
    events
}

fn load(path: &Path) -> image::RgbImage {
    image::open(path).unwrap_or_else(|e| panic!("decode {}: {e}", path.display())).to_rgb8()
}

fn count(img: &image::RgbImage, c: [u8; 3]) -> usize {
    img.pixels().filter(|p| p.0 == c).count()
}

fn distinct_colours(img: &image::RgbImage) -> usize {
    let mut s = std::collections::HashSet::new();
    for p in img.pixels() {
        s.insert(p.0);
        if s.len() > 1000 {
            break;
        }
    }
    s.len()
}

#[test]
fn specimen_png_shows_materials_walls_and_legend() {
    let sys = system(60, 12, 5e-5);
    let dir = out_dir("specimen");
    let view = View::fit_size(&sys, 1200, 1000);
    let path = dir.join("specimen.png");
    render::specimen_png_in_view(&sys, &view, &path, "specimen 60 x 12 hexagonal").unwrap();
    let img = load(&path);
    assert_eq!((img.width(), img.height()), (view.width_px, view.height_px));
    assert_eq!(img.width(), 1200);
    // aspect preserved: the plot area shows the padded box at one scale
    let pr = view.plot_rect();
    let b = sys.bounds();
    let (x0, _) = view.to_px(b[0], b[1]);
    let (x1, _) = view.to_px(b[2], b[1]);
    assert!((x1 - x0 - (b[2] - b[0]) * view.px_per_m).abs() < 1e-6);
    assert!(x0 >= pr[0] as f64 && x1 <= pr[2] as f64);
    // every material colour appears, in proportion to the counts
    let n_kind: Vec<usize> = (0..3u8).map(|k| sys.particles.kind.iter().filter(|&&x| x == k).count()).collect();
    let px_kind: Vec<usize> = render::KIND_COLOURS.iter().map(|c| count(&img, *c)).collect();
    for k in 0..3 {
        assert!(px_kind[k] > 20 * n_kind[k], "kind {k}: {} px for {} particles", px_kind[k], n_kind[k]);
    }
    assert!(px_kind[0] > px_kind[1] && px_kind[1] > px_kind[2], "{px_kind:?}");
    // walls and rollers are drawn
    assert!(count(&img, render::WALL_COLOUR) > 500);
    assert!(count(&img, render::ROLLER_FILL) > 500);
    // legend band: not blank, has dark (text) pixels and the three material swatches
    let top = view.legend_top_px();
    let mut dark = 0;
    let mut non_bg = 0;
    for y in top..img.height() {
        for x in 0..img.width() {
            let p = img.get_pixel(x, y).0;
            if p != render::BACKGROUND {
                non_bg += 1;
            }
            if p.iter().all(|&v| v < 80) {
                dark += 1;
            }
        }
    }
    assert!(non_bg > 2000 && dark > 300, "legend: {non_bg} non-background, {dark} dark pixels");
    for c in render::KIND_COLOURS {
        let in_legend = (top..img.height())
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == c)
            .count();
        assert!(in_legend > 20, "legend swatch {c:?}: {in_legend} px");
    }
    // title band has text
    let title_dark = (0..pr[1])
        .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&v| v < 80))
        .count();
    assert!(title_dark > 200, "title: {title_dark} dark px");
}

/// A legend names only the materials the specimen holds: a pure-Co specimen shows no WC or Ni swatch.
#[test]
fn legend_lists_only_the_materials_present() {
    let (_, table) = load_materials(Path::new("scenes/materials.ron")).unwrap();
    let mut sys = system(60, 12, 5e-5);
    for i in 0..sys.particles.len() {
        sys.particles.set_kind(i, Kind::Co, &table);
    }
    let view = View::fit_size(&sys, 1200, 1000);
    let path = out_dir("legend-co-only").join("specimen.png");
    render::specimen_png_in_view(&sys, &view, &path, "pure Co").unwrap();
    let img = load(&path);
    let top = view.legend_top_px();
    let in_legend = |c: [u8; 3]| {
        (top..img.height())
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == c)
            .count()
    };
    assert!(in_legend(render::KIND_COLOURS[0]) > 20, "the Co swatch is drawn");
    for k in 1..3 {
        assert_eq!(count(&img, render::KIND_COLOURS[k]), 0, "kind {k}: no particle and no swatch");
    }
}

/// A 60 x 12 specimen of radius-`r` particles (r = 50 um), its bounds, a vertical crack line x = xc
/// at 30% of its width (between two particle columns) and the view of the intact specimen.
fn crack_setup() -> (System, f64, [f64; 4], f64, View) {
    let r = 5e-5;
    let sys = system(60, 12, r);
    let b = sys.bounds();
    let xc = b[0] + 0.3 * (b[2] - b[0]) + 0.37 * r;
    let view = View::fit_size(&sys, 1200, 1000);
    (sys, r, b, xc, view)
}

#[test]
fn crack_png_draws_broken_bonds_along_the_crack_only() {
    let (mut sys, r, b, xc, view) = crack_setup(); // the view of the intact specimen, kept
    let y_split = 0.5 * (b[1] + b[3]);
    let events = crack(&mut sys, |_| xc, f64::INFINITY, y_split, 0.4 * r);
    assert!(events.len() >= 2 * 12, "{} events", events.len());
    let dir = out_dir("crack");
    let path = dir.join("crack.png");
    render::crack_png_in_view(&sys, &events, &view, &path, "crack along x = const").unwrap();
    let img = load(&path);
    assert_eq!((img.width(), img.height()), (view.width_px, view.height_px));
    let pr = view.plot_rect();
    let (xc_px, _) = view.to_px(xc, 0.0);
    let tol = 2.0 * r * view.px_per_m + 0.4 * r * view.px_per_m + 8.0;
    let (yt, yb) = (view.to_px(0.0, b[3]).1, view.to_px(0.0, b[1]).1);
    let nbins = 10;
    let mut bins = vec![0usize; nbins];
    let mut hits = [0usize; 3];
    let colours = [render::BREAK_PB_TENSILE, render::BREAK_CB_TENSILE, render::BREAK_CB_SHEAR];
    for y in 0..img.height() {
        for x in 0..img.width() {
            let p = img.get_pixel(x, y).0;
            let Some(k) = colours.iter().position(|c| *c == p) else {
                continue;
            };
            if y >= view.legend_top_px() {
                continue; // legend swatch
            }
            assert!(
                x >= pr[0] && x < pr[2] && y >= pr[1] && y < pr[3],
                "break colour outside the plot at ({x}, {y})"
            );
            assert!(
                (x as f64 + 0.5 - xc_px).abs() <= tol,
                "break colour {p:?} at ({x}, {y}), crack at x = {xc_px:.1} px (tol {tol:.1})"
            );
            hits[k] += 1;
            if k == 0 {
                let f = ((y as f64 - yt) / (yb - yt) * nbins as f64).floor();
                if f >= 0.0 && (f as usize) < nbins {
                    bins[f as usize] += 1;
                }
            }
            // dark-blue (shear contact) dots only in the upper half, dark red in the lower half
            let (_, ys) = view.to_px(0.0, y_split);
            if k == 2 {
                assert!((y as f64) < ys + 12.0, "shear dot below the split at y = {y}");
            }
            if k == 1 {
                assert!((y as f64) > ys - 12.0, "tensile dot above the split at y = {y}");
            }
        }
    }
    assert!(bins.iter().all(|&n| n > 0), "crack not continuous over the height: {bins:?}");
    assert!(hits.iter().all(|&n| n > 30), "{hits:?}");
    let top = view.legend_top_px();
    let pb_shear_plot = (0..top)
        .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
        .filter(|&(x, y)| img.get_pixel(x, y).0 == render::BREAK_PB_SHEAR)
        .count();
    assert_eq!(pb_shear_plot, 0, "no shear parallel-bond breaks were logged");
    // muted material colours, not the specimen ones
    for c in render::KIND_COLOURS_MUTED {
        assert!(count(&img, c) > 500, "{c:?}");
    }
    assert_eq!(count(&img, render::KIND_COLOURS[1]), 0);
    // legend band is not blank and carries the swatches of the logged break kinds
    for c in colours {
        let n = (top..img.height())
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == c)
            .count();
        assert!(n > 10, "legend swatch {c:?}: {n} px");
    }
    let counts = render::break_counts(&sys, &events);
    assert_eq!(counts.by_mode_part[0][0] + counts.by_mode_part[1][0], events.len() / 2);
    assert_eq!(counts.without_event, [0, 0]);

    // the default view: 3000 px wide, aspect preserved
    let path2 = dir.join("crack_default.png");
    render::crack_png(&sys, &events, &path2, "default view").unwrap();
    let img2 = load(&path2);
    let v2 = View::fit(&sys);
    assert_eq!((img2.width(), img2.height()), (render::DEFAULT_WIDTH_PX, v2.height_px));
    assert!(count(&img2, render::BREAK_PB_TENSILE) > 100);
}

/// Bonds across a crack opened by three particle diameters still bridge it (the stub rule of
/// thrown fragments does not apply to an opening crack).
#[test]
fn crack_png_bridges_an_open_crack() {
    let (mut sys, r, b, xc, view) = crack_setup();
    let events = crack(&mut sys, |_| xc, f64::INFINITY, b[1], 6.0 * r);
    let path = out_dir("open-crack").join("crack.png");
    render::crack_png_in_view(&sys, &events, &view, &path, "an open crack").unwrap();
    let img = load(&path);
    // the middle of the gap: 3 r right of the crack line
    let (xg, _) = view.to_px(xc + 3.0 * r, 0.0);
    let (yt, yb) = (view.to_px(0.0, b[3]).1, view.to_px(0.0, b[1]).1);
    let rows_hit = (yt as u32..yb as u32)
        .filter(|&y| (xg as u32 - 1..=xg as u32 + 1).any(|x| img.get_pixel(x, y).0 == render::BREAK_PB_TENSILE))
        .count();
    assert!(
        rows_hit as f64 > 0.3 * (yb - yt),
        "segments across the gap in {rows_hit} of {:.0} rows",
        yb - yt
    );
}

/// `--crack-bonds parallel` / `contact`: the image draws the chosen part's breaks only (no pixel of
/// the other part's colours in the plot area), the legend still counts both.
#[test]
fn crack_png_draws_only_the_chosen_bond_part() {
    let (mut sys, r, b, xc, view) = crack_setup();
    let events = crack(&mut sys, |_| xc, f64::INFINITY, 0.5 * (b[1] + b[3]), 0.4 * r);
    let dir = out_dir("crack-parts");
    let pb = [render::BREAK_PB_TENSILE];
    let cb = [render::BREAK_CB_TENSILE, render::BREAK_CB_SHEAR];
    let in_plot = |img: &image::RgbImage, cs: &[[u8; 3]]| {
        (0..view.legend_top_px())
            .flat_map(|y| (0..img.width()).map(move |x| (x, y)))
            .filter(|&(x, y)| cs.contains(&img.get_pixel(x, y).0))
            .count()
    };
    let mut seen = Vec::new();
    for (bonds, name, want_pb, want_cb) in [
        (render::CrackBonds::Both, "both", true, true),
        (render::CrackBonds::Parallel, "parallel", true, false),
        (render::CrackBonds::Contact, "contact", false, true),
    ] {
        let path = dir.join(format!("crack-{name}.png"));
        render::crack_png_of(&sys, &events, &view, &path, name, bonds).unwrap();
        let img = load(&path);
        let (npb, ncb) = (in_plot(&img, &pb), in_plot(&img, &cb));
        eprintln!("{name}: parallel-bond colour {npb} px, contact-bond colours {ncb} px");
        assert_eq!(npb > 0, want_pb, "{name}: {npb} parallel-bond pixels");
        assert_eq!(ncb > 0, want_cb, "{name}: {ncb} contact-bond pixels");
        assert_eq!((bonds.draws(BondPart::Parallel), bonds.draws(BondPart::Contact)), (want_pb, want_cb));
        seen.push((npb, ncb));
    }
    // drawn alone, a part covers at least what it shows under or over the other one
    assert!(seen[1].0 >= seen[0].0 && seen[2].1 >= seen[0].1, "{seen:?}");
}

/// A particle thrown off the specimen (as corner fragments are in compression) keeps its broken
/// bonds where they were: stubs at the specimen, no streaks across the picture to where it flew.
#[test]
fn crack_png_draws_bonds_of_a_thrown_fragment_as_stubs() {
    let r = 5e-5;
    let mut sys = system(30, 8, r);
    let view = View::fit_size(&sys, 1200, 1000);
    let b = sys.bounds();
    // the particle nearest the top-right corner, and every bond it has
    let p = &sys.particles;
    let k = (0..p.len()).max_by(|&a, &c| (p.x[a] + p.y[a]).total_cmp(&(p.x[c] + p.y[c]))).unwrap();
    let (x0, y0) = (p.x[k], p.y[k]);
    let mut events = Vec::new();
    for bi in 0..sys.bonds.len() {
        if sys.bonds[bi].i as usize == k || sys.bonds[bi].j as usize == k {
            events.extend(break_pair(&mut sys, bi, BreakMode::Shear));
        }
    }
    assert!(events.len() >= 4, "{} events", events.len());
    // thrown across the specimen, far to the left and down, out of the view
    sys.particles.x[k] = b[0] - 2.0 * (b[2] - b[0]);
    sys.particles.y[k] = b[1] - 0.5 * (b[3] - b[1]);
    let path = out_dir("thrown").join("crack.png");
    render::crack_png_in_view(&sys, &events, &view, &path, "a thrown fragment").unwrap();
    let img = load(&path);
    let (cx, cy) = view.to_px(x0, y0);
    // a stub starts at a neighbour (2 r from the fragment's place) and is 2 r long; plus the dot
    let reach = 4.0 * r * view.px_per_m + render::BREAK_DOT_RADIUS_PX.max(0.4 * r * view.px_per_m) + 6.0;
    let mut hits = 0;
    for (x, y, px) in img.enumerate_pixels() {
        if y >= view.legend_top_px() || ![render::BREAK_PB_TENSILE, render::BREAK_CB_SHEAR].contains(&px.0) {
            continue;
        }
        let dist = ((x as f64 + 0.5 - cx).powi(2) + (y as f64 + 0.5 - cy).powi(2)).sqrt();
        assert!(
            dist <= reach,
            "break colour at ({x}, {y}), {dist:.1} px from the fragment's place (reach {reach:.1})"
        );
        hits += 1;
    }
    assert!(hits > 20, "stubs drawn: {hits} px");
}

#[test]
fn crack_png_marks_bonds_broken_without_events() {
    let mut sys = system(30, 8, 5e-5);
    for b in sys.bonds.iter_mut().take(5) {
        b.pb_intact = false;
    }
    let path = out_dir("no-events").join("crack.png");
    render::crack_png(&sys, &[], &path, "broken, no events").unwrap();
    let img = load(&path);
    assert!(count(&img, render::BREAK_UNKNOWN) > 50);
    assert_eq!(render::break_counts(&sys, &[]).without_event, [5, 0]);
}

/// Tick labels: a tick the generator put at +-1e-16 instead of 0 reads 0; small real ticks keep
/// their value.
#[test]
fn a_zero_tick_reads_zero() {
    assert_eq!(plot::fmt_tick(-2.220446049250313e-16, 1.0), "0");
    assert_eq!(plot::fmt_tick(1.1e-16, 0.5), "0");
    assert_eq!(plot::fmt_tick(0.0, 3.0), "0");
    assert_eq!(plot::fmt_tick(0.25, 1.0), "0.25");
    assert_eq!(plot::fmt_tick(2e-4, 1e-3), plot::fmt_sig(2e-4));
    assert_eq!(plot::fmt_tick(-3e-12, 1e-9), plot::fmt_sig(-3e-12));
}

#[test]
fn curve_png_has_curve_peak_and_fit() {
    let xs: Vec<f64> = (0..200).map(|i| i as f64 * 0.005).collect();
    let ys: Vec<f64> = xs
        .iter()
        .map(|x| if *x < 0.6 { 3.0 * x - 2.0 * x * x } else { (1.08 - 4.0 * (x - 0.6)).max(0.0) })
        .collect();
    let (ip, _) = ys.iter().enumerate().fold((0, f64::MIN), |a, (i, y)| if *y > a.1 { (i, *y) } else { a });
    let path = out_dir("plot").join("curve.png");
    plot::curve_png(
        &path,
        "three-point bending",
        "deflection (mm)",
        "force (kN)",
        &xs,
        &ys,
        ("mm", "kN"),
        Some((xs[ip], ys[ip])),
        Some(((0.05, 0.145), (0.25, 0.625), "linear fit")),
    )
    .unwrap();
    let img = load(&path);
    assert_eq!((img.width(), img.height()), (plot::CHART_WIDTH_PX, plot::CHART_HEIGHT_PX));
    assert!(distinct_colours(&img) > 10);
    let c = |c: plotters::style::RGBColor| [c.0, c.1, c.2];
    assert!(count(&img, c(plot::CURVE_COLOUR)) > 500);
    assert!(count(&img, c(plot::PEAK_COLOUR)) > 100);
    assert!(count(&img, c(plot::FIT_COLOUR)) > 100);
    // without peak and fit, with NaN samples: still a plot, no peak colour
    let mut ys2 = ys.clone();
    ys2[10] = f64::NAN;
    let path2 = out_dir("plot").join("curve_plain.png");
    plot::curve_png(&path2, "plain", "strain (-)", "stress (MPa)", &xs, &ys2, ("-", "MPa"), None, None).unwrap();
    let img2 = load(&path2);
    assert!(count(&img2, c(plot::CURVE_COLOUR)) > 500);
    assert_eq!(count(&img2, c(plot::PEAK_COLOUR)), 0);
}

#[test]
fn scatter_labels_do_not_overlap() {
    // the calibration plot's crowded case: four points within a few pixels, labels 220 x 26 px
    let anchors = [(400, 500), (410, 505), (430, 498), (900, 300), (905, 310), (1400, 200)];
    let sizes = [(220u32, 26u32); 6];
    let frame = (100, 50, 1500, 900);
    let boxes = plot::place_labels(&anchors, &sizes, frame);
    assert_eq!(boxes.len(), anchors.len());
    let overlaps =
        |a: (i32, i32, u32, u32), b: (i32, i32, u32, u32)| a.0 < b.0 + b.2 as i32 && b.0 < a.0 + a.2 as i32 && a.1 < b.1 + b.3 as i32 && b.1 < a.1 + a.3 as i32;
    for (i, a) in boxes.iter().enumerate() {
        assert!(
            a.0 >= frame.0 && a.1 >= frame.1 && a.0 + a.2 as i32 <= frame.2 && a.1 + a.3 as i32 <= frame.3,
            "{a:?}"
        );
        for b in &boxes[i + 1..] {
            assert!(!overlaps(*a, *b), "{a:?} {b:?}");
        }
        for p in &anchors {
            assert!(!overlaps(*a, (p.0 - 10, p.1 - 10, 20, 20)), "label {a:?} covers point {p:?}");
        }
        // each label stays near its own point
        let (px, py) = anchors[i];
        let d = ((a.0 + a.2 as i32 / 2 - px).abs()).max((a.1 + a.3 as i32 / 2 - py).abs());
        assert!(d < 400, "label {i} {a:?} is {d} px from its point");
    }
}

#[test]
fn scatter_and_residual_plots() {
    let c = |c: plotters::style::RGBColor| [c.0, c.1, c.2];
    let pts: Vec<ScatterPoint> = [
        ("Co", 100.0, 95.0),
        ("Co-3WC", 120.0, 126.0),
        ("Co-5Ni", 110.0, 104.0),
        ("Co-10WC", 150.0, 139.0),
    ]
    .iter()
    .map(|(l, m, s)| ScatterPoint {
        label: l.to_string(),
        measured: *m,
        measured_err: 5.0,
        simulated: *s,
        simulated_err: 3.0,
    })
    .collect();
    let path = out_dir("plot").join("scatter.png");
    plot::scatter_errorbars_png(&path, "flexural strength", "measured (MPa)", "simulated (MPa)", &pts).unwrap();
    let img = load(&path);
    assert_eq!((img.width(), img.height()), (plot::CHART_WIDTH_PX, plot::CHART_HEIGHT_PX));
    assert!(distinct_colours(&img) > 10);
    assert!(count(&img, c(plot::SCATTER_COLOUR)) > 4 * 150);
    assert!(count(&img, c(plot::ERRORBAR_COLOUR)) > 100);

    let series = vec![
        ResidualSeries {
            property: "E".into(),
            before: vec![(0.0, 12.0), (3.0, -8.0), (5.0, 15.0)],
            after: vec![(0.0, 2.0), (3.0, -1.0), (5.0, 3.0)],
        },
        ResidualSeries {
            property: "strength".into(),
            before: vec![(0.0, -20.0), (3.0, 10.0), (5.0, 5.0)],
            after: vec![(0.0, -4.0), (3.0, 1.5), (5.0, 0.5)],
        },
    ];
    let path = out_dir("plot").join("residuals.png");
    plot::residuals_png(&path, "residuals", "additive content (wt%)", "residual (%)", &series).unwrap();
    let img = load(&path);
    assert!(distinct_colours(&img) > 10);
    assert!(count(&img, c(plot::SERIES_PALETTE[0])) > 200);
    assert!(count(&img, c(plot::SERIES_PALETTE[1])) > 200);
}

/// The lines of the block following `header` (skipping a LOOKUP_TABLE line), `n` of them.
fn block<'a>(lines: &[&'a str], header: &str, n: usize) -> Vec<&'a str> {
    let k = lines.iter().position(|l| *l == header).unwrap_or_else(|| panic!("no '{header}'"));
    let start = if lines[k + 1].starts_with("LOOKUP_TABLE") { k + 2 } else { k + 1 };
    lines[start..start + n].to_vec()
}

#[test]
fn vtk_files_parse_back() {
    let mut sys = system(20, 6, 5e-5);
    let n = sys.particles.len();
    let nb = sys.bonds.len();
    sys.particles.vx[3] = f64::NAN;
    sys.particles.w[4] = f64::INFINITY;
    sys.particles.vy[5] = 2.5;
    sys.bonds[0].cb_intact = false;
    sys.bonds[1].pb_intact = false;
    sys.bonds[2].cb_intact = false;
    sys.bonds[2].pb_intact = false;
    let ev = |bond: usize, part, mode| BreakEvent {
        step: 1,
        time_s: 0.0,
        bond: bond as u32,
        i: sys.bonds[bond].i,
        j: sys.bonds[bond].j,
        pair: "Co-Co",
        part,
        mode,
        x_m: 0.0,
        y_m: 0.0,
    };
    let events = vec![
        ev(0, BondPart::Contact, BreakMode::Tensile),
        ev(2, BondPart::Contact, BreakMode::Tensile),
        ev(2, BondPart::Parallel, BreakMode::Shear),
    ];
    let dir = out_dir("vtk");
    let pp = dir.join("particles.vtk");
    let bp = dir.join("bonds.vtk");
    vtk::write_particles_vtk(&sys, &pp).unwrap();
    vtk::write_bonds_vtk(&sys, &events, &bp).unwrap();

    let text = std::fs::read_to_string(&pp).unwrap();
    for bad in ["NaN", "nan", "inf"] {
        assert!(!text.contains(bad), "particles.vtk contains {bad}");
    }
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "# vtk DataFile Version 3.0");
    assert!(lines[1].contains("replaced by 0: 2"), "{}", lines[1]);
    assert_eq!(lines[2], "ASCII");
    assert_eq!(lines[3], "DATASET POLYDATA");
    assert_eq!(lines[4], format!("POINTS {n} double"));
    let p0: Vec<f64> = lines[5].split(' ').map(|s| s.parse().unwrap()).collect();
    assert_eq!(p0, vec![sys.particles.x[0], sys.particles.y[0], 0.0]);
    assert_eq!(block(&lines, &format!("VERTICES {n} {}", 2 * n), n).len(), n);
    assert!(lines.contains(&format!("POINT_DATA {n}").as_str()));
    let kinds: Vec<u8> = block(&lines, "SCALARS kind int 1", n).iter().map(|s| s.parse().unwrap()).collect();
    assert_eq!(kinds, sys.particles.kind);
    let vel = block(&lines, "VECTORS velocity double", n);
    assert_eq!(vel[5], "0e0 2.5e0 0e0");
    assert_eq!(vel[3].split(' ').next().unwrap(), "0");
    for name in [
        "SCALARS radius double 1",
        "VECTORS force double",
        "SCALARS angular_velocity double 1",
        "SCALARS moment double 1",
    ] {
        for l in block(&lines, name, n) {
            for v in l.split(' ') {
                assert!(v.parse::<f64>().unwrap().is_finite());
            }
        }
    }

    let text = std::fs::read_to_string(&bp).unwrap();
    assert!(!text.contains("NaN") && !text.contains("nan") && !text.contains("inf"));
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "# vtk DataFile Version 3.0");
    assert_eq!(lines[4], format!("POINTS {n} double"));
    let cells = block(&lines, &format!("LINES {nb} {}", 3 * nb), nb);
    assert_eq!(cells[7], format!("2 {} {}", sys.bonds[7].i, sys.bonds[7].j));
    assert!(lines.contains(&format!("CELL_DATA {nb}").as_str()));
    let ints = |name: &str| -> Vec<u8> { block(&lines, &format!("SCALARS {name} int 1"), nb).iter().map(|s| s.parse().unwrap()).collect() };
    let state = ints("state");
    assert_eq!(&state[..4], &[1, 2, 3, 0]);
    assert_eq!(state.iter().filter(|&&s| s != 0).count(), 3);
    assert_eq!(&ints("contact_bond_intact")[..4], &[0, 1, 0, 1]);
    assert_eq!(&ints("parallel_bond_intact")[..4], &[1, 0, 0, 1]);
    let modes = ints("break_mode");
    assert_eq!(&modes[..4], &[1, 0, 2, 0], "last event of bond 2 was a shear break");
    // per part: bond 2's contact bond broke in tension and its parallel bond in shear
    assert_eq!(&ints("contact_bond_break_mode")[..4], &[1, 0, 1, 0]);
    assert_eq!(&ints("parallel_bond_break_mode")[..4], &[0, 0, 2, 0]);
    let pair = ints("pair");
    assert!(pair.iter().zip(&sys.bonds).all(|(p, b)| *p == b.pair));
    assert!(pair.iter().any(|&p| p != 0), "mixed pairs expected");
    // nothing beyond the last block
    assert_eq!(lines.len(), lines.iter().rposition(|l| !l.is_empty()).unwrap() + 1);
}

/// ~88k particles, the size of the paper's 30 x 6 mm beam: both pictures and the VTK files are
/// written and the crack is drawn at this size (their speed is measured by `benches/render.rs`,
/// not here).
#[test]
fn render_88k_particles_draws_the_crack() {
    let r = 24.3e-6;
    let (cols, rows) = fit_box(30e-3, 6e-3, r);
    let mut sys = system(cols, rows, r);
    let n = sys.particles.len();
    assert!((80_000..100_000).contains(&n), "{n} particles");
    let b = sys.bounds();
    let view = View::fit(&sys);
    let dir = out_dir("88k");
    render::specimen_png_in_view(&sys, &view, &dir.join("specimen.png"), &format!("specimen, {n} particles")).unwrap();
    // a wavy crack from the bottom to 70 % of the height, slightly left of the loading roller
    let (x0, h) = (b[0] + 0.47 * (b[2] - b[0]), b[3] - b[1]);
    let events = crack(&mut sys, |y| x0 + 0.04 * h * (y / (0.1 * h)).sin(), b[1] + 0.7 * h, b[1] + 0.4 * h, 0.5 * r);
    render::crack_png_in_view(&sys, &events, &view, &dir.join("crack.png"), &format!("crack pattern, {} breaks", events.len())).unwrap();
    vtk::write_particles_vtk(&sys, &dir.join("particles.vtk")).unwrap();
    vtk::write_bonds_vtk(&sys, &events, &dir.join("bonds.vtk")).unwrap();
    // every particle and every bond is in the VTK files
    let text = std::fs::read_to_string(dir.join("particles.vtk")).unwrap();
    assert!(text.contains(&format!("POINTS {n} ")), "particles.vtk lacks its {n} points");
    let text = std::fs::read_to_string(dir.join("bonds.vtk")).unwrap();
    assert!(
        text.contains(&format!("LINES {} ", sys.bonds.len())),
        "bonds.vtk lacks its {} bonds",
        sys.bonds.len()
    );
    let img = load(&dir.join("crack.png"));
    assert_eq!(img.width(), render::DEFAULT_WIDTH_PX);
    // a 4x enlarged crop around the crack, to look at
    let (cx, cy) = view.to_px(x0, b[1] + 0.35 * h);
    let crop = image::imageops::crop_imm(&img, (cx as u32).saturating_sub(120), (cy as u32).saturating_sub(220), 240, 440).to_image();
    image::imageops::resize(&crop, 960, 1760, image::imageops::FilterType::Nearest)
        .save(dir.join("crack_crop_x4.png"))
        .unwrap();
    assert!(count(&img, render::BREAK_PB_TENSILE) > 1000);
}

/// `specimen --vtk` writes the specimen as built: every particle a point, every bond an intact line.
#[test]
fn specimen_command_writes_vtk_of_the_built_specimen() {
    let dir = out_dir("specimen-vtk");
    let _ = std::fs::remove_dir_all(&dir);
    let st = crate::common::gpu_dem_out(
        &[
            "specimen",
            "--scene",
            "coX90wc10",
            "--resolution",
            "coarse",
            "--shape",
            "compression",
            "--vtk",
            "--quiet",
        ],
        &dir,
    );
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let stats: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("specimen.json")).unwrap()).unwrap();
    let (n, nb) = (stats["particles"].as_u64().unwrap(), stats["bonds"].as_u64().unwrap());
    assert!(n > 100 && nb > n, "{n} particles, {nb} bonds");
    let p = std::fs::read_to_string(dir.join("particles.vtk")).unwrap();
    assert!(p.lines().any(|l| l == format!("POINTS {n} double")), "particles.vtk: no POINTS {n}");
    let b = std::fs::read_to_string(dir.join("bonds.vtk")).unwrap();
    let lines: Vec<&str> = b.lines().collect();
    let at = lines.iter().position(|l| l.starts_with("LINES ")).expect("a LINES block");
    assert_eq!(lines[at], format!("LINES {nb} {}", 3 * nb));
    // every bond intact: state 0 (bit 1 a broken contact bond, bit 2 a broken parallel bond)
    let s = lines.iter().position(|l| l.starts_with("SCALARS state ")).expect("a state block");
    let states = &lines[s + 2..s + 2 + nb as usize];
    assert!(states.iter().all(|v| *v == "0"), "a bond of a new specimen is not intact");
    // a flag with nothing to do for a specimen is refused, and nothing is written
    let _ = std::fs::remove_dir_all(&dir);
    let st = crate::common::gpu_dem_out(
        &["specimen", "--scene", "coX90wc10", "--resolution", "coarse", "--crack-bonds", "parallel"],
        &dir,
    );
    let e = String::from_utf8_lossy(&st.stderr);
    assert!(!st.status.success() && e.contains("--crack-bonds: not a `specimen` flag"), "{e}");
    assert!(!dir.exists(), "specimen --crack-bonds wrote {}", dir.display());
}

/// A run whose stderr is not a terminal (here a pipe) prints plain progress lines at the
/// `--log-every` interval, and none with 0 or `--quiet`; a bad interval is refused by name
/// before anything runs.
#[test]
fn progress_lines_when_stderr_is_not_a_terminal() {
    let dir = out_dir("progress-lines");
    let _ = std::fs::remove_dir_all(&dir);
    let run = |extra: &[&str]| {
        let base = ["compression", "--scene", "coX100", "--resolution", "coarse", "--backend", "cpu"];
        let o = crate::common::gpu_dem_out(&[&base[..], &["--set", "compression.max_strain=0.002"], extra].concat(), &dir);
        (o.status.success(), String::from_utf8_lossy(&o.stderr).to_string())
    };
    let loading_lines = |e: &str| e.lines().filter(|l| l.contains(" steps, travel ") && l.contains(" broken bonds")).count();
    let (ok, e) = run(&["--log-every", "0.000001"]);
    assert!(ok, "{e}");
    assert!(e.lines().any(|l| l.contains("specimen genesis (coarse resolution, seed 1)")), "{e}");
    assert!(e.lines().any(|l| l.contains("specimen built: ") && l.contains(" bonds")), "{e}");
    // one line per sample at this interval, and the stop
    let curve = std::fs::read_to_string(dir.join("curve.csv")).unwrap();
    let samples = curve.lines().count() - 2; // header and sample 0
    assert!(
        samples > 5 && loading_lines(&e) >= samples / 2,
        "{} lines for {samples} samples: {e}",
        loading_lines(&e)
    );
    assert!(
        e.lines()
            .any(|l| l.contains("compression coX100: stopped at ") && l.contains("(the travel cap)")),
        "{e}"
    );
    for quiet in [&["--log-every", "0"][..], &["--log-every", "0.000001", "--quiet"][..]] {
        let (ok, e) = run(quiet);
        assert!(ok, "{e}");
        assert_eq!(loading_lines(&e), 0, "{quiet:?}: {e}");
        assert!(!e.contains("specimen genesis"), "{quiet:?}: {e}");
    }
    let _ = std::fs::remove_dir_all(&dir);
    for bad in ["-1", "nan", "inf"] {
        let flag = format!("--log-every={bad}");
        let (ok, e) = run(&[&flag]);
        assert!(!ok && e.contains("--log-every: must be a number of seconds >= 0"), "{bad}: {e}");
        assert!(!dir.exists(), "--log-every {bad} wrote {}", dir.display());
    }
}

/// The crack frame reaches out from the frame before loading towards the end's particles, by
/// at most the test's travel on each side: a sagging beam is framed whole, a falling fragment
/// stretches the frame by the travel and no more, and a run with no reach keeps its frame.
#[test]
fn crack_frame_reaches_the_end_particles_by_at_most_the_travel() {
    let initial = [-0.016, -0.001, 0.016, 0.008];
    // a beam that sagged 1.2 mm below the supports and swung its corners 0.4 mm out
    let sagged = [-0.0164, -0.0022, 0.0164, 0.007];
    assert_eq!(render::crack_frame(initial, sagged, 0.0025), sagged_union(initial, sagged));
    // a fragment fallen 1 m: the frame goes down by the travel only
    let fallen = [-0.015, -1.0, 0.015, 0.007];
    let f = render::crack_frame(initial, fallen, 0.0025);
    assert_eq!(f, [initial[0], initial[1] - 0.0025, initial[2], initial[3]]);
    // no reach (compression), no particles, a NaN travel: the frame before loading
    assert_eq!(render::crack_frame(initial, sagged, 0.0), initial);
    let none = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    assert_eq!(render::crack_frame(initial, none, 0.0025), initial);
    assert_eq!(render::crack_frame(initial, sagged, f64::NAN), initial);
    // particles inside the frame before loading leave it as it was
    assert_eq!(render::crack_frame(initial, [-0.01, 0.0, 0.01, 0.006], 0.0025), initial);
}

fn sagged_union(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [a[0].min(b[0]), a[1].min(b[1]), a[2].max(b[2]), a[3].max(b[3])]
}

/// A beam driven well past its failure sags below its support rollers, whose bottom was the
/// frame before loading; the end crack picture (written as `gpu-dem bending` writes it) shows
/// its lowest particle with plot background below it, and every particle at the end lies in
/// the view. The 12 x 3 mm coarse CoX100 beam of the small test configuration breaks at about
/// 1.1 mm; a force drop is not allowed to end it before its 2.2 mm travel cap, where its halves
/// hang about 1.2 mm below the rollers' bottom (rollers of 0.5 mm radius).
#[test]
fn crack_end_png_shows_a_beam_sagged_below_its_supports() {
    use gpu_dem::lab::job::{self, Test};
    let mut sets = gpu_dem::calibrate::eval::small_specimen_sets();
    sets.extend(["bending.max_deflection_m=2.2e-3".to_string(), "bending.drop_hold_m=2.1e-3".to_string()]);
    let ls = gpu_dem::scene::load_scene("coX100", &sets, None).unwrap();
    let jo = job::run_job(
        &ls,
        Test::Bending,
        gpu_dem::scene::Resolution::Coarse,
        1,
        &crate::common::one_thread_solver,
        true,
    )
    .unwrap();
    let run = &jo.run;
    assert_eq!(run.stop, gpu_dem::lab::StopReason::DisplacementCap);
    let travel = run.curve.last().unwrap().travel_m;
    let end = run.end_system.bounds();
    let init = run.initial_bounds;
    // the case the frame is for: the beam ended well below the frame before loading
    assert!(end[1] < init[1] - 0.5e-3, "end bottom {} m, frame before loading {} m", end[1], init[1]);
    let view = gpu_dem::cli::crack_view(Test::Bending, run);
    let rect = view.plot_rect();
    let inside = |x: f64, y: f64| {
        let (px, py) = view.to_px(x, y);
        px > rect[0] as f64 + 1.0 && px < rect[2] as f64 - 1.0 && py > rect[1] as f64 + 1.0 && py < rect[3] as f64 - 1.0
    };
    assert!(inside(end[0], end[1]) && inside(end[2], end[3]), "end bounds {end:?} outside the view {view:?}");
    // and no lower than the roller's travel (with the picture's margins) below the frame before loading
    let size = (init[2] - init[0]).max(init[3] - init[1]) + 2.0 * travel;
    assert!(view.ymin_m > init[1] - travel - 0.1 * size, "view bottom {} m", view.ymin_m);
    let dir = out_dir("sagged-beam");
    gpu_dem::cli::write_pictures(&dir, &ls, Test::Bending, &jo, false, render::CrackBonds::default()).unwrap();
    let img = load(&dir.join("crack_end.png"));
    assert_eq!((img.width(), img.height()), (view.width_px, view.height_px));
    let p = &run.end_system.particles;
    let low = (0..p.len()).min_by(|&a, &b| (p.y[a] - p.radius[a]).total_cmp(&(p.y[b] - p.radius[b]))).unwrap();
    let (cx, cy) = view.to_px(p.x[low], p.y[low]);
    assert_ne!(img.get_pixel(cx as u32, cy as u32).0, render::PLOT_BACKGROUND, "lowest particle not drawn");
    // below the lowest particle's bottom edge, down to the plot area's bottom: background only
    let (_, bottom) = view.to_px(p.x[low], end[1]);
    let (x0, _) = view.to_px(end[0], 0.0);
    let (x1, _) = view.to_px(end[2], 0.0);
    let below = ((bottom + 2.0) as u32..rect[3] - 1).count();
    assert!(below >= 5, "{below} rows of margin below the beam");
    for y in (bottom + 2.0) as u32..rect[3] - 1 {
        for x in (x0.max(rect[0] as f64 + 1.0)) as u32..(x1.min(rect[2] as f64 - 1.0)) as u32 {
            assert_eq!(img.get_pixel(x, y).0, render::PLOT_BACKGROUND, "pixel ({x}, {y}) below the beam's bottom");
        }
    }
}
