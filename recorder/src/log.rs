//! The append-only predictions log: one JSON object per line, written and flushed as each
//! prediction arrives, so a crash of the recorder loses nothing it had received.

use std::fs::{File, OpenOptions};
use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use common::messages::{GroundTruth, Prediction};
use serde::{Deserialize, Serialize};

/// One line of the log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoggedPrediction {
    /// The publisher run of the window's readings ([`common::messages::RunId`]: its start on
    /// the monotonic clock, in ns).
    pub publisher_run: u64,
    /// The classifier that formed the window (a restart changes it).
    pub classifier_run: u64,
    pub stream: u32,
    pub window: u64,
    pub first_sample: u64,
    pub last_sample: u64,
    pub class: String,
    /// `null` when the stream carried no ground truth.
    pub true_class: Option<String>,
    /// The true contact the window was confirmed in; `null` for a window outside any contact.
    pub true_contact: Option<u32>,
    pub probabilities: Vec<f32>,
    /// Last reading published -> prediction received, in us.
    pub end_to_end_us: f64,
    pub inference_us: f64,
}

impl LoggedPrediction {
    pub fn new(p: &Prediction, classes: &[String], receive_ns: u64) -> Self {
        let name = |c: u16| {
            classes
                .get(usize::from(c))
                .cloned()
                .unwrap_or_else(|| format!("class {c}"))
        };
        let truth = p.evaluation_truth;
        Self {
            publisher_run: p.publisher_run.0,
            classifier_run: p.classifier_run.0,
            stream: p.stream_id,
            window: p.window_sequence,
            first_sample: p.first_sample_sequence,
            last_sample: p.last_sample_sequence,
            class: name(p.class),
            true_class: (truth.terrain != GroundTruth::NO_TERRAIN).then(|| name(truth.terrain)),
            true_contact: truth.is_stance().then_some(truth.contact),
            probabilities: p.probabilities().to_vec(),
            end_to_end_us: receive_ns.saturating_sub(p.last_sample_publish_ns) as f64 / 1e3,
            inference_us: p.inference_end_ns.saturating_sub(p.inference_start_ns) as f64 / 1e3,
        }
    }
}

/// An append-only JSON-lines file: the predictions' log, and the far side's log of the
/// readings a bridge forwards.
pub struct JsonLinesLog {
    path: PathBuf,
    file: File,
    line: Vec<u8>,
    /// Bytes of the whole lines written: where a line cut short is taken back to.
    whole: u64,
}

impl JsonLinesLog {
    /// Creates (or truncates) the log. It is opened for reading too, so that a log removed
    /// from under the run can be written out again from the open file ([`Self::restore`]).
    pub fn create(path: &Path) -> std::io::Result<Self> {
        let file = OpenOptions::new()
            .create(true)
            .read(true)
            .write(true)
            .truncate(true)
            .open(path)?;
        Ok(Self {
            path: path.to_owned(),
            file,
            line: Vec::with_capacity(512),
            whole: 0,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one line with a single write: the kernel has it once this returns, whatever
    /// happens to the process next. A write that fails part-way (a full disk) is taken back,
    /// so the log holds whole lines only, the last one the last prediction written.
    pub fn append(&mut self, entry: &impl Serialize) -> std::io::Result<()> {
        self.line.clear();
        serde_json::to_writer(&mut self.line, entry)?;
        self.line.push(b'\n');
        if let Err(e) = self.file.write_all(&self.line) {
            self.file.set_len(self.whole)?;
            self.file.seek(SeekFrom::Start(self.whole))?;
            return Err(e);
        }
        self.whole += self.line.len() as u64;
        Ok(())
    }

    /// Puts the log back at its path if it is no longer there (its directory was removed, or
    /// the file replaced, during the run): the open file still holds every line, and they are
    /// copied to a new file at the path, its directory re-created if needed. Returns the bytes
    /// restored, `None` when the path still is this log.
    pub fn restore(&mut self) -> std::io::Result<Option<u64>> {
        let Some(restored) = crate::write_back::write_back(&self.file, &self.path, self.whole)? else {
            return Ok(None);
        };
        self.file = OpenOptions::new().read(true).write(true).open(&self.path)?;
        self.file.seek(SeekFrom::Start(self.whole))?;
        Ok(Some(restored))
    }

    /// Reads a log back (for tests and tools); a last line cut short by a crash mid-write is
    /// reported as an error naming its line number.
    pub fn read(path: &Path) -> Result<Vec<LoggedPrediction>, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        text.lines()
            .enumerate()
            .map(|(i, line)| {
                serde_json::from_str(line).map_err(|e| format!("{}:{}: {e}", path.display(), i + 1))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::messages::{MAX_CLASSES, MAX_MODALITIES, ModelId, RunId};

    fn example() -> Prediction {
        let mut probabilities = [0.0; MAX_CLASSES];
        probabilities[1] = 0.75;
        probabilities[0] = 0.25;
        Prediction {
            window_sequence: 3,
            first_sample_sequence: 100,
            last_sample_sequence: 259,
            last_sample_publish_ns: 1_000,
            last_sample_receive_ns: 2_000,
            inference_start_ns: 3_000,
            inference_end_ns: 5_500,
            publish_time_ns: 6_000,
            publisher_run: RunId(10),
            classifier_run: RunId(20),
            model: ModelId::new("m", 1),
            stream_id: 2,
            class: 1,
            class_count: 2,
            evaluation_truth: GroundTruth::stance(0, 17),
            probabilities,
            modality_weights: [0.0; MAX_MODALITIES],
            engine: common::engine::Engine::Native.code(),
            reserved: 0,
        }
    }

    /// Set in the copy of this test that runs under a file size limit.
    const FULL_DISK_DIR: &str = "RECORDER_TEST_FULL_DISK_DIR";

    #[test]
    fn a_full_disk_leaves_whole_lines_only() {
        let classes = vec!["sand".to_owned(), "tiles".to_owned()];
        let entry = LoggedPrediction::new(&example(), &classes, 11_000);
        if let Some(dir) = std::env::var_os(FULL_DISK_DIR) {
            // In the limited copy: lines until the limit refuses one.
            let path = Path::new(&dir).join("predictions.jsonl");
            let mut log = JsonLinesLog::create(&path).unwrap();
            let written = (0..10_000).take_while(|_| log.append(&entry).is_ok()).count();
            assert!((1..10_000).contains(&written), "{written} lines before the limit");
            assert!(log.append(&entry).is_err());
            assert_eq!(JsonLinesLog::read(&path).unwrap().len(), written);
            return;
        }
        // The limit stands in for a full disk: a write past it is cut short with EFBIG (once
        // SIGXFSZ is ignored), as one past the last free block is with ENOSPC.
        let dir = std::env::temp_dir().join(format!("recorder-full-disk-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let copy = std::process::Command::new("sh")
            .arg("-c")
            .arg("ulimit -f 8 && trap '' XFSZ && exec \"$0\" --exact log::tests::a_full_disk_leaves_whole_lines_only")
            .arg(std::env::current_exe().unwrap())
            .env(FULL_DISK_DIR, &dir)
            // Pipes, not files: the limit would cut the copy's own output short when the
            // tests' output goes to a file.
            .output()
            .unwrap();
        let back = JsonLinesLog::read(&dir.join("predictions.jsonl"));
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(
            copy.status.success(),
            "{:?}\n{}{}",
            copy.status,
            String::from_utf8_lossy(&copy.stdout),
            String::from_utf8_lossy(&copy.stderr)
        );
        assert!(back.unwrap().len() > 1);
    }

    #[test]
    fn a_log_removed_during_the_run_is_put_back_whole() {
        let dir = std::env::temp_dir().join(format!("recorder-removed-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("predictions.jsonl");
        let classes = vec!["sand".to_owned(), "tiles".to_owned()];
        let entry = LoggedPrediction::new(&example(), &classes, 11_000);
        let mut log = JsonLinesLog::create(&path).unwrap();
        assert_eq!(log.restore().unwrap(), None);
        log.append(&entry).unwrap();
        log.append(&entry).unwrap();
        // The output directory deleted and re-created under the run.
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::create_dir_all(&dir).unwrap();
        log.append(&entry).unwrap();
        let restored = log.restore().unwrap().unwrap();
        assert_eq!(restored, std::fs::metadata(&path).unwrap().len());
        // It goes on at the restored path.
        log.append(&entry).unwrap();
        assert_eq!(JsonLinesLog::read(&path).unwrap().len(), 4);
        assert_eq!(log.restore().unwrap(), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn every_appended_line_reads_back() {
        let dir = std::env::temp_dir().join(format!("recorder-log-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("predictions.jsonl");
        let classes = vec!["sand".to_owned(), "tiles".to_owned()];
        let prediction = example();
        let mut log = JsonLinesLog::create(&path).unwrap();
        for _ in 0..3 {
            log.append(&LoggedPrediction::new(&prediction, &classes, 11_000))
                .unwrap();
        }
        let back = JsonLinesLog::read(&path).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back[0].class, "tiles");
        assert_eq!(back[0].true_class.as_deref(), Some("sand"));
        assert_eq!(back[0].true_contact, Some(17));
        assert_eq!(back[0].end_to_end_us, 10.0);
        assert_eq!(back[0].inference_us, 2.5);
        assert_eq!(back[0].probabilities, vec![0.25, 0.75]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
