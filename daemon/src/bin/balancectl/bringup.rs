//! `balancectl bringup --wheels-off-ground`: the wiring check before the first balance.
//!
//! For the left wheel, then the right, it asks the daemon for a bring-up pulse
//! (`Request::BringUpLeft`/`BringUpRight`), which the daemon runs on its own clock and judges
//! from every sample of the pulse; the result comes back as a second verdict entry under the
//! request's seq. This side only asks, waits and explains: what each result means for the
//! driver's wiring and encoder formulas, and what to change. The pulse itself never depends on
//! this process: killed half-way, the daemon still ends the pulse on time.

use std::io::{self, Write as _};
use std::time::{Duration, Instant};

use balance_client::{Monitor, Request, RequestVerdict, Telemetry, VerdictWait};
use balance_control::{RobotParams, Wheel};
use balanced::bringup::{documented_response, Response};
use balanced::config::keys;

use super::{
    mode_text, receive_failure, refusal_text, require_telemetry, unknown_verdict, verdict, Cli,
    CommandRunError,
};

/// How often a request refused because a wheel still turns is sent again while the wheels
/// coast to rest.
const SETTLE_RETRY: Duration = Duration::from_millis(500);

/// The longest a pulse can last (the largest `limits.bringup_duration_ms`): how long after the
/// start this side waits for the result, beyond `--timeout-ms`.
const LONGEST_PULSE: Duration = Duration::from_millis(keys::BRINGUP_DURATION_MS.kind.max as u64);

/// Refuses without the confirmation, before anything is sent: the pulse turns each wheel.
pub fn confirm(wheels_off_ground: bool) -> Result<(), CommandRunError> {
    if wheels_off_ground {
        return Ok(());
    }
    Err(CommandRunError::Usage(
        "bringup turns each wheel in turn with a small current: lift the robot so that both \
         wheels are off the ground (on a stand, or on its back) and nothing touches them, then \
         confirm with `balancectl bringup --wheels-off-ground`"
            .to_owned(),
    ))
}

/// What one wheel's pulse found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WheelResult {
    pub wheel: Wheel,
    pub result: RequestVerdict,
    /// x_dot, m/s, and ψ_dot, rad/s, in the telemetry that carried the result: the wheels
    /// just after the pulse.
    pub x_dot_m_s: f64,
    pub yaw_rate_rad_s: f64,
}

/// Both pulses, left then right, each reported on stdout as it ends; exit 0 only when both
/// wheels turned the documented way.
pub fn run(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    settle_timeout: Duration,
) -> Result<(), CommandRunError> {
    require_telemetry(monitor, cli, timeout)?;
    let mut results = Vec::with_capacity(2);
    for wheel in Wheel::BOTH {
        say(&format!(
            "{} wheel: pulse; it should turn forwards (its top towards the robot's front)",
            wheel.name()
        ));
        let result = pulse(monitor, cli, timeout, settle_timeout, wheel)?;
        say(&result_line(&result));
        results.push(result);
        if result.result == RequestVerdict::BringUpAborted {
            break;
        }
    }
    if let [left, right] = results[..] {
        if let Some(both) = diagnosis(left.result, right.result) {
            say(&format!("both wheels: {both}"));
        }
    }
    let robot = &cli.robot_name;
    if results
        .iter()
        .any(|r| r.result == RequestVerdict::BringUpAborted)
    {
        return Err(CommandRunError::Aborted(format!(
            "bringup of robot {robot}: a pulse was aborted (zero current, mode now {}); fix \
             what stopped it and run bringup again",
            mode_text(
                &monitor
                    .latest_telemetry()
                    .ok()
                    .flatten()
                    .unwrap_or_default()
            )
        )));
    }
    let wrong: Vec<&str> = results
        .iter()
        .filter(|r| r.result != RequestVerdict::BringUpAsDocumented)
        .map(|r| r.wheel.name())
        .collect();
    if wrong.is_empty() {
        say(&format!(
            "bringup of robot {robot}: both wheels turn the documented way"
        ));
        return Ok(());
    }
    Err(CommandRunError::NotAsDocumented(format!(
        "bringup of robot {robot}: the {} wheel{} did not turn the documented way; fix the \
         driver as printed above and run bringup again",
        wrong.join(" and "),
        if wrong.len() > 1 { "s" } else { "" }
    )))
}

/// One pulse: asked for (again while a wheel still coasts, up to `settle_timeout`), then its
/// result awaited.
fn pulse(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    settle_timeout: Duration,
    wheel: Wheel,
) -> Result<WheelResult, CommandRunError> {
    match start_pulse(monitor, cli, timeout, settle_timeout, wheel)? {
        PulseStart::Accepted { seq } => await_pulse_result(monitor, cli, timeout, wheel, seq),
        PulseStart::AlreadyEnded(result) => Ok(result),
    }
}

/// How the daemon answered the request for a pulse.
enum PulseStart {
    /// The pulse runs; its result will be the request's second answer.
    Accepted { seq: u64 },
    /// The pulse ended (aborted) before the verdict was read; its result is the answer.
    AlreadyEnded(WheelResult),
}

/// Sends the pulse's request until the daemon accepts it, retrying while a wheel still coasts
/// (up to `settle_timeout`), and says once that it is waiting.
fn start_pulse(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    settle_timeout: Duration,
    wheel: Wheel,
) -> Result<PulseStart, CommandRunError> {
    let request = match wheel {
        Wheel::Left => Request::BringUpLeft,
        Wheel::Right => Request::BringUpRight,
    };
    let robot = &cli.robot_name;
    let settle_deadline = Instant::now() + settle_timeout;
    let mut told_to_wait = false;
    loop {
        let seq = monitor.send_request(request).map_err(|e| {
            CommandRunError::Unreachable(format!(
                "cannot send bringup ({} wheel) to robot {robot}: {e}",
                wheel.name()
            ))
        })?;
        let sent = format!("sent bringup to robot {robot} (seq {seq})");
        let (entry, telemetry) = verdict(monitor, cli, timeout, seq, &sent)?;
        match entry.decode_verdict() {
            Ok(RequestVerdict::BringUpWheelsTurning) if Instant::now() < settle_deadline => {
                if !told_to_wait {
                    say(&format!(
                        "{} wheel: waiting for both wheels to stop (up to {} ms)",
                        wheel.name(),
                        settle_timeout.as_millis()
                    ));
                    told_to_wait = true;
                }
                std::thread::sleep(SETTLE_RETRY);
            }
            Ok(verdict) if verdict.is_accepted() => return Ok(PulseStart::Accepted { seq }),
            // A result in place of the verdict: the pulse ended (aborted) before the verdict
            // was read; it is the answer.
            Ok(verdict) if verdict.is_bringup_result() => {
                return Ok(PulseStart::AlreadyEnded(wheel_result(
                    wheel, verdict, &telemetry,
                )))
            }
            Ok(verdict) => {
                return Err(CommandRunError::Refused(refusal_text(
                    "bringup", robot, seq, verdict, &telemetry,
                )))
            }
            Err(e) => return Err(unknown_verdict("bringup", robot, seq, e, &telemetry)),
        }
    }
}

/// The result arrives as the request's second answer once the daemon's clock ends the
/// pulse.
fn await_pulse_result(
    monitor: &mut Monitor,
    cli: &Cli,
    timeout: Duration,
    wheel: Wheel,
    seq: u64,
) -> Result<WheelResult, CommandRunError> {
    let robot = &cli.robot_name;
    let deadline = Instant::now() + LONGEST_PULSE + timeout;
    loop {
        let now = Instant::now();
        let outcome = match monitor.wait_verdict(seq, deadline.saturating_duration_since(now)) {
            Ok(outcome) => outcome,
            Err(e) if e.is_interrupt() => continue,
            Err(e) => return Err(receive_failure(cli, e)),
        };
        match outcome {
            VerdictWait::Verdict { entry, telemetry } => {
                if let Ok(result) = entry.decode_verdict() {
                    if result.is_bringup_result() {
                        return Ok(wheel_result(wheel, result, &telemetry));
                    }
                }
            }
            VerdictWait::NotTaken if Instant::now() < deadline => {}
            VerdictWait::NotTaken => {
                let mode = monitor
                    .status(timeout)
                    .ok()
                    .flatten()
                    .map_or_else(|| "unknown".to_owned(), |t| mode_text(&t));
                return Err(CommandRunError::Unconfirmed(format!(
                    "bringup: the daemon of robot {robot} started the {} wheel's pulse (seq \
                     {seq}) but its result did not come within {} ms (mode now {mode}): check \
                     `balancectl status` and the daemon's log",
                    wheel.name(),
                    (LONGEST_PULSE + timeout).as_millis(),
                )));
            }
        }
    }
}

/// `result` with the wheels' speeds from the telemetry that carried it.
fn wheel_result(wheel: Wheel, result: RequestVerdict, telemetry: &Telemetry) -> WheelResult {
    WheelResult {
        wheel,
        result,
        x_dot_m_s: telemetry.state[Telemetry::STATE_X_DOT],
        yaw_rate_rad_s: telemetry.state[Telemetry::STATE_PSI_DOT],
    }
}

/// The documented response of `wheel`, from the model (the signs do not depend on the
/// robot's numbers).
fn documented(wheel: Wheel) -> Response {
    documented_response(&RobotParams::default(), wheel)
}

/// `left wheel: ok (x_dot +0.75 m/s, ψ_dot -7.89 rad/s at the pulse's end, as documented:
/// x_dot > 0, ψ_dot < 0)`, or what is wrong and what to change.
pub fn result_line(r: &WheelResult) -> String {
    let w = r.wheel.name();
    let o = r.wheel.other().name();
    let doc = documented(r.wheel);
    let seen = format!(
        "x_dot {:+.2} m/s, \u{3c8}_dot {:+.2} rad/s at the pulse's end; documented: x_dot {}, \
         \u{3c8}_dot {}",
        r.x_dot_m_s,
        r.yaw_rate_rad_s,
        doc.x_dot.relation(),
        doc.yaw_rate.relation()
    );
    let verdict = match r.result {
        RequestVerdict::BringUpAsDocumented => return format!("{w} wheel: ok ({seen})"),
        RequestVerdict::BringUpReversed => format!(
            "REVERSED: x_dot and \u{3c8}_dot both have the wrong sign. In the driver, negate \
             the {w} motor current if the {w} wheel turned backwards, or the {w} encoder's sign \
             if it turned forwards"
        ),
        RequestVerdict::BringUpYawReversed => format!(
            "\u{3c8}_dot has the wrong sign, x_dot the right one: the {w} current drove the {o} \
             wheel (swap the motor channels), or the encoder channels are swapped, or the \
             driver's yaw formula has its sign flipped (\u{3c8} = r(\u{3c6}_R - \u{3c6}_L)/d)"
        ),
        RequestVerdict::BringUpForwardReversed => format!(
            "x_dot has the wrong sign, \u{3c8}_dot the right one: the {w} current drove the {o} \
             wheel backwards (swap the motor channels and negate that current), or the \
             driver's x formula has its sign flipped (x = r(\u{3c6}_L + \u{3c6}_R)/2 + r\u{3b8})"
        ),
        RequestVerdict::BringUpNoMotion => format!(
            "NO MOTION: x_dot and \u{3c8}_dot changed by less than one wheel at \
             limits.bringup_min_speed_m_s gives. Check that the {w} motor is powered and \
             enabled, that limits.bringup_current_a turns a free wheel, and that the driver \
             reads the encoders"
        ),
        RequestVerdict::BringUpInconsistent => format!(
            "INCONSISTENT: one of x_dot and \u{3c8}_dot moved and the other did not, which one \
             wheel alone never gives: the {w} current reaches both motors, or the driver's x \
             or \u{3c8} does not follow the encoders (x = r(\u{3c6}_L + \u{3c6}_R)/2 + r\u{3b8}, \
             \u{3c8} = r(\u{3c6}_R - \u{3c6}_L)/d)"
        ),
        RequestVerdict::BringUpAborted => "ABORTED: the daemon cut the pulse short (stale or \
             rejected samples, a stall, disarm or shutdown; its log says which) and commanded \
             zero current"
            .to_owned(),
        other => format!("unexpected result {other:?}"),
    };
    format!("{w} wheel: {verdict} ({seen})")
}

/// What the two results together say beyond each alone: the same sign wrong for both wheels
/// points at one cause on the driver's side.
pub fn diagnosis(left: RequestVerdict, right: RequestVerdict) -> Option<&'static str> {
    match (left, right) {
        (RequestVerdict::BringUpYawReversed, RequestVerdict::BringUpYawReversed) => Some(
            "\u{3c8}_dot is wrong and x_dot right for both: left and right are swapped (if the \
             right wheel turned on the left pulse, swap the motor channels; if the left one did, \
             swap the encoder channels), or the yaw formula's sign is flipped",
        ),
        (RequestVerdict::BringUpForwardReversed, RequestVerdict::BringUpForwardReversed) => Some(
            "x_dot is wrong and \u{3c8}_dot right for both: the x formula's sign is flipped, or \
             the motor channels are swapped and both currents negated",
        ),
        (RequestVerdict::BringUpReversed, RequestVerdict::BringUpReversed) => Some(
            "both reversed: negate both motor currents (or both encoder signs, if the wheels \
             turned forwards)",
        ),
        _ => None,
    }
}

/// One line on stdout; a closed pipe is ignored, as everywhere in balancectl.
fn say(line: &str) {
    let mut out = io::stdout().lock();
    let _ = writeln!(out, "{line}");
    let _ = out.flush();
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(wheel: Wheel, result: RequestVerdict) -> String {
        result_line(&WheelResult {
            wheel,
            result,
            x_dot_m_s: 0.5,
            yaw_rate_rad_s: -5.0,
        })
    }

    #[test]
    fn each_result_names_the_wheel_and_the_fix() {
        assert!(
            line(Wheel::Left, RequestVerdict::BringUpAsDocumented).starts_with(
                "left wheel: ok (x_dot +0.50 m/s, \u{3c8}_dot -5.00 rad/s at the pulse's end; \
             documented: x_dot > 0, \u{3c8}_dot < 0)"
            )
        );
        let reversed = line(Wheel::Left, RequestVerdict::BringUpReversed);
        assert!(reversed.starts_with("left wheel: REVERSED"), "{reversed}");
        assert!(
            reversed.contains("negate the left motor current"),
            "{reversed}"
        );
        assert!(reversed.contains("the left encoder's sign"), "{reversed}");
        let swapped = line(Wheel::Right, RequestVerdict::BringUpYawReversed);
        assert!(
            swapped.contains("the right current drove the left wheel"),
            "{swapped}"
        );
        assert!(line(Wheel::Right, RequestVerdict::BringUpNoMotion).contains("NO MOTION"));
        assert!(line(Wheel::Right, RequestVerdict::BringUpAsDocumented)
            .contains("documented: x_dot > 0, \u{3c8}_dot > 0"));
    }

    #[test]
    fn the_same_sign_wrong_in_both_wheels_is_one_diagnosis() {
        assert!(diagnosis(
            RequestVerdict::BringUpYawReversed,
            RequestVerdict::BringUpYawReversed
        )
        .is_some_and(|d| d.contains("swapped")));
        assert_eq!(
            diagnosis(
                RequestVerdict::BringUpReversed,
                RequestVerdict::BringUpAsDocumented
            ),
            None
        );
    }

    #[test]
    fn without_the_confirmation_nothing_is_sent() {
        let err = confirm(false).unwrap_err();
        assert!(
            matches!(&err, CommandRunError::Usage(m) if m.contains("--wheels-off-ground")),
            "{err:?}"
        );
        assert!(confirm(true).is_ok());
    }
}
