//! Whatever the raw target does (steps of ±1e308, NaN, infinities, subnormals, a new target
//! every step or none for seconds), the shaped reference is finite, within its rate and
//! acceleration limits, inside its range once it started there, and its value, rate and
//! acceleration describe one motion.

use balance_control::shaping::{AxisLimits, AxisShaper, ReferenceShaper, ShapingLimits};
use balance_control::Reference;
use proptest::prelude::*;

const H: f64 = 1e-3;

/// Any f64 a setpoint can carry, weighted toward the values that break arithmetic.
fn any_value() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -200.0..200.0f64,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN),
        1 => Just(1e308),
        1 => Just(-1e308),
        1 => Just(5e-324),
        1 => Just(-5e-324),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => any::<f64>(),
    ]
}

fn any_target() -> impl Strategy<Value = [f64; 3]> {
    [any_value(), any_value(), any_value()]
}

/// Limits anywhere in the ranges the daemon's keys allow.
fn any_limits() -> impl Strategy<Value = AxisLimits> {
    (-1e3..1e3f64, 1e-3..1e3f64, 1e-3..20.0f64, 1e-2..50.0f64).prop_map(
        |(min, width, rate_max, accel_max)| AxisLimits {
            min,
            max: min + width,
            rate_max,
            accel_max,
        },
    )
}

proptest! {
    #[test]
    fn the_shaped_reference_stays_finite_limited_inside_and_consistent(
        limits in any_limits(),
        start in 0.0..1.0f64,
        start_rate in any_value(),
        // (target, how many periods it is held): setpoints arrive at arbitrary steps.
        targets in prop::collection::vec((any_target(), 1usize..400), 1..12),
    ) {
        let mut s = AxisShaper::new(limits, H).unwrap();
        let start_value = limits.min + start * (limits.max - limits.min);
        s.reset(start_value, start_rate);
        let mut before: Option<balance_control::shaping::Shaped> = None;
        for (target, periods) in targets {
            for _ in 0..periods {
                let now = s.step(target);
                prop_assert!(now.value.is_finite() && now.rate.is_finite() && now.accel.is_finite(),
                    "{now:?}");
                prop_assert!(now.rate.abs() <= limits.rate_max, "{now:?}");
                prop_assert!(now.accel.abs() <= limits.accel_max, "{now:?}");
                prop_assert!(now.value >= limits.min && now.value <= limits.max, "{now:?}");
                if let Some(b) = before {
                    // One motion: the value moves by a period of the rate (to rounding, or
                    // less where the end of the range stopped it), the rate by a period of the
                    // acceleration.
                    let scale = 1.0 + limits.max.abs().max(limits.min.abs());
                    let moved = now.value - (b.value + H * b.rate);
                    let at_end = now.value == limits.min || now.value == limits.max;
                    prop_assert!(moved.abs() <= 1e-12 * scale || at_end, "{b:?} -> {now:?}");
                    prop_assert!((now.rate - (b.rate + H * b.accel)).abs() <= 1e-12 * (1.0 + limits.rate_max),
                        "{b:?} -> {now:?}");
                }
                before = Some(now);
            }
        }
    }

    #[test]
    fn a_whole_reference_is_shaped_on_both_axes_and_theta_d_passes(
        x in any_target(),
        psi in any_target(),
        theta_d in -0.05..0.05f64,
        state in prop::array::uniform6(-1e3..1e3f64),
    ) {
        let limits = ShapingLimits::DEFAULT;
        let mut shaper = ReferenceShaper::new(&limits, H).unwrap();
        shaper.reset_to(&state);
        let raw = Reference {
            x_d: x[0], x_d_dot: x[1], x_d_ddot: x[2],
            psi_d: psi[0], psi_d_dot: psi[1], psi_d_ddot: psi[2],
            theta_d,
            ..Reference::ZERO
        };
        for _ in 0..50 {
            let shaped = shaper.step(&raw).reference;
            prop_assert!(shaped.is_finite(), "{shaped:?}");
            prop_assert!(shaped.x_d_dot.abs() <= limits.x.rate_max);
            prop_assert!(shaped.x_d_ddot.abs() <= limits.x.accel_max);
            prop_assert!(shaped.psi_d_dot.abs() <= limits.psi.rate_max);
            prop_assert!(shaped.psi_d_ddot.abs() <= limits.psi.accel_max);
            prop_assert_eq!(shaped.theta_d, theta_d);
        }
    }
}

#[test]
fn the_first_reference_is_where_the_robot_is() {
    let mut shaper = ReferenceShaper::new(&ShapingLimits::DEFAULT, H).unwrap();
    shaper.reset_to(&[2.0, 0.25, 0.1, 0.0, -1.0, 0.5]);
    let raw = Reference {
        x_d: 100.0,
        psi_d: 1e7,
        ..Reference::ZERO
    };
    let first = shaper.step(&raw);
    assert_eq!((first.reference.x_d, first.reference.x_d_dot), (2.0, 0.25));
    assert_eq!(
        (first.reference.psi_d, first.reference.psi_d_dot),
        (-1.0, 0.5)
    );
    assert!(first.held, "ψ_d = 1e7 rad is beyond the heading range");
}
