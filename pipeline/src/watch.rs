//! `pipeline watch`: an outside reader of a running pipeline's predictions, as the robot's own
//! software reads them (docs/interface.md). By default it reads the lossy
//! `terrain/predictions/live`, which never holds the classifier up: a pause of the watcher
//! (SIGSTOP, a debugger) costs it predictions, which it counts from the window numbers, and
//! nothing else. With `--declared` it is one of the readers a run declares
//! (`pipeline run --prediction-readers 1`): lossless, waited for, and named if it stalls.
//!
//! It prints one JSON line per prediction and per end of stream on stdout, and a summary line
//! when SIGINT or SIGTERM stops it.

use std::io::Write;
use std::path::PathBuf;

use common::model_file::read_metadata_and_id;
use common::prediction_gaps::PredictionGaps;
use common::transport::{self, LIVE_PREDICTION_TOPIC, PREDICTION_TOPIC, PredictionServices};
use iceoryx2::prelude::*;
use serde::Serialize;

#[derive(Debug, Clone)]
pub struct WatchSettings {
    pub prefix: String,
    /// The classifier's model file: names the classes.
    pub model: PathBuf,
    /// Read the lossless `terrain/predictions` as a declared reader.
    pub declared: bool,
}

/// What a watcher took and missed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct WatchSummary {
    pub taken: u64,
    pub missed: u64,
    pub ends: u64,
}

/// One line of the output.
#[derive(Serialize)]
#[serde(rename_all = "snake_case")]
enum Line<'a> {
    Prediction {
        stream: u32,
        publisher_run: u64,
        window: u64,
        class: &'a str,
        probability: f32,
        /// Windows of this stream missed just before this one.
        missed: u64,
    },
    End {
        stream: u32,
        publisher_run: u64,
        windows_published: u64,
        /// The stream's last windows, published after the last one taken.
        missed: u64,
    },
    Summary(WatchSummary),
}

/// Watches until SIGINT or SIGTERM, writing to `out`; returns what it took and missed.
pub fn watch(settings: &WatchSettings, out: &mut impl Write) -> Result<WatchSummary, String> {
    let (metadata, model_id) = read_metadata_and_id(&settings.model).map_err(|e| e.to_string())?;
    let topic = if settings.declared {
        PREDICTION_TOPIC
    } else {
        LIVE_PREDICTION_TOPIC
    };
    let node = transport::process_node("watch", &settings.prefix).map_err(|e| e.to_string())?;
    let services = PredictionServices::open(&node, topic).map_err(|e| e.to_string())?;
    let reader = services.reader().map_err(|e| e.to_string())?;
    common::status!(
        "watch: the {} predictions of {:?} ({})",
        model_id.name(),
        topic.name,
        if settings.declared {
            "a declared reader: lossless, waited for"
        } else {
            "lossy: never holds the classifier up"
        }
    );
    let waitset = WaitSetBuilder::new()
        .create::<transport::Ipc>()
        .map_err(|e| format!("the WaitSet failed: {e:?}"))?;
    let wakeup = waitset
        .attach_notification(reader.listener())
        .map_err(|e| format!("the WaitSet failed: {e:?}"))?;
    let mut gaps = PredictionGaps::default();
    let mut ends = 0;
    let mut failure = None;
    let mut take = |out: &mut dyn Write| -> Result<(), String> {
        reader.handle_wakeups().map_err(|e| e.to_string())?;
        while let Some(prediction) = reader.receive().map_err(|e| e.to_string())? {
            if prediction.model != model_id {
                return Err(format!(
                    "a prediction of model {} ({:016x}), but --model {} is {} ({:016x}): give the classifier's model file",
                    prediction.model.name(),
                    prediction.model.digest,
                    settings.model.display(),
                    model_id.name(),
                    model_id.digest
                ));
            }
            let missed = gaps.on_prediction(&prediction);
            let class = metadata
                .class_names
                .get(prediction.class as usize)
                .map_or("unknown class", String::as_str);
            let probability = prediction
                .probabilities()
                .get(prediction.class as usize)
                .copied()
                .unwrap_or(f32::NAN);
            let line = Line::Prediction {
                stream: prediction.stream_id,
                publisher_run: prediction.publisher_run.0,
                window: prediction.window_sequence,
                class,
                probability,
                missed,
            };
            write(&line, out)?;
        }
        while let Some(end) = reader.receive_end().map_err(|e| e.to_string())? {
            ends += 1;
            let missed = gaps.on_end(&end);
            let line = Line::End {
                stream: end.stream.stream_id,
                publisher_run: end.stream.publisher_run.0,
                windows_published: end.windows_published,
                missed,
            };
            write(&line, out)?;
        }
        out.flush().map_err(|e| format!("cannot write the output: {e}"))
    };
    transport::stop::wait_and_process(&waitset, |id| {
        if id.has_event_from(&wakeup)
            && let Err(e) = take(out)
        {
            failure = Some(e);
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| format!("the WaitSet failed: {e:?}"))?;
    if let Some(e) = failure {
        return Err(e);
    }
    // What came before the stop request.
    take(out)?;
    let summary = WatchSummary {
        taken: gaps.taken(),
        missed: gaps.missed(),
        ends,
    };
    write(&Line::Summary(summary), out)?;
    Ok(summary)
}

fn write(line: &Line<'_>, out: &mut dyn Write) -> Result<(), String> {
    let json = serde_json::to_string(line).map_err(|e| e.to_string())?;
    writeln!(out, "{json}").map_err(|e| format!("cannot write the output: {e}"))
}
