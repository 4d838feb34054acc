//! Which engine computed a prediction: carried by every `Prediction` and named in the run
//! report, so that a figure is never read as another engine's.

use serde::{Deserialize, Serialize};

/// The engine a loaded model runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Engine {
    /// The native HAPTR engine of `terrain-inference`.
    Native,
    /// tract, the general ONNX runtime.
    Tract,
    /// A classical model file (DTW-KNN, ROCKET, MiniRocket), which runs in its own code.
    Classical,
}

impl Engine {
    pub const ALL: [Engine; 3] = [Engine::Native, Engine::Tract, Engine::Classical];

    pub fn name(self) -> &'static str {
        match self {
            Engine::Native => "native",
            Engine::Tract => "tract",
            Engine::Classical => "classical",
        }
    }

    /// The code a message carries (0 is left for "not said").
    pub fn code(self) -> u32 {
        self as u32 + 1
    }

    pub fn from_code(code: u32) -> Option<Engine> {
        Self::ALL.into_iter().find(|e| e.code() == code)
    }
}

impl std::fmt::Display for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip_and_zero_is_no_engine() {
        for engine in Engine::ALL {
            assert_eq!(Engine::from_code(engine.code()), Some(engine));
        }
        assert_eq!(Engine::from_code(0), None);
        assert_eq!(serde_json::to_string(&Engine::Native).unwrap(), "\"native\"");
    }
}
