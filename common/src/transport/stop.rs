//! What stops a process: SIGINT and SIGTERM (the launcher turns its own death into the
//! latter, through the parent-death signal), nothing else.
//!
//! A blocking wait returns early on any signal, and on Linux also when the process is resumed
//! after a stop (SIGSTOP or Ctrl-Z, then SIGCONT: a debugger, a container pause, a VM snapshot),
//! even with no handler installed. iceoryx2 reports both as an interrupt, alike. The waits here
//! tell them apart and go on after every interrupt that was no stop request, for the rest of
//! their time.
//!
//! ```
//! use core::time::Duration;
//! use common::transport::stop;
//!
//! stop::handle_termination_requests();
//! // Nothing asked this process to stop, so the check says so every time it is asked.
//! assert!(!stop::termination_requested());
//! assert!(!stop::termination_requested());
//! ```

use core::sync::atomic::{AtomicBool, Ordering};
use core::time::Duration;
use std::sync::{Arc, LazyLock, Once};
use std::time::Instant;

use iceoryx2::node::NodeWaitFailure;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetAttachmentId, WaitSetRunError, WaitSetRunResult};
use iceoryx2_bb_posix::signal::SignalHandler;

use super::Ipc;

/// Set by SIGINT or SIGTERM and never cleared. iceoryx2's handler keeps only the last signal
/// that came, and forgets it once asked (its node and WaitSet waits ask): a SIGCONT right after
/// a SIGTERM (a launcher that stops a paused process and resumes it) would overwrite the
/// request, and a second question, from another loop of the same process, would get no.
static REQUESTED: LazyLock<Arc<AtomicBool>> = LazyLock::new(Arc::default);

/// Installs the handlers of SIGINT and SIGTERM now; call it first thing in a process.
/// iceoryx2 installs its own lazily, at a node's first wait, so a termination request that came
/// while the process was starting (the launcher killed, its parent-death SIGTERM arriving
/// during a node's creation) took the default action and left the node's files behind. Caught
/// from the start, the request is seen by that first wait and the process stops cleanly,
/// removing what it created.
pub fn handle_termination_requests() {
    static INSTALLED: Once = Once::new();
    INSTALLED.call_once(|| {
        // iceoryx2's handler first (asking instantiates it, which registers it), so that the
        // flag's handler, installed after, runs first and then hands the signal on to it.
        let _ = SignalHandler::termination_requested();
        for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            if let Err(e) = signal_hook::flag::register(signal, Arc::clone(&REQUESTED)) {
                crate::status!(
                    "warning: cannot install the handler of signal {signal} ({e}); a stop request may be missed if another signal follows it"
                );
            }
        }
    });
}

/// Whether SIGINT or SIGTERM came ([`handle_termination_requests`]); once yes, always yes.
/// A wait that was interrupted by another signal (SIGCONT after a pause, for one) is no stop
/// request.
pub fn termination_requested() -> bool {
    if REQUESTED.load(Ordering::Relaxed) {
        return true;
    }
    // Without the handlers installed, iceoryx2's, if a wait installed it, is all there is.
    let requested = SignalHandler::termination_requested();
    if requested {
        note_request();
    }
    requested
}

fn note_request() {
    REQUESTED.store(true, Ordering::Relaxed);
}

/// A wait ended by SIGINT or SIGTERM.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("stopped by a termination request (SIGINT or SIGTERM)")]
pub struct StopRequested;

/// Sleeps for `duration` on `node`, unless a termination request comes first. An interrupt
/// that was no request (a pause and its SIGCONT) sleeps the rest of the time.
pub fn sleep(node: &Node<Ipc>, duration: Duration) -> Result<(), StopRequested> {
    let started = Instant::now();
    loop {
        if termination_requested() {
            return Err(StopRequested);
        }
        let rest = duration.saturating_sub(started.elapsed());
        match node.wait(rest) {
            Ok(()) => return Ok(()),
            Err(NodeWaitFailure::TerminationRequest) => {
                note_request();
                return Err(StopRequested);
            }
            Err(NodeWaitFailure::Interrupt) if rest.is_zero() && !termination_requested() => return Ok(()),
            Err(NodeWaitFailure::Interrupt) => {}
        }
    }
}

/// [`WaitSet::wait_and_process`], going on after an interrupt that was no termination
/// request: it returns once `handle` stops it, a request came (`TerminationRequest` or
/// `Interrupt`, as iceoryx2 saw it), or the WaitSet fails.
pub fn wait_and_process(
    waitset: &WaitSet<Ipc>,
    mut handle: impl FnMut(WaitSetAttachmentId<Ipc>) -> CallbackProgression,
) -> Result<WaitSetRunResult, WaitSetRunError> {
    loop {
        match waitset.wait_and_process(&mut handle)? {
            WaitSetRunResult::Interrupt if !termination_requested() => {}
            WaitSetRunResult::TerminationRequest => {
                note_request();
                return Ok(WaitSetRunResult::TerminationRequest);
            }
            outcome => return Ok(outcome),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// This test process stopped (SIGSTOP) and resumed (SIGCONT) by another process, as a
    /// debugger or Ctrl-Z and `fg` do, in the middle of a sleep: the sleep lasts its whole time
    /// and the pause is no stop request.
    #[test]
    fn a_pause_and_its_resume_do_not_end_a_sleep() {
        handle_termination_requests();
        let config = crate::transport::config(&format!("stop_test_{}_", std::process::id())).unwrap();
        let node = NodeBuilder::new().config(&config).create::<Ipc>().unwrap();
        let pid = std::process::id();
        let mut pauser = std::process::Command::new("sh")
            .arg("-c")
            .arg(format!(
                "sleep 0.05; kill -STOP {pid}; sleep 0.1; kill -CONT {pid}"
            ))
            .spawn()
            .unwrap();
        let started = Instant::now();
        assert_eq!(sleep(&node, Duration::from_millis(400)), Ok(()));
        assert!(started.elapsed() >= Duration::from_millis(400));
        assert!(pauser.wait().unwrap().success());
        assert!(!termination_requested());
    }
}
