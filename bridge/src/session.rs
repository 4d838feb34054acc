//! The Zenoh options of both ends of the bridge, declared once, and the session they open.

use std::path::PathBuf;

use clap::Args;
use zenoh::{Config, Session, Wait};

use crate::exposure::beyond_loopback;

/// How this end joins the Zenoh network.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct ZenohOptions {
    /// The robot's name: the key expressions are `terrain/<robot>/predictions` and `.../health`.
    #[arg(long, default_value = "robot")]
    pub robot: String,
    /// A Zenoh configuration file (JSON5, Zenoh's own format); the options below apply on top,
    /// and its listen endpoints and scouting are taken as they are.
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Zenoh mode: peer (the default; peers connect to each other's endpoints) or client
    /// (through a router given by --connect).
    #[arg(long, default_value = "peer")]
    pub mode: String,
    /// An endpoint to connect to, `tcp/HOST:PORT` (repeatable): the other machine, or a router.
    #[arg(long)]
    pub connect: Vec<String>,
    /// An endpoint to listen on, `tcp/HOST:PORT` (repeatable); without one, a peer listens on
    /// loopback only, at a port of the system's choosing.
    #[arg(long)]
    pub listen: Vec<String>,
    /// Find peers by multicast scouting on the LAN, and answer theirs. Off by default: any
    /// machine of the LAN would find the bridge.
    #[arg(long)]
    pub multicast: bool,
    /// Open the session although it reaches beyond this machine (an endpoint off loopback, or
    /// multicast scouting): the transport has no TLS or authentication, so anyone who reaches
    /// it reads every message and may put on any key. For a network only the robot's own
    /// machines reach.
    #[arg(long)]
    pub insecure: bool,
}

/// Where a peer listens when no --listen is given: this machine only.
const LOOPBACK_LISTEN: &str = "tcp/127.0.0.1:0";
/// The longest message Zenoh reassembles for this end (its default is 1 GiB, which a peer
/// could make it allocate); the bridge's messages are a few KB, and the far side refuses
/// those above `admission::MAX_MESSAGE_BYTES` before parsing them.
const MAX_ZENOH_MESSAGE_BYTES: usize = 1 << 20;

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
        if let Some(listen) = self.listen_endpoints() {
            set("listen/endpoints", json(&listen), "--listen")?;
        }
        if let Some(multicast) = self.multicast_setting() {
            set("scouting/multicast/enabled", multicast.to_string(), "--multicast")?;
        }
        set(
            "transport/link/rx/max_message_size",
            MAX_ZENOH_MESSAGE_BYTES.to_string(),
            "the message size bound",
        )?;
        let exposed = beyond_loopback(&config, &self.mode);
        if !exposed.is_empty() && !self.insecure {
            return Err(format!(
                "refusing to open a Zenoh session that {}: the bridge's transport has no TLS or authentication, so anyone who reaches it reads every message and may put on any key; give --insecure to do so on a network only the robot's own machines reach (docs/bridge.md)",
                exposed.join(", ")
            ));
        }
        Ok(config)
    }

    /// Where this end listens: --listen, else loopback for a peer without a configuration
    /// file (the secure default); `None` leaves it to the file, or a client to listen nowhere.
    fn listen_endpoints(&self) -> Option<Vec<String>> {
        if !self.listen.is_empty() {
            Some(self.listen.clone())
        } else if self.zenoh_config.is_none() && self.mode != "client" {
            Some(vec![LOOPBACK_LISTEN.to_owned()])
        } else {
            None
        }
    }

    /// Whether this end scouts by multicast: --multicast, else off without a configuration
    /// file (the secure default); `None` leaves it to the file.
    fn multicast_setting(&self) -> Option<bool> {
        (self.multicast || self.zenoh_config.is_none()).then_some(self.multicast)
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
        if let Some(listen) = self.listen_endpoints() {
            parts.push(format!("listening on {}", listen.join(", ")));
        }
        match self.multicast_setting() {
            Some(true) => parts.push("multicast scouting".into()),
            Some(false) => parts.push("no multicast scouting".into()),
            None => {}
        }
        if self.insecure {
            parts.push("insecure: reachable beyond this machine without TLS".into());
        }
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
    fn a_session_beyond_this_machine_needs_insecure() {
        let refused = |edit: fn(&mut ZenohOptions)| {
            let mut o = options();
            edit(&mut o);
            let refusal = o.config().err().unwrap_or_default();
            o.insecure = true;
            assert!(o.config().is_ok(), "{refusal}");
            refusal
        };
        let e = refused(|o| o.listen = vec!["tcp/0.0.0.0:7447".into()]);
        assert!(
            e.contains("listens on tcp/0.0.0.0:7447") && e.contains("--insecure"),
            "{e}"
        );
        let e = refused(|o| o.connect = vec!["tcp/192.168.1.10:7447".into()]);
        assert!(e.contains("connects to tcp/192.168.1.10:7447"), "{e}");
        let e = refused(|o| o.multicast = true);
        assert!(e.contains("scouts by multicast"), "{e}");
        // A configuration file is taken as it is: one that says nothing of listening or
        // scouting gets Zenoh's defaults, all interfaces and multicast.
        let file = std::env::temp_dir().join(format!("bridge-session-{}.json5", std::process::id()));
        std::fs::write(&file, "{ mode: \"peer\" }").unwrap();
        let mut from_file = options();
        from_file.zenoh_config = Some(file.clone());
        let e = from_file.config().err().unwrap_or_default();
        assert!(
            e.contains("listens on tcp/[::]") && e.contains("scouts by multicast"),
            "{e}"
        );
        std::fs::remove_file(&file).unwrap();
        // On loopback, nothing to refuse.
        let mut here = options();
        here.listen = vec!["tcp/127.0.0.1:7447".into()];
        here.connect = vec!["tcp/[::1]:7448".into()];
        assert!(here.config().is_ok());
    }

    #[test]
    fn a_client_with_nothing_at_its_endpoint_is_told_how_to_wait_for_it() {
        // Port 9 (discard) has no listener on a test machine.
        let client = ZenohOptions {
            mode: "client".into(),
            connect: vec!["tcp/127.0.0.1:9".into()],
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
