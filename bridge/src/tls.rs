//! Mutual TLS between the robot and the far side: each end presents a certificate signed by
//! the fleet's CA and checks the other's, so that only the fleet's machines connect, and each
//! knows the other's identity (the certificate's common name) for access control
//! ([`crate::access`]).

use std::path::{Path, PathBuf};

use clap::Args;
use zenoh::Config;

/// The fleet's certificates; all three or none.
#[derive(Debug, Clone, Default, PartialEq, Args)]
pub struct TlsOptions {
    /// The fleet's CA certificate (PEM): with --tls-cert and --tls-key, every link of the
    /// session is mutual TLS (`tls/HOST:PORT` endpoints) and only peers holding a certificate
    /// signed by this CA connect.
    #[arg(long, requires_all = ["tls_cert", "tls_key"])]
    pub tls_ca: Option<PathBuf>,
    /// This machine's certificate (PEM), signed by the fleet's CA. Its common name is its
    /// identity: the robot's must be the robot's name (--robot).
    #[arg(long, requires_all = ["tls_ca", "tls_key"])]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM).
    #[arg(long, requires_all = ["tls_ca", "tls_cert"])]
    pub tls_key: Option<PathBuf>,
}

impl TlsOptions {
    /// Whether the session is to be mutual TLS.
    pub fn enabled(&self) -> bool {
        self.tls_ca.is_some()
    }

    /// Sets Zenoh's TLS transport to mutual TLS with these files, both as a listener and as a
    /// connector; a file that cannot be read, or does not hold PEM, is named.
    pub fn apply(&self, config: &mut Config) -> Result<(), String> {
        let (Some(ca), Some(cert), Some(key)) = (&self.tls_ca, &self.tls_cert, &self.tls_key) else {
            return match self.enabled() || self.tls_cert.is_some() || self.tls_key.is_some() {
                true => Err("--tls-ca, --tls-cert and --tls-key go together".to_owned()),
                false => Ok(()),
            };
        };
        let mut set = |key: &str, value: serde_json::Value| {
            config
                .insert_json5(&format!("transport/link/tls/{key}"), &value.to_string())
                .map_err(|e| format!("TLS setting {key}: {e}"))
        };
        for (option, path, what) in [
            ("--tls-ca", ca, "CERTIFICATE"),
            ("--tls-cert", cert, "CERTIFICATE"),
            ("--tls-key", key, "PRIVATE KEY"),
        ] {
            check_pem(option, path, what)?;
        }
        let path = |p: &Path| serde_json::Value::from(p.display().to_string());
        set("root_ca_certificate", path(ca))?;
        set("listen_certificate", path(cert))?;
        set("listen_private_key", path(key))?;
        set("connect_certificate", path(cert))?;
        set("connect_private_key", path(key))?;
        set("enable_mtls", true.into())?;
        // The far end's certificate must name the host or address connected to.
        set("verify_name_on_connect", true.into())?;
        // TLS links only, both ways: no plain TCP link opened to a peer's gossiped address,
        // nor accepted.
        config
            .insert_json5("transport/link/protocols", r#"["tls"]"#)
            .map_err(|e| format!("TLS links only: {e}"))?;
        Ok(())
    }
}

/// Checks that `path` holds a PEM block of `what` (`CERTIFICATE`, or a `PRIVATE KEY` of any
/// kind), so that a wrong or swapped file is named before Zenoh's own, vaguer, error.
fn check_pem(option: &str, path: &Path, what: &str) -> Result<(), String> {
    // Certificates and keys are a few KB; a bound keeps a wrong path (a disk image) cheap.
    const MAX_PEM_BYTES: u64 = 1 << 20;
    let named = |detail: String| format!("{option} {}: {detail}", path.display());
    let size = std::fs::metadata(path).map_err(|e| named(e.to_string()))?.len();
    if size > MAX_PEM_BYTES {
        return Err(named(format!(
            "{size} bytes; a PEM file of at most {MAX_PEM_BYTES} was expected"
        )));
    }
    let text = common::input_file::read_to_string(path).map_err(|e| named(e.to_string()))?;
    let holds = text.lines().any(|line| {
        line.strip_prefix("-----BEGIN ")
            .and_then(|rest| rest.strip_suffix("-----"))
            .is_some_and(|label| label.ends_with(what))
    });
    match holds {
        true => Ok(()),
        false => Err(named(format!("no PEM `-----BEGIN ...{what}-----` block"))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str, text: &str) -> PathBuf {
        let path = std::env::temp_dir().join(format!("bridge-tls-{}-{name}", std::process::id()));
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn the_three_files_are_checked_and_set_for_both_directions() {
        let cert = scratch(
            "cert.pem",
            "-----BEGIN CERTIFICATE-----\nMII\n-----END CERTIFICATE-----\n",
        );
        let key = scratch(
            "key.pem",
            "-----BEGIN PRIVATE KEY-----\nMII\n-----END PRIVATE KEY-----\n",
        );
        let tls = TlsOptions {
            tls_ca: Some(cert.clone()),
            tls_cert: Some(cert.clone()),
            tls_key: Some(key.clone()),
        };
        let mut config = Config::default();
        tls.apply(&mut config).unwrap();
        let get = |k: &str| config.get_json(&format!("transport/link/tls/{k}")).unwrap();
        assert_eq!(get("enable_mtls"), "true");
        assert_eq!(
            get("connect_private_key"),
            format!("{:?}", key.display().to_string())
        );
        assert_eq!(
            get("listen_certificate"),
            format!("{:?}", cert.display().to_string())
        );

        // A key given as the certificate, and a missing file, are named.
        let swapped = TlsOptions {
            tls_cert: Some(key.clone()),
            ..tls.clone()
        };
        let e = swapped.apply(&mut Config::default()).unwrap_err();
        assert!(
            e.starts_with(&format!("--tls-cert {}", key.display())) && e.contains("CERTIFICATE"),
            "{e}"
        );
        let missing = TlsOptions {
            tls_ca: Some("/nonexistent/ca.pem".into()),
            ..tls
        };
        let e = missing.apply(&mut Config::default()).unwrap_err();
        assert!(e.starts_with("--tls-ca /nonexistent/ca.pem: "), "{e}");
        for file in [cert, key] {
            std::fs::remove_file(file).unwrap();
        }
    }
}
