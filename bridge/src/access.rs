//! Who may do what on `terrain/<robot>/**`, as Zenoh's access control: with mutual TLS each
//! peer's identity is the common name of its certificate ([`crate::tls`]), and
//!
//! - on the robot (`bridge forward`), any peer of the fleet may subscribe and query, and none
//!   may put: the robot's bridge takes nothing from the network;
//! - on the far side (`receive`, `republish`), only the peer whose certificate names the
//!   robot may put and reply on `terrain/<robot>/**`; the far side subscribes and queries.
//!
//! Everything else is denied, and each denial is logged by the peer's name
//! ([`crate::access_log`]).

use serde_json::{Value, json};

/// Which end of the bridge a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// `bridge forward`: speaks for the robot.
    Robot,
    /// `bridge receive` and `bridge republish`: listens to the robot.
    Far,
}

/// What a peer that speaks for the robot sends (and the far side takes in).
const SPEAKING: [&str; 5] = ["put", "delete", "reply", "declare_queryable", "liveliness_token"];
/// What a peer that listens to the robot sends (and the robot takes in).
const ASKING: [&str; 4] = [
    "declare_subscriber",
    "query",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// The `access_control` section of Zenoh's configuration for `side` of `robot`'s bridge.
pub fn policy(robot: &str, side: Side) -> Value {
    let keys = [format!("terrain/{robot}/**")];
    // Any peer of the fleet: mutual TLS admits only certificates signed by the fleet's CA.
    let fleet = json!({ "id": "fleet", "link_protocols": ["tls"] });
    let rule = |id: &str, messages: &[&str], flow: &str| {
        json!({
            "id": id,
            "messages": messages,
            "flows": [flow],
            "permission": "allow",
            "key_exprs": keys,
        })
    };
    let (rules, subjects, policies) = match side {
        Side::Robot => (
            vec![
                rule("fleet-asks", &ASKING, "ingress"),
                rule("robot-speaks", &SPEAKING, "egress"),
            ],
            vec![fleet],
            vec![json!({ "rules": ["fleet-asks", "robot-speaks"], "subjects": ["fleet"] })],
        ),
        Side::Far => (
            vec![
                rule("robot-speaks", &SPEAKING, "ingress"),
                rule("far-asks", &ASKING, "egress"),
            ],
            vec![json!({ "id": "robot", "cert_common_names": [robot] }), fleet],
            // The rest of the fleet matches a policy too, so that what it is refused is
            // logged with its name rather than only its Zenoh id.
            vec![
                json!({ "rules": ["robot-speaks", "far-asks"], "subjects": ["robot"] }),
                json!({ "rules": ["far-asks"], "subjects": ["fleet"] }),
            ],
        ),
    };
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_takes_both_policies() {
        for side in [Side::Robot, Side::Far] {
            let mut config = zenoh::Config::default();
            config
                .insert_json5("access_control", &policy("anymal-1", side).to_string())
                .unwrap();
            let back: Value = serde_json::from_str(&config.get_json("access_control").unwrap()).unwrap();
            assert_eq!(back["default_permission"], "deny", "{side:?}");
            assert_eq!(back["rules"][0]["key_exprs"][0], "terrain/anymal-1/**");
        }
    }

    #[test]
    fn on_the_far_side_only_the_robot_speaks() {
        let far = policy("anymal-1", Side::Far);
        let rules_of = |subject: &str| -> Vec<String> {
            far["policies"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|p| p["subjects"][0] == subject)
                .flat_map(|p| p["rules"].as_array().unwrap().clone())
                .map(|r| r.as_str().unwrap().to_owned())
                .collect()
        };
        assert_eq!(rules_of("robot"), ["robot-speaks", "far-asks"]);
        assert_eq!(rules_of("fleet"), ["far-asks"]);
        assert_eq!(far["subjects"][0]["cert_common_names"][0], "anymal-1");
        let robot = policy("anymal-1", Side::Robot);
        assert_eq!(robot["rules"][0]["flows"][0], "ingress");
        assert_eq!(robot["rules"][0]["messages"], json!(ASKING));
    }
}
