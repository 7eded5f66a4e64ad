//! Open-loop replay: recorded wheel currents fed to the plant model from a known initial
//! state, with no controller, noise, disturbance or delay. Replaying a closed-loop run's own
//! currents must reproduce its trajectory, which checks that the recorded command is exactly
//! what drove the plant (and, on hardware logs, how well the model predicts the robot).

use core::fmt;

use balance_control::model::State;
use balance_control::time::seconds_from_ns;
use balance_control::{RobotParams, WheelCurrents};

use crate::plant::{PlantBuildError, PlantConfig, SensorNoise, SimulatedPlant};
use crate::trajectory_csv::InputRow;

/// Input rows checked to be evenly spaced: row i starts at `t0_ns + i · interval_ns`.
#[derive(Debug, Clone, PartialEq)]
pub struct EvenInputs {
    pub t0_ns: u64,
    pub interval_ns: u64,
    pub currents: Vec<WheelCurrents>,
}

/// Why a replay cannot run; names the file and line where there is one.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayError {
    /// Fewer than two rows: the interval is unknown.
    TooFewRows { file: String, rows: usize },
    /// A time that is negative, not finite, or not after the previous one.
    BadTime { file: String, line: usize, t: f64 },
    /// A row off the even grid the first two rows define.
    NotEvenlySpaced {
        file: String,
        line: usize,
        t: f64,
        expected: f64,
        interval_s: f64,
    },
    /// A current that is not finite.
    NonFiniteCurrent { file: String, line: usize },
    /// The input interval is not a whole multiple of the substep.
    IntervalNotMultipleOfSubstep { interval_ns: u64, substep_ns: u64 },
    /// The model or initial state was refused.
    Plant(PlantBuildError),
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplayError::TooFewRows { file, rows } => write!(
                f,
                "{file}: has {rows} input rows; at least 2 are needed to know the interval"
            ),
            ReplayError::BadTime { file, line, t } => write!(
                f,
                "{file}:{line}: t = {t} must be finite, >= 0 and after the previous row"
            ),
            ReplayError::NotEvenlySpaced {
                file,
                line,
                t,
                expected,
                interval_s,
            } => write!(
                f,
                "{file}:{line}: t = {t} breaks the even spacing; expected {expected} (interval \
                 {interval_s} s from the first two rows)"
            ),
            ReplayError::NonFiniteCurrent { file, line } => {
                write!(f, "{file}:{line}: i_l and i_r must be finite")
            }
            ReplayError::IntervalNotMultipleOfSubstep {
                interval_ns,
                substep_ns,
            } => write!(
                f,
                "the input interval {} s is not a whole multiple of the substep {} s; choose \
                 --substep so that it divides the interval",
                seconds_from_ns(*interval_ns),
                seconds_from_ns(*substep_ns)
            ),
            ReplayError::Plant(err) => err.fmt(f),
        }
    }
}

impl std::error::Error for ReplayError {}

fn to_ns(t: f64) -> Option<u64> {
    // 1e9 s (32 years) keeps t · 1e9 well inside u64 and exact to the nanosecond.
    (t.is_finite() && (0.0..=1e9).contains(&t)).then(|| (t * 1e9).round() as u64)
}

/// Check that `rows` (from `file`) are evenly spaced and finite. A row may sit off the grid by
/// at most a thousandth of the interval, so that times printed with few digits still pass.
pub fn even_inputs(file: &str, rows: &[InputRow]) -> Result<EvenInputs, ReplayError> {
    if rows.len() < 2 {
        return Err(ReplayError::TooFewRows {
            file: file.to_string(),
            rows: rows.len(),
        });
    }
    let bad_time = |row: &InputRow| ReplayError::BadTime {
        file: file.to_string(),
        line: row.line,
        t: row.t,
    };
    let t0_ns = to_ns(rows[0].t).ok_or_else(|| bad_time(&rows[0]))?;
    let t1_ns = to_ns(rows[1].t).ok_or_else(|| bad_time(&rows[1]))?;
    if t1_ns <= t0_ns {
        return Err(bad_time(&rows[1]));
    }
    let interval_ns = t1_ns - t0_ns;
    let tolerance_ns = interval_ns / 1000;
    let mut currents = Vec::with_capacity(rows.len());
    for (i, row) in rows.iter().enumerate() {
        let t_ns = to_ns(row.t).ok_or_else(|| bad_time(row))?;
        let expected_ns = t0_ns + i as u64 * interval_ns;
        if t_ns.abs_diff(expected_ns) > tolerance_ns {
            return Err(ReplayError::NotEvenlySpaced {
                file: file.to_string(),
                line: row.line,
                t: row.t,
                expected: seconds_from_ns(expected_ns),
                interval_s: seconds_from_ns(interval_ns),
            });
        }
        if !(row.currents.left_a.is_finite() && row.currents.right_a.is_finite()) {
            return Err(ReplayError::NonFiniteCurrent {
                file: file.to_string(),
                line: row.line,
            });
        }
        currents.push(row.currents);
    }
    Ok(EvenInputs {
        t0_ns,
        interval_ns,
        currents,
    })
}

/// Replay `inputs` on `robot` from `initial`, each current held for one interval (the last
/// one too), integrated in RK4 substeps of `substep_ns`. Returns the state at every input
/// time and one interval after the last: `inputs.currents.len() + 1` rows.
///
/// The plant is the same [`SimulatedPlant`] the closed loop steps, so a replay of a run's own
/// currents performs the same floating-point operations in the same order.
pub fn replay(
    robot: RobotParams,
    initial: State,
    inputs: &EvenInputs,
    substep_ns: u64,
) -> Result<Vec<(f64, State)>, ReplayError> {
    if substep_ns == 0 || !inputs.interval_ns.is_multiple_of(substep_ns) {
        return Err(ReplayError::IntervalNotMultipleOfSubstep {
            interval_ns: inputs.interval_ns,
            substep_ns,
        });
    }
    let mut plant = SimulatedPlant::new(PlantConfig {
        robot,
        initial,
        period_ns: inputs.interval_ns,
        substep_ns,
        disturbances: Vec::new(),
        noise: SensorNoise::NONE,
        delay_periods: 0,
    })
    .map_err(ReplayError::Plant)?;
    let time = |i: usize| seconds_from_ns(inputs.t0_ns + i as u64 * inputs.interval_ns);
    let mut out = Vec::with_capacity(inputs.currents.len() + 1);
    for (i, command) in inputs.currents.iter().enumerate() {
        out.push((time(i), plant.true_state()));
        plant.apply(*command);
        plant.advance_period();
    }
    out.push((time(inputs.currents.len()), plant.true_state()));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(times: &[f64]) -> Vec<InputRow> {
        times
            .iter()
            .enumerate()
            .map(|(i, &t)| InputRow {
                line: i + 2,
                t,
                currents: WheelCurrents::ZERO,
            })
            .collect()
    }

    #[test]
    fn uneven_rows_are_refused_with_their_line() {
        let err = even_inputs("in.csv", &rows(&[0.0, 0.001, 0.002, 0.0035])).unwrap_err();
        assert_eq!(
            err.to_string(),
            "in.csv:5: t = 0.0035 breaks the even spacing; expected 0.003 (interval 0.001 s \
             from the first two rows)"
        );
        assert!(matches!(
            even_inputs("in.csv", &rows(&[0.0])),
            Err(ReplayError::TooFewRows { rows: 1, .. })
        ));
    }

    #[test]
    fn replay_returns_one_more_row_than_inputs() {
        let inputs = even_inputs("in.csv", &rows(&[0.5, 0.501, 0.502])).unwrap();
        let out = replay(RobotParams::default(), [0.0; 6], &inputs, 100_000).unwrap();
        assert_eq!(out.len(), 4);
        assert_eq!(out[3].0, seconds_from_ns(503_000_000));
        assert!(matches!(
            replay(RobotParams::default(), [0.0; 6], &inputs, 300_000),
            Err(ReplayError::IntervalNotMultipleOfSubstep { .. })
        ));
    }
}
