//! Bad robot and gains files give an error naming the file, the key, the value and the allowed
//! range, and no input makes a loader panic.

use balance_control::config::{parse_gains, parse_robot};
use balance_control::RobotParams;
use proptest::prelude::*;

const ROBOT: &str = include_str!("../../config/robot.toml");
const GAINS: &str = include_str!("../../config/gains/default.toml");
const PAPER: &str = include_str!("../../config/gains/paper.toml");

fn replace_line(text: &str, key: &str, new_line: &str) -> String {
    text.lines()
        .map(|line| {
            if line.split('=').next().map(str::trim) == Some(key) {
                new_line.to_string()
            } else {
                line.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn robot_error(text: &str) -> String {
    parse_robot("my-robot.toml", text).unwrap_err().to_string()
}

#[test]
fn robot_file_errors_name_file_key_value_and_range() {
    // Each shipped line replaced by a bad one, and what the error must name.
    let edits = [
        (
            "m_b",
            "m_b = -11.6",
            ["my-robot.toml", "m_b", "-11.6", "> 0"],
        ),
        ("r", "r = 0.0", ["my-robot.toml", "`r`", "0", "> 0"]),
        ("g", "g = nan", ["my-robot.toml", "`g`", "NaN", "finite"]),
        (
            "k_m",
            "k_m = inf",
            ["my-robot.toml", "k_m", "inf", "finite"],
        ),
        (
            "l",
            "l = \"tall\"",
            ["my-robot.toml", "`l`", "tall", "number"],
        ),
        ("d", "dd = 0.19", ["my-robot.toml", "dd", "unknown", "m_b"]),
        ("i3", "", ["my-robot.toml", "missing", "i3", "> 0"]),
    ];
    let not_toml = (
        "m_b = ".to_string(),
        ["my-robot.toml", "invalid TOML", "line 1", ""],
    );
    let cases = edits
        .map(|(key, line, expected)| (replace_line(ROBOT, key, line), expected))
        .into_iter()
        .chain([not_toml]);
    for (text, expected) in cases {
        let message = robot_error(&text);
        for part in expected {
            assert!(message.contains(part), "{message:?} lacks {part:?}");
        }
    }
}

#[test]
fn gains_file_errors_name_file_key_value_and_range() {
    let robot = RobotParams::default();
    let error = |text: &str| parse_gains("g.toml", text, &robot).unwrap_err().to_string();
    let m = error(&GAINS.replacen("nodes = 15", "nodes = 5000", 1));
    assert!(
        m.contains("g.toml")
            && m.contains("ahsmc.rbf.nodes")
            && m.contains("5000")
            && m.contains("1..=256"),
        "{m}"
    );
    let m = error(&GAINS.replacen("i_max_a = 20.0", "i_max_a = -1.0", 1));
    assert!(
        m.contains("i_max_a") && m.contains("-1") && m.contains("0 < value < 1000"),
        "{m}"
    );
    let m = error(&GAINS.replacen("form = \"paper\"", "form = \"magic\"", 1));
    assert!(
        m.contains("ahsmc.form") && m.contains("magic") && m.contains("paper, residual"),
        "{m}"
    );
    let m = error(&GAINS.replacen("[lqr]", "[lqr]\nq_roll = 1.0", 1));
    assert!(m.contains("lqr.q_roll") && m.contains("unknown"), "{m}");
    let m = error(&GAINS.replacen("q_yaw = [200.0, 2.0]", "q_yaw = [200.0]", 1));
    assert!(m.contains("lqr.q_yaw") && m.contains("array of 2"), "{m}");
}

#[test]
fn paper_gains_without_the_flag_are_refused_with_roots_and_conditions() {
    let robot = RobotParams::default();
    let text = replace_line(
        PAPER,
        "allow_unstable_surface",
        "allow_unstable_surface = false",
    );
    let m = parse_gains("paper.toml", &text, &robot)
        .unwrap_err()
        .to_string();
    for part in [
        "paper.toml",
        "[hsmc]",
        "lambda1 = 3",
        "beta1 = 0.1",
        "roots",
        "beta1/lambda1 > g1/|g2|",
        "c2 > c1 > 0",
        "violated",
    ] {
        assert!(m.contains(part), "{m:?} lacks {part:?}");
    }
}

proptest! {
    #[test]
    fn loaders_never_panic_on_random_text(text in "[a-z_0-9=\\[\\]\\.\"\\- \n]{0,200}") {
        let _ = parse_robot("random.toml", &text);
        let _ = parse_gains("random.toml", &text, &RobotParams::default());
    }

    #[test]
    fn loaders_never_panic_on_random_values(
        key_index in 0usize..13,
        value in prop_oneof![any::<f64>().prop_map(|v| format!("{v:?}")), "[a-z\"\\[\\]0-9.,]{0,12}"],
    ) {
        let keys = ["m_b", "m_w", "r", "l", "d", "i1", "i2", "i3", "j", "k", "k_m", "c_alpha", "g"];
        let text = replace_line(ROBOT, keys[key_index], &format!("{} = {value}", keys[key_index]));
        if let Err(err) = parse_robot("random.toml", &text) {
            prop_assert!(err.to_string().starts_with("random.toml: "));
        }
        let gain_keys = ["lambda1", "beta1", "c1", "c2", "k2", "eta2", "c3", "k3", "eta3", "f1", "b", "nodes", "r_yaw"];
        let text = replace_line(GAINS, gain_keys[key_index], &format!("{} = {value}", gain_keys[key_index]));
        if let Err(err) = parse_gains("random.toml", &text, &RobotParams::default()) {
            prop_assert!(err.to_string().starts_with("random.toml: "));
        }
    }
}
