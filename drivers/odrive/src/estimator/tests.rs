//! The estimator against a synthesised trajectory: exact kinematics (eq. E1, E3 checked here
//! against finite differences of the rotation), a gyro with bias and seeded white noise, an
//! accelerometer with noise, and encoders quantised to 8192 counts per motor turn.

use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const G: f64 = STANDARD_GRAVITY_M_S2;
const R: f64 = 0.05; // wheel radius, m
const D: f64 = 0.2; // track, m
const H: f64 = 0.12; // IMU above the axle, m
const COUNTS: f64 = 8192.0; // per motor turn
const DT_NS: i64 = 1_000_000; // 1 kHz IMU and encoders
const THETA_REST: f64 = 0.03; // rad, the pitch at rest during calibration

fn params(axes: [&str; 3], gear: f64, dirs: [f64; 2]) -> EstimatorParams {
    EstimatorParams {
        imu_axes: axes.map(String::from),
        imu_height_m: H,
        wheel_radius_m: R,
        track_m: D,
        gear_ratio: gear,
        direction_left: dirs[0],
        direction_right: dirs[1],
        tuning: TuningParams::default(),
    }
}

/// The true motion at one instant.
#[derive(Debug, Clone, Copy)]
struct Kin {
    x: f64,
    xd: f64,
    xdd: f64,
    th: f64,
    thd: f64,
    thdd: f64,
    psi: f64,
    psid: f64,
    psidd: f64,
}

/// θ = θ_rest + 0.1 sin(2π 1.5 t); x = 0.5 t + 0.25 sin(2π 0.4 t) (ẍ up to 1.6 m/s²);
/// ψ = 0.5 sin(2π 0.2 t).
fn truth(t: f64) -> Kin {
    let (wt, wx, wp) = (TAU * 1.5, TAU * 0.4, TAU * 0.2);
    Kin {
        x: 0.5 * t + 0.25 * (wx * t).sin(),
        xd: 0.5 + 0.25 * wx * (wx * t).cos(),
        xdd: -0.25 * wx * wx * (wx * t).sin(),
        th: THETA_REST + 0.1 * (wt * t).sin(),
        thd: 0.1 * wt * (wt * t).cos(),
        thdd: -0.1 * wt * wt * (wt * t).sin(),
        psi: 0.5 * (wp * t).sin(),
        psid: 0.5 * wp * (wp * t).cos(),
        psidd: -0.5 * wp * wp * (wp * t).sin(),
    }
}

fn at_rest() -> Kin {
    Kin {
        x: 0.0,
        xd: 0.0,
        xdd: 0.0,
        th: THETA_REST,
        thd: 0.0,
        thdd: 0.0,
        psi: 0.0,
        psid: 0.0,
        psidd: 0.0,
    }
}

/// Body angular velocity, eq. E1.
fn body_rates(k: &Kin) -> [f64; 3] {
    let (s, c) = k.th.sin_cos();
    [-k.psid * s, k.thd, k.psid * c]
}

/// World acceleration of the IMU in the heading frame (forward ĥ, left l̂, up ẑ), with every
/// term of the rotating heading.
fn imu_accel_heading(k: &Kin) -> [f64; 3] {
    let (s, c) = k.th.sin_cos();
    [
        k.xdd + H * (k.thdd * c - k.thd * k.thd * s - k.psid * k.psid * s),
        k.xd * k.psid + H * (2.0 * k.thd * k.psid * c + k.psidd * s),
        -H * (k.thdd * s + k.thd * k.thd * c),
    ]
}

/// Exact specific force in body axes: (a + g ẑ) rotated into the body.
fn specific_force(k: &Kin) -> [f64; 3] {
    let (s, c) = k.th.sin_cos();
    let [ah, al, az] = imu_accel_heading(k);
    [c * ah - s * (az + G), al, s * ah + c * (az + G)]
}

fn rot(k: &Kin) -> [[f64; 3]; 3] {
    // R = R_z(ψ) R_y(θ): columns are the body axes in world coordinates.
    let (s, c) = k.th.sin_cos();
    let (sp, cp) = k.psi.sin_cos();
    [[cp * c, -sp, cp * s], [sp * c, cp, sp * s], [-s, 0.0, c]]
}

struct Sim {
    rng: ChaCha8Rng,
    axes: AxisMap,
    gyro_bias: [f64; 3],
    gyro_noise: Normal<f64>,
    accel_noise: Normal<f64>,
    vel_noise: Normal<f64>,
    gear: f64,
    dirs: [f64; 2],
}

impl Sim {
    fn new(seed: u64, axes: AxisMap, gear: f64, dirs: [f64; 2]) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            axes,
            gyro_bias: [-0.01, 0.02, 0.015],
            // Per-sample σ at 1 kHz, about twice an ICM-42688's datasheet noise.
            gyro_noise: Normal::new(0.0, 0.002).unwrap(),
            accel_noise: Normal::new(0.0, 0.02).unwrap(),
            // ODrive's PLL velocity estimate on an 8192-count encoder, motor turns/s.
            vel_noise: Normal::new(0.0, 0.05).unwrap(),
            gear,
            dirs,
        }
    }

    fn imu(&mut self, stamp_ns: i64, k: &Kin) -> ImuSample {
        let w = body_rates(k);
        let f = specific_force(k);
        let mut gyro = [0.0; 3];
        let mut accel = [0.0; 3];
        for i in 0..3 {
            gyro[i] = w[i] + self.gyro_bias[i] + self.gyro_noise.sample(&mut self.rng);
            accel[i] = f[i] + self.accel_noise.sample(&mut self.rng);
        }
        ImuSample {
            stamp_ns,
            gyro_rad_s: self.axes.to_sensor(gyro),
            accel_m_s2: self.axes.to_sensor(accel),
        }
    }

    /// Motor-side encoder estimates from wheel angles relative to the body.
    fn encoders(&mut self, k: &Kin) -> (WheelEncoder, WheelEncoder) {
        let mean = k.x / R - k.th;
        let mean_rate = k.xd / R - k.thd;
        let diff = k.psi * D / R;
        let diff_rate = k.psid * D / R;
        let wheel = |phi: f64, rate: f64, dir: f64, noise: f64| {
            let turns = dir * phi * self.gear / TAU;
            WheelEncoder {
                pos_turns: (turns * COUNTS).round() / COUNTS,
                vel_turns_s: dir * rate * self.gear / TAU + noise,
            }
        };
        let (nl, nr) = (
            self.vel_noise.sample(&mut self.rng),
            self.vel_noise.sample(&mut self.rng),
        );
        (
            wheel(
                mean - diff / 2.0,
                mean_rate - diff_rate / 2.0,
                self.dirs[0],
                nl,
            ),
            wheel(
                mean + diff / 2.0,
                mean_rate + diff_rate / 2.0,
                self.dirs[1],
                nr,
            ),
        )
    }
}

/// Calibrates at rest for the configured time, then tracks `seconds` of `truth`.
struct Run {
    calibration: ImuCalibration,
    theta_rms: f64,
    theta_max: f64,
    theta_dot_rms: f64,
    psi_max: f64,
    psi_dot_rms: f64,
    x_max: f64,
    x_dot_rms: f64,
    stats: EstimatorStats,
}

fn run(p: &EstimatorParams, sim: &mut Sim, calibrate: bool, seconds: f64) -> Run {
    let cfg = p.validate().unwrap();
    let mut stamp = 1_000_000_000i64;
    let calibration = if calibrate {
        let mut cal = Calibration::new(&cfg);
        loop {
            stamp += DT_NS;
            match cal.feed(&sim.imu(stamp, &at_rest())) {
                CalibrationStatus::Collecting => {}
                CalibrationStatus::Done(c) => break c,
                CalibrationStatus::Refused(why) => panic!("calibration refused: {why:?}"),
            }
        }
    } else {
        ImuCalibration {
            pitch_rad: THETA_REST,
            ..ImuCalibration::NONE
        }
    };
    let mut est = Estimator::new(cfg, &calibration);
    let t0 = stamp;
    let x0 = truth(0.0).x;
    let (mut se, mut sed, mut spd, mut sxd, mut n) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut emax, mut pmax, mut xmax) = (0.0f64, 0.0f64, 0.0f64);
    let steps = (seconds * 1000.0) as i64;
    for i in 0..=steps {
        stamp = t0 + i * DT_NS;
        let t = (i * DT_NS) as f64 * 1e-9;
        let k = truth(t);
        let imu = sim.imu(stamp, &k);
        let (l, r) = sim.encoders(&k);
        est.update_imu(&imu);
        est.update_encoders(stamp, l, r);
        let s = est.state();
        pmax = pmax.max((s[4] - k.psi).abs());
        xmax = xmax.max((s[0] - (k.x - x0)).abs());
        if t >= 1.0 {
            let e = s[2] - k.th;
            se += e * e;
            sed += (s[3] - k.thd).powi(2);
            spd += (s[5] - k.psid).powi(2);
            sxd += (s[1] - k.xd).powi(2);
            emax = emax.max(e.abs());
            n += 1.0;
        }
    }
    Run {
        calibration,
        theta_rms: (se / n).sqrt(),
        theta_max: emax,
        theta_dot_rms: (sed / n).sqrt(),
        psi_max: pmax,
        psi_dot_rms: (spd / n).sqrt(),
        x_max: xmax,
        x_dot_rms: (sxd / n).sqrt(),
        stats: est.stats(),
    }
}

fn standard_run(axes: [&str; 3], gear: f64, dirs: [f64; 2], seed: u64) -> Run {
    let p = params(axes, gear, dirs);
    let mut sim = Sim::new(seed, AxisMap::parse("imu_axes", &axes).unwrap(), gear, dirs);
    run(&p, &mut sim, true, 20.0)
}

#[test]
fn body_rates_and_psi_dot_match_the_rotation() {
    // ω_body = vee(Rᵀ Ṙ), Ṙ by central differences of R(t) = R_z(ψ) R_y(θ).
    let h = 1e-6;
    for t in [0.0, 0.3, 1.1, 2.7] {
        let k = truth(t);
        let (a, b) = (rot(&truth(t - h)), rot(&truth(t + h)));
        let r = rot(&k);
        let mut rd = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                rd[i][j] = (b[i][j] - a[i][j]) / (2.0 * h);
            }
        }
        let mut om = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                om[i][j] = (0..3).map(|m| r[m][i] * rd[m][j]).sum();
            }
        }
        let w = [om[2][1], om[0][2], om[1][0]];
        let e = body_rates(&k);
        for i in 0..3 {
            assert!((w[i] - e[i]).abs() < 1e-6, "t {t}: {w:?} vs {e:?}");
        }
        let (s, c) = k.th.sin_cos();
        assert!((w[2] * c - w[0] * s - k.psid).abs() < 1e-6); // eq. E2
    }
    // θ > 0 takes body z towards world +x: leaning forward.
    let lean = Kin {
        th: 0.2,
        ..at_rest()
    };
    assert!(rot(&lean)[0][2] > 0.0);
}

#[test]
fn the_specific_force_model_matches_finite_differences() {
    // IMU velocity = ẋ ĥ(ψ) + d/dt(h R e_z); differentiate numerically and compare with the
    // analytic acceleration used to synthesise the accelerometer.
    let h = 1e-5;
    let vel = |t: f64| {
        let k = truth(t);
        let (sp, cp) = k.psi.sin_cos();
        let off = |t: f64| {
            let r = rot(&truth(t));
            [H * r[0][2], H * r[1][2], H * r[2][2]]
        };
        let (a, b) = (off(t - 1e-6), off(t + 1e-6));
        [
            k.xd * cp + (b[0] - a[0]) / 2e-6,
            k.xd * sp + (b[1] - a[1]) / 2e-6,
            (b[2] - a[2]) / 2e-6,
        ]
    };
    for t in [0.2, 0.9, 1.7] {
        let k = truth(t);
        let (a, b) = (vel(t - h), vel(t + h));
        let acc_world: Vec<f64> = (0..3).map(|i| (b[i] - a[i]) / (2.0 * h)).collect();
        let (sp, cp) = k.psi.sin_cos();
        let [ah, al, az] = imu_accel_heading(&k);
        let expect = [ah * cp - al * sp, ah * sp + al * cp, az];
        for i in 0..3 {
            assert!(
                (acc_world[i] - expect[i]).abs() < 1e-3,
                "t {t} {i}: {acc_world:?} vs {expect:?}"
            );
        }
        // And the body-frame rotation of it: f = Rᵀ (a + g ẑ).
        let r = rot(&k);
        let fw = [expect[0], expect[1], expect[2] + G];
        let f = specific_force(&k);
        for i in 0..3 {
            let fb: f64 = (0..3).map(|m| r[m][i] * fw[m]).sum();
            assert!((fb - f[i]).abs() < 1e-9);
        }
    }
}

#[test]
fn tracks_pitch_with_the_acceleration_correction() {
    let r = standard_run(["+x", "+y", "+z"], 1.0, [1.0, 1.0], 1);
    eprintln!(
        "theta rms {:.3} mrad, max {:.3} mrad, theta_dot rms {:.4} rad/s, psi_dot rms {:.4} \
         rad/s, x_dot rms {:.4} m/s, x max {:.4} m, psi max {:.5} rad, stats {:?}",
        r.theta_rms * 1e3,
        r.theta_max * 1e3,
        r.theta_dot_rms,
        r.psi_dot_rms,
        r.x_dot_rms,
        r.x_max,
        r.psi_max,
        r.stats
    );
    // Measured: 0.48 mrad RMS, 1.8 mrad peak (seed 1; 0.30 to 0.50 over the other tests'
    // seeds). The noise-free residual is 0.27 mrad, so most of it is the gyro's noise through
    // the filter. The limits leave a factor of 3 for other seeds, not for a worse filter.
    assert!(r.theta_rms < 1.5e-3, "{}", r.theta_rms);
    assert!(r.theta_max < 5e-3, "{}", r.theta_max);
    // θ̇ and ψ̇ are the gyro's, so their error is its noise (0.002 rad/s) and residual bias.
    assert!(r.theta_dot_rms < 3e-3);
    assert!(r.psi_dot_rms < 3e-3);
    assert_eq!(r.stats.imu_gaps + r.stats.encoder_gaps, 0);
}

#[test]
fn without_the_correction_the_error_is_much_larger() {
    let axes = ["+x", "+y", "+z"];
    let mut p = params(axes, 1.0, [1.0, 1.0]);
    let with = run(
        &p,
        &mut Sim::new(2, AxisMap::IDENTITY, 1.0, [1.0, 1.0]),
        true,
        20.0,
    );
    p.tuning.correct_body_acceleration = false;
    let without = run(
        &p,
        &mut Sim::new(2, AxisMap::IDENTITY, 1.0, [1.0, 1.0]),
        true,
        20.0,
    );
    eprintln!(
        "theta rms with correction {:.3} mrad, without {:.3} mrad (max {:.3} / {:.3})",
        with.theta_rms * 1e3,
        without.theta_rms * 1e3,
        with.theta_max * 1e3,
        without.theta_max * 1e3
    );
    // Measured: 0.49 against 74 mrad. The 0.4 Hz surge (ẍ up to 1.6 m/s², 0.16 rad of false
    // tilt) sits below the filter's 0.32 Hz crossover, where the accelerometer is trusted.
    assert!(without.theta_rms > 20.0 * with.theta_rms);
}

#[test]
fn calibration_removes_the_gyro_bias() {
    let r = standard_run(["+x", "+y", "+z"], 5.0, [1.0, 1.0], 3);
    let b = r.calibration.gyro_bias_rad_s;
    // 1000 samples of σ 0.002 rad/s: the mean's error is 6e-5 rad/s.
    for (got, want) in b.iter().zip([-0.01, 0.02, 0.015]) {
        assert!((got - want).abs() < 3e-4, "{b:?}");
    }
    assert!((r.calibration.pitch_rad - THETA_REST).abs() < 2e-3);
    // Uncalibrated, the 0.02 rad/s bias becomes a pitch offset of bias · τ = 10 mrad.
    let p = params(["+x", "+y", "+z"], 5.0, [1.0, 1.0]);
    let mut sim = Sim::new(3, AxisMap::IDENTITY, 5.0, [1.0, 1.0]);
    let raw = run(&p, &mut sim, false, 20.0);
    eprintln!(
        "theta rms calibrated {:.3} mrad, uncalibrated {:.3} mrad; bias {:?}",
        r.theta_rms * 1e3,
        raw.theta_rms * 1e3,
        b
    );
    // Measured: 0.30 against 9.9 mrad (the predicted 0.02 rad/s · 0.5 s = 10 mrad).
    assert!(r.theta_rms < 1.5e-3);
    assert!(raw.theta_rms > 7e-3);
}

/// Feeds `cal` samples 1..=`n`, 1 ms apart, of the motion `at(t s)`; the status after the last.
fn feed_motion(
    cal: &mut Calibration,
    sim: &mut Sim,
    n: i64,
    at: impl Fn(f64) -> Kin,
) -> CalibrationStatus {
    let mut status = CalibrationStatus::Collecting;
    for i in 1..=n {
        status = cal.feed(&sim.imu(i * DT_NS, &at(i as f64 * 1e-3)));
    }
    status
}

#[test]
fn calibration_refuses_motion_and_can_restart() {
    let cfg = params(["+x", "+y", "+z"], 1.0, [1.0, 1.0])
        .validate()
        .unwrap();
    let mut sim = Sim::new(4, AxisMap::IDENTITY, 1.0, [1.0, 1.0]);
    let mut cal = Calibration::new(&cfg);
    // Rocked by hand: θ = 0.05 sin(2π 2 t).
    let w = TAU * 2.0;
    let status = feed_motion(&mut cal, &mut sim, 1100, |t| Kin {
        th: 0.05 * (w * t).sin(),
        thd: 0.05 * w * (w * t).cos(),
        thdd: -0.05 * w * w * (w * t).sin(),
        ..at_rest()
    });
    assert!(
        matches!(
            status,
            CalibrationStatus::Refused(CalibrationRefused::GyroNoise { axis: 1, .. })
        ),
        "{status:?}"
    );
    assert!(!cal.is_done() && cal.result().is_none());
    // A knock: one sample 1 m/s² off gravity.
    cal.restart();
    assert_eq!(cal.status(), CalibrationStatus::Collecting);
    let mut knock = sim.imu(DT_NS, &at_rest());
    knock.accel_m_s2[2] += 1.0;
    assert!(matches!(
        cal.feed(&knock),
        CalibrationStatus::Refused(CalibrationRefused::AccelNorm { .. })
    ));
    // A slow steady turn on the spot at 1 rad/s: quiet, but no bias is that large.
    cal.restart();
    let status = feed_motion(&mut cal, &mut sim, 1001, |_| Kin {
        psid: 1.0,
        ..at_rest()
    });
    assert!(
        matches!(
            status,
            CalibrationStatus::Refused(CalibrationRefused::GyroBias { axis: 2, .. })
        ),
        "{status:?}"
    );
    // A stamp going backwards.
    cal.restart();
    cal.feed(&sim.imu(5 * DT_NS, &at_rest()));
    assert!(matches!(
        cal.feed(&sim.imu(4 * DT_NS, &at_rest())),
        CalibrationStatus::Refused(CalibrationRefused::Gap { .. })
    ));
    // At rest it finishes after calibration_s.
    cal.restart();
    let mut i = 0;
    while !cal.is_done() {
        i += 1;
        assert!(matches!(
            cal.feed(&sim.imu(i * DT_NS, &at_rest())),
            CalibrationStatus::Collecting | CalibrationStatus::Done(_)
        ));
    }
    assert_eq!(i, 1001);
    assert_eq!(cal.result().unwrap().samples, 1001);
}

#[test]
fn a_rotated_or_upside_down_imu_tracks_as_well() {
    let base = standard_run(["+x", "+y", "+z"], 1.0, [1.0, 1.0], 5);
    // Turned 90° about z (sensor x points left), upside down about x, and on its side.
    for axes in [["-y", "+x", "+z"], ["+x", "-y", "-z"], ["+z", "+x", "+y"]] {
        let r = standard_run(axes, 1.0, [1.0, 1.0], 5);
        eprintln!("{axes:?}: theta rms {:.3} mrad", r.theta_rms * 1e3);
        assert!(r.theta_rms < 1.5e-3, "{axes:?}");
        // Same noise draws, same physics: the same numbers up to rounding.
        assert!((r.theta_rms - base.theta_rms).abs() < 1e-6, "{axes:?}");
    }
    // A wrong map is visible at once: the mean pitch is off by far more than the tolerance.
    let p = params(["+x", "+y", "+z"], 1.0, [1.0, 1.0]);
    let mut sim = Sim::new(
        5,
        AxisMap::parse("imu_axes", &["-y", "+x", "+z"]).unwrap(),
        1.0,
        [1.0, 1.0],
    );
    let wrong = run(&p, &mut sim, true, 5.0);
    assert!(wrong.theta_rms > 0.05, "{}", wrong.theta_rms);
}

#[test]
fn a_mirrored_motor_needs_direction_minus_one() {
    // The left motor is mounted mirrored: its positive turn rolls the wheel backwards.
    let r = standard_run(["+x", "+y", "+z"], 5.0, [-1.0, 1.0], 6);
    eprintln!(
        "mirrored, gear 5: x max {:.5} m, x_dot rms {:.4} m/s, psi max {:.6} rad",
        r.x_max, r.x_dot_rms, r.psi_max
    );
    assert!(
        r.x_max < 0.002 && r.psi_max < 0.002,
        "{} {}",
        r.x_max,
        r.psi_max
    );
    // ẋ's error: the velocity estimate's noise (0.05 turns/s · 2π r / gear / √2) and θ̇'s.
    assert!(r.x_dot_rms < 0.01);
    // Leaving the sign at +1 gets x and ψ badly wrong.
    let p = params(["+x", "+y", "+z"], 5.0, [1.0, 1.0]);
    let mut sim = Sim::new(6, AxisMap::IDENTITY, 5.0, [-1.0, 1.0]);
    let wrong = run(&p, &mut sim, true, 5.0);
    assert!(wrong.x_max > 0.5 && wrong.psi_max > 0.5);
}

#[test]
fn psi_from_the_wheel_difference_matches() {
    let r = standard_run(["+x", "+y", "+z"], 1.0, [1.0, 1.0], 7);
    // One count on each wheel moves ψ by r · 2π/8192 / d = 1.9e-4 rad; rounding both wheels
    // costs at most that.
    let count = R * TAU / COUNTS / D;
    assert!(r.psi_max <= count * 1.01, "{} vs {count}", r.psi_max);
    assert!(r.psi_dot_rms < 3e-3);
}

/// On the bring-up stand one wheel spins and the body stays still: the gyro's ψ̇ is 0 and the
/// wheels' is r (φ̇_R − φ̇_L)/d, with the mirrored motor's direction applied.
#[test]
fn the_wheels_yaw_rate_is_what_the_wheels_did() {
    let cfg = params(["+x", "+y", "+z"], 2.0, [1.0, -1.0])
        .validate()
        .unwrap();
    let mut est = Estimator::new(cfg, &ImuCalibration::NONE);
    let mut sim = Sim::new(9, AxisMap::IDENTITY, 2.0, [1.0, -1.0]);
    assert_eq!(est.wheel_yaw_rate(), 0.0, "before any encoder reading");
    est.update_imu(&sim.imu(1_000_000, &at_rest()));
    let still = WheelEncoder {
        pos_turns: 0.0,
        vel_turns_s: 0.0,
    };
    // The left wheel forwards at 1 wheel turn/s: 2 motor turns/s at gear 2.
    let left = WheelEncoder {
        pos_turns: 0.0,
        vel_turns_s: 2.0,
    };
    est.update_encoders(2_000_000, left, still);
    let expected = R * (0.0 - TAU) / D;
    assert!((est.wheel_yaw_rate() - expected).abs() < 1e-12);
    // The gyro's ψ̇ is its noise, two orders below the wheels' 3.3 rad/s.
    assert!(est.state()[5].abs() < 0.05, "the gyro saw no turn");
    // The mirrored right motor turning backwards rolls the right wheel forwards.
    let right = WheelEncoder {
        pos_turns: 0.0,
        vel_turns_s: -2.0,
    };
    est.update_encoders(3_000_000, still, right);
    assert!((est.wheel_yaw_rate() + expected).abs() < 1e-12);
}

#[test]
fn freshness_and_gaps() {
    let cfg = params(["+x", "+y", "+z"], 1.0, [1.0, 1.0])
        .validate()
        .unwrap();
    let mut est = Estimator::new(cfg, &ImuCalibration::NONE);
    let mut sim = Sim::new(8, AxisMap::IDENTITY, 1.0, [1.0, 1.0]);
    assert_eq!(
        est.fresh(0, 5_000_000),
        Err(StaleInput {
            source: StaleSource::Imu,
            age_ns: None
        })
    );
    est.update_imu(&sim.imu(10_000_000, &at_rest()));
    assert_eq!(
        est.fresh(10_000_000, 5_000_000),
        Err(StaleInput {
            source: StaleSource::Encoders,
            age_ns: None
        })
    );
    let (l, r) = sim.encoders(&at_rest());
    est.update_encoders(11_000_000, l, r);
    assert_eq!(est.fresh(14_000_000, 5_000_000), Ok(()));
    assert_eq!(
        est.ages(16_000_000),
        InputAges {
            imu_ns: Some(6_000_000),
            encoders_ns: Some(5_000_000)
        }
    );
    assert_eq!(
        est.fresh(16_000_000, 5_000_000),
        Err(StaleInput {
            source: StaleSource::Imu,
            age_ns: Some(6_000_000)
        })
    );
    // A stamp that does not advance is ignored; a 50 ms gap is counted, not integrated.
    est.update_imu(&sim.imu(10_000_000, &at_rest()));
    est.update_imu(&sim.imu(60_000_000, &at_rest()));
    est.update_encoders(11_000_000, l, r);
    let st = est.stats();
    assert_eq!(
        (
            st.imu_stamp_regressions,
            st.imu_gaps,
            st.encoder_stamp_regressions
        ),
        (1, 1, 1)
    );
    assert!(est.state().iter().all(|v| v.is_finite()));
}

#[test]
fn config_errors_name_key_value_and_range() {
    let good = params(["+x", "+y", "+z"], 1.0, [1.0, -1.0]);
    assert!(good.validate().is_ok());
    let err = |f: &dyn Fn(&mut EstimatorParams)| {
        let mut p = good.clone();
        f(&mut p);
        p.validate().unwrap_err().to_string()
    };
    assert_eq!(
        err(&|p| p.wheel_radius_m = 50.0),
        "wheel_radius_m = 50: allowed finite, > 0 and <= 1 m"
    );
    assert_eq!(
        err(&|p| p.track_m = f64::NAN),
        "track_m = NaN: allowed finite, > 0 and <= 3 m"
    );
    assert_eq!(
        err(&|p| p.gear_ratio = 0.0),
        "gear_ratio = 0: allowed finite, > 0 and <= 1000 motor turns per wheel turn"
    );
    assert!(err(&|p| p.direction_left = 0.5).starts_with("direction_left = 0.5: allowed 1 or -1"));
    assert!(err(&|p| p.tuning.complementary_tau_s = -1.0).starts_with("complementary_tau_s = -1"));
    assert!(
        err(&|p| p.tuning.accel_gate_zero_m_s2 = 0.4).ends_with("and > accel_gate_full_m_s2 (0.5)"),
    );
    let axes = |a: [&str; 3]| err(&move |p| p.imu_axes = a.map(String::from));
    let e = axes(["+x", "+x", "+z"]);
    assert!(
        e.starts_with("imu_axes = [\"+x\", \"+x\", \"+z\"]: allowed three of"),
        "{e}"
    );
    assert!(e.ends_with("each sensor axis once"), "{e}");
    assert!(axes(["x", "+y", "+z"]).contains("allowed three of"));
    assert!(axes(["+x", "+y", "+w"]).contains("allowed three of"));
    let e = axes(["+x", "-y", "+z"]);
    assert!(e.contains("mirror image (determinant -1)"), "{e}");
    let e = axes(["+y", "+x", "+z"]);
    assert!(e.contains("mirror image"), "{e}");
    // Rotations pass, and to_sensor inverts to_body.
    for a in [
        ["-y", "+x", "+z"],
        ["+x", "-y", "-z"],
        ["+z", "+x", "+y"],
        ["-x", "-y", "+z"],
    ] {
        let m = AxisMap::parse("imu_axes", &a).unwrap();
        assert_eq!(m.to_body(m.to_sensor([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0]);
    }
    let m = AxisMap::parse("imu_axes", &["-y", "+x", "+z"]).unwrap();
    assert_eq!(m.to_body([1.0, 2.0, 3.0]), [-2.0, 1.0, 3.0]);
}

#[test]
fn wrap_keeps_angles_in_the_half_open_circle() {
    for (a, w) in [
        (0.0, 0.0),
        (PI, PI),
        (-PI, PI),
        (1.5 * PI, -0.5 * PI),
        (-1.5 * PI, 0.5 * PI),
        (7.0, 7.0 - TAU),
    ] {
        assert!((wrap(a) - w).abs() < 1e-12, "{a} -> {}", wrap(a));
    }
}
