use super::*;
use keys::KeyKind;
use proptest::prelude::*;

const MINIMAL: &str = r#"
robot_name = "bot"
robot_model = "robot.toml"
controller = "lqr"
gains = "gains/default.toml"
"#;

fn shipped_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/balanced.toml")
}

fn parse(text: &str) -> Result<DaemonConfig, ConfigError> {
    DaemonConfig::parse(text, Path::new("config/balanced.toml"))
}

#[test]
fn the_shipped_file_loads_with_the_documented_values() {
    let path = shipped_path();
    let c = DaemonConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(c.robot_name, "sim");
    assert_eq!(c.controller, ControllerKind::Ahsmc);
    assert_eq!(c.robot_model, path.parent().unwrap().join("robot.toml"));
    assert_eq!(c.gains, path.parent().unwrap().join("gains/default.toml"));
    assert_eq!(c.control_loop.rate_hz, 1000);
    assert_eq!(c.control_loop.period_ns(), 1_000_000);
    assert_eq!(c.control_loop.trigger, Trigger::OnState);
    assert_eq!(c.control_loop.wait, WaitStrategy::Event);
    assert_eq!(c.control_loop.deadline_budget_ns, 500_000);
    assert_eq!(c.control_loop.stale_limit_ns, 20_000_000);
    assert_eq!(c.control_loop.clock, SampleClock::Monotonic);
    assert_eq!(c.control_loop.event_timeout_ns, 100_000_000);
    assert_eq!(c.rt.priority, 80);
    assert_eq!(c.rt.cpu, None);
    assert!(c.auto_arm);
    assert_eq!(
        c.reference.x,
        Trajectory::Step {
            initial: 0.0,
            final_value: 1.0,
            at_s: 0.0
        }
    );
    assert_eq!(
        c.reference.psi,
        Trajectory::Sine {
            offset: 0.0,
            amplitude: 0.1,
            frequency_hz: 1.0,
            phase_rad: 0.0
        }
    );
    assert_eq!(c.reference.theta_d_rad, 0.0);
    assert!((c.limits.fall_angle_rad - 30f64.to_radians()).abs() < 1e-15);
    assert_eq!(c.telemetry.period_ns(), 100_000_000);
    assert_eq!(c.ipc.prefix, "iox2_");
    // The robot and gains files belong to someone else; hash them when they exist.
    if c.robot_model.exists() && c.gains.exists() {
        let h = c.config_hash().unwrap();
        assert_eq!(h, c.config_hash().unwrap());
    }
}

#[test]
fn defaults_fill_everything_optional() {
    let c = parse(MINIMAL).unwrap();
    assert_eq!(c.control_loop.rate_hz, 1000);
    assert_eq!(c.control_loop.stale_limit_ns, 20_000_000);
    assert_eq!(c.control_loop.clock, SampleClock::Monotonic);
    assert_eq!(c.rt.settings(), RtSettings::default());
    assert_eq!(c.limits.i_max_a, 20.0);
    assert!((c.limits.arm_angle_rad - 5f64.to_radians()).abs() < 1e-15);
    assert_eq!(
        c.limits.bringup,
        BringUpConfig {
            current_a: 0.3,
            duration_ns: 400_000_000,
            min_speed_m_s: 0.02,
        }
    );
    assert_eq!(c.reference.x, Trajectory::Hold { value: 0.0 });
    assert!(!c.auto_arm);
    assert_eq!(c.telemetry.rate_hz, 10.0);
    assert_eq!(c.ipc.root_path, None);
    assert_eq!(c.robot_model, Path::new("config/robot.toml"));
}

/// `(what, file text, substrings the error must contain)`.
fn bad_files() -> Vec<(&'static str, String, Vec<&'static str>)> {
    let with = |extra: &str| format!("{MINIMAL}{extra}");
    vec![
        (
            "unknown key",
            with("[rt]\npriorty = 80\n"),
            vec![
                "rt.priorty",
                "= 80",
                "not a known key",
                "`priority`",
                "line 7",
            ],
        ),
        (
            "unknown top-level key",
            with("robot = 1\n"),
            vec!["robot = 1", "not a known key", "`robot_name`"],
        ),
        (
            "wrong type",
            with("[rt]\npriority = \"high\"\n"),
            vec!["rt.priority", "\"high\"", "wrong type", "1..=99"],
        ),
        (
            "wrong type, bool",
            with("auto_arm = 1\n"),
            vec!["auto_arm = 1", "wrong type", "true or false"],
        ),
        (
            "priority out of range",
            with("[rt]\npriority = 120\n"),
            vec!["config/balanced.toml: rt.priority = 120 is out of range; allowed 1..=99"],
        ),
        (
            "rate out of range",
            with("[loop]\nrate_hz = 5\n"),
            vec!["loop.rate_hz = 5", "out of range", "10..=20000"],
        ),
        (
            "budget out of range",
            with("[loop]\ndeadline_budget_us = 0\n"),
            vec!["loop.deadline_budget_us = 0", "1..=1000000"],
        ),
        (
            "negative cpu",
            with("[rt]\ncpu = -1\n"),
            vec!["rt.cpu = -1", "0..=1023"],
        ),
        (
            "current limit out of range",
            with("[limits]\ni_max_a = 150.0\n"),
            vec!["limits.i_max_a = 150", "0 < v <= 100"],
        ),
        (
            "bring-up current out of range",
            with("[limits]\nbringup_current_a = 6.0\n"),
            vec!["limits.bringup_current_a = 6", "0 < v <= 5"],
        ),
        (
            "bring-up pulse too long",
            with("[limits]\nbringup_duration_ms = 5000\n"),
            vec!["limits.bringup_duration_ms = 5000", "50..=2000"],
        ),
        (
            "arm angle above fall angle",
            with("[limits]\nfall_angle_deg = 20.0\narm_angle_deg = 25.0\n"),
            vec!["limits.arm_angle_deg = 25", "limits.fall_angle_deg (20)"],
        ),
        (
            "telemetry rate out of range",
            with("[telemetry]\nrate_hz = 0.01\n"),
            vec!["telemetry.rate_hz = 0.01", "0.1..=1000"],
        ),
        (
            "theta_d out of range",
            with("[reference]\ntheta_d_rad = 0.7\n"),
            vec!["reference.theta_d_rad = 0.7", "-0.05..=0.05"],
        ),
        (
            "non-finite",
            with("[limits]\ni_max_a = nan\n"),
            vec!["limits.i_max_a = NaN", "not finite", "0 < v <= 100"],
        ),
        (
            "non-finite trajectory parameter",
            with("[reference.x]\nkind = \"hold\"\nvalue = inf\n"),
            vec!["reference.x.value = inf", "not finite", "a finite number"],
        ),
        (
            "sine above Nyquist",
            with(
                "[reference.psi]\nkind = \"sine\"\noffset = 0.0\namplitude = 1.0\n\
                 frequency_hz = 600.0\nphase_rad = 0.0\n",
            ),
            vec!["reference.psi.frequency_hz = 600", "0..=500"],
        ),
        (
            "parameter of another kind",
            with("[reference.x]\nkind = \"hold\"\nvalue = 1.0\namplitude = 2.0\n"),
            vec![
                "reference.x.amplitude = 2",
                "not a known key",
                "for kind \"hold\": value",
            ],
        ),
        (
            "missing trajectory parameter",
            with("[reference.x]\nkind = \"step\"\ninitial = 0.0\nfinal = 1.0\n"),
            vec![
                "reference.x.at_s is missing",
                "a finite number >= 0",
                "line 6",
            ],
        ),
        (
            "bad enum string",
            MINIMAL.replace("\"lqr\"", "\"pid\""),
            vec![
                "controller = \"pid\"",
                "not one of the choices",
                "\"ahsmc\", \"hsmc\" or \"lqr\"",
            ],
        ),
        (
            "bad trigger",
            with("[loop]\ntrigger = \"sometimes\"\n"),
            vec![
                "loop.trigger = \"sometimes\"",
                "\"on-state\" or \"periodic\"",
            ],
        ),
        (
            "bad trajectory kind",
            with("[reference.x]\nkind = \"square\"\n"),
            vec![
                "reference.x.kind = \"square\"",
                "\"hold\", \"step\", \"ramp\" or \"sine\"",
            ],
        ),
        (
            "bad robot name",
            MINIMAL.replace("\"bot\"", "\"my robot!\""),
            vec![
                "robot_name = \"my robot!\"",
                "1 to 64 characters of [A-Za-z0-9_-]",
                "line 2",
            ],
        ),
        (
            "too long robot name",
            MINIMAL.replace("\"bot\"", &format!("\"{}\"", "a".repeat(65))),
            vec!["robot_name", "1 to 64 characters"],
        ),
        (
            "missing required key",
            MINIMAL.replace("controller = \"lqr\"\n", ""),
            vec!["controller is missing", "\"ahsmc\", \"hsmc\" or \"lqr\""],
        ),
        (
            "relative ipc root",
            with("[ipc]\nroot_path = \"tmp/iox\"\n"),
            vec!["ipc.root_path = \"tmp/iox\"", "an absolute path"],
        ),
        (
            "bad ipc prefix",
            with("[ipc]\nprefix = \"a/b\"\n"),
            vec!["ipc.prefix = \"a/b\"", "[A-Za-z0-9_.-]"],
        ),
        (
            "bad clock",
            with("[loop]\nclock = \"wall\"\n"),
            vec![
                "loop.clock = \"wall\"",
                "not one of the choices",
                "\"monotonic\" or \"simulated\"",
            ],
        ),
        (
            "stale limit out of range",
            with("[loop]\nstale_limit_ms = 0\n"),
            vec!["loop.stale_limit_ms = 0 is out of range", "1..=1000"],
        ),
        (
            "stale limit under two periods",
            with("[loop]\nrate_hz = 100\nstale_limit_ms = 15\n"),
            vec![
                "loop.stale_limit_ms = 15 is out of range",
                "at least 2 periods of loop.rate_hz = 100, i.e. >= 20 ms",
                "line 8",
            ],
        ),
        (
            "default stale limit under two periods",
            with("[loop]\nrate_hz = 10\n"),
            vec![
                "loop.stale_limit_ms = 20 (the default) is out of range",
                "loop.rate_hz = 10, i.e. >= 200 ms",
            ],
        ),
        (
            "the replaced stale limit in periods",
            with("[loop]\nrate_hz = 500\nstale_limit_periods = 3\n"),
            vec![
                "config/balanced.toml: loop.stale_limit_periods was replaced by \
                 loop.stale_limit_ms (a time in ms; 3 periods at 500 Hz were 6 ms) \
                 (line 8, column 1)",
            ],
        ),
        (
            "syntax error",
            with("[rt\npriority = 1\n"),
            vec!["TOML syntax error at line 6"],
        ),
    ]
}

#[test]
fn bad_files_name_file_key_value_and_range() {
    for (what, text, needles) in bad_files() {
        let err = match parse(&text) {
            Ok(_) => panic!("{what}: accepted:\n{text}"),
            Err(e) => e.to_string(),
        };
        assert!(err.contains("config/balanced.toml"), "{what}: {err}");
        for needle in needles {
            assert!(err.contains(needle), "{what}: {err:?} lacks {needle:?}");
        }
    }
}

#[test]
fn a_missing_file_names_the_file() {
    let err = DaemonConfig::load(Path::new("/nonexistent/balanced.toml")).unwrap_err();
    let text = err.to_string();
    assert!(
        text.contains("/nonexistent/balanced.toml: cannot read"),
        "{text}"
    );
    assert!(matches!(err, ConfigError::Read { .. }));
}

#[test]
fn overrides_are_validated_like_the_file() {
    let c = parse(MINIMAL).unwrap();
    let o = ConfigOverrides {
        robot_name: Some("other".into()),
        controller: Some("hsmc".into()),
        gains: Some(PathBuf::from("my-gains.toml")),
    };
    let c = c.with_overrides(&o).unwrap();
    assert_eq!(c.robot_name, "other");
    assert_eq!(c.controller, ControllerKind::Hsmc);
    assert_eq!(c.gains, Path::new("my-gains.toml"));

    let bad = ConfigOverrides {
        controller: Some("pid".into()),
        ..ConfigOverrides::default()
    };
    let err = c.clone().with_overrides(&bad).unwrap_err().to_string();
    assert!(
        err.contains("command line: --controller = \"pid\""),
        "{err}"
    );
    assert!(err.contains("\"ahsmc\", \"hsmc\" or \"lqr\""), "{err}");
    let bad = ConfigOverrides {
        robot_name: Some("a b".into()),
        ..ConfigOverrides::default()
    };
    let err = c.with_overrides(&bad).unwrap_err().to_string();
    assert!(err.contains("--robot-name = \"a b\""), "{err}");
    assert!(err.contains("[A-Za-z0-9_-]"), "{err}");
}

fn sets(args: &[&str]) -> Vec<SetOverride> {
    args.iter()
        .map(|a| SetOverride::parse(a).unwrap_or_else(|e| panic!("{a}: {e}")))
        .collect()
}

fn parse_set(text: &str, args: &[&str]) -> Result<DaemonConfig, ConfigError> {
    DaemonConfig::parse_with(text, Path::new("config/balanced.toml"), &sets(args))
}

#[test]
fn a_set_value_overrides_the_file_and_the_default() {
    let text = format!("{MINIMAL}[loop]\nrate_hz = 500\nwait = \"event\"\n");
    let c = parse_set(
        &text,
        &[
            "loop.rate_hz=2000",
            "loop.wait=spin",
            "limits.i_max_a=5",
            "rt.cpu=1",
            "auto_arm=true",
            "telemetry.rate_hz=2.5",
        ],
    )
    .unwrap();
    assert_eq!(c.control_loop.rate_hz, 2000);
    assert_eq!(c.control_loop.wait, WaitStrategy::Spin);
    assert_eq!(c.limits.i_max_a, 5.0);
    assert_eq!(c.rt.cpu, Some(1));
    assert!(c.auto_arm);
    assert_eq!(c.telemetry.rate_hz, 2.5);
    // The later of two sets of one key wins.
    let c = parse_set(&text, &["loop.rate_hz=2000", "loop.rate_hz=250"]).unwrap();
    assert_eq!(c.control_loop.rate_hz, 250);
    // Without sets, the file.
    assert_eq!(parse_set(&text, &[]).unwrap().control_loop.rate_hz, 500);
}

#[test]
fn a_string_without_quotes_is_a_string() {
    let c = parse_set(
        MINIMAL,
        &[
            "loop.clock=simulated",
            "ipc.root_path=/tmp/x",
            "ipc.prefix=t123x4_",
            "controller=\"hsmc\"",
            // Reads as a number, but robot_name wants a string: the text as written.
            "robot_name=1234",
        ],
    )
    .unwrap();
    assert_eq!(c.control_loop.clock, SampleClock::Simulated);
    assert_eq!(c.ipc.root_path, Some(PathBuf::from("/tmp/x")));
    assert_eq!(c.ipc.prefix, "t123x4_");
    assert_eq!(c.controller, ControllerKind::Hsmc);
    assert_eq!(c.robot_name, "1234");
    assert_eq!(SampleClock::Simulated.to_string(), "simulated");
    assert_eq!(SampleClock::Monotonic.to_string(), "monotonic");
}

#[test]
fn nested_tables_can_be_set_key_by_key_or_whole() {
    let text = format!(
        "{MINIMAL}[reference.x]\nkind = \"step\"\ninitial = 0.0\nfinal = 1.0\nat_s = 0.0\n"
    );
    let c = parse_set(&text, &["reference.x.final=2.5", "reference.psi.kind=hold"]);
    // psi has no table in the file: kind alone lacks its value, named as the --set's.
    let err = c.unwrap_err().to_string();
    assert!(
        err.starts_with("--set reference.psi.kind=hold: reference.psi.value is missing"),
        "{err}"
    );
    let c = parse_set(
        &text,
        &[
            "reference.x.final=2.5",
            "reference.psi.kind=hold",
            "reference.psi.value=0.25",
        ],
    )
    .unwrap();
    assert_eq!(
        c.reference.x,
        Trajectory::Step {
            initial: 0.0,
            final_value: 2.5,
            at_s: 0.0
        }
    );
    assert_eq!(c.reference.psi, Trajectory::Hold { value: 0.25 });
    // A whole table replaces the file's, so a new kind brings only its own parameters.
    let c = parse_set(&text, &["reference.x={kind = \"hold\", value = 0.0}"]).unwrap();
    assert_eq!(c.reference.x, Trajectory::Hold { value: 0.0 });
    let c = parse_set(&text, &["loop={rate_hz = 200, wait = \"hybrid\"}"]).unwrap();
    assert_eq!(c.control_loop.rate_hz, 200);
    assert_eq!(c.control_loop.wait, WaitStrategy::Hybrid);
}

#[test]
fn an_unknown_set_key_is_an_error_like_in_the_file() {
    for (arg, needles) in [
        (
            "loop.rate=100",
            vec![
                "--set loop.rate=100: loop.rate = 100 is not a known key",
                "`rate_hz`",
            ],
        ),
        (
            "robot=1",
            vec!["--set robot=1: robot = 1 is not a known key"],
        ),
        (
            "reference.x={kind = \"hold\", vlue = 1.0}",
            vec!["reference.x.vlue = 1.0 is not a known key", "`value`"],
        ),
        (
            "loop.stale_limit_periods=3",
            vec![
                "--set loop.stale_limit_periods=3: loop.stale_limit_periods was replaced by \
                 loop.stale_limit_ms (a time in ms; 3 periods at 1000 Hz were 3 ms)",
            ],
        ),
    ] {
        let err = parse_set(MINIMAL, &[arg]).unwrap_err().to_string();
        for needle in needles {
            assert!(err.contains(needle), "{arg}: {err:?} lacks {needle:?}");
        }
        assert!(err.contains("(applied to config/balanced.toml)"), "{err}");
        assert!(!err.contains("line "), "a --set has no line: {err}");
    }
}

#[test]
fn a_bad_set_value_is_an_error_that_names_the_set() {
    for (arg, needle) in [
        (
            "loop.rate_hz=0",
            "--set loop.rate_hz=0: loop.rate_hz = 0 is out of range; allowed 10..=20000",
        ),
        (
            "loop.clock=wall",
            "--set loop.clock=wall: loop.clock = \"wall\" is not one of the choices; \
             allowed \"monotonic\" or \"simulated\"",
        ),
        (
            "rt.priority=high",
            "--set rt.priority=high: rt.priority = \"high\" has the wrong type",
        ),
        (
            "loop.stale_limit_ms=1",
            "--set loop.stale_limit_ms=1: loop.stale_limit_ms = 1 is out of range; \
             allowed at least 2 periods of loop.rate_hz = 1000, i.e. >= 2 ms",
        ),
        (
            "ipc.root_path=relative/dir",
            "--set ipc.root_path=relative/dir: ipc.root_path = \"relative/dir\" is malformed",
        ),
        (
            "auto_arm=yes",
            "--set auto_arm=yes: auto_arm = \"yes\" has the wrong type",
        ),
    ] {
        let err = parse_set(MINIMAL, &[arg]).unwrap_err().to_string();
        assert!(
            err.starts_with(needle),
            "{arg}: {err:?} does not start with {needle:?}"
        );
    }
    // An error about a key the --set did not write still names the file and its line.
    let text = format!("{MINIMAL}[rt]\npriority = 120\n");
    let err = parse_set(&text, &["loop.rate_hz=100"])
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("config/balanced.toml: rt.priority = 120 is out of range"),
        "{err}"
    );
    assert!(err.contains("line 7"), "{err}");
    // A file error is not hidden by a --set of the same key.
    let text = format!("{MINIMAL}[rt]\npriorty = 80\n");
    let err = parse_set(&text, &["rt.priority=80"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("rt.priorty"), "{err}");
}

#[test]
fn a_malformed_set_argument_is_an_error() {
    for arg in [
        "loop.rate_hz",
        "=1",
        "loop..rate_hz=1",
        "loop rate=1",
        "a.\"b\"=1",
    ] {
        let err = SetOverride::parse(arg).unwrap_err().to_string();
        assert!(err.starts_with("command line: --set = "), "{arg}: {err}");
        assert!(err.contains("KEY=VALUE"), "{arg}: {err}");
    }
    let set = SetOverride::parse("ipc.root_path=").unwrap();
    assert_eq!(set.value, toml::Value::String(String::new()));
    let set = SetOverride::parse("loop.rate_hz = 100").unwrap();
    assert_eq!(set.key, "loop.rate_hz");
    assert_eq!(set.value, toml::Value::Integer(100));
}

#[test]
fn errors_after_validation_name_where_the_key_was_set() {
    let text = format!("{MINIMAL}[rt]\ncpu = 3\n");
    let c = parse_set(&text, &[]).unwrap();
    let err = c
        .key_error(
            "rt.cpu",
            Some("3".into()),
            ConfigProblem::OutOfRange,
            "0".into(),
        )
        .to_string();
    assert_eq!(
        err,
        "config/balanced.toml: rt.cpu = 3 is out of range; allowed 0 (line 7, column 1)"
    );
    let c = parse_set(&text, &["rt.cpu=5"]).unwrap();
    assert_eq!(c.origin_of("rt.cpu"), "--set rt.cpu=5");
    assert_eq!(c.origin_of("rt.priority"), "config/balanced.toml");
    let err = c
        .key_error(
            "rt.cpu",
            Some("5".into()),
            ConfigProblem::OutOfRange,
            "0".into(),
        )
        .to_string();
    assert_eq!(
        err,
        "--set rt.cpu=5: rt.cpu = 5 is out of range; allowed 0 (applied to config/balanced.toml)"
    );
}

#[test]
fn the_hash_covers_all_three_files_and_the_overrides() {
    let dir = std::env::temp_dir().join(format!("balanced-config-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("gains")).unwrap();
    let path = dir.join("balanced.toml");
    std::fs::write(&path, MINIMAL).unwrap();
    std::fs::write(dir.join("robot.toml"), "mass = 1.0\n").unwrap();
    std::fs::write(dir.join("gains/default.toml"), "k = 1.0\n").unwrap();
    let c = DaemonConfig::load(&path).unwrap();
    let h1 = c.config_hash().unwrap();
    assert_eq!(
        h1,
        DaemonConfig::load(&path).unwrap().config_hash().unwrap()
    );
    std::fs::write(dir.join("robot.toml"), "mass = 2.0\n").unwrap();
    let h2 = c.config_hash().unwrap();
    assert_ne!(h1, h2);
    std::fs::write(dir.join("gains/default.toml"), "k = 2.0\n").unwrap();
    let h3 = c.config_hash().unwrap();
    assert_ne!(h2, h3);
    let overridden = c
        .clone()
        .with_overrides(&ConfigOverrides {
            controller: Some("hsmc".into()),
            ..ConfigOverrides::default()
        })
        .unwrap();
    assert_ne!(overridden.config_hash().unwrap(), h3);
    let set = DaemonConfig::load_with(&path, &sets(&["loop.rate_hz=500"])).unwrap();
    assert_ne!(set.config_hash().unwrap(), h3);
    let other = DaemonConfig::load_with(&path, &sets(&["loop.rate_hz=250"])).unwrap();
    assert_ne!(other.config_hash().unwrap(), set.config_hash().unwrap());
    std::fs::remove_file(dir.join("robot.toml")).unwrap();
    let err = c.config_hash().unwrap_err().to_string();
    assert!(err.contains("robot.toml: cannot read"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn the_hash_is_fnv1a_of_the_parts_and_keeps_its_values() {
    // The values the hand-written FNV-1a gave before the `fnv` crate replaced it, for the same
    // three files and --set: records and telemetry of older runs stay comparable.
    let dir = std::env::temp_dir().join(format!("balanced-config-pin-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("gains")).unwrap();
    let path = dir.join("balanced.toml");
    std::fs::write(&path, MINIMAL).unwrap();
    std::fs::write(dir.join("robot.toml"), "mass = 1.0\n").unwrap();
    std::fs::write(dir.join("gains/default.toml"), "k = 1.0\n").unwrap();
    let plain = DaemonConfig::load(&path).unwrap().config_hash().unwrap();
    assert_eq!(plain, 0x368e_91a1_cbff_7152);
    let set = DaemonConfig::load_with(&path, &sets(&["loop.rate_hz=500"]))
        .unwrap()
        .config_hash()
        .unwrap();
    assert_eq!(set, 0xea2d_912d_b824_3055);
    let _ = std::fs::remove_dir_all(dir);
}

/// Regenerate `config/balanced.toml` from the key definitions with
/// `BLESS=1 cargo test -p balanced --lib config::tests::the_shipped_file_is_the_documented_one`.
#[test]
fn the_shipped_file_is_the_documented_one() {
    let rendered = render_documented_config();
    let path = shipped_path();
    if std::env::var_os("BLESS").is_some() {
        std::fs::write(&path, &rendered).unwrap();
    }
    let shipped = std::fs::read_to_string(&path).unwrap();
    if shipped != rendered {
        let first = shipped
            .lines()
            .zip(rendered.lines())
            .position(|(a, b)| a != b)
            .unwrap_or_else(|| shipped.lines().count().min(rendered.lines().count()));
        panic!(
            "{} is not what daemon/src/config/keys.rs documents; first difference at line {}:\n\
             shipped:  {:?}\nrendered: {:?}\nregenerate with BLESS=1 (see this test)",
            path.display(),
            first + 1,
            shipped.lines().nth(first),
            rendered.lines().nth(first),
        );
    }
    assert!(
        rendered.lines().all(|l| l.chars().count() <= 100),
        "{rendered}"
    );
}

#[test]
fn every_key_is_documented_with_its_range_and_default() {
    let rendered = render_documented_config();
    let all = keys::KEYS
        .iter()
        .copied()
        .chain(std::iter::once(&keys::TRAJECTORY_KIND as &dyn keys::AnyKey))
        .chain(
            keys::TRAJECTORY_PARAMS
                .iter()
                .map(|&(_, k)| k as &dyn keys::AnyKey),
        );
    // The documented text is wrapped; compare with the whitespace collapsed.
    let flat = rendered
        .lines()
        .map(|l| l.trim_start_matches('#').trim())
        .collect::<Vec<_>>()
        .join(" ");
    for key in all {
        let kind = key.kind();
        assert!(
            flat.contains(&kind.allowed()),
            "{}: {:?} is not in the documented file",
            key.name(),
            kind.allowed()
        );
        if let Some(default) = kind.default_text() {
            assert!(
                flat.contains(&format!("default {default}")),
                "{}: default {default} is not documented",
                key.name()
            );
        }
        // Every key can be found by its name, and its leaf appears as a line of the file.
        let name = key.name().replace(".*.", ".x.");
        assert!(keys::find(&name).is_some(), "{name}");
    }
    // Every key of the file is set or shown, in its table.
    for key in keys::KEYS {
        let leaf = key.name().rsplit('.').next().unwrap();
        assert!(
            rendered
                .lines()
                .any(|l| l.starts_with(&format!("{leaf} = "))
                    || l.starts_with(&format!("# {leaf} = "))),
            "{} has no line",
            key.name()
        );
    }
}

#[test]
fn every_default_is_inside_its_own_range() {
    // A default outside its range would make a file without the key fail to load.
    let c = parse(MINIMAL).unwrap();
    assert_eq!(c.control_loop.hybrid_max_spin_duty, 0.1);
    for key in keys::KEYS {
        let Some(default) = key.kind().default_toml() else {
            continue;
        };
        let (table, leaf) = key.name().rsplit_once('.').unwrap_or(("", key.name()));
        let text = if table.is_empty() {
            format!("{leaf} = {default}\n{MINIMAL}")
        } else {
            format!("{MINIMAL}[{table}]\n{leaf} = {default}\n")
        };
        parse(&text).unwrap_or_else(|e| panic!("{}: {e}", key.name()));
    }
}

#[test]
fn range_errors_quote_the_key_definition() {
    // The allowed text of an error is the key table's, not a copy of it.
    for (key, bad) in [
        (&keys::I_MAX_A, "0.0"),
        (&keys::HYBRID_MAX_SPIN_DUTY, "0.0"),
        (&keys::HYBRID_MAX_SPIN_DUTY, "1.5"),
        (&keys::TELEMETRY_RATE_HZ, "2000.0"),
        (&keys::THETA_D_RAD, "-0.6"),
    ] {
        let (table, leaf) = key.name.rsplit_once('.').unwrap();
        let err = parse(&format!("{MINIMAL}[{table}]\n{leaf} = {bad}\n"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains(&format!(
                "is out of range; allowed {} (line",
                key.kind.allowed()
            )),
            "{err}"
        );
    }
    let c = parse_set(MINIMAL, &["loop.hybrid_max_spin_duty=1"]).unwrap();
    assert_eq!(c.control_loop.hybrid_max_spin_duty, 1.0);
    let err = parse_set(MINIMAL, &["loop.hybrid_max_spin_duty=0"])
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with(
            "--set loop.hybrid_max_spin_duty=0: loop.hybrid_max_spin_duty = 0 is out of range; \
             allowed 0 < v <= 1"
        ),
        "{err}"
    );
}

#[test]
fn the_file_and_the_setpoint_envelope_bound_theta_d_alike() {
    // The reference's pitch and every setpoint's are held to one bound, inclusive in both.
    for (theta_d, ok) in [
        (0.05, true),
        (-0.05, true),
        (0.0500001, false),
        (-0.051, false),
    ] {
        let text = format!("{MINIMAL}[reference]\ntheta_d_rad = {theta_d:?}\n");
        let result = parse(&text);
        assert_eq!(result.is_ok(), ok, "{theta_d}: {result:?}");
        let envelope = parse(MINIMAL).unwrap().limits.envelope;
        let plan = balance_control::reference::ReferencePlan {
            x: Trajectory::Hold { value: 0.0 },
            theta_d,
            psi: Trajectory::Hold { value: 0.0 },
        };
        assert_eq!(envelope.violation(&plan).is_none(), ok, "{theta_d}");
    }
}

fn toml_value(v: toml::Value) -> String {
    let mut t = toml::Table::new();
    t.insert("k".into(), v);
    toml::to_string(&t)
        .unwrap()
        .trim_start_matches("k = ")
        .trim()
        .to_string()
}

proptest! {
    #[test]
    fn random_text_never_panics(text in ".{0,200}") {
        let _ = parse(&text);
    }

    #[test]
    fn random_toml_shaped_text_never_panics(
        lines in prop::collection::vec("(\\[[a-z._]{1,12}\\]|[a-z_]{1,12} = (\"[a-z -]{0,8}\"|-?[0-9]{1,6}(\\.[0-9]{1,3})?|true|nan|inf))", 0..12)
    ) {
        let _ = parse(&format!("{MINIMAL}{}", lines.join("\n")));
    }

    #[test]
    fn priority_is_accepted_exactly_in_range(p in any::<i64>()) {
        let result = parse(&format!("{MINIMAL}[rt]\npriority = {p}\n"));
        if (1..=99).contains(&p) {
            prop_assert_eq!(result.unwrap().rt.priority as i64, p);
        } else {
            let err = result.unwrap_err().to_string();
            prop_assert!(err.contains(&format!("rt.priority = {p} is out of range")), "{}", err);
        }
    }

    #[test]
    fn current_limit_is_accepted_exactly_in_range(v in any::<f64>()) {
        let text = format!("{MINIMAL}[limits]\ni_max_a = {}\n", toml_value(toml::Value::Float(v)));
        let result = parse(&text);
        if v.is_finite() && v > 0.0 && v <= 100.0 {
            prop_assert_eq!(result.unwrap().limits.i_max_a, v);
        } else {
            let err = result.unwrap_err().to_string();
            prop_assert!(err.contains("limits.i_max_a"), "{}", err);
        }
    }

    #[test]
    fn robot_names_and_controllers_never_panic(name in ".{0,80}", controller in ".{0,10}") {
        let text = format!(
            "robot_name = {}\nrobot_model = \"r.toml\"\ncontroller = {}\ngains = \"g.toml\"\n",
            toml_value(toml::Value::String(name.clone())),
            toml_value(toml::Value::String(controller)),
        );
        if let Ok(c) = parse(&text) {
            prop_assert_eq!(c.robot_name, name);
        }
    }
}

/// `config/systemd/balanced.toml` as installed: in a directory of its own with the robot and
/// gains files beside it, as /etc/balanced has them.
fn installed_service_config(dir_name: &str) -> (PathBuf, toml::Table) {
    let config = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
    let dir = std::env::temp_dir().join(format!("{dir_name}-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("gains")).unwrap();
    let path = dir.join("balanced.toml");
    std::fs::copy(config.join("systemd/balanced.toml"), &path).unwrap();
    std::fs::copy(config.join("robot.toml"), dir.join("robot.toml")).unwrap();
    std::fs::copy(
        config.join("gains/default.toml"),
        dir.join("gains/default.toml"),
    )
    .unwrap();
    let table = std::fs::read_to_string(&path).unwrap().parse().unwrap();
    (path, table)
}

/// Whether two values of a key are the same setting (`20` and `20.0` are, for a number).
fn same_setting(a: &toml::Value, b: &toml::Value) -> bool {
    let number = |v: &toml::Value| match v {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(f) => Some(*f),
        _ => None,
    };
    match (number(a), number(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// The service config is only what a service needs beyond the defaults: the required keys,
/// optional keys that have no default, and values other than the default. A key that restated
/// its default would keep an old value after keys.rs changed it, with nothing to notice.
#[test]
fn the_service_config_loads_and_sets_only_required_keys_and_overrides() {
    let (path, table) = installed_service_config("balanced-service-config");
    let c = DaemonConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
    let set = dotted_values(&table);
    assert!(!set.is_empty());
    for (dotted, value) in &set {
        let key = keys::find(dotted)
            .unwrap_or_else(|| panic!("config/systemd/balanced.toml: {dotted} is no key"));
        if let Some(default) = key.kind().default_toml() {
            let default: toml::Value =
                toml::from_str::<toml::Table>(&format!("v = {default}")).unwrap()["v"].clone();
            assert!(
                !same_setting(value, &default),
                "config/systemd/balanced.toml: {dotted} = {value} is the default; \
                 leave it to keys.rs"
            );
        }
    }
    // What the units and the README rely on, loaded as the daemon loads it.
    assert!(!c.auto_arm, "a service armed at boot by itself");
    assert!(c.rt.required);
    assert_eq!(c.rt.cpu, Some(1));
    assert!(
        !c.rt.hold_dma_latency,
        "the unit's private /dev has no cpu_dma_latency"
    );
    assert_eq!(
        c.ipc.root_path.as_deref(),
        Some(Path::new("/run/balanced/iceoryx2"))
    );
    let _ = std::fs::remove_dir_all(path.parent().unwrap());
}
