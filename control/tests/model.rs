//! The model's physics: energy, the Coriolis skew property, the unstable upright equilibrium,
//! controllability, the control-affine split and the integrator's order.

use balance_control::integrator::{rk4_step, rk4_steps_with};
use balance_control::model::State;
use balance_control::RobotParams;
use nalgebra::{Matrix4, Vector4};

const SUBSTEP: f64 = 1e-4;

fn swinging_start() -> State {
    [0.0, 0.5, 0.3, -0.2, 0.0, 1.0]
}

fn integrate(
    robot: &RobotParams,
    mut s: State,
    h: f64,
    seconds: f64,
    mut each: impl FnMut(&State),
) -> State {
    let steps = (seconds / h).round() as usize;
    for _ in 0..steps {
        s = rk4_step(robot, &s, [0.0, 0.0], &[0.0; 3], h);
        each(&s);
    }
    s
}

#[test]
fn energy_never_increases_with_damping_and_no_input() {
    let robot = RobotParams::default();
    let mut previous = robot.energy(&swinging_start());
    let start = previous;
    integrate(&robot, swinging_start(), SUBSTEP, 4.0, |s| {
        let e = robot.energy(s);
        assert!(
            e <= previous + 1e-12 * start.abs(),
            "energy rose from {previous} to {e}"
        );
        previous = e;
    });
    assert!(
        previous < start,
        "damping must dissipate energy: {start} -> {previous}"
    );
}

#[test]
fn energy_is_conserved_without_damping() {
    let robot = RobotParams {
        c_alpha: 0.0,
        ..RobotParams::default()
    };
    let start = robot.energy(&swinging_start());
    let mut worst: f64 = 0.0;
    integrate(&robot, swinging_start(), SUBSTEP, 4.0, |s| {
        worst = worst.max(((robot.energy(s) - start) / start).abs());
    });
    assert!(worst < 1e-9, "relative energy drift {worst}");
}

#[test]
fn coriolis_matrix_satisfies_the_skew_property() {
    let robot = RobotParams::default();
    let h = 1e-6;
    for &s in &[
        [0.0, 0.4, 0.3, -1.2, 0.0, 0.7],
        [1.0, -2.0, -1.1, 0.5, 2.0, -3.0],
        [0.0, 0.0, 0.05, 3.0, 0.0, 0.2],
    ] {
        let q_dot = [s[1], s[3], s[5]];
        let mats = robot.matrices(&s);
        // Ṁ = ∂M/∂θ θ̇, by central difference in θ.
        let (mut plus, mut minus) = (s, s);
        plus[2] += h;
        minus[2] -= h;
        let (mp, mm) = (robot.matrices(&plus), robot.matrices(&minus));
        let d = |a: f64, b: f64| (a - b) / (2.0 * h) * s[3];
        let m_dot = [
            [d(mp.m11, mm.m11), d(mp.m12, mm.m12), 0.0],
            [d(mp.m12, mm.m12), d(mp.m22, mm.m22), 0.0],
            [0.0, 0.0, d(mp.m33, mm.m33)],
        ];
        let mut quadratic = 0.0;
        for i in 0..3 {
            for j in 0..3 {
                quadratic += q_dot[i] * (m_dot[i][j] / 2.0 - mats.c[i][j]) * q_dot[j];
            }
        }
        assert!(
            quadratic.abs() < 1e-6,
            "q̇ᵀ(Ṁ/2 − C)q̇ = {quadratic} at {s:?}"
        );
    }
}

#[test]
fn upright_is_unstable_and_controllable() {
    let lin = RobotParams::default().upright_linearization();
    let a = Matrix4::from_fn(|i, j| lin.pitch_a[i][j]);
    let b = Vector4::from_column_slice(&lin.pitch_b);
    let largest = a
        .complex_eigenvalues()
        .iter()
        .map(|e| e.re)
        .fold(f64::NEG_INFINITY, f64::max);
    assert!(
        largest > 1.0,
        "upright should be unstable, largest eigenvalue {largest}"
    );
    let mut ctrb = Matrix4::zeros();
    let mut column = b;
    for k in 0..4 {
        ctrb.set_column(k, &column);
        column = a * column;
    }
    assert!(
        ctrb.determinant().abs() > 1e-6,
        "not controllable: det {}",
        ctrb.determinant()
    );
}

#[test]
fn control_affine_form_reproduces_the_forward_dynamics() {
    let robot = RobotParams::default();
    let s = [0.3, 0.7, 0.2, -0.4, 0.1, 0.9];
    let (i_l, i_r) = (1.7, -0.6);
    let acc = robot.accelerations(&s, [i_l, i_r], &[0.0; 3]);
    let affine = robot.control_affine(&s);
    let (u1, u2) = (i_l + i_r, i_r - i_l);
    let predicted = [
        affine.f[0] + affine.g[0] * u1,
        affine.f[1] + affine.g[1] * u1,
        affine.f[2] + affine.g[2] * u2,
    ];
    for k in 0..3 {
        assert!(
            (acc[k] - predicted[k]).abs() < 1e-12,
            "{acc:?} vs {predicted:?}"
        );
    }
    assert!(
        affine.g[0] > 0.0 && affine.g[1] < 0.0,
        "g1 > 0 > g2: {:?}",
        affine.g
    );
}

#[test]
fn rk4_is_fourth_order() {
    // A gentle motion (it starts near upright and has not fallen far after 0.3 s), so that the
    // step sizes below are in RK4's asymptotic range.
    let robot = RobotParams::default();
    let start = [0.0, 0.2, 0.05, 0.1, 0.0, 0.5];
    let final_state = |h: f64| {
        let steps = (0.3 / h).round() as usize;
        let mut s = start;
        for _ in 0..steps {
            s = rk4_step(&robot, &s, [0.3, -0.1], &[0.0; 3], h);
        }
        s
    };
    let reference = final_state(1e-5);
    let error = |h: f64| {
        let s = final_state(h);
        s.iter()
            .zip(&reference)
            .map(|(x, y)| (x - y).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    for h in [1e-2, 5e-3] {
        let ratio = error(h) / error(h / 2.0);
        assert!(
            (ratio - 16.0).abs() < 2.0,
            "h = {h}: error ratio {ratio}, expected about 16"
        );
    }
}

#[test]
fn the_written_out_dynamics_equal_eq_2_in_matrix_form() {
    let robot = RobotParams::default();
    for &(s, currents, external) in &[
        ([0.3, 0.7, 0.2, -0.4, 0.1, 0.9], [1.7, -0.6], [0.0; 3]),
        (
            [1.0, -2.0, -1.1, 0.5, 2.0, -3.0],
            [-4.0, 2.5],
            [10.0, 2.0, 0.5],
        ),
        ([0.0, 0.0, 1.4, 3.0, 0.0, 0.2], [0.0, 0.0], [-3.0, 0.0, 1.0]),
    ] {
        let m = robot.matrices(&s);
        let q_dot = [s[1], s[3], s[5]];
        let mut rhs = [0.0; 3];
        for row in 0..3 {
            let damping_and_coriolis: f64 = (0..3)
                .map(|col| (m.c[row][col] + m.d[row][col]) * q_dot[col])
                .sum();
            rhs[row] = m.b[row][0] * currents[0] + m.b[row][1] * currents[1] + external[row]
                - damping_and_coriolis
                - m.gravity[row];
        }
        let det = m.m11 * m.m22 - m.m12 * m.m12;
        let want = [
            (m.m22 * rhs[0] - m.m12 * rhs[1]) / det,
            (m.m11 * rhs[1] - m.m12 * rhs[0]) / det,
            rhs[2] / m.m33,
        ];
        let got = robot.accelerations(&s, currents, &external);
        for k in 0..3 {
            assert!(
                (got[k] - want[k]).abs() <= 1e-12 * (1.0 + want[k].abs()),
                "{got:?} vs {want:?}"
            );
        }
    }
}

#[test]
fn a_period_of_substeps_is_that_many_single_steps_to_the_bit() {
    let robot = RobotParams::default();
    let model = robot.constants();
    let external = [0.4, -0.02, 0.01];
    let mut stepped = swinging_start();
    for _ in 0..10 {
        stepped = rk4_step(&robot, &stepped, [0.3, -0.1], &external, 1e-4);
    }
    let period = rk4_steps_with(&model, &swinging_start(), [0.3, -0.1], &external, 1e-4, 10);
    assert_eq!(period.map(f64::to_bits), stepped.map(f64::to_bits));
    assert_eq!(
        rk4_steps_with(&model, &swinging_start(), [0.3, -0.1], &external, 1e-4, 0),
        swinging_start()
    );
}
