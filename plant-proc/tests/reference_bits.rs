//! The reference plant mode's results, pinned to the bit: every shipped scenario with every
//! controller and the shipped gains, each run reduced to one FNV-1a hash of the bits of every
//! recorded number. The daemon in lockstep must reproduce these runs bit for bit
//! (tests/tests/closed_loop.rs), so a speed-up of the simulator that changes one of them
//! changes what the daemon is compared against: such a change must fail here first.
//!
//! The hashes were taken at the commit before the simulator was optimized (e5cc3da); a change
//! that is meant to alter the reference trajectories must say so and update them.

use balance_control::ControllerKind;
use balance_plant::closed_loop::ClosedLoopRun;
use balance_plant::scenario::Scenario;

mod common;
use common::{config, run_controller, shipped_gains, shipped_robot};

/// FNV-1a over the little-endian bytes of `words`.
fn fnv1a(hash: &mut u64, word: u64) {
    for byte in word.to_le_bytes() {
        *hash ^= u64::from(byte);
        *hash = hash.wrapping_mul(0x0100_0000_01b3);
    }
}

/// Every number of every record, and when it fell.
fn fingerprint(run: &ClosedLoopRun) -> u64 {
    let mut hash = 0xcbf2_9ce4_8422_2325;
    for r in &run.records {
        for v in [r.t]
            .iter()
            .chain(r.state.iter())
            .chain([r.currents.left_a, r.currents.right_a, r.x_d, r.psi_d].iter())
            .chain([r.sliding_s, r.sliding_s3].iter())
        {
            fnv1a(&mut hash, v.to_bits());
        }
    }
    fnv1a(&mut hash, run.records.len() as u64);
    fnv1a(&mut hash, run.fell_at_s.map_or(u64::MAX, f64::to_bits));
    hash
}

/// (scenario, controller, hash) as of e5cc3da.
const PINNED: [(&str, &str, u64); 12] = [
    ("paper-nominal", "ahsmc", 0x54492bd1593f2ade),
    ("paper-nominal", "hsmc", 0xdbc34ca3f5ee2232),
    ("paper-nominal", "lqr", 0x730b8cbdb245669b),
    ("paper-disturbed", "ahsmc", 0xa3481c36df7badde),
    ("paper-disturbed", "hsmc", 0x62b5a539ebf04dd3),
    ("paper-disturbed", "lqr", 0x54079330882e274b),
    ("noisy-delayed", "ahsmc", 0xa7828d788daf8045),
    ("noisy-delayed", "hsmc", 0xae5c87ad5e949ee1),
    ("noisy-delayed", "lqr", 0xf97b68fd63468803),
    ("short", "ahsmc", 0xc1a291b60ec8011f),
    ("short", "hsmc", 0x15d03de819fa3b9c),
    ("short", "lqr", 0x354737fe9e94d813),
];

#[test]
fn reference_mode_reproduces_the_pinned_bits() {
    let robot = shipped_robot();
    let gains = shipped_gains("gains/default.toml", &robot);
    let mut got = Vec::new();
    for (scenario_name, controller, _) in PINNED {
        let scenario = Scenario::load(&config(&format!("scenarios/{scenario_name}.toml"))).unwrap();
        let kind = ControllerKind::from_name(controller).unwrap();
        let run = run_controller(&scenario, robot, kind, &gains);
        got.push((scenario_name, controller, fingerprint(&run)));
    }
    let table: String = got
        .iter()
        .map(|(s, c, h)| format!("    (\"{s}\", \"{c}\", {h:#018x}),\n"))
        .collect();
    assert_eq!(got, PINNED, "the reference runs changed; now:\n{table}");
}
