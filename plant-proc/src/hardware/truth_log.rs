//! `--hardware-log DIR/truth.csv`: the emulated robot's true state each period, written by the
//! emulator and read back by whoever judges the driver's estimate against it (the bench's
//! estimate figure, the hardware tests), so that the file has one writer, one reader and one
//! row type.

use std::path::Path;

use balance_control::model::State;

use crate::trajectory_csv::{read_numeric, CsvError};

/// The truth log's columns, in order.
pub const HEADER: &str = "mono_ns,t_s,x,x_dot,theta,theta_dot,psi,psi_dot";

/// One period's truth: the plant's true state at a CLOCK_MONOTONIC instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthRow {
    /// CLOCK_MONOTONIC, ns.
    pub mono_ns: u64,
    /// Plant time since the release, s; NaN while the robot is held.
    pub t_s: f64,
    /// [x, ẋ, θ, θ̇, ψ, ψ̇].
    pub state: State,
}

/// Reads a truth log back.
pub fn read(path: &Path) -> Result<Vec<TruthRow>, CsvError> {
    let table = read_numeric(path)?;
    let (mono, t) = (table.column("mono_ns")?, table.column("t_s")?);
    table
        .rows
        .iter()
        .map(|(line, row)| {
            Ok(TruthRow {
                mono_ns: table.monotonic_ns(*line, row[mono])?,
                t_s: row[t],
                state: table.state(row)?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_read_back_and_a_stamp_that_is_no_time_is_named() {
        let dir = std::env::temp_dir().join(format!("truth-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("truth.csv");
        std::fs::write(
            &path,
            format!("{HEADER}\n10976294589599,NaN,0,0,0,0,0,0\n10976295589599,0,1,2,3,4,5,6\n"),
        )
        .unwrap();
        let rows = read(&path).unwrap();
        assert_eq!(rows.len(), 2);
        assert!(rows[0].t_s.is_nan());
        assert_eq!(rows[1].mono_ns, 10_976_295_589_599);
        assert_eq!(rows[1].state, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);

        std::fs::write(&path, format!("{HEADER}\n-1,0,1,2,3,4,5,6\n")).unwrap();
        let e = read(&path).unwrap_err();
        assert_eq!(e.line, Some(2), "{e}");
        assert!(e.message.contains("mono_ns = -1"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
