//! Reading an IMU through Linux IIO, the kernel's interface for the BMI160, MPU-6050, ADIS16xxx
//! and the other IMUs whose driver exposes accelerometer and gyroscope in one device.
//!
//! Setup ([`IioReader::open`]) reads `scan_elements/` and the scale files of the sysfs device
//! directory, optionally enables the channels and the buffer, and works out the record layout
//! exactly as `Documentation/ABI/testing/sysfs-bus-iio` and the kernel's
//! `iio_compute_scan_bytes` define it: enabled channels in `_index` order, each element aligned
//! to its own size (`storagebits / 8 · repeat`), the record padded to the largest element.
//! Setup allocates and may fail with an [`IioOpenError`] that names the file, what it held and
//! what was expected.
//!
//! The loop ([`IioReader::read_available`]) drains the character device without blocking and
//! without allocating: one buffer is allocated in `open`, a record split across two reads (a
//! FIFO may split anywhere, the kernel does not) is kept for the next call, and a failed read is
//! a `Copy` value carrying the errno.
//!
//! Drivers that split one chip into an accelerometer device and a gyroscope device (the kernel's
//! `inv_icm42600` for the ICM-42688, `bmi088-accel` with `bmg160` for the BMI088) need two
//! readers and a merge by timestamp, which this module does not do; for those chips the record
//! here is what a userspace bridge writing one FIFO would produce.

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// Where the IMU is and whether to set it up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IioConfig {
    /// The sysfs directory of the device, e.g. `/sys/bus/iio/devices/iio:device0`.
    pub device_dir: PathBuf,
    /// Its character device, e.g. `/dev/iio:device0` (a FIFO in tests).
    pub buffer_path: PathBuf,
    /// Enable the seven channels, select `CLOCK_MONOTONIC` stamps, set the buffer length and
    /// enable the buffer. Without it the device must already be set up (by udev or a script),
    /// and `open` only reads.
    pub configure: bool,
    /// Records the kernel buffer holds (`buffer/length`), written only with `configure` and
    /// only where the file exists. 0.1 s at 1 kHz rides out a late loop without growing latency
    /// past what the driver's staleness limit would anyway refuse.
    pub buffer_length: u32,
}

impl IioConfig {
    /// The usual paths of `iio:device<n>`, configuring it, with a 100-record buffer.
    pub fn device(n: u32) -> Self {
        Self {
            device_dir: PathBuf::from(format!("/sys/bus/iio/devices/iio:device{n}")),
            buffer_path: PathBuf::from(format!("/dev/iio:device{n}")),
            configure: true,
            buffer_length: 100,
        }
    }
}

/// One IMU reading in the sensor's own axes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ImuSample {
    /// The hardware timestamp channel, ns; `CLOCK_MONOTONIC` once `current_timestamp_clock`
    /// says `monotonic` (see [`IioReader::stamps_monotonic`]).
    pub stamp_ns: i64,
    /// Angular velocity, rad/s (the ABI's unit of `in_anglvel` after scaling).
    pub gyro_rad_s: [f64; 3],
    /// Specific force (acceleration minus gravity), m/s² (the ABI's unit of `in_accel`).
    pub accel_m_s2: [f64; 3],
}

/// A channel's `_type`: `[be|le]:[s|u]bits/storagebits[Xrepeat]>>shift`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScanType {
    pub big_endian: bool,
    pub signed: bool,
    /// Bits that carry the value.
    pub real_bits: u8,
    /// Bits the element occupies in the record: 8, 16, 32 or 64.
    pub storage_bits: u8,
    /// Values the element holds (1 unless the type says `X<repeat>`).
    pub repeat: u8,
    /// Right shift that brings the value to bit 0.
    pub shift: u8,
}

/// What a `_type` file must hold, for error messages.
const TYPE_EXPECTED: &str = "[be|le]:[s|u]<bits>/<storagebits>[X<repeat>]>><shift> with \
     storagebits 8, 16, 32 or 64 and bits + shift <= storagebits";

impl ScanType {
    /// Parses the kernel's type string (a trailing newline allowed); `None` when it is not one.
    pub fn parse(text: &str) -> Option<Self> {
        let s = text.trim_end();
        let (endian, rest) = s.split_once(':')?;
        let big_endian = match endian {
            "be" => true,
            "le" => false,
            _ => return None,
        };
        let mut chars = rest.chars();
        let signed = match chars.next()? {
            's' => true,
            'u' => false,
            _ => return None,
        };
        let rest = chars.as_str();
        let (bits, rest) = rest.split_once('/')?;
        let (storage_repeat, shift) = rest.split_once(">>")?;
        let (storage, repeat) = match storage_repeat.split_once('X') {
            Some((st, rep)) => (st, number(rep)?),
            None => (storage_repeat, 1),
        };
        let t = Self {
            big_endian,
            signed,
            real_bits: number(bits)?,
            storage_bits: number(storage)?,
            repeat,
            shift: number(shift)?,
        };
        let valid = matches!(t.storage_bits, 8 | 16 | 32 | 64)
            && t.real_bits >= 1
            && u16::from(t.real_bits) + u16::from(t.shift) <= u16::from(t.storage_bits)
            && t.repeat >= 1;
        valid.then_some(t)
    }

    /// Bytes of one value.
    pub fn storage_bytes(&self) -> usize {
        usize::from(self.storage_bits / 8)
    }

    /// Bytes the element takes in the record, which is also its alignment.
    pub fn element_bytes(&self) -> usize {
        self.storage_bytes() * usize::from(self.repeat)
    }

    /// The first value of an element starting at `bytes[0]`: assembled in the type's byte
    /// order, shifted, masked to `real_bits` and sign-extended.
    pub fn decode(&self, bytes: &[u8]) -> i64 {
        let n = self.storage_bytes();
        let mut raw: u64 = 0;
        for i in 0..n {
            let b = if self.big_endian {
                bytes[i]
            } else {
                bytes[n - 1 - i]
            };
            raw = (raw << 8) | u64::from(b);
        }
        raw >>= self.shift;
        let bits = u32::from(self.real_bits);
        if bits < 64 {
            raw &= (1u64 << bits) - 1;
            if self.signed {
                let unused = 64 - bits;
                return ((raw << unused) as i64) >> unused;
            }
        }
        raw as i64
    }
}

fn number(s: &str) -> Option<u8> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    s.parse().ok()
}

/// The byte offset of each element, in the order given (already sorted by index), and the
/// record's size, by the kernel's rule: align each element to its size, pad the record to the
/// largest. `None` if an element size is not a power of two (the kernel's `ALIGN` assumes one).
pub fn record_layout(types: &[ScanType], offsets: &mut [usize]) -> Option<usize> {
    let mut bytes = 0usize;
    let mut largest = 1usize;
    for (t, off) in types.iter().zip(offsets.iter_mut()) {
        let len = t.element_bytes();
        if !len.is_power_of_two() {
            return None;
        }
        bytes = bytes.next_multiple_of(len);
        *off = bytes;
        bytes += len;
        largest = largest.max(len);
    }
    Some(bytes.next_multiple_of(largest))
}

/// Why the IMU could not be set up. Every variant names the file.
#[derive(Debug)]
pub enum IioOpenError {
    /// A file the device must have is not there.
    Missing {
        path: PathBuf,
        expected: &'static str,
    },
    /// A file holds something the ABI does not allow there.
    Unparsable {
        path: PathBuf,
        content: String,
        expected: &'static str,
    },
    /// A channel this reader needs is disabled and `configure` is off.
    NotEnabled { path: PathBuf, content: String },
    /// Neither the per-channel nor the shared scale file exists.
    MissingScale { channel: PathBuf, shared: PathBuf },
    /// Two enabled channels claim the same `_index`.
    DuplicateIndex {
        path: PathBuf,
        other: PathBuf,
        index: u32,
    },
    /// The record layout cannot be computed (an element size that is not a power of two).
    Layout { path: PathBuf, content: String },
    /// Reading, writing or opening failed for a reason other than absence (permissions, a
    /// device that went away, `EBUSY` from a buffer in use).
    Io {
        path: PathBuf,
        action: &'static str,
        error: io::Error,
    },
}

impl fmt::Display for IioOpenError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Missing { path, expected } => {
                write!(f, "{}: missing; expected {expected}", path.display())
            }
            Self::Unparsable {
                path,
                content,
                expected,
            } => write!(
                f,
                "{}: holds {:?}; expected {expected}",
                path.display(),
                content.trim_end()
            ),
            Self::NotEnabled { path, content } => write!(
                f,
                "{}: holds {:?}; expected \"1\" (enable the channel, or set configure)",
                path.display(),
                content.trim_end()
            ),
            Self::MissingScale { channel, shared } => write!(
                f,
                "{}: missing, and so is {}; expected one of them to hold the scale",
                channel.display(),
                shared.display()
            ),
            Self::DuplicateIndex { path, other, index } => write!(
                f,
                "{}: index {index} is also the index of {}; expected distinct indices",
                path.display(),
                other.display()
            ),
            Self::Layout { path, content } => write!(
                f,
                "{}: holds {:?}; expected an element size (storagebits / 8 * repeat) that is a \
                 power of two",
                path.display(),
                content.trim_end()
            ),
            Self::Io {
                path,
                action,
                error,
            } => write!(f, "{}: could not {action}: {error}", path.display()),
        }
    }
}

impl std::error::Error for IioOpenError {}

/// A failed read of the character device, as a value: the OS error number (`EIO`, `ENODEV`
/// when the device went away, ...). `EAGAIN` and `EINTR` are not faults.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IioReadFault {
    pub errno: i32,
}

/// What the reader has seen, for health checks and telemetry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct IioStatus {
    /// The last read found data or an empty buffer with a writer behind it. A FIFO whose
    /// writer closed reads end-of-file and clears this; a kernel device never does.
    pub writer_present: bool,
    /// The newest record's timestamp, ns. Compare it with `CLOCK_MONOTONIC` to tell a dead
    /// IMU (no new sample for some ms) from a live one.
    pub last_stamp_ns: Option<i64>,
    /// Whole records decoded.
    pub records: u64,
    /// Ends of file seen (writer gone).
    pub eofs: u64,
    /// Partial records thrown away because the writer left in the middle of one.
    pub partial_records_dropped: u64,
    /// Records whose timestamp was not after the previous one (they are still delivered; the
    /// estimator skips what it cannot integrate).
    pub stamp_regressions: u64,
    /// Reads that failed with another error.
    pub read_faults: u64,
}

/// One scaled field of the record.
#[derive(Debug, Clone, Copy)]
struct Field {
    byte_offset: usize,
    ty: ScanType,
    offset: f64,
    scale: f64,
}

impl Field {
    fn raw(&self, record: &[u8]) -> i64 {
        self.ty.decode(&record[self.byte_offset..])
    }
    /// The ABI's `value = (raw + offset) * scale`.
    fn value(&self, record: &[u8]) -> f64 {
        (self.raw(record) as f64 + self.offset) * self.scale
    }
}

/// The seven channels this reader needs, in the order `ImuSample` stores them.
const ACCEL: [&str; 3] = ["in_accel_x", "in_accel_y", "in_accel_z"];
const GYRO: [&str; 3] = ["in_anglvel_x", "in_anglvel_y", "in_anglvel_z"];
const STAMP: &str = "in_timestamp";

/// Reads are capped per call so that a writer faster than the loop cannot keep it here.
const MAX_READS_PER_CALL: usize = 16;

/// An open IIO IMU.
#[derive(Debug)]
pub struct IioReader {
    file: File,
    accel: [Field; 3],
    gyro: [Field; 3],
    stamp: Field,
    record_bytes: usize,
    buf: Box<[u8]>,
    filled: usize,
    stamps_monotonic: bool,
    status: IioStatus,
}

/// What failing to `action` the file at `path` means: a file that is not there should have
/// been `expected`; any other error is the operating system's.
fn io_error(
    path: &Path,
    action: &'static str,
    expected: &'static str,
    error: io::Error,
) -> IioOpenError {
    if error.kind() == io::ErrorKind::NotFound {
        IioOpenError::Missing {
            path: path.to_owned(),
            expected,
        }
    } else {
        IioOpenError::Io {
            path: path.to_owned(),
            action,
            error,
        }
    }
}

fn read_text(path: &Path, expected: &'static str) -> Result<String, IioOpenError> {
    std::fs::read_to_string(path).map_err(|error| io_error(path, "read it", expected, error))
}

fn write_text(path: &Path, value: &str, action: &'static str) -> Result<(), IioOpenError> {
    std::fs::write(path, value)
        .map_err(|error| io_error(path, action, "a writable IIO attribute", error))
}

fn parse_f64(path: &Path, content: &str, expected: &'static str) -> Result<f64, IioOpenError> {
    match content.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(IioOpenError::Unparsable {
            path: path.to_owned(),
            content: content.to_owned(),
            expected,
        }),
    }
}

/// A channel in `scan_elements/`.
struct ScanChannel {
    prefix: String,
    index: u32,
    ty: ScanType,
    type_path: PathBuf,
}

fn scan_channel(scan: &Path, prefix: &str) -> Result<ScanChannel, IioOpenError> {
    let index_path = scan.join(format!("{prefix}_index"));
    let text = read_text(&index_path, "the channel's scan index")?;
    let index = text
        .trim()
        .parse::<u32>()
        .map_err(|_| IioOpenError::Unparsable {
            path: index_path.clone(),
            content: text.clone(),
            expected: "a non-negative integer",
        })?;
    let type_path = scan.join(format!("{prefix}_type"));
    let text = read_text(&type_path, TYPE_EXPECTED)?;
    let ty = ScanType::parse(&text).ok_or_else(|| IioOpenError::Unparsable {
        path: type_path.clone(),
        content: text.clone(),
        expected: TYPE_EXPECTED,
    })?;
    Ok(ScanChannel {
        prefix: prefix.to_owned(),
        index,
        ty,
        type_path,
    })
}

/// `<dir>/<channel>_<attr>`, else the shared `<dir>/<in_type>_<attr>`.
fn channel_attr(
    dir: &Path,
    channel: &str,
    attr: &str,
) -> Result<(PathBuf, Option<String>), IioOpenError> {
    let own = dir.join(format!("{channel}_{attr}"));
    let shared_name = channel.rsplit_once('_').map_or(channel, |(t, _)| t);
    let shared = dir.join(format!("{shared_name}_{attr}"));
    for path in [&own, &shared] {
        match std::fs::read_to_string(path) {
            Ok(text) => return Ok((path.clone(), Some(text))),
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(error) => {
                return Err(IioOpenError::Io {
                    path: path.clone(),
                    action: "read it",
                    error,
                })
            }
        }
    }
    Ok((own, None))
}

fn scaled_field(
    dir: &Path,
    channel: &str,
    ch: &ScanChannel,
    byte_offset: usize,
) -> Result<Field, IioOpenError> {
    let (path, text) = channel_attr(dir, channel, "scale")?;
    let Some(text) = text else {
        let shared_name = channel.rsplit_once('_').map_or(channel, |(t, _)| t);
        return Err(IioOpenError::MissingScale {
            channel: path,
            shared: dir.join(format!("{shared_name}_scale")),
        });
    };
    let scale = parse_f64(&path, &text, "a finite, non-zero number (SI units per LSB)")?;
    if scale == 0.0 {
        return Err(IioOpenError::Unparsable {
            path,
            content: text,
            expected: "a finite, non-zero number (SI units per LSB)",
        });
    }
    let offset = match channel_attr(dir, channel, "offset")? {
        (path, Some(text)) => {
            parse_f64(&path, &text, "a finite number (LSB added before scaling)")?
        }
        (_, None) => 0.0,
    };
    Ok(Field {
        byte_offset,
        ty: ch.ty,
        offset,
        scale,
    })
}

/// Every channel this reader decodes; another enabled channel only takes room in the record.
const WANTED: [&str; 7] = [
    ACCEL[0], ACCEL[1], ACCEL[2], GYRO[0], GYRO[1], GYRO[2], STAMP,
];

fn buffer_enable_path(dir: &Path) -> PathBuf {
    dir.join("buffer").join("enable")
}

fn timestamp_clock_path(dir: &Path) -> PathBuf {
    dir.join("current_timestamp_clock")
}

/// The device's `scan_elements` directory, which only a device with a buffer has.
fn scan_elements(dir: &Path) -> Result<PathBuf, IioOpenError> {
    let scan = dir.join("scan_elements");
    if !scan.is_dir() {
        return Err(IioOpenError::Missing {
            path: scan,
            expected: "the scan_elements directory of a device with a buffer",
        });
    }
    Ok(scan)
}

/// Stops the buffer and enables exactly the channels this reader needs, with monotonic
/// stamps and the configured buffer length. The buffer stays stopped: `open` starts it once
/// it has read the layout.
fn configure_device(config: &IioConfig, scan: &Path) -> Result<(), IioOpenError> {
    let dir = &config.device_dir;
    // The kernel refuses scan-element changes while the buffer runs (EBUSY).
    write_text(
        &buffer_enable_path(dir),
        "0",
        "write \"0\" to it (stop the buffer)",
    )?;
    for name in &WANTED {
        let en = scan.join(format!("{name}_en"));
        if !en.exists() {
            return Err(IioOpenError::Missing {
                path: en,
                expected: "a channel this IMU reader needs",
            });
        }
        write_text(&en, "1", "write \"1\" to it (enable the channel)")?;
    }
    // Other channels (temperature, say) would only lengthen the record.
    for prefix in enable_files(scan)? {
        if !WANTED.contains(&prefix.as_str()) {
            let en = scan.join(format!("{prefix}_en"));
            write_text(&en, "0", "write \"0\" to it (disable an unused channel)")?;
        }
    }
    let clock_path = timestamp_clock_path(dir);
    if clock_path.exists() {
        write_text(&clock_path, "monotonic", "write \"monotonic\" to it")?;
    }
    let length = dir.join("buffer").join("length");
    if length.exists() {
        write_text(
            &length,
            &config.buffer_length.to_string(),
            "write the buffer length to it",
        )?;
    }
    Ok(())
}

/// Every enabled channel, ours or not (each takes room in the record), in scan-index order,
/// once every channel this reader needs is known to be among them.
fn enabled_channels(scan: &Path) -> Result<Vec<ScanChannel>, IioOpenError> {
    let mut enabled = Vec::new();
    for prefix in enable_files(scan)? {
        let en = scan.join(format!("{prefix}_en"));
        let text = read_text(&en, "0 or 1")?;
        let on = match text.trim() {
            "1" => true,
            "0" => false,
            _ => {
                return Err(IioOpenError::Unparsable {
                    path: en,
                    content: text,
                    expected: "0 or 1",
                })
            }
        };
        if on {
            enabled.push(scan_channel(scan, &prefix)?);
        } else if WANTED.contains(&prefix.as_str()) {
            return Err(IioOpenError::NotEnabled {
                path: en,
                content: text,
            });
        }
    }
    for name in &WANTED {
        if !enabled.iter().any(|c| c.prefix == *name) {
            return Err(IioOpenError::Missing {
                path: scan.join(format!("{name}_en")),
                expected: "a channel this IMU reader needs",
            });
        }
    }
    enabled.sort_by_key(|c| c.index);
    refuse_duplicate_indices(&enabled)?;
    Ok(enabled)
}

/// Two channels at one scan index would leave the record's layout undefined.
fn refuse_duplicate_indices(sorted: &[ScanChannel]) -> Result<(), IioOpenError> {
    let index_path = |c: &ScanChannel| c.type_path.with_file_name(format!("{}_index", c.prefix));
    for pair in sorted.windows(2) {
        if pair[0].index == pair[1].index {
            return Err(IioOpenError::DuplicateIndex {
                path: index_path(&pair[1]),
                other: index_path(&pair[0]),
                index: pair[0].index,
            });
        }
    }
    Ok(())
}

/// Where this reader's fields sit in a record, and how long a record is.
struct RecordFields {
    accel: [Field; 3],
    gyro: [Field; 3],
    stamp: Field,
    record_bytes: usize,
}

/// Lays out the record of the `enabled` channels (in scan-index order) and reads the scale
/// and offset of each channel this reader decodes.
fn record_fields(dir: &Path, enabled: &[ScanChannel]) -> Result<RecordFields, IioOpenError> {
    let types: Vec<ScanType> = enabled.iter().map(|c| c.ty).collect();
    let mut offsets = vec![0usize; types.len()];
    let Some(record_bytes) = record_layout(&types, &mut offsets) else {
        let bad = enabled
            .iter()
            .find(|c| !c.ty.element_bytes().is_power_of_two())
            .expect("record_layout fails only on such an element");
        return Err(IioOpenError::Layout {
            path: bad.type_path.clone(),
            content: std::fs::read_to_string(&bad.type_path).unwrap_or_default(),
        });
    };
    let find = |name: &str| {
        let i = enabled
            .iter()
            .position(|c| c.prefix == name)
            .expect("enabled_channels checked that every wanted channel is enabled");
        (&enabled[i], offsets[i])
    };
    let field = |name: &str| {
        let (ch, off) = find(name);
        scaled_field(dir, name, ch, off)
    };
    let accel = [field(ACCEL[0])?, field(ACCEL[1])?, field(ACCEL[2])?];
    let gyro = [field(GYRO[0])?, field(GYRO[1])?, field(GYRO[2])?];
    let (ts, ts_off) = find(STAMP);
    let stamp = Field {
        byte_offset: ts_off,
        ty: ts.ty,
        offset: 0.0,
        scale: 1.0,
    };
    Ok(RecordFields {
        accel,
        gyro,
        stamp,
        record_bytes,
    })
}

/// Opens the character device `O_RDONLY | O_NONBLOCK` (which, for a FIFO, succeeds without
/// a writer).
fn open_buffer(path: &Path) -> Result<File, IioOpenError> {
    OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|error| {
            io_error(
                path,
                "open it for reading",
                "the device's character device (or a FIFO)",
                error,
            )
        })
}

impl IioReader {
    /// Discovers the channels, configures the device if asked, computes the layout and opens
    /// the character device `O_RDONLY | O_NONBLOCK` (which, for a FIFO, succeeds without a
    /// writer).
    pub fn open(config: &IioConfig) -> Result<Self, IioOpenError> {
        let dir = &config.device_dir;
        let scan = scan_elements(dir)?;
        if config.configure {
            configure_device(config, &scan)?;
        }
        let enabled = enabled_channels(&scan)?;
        let fields = record_fields(dir, &enabled)?;
        let stamps_monotonic = match std::fs::read_to_string(timestamp_clock_path(dir)) {
            Ok(text) => text.trim() == "monotonic",
            Err(_) => false,
        };
        if config.configure {
            write_text(
                &buffer_enable_path(dir),
                "1",
                "write \"1\" to it (start the buffer)",
            )?;
        }
        let file = open_buffer(&config.buffer_path)?;

        // Room for many records per read (one syscall drains a backlog) and never less than
        // two, so a partial record and a whole one always fit.
        let buf_len = (fields.record_bytes * 64).max(4096);
        Ok(Self {
            file,
            accel: fields.accel,
            gyro: fields.gyro,
            stamp: fields.stamp,
            record_bytes: fields.record_bytes,
            buf: vec![0u8; buf_len].into_boxed_slice(),
            filled: 0,
            stamps_monotonic,
            status: IioStatus::default(),
        })
    }

    /// Bytes of one record (scan element layout, padding included).
    pub fn record_bytes(&self) -> usize {
        self.record_bytes
    }

    /// Whether `current_timestamp_clock` read `monotonic` at open, so `stamp_ns` can be
    /// compared with `CLOCK_MONOTONIC`. Without the file (kernels before 4.10) the stamps are
    /// `CLOCK_REALTIME`.
    pub fn stamps_monotonic(&self) -> bool {
        self.stamps_monotonic
    }

    pub fn status(&self) -> IioStatus {
        self.status
    }

    /// Decodes one record.
    fn decode(&self, record: &[u8]) -> ImuSample {
        ImuSample {
            stamp_ns: self.stamp.raw(record),
            gyro_rad_s: [
                self.gyro[0].value(record),
                self.gyro[1].value(record),
                self.gyro[2].value(record),
            ],
            accel_m_s2: [
                self.accel[0].value(record),
                self.accel[1].value(record),
                self.accel[2].value(record),
            ],
        }
    }

    /// Hands every whole record available now to `out`, oldest first, without blocking or
    /// allocating; returns how many. A partial record stays for the next call. End of file (a
    /// FIFO's writer gone) is not a fault: it clears `writer_present`.
    pub fn read_available(
        &mut self,
        out: &mut impl FnMut(ImuSample),
    ) -> Result<usize, IioReadFault> {
        let mut delivered = 0;
        for _ in 0..MAX_READS_PER_CALL {
            match self.file.read(&mut self.buf[self.filled..]) {
                Ok(0) => {
                    self.status.writer_present = false;
                    self.status.eofs += 1;
                    if self.filled > 0 {
                        self.status.partial_records_dropped += 1;
                        self.filled = 0;
                    }
                    return Ok(delivered);
                }
                Ok(n) => {
                    self.status.writer_present = true;
                    self.filled += n;
                    let whole = self.filled / self.record_bytes * self.record_bytes;
                    let mut start = 0;
                    while start < whole {
                        let s = self.decode(&self.buf[start..start + self.record_bytes]);
                        if self
                            .status
                            .last_stamp_ns
                            .is_some_and(|last| s.stamp_ns <= last)
                        {
                            self.status.stamp_regressions += 1;
                        }
                        self.status.last_stamp_ns = Some(s.stamp_ns);
                        self.status.records += 1;
                        out(s);
                        delivered += 1;
                        start += self.record_bytes;
                    }
                    self.buf.copy_within(whole..self.filled, 0);
                    self.filled -= whole;
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                    self.status.writer_present = true;
                    return Ok(delivered);
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => {
                    self.status.read_faults += 1;
                    return Err(IioReadFault {
                        errno: e.raw_os_error().unwrap_or(0),
                    });
                }
            }
        }
        Ok(delivered)
    }
}

/// The channel prefixes that have an `_en` file, sorted.
fn enable_files(scan: &Path) -> Result<Vec<String>, IioOpenError> {
    let entries = std::fs::read_dir(scan).map_err(|error| IioOpenError::Io {
        path: scan.to_owned(),
        action: "list it",
        error,
    })?;
    let mut out = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        if let Some(prefix) = name.to_str().and_then(|n| n.strip_suffix("_en")) {
            out.push(prefix.to_owned());
        }
    }
    out.sort();
    Ok(out)
}

#[cfg(test)]
mod tests;
