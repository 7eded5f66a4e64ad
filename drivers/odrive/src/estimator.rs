//! The state the daemon needs, `[x, x_dot, theta, theta_dot, psi, psi_dot]` (m, m/s, rad,
//! rad/s, rad, rad/s), from the two ODrive encoders and the IMU, in the README's conventions:
//! body x forward, y left, z up; θ pitch positive leaning forward (about +y, taking body z
//! towards +x); ψ yaw counter-clockwise seen from above (about +z).
//!
//! **Orientation.** The body is `R = R_z(ψ) R_y(θ)`: a two-wheeled robot on the ground has no
//! roll. Its angular velocity in body axes is then
//! `ω = R^T (ψ̇ ẑ + θ̇ R_z ŷ) = (−ψ̇ sin θ, θ̇, ψ̇ cos θ)` (eq. E1), so θ̇ = ω_y exactly and
//! `ψ̇ = ω_z cos θ − ω_x sin θ` (eq. E2), whatever the pitch.
//!
//! **Pitch: a one-axis complementary filter.** θ integrates the gyro's ω_y and is pulled
//! towards the accelerometer's `θ_acc = atan2(−f_x, f_z)` with time constant τ
//! (`complementary_tau_s`): the gyro is trusted above 1/(2πτ), the accelerometer below. This is
//! what most balancing robots use, it has one tuning number with a unit, and pitch is the only
//! angle the accelerometer can correct here (yaw comes from the wheels). Mahony or Madgwick
//! (the `ahrs` crate) estimate a full quaternion with roll, which this robot does not have,
//! allocate nothing but add a dependency and two gains without a time-constant meaning.
//!
//! **The accelerometer measures specific force** `f = a − g⃗`; at rest tilted by θ,
//! `f_body = (−g sin θ, 0, g cos θ)`. On a balancing robot `a` is not small: the IMU at height
//! h above the axle accelerates with the axle (ẍ) and swings about it (h θ̈, h θ̇²). In body
//! axes, with the heading's centripetal term,
//! `a_x = ẍ cos θ + h θ̈ − h ψ̇² sin θ cos θ`, `a_z = ẍ sin θ − h θ̇² − h ψ̇² sin² θ` (eq. E3),
//! which the filter subtracts before the `atan2`. ẍ is the derivative of the wheel-based ẋ
//! (`r (φ̈_L + φ̈_R)/2 + r θ̈`) and θ̈ that of the gyro rate, each through a first-order
//! low-pass (`derivative_cutoff_hz`, 10 Hz: ODrive's velocity estimate is noisy, and its
//! derivative is the noisiest term). That low-pass delays the correction by about 16 ms, so the
//! accelerometer and the pitch it is compared with go through the same low-pass, and the
//! innovation is `θ_acc(LPF f − a) − LPF θ`: every term in it has the same lag, which the
//! complementary loop (τ = 0.5 s) does not notice. Measured on the synthetic trajectory of the
//! tests, this lag matching takes the pitch error from 2.1 to 0.48 mrad RMS. What the
//! correction cannot explain (a bump, a wheel slipping) shows as `|‖f‖ − g|`, and the
//! accelerometer's weight falls linearly from 1 at `accel_gate_full_m_s2` to 0 at
//! `accel_gate_zero_m_s2`.
//!
//! **Position and heading from the encoders** (README, "The encoder formulas"): each wheel's
//! angle relative to the body `φ = direction · pos_turns · 2π / gear_ratio`, then
//! `x = r (φ_L + φ_R)/2 + r θ`, `ẋ = r (φ̇_L + φ̇_R)/2 + r θ̇`, `ψ = r (φ_R − φ_L)/d`; x and ψ are
//! zero at the first encoder reading. ψ̇ is the gyro's (eq. E2): it does not slip. The wheels'
//! `ψ̇ = r (φ̇_R − φ̇_L)/d` is there too ([`Estimator::wheel_yaw_rate`]): bring-up, with the
//! robot on a stand, judges what the wheels did, and there the body, and its gyro, do not turn.
//!
//! Setup validates ([`EstimatorParams::validate`]) and may fail; after that nothing fails and
//! nothing allocates: the state is a fixed set of `f64`s, and a sample the filter cannot use (a
//! timestamp that does not advance, a gap) is counted in [`EstimatorStats`].

use crate::iio::ImuSample;
use core::f64::consts::{PI, TAU};
use std::fmt;

/// Standard gravity, m/s² (the default of `gravity_m_s2`).
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;

/// Why a configuration value was refused: the key, the value as written and what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigFieldError {
    pub key: &'static str,
    pub value: String,
    pub allowed: String,
}

impl fmt::Display for ConfigFieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} = {}: allowed {}", self.key, self.value, self.allowed)
    }
}

impl std::error::Error for ConfigFieldError {}

/// One numeric key and its range: the single definition from which the check and the error
/// text both follow.
struct Bound {
    key: &'static str,
    unit: &'static str,
    /// Exclusive lower bound when `min_open`, else inclusive.
    min: f64,
    min_open: bool,
    max: f64,
}

impl Bound {
    const fn new(
        key: &'static str,
        unit: &'static str,
        min: f64,
        min_open: bool,
        max: f64,
    ) -> Self {
        Self {
            key,
            unit,
            min,
            min_open,
            max,
        }
    }

    fn allowed(&self) -> String {
        let op = if self.min_open { ">" } else { ">=" };
        format!(
            "finite, {op} {} and <= {} {}",
            self.min, self.max, self.unit
        )
    }

    fn check(&self, v: f64) -> Result<f64, ConfigFieldError> {
        let above = if self.min_open {
            v > self.min
        } else {
            v >= self.min
        };
        if v.is_finite() && above && v <= self.max {
            Ok(v)
        } else {
            Err(ConfigFieldError {
                key: self.key,
                value: format!("{v}"),
                allowed: self.allowed(),
            })
        }
    }
}

// The ranges refuse what cannot be right (a radius in mm typed as m, a negative time constant),
// not what is merely unusual. The IMU may sit at the axle or below it, so its height may be 0
// or negative.
const IMU_HEIGHT: Bound = Bound::new("imu_height_m", "m", -2.0, false, 2.0);
const WHEEL_RADIUS: Bound = Bound::new("wheel_radius_m", "m", 0.0, true, 1.0);
const TRACK: Bound = Bound::new("track_m", "m", 0.0, true, 3.0);
const GEAR_RATIO: Bound = Bound::new(
    "gear_ratio",
    "motor turns per wheel turn",
    0.0,
    true,
    1000.0,
);
const TAU_S: Bound = Bound::new("complementary_tau_s", "s", 0.0, true, 100.0);
const CUTOFF: Bound = Bound::new("derivative_cutoff_hz", "Hz", 0.0, true, 1000.0);
const GATE_FULL: Bound = Bound::new("accel_gate_full_m_s2", "m/s²", 0.0, false, 100.0);
const GATE_ZERO: Bound = Bound::new("accel_gate_zero_m_s2", "m/s²", 0.0, true, 100.0);
const GRAVITY: Bound = Bound::new("gravity_m_s2", "m/s²", 9.7, false, 9.9);
const MAX_GAP: Bound = Bound::new("max_gap_s", "s", 0.0, true, 1.0);
const CAL_S: Bound = Bound::new("calibration_s", "s", 0.0, true, 60.0);
const CAL_GYRO_STD: Bound = Bound::new("calibration_max_gyro_std_rad_s", "rad/s", 0.0, true, 1.0);
const CAL_ACCEL_STD: Bound = Bound::new("calibration_max_accel_std_m_s2", "m/s²", 0.0, true, 10.0);
const CAL_NORM: Bound = Bound::new(
    "calibration_max_accel_norm_error_m_s2",
    "m/s²",
    0.0,
    true,
    10.0,
);
const CAL_BIAS: Bound = Bound::new("calibration_max_gyro_bias_rad_s", "rad/s", 0.0, true, 10.0);

fn direction(key: &'static str, v: f64) -> Result<f64, ConfigFieldError> {
    if v == 1.0 || v == -1.0 {
        Ok(v)
    } else {
        Err(ConfigFieldError {
            key,
            value: format!("{v}"),
            allowed: "1 or -1 (-1 for a motor whose positive turn rolls its wheel backwards)"
                .to_owned(),
        })
    }
}

/// Filter and calibration settings, with defaults for a 1 kHz IMU on a small robot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TuningParams {
    /// Complementary filter time constant τ, s: below 1/(2πτ) the accelerometer wins. 0.5 s
    /// lets a 0.02 rad/s residual bias cost 10 mrad and keeps a 1.5 Hz sway's residual
    /// acceleration error attenuated by 5.
    pub complementary_tau_s: f64,
    /// Cut-off of the low-pass before differentiating ẋ and θ̇ for eq. E3 (and of the
    /// lag-matched accelerometer and pitch), Hz.
    pub derivative_cutoff_hz: f64,
    /// The accelerometer has full weight while `|‖f‖ − g|` is below this, m/s².
    pub accel_gate_full_m_s2: f64,
    /// ... and none above this, m/s².
    pub accel_gate_zero_m_s2: f64,
    pub gravity_m_s2: f64,
    /// A longer step between IMU (or encoder) stamps is a gap: not integrated, the derivative
    /// filters restart, s.
    pub max_gap_s: f64,
    /// Subtract the body's own acceleration (eq. E3). Off only to see what it is worth.
    pub correct_body_acceleration: bool,
    /// How long the gyro is averaged at rest, s.
    pub calibration_s: f64,
    /// Calibration refuses if any gyro axis's standard deviation exceeds this, rad/s.
    pub calibration_max_gyro_std_rad_s: f64,
    /// ... or any accelerometer axis's, m/s².
    pub calibration_max_accel_std_m_s2: f64,
    /// ... or one sample's `|‖f‖ − g|` exceeds this, m/s² (a knock).
    pub calibration_max_accel_norm_error_m_s2: f64,
    /// ... or the mean rate is beyond any plausible bias (a steady turn), rad/s. The
    /// MPU-6050's zero-rate offset may reach 20 °/s, 0.35 rad/s.
    pub calibration_max_gyro_bias_rad_s: f64,
}

impl Default for TuningParams {
    fn default() -> Self {
        Self {
            complementary_tau_s: 0.5,
            derivative_cutoff_hz: 10.0,
            accel_gate_full_m_s2: 0.5,
            accel_gate_zero_m_s2: 2.0,
            gravity_m_s2: STANDARD_GRAVITY_M_S2,
            max_gap_s: 0.02,
            correct_body_acceleration: true,
            calibration_s: 1.0,
            calibration_max_gyro_std_rad_s: 0.02,
            calibration_max_accel_std_m_s2: 0.15,
            calibration_max_accel_norm_error_m_s2: 0.5,
            calibration_max_gyro_bias_rad_s: 0.5,
        }
    }
}

/// The estimator's settings as a file would hold them, before validation.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimatorParams {
    /// For body x, y, z: the sensor axis that points that way, with its sign, e.g.
    /// `["+x", "-y", "-z"]` for an IMU mounted upside down about its x axis.
    pub imu_axes: [String; 3],
    /// IMU above the axle, m (negative below).
    pub imu_height_m: f64,
    pub wheel_radius_m: f64,
    /// Distance between the wheels' contact points, m.
    pub track_m: f64,
    /// Motor turns per wheel turn (1 for a direct drive hub motor).
    pub gear_ratio: f64,
    /// +1 if the left motor's positive turn (ODrive's position) rolls the wheel forward, -1
    /// if it rolls it backwards (mirrored mounting).
    pub direction_left: f64,
    pub direction_right: f64,
    pub tuning: TuningParams,
}

/// A signed permutation from sensor axes to body axes, a rotation (determinant +1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    /// Body axis i is `sign[i] · sensor[source[i]]`.
    source: [usize; 3],
    sign: [f64; 3],
}

impl AxisMap {
    pub const IDENTITY: Self = Self {
        source: [0, 1, 2],
        sign: [1.0; 3],
    };

    /// Reads `["+x", "-y", "+z"]`-style entries for body x, y, z. Refuses a reflection: both
    /// frames are right-handed, so a map with determinant −1 has one sign wrong.
    pub fn parse<S: AsRef<str>>(
        key: &'static str,
        axes: &[S; 3],
    ) -> Result<Self, ConfigFieldError> {
        let err = |allowed: &str| ConfigFieldError {
            key,
            value: format!("{:?}", axes.iter().map(AsRef::as_ref).collect::<Vec<_>>()),
            allowed: allowed.to_owned(),
        };
        const FORMAT: &str = "three of \"+x\", \"-x\", \"+y\", \"-y\", \"+z\", \"-z\", naming \
                              the sensor axis along body x (forward), y (left), z (up)";
        let mut source = [0usize; 3];
        let mut sign = [0.0; 3];
        for (i, a) in axes.iter().enumerate() {
            let a = a.as_ref().trim().as_bytes();
            if a.len() != 2 {
                return Err(err(FORMAT));
            }
            sign[i] = match a[0] {
                b'+' => 1.0,
                b'-' => -1.0,
                _ => return Err(err(FORMAT)),
            };
            source[i] = match a[1] {
                b'x' => 0,
                b'y' => 1,
                b'z' => 2,
                _ => return Err(err(FORMAT)),
            };
        }
        if source[0] == source[1] || source[1] == source[2] || source[0] == source[2] {
            return Err(err(&format!("{FORMAT}, each sensor axis once")));
        }
        let map = Self { source, sign };
        if map.determinant() < 0.0 {
            return Err(err(&format!(
                "{FORMAT}, forming a rotation: this one is a mirror image (determinant -1), so \
                 one sign is wrong"
            )));
        }
        Ok(map)
    }

    fn determinant(&self) -> f64 {
        // The sign of the permutation times the product of the signs.
        let [a, b, c] = self.source;
        let inversions = usize::from(a > b) + usize::from(a > c) + usize::from(b > c);
        let perm = if inversions % 2 == 0 { 1.0 } else { -1.0 };
        perm * self.sign[0] * self.sign[1] * self.sign[2]
    }

    /// A sensor-axes vector in body axes.
    pub fn to_body(&self, v: [f64; 3]) -> [f64; 3] {
        [
            self.sign[0] * v[self.source[0]],
            self.sign[1] * v[self.source[1]],
            self.sign[2] * v[self.source[2]],
        ]
    }

    /// A body-axes vector in sensor axes (the inverse of `to_body`).
    pub fn to_sensor(&self, body: [f64; 3]) -> [f64; 3] {
        let mut v = [0.0; 3];
        for i in 0..3 {
            v[self.source[i]] = self.sign[i] * body[i];
        }
        v
    }
}

/// Validated settings; only [`EstimatorParams::validate`] makes one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    axes: AxisMap,
    imu_height_m: f64,
    wheel_radius_m: f64,
    track_m: f64,
    gear_ratio: f64,
    /// Left, right.
    direction: [f64; 2],
    tuning: TuningParams,
}

impl EstimatorParams {
    /// Checks every key; the first bad one is the error.
    pub fn validate(&self) -> Result<EstimatorConfig, ConfigFieldError> {
        let t = &self.tuning;
        let tuning = TuningParams {
            complementary_tau_s: TAU_S.check(t.complementary_tau_s)?,
            derivative_cutoff_hz: CUTOFF.check(t.derivative_cutoff_hz)?,
            accel_gate_full_m_s2: GATE_FULL.check(t.accel_gate_full_m_s2)?,
            accel_gate_zero_m_s2: GATE_ZERO.check(t.accel_gate_zero_m_s2)?,
            gravity_m_s2: GRAVITY.check(t.gravity_m_s2)?,
            max_gap_s: MAX_GAP.check(t.max_gap_s)?,
            correct_body_acceleration: t.correct_body_acceleration,
            calibration_s: CAL_S.check(t.calibration_s)?,
            calibration_max_gyro_std_rad_s: CAL_GYRO_STD.check(t.calibration_max_gyro_std_rad_s)?,
            calibration_max_accel_std_m_s2: CAL_ACCEL_STD
                .check(t.calibration_max_accel_std_m_s2)?,
            calibration_max_accel_norm_error_m_s2: CAL_NORM
                .check(t.calibration_max_accel_norm_error_m_s2)?,
            calibration_max_gyro_bias_rad_s: CAL_BIAS.check(t.calibration_max_gyro_bias_rad_s)?,
        };
        if tuning.accel_gate_zero_m_s2 <= tuning.accel_gate_full_m_s2 {
            return Err(ConfigFieldError {
                key: GATE_ZERO.key,
                value: format!("{}", tuning.accel_gate_zero_m_s2),
                allowed: format!(
                    "{}, and > accel_gate_full_m_s2 ({})",
                    GATE_ZERO.allowed(),
                    tuning.accel_gate_full_m_s2
                ),
            });
        }
        Ok(EstimatorConfig {
            axes: AxisMap::parse("imu_axes", &self.imu_axes)?,
            imu_height_m: IMU_HEIGHT.check(self.imu_height_m)?,
            wheel_radius_m: WHEEL_RADIUS.check(self.wheel_radius_m)?,
            track_m: TRACK.check(self.track_m)?,
            gear_ratio: GEAR_RATIO.check(self.gear_ratio)?,
            direction: [
                direction("direction_left", self.direction_left)?,
                direction("direction_right", self.direction_right)?,
            ],
            tuning,
        })
    }
}

impl EstimatorConfig {
    pub fn axes(&self) -> AxisMap {
        self.axes
    }
    pub fn tuning(&self) -> TuningParams {
        self.tuning
    }
}

/// Running mean and variance of three axes (Welford): fixed size, numerically stable.
#[derive(Debug, Clone, Copy, Default)]
struct Welford3 {
    n: u64,
    mean: [f64; 3],
    m2: [f64; 3],
}

impl Welford3 {
    fn push(&mut self, v: [f64; 3]) {
        self.n += 1;
        let n = self.n as f64;
        for ((m, m2), v) in self.mean.iter_mut().zip(&mut self.m2).zip(v) {
            let d = v - *m;
            *m += d / n;
            *m2 += d * (v - *m);
        }
    }
    fn std(&self) -> [f64; 3] {
        let n = (self.n.max(2) - 1) as f64;
        self.m2.map(|m2| (m2 / n).sqrt())
    }
}

/// What calibration at rest found, in body axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuCalibration {
    /// Subtracted from every gyro sample, rad/s.
    pub gyro_bias_rad_s: [f64; 3],
    /// `atan2(−f̄_x, f̄_z)` of the mean specific force: the pitch to start from, rad.
    pub pitch_rad: f64,
    pub samples: u64,
    /// The rest noise, rad/s: worth logging against the refusal limit.
    pub gyro_std_rad_s: [f64; 3],
}

impl ImuCalibration {
    /// No bias and upright: for tests and for a gyro calibrated elsewhere.
    pub const NONE: Self = Self {
        gyro_bias_rad_s: [0.0; 3],
        pitch_rad: 0.0,
        samples: 0,
        gyro_std_rad_s: [0.0; 3],
    };
}

/// Why calibration refused: the robot moved (or was knocked) while it averaged. Restart it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationRefused {
    /// A gyro axis (body 0 = x, 1 = y, 2 = z) varied more than `limit`, rad/s.
    GyroNoise {
        axis: usize,
        std_rad_s: f64,
        limit: f64,
    },
    /// An accelerometer axis varied more than `limit`, m/s².
    AccelNoise {
        axis: usize,
        std_m_s2: f64,
        limit: f64,
    },
    /// A sample's specific-force norm was off gravity by more than `limit`, m/s².
    AccelNorm { norm_m_s2: f64, limit: f64 },
    /// A gyro axis's mean is beyond any plausible bias, rad/s: a steady turn.
    GyroBias {
        axis: usize,
        mean_rad_s: f64,
        limit: f64,
    },
    /// Consecutive stamps were not increasing or further apart than `max_gap_s`, s.
    Gap { dt_s: f64, limit: f64 },
}

/// Where calibration stands after a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CalibrationStatus {
    Collecting,
    Done(ImuCalibration),
    Refused(CalibrationRefused),
}

/// Gyro bias and initial pitch, averaged at rest before arming.
#[derive(Debug, Clone, Copy)]
pub struct Calibration {
    axes: AxisMap,
    t: TuningParams,
    gyro: Welford3,
    accel: Welford3,
    first_ns: Option<i64>,
    last_ns: i64,
    status: CalibrationStatus,
}

impl Calibration {
    pub fn new(config: &EstimatorConfig) -> Self {
        Self {
            axes: config.axes,
            t: config.tuning,
            gyro: Welford3::default(),
            accel: Welford3::default(),
            first_ns: None,
            last_ns: 0,
            status: CalibrationStatus::Collecting,
        }
    }

    /// Forgets everything and collects again.
    pub fn restart(&mut self) {
        *self = Self {
            gyro: Welford3::default(),
            accel: Welford3::default(),
            first_ns: None,
            last_ns: 0,
            status: CalibrationStatus::Collecting,
            ..*self
        };
    }

    pub fn status(&self) -> CalibrationStatus {
        self.status
    }

    pub fn is_done(&self) -> bool {
        matches!(self.status, CalibrationStatus::Done(_))
    }

    pub fn result(&self) -> Option<ImuCalibration> {
        match self.status {
            CalibrationStatus::Done(c) => Some(c),
            _ => None,
        }
    }

    /// Adds a sample. After `Done` or `Refused` further samples change nothing until
    /// [`restart`](Self::restart).
    pub fn feed(&mut self, sample: &ImuSample) -> CalibrationStatus {
        if !matches!(self.status, CalibrationStatus::Collecting) {
            return self.status;
        }
        let t = &self.t;
        if let Some(_first) = self.first_ns {
            let dt_s = (sample.stamp_ns - self.last_ns) as f64 * 1e-9;
            if dt_s <= 0.0 || dt_s > t.max_gap_s {
                return self.refuse(CalibrationRefused::Gap {
                    dt_s,
                    limit: t.max_gap_s,
                });
            }
        } else {
            self.first_ns = Some(sample.stamp_ns);
        }
        self.last_ns = sample.stamp_ns;
        let f = self.axes.to_body(sample.accel_m_s2);
        let norm = norm3(f);
        if (norm - t.gravity_m_s2).abs() > t.calibration_max_accel_norm_error_m_s2 {
            return self.refuse(CalibrationRefused::AccelNorm {
                norm_m_s2: norm,
                limit: t.calibration_max_accel_norm_error_m_s2,
            });
        }
        self.gyro.push(self.axes.to_body(sample.gyro_rad_s));
        self.accel.push(f);

        let elapsed_s = (sample.stamp_ns - self.first_ns.unwrap_or(sample.stamp_ns)) as f64 * 1e-9;
        if elapsed_s < t.calibration_s {
            return self.status;
        }
        let gyro_std = self.gyro.std();
        let accel_std = self.accel.std();
        // The gyro first: it is what the bias comes from, and a rocked robot moves both.
        for (axis, &std_rad_s) in gyro_std.iter().enumerate() {
            if std_rad_s > t.calibration_max_gyro_std_rad_s {
                return self.refuse(CalibrationRefused::GyroNoise {
                    axis,
                    std_rad_s,
                    limit: t.calibration_max_gyro_std_rad_s,
                });
            }
        }
        for (axis, &std_m_s2) in accel_std.iter().enumerate() {
            if std_m_s2 > t.calibration_max_accel_std_m_s2 {
                return self.refuse(CalibrationRefused::AccelNoise {
                    axis,
                    std_m_s2,
                    limit: t.calibration_max_accel_std_m_s2,
                });
            }
        }
        for axis in 0..3 {
            if self.gyro.mean[axis].abs() > t.calibration_max_gyro_bias_rad_s {
                return self.refuse(CalibrationRefused::GyroBias {
                    axis,
                    mean_rad_s: self.gyro.mean[axis],
                    limit: t.calibration_max_gyro_bias_rad_s,
                });
            }
        }
        let a = self.accel.mean;
        self.status = CalibrationStatus::Done(ImuCalibration {
            gyro_bias_rad_s: self.gyro.mean,
            pitch_rad: (-a[0]).atan2(a[2]),
            samples: self.gyro.n,
            gyro_std_rad_s: gyro_std,
        });
        self.status
    }

    fn refuse(&mut self, why: CalibrationRefused) -> CalibrationStatus {
        self.status = CalibrationStatus::Refused(why);
        self.status
    }
}

/// One ODrive axis's encoder estimate (CAN Simple `Get_Encoder_Estimates`): the motor's
/// position and velocity, measured against the body.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelEncoder {
    pub pos_turns: f64,
    pub vel_turns_s: f64,
}

/// Which input is too old.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StaleSource {
    Imu,
    Encoders,
}

/// The state must not be published: `source` is older than the limit, or (`age_ns: None`)
/// has never arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StaleInput {
    pub source: StaleSource,
    pub age_ns: Option<i64>,
}

/// How old each input is, ns; `None` before its first sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputAges {
    pub imu_ns: Option<i64>,
    pub encoders_ns: Option<i64>,
}

/// Samples the estimator could not use in the ordinary way.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EstimatorStats {
    pub imu_samples: u64,
    /// IMU samples ignored because their stamp did not advance.
    pub imu_stamp_regressions: u64,
    /// IMU steps longer than `max_gap_s`: pitch held, derivative filters restarted.
    pub imu_gaps: u64,
    pub encoder_samples: u64,
    pub encoder_stamp_regressions: u64,
    pub encoder_gaps: u64,
    /// IMU samples whose accelerometer weight the gate reduced below 1.
    pub accel_gated: u64,
}

/// Intermediate values of the last IMU step, for telemetry and for checking the mounting.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EstimatorDiagnostics {
    /// The pitch the (corrected) accelerometer alone gives, rad.
    pub accel_pitch_rad: f64,
    /// The weight it had, 0..=1.
    pub accel_weight: f64,
    /// The body acceleration subtracted (eq. E3), body x and z, m/s².
    pub body_accel_m_s2: [f64; 2],
    /// Axle acceleration ẍ used in eq. E3, m/s².
    pub x_ddot_m_s2: f64,
    /// Pitch acceleration θ̈ used in eq. E3, rad/s².
    pub theta_ddot_rad_s2: f64,
}

/// Encoder-derived quantities, present after the first reading.
#[derive(Debug, Clone, Copy)]
struct Wheels {
    last_ns: i64,
    /// (φ_L + φ_R)/2 and its rate, rad and rad/s.
    mean_rad: f64,
    mean_rate: f64,
    /// φ_R − φ_L and its rate, rad and rad/s.
    diff_rad: f64,
    diff_rate: f64,
    /// Low-passed r·(φ̇_L + φ̇_R)/2 and its derivative, m/s and m/s².
    speed_lpf: f64,
    accel: f64,
    x0: f64,
    psi0: f64,
}

/// The estimator: feed every IMU sample and every encoder pair, read the state each period.
#[derive(Debug, Clone, Copy)]
pub struct Estimator {
    cfg: EstimatorConfig,
    bias: [f64; 3],
    last_imu_ns: Option<i64>,
    theta: f64,
    theta_dot: f64,
    psi_dot: f64,
    /// θ̇, θ, ψ̇ and f through the derivative low-pass: the lag-matched copies (module doc).
    rate_lpf: f64,
    theta_lpf: f64,
    psi_dot_lpf: f64,
    accel_lpf: [f64; 3],
    theta_ddot: f64,
    wheels: Option<Wheels>,
    diag: EstimatorDiagnostics,
    stats: EstimatorStats,
}

/// The angle in (−π, π].
fn wrap(a: f64) -> f64 {
    a - TAU * ((a + PI) / TAU).ceil() + TAU
}

/// The gain of a first-order low-pass with cut-off `hz` over a step of `dt` s (backward Euler).
fn lpf_gain(hz: f64, dt: f64) -> f64 {
    let tau = 1.0 / (TAU * hz);
    dt / (tau + dt)
}

fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl Estimator {
    /// Starts at the calibration's pitch, with its gyro bias.
    pub fn new(config: EstimatorConfig, calibration: &ImuCalibration) -> Self {
        Self {
            cfg: config,
            bias: calibration.gyro_bias_rad_s,
            last_imu_ns: None,
            theta: calibration.pitch_rad,
            theta_dot: 0.0,
            psi_dot: 0.0,
            rate_lpf: 0.0,
            theta_lpf: calibration.pitch_rad,
            psi_dot_lpf: 0.0,
            accel_lpf: [0.0; 3],
            theta_ddot: 0.0,
            wheels: None,
            diag: EstimatorDiagnostics::default(),
            stats: EstimatorStats::default(),
        }
    }

    /// One IMU sample (oldest first if several arrived).
    pub fn update_imu(&mut self, sample: &ImuSample) {
        let g = self.cfg.axes.to_body(sample.gyro_rad_s);
        let omega = [
            g[0] - self.bias[0],
            g[1] - self.bias[1],
            g[2] - self.bias[2],
        ];
        let f = self.cfg.axes.to_body(sample.accel_m_s2);
        let t = self.cfg.tuning;

        let dt = match self.last_imu_ns {
            Some(last) if sample.stamp_ns <= last => {
                self.stats.imu_stamp_regressions += 1;
                return;
            }
            Some(last) => Some((sample.stamp_ns - last) as f64 * 1e-9),
            None => None,
        };
        self.last_imu_ns = Some(sample.stamp_ns);
        self.stats.imu_samples += 1;
        match dt {
            Some(dt) if dt <= t.max_gap_s => {
                let theta_pred = self.propagate(omega, f, dt);
                self.correct(theta_pred, dt);
            }
            other => {
                if other.is_some() {
                    self.stats.imu_gaps += 1;
                }
                self.restart(omega, f);
            }
        }
    }

    /// First sample or a gap: nothing to integrate over, so the rates and filters start again
    /// from this sample and the derivative from zero.
    fn restart(&mut self, omega: [f64; 3], f: [f64; 3]) {
        let rate = omega[1];
        self.theta_dot = rate;
        self.rate_lpf = rate;
        self.theta_ddot = 0.0;
        let (s, c) = self.theta.sin_cos();
        self.psi_dot = omega[2] * c - omega[0] * s;
        self.theta_lpf = self.theta;
        self.psi_dot_lpf = self.psi_dot;
        self.accel_lpf = f;
    }

    /// Integrates the gyro over `dt` s and low-passes what the correction compares; returns
    /// the predicted pitch.
    fn propagate(&mut self, omega: [f64; 3], f: [f64; 3], dt: f64) -> f64 {
        let t = self.cfg.tuning;
        let rate = omega[1];
        // Trapezoidal integration of ω_y (θ̇ = ω_y by eq. E1).
        let theta_pred = self.theta + 0.5 * (self.theta_dot + rate) * dt;
        self.theta_dot = rate;
        let (s, c) = theta_pred.sin_cos();
        self.psi_dot = omega[2] * c - omega[0] * s; // eq. E2

        // One low-pass for everything that meets in the innovation, so that the lag of the
        // differentiated ẋ and θ̇ is also the lag of the accelerometer and of the pitch it is
        // compared with.
        let a = lpf_gain(t.derivative_cutoff_hz, dt);
        let prev = self.rate_lpf;
        self.rate_lpf += a * (rate - self.rate_lpf);
        self.theta_ddot = (self.rate_lpf - prev) / dt;
        self.theta_lpf += a * (theta_pred - self.theta_lpf);
        self.psi_dot_lpf += a * (self.psi_dot - self.psi_dot_lpf);
        for (m, v) in self.accel_lpf.iter_mut().zip(f) {
            *m += a * (v - *m);
        }
        theta_pred
    }

    /// Pulls the predicted pitch towards the accelerometer's, once the body's own
    /// acceleration is taken out of the specific force, by as much as the force's closeness
    /// to gravity lets it.
    fn correct(&mut self, theta_pred: f64, dt: f64) {
        let t = self.cfg.tuning;
        let r = self.cfg.wheel_radius_m;
        let h = self.cfg.imu_height_m;
        let (x_ddot, x_dot) = match &self.wheels {
            Some(w) => (
                w.accel + r * self.theta_ddot,
                w.speed_lpf + r * self.rate_lpf,
            ),
            None => (r * self.theta_ddot, r * self.rate_lpf),
        };
        let (s, c) = self.theta_lpf.sin_cos();
        let (q, pd) = (self.rate_lpf, self.psi_dot_lpf);
        let (ax, ay, az) = if t.correct_body_acceleration {
            (
                x_ddot * c + h * self.theta_ddot - h * pd * pd * s * c, // eq. E3
                x_dot * pd + 2.0 * h * q * pd * c,
                x_ddot * s - h * q * q - h * pd * pd * s * s,
            )
        } else {
            (0.0, 0.0, 0.0)
        };
        let f = self.accel_lpf;
        let fc = [f[0] - ax, f[1] - ay, f[2] - az];
        let accel_pitch = (-fc[0]).atan2(fc[2]);
        let err = (norm3(fc) - t.gravity_m_s2).abs();
        let weight = ((t.accel_gate_zero_m_s2 - err)
            / (t.accel_gate_zero_m_s2 - t.accel_gate_full_m_s2))
            .clamp(0.0, 1.0);
        if weight < 1.0 {
            self.stats.accel_gated += 1;
        }
        let k = weight * dt / (t.complementary_tau_s + dt);
        self.theta = theta_pred + k * wrap(accel_pitch - self.theta_lpf);
        self.diag = EstimatorDiagnostics {
            accel_pitch_rad: accel_pitch,
            accel_weight: weight,
            body_accel_m_s2: [ax, az],
            x_ddot_m_s2: x_ddot,
            theta_ddot_rad_s2: self.theta_ddot,
        };
    }

    /// Both wheels' encoder estimates, stamped when received (`CLOCK_MONOTONIC`, ns).
    pub fn update_encoders(&mut self, stamp_ns: i64, left: WheelEncoder, right: WheelEncoder) {
        let k = TAU / self.cfg.gear_ratio;
        let [dl, dr] = self.cfg.direction;
        let (pl, pr) = (dl * left.pos_turns * k, dr * right.pos_turns * k);
        let (vl, vr) = (dl * left.vel_turns_s * k, dr * right.vel_turns_s * k);
        let r = self.cfg.wheel_radius_m;
        let mean_rad = 0.5 * (pl + pr);
        let mean_rate = 0.5 * (vl + vr);
        let diff_rad = pr - pl;
        let diff_rate = vr - vl;
        let speed = r * mean_rate;
        let cutoff_hz = self.cfg.tuning.derivative_cutoff_hz;
        let max_gap = self.cfg.tuning.max_gap_s;
        match &mut self.wheels {
            None => {
                self.wheels = Some(Wheels {
                    last_ns: stamp_ns,
                    mean_rad,
                    mean_rate,
                    diff_rad,
                    diff_rate,
                    speed_lpf: speed,
                    accel: 0.0,
                    x0: r * mean_rad + r * self.theta,
                    psi0: r * diff_rad / self.cfg.track_m,
                });
            }
            Some(w) => {
                if stamp_ns <= w.last_ns {
                    self.stats.encoder_stamp_regressions += 1;
                    return;
                }
                let dt = (stamp_ns - w.last_ns) as f64 * 1e-9;
                w.last_ns = stamp_ns;
                w.mean_rad = mean_rad;
                w.mean_rate = mean_rate;
                w.diff_rad = diff_rad;
                w.diff_rate = diff_rate;
                if dt > max_gap {
                    self.stats.encoder_gaps += 1;
                    w.speed_lpf = speed;
                    w.accel = 0.0;
                } else {
                    let prev = w.speed_lpf;
                    w.speed_lpf += lpf_gain(cutoff_hz, dt) * (speed - w.speed_lpf);
                    w.accel = (w.speed_lpf - prev) / dt;
                }
            }
        }
        self.stats.encoder_samples += 1;
    }

    /// `[x, x_dot, theta, theta_dot, psi, psi_dot]`, m, m/s, rad, rad/s, rad, rad/s. Before the
    /// first encoder reading x, ẋ and ψ are 0 (and [`fresh`](Self::fresh) says so).
    pub fn state(&self) -> [f64; 6] {
        let r = self.cfg.wheel_radius_m;
        let (x, x_dot, psi) = match &self.wheels {
            Some(w) => (
                r * w.mean_rad + r * self.theta - w.x0,
                r * w.mean_rate + r * self.theta_dot,
                r * w.diff_rad / self.cfg.track_m - w.psi0,
            ),
            None => (0.0, 0.0, 0.0),
        };
        [x, x_dot, self.theta, self.theta_dot, psi, self.psi_dot]
    }

    /// ψ̇ from the wheels, `r (φ̇_R − φ̇_L)/d`, rad/s; 0 before the first encoder reading. It
    /// slips with the wheels, but it is what the wheels did whether or not the body turned.
    pub fn wheel_yaw_rate(&self) -> f64 {
        self.wheels.as_ref().map_or(0.0, |w| {
            self.cfg.wheel_radius_m * w.diff_rate / self.cfg.track_m
        })
    }

    /// The ages of the newest IMU stamp and encoder stamp at `now_ns` (same clock).
    pub fn ages(&self, now_ns: i64) -> InputAges {
        InputAges {
            imu_ns: self.last_imu_ns.map(|t| now_ns - t),
            encoders_ns: self.wheels.map(|w| now_ns - w.last_ns),
        }
    }

    /// `Ok` when both inputs are at most `limit_ns` old; otherwise the first stale one.
    pub fn fresh(&self, now_ns: i64, limit_ns: i64) -> Result<(), StaleInput> {
        let a = self.ages(now_ns);
        for (source, age) in [
            (StaleSource::Imu, a.imu_ns),
            (StaleSource::Encoders, a.encoders_ns),
        ] {
            match age {
                Some(age) if age <= limit_ns => {}
                age_ns => return Err(StaleInput { source, age_ns }),
            }
        }
        Ok(())
    }

    pub fn stats(&self) -> EstimatorStats {
        self.stats
    }

    pub fn diagnostics(&self) -> EstimatorDiagnostics {
        self.diag
    }
}

#[cfg(test)]
mod tests;
