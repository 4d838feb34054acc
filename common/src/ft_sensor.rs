//! The six-axis force/torque sensor under each foot (ANYmal's, as in PUTany and HAPTR2, and the
//! synthetic robot's): its channel order and the two modalities HAPTR2 attends over.

use crate::dataset::Modality;

/// Channels of one foot's F/T sensor.
pub const CHANNELS: usize = 6;
pub const CHANNEL_NAMES: [&str; CHANNELS] = ["fx", "fy", "fz", "tx", "ty", "tz"];
/// The sensor-frame axial force channel, which the contact segmenter watches.
pub const NORMAL_FORCE_CHANNEL: usize = 2;

/// The two modalities of an F/T sensor, as in HAPTR2.
pub fn modalities() -> Vec<Modality> {
    vec![Modality::new("force", 0..3), Modality::new("torque", 3..6)]
}
