//! What the bridge puts on Zenoh: JSON, so that any Zenoh subscriber reads it.

use recorder::log::LoggedPrediction;
use serde::{Deserialize, Serialize};

/// `terrain/<robot>/predictions`: one [`BridgedPrediction`] per message.
pub fn predictions_key(robot: &str) -> String {
    format!("terrain/{robot}/predictions")
}

/// `terrain/<robot>/health`: one [`Health`] per second, and a last one when the bridge stops.
pub fn health_key(robot: &str) -> String {
    format!("terrain/{robot}/health")
}

/// Refuses a robot name that is not one chunk of a key expression.
pub fn check_robot(robot: &str) -> Result<(), String> {
    let bad = robot.is_empty() || robot.contains(['/', '*', '$', '?', '#', ' ']);
    if bad {
        return Err(format!(
            "--robot {robot:?}: expected one key-expression chunk (letters, digits, '-', '_'; no '/', '*', '$', '?', '#' or space)"
        ));
    }
    Ok(())
}

/// A prediction as the recorder logs it, with what the far side needs for the hop's latency.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgedPrediction {
    /// The recorder's log line; its `end_to_end_us` is measured when the bridge took the
    /// prediction from shared memory.
    #[serde(flatten)]
    pub logged: LoggedPrediction,
    /// When the classifier sent the prediction (monotonic clock of the robot, ns).
    pub classifier_publish_ns: u64,
    /// When the bridge took it from shared memory (the same clock).
    pub bridge_receive_ns: u64,
    /// Models with a Modality Attention Layer: each modality's mean weight over the window.
    pub modality_weights: Vec<f32>,
}

/// The bridge's counts since it started.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Health {
    /// Seconds since the bridge started.
    pub uptime_s: u64,
    /// Predictions taken from shared memory.
    pub received: u64,
    /// Predictions put on Zenoh.
    pub forwarded: u64,
    /// Predictions dropped because Zenoh could not keep up (the queue was full).
    pub dropped: u64,
    /// Whether a classifier is connected to the predictions service.
    pub classifier_connected: bool,
    /// The last message of a bridge that stops: nothing follows it.
    pub last: bool,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_expressions_name_the_robot_and_bad_names_are_refused() {
        assert_eq!(predictions_key("anymal-1"), "terrain/anymal-1/predictions");
        assert_eq!(health_key("anymal-1"), "terrain/anymal-1/health");
        assert!(check_robot("anymal_1").is_ok());
        for bad in ["", "a/b", "a*", "$x", "a b", "a?"] {
            assert!(
                check_robot(bad).unwrap_err().contains("one key-expression chunk"),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn a_prediction_reads_back_as_the_recorders_log_line_with_the_bridges_fields() {
        let line = r#"{"publisher_run":1,"classifier_run":2,"stream":3,"window":4,"first_sample":5,"last_sample":164,"class":"sand","true_class":"sand","true_contact":7,"probabilities":[0.25,0.75],"end_to_end_us":480.5,"inference_us":300.25}"#;
        let logged: LoggedPrediction = serde_json::from_str(line).unwrap();
        let bridged = BridgedPrediction {
            logged: logged.clone(),
            classifier_publish_ns: 10,
            bridge_receive_ns: 11,
            modality_weights: vec![0.5, 0.5],
        };
        let json = serde_json::to_string(&bridged).unwrap();
        // Flat: a subscriber reads the recorder's fields at the top level.
        let value: serde_json::Value = serde_json::from_str(&json).unwrap();
        assert_eq!(
            (value["class"].as_str(), value["window"].as_u64()),
            (Some("sand"), Some(4))
        );
        assert_eq!(value["classifier_publish_ns"], 10);
        let back: BridgedPrediction = serde_json::from_str(&json).unwrap();
        assert_eq!(back, bridged);
        assert_eq!(back.logged, logged);
    }
}
