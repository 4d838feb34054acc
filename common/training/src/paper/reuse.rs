//! Model files a run can use instead of training: trained on the same data, the same windows
//! and with the same recipe, as their training records say.

use std::path::{Path, PathBuf};

use terrain_inference::TerrainModel;

use crate::augment::Augmentation;

/// The training record beside a model file (`FILE.json`), if it can be read.
pub(super) fn training_record(path: &Path) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(path.with_extension("json")).ok()?;
    serde_json::from_str(&text).ok()
}

/// A string field of the training record beside a model file.
pub(super) fn record_field(path: &Path, field: &str) -> Option<String> {
    training_record(path)?[field].as_str().map(str::to_owned)
}

/// The training recipe a network's record names (`None` for a classical model's record).
pub(super) fn trained_with(path: &Path) -> Option<Augmentation> {
    let record = training_record(path)?;
    let train = record.get("train")?;
    // Records written before recipes existed trained without one.
    Some(
        train
            .get("augmentation")
            .and_then(|a| serde_json::from_value(a.clone()).ok())
            .unwrap_or_default(),
    )
}

/// Model files in `dirs` trained on `data` whose windows had `digest`, by display name (the
/// first directory wins).
pub(super) fn reusable_models(
    dirs: &[PathBuf],
    data: &str,
    digest: &str,
    recipe: &Augmentation,
) -> Vec<(String, PathBuf)> {
    let mut found: Vec<(String, PathBuf)> = Vec::new();
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(dir) else {
            continue;
        };
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "onnx" || x == "safetensors"))
            .collect();
        files.sort();
        for path in files {
            let name = match TerrainModel::load(&path, 1) {
                Ok(model) => model.metadata().display_name(),
                Err(e) => {
                    eprintln!("paper: not using {}: {e}", path.display());
                    continue;
                }
            };
            match (record_field(&path, "data"), record_field(&path, "data_digest")) {
                (Some(d), Some(g)) if d == data && g == digest => match trained_with(&path) {
                    // A classical model has no recipe; a network must have this one.
                    Some(used) if used != *recipe => eprintln!(
                        "paper: not using {} ({name}): trained with the recipe {}, this run's is {}",
                        path.display(),
                        used.describe(),
                        recipe.describe()
                    ),
                    _ if !found.iter().any(|(n, _)| *n == name) => found.push((name, path)),
                    _ => {}
                },
                (Some(d), _) if d == data => eprintln!(
                    "paper: not using {} ({name}): trained on {data}, but not on the windows it gives now \
                     (its record's data_digest differs or is missing)",
                    path.display()
                ),
                (other, _) => eprintln!(
                    "paper: not using {} ({name}): its record says it was trained on {}",
                    path.display(),
                    other.unwrap_or_else(|| "nothing readable".into())
                ),
            }
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_names_its_recipe_and_older_records_trained_without_one() {
        let dir = std::env::temp_dir().join(format!("terrain-paper-recipe-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |name: &str, record: serde_json::Value| {
            std::fs::write(dir.join(format!("{name}.json")), record.to_string()).unwrap();
            dir.join(format!("{name}.onnx"))
        };
        let recipe = Augmentation {
            bias: 1.0,
            ..Augmentation::default()
        };
        let with = write(
            "with",
            serde_json::json!({"train": {"epochs": 3, "augmentation": recipe}}),
        );
        let older = write("older", serde_json::json!({"train": {"epochs": 3}}));
        let classical = write("classical", serde_json::json!({"fit": {}}));
        assert_eq!(trained_with(&with), Some(recipe));
        assert_eq!(trained_with(&older), Some(Augmentation::default()));
        assert_eq!(trained_with(&classical), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
