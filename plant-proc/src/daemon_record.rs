//! The daemon's record of every cycle (`balanced --record FILE.csv` or `FILE.mcap`).
//!
//! This crate must not depend on the daemon, so it reads only the columns it needs, by the
//! names of the daemon's documented header (`RECORD_HEADER` in daemon/src/stats/record.rs):
//! a column the daemon adds or moves changes nothing here, and a column it renames is an error
//! that names the column. The MCAP record is read through balance-foxglove, which owns its
//! topics. [`RecordRow`] is the one row type of a record, whatever file it came from:
//! [`read_record_csv`] and [`read_record_mcap`] return the same rows for the same cycles, so
//! that replay and the figures read both through one type ([`read_record`] picks by the
//! extension).

use std::fs::File;
use std::io::{BufRead, BufReader};
use std::path::Path;

use balance_client::{FaultCode, Mode};
use balance_control::model::State;
use balance_control::WheelCurrents;
use balance_foxglove::read_recording;

use crate::recording::is_mcap;
use crate::trajectory_csv::CsvError;

/// The daemon's cycle flags (the wire's: `CycleRecord::flags`). This crate reads
/// `REJECTED` (the sample was refused and answered with zero current) and `GAP` (a CSV gap
/// row: records the daemon's ring dropped, with no values).
pub use balance_client::messages::trace::flags;

/// The columns a record must have, by name, in no particular order.
pub const REQUIRED_COLUMNS: [&str; 18] = [
    "t_s",
    "seq",
    "session_id",
    "stamp_ns",
    "x",
    "x_dot",
    "theta",
    "theta_dot",
    "psi",
    "psi_dot",
    "x_d",
    "psi_d",
    "i_l",
    "i_r",
    "mode",
    "fault",
    "flags",
    "dropped",
];

/// The state columns, in [`State`] order.
const STATE_COLUMNS: [&str; 6] = ["x", "x_dot", "theta", "theta_dot", "psi", "psi_dot"];

/// Whether a CSV header is a daemon record's: it has every [`REQUIRED_COLUMNS`] column.
pub fn is_record_header(columns: &[String]) -> bool {
    REQUIRED_COLUMNS
        .iter()
        .all(|name| columns.iter().any(|c| c == name))
}

/// One cycle of the daemon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordedCycle {
    /// Where it is in its file, for messages: the 1-based line of a CSV. An MCAP record's
    /// rows are numbered as the daemon's CSV of the same cycles numbers its lines (the
    /// header is line 1, a gap row takes a line), so a message points at the same cycle in
    /// either file.
    pub line: usize,
    /// The record's time axis, s since its first row: the sample's stamp, or the daemon's
    /// wake-up for a sample on the simulated clock.
    pub t_s: f64,
    /// The sample's sequence number: one more for each sample its driver published.
    pub seq: u64,
    /// The driver session that sent it (a restarted driver is a new one).
    pub session_id: u64,
    /// The same instant in CLOCK_MONOTONIC ns of the daemon's host.
    pub stamp_ns: u64,
    /// The state the controller saw [x, ẋ, θ, θ̇, ψ, ψ̇] (the refused sample's on a rejected
    /// cycle).
    pub state: State,
    /// The reference x_d (m) and ψ_d (rad) the daemon's record holds for this cycle; `None`
    /// where it holds no finite one (balance-plant's and balance-sim's MCAP write none). The
    /// daemon writes zeros on a cycle whose controller did not run: see
    /// [`RecordedCycle::tracked_reference`].
    pub x_d: Option<f64>,
    pub psi_d: Option<f64>,
    /// The command the daemon published, A.
    pub currents: WheelCurrents,
    /// The daemon's mode after this cycle (balance-client's `Mode` code).
    pub mode: u32,
    /// Its fault code (balance-client's `FaultCode`; 0 = none).
    pub fault: u32,
    /// The daemon's cycle flags ([`flags`]).
    pub flags: u32,
}

impl RecordedCycle {
    /// Whether the sample was refused (the command was zero current).
    pub fn is_rejected(&self) -> bool {
        self.flags & flags::REJECTED != 0
    }

    /// The reference the controller tracked on this cycle, [x_d m, ψ_d rad]: only a cycle
    /// that ends in Balancing on an accepted sample ran the controller. On any other (armed
    /// and waiting, stopped, a refused sample) the daemon records the zeros of no reference,
    /// which are not a reference it tracked.
    pub fn tracked_reference(&self) -> Option<[f64; 2]> {
        let ran = self.mode == Mode::Balancing.code() && !self.is_rejected();
        Some([self.x_d?, self.psi_d?]).filter(|_| ran)
    }
}

/// Records the daemon's ring dropped between two cycles: their values are unknown.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordGap {
    /// Where it is in its file.
    pub line: usize,
    /// The record's time of the cycle after the gap, s.
    pub t_s: f64,
    /// How many cycles were lost.
    pub dropped: u64,
}

/// A row of a record: a cycle, or a gap standing for cycles that were not recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RecordRow {
    Cycle(RecordedCycle),
    Gap(RecordGap),
}

/// A daemon record, its rows in file order.
#[derive(Debug, Clone, PartialEq)]
pub struct Record {
    /// The file, for messages.
    pub file: String,
    pub rows: Vec<RecordRow>,
}

impl Record {
    /// The cycles, without the gaps.
    pub fn cycles(&self) -> impl Iterator<Item = &RecordedCycle> {
        self.rows.iter().filter_map(|row| match row {
            RecordRow::Cycle(cycle) => Some(cycle),
            RecordRow::Gap(_) => None,
        })
    }
}

/// The positions of the columns this reader uses.
struct Columns {
    count: usize,
    t_s: usize,
    seq: usize,
    session_id: usize,
    stamp_ns: usize,
    state: [usize; 6],
    x_d: usize,
    psi_d: usize,
    i_l: usize,
    i_r: usize,
    mode: usize,
    fault: usize,
    flags: usize,
    dropped: usize,
}

impl Columns {
    fn find(file: &str, header: &[String]) -> Result<Columns, CsvError> {
        let at = |name: &str| {
            header
                .iter()
                .position(|c| c == name)
                .ok_or_else(|| CsvError {
                    file: file.to_string(),
                    line: Some(1),
                    message: format!(
                        "no column `{name}`: not a daemon record (`balanced --record`), whose \
                     header has {}; the header here is {}",
                        REQUIRED_COLUMNS.join(","),
                        header.join(",")
                    ),
                })
        };
        // In the header's order, so that a file that is no record is told so by its first column.
        let (t_s, seq, session_id, stamp_ns) =
            (at("t_s")?, at("seq")?, at("session_id")?, at("stamp_ns")?);
        let mut state = [0; 6];
        for (index, name) in state.iter_mut().zip(STATE_COLUMNS) {
            *index = at(name)?;
        }
        Ok(Columns {
            count: header.len(),
            t_s,
            seq,
            session_id,
            stamp_ns,
            state,
            x_d: at("x_d")?,
            psi_d: at("psi_d")?,
            i_l: at("i_l")?,
            i_r: at("i_r")?,
            mode: at("mode")?,
            fault: at("fault")?,
            flags: at("flags")?,
            dropped: at("dropped")?,
        })
    }
}

/// One line's fields, with what is needed to name a bad one.
struct Fields<'a> {
    file: &'a str,
    line: usize,
    header: &'a [String],
    fields: Vec<&'a str>,
}

impl Fields<'_> {
    /// This line's row: a gap where its flags say so, else a cycle.
    fn row(&self, c: &Columns) -> Result<RecordRow, CsvError> {
        let line = self.line;
        let flag_bits = self.u32(c.flags)?;
        let t_s = self.f64(c.t_s)?;
        if flag_bits & flags::GAP != 0 {
            return Ok(RecordRow::Gap(RecordGap {
                line,
                t_s,
                dropped: self.u64(c.dropped)?,
            }));
        }
        let mut state = [0.0; 6];
        for (value, &index) in state.iter_mut().zip(&c.state) {
            *value = self.f64(index)?;
        }
        Ok(RecordRow::Cycle(RecordedCycle {
            line,
            t_s,
            seq: self.u64(c.seq)?,
            session_id: self.u64(c.session_id)?,
            stamp_ns: self.u64(c.stamp_ns)?,
            state,
            x_d: self.finite(c.x_d)?,
            psi_d: self.finite(c.psi_d)?,
            currents: WheelCurrents {
                left_a: self.f64(c.i_l)?,
                right_a: self.f64(c.i_r)?,
            },
            mode: self.u32(c.mode)?,
            fault: self.u32(c.fault)?,
            flags: flag_bits,
        }))
    }

    fn error(&self, index: usize, what: &str) -> CsvError {
        CsvError {
            file: self.file.to_string(),
            line: Some(self.line),
            message: format!(
                "column `{}` = {:?} {what}",
                self.header[index],
                self.fields[index].trim()
            ),
        }
    }

    fn parse<T: std::str::FromStr>(&self, index: usize, what: &str) -> Result<T, CsvError> {
        self.fields[index]
            .trim()
            .parse()
            .map_err(|_| self.error(index, what))
    }

    fn f64(&self, index: usize) -> Result<f64, CsvError> {
        self.parse(index, "is not a number")
    }

    /// A number that may be non-finite ("NaN", "inf": the daemon's CSV writes an f64 as it
    /// is): `None` unless finite, as the MCAP topics write `null`.
    fn finite(&self, index: usize) -> Result<Option<f64>, CsvError> {
        Ok(Some(self.f64(index)?).filter(|v| v.is_finite()))
    }

    fn u64(&self, index: usize) -> Result<u64, CsvError> {
        self.parse(index, "is not a whole number >= 0")
    }

    fn u32(&self, index: usize) -> Result<u32, CsvError> {
        self.parse(index, "is not a whole number in 0..=4294967295")
    }
}

/// Reads a daemon record CSV. Gap rows (flag bit 31) need only `t_s`, `flags` and `dropped`;
/// every other row needs every column of [`REQUIRED_COLUMNS`]. The file is read a line at a
/// time, so an hour's record (1.3 GB at 1 kHz) costs its rows (about 100 bytes a cycle), not
/// its text as well.
pub fn read_record_csv(path: &Path) -> Result<Record, CsvError> {
    let file = path.display().to_string();
    let io_error = |line: Option<usize>, err: std::io::Error| CsvError {
        file: file.clone(),
        line,
        message: format!("cannot read: {err}"),
    };
    let mut lines = BufReader::new(File::open(path).map_err(|e| io_error(None, e))?).lines();
    let header: Vec<String> = match lines.next() {
        Some(line) => line
            .map_err(|e| io_error(Some(1), e))?
            .split(',')
            .map(|c| c.trim().to_string())
            .collect(),
        None => {
            return Err(CsvError {
                file,
                line: None,
                message: "is empty; expected the daemon record's header line".to_string(),
            })
        }
    };
    let columns = Columns::find(&file, &header)?;
    let mut rows = Vec::new();
    for (index, text) in lines.enumerate() {
        let line = index + 2;
        let text = text.map_err(|e| io_error(Some(line), e))?;
        if text.trim().is_empty() {
            continue;
        }
        let fields = Fields {
            file: &file,
            line,
            header: &header,
            fields: text.split(',').collect(),
        };
        if fields.fields.len() != columns.count {
            return Err(CsvError {
                file: file.clone(),
                line: Some(line),
                message: format!(
                    "has {} fields; the header has {}",
                    fields.fields.len(),
                    columns.count
                ),
            });
        }
        rows.push(fields.row(&columns)?);
    }
    Ok(Record { file, rows })
}

/// Reads a daemon record: MCAP when the file's extension is `.mcap` (any case), the CSV
/// otherwise.
pub fn read_record(path: &Path) -> Result<Record, CsvError> {
    if is_mcap(path) {
        read_record_mcap(path)
    } else {
        read_record_csv(path)
    }
}

/// The code of a mode or fault name as balance-foxglove's topics write it (the variant's
/// `Debug` name, or `unknown(N)` for a code the writer did not know).
fn code_of<T: Copy + std::fmt::Debug>(
    name: &str,
    all: &[T],
    code: impl Fn(T) -> u32,
) -> Option<u32> {
    if let Some(&v) = all.iter().find(|v| format!("{v:?}") == name) {
        return Some(code(v));
    }
    name.strip_prefix("unknown(")?
        .strip_suffix(')')?
        .parse()
        .ok()
}

fn names<T: std::fmt::Debug>(all: &[T]) -> String {
    all.iter()
        .map(|v| format!("{v:?}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Reads an MCAP record (`balanced --record FILE.mcap`, or the `--record` of balance-sim or
/// balance-plant, which write the same topics): one row per `/state` message with the
/// `/command` that answered it, preceded by a gap row when the daemon's ring dropped cycles
/// before it. A file cut short by a SIGKILL is read up to its last complete chunk. The time
/// axis counts from the first cycle's log time, which is its stamp (or wake-up) on the
/// writer's clock, as the CSV's `t_s` does. The flags are those the topics carry (rejected,
/// saturated, slew-limited); x_d and ψ_d are `/reference`'s.
pub fn read_record_mcap(path: &Path) -> Result<Record, CsvError> {
    let file = path.display().to_string();
    let recording = read_recording(path).map_err(|e| CsvError {
        file: file.clone(),
        line: None,
        message: e.detail,
    })?;
    let origin_ns = recording.cycles.first().map_or(0, |c| c.log_time_ns);
    let mut rows = Vec::with_capacity(recording.cycles.len());
    for cycle in &recording.cycles {
        let (state, command) = (&cycle.state, &cycle.command);
        let bad_name = |what: &str, value: &str, allowed: String| CsvError {
            file: file.clone(),
            line: None,
            message: format!(
                "/command of seq {}: {what} {value:?} is not one of {allowed} (or unknown(N))",
                command.seq
            ),
        };
        let mode = code_of(&command.mode, Mode::ALL, Mode::code)
            .ok_or_else(|| bad_name("mode", &command.mode, names(Mode::ALL)))?;
        let fault = code_of(&command.fault, FaultCode::ALL, FaultCode::code)
            .ok_or_else(|| bad_name("fault", &command.fault, names(FaultCode::ALL)))?;
        let t_s = cycle.log_time_ns.saturating_sub(origin_ns) as f64 / 1e9;
        if state.dropped_before > 0 {
            rows.push(RecordRow::Gap(RecordGap {
                line: rows.len() + 2,
                t_s,
                dropped: state.dropped_before,
            }));
        }
        let mut cycle_flags = 0;
        for (set, bit) in [
            (state.rejected, flags::REJECTED),
            (command.saturated, flags::SATURATED),
            (command.slew_limited, flags::SLEW_LIMITED),
        ] {
            if set {
                cycle_flags |= bit;
            }
        }
        rows.push(RecordRow::Cycle(RecordedCycle {
            line: rows.len() + 2,
            t_s,
            seq: state.seq,
            session_id: state.session_id,
            stamp_ns: state.stamp_ns,
            state: state.state_array(),
            x_d: cycle.reference.x_m,
            psi_d: cycle.reference.yaw_rad,
            currents: WheelCurrents {
                left_a: command.i_left_a,
                right_a: command.i_right_a,
            },
            mode,
            fault,
            flags: cycle_flags,
        }));
    }
    Ok(Record { file, rows })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The daemon's header as it writes it today, with columns this reader ignores.
    const HEADER: &str = "t_s,seq,session_id,stamp_ns,x,x_dot,theta,theta_dot,psi,psi_dot,\
x_d,x_d_dot,x_d_ddot,theta_d,theta_d_dot,theta_d_ddot,psi_d,psi_d_dot,psi_d_ddot,i_l,i_r,mode,\
fault,flags,reject_reason,S,s3,wake_ns,compute_ns,publish_ns,end_to_end_ns,dropped";

    fn write(name: &str, text: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("daemon-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn cycles_and_gaps_are_read_by_column_name() {
        let text = format!(
            "{HEADER}\n\
             0.0,1,7,5000000000,0.1,0.2,0.3,0.4,0.5,0.6,1,0,0,0,0,0,0.05,0,0,-1.5,2.5,1,0,0,0,0.1,0.2,1,2,3,4,0\n\
             0.002,,7,,,,,,,,,,,,,,,,,,,,,2147483648,,,,,,,,3\n\
             0.003,5,7,5003000000,0,0,0,0,0,0,NaN,0,0,0,0,0,inf,0,0,0,0,2,1,1,4,0,0,1,2,3,4,0\n"
        );
        let record = read_record_csv(&write("ok.csv", &text)).unwrap();
        assert_eq!(record.rows.len(), 3);
        let RecordRow::Cycle(first) = record.rows[0] else {
            panic!("{:?}", record.rows[0])
        };
        assert_eq!(
            (first.seq, first.session_id, first.stamp_ns),
            (1, 7, 5_000_000_000)
        );
        assert_eq!(first.state, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]);
        assert_eq!((first.currents.left_a, first.currents.right_a), (-1.5, 2.5));
        assert_eq!((first.x_d, first.psi_d), (Some(1.0), Some(0.05)));
        assert_eq!(first.tracked_reference(), Some([1.0, 0.05]));
        assert_eq!(
            record.rows[1],
            RecordRow::Gap(RecordGap {
                line: 3,
                t_s: 0.002,
                dropped: 3
            })
        );
        let last: Vec<_> = record.cycles().collect();
        assert_eq!(last.len(), 2);
        assert!(last[1].is_rejected());
        assert_eq!((last[1].mode, last[1].fault), (2, 1));
        // A non-finite reference is none, as the MCAP's `null` is.
        assert_eq!((last[1].x_d, last[1].psi_d), (None, None));
    }

    #[test]
    fn only_a_cycle_that_ran_the_controller_has_a_tracked_reference() {
        let balancing = RecordedCycle {
            line: 2,
            t_s: 0.0,
            seq: 1,
            session_id: 7,
            stamp_ns: 0,
            state: [0.0; 6],
            x_d: Some(0.5),
            psi_d: Some(-0.1),
            currents: WheelCurrents::ZERO,
            mode: Mode::Balancing.code(),
            fault: 0,
            flags: flags::SATURATED,
        };
        assert_eq!(balancing.tracked_reference(), Some([0.5, -0.1]));
        // The daemon's zeros where its controller did not run: waiting, stopped, refused.
        let zeros = RecordedCycle {
            x_d: Some(0.0),
            psi_d: Some(0.0),
            ..balancing
        };
        for (mode, cycle_flags) in [
            (Mode::Armed, 0),
            (Mode::SafeStop, 0),
            (Mode::Fault, 0),
            (Mode::Balancing, flags::REJECTED),
        ] {
            let cycle = RecordedCycle {
                mode: mode.code(),
                flags: cycle_flags,
                ..zeros
            };
            assert_eq!(cycle.tracked_reference(), None, "{mode:?} {cycle_flags:#x}");
        }
        // balance-plant's own record has none.
        let plant = RecordedCycle {
            x_d: None,
            ..balancing
        };
        assert_eq!(plant.tracked_reference(), None);
    }

    #[test]
    fn a_file_that_is_no_record_names_the_missing_column_and_a_bad_value_its_line() {
        let err = read_record_csv(&write("plain.csv", "t,i_l,i_r\n0,0,0\n")).unwrap_err();
        assert!(
            err.to_string().contains("plain.csv:1: no column `t_s`"),
            "{err}"
        );
        let text = format!(
            "{HEADER}\n0.0,1,7,later,0,0,0,0,0,0,1,0,0,0,0,0,0,0,0,0,0,1,0,0,0,0,0,1,2,3,4,0\n"
        );
        let err = read_record_csv(&write("bad.csv", &text)).unwrap_err();
        assert!(
            err.to_string()
                .contains("bad.csv:2: column `stamp_ns` = \"later\" is not a whole number"),
            "{err}"
        );
    }

    /// Records, as the daemon does, cycles 1 and 5 (after 3 dropped), a rejected cycle 6 and
    /// a cycle 7 with a mode and fault no version knows, their stamps from `base` ns.
    fn write_daemon_mcap(path: &Path, base: u64) {
        use balance_client::messages::trace::{flags as wire, CycleRecord};
        use balance_foxglove::{McapRecorder, WallClock};

        let clock = WallClock::starting_at(0, 1_700_000_000_000_000_000);
        let cycle = |seq: u64| CycleRecord {
            seq,
            session_id: 7,
            stamp_ns: base + seq * 1_000_000,
            state: [0.1, 0.2, 0.3, 0.4, 0.5, seq as f64 / 3.0],
            reference: [seq as f64 / 7.0, 0.0, 0.0, 0.0, 0.0, 0.0, -0.25, 0.0, 0.0],
            i_l_a: -1.5,
            i_r_a: 1.0 / 3.0,
            mode: Mode::Balancing.code(),
            flags: wire::SATURATED | wire::DEADLINE_MISS,
            ..CycleRecord::default()
        };
        let mut after_gap = cycle(5);
        after_gap.ring_dropped_before = 3;
        let rejected = CycleRecord {
            state: [f64::NAN; 6],
            reference: [f64::NAN; 9],
            i_l_a: 0.0,
            i_r_a: 0.0,
            mode: Mode::SafeStop.code(),
            fault: FaultCode::StaleSamples.code(),
            flags: wire::REJECTED,
            ..cycle(6)
        };
        let unknown = CycleRecord {
            mode: 99,
            fault: 42,
            ..cycle(7)
        };
        let mut recorder = McapRecorder::create(path, None, "test").unwrap();
        for r in [cycle(1), after_gap, rejected, unknown] {
            recorder
                .write_cycle(&r, clock.unix_ns(r.time_ns()))
                .unwrap();
        }
        recorder.finish().unwrap();
    }

    #[test]
    fn an_mcap_record_gives_the_rows_its_csv_would() {
        let dir = std::env::temp_dir().join(format!("daemon-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("record.MCAP");
        let base = 5_000_000_000;
        write_daemon_mcap(&path, base);

        let record = read_record(&path).unwrap();
        assert_eq!(record.rows.len(), 5);
        let RecordRow::Cycle(first) = record.rows[0] else {
            panic!("{:?}", record.rows[0])
        };
        assert_eq!(
            first,
            RecordedCycle {
                line: 2,
                t_s: 0.0,
                seq: 1,
                session_id: 7,
                stamp_ns: base + 1_000_000,
                state: [0.1, 0.2, 0.3, 0.4, 0.5, 1.0 / 3.0],
                x_d: Some(1.0 / 7.0),
                psi_d: Some(-0.25),
                currents: WheelCurrents {
                    left_a: -1.5,
                    right_a: 1.0 / 3.0
                },
                mode: Mode::Balancing.code(),
                fault: 0,
                // What the topics carry of the flags: not the deadline miss (that is /timing's).
                flags: flags::SATURATED,
            }
        );
        assert_eq!(
            record.rows[1],
            RecordRow::Gap(RecordGap {
                line: 3,
                t_s: 0.004,
                dropped: 3
            })
        );
        let cycles: Vec<_> = record.cycles().collect();
        assert_eq!(
            (cycles[1].line, cycles[1].seq, cycles[1].t_s),
            (4, 5, 0.004)
        );
        assert!(cycles[2].is_rejected() && cycles[2].state.iter().all(|v| v.is_nan()));
        // A non-finite reference is written `null` and read as none, as the CSV's NaN is.
        assert_eq!((cycles[2].x_d, cycles[2].psi_d), (None, None));
        assert_eq!((cycles[2].mode, cycles[2].fault), (2, 1));
        assert_eq!(
            (cycles[3].mode, cycles[3].fault),
            (99, 42),
            "unknown(N) keeps N"
        );
    }

    #[test]
    fn a_name_the_topics_never_write_is_no_code() {
        assert_eq!(code_of("SafeStop", Mode::ALL, Mode::code), Some(2));
        assert_eq!(code_of("unknown(12)", Mode::ALL, Mode::code), Some(12));
        for bad in ["safestop", "unknown(x)", "unknown(12", ""] {
            assert_eq!(code_of(bad, Mode::ALL, Mode::code), None, "{bad:?}");
        }
        assert!(names(FaultCode::ALL).starts_with("None, StaleSamples, "));
    }

    #[test]
    fn a_file_that_is_no_mcap_is_refused_naming_it() {
        for (name, text) in [("not.mcap", "t_s,seq\n"), ("empty.mcap", "")] {
            let path = write(name, text);
            let err = read_record(&path).unwrap_err();
            assert_eq!(
                err.to_string(),
                format!(
                    "{}: is not an MCAP file (it does not start with the MCAP magic); \
                     `balanced --record FILE.mcap` writes one",
                    path.display()
                )
            );
        }
    }
}
