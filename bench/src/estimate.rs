//! The estimator against the truth, for a run on emulated hardware: balance-odrive's
//! `--estimate-log` CSV joined on CLOCK_MONOTONIC with balance-plant's `--hardware-log`
//! truth.csv, the estimation error of each state, and DIR/estimate.png (θ, θ̇, x, ψ: the
//! estimate dashed over the truth solid, the error's RMS in each panel's legend).
//!
//! The join: each estimate row the driver published is paired with the newest truth row at or
//! before its `mono_ns` (the plant's state when the driver's period ran). Truth rows with
//! t_s = NaN are the held phase (the emulator holds the body upright until both axes are in
//! closed loop) and pair with nothing; an estimate more than two plant periods after its
//! truth row (the plant had stopped, or the log has a hole) is left out rather than compared
//! with a stale state.

use std::path::Path;

#[cfg(test)]
use balance_plant::hardware::truth_log;
use balance_plant::hardware::truth_log::TruthRow;
use balance_plant::plot::{draw_legend, draw_time_mesh};
use balance_plant::trajectory_csv::{read_numeric, CsvError};
use plotters::prelude::*;

use crate::plot::PlotError;

/// One row of balance-odrive's estimate log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    /// The driver's period, CLOCK_MONOTONIC ns.
    pub mono_ns: u64,
    /// [x, ẋ, θ, θ̇, ψ, ψ̇] as the driver estimated it.
    pub state: [f64; 6],
    /// Whether the driver published this estimate to the daemon (after calibration, with
    /// fresh sensors).
    pub published: bool,
}

/// Reads balance-odrive's `--estimate-log FILE`.
pub fn read_estimate(path: &Path) -> Result<Vec<EstimateRow>, CsvError> {
    let table = read_numeric(path)?;
    let (mono, published) = (table.column("mono_ns")?, table.column("published")?);
    table
        .rows
        .iter()
        .map(|(line, row)| {
            Ok(EstimateRow {
                mono_ns: table.monotonic_ns(*line, row[mono])?,
                state: table.state(row)?,
                published: row[published] != 0.0,
            })
        })
        .collect()
}

/// An estimate beside the truth it is judged by.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joined {
    /// The truth row's plant time, s (the figure's time axis, as trajectory.png's).
    pub t_s: f64,
    /// The estimate.
    pub estimate: [f64; 6],
    /// The truth.
    pub truth: [f64; 6],
}

/// Joins the published estimates with the truth (see the module docs). `truth` must be in
/// CLOCK_MONOTONIC order, as the emulator writes it.
pub fn join(estimates: &[EstimateRow], truth: &[TruthRow]) -> Vec<Joined> {
    let released: Vec<&TruthRow> = truth.iter().filter(|r| r.t_s.is_finite()).collect();
    let Some(max_age_ns) = max_age_ns(&released) else {
        return Vec::new();
    };
    estimates
        .iter()
        .filter(|e| e.published)
        .filter_map(|e| {
            // The number of truth rows at or before the estimate; the last of them is its pair.
            let at_or_before = released.partition_point(|r| r.mono_ns <= e.mono_ns);
            let row = released.get(at_or_before.checked_sub(1)?)?;
            (e.mono_ns - row.mono_ns <= max_age_ns).then_some(Joined {
                t_s: row.t_s,
                estimate: e.state,
                truth: row.state,
            })
        })
        .collect()
}

/// Two plant periods (the spacing of the first two released truth rows); a single row has no
/// period, so nothing is joined to it beyond its own instant.
fn max_age_ns(released: &[&TruthRow]) -> Option<u64> {
    match released {
        [] => None,
        [_] => Some(0),
        [first, second, ..] => Some(2 * second.mono_ns.saturating_sub(first.mono_ns)),
    }
}

/// The estimation error of one state over a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// Root mean square of estimate − truth.
    pub rms: f64,
    /// Largest |estimate − truth|.
    pub max_abs: f64,
}

/// The error of state `index` over `joined`; `None` without rows.
pub fn error_stats(joined: &[Joined], index: usize) -> Option<ErrorStats> {
    if joined.is_empty() {
        return None;
    }
    let (sum_sq, max_abs) = joined.iter().fold((0.0, 0.0f64), |(sum, max), j| {
        let e = j.estimate[index] - j.truth[index];
        (sum + e * e, max.max(e.abs()))
    });
    Some(ErrorStats {
        rms: (sum_sq / joined.len() as f64).sqrt(),
        max_abs,
    })
}

/// A state the figure draws.
pub struct Panel {
    /// Index into the state vector.
    pub index: usize,
    /// Its symbol, for legends and the summary line.
    pub name: &'static str,
    /// Its unit.
    pub unit: &'static str,
    /// Angles are also given in degrees.
    pub angle: bool,
}

/// The four panels of estimate.png, in order: what balancing depends on first.
pub const PANELS: [Panel; 4] = [
    Panel {
        index: 2,
        name: "θ",
        unit: "rad",
        angle: true,
    },
    Panel {
        index: 3,
        // Not "θ̇": the figure's font draws no combining dot.
        name: "dθ/dt",
        unit: "rad/s",
        angle: true,
    },
    Panel {
        index: 0,
        name: "x",
        unit: "m",
        angle: false,
    },
    Panel {
        index: 4,
        name: "ψ",
        unit: "rad",
        angle: true,
    },
];

/// Three significant digits, as a plain decimal ("0.000512", "3.00", "41.2").
fn sig3(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let digits = (2 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    format!("{v:.digits$}")
}

/// "RMS 0.000512 rad (0.0293°), max 0.00201 rad (0.115°)".
pub fn error_text(panel: &Panel, e: &ErrorStats) -> String {
    let value = |v: f64| {
        if panel.angle {
            let deg_unit = panel.unit.replace("rad", "°");
            format!(
                "{} {} ({}{deg_unit})",
                sig3(v),
                panel.unit,
                sig3(v.to_degrees())
            )
        } else {
            format!("{} {}", sig3(v), panel.unit)
        }
    };
    format!("RMS {}, max {}", value(e.rms), value(e.max_abs))
}

/// One line for a terminal: every panel's RMS and max error and the rows compared.
pub fn summary_line(joined: &[Joined]) -> String {
    let parts: Vec<String> = PANELS
        .iter()
        .filter_map(|p| {
            error_stats(joined, p.index).map(|e| format!("{} {}", p.name, error_text(p, &e)))
        })
        .collect();
    if parts.is_empty() {
        "estimate vs truth: no published estimate overlaps the released truth".into()
    } else {
        format!(
            "estimate vs truth ({} published estimates): {}",
            joined.len(),
            parts.join("; ")
        )
    }
}

/// Size of estimate.png, px: four panels of about 340 px.
pub const SIZE_PX: (u32, u32) = (1200, 1400);

/// Truth and estimate colours: the truth black as the reference of trajectory.png, the
/// estimate the tab10 red.
const TRUTH_COLOUR: RGBColor = RGBColor(0, 0, 0);
const ESTIMATE_COLOUR: RGBColor = RGBColor(214, 39, 40);

/// Draws `joined` into `png`: one panel per [`PANELS`] entry, truth solid, estimate dashed.
pub fn plot_estimate(png: &Path, title: &str, joined: &[Joined]) -> Result<(), PlotError> {
    draw(png, title, joined).map_err(|message| PlotError {
        file: png.display().to_string(),
        message,
    })
}

fn draw(png: &Path, title: &str, joined: &[Joined]) -> Result<(), String> {
    if joined.is_empty() {
        return Err("no published estimate overlaps the released truth".into());
    }
    let err = |e: DrawingAreaErrorKind<_>| e.to_string();
    let root = BitMapBackend::new(png, SIZE_PX).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    let root = root.titled(title, ("sans-serif", 28)).map_err(err)?;
    let t_lo = joined.first().map_or(0.0, |j| j.t_s).min(0.0);
    let t_hi = joined.last().map_or(1.0, |j| j.t_s).max(t_lo + 1e-3);
    let areas = root.split_evenly((PANELS.len(), 1));
    for (area, panel) in areas.iter().zip(PANELS.iter()) {
        let values = joined
            .iter()
            .flat_map(|j| [j.estimate[panel.index], j.truth[panel.index]]);
        let (y_lo, y_hi) = y_range(values);
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(36)
            .y_label_area_size(80)
            .build_cartesian_2d(t_lo..t_hi, y_lo..y_hi)
            .map_err(err)?;
        draw_time_mesh(&mut chart, &format!("{} ({})", panel.name, panel.unit)).map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                joined.iter().map(|j| (j.t_s, j.truth[panel.index])),
                TRUTH_COLOUR.stroke_width(2),
            ))
            .map_err(err)?
            .label(format!("{} true (the emulator's)", panel.name))
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], TRUTH_COLOUR.stroke_width(3))
            });
        let stats =
            error_stats(joined, panel.index).map_or_else(String::new, |e| error_text(panel, &e));
        chart
            .draw_series(DashedLineSeries::new(
                joined.iter().map(|j| (j.t_s, j.estimate[panel.index])),
                8,
                6,
                ESTIMATE_COLOUR.stroke_width(2),
            ))
            .map_err(err)?
            .label(format!(
                "{} estimated (balance-odrive): error {stats}",
                panel.name
            ))
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 10, y)], ESTIMATE_COLOUR.stroke_width(3))
            });
        draw_legend(&mut chart, SeriesLabelPosition::UpperRight, 17).map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

/// [`balance_plant::plot::y_range`] with room above for the legend, which takes the top of
/// the panel: a third of the data's span more.
fn y_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = balance_plant::plot::y_range(values);
    (lo, hi + (hi - lo) / 3.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(mono_ns: u64, t_s: f64, theta: f64) -> TruthRow {
        TruthRow {
            mono_ns,
            t_s,
            state: [0.0, 0.0, theta, 0.0, 0.0, 0.0],
        }
    }

    fn estimate(mono_ns: u64, theta: f64, published: bool) -> EstimateRow {
        EstimateRow {
            mono_ns,
            state: [0.0, 0.0, theta, 0.0, 0.0, 0.0],
            published,
        }
    }

    #[test]
    fn each_published_estimate_meets_the_newest_released_truth_at_or_before_it() {
        // Held at 1000 and 2000 (t_s NaN), released from 3000 on, 1000 ns apart; the plant
        // stops after 6000.
        let truth = [
            truth(1000, f64::NAN, 9.0),
            truth(2000, f64::NAN, 9.0),
            truth(3000, 0.0, 0.1),
            truth(4000, 0.001, 0.2),
            truth(5000, 0.002, 0.3),
            truth(6000, 0.003, 0.4),
        ];
        let estimates = [
            estimate(2500, 1.0, true),  // held phase: no released truth before it
            estimate(3000, 1.1, true),  // same instant as a truth row: that row
            estimate(3999, 1.2, true),  // just before the next row: still the earlier one
            estimate(4500, 1.3, false), // not published: left out
            estimate(5200, 1.4, true),
            estimate(8000, 1.5, true), // 2000 ns after the last row: two periods, kept
            estimate(8001, 1.6, true), // beyond two periods: the plant had stopped
        ];
        let joined = join(&estimates, &truth);
        let pairs: Vec<(f64, f64, f64)> = joined
            .iter()
            .map(|j| (j.t_s, j.estimate[2], j.truth[2]))
            .collect();
        assert_eq!(
            pairs,
            [
                (0.0, 1.1, 0.1),
                (0.0, 1.2, 0.1),
                (0.002, 1.4, 0.3),
                (0.003, 1.5, 0.4),
            ]
        );
    }

    #[test]
    fn three_significant_digits() {
        assert_eq!(sig3(0.000512345), "0.000512");
        assert_eq!(sig3(3.0), "3.00");
        assert_eq!(sig3(41.25), "41.2");
        assert_eq!(sig3(1234.0), "1234");
        assert_eq!(sig3(0.0), "0");
    }

    #[test]
    fn no_released_truth_joins_nothing() {
        let truth = [truth(1000, f64::NAN, 0.0)];
        assert!(join(&[estimate(2000, 0.0, true)], &truth).is_empty());
        assert!(join(&[estimate(2000, 0.0, true)], &[]).is_empty());
        assert_eq!(error_stats(&[], 2), None);
    }

    #[test]
    fn the_error_is_rms_and_max_of_estimate_minus_truth() {
        let row = |e: f64, t: f64| Joined {
            t_s: 0.0,
            estimate: [0.0, 0.0, e, 0.0, 0.0, 0.0],
            truth: [0.0, 0.0, t, 0.0, 0.0, 0.0],
        };
        let stats = error_stats(&[row(1.0, 4.0), row(2.0, 6.0)], 2).unwrap();
        assert_eq!(stats.max_abs, 4.0);
        assert!((stats.rms - (12.5f64).sqrt()).abs() < 1e-12);
        let line = summary_line(&[row(1.0, 4.0)]);
        assert!(
            line.starts_with(
                "estimate vs truth (1 published estimates): θ RMS 3.00 rad (172°), max 3.00 rad"
            ),
            "{line}"
        );
    }

    #[test]
    fn the_logs_read_by_their_headers() {
        let dir = std::env::temp_dir().join(format!("bench-estimate-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let truth_csv = dir.join("truth.csv");
        std::fs::write(
            &truth_csv,
            format!(
                "{}\n10976294589599,NaN,0,0,0,0,0,0\n10976295589599,0,1,2,3,4,5,6\n\
                 10976296589599,0.001,1,2,3,4,5,6\n",
                truth_log::HEADER
            ),
        )
        .unwrap();
        let estimate_csv = dir.join("estimate.csv");
        std::fs::write(
            &estimate_csv,
            "mono_ns,imu_stamp_ns,x,x_dot,theta,theta_dot,psi,psi_dot,published,engagement,mode,\
             left_torque_nm,right_torque_nm\n10976295600000,10976295500000,1,2,3,4,5,6,1,2,2,0.1,-0.1\n",
        )
        .unwrap();
        let truth = truth_log::read(&truth_csv).unwrap();
        assert_eq!(truth.len(), 3);
        assert!(truth[0].t_s.is_nan());
        assert_eq!(truth[1].mono_ns, 10_976_295_589_599);
        assert_eq!(truth[1].state, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let estimates = read_estimate(&estimate_csv).unwrap();
        assert_eq!(
            estimates,
            [EstimateRow {
                mono_ns: 10_976_295_600_000,
                state: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
                published: true,
            }]
        );
        assert_eq!(join(&estimates, &truth).len(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
