//! `terrain cv` on the committed QCAT and BorealTC fixtures: both protocols, fold files and
//! reports, and a protocol that cannot run beside one that can.

use std::path::Path;

use terrain_training::cv::{CvArgs, ProtocolChoice, PublishedDataset, cv};
use terrain_training::haptr2::Variant;
use terrain_training::model_args::{ModelArgs, ModelKind};

fn minirocket() -> ModelArgs {
    ModelArgs {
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
        augmentation: Default::default(),
    }
}

#[test]
fn a_protocol_that_cannot_run_keeps_the_other_ones_report_and_says_why() {
    // The BorealTC fixture with SNOW renamed GRAVEL (so not the published set) and holding two
    // runs: with 3 recording-disjoint folds, some fold's test and validation take both.
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/tests/fixtures/borealtc");
    let root = std::env::temp_dir().join(format!("terrain-cv-failing-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let (data, out) = (root.join("data"), root.join("out"));
    for class in ["ASPHALT", "FLOORING", "ICE", "SANDY_LOAM", "SNOW"] {
        let to = data.join(if class == "SNOW" { "GRAVEL" } else { class });
        std::fs::create_dir_all(&to).unwrap();
        for entry in std::fs::read_dir(fixture.join(class)).unwrap() {
            let name = entry.unwrap().file_name();
            if class == "SNOW" && name.to_string_lossy().contains("_08") {
                continue;
            }
            std::fs::copy(fixture.join(class).join(&name), to.join(&name)).unwrap();
        }
    }
    let args = CvArgs {
        dataset: PublishedDataset::Borealtc,
        path: data,
        spec: minirocket(),
        folds: Some(3),
        protocol: ProtocolChoice::Both,
        fold_seed: 0,
        run_folds: None,
        train_every: 1,
        out: out.clone(),
        resume: false,
        jobs: 1,
        command_line: "terrain cv (test)".into(),
    };
    let error = cv(&args).unwrap_err().to_string();
    assert!(
        error.contains("recording-disjoint could not run")
            && error.contains("no training windows of [\"gravel\"]"),
        "{error}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let protocols = report["protocols"].as_array().unwrap();
    assert_eq!(protocols.len(), 1);
    assert_eq!(protocols[0]["protocol"], "published");
    assert_eq!(protocols[0]["per_fold"].as_array().unwrap().len(), 3);
    assert_eq!(report["failed"][0]["protocol"], "recording-disjoint");
    assert_eq!(
        report["published"].as_array().unwrap().len(),
        0,
        "not the published set"
    );
    let markdown = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        markdown.contains("**recording-disjoint could not run**"),
        "{markdown}"
    );
    assert!(markdown.contains("no published figures"), "{markdown}");
    assert!(!markdown.contains("published: CNN on spectrograms"), "{markdown}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn both_protocols_write_fold_models_and_a_pooled_report() {
    let out = std::env::temp_dir().join(format!("terrain-cv-qcat-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let args = CvArgs {
        dataset: PublishedDataset::Qcat,
        path: Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/tests/fixtures/qcat"),
        spec: minirocket(),
        folds: None,
        protocol: ProtocolChoice::Both,
        fold_seed: 0,
        run_folds: Some(2),
        train_every: 1,
        out: out.clone(),
        resume: false,
        jobs: 1,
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

    // A stopped run resumed two folds at a time: fold 0 is read back (its model file
    // untouched), fold 1, whose result is gone, is fitted again beside the folds read back;
    // the report is the same.
    let fold = |p: &str, k: usize| out.join(p).join(format!("fold-{k}.safetensors"));
    let written = |path: &Path| std::fs::metadata(path).unwrap().modified().unwrap();
    let before = written(&fold("published", 0));
    std::fs::remove_file(fold("published", 1).with_extension("result.json")).unwrap();
    // A checkpoint left by the interrupted fold goes once the fold has its result.
    let checkpoint = fold("published", 1).with_extension("checkpoint");
    std::fs::create_dir_all(&checkpoint).unwrap();
    std::fs::write(checkpoint.join("state.json"), "{}").unwrap();
    let first = report["protocols"].clone();
    cv(&CvArgs {
        resume: true,
        jobs: 2,
        ..args.clone()
    })
    .unwrap();
    let resumed: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(resumed["protocols"], first);
    assert_eq!(written(&fold("published", 0)), before, "fold 0 was fitted again");
    assert!(fold("published", 1).with_extension("result.json").is_file());
    assert!(!checkpoint.exists(), "the finished fold's checkpoint was left");
    // Resuming with other model arguments is refused, naming the result file.
    let mut other = CvArgs {
        resume: true,
        ..args.clone()
    };
    other.spec.features = 336;
    let error = cv(&other).unwrap_err().to_string();
    assert!(
        error.contains("fold-0.result.json: written by another run"),
        "{error}"
    );
    assert!(
        markdown.contains("ours, recording-disjoint (first 2 of 10 folds)"),
        "{markdown}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}
