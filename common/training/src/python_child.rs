//! A benchmark's reference implementation in a Python child process (onnxruntime for inference,
//! PyTorch for training): started with a script and arguments, it answers `ready VERSION ...`
//! or `unavailable REASON`, then one line per request. The reference is never a dependency of
//! the product: without the Python package, the benchmark goes on without it and says why.

use std::error::Error;
use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

pub struct PythonChild {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
    /// What the script printed after `ready`.
    pub ready: String,
    /// The package, for messages ("onnxruntime", "torch").
    package: &'static str,
}

impl PythonChild {
    /// Runs `script` with `python` and `args`, writes `input` to its stdin and waits for its
    /// first line. `threads` bounds the OpenMP threads of the libraries under it.
    pub fn start(
        python: &str,
        script: &str,
        args: &[String],
        input: &[u8],
        package: &'static str,
        threads: usize,
    ) -> Result<Self, String> {
        let mut child = Command::new(python)
            .arg("-c")
            .arg(script)
            .args(args)
            .env("OMP_NUM_THREADS", threads.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| format!("cannot start {python}: {e}"))?;
        let mut stdin = child.stdin.take().expect("piped");
        let mut stdout = BufReader::new(child.stdout.take().expect("piped"));
        // The child may have exited already (the package not importable): read its answer
        // whatever the write gave.
        let written = stdin.write_all(input).and_then(|()| stdin.flush());
        let mut line = String::new();
        stdout
            .read_line(&mut line)
            .map_err(|e| format!("no answer from {python}: {e}"))?;
        let line = line.trim();
        let ready = match line.strip_prefix("ready ") {
            Some(ready) => ready.to_owned(),
            None if line.starts_with("unavailable") => {
                let _ = child.wait();
                return Err(format!(
                    "{python} cannot import it ({}); pip install {package}",
                    line["unavailable".len()..].trim()
                ));
            }
            None => {
                let _ = child.kill();
                let _ = child.wait();
                return Err(format!("{python} answered {line:?} ({written:?})"));
            }
        };
        Ok(Self {
            child,
            stdin,
            stdout,
            ready,
            package,
        })
    }

    /// Sends one request line and returns the answer line.
    pub fn ask(&mut self, command: &str) -> Result<String, Box<dyn Error>> {
        writeln!(self.stdin, "{command}")?;
        self.stdin.flush()?;
        let mut line = String::new();
        if self.stdout.read_line(&mut line)? == 0 {
            return Err(format!("{}'s process ended mid-benchmark", self.package).into());
        }
        Ok(line)
    }

    /// Sends `command`, which asks for `n` timed runs, and parses the `n` nanosecond durations.
    pub fn durations(&mut self, command: &str, n: usize) -> Result<Vec<u64>, Box<dyn Error>> {
        let line = self.ask(command)?;
        let times: Vec<u64> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()?;
        if times.len() != n {
            return Err(format!("{} timed {} runs, asked {n}", self.package, times.len()).into());
        }
        Ok(times)
    }
}

impl Drop for PythonChild {
    fn drop(&mut self) {
        let _ = writeln!(self.stdin, "quit");
        let _ = self.stdin.flush();
        let _ = self.child.wait();
    }
}
