//! Every network the tool trains behind one type, so that training, checkpoints, export and
//! benchmarks are written once: HAPTR2 and HAPTR ([`crate::haptr2`]), the TCN ([`crate::tcn`])
//! and the CNN-RNN ([`crate::cnn_rnn`]).

use burn::prelude::*;
use common::dataset::DatasetInfo;

use crate::cnn_rnn::{CnnRnn, CnnRnnConfig};
use crate::haptr2::{Haptr2, Haptr2Config, Haptr2Output, HaptrVersion, Variant};
use crate::tcn::{Tcn, TcnConfig};

/// The architecture and the data shape of one network.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "architecture", rename_all = "snake_case")]
pub enum NetworkConfig {
    Haptr(Haptr2Config),
    Tcn(TcnConfig),
    CnnRnn(CnnRnnConfig),
}

#[derive(Module, Debug)]
pub enum Network {
    Haptr(Haptr2),
    Tcn(Tcn),
    CnnRnn(CnnRnn),
}

/// The networks by name, as the command line and the metadata spell them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Architecture {
    Haptr2,
    HaptrV1,
    Tcn,
    CnnRnn,
}

impl Architecture {
    pub fn model_name(self) -> &'static str {
        match self {
            Architecture::Haptr2 => "haptr2",
            Architecture::HaptrV1 => "haptr",
            Architecture::Tcn => "tcn",
            Architecture::CnnRnn => "cnn-rnn",
        }
    }
}

impl NetworkConfig {
    /// A network for a data set's windows, classes and modalities.
    pub fn for_data(
        architecture: Architecture,
        variant: Variant,
        modality_attention: bool,
        info: &DatasetInfo,
    ) -> Self {
        match architecture {
            Architecture::Haptr2 => {
                NetworkConfig::Haptr(Haptr2Config::for_data(variant, modality_attention, info))
            }
            Architecture::HaptrV1 => NetworkConfig::Haptr(Haptr2Config {
                version: HaptrVersion::V1,
                modality_attention: false,
                ..Haptr2Config::for_data(variant, false, info)
            }),
            Architecture::Tcn => NetworkConfig::Tcn(TcnConfig {
                variant,
                window_length: info.window_length,
                channels: info.channel_count(),
                classes: info.class_count(),
            }),
            Architecture::CnnRnn => NetworkConfig::CnnRnn(CnnRnnConfig {
                window_length: info.window_length,
                channels: info.channel_count(),
                classes: info.class_count(),
            }),
        }
    }

    /// The architecture a model file declares, to build it again (for benchmarks).
    pub fn from_metadata(meta: &common::model::ModelMetadata) -> Result<Self, String> {
        if meta.model == Architecture::CnnRnn.model_name() {
            return Ok(NetworkConfig::CnnRnn(CnnRnnConfig {
                window_length: meta.window_length,
                channels: meta.channel_count(),
                classes: meta.class_count(),
            }));
        }
        if meta.model == Architecture::Tcn.model_name() {
            let variant = Variant::from_name(&meta.variant)
                .ok_or_else(|| format!("unknown TCN variant {}", meta.variant))?;
            return Ok(NetworkConfig::Tcn(TcnConfig {
                variant,
                window_length: meta.window_length,
                channels: meta.channel_count(),
                classes: meta.class_count(),
            }));
        }
        Haptr2Config::from_metadata(meta).map(NetworkConfig::Haptr)
    }

    pub fn init(&self, device: &Device) -> Network {
        match self {
            NetworkConfig::Haptr(c) => Network::Haptr(c.init(device)),
            NetworkConfig::Tcn(c) => Network::Tcn(c.init(device)),
            NetworkConfig::CnnRnn(c) => Network::CnnRnn(c.init(device)),
        }
    }

    /// (window length, channels, classes).
    pub fn shape(&self) -> (usize, usize, usize) {
        match self {
            NetworkConfig::Haptr(c) => (c.window_length, c.channels, c.classes),
            NetworkConfig::Tcn(c) => (c.window_length, c.channels, c.classes),
            NetworkConfig::CnnRnn(c) => (c.window_length, c.channels, c.classes),
        }
    }

    /// The size variant's name (the CNN-RNN comes in one size).
    pub fn variant_name(&self) -> &'static str {
        match self {
            NetworkConfig::Haptr(c) => c.variant.name(),
            NetworkConfig::Tcn(c) => c.variant.name(),
            NetworkConfig::CnnRnn(_) => "standard",
        }
    }

    pub fn model_name(&self) -> &'static str {
        match self {
            NetworkConfig::Haptr(c) => c.version.model_name(),
            NetworkConfig::Tcn(_) => Architecture::Tcn.model_name(),
            NetworkConfig::CnnRnn(_) => Architecture::CnnRnn.model_name(),
        }
    }
}

impl Network {
    /// `x`: z-scored windows `[batch, length, channels]`.
    pub fn forward(&self, x: Tensor<3>) -> Haptr2Output {
        match self {
            Network::Haptr(m) => m.forward(x),
            Network::Tcn(m) => Haptr2Output {
                logits: m.forward(x),
                modality_weights: None,
            },
            Network::CnnRnn(m) => Haptr2Output {
                logits: m.forward(x),
                modality_weights: None,
            },
        }
    }

    /// Trainable parameters as PyTorch counts them.
    pub fn parameter_count(&self) -> usize {
        match self {
            Network::Haptr(m) => m.parameter_count(),
            Network::Tcn(m) => m.num_params(),
            Network::CnnRnn(m) => m.parameter_count(),
        }
    }

    pub fn has_modality_attention(&self) -> bool {
        matches!(self, Network::Haptr(m) if m.attention.is_some())
    }
}
