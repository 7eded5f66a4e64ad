//! Daemon → monitors (`balancectl status`, recorders): counters, latencies and controller
//! diagnostics, published by the daemon's non-real-time stats thread.

use super::{wire_code_enum, Counters, FaultCode, Mode, Stage, UnknownCodeError};
use iceoryx2::prelude::ZeroCopySend;

/// A snapshot of the daemon's health. Counters are totals since start; latencies cover the
/// window since the previous telemetry message unless the daemon documents otherwise.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("balanced.Telemetry.v7")]
pub struct Telemetry {
    /// Increases with every telemetry message of one daemon run.
    pub seq: u64,
    /// Time since the daemon started, ns.
    pub uptime_ns: u64,
    /// Hash of the validated configuration, so a monitor can tell which config is running.
    pub config_hash: u64,
    /// The daemon's number of the newest [`Setpoint`](super::Setpoint) (or request) its
    /// control loop acted on, accepted or not; 0 before the first. The daemon numbers every
    /// operator's requests itself (1, 2, …), so its log, the record and [`Telemetry::verdicts`]
    /// share one sequence whatever numbers the operators chose.
    pub last_setpoint_seq: u64,
    /// Every count, each defined once (see [`Counters`]).
    pub counters: Counters,
    /// Rejections indexed by [`RejectReason::index`] (they sum to `counters.rejected`).
    pub rejected_by_reason: [u64; RejectReason::COUNT],
    /// The daemon's verdicts on the newest requests, newest first; a sender finds its own by
    /// [`VerdictEntry::seq`]. Unused entries have `seq` 0.
    pub verdicts: [VerdictEntry; Telemetry::VERDICTS],
    /// Latency percentiles, ns, indexed `[Stage::index][Telemetry::P*]` (rows named by
    /// [`Stage::name`]); read one with [`Telemetry::latency`].
    pub latency_ns: [[u64; Telemetry::PERCENTILES]; Stage::COUNT],
    /// Sliding variable s of the sliding-mode controller ("s" is the variable, not seconds).
    pub sliding_s: f64,
    /// Second sliding variable (s3, the heading subsystem).
    pub sliding_s3: f64,
    /// Euclidean norms of the adaptive RBF weight vectors, one per adapted channel.
    pub weight_norms: [f64; 3],
    /// Estimated lumped uncertainty per adapted channel.
    pub f_hat: [f64; 3],
    /// Nominal-model term per adapted channel, to compare with `f_hat`.
    pub f_nominal: [f64; 3],
    /// Fraction of the control thread's time spent spinning (0..=1), for a hybrid
    /// sleep-then-spin wait strategy; 0 when the thread only sleeps.
    pub spin_duty: f64,
    /// The hybrid wait's spin duty over the last second (0..=1), the number its cap judges;
    /// 0 for the other strategies.
    pub hybrid_spin_duty: f64,
    /// The cap on `hybrid_spin_duty` (`loop.hybrid_max_spin_duty`); 0 when the wait is not
    /// hybrid.
    pub hybrid_max_spin_duty: f64,
    /// The robot as the newest cycle saw it: the state sample it answered, `[x m, x_dot m/s,
    /// theta rad, theta_dot rad/s, psi rad, psi_dot rad/s]` in the order of
    /// [`StateSample::state_array`](super::StateSample::state_array) (names in
    /// [`Telemetry::STATE_NAMES`]), also when the daemon rejected it (then `rejected` grew, and
    /// a value may be out of bounds or not finite). All zero before the first cycle.
    pub state: [f64; 6],
    /// The reference the newest cycle's controller step followed, `[x_d m, x_d_dot m/s,
    /// x_d_ddot m/s², theta_d rad, theta_d_dot rad/s, theta_d_ddot rad/s², psi_d rad,
    /// psi_d_dot rad/s, psi_d_ddot rad/s²]` (indices `Telemetry::REFERENCE_*`), after the
    /// envelope held it. All zero when that cycle ran no controller step (not balancing, or
    /// a rejected sample), as in the daemon's `--record`.
    pub reference: [f64; 9],
    /// What the newest command the daemon published carries, `[i_left A, i_right A]`, after
    /// the current and slew limits: what a driver applies now, so zero unless balancing or
    /// in a bring-up pulse (also when a stop's zero command answered no sample).
    pub command_a: [f64; 2],
    /// The daemon's [`Mode`] code.
    pub mode: u32,
    /// The daemon's [`FaultCode`] code.
    pub fault: u32,
    /// [`TransitionCause`] code of the last mode change.
    pub last_transition_cause: u32,
    /// Bit set of `Telemetry::MLOCK_OK` etc. (the steps of [`crate::rt::STEPS`]): which
    /// real-time setup steps succeeded.
    pub rt_status: u32,
    /// Name of the running controller ("ahsmc", "hsmc", "lqr"), ASCII, NUL-padded: the name
    /// itself rather than a code, so that a controller added to balance-control's registry
    /// needs no new code here, and a monitor in any language can print it. Read it with
    /// [`Telemetry::controller`].
    pub controller_name: [u8; Telemetry::CONTROLLER_NAME_LEN],
}

impl Telemetry {
    /// Wheel-axle position x in [`Telemetry::state`].
    pub const STATE_X: usize = 0;
    /// Wheel-axle velocity.
    pub const STATE_X_DOT: usize = 1;
    /// Body pitch theta from upright.
    pub const STATE_THETA: usize = 2;
    /// Pitch rate.
    pub const STATE_THETA_DOT: usize = 3;
    /// Heading psi.
    pub const STATE_PSI: usize = 4;
    /// Heading rate.
    pub const STATE_PSI_DOT: usize = 5;
    /// Names of [`Telemetry::state`]'s entries with their units: the field names of
    /// [`StateSample`](super::StateSample), which a monitor's output reuses.
    pub const STATE_NAMES: [&'static str; 6] = [
        "x_m",
        "x_dot_m_s",
        "pitch_rad",
        "pitch_rate_rad_s",
        "yaw_rad",
        "yaw_rate_rad_s",
    ];

    /// Position reference x_d in [`Telemetry::reference`]; like the other two references it
    /// is followed by its first and second time derivative.
    pub const REFERENCE_X_D: usize = 0;
    /// Pitch reference theta_d.
    pub const REFERENCE_THETA_D: usize = 3;
    /// Heading reference psi_d.
    pub const REFERENCE_PSI_D: usize = 6;

    /// Left wheel current in [`Telemetry::command_a`].
    pub const COMMAND_LEFT: usize = 0;
    /// Right wheel current.
    pub const COMMAND_RIGHT: usize = 1;

    /// Bytes of [`Telemetry::controller_name`].
    pub const CONTROLLER_NAME_LEN: usize = 16;

    /// Length of [`Telemetry::verdicts`]: more than the setpoint queue holds, so a burst of
    /// requests from several operators still finds every verdict.
    pub const VERDICTS: usize = 16;

    /// The verdict on the request or setpoint with `seq`, if it is still among the newest.
    pub fn verdict_for(&self, seq: u64) -> Option<VerdictEntry> {
        self.verdicts
            .iter()
            .copied()
            .find(|v| v.seq != 0 && v.seq == seq)
    }

    /// Number of percentiles per stage (columns of `latency_ns`).
    pub const PERCENTILES: usize = 6;

    /// The latency percentiles of `stage`, ns, indexed by `Telemetry::P*`.
    pub const fn latency(&self, stage: Stage) -> &[u64; Telemetry::PERCENTILES] {
        &self.latency_ns[stage.index()]
    }

    /// Median.
    pub const P50: usize = 0;
    /// 90th percentile.
    pub const P90: usize = 1;
    /// 99th percentile.
    pub const P99: usize = 2;
    /// 99.9th percentile.
    pub const P99_9: usize = 3;
    /// 99.99th percentile.
    pub const P99_99: usize = 4;
    /// Largest value seen.
    pub const MAX: usize = 5;
    /// Column names for printing, indexed by `P*` / `MAX`.
    pub const PERCENTILE_NAMES: [&'static str; Self::PERCENTILES] =
        ["p50", "p90", "p99", "p99.9", "p99.99", "max"];

    /// `mlockall` succeeded: no page faults from swapped-out memory. The `rt_status` bits are
    /// defined once, by the step table of [`crate::rt::STEPS`]; these names are the same values.
    pub const MLOCK_OK: u32 = crate::rt::MLOCK_OK;
    /// The control thread is pinned to its configured core.
    pub const AFFINITY_OK: u32 = crate::rt::AFFINITY_OK;
    /// The control thread runs under `SCHED_FIFO`.
    pub const SCHED_FIFO_OK: u32 = crate::rt::SCHED_FIFO_OK;
    /// `/dev/cpu_dma_latency` is held at the configured value (shallow C-states).
    pub const DMA_LATENCY_OK: u32 = crate::rt::DMA_LATENCY_OK;
    /// The control thread's stack was touched at startup so it cannot fault later.
    pub const STACK_PREFAULTED: u32 = crate::rt::STACK_PREFAULTED;

    /// All counters and values zero.
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            uptime_ns: 0,
            config_hash: 0,
            last_setpoint_seq: 0,
            counters: Counters::zeroed(),
            rejected_by_reason: [0; RejectReason::COUNT],
            verdicts: [VerdictEntry::EMPTY; Self::VERDICTS],
            latency_ns: [[0; Self::PERCENTILES]; Stage::COUNT],
            sliding_s: 0.0,
            sliding_s3: 0.0,
            weight_norms: [0.0; 3],
            f_hat: [0.0; 3],
            f_nominal: [0.0; 3],
            spin_duty: 0.0,
            hybrid_spin_duty: 0.0,
            hybrid_max_spin_duty: 0.0,
            state: [0.0; 6],
            reference: [0.0; 9],
            command_a: [0.0; 2],
            mode: 0,
            fault: 0,
            last_transition_cause: 0,
            rt_status: 0,
            controller_name: [0; Telemetry::CONTROLLER_NAME_LEN],
        }
    }

    /// Rejections counted for one reason.
    pub const fn rejected_for(&self, reason: RejectReason) -> u64 {
        self.rejected_by_reason[reason.index()]
    }

    /// Decodes [`Telemetry::mode`].
    pub const fn decode_mode(&self) -> Result<Mode, UnknownCodeError> {
        Mode::from_code(self.mode)
    }

    /// Decodes [`Telemetry::fault`].
    pub const fn decode_fault(&self) -> Result<FaultCode, UnknownCodeError> {
        FaultCode::from_code(self.fault)
    }

    /// Decodes [`Telemetry::last_transition_cause`].
    pub const fn decode_transition_cause(&self) -> Result<TransitionCause, UnknownCodeError> {
        TransitionCause::from_code(self.last_transition_cause)
    }

    /// The running controller's name; `None` when the bytes are not ASCII up to the first NUL
    /// (a daemon that wrote none, or a corrupt sample).
    pub fn controller(&self) -> Option<&str> {
        let len = self
            .controller_name
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(self.controller_name.len());
        let name = &self.controller_name[..len];
        (!name.is_empty() && name.is_ascii())
            .then(|| core::str::from_utf8(name).ok())
            .flatten()
    }

    /// Writes `name` into [`Telemetry::controller_name`]; a name longer than the field is cut
    /// (the registry's names are short; a test there holds them to the field).
    pub fn set_controller(&mut self, name: &str) {
        self.controller_name = [0; Telemetry::CONTROLLER_NAME_LEN];
        let len = name.len().min(Telemetry::CONTROLLER_NAME_LEN);
        self.controller_name[..len].copy_from_slice(&name.as_bytes()[..len]);
    }
}

wire_code_enum! {
    /// Why the daemon rejected a state sample; indexes [`Telemetry::rejected_by_reason`].
    pub enum RejectReason {
        /// A state field is NaN or infinite.
        NonFinite = 0,
        /// A state field is outside its configured physical bounds.
        OutOfBounds = 1,
        /// `seq` did not increase within the session (replay or reordering).
        SeqNotIncreasing = 2,
        /// `stamp_ns` is later than the daemon's clock allows.
        StampInFuture = 3,
        /// `stamp_ns` is older than the staleness limit.
        Stale = 4,
        /// The sample's clock (simulated or monotonic) is not the one the daemon expects.
        WrongClock = 5,
        /// `flags` has bits this protocol version does not define.
        UnknownFlags = 6,
        /// Any other reason.
        Other = 7,
        /// `session_id` is 0, which no driver may use: commands answering session 0 would be
        /// indistinguishable from commands that answer no sample.
        ZeroSession = 8,
        /// A sample of another driver (another publisher port, or another session id) while
        /// the followed driver is still alive (it sampled within the stale limit): one driver
        /// per robot at a time.
        ForeignSession = 9,
        /// `seq` jumped further ahead than the time since the previous sample allows; accepted,
        /// it would make the genuine driver's next samples look like replays.
        SeqJump = 10,
        /// `stamp_ns` is earlier than the previous accepted sample's (or, on a simulated clock,
        /// further ahead than `seq` allows).
        StampOutOfOrder = 11,
    }
}

impl RejectReason {
    /// Length of [`Telemetry::rejected_by_reason`].
    pub const COUNT: usize = 12;

    /// Index into [`Telemetry::rejected_by_reason`].
    pub const fn index(self) -> usize {
        self as usize
    }
}

wire_code_enum! {
    /// What caused the last mode change; travels in [`Telemetry::last_transition_cause`].
    pub enum TransitionCause {
        /// No transition yet.
        None = 0,
        /// The daemon started (initial mode).
        Startup = 1,
        /// The operator asked to arm.
        ArmRequest = 2,
        /// The operator asked to disarm.
        DisarmRequest = 3,
        /// The operator reset a fault.
        ResetFaultRequest = 4,
        /// A fault latched; see [`Telemetry::fault`].
        Fault = 5,
        /// A safe stop finished.
        SafeStopComplete = 6,
        /// The daemon is shutting down.
        Shutdown = 7,
        /// Samples of the same driver (its publisher port and session) came back after a brief
        /// stale-sample or stall stop, and the daemon took the robot back without a new arm
        /// (`limits.resume_within_ms`).
        Resumed = 8,
        /// `auto_arm` armed the daemon: at start or after a reset.
        AutoArm = 9,
        /// Armed and the robot upright: balancing starts.
        Upright = 10,
        /// The operator asked for a bring-up pulse (`balancectl bringup`).
        BringUpRequest = 11,
        /// A bring-up pulse ran its full `limits.bringup_duration_ms`: zero current, disarmed.
        PulseComplete = 12,
        /// The followed driver said it stops (its last sample carries
        /// `StateSample::FLAG_SESSION_END`): the end of a run, not a fault. Zero current, and
        /// the next driver needs `arm`.
        DriverEnded = 13,
    }
}

wire_code_enum! {
    /// The daemon's answer to one [`Setpoint`](super::Setpoint) or request; travels in
    /// [`VerdictEntry::verdict`]. Everything but `Accepted` is a refusal, and nothing changed.
    pub enum RequestVerdict {
        /// Taken: the reference changed or the request was acted on (or was already true).
        Accepted = 0,
        /// A trajectory parameter or `theta_d_rad` is NaN or infinite.
        NonFinite = 1,
        /// `request` is not a known [`Request`](super::Request) code.
        UnknownRequest = 2,
        /// A trajectory `kind` is not a known [`TrajectoryKind`](super::TrajectoryKind) code.
        UnknownTrajectory = 3,
        /// The x trajectory leaves `[limits.x_min_m, limits.x_max_m]` (a hold, a step's
        /// either value, a ramp's start, a sine's offset ± amplitude). (Before code 21 this
        /// code also covered a trajectory faster than `limits.speed_max_m_s`.)
        OutsideEnvelopeX = 4,
        /// The heading trajectory turns faster than `limits.yaw_rate_max_rad_s`.
        OutsideEnvelopeYawRate = 5,
        /// |theta_d| is larger than the envelope allows.
        OutsideEnvelopeThetaD = 6,
        /// A fault is latched (the robot fell or the controller failed): only `reset` clears it.
        FaultLatched = 7,
        /// `reset` while balancing: there is nothing to reset, and a reset must never cut a
        /// standing robot's current.
        NothingToReset = 8,
        /// The daemon is shutting down.
        ShuttingDown = 9,
        /// A bring-up request outside [`Mode::Disarmed`]: bring-up drives the wheels open
        /// loop, so it never starts from a state that balances or may balance.
        BringUpNeedsDisarmed = 10,
        /// A request other than `disarm` while a bring-up pulse runs: the pulse ends by itself
        /// within `limits.bringup_duration_ms`, and `disarm` ends it at once.
        BringUpRunning = 11,
        /// A bring-up request without fresh samples from the driver: the pulse is judged from
        /// the samples, and current flows only in answer to them.
        BringUpNeedsSamples = 12,
        /// A bring-up request while the newest sample shows a wheel turning faster than
        /// `limits.bringup_min_speed_m_s`: the samples could not tell what the pulse did.
        BringUpWheelsTurning = 13,
        /// Bring-up result: the wheel turned the documented way (x_dot and psi_dot signs).
        BringUpAsDocumented = 14,
        /// Bring-up result: x_dot and psi_dot both have the wrong sign.
        BringUpReversed = 15,
        /// Bring-up result: x_dot has the documented sign, psi_dot the wrong one.
        BringUpYawReversed = 16,
        /// Bring-up result: psi_dot has the documented sign, x_dot the wrong one.
        BringUpForwardReversed = 17,
        /// Bring-up result: neither x_dot nor psi_dot moved by the wheel speed
        /// `limits.bringup_min_speed_m_s`.
        BringUpNoMotion = 18,
        /// Bring-up result: one of x_dot and psi_dot moved and the other did not, which no
        /// single wheel turning gives.
        BringUpInconsistent = 19,
        /// Bring-up result: the pulse was cut short (stale samples, a rejected sample, a
        /// stall, `disarm` or shutdown); zero current at once.
        BringUpAborted = 20,
        /// The x trajectory asks for more than `limits.speed_max_m_s`: a ramp's rate or a
        /// sine's peak rate |amplitude| · 2π · frequency. (A step or a far hold is not refused:
        /// the daemon shapes it into a motion within the limits.)
        OutsideEnvelopeXSpeed = 21,
        /// A sine on x whose peak acceleration |amplitude| · (2π · frequency)² exceeds
        /// `limits.accel_max_m_s2`: the reference would leave the robot behind at every turn.
        OutsideEnvelopeXAccel = 22,
        /// A sine on psi whose peak acceleration exceeds `limits.yaw_accel_max_rad_s2`.
        OutsideEnvelopeYawAccel = 23,
        /// The heading trajectory leaves ±1e6 rad (a hold, a step's either value, a ramp's
        /// start, a sine's offset ± amplitude): the daemon rejects a sample whose heading is
        /// beyond that as a sensor fault, so such a reference would end in a stop.
        OutsideEnvelopePsi = 24,
        /// Every parameter is finite but the trajectory's value, rate or acceleration is not:
        /// it overflows f64 (a sine's offset + amplitude, amplitude · 2π · frequency or
        /// amplitude · (2π · frequency)² beyond 1.8e308, e.g. amplitude 5e-324 at 1e308 Hz).
        /// The controller would be handed an infinite or NaN reference.
        DerivativeNotFinite = 25,
        /// A sine faster than half the control rate (`loop.rate_hz` / 2): sampled once a
        /// period it is another, aliased signal, and its phase 2π f t overflows far sooner.
        FrequencyAboveNyquist = 26,
    }
}

impl RequestVerdict {
    /// True for [`RequestVerdict::Accepted`].
    pub const fn is_accepted(self) -> bool {
        matches!(self, RequestVerdict::Accepted)
    }

    /// A bring-up pulse's result rather than a verdict on a request: the daemon reports it in
    /// a second [`VerdictEntry`] with the request's `seq` once the pulse is over (the first,
    /// [`RequestVerdict::Accepted`], came when the pulse started). Never a refusal.
    pub const fn is_bringup_result(self) -> bool {
        matches!(
            self,
            RequestVerdict::BringUpAsDocumented
                | RequestVerdict::BringUpReversed
                | RequestVerdict::BringUpYawReversed
                | RequestVerdict::BringUpForwardReversed
                | RequestVerdict::BringUpNoMotion
                | RequestVerdict::BringUpInconsistent
                | RequestVerdict::BringUpAborted
        )
    }

    /// Why the request was refused, or what a bring-up pulse found, in words for an
    /// operator; "accepted" when it was accepted.
    pub const fn describe(self) -> &'static str {
        match self {
            RequestVerdict::Accepted => "accepted",
            RequestVerdict::NonFinite => "a value is NaN or infinite",
            RequestVerdict::UnknownRequest => "unknown request code",
            RequestVerdict::UnknownTrajectory => "unknown trajectory kind",
            RequestVerdict::OutsideEnvelopeX => "x leaves [limits.x_min_m, limits.x_max_m]",
            RequestVerdict::OutsideEnvelopeYawRate => "yaw rate exceeds limits.yaw_rate_max_rad_s",
            RequestVerdict::OutsideEnvelopeThetaD => "theta_d outside the envelope",
            RequestVerdict::FaultLatched => "a fault is latched; reset first",
            RequestVerdict::NothingToReset => "balancing: nothing to reset",
            RequestVerdict::ShuttingDown => "the daemon is shutting down",
            RequestVerdict::BringUpNeedsDisarmed => {
                "bring-up runs only from disarmed (disarm first; a latched fault needs reset)"
            }
            RequestVerdict::BringUpRunning => {
                "a bring-up pulse is running (it ends by itself; disarm ends it now)"
            }
            RequestVerdict::BringUpNeedsSamples => {
                "no fresh samples from the motor driver: bring-up needs it running"
            }
            RequestVerdict::BringUpWheelsTurning => {
                "a wheel is turning: bring-up starts only with both wheels at rest"
            }
            RequestVerdict::BringUpAsDocumented => "the wheel turned the documented way",
            RequestVerdict::BringUpReversed => "x_dot and psi_dot both have the wrong sign",
            RequestVerdict::BringUpYawReversed => {
                "x_dot has the documented sign but psi_dot the wrong one"
            }
            RequestVerdict::BringUpForwardReversed => {
                "psi_dot has the documented sign but x_dot the wrong one"
            }
            RequestVerdict::BringUpNoMotion => {
                "no motion: below limits.bringup_min_speed_m_s in x_dot and psi_dot"
            }
            RequestVerdict::BringUpInconsistent => {
                "one of x_dot and psi_dot moved and the other did not"
            }
            RequestVerdict::BringUpAborted => "the pulse was cut short",
            RequestVerdict::OutsideEnvelopeXSpeed => {
                "x is faster than limits.speed_max_m_s (a ramp's rate or a sine's peak rate)"
            }
            RequestVerdict::OutsideEnvelopeXAccel => {
                "x accelerates faster than limits.accel_max_m_s2 (a sine's peak acceleration)"
            }
            RequestVerdict::OutsideEnvelopeYawAccel => {
                "psi accelerates faster than limits.yaw_accel_max_rad_s2 (a sine's peak \
                 acceleration)"
            }
            RequestVerdict::OutsideEnvelopePsi => {
                "psi leaves [-1e6, 1e6] rad, the heading a valid sample may report"
            }
            RequestVerdict::DerivativeNotFinite => {
                "the trajectory's value, rate or acceleration overflows f64 (e.g. a sine's \
                 amplitude x 2 pi x frequency)"
            }
            RequestVerdict::FrequencyAboveNyquist => {
                "a sine's frequency is above half the control rate (loop.rate_hz / 2)"
            }
        }
    }
}

/// One verdict: which request (`seq`, the sender's [`Setpoint::seq`](super::Setpoint::seq)),
/// what it asked for, and the answer.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[type_name("balanced.VerdictEntry.v1")]
pub struct VerdictEntry {
    /// The request's `seq`; 0 marks an unused entry.
    pub seq: u64,
    /// The [`Request`](super::Request) code the message carried (as sent, maybe unknown).
    pub request: u32,
    /// The [`RequestVerdict`] code.
    pub verdict: u32,
}

impl VerdictEntry {
    /// An unused entry.
    pub const EMPTY: VerdictEntry = VerdictEntry {
        seq: 0,
        request: 0,
        verdict: 0,
    };

    /// Decodes [`VerdictEntry::verdict`].
    pub const fn decode_verdict(&self) -> Result<RequestVerdict, UnknownCodeError> {
        RequestVerdict::from_code(self.verdict)
    }

    /// Whether a second verdict will follow this one under the same seq: an accepted
    /// bring-up request is answered again with its pulse's result.
    pub fn result_follows(&self) -> bool {
        let bringup = matches!(
            super::Request::from_code(self.request),
            Ok(super::Request::BringUpLeft | super::Request::BringUpRight)
        );
        bringup && self.decode_verdict().is_ok_and(|v| v.is_accepted())
    }
}

/// The daemon's answer on an operator channel (see
/// [`OperatorRequest`](super::OperatorRequest)): a status, or a verdict with the telemetry of
/// the moment right after it, so the mode shown is the request's effect.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("balanced.OperatorResponse.v1")]
pub struct OperatorResponse {
    /// The `seq` the operator gave its request's setpoint (0 for a status).
    pub operator_seq: u64,
    /// The daemon's own number for the request: what its log, the record and
    /// [`Telemetry::verdicts`] show; 0 for a status.
    pub daemon_seq: u64,
    /// An [`OperatorAnswer`] code.
    pub answer: u32,
    /// The [`RequestVerdict`] code of a verdict or a bring-up result; 0 for a status.
    pub verdict: u32,
    /// The daemon's telemetry when it answered.
    pub telemetry: Telemetry,
}

impl OperatorResponse {
    /// Decodes [`OperatorResponse::answer`].
    pub const fn decode_answer(&self) -> Result<OperatorAnswer, UnknownCodeError> {
        OperatorAnswer::from_code(self.answer)
    }

    /// The verdict as telemetry's verdict list and the daemon's log carry it, under the
    /// daemon's own number for the request.
    pub const fn entry(&self, request: u32) -> VerdictEntry {
        VerdictEntry {
            seq: self.daemon_seq,
            request,
            verdict: self.verdict,
        }
    }
}

wire_code_enum! {
    /// What an [`OperatorResponse`] is. Travels as a `u32`.
    pub enum OperatorAnswer {
        /// The answer to [`OperatorAsk::Status`](super::OperatorAsk::Status).
        Status = 0,
        /// The control loop's verdict on a setpoint or request.
        Verdict = 1,
        /// A bring-up pulse's result, after its verdict.
        BringUpResult = 2,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zeroed_equals_default() {
        assert_eq!(Telemetry::zeroed(), Telemetry::default());
    }

    #[test]
    fn every_reject_reason_has_its_own_slot() {
        assert_eq!(RejectReason::ALL.len(), RejectReason::COUNT);
        let mut t = Telemetry::zeroed();
        for (i, &r) in RejectReason::ALL.iter().enumerate() {
            assert_eq!(r.index(), i);
            t.rejected_by_reason[r.index()] = i as u64 + 10;
        }
        assert_eq!(t.rejected_for(RejectReason::Stale), 14);
        assert_eq!(t.rejected_for(RejectReason::Other), 17);
        assert_eq!(t.rejected_for(RejectReason::StampOutOfOrder), 21);
    }

    #[test]
    fn latency_indices_are_in_range_and_distinct() {
        let pcts = [
            Telemetry::P50,
            Telemetry::P90,
            Telemetry::P99,
            Telemetry::P99_9,
            Telemetry::P99_99,
            Telemetry::MAX,
        ];
        assert_eq!(pcts, [0, 1, 2, 3, 4, 5]);
        let mut t = Telemetry::zeroed();
        t.latency_ns[Stage::EndToEnd.index()][Telemetry::P99] = 7;
        assert_eq!(t.latency(Stage::EndToEnd)[Telemetry::P99], 7);
    }

    #[test]
    fn rt_status_bits_are_distinct() {
        let bits = [
            Telemetry::MLOCK_OK,
            Telemetry::AFFINITY_OK,
            Telemetry::SCHED_FIFO_OK,
            Telemetry::DMA_LATENCY_OK,
            Telemetry::STACK_PREFAULTED,
        ];
        let all = bits.iter().fold(0, |acc, b| acc | b);
        assert_eq!(all.count_ones(), bits.len() as u32);
    }

    #[test]
    fn codes_decode_and_reject_unknown_values() {
        let t = Telemetry {
            mode: 1,
            fault: 3,
            last_transition_cause: 5,
            ..Telemetry::zeroed()
        };
        assert_eq!(t.decode_mode(), Ok(Mode::Balancing));
        assert_eq!(t.decode_fault(), Ok(FaultCode::Fall));
        assert_eq!(t.decode_transition_cause(), Ok(TransitionCause::Fault));
        assert_eq!(RejectReason::from_code(12).unwrap_err().code, 12);
        assert_eq!(
            TransitionCause::from_code(99).unwrap_err().field,
            "TransitionCause"
        );
    }

    #[test]
    fn the_controller_name_round_trips_and_garbage_reads_as_none() {
        let mut t = Telemetry::zeroed();
        assert_eq!(t.controller(), None);
        t.set_controller("lqr");
        assert_eq!(t.controller(), Some("lqr"));
        t.set_controller("a-name-longer-than-sixteen");
        assert_eq!(t.controller(), Some("a-name-longer-th"));
        t.controller_name[0] = 0xff;
        assert_eq!(t.controller(), None);
    }

    #[test]
    fn a_verdict_is_found_by_its_seq_and_unused_entries_never_match() {
        let mut t = Telemetry::zeroed();
        assert_eq!(t.verdict_for(0), None);
        t.verdicts[3] = VerdictEntry {
            seq: 42,
            request: 1,
            verdict: RequestVerdict::FaultLatched.code(),
        };
        let v = t.verdict_for(42).unwrap();
        assert_eq!(v.decode_verdict(), Ok(RequestVerdict::FaultLatched));
        assert!(!RequestVerdict::FaultLatched.is_accepted());
        assert_eq!(t.verdict_for(41), None);
        assert_eq!(size_of::<VerdictEntry>(), 16);
    }

    #[test]
    fn state_indices_and_names_follow_the_state_sample() {
        let sample = super::super::driver_to_daemon::tests::numbered_state();
        let t = Telemetry {
            state: sample.state_array(),
            ..Telemetry::zeroed()
        };
        for (index, value, name) in [
            (Telemetry::STATE_X, sample.x_m, "x_m"),
            (Telemetry::STATE_X_DOT, sample.x_dot_m_s, "x_dot_m_s"),
            (Telemetry::STATE_THETA, sample.pitch_rad, "pitch_rad"),
            (
                Telemetry::STATE_THETA_DOT,
                sample.pitch_rate_rad_s,
                "pitch_rate_rad_s",
            ),
            (Telemetry::STATE_PSI, sample.yaw_rad, "yaw_rad"),
            (
                Telemetry::STATE_PSI_DOT,
                sample.yaw_rate_rad_s,
                "yaw_rate_rad_s",
            ),
        ] {
            assert_eq!(t.state[index], value, "{name}");
            assert_eq!(Telemetry::STATE_NAMES[index], name);
        }
        let refs = [
            Telemetry::REFERENCE_X_D,
            Telemetry::REFERENCE_THETA_D,
            Telemetry::REFERENCE_PSI_D,
        ];
        assert_eq!(refs, [0, 3, 6]);
        assert_eq!([Telemetry::COMMAND_LEFT, Telemetry::COMMAND_RIGHT], [0, 1]);
    }

    #[test]
    fn layout_has_no_implicit_padding() {
        // seq, uptime, config hash, last setpoint; the counters; by reason; the verdicts (16
        // bytes each); the latency table.
        let u64s = 4
            + Counters::COUNT
            + RejectReason::COUNT
            + 2 * Telemetry::VERDICTS
            + Stage::COUNT * Telemetry::PERCENTILES;
        // sliding s and s3, weights, f_hat, f_nominal, spin duty, hybrid duty and its cap; the
        // robot: state, reference, command.
        let f64s = 2 + 3 * 3 + 3 + 6 + 9 + 2;
        // mode, fault, cause, rt status; the controller's name.
        assert_eq!(
            size_of::<Telemetry>(),
            u64s * 8 + f64s * 8 + 4 * 4 + Telemetry::CONTROLLER_NAME_LEN
        );
    }
}
