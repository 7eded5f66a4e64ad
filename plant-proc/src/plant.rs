//! The simulated robot: the true model integrated in RK4 substeps between control samples,
//! with sensor noise, external force pulses and a computation delay.
//!
//! One control period of the plant is: the controller samples [`SimulatedPlant::measure`] at
//! its start, sends a command with [`SimulatedPlant::apply`], and [`SimulatedPlant::advance_period`]
//! integrates the true state to the next sample with the current held constant (zero-order
//! hold, as a motor driver holds its last setpoint). The offline simulator and the plant
//! process drive this same type, so that a run over iceoryx2 in lockstep and an in-process run
//! step identical arithmetic.
//!
//! Two bench set-ups of a real robot's first day can be simulated too: the robot held with
//! its wheels off the ground ([`Support::WheelsOffGround`], for `balancectl bringup`), and a
//! wheel wired backwards ([`PlantConfig::reversed_wheel`]), the mistake bring-up exists to
//! catch.

use core::fmt;

use balance_control::integrator::{rk4_step_with, rk4_steps_with};
use balance_control::model::{all_finite, idx, GeneralizedForce, ModelConstants, State};
use balance_control::time::seconds_from_ns;
use balance_control::{RobotParams, Wheel, WheelCurrents};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use crate::timing::substep_start_ns;

/// The longest computation delay, in whole control periods, a plant can model. The delay
/// queue is a fixed array of this size plus one, so that stepping never allocates.
pub const MAX_DELAY_PERIODS: usize = 100;

const DELAY_SLOTS: usize = MAX_DELAY_PERIODS + 1;

/// An external generalized force applied on `start_ns ≤ t < end_ns` (plant time, ns).
///
/// The bounds are integer nanoseconds rather than seconds so that a pulse written as
/// `start_s = 5.0` begins exactly at the substep stamped 5 000 000 000 ns: comparing
/// `seconds_from_ns(t_ns)` with 5.0 would depend on the rounding of `t_ns as f64 * 1e-9`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pulse {
    pub start_ns: u64,
    pub end_ns: u64,
    /// [F_x N, T_θ N·m, T_ψ N·m], added to τ_ext of the model (eq. 2).
    pub force: GeneralizedForce,
}

impl Pulse {
    /// Whether the pulse acts at `t_ns`.
    #[inline]
    pub fn is_active(&self, t_ns: u64) -> bool {
        self.start_ns <= t_ns && t_ns < self.end_ns
    }
}

/// Gaussian sensor noise added to every measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation per state component [x m, ẋ m/s, θ rad, θ̇ rad/s, ψ rad, ψ̇ rad/s].
    pub std: State,
    /// Seed of the ChaCha8 stream the noise is drawn from.
    pub seed: u64,
}

impl SensorNoise {
    /// Perfect sensors.
    pub const NONE: SensorNoise = SensorNoise {
        std: [0.0; 6],
        seed: 0,
    };

    fn is_silent(&self) -> bool {
        self.std.iter().all(|s| *s == 0.0)
    }
}

/// How the robot is held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Support {
    /// On its wheels on level ground: eq. 2.
    #[default]
    OnGround,
    /// Held upright on a stand with both wheels off the ground, as for `balancectl bringup`:
    /// θ = θ̇ = 0 throughout, and each wheel spins on its own, J φ̈ = K_m i − cα φ̇ (eq. 2's
    /// wheel torque K_m i and the bearing friction of D, whose relative rate is φ̇ with the
    /// body still). The samples report x and ψ from the wheel angles as a driver's encoder
    /// formulas do, x = r(φ_L + φ_R)/2 and ψ = r(φ_R − φ_L)/d, so that
    /// ẍ = r K_m (i_L + i_R)/(2J) − (cα/J) ẋ and ψ̈ = r K_m (i_R − i_L)/(d J) − (cα/J) ψ̇.
    /// The scenario's disturbances act on the body, which the stand holds: they are ignored.
    WheelsOffGround,
}

/// Everything a [`SimulatedPlant`] is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    /// The true robot (the controller keeps its own nominal model).
    pub robot: RobotParams,
    /// The true state at time 0.
    pub initial: State,
    /// Control period, ns: the interval between samples and between commands.
    pub period_ns: u64,
    /// RK4 step, ns; `period_ns` must be a whole multiple of it.
    pub substep_ns: u64,
    /// External force pulses; overlapping pulses add.
    pub disturbances: Vec<Pulse>,
    pub noise: SensorNoise,
    /// Whole control periods between computing a command and its taking effect.
    pub delay_periods: usize,
    /// On the ground, or held with the wheels off it.
    pub support: Support,
    /// A wiring mistake: this wheel's motor gets the negated current (the command and the
    /// trajectory keep the current as commanded; only the motor sees the sign flipped).
    pub reversed_wheel: Option<Wheel>,
}

/// Why a [`PlantConfig`] cannot make a plant; each variant carries the numbers that explain it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PlantBuildError {
    /// A robot parameter is not finite and positive.
    InvalidRobot { name: &'static str, value: f64 },
    /// A component of the initial state is not finite.
    NonFiniteInitialState { index: usize, value: f64 },
    /// The period or the substep is zero.
    ZeroInterval { period_ns: u64, substep_ns: u64 },
    /// The period is not a whole multiple of the substep.
    PeriodNotMultipleOfSubstep { period_ns: u64, substep_ns: u64 },
    /// More delay than the fixed queue holds.
    DelayTooLong { requested: usize, max: usize },
    /// A noise standard deviation is negative or not finite.
    InvalidNoise { index: usize, std: f64 },
    /// A pulse ends before it starts or has a non-finite force.
    InvalidPulse {
        index: usize,
        start_ns: u64,
        end_ns: u64,
    },
}

impl fmt::Display for PlantBuildError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            PlantBuildError::InvalidRobot { name, value } => write!(
                f,
                "true robot parameter {name} = {value} is out of range; allowed finite and > 0"
            ),
            PlantBuildError::NonFiniteInitialState { index, value } => {
                write!(f, "initial state component {index} = {value} is not finite")
            }
            PlantBuildError::ZeroInterval {
                period_ns,
                substep_ns,
            } => write!(
                f,
                "period {period_ns} ns and substep {substep_ns} ns must both be > 0"
            ),
            PlantBuildError::PeriodNotMultipleOfSubstep {
                period_ns,
                substep_ns,
            } => write!(
                f,
                "the period {period_ns} ns is not a whole multiple of the substep {substep_ns} ns"
            ),
            PlantBuildError::DelayTooLong { requested, max } => write!(
                f,
                "delay of {requested} periods is out of range; allowed 0..={max}"
            ),
            PlantBuildError::InvalidNoise { index, std } => write!(
                f,
                "noise std of state component {index} = {std} is out of range; allowed finite \
                 and >= 0"
            ),
            PlantBuildError::InvalidPulse {
                index,
                start_ns,
                end_ns,
            } => write!(
                f,
                "disturbance pulse {index} ({start_ns} ns to {end_ns} ns) must end after it \
                 starts and have a finite force"
            ),
        }
    }
}

impl std::error::Error for PlantBuildError {}

/// The simulated robot. Built once (all allocation happens in [`SimulatedPlant::new`]); after
/// that every method is total and allocation-free, and the same config always produces the
/// same bits: the only randomness is the seeded ChaCha8 stream, drawn in a fixed order.
#[derive(Debug, Clone)]
pub struct SimulatedPlant {
    robot: RobotParams,
    /// `robot.constants()`, computed once: every RK4 substep would otherwise redo its
    /// divisions (the same values, so the same bits).
    model: ModelConstants,
    state: State,
    /// Index of the control period that starts at `time_ns()`.
    step: u64,
    period_ns: u64,
    substep_ns: u64,
    substeps_per_period: u64,
    substep_s: f64,
    disturbances: Vec<Pulse>,
    noisy: bool,
    noise: [Normal<f64>; 6],
    rng: ChaCha8Rng,
    delay_periods: usize,
    /// Ring of commands indexed by `step % DELAY_SLOTS`: slot k holds the command for period
    /// k's computation (the latest `apply` during that period, else the one before it).
    commands: [WheelCurrents; DELAY_SLOTS],
    support: Support,
    reversed_wheel: Option<Wheel>,
}

/// The robot, the initial state, the intervals and the delay: what the plant's arithmetic
/// divides by or indexes with.
fn check_robot_and_timing(config: &PlantConfig) -> Result<(), PlantBuildError> {
    if let Some((name, value)) = config.robot.first_invalid() {
        return Err(PlantBuildError::InvalidRobot { name, value });
    }
    if let Some((index, &value)) = config
        .initial
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
    {
        return Err(PlantBuildError::NonFiniteInitialState { index, value });
    }
    let (period_ns, substep_ns) = (config.period_ns, config.substep_ns);
    if period_ns == 0 || substep_ns == 0 {
        return Err(PlantBuildError::ZeroInterval {
            period_ns,
            substep_ns,
        });
    }
    if !period_ns.is_multiple_of(substep_ns) {
        return Err(PlantBuildError::PeriodNotMultipleOfSubstep {
            period_ns,
            substep_ns,
        });
    }
    if config.delay_periods > MAX_DELAY_PERIODS {
        return Err(PlantBuildError::DelayTooLong {
            requested: config.delay_periods,
            max: MAX_DELAY_PERIODS,
        });
    }
    Ok(())
}

/// One zero-mean normal per state component, with that component's standard deviation.
fn noise_distributions(noise: &SensorNoise) -> Result<[Normal<f64>; 6], PlantBuildError> {
    let std = noise.std;
    if let Some((index, &std)) = std
        .iter()
        .enumerate()
        .find(|(_, s)| !(s.is_finite() && **s >= 0.0))
    {
        return Err(PlantBuildError::InvalidNoise { index, std });
    }
    let normal = |index: usize| {
        Normal::new(0.0, std[index]).map_err(|_| PlantBuildError::InvalidNoise {
            index,
            std: std[index],
        })
    };
    Ok([
        normal(0)?,
        normal(1)?,
        normal(2)?,
        normal(3)?,
        normal(4)?,
        normal(5)?,
    ])
}

fn check_pulses(disturbances: &[Pulse]) -> Result<(), PlantBuildError> {
    for (index, pulse) in disturbances.iter().enumerate() {
        if pulse.end_ns <= pulse.start_ns || !all_finite(&pulse.force) {
            return Err(PlantBuildError::InvalidPulse {
                index,
                start_ns: pulse.start_ns,
                end_ns: pulse.end_ns,
            });
        }
    }
    Ok(())
}

impl SimulatedPlant {
    /// Validate `config` and build the plant at time 0.
    pub fn new(config: PlantConfig) -> Result<Self, PlantBuildError> {
        check_robot_and_timing(&config)?;
        let noise = noise_distributions(&config.noise)?;
        check_pulses(&config.disturbances)?;
        let (period_ns, substep_ns) = (config.period_ns, config.substep_ns);
        let mut state = config.initial;
        if config.support == Support::WheelsOffGround {
            // Held upright, the wheels at rest when the run starts.
            for i in [idx::X_DOT, idx::THETA, idx::THETA_DOT, idx::PSI_DOT] {
                state[i] = 0.0;
            }
        }
        Ok(SimulatedPlant {
            robot: config.robot,
            model: config.robot.constants(),
            state,
            step: 0,
            period_ns,
            substep_ns,
            substeps_per_period: period_ns / substep_ns,
            substep_s: seconds_from_ns(substep_ns),
            disturbances: config.disturbances,
            noisy: !config.noise.is_silent(),
            noise,
            rng: ChaCha8Rng::seed_from_u64(config.noise.seed),
            delay_periods: config.delay_periods,
            commands: [WheelCurrents::ZERO; DELAY_SLOTS],
            support: config.support,
            reversed_wheel: config.reversed_wheel,
        })
    }

    /// A sample of the state at `time_ns()`: the true state plus noise.
    ///
    /// When any channel is noisy, every call draws exactly six normals in state order
    /// (x, ẋ, θ, θ̇, ψ, ψ̇), including channels whose std is zero, so that one channel's noise
    /// realization does not change when another channel's std does. Without noise the true
    /// state is returned as is and no random number is drawn.
    pub fn measure(&mut self) -> State {
        let mut sample = self.state;
        if self.noisy {
            for (value, normal) in sample.iter_mut().zip(self.noise.iter()) {
                *value += normal.sample(&mut self.rng);
            }
        }
        sample
    }

    /// Hand the plant the command computed in the current period. With a delay of d periods
    /// it acts during period `step + d`; a later `apply` in the same period replaces it, and a
    /// period without any `apply` repeats the previous period's command.
    pub fn apply(&mut self, command: WheelCurrents) {
        self.commands[slot(self.step)] = command;
    }

    /// The currents that act during the current period: the command of d periods ago, zero
    /// before the first command has come through the delay.
    pub fn active_command(&self) -> WheelCurrents {
        let delay = self.delay_periods as u64;
        if self.step < delay {
            WheelCurrents::ZERO
        } else {
            self.commands[slot(self.step - delay)]
        }
    }

    /// Integrate one control period in RK4 substeps with the active current held, the
    /// disturbance evaluated at the start of each substep (t_ns = k·period_ns + i·substep_ns).
    ///
    /// A period that no pulse touches integrates through `rk4_steps_with` with τ_ext = 0,
    /// the same zero the sum of no pulses gives, so the same bits. That one loop, with the
    /// model evaluated inline, is what the benchmark's floor integrates with; stepping
    /// `rk4_step_with` from here per substep, with the pulses looked up each time, cost
    /// 950 ns a period against its 790 (`balance-bench simulator`, bench/README.md).
    pub fn advance_period(&mut self) {
        let command = self.motor_currents(self.active_command());
        let currents = [command.left_a, command.right_a];
        let substeps = self.substeps_per_period;
        let h = self.substep_s;
        let mut state = self.state;
        match self.support {
            Support::OnGround if !self.pulse_touches_period() => {
                state = rk4_steps_with(&self.model, &state, currents, &[0.0; 3], h, substeps);
            }
            Support::OnGround => {
                for i in 0..substeps {
                    let t_ns = substep_start_ns(self.step, self.period_ns, i, self.substep_ns);
                    let external = self.external_force_at(t_ns);
                    state = rk4_step_with(&self.model, &state, currents, &external, h);
                }
            }
            Support::WheelsOffGround => {
                for _ in 0..substeps {
                    state = free_wheels_step(&self.robot, &state, currents, h);
                }
            }
        }
        self.state = state;
        // The next period starts holding this period's command; its own `apply` overwrites
        // it. The slot being overwritten is DELAY_SLOTS periods old, older than any delay reads.
        self.commands[slot(self.step + 1)] = self.commands[slot(self.step)];
        self.step += 1;
    }

    /// Whether any pulse acts at some substep start of the current period.
    fn pulse_touches_period(&self) -> bool {
        let first = substep_start_ns(self.step, self.period_ns, 0, self.substep_ns);
        let last = substep_start_ns(
            self.step,
            self.period_ns,
            self.substeps_per_period.saturating_sub(1),
            self.substep_ns,
        );
        self.disturbances
            .iter()
            .any(|p| p.start_ns <= last && first < p.end_ns)
    }

    /// What the motors get for `command`: the command, with a reversed wheel's sign flipped.
    pub fn motor_currents(&self, command: WheelCurrents) -> WheelCurrents {
        match self.reversed_wheel {
            None => command,
            Some(Wheel::Left) => WheelCurrents {
                left_a: -command.left_a,
                ..command
            },
            Some(Wheel::Right) => WheelCurrents {
                right_a: -command.right_a,
                ..command
            },
        }
    }

    /// The sum of the pulses active at `t_ns`, [F_x N, T_θ N·m, T_ψ N·m].
    pub fn external_force_at(&self, t_ns: u64) -> GeneralizedForce {
        let mut total = [0.0; 3];
        for pulse in self.disturbances.iter().filter(|p| p.is_active(t_ns)) {
            for (sum, f) in total.iter_mut().zip(pulse.force.iter()) {
                *sum += f;
            }
        }
        total
    }

    /// The true state at `time_ns()`, without noise.
    pub fn true_state(&self) -> State {
        self.state
    }

    /// Plant time, ns: `step() · period_ns`.
    pub fn time_ns(&self) -> u64 {
        self.step * self.period_ns
    }

    /// Index of the control period that starts now (the number of periods advanced).
    pub fn step(&self) -> u64 {
        self.step
    }

    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    pub fn substep_ns(&self) -> u64 {
        self.substep_ns
    }

    /// The true robot.
    pub fn robot(&self) -> &RobotParams {
        &self.robot
    }
}

/// One step of `h` seconds of [`Support::WheelsOffGround`] with the currents held: the
/// exact solution of the two first-order equations, v' = g u − v/τ with τ = J/cα, for
/// v = ẋ (g = r K_m/(2J), u = i_L + i_R) and v = ψ̇ (g = r K_m/(d J), u = i_R − i_L):
/// v(h) = v∞ + (v − v∞) e^(−h/τ) with v∞ = g u τ, and the position by its integral.
pub fn free_wheels_step(robot: &RobotParams, s: &State, currents: [f64; 2], h: f64) -> State {
    let tau = robot.j / robot.c_alpha;
    let decay = (-h / tau).exp();
    let [left, right] = currents;
    let settle = |position: f64, rate: f64, gain: f64, input: f64| -> (f64, f64) {
        let terminal = gain * input * tau;
        let excess = rate - terminal;
        (
            position + terminal * h + excess * tau * (1.0 - decay),
            terminal + excess * decay,
        )
    };
    let (x, x_dot) = settle(
        s[idx::X],
        s[idx::X_DOT],
        robot.r * robot.k_m / (2.0 * robot.j),
        left + right,
    );
    let (psi, psi_dot) = settle(
        s[idx::PSI],
        s[idx::PSI_DOT],
        robot.r * robot.k_m / (robot.d * robot.j),
        right - left,
    );
    let mut next = *s;
    next[idx::X] = x;
    next[idx::X_DOT] = x_dot;
    next[idx::PSI] = psi;
    next[idx::PSI_DOT] = psi_dot;
    next
}

#[inline]
fn slot(step: u64) -> usize {
    (step % DELAY_SLOTS as u64) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(delay_periods: usize) -> PlantConfig {
        PlantConfig {
            robot: RobotParams::default(),
            initial: [0.0; 6],
            period_ns: 1_000_000,
            substep_ns: 100_000,
            disturbances: Vec::new(),
            noise: SensorNoise::NONE,
            delay_periods,
            support: Support::OnGround,
            reversed_wheel: None,
        }
    }

    fn command(a: f64) -> WheelCurrents {
        WheelCurrents {
            left_a: a,
            right_a: -a,
        }
    }

    #[test]
    fn a_delayed_command_acts_d_periods_later_and_zero_before() {
        let mut plant = SimulatedPlant::new(config(3)).unwrap();
        let mut active = Vec::new();
        for k in 0..8 {
            plant.apply(command(k as f64 + 1.0));
            active.push(plant.active_command().left_a);
            plant.advance_period();
        }
        assert_eq!(active, [0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn without_delay_the_command_acts_at_once_and_is_held() {
        let mut plant = SimulatedPlant::new(config(0)).unwrap();
        plant.apply(command(2.0));
        assert_eq!(plant.active_command(), command(2.0));
        plant.advance_period();
        assert_eq!(plant.active_command(), command(2.0));
    }

    #[test]
    fn the_longest_delay_fits_the_queue() {
        let mut plant = SimulatedPlant::new(config(MAX_DELAY_PERIODS)).unwrap();
        for k in 0..(3 * DELAY_SLOTS) {
            plant.apply(command(k as f64 + 1.0));
            let expected = if k < MAX_DELAY_PERIODS {
                0.0
            } else {
                (k - MAX_DELAY_PERIODS) as f64 + 1.0
            };
            assert_eq!(plant.active_command().left_a, expected, "period {k}");
            plant.advance_period();
        }
    }

    #[test]
    fn pulses_switch_on_exactly_at_their_nanosecond() {
        let mut cfg = config(0);
        cfg.disturbances = vec![Pulse {
            start_ns: 5_000_000_000,
            end_ns: 5_500_000_000,
            force: [10.0, 2.0, 0.5],
        }];
        let plant = SimulatedPlant::new(cfg).unwrap();
        assert_eq!(plant.external_force_at(4_999_900_000), [0.0; 3]);
        assert_eq!(plant.external_force_at(5_000_000_000), [10.0, 2.0, 0.5]);
        assert_eq!(plant.external_force_at(5_499_900_000), [10.0, 2.0, 0.5]);
        assert_eq!(plant.external_force_at(5_500_000_000), [0.0; 3]);
    }

    #[test]
    fn invalid_configs_are_refused_with_their_numbers() {
        let mut cfg = config(0);
        cfg.substep_ns = 300_000;
        assert_eq!(
            SimulatedPlant::new(cfg).unwrap_err(),
            PlantBuildError::PeriodNotMultipleOfSubstep {
                period_ns: 1_000_000,
                substep_ns: 300_000
            }
        );
        assert!(matches!(
            SimulatedPlant::new(config(MAX_DELAY_PERIODS + 1)),
            Err(PlantBuildError::DelayTooLong { .. })
        ));
        let mut cfg = config(0);
        cfg.noise.std[2] = -1.0;
        assert_eq!(
            SimulatedPlant::new(cfg).unwrap_err(),
            PlantBuildError::InvalidNoise {
                index: 2,
                std: -1.0
            }
        );
    }

    /// A plant with `support` and `reversed`, `amps` in `wheel` for `periods` periods.
    fn pulsed(
        support: Support,
        reversed: Option<Wheel>,
        wheel: Wheel,
        amps: f64,
        periods: u64,
    ) -> SimulatedPlant {
        let mut cfg = config(0);
        cfg.initial = [0.5, 0.3, 0.2, 0.1, 0.4, 0.2];
        cfg.support = support;
        cfg.reversed_wheel = reversed;
        let mut plant = SimulatedPlant::new(cfg).unwrap();
        plant.apply(WheelCurrents::only(wheel, amps));
        for _ in 0..periods {
            plant.advance_period();
        }
        plant
    }

    #[test]
    fn off_the_ground_one_wheel_spins_up_as_its_own_first_order_system() {
        let robot = RobotParams::default();
        let plant = pulsed(Support::WheelsOffGround, None, Wheel::Left, 0.3, 400);
        let s = plant.true_state();
        assert_eq!(
            (s[idx::THETA], s[idx::THETA_DOT]),
            (0.0, 0.0),
            "held upright"
        );
        // The left rim speed r φ̇_L = ẋ − ψ̇ d/2 follows (r K_m i/cα)(1 − e^(−t cα/J)); the
        // right wheel, unpowered and at rest, stays there.
        let left_rim = s[idx::X_DOT] - s[idx::PSI_DOT] * robot.d / 2.0;
        let right_rim = s[idx::X_DOT] + s[idx::PSI_DOT] * robot.d / 2.0;
        let expected = robot.r * robot.k_m * 0.3 / robot.c_alpha
            * (1.0 - (-0.4 * robot.c_alpha / robot.j).exp());
        assert!(
            (left_rim - expected).abs() < 1e-9,
            "{left_rim} vs {expected}"
        );
        assert!(right_rim.abs() < 1e-12, "{right_rim}");
        // The wheel's angle, seen as x, is the integral of its speed (x started at 0.5 m).
        let tau = robot.j / robot.c_alpha;
        let terminal = robot.r * robot.k_m * 0.3 / robot.c_alpha;
        let travelled = terminal * (0.4 - tau * (1.0 - (-0.4 / tau).exp()));
        assert!((s[idx::X] - 0.5 - travelled / 2.0).abs() < 1e-9);
    }

    #[test]
    fn a_wheel_off_the_ground_turns_the_way_the_model_turns_the_robot_on_it() {
        // Positive current in the left wheel: forward and clockwise (ψ down), on the ground
        // (eq. 2) as off it, and the opposite with the left wheel wired backwards.
        for (reversed, sign) in [(None, 1.0), (Some(Wheel::Left), -1.0)] {
            let ground = pulsed(Support::OnGround, reversed, Wheel::Left, 1.0, 1);
            let free = pulsed(Support::WheelsOffGround, reversed, Wheel::Left, 1.0, 1);
            let on_ground = pulsed(Support::OnGround, None, Wheel::Left, 0.0, 1).true_state();
            let g = ground.true_state();
            assert!(sign * (g[idx::X_DOT] - on_ground[idx::X_DOT]) > 0.0);
            assert!(sign * (g[idx::PSI_DOT] - on_ground[idx::PSI_DOT]) < 0.0);
            let f = free.true_state();
            assert!(sign * f[idx::X_DOT] > 0.0 && sign * f[idx::PSI_DOT] < 0.0);
        }
        // The right wheel turns ψ up.
        let right = pulsed(Support::WheelsOffGround, None, Wheel::Right, 1.0, 1).true_state();
        assert!(right[idx::X_DOT] > 0.0 && right[idx::PSI_DOT] > 0.0);
        // A reversed right wheel leaves the left one alone.
        let plant = pulsed(
            Support::WheelsOffGround,
            Some(Wheel::Right),
            Wheel::Left,
            1.0,
            1,
        );
        assert_eq!(
            plant.motor_currents(WheelCurrents::only(Wheel::Left, 1.0)),
            WheelCurrents::only(Wheel::Left, 1.0)
        );
    }

    #[test]
    fn noise_is_reproducible_and_absent_without_std() {
        let mut cfg = config(0);
        cfg.noise = SensorNoise {
            std: [1e-3; 6],
            seed: 7,
        };
        let mut a = SimulatedPlant::new(cfg.clone()).unwrap();
        let mut b = SimulatedPlant::new(cfg).unwrap();
        let (ya, yb) = (a.measure(), b.measure());
        assert_eq!(ya, yb);
        assert!(ya.iter().all(|v| *v != 0.0));
        let mut quiet = SimulatedPlant::new(config(0)).unwrap();
        assert_eq!(quiet.measure(), [0.0; 6]);
    }
}
