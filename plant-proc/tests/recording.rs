//! A simulated run's MCAP recording as balance-foxglove reads it back: one cycle per step,
//! the sample the controller saw (not the true state), and the fall on `/mode`.

use balance_control::{AnyController, ControllerKind};
use balance_foxglove::{read_recording, Recording};
use balance_plant::closed_loop::{self, ClosedLoopRun, ControlStep};
use balance_plant::recording::{simulated_cycle, SimulatedRecording};
use balance_plant::scenario::Scenario;

mod common;
use common::{shipped_gains, shipped_robot};

/// Runs `scenario` (TOML text) with AHSMC and the default gains, recording to `name`.mcap
/// in a fresh directory; returns the run, every step's sample as the controller saw it, and
/// the recording as balance-foxglove reads it back.
fn recorded_run(name: &str, scenario: &str) -> (ClosedLoopRun, Vec<[f64; 6]>, Recording) {
    let path = common::scratch(&format!("recording-{name}")).join(format!("{name}.mcap"));
    let scenario = Scenario::parse("test.toml", scenario).unwrap();
    let robot = shipped_robot();
    let gains = shipped_gains("gains/default.toml", &robot);
    let mut controller = AnyController::build(ControllerKind::Ahsmc, robot, &gains).unwrap();
    let mut recording =
        SimulatedRecording::create(&path, "ahsmc on test", 1_700_000_000e9 as u64).unwrap();
    let mut samples = Vec::new();
    let run = closed_loop::run_observed(
        &scenario,
        &robot,
        &mut controller,
        |step: &ControlStep<'_>| {
            assert_eq!(simulated_cycle(step).state, *step.sample);
            samples.push(*step.sample);
            recording.step(step);
        },
    )
    .unwrap();
    recording.finish().unwrap();
    (run, samples, read_recording(&path).unwrap())
}

#[test]
fn a_noisy_run_records_the_sample_the_controller_saw_once_per_step() {
    let (run, samples, recording) = recorded_run(
        "noisy",
        "duration_s = 0.2\ncontrol_period_s = 0.001\nsubstep_s = 0.0001\n\
         [noise]\ntheta = 1e-3\nseed = 7\n",
    );
    assert_eq!(recording.cycles.len(), run.records.len());
    assert_eq!(recording.metadata_cycles(), Some(run.records.len() as u64));
    for topic in balance_foxglove::topics::PER_CYCLE {
        assert_eq!(
            recording.messages_per_topic.get(topic),
            Some(&(run.records.len() as u64)),
            "{topic}"
        );
    }
    let mut differ = 0;
    for (k, ((cycle, sample), step)) in recording
        .cycles
        .iter()
        .zip(&samples)
        .zip(&run.records)
        .enumerate()
    {
        let s = &cycle.state;
        let recorded = s.state_array();
        assert_eq!(&recorded, sample, "step {k}");
        assert_eq!(s.seq, k as u64 + 1);
        assert_eq!(s.stamp_ns, k as u64 * 1_000_000);
        assert_eq!(
            (cycle.command.i_left_a, cycle.command.i_right_a),
            (step.currents.left_a, step.currents.right_a)
        );
        assert_eq!(cycle.command.mode, "Balancing");
        // Only θ is noisy: the other channels are the truth, θ is not.
        assert_eq!(recorded[0], step.state[0]);
        if recorded[2] != step.state[2] {
            differ += 1;
        }
    }
    assert_eq!(differ, run.records.len(), "every θ sample carries noise");
    assert_eq!(recording.transitions.len(), 1);
    assert!(
        recording.transitions[0].contains("start -> Balancing: ahsmc on test"),
        "{:?}",
        recording.transitions
    );
}

#[test]
fn a_fall_ends_the_recording_with_a_mode_message() {
    // Tipped far and falling fast: no current within the limit catches it.
    let (run, _, recording) = recorded_run(
        "fall",
        "duration_s = 2.0\ncontrol_period_s = 0.001\nsubstep_s = 0.0001\n\
         [initial]\ntheta = 1.4\ntheta_dot = 10.0\n",
    );
    let fell_at = run.fell_at_s.expect("the robot falls");
    assert_eq!(recording.cycles.len(), run.records.len());
    assert_eq!(
        recording.transitions.len(),
        2,
        "{:?}",
        recording.transitions
    );
    let fall = &recording.transitions[1];
    assert!(fall.starts_with("#2 Balancing -> Fault(Fall)"), "{fall}");
    let fell_at_ns = (run.records.len() as u64 - 1) * 1_000_000;
    assert!((fell_at - fell_at_ns as f64 / 1e9).abs() < 1e-12);
    assert!(
        fall.contains(&format!("at t = {} s", fell_at_ns as f64 / 1e9)),
        "{fall}"
    );
    assert_eq!(recording.cycles.last().unwrap().state.stamp_ns, fell_at_ns);
}
