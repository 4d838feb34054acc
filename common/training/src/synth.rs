//! `terrain synth`: the synthetic campaign written as a data set directory.

use std::error::Error;
use std::path::Path;

use terrain_data::dataset_files::{LoadedDataset, write_dataset};
use terrain_data::synthetic::{SyntheticConfig, synthetic_dataset};

/// Generates the campaign of `seed` and writes it into `out`.
pub fn synth(seed: u64, out: &Path) -> Result<(), Box<dyn Error>> {
    let windows = synthetic_dataset(&SyntheticConfig::with_seed(seed))?;
    let data = LoadedDataset::from_dataset(windows.dataset);
    write_dataset(&data, out)?;
    let d = &data.dataset;
    println!(
        "wrote {}: {} walks, windows train / validation / test = {} / {} / {} of {} x {}",
        out.display(),
        windows.walks.len(),
        d.train.len(),
        d.validation.len(),
        d.test.len(),
        d.info.window_length,
        d.info.channel_count()
    );
    Ok(())
}
