//! Bring-up: with the wheels off the ground, a small, time-limited current in one wheel at a
//! time, and the judgement of whether the samples show that wheel turning the documented way.
//!
//! "The documented way" is the model's, not a guess: eq. 2's input matrix B
//! (`balance_control::model`, columns [i_L, i_R]) has the rows x: K_m/r, K_m/r and
//! ψ: −K_m d/(2r), +K_m d/(2r). So positive current in either wheel drives x forward, in the
//! left wheel turns ψ negative (clockwise seen from above) and in the right wheel positive.
//! With the wheels off the ground and the body held, each wheel spins on its own,
//! J φ̈ = K_m i − cα φ̇, and the driver's encoder formulas x = r(φ_L + φ_R)/2 + rθ and
//! ψ = r(φ_R − φ_L)/d turn that into x_dot and ψ_dot with the same signs as B's column. The
//! loop ([`crate::control_loop`]) feeds every accepted sample of a pulse to a [`Pulse`];
//! [`judge`] compares the mean change of x_dot and ψ_dot with [`documented_response`].
//!
//! Nothing here allocates: the loop runs it on the real-time thread.

use balance_client::RequestVerdict;
use balance_control::{RobotParams, Wheel};

use crate::config::BringUpConfig;

/// The sign of a measured change, with changes smaller than the motion threshold as zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sign {
    Negative,
    Zero,
    Positive,
}

impl Sign {
    /// The sign of `value`, [`Sign::Zero`] when |value| is below `threshold`.
    pub fn of(value: f64, threshold: f64) -> Sign {
        if value.abs() < threshold {
            Sign::Zero
        } else if value > 0.0 {
            Sign::Positive
        } else {
            Sign::Negative
        }
    }

    /// `> 0`, `< 0` or `= 0`, as the reports write the documented signs.
    pub const fn relation(self) -> &'static str {
        match self {
            Sign::Negative => "< 0",
            Sign::Zero => "= 0",
            Sign::Positive => "> 0",
        }
    }
}

/// How x_dot and ψ_dot respond to positive current in one wheel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Response {
    pub x_dot: Sign,
    pub yaw_rate: Sign,
}

/// The rows of B are the generalized coordinates q = [x, θ, ψ].
const B_ROW_X: usize = 0;
const B_ROW_PSI: usize = 2;

/// The documented response to positive current in `wheel`: the signs of its column of eq. 2's
/// B, rows x and ψ. They are the same for every valid robot (K_m, r and d are positive), but
/// are read from the model so that the sign convention has one source.
pub fn documented_response(robot: &RobotParams, wheel: Wheel) -> Response {
    let b = robot.matrices(&[0.0; 6]).b;
    let column = match wheel {
        Wheel::Left => 0,
        Wheel::Right => 1,
    };
    Response {
        x_dot: Sign::of(b[B_ROW_X][column], 0.0),
        yaw_rate: Sign::of(b[B_ROW_PSI][column], 0.0),
    }
}

/// What the loop needs to run and judge a pulse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BringUpParams {
    /// Current of the pulse, A (`limits.bringup_current_a`).
    pub current_a: f64,
    /// Length of the pulse on the daemon's clock, ns (`limits.bringup_duration_ms`).
    pub duration_ns: u64,
    /// Rim speed that tells motion from noise, m/s (`limits.bringup_min_speed_m_s`).
    pub min_speed_m_s: f64,
    /// The robot model's d, m: converts ψ_dot into the wheels' speed difference.
    pub track_width_m: f64,
    /// [`documented_response`] of the left and the right wheel.
    pub documented: [Response; 2],
}

impl BringUpParams {
    /// The parameters of `config` for `robot` (the model the controller uses).
    pub fn new(config: &BringUpConfig, robot: &RobotParams) -> BringUpParams {
        BringUpParams {
            current_a: config.current_a,
            duration_ns: config.duration_ns,
            min_speed_m_s: config.min_speed_m_s,
            track_width_m: robot.d,
            documented: [
                documented_response(robot, Wheel::Left),
                documented_response(robot, Wheel::Right),
            ],
        }
    }

    /// The documented response of `wheel`.
    pub const fn documented(&self, wheel: Wheel) -> Response {
        match wheel {
            Wheel::Left => self.documented[0],
            Wheel::Right => self.documented[1],
        }
    }

    /// Both wheels slower than the motion threshold at these rates (x_dot m/s, ψ_dot rad/s):
    /// the rim speeds are x_dot ∓ ψ_dot d/2 (left, right), from x_dot = (v_L + v_R)/2 and
    /// ψ_dot = (v_R − v_L)/d.
    pub fn at_rest(&self, x_dot_m_s: f64, yaw_rate_rad_s: f64) -> bool {
        let half_track = self.track_width_m / 2.0;
        let left = x_dot_m_s - yaw_rate_rad_s * half_track;
        let right = x_dot_m_s + yaw_rate_rad_s * half_track;
        left.abs() < self.min_speed_m_s && right.abs() < self.min_speed_m_s
    }

    /// The response the mean changes show: one wheel at the threshold speed v changes x_dot
    /// by v/2 and ψ_dot by v/d, so those are the thresholds of [`Sign::of`].
    pub fn seen(&self, mean_x_dot_m_s: f64, mean_yaw_rate_rad_s: f64) -> Response {
        Response {
            x_dot: Sign::of(mean_x_dot_m_s, self.min_speed_m_s / 2.0),
            yaw_rate: Sign::of(mean_yaw_rate_rad_s, self.min_speed_m_s / self.track_width_m),
        }
    }
}

/// The result of a pulse in `wheel` that ran its full length, from the mean change of x_dot
/// and ψ_dot over its samples.
pub fn judge(
    params: &BringUpParams,
    wheel: Wheel,
    mean_x_dot_m_s: f64,
    mean_yaw_rate_rad_s: f64,
) -> RequestVerdict {
    let seen = params.seen(mean_x_dot_m_s, mean_yaw_rate_rad_s);
    let documented = params.documented(wheel);
    match (seen.x_dot, seen.yaw_rate) {
        (Sign::Zero, Sign::Zero) => RequestVerdict::BringUpNoMotion,
        (Sign::Zero, _) | (_, Sign::Zero) => RequestVerdict::BringUpInconsistent,
        (x, yaw) => match (x == documented.x_dot, yaw == documented.yaw_rate) {
            (true, true) => RequestVerdict::BringUpAsDocumented,
            (false, false) => RequestVerdict::BringUpReversed,
            (true, false) => RequestVerdict::BringUpYawReversed,
            (false, true) => RequestVerdict::BringUpForwardReversed,
        },
    }
}

/// A running pulse: when it ends, and what its samples showed so far.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pulse {
    pub wheel: Wheel,
    /// The `seq` of the request that started it: its result is reported under that seq.
    pub request_seq: u64,
    /// Daemon clock when the request was taken, ns.
    pub started_ns: u64,
    /// `started_ns` + `limits.bringup_duration_ms`: no current from then on.
    pub ends_ns: u64,
    /// x_dot and ψ_dot of the pulse's first sample, measured before its current acted.
    baseline: Option<[f64; 2]>,
    /// Sums of the changes from the baseline of every later sample.
    sums: [f64; 2],
    /// Samples after the baseline.
    samples: u64,
}

impl Pulse {
    /// A pulse in `wheel` for the request `request_seq`, taken at `now_ns`.
    pub fn start(wheel: Wheel, request_seq: u64, now_ns: u64, params: &BringUpParams) -> Pulse {
        Pulse {
            wheel,
            request_seq,
            started_ns: now_ns,
            ends_ns: now_ns.saturating_add(params.duration_ns),
            baseline: None,
            sums: [0.0; 2],
            samples: 0,
        }
    }

    /// Whether the pulse's time is up at `now_ns`.
    pub const fn is_over(&self, now_ns: u64) -> bool {
        now_ns >= self.ends_ns
    }

    /// Takes one accepted sample's x_dot (m/s) and ψ_dot (rad/s). The first is the baseline:
    /// the command that answers it is the first with current.
    pub fn observe(&mut self, x_dot_m_s: f64, yaw_rate_rad_s: f64) {
        match self.baseline {
            None => self.baseline = Some([x_dot_m_s, yaw_rate_rad_s]),
            Some([x0, yaw0]) => {
                self.sums[0] += x_dot_m_s - x0;
                self.sums[1] += yaw_rate_rad_s - yaw0;
                self.samples += 1;
            }
        }
    }

    /// What the pulse showed: judged when it ran its full length (`completed`) and has
    /// samples after the baseline, [`RequestVerdict::BringUpAborted`] otherwise.
    pub fn report(&self, completed: bool, params: &BringUpParams) -> PulseReport {
        let n = self.samples.max(1) as f64;
        let (mean_x_dot_m_s, mean_yaw_rate_rad_s) = (self.sums[0] / n, self.sums[1] / n);
        let result = if completed && self.samples > 0 {
            judge(params, self.wheel, mean_x_dot_m_s, mean_yaw_rate_rad_s)
        } else {
            RequestVerdict::BringUpAborted
        };
        PulseReport {
            wheel: self.wheel,
            request_seq: self.request_seq,
            samples: self.samples,
            mean_x_dot_m_s,
            mean_yaw_rate_rad_s,
            documented: params.documented(self.wheel),
            result,
        }
    }
}

/// What one pulse did, carried by the transition that ended it to the log and, as a verdict
/// entry under the request's seq, to telemetry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PulseReport {
    pub wheel: Wheel,
    pub request_seq: u64,
    /// Samples after the baseline.
    pub samples: u64,
    /// Mean change of x_dot from the baseline, m/s (0 without samples).
    pub mean_x_dot_m_s: f64,
    /// Mean change of ψ_dot from the baseline, rad/s (0 without samples).
    pub mean_yaw_rate_rad_s: f64,
    pub documented: Response,
    /// A bring-up result ([`RequestVerdict::is_bringup_result`]).
    pub result: RequestVerdict,
}

impl PulseReport {
    /// The log line's text: `bring-up left (seq 7): the wheel turned the documented way; mean
    /// change over 399 samples x_dot +0.412 m/s, psi_dot -4.336 rad/s (documented x_dot > 0,
    /// psi_dot < 0)`.
    pub fn describe(&self) -> String {
        format!(
            "bring-up {} (seq {}): {}; mean change over {} samples x_dot {:+.3} m/s, psi_dot \
             {:+.3} rad/s (documented x_dot {}, psi_dot {})",
            self.wheel.name(),
            self.request_seq,
            self.result.describe(),
            self.samples,
            self.mean_x_dot_m_s,
            self.mean_yaw_rate_rad_s,
            self.documented.x_dot.relation(),
            self.documented.yaw_rate.relation(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> BringUpParams {
        BringUpParams::new(
            &BringUpConfig {
                current_a: 0.3,
                duration_ns: 400_000_000,
                min_speed_m_s: 0.02,
            },
            &RobotParams::default(),
        )
    }

    #[test]
    fn the_documented_response_is_eq_2s_input_matrix() {
        // Positive current drives x forward in both wheels; the left turns ψ negative
        // (clockwise from above), the right positive.
        let p = params();
        assert_eq!(
            p.documented(Wheel::Left),
            Response {
                x_dot: Sign::Positive,
                yaw_rate: Sign::Negative
            }
        );
        assert_eq!(
            p.documented(Wheel::Right),
            Response {
                x_dot: Sign::Positive,
                yaw_rate: Sign::Positive
            }
        );
    }

    #[test]
    fn every_wiring_fault_of_one_wheel_has_its_own_result() {
        let p = params();
        // One wheel turning at rim speed v changes x_dot by v/2 and ψ_dot by ∓v/d.
        let (v, d) = (0.5, p.track_width_m);
        let left_forward = (v / 2.0, -v / d);
        let right_forward = (v / 2.0, v / d);
        let cases = [
            (
                Wheel::Left,
                left_forward,
                RequestVerdict::BringUpAsDocumented,
            ),
            (
                Wheel::Right,
                right_forward,
                RequestVerdict::BringUpAsDocumented,
            ),
            // The current (or the encoder) of that wheel has the wrong sign.
            (
                Wheel::Left,
                (-left_forward.0, -left_forward.1),
                RequestVerdict::BringUpReversed,
            ),
            // The left current drove the right wheel (or ψ's sign is flipped).
            (
                Wheel::Left,
                right_forward,
                RequestVerdict::BringUpYawReversed,
            ),
            // The right current drove the left wheel backwards (or x's sign is flipped).
            (
                Wheel::Right,
                (-left_forward.0, -left_forward.1),
                RequestVerdict::BringUpForwardReversed,
            ),
            (Wheel::Left, (0.004, 0.05), RequestVerdict::BringUpNoMotion),
            // Both wheels forward: x moved, ψ did not.
            (Wheel::Left, (v, 0.0), RequestVerdict::BringUpInconsistent),
        ];
        for (wheel, (x_dot, yaw_rate), expected) in cases {
            assert_eq!(
                judge(&p, wheel, x_dot, yaw_rate),
                expected,
                "{wheel:?} {x_dot} {yaw_rate}"
            );
            assert!(expected.is_bringup_result());
        }
    }

    #[test]
    fn a_pulse_is_judged_on_the_change_from_its_first_sample() {
        let p = params();
        let mut pulse = Pulse::start(Wheel::Right, 9, 1_000, &p);
        assert_eq!(pulse.ends_ns, 1_000 + 400_000_000);
        assert!(!pulse.is_over(pulse.ends_ns - 1) && pulse.is_over(pulse.ends_ns));
        // A wheel still coasting at the start is not what the pulse did.
        pulse.observe(0.1, 1.0);
        for k in 1..=10 {
            let dv = 0.05 * k as f64;
            pulse.observe(0.1 + dv / 2.0, 1.0 + dv / p.track_width_m);
        }
        let report = pulse.report(true, &p);
        assert_eq!(report.samples, 10);
        assert!((report.mean_x_dot_m_s - 0.1375).abs() < 1e-12);
        assert_eq!(report.result, RequestVerdict::BringUpAsDocumented);
        assert_eq!(report.request_seq, 9);
        assert_eq!(
            pulse.report(false, &p).result,
            RequestVerdict::BringUpAborted
        );
        let empty = Pulse::start(Wheel::Left, 1, 0, &p);
        assert_eq!(
            empty.report(true, &p).result,
            RequestVerdict::BringUpAborted
        );
        assert!(report.describe().starts_with(
            "bring-up right (seq 9): the wheel turned the documented way; mean change over 10 \
             samples x_dot +0.138 m/s"
        ));
    }

    #[test]
    fn the_wheels_are_at_rest_only_when_both_are_slower_than_the_threshold() {
        let p = params();
        assert!(p.at_rest(0.0, 0.0));
        assert!(p.at_rest(0.009, 0.01));
        // The left wheel at 0.03 m/s, the right at rest: x_dot 0.015, ψ_dot −0.03/d.
        assert!(!p.at_rest(0.015, -0.03 / p.track_width_m));
        assert!(!p.at_rest(-0.03, 0.0));
    }
}
