//! The two ways a model asks for its windows, behind one interface.

use common::InvalidParameter;
use common::model::{ModelMetadata, Windowing};
use common::segmentation::{
    ContactSegmenter, ContactSegmenterConfig, SegmenterStats, SlidingWindower, SlidingWindowerConfig,
    StreamWindow,
};

/// The Schmitt trigger's settings; the window and channels come from the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactThresholds {
    /// Channel of the normal force; `None`: the model's channel named `fz`.
    pub normal_channel: Option<usize>,
    pub enter_threshold: f32,
    pub exit_threshold: f32,
    pub onset_threshold: f32,
    pub enter_dwell: usize,
    pub exit_dwell: usize,
}

impl Default for ContactThresholds {
    /// The synthetic robot's (30 kg; see `ContactSegmenterConfig::synthetic_ft`).
    fn default() -> Self {
        let c = ContactSegmenterConfig::synthetic_ft();
        Self {
            normal_channel: None,
            enter_threshold: c.enter_threshold,
            exit_threshold: c.exit_threshold,
            onset_threshold: c.onset_threshold,
            enter_dwell: c.enter_dwell,
            exit_dwell: c.exit_dwell,
        }
    }
}

/// How to build one stream's windower for a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WindowerConfig {
    Contact(ContactSegmenterConfig),
    Sliding(SlidingWindowerConfig),
}

impl WindowerConfig {
    pub fn for_model(metadata: &ModelMetadata, thresholds: &ContactThresholds) -> Result<Self, String> {
        let channels = metadata.channel_count();
        let window_length = metadata.window_length;
        let config = match metadata.windowing {
            Windowing::Contact => {
                let normal_channel = match thresholds.normal_channel {
                    Some(channel) => channel,
                    None => metadata
                        .channel_names
                        .iter()
                        .position(|n| n == "fz")
                        .ok_or_else(|| {
                            format!(
                                "the model's channels ({}) have none named \"fz\": give --normal-channel",
                                metadata.channel_names.join(", ")
                            )
                        })?,
                };
                let config = ContactSegmenterConfig {
                    channels,
                    normal_channel,
                    enter_threshold: thresholds.enter_threshold,
                    exit_threshold: thresholds.exit_threshold,
                    onset_threshold: thresholds.onset_threshold,
                    enter_dwell: thresholds.enter_dwell,
                    exit_dwell: thresholds.exit_dwell,
                    window_length,
                };
                config.validate().map_err(|e| e.to_string())?;
                Self::Contact(config)
            }
            Windowing::Sliding { hop } => {
                let config = SlidingWindowerConfig {
                    channels,
                    window_length,
                    hop,
                };
                config.validate().map_err(|e| e.to_string())?;
                Self::Sliding(config)
            }
        };
        Ok(config)
    }

    pub fn build(&self) -> Result<Windower, InvalidParameter> {
        Ok(match self {
            Self::Contact(c) => Windower::Contact(ContactSegmenter::new(*c)?),
            Self::Sliding(c) => Windower::Sliding(SlidingWindower::new(*c)?),
        })
    }
}

/// One stream's windower.
#[derive(Debug)]
pub enum Windower {
    Contact(ContactSegmenter),
    Sliding(SlidingWindower),
}

impl Windower {
    pub fn push(&mut self, sample: &[f32]) -> Option<StreamWindow<'_>> {
        match self {
            Self::Contact(s) => s.push(sample),
            Self::Sliding(s) => s.push(sample),
        }
    }

    /// Whether the stream is in a contact; a sliding windower is always "in contact".
    pub fn in_contact(&self) -> bool {
        match self {
            Self::Contact(s) => s.in_stance(),
            Self::Sliding(_) => true,
        }
    }

    /// Readings still to come before this stream's next window (1: the next one completes
    /// it); `None` while a contact segmenter fills none.
    pub fn readings_to_close(&self) -> Option<usize> {
        match self {
            Self::Contact(s) => s.readings_to_close(),
            Self::Sliding(s) => Some(s.readings_to_close()),
        }
    }

    pub fn stats(&self) -> &SegmenterStats {
        match self {
            Self::Contact(s) => s.stats(),
            Self::Sliding(s) => s.stats(),
        }
    }
}
