//! No scenario text makes the loader panic, and every error it gives starts with the file.

use balance_plant::scenario::Scenario;
use proptest::prelude::*;

const DISTURBED: &str = include_str!("../../config/scenarios/paper-disturbed.toml");

/// The shipped scenario with the value of `key` (first occurrence) replaced by `value`.
fn with_value(key: &str, value: &str) -> String {
    DISTURBED
        .lines()
        .map(|line| {
            let trimmed = line.trim_start();
            if trimmed.starts_with(key) && trimmed[key.len()..].trim_start().starts_with('=') {
                format!("{key} = {value}")
            } else {
                line.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

proptest! {
    #[test]
    fn random_text_never_panics(text in "[a-z_0-9=\\[\\]\\.\"\\-{}, \n]{0,300}") {
        if let Err(err) = Scenario::parse("fuzz.toml", &text) {
            prop_assert!(err.to_string().starts_with("fuzz.toml"), "{err}");
        }
    }

    #[test]
    fn random_values_never_panic(
        key in prop::sample::select(vec![
            "duration_s", "control_period_s", "substep_s", "x", "theta", "theta_d",
            "m_b_scale", "start_s", "end_s", "force", "seed", "delay_periods",
        ]),
        value in prop_oneof![
            any::<f64>().prop_map(|v| format!("{v:?}")),
            any::<i64>().prop_map(|v| v.to_string()),
            "[a-z\"\\[\\]0-9.,{}=]{0,16}",
        ],
    ) {
        let text = with_value(key, &value);
        if let Err(err) = Scenario::parse("fuzz.toml", &text) {
            prop_assert!(err.to_string().starts_with("fuzz.toml"), "{err}");
        }
    }
}
