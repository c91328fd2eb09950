//! Headless, offscreen PNG pictures of a specimen: CPU rasterisation into an RGB buffer (no window,
//! no GPU), text and legend through `plotters` with the bundled DejaVu Sans font, PNG encoded in
//! memory and written with [`crate::report::write_atomic`].
//!
//! * [`specimen_png`]: particles as filled disks coloured by material, walls, legend with the
//!   particle counts per kind, title and a scale bar in mm.
//! * [`crack_png`]: the "crack-pattern image": particles in muted material colours and every broken
//!   bond drawn between the two particle centres at their current positions (a stub where a fragment
//!   has been thrown far off, [`BREAK_MAX_STRETCH`]); colour by break mode
//!   (red = tensile, blue = shear), shape and shade by bond part (parallel bond = thick segment in
//!   the bright shade, contact bond = a larger dot at the midpoint in the dark shade, drawn under
//!   the segments so a pair with both bonds broken shows a bright bar on a dark dot).
//!
//! Both fit the bounding box of particles and walls with a margin into [`DEFAULT_WIDTH_PX`] x
//! [`DEFAULT_MAX_HEIGHT_PX`], aspect preserved (y up). Use [`View`] with the `*_in_view` variants
//! to give several snapshots (peak, end) exactly the same framing.
//!
//! Particles and bonds are drawn without anti-aliasing, so every drawn pixel carries exactly one of
//! the named colours below (the tests rely on that); only text is anti-aliased.

use crate::material::Kind;
use crate::physics::BreakMode;
use crate::state::{BondPart, BreakEvent, System, WallShape};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// Image width of the default view, px (a 30 x 6 mm beam of ~88k particles gets ~2.4 px radii).
pub const DEFAULT_WIDTH_PX: u32 = 3000;
/// The default view's image is at most this tall, px (the plot area shrinks to fit).
pub const DEFAULT_MAX_HEIGHT_PX: u32 = 2400;
/// Margin around the plot area, px.
pub const MARGIN_PX: u32 = 30;
/// Extra space around the bounding box of particles and walls, as a fraction of its larger side.
pub const VIEW_PAD_FRACTION: f64 = 0.03;

/// Background of the whole image.
pub const BACKGROUND: [u8; 3] = [255, 255, 255];
/// Background of the plot area (slightly off-white so the specimen outline reads).
pub const PLOT_BACKGROUND: [u8; 3] = [250, 250, 250];
/// Text, scale bar and frame.
pub const TEXT_COLOUR: [u8; 3] = [20, 20, 20];

/// Material colours of the specimen picture, indexed by `Kind as usize` (Co, WC, Ni).
pub const KIND_COLOURS: [[u8; 3]; 3] = [
    [140, 148, 160], // Co: steel grey
    [230, 159, 0],   // WC: amber
    [0, 158, 115],   // Ni: bluish green
];
/// Muted (lightened) material colours of the crack picture, indexed by `Kind as usize`.
pub const KIND_COLOURS_MUTED: [[u8; 3]; 3] = [
    [200, 205, 213], // Co
    [247, 222, 166], // WC
    [166, 222, 207], // Ni
];
/// Outline of disks when they are large enough on screen ([`OUTLINE_MIN_RADIUS_PX`]).
pub const DISK_OUTLINE_DARKEN: f64 = 0.75;
/// Disks at least this large (radius, px) get a darker outline of 1 px.
pub const OUTLINE_MIN_RADIUS_PX: f64 = 6.0;

/// Line walls and roller outlines.
pub const WALL_COLOUR: [u8; 3] = [40, 40, 40];
/// Roller (circle wall) fill.
pub const ROLLER_FILL: [u8; 3] = [200, 200, 205];
/// Wall line width, px.
pub const WALL_WIDTH_PX: f64 = 4.0;

/// Broken parallel bond, tensile: thick segment, bright red.
pub const BREAK_PB_TENSILE: [u8; 3] = [235, 30, 30];
/// Broken contact bond, tensile: dot, dark red.
pub const BREAK_CB_TENSILE: [u8; 3] = [140, 0, 0];
/// Broken parallel bond, shear: thick segment, bright blue.
pub const BREAK_PB_SHEAR: [u8; 3] = [30, 110, 255];
/// Broken contact bond, shear: dot, dark blue.
pub const BREAK_CB_SHEAR: [u8; 3] = [0, 30, 140];
/// A bond marked broken in the system without a matching break event (mode unknown).
pub const BREAK_UNKNOWN: [u8; 3] = [90, 90, 90];
/// Width of a broken-bond segment, px (at least; grows with the particle size on screen).
pub const BREAK_LINE_WIDTH_PX: f64 = 3.0;
/// Broken-bond segments shorter than this on screen are lengthened about their midpoint, px.
pub const BREAK_MIN_SEGMENT_PX: f64 = 6.0;
/// A broken bond whose particles are now farther apart than this many times the sum of their
/// radii (a fragment thrown off) is drawn as a stub, not across the picture: see [`crack_png_in_view`].
/// Large enough that the bonds across an opening crack (a gap of a few particles in a broken
/// bending beam) still bridge it.
pub const BREAK_MAX_STRETCH: f64 = 8.0;
/// Radius of a broken-contact-bond dot, px (at least; grows with the particle size on screen;
/// always larger than half the segment width so it stays visible under a segment).
pub const BREAK_DOT_RADIUS_PX: f64 = 3.5;

/// Registers the bundled DejaVu Sans as plotters' "sans-serif" font (once per process).
pub fn ensure_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, include_bytes!("../assets/DejaVuSans.ttf"));
    });
}

/// The framing of a picture: which rectangle of the plane (m) maps to which pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Region of the plane shown in the plot area, m.
    pub xmin_m: f64,
    pub ymin_m: f64,
    pub xmax_m: f64,
    pub ymax_m: f64,
    /// Whole image, px.
    pub width_px: u32,
    pub height_px: u32,
    /// Plot area (top-left corner and size), px.
    pub plot_left_px: u32,
    pub plot_top_px: u32,
    pub plot_width_px: u32,
    pub plot_height_px: u32,
    /// Scale, px per m.
    pub px_per_m: f64,
    /// Font size of legend text, px (the title is 1.25 times larger).
    pub font_px: u32,
}

/// Number of text rows of the legend band below the plot.
const LEGEND_ROWS: u32 = 3;

impl View {
    /// The default view of a system: particles and walls, [`DEFAULT_WIDTH_PX`] wide.
    pub fn fit(sys: &System) -> View {
        View::fit_size(sys, DEFAULT_WIDTH_PX, DEFAULT_MAX_HEIGHT_PX)
    }

    /// Fits particles and walls into an image `width_px` wide and at most `max_height_px` tall.
    pub fn fit_size(sys: &System, width_px: u32, max_height_px: u32) -> View {
        View::from_box(scene_bounds(sys), width_px, max_height_px)
    }

    /// Shows the rectangle `[xmin, ymin, xmax, ymax]` (m, padded by [`VIEW_PAD_FRACTION`]) in an
    /// image `width_px` wide and at most `max_height_px` tall.
    pub fn from_box(b: [f64; 4], width_px: u32, max_height_px: u32) -> View {
        let width_px = width_px.max(320);
        let font_px = (width_px / 100).clamp(14, 40);
        let title_band = font_px * 2 + font_px / 2;
        let legend_band = LEGEND_ROWS * row_height(font_px) + font_px / 2;
        let mut b = if b.iter().all(|v| v.is_finite()) && b[2] > b[0] && b[3] > b[1] {
            b
        } else {
            [0.0, 0.0, 1e-3, 1e-3]
        };
        let pad = VIEW_PAD_FRACTION * (b[2] - b[0]).max(b[3] - b[1]);
        b = [b[0] - pad, b[1] - pad, b[2] + pad, b[3] + pad];
        let (bw, bh) = (b[2] - b[0], b[3] - b[1]);
        let avail_w = (width_px - 2 * MARGIN_PX) as f64;
        let fixed_h = title_band + legend_band + 2 * MARGIN_PX;
        let avail_h = (max_height_px.max(fixed_h + 50) - fixed_h) as f64;
        let s = (avail_w / bw).min(avail_h / bh);
        let plot_w = ((bw * s).round() as u32).clamp(1, width_px - 2 * MARGIN_PX);
        let plot_h = ((bh * s).round() as u32).max(1);
        // centre the shown region horizontally when the plot is narrower than the image
        let extra_m = (avail_w - plot_w as f64) / s;
        let (xmin, xmax) = (b[0] - 0.5 * extra_m, b[2] + 0.5 * extra_m);
        View {
            xmin_m: xmin,
            ymin_m: b[1],
            xmax_m: xmax,
            ymax_m: b[1] + plot_h as f64 / s,
            width_px,
            height_px: plot_h + fixed_h,
            plot_left_px: MARGIN_PX,
            plot_top_px: title_band + MARGIN_PX,
            plot_width_px: width_px - 2 * MARGIN_PX,
            plot_height_px: plot_h,
            px_per_m: s,
            font_px,
        }
    }

    /// Pixel coordinates (x right, y down, continuous) of a point of the plane (m).
    #[inline]
    pub fn to_px(&self, x_m: f64, y_m: f64) -> (f64, f64) {
        (
            self.plot_left_px as f64 + (x_m - self.xmin_m) * self.px_per_m,
            (self.plot_top_px + self.plot_height_px) as f64 - (y_m - self.ymin_m) * self.px_per_m,
        )
    }

    /// Plot-area rectangle `[x0, y0, x1, y1)` in px.
    pub fn plot_rect(&self) -> [u32; 4] {
        [
            self.plot_left_px,
            self.plot_top_px,
            self.plot_left_px + self.plot_width_px,
            self.plot_top_px + self.plot_height_px,
        ]
    }

    /// Top of the legend band, px.
    pub fn legend_top_px(&self) -> u32 {
        self.plot_top_px + self.plot_height_px + MARGIN_PX / 2
    }
}

fn row_height(font_px: u32) -> u32 {
    font_px * 8 / 5
}

/// The frame of a test's crack pictures: `initial` (the specimen and walls before loading, m)
/// with each side moved out to `end` (the particles' bounds at the end), but by at most `reach`
/// (m). In bending `reach` is the loading roller's travel: a beam that sags below its supports,
/// or whose halves swing their outer corners out, stays whole in the picture, while a fragment
/// thrown or falling away cannot stretch the frame by more than the test moved. `reach` 0 (or
/// a non-finite `end`, as for a specimen with no particles) gives `initial`.
pub fn crack_frame(initial: [f64; 4], end: [f64; 4], reach: f64) -> [f64; 4] {
    let r = if reach.is_finite() { reach.max(0.0) } else { 0.0 };
    let lower = |b: f64, e: f64| if e.is_finite() { b.min(e.max(b - r)) } else { b };
    let upper = |b: f64, e: f64| if e.is_finite() { b.max(e.min(b + r)) } else { b };
    [
        lower(initial[0], end[0]),
        lower(initial[1], end[1]),
        upper(initial[2], end[2]),
        upper(initial[3], end[3]),
    ]
}

/// Bounding box of particles (with radii) and walls: rollers entirely, line walls by their anchor
/// point when it lies near the particles (lines are infinite and get clipped to the view).
pub fn scene_bounds(sys: &System) -> [f64; 4] {
    let mut b = if sys.particles.is_empty() {
        [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY]
    } else {
        sys.bounds()
    };
    let near = if b[0].is_finite() {
        let r = 0.5 * (b[2] - b[0]).max(b[3] - b[1]);
        [b[0] - r, b[1] - r, b[2] + r, b[3] + r]
    } else {
        [f64::NEG_INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::INFINITY]
    };
    for w in &sys.walls {
        match w.shape {
            WallShape::Circle { cx, cy, radius } => {
                b = [b[0].min(cx - radius), b[1].min(cy - radius), b[2].max(cx + radius), b[3].max(cy + radius)];
            }
            WallShape::Line { px, py, .. } => {
                if px >= near[0] && px <= near[2] && py >= near[1] && py <= near[3] {
                    b = [b[0].min(px), b[1].min(py), b[2].max(px), b[3].max(py)];
                }
            }
        }
    }
    b
}

/// An RGB8 raster with a clip rectangle.
struct Canvas {
    w: u32,
    h: u32,
    buf: Vec<u8>,
    clip: [i64; 4],
}

impl Canvas {
    fn new(w: u32, h: u32, bg: [u8; 3]) -> Canvas {
        let mut buf = Vec::with_capacity((w * h * 3) as usize);
        for _ in 0..(w as usize * h as usize) {
            buf.extend_from_slice(&bg);
        }
        Canvas {
            w,
            h,
            buf,
            clip: [0, 0, w as i64, h as i64],
        }
    }

    #[inline]
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= self.clip[0] && x < self.clip[2] && y >= self.clip[1] && y < self.clip[3] {
            let k = (y as usize * self.w as usize + x as usize) * 3;
            self.buf[k..k + 3].copy_from_slice(&c);
        }
    }

    fn fill_rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0.max(self.clip[1])..y1.min(self.clip[3]) {
            for x in x0.max(self.clip[0])..x1.min(self.clip[2]) {
                self.put(x, y, c);
            }
        }
    }

    /// Pixels whose centre lies within `r` of (cx, cy); at least the pixel containing the centre.
    fn fill_disk(&mut self, cx: f64, cy: f64, r: f64, c: [u8; 3]) {
        self.disk_band(cx, cy, r, -1.0, c);
    }

    /// Pixels whose centre lies at distance in (r_in, r] from (cx, cy).
    fn disk_band(&mut self, cx: f64, cy: f64, r: f64, r_in: f64, c: [u8; 3]) {
        if r < 0.5 {
            if r_in < 0.0 {
                self.put(cx.floor() as i64, cy.floor() as i64, c);
            }
            return;
        }
        let (r2, ri2) = (r * r, if r_in > 0.0 { r_in * r_in } else { -1.0 });
        let y0 = ((cy - r - 0.5).floor() as i64).max(self.clip[1]);
        let y1 = ((cy + r + 0.5).ceil() as i64).min(self.clip[3] - 1);
        for y in y0..=y1 {
            let dy = y as f64 + 0.5 - cy;
            let rem = r2 - dy * dy;
            if rem < 0.0 {
                continue;
            }
            let half = rem.sqrt();
            let xa = ((cx - half - 0.5).ceil() as i64).max(self.clip[0]);
            let xb = ((cx + half - 0.5).floor() as i64).min(self.clip[2] - 1);
            for x in xa..=xb {
                if ri2 > 0.0 {
                    let dx = x as f64 + 0.5 - cx;
                    if dx * dx + dy * dy <= ri2 {
                        continue;
                    }
                }
                self.put(x, y, c);
            }
        }
    }

    /// A segment of width `width` with round caps.
    fn thick_line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, width: f64, c: [u8; 3]) {
        let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
        if !len.is_finite() {
            return;
        }
        // long lines in short pieces keep the scanned boxes small
        let pieces = (len / 32.0).ceil().max(1.0) as usize;
        if pieces > 1 {
            for k in 0..pieces {
                let (ta, tb) = (k as f64 / pieces as f64, (k + 1) as f64 / pieces as f64);
                let (ax, ay) = (x0 + (x1 - x0) * ta, y0 + (y1 - y0) * ta);
                let (bx, by) = (x0 + (x1 - x0) * tb, y0 + (y1 - y0) * tb);
                self.capsule(ax, ay, bx, by, 0.5 * width, c);
            }
        } else {
            self.capsule(x0, y0, x1, y1, 0.5 * width, c);
        }
    }

    fn capsule(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, hw: f64, c: [u8; 3]) {
        let hw = hw.max(0.5);
        let xa = (((x0.min(x1)) - hw).floor() as i64).max(self.clip[0]);
        let xb = (((x0.max(x1)) + hw).ceil() as i64).min(self.clip[2] - 1);
        let ya = (((y0.min(y1)) - hw).floor() as i64).max(self.clip[1]);
        let yb = (((y0.max(y1)) + hw).ceil() as i64).min(self.clip[3] - 1);
        let (dx, dy) = (x1 - x0, y1 - y0);
        let l2 = dx * dx + dy * dy;
        let hw2 = hw * hw;
        for y in ya..=yb {
            for x in xa..=xb {
                let (px, py) = (x as f64 + 0.5 - x0, y as f64 + 0.5 - y0);
                let t = if l2 > 0.0 { ((px * dx + py * dy) / l2).clamp(0.0, 1.0) } else { 0.0 };
                let (ex, ey) = (px - t * dx, py - t * dy);
                if ex * ex + ey * ey <= hw2 {
                    self.put(x, y, c);
                }
            }
        }
    }
}

fn darken(c: [u8; 3], f: f64) -> [u8; 3] {
    [(c[0] as f64 * f) as u8, (c[1] as f64 * f) as u8, (c[2] as f64 * f) as u8]
}

fn rgb(c: [u8; 3]) -> RGBColor {
    RGBColor(c[0], c[1], c[2])
}

/// Mean particle radius on screen, px.
fn mean_radius_px(sys: &System, view: &View) -> f64 {
    let p = &sys.particles;
    if p.is_empty() {
        return 1.0;
    }
    p.radius.iter().sum::<f64>() / p.len() as f64 * view.px_per_m
}

/// Draws background, plot area, particles (in `colours` by kind) and walls.
fn draw_scene(sys: &System, view: &View, colours: &[[u8; 3]; 3]) -> Canvas {
    let mut cv = Canvas::new(view.width_px, view.height_px, BACKGROUND);
    let r = view.plot_rect();
    cv.fill_rect(r[0] as i64, r[1] as i64, r[2] as i64, r[3] as i64, PLOT_BACKGROUND);
    cv.clip = [r[0] as i64, r[1] as i64, r[2] as i64, r[3] as i64];
    let p = &sys.particles;
    for i in 0..p.len() {
        let (cx, cy) = view.to_px(p.x[i], p.y[i]);
        let rp = p.radius[i] * view.px_per_m;
        if !(cx.is_finite() && cy.is_finite() && rp.is_finite()) {
            continue;
        }
        if cx + rp < r[0] as f64 || cx - rp > r[2] as f64 || cy + rp < r[1] as f64 || cy - rp > r[3] as f64 {
            continue;
        }
        let c = colours[(p.kind[i] as usize).min(2)];
        if rp >= OUTLINE_MIN_RADIUS_PX {
            cv.disk_band(cx, cy, rp, -1.0, darken(c, DISK_OUTLINE_DARKEN));
            cv.fill_disk(cx, cy, rp - 1.0, c);
        } else {
            cv.fill_disk(cx, cy, rp, c);
        }
    }
    for w in &sys.walls {
        match w.shape {
            WallShape::Circle { cx, cy, radius } => {
                let (x, y) = view.to_px(cx, cy);
                let rp = radius * view.px_per_m;
                cv.fill_disk(x, y, rp, ROLLER_FILL);
                cv.disk_band(x, y, rp, rp - WALL_WIDTH_PX, WALL_COLOUR);
            }
            WallShape::Line { px, py, nx, ny } => {
                if let Some((a, b)) = clip_line(view, px, py, -ny, nx) {
                    let (x0, y0) = view.to_px(a.0, a.1);
                    let (x1, y1) = view.to_px(b.0, b.1);
                    cv.thick_line(x0, y0, x1, y1, WALL_WIDTH_PX, WALL_COLOUR);
                }
            }
        }
    }
    cv
}

/// The part of the infinite line through (px, py) along (dx, dy) inside the view, m.
fn clip_line(view: &View, px: f64, py: f64, dx: f64, dy: f64) -> Option<((f64, f64), (f64, f64))> {
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for (p, d, lo, hi) in [(px, dx, view.xmin_m, view.xmax_m), (py, dy, view.ymin_m, view.ymax_m)] {
        if d.abs() < 1e-300 {
            if p < lo || p > hi {
                return None;
            }
        } else {
            let (a, b) = ((lo - p) / d, (hi - p) / d);
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
    }
    if !(t0.is_finite() && t1.is_finite()) || t0 > t1 {
        return None;
    }
    Some(((px + t0 * dx, py + t0 * dy), (px + t1 * dx, py + t1 * dy)))
}

/// A "nice" scale-bar length (1, 2 or 5 times a power of ten, mm) of at most `max_mm`.
fn nice_length_mm(max_mm: f64) -> f64 {
    if !(max_mm > 0.0 && max_mm.is_finite()) {
        return 1.0;
    }
    let e = 10f64.powf(max_mm.log10().floor());
    for m in [5.0, 2.0, 1.0] {
        if m * e <= max_mm {
            return m * e;
        }
    }
    e
}

fn format_mm(l: f64) -> String {
    let s = format!("{l:.6}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    format!("{s} mm")
}

/// One legend entry: a swatch and a text.
enum Swatch {
    Disk([u8; 3]),
    Line([u8; 3]),
    Dot([u8; 3]),
    None,
}

/// Draws title, legend rows and the scale bar onto the canvas, then encodes it as PNG.
fn annotate_and_encode(mut cv: Canvas, view: &View, title: &str, info: &str, rows: &[Vec<(Swatch, String)>]) -> std::io::Result<Vec<u8>> {
    ensure_font();
    let (w, h) = (cv.w, cv.h);
    let font = view.font_px as f64;
    let rh = row_height(view.font_px) as i32;
    let fg = rgb(TEXT_COLOUR);
    {
        let root = BitMapBackend::with_buffer(&mut cv.buf, (w, h)).into_drawing_area();
        let err = |e: DrawingAreaErrorKind<_>| std::io::Error::other(format!("drawing: {e:?}"));
        let title_style = TextStyle::from(("sans-serif", font * 1.25).into_font()).color(&fg);
        let text_style = TextStyle::from(("sans-serif", font).into_font()).color(&fg);
        root.draw(&Text::new(title.to_string(), (MARGIN_PX as i32, (font * 0.6) as i32), title_style.clone()))
            .map_err(err)?;
        if !info.is_empty() {
            // the info line right of the title, in a smaller font where the two would meet, and
            // left out where even that does not fit (the title is the picture's name)
            let (tw, _) = root.estimate_text_size(title, &title_style).map_err(err)?;
            let room = w as f64 - 2.0 * MARGIN_PX as f64 - tw as f64 - 2.0 * font;
            let (iw, _) = root.estimate_text_size(info, &text_style).map_err(err)?;
            let shrink = if iw as f64 <= room { 1.0 } else { room / iw as f64 };
            if shrink >= 0.6 {
                let s = TextStyle::from(("sans-serif", font * shrink).into_font())
                    .color(&fg)
                    .pos(Pos::new(HPos::Right, VPos::Top));
                root.draw(&Text::new(info.to_string(), ((w - MARGIN_PX) as i32, (font * 0.8) as i32), s))
                    .map_err(err)?;
            }
        }
        // frame around the plot area
        let r = view.plot_rect();
        root.draw(&Rectangle::new(
            [(r[0] as i32 - 1, r[1] as i32 - 1), (r[2] as i32, r[3] as i32)],
            fg.stroke_width(1),
        ))
        .map_err(err)?;

        // scale bar, right end of the first legend row
        let top = view.legend_top_px() as i32;
        let mm_px = view.px_per_m * 1e-3;
        let l_mm = nice_length_mm(0.2 * view.plot_width_px as f64 / mm_px);
        let bar = (l_mm * mm_px).round().max(1.0) as i32;
        let label = format_mm(l_mm);
        let (lw, _) = root.estimate_text_size(&label, &text_style).map_err(err)?;
        let x1 = (w - MARGIN_PX) as i32;
        let x0 = x1 - bar;
        let yb = top + rh / 2;
        let th = (font / 4.0).max(3.0) as i32;
        root.draw(&Rectangle::new([(x0, yb - th / 2), (x1, yb + th / 2 + 1)], fg.filled()))
            .map_err(err)?;
        for x in [x0, x1 - 2] {
            root.draw(&Rectangle::new([(x, yb - th * 2), (x + 2, yb + th * 2)], fg.filled())).map_err(err)?;
        }
        let ts = text_style.pos(Pos::new(HPos::Right, VPos::Center));
        root.draw(&Text::new(label, (x0 - (font * 0.6) as i32, yb), ts)).map_err(err)?;
        let row_limit = [x0 - lw as i32 - (font * 1.5) as i32, x1, x1];

        // legend rows, flowing into the next row when an entry does not fit
        let sw = (font * 1.6) as i32;
        let gap = (font * 1.4) as i32;
        let mut row = 0usize;
        for entries in rows {
            let mut x = MARGIN_PX as i32;
            for (swatch, text) in entries {
                let (tw, _) = root.estimate_text_size(text, &text_style).map_err(err)?;
                let need = match swatch {
                    Swatch::None => tw as i32,
                    _ => sw + (font * 0.4) as i32 + tw as i32,
                };
                if x > MARGIN_PX as i32 && x + need > row_limit[row.min(2)] {
                    row += 1;
                    x = MARGIN_PX as i32;
                }
                if row >= LEGEND_ROWS as usize {
                    break;
                }
                let yc = top + row as i32 * rh + rh / 2;
                match swatch {
                    Swatch::Disk(c) => {
                        let rad = (font * 0.45) as i32;
                        root.draw(&Circle::new((x + sw / 2, yc), rad, rgb(*c).filled())).map_err(err)?;
                    }
                    Swatch::Line(c) => {
                        let hh = ((font * 0.12) as i32).max(2);
                        root.draw(&Rectangle::new([(x, yc - hh), (x + sw, yc + hh + 1)], rgb(*c).filled()))
                            .map_err(err)?;
                    }
                    Swatch::Dot(c) => {
                        let rad = ((font * 0.3) as i32).max(4);
                        root.draw(&Circle::new((x + sw / 2, yc), rad, rgb(*c).filled())).map_err(err)?;
                    }
                    Swatch::None => {}
                }
                let tx = match swatch {
                    Swatch::None => x,
                    _ => x + sw + (font * 0.4) as i32,
                };
                root.draw(&Text::new(text.clone(), (tx, yc), text_style.pos(Pos::new(HPos::Left, VPos::Center))))
                    .map_err(err)?;
                x += need + gap;
            }
            row += 1;
            if row >= LEGEND_ROWS as usize {
                break;
            }
        }
        root.present().map_err(err)?;
    }
    encode_png(&cv.buf, w, h)
}

/// Encodes an RGB8 buffer as PNG in memory (fast compression).
pub fn encode_png(rgb8: &[u8], w: u32, h: u32) -> std::io::Result<Vec<u8>> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    use image::ImageEncoder;
    let mut out = Vec::new();
    PngEncoder::new_with_quality(&mut out, CompressionType::Fast, FilterType::Adaptive)
        .write_image(rgb8, w, h, image::ExtendedColorType::Rgb8)
        .map_err(std::io::Error::other)?;
    Ok(out)
}

fn kind_counts(sys: &System) -> [usize; 3] {
    let mut n = [0usize; 3];
    for &k in &sys.particles.kind {
        n[(k as usize).min(2)] += 1;
    }
    n
}

fn info_line(sys: &System) -> String {
    format!(
        "{} particles, {} bonded pairs, step {}, t = {:.4e} s",
        sys.particles.len(),
        sys.bonds.len(),
        sys.step,
        sys.time_s
    )
}

fn material_row(sys: &System, colours: &[[u8; 3]; 3]) -> Vec<(Swatch, String)> {
    let n = kind_counts(sys);
    // only the kinds the specimen holds: a CoX100 beam's legend names no WC or Ni
    Kind::ALL
        .iter()
        .filter(|k| n[**k as usize] > 0)
        .map(|k| (Swatch::Disk(colours[*k as usize]), format!("{}: {} particles", k.name(), n[*k as usize])))
        .collect()
}

/// The specimen picture in the default [`View`] of `sys`.
pub fn specimen_png(sys: &System, path: &Path, title: &str) -> std::io::Result<()> {
    specimen_png_in_view(sys, &View::fit(sys), path, title)
}

/// The specimen picture in a given view: particles coloured by material ([`KIND_COLOURS`]),
/// walls, legend with particle counts per kind and intact bond counts, title, scale bar.
pub fn specimen_png_in_view(sys: &System, view: &View, path: &Path, title: &str) -> std::io::Result<()> {
    let cv = draw_scene(sys, view, &KIND_COLOURS);
    let (cb, pb) = sys.intact_counts();
    let rows = vec![
        material_row(sys, &KIND_COLOURS),
        vec![(
            Swatch::None,
            format!("bonded pairs: {}   intact contact bonds: {cb}   intact parallel bonds: {pb}", sys.bonds.len()),
        )],
    ];
    let png = annotate_and_encode(cv, view, title, &info_line(sys), &rows)?;
    crate::report::write_atomic(path, &png)
}

/// Counts of drawn breaks: `[mode][part]` with mode 0 tensile, 1 shear and part 0 parallel,
/// 1 contact; plus bonds broken in the system without an event (per part).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BreakCounts {
    pub by_mode_part: [[usize; 2]; 2],
    pub without_event: [usize; 2],
}

/// Counts breaks as [`crack_png`] draws them.
pub fn break_counts(sys: &System, events: &[BreakEvent]) -> BreakCounts {
    let mut c = BreakCounts::default();
    let mut seen = vec![[false; 2]; sys.bonds.len()];
    for e in events {
        let (m, p) = (mode_index(e.mode), part_index(e.part));
        c.by_mode_part[m][p] += 1;
        if let Some(s) = seen.get_mut(e.bond as usize) {
            s[p] = true;
        }
    }
    for (b, s) in sys.bonds.iter().zip(&seen) {
        if !b.pb_intact && !s[0] {
            c.without_event[0] += 1;
        }
        if !b.cb_intact && !s[1] {
            c.without_event[1] += 1;
        }
    }
    c
}

fn mode_index(m: BreakMode) -> usize {
    match m {
        BreakMode::Tensile => 0,
        BreakMode::Shear => 1,
    }
}

fn part_index(p: BondPart) -> usize {
    match p {
        BondPart::Parallel => 0,
        BondPart::Contact => 1,
    }
}

/// Colour of a break, by mode and part.
pub fn break_colour(mode: BreakMode, part: BondPart) -> [u8; 3] {
    match (mode, part) {
        (BreakMode::Tensile, BondPart::Parallel) => BREAK_PB_TENSILE,
        (BreakMode::Tensile, BondPart::Contact) => BREAK_CB_TENSILE,
        (BreakMode::Shear, BondPart::Parallel) => BREAK_PB_SHEAR,
        (BreakMode::Shear, BondPart::Contact) => BREAK_CB_SHEAR,
    }
}

/// The crack-pattern picture in the default [`View`] of `sys`.
pub fn crack_png(sys: &System, events: &[BreakEvent], path: &Path, title: &str) -> std::io::Result<()> {
    crack_png_in_view(sys, events, &View::fit(sys), path, title)
}

/// The crack-pattern picture in a given view: particles in [`KIND_COLOURS_MUTED`], each broken
/// bond between the current centres of its particles. Parallel-bond breaks are segments
/// ([`BREAK_PB_TENSILE`], [`BREAK_PB_SHEAR`]), contact-bond breaks dots at the segment midpoint
/// ([`BREAK_CB_TENSILE`], [`BREAK_CB_SHEAR`]) drawn under the segments; bonds broken in `sys` without an event are drawn in
/// [`BREAK_UNKNOWN`]. Events whose particle indices are out of range are counted, not drawn.
/// Where the two particles have moved apart by more than [`BREAK_MAX_STRETCH`] times the sum of
/// their radii (a fragment thrown off, maybe out of the view), the segment is a stub of that
/// sum's length from the particle nearer to where the bond broke (for a bond without an event,
/// from particle i), pointing at the other one: the picture shows where the bond was, not a line
/// to wherever the fragment flew.
pub fn crack_png_in_view(sys: &System, events: &[BreakEvent], view: &View, path: &Path, title: &str) -> std::io::Result<()> {
    crack_png_of(sys, events, view, path, title, CrackBonds::Both)
}

/// Which broken bonds a crack-pattern image draws. Where nearly every contact bond breaks (the
/// full-size compression blocks: contact bonds of 60-120 MPa against parallel bonds of 300 MPa),
/// their dots cover the specimen and `parallel` shows the macro-cracks alone.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum CrackBonds {
    /// Parallel-bond segments and contact-bond dots.
    #[default]
    Both,
    /// Parallel-bond breaks only (the macro-cracks).
    Parallel,
    /// Contact-bond breaks only.
    Contact,
}

impl CrackBonds {
    /// What the image's title calls the bonds drawn.
    pub fn title(self) -> &'static str {
        match self {
            CrackBonds::Both => "broken bonds",
            CrackBonds::Parallel => "broken parallel bonds",
            CrackBonds::Contact => "broken contact bonds",
        }
    }

    /// Whether breaks of `part` are drawn.
    pub fn draws(self, part: BondPart) -> bool {
        match self {
            CrackBonds::Both => true,
            CrackBonds::Parallel => part == BondPart::Parallel,
            CrackBonds::Contact => part == BondPart::Contact,
        }
    }
}

/// [`crack_png_in_view`] drawing the broken bonds of the parts `bonds` selects; the legend keeps
/// the counts of every part and marks the parts left out "not drawn".
pub fn crack_png_of(sys: &System, events: &[BreakEvent], view: &View, path: &Path, title: &str, bonds: CrackBonds) -> std::io::Result<()> {
    let mut cv = draw_scene(sys, view, &KIND_COLOURS_MUTED);
    let p = &sys.particles;
    let rpx = mean_radius_px(sys, view);
    let line_w = BREAK_LINE_WIDTH_PX.max(0.3 * rpx).min(12.0);
    let dot_r = BREAK_DOT_RADIUS_PX.max(0.4 * rpx).min(14.0).max(line_w);
    // `at`: where the bond broke (m), if known
    let seg = |i: u32, j: u32, at: Option<(f64, f64)>| -> Option<(f64, f64, f64, f64)> {
        let (i, j) = (i as usize, j as usize);
        if i >= p.len() || j >= p.len() {
            return None;
        }
        let (mut xa, mut ya, mut xb, mut yb) = (p.x[i], p.y[i], p.x[j], p.y[j]);
        let rest = p.radius[i] + p.radius[j];
        let d = ((xb - xa).powi(2) + (yb - ya).powi(2)).sqrt();
        if d > BREAK_MAX_STRETCH * rest {
            let d2 = |x: f64, y: f64| at.map_or(0.0, |(bx, by)| (x - bx).powi(2) + (y - by).powi(2));
            if d2(xb, yb) < d2(xa, ya) {
                std::mem::swap(&mut xa, &mut xb);
                std::mem::swap(&mut ya, &mut yb);
            }
            let f = rest / d;
            (xb, yb) = (xa + f * (xb - xa), ya + f * (yb - ya));
        }
        let (x0, y0) = view.to_px(xa, ya);
        let (x1, y1) = view.to_px(xb, yb);
        let (mx, my) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        let len = ((x1 - x0).powi(2) + (y1 - y0).powi(2)).sqrt();
        if !(len.is_finite() && mx.is_finite() && my.is_finite()) {
            return None;
        }
        if len < BREAK_MIN_SEGMENT_PX {
            let (ux, uy) = if len > 1e-9 { ((x1 - x0) / len, (y1 - y0) / len) } else { (1.0, 0.0) };
            let h = 0.5 * BREAK_MIN_SEGMENT_PX;
            return Some((mx - h * ux, my - h * uy, mx + h * ux, my + h * uy));
        }
        Some((x0, y0, x1, y1))
    };
    let counts = break_counts(sys, events);
    let mut seen = vec![[false; 2]; sys.bonds.len()];
    for e in events {
        if let Some(s) = seen.get_mut(e.bond as usize) {
            s[part_index(e.part)] = true;
        }
    }
    // bonds broken without an event first (underneath), then contact-bond dots, then the
    // parallel-bond segments on top: a dot is wider than a segment, so where both bonds of a
    // pair broke the dot shows on either side of the segment
    let (draw_pb, draw_cb) = (bonds.draws(BondPart::Parallel), bonds.draws(BondPart::Contact));
    for (b, s) in sys.bonds.iter().zip(&seen) {
        if (draw_pb && !b.pb_intact && !s[0]) || (draw_cb && !b.cb_intact && !s[1]) {
            if let Some((x0, y0, x1, y1)) = seg(b.i, b.j, None) {
                cv.thick_line(x0, y0, x1, y1, line_w, BREAK_UNKNOWN);
            }
        }
    }
    for e in events.iter().filter(|e| draw_cb && e.part == BondPart::Contact) {
        if let Some((x0, y0, x1, y1)) = seg(e.i, e.j, Some((e.x_m, e.y_m))) {
            cv.fill_disk(0.5 * (x0 + x1), 0.5 * (y0 + y1), dot_r, break_colour(e.mode, e.part));
        }
    }
    for e in events.iter().filter(|e| draw_pb && e.part == BondPart::Parallel) {
        if let Some((x0, y0, x1, y1)) = seg(e.i, e.j, Some((e.x_m, e.y_m))) {
            cv.thick_line(x0, y0, x1, y1, line_w, break_colour(e.mode, e.part));
        }
    }
    let bm = counts.by_mode_part;
    let shown = |part| if bonds.draws(part) { "" } else { " (not drawn)" };
    let (pb, cb) = (shown(BondPart::Parallel), shown(BondPart::Contact));
    let mut breaks = vec![
        (Swatch::Line(BREAK_PB_TENSILE), format!("parallel bond, tensile: {}{pb}", bm[0][0])),
        (Swatch::Dot(BREAK_CB_TENSILE), format!("contact bond, tensile: {}{cb}", bm[0][1])),
        (Swatch::Line(BREAK_PB_SHEAR), format!("parallel bond, shear: {}{pb}", bm[1][0])),
        (Swatch::Dot(BREAK_CB_SHEAR), format!("contact bond, shear: {}{cb}", bm[1][1])),
    ];
    let nw = counts.without_event;
    if nw[0] + nw[1] > 0 {
        breaks.push((Swatch::Line(BREAK_UNKNOWN), format!("broken, no event: {} parallel, {} contact", nw[0], nw[1])));
    }
    let rows = vec![material_row(sys, &KIND_COLOURS_MUTED), breaks];
    let png = annotate_and_encode(cv, view, title, &info_line(sys), &rows)?;
    crate::report::write_atomic(path, &png)
}
