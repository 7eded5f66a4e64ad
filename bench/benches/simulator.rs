//! The offline simulator's throughput: simulated seconds per wall second on paper-nominal,
//! the in-process loop alone (no CSV, no plot).

use std::path::Path;

use balance_control::gains::GainSet;
use balance_control::{AnyController, ControllerKind, RobotParams};
use balance_plant::closed_loop::run;
use balance_plant::scenario::Scenario;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn simulator(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/paper-nominal.toml");
    let scenario = Scenario::load(&path).expect("the shipped scenario loads");
    let robot = RobotParams::default();
    let mut group = c.benchmark_group("simulator_paper_nominal");
    group.sample_size(10);
    // Throughput in elements = simulated milliseconds, so criterion reports "Kelem/s" =
    // simulated seconds per wall second.
    group.throughput(Throughput::Elements(scenario.steps()));
    for &kind in ControllerKind::ALL {
        group.bench_function(kind.name(), |b| {
            b.iter(|| {
                let mut controller = AnyController::build(kind, robot, &GainSet::DEFAULT).unwrap();
                run(&scenario, &robot, &mut controller).unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, simulator);
criterion_main!(benches);
