//! `terrain cv` on the committed QCAT fixture: both protocols, fold files and reports.

use std::path::Path;

use terrain_training::commands::{ModelArgs, ModelKind};
use terrain_training::cv::{CvArgs, ProtocolChoice, PublishedDataset, cv};
use terrain_training::haptr2::Variant;

#[test]
fn both_protocols_write_fold_models_and_a_pooled_report() {
    let out = std::env::temp_dir().join(format!("terrain-cv-qcat-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let args = CvArgs {
        dataset: PublishedDataset::Qcat,
        path: Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/fixtures/qcat"),
        spec: ModelArgs {
            kind: ModelKind::Minirocket,
            variant: Variant::Light,
            no_mal: false,
            k: 3,
            band: None,
            kernels: 0,
            features: 168,
            epochs: 1,
            seed: 0,
            batch_size: 64,
            learning_rate: 1e-3,
            patience: 1,
        },
        folds: None,
        protocol: ProtocolChoice::Both,
        fold_seed: 0,
        run_folds: Some(2),
        train_every: 1,
        out: out.clone(),
        command_line: "terrain cv (test)".into(),
    };
    cv(&args).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let protocols = report["protocols"].as_array().unwrap();
    assert_eq!(protocols.len(), 2);
    assert_eq!(report["windows"], 576);
    for (p, name) in protocols.iter().zip(["published", "recording-disjoint"]) {
        assert_eq!(p["protocol"], name);
        // QCAT's published protocol has 10 folds; the first 2 were run.
        assert_eq!(
            (p["folds"].as_u64(), p["folds_run"].as_u64()),
            (Some(10), Some(2))
        );
        let per_fold = p["per_fold"].as_array().unwrap();
        let tested: u64 = per_fold.iter().map(|f| f["test_windows"].as_u64().unwrap()).sum();
        assert_eq!(p["pooled"]["total"].as_u64().unwrap(), tested);
        for f in per_fold {
            let windows =
                ["train_windows", "validation_windows", "test_windows"].map(|k| f[k].as_u64().unwrap());
            // 576 windows in 10 folds: the test and validation folds hold a tenth each.
            assert_eq!(windows.iter().sum::<u64>(), 576, "{f}");
            assert!(Path::new(f["model_file"].as_str().unwrap()).is_file());
        }
    }
    // Whole trials are 8 steps, so recording-disjoint test folds hold multiples of 8.
    for f in protocols[1]["per_fold"].as_array().unwrap() {
        assert_eq!(f["test_windows"].as_u64().unwrap() % 8, 0, "{f}");
    }
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        markdown.contains("# Cross-validation: minirocket on qcat"),
        "{markdown}"
    );
    assert!(
        markdown.contains("ours, recording-disjoint (first 2 of 10 folds)"),
        "{markdown}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}
