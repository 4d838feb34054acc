//! An MCAP file's recorded readings (`recorder --record-samples`), replayed tick by tick: a
//! robot's run goes back through the pipeline at its recorded rate, faster, or `--max`.
//!
//! The file is read twice, streaming, in memory bounded by its largest record: once when it
//! is opened, to check every reading and learn the streams, the channels and the rate; then
//! as it is replayed. A file cut short by a recorder's SIGKILL replays up to the cut, and the
//! start-up line says so.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use common::dataset::{ChannelStats, Modality};
use common::messages::{GroundTruth, MAX_CHANNELS, MAX_STREAMS};
use mcap::sans_io::LinearReaderOptions;
use serde::Deserialize;

use super::{Reading, SampleSource, SourceError};

/// A record longer than this is refused rather than buffered (a reading is a few hundred
/// bytes; a chunk is decompressed as a stream).
const RECORD_LIMIT: usize = 16 << 20;
/// Sample rates a recording may have: from a slow IMU to a fast F/T sensor, with room.
const RATES_HZ: std::ops::RangeInclusive<f64> = 0.1..=1e6;
/// The schema the recorder gives its reading channels.
const SAMPLE_SCHEMA: &str = "terrain.SensorReading";

/// The topic of a stream's readings, `/terrain/stream/N/sample`.
fn stream_of(topic: &str) -> Option<u32> {
    topic
        .strip_prefix("/terrain/stream/")?
        .strip_suffix("/sample")?
        .parse()
        .ok()
}

#[derive(Debug, Deserialize)]
struct RecordedTruth {
    terrain_index: Option<u16>,
    in_stance: u8,
    contact: Option<u32>,
}

#[derive(Debug, Deserialize)]
struct RecordedReading {
    stream: u32,
    sequence: u64,
    sensor_time_ns: u64,
    values: Vec<f64>,
    truth: RecordedTruth,
}

/// One reading, checked.
struct Checked {
    stream: usize,
    sequence: u64,
    sensor_time_ns: u64,
    values: [f32; MAX_CHANNELS],
    truth: GroundTruth,
}

fn invalid(path: &Path, what: impl std::fmt::Display) -> SourceError {
    SourceError::Empty(format!("{}: {what}", path.display()))
}

/// The reading messages of one file, in file order, each checked.
struct Messages {
    path: PathBuf,
    reader: mcap::io::MessageReader<BufReader<File>>,
    index: u64,
    /// Readings this file says it has channels for; the rest of the file is foreign.
    channels: Option<usize>,
    /// The first reading channel's `modalities` metadata (`force=0..3,torque=3..6`).
    modalities: Option<String>,
}

impl Messages {
    fn open(path: &Path) -> Result<Self, SourceError> {
        let file = File::open(path).map_err(|e| invalid(path, e))?;
        let options = LinearReaderOptions::default().with_record_length_limit(RECORD_LIMIT);
        Ok(Self {
            path: path.to_owned(),
            reader: mcap::io::MessageReader::new_with_options(BufReader::new(file), options),
            index: 0,
            channels: None,
            modalities: None,
        })
    }

    /// The next reading: `Ok(None)` at the end of the file, `Ok(Some(Err))` where the file
    /// stops being MCAP (cut short by a crash), `Err` for a message on a reading channel that
    /// is not a reading.
    fn next(&mut self) -> Result<Option<Result<Checked, mcap::McapError>>, SourceError> {
        loop {
            let message = match self.reader.next() {
                None => return Ok(None),
                Some(Err(e)) => return Ok(Some(Err(e))),
                Some(Ok(message)) => message,
            };
            let Some(stream) = stream_of(&message.channel.topic) else {
                // A prediction, or another tool's channel: not a reading.
                continue;
            };
            self.index += 1;
            let at = || {
                format!(
                    "{} message {} on {}",
                    self.path.display(),
                    self.index,
                    message.channel.topic
                )
            };
            match &message.channel.schema {
                Some(schema)
                    if schema.name == SAMPLE_SCHEMA && message.channel.message_encoding == "json" => {}
                Some(schema) => {
                    return Err(SourceError::Empty(format!(
                        "{}: schema {:?} in {:?}, expected {SAMPLE_SCHEMA:?} in \"json\"",
                        at(),
                        schema.name,
                        message.channel.message_encoding
                    )));
                }
                None => {
                    return Err(SourceError::Empty(format!(
                        "{}: the channel has no schema, expected {SAMPLE_SCHEMA:?}",
                        at()
                    )));
                }
            }
            let reading: RecordedReading = serde_json::from_slice(&message.data)
                .map_err(|e| SourceError::Empty(format!("{}: {e}", at())))?;
            if reading.stream != stream || stream as usize >= MAX_STREAMS {
                return Err(SourceError::Empty(format!(
                    "{}: stream {} (expected the topic's, below {MAX_STREAMS})",
                    at(),
                    reading.stream
                )));
            }
            let n = reading.values.len();
            if n == 0 || n > MAX_CHANNELS || self.channels.is_some_and(|c| c != n) {
                return Err(SourceError::Empty(format!(
                    "{}: {n} values, expected {}",
                    at(),
                    self.channels
                        .map_or(format!("1 to {MAX_CHANNELS}"), |c| c.to_string())
                )));
            }
            if self.channels.is_none() {
                self.modalities = message.channel.metadata.get("modalities").cloned();
            }
            self.channels = Some(n);
            let mut values = [0f32; MAX_CHANNELS];
            for (i, (slot, &v)) in values.iter_mut().zip(&reading.values).enumerate() {
                let narrow = v as f32;
                if !narrow.is_finite() {
                    return Err(SourceError::Empty(format!(
                        "{}: values[{i}] = {v}, expected a finite 32-bit float",
                        at()
                    )));
                }
                *slot = narrow;
            }
            let truth = match (
                reading.truth.terrain_index,
                reading.truth.in_stance,
                reading.truth.contact,
            ) {
                (None, _, _) => GroundTruth::UNKNOWN,
                (Some(terrain), 0, _) => GroundTruth::swing(terrain),
                (Some(terrain), _, Some(contact)) => GroundTruth::stance(terrain, contact),
                (Some(_), _, None) => {
                    return Err(SourceError::Empty(format!(
                        "{}: in stance without a contact",
                        at()
                    )));
                }
            };
            return Ok(Some(Ok(Checked {
                stream: stream as usize,
                sequence: reading.sequence,
                sensor_time_ns: reading.sensor_time_ns,
                values,
                truth,
            })));
        }
    }
}

/// An MCAP recording's readings.
pub struct McapReadings {
    path: PathBuf,
    messages: Messages,
    streams: usize,
    channels: usize,
    sample_rate_hz: f64,
    modalities: Vec<Modality>,
    ticks: u64,
    readings: u64,
    /// Why the file ends early (a recorder killed mid-chunk), if it does.
    truncated: Option<String>,
    /// The first reading of the next tick, read ahead.
    next: Option<Checked>,
}

impl McapReadings {
    /// Opens `path` and checks every reading in it.
    pub fn open(path: &Path) -> Result<Self, SourceError> {
        let mut scan = Messages::open(path)?;
        let mut streams = 0;
        let mut ticks = 0u64;
        let mut readings = 0u64;
        let mut last_sequence: Option<u64> = None;
        let mut first_times: Option<(u64, Option<u64>)> = None;
        let mut truncated = None;
        while let Some(next) = scan.next()? {
            let reading = match next {
                Ok(reading) => reading,
                Err(e) => {
                    truncated = Some(e.to_string());
                    break;
                }
            };
            if last_sequence.is_some_and(|last| reading.sequence < last) {
                return Err(invalid(
                    path,
                    format!(
                        "message {}: sequence {} after {}, expected the readings in the order they were sent",
                        scan.index,
                        reading.sequence,
                        last_sequence.unwrap_or_default()
                    ),
                ));
            }
            if last_sequence != Some(reading.sequence) {
                ticks += 1;
                // The rate: from the first two ticks' sensor times.
                first_times = match first_times {
                    None => Some((reading.sensor_time_ns, None)),
                    Some((t0, None)) => Some((t0, Some(reading.sensor_time_ns))),
                    done => done,
                };
            }
            last_sequence = Some(reading.sequence);
            streams = streams.max(reading.stream + 1);
            readings += 1;
        }
        let channels = scan.channels.ok_or_else(|| {
            let cut = truncated.as_ref().map_or(String::new(), |why| format!(" before it ends ({why})"));
            invalid(
                path,
                format!("no /terrain/stream/N/sample channel with readings{cut} (record them with `recorder --record-samples`)"),
            )
        })?;
        let sample_rate_hz = match first_times {
            Some((t0, Some(t1))) if t1 > t0 => 1e9 / (t1 - t0) as f64,
            _ => {
                return Err(invalid(
                    path,
                    "the first two ticks' sensor_time_ns do not increase: expected at least two ticks, in time order",
                ));
            }
        };
        if !RATES_HZ.contains(&sample_rate_hz) {
            return Err(invalid(
                path,
                format!(
                    "the first two ticks' sensor_time_ns give {sample_rate_hz} Hz, expected {} to {} Hz",
                    RATES_HZ.start(),
                    RATES_HZ.end()
                ),
            ));
        }
        let modalities = parse_modalities(path, scan.modalities.as_deref().unwrap_or_default(), channels)?;
        Ok(Self {
            path: path.to_owned(),
            messages: Messages::open(path)?,
            streams,
            channels,
            sample_rate_hz,
            modalities,
            ticks,
            readings,
            truncated,
            next: None,
        })
    }
}

/// The modalities the recorder wrote in its reading channels' metadata (`force=0..3,...`).
fn parse_modalities(path: &Path, text: &str, channels: usize) -> Result<Vec<Modality>, SourceError> {
    let mut modalities = Vec::new();
    for item in text.split(',').filter(|s| !s.is_empty()) {
        let parsed = item.split_once('=').and_then(|(name, range)| {
            let (start, end) = range.split_once("..")?;
            let (start, end) = (start.parse::<usize>().ok()?, end.parse::<usize>().ok()?);
            (start < end && end <= channels).then(|| Modality::new(name, start..end))
        });
        modalities.push(parsed.ok_or_else(|| {
            invalid(
                path,
                format!("channel metadata modalities: {item:?}, expected NAME=START..END within {channels} channels"),
            )
        })?);
    }
    Ok(modalities)
}

impl SampleSource for McapReadings {
    fn describe(&self) -> String {
        let end = match &self.truncated {
            Some(why) => format!("; cut short ({why}): replaying what comes before"),
            None => String::new(),
        };
        format!(
            "{}: {} readings on {} streams, {} channels, {} ticks at {:.1} Hz{end}",
            self.path.display(),
            self.readings,
            self.streams,
            self.channels,
            self.ticks,
            self.sample_rate_hz
        )
    }

    fn stream_count(&self) -> usize {
        self.streams
    }

    fn channel_count(&self) -> usize {
        self.channels
    }

    fn sample_rate_hz(&self) -> f64 {
        self.sample_rate_hz
    }

    fn modalities(&self) -> Vec<Modality> {
        self.modalities.clone()
    }

    fn tick_count(&self) -> u64 {
        self.ticks
    }

    fn training_stats(&self) -> Result<ChannelStats, SourceError> {
        Err(invalid(
            &self.path,
            "a recording carries no training statistics, the unit of --bias, --load and --noise",
        ))
    }

    fn next_tick(&mut self, readings: &mut [Reading]) -> bool {
        let first = match self.next.take() {
            Some(first) => first,
            // The file was checked when opened: an error now (the file changed) ends the replay.
            None => match self.messages.next() {
                Ok(Some(Ok(reading))) => reading,
                _ => return false,
            },
        };
        for reading in readings.iter_mut() {
            reading.present = false;
        }
        let tick = first.sequence;
        let mut current = Some(first);
        while let Some(reading) = current.take() {
            if reading.sequence != tick {
                self.next = Some(reading);
                break;
            }
            if let Some(slot) = readings.get_mut(reading.stream) {
                slot.values = reading.values;
                slot.truth = reading.truth;
                slot.present = true;
            }
            current = match self.messages.next() {
                Ok(Some(Ok(reading))) => Some(reading),
                _ => None,
            };
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;

    fn scratch(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("mcap-readings-{}-{name}.mcap", std::process::id()))
    }

    /// A recording as the recorder writes it: `ticks` ticks of two streams at 400 Hz, three
    /// channels, the second value of each reading replaced by `value` at tick 2.
    fn recording(path: &Path, ticks: u64, schema: Option<&str>, value: f64) {
        let mut writer = mcap::Writer::new(std::io::BufWriter::new(File::create(path).unwrap())).unwrap();
        let schema_id = schema.map_or(0, |name| writer.add_schema(name, "jsonschema", b"{}").unwrap());
        let metadata = BTreeMap::from([("modalities".to_owned(), "force=0..2,torque=2..3".to_owned())]);
        let channels: Vec<u16> = (0..2)
            .map(|s| {
                writer
                    .add_channel(
                        schema_id,
                        &format!("/terrain/stream/{s}/sample"),
                        "json",
                        &metadata,
                    )
                    .unwrap()
            })
            .collect();
        let prediction = writer
            .add_channel(0, "/terrain/stream/0/prediction", "json", &BTreeMap::new())
            .unwrap();
        for tick in 0..ticks {
            for (stream, &channel_id) in channels.iter().enumerate() {
                let second = if tick == 2 { value } else { 1.5 };
                let message = serde_json::json!({
                    "stream": stream,
                    "sequence": tick,
                    "sensor_time_ns": 1_000_000 + tick * 2_500_000,
                    "values": [tick as f64, second, -(stream as f64)],
                    "truth": { "terrain": "sand", "terrain_index": 3, "in_stance": 1, "contact": 7 },
                    "publisher_run": 9,
                });
                let header = mcap::records::MessageHeader {
                    channel_id,
                    sequence: tick as u32,
                    log_time: tick,
                    publish_time: tick,
                };
                writer
                    .write_to_known_channel(&header, message.to_string().as_bytes())
                    .unwrap();
            }
            // Predictions interleave; the replay reads past them.
            let header = mcap::records::MessageHeader {
                channel_id: prediction,
                sequence: 0,
                log_time: tick,
                publish_time: tick,
            };
            writer.write_to_known_channel(&header, b"{}").unwrap();
            writer.flush().unwrap();
        }
        writer.finish().unwrap();
    }

    fn all_ticks(source: &mut McapReadings) -> Vec<Vec<Reading>> {
        let mut readings = vec![Reading::default(); source.stream_count()];
        let mut ticks = Vec::new();
        while source.next_tick(&mut readings) {
            ticks.push(readings.clone());
        }
        ticks
    }

    #[test]
    fn a_recording_replays_tick_by_tick_at_its_recorded_rate() {
        let path = scratch("whole");
        recording(&path, 5, Some(SAMPLE_SCHEMA), 1.5);
        let mut source = McapReadings::open(&path).unwrap();
        assert_eq!(
            (source.stream_count(), source.channel_count(), source.tick_count()),
            (2, 3, 5)
        );
        assert_eq!(source.sample_rate_hz(), 400.0);
        assert_eq!(
            source.modalities(),
            [Modality::new("force", 0..2), Modality::new("torque", 2..3)]
        );
        assert!(
            source
                .describe()
                .ends_with("10 readings on 2 streams, 3 channels, 5 ticks at 400.0 Hz"),
            "{}",
            source.describe()
        );
        let ticks = all_ticks(&mut source);
        assert_eq!(ticks.len(), 5);
        assert_eq!(ticks[4][1].values[..3], [4.0, 1.5, -1.0]);
        assert_eq!(ticks[4][1].truth, GroundTruth::stance(3, 7));
        assert!(ticks.iter().flatten().all(|r| r.present));
        assert!(source.training_stats().is_err());
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_file_cut_short_replays_its_whole_chunks_and_says_so() {
        let path = scratch("cut");
        recording(&path, 6, Some(SAMPLE_SCHEMA), 1.5);
        let bytes = std::fs::read(&path).unwrap();
        // Cut inside the data, as a SIGKILL mid-write leaves it (the summary is at the end).
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let mut source = McapReadings::open(&path).unwrap();
        assert!(source.describe().contains("cut short"), "{}", source.describe());
        let ticks = all_ticks(&mut source);
        assert!((1..6).contains(&ticks.len()), "{} ticks", ticks.len());
        assert_eq!(ticks.len() as u64, source.tick_count());
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn foreign_and_malformed_recordings_are_refused_by_name() {
        let path = scratch("bad");
        for (schema, value, expected) in [
            (
                None,
                1.5,
                "the channel has no schema, expected \"terrain.SensorReading\"",
            ),
            (Some("foxglove.Log"), 1.5, "schema \"foxglove.Log\""),
            (
                Some(SAMPLE_SCHEMA),
                1e39,
                "message 5 on /terrain/stream/0/sample: values[1] = 1000000000000000000000000000000000000000, expected a finite 32-bit float",
            ),
        ] {
            recording(&path, 4, schema, value);
            let err = McapReadings::open(&path).err().unwrap().to_string();
            assert!(
                err.contains(expected) && err.contains(&path.display().to_string()),
                "{err}"
            );
        }
        // Not MCAP at all, and MCAP without readings.
        std::fs::write(&path, b"{\"not\": \"mcap\"}").unwrap();
        let err = McapReadings::open(&path).err().unwrap().to_string();
        assert!(err.contains("no /terrain/stream/N/sample channel"), "{err}");
        let mut writer = mcap::Writer::new(std::io::BufWriter::new(File::create(&path).unwrap())).unwrap();
        writer.finish().unwrap();
        drop(writer);
        let err = McapReadings::open(&path).err().unwrap().to_string();
        assert!(
            err.contains("record them with `recorder --record-samples`"),
            "{err}"
        );
        std::fs::remove_file(&path).unwrap();
    }
}
