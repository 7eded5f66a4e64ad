//! Scenario files (config/scenarios/*.toml): what to simulate, for how long, against what
//! disturbance. Every key is documented in the shipped files and in config/scenarios/README.md.
//!
//! The file is read with the control crate's [`TableReader`], so a scenario error reads like a
//! robot or gains error: file, key, value and allowed range, and a misspelt key is refused.
//! `TableReader` has no optional sub-tables, optional integers or arrays of tables, so the
//! document is first normalized: absent optional sections and integers get their defaults
//! written in, and the `[[disturbance]]` array becomes a table keyed "0", "1", … (errors name
//! the first pulse `disturbance.0`).

use std::path::Path;

use balance_control::config::{read_file, Allowed, ConfigError, ConfigErrorKind, TableReader};
use balance_control::model::State;
use balance_control::reference::ReferencePlan;
use balance_control::shaping::{AxisLimits, ShapingLimits};
use balance_control::{RobotParams, Trajectory};

use crate::plant::{
    PlantBuildError, PlantConfig, Pulse, SensorNoise, SimulatedPlant, Support, MAX_DELAY_PERIODS,
};

/// Default control period, s (the daemon's 1 kHz loop).
pub const DEFAULT_CONTROL_PERIOD_S: f64 = 0.001;
/// Default RK4 substep, s: ten per default period keeps RK4's error far below the noise.
pub const DEFAULT_SUBSTEP_S: f64 = 0.0001;
/// The longest scenario, s.
pub const MAX_DURATION_S: f64 = 600.0;
/// The most control steps a scenario may take. Every step is kept in memory (about 100 bytes
/// per record), so this bounds a run to some 100 MB per controller (600 s at 1 kHz is 600 000).
pub const MAX_STEPS: u64 = 1_000_000;
/// The most `[[disturbance]]` pulses a scenario may list.
pub const MAX_PULSES: usize = 16;

/// The `[plant]` keys, in the order of [`RobotParams::named_values`]: `<key>_scale` multiplies
/// that true parameter.
pub const SCALE_KEYS: [&str; 13] = [
    "m_b_scale",
    "m_w_scale",
    "r_scale",
    "l_scale",
    "d_scale",
    "i1_scale",
    "i2_scale",
    "i3_scale",
    "j_scale",
    "k_scale",
    "k_m_scale",
    "c_alpha_scale",
    "g_scale",
];

/// The `[plant]` multipliers' range: wide enough for any study, narrow enough that an
/// absolute value typed by mistake (m_b_scale = 13 for 1.3) is usually caught.
pub const SCALE_RANGE: Allowed = Allowed::Inclusive(0.01, 10.0);

/// The table keys a `[[disturbance]]` pulse is re-keyed under (TableReader needs `'static`).
const PULSE_KEYS: [&str; MAX_PULSES] = [
    "0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "10", "11", "12", "13", "14", "15",
];

const STATE_KEYS: [&str; 6] = ["x", "x_dot", "theta", "theta_dot", "psi", "psi_dot"];

const NOISE_KEYS: [&str; 7] = ["x", "x_dot", "theta", "theta_dot", "psi", "psi_dot", "seed"];

const TOP_KEYS: [&str; 10] = [
    "duration_s",
    "control_period_s",
    "substep_s",
    "delay_periods",
    "initial",
    "reference",
    "limits",
    "plant",
    "disturbance",
    "noise",
];

/// The `[limits]` keys: the daemon's `limits.*` names for the limits it shapes every
/// reference to.
const LIMIT_KEYS: [&str; 6] = [
    "x_min_m",
    "x_max_m",
    "speed_max_m_s",
    "accel_max_m_s2",
    "yaw_rate_max_rad_s",
    "yaw_accel_max_rad_s2",
];

const TRAJECTORY_KEYS: [&str; 11] = [
    "kind",
    "value",
    "initial",
    "final",
    "at_s",
    "rate_per_s",
    "start_s",
    "offset",
    "amplitude",
    "frequency_hz",
    "phase_rad",
];

/// How finely the plant is integrated (`--plant-accuracy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PlantAccuracy {
    /// RK4 in the scenario's `substep_s`: the runs the daemon in lockstep reproduces bit for
    /// bit, and the default everywhere.
    #[default]
    Reference,
    /// One RK4 step per control period (the substep is the period): about ten times less
    /// plant arithmetic at the default 0.1 ms substep. Its error against the reference is in
    /// bench/README.md; only ever used when asked for.
    Fast,
}

impl PlantAccuracy {
    /// Every accuracy and its name: the one list the CLI and the docs are built from.
    pub const NAMED: [(&'static str, PlantAccuracy); 2] = [
        ("reference", PlantAccuracy::Reference),
        ("fast", PlantAccuracy::Fast),
    ];

    pub fn name(self) -> &'static str {
        match self {
            PlantAccuracy::Reference => "reference",
            PlantAccuracy::Fast => "fast",
        }
    }

    pub fn from_name(name: &str) -> Option<PlantAccuracy> {
        Self::NAMED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, a)| *a)
    }
}

/// A validated scenario. Times are integer nanoseconds, the unit every loop steps in.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// The file it came from, for messages.
    pub file: String,
    /// Length of the run, ns; a whole multiple of `period_ns`.
    pub duration_ns: u64,
    /// Control period, ns; a whole multiple of `substep_ns`.
    pub period_ns: u64,
    /// RK4 substep, ns.
    pub substep_ns: u64,
    /// True state at t = 0 [x, ẋ, θ, θ̇, ψ, ψ̇].
    pub initial: State,
    /// What the controller is asked to follow, before shaping.
    pub reference: ReferencePlan,
    /// What the reference is shaped to, as the daemon shapes it (`[limits]`, the daemon's
    /// defaults when absent), so that a lockstep run and this simulator agree.
    pub shaping: ShapingLimits,
    /// Multipliers of the true robot's parameters, in [`RobotParams::named_values`] order.
    pub plant_scales: [f64; 13],
    /// External force pulses, in file order.
    pub disturbances: Vec<Pulse>,
    pub noise: SensorNoise,
    /// Whole control periods of computation delay.
    pub delay_periods: usize,
}

impl Scenario {
    /// Read and validate a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ConfigError> {
        Scenario::parse(&path.display().to_string(), &read_file(path)?)
    }

    /// Validate the contents `text` of scenario file `file`.
    pub fn parse(file: &str, text: &str) -> Result<Scenario, ConfigError> {
        let normalized = normalize(file, text)?;
        let mut reader = TableReader::parse(file, &normalized)?;
        // Each table is checked for unknown keys before any is read, so that a misspelt key
        // is reported as unknown rather than as the right key missing.
        reader.expect_only(&TOP_KEYS)?;
        let timing = read_timing(&mut reader)?;
        let initial = read_initial(&mut reader)?;
        let reference = read_reference(&mut reader)?;
        let shaping = read_limits(&mut reader)?;
        let plant_scales = read_plant_scales(&mut reader)?;
        let disturbances = read_disturbances(&mut reader)?;
        let noise = read_noise(&mut reader)?;
        reader.finish()?;

        Ok(Scenario {
            file: file.to_string(),
            duration_ns: timing.duration_ns,
            period_ns: timing.period_ns,
            substep_ns: timing.substep_ns,
            initial,
            reference,
            shaping,
            plant_scales,
            disturbances,
            noise,
            delay_periods: timing.delay_periods,
        })
    }

    /// This scenario integrated at `accuracy`: unchanged for the reference, the substep set
    /// to the control period for fast.
    pub fn with_accuracy(mut self, accuracy: PlantAccuracy) -> Scenario {
        if accuracy == PlantAccuracy::Fast {
            self.substep_ns = self.period_ns;
        }
        self
    }

    /// Number of control steps (and of trajectory rows): duration / period.
    pub fn steps(&self) -> u64 {
        self.duration_ns / self.period_ns
    }

    /// The true robot: `nominal` with each `[plant]` multiplier applied to its own parameter
    /// only (m_w_scale does not change j or k, which the robot file gives independently).
    pub fn true_robot(&self, nominal: &RobotParams) -> RobotParams {
        let s = &self.plant_scales;
        RobotParams {
            m_b: nominal.m_b * s[0],
            m_w: nominal.m_w * s[1],
            r: nominal.r * s[2],
            l: nominal.l * s[3],
            d: nominal.d * s[4],
            i1: nominal.i1 * s[5],
            i2: nominal.i2 * s[6],
            i3: nominal.i3 * s[7],
            j: nominal.j * s[8],
            k: nominal.k * s[9],
            k_m: nominal.k_m * s[10],
            c_alpha: nominal.c_alpha * s[11],
            g: nominal.g * s[12],
        }
    }

    /// The plant this scenario describes around the `nominal` robot.
    pub fn plant_config(&self, nominal: &RobotParams) -> PlantConfig {
        PlantConfig {
            robot: self.true_robot(nominal),
            initial: self.initial,
            period_ns: self.period_ns,
            substep_ns: self.substep_ns,
            disturbances: self.disturbances.clone(),
            noise: self.noise,
            delay_periods: self.delay_periods,
            support: Support::OnGround,
            reversed_wheel: None,
        }
    }

    /// Build the plant this scenario describes around the `nominal` robot.
    pub fn plant(&self, nominal: &RobotParams) -> Result<SimulatedPlant, PlantBuildError> {
        SimulatedPlant::new(self.plant_config(nominal))
    }

    /// When the first pulse starts, ns (the start of the disturbance metrics' window).
    pub fn first_disturbance_ns(&self) -> Option<u64> {
        self.disturbances.iter().map(|p| p.start_ns).min()
    }
}

/// Seconds (already range-checked: finite, ≥ 0, bounded) to the nearest nanosecond.
fn ns(seconds: f64) -> u64 {
    (seconds * 1e9).round() as u64
}

fn read_trajectory(
    parent: &mut TableReader<'_>,
    key: &'static str,
) -> Result<Trajectory, ConfigError> {
    let mut table = parent.table(key)?;
    // The union of every kind's keys: a misspelt one is unknown; a real key of another kind
    // is left for `finish`, which lists this kind's keys.
    table.expect_only(&TRAJECTORY_KEYS)?;
    let f = Allowed::Finite;
    let times = Allowed::Inclusive(0.0, MAX_DURATION_S);
    let trajectory = match table.choice("kind", &["hold", "step", "ramp", "sine"])? {
        "hold" => Trajectory::Hold {
            value: table.f64("value", f)?,
        },
        "step" => Trajectory::Step {
            initial: table.f64("initial", f)?,
            final_value: table.f64("final", f)?,
            at_s: table.f64("at_s", times)?,
        },
        "ramp" => Trajectory::Ramp {
            initial: table.f64("initial", f)?,
            rate_per_s: table.f64("rate_per_s", f)?,
            start_s: table.f64("start_s", times)?,
        },
        _ => Trajectory::Sine {
            offset: table.f64("offset", f)?,
            amplitude: table.f64("amplitude", f)?,
            // Beyond the control rate's Nyquist limit a sine reference is aliased nonsense;
            // 100 Hz is far above anything the robot can follow and far below 500 Hz.
            frequency_hz: table.f64("frequency_hz", Allowed::Inclusive(0.0, 100.0))?,
            phase_rad: table.f64("phase_rad", f)?,
        },
    };
    table.finish()?;
    Ok(trajectory)
}

/// The scenario's clock: its length, control period, RK4 substep and delay.
struct Timing {
    duration_ns: u64,
    period_ns: u64,
    substep_ns: u64,
    delay_periods: usize,
}

/// The top-level keys, each period a whole multiple of the next shorter one.
fn read_timing(reader: &mut TableReader<'_>) -> Result<Timing, ConfigError> {
    let duration_s = reader.f64("duration_s", Allowed::Inclusive(1e-6, MAX_DURATION_S))?;
    let period_s = reader.f64_or(
        "control_period_s",
        DEFAULT_CONTROL_PERIOD_S,
        Allowed::Inclusive(1e-6, 1.0),
    )?;
    let substep_s = reader.f64_or(
        "substep_s",
        DEFAULT_SUBSTEP_S,
        Allowed::Inclusive(1e-7, 1.0),
    )?;
    let delay_periods = reader.usize_in("delay_periods", 0, MAX_DELAY_PERIODS)?;
    let (duration_ns, period_ns, substep_ns) = (ns(duration_s), ns(period_s), ns(substep_s));
    if !period_ns.is_multiple_of(substep_ns) {
        return Err(reader.error(ConfigErrorKind::OutOfRange {
            key: "control_period_s".to_string(),
            value: format!("{period_s}"),
            allowed: format!("a whole multiple of substep_s = {substep_s}"),
        }));
    }
    if !duration_ns.is_multiple_of(period_ns) {
        return Err(reader.error(ConfigErrorKind::OutOfRange {
            key: "duration_s".to_string(),
            value: format!("{duration_s}"),
            allowed: format!("a whole multiple of control_period_s = {period_s}"),
        }));
    }

    if duration_ns / period_ns > MAX_STEPS {
        return Err(reader.error(ConfigErrorKind::OutOfRange {
            key: "duration_s".to_string(),
            value: format!("{duration_s}"),
            allowed: format!(
                "at most {MAX_STEPS} control periods of control_period_s = {period_s}"
            ),
        }));
    }
    Ok(Timing {
        duration_ns,
        period_ns,
        substep_ns,
        delay_periods,
    })
}

fn read_initial(reader: &mut TableReader<'_>) -> Result<State, ConfigError> {
    let mut initial_section = reader.table("initial")?;
    initial_section.expect_only(&STATE_KEYS)?;
    let mut initial = [0.0; 6];
    for (value, key) in initial.iter_mut().zip(STATE_KEYS) {
        let allowed = if key == "theta" {
            // Beyond ±π/2 the body lies on the ground: the run would count as a fall at t = 0.
            Allowed::Exclusive(-core::f64::consts::FRAC_PI_2, core::f64::consts::FRAC_PI_2)
        } else {
            Allowed::Finite
        };
        *value = initial_section.f64_or(key, 0.0, allowed)?;
    }
    initial_section.finish()?;
    Ok(initial)
}

fn read_reference(reader: &mut TableReader<'_>) -> Result<ReferencePlan, ConfigError> {
    let mut reference_section = reader.table("reference")?;
    reference_section.expect_only(&["x", "theta_d", "psi"])?;
    let x = read_trajectory(&mut reference_section, "x")?;
    // The laws are designed about upright; a desired lean beyond 0.5 rad is outside the
    // region where the linearized surface design means anything.
    let theta_d = reference_section.f64_or("theta_d", 0.0, Allowed::Inclusive(-0.5, 0.5))?;
    let psi = read_trajectory(&mut reference_section, "psi")?;
    reference_section.finish()?;
    Ok(ReferencePlan { x, theta_d, psi })
}

fn read_plant_scales(reader: &mut TableReader<'_>) -> Result<[f64; 13], ConfigError> {
    let mut plant_section = reader.table("plant")?;
    plant_section.expect_only(&SCALE_KEYS)?;
    let mut plant_scales = [1.0; 13];
    for (scale, key) in plant_scales.iter_mut().zip(SCALE_KEYS) {
        *scale = plant_section.f64_or(key, 1.0, SCALE_RANGE)?;
    }
    plant_section.finish()?;
    Ok(plant_scales)
}

/// The `[[disturbance]]` pulses, in file order (`normalize` re-keyed them under
/// `PULSE_KEYS`).
fn read_disturbances(reader: &mut TableReader<'_>) -> Result<Vec<Pulse>, ConfigError> {
    let mut disturbance_section = reader.table("disturbance")?;
    let mut disturbances = Vec::new();
    for key in PULSE_KEYS {
        if !disturbance_section.has(key) {
            break;
        }
        let mut pulse = disturbance_section.table(key)?;
        pulse.expect_only(&["start_s", "end_s", "force"])?;
        let start_s = pulse.f64("start_s", Allowed::Inclusive(0.0, MAX_DURATION_S))?;
        let end_s = pulse.f64("end_s", Allowed::Inclusive(0.0, MAX_DURATION_S))?;
        if end_s <= start_s {
            return Err(pulse.error(ConfigErrorKind::OutOfRange {
                key: pulse.key_path("end_s"),
                value: format!("{end_s}"),
                allowed: format!("> start_s = {start_s}"),
            }));
        }
        let force = pulse.f64_array::<3>("force", Allowed::Finite)?;
        pulse.finish()?;
        disturbances.push(Pulse {
            start_ns: ns(start_s),
            end_ns: ns(end_s),
            force,
        });
    }
    disturbance_section.finish()?;
    Ok(disturbances)
}

fn read_noise(reader: &mut TableReader<'_>) -> Result<SensorNoise, ConfigError> {
    let mut noise_section = reader.table("noise")?;
    noise_section.expect_only(&NOISE_KEYS)?;
    let mut std = [0.0; 6];
    for (value, key) in std.iter_mut().zip(STATE_KEYS) {
        *value = noise_section.f64_or(key, 0.0, Allowed::NonNegative)?;
    }
    // TOML integers are i64, so that is the widest seed a file can hold.
    let seed = noise_section.usize_in("seed", 0, i64::MAX as usize)? as u64;
    noise_section.finish()?;
    Ok(SensorNoise { std, seed })
}

/// `[limits]`: the daemon's shaping limits, each defaulting to the daemon's own default
/// (`ShapingLimits::DEFAULT`, defined once in balance-control). The heading's range is the
/// daemon's fixed ±1e6 rad, not a key.
fn read_limits(reader: &mut TableReader<'_>) -> Result<ShapingLimits, ConfigError> {
    let defaults = ShapingLimits::DEFAULT;
    let mut section = reader.table("limits")?;
    section.expect_only(&LIMIT_KEYS)?;
    let x_min = section.f64_or("x_min_m", defaults.x.min, Allowed::Finite)?;
    let x_max = section.f64_or("x_max_m", defaults.x.max, Allowed::Finite)?;
    if x_max <= x_min {
        return Err(section.error(ConfigErrorKind::OutOfRange {
            key: section.key_path("x_max_m"),
            value: format!("{x_max}"),
            allowed: format!("> x_min_m = {x_min}"),
        }));
    }
    let x = AxisLimits {
        min: x_min,
        max: x_max,
        rate_max: section.f64_or("speed_max_m_s", defaults.x.rate_max, Allowed::Positive)?,
        accel_max: section.f64_or("accel_max_m_s2", defaults.x.accel_max, Allowed::Positive)?,
    };
    let psi = AxisLimits {
        rate_max: section.f64_or(
            "yaw_rate_max_rad_s",
            defaults.psi.rate_max,
            Allowed::Positive,
        )?,
        accel_max: section.f64_or(
            "yaw_accel_max_rad_s2",
            defaults.psi.accel_max,
            Allowed::Positive,
        )?,
        ..defaults.psi
    };
    section.finish()?;
    Ok(ShapingLimits { x, psi })
}

/// Write the defaults of optional sections and integers into the document and turn the
/// `[[disturbance]]` array into a table, so that [`TableReader`] can read every key as present
/// (and list every key in an unknown-key error).
fn normalize(file: &str, text: &str) -> Result<String, ConfigError> {
    let error = |kind| ConfigError {
        file: file.to_string(),
        kind,
    };
    let mut doc: toml::Table = text.parse().map_err(|err: toml::de::Error| {
        // One line, "line L, column C: what", rather than toml's multi-line snippet, so that
        // every error of the simulator is a single line on stderr.
        let what = err.message().trim();
        let message = match err.span().and_then(|span| text.get(..span.start)) {
            Some(before) => {
                let line = before.matches('\n').count() + 1;
                let line_start = before.rfind('\n').map_or(0, |i| i + 1);
                let column = before[line_start..].chars().count() + 1;
                format!("line {line}, column {column}: {what}")
            }
            None => what.to_string(),
        };
        error(ConfigErrorKind::Syntax { message })
    })?;

    let mut pulses = toml::Table::new();
    match doc.remove("disturbance") {
        None => {}
        Some(toml::Value::Array(items)) => {
            if items.len() > MAX_PULSES {
                return Err(error(ConfigErrorKind::OutOfRange {
                    key: "disturbance".to_string(),
                    value: format!("{} pulses", items.len()),
                    allowed: format!("at most {MAX_PULSES} [[disturbance]] pulses"),
                }));
            }
            for (i, item) in items.into_iter().enumerate() {
                match item {
                    toml::Value::Table(pulse) => {
                        pulses.insert(PULSE_KEYS[i].to_string(), toml::Value::Table(pulse));
                    }
                    other => {
                        return Err(error(ConfigErrorKind::WrongType {
                            key: format!("disturbance.{i}"),
                            value: other.to_string(),
                            expected: "a table".to_string(),
                        }))
                    }
                }
            }
        }
        Some(other) => {
            return Err(error(ConfigErrorKind::WrongType {
                key: "disturbance".to_string(),
                value: other.to_string(),
                expected: "an array of tables, written [[disturbance]]".to_string(),
            }))
        }
    }
    doc.insert("disturbance".to_string(), toml::Value::Table(pulses));

    for section in ["initial", "reference", "limits", "plant", "noise"] {
        doc.entry(section)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
    }
    doc.entry("delay_periods")
        .or_insert(toml::Value::Integer(0));
    if let Some(toml::Value::Table(noise)) = doc.get_mut("noise") {
        noise.entry("seed").or_insert(toml::Value::Integer(0));
    }
    if let Some(toml::Value::Table(reference)) = doc.get_mut("reference") {
        for key in ["x", "psi"] {
            reference.entry(key).or_insert_with(|| {
                let mut hold = toml::Table::new();
                hold.insert("kind".to_string(), toml::Value::String("hold".to_string()));
                hold.insert("value".to_string(), toml::Value::Float(0.0));
                toml::Value::Table(hold)
            });
        }
    }
    Ok(doc.to_string())
}

/// The scenario text this module's tests share with the integration tests'.
#[cfg(test)]
#[path = "../tests/scenario_toml/mod.rs"]
mod scenario_toml;

#[cfg(test)]
mod tests {
    use super::scenario_toml::{Push, ScenarioToml};
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ConfigError> {
        Scenario::parse("s.toml", text)
    }

    #[test]
    fn scale_keys_follow_the_robot_parameter_order() {
        let nominal = RobotParams::default();
        for (i, (key, value)) in nominal.named_values().into_iter().enumerate() {
            assert_eq!(SCALE_KEYS[i], format!("{key}_scale"));
            let mut scenario = parse("duration_s = 1.0").unwrap();
            scenario.plant_scales[i] = 2.0;
            let scaled = scenario.true_robot(&nominal).named_values();
            for (j, (_, v)) in scaled.into_iter().enumerate() {
                let expected = if i == j {
                    2.0 * value
                } else {
                    nominal.named_values()[j].1
                };
                assert_eq!(v, expected, "{key} scaled, {j} checked");
            }
        }
    }

    #[test]
    fn a_minimal_file_takes_every_default() {
        let s = parse("duration_s = 2.0").unwrap();
        assert_eq!(s.duration_ns, 2_000_000_000);
        assert_eq!(s.period_ns, 1_000_000);
        assert_eq!(s.substep_ns, 100_000);
        assert_eq!(s.steps(), 2000);
        assert_eq!(s.initial, [0.0; 6]);
        assert_eq!(s.reference, ReferencePlan::HOLD_ORIGIN);
        assert_eq!(s.plant_scales, [1.0; 13]);
        assert!(s.disturbances.is_empty());
        assert_eq!(s.noise, SensorNoise::NONE);
        assert_eq!(s.delay_periods, 0);
        assert_eq!(s.shaping, ShapingLimits::DEFAULT);
    }

    #[test]
    fn limits_take_the_daemons_names_and_defaults() {
        let s = parse(
            "duration_s = 1\n[limits]\nspeed_max_m_s = 0.5\naccel_max_m_s2 = 0.25\n\
             yaw_accel_max_rad_s2 = 2\nx_max_m = 3",
        )
        .unwrap();
        let expected = ShapingLimits {
            x: AxisLimits {
                max: 3.0,
                rate_max: 0.5,
                accel_max: 0.25,
                ..ShapingLimits::DEFAULT.x
            },
            psi: AxisLimits {
                accel_max: 2.0,
                ..ShapingLimits::DEFAULT.psi
            },
        };
        assert_eq!(s.shaping, expected);
        for (text, says) in [
            (
                "[limits]\nx_min_m = 2\nx_max_m = 1",
                "limits.x_max_m` = 1 is out of range; allowed > x_min_m = 2",
            ),
            ("[limits]\naccel_max_m_s2 = 0", "limits.accel_max_m_s2"),
            (
                "[limits]\nheading_max = 1",
                "unknown key `limits.heading_max`",
            ),
        ] {
            let err = parse(&format!("duration_s = 1\n{text}"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(says), "{text}: {err}");
        }
    }

    #[test]
    fn every_section_is_read() {
        let s = parse(
            &ScenarioToml {
                top_level: "control_period_s = 0.002\nsubstep_s = 0.0005\ndelay_periods = 2",
                initial: "theta = 0.05",
                step_at_s: 0.5,
                reference: "theta_d = 0.01",
                second_push: Some(Push {
                    start_s: 2.0,
                    end_s: 2.1,
                    force: [0.0, 0.0, 1.0],
                }),
                noise: "theta = 1e-3\nseed = 42",
            }
            .text(),
        )
        .unwrap();
        assert_eq!(
            (s.period_ns, s.substep_ns, s.delay_periods),
            (2_000_000, 500_000, 2)
        );
        assert_eq!(s.initial[2], 0.05);
        assert_eq!(
            s.reference.x,
            Trajectory::Step {
                initial: 0.0,
                final_value: 1.0,
                at_s: 0.5
            }
        );
        assert_eq!(s.reference.theta_d, 0.01);
        assert_eq!(s.plant_scales[0], 1.3);
        assert_eq!(s.disturbances.len(), 2);
        assert_eq!(s.disturbances[0].start_ns, 1_000_000_000);
        assert_eq!(s.disturbances[1].force, [0.0, 0.0, 1.0]);
        assert_eq!(s.noise.seed, 42);
        assert_eq!(s.noise.std[2], 1e-3);
    }

    #[test]
    fn errors_name_the_key_the_value_and_the_range() {
        let cases = [
            ("duration_s = 1\nfoo = 2", "unknown key `foo`"),
            ("duration_s = -1", "key `duration_s` = -1 is out of range"),
            (
                "duration_s = 1\nsubstep_s = 0.0003",
                "key `control_period_s` = 0.001 is out of range; allowed a whole multiple of substep_s = 0.0003",
            ),
            (
                "duration_s = 1.0005",
                "key `duration_s` = 1.0005 is out of range; allowed a whole multiple",
            ),
            (
                "duration_s = 1\n[noise]\ntheta = -1",
                "key `noise.theta` = -1 is out of range; allowed finite and >= 0",
            ),
            (
                "duration_s = 1\n[[disturbance]]\nstart_s = 2\nend_s = 1\nforce = [0,0,0]",
                "key `disturbance.0.end_s` = 1 is out of range; allowed > start_s = 2",
            ),
            (
                "duration_s = 1\n[reference]\nx = { kind = \"jump\" }",
                "key `reference.x.kind` = \"jump\" is out of range; allowed one of hold, step, ramp, sine",
            ),
            (
                "duration_s = 1\n[reference]\nx = { kind = \"hold\", value = 1, final = 2 }",
                "unknown key `reference.x.final`; allowed keys: kind, value",
            ),
            ("duration_s = 1\ndelay_periods = 1.5", "`delay_periods` = 1.5 has the wrong type"),
            ("duration_s = 1\n[plant]\nm_b_scale = 13", "allowed 0.01 <= value <= 10"),
            ("duration_s = 1\ndisturbance = 3", "an array of tables"),
            (
                "duration_s = 600\ncontrol_period_s = 0.0001\nsubstep_s = 0.0001",
                "allowed at most 1000000 control periods",
            ),
            (
                "duration_s = 1\nx = [",
                "invalid TOML: line 2, column 6: unclosed array, expected `]`",
            ),
        ];
        for (text, expected) in cases {
            let message = parse(text).unwrap_err().to_string();
            assert!(message.starts_with("s.toml: "), "{message}");
            assert!(message.contains(expected), "{text:?}: {message}");
        }
        let misspelt = parse("duraton = 1").unwrap_err().to_string();
        assert!(misspelt.contains("unknown key `duraton`"), "{misspelt}");
        let unknown = parse("duration_s = 1\nnoize = 1").unwrap_err().to_string();
        for key in [
            "noise",
            "plant",
            "delay_periods",
            "disturbance",
            "reference",
        ] {
            assert!(unknown.contains(key), "{unknown}");
        }
    }
}
