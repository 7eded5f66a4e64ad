//! The simulator's CSV files. Floats are written with Rust's `{}` formatting, the shortest
//! text that parses back to the same `f64`, so a file read back is bit-identical to the run.
//!
//! * Trajectory (`DIR/<controller>.csv`, header [`TRAJECTORY_HEADER`]): one row per control
//!   step, t = 0, T, …, duration − T (duration/T rows, fewer if the robot fell; the last row
//!   is then the first fallen state). The state columns are the TRUE state at t, not the noisy
//!   sample; i_l, i_r are the command computed from that sample (with a delay it acts later);
//!   S and s3 are the sliding surfaces, NaN for LQR.
//! * Replay inputs (`replay --inputs`): columns `t`, `i_l`, `i_r` ([`INPUTS_HEADER`]); other
//!   columns are ignored, so a trajectory file replays directly (read by
//!   [`crate::replay::ReplayInputs`], which also reads the daemon's record).
//! * Replay states ([`STATES_HEADER`]): t and the state.

use std::fmt;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use balance_control::model::State;
use balance_control::WheelCurrents;

use crate::closed_loop::StepRecord;

/// Header of a trajectory file; an interface, keep exactly.
pub const TRAJECTORY_HEADER: &str = "t,x,x_dot,theta,theta_dot,psi,psi_dot,i_l,i_r,x_d,psi_d,S,s3";
/// Header of a replay input file.
pub const INPUTS_HEADER: &str = "t,i_l,i_r";
/// Header of a replay output file.
pub const STATES_HEADER: &str = "t,x,x_dot,theta,theta_dot,psi,psi_dot";

/// A CSV file that cannot be read or written; names the file and, for content, the line.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvError {
    pub file: String,
    /// 1-based line number, for errors in the content.
    pub line: Option<usize>,
    pub message: String,
}

impl fmt::Display for CsvError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.line {
            Some(line) => write!(f, "{}:{line}: {}", self.file, self.message),
            None => write!(f, "{}: {}", self.file, self.message),
        }
    }
}

impl std::error::Error for CsvError {}

/// A numeric CSV: its header's columns and its rows.
#[derive(Debug, Clone, PartialEq)]
pub struct NumericTable {
    pub file: String,
    pub columns: Vec<String>,
    /// Rows with their 1-based line numbers.
    pub rows: Vec<(usize, Vec<f64>)>,
}

impl NumericTable {
    /// Index of column `name`, or an error naming the columns there are.
    pub fn column(&self, name: &str) -> Result<usize, CsvError> {
        self.columns
            .iter()
            .position(|c| c == name)
            .ok_or_else(|| CsvError {
                file: self.file.clone(),
                line: Some(1),
                message: format!(
                    "no column `{name}`; the header has {}",
                    self.columns.join(",")
                ),
            })
    }

    /// The state [x, ẋ, θ, θ̇, ψ, ψ̇] of `row`, read by column name (the logs that carry a
    /// state name its columns as the trajectory does).
    pub fn state(&self, row: &[f64]) -> Result<State, CsvError> {
        const COLUMNS: [&str; 6] = ["x", "x_dot", "theta", "theta_dot", "psi", "psi_dot"];
        let mut state = [0.0; 6];
        for (s, name) in state.iter_mut().zip(COLUMNS) {
            *s = row[self.column(name)?];
        }
        Ok(state)
    }

    /// `value` of line `line` as a CLOCK_MONOTONIC stamp in ns: finite and not negative (a
    /// whole number below 2⁵³, so the `f64` read it exactly).
    pub fn monotonic_ns(&self, line: usize, value: f64) -> Result<u64, CsvError> {
        if value.is_finite() && value >= 0.0 {
            Ok(value as u64)
        } else {
            Err(CsvError {
                file: self.file.clone(),
                line: Some(line),
                message: format!("mono_ns = {value} is not a CLOCK_MONOTONIC time"),
            })
        }
    }

    fn require_header(&self, expected: &str) -> Result<(), CsvError> {
        if self.columns.join(",") == expected {
            Ok(())
        } else {
            Err(CsvError {
                file: self.file.clone(),
                line: Some(1),
                message: format!(
                    "header is `{}`; expected `{expected}`",
                    self.columns.join(",")
                ),
            })
        }
    }
}

/// Read a CSV of numbers with a header line. Every row must have as many fields as the header
/// and every field must parse as an `f64` (NaN and inf included).
pub fn read_numeric(path: &Path) -> Result<NumericTable, CsvError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|err| CsvError {
        file: file.clone(),
        line: None,
        message: format!("cannot read: {err}"),
    })?;
    let mut lines = text.lines().enumerate();
    let columns: Vec<String> = match lines.next() {
        Some((_, header)) => header.split(',').map(|c| c.trim().to_string()).collect(),
        None => {
            return Err(CsvError {
                file,
                line: None,
                message: "is empty; expected a header line".to_string(),
            })
        }
    };
    let mut rows = Vec::new();
    for (i, line) in lines {
        let number = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != columns.len() {
            return Err(CsvError {
                file,
                line: Some(number),
                message: format!(
                    "has {} fields; the header has {}",
                    fields.len(),
                    columns.len()
                ),
            });
        }
        let mut values = Vec::with_capacity(fields.len());
        for (field, column) in fields.iter().zip(&columns) {
            let value = field.trim().parse::<f64>().map_err(|_| CsvError {
                file: file.clone(),
                line: Some(number),
                message: format!("column `{column}` = {:?} is not a number", field.trim()),
            })?;
            values.push(value);
        }
        rows.push((number, values));
    }
    Ok(NumericTable {
        file,
        columns,
        rows,
    })
}

fn create(path: &Path) -> Result<(BufWriter<File>, String), CsvError> {
    let file = path.display().to_string();
    let handle = File::create(path).map_err(|err| CsvError {
        file: file.clone(),
        line: None,
        message: format!("cannot create: {err}"),
    })?;
    Ok((BufWriter::new(handle), file))
}

fn write_failed(file: &str, err: std::io::Error) -> CsvError {
    CsvError {
        file: file.to_string(),
        line: None,
        message: format!("cannot write: {err}"),
    }
}

/// One row of a file whose columns are t, the state, then `after`.
fn write_state_row(
    out: &mut impl Write,
    t: f64,
    state: &State,
    after: &[f64],
) -> std::io::Result<()> {
    write!(out, "{t}")?;
    for value in state.iter().chain(after) {
        write!(out, ",{value}")?;
    }
    writeln!(out)
}

/// Write a trajectory file.
pub fn write_trajectory(path: &Path, records: &[StepRecord]) -> Result<(), CsvError> {
    let (mut out, file) = create(path)?;
    let result = (|| {
        writeln!(out, "{TRAJECTORY_HEADER}")?;
        for r in records {
            let c = &r.currents;
            let after = [
                c.left_a,
                c.right_a,
                r.x_d,
                r.psi_d,
                r.sliding_s,
                r.sliding_s3,
            ];
            write_state_row(&mut out, r.t, &r.state, &after)?;
        }
        out.flush()
    })();
    result.map_err(|err| write_failed(&file, err))
}

/// Read a trajectory file back (the header must be exactly [`TRAJECTORY_HEADER`]).
pub fn read_trajectory(path: &Path) -> Result<Vec<StepRecord>, CsvError> {
    let table = read_numeric(path)?;
    table.require_header(TRAJECTORY_HEADER)?;
    Ok(table
        .rows
        .iter()
        .map(|(_, v)| StepRecord {
            t: v[0],
            state: [v[1], v[2], v[3], v[4], v[5], v[6]],
            currents: WheelCurrents {
                left_a: v[7],
                right_a: v[8],
            },
            x_d: v[9],
            psi_d: v[10],
            sliding_s: v[11],
            sliding_s3: v[12],
        })
        .collect())
}

/// Write a replay output file.
pub fn write_states(path: &Path, rows: &[(f64, State)]) -> Result<(), CsvError> {
    let (mut out, file) = create(path)?;
    let result = (|| {
        writeln!(out, "{STATES_HEADER}")?;
        for (t, s) in rows {
            write_state_row(&mut out, *t, s, &[])?;
        }
        out.flush()
    })();
    result.map_err(|err| write_failed(&file, err))
}

/// Read a replay output file back (the header must be exactly [`STATES_HEADER`]).
pub fn read_states(path: &Path) -> Result<Vec<(f64, State)>, CsvError> {
    let table = read_numeric(path)?;
    table.require_header(STATES_HEADER)?;
    Ok(table
        .rows
        .iter()
        .map(|(_, v)| (v[0], [v[1], v[2], v[3], v[4], v[5], v[6]]))
        .collect())
}
