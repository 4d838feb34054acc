//! `terrain params`: HAPTR2's trainable parameter count for a reference data shape.

use std::error::Error;

use burn::prelude::Device;

use crate::haptr2::{Haptr2Config, HaptrVersion, Variant};
use crate::model_args::ModelKind;

/// Reference data shapes for `terrain params`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Shape {
    /// 160 x 6 (force 0-2, torque 3-5), 8 classes.
    Putany,
    /// 662 x 22 (forces 0-11, IMU 12-21), 6 classes.
    Qcat,
}

/// Prints the count as the last line.
pub fn params(
    model: ModelKind,
    variant: Variant,
    modality_attention: bool,
    shape: Shape,
) -> Result<(), Box<dyn Error>> {
    if model != ModelKind::Haptr2 {
        return Err(format!(
            "{model:?} has no fixed parameter count: its size depends on the training data (fit one and read `parameters` in its metadata)"
        )
        .into());
    }
    let (window_length, channels, modalities, classes) = match shape {
        Shape::Putany => (160, 6, vec![0..3, 3..6], 8),
        Shape::Qcat => (662, 22, vec![0..12, 12..22], 6),
    };
    let config = Haptr2Config {
        version: HaptrVersion::V2,
        variant,
        modality_attention,
        window_length,
        channels,
        modalities,
        classes,
    };
    let count = config.init(&Device::flex()).parameter_count();
    println!(
        "haptr2 {} {} MAL, {window_length} x {channels} input, {classes} classes",
        variant.name(),
        if modality_attention { "with" } else { "without" }
    );
    println!("{count}");
    Ok(())
}
