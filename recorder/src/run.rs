//! The recorder process: predictions in, log and report out.

use std::path::PathBuf;

use common::clock::monotonic_ns;
use common::messages::RunId;
use common::model_file::{ModelFileError, read_metadata_and_id};
use common::run_report::RunReport;
use common::transport::{
    self, PREDICTION_TOPIC, PredictionServices, SENSOR_TOPIC, SensorServices, TransportError,
};
use iceoryx2::prelude::*;

use crate::accumulator::{ReportError, RunAccumulator};
use crate::log::{JsonLinesLog, LoggedPrediction};
use crate::mcap_recording::{McapRecording, RecordingError, RecordingNames, Split};

#[derive(Debug, Clone)]
pub struct RecorderSettings {
    pub prefix: String,
    /// The classifier's model file: names the classes, and predictions must come from it.
    pub model: PathBuf,
    /// Where `predictions.jsonl`, `run.mcap`, `report.json` and `report.md` go.
    pub out: PathBuf,
    /// Every sensor reading into `run.mcap` too.
    pub record_samples: bool,
    /// When the recording goes on in `run_1.mcap`, `run_2.mcap`, ...
    pub split: Split,
}

/// How often the MCAP chunk under way is finished: what a SIGKILL can lose of `run.mcap`.
const MCAP_CHUNK_EVERY: std::time::Duration = std::time::Duration::from_secs(1);

#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    #[error(transparent)]
    Model(#[from] ModelFileError),
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Report(#[from] ReportError),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error(transparent)]
    Output(#[from] common::output_file::OutputError),
    #[error(transparent)]
    Recording(#[from] RecordingError),
    #[error("the WaitSet failed: {0}")]
    WaitSet(String),
}

/// Records until every stream has ended (or SIGINT / SIGTERM), then writes the report, which
/// says whether it is complete.
pub fn run(settings: &RecorderSettings) -> Result<RunReport, RecorderError> {
    let (metadata, model_id) = read_metadata_and_id(&settings.model)?;
    let io = |path: &std::path::Path| {
        let path = path.to_owned();
        move |source| RecorderError::Io { path, source }
    };
    std::fs::create_dir_all(&settings.out).map_err(io(&settings.out))?;
    let log_path = settings.out.join("predictions.jsonl");
    let mut log = JsonLinesLog::create(&log_path).map_err(io(&log_path))?;
    let mut run = RunAccumulator::new(
        model_id,
        metadata.class_names.clone(),
        metadata.windowing,
        RunId::now(),
    );
    let mut recording = McapRecording::create(
        &settings.out.join("run.mcap"),
        RecordingNames {
            model: model_id.name().to_owned(),
            classes: metadata.class_names.clone(),
            modalities: metadata
                .modalities
                .iter()
                .map(|m| (m.name.clone(), m.channels.clone()))
                .collect(),
            attention: metadata.modality_attention,
        },
        settings.split,
    )?;
    if metadata.modality_attention {
        run = run.with_modality_attention(metadata.modalities.iter().map(|m| m.name.clone()).collect());
    }

    let node = transport::process_node("recorder", &settings.prefix)?;
    let services = PredictionServices::open(&node, PREDICTION_TOPIC)?;
    let predictions = services.reader()?;
    let sample_services = if settings.record_samples {
        Some(SensorServices::open(&node, SENSOR_TOPIC)?)
    } else {
        None
    };
    let samples = sample_services.as_ref().map(|s| s.reader()).transpose()?;
    common::status!(
        "recorder: {} -> {}; waiting for a classifier on {:?}",
        model_id.name(),
        settings.out.display(),
        PREDICTION_TOPIC.name
    );
    common::output!("ready");

    let waitset = WaitSetBuilder::new()
        .create::<transport::Ipc>()
        .map_err(|e| RecorderError::WaitSet(format!("{e:?}")))?;
    let waitset_error = |e| RecorderError::WaitSet(format!("{e:?}"));
    let wakeup = waitset
        .attach_notification(predictions.listener())
        .map_err(waitset_error)?;
    let sample_wakeup = samples
        .as_ref()
        .map(|s| waitset.attach_notification(s.listener()))
        .transpose()
        .map_err(waitset_error)?;
    let chunk_tick = waitset.attach_interval(MCAP_CHUNK_EVERY).map_err(waitset_error)?;
    let mut failure = None;
    // Readings first: those of a window reach the recorder before its prediction.
    let drain_samples = |recording: &mut McapRecording| -> Result<(), RecorderError> {
        if let Some(samples) = &samples {
            samples.handle_wakeups()?;
            while let Some(sample) = samples.receive()? {
                recording.add_sample(&sample, monotonic_ns())?;
            }
            // The recorder's work ends with the predictions' ends, not the readings'.
            while samples.receive_end()?.is_some() {}
        }
        Ok(())
    };
    let mut drain = |recording: &mut McapRecording| -> Result<bool, RecorderError> {
        drain_samples(recording)?;
        predictions.handle_wakeups()?;
        while let Some(prediction) = predictions.receive()? {
            let receive_ns = monotonic_ns();
            run.add(&prediction, receive_ns)?;
            log.append(&LoggedPrediction::new(&prediction, run.classes(), receive_ns))
                .map_err(io(log.path()))?;
            recording.add_prediction(&prediction, receive_ns)?;
        }
        let mut complete = false;
        while let Some(end) = predictions.receive_end()? {
            complete = run.end(end);
        }
        if complete {
            drain_samples(recording)?;
        }
        Ok(complete)
    };
    let outcome = transport::stop::wait_and_process(&waitset, |id| {
        let step = if id.has_event_from(&chunk_tick) {
            // The listeners are read on the tick too: a wake-up lost between iceoryx2's
            // notifier and listener (see the classifier's WaitSet loop) then holds the
            // predictions up for one tick, not until the classifier gives up on the recorder.
            recording
                .finish_chunk()
                .map_err(RecorderError::from)
                .and_then(|()| drain(&mut recording))
        } else if id.has_event_from(&wakeup) || sample_wakeup.as_ref().is_some_and(|w| id.has_event_from(w)) {
            drain(&mut recording)
        } else {
            return CallbackProgression::Continue;
        };
        match step {
            Ok(false) => CallbackProgression::Continue,
            Ok(true) => CallbackProgression::Stop,
            Err(e) => {
                failure = Some(e);
                CallbackProgression::Stop
            }
        }
    });
    // Whatever stopped the loop, what was received is reported, and the log is where the
    // report says it is.
    if let Some(bytes) = log.restore().map_err(io(log.path()))? {
        common::status!(
            "recorder: warning: {} was removed during the run; its {bytes} bytes were written back from the open file",
            log.path().display()
        );
    }
    let report = run.report();
    report.write(&settings.out)?;
    let finished = recording.finish();
    if let Some(e) = failure {
        return Err(e);
    }
    let files = finished?;
    if let [first, .., last] = &files[..] {
        common::status!(
            "recorder: the recording is {} files, {} to {}",
            files.len(),
            first.display(),
            last.display()
        );
    }
    outcome.map_err(|e| RecorderError::WaitSet(format!("{e:?}")))?;
    Ok(report)
}
