//! Whatever the input, every controller answers a finite current within ±i_max, and a
//! non-finite input gets zero current and the flag.

use balance_control::gains::GainSet;
use balance_control::{AnyController, Controller, ControllerKind, Reference, RobotParams};
use proptest::prelude::*;
use std::f64::consts::FRAC_PI_2;

const I_MAX: f64 = GainSet::DEFAULT.i_max_a;

fn controllers() -> Vec<AnyController> {
    ControllerKind::ALL
        .iter()
        .map(|&kind| AnyController::build(kind, RobotParams::default(), &GainSet::DEFAULT).unwrap())
        .collect()
}

fn reference(values: [f64; 6]) -> Reference {
    Reference {
        x_d: values[0],
        x_d_dot: values[1],
        x_d_ddot: values[2],
        theta_d: 0.0,
        theta_d_dot: 0.0,
        theta_d_ddot: 0.0,
        psi_d: values[3],
        psi_d_dot: values[4],
        psi_d_ddot: values[5],
    }
}

fn finite_state() -> impl Strategy<Value = [f64; 6]> {
    let limit = 1.0e3;
    (
        -limit..limit,
        -limit..limit,
        -0.999 * FRAC_PI_2..0.999 * FRAC_PI_2,
        -limit..limit,
        -limit..limit,
        -limit..limit,
    )
        .prop_map(|(a, b, c, d, e, f)| [a, b, c, d, e, f])
}

fn finite_reference() -> impl Strategy<Value = [f64; 6]> {
    prop::array::uniform6(-1.0e2..1.0e2f64)
}

fn non_finite() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

proptest! {
    #[test]
    fn finite_input_gives_a_bounded_finite_current(
        states in prop::collection::vec(finite_state(), 1..20),
        r in finite_reference(),
    ) {
        for mut controller in controllers() {
            for state in &states {
                let out = controller.step(state, &reference(r), 1e-3);
                let c = out.currents;
                prop_assert!(c.left_a.is_finite() && c.right_a.is_finite(), "{}: {c:?}", controller.name());
                prop_assert!(c.left_a.abs() <= I_MAX && c.right_a.abs() <= I_MAX, "{}: {c:?}", controller.name());
                prop_assert!(!out.diagnostics.non_finite_input);
            }
        }
    }

    #[test]
    fn non_finite_input_gives_zero_current_and_the_flag(
        state in finite_state(),
        r in finite_reference(),
        bad in non_finite(),
        slot in 0usize..13,
    ) {
        let mut state = state;
        let mut r = reference(r);
        let mut dt = 1e-3;
        match slot {
            0..=5 => state[slot] = bad,
            6 => r.x_d = bad,
            7 => r.x_d_dot = bad,
            8 => r.x_d_ddot = bad,
            9 => r.psi_d = bad,
            10 => r.psi_d_dot = bad,
            11 => r.psi_d_ddot = bad,
            _ => dt = bad,
        }
        for mut controller in controllers() {
            let out = controller.step(&state, &r, dt);
            prop_assert_eq!(out.currents.left_a, 0.0);
            prop_assert_eq!(out.currents.right_a, 0.0);
            prop_assert!(out.diagnostics.non_finite_input, "{}", controller.name());
            // A rejected input must not corrupt what the controller has learned.
            let after = controller.step(&[0.0; 6], &Reference::ZERO, 1e-3);
            prop_assert!(after.currents.left_a.is_finite() && !after.diagnostics.non_finite_input);
        }
    }
}
