//! The contract's C header (`clients/c/terrain.h`) against the Rust types: a program that
//! includes it is compiled with the system C compiler (`$CC`, else `cc`) and prints every
//! size, alignment and field offset, the constants and the type names, which must equal the
//! Rust ones.

use core::mem::{align_of, offset_of, size_of};
use std::path::Path;
use std::process::Command;

use common::messages::{
    EndOfStream, EndReason, GroundTruth, MAX_CHANNELS, MAX_CLASSES, MAX_MODALITIES, MAX_STREAMS, ModelId,
    Prediction, PredictionsEnd, SensorSample,
};
use common::transport::{CONTRACT_KEY, CONTRACT_VERSION};
use iceoryx2::prelude::ZeroCopySend;

/// `(C expression, what the Rust side says)`, one per line the program prints.
fn expected() -> Vec<(String, String)> {
    let mut lines: Vec<(String, String)> = Vec::new();
    let mut layout = |c_type: &str, size: usize, align: usize, fields: &[(&str, usize)]| {
        lines.push((format!("sizeof({c_type})"), size.to_string()));
        lines.push((format!("_Alignof({c_type})"), align.to_string()));
        for (field, offset) in fields {
            lines.push((format!("offsetof({c_type}, {field})"), offset.to_string()));
        }
    };
    layout(
        "terrain_ground_truth",
        size_of::<GroundTruth>(),
        align_of::<GroundTruth>(),
        &[
            ("contact", offset_of!(GroundTruth, contact)),
            ("terrain", offset_of!(GroundTruth, terrain)),
            ("in_stance", offset_of!(GroundTruth, in_stance)),
            // The private padding byte: the last one.
            ("reserved", size_of::<GroundTruth>() - 1),
        ],
    );
    layout(
        "terrain_sensor_sample",
        size_of::<SensorSample>(),
        align_of::<SensorSample>(),
        &[
            ("sequence", offset_of!(SensorSample, sequence)),
            ("sensor_time_ns", offset_of!(SensorSample, sensor_time_ns)),
            ("publish_time_ns", offset_of!(SensorSample, publish_time_ns)),
            ("publisher_run", offset_of!(SensorSample, publisher_run)),
            ("stream_id", offset_of!(SensorSample, stream_id)),
            ("channel_count", offset_of!(SensorSample, channel_count)),
            ("values", offset_of!(SensorSample, values)),
            ("evaluation_truth", offset_of!(SensorSample, evaluation_truth)),
        ],
    );
    layout(
        "terrain_model_id",
        size_of::<ModelId>(),
        align_of::<ModelId>(),
        &[
            ("digest", offset_of!(ModelId, digest)),
            ("name", offset_of!(ModelId, name)),
        ],
    );
    layout(
        "terrain_prediction",
        size_of::<Prediction>(),
        align_of::<Prediction>(),
        &[
            ("window_sequence", offset_of!(Prediction, window_sequence)),
            (
                "first_sample_sequence",
                offset_of!(Prediction, first_sample_sequence),
            ),
            (
                "last_sample_sequence",
                offset_of!(Prediction, last_sample_sequence),
            ),
            (
                "last_sample_publish_ns",
                offset_of!(Prediction, last_sample_publish_ns),
            ),
            (
                "last_sample_receive_ns",
                offset_of!(Prediction, last_sample_receive_ns),
            ),
            ("inference_start_ns", offset_of!(Prediction, inference_start_ns)),
            ("inference_end_ns", offset_of!(Prediction, inference_end_ns)),
            ("publish_time_ns", offset_of!(Prediction, publish_time_ns)),
            ("publisher_run", offset_of!(Prediction, publisher_run)),
            ("classifier_run", offset_of!(Prediction, classifier_run)),
            ("model", offset_of!(Prediction, model)),
            ("stream_id", offset_of!(Prediction, stream_id)),
            ("class_index", offset_of!(Prediction, class)),
            ("class_count", offset_of!(Prediction, class_count)),
            ("evaluation_truth", offset_of!(Prediction, evaluation_truth)),
            ("probabilities", offset_of!(Prediction, probabilities)),
            ("modality_weights", offset_of!(Prediction, modality_weights)),
            ("engine", offset_of!(Prediction, engine)),
            ("reserved", offset_of!(Prediction, reserved)),
        ],
    );
    layout(
        "terrain_end_of_stream",
        size_of::<EndOfStream>(),
        align_of::<EndOfStream>(),
        &[
            ("samples_sent", offset_of!(EndOfStream, samples_sent)),
            ("samples_unheard", offset_of!(EndOfStream, samples_unheard)),
            ("contacts_announced", offset_of!(EndOfStream, contacts_announced)),
            ("publish_time_ns", offset_of!(EndOfStream, publish_time_ns)),
            ("publisher_run", offset_of!(EndOfStream, publisher_run)),
            ("stream_id", offset_of!(EndOfStream, stream_id)),
            ("stream_count", offset_of!(EndOfStream, stream_count)),
            ("ticks_replayed", offset_of!(EndOfStream, ticks_replayed)),
            ("source_ticks", offset_of!(EndOfStream, source_ticks)),
            ("end_reason", offset_of!(EndOfStream, end_reason)),
            ("reserved", offset_of!(EndOfStream, reserved)),
        ],
    );
    layout(
        "terrain_predictions_end",
        size_of::<PredictionsEnd>(),
        align_of::<PredictionsEnd>(),
        &[
            ("stream", offset_of!(PredictionsEnd, stream)),
            ("classifier_run", offset_of!(PredictionsEnd, classifier_run)),
            ("samples_received", offset_of!(PredictionsEnd, samples_received)),
            ("samples_missing", offset_of!(PredictionsEnd, samples_missing)),
            ("windows_published", offset_of!(PredictionsEnd, windows_published)),
            ("windows_discarded", offset_of!(PredictionsEnd, windows_discarded)),
        ],
    );
    for (name, value) in [
        ("TERRAIN_MAX_CHANNELS", MAX_CHANNELS),
        ("TERRAIN_MAX_CLASSES", MAX_CLASSES),
        ("TERRAIN_MAX_MODALITIES", MAX_MODALITIES),
        ("TERRAIN_MAX_STREAMS", MAX_STREAMS),
        ("TERRAIN_NO_CONTACT", GroundTruth::NO_CONTACT as usize),
        ("TERRAIN_NO_TERRAIN", GroundTruth::NO_TERRAIN as usize),
        ("TERRAIN_END_SOURCE_END", EndReason::SourceEnd as usize),
        ("TERRAIN_END_DURATION", EndReason::Duration as usize),
        ("TERRAIN_END_STOPPED", EndReason::Stopped as usize),
        ("TERRAIN_END_CUT_SHORT", EndReason::CutShort as usize),
        ("TERRAIN_END_SOURCE_FAILED", EndReason::SourceFailed as usize),
    ] {
        lines.push((format!("(size_t) {name}"), value.to_string()));
    }
    // SAFETY: `type_name` is only unsafe to implement; reading it is always fine.
    let names = unsafe {
        [
            ("TERRAIN_TYPE_NAME_SENSOR_SAMPLE", SensorSample::type_name()),
            ("TERRAIN_TYPE_NAME_END_OF_STREAM", EndOfStream::type_name()),
            ("TERRAIN_TYPE_NAME_PREDICTION", Prediction::type_name()),
            ("TERRAIN_TYPE_NAME_PREDICTIONS_END", PredictionsEnd::type_name()),
            ("TERRAIN_CONTRACT_KEY", CONTRACT_KEY),
            ("TERRAIN_CONTRACT_VERSION", CONTRACT_VERSION),
        ]
    };
    for (name, value) in names {
        lines.push((name.to_owned(), value.to_owned()));
    }
    lines
}

#[test]
fn the_c_header_declares_the_rust_layouts_constants_and_type_names() {
    let header_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../clients/c");
    let expected = expected();
    let mut program =
        String::from("#include <stddef.h>\n#include <stdio.h>\n#include \"terrain.h\"\nint main(void) {\n");
    for (expression, _) in &expected {
        let format = if expression.starts_with("TERRAIN_") {
            "%s"
        } else {
            "%zu"
        };
        program += &format!("    printf(\"{format}\\n\", {expression});\n");
    }
    program += "    return 0;\n}\n";
    let scratch = std::env::temp_dir().join(format!("terrain-c-header-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).unwrap();
    let source = scratch.join("layout.c");
    let binary = scratch.join("layout");
    std::fs::write(&source, program).unwrap();
    let compiler = std::env::var("CC").unwrap_or_else(|_| "cc".to_owned());
    let compiled = Command::new(&compiler)
        .args(["-std=c11", "-Wall", "-Werror", "-I"])
        .arg(&header_dir)
        .arg(&source)
        .arg("-o")
        .arg(&binary)
        .output()
        .unwrap_or_else(|e| {
            panic!("the C compiler {compiler:?} did not start ({e}): install one, or set CC")
        });
    assert!(
        compiled.status.success(),
        "{compiler} failed on terrain.h:\n{}",
        String::from_utf8_lossy(&compiled.stderr)
    );
    let printed = Command::new(&binary).output().unwrap();
    assert!(printed.status.success());
    let printed = String::from_utf8(printed.stdout).unwrap();
    let lines: Vec<&str> = printed.lines().collect();
    assert_eq!(lines.len(), expected.len());
    for ((expression, rust), c) in expected.iter().zip(lines) {
        assert_eq!(c, rust, "{expression}: C says {c}, Rust says {rust}");
    }
    std::fs::remove_dir_all(&scratch).unwrap();
}
