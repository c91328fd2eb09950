//! Headless PNG charts through `plotters` (bitmap backend into memory, DejaVu Sans, written with
//! [`crate::report::write_atomic`]):
//!
//! * [`curve_png`]: one measured curve (force-deflection, stress-strain), with the peak and the
//!   straight segment whose slope gave the modulus;
//! * [`scatter_errorbars_png`]: simulated vs measured values with error bars and the identity line
//!   (calibration reports);
//! * [`residuals_png`]: residual vs additive content, one colour per property, before and after a
//!   calibration.
//!
//! Units belong in the axis labels the caller passes ("deflection (mm)", "force (kN)"); values are
//! plotted as given. Non-finite values are skipped.

use crate::render::{encode_png, ensure_font};
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;
use std::path::Path;

/// Chart size, px.
pub const CHART_WIDTH_PX: u32 = 1600;
pub const CHART_HEIGHT_PX: u32 = 1000;
/// Font sizes, px.
pub const CAPTION_FONT_PX: u32 = 40;
pub const AXIS_DESC_FONT_PX: u32 = 32;
pub const TICK_FONT_PX: u32 = 26;
pub const LEGEND_FONT_PX: u32 = 28;
/// Width of a legend swatch, px.
pub const LEGEND_SWATCH_PX: i32 = 44;
/// The measured curve.
pub const CURVE_COLOUR: RGBColor = RGBColor(31, 119, 180);
pub const CURVE_WIDTH_PX: u32 = 3;
/// The peak marker and its label.
pub const PEAK_COLOUR: RGBColor = RGBColor(214, 39, 40);
pub const PEAK_MARKER_PX: i32 = 10;
/// The fitted straight segment (dashed).
pub const FIT_COLOUR: RGBColor = RGBColor(255, 127, 14);
pub const FIT_WIDTH_PX: u32 = 5;
/// Identity line and zero line.
pub const REFERENCE_LINE_COLOUR: RGBColor = RGBColor(120, 120, 120);
/// Simulated-vs-measured points and error bars.
pub const SCATTER_COLOUR: RGBColor = RGBColor(31, 119, 180);
pub const ERRORBAR_COLOUR: RGBColor = RGBColor(60, 60, 60);
/// Series colours of [`residuals_png`], one per property (cycled).
pub const SERIES_PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(140, 86, 75),
];

fn io_err<E: std::fmt::Debug>(e: E) -> std::io::Error {
    std::io::Error::other(format!("plot: {e:?}"))
}

/// A number with about 4 significant digits, plain or in exponent form when very large/small.
pub fn fmt_sig(v: f64) -> String {
    if !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        return format!("{v:.3e}");
    }
    let digits = if a == 0.0 { 0 } else { (3 - a.log10().floor() as i32).max(0) as usize };
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A straight line drawn over a curve (from, to) and the legend's name for it.
pub type FitLine<'a> = ((f64, f64), (f64, f64), &'a str);

/// A tick label: [`fmt_sig`], with a value within 1e-9 of the axis span of zero written as 0
/// (the tick generator steps by accumulation and can land on +-1e-16 instead of 0).
pub fn fmt_tick(v: f64, span: f64) -> String {
    if v.abs() <= 1e-9 * span.abs() {
        return "0".to_string();
    }
    fmt_sig(v)
}

/// Padded axis range over values; starts at 0 when `from_zero` and all values are >= 0.
fn axis_range(vals: impl Iterator<Item = f64>, from_zero: bool) -> Range<f64> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    if from_zero && lo >= 0.0 {
        lo = 0.0;
    }
    if hi - lo <= 0.0 {
        let d = if hi.abs() > 0.0 { 0.1 * hi.abs() } else { 1.0 };
        return (lo - d)..(hi + d);
    }
    let pad = 0.05 * (hi - lo);
    let lo2 = if from_zero && lo == 0.0 { 0.0 } else { lo - pad };
    lo2..(hi + pad)
}

/// Points along the polyline `pts` (10 per segment), for [`legend_corner`].
fn densify(pts: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut out = pts.to_vec();
    for w in pts.windows(2) {
        for k in 1..10 {
            let t = k as f64 / 10.0;
            out.push((w[0].0 + t * (w[1].0 - w[0].0), w[0].1 + t * (w[1].1 - w[0].1)));
        }
    }
    out
}

/// The corner of the plot whose legend-sized box (40 % x 30 % of the axes) covers the fewest
/// of `pts`; ties go to upper left, upper right, lower right, lower left, in that order.
fn legend_corner(pts: &[(f64, f64)], xr: &Range<f64>, yr: &Range<f64>) -> SeriesLabelPosition {
    let (w, h) = (xr.end - xr.start, yr.end - yr.start);
    let fx = |x: f64| (x - xr.start) / w;
    let fy = |y: f64| (y - yr.start) / h;
    let corners = [
        (SeriesLabelPosition::UpperLeft, (0.0, 0.4), (0.7, 1.0)),
        (SeriesLabelPosition::UpperRight, (0.6, 1.0), (0.7, 1.0)),
        (SeriesLabelPosition::LowerRight, (0.6, 1.0), (0.0, 0.3)),
        (SeriesLabelPosition::LowerLeft, (0.0, 0.4), (0.0, 0.3)),
    ];
    let mut best = (usize::MAX, SeriesLabelPosition::UpperLeft);
    for (pos, (x0, x1), (y0, y1)) in corners {
        let n = pts
            .iter()
            .filter(|p| {
                let (u, v) = (fx(p.0), fy(p.1));
                u >= x0 && u <= x1 && v >= y0 && v <= y1
            })
            .count();
        if n < best.0 {
            best = (n, pos);
        }
    }
    best.1
}

/// A chart's builder with the caption, margins and label areas of every chart here.
fn chart_builder<'a, 'b, DB: DrawingBackend>(root: &'a DrawingArea<DB, Shift>, title: &str) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(root);
    b.caption(title, ("sans-serif", CAPTION_FONT_PX))
        .margin(30)
        .x_label_area_size(100)
        .y_label_area_size(150);
    b
}

/// The axes, grid and tick labels of every chart here, with the axis descriptions.
fn draw_mesh<DB: DrawingBackend, X, Y>(chart: &mut ChartContext<'_, DB, Cartesian2d<X, Y>>, x_label: &str, y_label: &str) -> std::io::Result<()>
where
    X: Ranged<ValueType = f64> + ValueFormatter<f64>,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let (xr, yr) = (chart.x_range(), chart.y_range());
    let (x_span, y_span) = (xr.end - xr.start, yr.end - yr.start);
    let x_tick = move |v: &f64| fmt_tick(*v, x_span);
    let y_tick = move |v: &f64| fmt_tick(*v, y_span);
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .axis_desc_style(("sans-serif", AXIS_DESC_FONT_PX))
        .label_style(("sans-serif", TICK_FONT_PX))
        .x_label_formatter(&x_tick)
        .y_label_formatter(&y_tick)
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(io_err)
}

/// The legend box of every chart here, at `position`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(chart: &mut ChartContext<'a, DB, CT>, position: SeriesLabelPosition) -> std::io::Result<()> {
    chart
        .configure_series_labels()
        .position(position)
        .legend_area_size(LEGEND_SWATCH_PX + 16)
        .label_font(("sans-serif", LEGEND_FONT_PX))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .margin(20)
        .draw()
        .map_err(io_err)
}

/// Renders into an in-memory bitmap with `draw`, encodes PNG, writes it atomically.
fn render_chart(path: &Path, draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> std::io::Result<()>) -> std::io::Result<()> {
    ensure_font();
    let (w, h) = (CHART_WIDTH_PX, CHART_HEIGHT_PX);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(io_err)?;
        draw(&root)?;
        root.present().map_err(io_err)?;
    }
    let png = encode_png(&buf, w, h)?;
    crate::report::write_atomic(path, &png)
}

/// A line plot of `ys` over `xs` (pairs with a non-finite value are skipped), with labelled axes,
/// the `peak` (x, y) as a red marker with a text label, and `fit = ((x0, y0), (x1, y1))` as a
/// dashed orange segment (the range whose slope gave the modulus). The legend names the curve
/// `y_label`, the peak and the fit. Both axes start at 0 when all values are >= 0.
#[allow(clippy::too_many_arguments)]
pub fn curve_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    xs: &[f64],
    ys: &[f64],
    units: (&str, &str),
    peak: Option<(f64, f64)>,
    fit: Option<FitLine<'_>>,
) -> std::io::Result<()> {
    let pts: Vec<(f64, f64)> = xs
        .iter()
        .zip(ys)
        .map(|(a, b)| (*a, *b))
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    let mut all_x: Vec<f64> = pts.iter().map(|p| p.0).collect();
    let mut all_y: Vec<f64> = pts.iter().map(|p| p.1).collect();
    if let Some((px, py)) = peak {
        all_x.push(px);
        all_y.push(py);
    }
    if let Some((a, b, _)) = fit {
        all_x.extend([a.0, b.0]);
        all_y.extend([a.1, b.1]);
    }
    let xr = axis_range(all_x.into_iter(), true);
    let yr = axis_range(all_y.into_iter(), true);
    let yr = yr.start..(yr.end + 0.06 * (yr.end - yr.start)); // room for the peak label
    let mut occupied = densify(&pts);
    if let Some((a, b, _)) = fit {
        occupied.extend(densify(&[a, b]));
    }
    if let Some(pk) = peak {
        occupied.extend([pk, (pk.0, pk.1 + 0.05 * (yr.end - yr.start))]);
    }
    let corner = legend_corner(&occupied, &xr, &yr);
    render_chart(path, |root| {
        let mut chart = chart_builder(root, title).build_cartesian_2d(xr.clone(), yr.clone()).map_err(io_err)?;
        draw_mesh(&mut chart, x_label, y_label)?;
        chart
            .draw_series(LineSeries::new(pts.iter().cloned(), CURVE_COLOUR.stroke_width(CURVE_WIDTH_PX)))
            .map_err(io_err)?
            .label(y_label)
            .legend(|(x, y)| Rectangle::new([(x, y - 2), (x + LEGEND_SWATCH_PX, y + 2)], CURVE_COLOUR.filled()));
        if let Some((a, b, what)) = fit {
            chart
                .draw_series(DashedLineSeries::new([a, b], 18, 10, FIT_COLOUR.stroke_width(FIT_WIDTH_PX)))
                .map_err(io_err)?
                .label(format!("{what}, slope {} {} per {}", fmt_sig((b.1 - a.1) / (b.0 - a.0)), units.1, units.0))
                .legend(|(x, y)| Rectangle::new([(x, y - 3), (x + LEGEND_SWATCH_PX, y + 3)], FIT_COLOUR.filled()));
        }
        if let Some((px, py)) = peak {
            chart
                .draw_series(std::iter::once(Circle::new((px, py), PEAK_MARKER_PX, PEAK_COLOUR.filled())))
                .map_err(io_err)?
                .label(format!("peak {} {} at {} {}", fmt_sig(py), units.1, fmt_sig(px), units.0))
                .legend(|(x, y)| Circle::new((x + LEGEND_SWATCH_PX / 2, y), 8, PEAK_COLOUR.filled()));
            // label above the marker, left or right of it so it stays inside the plot
            let right_half = px > 0.5 * (xr.start + xr.end);
            let anchor = if right_half { HPos::Right } else { HPos::Left };
            let style = TextStyle::from(("sans-serif", LEGEND_FONT_PX).into_font())
                .color(&PEAK_COLOUR)
                .pos(Pos::new(anchor, VPos::Bottom));
            let (mx, my) = chart.backend_coord(&(px, py));
            let dx = if right_half { -14 } else { 14 };
            root.draw(&Text::new(format!("peak {} {}", fmt_sig(py), units.1), (mx + dx, my - 12), style))
                .map_err(io_err)?;
        }
        draw_legend(&mut chart, corner)?;
        Ok(())
    })
}

use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One calibration target: a measured value with its uncertainty and the simulated value with
/// its spread (e.g. one standard deviation over seeds). Errors are half-widths; 0 draws no bar.
#[derive(Debug, Clone, PartialEq)]
pub struct ScatterPoint {
    pub label: String,
    pub measured: f64,
    pub measured_err: f64,
    pub simulated: f64,
    pub simulated_err: f64,
}

/// Places one text box per point (pixel anchors, box sizes), inside `frame` (left, top, right,
/// bottom), so that no two boxes overlap and no box covers a point. Candidates lie beside the
/// point first (centred above or below, above or below to the right or left, level), then further
/// out in rings; of the free places the one nearest its own point wins, one nearer another point
/// only when nothing else is free; a label that finds no free place takes its first candidate
/// inside the frame. Returns the top-left corner and the size of each box, in order.
pub fn place_labels(anchors: &[(i32, i32)], sizes: &[(u32, u32)], frame: (i32, i32, i32, i32)) -> Vec<(i32, i32, u32, u32)> {
    const GAP: i32 = 12;
    const DOT: i32 = 10;
    type Box4 = (i32, i32, u32, u32);
    let overlaps = |a: Box4, b: Box4| a.0 < b.0 + b.2 as i32 && b.0 < a.0 + a.2 as i32 && a.1 < b.1 + b.3 as i32 && b.1 < a.1 + a.3 as i32;
    // distance from a point to the nearest point of a box
    let dist = |p: (i32, i32), b: Box4| {
        let dx = (b.0 - p.0).max(p.0 - (b.0 + b.2 as i32)).max(0) as f64;
        let dy = (b.1 - p.1).max(p.1 - (b.1 + b.3 as i32)).max(0) as f64;
        dx.hypot(dy)
    };
    let inside = |b: Box4| b.0 >= frame.0 && b.1 >= frame.1 && b.0 + b.2 as i32 <= frame.2 && b.1 + b.3 as i32 <= frame.3;
    let mut placed: Vec<Box4> = Vec::new();
    for (k, (&(x, y), &(w, h))) in anchors.iter().zip(sizes).enumerate() {
        let (wi, hi) = (w as i32, h as i32);
        let mut cands: Vec<Box4> = Vec::new();
        for ring in 0..12 {
            let dy = GAP + ring * (hi + 4);
            let dx = GAP + ring * 16;
            for (bx, by) in [
                (x - wi / 2, y - dy - hi),
                (x - wi / 2, y + dy),
                (x + dx, y - dy - hi),
                (x - dx - wi, y - dy - hi),
                (x + dx, y + dy),
                (x - dx - wi, y + dy),
                (x + dx + DOT, y - hi / 2),
                (x - dx - DOT - wi, y - hi / 2),
            ] {
                cands.push((bx, by, w, h));
            }
        }
        // free places only; nearest to its own point, and nearer to it than to any other point
        let score = |b: Box4| {
            let own = dist((x, y), b);
            let other = anchors
                .iter()
                .enumerate()
                .filter(|(j, _)| *j != k)
                .map(|(_, a)| dist(*a, b))
                .fold(f64::INFINITY, f64::min);
            own + if other < own { 1e4 } else { 0.0 }
        };
        let free = |b: Box4| {
            inside(b) && placed.iter().all(|q| !overlaps(b, *q)) && anchors.iter().all(|a| !overlaps(b, (a.0 - DOT, a.1 - DOT, 2 * DOT as u32, 2 * DOT as u32)))
        };
        let best = cands.iter().copied().filter(|b| free(*b)).min_by(|a, b| score(*a).total_cmp(&score(*b)));
        let b = best.or_else(|| cands.iter().copied().find(|b| inside(*b))).unwrap_or(cands[0]);
        placed.push(b);
    }
    placed
}

/// Simulated (y) vs measured (x): points with horizontal (measured) and vertical (simulated)
/// error bars, each labelled with its `label`, and the dashed identity line y = x. Both axes
/// share one range (the values with their bars, padded) so the identity is the diagonal. Points with non-finite values are skipped.
pub fn scatter_errorbars_png(path: &Path, title: &str, x_label: &str, y_label: &str, points: &[ScatterPoint]) -> std::io::Result<()> {
    let pts: Vec<&ScatterPoint> = points.iter().filter(|p| p.measured.is_finite() && p.simulated.is_finite()).collect();
    let e = |v: f64| if v.is_finite() { v.abs() } else { 0.0 };
    let vals = pts.iter().flat_map(|p| {
        [
            p.measured - e(p.measured_err),
            p.measured + e(p.measured_err),
            p.simulated - e(p.simulated_err),
            p.simulated + e(p.simulated_err),
        ]
    });
    let r = axis_range(vals, false);
    let corner = legend_corner(&pts.iter().map(|p| (p.measured, p.simulated)).collect::<Vec<_>>(), &r, &r);
    render_chart(path, |root| {
        let mut chart = chart_builder(root, title).build_cartesian_2d(r.clone(), r.clone()).map_err(io_err)?;
        draw_mesh(&mut chart, x_label, y_label)?;
        chart
            .draw_series(DashedLineSeries::new(
                [(r.start, r.start), (r.end, r.end)],
                14,
                10,
                REFERENCE_LINE_COLOUR.stroke_width(3),
            ))
            .map_err(io_err)?
            .label("simulated = measured")
            .legend(|(x, y)| Rectangle::new([(x, y - 2), (x + LEGEND_SWATCH_PX, y + 2)], REFERENCE_LINE_COLOUR.filled()));
        let cap = 0.008 * (r.end - r.start);
        for p in &pts {
            let (x, y) = (p.measured, p.simulated);
            let (ex, ey) = (e(p.measured_err), e(p.simulated_err));
            let st = ERRORBAR_COLOUR.stroke_width(2);
            if ey > 0.0 {
                chart
                    .draw_series([
                        PathElement::new(vec![(x, y - ey), (x, y + ey)], st),
                        PathElement::new(vec![(x - cap, y - ey), (x + cap, y - ey)], st),
                        PathElement::new(vec![(x - cap, y + ey), (x + cap, y + ey)], st),
                    ])
                    .map_err(io_err)?;
            }
            if ex > 0.0 {
                chart
                    .draw_series([
                        PathElement::new(vec![(x - ex, y), (x + ex, y)], st),
                        PathElement::new(vec![(x - ex, y - cap), (x - ex, y + cap)], st),
                        PathElement::new(vec![(x + ex, y - cap), (x + ex, y + cap)], st),
                    ])
                    .map_err(io_err)?;
            }
        }
        chart
            .draw_series(pts.iter().map(|p| Circle::new((p.measured, p.simulated), 9, SCATTER_COLOUR.filled())))
            .map_err(io_err)?
            .label("simulated vs measured")
            .legend(|(x, y)| Circle::new((x + LEGEND_SWATCH_PX / 2, y), 8, SCATTER_COLOUR.filled()));
        let style = TextStyle::from(("sans-serif", LEGEND_FONT_PX).into_font()).color(&BLACK);
        let anchors: Vec<(i32, i32)> = pts.iter().map(|p| chart.backend_coord(&(p.measured, p.simulated))).collect();
        let mut sizes = Vec::with_capacity(pts.len());
        for p in &pts {
            sizes.push(root.estimate_text_size(&p.label, &style).map_err(io_err)?);
        }
        let (w, h) = root.dim_in_pixel();
        let area = chart.plotting_area().get_pixel_range();
        let frame = (area.0.start, area.1.start, area.0.end.min(w as i32), area.1.end.min(h as i32));
        for ((p, a), b) in pts.iter().zip(&anchors).zip(place_labels(&anchors, &sizes, frame)) {
            // a label moved away from its point gets a thin leader line
            let cx = a.0.clamp(b.0, b.0 + b.2 as i32);
            let cy = a.1.clamp(b.1, b.1 + b.3 as i32);
            if (cx - a.0).abs() > 24 || (cy - a.1).abs() > 24 {
                root.draw(&PathElement::new(vec![(a.0, a.1), (cx, cy)], ERRORBAR_COLOUR.mix(0.6).stroke_width(1)))
                    .map_err(io_err)?;
            }
            root.draw(&Text::new(p.label.clone(), (b.0, b.1), style.pos(Pos::new(HPos::Left, VPos::Top))))
                .map_err(io_err)?;
        }
        draw_legend(&mut chart, corner)?;
        Ok(())
    })
}

/// Residuals of one property (e.g. "flexural strength") over the additive content, before and
/// after calibration: points `(additive content, residual)` in the caller's units (say wt% and
/// relative error in %).
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualSeries {
    pub property: String,
    pub before: Vec<(f64, f64)>,
    pub after: Vec<(f64, f64)>,
}

/// Residual vs additive content: one colour per property ([`SERIES_PALETTE`]); "before" as hollow
/// markers on a dashed line, "after" as filled markers on a solid line; a zero line. Points are
/// joined in the order given (sort them by additive content).
pub fn residuals_png(path: &Path, title: &str, x_label: &str, y_label: &str, series: &[ResidualSeries]) -> std::io::Result<()> {
    let fin = |v: &[(f64, f64)]| -> Vec<(f64, f64)> { v.iter().cloned().filter(|(a, b)| a.is_finite() && b.is_finite()).collect() };
    let data: Vec<ResidualSeries> = series
        .iter()
        .map(|s| ResidualSeries {
            property: s.property.clone(),
            before: fin(&s.before),
            after: fin(&s.after),
        })
        .collect();
    let xr = axis_range(data.iter().flat_map(|d| d.before.iter().chain(&d.after).map(|p| p.0)), false);
    let yr = axis_range(data.iter().flat_map(|d| d.before.iter().chain(&d.after).map(|p| p.1)).chain([0.0]), false);
    let occupied: Vec<(f64, f64)> = data.iter().flat_map(|d| densify(&d.before).into_iter().chain(densify(&d.after))).collect();
    let corner = legend_corner(&occupied, &xr, &yr);
    render_chart(path, |root| {
        let mut chart = chart_builder(root, title).build_cartesian_2d(xr.clone(), yr.clone()).map_err(io_err)?;
        draw_mesh(&mut chart, x_label, y_label)?;
        chart
            .draw_series(LineSeries::new([(xr.start, 0.0), (xr.end, 0.0)], REFERENCE_LINE_COLOUR.stroke_width(2)))
            .map_err(io_err)?;
        for (k, ResidualSeries { property: name, before, after }) in data.iter().enumerate() {
            let c = SERIES_PALETTE[k % SERIES_PALETTE.len()];
            if !before.is_empty() {
                chart
                    .draw_series(DashedLineSeries::new(before.iter().cloned(), 12, 8, c.stroke_width(2)))
                    .map_err(io_err)?;
                chart
                    .draw_series(before.iter().map(|p| Circle::new(*p, 9, c.stroke_width(3))))
                    .map_err(io_err)?
                    .label(format!("{name}, before"))
                    .legend(move |(x, y)| Circle::new((x + LEGEND_SWATCH_PX / 2, y), 8, c.stroke_width(3)));
            }
            if !after.is_empty() {
                chart.draw_series(LineSeries::new(after.iter().cloned(), c.stroke_width(3))).map_err(io_err)?;
                chart
                    .draw_series(after.iter().map(|p| Circle::new(*p, 9, c.filled())))
                    .map_err(io_err)?
                    .label(format!("{name}, after"))
                    .legend(move |(x, y)| Circle::new((x + LEGEND_SWATCH_PX / 2, y), 8, c.filled()));
            }
        }
        draw_legend(&mut chart, corner)?;
        Ok(())
    })
}

/// A rate study's chart: strength against loading speed (log axis, one marker per speed), the
/// band of `tol_pct` % about the slowest speed's value, and the quasi-static speed (if any)
/// circled in red.
pub fn rate_png(path: &Path, title: &str, y_label: &str, speeds: &[f64], values: &[f64], tol_pct: f64, quasi_static: Option<f64>) -> std::io::Result<()> {
    let pts: Vec<(f64, f64)> = speeds
        .iter()
        .zip(values)
        .map(|(a, b)| (*a, *b))
        .filter(|(a, b)| a.is_finite() && *a > 0.0 && b.is_finite())
        .collect();
    let reference = pts.iter().min_by(|a, b| a.0.total_cmp(&b.0)).map(|p| p.1).unwrap_or(0.0);
    let band = (reference * (1.0 - 0.01 * tol_pct), reference * (1.0 + 0.01 * tol_pct));
    let (xlo, xhi) = pts.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| (lo.min(p.0), hi.max(p.0)));
    let xr = if xlo.is_finite() && xhi > xlo { (xlo / 1.4)..(xhi * 1.4) } else { 0.01..1.0 };
    let yr = axis_range(pts.iter().map(|p| p.1).chain([band.0, band.1]), false);
    let yr = yr.start..(yr.end + 0.08 * (yr.end - yr.start));
    render_chart(path, |root| {
        let mut chart = chart_builder(root, title)
            .build_cartesian_2d(xr.clone().log_scale(), yr.clone())
            .map_err(io_err)?;
        draw_mesh(&mut chart, "loading speed (m/s), log scale", y_label)?;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(xr.start, band.0), (xr.end, band.1)],
                FIT_COLOUR.mix(0.25).filled(),
            )))
            .map_err(io_err)?
            .label(format!("within {}% of the slowest speed's", fmt_sig(tol_pct)))
            .legend(|(x, y)| Rectangle::new([(x, y - 8), (x + LEGEND_SWATCH_PX, y + 8)], FIT_COLOUR.mix(0.25).filled()));
        chart
            .draw_series(LineSeries::new(pts.iter().cloned(), CURVE_COLOUR.stroke_width(CURVE_WIDTH_PX)))
            .map_err(io_err)?
            .label(y_label)
            .legend(|(x, y)| Rectangle::new([(x, y - 2), (x + LEGEND_SWATCH_PX, y + 2)], CURVE_COLOUR.filled()));
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, 7, CURVE_COLOUR.filled())))
            .map_err(io_err)?;
        if let Some(q) = quasi_static {
            if let Some(p) = pts.iter().find(|p| p.0 == q) {
                chart
                    .draw_series(std::iter::once(Circle::new(*p, PEAK_MARKER_PX + 6, PEAK_COLOUR.stroke_width(4))))
                    .map_err(io_err)?
                    .label(format!("quasi-static from {} m/s down", fmt_sig(q)))
                    .legend(|(x, y)| Circle::new((x + LEGEND_SWATCH_PX / 2, y), 9, PEAK_COLOUR.stroke_width(3)));
            }
        }
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)?;
        Ok(())
    })
}
