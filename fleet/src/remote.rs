//! What the network may ask of a robot, and the checks before the bridge lets it.
//!
//! Nothing `balance-zenoh` receives reaches the daemon, with one exception a config must opt
//! into: `disarm`, which only ever takes current away. Even that is served only when the
//! session can say who asks, so `--allow-disarm` is refused unless the zenoh config:
//! - speaks TLS only (every listen and connect endpoint `tls/…`, `transport/link/protocols`
//!   exactly `["tls"]`), so no plain-TCP peer can reach the queryable;
//! - demands a certificate from the other side (`transport/link/tls/enable_mtls: true`) and
//!   has a CA to check it against (`root_ca_certificate`);
//! - enables access control with `default_permission: "deny"` and has a policy that allows
//!   `query` on this robot's disarm key to a subject named by certificate common name
//!   (`cert_common_names`), so "has a certificate of our CA" is not yet "may disarm";
//! - lets that subject also hear the answer (egress `reply` on the key): without it the
//!   query would reach the queryable and disarm the robot, and the desk would be told "no
//!   reply", as if it had been denied.
//!
//! `arm`, `reset`, `bringup` and setpoints have no such switch: the bridge answers each with
//! an error, whatever the config, because starting a robot needs an operator beside it.

use serde_json::Value;
use zenoh::key_expr::KeyExpr;
use zenoh::Config;

use balance_foxglove::fleet_session::endpoints;

/// Why a config may not serve `disarm`: each item names the key, the value it has, and the
/// value it needs.
pub fn disarm_refusals(config: &Config, disarm_key: &str) -> Vec<String> {
    let mut why = Vec::new();
    let json = |key: &str| -> Value {
        config
            .get_json(key)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null)
    };
    let mut all = endpoints(config, "listen/endpoints");
    all.extend(endpoints(config, "connect/endpoints"));
    if all.is_empty() {
        why.push("no listen or connect endpoint: nothing could authenticate a client".into());
    }
    for e in all.iter().filter(|e| !e.starts_with("tls/")) {
        why.push(format!(
            "endpoint {e:?} is not tls/…: a peer on it is not authenticated"
        ));
    }
    let protocols = json("transport/link/protocols");
    if protocols != serde_json::json!(["tls"]) {
        why.push(format!(
            "transport/link/protocols is {protocols}, needs [\"tls\"] (no other transport)"
        ));
    }
    if json("transport/link/tls/enable_mtls") != Value::Bool(true) {
        why.push(format!(
            "transport/link/tls/enable_mtls is {}, needs true (the client's certificate is \
             what the access rules name)",
            json("transport/link/tls/enable_mtls")
        ));
    }
    if !json("transport/link/tls/root_ca_certificate").is_string() {
        why.push(
            "transport/link/tls/root_ca_certificate is not set: no CA to check a client against"
                .into(),
        );
    }
    let acl = json("access_control");
    if acl.get("enabled") != Some(&Value::Bool(true)) {
        why.push("access_control/enabled is not true".into());
    }
    let default = acl
        .get("default_permission")
        .cloned()
        .unwrap_or(Value::Null);
    if default != Value::String("deny".into()) {
        why.push(format!(
            "access_control/default_permission is {default}, needs \"deny\""
        ));
    }
    let may_ask = subjects_allowed(&acl, "ingress", "query", disarm_key);
    if may_ask.is_empty() {
        why.push(format!(
            "no access_control policy allows ingress `query` on {disarm_key} to a subject named \
             by cert_common_names"
        ));
    } else {
        let may_hear = subjects_allowed(&acl, "egress", "reply", disarm_key);
        if !may_ask.iter().any(|s| may_hear.contains(s)) {
            why.push(format!(
                "no access_control policy allows egress `reply` on {disarm_key} to {may_ask:?}, \
                 which may query it: their disarm would run and its verdict never reach them"
            ));
        }
    }
    why
}

/// The certificate-named subjects (by id) to which some policy gives an `allow` rule for
/// `message` in `flow` on a key expression that meets `disarm_key`.
fn subjects_allowed(acl: &Value, flow: &str, message: &str, disarm_key: &str) -> Vec<String> {
    let Ok(disarm) = KeyExpr::new(disarm_key) else {
        return Vec::new();
    };
    let list = |v: &Value, k: &str| -> Vec<Value> {
        v.get(k)
            .and_then(Value::as_array)
            .cloned()
            .unwrap_or_default()
    };
    let has = |v: &Value, k: &str, want: &str| list(v, k).iter().any(|x| x == want);
    let allowing: Vec<String> = list(acl, "rules")
        .iter()
        .filter(|r| r.get("permission") == Some(&Value::String("allow".into())))
        .filter(|r| has(r, "flows", flow) && has(r, "messages", message))
        .filter(|r| {
            list(r, "key_exprs").iter().any(|k| {
                k.as_str()
                    .and_then(|k| KeyExpr::new(k.to_owned()).ok())
                    .is_some_and(|k| k.intersects(&disarm))
            })
        })
        .filter_map(|r| r.get("id").and_then(Value::as_str).map(str::to_owned))
        .collect();
    let named: Vec<String> = list(acl, "subjects")
        .iter()
        .filter(|s| !list(s, "cert_common_names").is_empty())
        .filter_map(|s| s.get("id").and_then(Value::as_str).map(str::to_owned))
        .collect();
    let mut out: Vec<String> = list(acl, "policies")
        .iter()
        .filter(|p| {
            list(p, "rules")
                .iter()
                .any(|r| r.as_str().is_some_and(|r| allowing.iter().any(|a| a == r)))
        })
        .flat_map(|p| list(p, "subjects"))
        .filter_map(|s| s.as_str().map(str::to_owned))
        .filter(|s| named.contains(s))
        .collect();
    out.sort();
    out.dedup();
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use balance_foxglove::fleet_session::{self as session, Role, SessionArgs};

    const KEY: &str = "balanced/r1/disarm";

    fn config(json5: &str) -> Config {
        Config::from_json5(json5).unwrap()
    }

    const GOOD: &str = r#"{ mode: "peer", listen: { endpoints: ["tls/127.0.0.1:7511"] },
      scouting: { multicast: { enabled: false } },
      transport: { link: { protocols: ["tls"], tls: { root_ca_certificate: "ca.pem",
        listen_private_key: "r.key", listen_certificate: "r.pem", enable_mtls: true } } },
      access_control: { enabled: true, default_permission: "deny",
        rules: [ { id: "disarm-in", permission: "allow", flows: ["ingress"],
                   key_exprs: ["balanced/*/disarm"], messages: ["query"] },
                 { id: "disarm-out", permission: "allow", flows: ["egress"],
                   key_exprs: ["balanced/*/disarm"], messages: ["reply"] } ],
        subjects: [ { id: "desk", cert_common_names: ["desk-ok"] },
                    { id: "viewer", cert_common_names: ["desk-bad"] } ],
        policies: [ { id: "p", rules: ["disarm-in"], subjects: ["desk"] },
                    { id: "q", rules: ["disarm-out"], subjects: ["desk"] } ] } }"#;

    #[test]
    fn mutual_tls_with_a_named_subject_may_disarm() {
        assert_eq!(disarm_refusals(&config(GOOD), KEY), Vec::<String>::new());
    }

    /// The shipped config/zenoh/*.json5, as the bridge and the desk tools load them.
    fn shipped(name: &str, role: Role) -> Config {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/zenoh")
            .join(name);
        let args = SessionArgs {
            zenoh_config: Some(path),
            ..SessionArgs::default()
        };
        session::config(&args, role).unwrap_or_else(|e| panic!("{name}: {e}"))
    }

    #[test]
    fn the_shipped_robot_config_may_disarm_and_the_desk_config_sends_its_certificate() {
        let robot = shipped("robot-tls.json5", Role::Bridge);
        assert_eq!(disarm_refusals(&robot, KEY), Vec::<String>::new());
        let desk = shipped("desk-tls.json5", Role::Desk);
        assert_eq!(desk.get_json("mode").unwrap(), "\"client\"");
        assert_eq!(
            desk.get_json("transport/link/tls/enable_mtls").unwrap(),
            "true"
        );
        assert!(endpoints(&desk, "connect/endpoints")
            .iter()
            .all(|e| e.starts_with("tls/")));
        // The robot's listen endpoint given on the command line replaces the file's: a
        // tcp/ one there undoes the guard, and is named.
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/zenoh/robot-tls.json5");
        let args = SessionArgs {
            listen: vec!["tcp/127.0.0.1:7447".into()],
            zenoh_config: Some(path),
            ..SessionArgs::default()
        };
        let why = disarm_refusals(&session::config(&args, Role::Bridge).unwrap(), KEY);
        assert!(
            why.iter().any(|w| w.contains("tcp/127.0.0.1:7447")),
            "{why:?}"
        );
    }

    #[test]
    fn each_missing_guard_is_named() {
        // Each case is GOOD with one text replaced by another, and what the refusal names.
        let cases = [
            ("tls/127", "tcp/127", "is not tls/"),
            (
                "protocols: [\"tls\"]",
                "protocols: [\"tls\", \"tcp\"]",
                "protocols",
            ),
            ("enable_mtls: true", "enable_mtls: false", "enable_mtls"),
            (
                "default_permission: \"deny\"",
                "default_permission: \"allow\"",
                "default_permission",
            ),
            (
                "enabled: true, default",
                "enabled: false, default",
                "access_control/enabled",
            ),
            (
                "balanced/*/disarm",
                "balanced/*/status",
                "no access_control policy",
            ),
            (
                "cert_common_names: [\"desk-ok\"]",
                "interfaces: [\"lo\"]",
                "no access_control policy",
            ),
            ("\"query\"", "\"put\"", "no access_control policy"),
            // The query would reach the queryable and disarm, and the verdict never leave:
            // the desk would be told "no reply" about a robot it had just disarmed.
            (
                "messages: [\"reply\"]",
                "messages: [\"put\"]",
                "egress `reply`",
            ),
            (
                "rules: [\"disarm-out\"], subjects: [\"desk\"]",
                "rules: [\"disarm-out\"], subjects: [\"viewer\"]",
                "egress `reply`",
            ),
        ];
        for (from, to, expected) in cases {
            let why = disarm_refusals(&config(&GOOD.replace(from, to)), KEY);
            assert!(
                why.iter().any(|w| w.contains(expected)),
                "{expected}: {why:?}"
            );
        }
    }
}
