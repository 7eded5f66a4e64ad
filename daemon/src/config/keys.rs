//! Every key of `config/balanced.toml`, defined once: dotted name, type, default, range or
//! choices, and documentation.
//!
//! Validation (`config/validate.rs`) reads the range and default from here, the errors'
//! "allowed …" text is [`KeyKind::allowed`] of the same entry, and the shipped file is
//! [`super::render_documented_config`] of this table (a test holds the two byte for byte), so
//! the four places a key used to be described cannot disagree. A constraint between two keys
//! (the stale limit against the rate, `x_max_m` against `x_min_m`, …) is a [`Cross`] in the
//! entry: its text is here, its check is explicit in validation, where both values are known.

use balance_control::shaping::ShapingLimits;
use balance_control::ControllerKind;

pub use super::kinds::*;
use super::{SampleClock, Trigger, WaitStrategy};

// ---------------------------------------------------------------------------------------------
// The keys.

pub const ROBOT_NAME: Key<Name> = Key::new(
    "robot_name",
    Name {
        max_len: 64,
        extra: "",
        default: None,
    },
    "Name of the robot instance; part of every iceoryx2 service name, so the daemon and \
     its plant or driver must agree on it.",
)
.shipped(Shipped::Value("\"sim\""));

pub const ROBOT_MODEL: Key<FilePath> = Key::new(
    "robot_model",
    FilePath {
        what: "the robot model TOML",
    },
    "Robot model (masses, inertias, geometry, motor constants) as TOML, relative to this \
     file's directory.",
)
.shipped(Shipped::Value("\"robot.toml\""));

pub const CONTROLLER: Key<Choice<ControllerKind>> = Key::new(
    "controller",
    Choice {
        // balance-control's registry: a controller added there is a choice here.
        choices: ControllerKind::NAMED,
        default: None,
    },
    "Control law, from balance-control's registry of controllers: \"ahsmc\" (adaptive \
     hierarchical sliding mode, RBF-estimated dynamics), \"hsmc\" (hierarchical sliding mode \
     on the nominal model) or \"lqr\".",
)
.shipped(Shipped::Value("\"ahsmc\""));

pub const GAINS: Key<FilePath> = Key::new(
    "gains",
    FilePath {
        what: "the gains TOML",
    },
    "Gains of the chosen controller as TOML, relative to this file's directory.",
)
.shipped(Shipped::Value("\"gains/default.toml\""));

pub const AUTO_ARM: Key<Bool> = Key::new(
    "auto_arm",
    Bool { default: false },
    "Arm the controller by itself once the robot is upright (|theta| < \
     limits.arm_angle_deg) instead of waiting for an arm request. True here so the \
     simulator balances out of the box.",
)
.shipped(Shipped::Value("true"));

pub const RATE_HZ: Key<Int> = Key::new(
    "loop.rate_hz",
    Int::new(10, 20_000).or(1000),
    "Control rate, Hz: the period expected between state samples (on-state trigger) or \
     the timer period (periodic trigger).",
);

pub const TRIGGER: Key<Choice<Trigger>> = Key::new(
    "loop.trigger",
    Choice {
        choices: &[
            ("on-state", Trigger::OnState),
            ("periodic", Trigger::Periodic),
        ],
        default: Some(Trigger::OnState),
    },
    "What starts a cycle: \"on-state\" (every new state sample) or \"periodic\" (a timer \
     at rate_hz that uses the newest sample).",
);

pub const WAIT: Key<Choice<WaitStrategy>> = Key::new(
    "loop.wait",
    Choice {
        choices: &[
            ("event", WaitStrategy::Event),
            ("spin", WaitStrategy::Spin),
            ("hybrid", WaitStrategy::Hybrid),
        ],
        default: Some(WaitStrategy::Event),
    },
    "How the control thread waits: \"event\" (sleeps on an iceoryx2 event; ~30 us \
     wake-up), \"spin\" (busy-polls; ~1 us, burns a core, and needs \
     kernel.sched_rt_runtime_us = -1 (or equal to sched_rt_period_us), or the kernel \
     stops the thread for 50 ms every second) or \"hybrid\" (learns the sample period and phase, sleeps on the timer until \
     a guard before the predicted arrival, spins for the sample, and falls back to the \
     event when it is late: spin-like latency at a fraction of a core).",
);

pub const HYBRID_GUARD_US: Key<Int> = Key::new(
    "loop.hybrid_guard_us",
    Int::new(0, 10_000).or(50),
    "Hybrid only: the smallest guard before the predicted arrival at which the sleep \
     ends, us.",
);

pub const HYBRID_WINDOW_US: Key<Int> = Key::new(
    "loop.hybrid_window_us",
    Int::new(1, 10_000).or(100),
    "Hybrid only: the smallest spin window after the predicted arrival, us.",
);

pub const HYBRID_ADAPT: Key<Bool> = Key::new(
    "loop.hybrid_adapt",
    Bool { default: true },
    "Hybrid only: whether guard and window grow with the observed arrival jitter and \
     timer lateness.",
);

pub const HYBRID_MAX_SPIN_DUTY: Key<Float> = Key::new(
    "loop.hybrid_max_spin_duty",
    Float::new(Interval::AboveUpTo(0.0, 1.0)).or(0.1),
    "Hybrid only: the largest share of one core the hybrid wait may spend spinning. When \
     the spin window the observed jitter asks for would exceed it, the hybrid wait sleeps \
     on the event instead, and counts the fallback in telemetry.",
);

pub const DEADLINE_BUDGET_US: Key<Int> = Key::new(
    "loop.deadline_budget_us",
    Int::new(1, 1_000_000).or(500),
    "Latency budget from state stamp to published command, us; a cycle over it counts as \
     a deadline miss.",
);

pub const STALE_LIMIT_MS: Key<Int> = Key::new(
    "loop.stale_limit_ms",
    Int::new(1, 1000).or(20).cross(Cross::AtLeastPeriods {
        periods: 2,
        of: "loop.rate_hz",
    }),
    "Stale limit, ms: a sample older than this (by the daemon's CLOCK_MONOTONIC) is \
     rejected, and no valid sample for this long stops the robot (SafeStop, zero \
     current). Why 20: the motor driver's own command watchdog is 20 ms, so the daemon \
     gives up no sooner than the driver would; a single late sample (a host stall of a \
     few ms) must not cut the motors of a robot that is standing, which then leans past \
     arm_angle_deg and can no longer be re-armed; and the body falls from the arm angle \
     in a few hundred ms, so 20 ms on the last command is recoverable. Two periods at \
     least, so that one sample a period late is not already stale. (This replaced \
     stale_limit_periods: 3 periods at 1000 Hz were 3 ms, which one late sample \
     exceeded.)",
);

pub const EVENT_TIMEOUT_MS: Key<Int> = Key::new(
    "loop.event_timeout_ms",
    Int::new(1, 10_000).or(100),
    "Longest wait for a state sample before the cycle times out and the loop checks its \
     health, ms. With clock = \"simulated\" it is also the stale limit (a silence of this \
     long, on the wall clock).",
);

pub const CLOCK: Key<Choice<SampleClock>> = Key::new(
    "loop.clock",
    Choice {
        choices: &[
            ("monotonic", SampleClock::Monotonic),
            ("simulated", SampleClock::Simulated),
        ],
        default: Some(SampleClock::Monotonic),
    },
    "Whose clock the samples' stamps are on. The clock is this configuration, never the \
     sample's choice: a sample that claims the other clock is rejected.\n  \
     \"monotonic\": the driver stamps on CLOCK_MONOTONIC, shared with the daemon. Samples \
     with the\n               simulated-clock flag are rejected, and staleness is judged \
     on the daemon's own\n               CLOCK_MONOTONIC against stale_limit_ms. Every \
     real robot and realtime run.\n  \
     \"simulated\": lockstep runs (balance-plant --mode lockstep), whose stamps are \
     simulation\n               time. Samples must carry the simulated-clock flag, and \
     staleness is a\n               wall-clock silence of event_timeout_ms. Start such a \
     daemon with\n               --set loop.clock=simulated.",
);

pub const CPU: Key<Int> = Key::new(
    "rt.cpu",
    Int::new(0, 1023),
    "CPU to pin the control thread to (ideally an isolated core); absent leaves the \
     affinity alone.",
)
.shipped(Shipped::Example("1"));

pub const PRIORITY: Key<Int> = Key::new(
    "rt.priority",
    Int::new(1, 99).or(80),
    "SCHED_FIFO priority of the control thread.",
);

pub const LOCK_MEMORY: Key<Bool> = Key::new(
    "rt.lock_memory",
    Bool { default: true },
    "mlockall(MCL_CURRENT | MCL_FUTURE) so that no page fault reaches the control loop.",
);

pub const HOLD_DMA_LATENCY: Key<Bool> = Key::new(
    "rt.hold_dma_latency",
    Bool { default: false },
    "Hold /dev/cpu_dma_latency at 0 us: idle CPUs stay out of deep C-states, roughly \
     halving event wake-up latency at the cost of power.",
);

pub const REQUIRED: Key<Bool> = Key::new(
    "rt.required",
    Bool { default: false },
    "Exit (non-zero) if any configured real-time step fails, instead of running degraded.",
);

pub const I_MAX_A: Key<Float> = Key::new(
    "limits.i_max_a",
    Float::new(Interval::AboveUpTo(0.0, 100.0)).or(20.0),
    "Largest wheel current commanded, A; commands are clamped to +-i_max_a.",
);

pub const FALL_ANGLE_DEG: Key<Float> = Key::new(
    "limits.fall_angle_deg",
    Float::new(Interval::Open(0.0, 90.0)).or(30.0),
    "Tilt beyond which the robot is considered fallen and the motors are cut, degrees.",
);

pub const ARM_ANGLE_DEG: Key<Float> = Key::new(
    "limits.arm_angle_deg",
    Float::new(Interval::Open(0.0, 90.0))
        .or(5.0)
        .cross(Cross::Below("limits.fall_angle_deg")),
    "Tilt below which the controller may arm, degrees.",
);

pub const SLEW_A_PER_MS: Key<Float> = Key::new(
    "limits.slew_a_per_ms",
    Float::new(Interval::AboveUpTo(0.0, 1000.0)).or(10.0),
    "Largest change of a wheel current from one command to the next while balancing, A \
     per ms of control period (a soft start for the gearbox). Cutting the current is \
     never slowed down.",
);

pub const CONSECUTIVE_REJECTIONS: Key<Int> = Key::new(
    "limits.consecutive_rejections",
    Int::new(1, 1000).or(3),
    "This many rejected state samples in a row while balancing stop the robot (SafeStop).",
);

pub const RESUME_WITHIN_MS: Key<Int> = Key::new(
    "limits.resume_within_ms",
    Int::new(0, 10_000).or(100),
    "After a stale-sample stop (zero current) while balancing, samples of the same driver \
     (its iceoryx2 publisher port and session) that come back within this silence resume \
     balancing without a new arm, keeping what the controller learned: a late sample must \
     not drop a robot that was standing. A longer silence or a new driver (a restarted \
     process, any other port, whatever session it writes) needs an arm. ms; 0 means \
     always re-arm.",
);

pub const BRINGUP_CURRENT_A: Key<Float> = Key::new(
    "limits.bringup_current_a",
    Float::new(Interval::AboveUpTo(0.0, 5.0)).or(0.3),
    "Current of a bring-up pulse (`balancectl bringup`, wheels off the ground), A, in one \
     wheel at a time and exactly 0 in the other: enough to turn a free wheel, small enough \
     that a robot left on the ground is only nudged. Like every command it is held to \
     limits.i_max_a.",
);

pub const BRINGUP_DURATION_MS: Key<Int> = Key::new(
    "limits.bringup_duration_ms",
    Int::new(50, 2000).or(400),
    "Length of a bring-up pulse on the daemon's clock, ms: current flows only in answer to \
     samples within this time of the pulse's start, then zero current and disarmed, \
     whatever the operator does.",
);

pub const BRINGUP_MIN_SPEED_M_S: Key<Float> = Key::new(
    "limits.bringup_min_speed_m_s",
    Float::new(Interval::AboveUpTo(0.0, 1.0)).or(0.02),
    "Wheel rim speed (radius times the wheel's rate), m/s, that tells motion from noise in \
     bring-up: a pulse whose mean change of x_dot and psi_dot is below what one wheel this \
     fast gives is \"no motion\", and a pulse starts only while both wheels are slower.",
);

pub const X_MIN_M: Key<Float> = Key::new(
    "limits.x_min_m",
    Float::new(Interval::Finite).or(ShapingLimits::DEFAULT.x.min),
    "Lower end of the position envelope, m. A setpoint (or the reference below) that \
     holds, steps to, starts a ramp at or swings a sine outside [x_min_m, x_max_m] is \
     refused (outside_envelope_x). The reference is also held inside it at run time, and \
     brakes to stop on its ends, because a ramp leaves any range eventually.",
);

pub const X_MAX_M: Key<Float> = Key::new(
    "limits.x_max_m",
    Float::new(Interval::Finite)
        .or(ShapingLimits::DEFAULT.x.max)
        .cross(Cross::Above("limits.x_min_m")),
    "Upper end of the position envelope, m.",
);

pub const SPEED_MAX_M_S: Key<Float> = Key::new(
    "limits.speed_max_m_s",
    Float::new(Interval::AboveUpTo(0.0, 10.0)).or(ShapingLimits::DEFAULT.x.rate_max),
    "Largest forward speed of the reference, m/s. A ramp or sine that asks for more is \
     refused (outside_envelope_x_speed); a step or a far hold is shaped into a motion that \
     never exceeds it. 1 m/s is a walking pace.",
);

pub const ACCEL_MAX_M_S2: Key<Float> = Key::new(
    "limits.accel_max_m_s2",
    Float::new(Interval::AboveUpTo(0.0, 5.0)).or(ShapingLimits::DEFAULT.x.accel_max),
    "Largest forward acceleration of the reference, m/s^2: every reference is shaped so \
     that it never accelerates harder (a step becomes a move at this acceleration up to \
     speed_max_m_s and back), and a sine whose peak acceleration amplitude * (2 pi \
     frequency)^2 is larger is refused (outside_envelope_x_accel). Why 0.5: to accelerate \
     at a the body must first lean by about atan(a/g) into the motion, atan(0.5/9.81) = \
     2.9 deg with config/robot.toml, and to get there the wheels roll the other way first, \
     so the lean peaks higher when the acceleration switches: 6 deg on a 100 m move, 8 \
     deg on a 1 m step (its acceleration reverses at once), at most 10.7 deg over \
     thousands of arbitrary setpoint sequences (all three controllers, offline simulator), \
     a third of fall_angle_deg; 1 m/s^2 peaked at 12 deg on one move. The push it takes \
     is (m_b + 2 m_w + 2 J/r^2) a = 7.5 N, 0.75 A of the motors' 2 x 20 A. At most 5: \
     atan(5/9.81) = 27 deg, near the 30 deg fall angle.",
);

pub const YAW_RATE_MAX_RAD_S: Key<Float> = Key::new(
    "limits.yaw_rate_max_rad_s",
    Float::new(Interval::AboveUpTo(0.0, 20.0)).or(ShapingLimits::DEFAULT.psi.rate_max),
    "Largest yaw rate of the reference, rad/s. A ramp or sine on psi that asks for more \
     is refused (outside_envelope_yaw_rate); a heading step is shaped into a turn that \
     never exceeds it.",
);

pub const YAW_ACCEL_MAX_RAD_S2: Key<Float> = Key::new(
    "limits.yaw_accel_max_rad_s2",
    Float::new(Interval::AboveUpTo(0.0, 100.0)).or(ShapingLimits::DEFAULT.psi.accel_max),
    "Largest yaw acceleration of the reference, rad/s^2: every heading reference is shaped \
     to it, and a sine on psi whose peak acceleration is larger is refused \
     (outside_envelope_yaw_accel). Why 5: the yaw inertia m33 = I3 + 2K + (m_w + J/r^2) \
     d^2/2 = 0.237 kg m^2 of config/robot.toml turns at k_m d/(2r)/m33 = 4.0 rad/s^2 per \
     ampere of i_R - i_L, so 5 rad/s^2 takes 1.25 A of differential current and leaves \
     both wheels the current that balances; and the paper's psi_d = 0.1 sin(2 pi t), whose \
     peak is 3.95 rad/s^2, is inside it.",
);

/// The largest |θ_d| of the reference and of every setpoint, rad: the file's bound on
/// `reference.theta_d_rad` and the setpoint envelope's `theta_d_max_rad` are this one number.
/// Inclusive in both, because a "largest" value is allowed (as `i_max_a` and `speed_max_m_s`
/// are).
///
/// θ_d is the lean the controllers hold, to compensate a centre of mass off the axle's
/// vertical by atan(δ/l): 0.05 rad is δ = l tan 0.05 = 1.2 cm at config/robot.toml's
/// l = 0.23 m. A new θ_d is a step the controllers take as it comes (it is not shaped): from
/// −0.05 to +0.05 rad the body swings to at most 7.6° (LQR; 4.5° HSMC, 5.6° AHSMC, in the
/// offline simulator while also driving to and fro), and from −0.3 to +0.3 rad LQR falls.
/// The former bound, 0.5 rad, was an accepted setpoint that made LQR fall from upright in
/// 0.18 s.
pub const THETA_D_MAX_RAD: f64 = 0.05;

pub const THETA_D_RAD: Key<Float> = Key::new(
    "reference.theta_d_rad",
    Float::new(Interval::Closed(-THETA_D_MAX_RAD, THETA_D_MAX_RAD)).or(0.0),
    "Commanded body pitch, rad: the lean that compensates a centre of mass off the axle's \
     vertical (0.05 rad is 1.2 cm at l = 0.23 m); setpoints are held to the same bound. A \
     new theta_d is a step the controllers take unshaped: from -0.05 to +0.05 rad the body \
     swings to 7.6 deg at most (offline simulator, LQR), while from -0.3 to +0.3 LQR \
     falls, and 0.5, the former bound, felled it from upright.",
);

pub const TELEMETRY_RATE_HZ: Key<Float> = Key::new(
    "telemetry.rate_hz",
    Float::new(Interval::Closed(0.1, 1000.0)).or(10.0),
    "Rate of telemetry messages (status, statistics snapshot), Hz.",
);

pub const ROOT_PATH: Key<AbsolutePath> = Key::new(
    "ipc.root_path",
    AbsolutePath,
    "iceoryx2 root path (where its service and node files live); separates daemon \
     instances. Absent uses iceoryx2's default.",
)
.shipped(Shipped::Example("\"/tmp/iceoryx2\""));

pub const PREFIX: Key<Name> = Key::new(
    "ipc.prefix",
    Name {
        max_len: 32,
        extra: ".",
        default: Some("iox2_"),
    },
    "Prefix of iceoryx2's shared-memory and file names; instances with different \
     prefixes do not see each other.",
);

/// Every key outside the trajectory tables, in the order of the documented file.
pub const KEYS: &[&dyn AnyKey] = &[
    &ROBOT_NAME,
    &ROBOT_MODEL,
    &CONTROLLER,
    &GAINS,
    &AUTO_ARM,
    &RATE_HZ,
    &TRIGGER,
    &WAIT,
    &HYBRID_GUARD_US,
    &HYBRID_WINDOW_US,
    &HYBRID_ADAPT,
    &HYBRID_MAX_SPIN_DUTY,
    &DEADLINE_BUDGET_US,
    &STALE_LIMIT_MS,
    &EVENT_TIMEOUT_MS,
    &CLOCK,
    &CPU,
    &PRIORITY,
    &LOCK_MEMORY,
    &HOLD_DMA_LATENCY,
    &REQUIRED,
    &I_MAX_A,
    &FALL_ANGLE_DEG,
    &ARM_ANGLE_DEG,
    &SLEW_A_PER_MS,
    &CONSECUTIVE_REJECTIONS,
    &RESUME_WITHIN_MS,
    &BRINGUP_CURRENT_A,
    &BRINGUP_DURATION_MS,
    &BRINGUP_MIN_SPEED_M_S,
    &X_MIN_M,
    &X_MAX_M,
    &SPEED_MAX_M_S,
    &ACCEL_MAX_M_S2,
    &YAW_RATE_MAX_RAD_S,
    &YAW_ACCEL_MAX_RAD_S2,
    &THETA_D_RAD,
    &TELEMETRY_RATE_HZ,
    &ROOT_PATH,
    &PREFIX,
];

// ---------------------------------------------------------------------------------------------
// The trajectory tables, `[reference.x]` and `[reference.psi]`: the same keys for both axes.

/// The axes that take a trajectory.
pub const TRAJECTORY_AXES: [&str; 2] = ["x", "psi"];

pub const TRAJECTORY_KIND: Key<Choice<TrajectoryKind>> = Key {
    name: "reference.*.kind",
    doc: "the kind of trajectory; its parameters are required, any other is an error",
    kind: Choice {
        choices: &[
            ("hold", TrajectoryKind::Hold),
            ("step", TrajectoryKind::Step),
            ("ramp", TrajectoryKind::Ramp),
            ("sine", TrajectoryKind::Sine),
        ],
        default: None,
    },
    shipped: Shipped::Default,
};

/// A parameter of some trajectory kind that any finite number may take.
const fn any_number(name: &'static str, doc: &'static str) -> Key<Float> {
    Key::new(name, Float::new(Interval::Finite), doc)
}

/// A time since the reference starts, s.
const fn time_s(name: &'static str, doc: &'static str) -> Key<Float> {
    Key::new(name, Float::new(Interval::AtLeast(0.0)), doc)
}

pub const VALUE: Key<Float> = any_number("reference.*.value", "the constant");
pub const INITIAL: Key<Float> = any_number("reference.*.initial", "the value at the start");
pub const FINAL: Key<Float> = any_number("reference.*.final", "the value after the step");
pub const AT_S: Key<Float> = time_s("reference.*.at_s", "when the step happens, s");
pub const RATE_PER_S: Key<Float> = any_number("reference.*.rate_per_s", "slope, per s");
pub const START_S: Key<Float> = time_s("reference.*.start_s", "when the ramp starts, s");
pub const OFFSET: Key<Float> = any_number("reference.*.offset", "the sine's mean");
pub const AMPLITUDE: Key<Float> = any_number("reference.*.amplitude", "the sine's amplitude");
pub const FREQUENCY_HZ: Key<Float> = Key {
    name: "reference.*.frequency_hz",
    doc: "the sine's frequency, Hz",
    kind: Float {
        range: Interval::AtLeast(0.0),
        default: None,
        cross: Some(Cross::UpToHalf("loop.rate_hz")),
    },
    shipped: Shipped::Default,
};
pub const PHASE_RAD: Key<Float> = any_number("reference.*.phase_rad", "the sine's phase, rad");

/// The parameters of every trajectory kind, by the name the file gives them.
pub const TRAJECTORY_PARAMS: [(&str, &Key<Float>); 10] = [
    ("value", &VALUE),
    ("initial", &INITIAL),
    ("final", &FINAL),
    ("at_s", &AT_S),
    ("rate_per_s", &RATE_PER_S),
    ("start_s", &START_S),
    ("offset", &OFFSET),
    ("amplitude", &AMPLITUDE),
    ("frequency_hz", &FREQUENCY_HZ),
    ("phase_rad", &PHASE_RAD),
];

/// Every table of the file, in the order of the documented file, each with the comment above
/// its header.
pub const TABLES: &[TableSpec] = &[
    TableSpec {
        name: "loop",
        doc: "",
    },
    TableSpec {
        name: "rt",
        doc: "",
    },
    TableSpec {
        name: "limits",
        doc: "",
    },
    TableSpec {
        name: "reference",
        doc: "Reference trajectory used until a setpoint arrives. Each axis, [reference.x] and \
              [reference.psi], is a table with a `kind` and the parameters of that kind; both \
              default to hold 0. Times are seconds since the reference starts.",
    },
    TableSpec {
        name: "reference.x",
        doc: "Forward position x, m (rate_per_s in m/s).",
    },
    TableSpec {
        name: "reference.psi",
        doc: "Heading psi, rad (rate_per_s in rad/s).",
    },
    TableSpec {
        name: "telemetry",
        doc: "",
    },
    TableSpec {
        name: "ipc",
        doc: "",
    },
];

/// The keys that were replaced: `(old, new)`. An old file must not silently run on a default,
/// so the old key is an error that says what to write instead.
pub const REPLACED: [(&str, &str); 1] = [("loop.stale_limit_periods", "loop.stale_limit_ms")];

/// The key definition for a dotted name (a trajectory parameter of either axis included).
pub fn find(dotted: &str) -> Option<&'static dyn AnyKey> {
    if let Some(key) = KEYS.iter().find(|key| key.name() == dotted) {
        return Some(*key);
    }
    let (axis, param) = dotted.strip_prefix("reference.")?.split_once('.')?;
    if !TRAJECTORY_AXES.contains(&axis) {
        return None;
    }
    if param == "kind" {
        return Some(&TRAJECTORY_KIND);
    }
    TRAJECTORY_PARAMS
        .iter()
        .find(|(name, _)| *name == param)
        .map(|&(_, key)| key as &dyn AnyKey)
}

/// Whether `dotted` names a table of the file.
pub fn is_table(dotted: &str) -> bool {
    TABLES.iter().any(|table| table.name == dotted)
}

/// The names allowed directly inside the table `parent` (`""` for the top level), in the
/// documented order.
pub fn children(parent: &str) -> Vec<&'static str> {
    let inside = |dotted: &'static str| -> Option<&'static str> {
        if parent.is_empty() {
            (!dotted.contains('.')).then_some(dotted)
        } else {
            dotted
                .strip_prefix(parent)
                .and_then(|rest| rest.strip_prefix('.'))
                .filter(|rest| !rest.contains('.'))
        }
    };
    let mut names: Vec<&'static str> = KEYS.iter().filter_map(|key| inside(key.name())).collect();
    names.extend(TABLES.iter().filter_map(|table| inside(table.name)));
    let axis = parent
        .strip_prefix("reference.")
        .filter(|axis| TRAJECTORY_AXES.contains(axis));
    if axis.is_some() {
        names.push("kind");
        names.extend(TRAJECTORY_PARAMS.iter().map(|(name, _)| *name));
    }
    names
}

/// What a key or table allows, in the words of the error messages.
pub fn allowed(dotted: &str) -> String {
    match find(dotted) {
        Some(key) => key.kind().allowed(),
        None if is_table(dotted) => "a table".to_string(),
        None => "no such key".to_string(),
    }
}
