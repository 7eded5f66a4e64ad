//! The scenario text the closed-loop tests start from: paper-disturbed cut to 3 s, with a
//! heavier body and its push earlier, so that every kind of key applies. Each test states what
//! its own checks need on top (a delay, a second push, its noise and seed) rather than sharing
//! one scenario, because `sweep.rs` pins numbers computed from its text: another test's needs
//! must not move them.

/// A `[[disturbance]]` table: a constant force (N, N, N m) from `start_s` to `end_s`.
pub struct Push {
    pub start_s: f64,
    pub end_s: f64,
    pub force: [f64; 3],
}

/// The parts of the text that differ between tests; `Default` is what they all share.
pub struct ScenarioToml {
    /// Keys before the first table, after `duration_s = 3.0` (a delay, the periods).
    pub top_level: &'static str,
    /// The `[initial]` table's keys; none leaves the table out.
    pub initial: &'static str,
    /// When the reference's step in x from 0 to 1 m comes.
    pub step_at_s: f64,
    /// `[reference]` keys beyond x and psi.
    pub reference: &'static str,
    /// A push after the one at 1.0 s.
    pub second_push: Option<Push>,
    /// The `[noise]` table's keys, seed included.
    pub noise: &'static str,
}

impl Default for ScenarioToml {
    fn default() -> Self {
        ScenarioToml {
            top_level: "",
            initial: "",
            step_at_s: 0.0,
            reference: "",
            second_push: None,
            noise: "",
        }
    }
}

impl ScenarioToml {
    pub fn text(&self) -> String {
        let mut text = String::new();
        let mut lines = |lines: &str| {
            if !lines.is_empty() {
                text += lines;
                text += "\n";
            }
        };
        lines("duration_s = 3.0");
        lines(self.top_level);
        if !self.initial.is_empty() {
            lines("[initial]");
            lines(self.initial);
        }
        lines("[reference]");
        lines(&format!(
            r#"x = {{ kind = "step", initial = 0.0, final = 1.0, at_s = {:?} }}"#,
            self.step_at_s
        ));
        lines(
            r#"psi = { kind = "sine", offset = 0.0, amplitude = 0.1, frequency_hz = 1.0, phase_rad = 0.0 }"#,
        );
        lines(self.reference);
        lines("[plant]\nm_b_scale = 1.3");
        lines("[[disturbance]]\nstart_s = 1.0\nend_s = 1.5\nforce = [10.0, 2.0, 0.5]");
        if let Some(push) = &self.second_push {
            lines(&format!(
                "[[disturbance]]\nstart_s = {:?}\nend_s = {:?}\nforce = {:?}",
                push.start_s, push.end_s, push.force
            ));
        }
        lines("[noise]");
        lines(self.noise);
        text
    }
}
