//! The Zenoh options of both ends of the bridge, declared once, and the session they open.

use std::path::PathBuf;

use clap::Args;
use zenoh::{Config, Session, Wait};

use crate::access::{self, Side};
use crate::exposure::{beyond_loopback, setting};
use crate::tls::TlsOptions;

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
    /// An endpoint to connect to, `tcp/HOST:PORT`, or `tls/HOST:PORT` with --tls-ca
    /// (repeatable): the other machine, or a router.
    #[arg(long)]
    pub connect: Vec<String>,
    /// An endpoint to listen on, `tcp/HOST:PORT` or `tls/HOST:PORT` (repeatable); without one,
    /// a peer listens on loopback only, at a port of the system's choosing (`tls/` with
    /// --tls-ca).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Find peers by multicast scouting on the LAN, and answer theirs. Off by default: any
    /// machine of the LAN would find the bridge.
    #[arg(long)]
    pub multicast: bool,
    /// Open the session although it reaches beyond this machine without mutual TLS (a `tcp/`
    /// endpoint off loopback, or multicast scouting without --tls-ca): anyone who reaches it
    /// reads every message and may put on any key. For a network only the robot's own
    /// machines reach.
    #[arg(long)]
    pub insecure: bool,
    /// Seconds a link may take nothing while its queue is full before Zenoh closes it (its
    /// `wait_before_close`, 5 s by default): a subscriber that stalls then holds up the
    /// others, and the robot's readings and predictions behind it, this long at most. The
    /// queue holds megabytes first, so a healthy but slow link is not cut by it.
    #[arg(long, default_value_t = 0.05)]
    pub stall_timeout: f64,
    #[command(flatten)]
    pub tls: TlsOptions,
}

/// Where a peer listens when no --listen is given: this machine only.
const LOOPBACK_LISTEN: &str = "tcp/127.0.0.1:0";
/// The same, with mutual TLS.
const LOOPBACK_LISTEN_TLS: &str = "tls/127.0.0.1:0";
/// The longest message Zenoh reassembles for this end (its default is 1 GiB, which a peer
/// could make it allocate); the bridge's messages are a few KB, and the far side refuses
/// those above `admission::MAX_MESSAGE_BYTES` before parsing them.
const MAX_ZENOH_MESSAGE_BYTES: usize = 1 << 20;

impl ZenohOptions {
    /// The Zenoh configuration these options make for `side`; every error names the option.
    pub fn config(&self, side: Side) -> Result<Config, String> {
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
        if self.tls.enabled() {
            let plain = |endpoints: &[String]| endpoints.iter().find(|e| !e.starts_with("tls/")).cloned();
            for (option, endpoints) in [("--connect", &self.connect), ("--listen", &self.listen)] {
                if let Some(endpoint) = plain(endpoints) {
                    return Err(format!(
                        "{option} {endpoint}: with --tls-ca every link is TLS; a `tls/HOST:PORT` endpoint was expected"
                    ));
                }
            }
        }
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
        let stall = common::error::positive_seconds("stall-timeout", self.stall_timeout)?;
        set(
            "transport/link/tx/queue/congestion_control/block/wait_before_close",
            stall.as_micros().to_string(),
            "--stall-timeout",
        )?;
        self.tls.apply(&mut config)?;
        // With mutual TLS each peer has a name, and the robot's keys get a policy; a file's
        // own access control stays.
        if self.tls.enabled() && setting(&config, "access_control/enabled") != true {
            config
                .insert_json5("access_control", &access::policy(&self.robot, side).to_string())
                .map_err(|e| format!("the access control of --robot {:?}: {e}", self.robot))?;
        }
        let exposed = beyond_loopback(&config, &self.mode);
        if !exposed.is_empty() && !self.insecure {
            return Err(format!(
                "refusing to open a Zenoh session that {} without mutual TLS: anyone who reaches it reads every message and may put on any key; give --tls-ca, --tls-cert and --tls-key with `tls/` endpoints, or --insecure on a network only the robot's own machines reach (docs/bridge.md)",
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
            let loopback = match self.tls.enabled() {
                true => LOOPBACK_LISTEN_TLS,
                false => LOOPBACK_LISTEN,
            };
            Some(vec![loopback.to_owned()])
        } else {
            None
        }
    }

    /// Whether this end scouts by multicast: --multicast, else off without a configuration
    /// file (the secure default); `None` leaves it to the file.
    fn multicast_setting(&self) -> Option<bool> {
        (self.multicast || self.zenoh_config.is_none()).then_some(self.multicast)
    }

    /// Opens the session for `side` (it listens and connects in the background; a peer that
    /// is not there yet is connected to when it comes).
    pub fn open(&self, side: Side) -> Result<Session, String> {
        let config = self.config(side)?;
        crate::traces::install();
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
        if self.tls.enabled() {
            parts.push("mutual TLS with access control".into());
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
            stall_timeout: 0.05,
            ..ZenohOptions::default()
        }
    }

    #[test]
    fn bad_options_are_refused_by_name() {
        let with = |edit: fn(&mut ZenohOptions)| {
            let mut o = options();
            edit(&mut o);
            o.config(Side::Far).err().unwrap_or_default()
        };
        assert!(options().config(Side::Far).is_ok());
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
            let refusal = o.config(Side::Far).err().unwrap_or_default();
            o.insecure = true;
            assert!(o.config(Side::Far).is_ok(), "{refusal}");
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
        let e = from_file.config(Side::Far).err().unwrap_or_default();
        assert!(
            e.contains("listens on tcp/[::]") && e.contains("scouts by multicast"),
            "{e}"
        );
        std::fs::remove_file(&file).unwrap();
        // On loopback, nothing to refuse.
        let mut here = options();
        here.listen = vec!["tcp/127.0.0.1:7447".into()];
        here.connect = vec!["tcp/[::1]:7448".into()];
        assert!(here.config(Side::Far).is_ok());
    }

    #[test]
    fn with_mutual_tls_the_session_reaches_out_over_tls_only_under_access_control() {
        let dir = std::env::temp_dir().join(format!("bridge-session-tls-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let pem = |name: &str, label: &str| {
            let path = dir.join(name);
            std::fs::write(
                &path,
                format!("-----BEGIN {label}-----\nMII\n-----END {label}-----\n"),
            )
            .unwrap();
            Some(path)
        };
        let mut o = options();
        o.tls = TlsOptions {
            tls_ca: pem("ca.pem", "CERTIFICATE"),
            tls_cert: pem("cert.pem", "CERTIFICATE"),
            tls_key: pem("key.pem", "PRIVATE KEY"),
        };
        let get = |config: &Config, key: &str| config.get_json(key).unwrap();
        // Loopback by default, over TLS.
        let config = o.config(Side::Robot).unwrap();
        assert_eq!(get(&config, "listen/endpoints"), r#"["tls/127.0.0.1:0"]"#);
        assert_eq!(get(&config, "access_control/default_permission"), r#""deny""#);
        // Beyond loopback over TLS, and scouting, take no --insecure.
        o.listen = vec!["tls/0.0.0.0:7447".into()];
        o.connect = vec!["tls/10.0.0.2:7447".into()];
        o.multicast = true;
        let config = o.config(Side::Far).unwrap();
        let policy: serde_json::Value = serde_json::from_str(&get(&config, "access_control")).unwrap();
        assert_eq!(policy["subjects"][0]["cert_common_names"][0], "anymal-1");
        assert!(o.describe().contains("mutual TLS with access control"));
        // A plain TCP endpoint is refused by name.
        o.connect = vec!["tcp/10.0.0.2:7447".into()];
        let e = o.config(Side::Far).unwrap_err();
        assert!(
            e.starts_with("--connect tcp/10.0.0.2:7447: with --tls-ca every link is TLS"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_client_with_nothing_at_its_endpoint_is_told_how_to_wait_for_it() {
        // Port 9 (discard) has no listener on a test machine.
        let client = ZenohOptions {
            mode: "client".into(),
            connect: vec!["tcp/127.0.0.1:9".into()],
            ..options()
        };
        let e = client.open(Side::Far).err().unwrap_or_default();
        assert!(
            e.contains("client mode, connecting to tcp/127.0.0.1:9")
                && e.contains("`connect: { timeout_ms: -1 }`"),
            "{e}"
        );
    }
}
