//! The recorder's memory over a long recording set: flat from file to file. One test in an
//! executable of its own, so that no other test allocates while it measures.

use common::messages::{GroundTruth, MAX_CHANNELS, RunId, SensorSample};
use recorder::mcap_recording::{McapRecording, RecordingNames, Split};

/// Resident memory of this process, in KiB.
fn resident_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

/// 22 files of 8 MiB of readings (four feet at 400 Hz, a chunk a second, as the recorder
/// writes them): the memory from the third file on stays within 512 KiB (half the soak's
/// bound) of its highest while the second was written, once the writer's buffers had reached
/// their size. Without `recorder::heap`, glibc's dynamic mmap threshold put each file's
/// compression context in the heap, which grew by 1.3 MiB over these files (32 KiB with it).
#[test]
fn a_recording_set_of_many_files_keeps_the_recorders_memory_flat() {
    let dir = std::env::temp_dir().join(format!("recorder-memory-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let names = RecordingNames {
        model: "haptr2-light".into(),
        classes: vec!["sand".into(), "rocks".into()],
        modalities: vec![("force".into(), 0..3), ("torque".into(), 3..6)],
        attention: false,
    };
    let split = Split {
        every: None,
        bytes: Some(8 << 20),
    };
    let mut recording = McapRecording::create(&dir.join("run.mcap"), names, split).unwrap();
    let files = |dir: &std::path::Path| std::fs::read_dir(dir).unwrap().count();
    // The highest resident memory while the second file was written, and afterwards.
    let (mut sequence, mut second, mut highest) = (0_u64, 0, 0);
    while files(&dir) < 22 {
        for stream in 0..4_u32 {
            for _ in 0..400 {
                let mut values = [0.0_f32; MAX_CHANNELS];
                for (k, value) in values.iter_mut().take(6).enumerate() {
                    // Varied values, so that zstd compresses as it does a real recording.
                    *value = ((sequence * 7 + k as u64) % 1000) as f32 * 0.37;
                }
                let sample = SensorSample {
                    sequence,
                    sensor_time_ns: sequence * 2_500_000,
                    publish_time_ns: sequence,
                    publisher_run: RunId(1),
                    stream_id: stream,
                    channel_count: 6,
                    values,
                    evaluation_truth: GroundTruth::stance(0, 3),
                };
                recording.add_sample(&sample, sequence).unwrap();
                sequence += 1;
            }
        }
        recording.finish_chunk().unwrap();
        let (file, resident) = (files(&dir), resident_kib());
        match file {
            1 => {}
            2 => second = second.max(resident),
            _ => highest = highest.max(resident),
        }
    }
    let set = recording.finish().unwrap();
    assert_eq!(set.len(), 22);
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(
        highest <= second + 512,
        "resident memory grew from {second} KiB while the second file was written to {highest} KiB"
    );
}
