//! The survival map of a sweep (DIR/sweep.png): one panel per controller, one cell per run,
//! red where the robot fell, green where it stayed up (darker = longer to settle within
//! [`X_BAND_M`] of x_d), ochre where it stayed up but x never settled; the nominal point
//! (the plant is the controllers' model) is a circle, the scenario as written a cross. The
//! style is the comparison figure's (plot.rs): white ground, sans-serif, the same tick labels.

use std::path::Path;

use balance_control::ControllerKind;
use plotters::prelude::*;

use crate::metrics::X_BAND_M;
use crate::plot::{tick, PlotError};
use crate::sweep::{CellResult, Sweep, MAX_PARAMS};

const FELL: RGBColor = RGBColor(214, 72, 60);
const UNSETTLED: RGBColor = RGBColor(236, 190, 70);
const FAST_SETTLE: RGBColor = RGBColor(199, 233, 192);
const SLOW_SETTLE: RGBColor = RGBColor(0, 100, 40);

/// Panel width and the figure's height, px.
const PANEL_PX: u32 = 620;
const HEIGHT_PX: u32 = 760;
const LEGEND_PX: u32 = 110;

fn mix(a: RGBColor, b: RGBColor, t: f64) -> RGBColor {
    let t = t.clamp(0.0, 1.0);
    let m = |x: u8, y: u8| (x as f64 + (y as f64 - x as f64) * t).round() as u8;
    RGBColor(m(a.0, b.0), m(a.1, b.1), m(a.2, b.2))
}

/// An axis: the values' cell edges.
#[derive(Clone)]
struct Axis {
    values: Vec<f64>,
    half: f64,
}

impl Axis {
    fn new(values: &[f64]) -> Axis {
        let half = if values.len() > 1 {
            (values[values.len() - 1] - values[0]) / (values.len() - 1) as f64 / 2.0
        } else {
            (values[0].abs() * 0.05).max(0.05)
        };
        Axis {
            values: values.to_vec(),
            half,
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        (self.values[0] - self.half)..(self.values[self.values.len() - 1] + self.half)
    }

    fn contains(&self, v: f64) -> bool {
        let r = self.range();
        r.start <= v && v <= r.end
    }
}

/// Draw the survival map of `cells` (a sweep's results) into `path`.
pub fn plot_sweep(
    path: &Path,
    title: &str,
    sweep: &Sweep,
    cells: &[CellResult],
    axis_labels: &[String],
) -> Result<(), PlotError> {
    draw(path, title, sweep, cells, axis_labels).map_err(|message| PlotError {
        file: path.display().to_string(),
        message: format!("cannot draw the plot: {message}"),
    })
}

fn draw(
    path: &Path,
    title: &str,
    sweep: &Sweep,
    cells: &[CellResult],
    axis_labels: &[String],
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    let panels = sweep.controllers.len().max(1) as u32;
    let root = BitMapBackend::new(path, (PANEL_PX * panels + 40, HEIGHT_PX)).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 24)).map_err(err)?;
    let (maps, legend) = root.split_vertically(HEIGHT_PX - LEGEND_PX - 40);

    let x = Axis::new(&sweep.params[0].values);
    let y = sweep.params.get(1).map(|p| Axis::new(&p.values));
    let y_axis = y.clone().unwrap_or_else(|| Axis::new(&[0.5]));
    // The settling shade's scale: the slowest settling of any cell, so the map uses its range.
    let slowest = cells
        .iter()
        .filter_map(|c| c.summary.x_settling_s)
        .fold(0.0, f64::max)
        .max(1e-3);
    let nominal: [f64; MAX_PARAMS] = core::array::from_fn(|n| {
        sweep
            .params
            .get(n)
            .map_or(0.5, |p| p.key.nominal(&sweep.scenario))
    });
    let written: [f64; MAX_PARAMS] = core::array::from_fn(|n| {
        sweep
            .params
            .get(n)
            .map_or(0.5, |p| p.key.as_written(&sweep.scenario))
    });

    for (area, &kind) in maps
        .split_evenly((1, panels as usize))
        .iter()
        .zip(&sweep.controllers)
    {
        draw_panel(
            area,
            kind,
            cells,
            &x,
            &y_axis,
            y.is_some(),
            axis_labels,
            slowest,
            nominal,
            written,
        )?;
    }
    draw_legend(&legend, slowest, nominal != written).map_err(err)?;
    root.present().map_err(err)?;
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    kind: ControllerKind,
    cells: &[CellResult],
    x: &Axis,
    y: &Axis,
    two_d: bool,
    axis_labels: &[String],
    slowest: f64,
    nominal: [f64; MAX_PARAMS],
    written: [f64; MAX_PARAMS],
) -> Result<(), String> {
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let mine: Vec<&CellResult> = cells.iter().filter(|c| c.controller == kind).collect();
    let up = mine.iter().filter(|c| !c.fell()).count();
    let mut chart = ChartBuilder::on(area)
        .margin(10)
        .caption(
            format!("{kind}: {up} of {} up", mine.len()),
            ("sans-serif", 22),
        )
        .x_label_area_size(50)
        .y_label_area_size(if two_d { 70 } else { 20 })
        .build_cartesian_2d(x.range(), y.range())
        .map_err(err)?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(axis_labels[0].as_str())
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(WHITE.mix(0.0))
        .bold_line_style(BLACK.mix(0.08));
    if two_d {
        mesh.y_desc(axis_labels[1].as_str());
    } else {
        mesh.disable_y_axis().disable_y_mesh();
    }
    mesh.draw().map_err(err)?;

    chart
        .draw_series(mine.iter().map(|c| {
            let cx = c.values[0];
            let cy = if two_d { c.values[1] } else { 0.5 };
            let colour = match (c.fell(), c.summary.x_settling_s) {
                (true, _) => FELL,
                (false, None) => UNSETTLED,
                (false, Some(t)) => mix(FAST_SETTLE, SLOW_SETTLE, t / slowest),
            };
            Rectangle::new(
                [(cx - x.half, cy - y.half), (cx + x.half, cy + y.half)],
                colour.filled(),
            )
        }))
        .map_err(err)?;
    let point = |p: [f64; MAX_PARAMS]| (p[0], if two_d { p[1] } else { 0.5 });
    let (nx, ny) = point(nominal);
    if x.contains(nx) && y.contains(ny) {
        chart
            .draw_series(std::iter::once(Circle::new(
                (nx, ny),
                9,
                BLACK.stroke_width(3),
            )))
            .map_err(err)?;
    }
    let (wx, wy) = point(written);
    if written != nominal && x.contains(wx) && y.contains(wy) {
        chart
            .draw_series(std::iter::once(Cross::new(
                (wx, wy),
                8,
                BLACK.stroke_width(3),
            )))
            .map_err(err)?;
    }
    Ok(())
}

/// The key under the panels: the three cell colours, the settling shade's scale and the two
/// markers.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    slowest: f64,
    two_markers: bool,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let font = ("sans-serif", 16).into_font();
    let text = |s: String, at: (i32, i32)| Text::new(s, at, font.clone());
    let swatch =
        |at: (i32, i32), c: RGBColor| Rectangle::new([at, (at.0 + 22, at.1 + 16)], c.filled());
    let (mut x0, y0) = (30, 14);
    area.draw(&swatch((x0, y0), FELL))?;
    area.draw(&text("fell (|θ| > π/2)".to_string(), (x0 + 30, y0)))?;
    x0 += 190;
    area.draw(&swatch((x0, y0), UNSETTLED))?;
    area.draw(&text(
        format!("up, x never within {X_BAND_M} m of x_d to the end"),
        (x0 + 30, y0),
    ))?;
    x0 += 390;
    area.draw(&Circle::new((x0 + 10, y0 + 8), 8, BLACK.stroke_width(3)))?;
    area.draw(&text(
        "nominal: the plant is the controllers' model".to_string(),
        (x0 + 30, y0),
    ))?;
    if two_markers {
        x0 += 390;
        area.draw(&Cross::new((x0 + 10, y0 + 8), 8, BLACK.stroke_width(3)))?;
        area.draw(&text("the scenario as written".to_string(), (x0 + 30, y0)))?;
    }
    // The settling shade, 0 s to the slowest.
    let (bx, by, steps, w) = (30, y0 + 40, 20, 24);
    area.draw(&text(
        format!("up: x settling time within {X_BAND_M} m, s (darker = slower)"),
        (bx, by - 2),
    ))?;
    let bar_x = bx + 430;
    for i in 0..steps {
        let t = i as f64 / (steps - 1) as f64;
        area.draw(&swatch(
            (bar_x + i * w, by),
            mix(FAST_SETTLE, SLOW_SETTLE, t),
        ))?;
    }
    for i in 0..=4 {
        let t = slowest * i as f64 / 4.0;
        let at = bar_x + (i * (steps - 1) * w) / 4;
        area.draw(&text(tick(&((t * 10.0).round() / 10.0)), (at, by + 22)))?;
    }
    Ok(())
}
