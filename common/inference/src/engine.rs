//! Which engine runs a network file, as asked for.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// The engine asked for on a command line or in a configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EngineChoice {
    /// The native engine when it implements the file's architecture and agrees with tract on
    /// the load-time check, tract otherwise (saying why).
    #[default]
    Auto,
    /// The native engine, or an error naming why it cannot run the file.
    Native,
    /// tract, for every network.
    Tract,
}

impl EngineChoice {
    pub const NAMES: [&'static str; 3] = ["auto", "native", "tract"];
}

impl FromStr for EngineChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "auto" => Ok(Self::Auto),
            "native" => Ok(Self::Native),
            "tract" => Ok(Self::Tract),
            other => Err(format!(
                "unknown engine {other:?} (expected one of {})",
                Self::NAMES.join(", ")
            )),
        }
    }
}

impl fmt::Display for EngineChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(Self::NAMES[*self as usize])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn choices_parse_from_their_names_and_nothing_else() {
        for name in EngineChoice::NAMES {
            assert_eq!(name.parse::<EngineChoice>().unwrap().to_string(), name);
        }
        let err = "onnxruntime".parse::<EngineChoice>().unwrap_err();
        assert!(err.contains("auto, native, tract"), "{err}");
        let parsed: EngineChoice = serde_json::from_str("\"native\"").unwrap();
        assert_eq!(parsed, EngineChoice::Native);
    }
}
