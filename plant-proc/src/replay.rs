//! Open-loop replay: recorded wheel currents fed to the plant model from a known initial
//! state, with no controller, noise, disturbance or delay. Replaying a closed-loop run's own
//! currents must reproduce its trajectory, which checks that the recorded command is exactly
//! what drove the plant; replaying a real robot's log shows how well the model predicts it.
//!
//! Every input is held from its own time until the next input's (zero-order hold, as a motor
//! driver holds its last command), integrated in equal RK4 steps no longer than the substep. A
//! real robot's samples are not evenly spaced, so holding each command for the interval it
//! really acted is what makes its log replay as it ran; evenly spaced inputs whose interval the
//! substep divides take exactly the steps the closed loop took.
//!
//! Inputs come from a `t,i_l,i_r` CSV (a trajectory file has those columns) or from the
//! daemon's `--record`, CSV or MCAP ([`crate::daemon_record`]); all become [`ReplayInputs`].

use core::fmt;
use std::path::Path;

use balance_control::integrator::rk4_step;
use balance_control::model::State;
use balance_control::time::seconds_from_ns;
use balance_control::{RobotParams, WheelCurrents};

use crate::daemon_record::{
    is_record_header, read_record_csv, read_record_mcap, Record, RecordRow, REQUIRED_COLUMNS,
};
use crate::plant::PlantBuildError;
use crate::recording::is_mcap;
use crate::trajectory_csv::{read_numeric, CsvError, NumericTable};

/// One input: the currents held from `t_ns` until the next input's time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputRow {
    /// Where it is in its file (the 1-based line of a CSV), for messages.
    pub line: usize,
    /// When the currents start to act, ns on the file's time axis.
    pub t_ns: u64,
    pub currents: WheelCurrents,
}

/// What a daemon record had that replay cannot use, and so bridged by holding the current
/// before it: the cycles the daemon's ring dropped (gap rows: their currents are unknown) and
/// the rejected samples (their stamp is what the daemon refused, so it cannot place their zero
/// current in time, and their state was never the robot's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Bridged {
    /// Gap rows.
    pub gaps: usize,
    /// Cycles those gap rows stand for.
    pub dropped_cycles: u64,
    /// Rejected cycles.
    pub rejected: usize,
    /// The first line bridged, for the message.
    pub first_line: Option<usize>,
}

impl Bridged {
    fn note(&mut self, line: usize) {
        self.first_line.get_or_insert(line);
    }

    /// One sentence for the user when anything was bridged.
    pub fn describe(&self, file: &str) -> Option<String> {
        let first = self.first_line?;
        Some(format!(
            "{file}: {} gap rows ({} cycles the daemon's ring dropped) and {} rejected samples \
             are bridged by holding the current before them (the first at line {first})",
            self.gaps, self.dropped_cycles, self.rejected
        ))
    }
}

/// The inputs of a replay, whatever file they came from: currents at strictly increasing
/// times, the state at the first one when the file has it, and what was bridged.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayInputs {
    /// The file, for messages.
    pub file: String,
    pub rows: Vec<InputRow>,
    /// The state at the first row's time, when the file records states (a trajectory file, a
    /// daemon record); `--initial` overrides it.
    pub initial: Option<State>,
    pub bridged: Bridged,
}

/// Why a replay cannot run; names the file and line where there is one.
#[derive(Debug, Clone, PartialEq)]
pub enum ReplayError {
    /// The file could not be read.
    Csv(CsvError),
    /// Fewer than two rows: the interval is unknown.
    TooFewRows { file: String, rows: usize },
    /// A time that is negative, not finite, or not after the previous one.
    BadTime { file: String, line: usize, t: f64 },
    /// A current that is not finite.
    NonFiniteCurrent { file: String, line: usize },
    /// The file has no state and no `--initial` was given.
    NoInitialState { file: String },
    /// The model or initial state was refused.
    Plant(PlantBuildError),
}

impl fmt::Display for ReplayError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ReplayError::Csv(err) => err.fmt(f),
            ReplayError::TooFewRows { file, rows } => write!(
                f,
                "{file}: has {rows} input rows; at least 2 are needed to know the interval"
            ),
            ReplayError::BadTime { file, line, t } => write!(
                f,
                "{file}:{line}: t = {t} s must be finite, >= 0 and after the previous row"
            ),
            ReplayError::NonFiniteCurrent { file, line } => {
                write!(f, "{file}:{line}: i_l and i_r must be finite")
            }
            ReplayError::NoInitialState { file } => write!(
                f,
                "{file} has no state columns (x,x_dot,theta,theta_dot,psi,psi_dot); give the \
                 initial state with --initial"
            ),
            ReplayError::Plant(err) => err.fmt(f),
        }
    }
}

impl std::error::Error for ReplayError {}

impl From<CsvError> for ReplayError {
    fn from(err: CsvError) -> Self {
        ReplayError::Csv(err)
    }
}

/// The longest time an input file may reach, s (32 years): t · 1e9 stays well inside u64 and
/// exact to the nanosecond.
const MAX_TIME_S: f64 = 1e9;

fn to_ns(t: f64) -> Option<u64> {
    (t.is_finite() && (0.0..=MAX_TIME_S).contains(&t)).then(|| (t * 1e9).round() as u64)
}

/// The state columns, in [`State`] order; the names a trajectory file and a daemon record share.
const STATE_COLUMNS: [&str; 6] = ["x", "x_dot", "theta", "theta_dot", "psi", "psi_dot"];

impl ReplayInputs {
    /// Reads the inputs in `path`: an MCAP record when its extension is `.mcap`; otherwise a
    /// daemon record when its header is one ([`is_record_header`]), or else a CSV with
    /// columns `t`, `i_l` and `i_r`.
    pub fn read(path: &Path) -> Result<ReplayInputs, ReplayError> {
        if is_mcap(path) {
            return ReplayInputs::from_record(&read_record_mcap(path)?);
        }
        let header = first_line(path)?;
        let columns: Vec<String> = header.split(',').map(|c| c.trim().to_string()).collect();
        if is_record_header(&columns) {
            return ReplayInputs::from_record(&read_record_csv(path)?);
        }
        if let Some(missing) = ["t", "i_l", "i_r"]
            .into_iter()
            .find(|name| !columns.iter().any(|c| c == name))
        {
            return Err(ReplayError::Csv(CsvError {
                file: path.display().to_string(),
                line: Some(1),
                message: format!(
                    "no column `{missing}`: neither a daemon record (`balanced --record`, \
                     with columns {}) nor a file with columns t,i_l,i_r; the header is {header}",
                    REQUIRED_COLUMNS.join(",")
                ),
            }));
        }
        ReplayInputs::from_table(&read_numeric(path)?)
    }

    /// A numeric CSV with columns `t` (s), `i_l` and `i_r` (A); other columns are ignored,
    /// except that a file with every state column gives the initial state from its first row.
    pub fn from_table(table: &NumericTable) -> Result<ReplayInputs, ReplayError> {
        let (t, left, right) = (
            table.column("t")?,
            table.column("i_l")?,
            table.column("i_r")?,
        );
        let mut rows = Vec::with_capacity(table.rows.len());
        for (line, values) in &table.rows {
            let t_ns = to_ns(values[t]).ok_or(ReplayError::BadTime {
                file: table.file.clone(),
                line: *line,
                t: values[t],
            })?;
            rows.push(InputRow {
                line: *line,
                t_ns,
                currents: WheelCurrents {
                    left_a: values[left],
                    right_a: values[right],
                },
            });
        }
        let state_columns: Option<Vec<usize>> = STATE_COLUMNS
            .iter()
            .map(|name| table.column(name).ok())
            .collect();
        let initial = state_columns.zip(table.rows.first()).map(|(at, (_, v))| {
            let mut state = [0.0; 6];
            for (value, &index) in state.iter_mut().zip(&at) {
                *value = v[index];
            }
            state
        });
        ReplayInputs::checked(table.file.clone(), rows, initial, Bridged::default())
    }

    /// A daemon record: every accepted cycle's command, held from its sample's stamp until the
    /// next one's (a real robot's samples are not evenly spaced, and each command acted for the
    /// interval its sample opened); the first accepted cycle's state is the initial state.
    ///
    /// Times are the record's own axis: a row stands at its cycle's `t_s`, whatever came
    /// before the first accepted cycle. Rejected samples or gaps at the start move where the
    /// record's axis begins, so replay places the first accepted cycle at its `t_s` and
    /// counts the rest from its stamp, rather than starting its own axis at 0. Gap rows and
    /// rejected cycles after it are bridged ([`Bridged`]).
    pub fn from_record(record: &Record) -> Result<ReplayInputs, ReplayError> {
        let mut rows = Vec::with_capacity(record.rows.len());
        let mut bridged = Bridged::default();
        // (first accepted stamp, its state, its t_s on the record's axis in ns)
        let mut start: Option<(u64, State, u64)> = None;
        for row in &record.rows {
            match row {
                RecordRow::Gap(gap) => {
                    // A gap before the first accepted cycle hides nothing replay would use.
                    if start.is_some() {
                        bridged.gaps += 1;
                        bridged.dropped_cycles += gap.dropped;
                        bridged.note(gap.line);
                    }
                }
                RecordRow::Cycle(cycle) if cycle.is_rejected() => {
                    if start.is_some() {
                        bridged.rejected += 1;
                        bridged.note(cycle.line);
                    }
                }
                RecordRow::Cycle(cycle) => {
                    let bad_time = || ReplayError::BadTime {
                        file: record.file.clone(),
                        line: cycle.line,
                        t: cycle.t_s,
                    };
                    if start.is_none() {
                        let axis_ns = ns_on_axis(cycle.t_s).ok_or_else(bad_time)?;
                        start = Some((cycle.stamp_ns, cycle.state, axis_ns));
                    }
                    let (origin, _, axis_ns) = start.expect("set above");
                    let t_ns = cycle
                        .stamp_ns
                        .checked_sub(origin)
                        .and_then(|since| since.checked_add(axis_ns))
                        .ok_or_else(bad_time)?;
                    rows.push(InputRow {
                        line: cycle.line,
                        t_ns,
                        currents: cycle.currents,
                    });
                }
            }
        }
        let initial = start.map(|(_, state, _)| state);
        ReplayInputs::checked(record.file.clone(), rows, initial, bridged)
    }

    /// Checks what every format must satisfy: two rows or more, times strictly increasing,
    /// finite currents.
    fn checked(
        file: String,
        rows: Vec<InputRow>,
        initial: Option<State>,
        bridged: Bridged,
    ) -> Result<ReplayInputs, ReplayError> {
        if rows.len() < 2 {
            return Err(ReplayError::TooFewRows {
                file,
                rows: rows.len(),
            });
        }
        for (i, row) in rows.iter().enumerate() {
            if i > 0 && row.t_ns <= rows[i - 1].t_ns {
                return Err(ReplayError::BadTime {
                    file,
                    line: row.line,
                    t: seconds_from_ns(row.t_ns),
                });
            }
            if !(row.currents.left_a.is_finite() && row.currents.right_a.is_finite()) {
                return Err(ReplayError::NonFiniteCurrent {
                    file,
                    line: row.line,
                });
            }
        }
        Ok(ReplayInputs {
            file,
            rows,
            initial,
            bridged,
        })
    }

    /// How long each row's currents act, ns: until the next row, and the last one as long as
    /// the one before it.
    fn intervals_ns(&self) -> impl Iterator<Item = u64> + '_ {
        let last = self.rows[self.rows.len() - 1].t_ns - self.rows[self.rows.len() - 2].t_ns;
        self.rows
            .windows(2)
            .map(|pair| pair[1].t_ns - pair[0].t_ns)
            .chain(std::iter::once(last))
    }
}

/// A record's `t_s` back in whole nanoseconds: the writers print `ns / 1e9` in the shortest
/// form that parses back, so rounding recovers the nanosecond exactly (below 2⁵² ns, about
/// 52 days). `None` for a negative or non-finite time.
fn ns_on_axis(t_s: f64) -> Option<u64> {
    let ns = (t_s * 1e9).round();
    (ns.is_finite() && ns >= 0.0 && ns < u64::MAX as f64).then_some(ns as u64)
}

fn first_line(path: &Path) -> Result<String, CsvError> {
    use std::io::BufRead;
    let cannot = |err: std::io::Error| CsvError {
        file: path.display().to_string(),
        line: None,
        message: format!("cannot read: {err}"),
    };
    let file = std::fs::File::open(path).map_err(cannot)?;
    let mut line = String::new();
    std::io::BufReader::new(file)
        .read_line(&mut line)
        .map_err(cannot)?;
    Ok(line.trim_end().to_string())
}

/// Integrates `state` for `interval_ns` with `currents` held, in `interval / substep` (rounded
/// up) equal RK4 steps. When the substep divides the interval the step is the substep itself,
/// to the bit, which is what the closed loop's plant takes.
fn hold(
    robot: &RobotParams,
    mut state: State,
    currents: WheelCurrents,
    interval_ns: u64,
    substep_ns: u64,
) -> State {
    let steps = interval_ns.div_ceil(substep_ns);
    let h = if interval_ns.is_multiple_of(steps) {
        seconds_from_ns(interval_ns / steps)
    } else {
        seconds_from_ns(interval_ns) / steps as f64
    };
    // No external force: the plant's disturbance sum over no pulse, [0, 0, 0].
    let external = [0.0; 3];
    for _ in 0..steps {
        state = rk4_step(
            robot,
            &state,
            [currents.left_a, currents.right_a],
            &external,
            h,
        );
    }
    state
}

/// Replays `inputs` on `robot` from `initial` (or the inputs' own initial state), each current
/// held for its interval (the last one for as long as the one before it), in RK4 steps of at
/// most `substep_ns`. Returns the state at every input time and one interval after the last:
/// `inputs.rows.len() + 1` rows of (t s, state).
pub fn replay(
    robot: RobotParams,
    initial: Option<State>,
    inputs: &ReplayInputs,
    substep_ns: u64,
) -> Result<Vec<(f64, State)>, ReplayError> {
    if let Some((name, value)) = robot.first_invalid() {
        return Err(ReplayError::Plant(PlantBuildError::InvalidRobot {
            name,
            value,
        }));
    }
    let mut state = initial
        .or(inputs.initial)
        .ok_or_else(|| ReplayError::NoInitialState {
            file: inputs.file.clone(),
        })?;
    if let Some((index, &value)) = state.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ReplayError::Plant(PlantBuildError::NonFiniteInitialState {
            index,
            value,
        }));
    }
    // A zero substep cannot come from the command line (it parses a period > 0); one step
    // per nanosecond is the finest there is.
    let substep_ns = substep_ns.max(1);
    let mut out = Vec::with_capacity(inputs.rows.len() + 1);
    let mut t_ns = inputs.rows[0].t_ns;
    for (row, interval_ns) in inputs.rows.iter().zip(inputs.intervals_ns()) {
        out.push((seconds_from_ns(row.t_ns), state));
        state = hold(&robot, state, row.currents, interval_ns, substep_ns);
        t_ns = row.t_ns + interval_ns;
    }
    out.push((seconds_from_ns(t_ns), state));
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(rows: &[(u64, f64)]) -> ReplayInputs {
        let rows = rows
            .iter()
            .enumerate()
            .map(|(i, &(t_ns, current))| InputRow {
                line: i + 2,
                t_ns,
                currents: WheelCurrents {
                    left_a: current,
                    right_a: -current,
                },
            })
            .collect();
        ReplayInputs::checked("in.csv".into(), rows, None, Bridged::default()).unwrap()
    }

    const TILTED: State = [0.0, 0.0, 0.05, 0.0, 0.0, 0.0];

    #[test]
    fn a_current_held_over_an_uneven_interval_is_the_same_current_held_substep_by_substep() {
        // 0.3 ms of 1 A then 0.7 ms of 2 A, against the same currents one 0.1 ms row each.
        let uneven = inputs(&[(0, 1.0), (300_000, 2.0), (1_000_000, 0.0)]);
        let mut fine_rows: Vec<(u64, f64)> = (0..10)
            .map(|k| (k * 100_000, if k < 3 { 1.0 } else { 2.0 }))
            .collect();
        fine_rows.push((1_000_000, 0.0));
        let fine = inputs(&fine_rows);
        let robot = RobotParams::default();
        let a = replay(robot, Some(TILTED), &uneven, 100_000).unwrap();
        let b = replay(robot, Some(TILTED), &fine, 100_000).unwrap();
        assert_eq!(a.len(), 4);
        assert_eq!(a[1], b[3], "at 0.3 ms");
        assert_eq!(a[2], b[10], "at 1 ms");
        assert_ne!(a[2].1, TILTED, "the currents moved the robot");
    }

    #[test]
    fn an_interval_the_substep_does_not_divide_takes_equal_shorter_steps() {
        let held = inputs(&[(0, 1.0), (250_000, 1.0)]);
        let at_substep =
            |substep_ns| replay(RobotParams::default(), Some(TILTED), &held, substep_ns).unwrap();
        let coarse = at_substep(100_000);
        // 250 µs in three equal steps is close to 250 µs in 250 steps of 1 µs.
        let fine = at_substep(1_000);
        for (a, b) in coarse[1].1.iter().zip(&fine[1].1) {
            assert!((a - b).abs() < 1e-9, "{a} vs {b}");
        }
        assert_eq!(coarse[2].0, seconds_from_ns(500_000));
    }

    #[test]
    fn times_must_increase_and_a_state_must_come_from_somewhere() {
        let rows = vec![
            InputRow {
                line: 2,
                t_ns: 1_000,
                currents: WheelCurrents::ZERO,
            },
            InputRow {
                line: 3,
                t_ns: 1_000,
                currents: WheelCurrents::ZERO,
            },
        ];
        let err =
            ReplayInputs::checked("in.csv".into(), rows, None, Bridged::default()).unwrap_err();
        let message = err.to_string();
        assert!(message.starts_with("in.csv:3: t = "), "{message}");
        assert!(message.ends_with("after the previous row"), "{message}");
        let stateless = inputs(&[(0, 0.0), (1_000_000, 0.0)]);
        let err = replay(RobotParams::default(), None, &stateless, 100_000).unwrap_err();
        assert!(matches!(err, ReplayError::NoInitialState { .. }), "{err}");
    }
}
