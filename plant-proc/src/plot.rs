//! The comparison figure (DIR/compare.png): x, θ, ψ, i_L and i_R against time, one colour per
//! controller, references dashed, laid out like the paper's Figs. 4 and 5. Time spans that
//! explain the curves (the scenario's disturbance pulses, the daemon's stops and faults) are
//! shaded behind every panel and named in the legend.

use std::fmt;
use std::path::Path;

use balance_control::model::idx;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use crate::closed_loop::{ClosedLoopRun, StepRecord};
use crate::scenario::Scenario;

/// Size of the figure, px: five panels of about 290 px, readable without zooming.
pub const SIZE_PX: (u32, u32) = (1200, 1500);

/// A figure that could not be drawn or saved, or whose data could not be read: every figure
/// of the workspace (balance-sim's, balance-report's, the bench's) fails with this one type.
#[derive(Debug, Clone, PartialEq)]
pub struct PlotError {
    /// The file being read or written.
    pub file: String,
    /// What went wrong.
    pub message: String,
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file, self.message)
    }
}

impl std::error::Error for PlotError {}

struct Panel {
    y_label: &'static str,
    value: fn(&StepRecord) -> f64,
    /// The reference, drawn dashed.
    reference: Option<fn(&StepRecord) -> f64>,
    /// This panel's curve of a [`Reference`] drawn instead of the runs' own.
    given: Option<ReferenceCurve>,
}

/// Picks one curve, (t s, value) points, out of a [`Reference`].
type ReferenceCurve = fn(&Reference) -> &[(f64, f64)];

const PANELS: [Panel; 5] = [
    Panel {
        y_label: "x (m)",
        value: |r| r.state[idx::X],
        reference: Some(|r| r.x_d),
        given: Some(|r| &r.x_d),
    },
    Panel {
        y_label: "θ (rad)",
        value: |r| r.state[idx::THETA],
        reference: None,
        given: None,
    },
    Panel {
        y_label: "ψ (rad)",
        value: |r| r.state[idx::PSI],
        reference: Some(|r| r.psi_d),
        given: Some(|r| &r.psi_d),
    },
    Panel {
        y_label: "i_L (A)",
        value: |r| r.currents.left_a,
        reference: None,
        given: None,
    },
    Panel {
        y_label: "i_R (A)",
        value: |r| r.currents.right_a,
        reference: None,
        given: None,
    },
];

/// The colour of a controller, the same in every figure.
fn colour(controller: &str, index: usize) -> RGBColor {
    match controller {
        "ahsmc" => RGBColor(214, 39, 40),
        "hsmc" => RGBColor(31, 119, 180),
        "lqr" => RGBColor(44, 160, 44),
        _ => {
            let (r, g, b) = Palette99::pick(index).to_rgba().rgb();
            RGBColor(r, g, b)
        }
    }
}

/// What a shaded span of the figure stands for; each kind has its own colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpanKind {
    /// A disturbance pulse of the scenario.
    Pulse,
    /// The daemon in SafeStop: zero current, recoverable.
    SafeStop,
    /// The daemon in Fault: zero current, latched.
    Fault,
}

impl SpanKind {
    fn colour(self) -> RGBColor {
        match self {
            SpanKind::Pulse => RGBColor(100, 100, 220),
            SpanKind::SafeStop => RGBColor(255, 150, 0),
            SpanKind::Fault => RGBColor(220, 0, 0),
        }
    }
}

/// A time span shaded behind every panel: `label` names it in the legend (spans with the
/// same label share one entry).
#[derive(Debug, Clone, PartialEq)]
pub struct Span {
    pub start_s: f64,
    pub end_s: f64,
    pub kind: SpanKind,
    pub label: String,
}

/// The disturbance pulses of `scenario`, one span each, labelled with their force.
pub fn pulse_spans(scenario: &Scenario) -> Vec<Span> {
    scenario
        .disturbances
        .iter()
        .map(|pulse| {
            let [f_x, t_theta, t_psi] = pulse.force;
            Span {
                start_s: pulse.start_ns as f64 / 1e9,
                end_s: pulse.end_ns as f64 / 1e9,
                kind: SpanKind::Pulse,
                label: format!(
                    "disturbance pulse: F_x {f_x} N, T_θ {t_theta} N·m, T_ψ {t_psi} N·m"
                ),
            }
        })
        .collect()
}

/// A reference drawn dashed in place of the runs' own x_d and ψ_d (which are the scenario's):
/// (t s, value) points in time order, a non-finite value breaking the line; `label` is its
/// legend entry, which says where it came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Reference {
    pub label: String,
    /// x_d, m.
    pub x_d: Vec<(f64, f64)>,
    /// ψ_d, rad.
    pub psi_d: Vec<(f64, f64)>,
}

/// The narrowest a span is drawn, as a share of the time axis (about 3 px): a one-cycle stop
/// in a ten-second run must still be seen.
const MIN_SPAN_SHARE: f64 = 1.0 / 400.0;

/// Draw `runs` (of one scenario) into `path` under `title`.
pub fn plot_comparison(path: &Path, title: &str, runs: &[ClosedLoopRun]) -> Result<(), PlotError> {
    plot_comparison_with_spans(path, title, runs, &[])
}

/// [`plot_comparison`] with `spans` shaded behind every panel.
pub fn plot_comparison_with_spans(
    path: &Path,
    title: &str,
    runs: &[ClosedLoopRun],
    spans: &[Span],
) -> Result<(), PlotError> {
    plot_comparison_with_reference(path, title, runs, spans, None)
}

/// [`plot_comparison_with_spans`] with `reference`, when given, dashed instead of the runs'.
pub fn plot_comparison_with_reference(
    path: &Path,
    title: &str,
    runs: &[ClosedLoopRun],
    spans: &[Span],
    reference: Option<&Reference>,
) -> Result<(), PlotError> {
    draw(path, title, runs, spans, reference).map_err(|message| PlotError {
        file: path.display().to_string(),
        message: format!("cannot draw the plot: {message}"),
    })
}

/// y range of finite values with 5 % margin; a flat series gets a small band around it.
pub fn y_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let margin = if span > 0.0 {
        0.05 * span
    } else {
        1e-3_f64.max(1e-3 * lo.abs())
    };
    (lo - margin, hi + margin)
}

/// A tick label without trailing zeros and without "-0" for a tick that is zero up to rounding.
/// Every figure of the project labels its axes with it (the bench's estimate figure too).
pub fn tick(v: &f64) -> String {
    let text = format!("{v:.4}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".to_string()
    } else {
        text.to_string()
    }
}

/// A time panel's axes in the project's one style: t in s below, `y_desc` beside, ticks
/// labelled by [`tick`], no minor grid.
pub fn draw_time_mesh<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    y_desc: &str,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(WHITE.mix(0.0))
        .draw()
}

/// The legend of a panel in the project's one style: a white box, mostly opaque so the curves
/// behind it stay readable, with a black border, at `position`, in `font_px` sans-serif.
pub fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
    font_px: u32,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font(("sans-serif", font_px))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
}

/// The runs of finite values of `points`, each a line of its own.
fn finite_runs(points: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    points
        .split(|(t, v)| !t.is_finite() || !v.is_finite())
        .filter(|run| !run.is_empty())
}

fn drawing_error<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

/// A panel's axes: t (s) across, the panel's quantity up.
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// What every panel of the figure is drawn from.
struct Figure<'a> {
    runs: &'a [ClosedLoopRun],
    spans: &'a [Span],
    given: Option<&'a Reference>,
    /// The end of the longest run, s: every panel's time axis.
    t_end: f64,
}

fn draw(
    path: &Path,
    title: &str,
    runs: &[ClosedLoopRun],
    spans: &[Span],
    given: Option<&Reference>,
) -> Result<(), String> {
    let root = BitMapBackend::new(path, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(drawing_error)?;
    let root = root
        .titled(title, ("sans-serif", 28))
        .map_err(drawing_error)?;
    let t_end = runs
        .iter()
        .filter_map(|run| run.records.last().map(|r| r.t))
        .fold(0.0, f64::max)
        .max(1e-3);
    let figure = Figure {
        runs,
        spans,
        given,
        t_end,
    };
    let areas = root.split_evenly((PANELS.len(), 1));
    for (n, (area, panel)) in areas.iter().zip(PANELS.iter()).enumerate() {
        // One legend, in the x panel's lower right, which a step response leaves empty; the
        // ψ panel is full of sine and would hide a legend's data.
        let with_legend = n == 0;
        figure.draw_panel(area, panel, with_legend)?;
    }
    root.present().map_err(drawing_error)?;
    Ok(())
}

impl Figure<'_> {
    fn draw_panel<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, plotters::coord::Shift>,
        panel: &Panel,
        with_legend: bool,
    ) -> Result<(), String> {
        let given_points = self.given.zip(panel.given).map_or(&[][..], |(g, of)| of(g));
        let (y_lo, y_hi) = self.y_range(panel, given_points);
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..self.t_end, y_lo..y_hi)
            .map_err(drawing_error)?;
        draw_time_mesh(&mut chart, panel.y_label).map_err(drawing_error)?;
        self.draw_spans(&mut chart, (y_lo, y_hi), with_legend)?;
        self.draw_runs(&mut chart, panel, with_legend)?;
        self.draw_reference(&mut chart, panel, given_points, with_legend)?;
        if with_legend {
            draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 18).map_err(drawing_error)?;
        }
        Ok(())
    }

    /// The panel's y range: every run's curve and the reference drawn with them.
    fn y_range(&self, panel: &Panel, given_points: &[(f64, f64)]) -> (f64, f64) {
        let series = self
            .runs
            .iter()
            .flat_map(|run| run.records.iter().map(panel.value));
        let references = panel
            .reference
            .filter(|_| self.given.is_none())
            .into_iter()
            .flat_map(|f| {
                self.runs
                    .iter()
                    .flat_map(move |run| run.records.iter().map(f))
            });
        y_range(
            series
                .chain(references)
                .chain(given_points.iter().map(|(_, v)| *v)),
        )
    }

    /// Behind the curves; only the first span of each label gets a legend entry.
    fn draw_spans<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        (y_lo, y_hi): (f64, f64),
        with_legend: bool,
    ) -> Result<(), String> {
        let t_end = self.t_end;
        let min_width = t_end * MIN_SPAN_SHARE;
        for (index, span) in self.spans.iter().enumerate() {
            if span.start_s > t_end {
                continue;
            }
            let end = span.end_s.max(span.start_s + min_width).min(t_end);
            let c = span.kind.colour();
            let drawn = chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(span.start_s, y_lo), (end, y_hi)],
                    c.mix(0.22).filled(),
                )))
                .map_err(drawing_error)?;
            let first_of_label = self.spans[..index].iter().all(|s| s.label != span.label);
            if with_legend && first_of_label {
                drawn.label(span.label.clone()).legend(move |(x, y)| {
                    Rectangle::new([(x, y - 7), (x + 24, y + 7)], c.mix(0.4).filled())
                });
            }
        }
        Ok(())
    }

    fn draw_runs<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        panel: &Panel,
        with_legend: bool,
    ) -> Result<(), String> {
        for (i, run) in self.runs.iter().enumerate() {
            let c = colour(run.controller, i);
            let drawn = chart
                .draw_series(LineSeries::new(
                    run.records
                        .iter()
                        .map(|r| (r.t, (panel.value)(r)))
                        .filter(|(_, v)| v.is_finite()),
                    c.stroke_width(2),
                ))
                .map_err(drawing_error)?;
            if with_legend {
                let label = match run.fell_at_s {
                    Some(t) => format!("{} (fell at {t:.3} s)", run.controller),
                    None => run.controller.to_string(),
                };
                drawn.label(label).legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(3))
                });
            }
        }
        Ok(())
    }

    /// A given reference replaces the runs'; otherwise every run of a scenario has the same
    /// reference, and the longest run's is drawn.
    fn draw_reference<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        panel: &Panel,
        given_points: &[(f64, f64)],
        with_legend: bool,
    ) -> Result<(), String> {
        if let (Some(given), Some(_)) = (self.given, panel.given) {
            for (k, run) in finite_runs(given_points).enumerate() {
                let drawn = chart
                    .draw_series(DashedLineSeries::new(
                        run.iter().copied(),
                        8,
                        6,
                        BLACK.stroke_width(2),
                    ))
                    .map_err(drawing_error)?;
                if with_legend && k == 0 {
                    drawn.label(given.label.clone()).legend(|(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], BLACK.stroke_width(2))
                    });
                }
            }
        } else if let (Some(reference), Some(longest)) = (
            panel.reference,
            self.runs.iter().max_by_key(|run| run.records.len()),
        ) {
            let drawn = chart
                .draw_series(DashedLineSeries::new(
                    longest.records.iter().map(|r| (r.t, reference(r))),
                    8,
                    6,
                    BLACK.stroke_width(2),
                ))
                .map_err(drawing_error)?;
            if with_legend {
                drawn.label("reference x_d, ψ_d (dashed)").legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], BLACK.stroke_width(2))
                });
            }
        }
        Ok(())
    }
}
