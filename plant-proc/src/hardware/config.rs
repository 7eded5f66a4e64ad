//! The emulated hardware's file (`balance-plant --mode hardware --hardware FILE.toml`): the bus,
//! the two ODrive axes, the IIO IMU and the faults a test injects. Every key is documented in
//! the shipped `config/hardware/emulated.toml`.
//!
//! Read key by key as the scenario and robot files are: an unknown key, a wrong type or a value
//! out of range is a [`ConfigError`] that names the file, the dotted key, the value and the
//! allowed range, by the control crate's `TableReader`.

use std::path::PathBuf;

use balance_control::config::{read_file, Allowed, ConfigError, ConfigErrorKind, TableReader};
use balance_odrive::can_simple::MAX_NODE_ID;

/// The CAN bit rates ODrive's `can.config.baud_rate` accepts.
pub const BITRATES: [u64; 4] = [125_000, 250_000, 500_000, 1_000_000];

/// The longest frame delay `latency_us` may ask for, µs (0.1 s: far beyond any bus).
pub const MAX_LATENCY_US: u64 = 100_000;

/// The longest cyclic-message interval, ms.
pub const MAX_RATE_MS: u64 = 10_000;

/// The ICM-42688's accelerometer scale at ±16 g (the kernel's `inv_icm42688` table), m/s² per
/// LSB: a falling or bumping robot stays far inside it.
pub const DEFAULT_ACCEL_SCALE: f64 = 0.004_788_403;
/// The ICM-42688's gyro scale at ±1000 °/s, rad/s per LSB (±17.4 rad/s).
pub const DEFAULT_GYRO_SCALE: f64 = 0.000_532_632;

/// Which motor a `[faults] reversed_motor` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    Left,
    Right,
}

/// One body axis of the IMU mounting: the sensor axis (0 = x, 1 = y, 2 = z) it reads, and the
/// sign: body axis i = sign · sensor axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MountAxis {
    pub sensor_axis: usize,
    pub sign: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct CanSettings {
    pub path: PathBuf,
    pub bitrate: u64,
    pub latency_ns: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct OdriveSettings {
    pub left_node: u8,
    pub right_node: u8,
    /// 0: no cyclic heartbeat.
    pub heartbeat_ns: u64,
    /// 0: no cyclic encoder estimates.
    pub encoder_ns: u64,
    /// 0: the watchdog is off.
    pub watchdog_ns: u64,
    pub torque_limit_nm: f64,
    /// Motor turns per wheel turn.
    pub gear_ratio: f64,
    /// Encoder counts per motor turn.
    pub encoder_cpr: u32,
    pub vel_noise_turns_s: f64,
    pub bus_voltage_v: f64,
    pub motor_kt_nm_per_a: f64,
    /// The right motor is mounted mirrored: its positive direction turns the wheel backwards.
    pub right_mirrored: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ImuSettings {
    pub dir: PathBuf,
    pub buffer: PathBuf,
    pub rate_hz: f64,
    pub height_m: f64,
    pub gyro_bias_rad_s: [f64; 3],
    pub gyro_noise_rad_s: f64,
    pub accel_noise_m_s2: f64,
    pub seed: u64,
    /// Body axis i (x forward, y left, z up) is `axes[i]` of the sensor.
    pub axes: [MountAxis; 3],
    pub accel_scale: f64,
    pub gyro_scale: f64,
}

/// An axis error latched at a time (from the emulator's start).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisErrorFault {
    pub at_ns: u64,
    pub node: u8,
    pub code: u32,
}

/// Faults for tests. Times count from the emulator's start on CLOCK_MONOTONIC, not from the
/// release: a test knows when it started the process, not when the driver armed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Faults {
    pub cut_bus_at_ns: Option<u64>,
    pub axis_error: Option<AxisErrorFault>,
    pub reversed_motor: Option<Side>,
}

/// A validated hardware file.
#[derive(Debug, Clone, PartialEq)]
pub struct HardwareConfig {
    pub file: String,
    pub can: CanSettings,
    pub odrive: OdriveSettings,
    pub imu: ImuSettings,
    pub faults: Faults,
}

/// The sub-table `key` of `parent` (`None` when absent), its unknown keys refused before any
/// is read so that a misspelt key is reported as unknown rather than the right one as missing.
fn section<'f>(
    parent: &mut TableReader<'f>,
    key: &'static str,
    allowed: &[&'static str],
) -> Result<Option<TableReader<'f>>, ConfigError> {
    let Some(section) = parent.table_opt(key)? else {
        return Ok(None);
    };
    section.expect_only(allowed)?;
    Ok(Some(section))
}

fn required_section<'f>(
    parent: &mut TableReader<'f>,
    key: &'static str,
    allowed: &[&'static str],
) -> Result<TableReader<'f>, ConfigError> {
    section(parent, key, allowed)?.ok_or_else(|| parent.missing(key, "a table"))
}

fn path(section: &mut TableReader<'_>, key: &'static str) -> Result<PathBuf, ConfigError> {
    section
        .non_empty_string(key, "a non-empty path")
        .map(PathBuf::from)
}

const TOP_KEYS: [&str; 4] = ["can", "odrive", "imu", "faults"];
const CAN_KEYS: [&str; 3] = ["path", "bitrate", "latency_us"];
const ODRIVE_KEYS: [&str; 12] = [
    "left_node",
    "right_node",
    "heartbeat_rate_ms",
    "encoder_rate_ms",
    "watchdog_timeout_s",
    "torque_limit_nm",
    "gear_ratio",
    "encoder_cpr",
    "vel_noise_turns_s",
    "bus_voltage_v",
    "motor_kt_nm_per_a",
    "right_mirrored",
];
const IMU_KEYS: [&str; 11] = [
    "dir",
    "buffer",
    "rate_hz",
    "height_m",
    "gyro_bias_rad_s",
    "gyro_noise_rad_s",
    "accel_noise_m_s2",
    "seed",
    "axes",
    "accel_scale",
    "gyro_scale",
];
const FAULT_KEYS: [&str; 5] = [
    "cut_bus_at_s",
    "axis_error_at_s",
    "axis_error_node",
    "axis_error_code",
    "reversed_motor",
];

/// The longest fault time, s (one day).
const MAX_FAULT_S: f64 = 86_400.0;

fn ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

impl HardwareConfig {
    pub fn load(path: &std::path::Path) -> Result<HardwareConfig, ConfigError> {
        HardwareConfig::parse(&path.display().to_string(), &read_file(path)?)
    }

    pub fn parse(file: &str, text: &str) -> Result<HardwareConfig, ConfigError> {
        let table: toml::Table = text.parse().map_err(|err: toml::de::Error| ConfigError {
            file: file.to_string(),
            kind: ConfigErrorKind::Syntax {
                message: err.message().trim().to_string(),
            },
        })?;
        let mut top = TableReader::from_table(file, table);
        top.expect_only(&TOP_KEYS)?;
        let can = read_can(&mut top)?;
        let odrive = read_odrive(&mut top)?;
        let imu = read_imu(&mut top)?;
        let faults = read_faults(&mut top, &odrive)?;
        Ok(HardwareConfig {
            file: file.to_string(),
            can,
            odrive,
            imu,
            faults,
        })
    }
}

fn read_can(top: &mut TableReader<'_>) -> Result<CanSettings, ConfigError> {
    let mut can = required_section(top, "can", &CAN_KEYS)?;
    let can_path = path(&mut can, "path")?;
    let bitrate = can.u64_in("bitrate", 1, u64::from(u32::MAX))?;
    if !BITRATES.contains(&bitrate) {
        return Err(can.out_of_range(
            "bitrate",
            bitrate.to_string(),
            format!("one of {BITRATES:?}"),
        ));
    }
    let latency_us = can.u64_or("latency_us", 0, 0, MAX_LATENCY_US)?;
    Ok(CanSettings {
        path: can_path,
        bitrate,
        latency_ns: latency_us * 1_000,
    })
}

fn read_odrive(top: &mut TableReader<'_>) -> Result<OdriveSettings, ConfigError> {
    let mut od = required_section(top, "odrive", &ODRIVE_KEYS)?;
    let node_max = u64::from(MAX_NODE_ID);
    let left_node = od.u64_in("left_node", 0, node_max)? as u8;
    let right_node = od.u64_in("right_node", 0, node_max)? as u8;
    if left_node == right_node {
        return Err(od.out_of_range(
            "right_node",
            right_node.to_string(),
            format!("0..={node_max}, not left_node = {left_node}"),
        ));
    }
    let heartbeat_ms = od.u64_or("heartbeat_rate_ms", 100, 0, MAX_RATE_MS)?;
    let encoder_ms = od.u64_or("encoder_rate_ms", 1, 0, MAX_RATE_MS)?;
    let watchdog_s = od.f64("watchdog_timeout_s", Allowed::Inclusive(0.0, 60.0))?;
    Ok(OdriveSettings {
        left_node,
        right_node,
        heartbeat_ns: heartbeat_ms * 1_000_000,
        encoder_ns: encoder_ms * 1_000_000,
        watchdog_ns: ns(watchdog_s),
        torque_limit_nm: od.f64("torque_limit_nm", Allowed::Inclusive(1e-6, 1000.0))?,
        gear_ratio: od.f64("gear_ratio", Allowed::Inclusive(0.01, 1000.0))?,
        encoder_cpr: od.u64_in("encoder_cpr", 1, 1 << 24)? as u32,
        vel_noise_turns_s: od.f64("vel_noise_turns_s", Allowed::Inclusive(0.0, 100.0))?,
        bus_voltage_v: od.f64("bus_voltage_v", Allowed::Inclusive(1.0, 100.0))?,
        motor_kt_nm_per_a: od.f64("motor_kt_nm_per_a", Allowed::Inclusive(1e-4, 100.0))?,
        right_mirrored: od.bool_or("right_mirrored", false)?,
    })
}

fn read_imu(top: &mut TableReader<'_>) -> Result<ImuSettings, ConfigError> {
    let mut imu = required_section(top, "imu", &IMU_KEYS)?;
    let axes = read_axes(&mut imu)?;
    Ok(ImuSettings {
        dir: path(&mut imu, "dir")?,
        buffer: path(&mut imu, "buffer")?,
        rate_hz: imu.f64("rate_hz", Allowed::Inclusive(1.0, 8000.0))?,
        height_m: imu.f64("height_m", Allowed::Inclusive(-2.0, 2.0))?,
        gyro_bias_rad_s: imu.f64_array::<3>("gyro_bias_rad_s", Allowed::Inclusive(-1.0, 1.0))?,
        gyro_noise_rad_s: imu.f64("gyro_noise_rad_s", Allowed::Inclusive(0.0, 1.0))?,
        accel_noise_m_s2: imu.f64("accel_noise_m_s2", Allowed::Inclusive(0.0, 10.0))?,
        seed: imu.u64_in("seed", 0, i64::MAX as u64)?,
        axes,
        accel_scale: imu.f64_or(
            "accel_scale",
            DEFAULT_ACCEL_SCALE,
            Allowed::Inclusive(1e-6, 1.0),
        )?,
        gyro_scale: imu.f64_or(
            "gyro_scale",
            DEFAULT_GYRO_SCALE,
            Allowed::Inclusive(1e-7, 1.0),
        )?,
    })
}

/// `[faults]`, optional: none injected without it.
fn read_faults(top: &mut TableReader<'_>, odrive: &OdriveSettings) -> Result<Faults, ConfigError> {
    let mut faults = Faults::default();
    if let Some(mut f) = section(top, "faults", &FAULT_KEYS)? {
        let at = Allowed::Inclusive(0.0, MAX_FAULT_S);
        faults.cut_bus_at_ns = f.f64_opt("cut_bus_at_s", at)?.map(ns);
        faults.axis_error = read_axis_error(&mut f, odrive)?;
        if f.has("reversed_motor") {
            faults.reversed_motor = match f.choice("reversed_motor", &["left", "right"])? {
                "left" => Some(Side::Left),
                _ => Some(Side::Right),
            };
        }
    }
    Ok(faults)
}

/// The axis error an axis reports from a time on: all three keys or none, on one of the two
/// axes.
fn read_axis_error(
    f: &mut TableReader<'_>,
    odrive: &OdriveSettings,
) -> Result<Option<AxisErrorFault>, ConfigError> {
    let (left_node, right_node) = (odrive.left_node, odrive.right_node);
    let error_at = f.f64_opt("axis_error_at_s", Allowed::Inclusive(0.0, MAX_FAULT_S))?;
    let error_node = f.u64_opt("axis_error_node", 0, u64::from(MAX_NODE_ID))?;
    let error_code = f.u64_opt("axis_error_code", 1, u64::from(u32::MAX))?;
    match (error_at, error_node, error_code) {
        (None, None, None) => Ok(None),
        (Some(at_s), Some(node), Some(code)) => {
            let node = node as u8;
            if node != left_node && node != right_node {
                return Err(f.out_of_range(
                    "axis_error_node",
                    node.to_string(),
                    format!("left_node = {left_node} or right_node = {right_node}"),
                ));
            }
            Ok(Some(AxisErrorFault {
                at_ns: ns(at_s),
                node,
                code: code as u32,
            }))
        }
        _ => Err(f.error(ConfigErrorKind::Rejected {
            section: "faults".to_string(),
            reason: "axis_error_at_s, axis_error_node and axis_error_code go \
                     together: give all three or none"
                .to_string(),
        })),
    }
}

/// `axes = ["+x", "+y", "+z"]`: body axis i is the named sensor axis times its sign; each
/// sensor axis once.
fn read_axes(imu: &mut TableReader<'_>) -> Result<[MountAxis; 3], ConfigError> {
    let expected = "an array of 3 of \"+x\", \"-x\", \"+y\", \"-y\", \"+z\", \"-z\", each sensor \
                    axis once";
    let value = imu
        .take("axes")
        .ok_or_else(|| imu.missing("axes", expected))?;
    let items = match &value {
        toml::Value::Array(items) if items.len() == 3 => items.clone(),
        other => return Err(imu.wrong_type("axes", other, expected)),
    };
    let mut out = [MountAxis {
        sensor_axis: 0,
        sign: 1.0,
    }; 3];
    let mut seen = [false; 3];
    for (i, item) in items.iter().enumerate() {
        let key = format!("axes[{i}]");
        let text = match item {
            toml::Value::String(s) => s.as_str(),
            other => return Err(imu.wrong_type(&key, other, expected)),
        };
        let (sign, axis) = match text.as_bytes() {
            [b'+', a] => (1.0, *a),
            [b'-', a] => (-1.0, *a),
            _ => return Err(imu.out_of_range(&key, format!("{text:?}"), expected.to_string())),
        };
        let sensor_axis = match axis {
            b'x' => 0,
            b'y' => 1,
            b'z' => 2,
            _ => return Err(imu.out_of_range(&key, format!("{text:?}"), expected.to_string())),
        };
        if seen[sensor_axis] {
            return Err(imu.out_of_range(&key, format!("{text:?}"), expected.to_string()));
        }
        seen[sensor_axis] = true;
        out[i] = MountAxis { sensor_axis, sign };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> String {
        std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/hardware/emulated.toml"
        ))
        .unwrap()
    }

    #[test]
    fn the_shipped_file_loads() {
        let config = HardwareConfig::parse("emulated.toml", &shipped()).unwrap();
        assert_eq!(config.can.bitrate, 1_000_000);
        assert_eq!(config.odrive.encoder_ns, 1_000_000);
        assert!(config.odrive.right_mirrored);
        assert_eq!(config.faults, Faults::default());
    }

    fn error_of(text: &str) -> String {
        HardwareConfig::parse("hw.toml", text)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn errors_name_the_file_the_key_and_the_range() {
        let base = shipped();
        let bad = base.replace("bitrate = 1000000", "bitrate = 300000");
        let e = error_of(&bad);
        assert!(e.starts_with("hw.toml: key `can.bitrate` = 300000"), "{e}");
        assert!(e.contains("125000"), "{e}");
        let bad = base.replace("left_node = 0", "left_node = 64");
        assert!(error_of(&bad).contains("`odrive.left_node` = 64"));
        let bad = base.replace("[imu]", "[imu]\nbogus = 1");
        let e = error_of(&bad);
        assert!(e.contains("unknown key `imu.bogus`"), "{e}");
        let bad = base.replace(
            "axes = [\"+x\", \"+y\", \"+z\"]",
            "axes = [\"+x\", \"+x\", \"+z\"]",
        );
        assert!(error_of(&bad).contains("`imu.axes[1]`"));
        let e = error_of(&format!("{base}\n[faults]\naxis_error_at_s = 1.0\n"));
        assert!(e.contains("give all three"), "{e}");
        let e = error_of(&format!("{base}\n[faults]\nreversed_motor = \"up\"\n"));
        assert!(e.contains("`faults.reversed_motor`"), "{e}");
    }

    #[test]
    fn faults_read() {
        let text = format!(
            "{}\n[faults]\ncut_bus_at_s = 2.5\naxis_error_at_s = 1\naxis_error_node = 1\n\
             axis_error_code = 0x20\nreversed_motor = \"left\"\n",
            shipped()
        );
        let f = HardwareConfig::parse("hw.toml", &text).unwrap().faults;
        assert_eq!(f.cut_bus_at_ns, Some(2_500_000_000));
        assert_eq!(
            f.axis_error,
            Some(AxisErrorFault {
                at_ns: 1_000_000_000,
                node: 1,
                code: 0x20
            })
        );
        assert_eq!(f.reversed_motor, Some(Side::Left));
    }
}
