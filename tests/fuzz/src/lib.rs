//! The fuzz harness: every parser of untrusted input is fed inputs mutated from real seeds
//! (the committed fixtures and model files), on stable Rust.
//!
//! bolero's test engine runs under `cargo test`: it draws random values of a type, here a
//! [`Case`] (which seed, and up to [`MAX_MUTATIONS`] [`Mutation`]s of it), for one second per
//! target by default, or `BOLERO_RANDOM_ITERATIONS` of them. Mutating seeds rather than drawing
//! raw bytes is what gets past a format's magic and checksums into the parser's depths (a pickle
//! opcode stream, an npz's array header, a CSV's numbers); the mutations aim at what parsers
//! trip on: boundary integers, tokens such as `NaN`, `1e39` or a lone quote, cut and
//! duplicated spans. A panic fails the test with the case that caused it; an allocation sized by
//! the input past [`MEMORY_LIMIT`] fails too, because the harness caps its own address space;
//! an input that runs for [`HANG_AFTER`] aborts the run and is written out.
//!
//! Every file under `corpus/TARGET/` is replayed first, as the parser's input itself: the
//! inputs that once crashed a parser (kept after the fix) and seeds that are not fixtures.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use bolero::TypeGenerator;

/// Mutations applied to one seed at most.
pub const MAX_MUTATIONS: usize = 8;
/// The address space the fuzzing process may use: an allocation sized by a hostile input
/// fails instead of swapping the machine.
pub const MEMORY_LIMIT: u64 = 8 << 30;

/// One edit of a seed. Offsets wrap around the input's length.
#[derive(Debug, Clone, TypeGenerator)]
pub enum Mutation {
    FlipBit {
        at: u32,
        bit: u8,
    },
    SetByte {
        at: u32,
        value: u8,
    },
    Insert {
        at: u32,
        bytes: Vec<u8>,
    },
    Remove {
        at: u32,
        len: u16,
    },
    Truncate {
        at: u32,
    },
    /// Copies a span elsewhere (a repeated record, an opcode run).
    Duplicate {
        from: u32,
        to: u32,
        len: u16,
    },
    /// Inserts a token that text parsers trip on.
    Token {
        at: u32,
        which: u8,
    },
    /// Overwrites a little-endian integer of 1, 2, 4 or 8 bytes with a boundary value.
    Boundary {
        at: u32,
        width: u8,
        which: u8,
    },
}

/// What text formats (CSV, JSON, TOML) see as trouble.
const TOKENS: &[&str] = &[
    "NaN",
    "nan",
    "inf",
    "-inf",
    "1e39",
    "-1e39",
    "1e300",
    "-1",
    "0",
    "-0",
    "1.5e-45",
    "18446744073709551616",
    "99999999999999999999999",
    "",
    ",",
    ",,",
    "\n",
    "\r\n",
    "\"",
    "'",
    "\0",
    "é",
    "[",
    "]",
    "{",
    "}",
    "=",
    "[[",
    "]]",
    ":",
    "null",
    "true",
    "1_000",
];

/// Integers at the edges of their widths.
const BOUNDARIES: &[u64] = &[
    0,
    1,
    0x7f,
    0x80,
    0xff,
    0x7fff,
    0xffff,
    0x7fff_ffff,
    0xffff_ffff,
    0x7fff_ffff_ffff_ffff,
    u64::MAX,
];

/// A seed and the edits to make to it.
#[derive(Debug, Clone, TypeGenerator)]
pub struct Case {
    pub seed: u16,
    pub mutations: Vec<Mutation>,
}

fn wrap(at: u32, len: usize) -> usize {
    at as usize % (len + 1)
}

impl Mutation {
    fn apply(&self, data: &mut Vec<u8>) {
        let len = data.len();
        match self {
            Mutation::FlipBit { at, bit } => {
                if len > 0 {
                    data[*at as usize % len] ^= 1 << (bit % 8);
                }
            }
            Mutation::SetByte { at, value } => {
                if len > 0 {
                    data[*at as usize % len] = *value;
                }
            }
            Mutation::Insert { at, bytes } => {
                let at = wrap(*at, len);
                data.splice(at..at, bytes.iter().copied().take(64));
            }
            Mutation::Remove { at, len: n } => {
                let at = wrap(*at, len);
                data.drain(at..(at + usize::from(*n)).min(len));
            }
            Mutation::Truncate { at } => data.truncate(wrap(*at, len)),
            Mutation::Duplicate { from, to, len: n } => {
                let from = wrap(*from, len);
                let span: Vec<u8> = data[from..(from + usize::from(*n)).min(len)].to_vec();
                let to = wrap(*to, len);
                data.splice(to..to, span);
            }
            Mutation::Token { at, which } => {
                let at = wrap(*at, len);
                let token = TOKENS[usize::from(*which) % TOKENS.len()];
                data.splice(at..at, token.bytes());
            }
            Mutation::Boundary { at, width, which } => {
                let width = 1usize << (width % 4);
                if len >= width {
                    let at = *at as usize % (len - width + 1);
                    let value = BOUNDARIES[usize::from(*which) % BOUNDARIES.len()];
                    data[at..at + width].copy_from_slice(&value.to_le_bytes()[..width]);
                }
            }
        }
    }
}

impl Case {
    /// The seed this case picks, with its mutations made.
    pub fn input(&self, seeds: &[Vec<u8>]) -> Vec<u8> {
        let mut data = seeds[usize::from(self.seed) % seeds.len()].clone();
        for m in self.mutations.iter().take(MAX_MUTATIONS) {
            m.apply(&mut data);
        }
        data
    }
}

/// The target's committed corpus: `corpus/TARGET/*`, sorted.
pub fn corpus(target: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("corpus").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map(|entries| entries.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    files.retain(|p| p.is_file());
    files.sort();
    files
}

/// Caps this process's address space at [`MEMORY_LIMIT`] (once; idempotent).
pub fn limit_memory() {
    let limit = rustix::process::Rlimit {
        current: Some(MEMORY_LIMIT),
        maximum: None,
    };
    // A limit that cannot be set leaves the target running without it: the harness then only
    // misses the out-of-memory check, which the run's log shows as this warning.
    if let Err(e) = rustix::process::setrlimit(rustix::process::Resource::As, limit) {
        eprintln!("fuzz: could not cap the address space: {e}");
    }
}

/// Runs `target` on its corpus, then on cases mutated from `seeds` until bolero's budget is
/// spent; prints how many inputs ran. Panics (failing the test) with the input that made the
/// parser panic.
pub fn fuzz(target: &str, seeds: Vec<Vec<u8>>, run: impl Fn(&[u8]) + std::panic::RefUnwindSafe) {
    assert!(!seeds.is_empty(), "{target}: no seeds");
    limit_memory();
    let corpus = corpus(target);
    for path in &corpus {
        let Ok(bytes) = std::fs::read(path) else {
            panic!("{}: unreadable corpus file", path.display());
        };
        run(&bytes);
    }
    for seed in &seeds {
        run(seed);
    }
    let inputs = Arc::new(AtomicU64::new(0));
    let current = Arc::new(Mutex::new(Vec::new()));
    let watchdog = Watchdog::start(target, Arc::clone(&inputs), Arc::clone(&current));
    bolero::check!().with_type::<Case>().for_each(|case: &Case| {
        let input = case.input(&seeds);
        if let Ok(mut current) = current.lock() {
            current.clone_from(&input);
        }
        run(&input);
        inputs.fetch_add(1, Ordering::Relaxed);
    });
    drop(watchdog);
    eprintln!(
        "fuzz {target}: {} corpus files, {} seeds, {} mutated inputs, no panic, no hang",
        corpus.len(),
        seeds.len(),
        inputs.load(Ordering::Relaxed)
    );
}

/// An input that runs this long is a hang.
pub const HANG_AFTER: Duration = Duration::from_secs(30);

/// Watches the count of inputs: when it stands still for [`HANG_AFTER`], the input being run
/// is written out and the process aborts, so that a hang ends the campaign with its input
/// rather than stall it silently.
struct Watchdog {
    done: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    fn start(target: &str, inputs: Arc<AtomicU64>, current: Arc<Mutex<Vec<u8>>>) -> Self {
        let done = Arc::new(AtomicBool::new(false));
        let stop = Arc::clone(&done);
        let target = target.to_owned();
        let thread = std::thread::spawn(move || {
            let (mut seen, mut since) = (u64::MAX, Instant::now());
            while !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(200));
                let count = inputs.load(Ordering::Relaxed);
                if count != seen {
                    (seen, since) = (count, Instant::now());
                } else if since.elapsed() >= HANG_AFTER {
                    let path = std::env::temp_dir().join(format!("terrain-fuzz-hang-{target}.bin"));
                    let written = current.lock().map(|input| std::fs::write(&path, &*input));
                    eprintln!(
                        "fuzz {target}: input {count} has run for {HANG_AFTER:?}: a hang; the input is in {} ({written:?})",
                        path.display()
                    );
                    std::process::abort();
                }
            }
        });
        Self {
            done,
            thread: Some(thread),
        }
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// A scratch directory of this process for `target`'s files, removed when dropped. It is in
/// memory (`/dev/shm`) where the machine has it: a target rewrites its files for every input,
/// and on a disk the writeback, not the parser, would set the pace.
pub struct Scratch(PathBuf);

impl Scratch {
    pub fn new(target: &str) -> Self {
        let memory = Path::new("/dev/shm");
        let base = if memory.is_dir() {
            memory.to_owned()
        } else {
            std::env::temp_dir()
        };
        let dir = base.join(format!("terrain-fuzz-{target}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        if let Err(e) = std::fs::create_dir_all(&dir) {
            panic!("{}: {e}", dir.display());
        }
        Self(dir)
    }
}

impl std::ops::Deref for Scratch {
    type Target = Path;

    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The repository's root (the fixtures and model files are found from it).
pub fn repository() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors().nth(2).unwrap_or(here).to_owned()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mutations_edit_within_the_input_and_never_panic_on_an_empty_one() {
        let seeds = vec![b"abcdef".to_vec(), Vec::new()];
        let case = |seed, mutations| Case { seed, mutations };
        assert_eq!(case(0, vec![Mutation::Truncate { at: 3 }]).input(&seeds), b"abc");
        assert_eq!(
            case(0, vec![Mutation::Token { at: 6, which: 4 }]).input(&seeds),
            b"abcdef1e39"
        );
        assert_eq!(
            case(
                0,
                vec![Mutation::Boundary {
                    at: 4,
                    width: 1,
                    which: 10
                }]
            )
            .input(&seeds),
            b"abcd\xff\xff"
        );
        assert_eq!(
            case(
                0,
                vec![Mutation::Duplicate {
                    from: 0,
                    to: 6,
                    len: 2
                }]
            )
            .input(&seeds),
            b"abcdefab"
        );
        for m in [
            Mutation::FlipBit { at: 9, bit: 9 },
            Mutation::SetByte { at: 1, value: 0 },
            Mutation::Remove { at: 0, len: 9 },
            Mutation::Boundary {
                at: 0,
                width: 3,
                which: 0,
            },
        ] {
            assert!(case(1, vec![m]).input(&seeds).is_empty());
        }
    }
}
