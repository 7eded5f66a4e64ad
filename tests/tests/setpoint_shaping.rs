//! A setpoint is a trajectory the robot can follow: whatever an operator sends, the daemon
//! either refuses it with a verdict that names the reason, or shapes it into a reference the
//! robot follows without falling.
//!
//! Proven on the offline simulator, not sampled on a real process: the plant is
//! balance-plant's `SimulatedPlant` (RK4 on eq. 2, the simulator `balance-sim run` steps), and
//! every setpoint goes through the daemon's own intake and loop body (`ControlLoop::on_request`
//! and `on_sample`, built by `DaemonConfig::loop_params` from the shipped config/balanced.toml,
//! with its controller, gains, limits and reference), so the envelope, the shaper and the
//! controller under test are the ones the daemon runs. Setpoints carry any kind code and any
//! f64 (±1e308, NaN, infinities, subnormals), both axes and θ_d, at arbitrary arrival times.
//! After every cycle: no fall (the true pitch inside `limits.fall_angle_deg`), no fault of the
//! daemon, a finite current, and a reference inside the rate and acceleration limits.

use balance_client::{Mode, PublisherPort, RequestVerdict, Setpoint, StateReading, TrajectoryWire};
use balance_control::config::{load_gains, load_robot};
use balance_control::reference::ReferencePlan;
use balance_control::{AnyController, ControllerKind, RobotParams, WheelCurrents};
use balance_plant::closed_loop::has_fallen;
use balance_plant::plant::SimulatedPlant;
use balance_plant::scenario::Scenario;
use balance_tests::config_file;
use balanced::config::DaemonConfig;
use balanced::control_loop::ControlLoop;
use proptest::prelude::*;

/// The one driver's publisher port: every sample comes from it.
const DRIVER: PublisherPort = PublisherPort::from_raw(1);

/// The driver session of the simulated robot's samples.
const SESSION: u64 = 7;
/// Stamps start here, not at 0, as a monotonic clock would.
const START_NS: u64 = 1_000_000_000;

/// The shipped config, the controller `kind` built from its robot and gains files, and the
/// loop the daemon would run with them.
fn daemon(kind: ControllerKind) -> (ControlLoop, DaemonConfig, RobotParams) {
    let config = DaemonConfig::load(&config_file("balanced.toml")).expect("the shipped config");
    let robot = load_robot(&config.robot_model).expect("its robot model");
    let gains = load_gains(&config.gains, &robot).expect("its gains").gains;
    let controller = AnyController::build(kind, robot, &gains).expect("the controller");
    let plan = ReferencePlan {
        x: config.reference.x,
        theta_d: config.reference.theta_d_rad,
        psi: config.reference.psi,
    };
    let params = config.loop_params(&robot);
    let control = ControlLoop::new(controller, params, plan).expect("the loop");
    (control, config, robot)
}

/// The nominal robot upright at rest, stepped with one RK4 step per control period (the
/// robot's fastest time constant is 108 ms, a hundred periods).
fn plant(robot: &RobotParams, period_ns: u64) -> SimulatedPlant {
    let period_s = period_ns as f64 * 1e-9;
    let text = format!("duration_s = 600\ncontrol_period_s = {period_s}\nsubstep_s = {period_s}\n");
    Scenario::parse("setpoint_shaping", &text)
        .expect("the test's scenario")
        .plant(robot)
        .expect("its plant")
}

/// What a run saw.
#[derive(Debug, Default)]
struct Outcome {
    max_pitch_rad: f64,
    verdicts: Vec<RequestVerdict>,
}

/// Runs the daemon's loop body on the simulated robot for `steps` periods, handing it each
/// setpoint of `setpoints` (arrival step, setpoint; in order) as the control thread would,
/// before the cycle of its step, and checks every cycle.
fn run(kind: ControllerKind, setpoints: &[(u64, Setpoint)], steps: u64) -> Outcome {
    let (mut control, config, robot) = daemon(kind);
    let period = config.control_loop.period_ns();
    let limits = control.params().envelope.shaping_limits();
    let fall_rad = config.limits.fall_angle_rad;
    let mut plant = plant(&robot, period);
    let mut outcome = Outcome::default();
    let mut next = setpoints.iter().peekable();
    for k in 0..steps {
        let now = START_NS + k * period;
        while let Some((_, setpoint)) = next.next_if(|(at, _)| *at <= k) {
            let mut setpoint = *setpoint;
            setpoint.seq = now;
            let verdict = control.on_request(&setpoint, now);
            outcome.verdicts.push(verdict);
        }
        let s = plant.measure();
        let sample = StateReading::from_state_array(s).sample(k + 1, SESSION, now);
        let out = control.on_sample(&sample, DRIVER, now);
        let (left, right) = (out.command.i_left_a, out.command.i_right_a);
        let what = || format!("{kind} step {k}, after {:?}: {out:?}", outcome.verdicts);
        assert!(left.is_finite() && right.is_finite(), "{}", what());
        assert_eq!(control.mode(), Mode::Balancing, "{}", what());
        let r = out.record.reference;
        assert!(r.iter().all(|v| v.is_finite()), "{}", what());
        assert!(r[1].abs() <= limits.x.rate_max, "x_d_dot: {}", what());
        assert!(r[2].abs() <= limits.x.accel_max, "x_d_ddot: {}", what());
        assert!(r[7].abs() <= limits.psi.rate_max, "psi_d_dot: {}", what());
        assert!(r[8].abs() <= limits.psi.accel_max, "psi_d_ddot: {}", what());
        plant.apply(WheelCurrents {
            left_a: left,
            right_a: right,
        });
        plant.advance_period();
        let truth = plant.true_state();
        assert!(!has_fallen(&truth), "the robot fell: {}", what());
        let pitch = truth[2].abs();
        assert!(pitch < fall_rad, "pitch {pitch} rad: {}", what());
        outcome.max_pitch_rad = outcome.max_pitch_rad.max(pitch);
    }
    outcome
}

fn x_only(x: TrajectoryWire) -> Setpoint {
    Setpoint::new(x, TrajectoryWire::hold(0.0), 0.0)
}

fn psi_only(psi: TrajectoryWire) -> Setpoint {
    Setpoint::new(TrajectoryWire::hold(0.0), psi, 0.0)
}

/// The setpoints of the issue, each accepted (and then falling) before: now each is shaped
/// and followed, or refused with the reason.
#[test]
fn the_setpoints_that_felled_the_robot_are_shaped_or_refused() {
    let cases = [
        // Shaped: a move at limits.accel_max_m_s2 up to limits.speed_max_m_s.
        (
            x_only(TrajectoryWire::step(0.0, 100.0, 0.0)),
            RequestVerdict::Accepted,
        ),
        (
            x_only(TrajectoryWire::hold(100.0)),
            RequestVerdict::Accepted,
        ),
        // Shaped: a turn at the yaw limits, toward a heading a sample may report.
        (
            psi_only(TrajectoryWire::hold(1e5)),
            RequestVerdict::Accepted,
        ),
        // Beyond the heading a valid sample may report: refused.
        (
            psi_only(TrajectoryWire::hold(1e300)),
            RequestVerdict::OutsideEnvelopePsi,
        ),
        (
            psi_only(TrajectoryWire::step(0.0, 1e300, 0.0)),
            RequestVerdict::OutsideEnvelopePsi,
        ),
        (
            psi_only(TrajectoryWire::hold(1e7)),
            RequestVerdict::OutsideEnvelopePsi,
        ),
        // Its rate passes (3e-15 m/s) but its acceleration overflows.
        (
            x_only(TrajectoryWire::sine(0.0, 5e-324, 1e308, 0.0)),
            RequestVerdict::DerivativeNotFinite,
        ),
        (
            Setpoint::new(TrajectoryWire::hold(0.0), TrajectoryWire::hold(0.0), 0.5),
            RequestVerdict::OutsideEnvelopeThetaD,
        ),
    ];
    for kind in ControllerKind::ALL.iter().copied() {
        for (setpoint, verdict) in cases {
            // 3 s: the falls took 86-243 ms, and the shaped moves reach full speed in 2 s.
            let outcome = run(kind, &[(20, setpoint)], 3_000);
            assert_eq!(outcome.verdicts, [verdict], "{kind}: {setpoint:?}");
            eprintln!(
                "{kind}: {setpoint:?} -> {verdict:?}, max |pitch| {:.1} deg",
                outcome.max_pitch_rad.to_degrees()
            );
        }
    }
}

/// Any f64 a setpoint may carry, weighted toward the values that break arithmetic.
fn wire_number() -> BoxedStrategy<f64> {
    prop_oneof![
        4 => -150.0f64..150.0,
        4 => -2.0f64..2.0,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => prop_oneof![Just(1e308), Just(-1e308), Just(f64::MAX), Just(f64::MIN)],
        1 => prop_oneof![Just(5e-324), Just(-5e-324), Just(f64::MIN_POSITIVE)],
        1 => prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)],
        1 => any::<f64>(),
    ]
    .boxed()
}

/// A time of a step or a ramp's start, s: mostly within the run, sometimes anything.
fn time_s() -> BoxedStrategy<f64> {
    prop_oneof![4 => (-1.0f64..4.0).boxed(), 1 => wire_number()].boxed()
}

/// A trajectory of any kind; ramps and sines are drawn often near the limits, so that many
/// are accepted and followed rather than all refused.
fn trajectory() -> BoxedStrategy<TrajectoryWire> {
    prop_oneof![
        2 => wire_number().prop_map(TrajectoryWire::hold),
        2 => (wire_number(), wire_number(), time_s())
            .prop_map(|(a, b, at)| TrajectoryWire::step(a, b, at)),
        2 => (wire_number(), prop_oneof![3 => (-1.2f64..1.2).boxed(), 1 => wire_number()], time_s())
            .prop_map(|(a, rate, start)| TrajectoryWire::ramp(a, rate, start)),
        2 => (
            wire_number(),
            prop_oneof![3 => (0.0f64..1.0).boxed(), 1 => wire_number()],
            prop_oneof![3 => (0.0f64..1.5).boxed(), 1 => wire_number()],
            wire_number(),
        )
            .prop_map(|(o, a, f, p)| TrajectoryWire::sine(o, a, f, p)),
        1 => (any::<u32>(), [wire_number(), wire_number(), wire_number(), wire_number()])
            .prop_map(|(kind, params)| TrajectoryWire { kind, _pad: 0, params }),
    ]
    .boxed()
}

fn setpoint() -> BoxedStrategy<Setpoint> {
    (
        trajectory(),
        trajectory(),
        prop_oneof![4 => Just(0.0).boxed(), 4 => (-0.06f64..0.06).boxed(), 1 => wire_number()],
    )
        .prop_map(|(x, psi, theta_d)| Setpoint::new(x, psi, theta_d))
        .boxed()
}

/// Up to eight setpoints at arbitrary steps of a run, in arrival order (several may come in
/// the same period).
fn arrivals() -> BoxedStrategy<Vec<(u64, Setpoint)>> {
    prop::collection::vec((0u64..RUN_STEPS, setpoint()), 1..8)
        .prop_map(|mut v| {
            v.sort_by_key(|(at, _)| *at);
            v
        })
        .boxed()
}

/// Periods of each generated run: 4 s, twice the time a shaped move takes to full speed and
/// twenty times the 190 ms the body takes to fall from 5° to 30° without current.
const RUN_STEPS: u64 = 4_000;

/// Cases per controller. A case is 4 s of closed loop, about 15 ms of debug build here (2
/// vCPUs), so the three controllers take some 10 s together; `PROPTEST_CASES=N` runs more.
const CASES: u32 = 200;

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(CASES)
}

fn never_falls(kind: ControllerKind, setpoints: &[(u64, Setpoint)]) {
    let outcome = run(kind, setpoints, RUN_STEPS);
    assert_eq!(outcome.verdicts.len(), setpoints.len());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_setpoints_never_make_ahsmc_fall(setpoints in arrivals()) {
        never_falls(ControllerKind::Ahsmc, &setpoints);
    }

    #[test]
    fn arbitrary_setpoints_never_make_hsmc_fall(setpoints in arrivals()) {
        never_falls(ControllerKind::Hsmc, &setpoints);
    }

    #[test]
    fn arbitrary_setpoints_never_make_lqr_fall(setpoints in arrivals()) {
        never_falls(ControllerKind::Lqr, &setpoints);
    }
}
