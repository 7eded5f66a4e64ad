//! `balancectl watch` on a terminal: the robot and its loop at a glance, redrawn live. What
//! is drawn comes from one pure function, [`render`] (history and the newest telemetry in, a
//! frame out), so a test draws it into ratatui's `TestBackend` and reads the screen back.
//! [`Screen`] owns the terminal: raw mode and the alternate screen from its start until it is
//! dropped, on every way out (a returned error included); ratatui's panic hook restores the
//! terminal before a panic message is printed.

use std::collections::VecDeque;
use std::io;
use std::time::Duration;

use balance_client::{Mode, Stage, Telemetry};
use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph, Sparkline};
use ratatui::{DefaultTerminal, Frame};

use balance_client::status_report::{code_text, micros, mode_text, uptime_text};

/// The counts the view's header shows, named as `Counters::FIELDS` names them (a test holds
/// them to it).
const WATCHED_COUNTS: [&str; 5] = [
    "cycles",
    "deadline_misses",
    "rejected",
    "setpoint_rejections",
    "ring_drops",
];

/// Telemetry messages kept for the sparklines: more than any terminal is wide (a sparkline
/// shows one message a column), 100 s at the daemon's default 10 Hz.
pub const HISTORY_LEN: usize = 1000;

/// Bar heights of the signed sparklines: the visible window's range mapped onto 1..=SCALE.
const SCALE: u64 = 1000;

/// One telemetry message, as far as the plots need it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Point {
    uptime_s: f64,
    theta: f64,
    x: f64,
    x_d: f64,
    command_a: [f64; 2],
    /// End-to-end latency at every percentile, indexed like the message (`Telemetry::P50`).
    e2e_ns: [u64; Telemetry::PERCENTILES],
}

impl Point {
    fn of(t: &Telemetry) -> Point {
        Point {
            uptime_s: t.uptime_ns as f64 / 1e9,
            theta: t.state[Telemetry::STATE_THETA],
            x: t.state[Telemetry::STATE_X],
            x_d: t.reference[Telemetry::REFERENCE_X_D],
            command_a: t.command_a,
            e2e_ns: *t.latency(Stage::EndToEnd),
        }
    }
}

/// The newest [`HISTORY_LEN`] telemetry messages of one daemon run, oldest first.
#[derive(Debug, Default)]
pub struct History {
    points: VecDeque<Point>,
}

impl History {
    /// Adds a message; one from a new daemon run (its uptime went back) starts the history
    /// anew, so that the plots never join two runs.
    pub fn push(&mut self, t: &Telemetry) {
        let point = Point::of(t);
        if self
            .points
            .back()
            .is_some_and(|last| point.uptime_s < last.uptime_s)
        {
            self.points.clear();
        }
        if self.points.len() == HISTORY_LEN {
            self.points.pop_front();
        }
        self.points.push_back(point);
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// The newest `n` points (fewer when there are not that many), oldest first.
    fn newest(&self, n: usize) -> impl Iterator<Item = &Point> + Clone {
        self.points.iter().skip(self.points.len().saturating_sub(n))
    }
}

/// Everything one frame shows.
pub struct WatchView<'a> {
    pub robot: &'a str,
    pub history: &'a History,
    pub latest: &'a Telemetry,
    /// How long no new telemetry has come, once that is longer than `--timeout-ms`.
    pub stale_for: Option<Duration>,
    pub refresh: Duration,
}

/// Draws `view` over the whole frame: a header with the mode, the last transition and the
/// counters, then pitch, position against its reference, both currents and end-to-end
/// latency over the recent history, newest on the right.
pub fn render(frame: &mut Frame<'_>, view: &WatchView<'_>) {
    let [header, theta, x, currents, latency, footer] = Layout::vertical([
        Constraint::Length(5),
        Constraint::Fill(1),
        Constraint::Fill(2),
        Constraint::Fill(1),
        Constraint::Fill(1),
        Constraint::Length(1),
    ])
    .areas(frame.area());
    let [left, right] = Layout::horizontal([Constraint::Fill(1); 2]).areas(currents);
    let [p50, p99] = Layout::horizontal([Constraint::Fill(1); 2]).areas(latency);
    let t = view.latest;
    // One message a column, the newest at the right: a plot shows as many as fit inside its
    // borders (the half-width ones half as far back).
    let points = |area: Rect| {
        view.history
            .newest(usize::from(area.width.saturating_sub(2)))
    };

    frame.render_widget(header_text(view), header);
    frame.render_widget(
        signed_sparkline(
            "\u{3b8} pitch",
            "rad",
            4,
            t.state[Telemetry::STATE_THETA],
            points(theta).map(|p| p.theta),
            Color::Cyan,
        ),
        theta,
    );
    let (x_series, x_d_series) = (series(points(x), |p| p.x), series(points(x), |p| p.x_d));
    frame.render_widget(position_chart(t, &x_series, &x_d_series), x);
    for (area, name, wheel, color) in [
        (left, "i_L", Telemetry::COMMAND_LEFT, Color::Magenta),
        (right, "i_R", Telemetry::COMMAND_RIGHT, Color::Blue),
    ] {
        let currents = points(area).map(move |p| p.command_a[wheel]);
        frame.render_widget(
            signed_sparkline(name, "A", 3, t.command_a[wheel], currents, color),
            area,
        );
    }
    let e2e = t.latency(Stage::EndToEnd);
    for (area, name, percentile, color) in [
        (p50, "p50", Telemetry::P50, Color::Green),
        (p99, "p99", Telemetry::P99, Color::Yellow),
    ] {
        let latencies = points(area).map(move |p| p.e2e_ns[percentile]);
        frame.render_widget(
            latency_sparkline(name, e2e[percentile], latencies, color),
            area,
        );
    }
    frame.render_widget(
        Paragraph::new(Line::from(format!(
            " q or Ctrl-C quits \u{b7} redraw every {} ms \u{b7} {} messages of history \u{b7} \
             latency percentiles since the daemon started",
            view.refresh.as_millis(),
            view.history.len()
        )))
        .style(Style::new().add_modifier(Modifier::DIM)),
        footer,
    );
}

fn mode_color(t: &Telemetry) -> Color {
    match t.decode_mode() {
        Ok(Mode::Balancing) => Color::Green,
        Ok(Mode::Armed) => Color::Cyan,
        Ok(Mode::BringUp) => Color::Magenta,
        Ok(Mode::SafeStop) => Color::Yellow,
        Ok(Mode::Fault) | Err(_) => Color::Red,
        Ok(Mode::Disarmed) => Color::Reset,
    }
}

fn header_text<'a>(view: &WatchView<'_>) -> Paragraph<'a> {
    let t = view.latest;
    let bold = Style::new().add_modifier(Modifier::BOLD);
    // First, so that a narrow terminal cannot cut it off.
    let mut first = Vec::new();
    if let Some(silent) = view.stale_for {
        first.push(Span::styled(
            format!(" [stale: no new telemetry for {} ms] ", silent.as_millis()),
            bold.fg(Color::Red),
        ));
    }
    first.extend([
        Span::raw(" mode "),
        Span::styled(mode_text(t), bold.fg(mode_color(t))),
        Span::raw(format!(
            "   last transition #{}: {}",
            t.counters.transitions,
            code_text(t.decode_transition_cause()),
        )),
    ]);
    // A few counts by their one names (the table of balance_client::Counters).
    let counts: Vec<String> = WATCHED_COUNTS
        .iter()
        .map(|&name| format!("{name} {}", t.counters.get(name).unwrap_or(0)))
        .collect();
    let second = Line::from(format!(" {}", counts.join("   ")));
    let third = Line::from(format!(
        " controller {}   up {}   \u{3c8} {} rad (\u{3c8}_d {})",
        t.controller().unwrap_or("unknown"),
        uptime_text(t.uptime_ns),
        number(t.state[Telemetry::STATE_PSI], 4),
        number(t.reference[Telemetry::REFERENCE_PSI_D], 4),
    ));
    Paragraph::new(vec![Line::from(first), second, third])
        .block(Block::bordered().title(format!(" balancectl watch \u{b7} robot {} ", view.robot)))
}

/// `v` with its sign and `decimals` places, or in scientific notation when that would show
/// fewer than two significant digits: a pitch of 2e-5 rad at rest reads as such, not as 0.
fn number(v: f64, decimals: usize) -> String {
    let smallest_fixed = 10f64.powi(1 - decimals as i32);
    if v != 0.0 && v.abs() < smallest_fixed {
        format!("{v:+.2e}")
    } else {
        format!("{v:+.decimals$}")
    }
}

/// The finite range of `values`, if any value is finite.
fn finite_range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |range, v| match range {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Bars for a quantity with a sign: the window's lowest value is the shortest bar and its
/// highest the tallest (a flat line sits mid-height); a value that is not finite has none.
fn signed_bars(values: impl Iterator<Item = f64> + Clone) -> Vec<Option<u64>> {
    let range = finite_range(values.clone());
    values
        .map(|v| match range {
            Some((lo, hi)) if v.is_finite() && hi > lo => {
                Some(1 + ((v - lo) / (hi - lo) * (SCALE - 1) as f64).round() as u64)
            }
            Some(_) if v.is_finite() => Some(SCALE / 2),
            _ => None,
        })
        .collect()
}

/// A sparkline whose title gives the newest value and the range the bars span.
fn signed_sparkline<'a>(
    name: &str,
    unit: &str,
    decimals: usize,
    now: f64,
    values: impl Iterator<Item = f64> + Clone,
    color: Color,
) -> Sparkline<'a> {
    let range = match finite_range(values.clone()) {
        Some((lo, hi)) => format!("{} \u{2026} {}", number(lo, decimals), number(hi, decimals)),
        None => "no finite value".to_owned(),
    };
    Sparkline::default()
        .block(Block::bordered().title(format!(
            " {name} {} {unit} \u{b7} range {range} ",
            number(now, decimals)
        )))
        .data(signed_bars(values))
        .max(SCALE)
        .style(Style::new().fg(color))
}

/// A latency sparkline: bars from zero, so their heights compare.
fn latency_sparkline<'a>(
    name: &str,
    now_ns: u64,
    values: impl Iterator<Item = u64>,
    color: Color,
) -> Sparkline<'a> {
    let values: Vec<u64> = values.collect();
    let top = values.iter().copied().max().unwrap_or(0);
    Sparkline::default()
        .block(Block::bordered().title(format!(
            " e2e {name} {} \u{b5}s \u{b7} top {} \u{b5}s ",
            micros(now_ns),
            micros(top)
        )))
        .data(values)
        .max(top.max(1))
        .style(Style::new().fg(color))
}

/// `(uptime s, value)` of the finite values among `points`.
fn series<'p>(
    points: impl Iterator<Item = &'p Point>,
    value: fn(&Point) -> f64,
) -> Vec<(f64, f64)> {
    points
        .map(|p| (p.uptime_s, value(p)))
        .filter(|(_, v)| v.is_finite())
        .collect()
}

/// `points` joined by a line in `color`, drawn in braille dots: the finest a terminal gives.
fn braille_line<'a>(name: &'a str, color: Color, points: &'a [(f64, f64)]) -> Dataset<'a> {
    Dataset::default()
        .name(name)
        .marker(Marker::Braille)
        .graph_type(GraphType::Line)
        .style(Style::new().fg(color))
        .data(points)
}

/// x and x_d on one time axis (seconds of daemon uptime) and one scale.
fn position_chart<'a>(t: &Telemetry, x: &'a [(f64, f64)], x_d: &'a [(f64, f64)]) -> Chart<'a> {
    let (lo, hi) = finite_range(x.iter().chain(x_d).map(|&(_, v)| v)).unwrap_or((0.0, 0.0));
    // A flat line still needs a span to be drawn in.
    let pad = ((hi - lo) * 0.05).max(1e-3);
    let (y_lo, y_hi) = (lo - pad, hi + pad);
    let (t_lo, t_hi) = finite_range(x.iter().chain(x_d).map(|&(s, _)| s)).unwrap_or((0.0, 0.0));
    let t_hi = t_hi.max(t_lo + 1e-3);
    let label = Style::new().add_modifier(Modifier::DIM);
    let title = Line::from(vec![
        Span::raw(" "),
        Span::styled(
            format!("x {:+.3} m", t.state[Telemetry::STATE_X]),
            Style::new().fg(Color::Cyan),
        ),
        Span::raw(" against "),
        Span::styled(
            format!("x_d {:+.3} m", t.reference[Telemetry::REFERENCE_X_D]),
            Style::new().fg(Color::Yellow),
        ),
        Span::raw(" "),
    ]);
    Chart::new(vec![
        braille_line("x_d", Color::Yellow, x_d),
        braille_line("x", Color::Cyan, x),
    ])
    .block(Block::bordered().title(title))
    .x_axis(
        Axis::default()
            .bounds([t_lo, t_hi])
            .labels([format!("{t_lo:.1} s"), format!("{t_hi:.1} s")])
            .style(label),
    )
    .y_axis(
        Axis::default()
            .bounds([y_lo, y_hi])
            .labels([format!("{y_lo:+.3}"), format!("{y_hi:+.3}")])
            .style(label),
    )
}

/// Keys and terminal events, in the terms of the watch loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// `q` or Ctrl-C: leave.
    Quit,
    /// The terminal was resized: draw again now.
    Redraw,
    /// Nothing the loop acts on.
    Nothing,
}

/// The terminal in raw mode on the alternate screen, for as long as this lives.
pub struct Screen {
    terminal: DefaultTerminal,
}

impl Screen {
    /// Raw mode and the alternate screen; on failure the terminal is left as it was.
    pub fn start() -> io::Result<Screen> {
        match ratatui::try_init() {
            Ok(terminal) => Ok(Screen { terminal }),
            Err(e) => {
                let _ = ratatui::try_restore();
                Err(e)
            }
        }
    }

    pub fn draw(&mut self, view: &WatchView<'_>) -> io::Result<()> {
        self.terminal.draw(|frame| render(frame, view)).map(drop)
    }

    /// Waits up to `wait` for a key or a resize. In raw mode Ctrl-C is a key, not SIGINT.
    pub fn input(&self, wait: Duration) -> io::Result<Input> {
        if !event::poll(wait)? {
            return Ok(Input::Nothing);
        }
        Ok(match event::read()? {
            Event::Key(key) if key.kind == KeyEventKind::Press => match key.code {
                KeyCode::Char('q' | 'Q') => Input::Quit,
                KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => Input::Quit,
                _ => Input::Nothing,
            },
            Event::Resize(..) => Input::Redraw,
            _ => Input::Nothing,
        })
    }
}

impl Drop for Screen {
    fn drop(&mut self) {
        // Nothing is left to tell about a failure here: stderr may be the terminal itself.
        let _ = ratatui::try_restore();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use balance_client::{Counters, FaultCode, TransitionCause};

    #[test]
    fn the_watched_counts_are_named_as_the_counters_name_them() {
        for name in WATCHED_COUNTS {
            assert!(Counters::zeroed().get(name).is_some(), "{name}");
        }
    }
    use ratatui::backend::TestBackend;
    use ratatui::buffer::Buffer;
    use ratatui::Terminal;

    fn telemetry(seq: u64, theta: f64) -> Telemetry {
        let mut t = Telemetry {
            seq,
            uptime_ns: seq * 100_000_000,
            counters: Counters {
                cycles: 4242,
                deadline_misses: 3,
                rejected: 2,
                transitions: 7,
                ..Counters::zeroed()
            },
            mode: Mode::Fault.code(),
            fault: FaultCode::Fall.code(),
            last_transition_cause: TransitionCause::Fault.code(),
            ..Telemetry::zeroed()
        };
        t.state[Telemetry::STATE_THETA] = theta;
        t.state[Telemetry::STATE_X] = 0.5;
        t.reference[Telemetry::REFERENCE_X_D] = 1.0;
        t.command_a = [1.5, -2.25];
        t.latency_ns[Stage::EndToEnd.index()][Telemetry::P50] = 12_345;
        t.latency_ns[Stage::EndToEnd.index()][Telemetry::P99] = 45_678;
        t.set_controller("ahsmc");
        t
    }

    fn rows(buffer: &Buffer) -> Vec<String> {
        let area = buffer.area;
        (0..area.height)
            .map(|y| (0..area.width).map(|x| buffer[(x, y)].symbol()).collect())
            .collect()
    }

    /// The screen of `view` drawn on a `width` x `height` terminal, one string a row.
    fn draw(view: &WatchView<'_>, width: u16, height: u16) -> Vec<String> {
        let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
        terminal.draw(|frame| render(frame, view)).unwrap();
        rows(terminal.backend().buffer())
    }

    fn history_of(messages: &[Telemetry]) -> History {
        let mut history = History::default();
        for t in messages {
            history.push(t);
        }
        history
    }

    /// The view of robot `sim` with fresh telemetry, refreshed every 100 ms.
    fn fresh_view<'a>(history: &'a History, latest: &'a Telemetry) -> WatchView<'a> {
        WatchView {
            robot: "sim",
            history,
            latest,
            stale_for: None,
            refresh: Duration::from_millis(100),
        }
    }

    #[test]
    fn the_frame_shows_the_robot_the_mode_and_the_last_transition() {
        let messages: Vec<_> = (1..=20).map(|i| telemetry(i, 0.001 * i as f64)).collect();
        let history = history_of(&messages);
        let latest = telemetry(21, 0.0123);
        let view = fresh_view(&history, &latest);
        let screen = draw(&view, 120, 32).join("\n");
        for expected in [
            "robot sim",
            "mode fault (fall)",
            "last transition #7: fault",
            "controller ahsmc",
            "cycles 4242",
            "deadline_misses 3",
            "rejected 2",
            "\u{3b8} pitch +0.0123 rad",
            "range +0.0010 \u{2026} +0.0200",
            "x +0.500 m against x_d +1.000 m",
            "i_L +1.500 A",
            "i_R -2.250 A",
            "e2e p50 12.345 \u{b5}s \u{b7} top 12.345 \u{b5}s",
            "e2e p99 45.678 \u{b5}s \u{b7} top 45.678 \u{b5}s",
            "20 messages of history",
        ] {
            assert!(screen.contains(expected), "no {expected:?} in\n{screen}");
        }
        assert!(!screen.contains("stale"), "{screen}");
    }

    /// Bar heights in eighths of a row, column by column, inside the bordered block whose
    /// title row contains `title` (the first such block from the left).
    fn bar_heights(screen: &[String], title: &str) -> Vec<usize> {
        const LEVELS: &str = " \u{2581}\u{2582}\u{2583}\u{2584}\u{2585}\u{2586}\u{2587}\u{2588}";
        let top = screen
            .iter()
            .position(|row| row.contains(title))
            .unwrap_or_else(|| panic!("no {title:?} block in\n{}", screen.join("\n")));
        let row: Vec<char> = screen[top].chars().collect();
        let left = screen[top][..screen[top].find(title).unwrap()]
            .chars()
            .count();
        let left = row[..left].iter().rposition(|&c| c == '\u{250c}').unwrap();
        let right = left + row[left..].iter().position(|&c| c == '\u{2510}').unwrap();
        let inner: Vec<Vec<char>> = screen[top + 1..]
            .iter()
            .map(|r| r.chars().collect::<Vec<char>>())
            .take_while(|r| r[left] != '\u{2514}')
            .collect();
        assert!(!inner.is_empty(), "the {title:?} block has no inner row");
        (left + 1..right)
            .map(|x| {
                inner
                    .iter()
                    .map(|r| LEVELS.chars().position(|b| b == r[x]).unwrap_or(8))
                    .sum()
            })
            .collect()
    }

    #[test]
    fn the_pitch_sparkline_rises_with_the_pitch_from_the_left() {
        let messages: Vec<_> = (1..=8).map(|i| telemetry(i, 0.01 * i as f64)).collect();
        let history = history_of(&messages);
        let view = fresh_view(&history, &messages[7]);
        let heights = bar_heights(&draw(&view, 80, 24), "\u{3b8} pitch");
        assert!(heights[..8].windows(2).all(|w| w[0] <= w[1]), "{heights:?}");
        assert!(heights[0] < heights[7], "{heights:?}");
        assert!(
            heights[8..].iter().all(|&h| h == 0),
            "only 8 messages: {heights:?}"
        );
    }

    #[test]
    fn a_half_width_sparkline_shows_the_newest_messages() {
        // 150 messages at 0 A, then 50 rising: wider than the i_L block, so it shows only the
        // rise if it shows the newest, and a flat line if it showed the oldest.
        let messages: Vec<_> = (1..=200u64)
            .map(|i| {
                let mut t = telemetry(i, 0.0);
                t.command_a[Telemetry::COMMAND_LEFT] = i.saturating_sub(150) as f64;
                t
            })
            .collect();
        let history = history_of(&messages);
        let view = fresh_view(&history, &messages[199]);
        let heights = bar_heights(&draw(&view, 80, 24), "i_L");
        assert!(heights.len() < 50, "the block is narrower than the rise");
        assert!(heights.windows(2).all(|w| w[0] <= w[1]), "{heights:?}");
        assert!(heights[0] < heights[heights.len() - 1], "{heights:?}");
        // Rising all the way: not a flat stretch of 0 A (older messages) before the rise.
        let lowest = heights.iter().filter(|&&h| h == heights[0]).count();
        assert!(lowest < heights.len() / 4, "{heights:?}");
    }

    #[test]
    fn stale_telemetry_is_said_on_screen() {
        let latest = telemetry(1, 0.0);
        let history = history_of(&[latest]);
        let view = WatchView {
            stale_for: Some(Duration::from_millis(2500)),
            ..fresh_view(&history, &latest)
        };
        // Narrow: the warning comes before anything a narrow terminal cuts off.
        let screen = draw(&view, 60, 24).join("\n");
        assert!(
            screen.contains("[stale: no new telemetry for 2500 ms]"),
            "{screen}"
        );
    }

    #[test]
    fn a_tiny_terminal_or_non_finite_values_draw_without_panicking() {
        let mut broken = telemetry(1, f64::NAN);
        broken.state[Telemetry::STATE_X] = f64::INFINITY;
        broken.command_a = [f64::NAN, f64::NEG_INFINITY];
        let history = history_of(&[broken, telemetry(2, 0.1)]);
        for (width, height) in [(1, 1), (10, 5), (80, 24)] {
            let view = fresh_view(&history, &broken);
            let screen = draw(&view, width, height);
            assert_eq!(screen.len(), usize::from(height));
        }
    }

    #[test]
    fn the_history_is_bounded_and_starts_anew_with_a_new_daemon_run() {
        let mut history = History::default();
        for i in 1..=(HISTORY_LEN as u64 + 5) {
            history.push(&telemetry(i, 0.0));
        }
        assert_eq!(history.len(), HISTORY_LEN);
        assert_eq!(
            history.newest(1).next().unwrap().uptime_s,
            (HISTORY_LEN as u64 + 5) as f64 * 0.1
        );
        // A restarted daemon: its uptime is back near zero.
        history.push(&telemetry(1, 0.0));
        assert_eq!(history.len(), 1);
    }

    #[test]
    fn small_values_keep_their_digits() {
        assert_eq!(number(0.0123, 4), "+0.0123");
        assert_eq!(number(0.001, 4), "+0.0010");
        assert_eq!(number(-2.1e-5, 4), "-2.10e-5");
        assert_eq!(number(0.0, 4), "+0.0000");
        assert_eq!(number(-2.25, 3), "-2.250");
        assert_eq!(number(f64::NAN, 3), "NaN");
    }

    #[test]
    fn signed_bars_span_the_window_and_leave_out_what_is_not_finite() {
        let bars = signed_bars([-1.0, 0.0, 1.0, f64::NAN].into_iter());
        assert_eq!(bars, vec![Some(1), Some(501), Some(SCALE), None]);
        assert_eq!(
            signed_bars([2.0, 2.0].into_iter()),
            vec![Some(SCALE / 2); 2]
        );
        assert_eq!(signed_bars([f64::NAN].into_iter()), vec![None]);
    }
}
