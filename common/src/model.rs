//! What a model file declares about itself, so that the classifier needs nothing else to run it:
//! which windows it takes, which channels in which units, which classes it names.
//!
//! The training tool writes it into the ONNX file's `metadata_props` under
//! [`ModelMetadata::KEY`], as JSON; the classifier reads it back before it opens any stream.

use serde::{Deserialize, Serialize};

pub use crate::dataset::Windowing;
use crate::dataset::{ChannelStats, DatasetInfo, Modality, check_layout};

/// The self-description every model file carries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelMetadata {
    /// Version of this description's layout; see [`ModelMetadata::FORMAT_VERSION`].
    pub format_version: u32,
    /// Architecture, for example `haptr2`.
    pub model: String,
    /// Size variant, for example `light`.
    pub variant: String,
    /// Architecture options that change the model (for HAPTR2: the Modality Attention Layer).
    pub modality_attention: bool,
    pub parameters: usize,
    pub class_names: Vec<String>,
    pub channel_names: Vec<String>,
    pub modalities: Vec<Modality>,
    pub window_length: usize,
    pub sample_rate_hz: f64,
    pub windowing: Windowing,
    /// The training set's per-channel statistics. The graph applies them itself: its input is
    /// the raw sensor values, in the units of `channel_names`.
    pub normalisation: ChannelStats,
    /// The data set the model was trained on.
    pub dataset: String,
}

impl ModelMetadata {
    /// The `metadata_props` key under which the JSON is stored.
    pub const KEY: &'static str = "terrain.model_metadata";
    pub const FORMAT_VERSION: u32 = 1;

    /// The metadata of a model of `info`'s data (normalised with `normalisation`): the data
    /// set decides the classes, channels, window and windowing; the model its own name, size
    /// and options.
    pub fn for_data(
        model: &str,
        variant: &str,
        modality_attention: bool,
        parameters: usize,
        info: &DatasetInfo,
        normalisation: &ChannelStats,
    ) -> Self {
        Self {
            format_version: Self::FORMAT_VERSION,
            model: model.to_owned(),
            variant: variant.to_owned(),
            modality_attention,
            parameters,
            class_names: info.class_names.clone(),
            channel_names: info.channel_names.clone(),
            modalities: info.modalities.clone(),
            window_length: info.window_length,
            sample_rate_hz: info.sample_rate_hz,
            windowing: info.windowing,
            normalisation: normalisation.clone(),
            dataset: info.name.clone(),
        }
    }

    pub fn channel_count(&self) -> usize {
        self.channel_names.len()
    }

    pub fn class_count(&self) -> usize {
        self.class_names.len()
    }

    /// `haptr2-light`, or `haptr2-light-nomal` without the Modality Attention Layer.
    pub fn display_name(&self) -> String {
        let mut name = format!("{}-{}", self.model, self.variant);
        if self.model.starts_with("haptr2") && !self.modality_attention {
            name.push_str("-nomal");
        }
        name
    }

    /// Checks that the fields agree with each other (a hand-edited or foreign file may not).
    pub fn validate(&self) -> Result<(), String> {
        if self.format_version != Self::FORMAT_VERSION {
            return Err(format!(
                "model metadata format version {} (this build reads version {})",
                self.format_version,
                Self::FORMAT_VERSION
            ));
        }
        let channels = self.channel_count();
        check_layout(
            channels,
            self.class_count(),
            self.window_length,
            &self.modalities,
            self.sample_rate_hz,
        )?;
        // What one message carries: the classifier's predictions and the publisher's readings.
        use crate::messages::{MAX_CHANNELS, MAX_CLASSES, MAX_MODALITIES};
        if channels > MAX_CHANNELS
            || self.class_count() > MAX_CLASSES
            || self.modalities.len() > MAX_MODALITIES
        {
            return Err(format!(
                "{channels} channels, {} classes and {} modalities (a reading carries at most {MAX_CHANNELS} channels, a prediction {MAX_CLASSES} classes and {MAX_MODALITIES} modality weights)",
                self.class_count(),
                self.modalities.len()
            ));
        }
        if let Windowing::Sliding { hop } = self.windowing {
            crate::segmentation::SlidingWindowerConfig {
                channels,
                window_length: self.window_length,
                hop,
            }
            .validate()
            .map_err(|e| format!("segmentation: {e}"))?;
        }
        self.normalisation.check(&self.channel_names)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn example() -> ModelMetadata {
        ModelMetadata {
            format_version: ModelMetadata::FORMAT_VERSION,
            model: "haptr2".into(),
            variant: "light".into(),
            modality_attention: true,
            parameters: 13_268,
            class_names: vec!["a".into(), "b".into()],
            channel_names: vec!["fz".into(), "tz".into()],
            modalities: vec![Modality::new("force", 0..1), Modality::new("torque", 1..2)],
            window_length: 160,
            sample_rate_hz: 400.0,
            windowing: Windowing::Contact,
            normalisation: ChannelStats {
                mean: vec![0.0, 0.0],
                std: vec![1.0, 1.0],
            },
            dataset: "synthetic (seed 0)".into(),
        }
    }

    #[test]
    fn round_trips_through_json_and_validates() {
        let meta = example();
        let json = serde_json::to_string(&meta).unwrap();
        assert!(json.contains(r#""windowing":{"kind":"contact"}"#), "{json}");
        let back: ModelMetadata = serde_json::from_str(&json).unwrap();
        assert_eq!(back, meta);
        meta.validate().unwrap();
        assert_eq!(meta.display_name(), "haptr2-light");
    }

    #[test]
    fn inconsistent_metadata_is_explained() {
        let mut meta = example();
        meta.modalities[1].channels = 1..3;
        assert!(meta.validate().unwrap_err().contains("outside 0..2"));
        let mut meta = example();
        meta.normalisation.std.pop();
        assert!(meta.validate().unwrap_err().contains("normalisation"));
        let mut meta = example();
        meta.normalisation.std[1] = 0.0;
        let err = meta.validate().unwrap_err();
        assert!(err.contains("channel 1 (tz): mean 0 and std 0"), "{err}");
        let mut meta = example();
        meta.normalisation.mean[0] = f32::NAN;
        assert!(meta.validate().unwrap_err().contains("channel 0 (fz)"));
        let mut meta = example();
        meta.normalisation.std[0] = f32::INFINITY;
        assert!(meta.validate().unwrap_err().contains("std inf"));
        let mut meta = example();
        meta.format_version = 9;
        assert!(meta.validate().unwrap_err().contains("version 9"));
        // A sliding model the classifier could not window: every tool refuses it alike.
        let mut meta = example();
        meta.windowing = Windowing::Sliding { hop: 0 };
        let err = meta.validate().unwrap_err();
        assert!(
            err.starts_with("segmentation: invalid hop = 0: expected 1..="),
            "{err}"
        );
        let mut meta = example();
        meta.sample_rate_hz = 1e-300;
        assert!(
            meta.validate()
                .unwrap_err()
                .contains("expected 0.1 to 1000000 Hz")
        );
    }
}
