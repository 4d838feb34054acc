//! An MCAP file's recorded readings (`recorder --record-samples`), replayed tick by tick: a
//! robot's run goes back through the pipeline at its recorded rate, faster, or `--max`.
//!
//! The file is read twice, streaming, in memory bounded by its largest record: once when it
//! is opened, to check every reading and learn the streams, the channels and the rate; then
//! as it is replayed. A file that stops being MCAP part-way (cut short by a recorder's SIGKILL,
//! or damaged) is refused, naming where; with `--allow-truncated` it replays up to the damage,
//! its streams end as cut short, and the report says it is incomplete.

use std::fs::File;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use common::dataset::{ChannelStats, Modality, check_sample_rate};
use common::messages::{GroundTruth, MAX_CHANNELS, MAX_STREAMS};
use common::recording_files::recording_set;
use mcap::sans_io::LinearReaderOptions;
use serde::Deserialize;

use super::{Reading, SampleSource, SourceError};

/// A record longer than this is refused rather than buffered (a reading is a few hundred
/// bytes; a chunk is decompressed as a stream).
const RECORD_LIMIT: usize = 16 << 20;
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

/// The reading messages of a recording, one file or a set ([`recording_set`]), in order,
/// each checked.
struct Messages {
    /// The set's files; `path` is the one being read.
    files: Vec<PathBuf>,
    path: PathBuf,
    reader: mcap::io::MessageReader<BufReader<File>>,
    index: u64,
    /// Readings this file says it has channels for; the rest of the file is foreign.
    channels: Option<usize>,
    /// The first reading channel's `modalities` metadata (`force=0..3,torque=3..6`).
    modalities: Option<String>,
}

fn reader_of(path: &Path) -> Result<mcap::io::MessageReader<BufReader<File>>, SourceError> {
    let file = common::input_file::open(path).map_err(|e| invalid(path, e))?;
    let options = LinearReaderOptions::default().with_record_length_limit(RECORD_LIMIT);
    Ok(mcap::io::MessageReader::new_with_options(
        BufReader::new(file),
        options,
    ))
}

impl Messages {
    /// The recording whose first file is `path`, and the files the recorder went on in.
    fn open(path: &Path) -> Result<Self, SourceError> {
        Ok(Self {
            files: recording_set(path),
            path: path.to_owned(),
            reader: reader_of(path)?,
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
                None => {
                    let at = self.files.iter().position(|f| *f == self.path);
                    let Some(next) = at.and_then(|i| self.files.get(i + 1)).cloned() else {
                        return Ok(None);
                    };
                    self.reader = reader_of(&next)?;
                    self.path = next;
                    continue;
                }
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
    /// Why the file ends early (a recorder killed mid-chunk, or damage), if it does.
    truncated: Option<String>,
    /// Why the replay failed although the file was whole when opened (it changed since).
    failed: Option<String>,
    /// The first reading of the next tick, read ahead.
    next: Option<Checked>,
    /// The replay reached its end: the file's, or the damage the check stopped at. Nothing
    /// after it is read, so a replay never holds more ticks than the check counted.
    ended: bool,
}

impl McapReadings {
    /// Opens `path` and checks every reading in it. A file that stops being MCAP part-way, or
    /// whose reading channels hold a message that is not a reading, is refused unless
    /// `allow_truncated` (then it replays up to there); one whose chunks are compressed with a
    /// codec this build does not read always is.
    pub fn open(path: &Path, allow_truncated: bool) -> Result<Self, SourceError> {
        let mut scan = Messages::open(path)?;
        let mut streams = 0;
        let mut ticks = 0u64;
        let mut readings = 0u64;
        let mut last_sequence: Option<u64> = None;
        let mut first_times: Option<(u64, Option<u64>)> = None;
        let mut truncated = None;
        loop {
            let next = match scan.next() {
                Ok(Some(next)) => next,
                Ok(None) => break,
                // A message that is not a reading where readings are: damage too, if allowed.
                Err(e) if allow_truncated => {
                    truncated = Some(e.to_string());
                    break;
                }
                Err(e) => return Err(e),
            };
            let reading = match next {
                Ok(reading) => reading,
                Err(mcap::McapError::UnsupportedCompression(codec)) => {
                    return Err(invalid(
                        &scan.path,
                        format!(
                            "chunks compressed with {codec}, which this build does not read (zstd and uncompressed chunks only): recompress the file with zstd"
                        ),
                    ));
                }
                Err(mcap::McapError::BadMagic) => {
                    return Err(invalid(
                        &scan.path,
                        "not an MCAP file (it does not start with MCAP's magic bytes)",
                    ));
                }
                Err(e) if allow_truncated => {
                    truncated = Some(e.to_string());
                    break;
                }
                Err(e) => {
                    return Err(invalid(
                        &scan.path,
                        format!(
                            "stops being readable MCAP after {readings} readings ({e}): the file is damaged, or was cut short (a recorder killed mid-chunk); --allow-truncated replays what comes before it, reported incomplete"
                        ),
                    ));
                }
            };
            if last_sequence.is_some_and(|last| reading.sequence < last) {
                return Err(invalid(
                    &scan.path,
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
        check_sample_rate(sample_rate_hz)
            .map_err(|why| invalid(path, format!("the first two ticks' sensor_time_ns give a {why}")))?;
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
            failed: None,
            next: None,
            ended: false,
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

impl McapReadings {
    /// The next reading of the replay, `None` at the end. The file was checked when opened:
    /// damage where the check found it ends the replay as cut short; an error anywhere else
    /// means the file changed since, and fails it.
    fn read_on(&mut self) -> Option<Checked> {
        if self.ended {
            return None;
        }
        let error = match self.messages.next() {
            Ok(Some(Ok(reading))) => return Some(reading),
            Ok(None) => None,
            // The check stopped at the first damage: this is it.
            _ if self.truncated.is_some() => None,
            Ok(Some(Err(e))) => Some(e.to_string()),
            Err(e) => Some(e.to_string()),
        };
        self.ended = true;
        let error = error?;
        self.failed = Some(format!(
            "{}: changed while it was replayed: {error}",
            self.path.display()
        ));
        None
    }
}

impl SampleSource for McapReadings {
    fn describe(&self) -> String {
        let end = match &self.truncated {
            Some(why) => format!("; cut short ({why}): replaying what comes before"),
            None => String::new(),
        };
        let set = match self.messages.files.len() {
            1 => String::new(),
            n => format!(" and the {} files the recording went on in", n - 1),
        };
        format!(
            "{}{set}: {} readings on {} streams, {} channels, {} ticks at {:.1} Hz{end}",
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
            None => match self.read_on() {
                Some(reading) => reading,
                None => return false,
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
            current = self.read_on();
        }
        true
    }

    fn failure(&self) -> Option<String> {
        self.failed.clone()
    }

    fn cut_short(&self) -> Option<String> {
        self.truncated.clone()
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
        let mut source = McapReadings::open(&path, false).unwrap();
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
        let err = McapReadings::open(&path, false).err().unwrap().to_string();
        assert!(
            err.contains("stops being readable MCAP after")
                && err.contains("--allow-truncated replays what comes before it"),
            "{err}"
        );
        let mut source = McapReadings::open(&path, true).unwrap();
        assert!(source.describe().contains("cut short"), "{}", source.describe());
        let ticks = all_ticks(&mut source);
        assert!((1..6).contains(&ticks.len()), "{} ticks", ticks.len());
        assert_eq!(ticks.len() as u64, source.tick_count());
        assert!(source.cut_short().is_some() && source.failure().is_none());
        std::fs::remove_file(&path).unwrap();
    }

    /// A reading that is not one (here a value beyond f32) ends an `--allow-truncated`
    /// replay where the check stopped: the readings after it are not replayed.
    #[test]
    fn a_replay_stops_at_the_damage_its_check_found() {
        let path = scratch("damage");
        recording(&path, 5, Some(SAMPLE_SCHEMA), 1e39);
        let mut source = McapReadings::open(&path, true).unwrap();
        assert_eq!(source.tick_count(), 2);
        let ticks = all_ticks(&mut source);
        assert_eq!(ticks.len(), 2);
        assert_eq!(ticks[1][1].values[..3], [1.0, 1.5, -1.0]);
        assert!(!source.next_tick(&mut vec![Reading::default(); 2]));
        let why = source.cut_short().unwrap();
        assert!(
            why.contains("values[1] = 1000000000000000000000000000000000000000"),
            "{why}"
        );
        assert!(source.failure().is_none());
        std::fs::remove_file(&path).unwrap();
    }

    /// A whole, valid file whose chunks use a codec this build lacks (lz4, or any other) is
    /// named as such, not as damage, with or without --allow-truncated.
    #[test]
    fn chunks_in_a_codec_this_build_lacks_are_refused_by_its_name() {
        let path = scratch("codec");
        recording(&path, 6, Some(SAMPLE_SCHEMA), 1.5);
        let bytes = std::fs::read(&path).unwrap();
        let (zstd, other) = (b"\x04\x00\x00\x00zstd", b"\x04\x00\x00\x00brot");
        let mut patched = Vec::new();
        let mut rest = &bytes[..];
        while let Some(at) = rest.windows(zstd.len()).position(|w| w == zstd) {
            patched.extend_from_slice(&rest[..at]);
            patched.extend_from_slice(other);
            rest = &rest[at + zstd.len()..];
        }
        patched.extend_from_slice(rest);
        assert_ne!(patched, bytes, "the recording has zstd chunks");
        std::fs::write(&path, &patched).unwrap();
        for allow_truncated in [false, true] {
            let err = McapReadings::open(&path, allow_truncated)
                .err()
                .unwrap()
                .to_string();
            assert!(
                err.contains("chunks compressed with brot, which this build does not read"),
                "{err}"
            );
        }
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
            let err = McapReadings::open(&path, false).err().unwrap().to_string();
            assert!(
                err.contains(expected) && err.contains(&path.display().to_string()),
                "{err}"
            );
        }
        // Not MCAP at all, and MCAP without readings.
        std::fs::write(&path, b"{\"not\": \"mcap\"}").unwrap();
        let err = McapReadings::open(&path, true).err().unwrap().to_string();
        assert!(err.contains("not an MCAP file"), "{err}");
        let mut writer = mcap::Writer::new(std::io::BufWriter::new(File::create(&path).unwrap())).unwrap();
        writer.finish().unwrap();
        drop(writer);
        let err = McapReadings::open(&path, false).err().unwrap().to_string();
        assert!(
            err.contains("record them with `recorder --record-samples`"),
            "{err}"
        );
        std::fs::remove_file(&path).unwrap();
    }
}
