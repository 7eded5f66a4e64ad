//! The simulator's step loop allocates nothing: the real loop of `balance-sim run` and of a
//! sweep's cell (`closed_loop::drive`, `closed_loop::run`), every controller, on scenarios with
//! noise, delay and disturbances, in both plant accuracies. Counting starts at the loop's first
//! step, after the plant and the shaper are built (which may allocate), and ends when the run
//! returns. Its own test binary: a global allocator counts every thread of the process, so
//! only the measuring thread's allocations are counted, and only while it measures.

use balance_client::alloc_count::{allocations, set_counting, CountingAllocator};
use balance_control::{AnyController, ControllerKind};
use balance_plant::closed_loop;
use balance_plant::metrics::RunSummary;
use balance_plant::scenario::{PlantAccuracy, Scenario};

mod common;
mod scenario_toml;
use common::{config, shipped_gains, shipped_robot};
use scenario_toml::{Push, ScenarioToml};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// A 3 s scenario with everything the plant models: noise, a delay and two pulses.
fn busy() -> String {
    ScenarioToml {
        top_level: "delay_periods = 2",
        second_push: Some(Push {
            start_s: 1.2,
            end_s: 2.0,
            force: [0.0, 0.0, 1.0],
        }),
        noise: "theta = 1e-3\nx_dot = 1e-3\nseed = 5",
        ..ScenarioToml::default()
    }
    .text()
}

#[test]
fn the_closed_loop_steps_allocate_nothing() {
    let robot = shipped_robot();
    let gains = shipped_gains("gains/default.toml", &robot);
    let busy = Scenario::parse("busy.toml", &busy()).unwrap();
    let disturbed = Scenario::load(&config("scenarios/paper-disturbed.toml")).unwrap();
    for base in [busy, disturbed] {
        for accuracy in [PlantAccuracy::Reference, PlantAccuracy::Fast] {
            let scenario = base.clone().with_accuracy(accuracy);
            for &kind in ControllerKind::ALL {
                let what = format!("{} {kind} {}", scenario.file, accuracy.name());
                // A sweep's cell: the loop folded into a summary.
                let mut controller = AnyController::build(kind, robot, &gains).unwrap();
                let mut summary = RunSummary::new();
                let before = allocations();
                let mut steps = 0;
                closed_loop::drive(&scenario, &robot, &mut controller, |step| {
                    if step.step == 0 {
                        set_counting(true);
                    }
                    summary.add(step.record);
                    steps += 1;
                })
                .unwrap();
                set_counting(false);
                assert!(steps > 1000, "{what}: {steps} steps");
                let allocated = allocations() - before;
                assert_eq!(allocated, 0, "{what}: drive allocated {allocated} times");

                // `balance-sim run`'s loop: the trajectory grows into its reserved capacity.
                let mut controller = AnyController::build(kind, robot, &gains).unwrap();
                let before = allocations();
                let run = closed_loop::run_observed(&scenario, &robot, &mut controller, |step| {
                    if step.step == 0 {
                        set_counting(true);
                    }
                })
                .unwrap();
                set_counting(false);
                let allocated = allocations() - before;
                assert_eq!(allocated, 0, "{what}: run allocated {allocated} times");
                assert_eq!(run.records.len(), steps);
            }
        }
    }
}
