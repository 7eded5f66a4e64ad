//! The figures: a closed-loop trajectory (the offline simulator's five panels, so a demo run
//! and a `balance-sim` run look alike, with the daemon's stops and the scenario's pulses
//! shaded) and latency percentile distributions drawn the way HdrHistogram's plotter draws
//! them: x is 1/(1 − percentile) on a log axis, so the tail from 99 % to 99.99 % gets as much
//! room as the body from 0 to 90 %, and y is the latency on a log axis, so a 2 µs busy-poll and
//! a 10 ms host stall fit on one chart; the deadline budget is a line across it.

use std::path::Path;

use balance_client::{FaultCode, Mode};
use balance_plant::closed_loop::{has_fallen, ClosedLoopRun};
use balance_plant::daemon_record::{Record, RecordRow, RecordedCycle};
use balance_plant::plot::plot_comparison_with_reference;
pub use balance_plant::plot::{pulse_spans, PlotError, Reference, Span, SpanKind};
use balance_plant::trajectory_csv::read_trajectory;
use hdrhistogram::Histogram;
use plotters::coord::combinators::{LogCoord, WithKeyPoints};
use plotters::coord::Shift;
use plotters::prelude::*;

/// The spans of a daemon record in which the daemon stood in SafeStop or Fault, one per run of
/// consecutive cycles with the same mode and fault, labelled "daemon in SafeStop
/// (StaleSamples)": from the first such cycle's time to the next cycle's (to the last cycle's
/// when the record ends in it). `time_s` places a cycle on the figure's time axis, or leaves it
/// out (`None`); gap rows neither end nor start a span. Codes this build does not know are
/// named by their number.
pub fn stop_spans(record: &Record, time_s: impl Fn(&RecordedCycle) -> Option<f64>) -> Vec<Span> {
    let mut spans: Vec<Span> = Vec::new();
    // The (mode, fault) of the span being extended, if the previous cycle was in one.
    let mut open: Option<(u32, u32)> = None;
    for row in &record.rows {
        let RecordRow::Cycle(cycle) = row else {
            continue;
        };
        let Some(t_s) = time_s(cycle) else {
            continue;
        };
        let key = (cycle.mode, cycle.fault);
        if let Some(span) = spans.last_mut().filter(|_| open.is_some()) {
            span.end_s = t_s;
        }
        if open == Some(key) {
            continue;
        }
        let kind = match Mode::from_code(cycle.mode) {
            Ok(Mode::SafeStop) => Some(SpanKind::SafeStop),
            Ok(Mode::Fault) => Some(SpanKind::Fault),
            _ => None,
        };
        open = kind.map(|_| key);
        if let Some(kind) = kind {
            let mode = if kind == SpanKind::Fault {
                "Fault"
            } else {
                "SafeStop"
            };
            let cause = FaultCode::from_code(cycle.fault).map_or_else(
                |_| format!("fault code {}", cycle.fault),
                |f| format!("{f:?}"),
            );
            spans.push(Span {
                start_s: t_s,
                end_s: t_s,
                kind,
                label: format!("daemon in {mode} ({cause})"),
            });
        }
    }
    spans
}

/// The legend entry of the reference a daemon record holds.
pub const RECORD_REFERENCE_LABEL: &str = "x_d, ψ_d (daemon, from --record; dashed)";

/// The reference the daemon tracked, from its record: x_d and ψ_d of every cycle that ran the
/// controller ([`RecordedCycle::tracked_reference`]), at the time `time_s` places it on the
/// figure's axis (cycles it leaves out, `None`, are skipped). A placed cycle without one
/// (armed and waiting, stopped, a refused sample) breaks the line, so that a stop does not
/// draw a reference the daemon never tracked; gap rows do not, as dropped records are not a
/// change of reference. Empty when the record holds none (balance-plant's own).
pub fn record_reference(
    record: &Record,
    time_s: impl Fn(&RecordedCycle) -> Option<f64>,
) -> Reference {
    let mut reference = Reference {
        label: RECORD_REFERENCE_LABEL.to_string(),
        ..Reference::default()
    };
    for cycle in record.cycles() {
        let Some(t_s) = time_s(cycle) else {
            continue;
        };
        let [x_d, psi_d] = cycle.tracked_reference().unwrap_or([f64::NAN; 2]);
        reference.x_d.push((t_s, x_d));
        reference.psi_d.push((t_s, psi_d));
    }
    let tracked = reference.x_d.iter().any(|(_, v)| v.is_finite());
    if !tracked {
        reference.x_d.clear();
        reference.psi_d.clear();
    }
    reference
}

/// Draws the trajectory CSV `csv` (balance-plant's or balance-sim's header) into `png`: x with
/// x_d, θ, ψ with ψ_d, i_L and i_R against t, drawn by the simulator's own figure code, with
/// `spans` shaded behind every panel; `label` names the run in the legend. The dashed x_d and
/// ψ_d are `reference` when given (the daemon's, [`record_reference`]), or else the
/// trajectory's own (the scenario's at the plant's time).
pub fn plot_trajectory(
    csv: &Path,
    png: &Path,
    title: &str,
    label: &str,
    spans: &[Span],
    reference: Option<&Reference>,
) -> Result<(), PlotError> {
    let records = read_trajectory(csv).map_err(|e| PlotError {
        file: csv.display().to_string(),
        message: e.to_string(),
    })?;
    if records.is_empty() {
        return Err(PlotError {
            file: csv.display().to_string(),
            message: "no rows after the header".into(),
        });
    }
    let fell_at_s = records.iter().find(|r| has_fallen(&r.state)).map(|r| r.t);
    // The simulator's figure keys its colours by a `&'static str` controller name; one short
    // string per figure drawn is all this leaks.
    let controller: &'static str = Box::leak(label.to_string().into_boxed_str());
    let run = ClosedLoopRun {
        controller,
        records,
        fell_at_s,
    };
    plot_comparison_with_reference(png, title, std::slice::from_ref(&run), spans, reference)
        .map_err(|e| PlotError {
            file: png.display().to_string(),
            message: e.message,
        })
}

/// One curve of a percentile chart: a histogram in nanoseconds and its legend label.
pub struct Series<'a> {
    /// The legend text (the chart appends p50, p99 and max).
    pub label: String,
    /// The distribution, ns.
    pub histogram: &'a Histogram<u64>,
    /// Dashed instead of solid: floors are dashed, the product solid.
    pub dashed: bool,
}

/// Size of a percentile chart without its legend band, px.
pub const LATENCY_SIZE_PX: (u32, u32) = (1400, 900);

/// Height of one legend row, px (17 px text plus spacing), and the band's margin.
const LEGEND_ROW_PX: u32 = 24;
const LEGEND_PAD_PX: u32 = 10;

/// The x positions (1/(1 − p)) that get a tick, and their labels.
const X_TICKS: [(f64, &str); 6] = [
    (2.0, "50%"),
    (10.0, "90%"),
    (100.0, "99%"),
    (1e3, "99.9%"),
    (1e4, "99.99%"),
    (1e5, "99.999%"),
];

/// Points of one curve: (1/(1 − q), µs). HdrHistogram's quantile iteration, five steps per
/// halving of the remaining distance to 100 %; the maximum is placed at x = sample count,
/// where the next step would have fallen.
fn curve(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    let n = h.len() as f64;
    let mut points: Vec<(f64, f64)> = h
        .iter_quantiles(5)
        .map(|v| {
            let q = v.quantile_iterated_to();
            let x = if q < 1.0 { 1.0 / (1.0 - q) } else { n };
            (x.clamp(1.0, n.max(1.0)), v.value_iterated_to() as f64 / 1e3)
        })
        .collect();
    points.push((n.max(1.0), h.max() as f64 / 1e3));
    // Keep x non-decreasing (the clamp can fold the last steps onto n).
    points.dedup_by(|b, a| b.0 <= a.0 && b.1 <= a.1);
    points
}

/// A y tick label in µs: no trailing zeros, thousands as "1 ms", "10 ms".
fn y_tick(v: &f64) -> String {
    if *v >= 1000.0 {
        let ms = v / 1000.0;
        if ms >= 1000.0 {
            format!("{} s", trim(ms / 1000.0))
        } else {
            format!("{} ms", trim(ms))
        }
    } else {
        trim(*v)
    }
}

/// A latency for a legend: three significant digits and a unit ("28.8 µs", "14.4 ms").
pub fn latency_text(us: f64) -> String {
    let (v, unit) = if us >= 1e6 {
        (us / 1e6, "s")
    } else if us >= 1e3 {
        (us / 1e3, "ms")
    } else {
        (us, "µs")
    };
    let digits = if v >= 100.0 {
        0
    } else if v >= 10.0 {
        1
    } else {
        2
    };
    format!("{v:.digits$} {unit}")
}

fn trim(v: f64) -> String {
    let text = format!("{v:.2}");
    text.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// Ticks at 1, 2 and 5 of every decade inside `lo..hi`.
fn decade_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let mut ticks = Vec::new();
    let mut decade = 10f64.powf(lo.log10().floor());
    while decade <= hi {
        for m in [1.0, 2.0, 5.0] {
            let v = decade * m;
            if v >= lo && v <= hi {
                ticks.push(v);
            }
        }
        decade *= 10.0;
    }
    ticks
}

/// The colour of curve `i`: a fixed, high-contrast list first (the tab10 palette), then
/// plotters' 99-colour palette.
fn colour(i: usize) -> RGBColor {
    const TAB10: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    TAB10.get(i).copied().unwrap_or_else(|| {
        let (r, g, b) = Palette99::pick(i).to_rgba().rgb();
        RGBColor(r, g, b)
    })
}

/// A horizontal line across a percentile chart: a limit the latencies are judged by.
pub struct Limit {
    /// The limit, ns.
    pub value_ns: u64,
    /// Its legend text, value included.
    pub label: String,
}

/// The colour of a [`Limit`]: no curve's (the tab10 list has no black).
const LIMIT_COLOUR: RGBColor = RGBColor(0, 0, 0);

/// Draws the percentile distribution of each non-empty series into `png`.
pub fn plot_percentiles(png: &Path, title: &str, series: &[Series<'_>]) -> Result<(), PlotError> {
    plot_percentiles_with_limit(png, title, series, None)
}

/// [`plot_percentiles`] with `limit` drawn across the chart (dashed, black) and named in the
/// legend; the latency axis always reaches it.
pub fn plot_percentiles_with_limit(
    png: &Path,
    title: &str,
    series: &[Series<'_>],
    limit: Option<&Limit>,
) -> Result<(), PlotError> {
    draw_percentiles(png, title, series, limit).map_err(|message| PlotError {
        file: png.display().to_string(),
        message,
    })
}

fn draw_percentiles(
    png: &Path,
    title: &str,
    series: &[Series<'_>],
    limit: Option<&Limit>,
) -> Result<(), String> {
    let series: Vec<&Series<'_>> = series.iter().filter(|s| !s.histogram.is_empty()).collect();
    if series.is_empty() {
        return Err("no samples to plot".into());
    }
    let limit_us = limit.map(|l| l.value_ns as f64 / 1e3);
    let axes = PercentileAxes::around(&series, limit_us);

    // The legend gets its own band under the chart, one row per series, so that it never
    // hides a curve however many rows a suite has.
    let legend_rows = series.len() + usize::from(limit.is_some());
    let legend_px = legend_rows as u32 * LEGEND_ROW_PX + 2 * LEGEND_PAD_PX;
    let size = (LATENCY_SIZE_PX.0, LATENCY_SIZE_PX.1 + legend_px);
    let root = BitMapBackend::new(png, size).into_drawing_area();
    root.fill(&WHITE).map_err(drawing_error)?;
    let root = root
        .titled(title, ("sans-serif", 28))
        .map_err(drawing_error)?;
    let chart_px = root.dim_in_pixel().1.saturating_sub(legend_px);
    let (root, legend) = root.split_vertically(chart_px);
    let mut chart = percentile_chart(&root, &axes)?;
    for (i, s) in series.iter().enumerate() {
        let style = colour(i).stroke_width(3);
        let points = curve(s.histogram);
        if s.dashed {
            chart
                .draw_series(DashedLineSeries::new(points, 10, 6, style))
                .map_err(drawing_error)?;
        } else {
            chart
                .draw_series(LineSeries::new(points, style))
                .map_err(drawing_error)?;
        }
        // Two segments either way; a gap between them marks a dashed (floor) series.
        let gap = if s.dashed { 8 } else { 0 };
        let segments = [(0, 18 - gap / 2), (18 + gap / 2, 36)];
        draw_legend_row(&legend, i, segments, style, series_legend_text(s))?;
    }
    if let (Some(limit), Some(us)) = (limit, limit_us) {
        let style = LIMIT_COLOUR.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(1.0, us), (axes.x_hi, us)],
                14,
                8,
                style,
            ))
            .map_err(drawing_error)?;
        let segments = [(0, 12), (24, 36)];
        draw_legend_row(&legend, series.len(), segments, style, limit.label.clone())?;
    }
    root.present().map_err(drawing_error)?;
    Ok(())
}

fn drawing_error<E: std::error::Error + Send + Sync>(e: DrawingAreaErrorKind<E>) -> String {
    e.to_string()
}

/// The ranges of a percentile chart: x from 1 to `x_hi` (1/(1 − p)), y from `y_lo` to `y_hi`
/// (µs).
struct PercentileAxes {
    x_hi: f64,
    y_lo: f64,
    y_hi: f64,
}

impl PercentileAxes {
    /// Axes that hold every curve of `series` and the limit at `limit_us`.
    fn around(series: &[&Series<'_>], limit_us: Option<f64>) -> Self {
        let most = series.iter().map(|s| s.histogram.len()).max().unwrap_or(1) as f64;
        // The x axis ends at the first power of ten beyond the largest sample count (at least
        // 99 %): further right there is no data.
        let x_hi = 10f64.powf(most.log10().ceil().clamp(2.0, 6.0));
        let y_lo = series
            .iter()
            .map(|s| s.histogram.min().max(1) as f64 / 1e3)
            .fold(f64::INFINITY, f64::min);
        let y_lo = limit_us.map_or(y_lo, |l| y_lo.min(l));
        let y_hi = series
            .iter()
            .map(|s| s.histogram.max() as f64 / 1e3)
            .chain(limit_us)
            .fold(0.0, f64::max);
        // Whole 1-2-5 steps around the data so the extreme curves do not touch the frame.
        let y_lo = decade_ticks(y_lo / 10.0, y_lo)
            .last()
            .copied()
            .unwrap_or(y_lo)
            .max(0.01);
        let y_hi = (y_hi * 1.6).max(y_lo * 10.0);
        Self { x_hi, y_lo, y_hi }
    }
}

/// The chart area of a percentile chart with its log axes, ticks and grid drawn.
fn percentile_chart<'a>(
    root: &DrawingArea<BitMapBackend<'a>, Shift>,
    axes: &PercentileAxes,
) -> Result<PercentileChart<'a>, String> {
    let x_keys: Vec<f64> = X_TICKS
        .iter()
        .map(|(x, _)| *x)
        .filter(|x| *x <= axes.x_hi)
        .collect();
    let mut chart = ChartBuilder::on(root)
        .margin(16)
        // Room for the last percentile label, centred on the right edge.
        .margin_right(48)
        .x_label_area_size(56)
        .y_label_area_size(90)
        .build_cartesian_2d(
            (1.0..axes.x_hi).log_scale().with_key_points(x_keys),
            (axes.y_lo..axes.y_hi)
                .log_scale()
                .with_key_points(decade_ticks(axes.y_lo, axes.y_hi)),
        )
        .map_err(drawing_error)?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency (µs)")
        .x_label_formatter(&|x| {
            X_TICKS
                .iter()
                .find(|(v, _)| (v / x - 1.0).abs() < 1e-6)
                .map(|(_, l)| l.to_string())
                .unwrap_or_default()
        })
        .y_label_formatter(&y_tick)
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 20))
        .bold_line_style(BLACK.mix(0.15))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(drawing_error)?;
    Ok(chart)
}

/// A percentile chart's drawing context: log x over log y, both with fixed ticks.
type PercentileChart<'a> = ChartContext<
    'a,
    BitMapBackend<'a>,
    Cartesian2d<WithKeyPoints<LogCoord<f64>>, WithKeyPoints<LogCoord<f64>>>,
>;

/// A series' legend text: its label, sample count, p50, p99 and maximum.
fn series_legend_text(s: &Series<'_>) -> String {
    let q = |p: f64| s.histogram.value_at_quantile(p) as f64 / 1e3;
    format!(
        "{} ({} samples): p50 {} · p99 {} · max {}",
        s.label,
        s.histogram.len(),
        latency_text(q(0.5)),
        latency_text(q(0.99)),
        latency_text(s.histogram.max() as f64 / 1e3)
    )
}

/// Draws legend row `row`: a sample line of two `segments` (px from the row's start) and
/// `label` after it.
fn draw_legend_row(
    legend: &DrawingArea<BitMapBackend<'_>, Shift>,
    row: usize,
    segments: [(i32, i32); 2],
    style: ShapeStyle,
    label: String,
) -> Result<(), String> {
    let y = (LEGEND_PAD_PX + row as u32 * LEGEND_ROW_PX + LEGEND_ROW_PX / 2) as i32;
    let x = 110;
    for (from, to) in segments {
        legend
            .draw(&PathElement::new(vec![(x + from, y), (x + to, y)], style))
            .map_err(drawing_error)?;
    }
    legend
        .draw(&Text::new(
            label,
            (x + 46, y - 9),
            ("sans-serif", 17).into_font(),
        ))
        .map_err(drawing_error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_and_labels() {
        assert_eq!(
            decade_ticks(0.9, 60.0),
            vec![1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
        );
        assert_eq!(y_tick(&0.5), "0.5");
        assert_eq!(y_tick(&35.0), "35");
        assert_eq!(y_tick(&2000.0), "2 ms");
        assert_eq!(y_tick(&14_500.0), "14.5 ms");
        assert_eq!(latency_text(28.83), "28.8 µs");
        assert_eq!(latency_text(2.583), "2.58 µs");
        assert_eq!(latency_text(14_460.0), "14.5 ms");
    }

    #[test]
    fn stop_spans_run_from_the_first_stopped_cycle_to_the_next_other_one() {
        use balance_plant::daemon_record::RecordGap;
        let cycle = |seq: u64, session_id: u64, mode: Mode, fault: FaultCode| {
            RecordRow::Cycle(RecordedCycle {
                mode: mode.code(),
                fault: fault.code(),
                ..crate::record_fixture::cycle(seq, session_id)
            })
        };
        let (balancing, stale, fall) = (
            (Mode::Balancing, FaultCode::None),
            (Mode::SafeStop, FaultCode::StaleSamples),
            (Mode::Fault, FaultCode::Fall),
        );
        let mut rows = Vec::new();
        for (seq, (mode, fault)) in [
            (1, balancing),
            (2, balancing),
            (3, stale),
            (4, stale),
            (6, stale),
            (7, balancing),
            (8, fall),
            (9, fall),
        ] {
            if seq == 6 {
                rows.push(RecordRow::Gap(RecordGap {
                    line: 0,
                    t_s: 0.0,
                    dropped: 1,
                }));
                // Another driver's cycle is left out: it is not this plant's.
                rows.push(cycle(1, 99, Mode::Fault, FaultCode::NonFiniteOutput));
            }
            rows.push(cycle(seq, 7, mode, fault));
        }
        let record = Record {
            file: "cycles.csv".into(),
            rows,
        };
        let spans = stop_spans(&record, |c| {
            (c.session_id == 7).then(|| (c.seq - 1) as f64 * 1e-3)
        });
        assert_eq!(
            spans,
            vec![
                Span {
                    start_s: 0.002,
                    end_s: 0.006,
                    kind: SpanKind::SafeStop,
                    label: "daemon in SafeStop (StaleSamples)".into(),
                },
                Span {
                    start_s: 0.007,
                    end_s: 0.008,
                    kind: SpanKind::Fault,
                    label: "daemon in Fault (Fall)".into(),
                },
            ]
        );
    }

    #[test]
    fn curve_is_monotonic_and_ends_at_the_maximum() {
        let mut h = crate::hist::new_histogram();
        for v in 1..=10_000u64 {
            crate::hist::record(&mut h, i128::from(v * 100));
        }
        let points = curve(&h);
        assert!(points
            .windows(2)
            .all(|w| w[0].0 <= w[1].0 && w[0].1 <= w[1].1));
        let last = points.last().unwrap();
        assert_eq!(last.0, 10_000.0);
        assert!((last.1 - h.max() as f64 / 1e3).abs() < 1e-9);
    }
}
