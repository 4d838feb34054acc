//! One fuzz target per parser of untrusted input. Each must return an error, never panic,
//! allocate by the input or let a non-finite value through: what it accepts is checked here.
//!
//! `cargo test -p fuzz --release` runs each for one second after its corpus; the campaign of
//! one million inputs per target is
//! `BOLERO_RANDOM_ITERATIONS=1000000 cargo test -p fuzz --release -- --test-threads 1`
//! (docs/fuzzing.md).
//!
//! Targets that read several files take a tagged input: its first byte picks the file (modulo
//! their number) that the rest of the input replaces; the other files are the seed's own.

use std::path::{Path, PathBuf};

use common::dataset::WindowSet;
use fuzz::{Scratch, fuzz, repository};
use terrain_data::dataset_files::{LoadedDataset, load_dataset, write_dataset};
use terrain_data::published::{borealtc, putany, qcat};
use terrain_data::synthetic::SyntheticConfig;
use terrain_inference::TerrainModel;

fn read(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn write(path: &Path, bytes: &[u8]) {
    std::fs::write(path, bytes).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

fn fixture(path: &str) -> PathBuf {
    repository().join("common/data/tests/fixtures").join(path)
}

/// The first `lines` lines of a text file (a seed small enough to parse a million times).
fn head(path: &Path, lines: usize) -> Vec<u8> {
    let text = String::from_utf8(read(path)).unwrap_or_default();
    let mut out: String = text.lines().take(lines).collect::<Vec<_>>().join("\n");
    out.push('\n');
    out.into_bytes()
}

fn tagged(tag: u8, bytes: Vec<u8>) -> Vec<u8> {
    let mut out = vec![tag];
    out.extend(bytes);
    out
}

/// Splits a tagged input into the file it names (of `count`) and that file's bytes.
fn untag(input: &[u8], count: usize) -> (usize, &[u8]) {
    match input.split_first() {
        Some((&tag, rest)) => (usize::from(tag) % count, rest),
        None => (0, input),
    }
}

fn assert_finite(set: &WindowSet, what: &str) {
    assert!(
        set.windows.iter().all(|v| v.is_finite()),
        "{what}: a non-finite value was let through"
    );
}

fn assert_dataset_finite(data: &LoadedDataset) {
    for (name, set) in [
        ("train", &data.dataset.train),
        ("validation", &data.dataset.validation),
        ("test", &data.dataset.test),
    ] {
        assert_finite(set, name);
    }
    let stats = &data.normalisation;
    assert!(
        stats.mean.iter().chain(&stats.std).all(|v| v.is_finite()),
        "non-finite statistics"
    );
}

#[test]
fn putany_pickle() {
    let dir = fixture("putany");
    let mut seeds: Vec<Vec<u8>> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "pkl"))
        .map(|p| read(&p))
        .collect();
    seeds.sort();
    let work = Scratch::new("putany");
    let path = work.join("input.pkl");
    fuzz("putany_pickle", seeds, |input| {
        write(&path, input);
        if let Ok(data) = putany::read_putany(&path) {
            assert_dataset_finite(&data);
        }
    });
}

/// A data set directory as `terrain synth` writes it (manifest.json and one npz per split),
/// from a campaign small enough to read a million times.
fn small_dataset(dir: &Path) -> Vec<PathBuf> {
    let mut config = SyntheticConfig::with_seed(0);
    config.walks_per_terrain = [3; 8];
    config.walk_duration_s = (2.0, 2.0);
    let windows = terrain_data::synthetic::synthetic_dataset(&config).unwrap();
    write_dataset(&LoadedDataset::from_dataset(windows.dataset), dir).unwrap();
    ["manifest.json", "train.npz", "validation.npz", "test.npz"]
        .map(|f| dir.join(f))
        .to_vec()
}

#[test]
fn npz_and_manifest() {
    let seed_dir = Scratch::new("npz-seed");
    let files = small_dataset(&seed_dir);
    let originals: Vec<Vec<u8>> = files.iter().map(|f| read(f)).collect();
    let seeds = originals
        .iter()
        .enumerate()
        .map(|(i, bytes)| tagged(i as u8, bytes.clone()))
        .collect();
    let work = Scratch::new("npz");
    let spec = work.display().to_string();
    fuzz("npz_and_manifest", seeds, |input| {
        let (which, bytes) = untag(input, files.len());
        for (i, (file, original)) in files.iter().zip(&originals).enumerate() {
            let name = file.file_name().unwrap_or_default();
            write(&work.join(name), if i == which { bytes } else { original });
        }
        if let Ok(data) = load_dataset(&spec) {
            assert_dataset_finite(&data);
        }
    });
}

#[test]
fn borealtc_csv() {
    let class_dir = fixture("borealtc/ASPHALT");
    // Two seconds of the IMU (50 Hz) and of the wheels (20 Hz): the same stretch of time.
    let seeds = vec![
        tagged(0, head(&class_dir.join("imu_00.csv"), 101)),
        tagged(1, head(&class_dir.join("pro_00.csv"), 41)),
    ];
    let originals: Vec<Vec<u8>> = seeds.iter().map(|s| s[1..].to_vec()).collect();
    let work = Scratch::new("borealtc");
    let names = ["imu_00.csv", "pro_00.csv"];
    for (name, original) in names.iter().zip(&originals) {
        write(&work.join(name), original);
    }
    assert!(
        borealtc::read_run(&work, "00", 0, "asphalt").is_ok(),
        "the seed must be a valid run"
    );
    fuzz("borealtc_csv", seeds, |input| {
        let (which, bytes) = untag(input, names.len());
        for (i, (name, original)) in names.iter().zip(&originals).enumerate() {
            write(&work.join(name), if i == which { bytes } else { original });
        }
        if let Ok((run, rate)) = borealtc::read_run(&work, "00", 0, "asphalt") {
            assert!(run.samples.iter().all(|v| v.is_finite()), "non-finite sample");
            assert!(rate.is_finite() && rate > 0.0, "rate {rate}");
        }
    });
}

#[test]
fn qcat_csv() {
    let seeds = vec![
        tagged(0, read(&fixture("qcat/0_1_legSensors_raw.csv"))),
        tagged(1, read(&fixture("qcat/0_1_legSensors_imu.csv"))),
    ];
    let work = Scratch::new("qcat");
    let path = work.join("input.csv");
    fuzz("qcat_csv", seeds, |input| {
        let (which, bytes) = untag(input, 2);
        write(&path, bytes);
        let columns = if which == 0 {
            qcat::FORCE_COLUMNS
        } else {
            qcat::IMU_COLUMNS
        };
        if let Ok(trials) = qcat::read_trials(&path, columns.clone()) {
            for values in trials.values() {
                assert!(values.iter().all(|v| v.is_finite()), "non-finite value");
                assert_eq!(values.len() % columns.len(), 0, "a partial row");
            }
        }
    });
}

/// Loads a model file and, if it loads, runs it on one window: a file that loads must also
/// run (a DTW-KNN file with a zero normalisation std used to panic here).
fn load_and_run(path: &Path) {
    if let Ok(model) = TerrainModel::load(path, 1) {
        let window = vec![0.5f32; model.input_len()];
        if let Ok(inference) = model.infer(&window) {
            assert!(
                inference.probabilities.iter().all(|p| p.is_finite()),
                "non-finite probabilities"
            );
        }
    }
}

#[test]
fn classical_model_file() {
    let seeds: Vec<Vec<u8>> = fuzz::corpus("classical_model").iter().map(|p| read(p)).collect();
    let work = Scratch::new("classical");
    let path = work.join("model.safetensors");
    fuzz("classical_model", seeds, |input| {
        write(&path, input);
        load_and_run(&path);
    });
}

#[test]
fn onnx_model() {
    let seeds = vec![read(&repository().join("models/haptr2-light.onnx"))];
    let work = Scratch::new("onnx");
    let path = work.join("model.onnx");
    fuzz("onnx_model", seeds, |input| {
        write(&path, input);
        load_and_run(&path);
    });
}

#[test]
fn launcher_toml() {
    let seeds = vec![read(&repository().join("pipeline/example.toml"))];
    let work = Scratch::new("toml");
    let path = work.join("run.toml");
    fuzz("launcher_toml", seeds, |input| {
        write(&path, input);
        if let Ok(config) = pipeline::config::PipelineConfig::from_file(&path)
            && config.publisher.replay.validate().is_ok()
        {
            let _ = config.commands();
        }
    });
}

/// `pipeline run`'s command line, one argument per line of the input, merged on the
/// defaults as the launcher does, then checked and turned into the processes' arguments.
#[test]
fn launcher_command_line() {
    use clap::{Args, FromArgMatches};
    use pipeline::config::{PipelineConfig, RunArgs};
    let model = repository().join("models/haptr2-light.onnx");
    let seeds = [
        "--duration\n5\n--speed\n4\n--bridge\nrobot-1\n--record-samples\n--walks-per-terrain\n1",
        "--max\n--mcap\nruns/x/run.mcap\n--allow-truncated\n--prediction-readers\n2",
    ]
    .map(|line| format!("--model\n{}\n{line}", model.display()).into_bytes())
    .to_vec();
    fuzz("launcher_command_line", seeds, |input| {
        let text = String::from_utf8_lossy(input);
        let command = RunArgs::augment_args(clap::Command::new("run").no_binary_name(true));
        let Ok(matches) = command.try_get_matches_from(text.lines()) else {
            return;
        };
        let Ok(args) = RunArgs::from_arg_matches(&matches) else {
            return;
        };
        if let Ok(config) = args.into_config(PipelineConfig::default(), &matches) {
            let replay = &config.publisher.replay;
            assert!(
                replay.validate().is_ok(),
                "a merged run that does not validate: {replay:?}"
            );
            let _ = config.commands();
        }
    });
}

/// A recording as the recorder writes it with `--record-samples`: three ticks of two streams.
fn small_recording(path: &Path) {
    use common::messages::{GroundTruth, MAX_CHANNELS, RunId, SensorSample};
    use recorder::mcap_recording::{McapRecording, RecordingNames};
    let names = RecordingNames {
        model: "seed".into(),
        classes: vec!["sand".into(), "rocks".into()],
        modalities: vec![("force".into(), 0..3), ("torque".into(), 3..6)],
        attention: false,
    };
    let mut recording = McapRecording::create(path, names, recorder::mcap_recording::Split::NEVER).unwrap();
    for sequence in 0..3u64 {
        for stream in 0..2u32 {
            let mut values = [0.0; MAX_CHANNELS];
            values[..6].copy_from_slice(&[1.0, -2.5, 80.0 + sequence as f32, 0.1, 0.2, 0.3]);
            let sample = SensorSample {
                sequence,
                sensor_time_ns: 1_000 + sequence * 2_500_000,
                publish_time_ns: 2_000 + sequence,
                publisher_run: RunId(7),
                stream_id: stream,
                channel_count: 6,
                values,
                evaluation_truth: GroundTruth::stance(1, 4),
            };
            recording.add_sample(&sample, 3_000 + sequence).unwrap();
        }
        recording.finish_chunk().unwrap();
    }
    recording.finish().unwrap();
}

#[test]
fn mcap_recording() {
    use publisher::source::{McapReadings, Reading, SampleSource};
    let work = Scratch::new("mcap");
    let path = work.join("run.mcap");
    small_recording(&path);
    let seeds = vec![read(&path)];
    fuzz("mcap_recording", seeds, |input| {
        write(&path, input);
        if let Ok(mut source) = McapReadings::open(&path, true) {
            let mut readings = vec![Reading::default(); source.stream_count()];
            let mut ticks = 0;
            while source.next_tick(&mut readings) {
                ticks += 1;
                for reading in readings.iter().filter(|r| r.present) {
                    assert!(
                        reading.values.iter().all(|v| v.is_finite()),
                        "a non-finite reading"
                    );
                }
            }
            assert!(
                ticks <= source.tick_count(),
                "{ticks} ticks of {}",
                source.tick_count()
            );
            assert!(source.sample_rate_hz().is_finite() && source.sample_rate_hz() > 0.0);
        }
    });
}

/// What a far bridge hears on a robot's key expressions, one message per line, each line's
/// first byte picking (modulo 4) which key it came on: a prediction (`0`), an end of stream
/// (`1`), a reading (`2`), a health message (`3`). Every line goes through one `Admission`, as in `bridge receive`, and each
/// prediction admitted is turned back into the classifier's, as in `bridge republish`.
#[test]
fn bridge_messages() {
    use bridge::admission::{self, Admission};
    use bridge::message::{BridgedEnd, BridgedPrediction, BridgedSample, Health};
    use common::messages::{MAX_CLASSES, MAX_STREAMS, ModelId};
    let classes: Vec<String> = ["sand", "grass"].map(String::from).to_vec();
    let model = ModelId::new("haptr2-light", 0x558d_a7b0_7a47_2295);
    let lines = [
        r#"0{"publisher_run":7,"classifier_run":8,"stream":1,"window":0,"first_sample":0,"last_sample":159,"class":"sand","true_class":"grass","true_contact":0,"probabilities":[0.75,0.25],"end_to_end_us":412.5,"inference_us":301.0,"model":"haptr2-light","model_digest":"558da7b07a472295","engine":"native","last_sample_publish_ns":1000,"last_sample_receive_ns":1100,"inference_start_ns":1200,"inference_end_ns":1500,"classifier_publish_ns":1600,"bridge_receive_ns":1700,"modality_weights":[0.5,0.5]}"#,
        r#"2{"publisher_run":7,"stream":1,"sequence":20,"sensor_time_ns":5,"publish_time_ns":6,"values":[1.5,-2.0,9.81,0.0,0.1,-0.1]}"#,
        r#"1{"publisher_run":7,"stream":1,"stream_count":2,"samples_sent":160,"samples_unheard":0,"contacts_announced":1,"publisher_end_ns":9,"classifier_run":8,"samples_received":160,"samples_missing":0,"windows_published":1,"windows_discarded":0,"ticks_replayed":40,"source_ticks":40,"end_reason":0}"#,
        r#"3{"uptime_s":1,"received":1,"forwarded":1,"dropped":0,"overwritten":0,"ends_forwarded":1,"ends_dropped":0,"samples_received":1,"samples_forwarded":1,"samples_dropped":0,"samples_overwritten":0,"classifier_connected":true,"last":true}"#,
    ];
    let seeds = vec![lines.join("\n").into_bytes()];
    fuzz("bridge_messages", seeds, |input| {
        let mut admission = Admission::default();
        for line in input.split(|&b| b == b'\n') {
            let Some((&key, payload)) = line.split_first() else {
                continue;
            };
            match key % 4 {
                0 => {
                    let checked = admission::parse::<BridgedPrediction>(payload)
                        .and_then(|p| admission.check_prediction(&p).map(|()| p));
                    if let Ok(p) = checked {
                        let l = &p.logged;
                        assert!((l.stream as usize) < MAX_STREAMS);
                        assert!(!l.probabilities.is_empty() && l.probabilities.len() <= MAX_CLASSES);
                        assert!(l.probabilities.iter().all(|v| (0.0..=1.0).contains(v)));
                        if let Ok(prediction) = p.to_prediction(model, &classes) {
                            assert!(usize::from(prediction.class) < classes.len());
                            assert_eq!(usize::from(prediction.class_count), classes.len());
                            admission.took_prediction(&p);
                        }
                    }
                }
                1 => {
                    if let Ok(end) = admission::parse::<BridgedEnd>(payload) {
                        let _ = admission.admit(&end, Admission::check_end, Admission::took_end);
                    }
                }
                2 => {
                    let admitted = admission::parse::<BridgedSample>(payload).and_then(|r| {
                        admission.admit(&r, Admission::check_reading, Admission::took_reading)?;
                        Ok(r)
                    });
                    if let Ok(reading) = admitted {
                        assert!(
                            reading.values.iter().all(|v| v.is_finite()),
                            "a non-finite reading"
                        );
                    }
                }
                _ => {
                    if let Ok(health) = admission::parse::<Health>(payload) {
                        let _ = admission.admit(&health, Admission::check_health, Admission::took_health);
                    }
                }
            }
        }
    });
}
