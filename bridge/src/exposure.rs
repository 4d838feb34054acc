//! What a bridge's Zenoh session reaches beyond this machine without mutual TLS: `tcp/`
//! endpoints off loopback, and multicast scouting. Anyone who reaches such an endpoint reads
//! every message and may put on any key: a session that reaches further is opened only when
//! `--insecure` says so (docs/bridge.md). With mutual TLS, a `tls/` endpoint admits only the
//! fleet's certificates, and scouting hands out only such endpoints.

use std::net::IpAddr;

use zenoh::Config;

/// What `config`, in `mode`, reaches beyond loopback without mutual TLS, each named (`listens
/// on tcp/0.0.0.0:7447`); empty when it stays on this machine or is authenticated.
pub fn beyond_loopback(config: &Config, mode: &str) -> Vec<String> {
    let mtls = mutual_tls(config);
    let mut found = Vec::new();
    for (key, what) in [
        ("listen/endpoints", "listens on"),
        ("connect/endpoints", "connects to"),
    ] {
        let value = setting(config, key);
        // Zenoh's own defaults give endpoints per mode: only this mode's apply.
        let endpoints = match value.get(mode) {
            Some(for_mode) => for_mode.clone(),
            None if value.is_object() => serde_json::Value::Null,
            None => value,
        };
        for endpoint in endpoints
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|e| e.as_str())
        {
            let authenticated = mtls && endpoint.starts_with("tls/");
            if !is_loopback(endpoint) && !authenticated {
                found.push(format!("{what} {endpoint}"));
            }
        }
    }
    if !mtls && setting(config, "scouting/multicast/enabled") != false {
        found.push("scouts by multicast on the LAN".to_owned());
    }
    found
}

/// Whether the TLS links are mutual, with a CA to check the peer's certificate.
fn mutual_tls(config: &Config) -> bool {
    setting(config, "transport/link/tls/enable_mtls") == true
        && setting(config, "transport/link/tls/root_ca_certificate").is_string()
}

/// A setting as JSON; `null` when Zenoh has none.
pub fn setting(config: &Config, key: &str) -> serde_json::Value {
    config
        .get_json(key)
        .ok()
        .and_then(|json| serde_json::from_str(&json).ok())
        .unwrap_or(serde_json::Value::Null)
}

/// Whether an endpoint (`tcp/HOST:PORT`, with Zenoh's optional `?metadata` or `#config`)
/// names this machine only.
fn is_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, address)| address);
    let address = address.split(['?', '#']).next().unwrap_or_default();
    let host = match address.strip_prefix('[') {
        Some(bracketed) => bracketed.split(']').next().unwrap_or_default(),
        None => address.rsplit_once(':').map_or(address, |(host, _)| host),
    };
    host == "localhost" || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_loopback_stays_on_this_machine() {
        for here in [
            "tcp/127.0.0.1:7447",
            "tcp/127.1.2.3:0",
            "tcp/[::1]:7447",
            "tcp/localhost:7447",
            "tcp/127.0.0.1:7447#iface=lo",
        ] {
            assert!(is_loopback(here), "{here}");
        }
        for away in [
            "tcp/0.0.0.0:7447",
            "tcp/[::]:0",
            "tcp/192.168.1.10:7447",
            "tcp/robot.local:7447",
            "tcp/10.0.0.1:7447?prio=1",
        ] {
            assert!(!is_loopback(away), "{away}");
        }
    }

    #[test]
    fn zenohs_defaults_listen_everywhere_and_scout_and_are_named() {
        let defaults = Config::default();
        let found = beyond_loopback(&defaults, "peer");
        assert!(
            found.iter().any(|f| f.starts_with("listens on tcp/[::]")),
            "{found:?}"
        );
        assert!(
            found.contains(&"scouts by multicast on the LAN".to_owned()),
            "{found:?}"
        );
        // A router's default endpoint is not a peer's.
        assert!(!found.iter().any(|f| f.contains(":7447")), "{found:?}");
    }
}
