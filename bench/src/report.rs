//! `report.md` of the latency suite: machine, floors, product, ratios, scaling, goals. Every
//! number in it is computed from this run's measurements; a row that did not run says why.

use std::fmt::Write as _;

use hdrhistogram::Histogram;

use crate::chain::{ChainRun, Upright};
use crate::compute::linear_fit;
use crate::fleet::FleetRun;
use crate::hist::{percentiles, samples_to_resolve, share_above, QUANTILES, QUANTILE_LABELS};
use crate::product::{DaemonSpec, PairRun, Recording};
use crate::results::{
    budget_for, policy_text, us_percentiles, DriverRow, ProductRow, RecordingCost, RecordingRow,
    Results, BUDGET_US,
};

/// The goals the suite checks, as the project states them.
pub const GOALS: [&str; 4] = [
    "event p50 within 1.2× of (raw iceoryx2 event one-way p50 + controller compute p50)",
    "hybrid p50 within 2× of spin p50 at < 10 % of a core",
    "deadline misses at 1 kHz with a 500 µs budget no more than the timer floor's share of \
     wake-ups later than the budget",
    "lockstep over IPC with the default event wait ≥ 100 000 cycles/s",
];

/// Goal 4's rate, cycles a second (issue 20: the poll round trip of iceoryx2 allows about
/// 350 000).
pub const LOCKSTEP_GOAL_CYCLES_S: f64 = 100_000.0;

/// Builds the Markdown text.
pub struct Report<'a> {
    r: &'a Results,
    out: String,
}

fn fmt_us(v: f64) -> String {
    format!("{v:.*}", decimals(v))
}

/// The decimals [`fmt_us`] gives `v`: three significant digits from 10 µs on, like the
/// histograms themselves.
fn decimals(v: f64) -> usize {
    if v >= 100.0 {
        0
    } else if v >= 10.0 {
        1
    } else {
        2
    }
}

/// More decimals than any value of this report carries (ns in µs is 3, × 1.2 adds one).
const MAX_DECIMALS: usize = 9;

/// `a` and `b` printed with the same decimals, at least `min`, and as many more as it takes
/// for two different values to print differently. A verdict compares exact values; printed
/// with the usual rounding they can read the same ("0.167 % vs 0.167 %, not met"), and then
/// the reader cannot see why the verdict went the way it did. Rounding is monotonic, so two
/// texts that differ at the same decimals are in the order of their values.
fn apart(a: f64, b: f64, min: usize) -> (String, String) {
    let mut d = min;
    while a != b && d < MAX_DECIMALS && format!("{a:.d$}") == format!("{b:.d$}") {
        d += 1;
    }
    (format!("{a:.d$}"), format!("{b:.d$}"))
}

/// Two latencies, µs, for a comparison: [`fmt_us`]'s precision of the finer one, then
/// [`apart`].
fn us_apart(a: f64, b: f64) -> (String, String) {
    apart(a, b, decimals(a).max(decimals(b)))
}

/// Two shares (0..=1) for a comparison, in one unit: ppm when both are below 100 ppm, as
/// [`percent`] would print them, else %; then [`apart`].
fn percent_apart(a: f64, b: f64) -> (String, String) {
    if a == b {
        return (percent(a), percent(b));
    }
    let (scale, min, unit) = if a < 0.0001 && b < 0.0001 {
        (1e6, 2, "ppm")
    } else {
        (100.0, 3, "%")
    };
    let (a, b) = apart(a * scale, b * scale, min);
    (format!("{a} {unit}"), format!("{b} {unit}"))
}

/// Marks a percentile that its row's sample count does not resolve.
const UNRESOLVED: &str = "†";

/// Whether `samples` resolve column `i` of [`QUANTILE_LABELS`] (the max always is).
fn resolved(i: usize, samples: u64) -> bool {
    QUANTILES
        .get(i)
        .is_none_or(|q| samples >= samples_to_resolve(*q))
}

/// The mark column `i` gets in a row of `samples`: [`UNRESOLVED`] or nothing.
fn mark(i: usize, samples: u64) -> &'static str {
    if resolved(i, samples) {
        ""
    } else {
        UNRESOLVED
    }
}

/// Percentile cell `i` of a row of `samples`.
fn cell(v: f64, i: usize, samples: u64) -> String {
    format!("{}{}", fmt_us(v), mark(i, samples))
}

fn cells(p: Option<[f64; 6]>, samples: u64) -> String {
    match p {
        Some(p) => p
            .iter()
            .enumerate()
            .map(|(i, v)| cell(*v, i, samples))
            .collect::<Vec<_>>()
            .join(" | "),
        None => ["–"; 6].join(" | "),
    }
}

/// What a marked cell of an HdrHistogram table is instead of a tail estimate.
const EQUALS_MAX: &str = "the value equals the row's max, not a tail estimate";

/// The percentile columns (indices into [`QUANTILES`]) of a table with all of them.
const EVERY_PERCENTILE: &[usize] = &[0, 1, 2, 3, 4];

/// The percentile columns of a table with p50 and p99 only.
const P50_P99: &[usize] = &[0, 2];

/// The line under a table whose rows hold `samples` each (rows without samples show no
/// numbers and are skipped) and which shows the percentile columns `shown`: which of them some
/// row has too few samples for, and what such a cell is instead (`what`). `None` when every
/// shown cell is resolved.
fn tail_legend(
    samples: impl IntoIterator<Item = u64>,
    shown: &[usize],
    what: &str,
) -> Option<String> {
    let fewest = samples.into_iter().filter(|n| *n > 0).min()?;
    let short: Vec<String> = shown
        .iter()
        .filter(|i| !resolved(**i, fewest))
        .map(|i| {
            format!(
                "{} needs {}",
                QUANTILE_LABELS[*i],
                samples_to_resolve(QUANTILES[*i])
            )
        })
        .collect();
    (!short.is_empty()).then(|| {
        format!(
            "{UNRESOLVED} fewer samples than the percentile needs ({}): {what}.",
            short.join(", ")
        )
    })
}

fn percent(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v < 0.0001 {
        format!("{:.2} ppm", v * 1e6)
    } else {
        format!("{:.3} %", v * 100.0)
    }
}

fn header(columns: &[&str]) -> String {
    let mut s = format!("| {} |\n|", columns.join(" | "));
    for _ in columns {
        s.push_str("---|");
    }
    s.push('\n');
    s
}

fn quantile_columns(first: &[&str], last: &[&str]) -> String {
    let mut cols: Vec<&str> = first.to_vec();
    cols.extend(QUANTILE_LABELS);
    cols.extend(last);
    header(&cols)
}

/// Percentile cell `i` of an exit report's [`balanced::stats::StageLatency`], given in ns.
fn ns_cell(ns: u64, i: usize, samples: u64) -> String {
    cell(ns as f64 / 1e3, i, samples)
}

/// One histogram's percentiles (µs) and its sample count: what a cell and its mark need.
#[derive(Debug, Clone, Copy)]
struct Measured {
    p: [f64; 6],
    samples: u64,
}

impl Measured {
    fn of(h: Option<&Histogram<u64>>) -> Option<Measured> {
        Some(Measured {
            p: us_percentiles(h)?,
            samples: h?.len(),
        })
    }

    /// The p50 and p99 cells, µs, each with the digits its sample count resolves.
    fn p50_p99(&self) -> [String; 2] {
        [
            cell(self.p[0], 0, self.samples),
            cell(self.p[2], 2, self.samples),
        ]
    }
}

/// A product row against its floor.
struct RatioRow {
    product: String,
    floor: String,
    p: Measured,
    f: Measured,
}

/// Column `i` of a ratio row: product ÷ floor with both values, marked when either side has
/// too few samples for the percentile.
fn ratio_cell(p: &Measured, f: &Measured, i: usize) -> String {
    let (pv, fv) = (p.p[i], f.p[i]);
    if fv <= 0.0 {
        return "–".into();
    }
    let m = if resolved(i, p.samples) && resolved(i, f.samples) {
        ""
    } else {
        UNRESOLVED
    };
    format!("{:.2}×{m} ({} / {})", pv / fv, fmt_us(pv), fmt_us(fv))
}

/// Samples of a histogram that may be missing.
fn samples(h: Option<&Histogram<u64>>) -> u64 {
    h.map_or(0, Histogram::len)
}

fn count(h: Option<&Histogram<u64>>) -> String {
    samples(h).to_string()
}

/// The deadline-miss cell of a product row. The periodic trigger's share, often large, comes
/// from its design, not from a fault, so the cell says why where the number is.
fn product_misses(spec: &DaemonSpec, run: &PairRun) -> String {
    if spec.trigger != "periodic" {
        return misses(run);
    }
    let p50 = |tag| us_percentiles(run.stage(tag)).map(|p| p[0]);
    format!(
        "{}, {}",
        misses(run),
        tick_wait(p50("wake"), p50("periodic_lateness"))
    )
}

/// Why a periodic trigger misses, in one phrase: it answers the newest sample at its own timer
/// tick, so a sample first waits for that tick, and the budget (stamp → command published)
/// counts the wait. The wait is wake latency (stamp → awake) less timer lateness (tick →
/// awake), estimated from their p50s (µs) when both were measured.
fn tick_wait(wake_p50_us: Option<f64>, lateness_p50_us: Option<f64>) -> String {
    let here = match (wake_p50_us, lateness_p50_us) {
        (Some(wake), Some(late)) => {
            format!(" (≈ {} µs at p50 here)", fmt_us((wake - late).max(0.0)))
        }
        _ => String::new(),
    };
    format!(
        "by design: each sample waits for the daemon's next timer tick{here} and the budget \
         counts that wait"
    )
}

fn misses(run: &PairRun) -> String {
    format!(
        "{} / {} ({})",
        run.report.counters.deadline_misses,
        run.report.counters.cycles,
        percent(run.miss_rate())
    )
}

/// The daemon's logged mode changes, quoted.
fn transitions(run: &PairRun) -> String {
    if run.transitions.is_empty() {
        "none logged".into()
    } else {
        run.transitions
            .iter()
            .map(|t| format!("`{t}`"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// How long the plant ran, or when its robot fell.
fn plant(run: &PairRun) -> String {
    match run.fell_at_s {
        Some(t) => format!("**fell at {t:.2} s**"),
        None => format!("{} periods, upright", run.plant_cycles),
    }
}

fn cpu(run: &PairRun) -> String {
    run.cpu
        .map(|c| format!("{:.1} %", c.share * 100.0))
        .unwrap_or_else(|| "not readable".into())
}

impl<'a> Report<'a> {
    /// A report of `results`.
    pub fn new(results: &'a Results) -> Report<'a> {
        Report {
            r: results,
            out: String::new(),
        }
    }

    /// The whole document.
    pub fn render(mut self) -> String {
        self.title();
        self.headroom();
        self.machine();
        self.floors();
        self.product();
        self.recording();
        self.drivers();
        self.chain();
        self.fleet();
        self.ratios();
        self.scaling();
        self.goals();
        self.files();
        self.out
    }

    fn line(&mut self, text: &str) {
        self.out.push_str(text);
        self.out.push('\n');
    }

    /// `text` and the blank line that ends a Markdown paragraph, heading or list.
    fn paragraph(&mut self, text: &str) {
        self.line(text);
        self.line("");
    }

    /// A table's legend and the blank line after it, when there is one.
    fn legend(&mut self, legend: Option<String>) {
        if let Some(legend) = legend {
            self.paragraph(&legend);
        }
    }

    fn title(&mut self) {
        let o = &self.r.options;
        self.paragraph("# balanced latency suite");
        self.paragraph(&format!("`{}`", o.command_line));
        self.paragraph(&format!(
            "{} Hz, {} s per floor and product row{}, control side CPU {} at SCHED_FIFO {}, \
             plant side CPU {} at {}; load: {}. Suite wall time {:.0} s. Latencies in µs; \
             percentiles are HdrHistogram values (3 significant digits).",
            o.rate_hz,
            o.duration.as_secs_f64(),
            if o.quick { " (--quick)" } else { "" },
            o.control_cpu.map_or("any".into(), |c| c.to_string()),
            o.priority,
            o.plant_cpu.map_or("any".into(), |c| c.to_string()),
            policy_text(o.plant_priority),
            self.r.load.as_deref().unwrap_or("none"),
            self.r.wall.as_secs_f64()
        ));
    }

    /// The one line near the top: how close the control loop runs to the machine's limit.
    fn headroom(&mut self) {
        let rate_hz = self.r.options.rate_hz;
        let event = self.r.products.iter().find(|p| p.key == "event");
        let e2e = match event.map(|row| &row.outcome) {
            None => Err("the event row was not run".to_string()),
            Some(Err(why)) => Err(format!("the event row did not run: {why}")),
            Some(Ok(run)) => Measured::of(run.stage("end_to_end"))
                .ok_or_else(|| "the event row has no end-to-end samples".to_string()),
        };
        let budget_us = event.map_or(budget_for(rate_hz), |row| row.spec.budget_us);
        let period_us = 1e6 / f64::from(rate_hz.max(1));
        let name = event.map_or("on-state trigger, event wait", |row| &row.name);
        let line = headroom_line(name, e2e, self.timer_floor(), period_us, budget_us);
        self.paragraph(&line);
    }

    fn machine(&mut self) {
        let m = &self.r.machine;
        self.paragraph("## Machine");
        self.out.push_str(&header(&["", ""]));
        for (k, v) in [
            ("kernel", format!("{} ({})", m.kernel, m.kernel_version)),
            ("preemption", m.preemption.clone()),
            ("CPU", m.cpu.clone()),
            ("RT throttling", m.rt_throttling.clone()),
            ("date", m.date.clone()),
            ("commit", m.commit.clone()),
            (
                "load average (1, 5, 15 min)",
                format!(
                    "{} at the start, {} at the end (the end value includes the suite's own processes)",
                    m.load_before, self.r.load_after
                ),
            ),
        ] {
            self.line(&format!("| {k} | {v} |"));
        }
        self.line("");
    }

    fn floors(&mut self) {
        self.paragraph("## Floors (same run)");
        let table = quantile_columns(&["floor", "samples"], &["notes"]);
        self.out.push_str(&table);
        for f in &self.r.floors {
            for (tag, h) in &f.histograms {
                let leg = match *tag {
                    "one_way" => ", one way",
                    "round_trip" => ", round trip",
                    _ => "",
                };
                let notes = if *tag == "round_trip" { "" } else { &f.notes };
                self.line(&format!(
                    "| {}{leg} | {} | {} | {notes} |",
                    f.name,
                    h.len(),
                    cells(us_percentiles(Some(h)), h.len())
                ));
            }
        }
        self.line("");
        let counts = self
            .r
            .floors
            .iter()
            .flat_map(|f| f.histograms.iter().map(|(_, h)| h.len()));
        self.legend(tail_legend(counts, EVERY_PERCENTILE, EQUALS_MAX));
        for f in &self.r.floors {
            self.line(&format!("- **{}**: {}.", f.name, f.what));
        }
        match &self.r.cyclictest {
            Ok((command, summary)) => {
                self.line(&format!("- cyclictest: `{command}` → `{summary}`"))
            }
            Err(why) => self.line(&format!("- cyclictest: {why}.")),
        }
        self.line("");
    }

    fn product(&mut self) {
        self.paragraph("## The product: balanced + balance-plant (paper-nominal, realtime)");
        self.paragraph(
            "Separate processes over iceoryx2; end-to-end is the plant's state stamp → the \
             daemon's command published (daemon `--hlog`); misses are the daemon report's \
             deadline misses over its cycles; CPU is the control thread's CPU time over the \
             plant's run; spin duty is the daemon's own count of time spent spinning over its \
             run, and for the hybrid wait the waits its spin-duty cap sent to the event.",
        );
        self.product_table();
        self.product_stages();
        self.product_notes();
        self.line("");
    }

    /// One row per wait strategy: end-to-end percentiles, misses, CPU; then the rows that
    /// did not run, and why.
    fn product_table(&mut self) {
        let table = quantile_columns(
            &["wait strategy", "samples"],
            &[
                "deadline misses",
                "control thread CPU",
                "spin duty (hybrid fallbacks)",
                "allocator fallbacks",
                "plant",
            ],
        );
        self.out.push_str(&table);
        let mut skipped = Vec::new();
        let mut sources = Vec::new();
        for row in &self.r.products {
            match &row.outcome {
                Ok(run) => {
                    let e2e = run.stage("end_to_end");
                    self.line(&format!(
                        "| {} (budget {} µs) | {} | {} | {} | {} | {} | {} | {} |",
                        row.name,
                        row.spec.budget_us,
                        count(e2e),
                        cells(us_percentiles(e2e), samples(e2e)),
                        product_misses(&row.spec, run),
                        cpu(run),
                        spin_duty(&run.report),
                        run.report.counters.allocator_fallbacks,
                        plant(run)
                    ));
                    if let Some(c) = run.cpu {
                        if !sources.contains(&c.source.describe()) {
                            sources.push(c.source.describe());
                        }
                    }
                }
                Err(why) => skipped.push(format!("- **{}**: {why}", row.name)),
            }
        }
        self.line("");
        let e2e_counts = self.ran().map(|(_, run)| samples(run.stage("end_to_end")));
        self.legend(tail_legend(e2e_counts, EVERY_PERCENTILE, EQUALS_MAX));
        if !sources.is_empty() {
            self.paragraph(&format!("CPU source: {}.", sources.join("; ")));
        }
        for s in skipped {
            self.line(&s);
        }
        self.line("");
    }

    /// Each product row's stages: where its end-to-end time went.
    fn product_stages(&mut self) {
        self.paragraph("Stages (p50 / p99 / max, µs):");
        self.out.push_str(&header(&[
            "wait strategy",
            "wake latency",
            "compute",
            "publish",
            "periodic lateness",
        ]));
        const STAGES: [&str; 4] = ["wake", "compute", "publish", "periodic_lateness"];
        let stage = |run: &PairRun, tag: &str| {
            let (h, n) = (run.stage(tag), samples(run.stage(tag)));
            match us_percentiles(h) {
                Some(p) => format!(
                    "{} / {} / {}",
                    cell(p[0], 0, n),
                    cell(p[2], 2, n),
                    fmt_us(p[5])
                ),
                None => "–".into(),
            }
        };
        for (row, run) in self.ran() {
            let [wake, compute, publish, lateness] = STAGES.map(|tag| stage(run, tag));
            self.line(&format!(
                "| {} | {wake} | {compute} | {publish} | {lateness} |",
                row.name
            ));
        }
        self.line("");
        let stage_counts = self
            .ran()
            .flat_map(|(_, run)| STAGES.map(|tag| samples(run.stage(tag))));
        self.legend(tail_legend(stage_counts, P50_P99, EQUALS_MAX));
    }

    /// Each row's plant and real-time summary, and why the periodic trigger's end-to-end is
    /// not comparable with the others'.
    fn product_notes(&mut self) {
        for row in &self.r.products {
            if let Ok(run) = &row.outcome {
                self.line(&format!(
                    "- {}: `{}`; `{}`",
                    row.name, run.plant_line, run.report.rt.summary
                ));
                if run.fell_at_s.is_some() {
                    self.line(&format!(
                        "  - the robot fell; the daemon's mode changes: {}",
                        transitions(run)
                    ));
                }
            }
        }
        if self
            .r
            .products
            .iter()
            .any(|p| p.key == "periodic" && p.outcome.is_ok())
        {
            self.line(
                "- The periodic trigger's end-to-end includes each sample's wait for the daemon's \
                 tick (wake latency − periodic lateness), set by the phase between the plant's \
                 clock and the daemon's timer: both tick at the same rate but start \
                 independently, and each moves its grid after a late enough wake-up (the plant \
                 after half a period, the daemon after a whole one), so the wait is anywhere up \
                 to one period and can change within a run. Its timer lateness, \
                 against the timer floor under Ratios, is the comparable number.",
            );
        }
    }

    /// The timer floor's wake-up lateness: the host's noise, beside which the report reads
    /// the product's numbers.
    fn timer_floor(&self) -> Option<Measured> {
        Measured::of(self.r.floor("timer").and_then(|f| f.get("lateness")))
    }

    /// The product rows that ran, with their runs.
    fn ran(&self) -> impl Iterator<Item = (&'a ProductRow, &'a PairRun)> {
        let products: &'a [ProductRow] = &self.r.products;
        products
            .iter()
            .filter_map(|row| row.outcome.as_ref().ok().map(|run| (row, run)))
    }

    /// Each product row against its floor, per percentile.
    fn ratio_rows(&self) -> Vec<RatioRow> {
        let r = self.r;
        let mut rows = Vec::new();
        let mut push = |product: &str, floor: &str, p: Option<Measured>, f: Option<Measured>| {
            if let (Some(p), Some(f)) = (p, f) {
                rows.push(RatioRow {
                    product: product.into(),
                    floor: floor.into(),
                    p,
                    f,
                });
            }
        };
        // The floor's percentiles plus the row's compute p50; the floor's count resolves them
        // (a p50 needs only two compute samples).
        let floor_plus_compute = |floor_key: &str, run: &PairRun| {
            let floor = Measured::of(r.floor(floor_key).and_then(|f| f.get("one_way")))?;
            let compute = us_percentiles(run.stage("compute"))?[0];
            Some(Measured {
                p: floor.p.map(|v| v + compute),
                ..floor
            })
        };
        let e2e = |run: &PairRun| Measured::of(run.stage("end_to_end"));
        if let Some(run) = r.product("event") {
            for (key, name) in [
                (
                    "transport-raw-event",
                    "raw iceoryx2 event one way + compute p50",
                ),
                (
                    "transport-ports",
                    "Driver ↔ ControlPorts one way + compute p50",
                ),
            ] {
                push("event", name, e2e(run), floor_plus_compute(key, run));
            }
        }
        for key in ["spin", "hybrid"] {
            if let Some(run) = r.product(key) {
                push(
                    key,
                    "raw iceoryx2 busy-poll one way + compute p50",
                    e2e(run),
                    floor_plus_compute("transport-raw-busy", run),
                );
            }
        }
        if let (Some(hybrid), Some(spin)) = (r.product("hybrid"), r.product("spin")) {
            push("hybrid", "spin end-to-end", e2e(hybrid), e2e(spin));
        }
        if let Some(run) = r.product("periodic") {
            push(
                "periodic (timer lateness)",
                "timer floor lateness",
                Measured::of(run.stage("periodic_lateness")),
                Measured::of(r.floor("timer").and_then(|f| f.get("lateness"))),
            );
        }
        rows
    }

    fn recording(&mut self) {
        self.paragraph("## The cost of recording (event wait, `--record` off, CSV, MCAP)");
        self.paragraph(
            "The event row again, three times back to back: without `--record`, with a CSV \
             record and with an MCAP record (zstd chunks). The statistics thread writes the \
             record, never the control thread, so recording should show in the statistics \
             thread's CPU (its CPU time over the daemon's uptime, from the exit report; it also \
             folds, publishes telemetry and the per-cycle trace in every row) and leave \
             end-to-end latency (from the exit report) within the spread the host's noise \
             gives. Bytes per cycle is the record file's size over the cycles it holds, header, \
             MCAP summary and index included.",
        );
        self.out.push_str(&recording_table(&self.r.recordings));
        self.line("");
        let counts = self
            .r
            .recordings
            .iter()
            .filter_map(|row| row.outcome.as_ref().ok())
            .map(|c| c.end_to_end.samples);
        self.legend(tail_legend(counts, P50_P99, EQUALS_MAX));
        let timer = self.timer_floor();
        if let Some(summary) = recording_summary(&self.r.recordings, self.r.options.rate_hz, timer)
        {
            self.paragraph(&summary);
        }
    }

    fn drivers(&mut self) {
        self.paragraph("## Drivers: Rust and Python");
        self.paragraph(
            "The event row's daemon (on-state trigger, event wait, 1 kHz, budget 500 µs) served \
             by two motor drivers in turn, each on the plant side's CPU and priority: \
             balance-plant, the Rust `Driver` with the simulated robot behind it, and the Python \
             example driver (`balance_client` over iceoryx2's Python bindings) with its stand-in \
             hardware, a robot at rest. The driver's round trip is its own clock from the \
             sample's stamp to the command answering it received, as its summary line reports \
             it; a driver stops waiting after its answer wait and applies the newest command, \
             so only the samples answered within it are measured. End-to-end is the daemon's \
             (stamp → command published, exit report). Driver CPU is the driver process's CPU \
             time over its life, start-up (the interpreter, imports, iceoryx2 node) included.",
        );
        self.out.push_str(&drivers_table(&self.r.drivers));
        self.line("");
        let counts = self
            .r
            .drivers
            .iter()
            .filter_map(|row| row.outcome.as_ref().ok())
            .flat_map(|r| [r.round_trip.answered, r.end_to_end.samples]);
        self.legend(tail_legend(
            counts,
            P50_P99,
            "the daemon's value equals its max and the driver's own is one of its two largest \
             samples, not a tail estimate",
        ));
        let timer = self.timer_floor();
        if let Some(summary) = drivers_summary(&self.r.drivers, timer) {
            self.paragraph(&summary);
        }
        for row in &self.r.drivers {
            if let Ok(run) = &row.outcome {
                self.line(&format!("- {}: `{}`", row.name, run.line));
            }
        }
        self.line("");
    }

    fn chain(&mut self) {
        self.paragraph("## The hardware chain: IMU sample → torque frame on the bus");
        self.paragraph(
            "The drivers' daemon (on-state trigger, event wait, 1 kHz, budget 500 µs) served by \
             balance-odrive, the real robot's driver, on emulated hardware (`balance-plant --mode \
             hardware`: two ODrive axes on a Unix-datagram CAN bus and an IIO IMU around the \
             simulated robot, paper-nominal). The driver times each Set_Input_Torque frame from \
             the IMU's hardware timestamp of the sample its state was built from to the moment \
             it wrote the frame: the sample's age when the driver read it (up to one IMU \
             period, 1 ms here), the estimator, the daemon's round trip and the driver's wait \
             for the answer. The driver runs on the plant side's CPU and priority; the emulator \
             at the plant side's priority on any CPU.",
        );
        self.out.push_str(&chain_table(&self.r.chain));
        self.line("");
        if let Ok(run) = &self.r.chain {
            self.legend(tail_legend(
                [run.chain.count],
                &[0, 2, 3],
                "the value equals the row's max, not a tail estimate",
            ));
            self.paragraph(&format!("- balance-odrive: `{}`", run.driver_line));
        }
    }

    fn fleet(&mut self) {
        self.paragraph("## The fleet bridge: balance-zenoh on against off");
        self.paragraph(
            "The event row's pair twice, one run after the other: without a bridge, and with \
             `balance-zenoh --state-hz 1000` (every cycle, the worst case; the default is 50 Hz) \
             at normal priority on the plant side's CPU, publishing to a zenoh subscriber in \
             this process over loopback TCP. Relay latency is from the daemon's stamp (the \
             cycle's command publish, in the sample's attachment) to the subscriber's \
             callback, same host. Most of it is the daemon's trace batching: the stats thread \
             sends cycles in batches at most 20 ms old, so a cycle waits up to 20 ms before the \
             bridge can read it; zenoh's own loopback hop is about a tenth of a millisecond. \
             Relay CPU is the bridge's CPU time over its life.",
        );
        self.out.push_str(&fleet_table(&self.r.fleet));
        self.line("");
        if let Ok(run) = &self.r.fleet {
            let (off, on) = (&run.off, &run.on);
            self.paragraph(&format!(
                "- Goal, no measurable change to the loop with the relay on — {}: end-to-end \
                 p99 {} µs on against {} µs off (within 10 % + 5 µs), misses {:.4} % against \
                 {:.4} % (within 0.01 points).",
                verdict(run.no_measurable_change()),
                fmt_us(on.end_to_end.p99 as f64 / 1e3),
                fmt_us(off.end_to_end.p99 as f64 / 1e3),
                on.miss_rate() * 100.0,
                off.miss_rate() * 100.0,
            ));
        }
    }

    fn ratios(&mut self) {
        self.paragraph("## Ratios: product ÷ floor, per percentile");
        let rows = self.ratio_rows();
        if rows.is_empty() {
            self.paragraph("No product row ran, so there is nothing to compare.");
            return;
        }
        let table = quantile_columns(&["product row", "floor"], &[]);
        self.out.push_str(&table);
        for row in &rows {
            let ratios: Vec<String> = (0..6).map(|i| ratio_cell(&row.p, &row.f, i)).collect();
            self.line(&format!(
                "| {} | {} | {} |",
                row.product,
                row.floor,
                ratios.join(" | ")
            ));
        }
        self.line("");
        let counts = rows.iter().flat_map(|r| [r.p.samples, r.f.samples]);
        self.legend(tail_legend(
            counts,
            EVERY_PERCENTILE,
            "one side of the ratio is that row's max, not a tail estimate",
        ));
    }

    fn scaling(&mut self) {
        self.paragraph("## Scaling");
        self.scaling_rates();
        self.scaling_rbf();
        self.scaling_robots();
        self.scaling_lockstep();
    }

    fn scaling_rates(&mut self) {
        let r = self.r;
        self.paragraph("### Control rate (on-state trigger, event wait)");
        self.out.push_str(&quantile_columns(
            &["rate", "budget µs", "samples"],
            &["deadline misses", "control thread CPU", "plant"],
        ));
        for row in &r.rates {
            match &row.outcome {
                Ok(run) => {
                    let e2e = run.stage("end_to_end");
                    self.line(&format!(
                        "| {} Hz | {} | {} | {} | {} | {} | {} |",
                        row.rate_hz,
                        row.budget_us,
                        count(e2e),
                        cells(us_percentiles(e2e), samples(e2e)),
                        misses(run),
                        cpu(run),
                        plant(run)
                    ));
                }
                Err(why) => self.line(&format!(
                    "| {} Hz | {} | – | {} | failed: {why} | | |",
                    row.rate_hz,
                    row.budget_us,
                    cells(None, 0)
                )),
            }
        }
        self.line("");
        let counts = r
            .rates
            .iter()
            .filter_map(|row| row.outcome.as_ref().ok())
            .map(|run| samples(run.stage("end_to_end")));
        self.legend(tail_legend(counts, EVERY_PERCENTILE, EQUALS_MAX));
        self.line(&format!(
            "The budget is {BUDGET_US} µs, or one period where that is shorter (above 2 kHz)."
        ));
        for row in &r.rates {
            if let Ok(run) = &row.outcome {
                if run.fell_at_s.is_some() {
                    self.line(&format!(
                        "- {} Hz: the robot fell; the daemon's mode changes: {}",
                        row.rate_hz,
                        transitions(run)
                    ));
                }
            }
        }
        self.line("");
    }

    fn scaling_rbf(&mut self) {
        self.paragraph("### AHSMC step against RBF width l (in-process, median of batch means)");
        match &self.r.rbf {
            Ok(timings) => {
                self.out.push_str(&header(&[
                    "l",
                    "step",
                    "step ÷ l",
                    "added per node since the previous l",
                ]));
                let mut previous: Option<&crate::compute::RbfTiming> = None;
                for t in timings {
                    let marginal = previous
                        .map(|p| {
                            format!(
                                "{:.1} ns",
                                (t.step_ns - p.step_ns) / (t.nodes - p.nodes) as f64
                            )
                        })
                        .unwrap_or_else(|| "–".into());
                    self.line(&format!(
                        "| {} | {:.0} ns | {:.1} ns | {marginal} |",
                        t.nodes,
                        t.step_ns,
                        t.step_ns / t.nodes as f64
                    ));
                    previous = Some(t);
                }
                let (slope, intercept) = linear_fit(timings);
                self.line("");
                self.line(&format!(
                    "Least-squares line through the four widths: {slope:.1} ns per node, \
                     {intercept:.0} ns at l = 0. A constant added cost per node means linear \
                     growth; a rising one means the network has outgrown a cache level."
                ));
            }
            Err(why) => self.line(&format!("Not measured: {why}")),
        }
        self.line("");
    }

    fn scaling_robots(&mut self) {
        let r = self.r;
        self.paragraph("### N daemon + plant pairs on this machine (event wait, all daemons on the control CPU)");
        self.out.push_str(&header(&[
            "N",
            "cycles",
            "deadline misses",
            "worst p50",
            "worst p99",
            "worst p99.9",
            "worst max",
            "control threads CPU (sum)",
            "robots fallen",
        ]));
        for row in &r.robots {
            match &row.outcome {
                Ok(runs) => {
                    let cycles: u64 = runs.iter().map(|r| r.report.counters.cycles).sum();
                    let missed: u64 = runs.iter().map(|r| r.report.counters.deadline_misses).sum();
                    // The worst pair's value, marked when that pair has too few samples for it.
                    let worst = |i: usize| {
                        runs.iter()
                            .filter_map(|r| Measured::of(r.stage("end_to_end")))
                            .max_by(|a, b| a.p[i].total_cmp(&b.p[i]))
                            .map_or_else(|| fmt_us(0.0), |m| cell(m.p[i], i, m.samples))
                    };
                    let cpu: f64 = runs.iter().filter_map(|r| r.cpu).map(|c| c.share).sum();
                    let rate = if cycles > 0 {
                        missed as f64 / cycles as f64
                    } else {
                        0.0
                    };
                    let fallen = runs.iter().filter(|r| r.fell_at_s.is_some()).count();
                    self.line(&format!(
                        "| {} | {cycles} | {missed} ({}) | {} | {} | {} | {} | {:.1} % | {fallen} of {} |",
                        row.n,
                        percent(rate),
                        worst(0),
                        worst(2),
                        worst(3),
                        worst(5),
                        cpu * 100.0,
                        runs.len()
                    ));
                }
                Err(why) => self.line(&format!("| {} | failed: {why} | | | | | | | |", row.n)),
            }
        }
        self.line("");
        let counts = r
            .robots
            .iter()
            .filter_map(|row| row.outcome.as_ref().ok())
            .flatten()
            .map(|run| samples(run.stage("end_to_end")));
        self.legend(tail_legend(
            counts,
            &[0, 2, 3],
            "the value equals that pair's max, not a tail estimate",
        ));
    }

    fn scaling_lockstep(&mut self) {
        self.paragraph("### Lockstep over IPC against the in-process simulator");
        self.out
            .push_str(&header(&["path", "cycles", "seconds", "cycles/s"]));
        for row in &self.r.lockstep {
            match &row.outcome {
                Ok((cycles, seconds)) => self.line(&format!(
                    "| {} | {cycles} | {seconds:.3} | {:.0} |",
                    row.name,
                    *cycles as f64 / seconds.max(1e-9)
                )),
                Err(why) => self.line(&format!("| {} | failed: {why} | | |", row.name)),
            }
        }
        self.line("");
    }

    fn goals(&mut self) {
        self.paragraph("## Goals");
        let verdicts = [
            self.event_p50_verdict(),
            self.hybrid_verdict(),
            self.misses_verdict(),
            self.lockstep_verdict(),
        ];
        for (goal, verdict) in GOALS.iter().zip(verdicts) {
            self.line(&format!("- {goal} — {verdict}."));
        }
        self.line("");
        self.goals_context();
    }

    /// Goal 1: event p50 against raw event one way + compute.
    fn event_p50_verdict(&self) -> String {
        let r = self.r;
        let p50 = |h: &Histogram<u64>| h.value_at_quantile(0.5);
        match (
            r.product("event"),
            r.floor("transport-raw-event")
                .and_then(|f| f.get("one_way")),
        ) {
            (Some(run), Some(raw)) => match (run.stage("end_to_end"), run.stage("compute")) {
                (Some(e2e), Some(compute)) => event_p50_goal(p50(e2e), p50(raw), p50(compute)),
                _ => "not evaluated: the event row has no end-to-end or compute samples".into(),
            },
            _ => "not evaluated: the event row or the raw event floor did not run".into(),
        }
    }

    /// Goal 2: the hybrid wait against spinning.
    fn hybrid_verdict(&self) -> String {
        let r = self.r;
        let p50 = |h: &Histogram<u64>| h.value_at_quantile(0.5);
        match (r.product("hybrid"), r.product("spin")) {
            (Some(hybrid), Some(spin)) => {
                match (hybrid.stage("end_to_end"), spin.stage("end_to_end")) {
                    (Some(h), Some(s)) => hybrid_goal(p50(h), p50(s), hybrid.cpu.map(|c| c.share)),
                    _ => "not evaluated: no end-to-end samples".into(),
                }
            }
            _ => {
                let why = r
                    .products
                    .iter()
                    .find(|p| p.key == "hybrid")
                    .and_then(|p| p.outcome.as_ref().err().cloned())
                    .unwrap_or_else(|| "the spin row did not run".into());
                format!("not evaluated: {why}")
            }
        }
    }

    /// Goal 3: misses at 1 kHz / 500 µs against the timer floor.
    fn misses_verdict(&self) -> String {
        let r = self.r;
        let at_1khz = if r.options.rate_hz == 1000 {
            r.product("event")
        } else {
            r.rates
                .iter()
                .find(|row| row.rate_hz == 1000)
                .and_then(|row| row.outcome.as_ref().ok())
        };
        let budget_ns = budget_for(1000) * 1000;
        let timer = r.floor("timer").and_then(|f| f.get("lateness"));
        match (at_1khz, timer) {
            (Some(run), Some(timer)) => {
                let late = timer.len() - timer.count_between(0, budget_ns);
                let note = if r.options.rate_hz == 1000 {
                    ""
                } else {
                    " (the 1 kHz scaling row, since this run's rate is not 1 kHz)"
                };
                let misses = Count {
                    of: run.report.counters.deadline_misses,
                    total: run.report.counters.cycles,
                };
                let timer_late = Count {
                    of: late,
                    total: timer.len(),
                };
                format!(
                    "{}{note}",
                    misses_goal(misses, timer_late, budget_ns / 1000)
                )
            }
            _ => "not evaluated: no event run at 1 kHz or no timer floor".into(),
        }
    }

    /// Goal 4: lockstep over IPC.
    fn lockstep_verdict(&self) -> String {
        let r = self.r;
        let mut verdicts = Vec::new();
        // The goal is the default (event) wait's; the spinning daemon's rate is in the table.
        for row in r
            .lockstep
            .iter()
            .filter(|l| l.name.contains("IPC") && l.name.contains("wait = event"))
        {
            if let Ok((cycles, seconds)) = row.outcome {
                verdicts.push(lockstep_goal(&row.name, cycles, seconds));
            }
        }
        if verdicts.is_empty() {
            "not evaluated: no lockstep run".to_string()
        } else {
            verdicts.join("; ")
        }
    }

    /// The host's noise the goals were measured against.
    fn goals_context(&mut self) {
        let r = self.r;
        if let Some(timer) = r.floor("timer").and_then(|f| f.get("lateness")) {
            let mut s = String::new();
            let _ = write!(
                s,
                "Context: the timer floor's own share of wake-ups later than {BUDGET_US} µs is \
                 {}, and its p50 is {} µs",
                percent(share_above(timer, BUDGET_US * 1000)),
                percentiles(timer).map_or("–".into(), |p| fmt_us(p[0] as f64 / 1e3))
            );
            if r.machine.virtualised {
                s.push_str(
                    "; on a virtual machine every wake-up (timer or event) passes through the \
                     hypervisor, which sets both the floors and the product's tail",
                );
            }
            s.push('.');
            self.paragraph(&s);
        }
    }

    fn files(&mut self) {
        self.paragraph("## Files");
        self.line(
            "`latency.png` (all rows on one chart), one HdrHistogram interval log per row \
             (`<row>.hlog`: floors with tags `lateness`, `latency`, `one_way`, `round_trip`; \
             product, recording and driver rows (`record-off`, `record-csv`, `record-mcap`, \
             `driver-rust`, `driver-python`, `chain`) are the daemon's own `--hlog` with its \
             stage tags), scaling rows in `scaling/`. Values in ns; `balance-report` or \
             HdrHistogram's tools read them. The hardware chain's own numbers are the driver's \
             report, `logs/chain.driver.json`, beside the emulator's and the driver's output \
             (`logs/chain.emulator.txt`, `logs/chain.driver.txt`).",
        );
    }
}

/// A share of a whole (1.0 = all of it) as a percentage, with three significant digits at
/// most and at least one below 1 %.
fn share(x: f64) -> String {
    let pct = x * 100.0;
    let d = if pct >= 10.0 {
        0
    } else if pct >= 1.0 {
        1
    } else {
        2
    };
    format!("{pct:.d$} %")
}

/// How close the control loop runs to the machine's limit, in one line: the event row's
/// end-to-end p99 and max (`e2e`, or why there is none; `row` says how it waits) as shares of
/// the control period and of the deadline budget, and the timer floor of the same run
/// (`timer`: the OS's wake-up lateness alone, on the daemon's CPU and priority) as shares of
/// the period. The reader sees how much of the period the loop uses and how much of that the
/// OS takes before the product does anything. All µs.
fn headroom_line(
    row: &str,
    e2e: Result<Measured, String>,
    timer: Option<Measured>,
    period_us: f64,
    budget_us: u64,
) -> String {
    let budget = budget_us as f64;
    let period = fmt_us(period_us);
    let looped = match &e2e {
        Ok(m) => format!(
            "end-to-end p99 {} µs uses {} of the {period} µs period and {} of the \
             {budget_us} µs deadline budget (max {} µs: {} and {})",
            cell(m.p[2], 2, m.samples),
            share(m.p[2] / period_us),
            share(m.p[2] / budget),
            fmt_us(m.p[5]),
            share(m.p[5] / period_us),
            share(m.p[5] / budget),
        ),
        Err(why) => format!("the loop's end-to-end is not measured ({why})"),
    };
    let floor = match &timer {
        Some(t) => format!(
            "the OS timer floor alone (wake-up lateness, same run, CPU and priority) is p99 {} \
             µs, {} of the period (max {} µs, {})",
            cell(t.p[2], 2, t.samples),
            share(t.p[2] / period_us),
            fmt_us(t.p[5]),
            share(t.p[5] / period_us),
        ),
        None => "the timer floor has no samples in this run".into(),
    };
    let versus = match (&e2e, &timer) {
        (Ok(m), Some(t)) if t.p[2] > 0.0 => {
            format!("; the loop's p99 is {:.1}× the floor's", m.p[2] / t.p[2])
        }
        _ => String::new(),
    };
    let short = [e2e.as_ref().ok(), timer.as_ref()]
        .into_iter()
        .flatten()
        .any(|m| !resolved(2, m.samples));
    let legend = if short {
        format!(
            " ({UNRESOLVED} fewer than {} samples: that p99 is the max)",
            samples_to_resolve(QUANTILES[2])
        )
    } else {
        String::new()
    };
    format!("**Headroom** (the event row, {row}): {looped}; {floor}{versus}{legend}.")
}

fn verdict(met: bool) -> &'static str {
    if met {
        "**met**"
    } else {
        "**not met**"
    }
}

/// Goal 1: the event row's end-to-end p50 against 1.2 × (the raw event floor's one-way p50 +
/// the row's compute p50), all ns. Compared in integers (p · 5 ≤ 6 · sum), so that no float
/// rounding decides it, and printed with the digits that show the comparison.
fn event_p50_goal(p_ns: u64, raw_ns: u64, compute_ns: u64) -> String {
    let sum = raw_ns + compute_ns;
    let met = u128::from(p_ns) * 5 <= u128::from(sum) * 6;
    let (p, limit) = us_apart(p_ns as f64 / 1e3, sum as f64 * 1.2 / 1e3);
    let (ratio, _) = apart(p_ns as f64 / sum.max(1) as f64, 1.2, 2);
    format!(
        "{}: event p50 {p} µs vs 1.2 × ({} + {}) = {limit} µs ({ratio}×)",
        verdict(met),
        fmt_us(raw_ns as f64 / 1e3),
        fmt_us(compute_ns as f64 / 1e3),
    )
}

/// Goal 2: the hybrid row's end-to-end p50 within 2 × the spin row's (ns, compared exactly)
/// at a control-thread CPU share below 10 %; an unreadable CPU does not meet it.
fn hybrid_goal(hybrid_ns: u64, spin_ns: u64, cpu: Option<f64>) -> String {
    let met = u128::from(hybrid_ns) <= 2 * u128::from(spin_ns) && cpu.is_some_and(|c| c < 0.10);
    let (hp, limit) = us_apart(hybrid_ns as f64 / 1e3, 2.0 * spin_ns as f64 / 1e3);
    let (ratio, _) = apart(hybrid_ns as f64 / spin_ns.max(1) as f64, 2.0, 2);
    let cpu = cpu.map_or("not readable".into(), |c| {
        format!("{} %", apart(c * 100.0, 10.0, 1).0)
    });
    format!(
        "{}: hybrid p50 {hp} µs vs 2 × spin p50 {} µs = {limit} µs ({ratio}×), control thread \
         CPU {cpu}",
        verdict(met),
        fmt_us(spin_ns as f64 / 1e3),
    )
}

/// `of` events out of `total`, e.g. deadline misses out of cycles.
#[derive(Debug, Clone, Copy)]
struct Count {
    of: u64,
    total: u64,
}

impl Count {
    /// `of / total`; 0 for no total (nothing happened, so nothing went wrong).
    fn share(self) -> f64 {
        if self.total == 0 {
            0.0
        } else {
            self.of as f64 / self.total as f64
        }
    }
}

/// Goal 3: the event row's deadline misses against the timer floor's wake-ups later than the
/// budget (µs). The shares are compared exactly (cross-multiplied counts) and printed as the
/// counts themselves and as shares with the digits that show the comparison.
fn misses_goal(misses: Count, timer_late: Count, budget_us: u64) -> String {
    let met = u128::from(misses.of) * u128::from(timer_late.total)
        <= u128::from(timer_late.of) * u128::from(misses.total);
    let (ours, floor) = percent_apart(misses.share(), timer_late.share());
    format!(
        "{}: event misses {} of {} ({ours}) vs the timer floor's wake-ups later than {budget_us} \
         µs: {} of {} ({floor})",
        verdict(met),
        misses.of,
        misses.total,
        timer_late.of,
        timer_late.total
    )
}

/// Goal 4 for the lockstep path `name`: at least [`LOCKSTEP_GOAL_CYCLES_S`] cycles a second,
/// printed with the digits that show the comparison.
fn lockstep_goal(name: &str, cycles: u64, seconds: f64) -> String {
    let rate = cycles as f64 / seconds.max(1e-9);
    let (shown, _) = apart(rate, LOCKSTEP_GOAL_CYCLES_S, 0);
    format!(
        "{} with {name}: {shown} cycles/s",
        verdict(rate >= LOCKSTEP_GOAL_CYCLES_S)
    )
}

/// The recording-cost table: one line per row, MCAP's bytes per cycle also as a multiple of
/// the CSV's.
fn recording_table(rows: &[RecordingRow]) -> String {
    let mut out = header(&[
        "record",
        "cycles",
        "end-to-end p50",
        "end-to-end p99",
        "statistics thread CPU",
        "control thread CPU",
        "record file",
        "bytes per cycle",
        "deadline misses",
        "plant",
    ]);
    let csv_per_cycle = recorded(rows, Recording::Csv).and_then(RecordingCost::bytes_per_cycle);
    for row in rows {
        let label = row.recording.label();
        let c = match &row.outcome {
            Ok(c) => c,
            Err(why) => {
                let _ = writeln!(out, "| {label} | failed: {why} | | | | | | | | |");
                continue;
            }
        };
        let per_cycle = match (c.bytes_per_cycle(), row.recording, csv_per_cycle) {
            (None, _, _) => "–".to_string(),
            (Some(b), Recording::Mcap, Some(csv)) if csv > 0.0 => {
                format!("{b:.1} ({:.2}× the CSV's)", b / csv)
            }
            (Some(b), _, _) => format!("{b:.1}"),
        };
        let plant = match c.fell_at_s {
            Some(t) => format!("**fell at {t:.2} s**"),
            None => "upright".into(),
        };
        let _ = writeln!(
            out,
            "| {label} | {} | {} | {} | {:.2} % | {} | {} | {per_cycle} | {} ({}) | {plant} |",
            c.cycles,
            ns_cell(c.end_to_end.p50, 0, c.end_to_end.samples),
            ns_cell(c.end_to_end.p99, 2, c.end_to_end.samples),
            c.stats_thread_cpu_duty * 100.0,
            c.control_thread_cpu
                .map_or("not readable".into(), |s| format!("{:.1} %", s * 100.0)),
            c.record_bytes
                .map_or("none".into(), |b| format!("{:.2} MB", b as f64 / 1e6)),
            c.deadline_misses,
            percent(if c.cycles > 0 {
                c.deadline_misses as f64 / c.cycles as f64
            } else {
                0.0
            }),
        );
    }
    out
}

/// The row with `recording`, when it ran.
fn recorded(rows: &[RecordingRow], recording: Recording) -> Option<&RecordingCost> {
    rows.iter()
        .find(|r| r.recording == recording)
        .and_then(|r| r.outcome.as_ref().ok())
}

/// What the table says, in one sentence, beside the timer floor's p50 / p99 of the same run
/// (`timer`, µs): the host's noise, against which a latency difference has to be read. The
/// hourly sizes are at the rows' `rate_hz`. `None` unless all three rows ran.
fn recording_summary(
    rows: &[RecordingRow],
    rate_hz: u32,
    timer: Option<Measured>,
) -> Option<String> {
    let off = recorded(rows, Recording::Off)?;
    let csv = recorded(rows, Recording::Csv)?;
    let mcap = recorded(rows, Recording::Mcap)?;
    let (csv_b, mcap_b) = (csv.bytes_per_cycle()?, mcap.bytes_per_cycle()?);
    let hour = 3600.0 * f64::from(rate_hz);
    let e2e = |c: &RecordingCost| {
        let n = c.end_to_end.samples;
        format!(
            "{} / {}",
            ns_cell(c.end_to_end.p50, 0, n),
            ns_cell(c.end_to_end.p99, 2, n)
        )
    };
    let noise = timer.map_or(String::new(), |t| {
        let [p50, p99] = t.p50_p99();
        format!(" (the timer floor of this run, the host's noise: p50 {p50} µs, p99 {p99} µs)")
    });
    Some(format!(
        "In this run MCAP took {mcap_b:.1} bytes a cycle, {:.2}× the CSV's {csv_b:.1} \
         ({:.0} MB against {:.0} MB an hour at {rate_hz} Hz); the statistics thread used {:.2} % of a \
         core without a record, {:.2} % with CSV and {:.2} % with MCAP; end-to-end p50 / p99 \
         was {} µs, {} µs and {} µs{noise}.",
        mcap_b / csv_b,
        mcap_b * hour / 1e6,
        csv_b * hour / 1e6,
        off.stats_thread_cpu_duty * 100.0,
        csv.stats_thread_cpu_duty * 100.0,
        mcap.stats_thread_cpu_duty * 100.0,
        e2e(off),
        e2e(csv),
        e2e(mcap),
    ))
}

/// The drivers table: one line per driver, "not run: …" or "failed: …" in place of numbers.
fn drivers_table(rows: &[DriverRow]) -> String {
    let mut out = header(&[
        "driver",
        "answer wait",
        "daemon cycles",
        "answered in the wait",
        "round trip p50",
        "round trip p99",
        "round trip max",
        "daemon end-to-end p50",
        "daemon end-to-end p99",
        "deadline misses",
        "driver CPU",
    ]);
    for row in rows {
        let r = match &row.outcome {
            Ok(r) => r,
            Err(why) => {
                let _ = writeln!(
                    out,
                    "| {} | {} | {why} | | | | | | | | |",
                    row.name, row.answer_wait
                );
                continue;
            }
        };
        let rt = &r.round_trip;
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            row.name,
            row.answer_wait,
            r.cycles,
            rt.answered,
            cell(rt.p50_us, 0, rt.answered),
            cell(rt.p99_us, 2, rt.answered),
            fmt_us(rt.max_us),
            ns_cell(r.end_to_end.p50, 0, r.end_to_end.samples),
            ns_cell(r.end_to_end.p99, 2, r.end_to_end.samples),
            r.deadline_misses,
            r.driver_cpu
                .map_or("not readable".into(), |c| format!("{:.1} %", c * 100.0)),
        );
    }
    out
}

/// The Python round trip against the Rust one, beside the timer floor's p50 / p99 (`timer`,
/// µs): the host's noise. `None` unless both rows ran.
fn drivers_summary(rows: &[DriverRow], timer: Option<Measured>) -> Option<String> {
    let ran = |key: &str| {
        rows.iter()
            .find(|r| r.key == key)
            .and_then(|r| r.outcome.as_ref().ok())
    };
    let (rust, python) = (ran("driver-rust")?, ran("driver-python")?);
    let noise = timer.map_or(String::new(), |t| {
        let [p50, p99] = t.p50_p99();
        format!("; the timer floor of this run, the host's noise, is p50 {p50} µs, p99 {p99} µs")
    });
    Some(format!(
        "In this run the Python driver's round trip was p50 {} µs, p99 {} µs against the Rust \
         Driver's {} µs and {} µs ({:+.1} µs at p50), with {} and {} samples answered in the \
         wait{noise}.",
        fmt_us(python.round_trip.p50_us),
        cell(python.round_trip.p99_us, 2, python.round_trip.answered),
        fmt_us(rust.round_trip.p50_us),
        cell(rust.round_trip.p99_us, 2, rust.round_trip.answered),
        python.round_trip.p50_us - rust.round_trip.p50_us,
        python.round_trip.answered,
        rust.round_trip.answered,
    ))
}

/// A table of the one row `name`: `row`'s cells after the name, or why there are none in the
/// first cell and the others left empty.
fn one_row_table(columns: &[&str], name: &str, row: Result<String, &String>) -> String {
    let mut out = header(columns);
    let _ = match row {
        Ok(cells) => writeln!(out, "| {name} | {cells} |"),
        Err(why) => writeln!(out, "| {name} | {why} |{}", " |".repeat(columns.len() - 2)),
    };
    out
}

/// The fleet table: the relay's latency and CPU, the loop off and on.
fn fleet_table(fleet: &Result<FleetRun, String>) -> String {
    let row = fleet.as_ref().map(|r| {
        let p = r.relay_percentiles().unwrap_or_default();
        let cpu = r
            .relay_cpu
            .map_or("–".to_string(), |c| format!("{:.1} %", c * 100.0));
        format!(
            "{} | {} | {} | {} | {cpu} | {} | {} | {} of {} | {} of {}",
            r.received,
            ns_cell(p[0], 0, r.received),
            ns_cell(p[2], 2, r.received),
            fmt_us(p[5] as f64 / 1e3),
            ns_cell(r.off.end_to_end.p99, 2, r.off.end_to_end.samples),
            ns_cell(r.on.end_to_end.p99, 2, r.on.end_to_end.samples),
            r.off.deadline_misses,
            r.off.cycles,
            r.on.deadline_misses,
            r.on.cycles,
        )
    });
    one_row_table(
        &[
            "row",
            "cycles relayed",
            "relay p50",
            "relay p99",
            "relay max",
            "relay CPU",
            "loop p99 off",
            "loop p99 on",
            "misses off",
            "misses on",
        ],
        "balanced + balance-plant + balance-zenoh → zenoh subscriber",
        row,
    )
}

/// The chain table: one row, "not run: …" or "failed: …" in place of numbers.
fn chain_table(chain: &Result<ChainRun, String>) -> String {
    let row = chain.as_ref().map(|r| {
        let c = &r.chain;
        let us = |v: u64| v as f64;
        let robot = match r.upright {
            Upright::StayedUp => "upright".to_string(),
            Upright::Fell(t) => format!("**fell at {t:.2} s**"),
            Upright::NotReleased => "**never released**".to_string(),
        };
        format!(
            "{} | {} | {} | {} | {} | {} | {} | {robot}",
            c.count,
            cell(us(c.p50_us), 0, c.count),
            cell(us(c.p99_us), 2, c.count),
            cell(us(c.p999_us), 3, c.count),
            fmt_us(us(c.max_us)),
            ns_cell(r.end_to_end.p50, 0, r.end_to_end.samples),
            ns_cell(r.end_to_end.p99, 2, r.end_to_end.samples),
        )
    });
    one_row_table(
        &[
            "row",
            "torque frames timed",
            "chain p50",
            "chain p99",
            "chain p99.9",
            "chain max",
            "daemon end-to-end p50",
            "daemon end-to-end p99",
            "robot",
        ],
        "balanced + balance-odrive + emulated ODrive axes and IIO IMU",
        row,
    )
}

/// The daemon's spin duty, and for the hybrid wait its cap and the waits it sent to the event.
fn spin_duty(report: &balanced::stats::ExitReport) -> String {
    let w = &report.wait;
    if w.hybrid_max_spin_duty > 0.0 {
        format!(
            "{:.1} % (cap {:.0} %: {} hybrid_fallbacks)",
            w.spin_duty * 100.0,
            w.hybrid_max_spin_duty * 100.0,
            report.counters.hybrid_fallbacks
        )
    } else {
        format!("{:.1} %", w.spin_duty * 100.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::results::FloorRow;
    use balanced::stats::StageLatency;

    fn cost(bytes: Option<u64>, stats_cpu: f64, p50_ns: u64, p99_ns: u64) -> RecordingCost {
        RecordingCost {
            cycles: 10_000,
            end_to_end: StageLatency {
                samples: 10_000,
                p50: p50_ns,
                p99: p99_ns,
                ..StageLatency::default()
            },
            stats_thread_cpu_duty: stats_cpu,
            control_thread_cpu: Some(0.031),
            record_bytes: bytes,
            deadline_misses: 2,
            fell_at_s: None,
        }
    }

    /// A timer floor of 10 000 wake-ups with this p50 and p99, µs.
    fn timer(p50: f64, p99: f64) -> Measured {
        Measured {
            p: [p50, 0.0, p99, 0.0, 0.0, 0.0],
            samples: 10_000,
        }
    }

    fn rows() -> Vec<RecordingRow> {
        vec![
            RecordingRow {
                recording: Recording::Off,
                outcome: Ok(cost(None, 0.012, 40_000, 300_000)),
            },
            RecordingRow {
                recording: Recording::Csv,
                outcome: Ok(cost(Some(3_710_000), 0.020, 41_000, 310_000)),
            },
            RecordingRow {
                recording: Recording::Mcap,
                outcome: Ok(cost(Some(1_000_000), 0.025, 42_000, 320_000)),
            },
        ]
    }

    fn line_starting<'a>(text: &'a str, start: &str) -> &'a str {
        text.lines()
            .find(|l| l.starts_with(start))
            .unwrap_or_else(|| panic!("no line starting {start:?} in\n{text}"))
    }

    fn line_of<'a>(table: &'a str, label: &str) -> &'a str {
        line_starting(table, &format!("| {label} |"))
    }

    #[test]
    fn the_recording_table_gives_each_rows_size_per_cycle_and_mcap_against_csv() {
        let table = recording_table(&rows());
        let off = line_of(&table, "no --record");
        assert!(off.contains("| none | – |"), "{off}");
        assert!(off.contains("| 1.20 % |"), "{off}");
        assert!(off.contains("| 40.0 | 300 |"), "{off}");
        let csv = line_of(&table, "--record x.csv");
        assert!(csv.contains("| 3.71 MB | 371.0 |"), "{csv}");
        let mcap = line_of(&table, "--record x.mcap");
        assert!(mcap.contains("| 100.0 (0.27× the CSV's) |"), "{mcap}");
        assert!(mcap.contains("| 2.50 % |"), "{mcap}");
        assert!(mcap.contains("| 2 (0.020 %) |"), "{mcap}");
        // Every line has as many cells as the header.
        let cells = |l: &str| l.matches('|').count();
        let widths: Vec<usize> = table.lines().map(cells).collect();
        assert!(widths.iter().all(|w| *w == widths[0]), "{table}");
    }

    fn driver_rows() -> Vec<DriverRow> {
        let run = crate::results::DriverRun {
            round_trip: crate::product::RoundTrip {
                p50_us: 61.2,
                p99_us: 240.5,
                max_us: 1204.0,
                answered: 2996,
            },
            cycles: 3000,
            end_to_end: StageLatency {
                samples: 3000,
                p50: 45_000,
                p99: 200_000,
                ..StageLatency::default()
            },
            deadline_misses: 1,
            driver_cpu: Some(0.052),
            line: "balance-plant realtime: …".into(),
        };
        vec![
            DriverRow {
                key: "driver-rust",
                name: "Rust",
                answer_wait: "500 µs",
                outcome: Ok(run),
            },
            DriverRow {
                key: "driver-python",
                name: "Python",
                answer_wait: "400 µs",
                outcome: Err("not run: no Python venv at /t/py-venv/bin/python".into()),
            },
        ]
    }

    #[test]
    fn the_drivers_table_shows_a_missing_python_as_not_run_and_needs_both_for_a_summary() {
        let mut rows = driver_rows();
        let table = drivers_table(&rows);
        let rust = line_of(&table, "Rust");
        assert!(
            rust.contains("| 3000 | 2996 | 61.2 | 240 | 1204 | 45.0 | 200 | 1 | 5.2 % |"),
            "{rust}"
        );
        let python = line_of(&table, "Python");
        assert!(python.contains("| not run: no Python venv"), "{python}");
        let cells = |l: &str| l.matches('|').count();
        let widths: Vec<usize> = table.lines().map(cells).collect();
        assert!(widths.iter().all(|w| *w == widths[0]), "{table}");
        assert_eq!(drivers_summary(&rows, None), None);

        let mut python_run = rows[0].outcome.clone().unwrap();
        python_run.round_trip.p50_us = 181.2;
        rows[1].outcome = Ok(python_run);
        let summary = drivers_summary(&rows, Some(timer(30.0, 250.0))).unwrap();
        assert!(
            summary.contains("p50 181 µs, p99 240 µs against the Rust"),
            "{summary}"
        );
        assert!(summary.contains("(+120.0 µs at p50)"), "{summary}");
        assert!(summary.contains("p50 30.0 µs, p99 250 µs"), "{summary}");
    }

    #[test]
    fn the_chain_table_gives_the_drivers_percentiles_and_says_why_it_did_not_run() {
        let run = ChainRun {
            chain: crate::chain::ChainLatency {
                count: 2990,
                p50_us: 748,
                p90_us: 900,
                p99_us: 1111,
                p999_us: 2547,
                max_us: 3717,
            },
            published: 3001,
            cycles: 2995,
            end_to_end: StageLatency {
                samples: 2995,
                p50: 51_100,
                p99: 90_800,
                ..StageLatency::default()
            },
            upright: Upright::StayedUp,
            driver_line: "4004 periods".into(),
        };
        let table = chain_table(&Ok(run.clone()));
        let row = table.lines().nth(2).unwrap();
        // p99.9 needs 1000 samples, which 2990 has; the p99.9 cell is a tail estimate.
        assert!(
            row.ends_with("| 2990 | 748 | 1111 | 2547 | 3717 | 51.1 | 90.8 | upright |"),
            "{row}"
        );
        let fell = chain_table(&Ok(ChainRun {
            upright: Upright::Fell(2.345),
            ..run
        }));
        assert!(fell.contains("**fell at 2.35 s**"), "{fell}");
        let missing = chain_table(&Err("not run: balance-odrive is missing".into()));
        assert!(
            missing
                .lines()
                .nth(2)
                .unwrap()
                .contains("| not run: balance-odrive is missing |"),
            "{missing}"
        );
    }

    #[test]
    fn a_failed_row_says_why_and_the_summary_needs_all_three() {
        let mut rows = rows();
        let summary =
            recording_summary(&rows, 1000, Some(timer(30.0, 250.0))).expect("all three rows ran");
        assert!(summary.contains("MCAP took 100.0 bytes a cycle, 0.27× the CSV's 371.0"));
        assert!(summary.contains("(360 MB against 1336 MB an hour at 1000 Hz)"));
        assert!(summary.contains("1.20 % of a core without a record, 2.00 % with CSV"));
        assert!(summary.contains("p50 30.0 µs, p99 250 µs"), "{summary}");

        rows[2].outcome = Err("daemon 0 ended with Some(1)".into());
        let table = recording_table(&rows);
        let mcap = line_of(&table, "--record x.mcap");
        assert!(
            mcap.contains("failed: daemon 0 ended with Some(1)"),
            "{mcap}"
        );
        assert_eq!(mcap.matches('|').count(), 11, "{mcap}");
        assert_eq!(recording_summary(&rows, 1000, None), None);
    }

    #[test]
    fn a_goal_whose_shares_round_alike_prints_the_counts_and_the_digits_that_decide_it() {
        let misses = Count {
            of: 167,
            total: 100_000,
        };
        let timer = Count {
            of: 1669,
            total: 1_000_000,
        };
        // The usual rounding hides why the goal is not met.
        assert_eq!(percent(misses.share()), percent(timer.share()));
        let line = misses_goal(misses, timer, 500);
        assert!(line.starts_with("**not met**: "), "{line}");
        assert!(line.contains("167 of 100000 (0.1670 %)"), "{line}");
        assert!(
            line.contains("500 µs: 1669 of 1000000 (0.1669 %)"),
            "{line}"
        );
        // Equal shares meet it and print alike.
        let line = misses_goal(misses, Count { of: 1670, ..timer }, 500);
        assert!(line.starts_with("**met**: "), "{line}");
        assert!(
            line.contains("(0.167 %) vs") && line.ends_with("(0.167 %)"),
            "{line}"
        );
        // Below 100 ppm both are in ppm.
        let line = misses_goal(Count { of: 1, ..misses }, Count { of: 0, ..timer }, 500);
        assert!(
            line.contains("(10.00 ppm) vs") && line.ends_with("(0.00 ppm)"),
            "{line}"
        );
    }

    #[test]
    fn goals_compare_exact_values_and_print_them_apart() {
        // 37.010 µs against 1.2 × 30.840 = 37.008 µs: both "37.0" at the usual precision.
        let line = event_p50_goal(37_010, 29_640, 1_200);
        assert!(line.starts_with("**not met**: "), "{line}");
        assert!(
            line.contains("p50 37.010 µs vs 1.2 × (29.6 + 1.20) = 37.008 µs"),
            "{line}"
        );
        assert!(line.contains("(1.2001×)"), "{line}");
        // Exactly at the limit is met; integers decide, not 1.2 in binary.
        let line = event_p50_goal(36_000, 29_000, 1_000);
        assert!(line.starts_with("**met**: "), "{line}");
        assert!(
            line.contains("36.0 µs vs 1.2 × (29.0 + 1.00) = 36.0 µs (1.20×)"),
            "{line}"
        );
        let line = hybrid_goal(8_000, 4_000, Some(0.0997));
        assert!(line.starts_with("**met**: "), "{line}");
        assert!(line.contains("control thread CPU 9.97 %"), "{line}");
        let line = hybrid_goal(8_000, 4_000, Some(0.1));
        assert!(line.starts_with("**not met**: "), "{line}");
        assert!(line.contains("CPU 10.0 %"), "{line}");
        let line = lockstep_goal("lockstep over IPC", 99_999_600, 1000.0);
        assert_eq!(line, "**not met** with lockstep over IPC: 99999.6 cycles/s");
        let line = lockstep_goal("lockstep over IPC", 100_000, 1.0);
        assert!(line.starts_with("**met**"), "{line}");
        assert_eq!(apart(1.5, 1.5, 2), ("1.50".into(), "1.50".into()));
    }

    #[test]
    fn percentiles_without_the_samples_for_their_rank_are_marked_with_a_legend() {
        let p = Some([1.0, 2.0, 3.0, 4.0, 5.0, 5.0]);
        // A --quick row at 1 kHz: 3000 samples resolve p99.9, not p99.99.
        assert_eq!(cells(p, 3000), "1.00 | 2.00 | 3.00 | 4.00 | 5.00† | 5.00");
        assert_eq!(cells(p, 150), "1.00 | 2.00 | 3.00 | 4.00† | 5.00† | 5.00");
        assert_eq!(cells(p, 10_000), "1.00 | 2.00 | 3.00 | 4.00 | 5.00 | 5.00");
        assert_eq!(
            tail_legend([10_000, 20_000], EVERY_PERCENTILE, EQUALS_MAX),
            None
        );
        // Rows without samples show no numbers, so they need no legend.
        assert_eq!(tail_legend([10_000, 0], EVERY_PERCENTILE, EQUALS_MAX), None);
        let legend = tail_legend([10_000, 150, 3000], EVERY_PERCENTILE, EQUALS_MAX).unwrap();
        // A table of p50 and p99 only has nothing to mark at 150 samples.
        assert_eq!(tail_legend([150], P50_P99, EQUALS_MAX), None);
        assert_eq!(
            legend,
            "† fewer samples than the percentile needs (p99.9 needs 1000, p99.99 needs 10000): \
             the value equals the row's max, not a tail estimate."
        );
        let both = Measured {
            p: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            samples: 10_000,
        };
        let short = Measured {
            samples: 50,
            ..both
        };
        assert_eq!(ratio_cell(&both, &both, 4), "1.00× (5.00 / 5.00)");
        assert_eq!(ratio_cell(&both, &short, 2), "1.00×† (3.00 / 3.00)");
        assert_eq!(ratio_cell(&short, &both, 5), "1.00× (6.00 / 6.00)");
    }

    #[test]
    fn the_periodic_miss_cell_says_the_tick_wait_is_by_design() {
        let why = tick_wait(Some(521.0), Some(56.1));
        assert_eq!(
            why,
            "by design: each sample waits for the daemon's next timer tick (≈ 465 µs at p50 \
             here) and the budget counts that wait"
        );
        assert!(!tick_wait(None, Some(56.1)).contains('≈'));
    }

    #[test]
    fn the_headroom_line_gives_the_loop_and_the_floor_as_shares_of_period_and_budget() {
        let e2e = Measured {
            p: [40.0, 80.0, 231.0, 400.0, 900.0, 1204.0],
            samples: 30_000,
        };
        let timer = Measured {
            p: [30.0, 50.0, 120.0, 200.0, 300.0, 336.0],
            samples: 30_000,
        };
        let line = headroom_line(
            "on-state trigger, event wait",
            Ok(e2e),
            Some(timer),
            1000.0,
            500,
        );
        assert!(
            line.contains(
                "end-to-end p99 231 µs uses 23 % of the 1000 µs period and 46 % of the 500 µs \
                 deadline budget (max 1204 µs: 120 % and 241 %)"
            ),
            "{line}"
        );
        assert!(
            line.contains("is p99 120 µs, 12 % of the period (max 336 µs, 34 %)"),
            "{line}"
        );
        assert!(
            line.contains("the loop's p99 is 1.9× the floor's."),
            "{line}"
        );
        assert!(!line.contains('†'), "{line}");
        // 10 kHz: a 100 µs period, the budget capped at it; a short run's p99 is its max.
        let short = Measured { samples: 60, ..e2e };
        let line = headroom_line(
            "on-state trigger, event wait",
            Ok(short),
            Some(timer),
            100.0,
            100,
        );
        assert!(
            line.contains("p99 231† µs uses 231 % of the 100 µs period"),
            "{line}"
        );
        assert!(
            line.contains("(† fewer than 100 samples: that p99 is the max)"),
            "{line}"
        );
        // What is missing is said, not invented.
        let line = headroom_line(
            "on-state trigger, event wait",
            Err("the event row did not run: skipped".into()),
            None,
            1000.0,
            500,
        );
        assert!(
            line.contains(
                "the loop's end-to-end is not measured (the event row did not run: skipped)"
            ),
            "{line}"
        );
        assert!(
            line.contains("the timer floor has no samples in this run"),
            "{line}"
        );
        assert!(!line.contains('×'), "{line}");
        assert_eq!(share(0.0042), "0.42 %");
        assert_eq!(share(0.042), "4.2 %");
    }

    /// A histogram of `n` samples spread evenly over `lo_ns..=hi_ns`.
    fn spread(n: u64, lo_ns: u64, hi_ns: u64) -> Histogram<u64> {
        let mut h = crate::hist::new_histogram();
        for i in 0..n {
            let v = lo_ns + (hi_ns - lo_ns) * i / (n - 1).max(1);
            crate::hist::record(&mut h, i128::from(v));
        }
        h
    }

    /// A daemon + plant run with these stage histograms and `misses` of `cycles`.
    fn pair_run(stages: Vec<(&str, Histogram<u64>)>, cycles: u64, misses: u64) -> PairRun {
        let stats = balanced::stats::Stats::new(500_000);
        let mut report = balanced::stats::ExitReport::new(
            &stats,
            &balance_client::Telemetry::zeroed(),
            0.02,
            Vec::new(),
        );
        report.counters.cycles = cycles;
        report.counters.deadline_misses = misses;
        PairRun {
            histograms: stages
                .into_iter()
                .map(|(t, h)| (t.to_string(), h))
                .collect(),
            report,
            cpu: None,
            plant_line: "balance-plant realtime: …".into(),
            hlog: "x.hlog".into(),
            fell_at_s: None,
            plant_cycles: cycles,
            transitions: Vec::new(),
            record_bytes: None,
            driver_cpu: None,
        }
    }

    fn product_row(key: &str, name: &str, trigger: &'static str, run: PairRun) -> ProductRow {
        ProductRow {
            key: key.into(),
            name: name.into(),
            spec: DaemonSpec {
                rate_hz: 1000,
                trigger,
                wait: "event",
                cpu: Some(1),
                priority: 80,
                budget_us: 500,
                record: Recording::Off,
            },
            outcome: Ok(run),
        }
    }

    /// What a --quick run at 1 kHz gives: 3000 samples a row.
    fn quick_results() -> Results {
        let options = crate::results::Options {
            quick: true,
            rate_hz: 1000,
            duration: std::time::Duration::from_secs(3),
            control_cpu: Some(1),
            plant_cpu: Some(0),
            priority: 80,
            plant_priority: Some(70),
            load: false,
            out: "bench-out".into(),
            build: false,
            command_line: "balance-bench latency --quick".into(),
        };
        let machine = crate::machine::Machine {
            kernel: "6.18".into(),
            kernel_version: "#1 SMP PREEMPT_DYNAMIC".into(),
            preemption: "PREEMPT_DYNAMIC".into(),
            cpu: "test CPU, 2 CPUs".into(),
            rt_throttling: crate::machine::rt_throttling(1_000_000, 1_000_000),
            date: "2026-12-18".into(),
            commit: "abc".into(),
            virtualised: false,
            load_before: "0.1 0.1 0.1".into(),
        };
        let event = pair_run(
            vec![
                ("end_to_end", spread(3000, 20_000, 460_000)),
                ("compute", spread(3000, 1_000, 3_000)),
            ],
            3000,
            0,
        );
        // The plant's samples land 450–550 µs before the daemon's ticks.
        let periodic = pair_run(
            vec![
                ("end_to_end", spread(3000, 470_000, 580_000)),
                ("wake", spread(3000, 460_000, 570_000)),
                ("periodic_lateness", spread(3000, 5_000, 25_000)),
            ],
            3000,
            1000,
        );
        Results {
            options,
            machine,
            floors: vec![FloorRow {
                key: "timer".into(),
                name: "timer floor".into(),
                what: "clock_nanosleep".into(),
                histograms: vec![("lateness", spread(3000, 5_000, 120_000))],
                notes: String::new(),
            }],
            cyclictest: Err("not installed (rt-tests)".into()),
            products: vec![
                product_row("event", "on-state trigger, event wait", "on-state", event),
                product_row("periodic", "periodic trigger", "periodic", periodic),
            ],
            recordings: Vec::new(),
            drivers: Vec::new(),
            chain: Err("not run: test".into()),
            fleet: Err("not run: test".into()),
            rates: Vec::new(),
            rbf: Err("not run".into()),
            robots: Vec::new(),
            lockstep: Vec::new(),
            load: None,
            wall: std::time::Duration::from_secs(56),
            load_after: "0.2 0.2 0.2".into(),
        }
    }

    #[test]
    fn a_quick_report_opens_with_its_headroom_and_marks_the_tails_it_cannot_resolve() {
        let text = Report::new(&quick_results()).render();
        if std::env::var_os("BENCH_SHOW_REPORT").is_some() {
            println!("{text}");
        }
        let headroom = text.find("**Headroom**").expect("a headroom line");
        assert!(headroom < text.find("## Machine").unwrap(), "{text}");
        let line = text[headroom..].lines().next().unwrap();
        assert!(
            line.starts_with(
                "**Headroom** (the event row, on-state trigger, event wait): end-to-end p99 456 µs"
            ),
            "{line}"
        );
        assert!(line.contains("uses 46 % of the 1000 µs period"), "{line}");
        assert!(
            line.contains("91 % of the 500 µs deadline budget"),
            "{line}"
        );
        let rt = line_starting(&text, "| RT throttling |");
        assert!(rt.contains("| off ("), "{rt}");
        let periodic = line_starting(&text, "| periodic trigger (budget");
        assert!(
            periodic.contains("| 1000 / 3000 (33.333 %), by design: each sample waits for"),
            "{periodic}"
        );
        assert!(periodic.contains("(≈ 500 µs at p50 here)"), "{periodic}");
        let event = line_starting(&text, "| on-state trigger, event wait (budget");
        assert!(
            event.contains("† | 460 |"),
            "p99.99 of 3000 is marked: {event}"
        );
        assert!(
            text.contains("† fewer samples than the percentile needs (p99.99 needs 10000)"),
            "{text}"
        );
        // Every table line of the product section has as many cells as its header.
        let section = &text[text.find("## The product").unwrap()..text.find("Stages").unwrap()];
        let widths: Vec<usize> = section
            .lines()
            .filter(|l| l.starts_with('|'))
            .map(|l| l.matches('|').count())
            .collect();
        assert!(widths.iter().all(|w| *w == widths[0]), "{section}");
    }
}
