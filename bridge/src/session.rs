//! The Zenoh options of both ends of the bridge, declared once, and the session they open.

use std::path::PathBuf;

use clap::Args;
use zenoh::{Config, Session, Wait};

/// How this end joins the Zenoh network.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct ZenohOptions {
    /// The robot's name: the key expressions are `terrain/<robot>/predictions` and `.../health`.
    #[arg(long, default_value = "robot")]
    pub robot: String,
    /// A Zenoh configuration file (JSON5, Zenoh's own format); the options below apply on top.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode: peer (the default; peers find each other on the LAN) or client (through a
    /// router given by --connect).
    #[arg(long, default_value = "peer")]
    pub mode: String,
    /// An endpoint to connect to, `tcp/HOST:PORT` (repeatable): the other machine, or a router.
    #[arg(long)]
    pub connect: Vec<String>,
    /// An endpoint to listen on, `tcp/HOST:PORT` (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// No multicast scouting: only the --connect and --listen endpoints (networks without
    /// multicast, and tests that must not meet other peers).
    #[arg(long)]
    pub no_multicast: bool,
}

impl ZenohOptions {
    /// The Zenoh configuration these options make; every error names the option.
    pub fn config(&self) -> Result<Config, String> {
        crate::message::check_robot(&self.robot)?;
        let mut config = match &self.zenoh_config {
            Some(path) => {
                Config::from_file(path).map_err(|e| format!("--zenoh-config {}: {e}", path.display()))?
            }
            None => Config::default(),
        };
        let json = |values: &[String]| serde_json::to_string(values).unwrap_or_default();
        let mut set = |key: &str, value: String, option: &str| {
            config
                .insert_json5(key, &value)
                .map_err(|e| format!("{option} {value}: {e}"))
        };
        set(
            "mode",
            serde_json::Value::from(self.mode.as_str()).to_string(),
            "--mode",
        )?;
        if !self.connect.is_empty() {
            set("connect/endpoints", json(&self.connect), "--connect")?;
        }
        if !self.listen.is_empty() {
            set("listen/endpoints", json(&self.listen), "--listen")?;
        }
        if self.no_multicast {
            set("scouting/multicast/enabled", "false".into(), "--no-multicast")?;
        }
        Ok(config)
    }

    /// Opens the session (it listens and connects in the background; a peer that is not there
    /// yet is connected to when it comes).
    pub fn open(&self) -> Result<Session, String> {
        let config = self.config()?;
        zenoh::open(config).wait().map_err(|e| {
            // Zenoh's default for a client: one attempt, then fail (a peer retries by itself).
            let hint = if self.mode == "client" {
                "; a client tries --connect for connect/timeout_ms only (Zenoh's default: one attempt); `connect: { timeout_ms: -1 }` in a --zenoh-config file waits for it (docs/bridge.md)"
            } else {
                ""
            };
            format!("cannot open a Zenoh session ({}): {e}{hint}", self.describe())
        })
    }

    /// One line for the start-up message.
    pub fn describe(&self) -> String {
        let mut parts = vec![format!("{} mode", self.mode)];
        if !self.connect.is_empty() {
            parts.push(format!("connecting to {}", self.connect.join(", ")));
        }
        if !self.listen.is_empty() {
            parts.push(format!("listening on {}", self.listen.join(", ")));
        }
        parts.push(
            if self.no_multicast {
                "no multicast scouting"
            } else {
                "multicast scouting"
            }
            .into(),
        );
        parts.join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options() -> ZenohOptions {
        ZenohOptions {
            robot: "anymal-1".into(),
            mode: "peer".into(),
            ..ZenohOptions::default()
        }
    }

    #[test]
    fn bad_options_are_refused_by_name() {
        let with = |edit: fn(&mut ZenohOptions)| {
            let mut o = options();
            edit(&mut o);
            o.config().err().unwrap_or_default()
        };
        assert!(options().config().is_ok());
        assert!(with(|o| o.robot = "a/b".into()).contains("--robot \"a/b\""));
        assert!(with(|o| o.mode = "router-ish".into()).contains("--mode \"router-ish\""));
        assert!(with(|o| o.connect = vec!["nowhere".into()]).contains("--connect [\"nowhere\"]"));
        let m = with(|o| o.zenoh_config = Some("/nonexistent/zenoh.json5".into()));
        assert!(m.contains("--zenoh-config /nonexistent/zenoh.json5"), "{m}");
    }

    #[test]
    fn a_client_with_nothing_at_its_endpoint_is_told_how_to_wait_for_it() {
        // Port 9 (discard) has no listener on a test machine.
        let client = ZenohOptions {
            mode: "client".into(),
            connect: vec!["tcp/127.0.0.1:9".into()],
            no_multicast: true,
            ..options()
        };
        let e = client.open().err().unwrap_or_default();
        assert!(
            e.contains("client mode, connecting to tcp/127.0.0.1:9")
                && e.contains("`connect: { timeout_ms: -1 }`"),
            "{e}"
        );
    }
}
