//! What a newcomer meets first, held to what is true: the README opens with the two commands,
//! its prerequisites are the packages `scripts/setup` installs, every release command a user is
//! told to run shares one build, builds a user waits for show cargo's progress, and the
//! comments of the shipped units cite config keys that exist, with the values the service
//! config gives them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use balance_tests::{shipped_units, workspace};
use balanced::config::dotted_values;
use balanced::config::keys::KEYS;

fn read(relative: &str) -> String {
    let path = workspace().join(relative);
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The files that tell a user which commands to run.
fn command_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = ["README.md", "bench/README.md", ".ci/run"]
        .iter()
        .map(|f| workspace().join(f))
        .collect();
    let scripts = workspace().join("scripts");
    let mut listed: Vec<PathBuf> = std::fs::read_dir(&scripts)
        .unwrap_or_else(|e| panic!("{}: {e}", scripts.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|p| p.is_file())
        .collect();
    listed.sort();
    files.extend(listed);
    files
}

/// Every cargo command line of `text` (a shell line or a README code span), with its line
/// number, continuation lines joined.
fn cargo_commands(text: &str) -> Vec<(usize, String)> {
    let mut commands = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    let mut i = 0;
    while i < lines.len() {
        let line = lines[i];
        if let Some(at) = line.find("cargo ") {
            let mut command = line[at..].to_owned();
            while command.trim_end().ends_with('\\') && i + 1 < lines.len() {
                command = command.trim_end().trim_end_matches('\\').to_owned();
                i += 1;
                command.push(' ');
                command.push_str(lines[i].trim());
            }
            commands.push((i + 1, command));
        }
        i += 1;
    }
    commands
}

fn words(command: &str) -> Vec<&str> {
    command
        .split(|c: char| c.is_whitespace() || c == '`')
        .filter(|w| !w.is_empty())
        .collect()
}

#[test]
fn every_release_command_shares_one_build() {
    let mut wrong = Vec::new();
    let mut seen = 0;
    for file in command_files() {
        let text = std::fs::read_to_string(&file).unwrap();
        for (line, command) in cargo_commands(&text) {
            let w = words(&command);
            let builds = w.len() > 1 && matches!(w[1], "build" | "run");
            if !(builds && w.contains(&"--release")) {
                continue;
            }
            seen += 1;
            // Selecting packages changes the dependencies' features, so such a command
            // recompiles what `cargo build --release` built.
            if w.iter().any(|w| *w == "-p" || w.starts_with("--package")) {
                wrong.push(format!("{}:{line}: {command}", file.display()));
            }
        }
    }
    assert!(
        seen >= 4,
        "found only {seen} release commands: the scan is broken"
    );
    assert!(
        wrong.is_empty(),
        "release commands that select packages (use --bin NAME and no -p):\n{}",
        wrong.join("\n")
    );
}

#[test]
fn the_scripts_a_user_runs_show_cargos_progress() {
    for file in command_files() {
        if !file.starts_with(workspace().join("scripts")) {
            continue;
        }
        let text = std::fs::read_to_string(&file).unwrap();
        for (line, command) in cargo_commands(&text) {
            let w = words(&command);
            assert!(
                !w.contains(&"-q") && !w.contains(&"--quiet"),
                "{}:{line}: a user waits minutes for this build in silence: {command}",
                file.display()
            );
        }
    }
}

/// What `text` has from its first `opens` (not included) to the next `closes` or `opens`.
fn between<'a>(text: &'a str, opens: &str, closes: &str) -> Option<&'a str> {
    text.split(opens).nth(1)?.split(closes).next()
}

#[test]
fn the_readme_opens_with_the_demo_and_the_test_command() {
    let readme = read("README.md");
    let block = between(&readme, "```sh\n", "```").expect("a first sh block");
    let commands: Vec<&str> = block
        .lines()
        .map(|l| l.split('#').next().unwrap().trim())
        .filter(|l| !l.is_empty())
        .collect();
    assert_eq!(
        commands,
        ["scripts/closed-loop-demo", "cargo test --workspace"],
        "{block}"
    );
    assert!(workspace().join("scripts/closed-loop-demo").is_file());
}

/// The `PACKAGES="…"` list of `scripts/setup`.
fn setup_packages() -> Vec<String> {
    let setup = read("scripts/setup");
    let line = setup
        .lines()
        .find_map(|l| l.strip_prefix("PACKAGES=\""))
        .expect("scripts/setup has a PACKAGES=\"…\" line");
    line.trim_end_matches('"')
        .split_whitespace()
        .map(String::from)
        .collect()
}

#[test]
fn the_readmes_prerequisites_are_what_scripts_setup_installs() {
    let readme = read("README.md");
    let section = between(&readme, "**Prerequisites**", "\n\n")
        .expect("a **Prerequisites** paragraph in README.md");
    let packages = setup_packages();
    assert!(packages.len() >= 5, "{packages:?}");
    let named: Vec<&str> = section.split_whitespace().collect();
    for package in &packages {
        assert!(
            named.contains(&package.as_str()),
            "scripts/setup installs {package}, the README's prerequisites do not name it: \
             {section}"
        );
    }
    // .ci/run installs them through the same script, not a list of its own.
    let ci = read(".ci/run");
    assert!(ci.lines().any(|l| l.trim() == "scripts/setup"), "{ci}");
    assert!(
        !ci.contains("libfontconfig1-dev"),
        "a second package list in .ci/run"
    );
}

/// The values the service config gives every key, as dotted keys (`loop.stale_limit_ms`):
/// what config/systemd/balanced.toml sets, and the default of keys.rs for what it leaves out
/// (it holds only required keys and overrides).
fn service_config() -> BTreeMap<String, toml::Value> {
    let mut out = BTreeMap::new();
    for key in KEYS {
        if let Some(default) = key.kind().default_toml() {
            let value =
                toml::from_str::<toml::Table>(&format!("v = {default}")).unwrap()["v"].clone();
            out.insert(key.name().to_owned(), value);
        }
    }
    let table: toml::Table = read("config/systemd/balanced.toml").parse().unwrap();
    out.extend(dotted_values(&table));
    out
}

/// `` `KEY = VALUE` `` spans of a unit's comments: (line, key, value as written).
fn cited_values(text: &str) -> Vec<(usize, String, String)> {
    let mut cited = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let Some(comment) = line.trim_start().strip_prefix('#') else {
            continue;
        };
        for (i, span) in comment.split('`').enumerate() {
            if i % 2 == 1 {
                if let Some((key, value)) = span.split_once(" = ") {
                    cited.push((n + 1, key.trim().to_owned(), value.trim().to_owned()));
                }
            }
        }
    }
    cited
}

/// Words of a unit's comments shaped like a config key of a section the daemon has
/// (`rt.priority`, `limits.i_max_a`), with their lines.
fn key_like_words(text: &str) -> Vec<(usize, String)> {
    let sections: Vec<&str> = KEYS
        .iter()
        .filter_map(|k| k.name().split_once('.').map(|(section, _)| section))
        .collect();
    let mut found = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let Some(comment) = line.trim_start().strip_prefix('#') else {
            continue;
        };
        for word in comment.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_' || c == '.')) {
            let word = word.trim_end_matches('.');
            if let Some((section, rest)) = word.split_once('.') {
                if sections.contains(&section) && !rest.is_empty() && !rest.contains('.') {
                    found.push((n + 1, word.to_owned()));
                }
            }
        }
    }
    found
}

fn name(path: &Path) -> String {
    path.file_name().unwrap().to_string_lossy().into_owned()
}

#[test]
fn unit_comments_cite_keys_that_exist_with_the_service_configs_values() {
    let config = service_config();
    let known: Vec<&str> = KEYS.iter().map(|k| k.name()).collect();
    let mut cited_any = 0;
    for unit in shipped_units() {
        let text = std::fs::read_to_string(&unit).unwrap();
        for (line, word) in key_like_words(&text) {
            assert!(
                known.contains(&word.as_str()),
                "{}:{line}: `{word}` is no config key (config/balanced.toml documents them)",
                name(&unit)
            );
        }
        for (line, key, value) in cited_values(&text) {
            cited_any += 1;
            assert!(
                known.contains(&key.as_str()),
                "{}:{line}: `{key}` is no config key",
                name(&unit)
            );
            let actual = config.get(&key).unwrap_or_else(|| {
                panic!(
                    "{}:{line}: cites `{key} = {value}`, which config/systemd/balanced.toml \
                     does not set and keys.rs gives no default",
                    name(&unit)
                )
            });
            let written: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
                .unwrap_or_else(|e| panic!("{}:{line}: `{value}`: {e}", name(&unit)))["v"]
                .clone();
            assert_eq!(
                &written,
                actual,
                "{}:{line}: the comment says `{key} = {value}`, the service config (or the \
                 default it leaves in place) {actual}",
                name(&unit)
            );
        }
    }
    assert!(cited_any >= 3, "the units cite {cited_any} values");
}

#[test]
fn a_wrong_citation_is_caught() {
    // The checks above must be able to fail: a comment with a stale value or a made-up key.
    let text = "# past the stale limit (`loop.stale_limit_ms = 3`), see rt.priorty\nX=1\n";
    assert_eq!(
        cited_values(text),
        [(1, "loop.stale_limit_ms".to_owned(), "3".to_owned())]
    );
    let config = service_config();
    assert_ne!(
        config.get("loop.stale_limit_ms"),
        Some(&toml::Value::Integer(3))
    );
    let known: Vec<&str> = KEYS.iter().map(|k| k.name()).collect();
    let words = key_like_words(text);
    assert!(
        words
            .iter()
            .any(|(_, w)| w == "rt.priorty" && !known.contains(&w.as_str())),
        "{words:?}"
    );
}
