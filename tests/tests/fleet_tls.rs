//! The fleet bridge over mutual TLS with access control, as config/zenoh/ ships it: a real
//! daemon balancing a real-time plant, `balance-zenoh --allow-disarm` listening on `tls/`
//! with the shipped robot-tls.json5, and desks with the shipped desk-tls.json5 and
//! certificates made here with `openssl`: the fleet's CA, the robot's, the desk's (CN
//! `desk-ok`, which the access rules let disarm), a viewer's of the same CA (CN `desk-bad`,
//! which they let watch only) and a stranger's of another CA under the desk's very name.
//!
//! Who may disarm is who the rules name by certificate; who has no certificate of the CA
//! does not get a session; and the network never arms, whatever the rules say. Every claim is
//! checked on the daemon itself (`balancectl status --json` on the robot's side): its mode,
//! and the verdicts of every request that reached it.

use balance_tests::fleet::free_port;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use balance_tests::{
    binary, config_file, ms, precondition, text, LogsIn, Namespace, Reaped, EVENT_LOOP, PATIENCE,
};
use serde_json::Value;
use zenoh::handlers::FifoChannel;
use zenoh::Wait;

/// How long a `balance-fleet` run may take before the test calls it hung: its own query
/// timeout is 1 s here, its session opens in milliseconds.
const FLEET_RUN: Duration = Duration::from_secs(20);

// --- certificates -----------------------------------------------------------------------

/// The certificates of one test, in its namespace's directory.
struct Pki {
    dir: PathBuf,
}

fn openssl(dir: &Path, args: &[&str]) {
    let out = Command::new("openssl")
        .current_dir(dir)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .expect("openssl runs");
    assert!(
        out.status.success(),
        "openssl {}: {}",
        args.join(" "),
        text(&out.stderr)
    );
}

impl Pki {
    /// Two CAs (`ca`, the fleet's, and `other-ca`) and four leaves, each an RSA 2048 key in
    /// PKCS#8 (`openssl req -newkey rsa:2048 -nodes`) and a certificate valid for two days:
    /// `robot` (CN localhost, subjectAltName localhost and 127.0.0.1, what the desk checks
    /// the endpoint against), `desk` (CN desk-ok), `viewer` (CN desk-bad), both of `ca`, and
    /// `stranger` (CN desk-ok) of `other-ca`.
    fn make(dir: PathBuf) -> Option<Pki> {
        let present = Command::new("openssl")
            .arg("version")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !precondition(present, "openssl (the test makes its certificates with it)") {
            return None;
        }
        std::fs::create_dir_all(&dir).unwrap();
        for ca in ["ca", "other-ca"] {
            openssl(
                &dir,
                &[
                    "req",
                    "-x509",
                    "-newkey",
                    "rsa:2048",
                    "-nodes",
                    "-keyout",
                    &format!("{ca}.key"),
                    "-out",
                    &format!("{ca}.pem"),
                    "-days",
                    "2",
                    "-subj",
                    &format!("/CN=balance-tests {ca}"),
                    "-addext",
                    "basicConstraints=critical,CA:TRUE",
                    "-addext",
                    "keyUsage=critical,keyCertSign,cRLSign",
                ],
            );
        }
        for (name, cn, ca, alt) in [
            ("robot", "localhost", "ca", "DNS:localhost,IP:127.0.0.1"),
            ("desk", "desk-ok", "ca", "DNS:desk-ok"),
            ("viewer", "desk-bad", "ca", "DNS:desk-bad"),
            ("stranger", "desk-ok", "other-ca", "DNS:desk-ok"),
        ] {
            let ext = format!("{name}.ext");
            std::fs::write(
                dir.join(&ext),
                format!(
                    "basicConstraints=critical,CA:FALSE\n\
                     keyUsage=critical,digitalSignature,keyEncipherment\n\
                     extendedKeyUsage=serverAuth,clientAuth\n\
                     subjectAltName={alt}\n"
                ),
            )
            .unwrap();
            openssl(
                &dir,
                &[
                    "req",
                    "-newkey",
                    "rsa:2048",
                    "-nodes",
                    "-keyout",
                    &format!("{name}.key"),
                    "-out",
                    &format!("{name}.csr"),
                    "-subj",
                    &format!("/CN={cn}"),
                ],
            );
            openssl(
                &dir,
                &[
                    "x509",
                    "-req",
                    "-in",
                    &format!("{name}.csr"),
                    "-CA",
                    &format!("{ca}.pem"),
                    "-CAkey",
                    &format!("{ca}.key"),
                    "-CAcreateserial",
                    "-out",
                    &format!("{name}.pem"),
                    "-days",
                    "2",
                    "-extfile",
                    &ext,
                ],
            );
        }
        let key = std::fs::read_to_string(dir.join("desk.key")).unwrap();
        assert!(key.starts_with("-----BEGIN PRIVATE KEY-----"), "PKCS#8");
        Some(Pki { dir })
    }

    /// A file of the PKI, absolute.
    fn file(&self, name: &str) -> String {
        self.dir.join(name).display().to_string()
    }
}

// --- configs ----------------------------------------------------------------------------

/// `text` with each `from` (exactly `times` of them in the shipped file) made `to`: a shipped
/// file edited so that this check fails loudly rather than testing something else.
fn replaced(text: &str, from: &str, to: &str, times: usize) -> String {
    assert_eq!(
        text.matches(from).count(),
        times,
        "the shipped config has {from:?} {times} time(s)"
    );
    text.replace(from, to)
}

/// The shipped config/zenoh/robot-tls.json5 for this test: listening on 127.0.0.1:`port`,
/// this test's certificates by absolute path, and the subjects named by the test
/// certificates' common names (`desk` → desk-ok, `viewer` → desk-bad). Nothing else changed.
fn robot_config(ns: &Namespace, pki: &Pki, port: u16) -> PathBuf {
    let shipped = std::fs::read_to_string(config_file("zenoh/robot-tls.json5")).unwrap();
    let mut t = replaced(
        &shipped,
        "\"tls/192.0.2.21:7447\"",
        &format!("\"tls/127.0.0.1:{port}\""),
        1,
    );
    for file in ["ca.pem", "robot.key", "robot.pem"] {
        t = replaced(
            &t,
            &format!("\"certs/{file}\""),
            &format!("{:?}", pki.file(file)),
            1,
        );
    }
    t = replaced(
        &t,
        "cert_common_names: [\"desk\"]",
        "cert_common_names: [\"desk-ok\"]",
        1,
    );
    t = replaced(
        &t,
        "cert_common_names: [\"viewer\"]",
        "cert_common_names: [\"desk-bad\"]",
        1,
    );
    ns.write("robot.json5", t)
}

/// The shipped config/zenoh/desk-tls.json5 for this test: connecting to 127.0.0.1:`port`
/// with the CA and the key and certificate of `who` (`desk`, `viewer`, `stranger`).
fn desk_config(ns: &Namespace, pki: &Pki, port: u16, who: &str) -> PathBuf {
    let shipped = std::fs::read_to_string(config_file("zenoh/desk-tls.json5")).unwrap();
    let mut t = replaced(
        &shipped,
        "\"tls/192.0.2.21:7447\"",
        &format!("\"tls/127.0.0.1:{port}\""),
        1,
    );
    t = replaced(
        &t,
        "\"certs/ca.pem\"",
        &format!("{:?}", pki.file("ca.pem")),
        1,
    );
    for ext in ["key", "pem"] {
        t = replaced(
            &t,
            &format!("\"certs/desk.{ext}\""),
            &format!("{:?}", pki.file(&format!("{who}.{ext}"))),
            1,
        );
    }
    ns.write(&format!("{who}.json5"), t)
}

/// A TLS client that trusts the robot (the fleet's CA) but has no certificate to show.
fn no_certificate_config(ns: &Namespace, pki: &Pki, port: u16) -> PathBuf {
    ns.write(
        "no-certificate.json5",
        format!(
            r#"{{ mode: "client", connect: {{ endpoints: ["tls/127.0.0.1:{port}"] }},
                 scouting: {{ multicast: {{ enabled: false }} }},
                 transport: {{ link: {{ protocols: ["tls"],
                   tls: {{ root_ca_certificate: {ca:?} }} }} }} }}"#,
            ca = pki.file("ca.pem")
        ),
    )
}

/// A robot config with every guard `--allow-disarm` asks for, whose one rule lets the desk
/// (CN desk-ok) do everything on `balanced/**`: both flows, every message.
fn allow_everything_config(ns: &Namespace, pki: &Pki, port: u16) -> PathBuf {
    ns.write(
        "robot-allow-everything.json5",
        format!(
            r#"{{ mode: "peer", listen: {{ endpoints: ["tls/127.0.0.1:{port}"] }},
                 scouting: {{ multicast: {{ enabled: false }} }},
                 transport: {{ link: {{ protocols: ["tls"], tls: {{
                   root_ca_certificate: {ca:?}, listen_private_key: {key:?},
                   listen_certificate: {pem:?}, enable_mtls: true }} }} }},
                 access_control: {{ enabled: true, default_permission: "deny",
                   rules: [ {{ id: "everything", permission: "allow",
                     flows: ["ingress", "egress"], key_exprs: ["balanced/**"],
                     messages: ["put", "delete", "declare_subscriber", "query", "reply",
                       "declare_queryable", "liveliness_token", "liveliness_query",
                       "declare_liveliness_subscriber"] }} ],
                   subjects: [ {{ id: "desk", cert_common_names: ["desk-ok"] }} ],
                   policies: [ {{ rules: ["everything"], subjects: ["desk"] }} ] }} }}"#,
            ca = pki.file("ca.pem"),
            key = pki.file("robot.key"),
            pem = pki.file("robot.pem"),
        ),
    )
}

// --- processes --------------------------------------------------------------------------

#[track_caller]
fn mode(ns: &Namespace) -> String {
    let v = ns
        .status_json()
        .unwrap_or_else(|| panic!("no status: {}", ns.read("daemon.err")));
    v["mode"].as_str().unwrap_or_default().to_owned()
}

/// Waits (bounded) until the daemon's mode is `want`.
#[track_caller]
fn await_mode(ns: &Namespace, want: &str) {
    let deadline = Instant::now() + PATIENCE;
    loop {
        let now = mode(ns);
        if now == want {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "mode {now}, never {want}: {}",
            ns.read("daemon.err")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The requests that reached the daemon, as its telemetry lists its recent verdicts, oldest
/// first: `(seq, request, verdict)`.
fn verdicts(ns: &Namespace) -> Vec<(u64, String, String)> {
    let v = ns.status_json().expect("status answers");
    let mut list: Vec<_> = v["verdicts"]
        .as_array()
        .unwrap_or_else(|| panic!("no verdicts in {v:#}"))
        .iter()
        .map(|e| {
            (
                e["seq"].as_u64().unwrap_or_default(),
                e["request"].as_str().unwrap_or_default().to_owned(),
                e["verdict"].as_str().unwrap_or_default().to_owned(),
            )
        })
        .collect();
    list.sort();
    list
}

/// Asserts that the only request to reach the daemon since `before` was one accepted disarm.
#[track_caller]
fn assert_one_disarm_since(ns: &Namespace, before: &[(u64, String, String)]) {
    let now = verdicts(ns);
    let last = before.last().map_or(0, |v| v.0);
    let new: Vec<_> = now.iter().filter(|v| v.0 > last).collect();
    assert_eq!(
        new.iter()
            .map(|v| (v.1.as_str(), v.2.as_str()))
            .collect::<Vec<_>>(),
        [("disarm", "accepted")],
        "since {before:?}: {now:?}"
    );
}

/// A daemon without auto_arm and a real-time plant, armed by the operator beside it with
/// `balancectl arm` and balancing.
struct Robot {
    daemon: Reaped,
    plant: Reaped,
}

fn armed_robot(ns: &Namespace) -> Robot {
    let config = ns.daemon_config("hsmc", EVENT_LOOP).set("auto_arm=false");
    let daemon = ns.spawn_daemon(&config, &[]);
    let plant = ns.spawn_realtime_plant(300);
    // The arm is refused until the plant's driver session is there: ask until accepted.
    let deadline = Instant::now() + PATIENCE;
    loop {
        let out = ns.balancectl(&["arm"]);
        if out.status.success() {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the local arm was never accepted: {}{}\n{}\n{}",
            text(&out.stdout),
            text(&out.stderr),
            ns.read("daemon.err"),
            ns.read("plant.err")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    await_mode(ns, "balancing");
    Robot { daemon, plant }
}

impl Robot {
    /// Ends the plant and asserts the daemon's clean shutdown.
    fn stop(mut self, ns: &Namespace) {
        let _ = self.plant.kill();
        let _ = self.plant.wait();
        ns.terminate_daemon(&mut self.daemon, "daemon");
    }
}

/// `balance-zenoh --allow-disarm --zenoh-config CONFIG` for the namespace's robot.
fn allow_disarm_bridge(ns: &Namespace, config: &Path) -> Command {
    let mut cmd = Command::new(binary("balance-zenoh"));
    cmd.args(["--robot-name", &ns.robot, "--ipc-prefix", &ns.prefix])
        .arg("--allow-disarm")
        .arg("--zenoh-config")
        .arg(config);
    cmd
}

/// The `allow_disarm_bridge` of `config` (with `extra` arguments), which must refuse to start:
/// run to its end as `run_bounded` runs it, its output in `<log>.out` / `<log>.err`, and
/// asserted to exit 1.
#[track_caller]
fn refused_bridge(ns: &Namespace, config: &Path, extra: &[&str], log: &str) -> Run {
    let mut cmd = allow_disarm_bridge(ns, config);
    cmd.args(extra);
    let run = run_bounded(ns, cmd, log, PATIENCE);
    assert_eq!(run.code, Some(1), "{}", run.stderr);
    run
}

/// The `allow_disarm_bridge` of `config`, running; its output goes to `bridge.out` and
/// `bridge.err`.
fn spawn_bridge(ns: &Namespace, config: &Path) -> Reaped {
    Reaped(
        allow_disarm_bridge(ns, config)
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(ns.path("bridge.out")).unwrap())
            .stderr(std::fs::File::create(ns.path("bridge.err")).unwrap())
            .spawn()
            .expect("balance-zenoh starts"),
    )
}

/// SIGTERMs the bridge and asserts that it exits 0.
fn stop_bridge(ns: &Namespace, mut bridge: Reaped) {
    ns.terminate_cleanly(&mut bridge, "bridge", Duration::from_secs(10));
}

/// What one bounded run of a program left: exit code, stdout, stderr, how long it took.
struct Run {
    code: Option<i32>,
    stdout: String,
    stderr: String,
    took: Duration,
}

/// Runs `cmd` to its end, at most `within` (then kills it and fails), its output in
/// `<log>.out` / `<log>.err` of the namespace.
#[track_caller]
fn run_bounded(ns: &Namespace, mut cmd: Command, log: &str, within: Duration) -> Run {
    let started = Instant::now();
    let mut child = Reaped(cmd.logs_in(ns, log).spawn().expect("the program starts"));
    let code = loop {
        if let Some(status) = child.try_wait().expect("wait") {
            break status.code();
        }
        assert!(
            started.elapsed() < within,
            "{log}: still running after {within:?}"
        );
        std::thread::sleep(Duration::from_millis(5));
    };
    Run {
        code,
        stdout: ns.read(&format!("{log}.out")),
        stderr: ns.read(&format!("{log}.err")),
        took: started.elapsed(),
    }
}

/// `balance-fleet ARGS` with `--zenoh-config config` when given.
#[track_caller]
fn fleet(ns: &Namespace, args: &[&str], config: Option<&Path>, log: &str) -> Run {
    let mut cmd = Command::new(binary("balance-fleet"));
    cmd.args(args);
    if let Some(config) = config {
        cmd.arg("--zenoh-config").arg(config);
    }
    run_bounded(ns, cmd, log, FLEET_RUN)
}

// --- a desk inside the test -------------------------------------------------------------

/// A zenoh session of this test with `config` (a desk's).
fn open(config: &Path) -> zenoh::Result<zenoh::Session> {
    zenoh::open(zenoh::Config::from_file(config)?).wait()
}

/// The replies to a `get` of `key`: the payload text of each, `Ok` for a sample and `Err`
/// for an error reply.
fn get(session: &zenoh::Session, key: &str) -> Vec<Result<String, String>> {
    let replies = session
        .get(key)
        .timeout(Duration::from_secs(1))
        .wait()
        .expect("the query goes out");
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv() {
        out.push(match reply.result() {
            Ok(sample) => Ok(sample.payload().try_to_string().unwrap().into_owned()),
            Err(e) => Err(e.payload().try_to_string().unwrap().into_owned()),
        });
    }
    out
}

/// Opens a session with `config` once the bridge listens, and waits until its status
/// queryable answers with telemetry: the bridge serves, and this desk may ask it.
#[track_caller]
fn served(ns: &Namespace, bridge: &mut Reaped, config: &Path) -> zenoh::Session {
    let deadline = Instant::now() + PATIENCE;
    let status_key = format!("balanced/{}/status", ns.robot);
    let mut session = None;
    loop {
        if let Ok(Some(exit)) = bridge.try_wait() {
            panic!("the bridge exited ({exit}): {}", ns.read("bridge.err"));
        }
        if session.is_none() {
            session = open(config).ok();
        }
        if let Some(s) = &session {
            if get(s, &status_key).iter().any(Result::is_ok) {
                return session.unwrap();
            }
        }
        assert!(
            Instant::now() < deadline,
            "the bridge never served {status_key}: {}",
            ns.read("bridge.err")
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// The first bridge report (`balanced/R/bridge`, 1 Hz) on `reports` for which `pick` holds.
#[track_caller]
fn bridge_report(
    reports: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    pick: impl Fn(&Value) -> bool,
) -> Value {
    let deadline = Instant::now() + PATIENCE;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let sample = reports
            .recv_timeout(left)
            .ok()
            .flatten()
            .expect("a bridge report before the deadline");
        let v: Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
        if pick(&v) {
            return v;
        }
    }
}

// --- the tests --------------------------------------------------------------------------

#[test]
fn only_the_desk_the_access_rules_name_disarms_and_no_stranger_gets_a_session() {
    let ns = Namespace::one_at_a_time("fleet-tls");
    let Some(pki) = Pki::make(ns.path("pki")) else {
        return;
    };
    let port = free_port();
    let robot_json5 = robot_config(&ns, &pki, port);
    let desk = desk_config(&ns, &pki, port, "desk");
    let viewer = desk_config(&ns, &pki, port, "viewer");
    let stranger = desk_config(&ns, &pki, port, "stranger");
    let no_cert = no_certificate_config(&ns, &pki, port);
    let robot = armed_robot(&ns);
    let armed = verdicts(&ns);
    let mut bridge = spawn_bridge(&ns, &robot_json5);
    let watch = served(&ns, &mut bridge, &viewer);
    let r = ns.robot.as_str();

    // No session without a certificate of the fleet's CA, nor over plain TCP: refused at the
    // handshake, before any key is in play.
    let tcp = format!("tcp/127.0.0.1:{port}");
    for (who, args, config) in [
        ("no-certificate", vec!["disarm", r], Some(no_cert.as_path())),
        ("stranger", vec!["disarm", r], Some(stranger.as_path())),
        ("plain-tcp", vec!["disarm", r, "--connect", &tcp], None),
    ] {
        let mut args = args;
        args.extend(["--timeout-ms", "1000"]);
        let run = fleet(&ns, &args, config, who);
        assert_eq!(run.code, Some(1), "{who}: {}{}", run.stdout, run.stderr);
        assert!(
            run.stderr.contains("cannot open the zenoh session"),
            "{who}: {}",
            run.stderr
        );
        println!("measured: {who} refused at open in {:.0} ms", ms(run.took));
        if let Some(config) = config {
            assert!(open(config).is_err(), "{who}: a session of the test's own");
        }
        assert_eq!(mode(&ns), "balancing", "after the {who} client");
    }

    // The viewer (same CA, outside the disarm rule) sees the robot: its liveliness token,
    // its telemetry, its status; the fleet listing shows it balancing.
    let alive = watch
        .liveliness()
        .get(format!("balanced/{r}/alive"))
        .timeout(Duration::from_secs(1))
        .wait()
        .unwrap();
    let tokens: Vec<String> = std::iter::from_fn(|| alive.recv().ok())
        .filter_map(|reply| reply.result().ok().map(|s| s.key_expr().to_string()))
        .collect();
    assert_eq!(tokens, [format!("balanced/{r}/alive")]);
    let telemetry = watch
        .declare_subscriber(format!("balanced/{r}/telemetry"))
        .with(FifoChannel::new(64))
        .wait()
        .unwrap();
    let reports = watch
        .declare_subscriber(format!("balanced/{r}/bridge"))
        .with(FifoChannel::new(64))
        .wait()
        .unwrap();
    let sample = telemetry
        .recv_timeout(PATIENCE)
        .ok()
        .flatten()
        .expect("the viewer receives telemetry");
    let t: Value = serde_json::from_slice(&sample.payload().to_bytes()).unwrap();
    assert_eq!(t["robot"], r);
    assert_eq!(t["mode"], "balancing");
    let list = fleet(
        &ns,
        &["list", "--json", "--listen-ms", "500"],
        Some(&viewer),
        "viewer-list",
    );
    assert_eq!(list.code, Some(0), "{}", list.stderr);
    let listing: Value = serde_json::from_str(&list.stdout).unwrap();
    assert_eq!(listing["robots"][0]["robot"], r, "{listing}");
    assert_eq!(listing["robots"][0]["alive"], true, "{listing}");
    assert_eq!(listing["robots"][0]["mode"], "balancing", "{listing}");

    // ... but its disarm gets no reply (exit 3), however it spells the key, and the daemon
    // never hears of it.
    let run = fleet(
        &ns,
        &["disarm", r, "--timeout-ms", "1000"],
        Some(&viewer),
        "viewer-disarm",
    );
    assert_eq!(run.code, Some(3), "{}{}", run.stdout, run.stderr);
    assert!(run.stdout.is_empty(), "{}", run.stdout);
    assert!(
        run.stderr
            .contains(&format!("no reply from balanced/{r}/disarm")),
        "{}",
        run.stderr
    );
    println!(
        "measured: the viewer's denied disarm: exit 3 after {:.0} ms (balance-fleet's whole \
         run, its query timeout 1000 ms)",
        ms(run.took)
    );
    for key in [
        format!("balanced/{r}/disarm"),
        format!("balanced/{r}/*"),
        "balanced/**".to_owned(),
    ] {
        let asked = Instant::now();
        let replies = get(&watch, &key);
        println!(
            "measured: the viewer's get {key}: {} replies in {:.1} ms",
            replies.len(),
            ms(asked.elapsed())
        );
        assert!(replies.is_empty(), "{key}: {replies:?}");
    }
    assert_eq!(mode(&ns), "balancing", "after the viewer's disarm");

    // Under these rules even the desk gets silence for arm (the refusal's reply is not
    // allowed out): nothing to do with the network's never arming, shown below.
    let desk_session = open(&desk).expect("the desk gets a session");
    assert_eq!(get(&desk_session, &format!("balanced/{r}/arm")), []);

    // The desk (CN desk-ok) disarms: exit 0, the daemon's verdict, and the daemon disarmed.
    let run = fleet(&ns, &["disarm", r], Some(&desk), "desk-disarm");
    assert_eq!(run.code, Some(0), "{}{}", run.stderr, ns.read("bridge.err"));
    let verdict: Value = serde_json::from_str(run.stdout.trim())
        .unwrap_or_else(|e| panic!("the verdict is one JSON object ({e}): {:?}", run.stdout));
    println!(
        "measured: the desk's disarm, balance-fleet's whole run: {:.0} ms",
        ms(run.took)
    );
    assert_eq!(verdict["robot"], r, "{verdict}");
    assert_eq!(verdict["request"], "disarm", "{verdict}");
    assert_eq!(verdict["verdict"], "accepted", "{verdict}");
    assert_eq!(verdict["accepted"], true, "{verdict}");
    assert!(verdict["daemon_seq"].as_u64().is_some(), "{verdict}");
    await_mode(&ns, "disarmed");

    // Of all that, one request reached the daemon after the local arm: the desk's disarm.
    assert_one_disarm_since(&ns, &armed);
    // And the bridge's disarm queryable ran once: the viewer's queries never reached it.
    let report = bridge_report(&reports, |v| v["disarm_requests"].as_u64() >= Some(1));
    assert_eq!(report["disarm_requests"], 1, "{report}");
    assert_eq!(report["disarm_enabled"], true, "{report}");

    drop((telemetry, reports));
    drop((watch, desk_session));
    stop_bridge(&ns, bridge);
    robot.stop(&ns);
}

#[test]
fn the_network_never_arms_even_when_the_access_rules_allow_everything() {
    let ns = Namespace::one_at_a_time("fleet-tls-arm");
    let Some(pki) = Pki::make(ns.path("pki")) else {
        return;
    };
    let port = free_port();
    let robot_json5 = allow_everything_config(&ns, &pki, port);
    let desk = desk_config(&ns, &pki, port, "desk");
    let robot = armed_robot(&ns);
    let armed = verdicts(&ns);
    let mut bridge = spawn_bridge(&ns, &robot_json5);
    let session = served(&ns, &mut bridge, &desk);
    let r = ns.robot.as_str();

    let run = fleet(&ns, &["disarm", r], Some(&desk), "desk-disarm");
    assert_eq!(run.code, Some(0), "{}{}", run.stderr, ns.read("bridge.err"));
    await_mode(&ns, "disarmed");

    // Every start the network might ask for: one error reply each, naming the local command.
    for verb in ["arm", "reset", "setpoint", "bringup"] {
        let replies = get(&session, &format!("balanced/{r}/{verb}"));
        assert_eq!(replies.len(), 1, "{verb}: {replies:?}");
        let why = replies[0].as_ref().expect_err("an error reply");
        assert!(
            why.contains(&format!(
                "refused: {verb} is never accepted from the network"
            )),
            "{verb}: {why}"
        );
        assert!(
            why.contains(&format!("balancectl --robot-name {r} {verb}")),
            "{verb}: {why}"
        );
        assert_eq!(mode(&ns), "disarmed", "after the network's {verb}");
    }
    // A payload changes nothing.
    let replies: Vec<_> = {
        let replies = session
            .get(format!("balanced/{r}/arm"))
            .payload("force")
            .timeout(Duration::from_secs(1))
            .wait()
            .unwrap();
        std::iter::from_fn(|| replies.recv().ok())
            .map(|reply| reply.result().is_ok())
            .collect()
    };
    assert_eq!(replies, [false]);
    assert_eq!(mode(&ns), "disarmed");
    // None of it reached the daemon: since the local arm, only the desk's disarm did.
    assert_one_disarm_since(&ns, &armed);

    drop(session);
    stop_bridge(&ns, bridge);
    robot.stop(&ns);
}

#[test]
fn allow_disarm_is_refused_at_start_naming_each_missing_guard() {
    let ns = Namespace::new("fleet-tls-tcp");
    let port = free_port();
    let tcp = ns.write(
        "tcp.json5",
        format!(
            r#"{{ mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }},
                 scouting: {{ multicast: {{ enabled: false }} }} }}"#
        ),
    );
    let run = refused_bridge(&ns, &tcp, &[], "bridge");
    println!("measured: refused at start in {:.0} ms", ms(run.took));
    let err = &run.stderr;
    for missing in [
        "--allow-disarm refused",
        &format!("endpoint \"tcp/127.0.0.1:{port}\" is not tls/"),
        "transport/link/protocols",
        "transport/link/tls/enable_mtls",
        "transport/link/tls/root_ca_certificate",
        "access_control/enabled is not true",
        &format!(
            "no access_control policy allows ingress `query` on balanced/{}/disarm",
            ns.robot
        ),
    ] {
        assert!(err.contains(missing), "names {missing:?}: {err}");
    }
    // It stopped before opening anything: nothing listens on the port.
    assert!(std::net::TcpStream::connect(("127.0.0.1", port)).is_err());

    // The shipped TLS config with a tcp/ listener on the command line is refused too: the
    // command line's endpoints replace the file's, and the check sees what will run.
    let run = refused_bridge(
        &ns,
        &config_file("zenoh/robot-tls.json5"),
        &["--listen", &format!("tcp/127.0.0.1:{port}")],
        "bridge-cli",
    );
    assert!(
        run.stderr
            .contains(&format!("endpoint \"tcp/127.0.0.1:{port}\" is not tls/")),
        "{}",
        run.stderr
    );

    // The shipped rules without the disarm's reply let out are refused as well: the query
    // would reach the daemon and the desk be told it had been denied.
    let shipped = std::fs::read_to_string(config_file("zenoh/robot-tls.json5")).unwrap();
    let no_reply = ns.write(
        "robot-no-reply.json5",
        replaced(
            &shipped,
            "key_exprs: [\"balanced/*/disarm\"], messages: [\"reply\", \"declare_queryable\"]",
            "key_exprs: [\"balanced/*/disarm\"], messages: [\"declare_queryable\"]",
            1,
        ),
    );
    let run = refused_bridge(&ns, &no_reply, &[], "bridge-no-reply");
    assert!(
        run.stderr.contains(&format!(
            "no access_control policy allows egress `reply` on balanced/{}/disarm",
            ns.robot
        )),
        "{}",
        run.stderr
    );
}
