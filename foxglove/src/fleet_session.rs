//! The zenoh session every fleet process opens: a user's zenoh config file if given, the
//! command line's endpoints, and the fleet's safe defaults for whatever the file leaves out.
//!
//! The defaults are what a robot on a shared network should do without being told:
//! - **no multicast scouting**: a robot does not announce itself (or find strangers) unless
//!   the config file sets `scouting/multicast/enabled`;
//! - **no wildcard listener**: zenoh's default peer listens on `tcp/[::]:0`; here a process
//!   listens only where `--listen` or the file says;
//! - **a 1 s lease** in the bridge (`transport/link/tx/lease`), so a frozen robot computer or
//!   a cut link ends its liveliness in about a second rather than zenoh's default 10 s: the
//!   lease that counts is the one of the process that goes silent;
//! - **a client that waits for its router**: a bridge started before the desk's router keeps
//!   retrying instead of exiting (`connect/exit_on_failure`).
//!
//! A key the file sets is never overridden, except the endpoint lists when the command line
//! gives them (the command line is the more specific of the two).

use std::path::{Path, PathBuf};

use serde_json::Value;
use zenoh::Config;

/// Where a fleet process's session comes from: the command line's part, the same three flags
/// in `balance-zenoh` and every `balance-fleet` command.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SessionArgs {
    /// A zenoh endpoint to connect to (the desk's router, or a robot's bridge), e.g.
    /// `tcp/192.0.2.10:7447` or `tls/desk.lab:7447`. Repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// A zenoh endpoint to listen on, e.g. `tls/0.0.0.0:7447`. Repeatable.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// A zenoh json5 config file (TLS, access control, …); the command line's endpoints
    /// replace its own, and the fleet's defaults fill what it leaves out.
    #[arg(long, value_name = "FILE")]
    pub zenoh_config: Option<PathBuf>,
}

/// Which fleet process opens the session: the defaults differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `balance-zenoh` on a robot computer: a client of the desk's router when it connects
    /// only, a peer when it listens.
    Bridge,
    /// A desk tool (`balancectl fleet`, `balance-foxglove --zenoh`): a client.
    Desk,
    /// The desk's router (`balance-fleet router`).
    Router,
}

/// The config of `args` for `role`, or an error naming the file, key and value.
pub fn config(args: &SessionArgs, role: Role) -> Result<Config, String> {
    let (mut config, file_keys) = match &args.zenoh_config {
        Some(path) => (load(path)?, FileKeys::read(path)?),
        None => (Config::default(), FileKeys::default()),
    };
    let origin = args
        .zenoh_config
        .as_deref()
        .map_or("the defaults".to_owned(), |p| p.display().to_string());
    let mut set = |key: &str, json5: &str| {
        config
            .insert_json5(key, json5)
            .map_err(|e| format!("{origin}: cannot set {key} = {json5}: {e}"))
    };
    if !file_keys.has("mode") {
        let mode = match role {
            Role::Router => "router",
            Role::Desk => "client",
            Role::Bridge if args.listen.is_empty() && !args.connect.is_empty() => "client",
            Role::Bridge => "peer",
        };
        set("mode", &format!("{mode:?}"))?;
    }
    if !file_keys.has("scouting/multicast/enabled") {
        set("scouting/multicast/enabled", "false")?;
    }
    if !args.connect.is_empty() {
        set("connect/endpoints", &json_list(&args.connect))?;
    }
    if !args.listen.is_empty() {
        set("listen/endpoints", &json_list(&args.listen))?;
    } else if !file_keys.has("listen/endpoints") {
        set("listen/endpoints", "[]")?;
    }
    if role == Role::Bridge {
        if !file_keys.has("transport/link/tx/lease") {
            set("transport/link/tx/lease", "1000")?;
        }
        if !file_keys.has("connect/exit_on_failure") {
            set("connect/exit_on_failure", "false")?;
        }
        if !file_keys.has("connect/timeout_ms") {
            set("connect/timeout_ms", "-1")?;
        }
    }
    let listens = !endpoints(&config, "listen/endpoints").is_empty();
    let connects = !endpoints(&config, "connect/endpoints").is_empty();
    let scouts = config
        .get_json("scouting/multicast/enabled")
        .is_ok_and(|v| v == "true");
    if !listens && !connects && !scouts {
        return Err(format!(
            "nothing to reach: give --connect ENDPOINT (e.g. tcp/127.0.0.1:7447) or --listen \
             ENDPOINT, or a --zenoh-config that sets connect/endpoints or listen/endpoints \
             ({origin} sets neither and multicast scouting is off)"
        ));
    }
    Ok(config)
}

/// Opens a session with `config`. zenoh's error text ends in the source location of its own
/// code (`… at /root/.cargo/registry/…/orchestrator.rs:447.`), which tells a user nothing:
/// that part is cut.
pub fn open(config: Config) -> Result<zenoh::Session, String> {
    use zenoh::Wait as _;
    zenoh::open(config).wait().map_err(|e| {
        let text = e.to_string();
        let cut = text.find(" at /").map_or(text.as_str(), |at| &text[..at]);
        format!("cannot open the zenoh session: {}", cut.trim_end())
    })
}

fn load(path: &Path) -> Result<Config, String> {
    Config::from_file(path).map_err(|e| format!("--zenoh-config {}: {e}", path.display()))
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).expect("strings serialise")
}

/// The endpoint list at `key` (zenoh keeps it either as a list or per mode).
pub fn endpoints(config: &Config, key: &str) -> Vec<String> {
    let Ok(text) = config.get_json(key) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    collect_strings(
        &serde_json::from_str(&text).unwrap_or(Value::Null),
        &mut out,
    );
    out
}

fn collect_strings(v: &Value, out: &mut Vec<String>) {
    match v {
        Value::String(s) => out.push(s.clone()),
        Value::Array(a) => a.iter().for_each(|v| collect_strings(v, out)),
        Value::Object(o) => o.values().for_each(|v| collect_strings(v, out)),
        _ => {}
    }
}

/// Which keys a config file sets itself, read from the file (zenoh's parsed config cannot
/// tell a default from a value the file repeats).
#[derive(Debug, Default)]
struct FileKeys(Value);

impl FileKeys {
    fn read(path: &Path) -> Result<FileKeys, String> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| format!("--zenoh-config {}: {e}", path.display()))?;
        json5::from_str(&text)
            .map(FileKeys)
            .map_err(|e| format!("--zenoh-config {}: {e}", path.display()))
    }

    fn has(&self, key: &str) -> bool {
        key.split('/')
            .try_fold(&self.0, |v, part| v.get(part))
            .is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(connect: &[&str], listen: &[&str]) -> SessionArgs {
        SessionArgs {
            connect: connect.iter().map(|s| s.to_string()).collect(),
            listen: listen.iter().map(|s| s.to_string()).collect(),
            zenoh_config: None,
        }
    }

    #[test]
    fn defaults_scout_nothing_listen_nowhere_and_keep_a_short_lease() {
        let c = config(&args(&["tcp/127.0.0.1:7447"], &[]), Role::Bridge).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        assert!(endpoints(&c, "listen/endpoints").is_empty());
        assert_eq!(endpoints(&c, "connect/endpoints"), ["tcp/127.0.0.1:7447"]);
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "1000");
        let peer = config(&args(&[], &["tcp/127.0.0.1:0"]), Role::Bridge).unwrap();
        assert_eq!(peer.get_json("mode").unwrap(), "\"peer\"");
    }

    #[test]
    fn no_endpoint_and_no_scouting_is_refused_with_the_way_out() {
        let e = config(&args(&[], &[]), Role::Desk).unwrap_err();
        assert!(e.contains("--connect ENDPOINT"), "{e}");
    }

    #[test]
    fn a_file_keeps_what_it_sets_and_the_command_line_wins_on_endpoints() {
        let dir =
            std::env::temp_dir().join(format!("balance-zenoh-session-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("z.json5");
        std::fs::write(
            &file,
            r#"{ mode: "peer", scouting: { multicast: { enabled: true } },
                 connect: { endpoints: ["tcp/127.0.0.1:1"] },
                 transport: { link: { tx: { lease: 3000 } } } }"#,
        )
        .unwrap();
        let mut a = args(&["tcp/127.0.0.1:2"], &[]);
        a.zenoh_config = Some(file.clone());
        let c = config(&a, Role::Bridge).unwrap();
        assert_eq!(c.get_json("mode").unwrap(), "\"peer\"");
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "true");
        assert_eq!(c.get_json("transport/link/tx/lease").unwrap(), "3000");
        assert_eq!(endpoints(&c, "connect/endpoints"), ["tcp/127.0.0.1:2"]);
        std::fs::write(&file, "{ mode: ").unwrap();
        let e = config(&a, Role::Bridge).unwrap_err();
        assert!(e.contains(&file.display().to_string()), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
