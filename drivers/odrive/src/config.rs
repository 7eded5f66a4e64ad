//! `balance-odrive`'s configuration file (`config/odrive.toml` documents every key): parsed
//! by serde into a raw struct shaped like the file (unknown keys refused, with toml's own
//! line and column), then validated into [`DriverConfig`], with errors that name the file, the
//! key, the value and the allowed range, as the daemon's config does.

use crate::can_bus::BusAddress;
use crate::can_simple::{CanFrame, MAX_NODE_ID};
use crate::estimator::{EstimatorConfig, EstimatorParams, TuningParams};
use serde::Deserialize;
use std::fmt;
use std::path::{Path, PathBuf};

/// Why a config file cannot be used. `Display` starts with the file.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfigError {
    pub file: String,
    pub problem: String,
}

impl fmt::Display for DriverConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.file, self.problem)
    }
}

impl std::error::Error for DriverConfigError {}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    robot_name: String,
    #[serde(default)]
    ipc: RawIpc,
    #[serde(rename = "loop", default)]
    loop_: RawLoop,
    can: RawCan,
    odrive: RawOdrive,
    wheels: RawWheels,
    imu: RawImu,
    #[serde(default)]
    rt: RawRt,
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawIpc {
    prefix: Option<String>,
    root_path: Option<PathBuf>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RawLoop {
    period_us: u64,
    command_timeout_ms: u64,
    answer_wait_us: u64,
    sensor_timeout_ms: u64,
    status_period_ms: u64,
}

impl Default for RawLoop {
    fn default() -> Self {
        RawLoop {
            period_us: 1000,
            command_timeout_ms: 20,
            answer_wait_us: 700,
            sensor_timeout_ms: 10,
            status_period_ms: 1000,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCan {
    bus: String,
    bitrate: u32,
    #[serde(default = "default_max_load")]
    max_load_percent: f64,
}

fn default_max_load() -> f64 {
    80.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawOdrive {
    left_node: u8,
    right_node: u8,
    heartbeat_rate_ms: u64,
    encoder_rate_ms: u64,
    watchdog_timeout_ms: u64,
    #[serde(default = "default_arm_timeout")]
    arm_timeout_ms: u64,
    #[serde(default = "default_telemetry_rate")]
    telemetry_rate_hz: u32,
    torque_limit_nm: f64,
}

fn default_arm_timeout() -> u64 {
    500
}

fn default_telemetry_rate() -> u32 {
    10
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWheels {
    radius_m: f64,
    track_m: f64,
    gear_ratio: f64,
    torque_per_amp_nm: f64,
    left_motor_direction: i8,
    left_encoder_direction: i8,
    right_motor_direction: i8,
    right_encoder_direction: i8,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawImu {
    device_dir: PathBuf,
    buffer: PathBuf,
    #[serde(default = "default_true")]
    configure: bool,
    axes: [String; 3],
    height_m: f64,
    #[serde(default = "default_calibration_s")]
    calibration_s: f64,
    #[serde(default = "default_filter_tau")]
    filter_time_constant_s: f64,
}

fn default_true() -> bool {
    true
}

fn default_calibration_s() -> f64 {
    1.0
}

fn default_filter_tau() -> f64 {
    0.5
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawRt {
    priority: Option<u8>,
    cpu: Option<usize>,
    #[serde(default)]
    required: bool,
}

/// One wheel's wiring.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelWiring {
    pub node_id: u8,
    /// +1 or −1: the sign that turns the daemon's current (positive rolls the robot forward)
    /// into this motor's torque. A mirrored motor needs −1.
    pub motor_direction: f64,
    /// +1 or −1: the sign that turns this axis's encoder estimate into the wheel's forward
    /// angle relative to the body.
    pub encoder_direction: f64,
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct DriverConfig {
    pub file: String,
    pub robot_name: String,
    pub ipc_prefix: Option<String>,
    pub ipc_root: Option<PathBuf>,
    pub period_ns: u64,
    pub command_timeout_ns: u64,
    pub answer_wait_ns: u64,
    pub sensor_timeout_ns: u64,
    pub status_period_ns: u64,
    pub bus: BusAddress,
    pub bitrate: u32,
    pub max_load_percent: f64,
    pub left: WheelWiring,
    pub right: WheelWiring,
    pub heartbeat_rate_ns: u64,
    pub encoder_rate_ns: u64,
    pub watchdog_timeout_ns: u64,
    pub arm_timeout_ns: u64,
    pub telemetry_rate_hz: u32,
    pub torque_limit_nm: f64,
    /// Motor turns per wheel turn.
    pub gear_ratio: f64,
    pub torque_per_amp_nm: f64,
    pub imu_device_dir: PathBuf,
    pub imu_buffer: PathBuf,
    pub imu_configure: bool,
    /// Mounting, geometry and filter settings, validated by the estimator itself.
    pub estimator: EstimatorConfig,
    pub bus_budget: BusBudget,
    pub rt_priority: Option<u8>,
    pub rt_cpu: Option<usize>,
    pub rt_required: bool,
}

/// The worst-case traffic of a config, by kind, and its share of the bitrate.
#[derive(Debug, Clone, PartialEq)]
pub struct BusBudget {
    /// (what, frames per second, worst-case bits per frame).
    pub lines: Vec<(&'static str, f64, u32)>,
    pub bitrate: u32,
}

impl BusBudget {
    fn of(
        period_ns: u64,
        encoder_rate_ns: u64,
        heartbeat_rate_ns: u64,
        telemetry_rate_hz: u32,
        bitrate: u32,
    ) -> BusBudget {
        let per_s = |interval_ns: u64| 1e9 / interval_ns as f64;
        let axes = 2.0;
        let telemetry = f64::from(telemetry_rate_hz);
        BusBudget {
            lines: vec![
                (
                    "Set_Input_Torque",
                    axes * per_s(period_ns),
                    CanFrame::worst_case_bits(4, false),
                ),
                (
                    "encoder estimates",
                    axes * per_s(encoder_rate_ns),
                    CanFrame::worst_case_bits(8, false),
                ),
                (
                    "heartbeats",
                    axes * per_s(heartbeat_rate_ns),
                    CanFrame::worst_case_bits(8, false),
                ),
                (
                    "Get_Iq requests",
                    axes * telemetry,
                    CanFrame::worst_case_bits(8, true),
                ),
                (
                    "Get_Iq answers",
                    axes * telemetry,
                    CanFrame::worst_case_bits(8, false),
                ),
                (
                    "Get_Bus_Voltage_Current requests",
                    telemetry,
                    CanFrame::worst_case_bits(8, true),
                ),
                (
                    "Get_Bus_Voltage_Current answers",
                    telemetry,
                    CanFrame::worst_case_bits(8, false),
                ),
            ],
            bitrate,
        }
    }

    /// Worst-case bits per second of all the traffic.
    pub fn bits_per_s(&self) -> f64 {
        self.lines
            .iter()
            .map(|(_, rate, bits)| rate * f64::from(*bits))
            .sum()
    }

    /// Frames per second of all the traffic.
    pub fn frames_per_s(&self) -> f64 {
        self.lines.iter().map(|(_, rate, _)| rate).sum()
    }

    /// The worst-case load, percent of the bitrate.
    pub fn load_percent(&self) -> f64 {
        100.0 * self.bits_per_s() / f64::from(self.bitrate)
    }

    /// The arithmetic, one term per kind of frame, for messages and `--check-config`.
    pub fn arithmetic(&self) -> String {
        let terms: Vec<String> = self
            .lines
            .iter()
            .map(|(what, rate, bits)| format!("{what} {rate:.0}/s × {bits} bit"))
            .collect();
        format!(
            "{} = {:.1} kbit/s worst case (stuff bits included), {:.1} % of {} kbit/s",
            terms.join(" + "),
            self.bits_per_s() / 1e3,
            self.load_percent(),
            self.bitrate / 1000
        )
    }
}

struct Checker<'a> {
    file: &'a str,
}

impl Checker<'_> {
    fn error(&self, problem: String) -> DriverConfigError {
        DriverConfigError {
            file: self.file.to_owned(),
            problem,
        }
    }

    fn out_of_range(
        &self,
        key: &str,
        value: impl fmt::Display,
        allowed: &str,
    ) -> DriverConfigError {
        self.error(format!(
            "key `{key}` = {value} is out of range; allowed {allowed}"
        ))
    }

    fn positive(&self, key: &str, v: f64) -> Result<f64, DriverConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.out_of_range(key, v, "finite and > 0"))
        }
    }

    fn within(&self, key: &str, v: u64, lo: u64, hi: u64) -> Result<u64, DriverConfigError> {
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(self.out_of_range(key, v, &format!("{lo} <= value <= {hi}")))
        }
    }

    fn sign(&self, key: &str, v: i8) -> Result<f64, DriverConfigError> {
        match v {
            1 => Ok(1.0),
            -1 => Ok(-1.0),
            _ => Err(self.out_of_range(key, v, "1 or -1")),
        }
    }

    fn node(&self, key: &str, v: u8) -> Result<u8, DriverConfigError> {
        if v <= MAX_NODE_ID {
            Ok(v)
        } else {
            Err(self.out_of_range(key, v, "0 <= value <= 63 (six bits of the CAN id)"))
        }
    }
}

/// The `[loop]` keys, validated, in ns.
struct LoopTimes {
    period_ns: u64,
    command_timeout_ns: u64,
    answer_wait_ns: u64,
    sensor_timeout_ns: u64,
    status_period_ns: u64,
}

/// The `[can]` keys, validated.
struct CanLink {
    bus: BusAddress,
    bitrate: u32,
    max_load_percent: f64,
}

/// The `[odrive]` keys, validated, in ns.
struct OdriveSettings {
    left_node: u8,
    right_node: u8,
    heartbeat_rate_ns: u64,
    encoder_rate_ns: u64,
    watchdog_timeout_ns: u64,
    arm_timeout_ns: u64,
    telemetry_rate_hz: u32,
    torque_limit_nm: f64,
}

const NS_PER_MS: u64 = 1_000_000;

/// The validation of one table (or one rule across tables) each, in the order a file's
/// errors are reported.
impl Checker<'_> {
    /// The file's TOML, the overrides set in it, as the raw struct.
    fn raw_config(&self, text: &str, overrides: &[String]) -> Result<RawConfig, DriverConfigError> {
        let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            self.error(format!("invalid TOML: {}", e.to_string().trim_end()))
        })?;
        for o in overrides {
            apply_override(&mut table, o).map_err(|problem| self.error(problem))?;
        }
        table.try_into().map_err(|e: toml::de::Error| {
            self.error(format!("invalid config: {}", e.to_string().trim_end()))
        })
    }

    fn loop_times(&self, l: &RawLoop) -> Result<LoopTimes, DriverConfigError> {
        let period_ns = 1000 * self.within("loop.period_us", l.period_us, 100, 100_000)?;
        let command_timeout_ns =
            NS_PER_MS * self.within("loop.command_timeout_ms", l.command_timeout_ms, 1, 1000)?;
        let answer_wait_us = self.within(
            "loop.answer_wait_us",
            l.answer_wait_us,
            0,
            l.period_us.saturating_sub(50),
        )?;
        let sensor_timeout_ns =
            NS_PER_MS * self.within("loop.sensor_timeout_ms", l.sensor_timeout_ms, 1, 1000)?;
        let status_period_ns =
            NS_PER_MS * self.within("loop.status_period_ms", l.status_period_ms, 0, 3_600_000)?;
        Ok(LoopTimes {
            period_ns,
            command_timeout_ns,
            answer_wait_ns: 1000 * answer_wait_us,
            sensor_timeout_ns,
            status_period_ns,
        })
    }

    fn can_link(&self, can: &RawCan) -> Result<CanLink, DriverConfigError> {
        let bus = BusAddress::parse(&can.bus)
            .map_err(|allowed| self.out_of_range("can.bus", format!("{:?}", can.bus), &allowed))?;
        let bitrate = self.within("can.bitrate", u64::from(can.bitrate), 10_000, 1_000_000)? as u32;
        let max_load_percent = can.max_load_percent;
        if !(max_load_percent > 0.0 && max_load_percent <= 100.0) {
            return Err(self.out_of_range(
                "can.max_load_percent",
                max_load_percent,
                "0 < value <= 100",
            ));
        }
        Ok(CanLink {
            bus,
            bitrate,
            max_load_percent,
        })
    }

    fn odrive(&self, o: &RawOdrive) -> Result<OdriveSettings, DriverConfigError> {
        let left_node = self.node("odrive.left_node", o.left_node)?;
        let right_node = self.node("odrive.right_node", o.right_node)?;
        if left_node == right_node {
            return Err(self.error(format!(
                "keys `odrive.left_node` and `odrive.right_node` are both {left_node}; each axis \
                 needs its own node id"
            )));
        }
        Ok(OdriveSettings {
            left_node,
            right_node,
            heartbeat_rate_ns: NS_PER_MS
                * self.within("odrive.heartbeat_rate_ms", o.heartbeat_rate_ms, 1, 1000)?,
            encoder_rate_ns: NS_PER_MS
                * self.within("odrive.encoder_rate_ms", o.encoder_rate_ms, 1, 1000)?,
            watchdog_timeout_ns: NS_PER_MS
                * self.within(
                    "odrive.watchdog_timeout_ms",
                    o.watchdog_timeout_ms,
                    1,
                    10_000,
                )?,
            arm_timeout_ns: NS_PER_MS
                * self.within("odrive.arm_timeout_ms", o.arm_timeout_ms, 1, 60_000)?,
            telemetry_rate_hz: self.within(
                "odrive.telemetry_rate_hz",
                u64::from(o.telemetry_rate_hz),
                0,
                100,
            )? as u32,
            torque_limit_nm: self.positive("odrive.torque_limit_nm", o.torque_limit_nm)?,
        })
    }

    /// The chain only works when each link is faster than the next: the driver's command
    /// timeout must expire before the axis's watchdog, and an axis error (seen only in a
    /// heartbeat) must be seen before the watchdog would have idled the other axis.
    fn watchdog_chain(
        &self,
        raw: &RawConfig,
        times: &LoopTimes,
        odrive: &OdriveSettings,
    ) -> Result<(), DriverConfigError> {
        let (l, o) = (&raw.loop_, &raw.odrive);
        if times.command_timeout_ns >= odrive.watchdog_timeout_ns {
            return Err(self.error(format!(
                "key `loop.command_timeout_ms` = {} must be below `odrive.watchdog_timeout_ms` = \
                 {}: the driver stops the axes on a stale command, the ODrive's watchdog only \
                 catches a driver that cannot",
                l.command_timeout_ms, o.watchdog_timeout_ms
            )));
        }
        if odrive.heartbeat_rate_ns > odrive.watchdog_timeout_ns {
            return Err(self.error(format!(
                "key `odrive.heartbeat_rate_ms` = {} is above `odrive.watchdog_timeout_ms` = {}: \
                 an axis error shows only in a heartbeat, so the other wheel would drive alone \
                 for up to {} ms; set `axis0.config.can.heartbeat_msg_rate_ms` on the ODrive to 10 \
                 and here to match",
                o.heartbeat_rate_ms, o.watchdog_timeout_ms, o.heartbeat_rate_ms
            )));
        }
        if odrive.encoder_rate_ns > times.sensor_timeout_ns {
            return Err(self.error(format!(
                "key `odrive.encoder_rate_ms` = {} is above `loop.sensor_timeout_ms` = {}: every \
                 sample would count as stale",
                o.encoder_rate_ms, l.sensor_timeout_ms
            )));
        }
        Ok(())
    }

    /// The worst-case traffic, refused when it is above `can.max_load_percent`.
    fn bus_budget(
        &self,
        times: &LoopTimes,
        can: &CanLink,
        odrive: &OdriveSettings,
    ) -> Result<BusBudget, DriverConfigError> {
        let (bitrate, max_load_percent) = (can.bitrate, can.max_load_percent);
        let bus_budget = BusBudget::of(
            times.period_ns,
            odrive.encoder_rate_ns,
            odrive.heartbeat_rate_ns,
            odrive.telemetry_rate_hz,
            bitrate,
        );
        if bus_budget.load_percent() > max_load_percent {
            return Err(self.error(format!(
                "key `can.bitrate` = {bitrate} cannot carry this traffic: {}, above \
                 `can.max_load_percent` = {max_load_percent}; raise the bitrate (1000000 on the \
                 ODrive and the interface) or lower `odrive.encoder_rate_ms`'s rate",
                bus_budget.arithmetic()
            )));
        }
        Ok(bus_budget)
    }

    /// The left and right wheels' node and signs.
    fn wiring(
        &self,
        w: &RawWheels,
        odrive: &OdriveSettings,
    ) -> Result<(WheelWiring, WheelWiring), DriverConfigError> {
        let left = WheelWiring {
            node_id: odrive.left_node,
            motor_direction: self.sign("wheels.left_motor_direction", w.left_motor_direction)?,
            encoder_direction: self
                .sign("wheels.left_encoder_direction", w.left_encoder_direction)?,
        };
        let right = WheelWiring {
            node_id: odrive.right_node,
            motor_direction: self.sign("wheels.right_motor_direction", w.right_motor_direction)?,
            encoder_direction: self
                .sign("wheels.right_encoder_direction", w.right_encoder_direction)?,
        };
        Ok((left, right))
    }

    /// The estimator's settings, validated by the estimator, its errors named by this
    /// file's keys.
    fn estimator(
        &self,
        raw: &RawConfig,
        left: &WheelWiring,
        right: &WheelWiring,
    ) -> Result<EstimatorConfig, DriverConfigError> {
        let (i, w) = (&raw.imu, &raw.wheels);
        let params = EstimatorParams {
            imu_axes: i.axes.clone(),
            imu_height_m: i.height_m,
            wheel_radius_m: w.radius_m,
            track_m: w.track_m,
            gear_ratio: w.gear_ratio,
            direction_left: left.encoder_direction,
            direction_right: right.encoder_direction,
            tuning: TuningParams {
                complementary_tau_s: i.filter_time_constant_s,
                calibration_s: i.calibration_s,
                ..TuningParams::default()
            },
        };
        params
            .validate()
            .map_err(|e| self.out_of_range(file_key(e.key), &e.value, &e.allowed))
    }
}

/// The estimator's own key names, as this file spells them.
const ESTIMATOR_KEYS: [(&str, &str); 8] = [
    ("imu_height_m", "imu.height_m"),
    ("wheel_radius_m", "wheels.radius_m"),
    ("track_m", "wheels.track_m"),
    ("gear_ratio", "wheels.gear_ratio"),
    ("imu_axes", "imu.axes"),
    ("direction_left", "wheels.left_encoder_direction"),
    ("direction_right", "wheels.right_encoder_direction"),
    ("complementary_tau_s", "imu.filter_time_constant_s"),
];

fn file_key(estimator_key: &str) -> &str {
    ESTIMATOR_KEYS
        .iter()
        .find(|(k, _)| *k == estimator_key)
        .map_or(estimator_key, |(_, file)| file)
}

/// Sets `KEY=VALUE` in `table`, creating the tables on the way.
fn apply_override(table: &mut toml::Table, text: &str) -> Result<(), String> {
    let (key, value) = text
        .split_once('=')
        .ok_or_else(|| format!("--set {text:?}: expected KEY=VALUE, e.g. can.bus=unix:/run/can"))?;
    let value: toml::Value = match format!("v = {value}").parse::<toml::Table>() {
        Ok(mut t) => t
            .remove("v")
            .unwrap_or(toml::Value::String(value.to_owned())),
        Err(_) => toml::Value::String(value.to_owned()),
    };
    let mut parts: Vec<&str> = key.trim().split('.').collect();
    let last = parts
        .pop()
        .filter(|k| !k.is_empty())
        .ok_or_else(|| format!("--set {text:?}: empty key"))?;
    let mut at = table;
    for part in parts {
        let entry = at
            .entry(part.to_owned())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        at = entry
            .as_table_mut()
            .ok_or_else(|| format!("--set {text:?}: `{part}` is not a table"))?;
    }
    at.insert(last.to_owned(), value);
    Ok(())
}

impl DriverConfig {
    /// Reads and validates `path`.
    pub fn load(path: &Path) -> Result<DriverConfig, DriverConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| DriverConfigError {
            file: file.clone(),
            problem: format!("cannot read: {e}"),
        })?;
        DriverConfig::parse(&file, &text)
    }

    /// Validates the text of a config file named `file` (for messages).
    pub fn parse(file: &str, text: &str) -> Result<DriverConfig, DriverConfigError> {
        DriverConfig::parse_with(file, text, &[])
    }

    /// Reads and validates `path` with `--set KEY=VALUE` overrides applied on top.
    pub fn load_with(path: &Path, overrides: &[String]) -> Result<DriverConfig, DriverConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| DriverConfigError {
            file: file.clone(),
            problem: format!("cannot read: {e}"),
        })?;
        DriverConfig::parse_with(&file, &text, overrides)
    }

    /// [`DriverConfig::parse`] with `KEY=VALUE` overrides (dotted keys, TOML values; a value
    /// that is no TOML value is taken as a string, so `can.bus=unix:/run/x` needs no quotes).
    pub fn parse_with(
        file: &str,
        text: &str,
        overrides: &[String],
    ) -> Result<DriverConfig, DriverConfigError> {
        let check = Checker { file };
        let raw = check.raw_config(text, overrides)?;
        let times = check.loop_times(&raw.loop_)?;
        let can = check.can_link(&raw.can)?;
        let odrive = check.odrive(&raw.odrive)?;
        check.watchdog_chain(&raw, &times, &odrive)?;
        let bus_budget = check.bus_budget(&times, &can, &odrive)?;
        let (left, right) = check.wiring(&raw.wheels, &odrive)?;
        let estimator = check.estimator(&raw, &left, &right)?;
        let rt_priority = match raw.rt.priority {
            Some(p) if !(1..=99).contains(&p) => {
                return Err(check.out_of_range("rt.priority", p, "1 <= value <= 99"))
            }
            p => p,
        };
        let w = &raw.wheels;
        let torque_per_amp_nm = check.positive("wheels.torque_per_amp_nm", w.torque_per_amp_nm)?;
        let i = &raw.imu;
        Ok(DriverConfig {
            file: file.to_owned(),
            robot_name: raw.robot_name.clone(),
            ipc_prefix: raw.ipc.prefix.clone(),
            ipc_root: raw.ipc.root_path.clone(),
            period_ns: times.period_ns,
            command_timeout_ns: times.command_timeout_ns,
            answer_wait_ns: times.answer_wait_ns,
            sensor_timeout_ns: times.sensor_timeout_ns,
            status_period_ns: times.status_period_ns,
            bus: can.bus,
            bitrate: can.bitrate,
            max_load_percent: can.max_load_percent,
            left,
            right,
            heartbeat_rate_ns: odrive.heartbeat_rate_ns,
            encoder_rate_ns: odrive.encoder_rate_ns,
            watchdog_timeout_ns: odrive.watchdog_timeout_ns,
            arm_timeout_ns: odrive.arm_timeout_ns,
            telemetry_rate_hz: odrive.telemetry_rate_hz,
            torque_limit_nm: odrive.torque_limit_nm,
            gear_ratio: w.gear_ratio,
            torque_per_amp_nm,
            imu_device_dir: i.device_dir.clone(),
            imu_buffer: i.buffer.clone(),
            imu_configure: i.configure,
            estimator,
            bus_budget,
            rt_priority,
            rt_cpu: raw.rt.cpu,
            rt_required: raw.rt.required,
        })
    }

    /// Motor torque for a daemon current on `wheel`: the wheel torque K_m·i (the robot's
    /// `k_m`, N·m/A at the wheel) through the gearbox, signed for the motor's mounting, and
    /// clamped to `odrive.torque_limit_nm`. A non-finite current gives zero.
    pub fn motor_torque_nm(&self, wheel: &WheelWiring, current_a: f64) -> f32 {
        let torque = wheel.motor_direction * self.torque_per_amp_nm * current_a / self.gear_ratio;
        if !torque.is_finite() {
            return 0.0;
        }
        torque.clamp(-self.torque_limit_nm, self.torque_limit_nm) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) const SHIPPED: &str = include_str!("../../../config/odrive.toml");

    fn with(replace: &str, by: &str) -> String {
        assert!(SHIPPED.contains(replace), "{replace}");
        SHIPPED.replacen(replace, by, 1)
    }

    /// Why the shipped config, as f.toml with `replace` replaced by `by`, is refused.
    fn refusal(replace: &str, by: &str) -> String {
        DriverConfig::parse("f.toml", &with(replace, by))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn the_shipped_config_loads_and_fits_its_bus() {
        let c = DriverConfig::parse("odrive.toml", SHIPPED).unwrap();
        assert!(
            c.bus_budget.load_percent() < 80.0,
            "{}",
            c.bus_budget.arithmetic()
        );
        assert_eq!(c.period_ns, 1_000_000);
    }

    #[test]
    fn a_slow_bus_is_refused_with_the_arithmetic() {
        let e = refusal("bitrate = 1000000", "bitrate = 250000");
        assert!(e.starts_with("f.toml: key `can.bitrate` = 250000"), "{e}");
        assert!(e.contains("Set_Input_Torque 2000/s × 95 bit"), "{e}");
        assert!(e.contains("encoder estimates 2000/s × 135 bit"), "{e}");
        assert!(e.contains("% of 250 kbit/s"), "{e}");
    }

    #[test]
    fn bad_values_name_the_key_value_and_range() {
        let e = refusal("left_node = 0", "left_node = 64");
        assert_eq!(
            e,
            "f.toml: key `odrive.left_node` = 64 is out of range; allowed 0 <= value <= 63 (six \
             bits of the CAN id)"
        );
        let e = refusal("right_motor_direction = -1", "right_motor_direction = 2");
        assert!(e.contains("`wheels.right_motor_direction` = 2"), "{e}");
        let e = refusal("\"+x\", \"+y\", \"+z\"", "\"+x\", \"+x\", \"+z\"");
        assert!(e.starts_with("f.toml: key `imu.axes` = "), "{e}");
        let e = refusal("[wheels]", "[wheels]\nspeed = 1");
        assert!(e.contains("unknown field `speed`"), "{e}");
    }

    #[test]
    fn overrides_replace_keys_and_unknown_ones_are_refused() {
        let c = DriverConfig::parse_with(
            "f.toml",
            SHIPPED,
            &[
                "can.bus=unix:/tmp/bus".to_owned(),
                "odrive.left_node=5".to_owned(),
            ],
        )
        .unwrap();
        assert_eq!(c.bus, BusAddress::Unix("/tmp/bus".into()));
        assert_eq!(c.left.node_id, 5);
        let e = DriverConfig::parse_with("f.toml", SHIPPED, &["odrive.nodes=3".to_owned()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `nodes`"), "{e}");
    }

    #[test]
    fn the_chain_must_be_ordered() {
        let e = refusal("heartbeat_rate_ms = 10", "heartbeat_rate_ms = 100");
        assert!(e.contains("heartbeat_rate_ms` = 100 is above"), "{e}");
    }

    #[test]
    fn torque_follows_direction_gear_and_limit() {
        let c = DriverConfig::parse("odrive.toml", SHIPPED).unwrap();
        let t = c.motor_torque_nm(&c.left, 1.0);
        assert!((f64::from(t) - c.torque_per_amp_nm / c.gear_ratio).abs() < 1e-6);
        assert_eq!(c.motor_torque_nm(&c.right, 1.0), -t);
        assert_eq!(
            c.motor_torque_nm(&c.left, 1e9) as f64,
            c.torque_limit_nm as f32 as f64
        );
        assert_eq!(c.motor_torque_nm(&c.left, f64::NAN), 0.0);
    }
}
