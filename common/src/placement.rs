//! Where and how a robot-side process runs on a robot computer: pinned to chosen CPUs,
//! scheduled `SCHED_FIFO` above every time-shared task, its memory locked in RAM.
//!
//! Each of the three is an option for a machine set up for it (an isolated core, a real-time
//! kernel, a budget of locked memory); none is needed to run the pipeline. The placement is
//! applied to the calling thread before the process starts its others, which inherit it (Linux
//! keeps CPU affinity and scheduling policy per thread, and a new thread takes its creator's).
//! Where the system does not allow a part, the process is refused with what it needs, never
//! started as if it had it.
//!
//! ```no_run
//! use common::placement::Placement;
//!
//! let placement = Placement { cpus: vec![1], fifo_priority: Some(50), lock_memory: true };
//! match placement.apply() {
//!     Ok(()) => println!("{}", placement.describe()),
//!     Err(e) => eprintln!("{e}"),
//! }
//! ```

use rustix::io::Errno;
use rustix::process::{Resource, getrlimit};
use rustix::thread::{CpuSet, sched_getaffinity, sched_setaffinity};
use thread_priority::{
    RealtimeThreadSchedulePolicy, ThreadPriority, ThreadPriorityValue, ThreadSchedulePolicy,
};

/// The highest `SCHED_FIFO` priority Linux has.
pub const MAX_FIFO_PRIORITY: u8 = 99;

/// A process's placement; the default changes nothing.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Placement {
    /// The CPUs to run on (empty: every CPU the system allows).
    pub cpus: Vec<usize>,
    /// `SCHED_FIFO` at this priority, 1 to [`MAX_FIFO_PRIORITY`] (`None`: time-shared).
    pub fifo_priority: Option<u8>,
    /// Every page mapped now and later locked in RAM (`mlockall`): no page of the model, the
    /// buffers or the shared memory is paged out, and none faults in on a window's path.
    pub lock_memory: bool,
}

/// A part of a placement the system refused, with what it needs.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum PlacementError {
    #[error("--cpu {cpu}: not a CPU this process may run on (allowed: {allowed})")]
    Cpu { cpu: usize, allowed: String },
    #[error("--cpu {cpus}: the system refused the CPU set ({errno})")]
    Affinity { cpus: String, errno: Errno },
    #[error("--fifo-priority {priority}: {why}")]
    FifoPriority { priority: u8, why: String },
    #[error("--lock-memory: {why}")]
    LockMemory { why: String },
}

impl Placement {
    /// Whether the placement changes nothing.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }

    /// Applies the placement to the calling thread (and so to the threads it starts): memory
    /// first, so that no later page faults in, then the CPUs, then the policy.
    pub fn apply(&self) -> Result<(), PlacementError> {
        if self.lock_memory {
            let flags = rustix::mm::MlockAllFlags::CURRENT | rustix::mm::MlockAllFlags::FUTURE;
            rustix::mm::mlockall(flags).map_err(|errno| PlacementError::LockMemory {
                why: lock_memory_refusal(errno, getrlimit(Resource::Memlock).current),
            })?;
        }
        if !self.cpus.is_empty() {
            let refused = |errno| PlacementError::Affinity {
                cpus: self.cpu_arguments(),
                errno,
            };
            let allowed = sched_getaffinity(None).map_err(refused)?;
            let mut set = CpuSet::new();
            for &cpu in &self.cpus {
                if cpu >= CpuSet::MAX_CPU || !allowed.is_set(cpu) {
                    return Err(PlacementError::Cpu {
                        cpu,
                        allowed: cpu_list(&allowed),
                    });
                }
                set.set(cpu);
            }
            sched_setaffinity(None, &set).map_err(refused)?;
        }
        if let Some(priority) = self.fifo_priority {
            let refused = |why: String| PlacementError::FifoPriority { priority, why };
            let value = (1..=MAX_FIFO_PRIORITY)
                .contains(&priority)
                .then(|| ThreadPriorityValue::try_from(priority).ok())
                .flatten()
                .ok_or_else(|| refused(format!("expected 1 to {MAX_FIFO_PRIORITY}")))?;
            thread_priority::set_thread_priority_and_policy(
                thread_priority::thread_native_id(),
                ThreadPriority::Crossplatform(value),
                ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
            )
            .map_err(|e| match e {
                thread_priority::Error::OS(code) => refused(fifo_refusal(
                    Errno::from_raw_os_error(code),
                    priority,
                    getrlimit(Resource::Rtprio).current,
                )),
                other => refused(other.to_string()),
            })?;
        }
        Ok(())
    }

    /// The placement in words, for a process's first status line.
    pub fn describe(&self) -> String {
        let mut parts = Vec::new();
        if !self.cpus.is_empty() {
            parts.push(format!("on CPU {}", self.cpu_arguments()));
        }
        if let Some(priority) = self.fifo_priority {
            parts.push(format!("SCHED_FIFO priority {priority}"));
        }
        if self.lock_memory {
            parts.push("memory locked".to_owned());
        }
        if parts.is_empty() {
            "time-shared on any CPU, memory pageable".to_owned()
        } else {
            parts.join(", ")
        }
    }

    /// The CPUs as `--cpu` takes them, `1,3`.
    fn cpu_arguments(&self) -> String {
        let cpus: Vec<String> = self.cpus.iter().map(ToString::to_string).collect();
        cpus.join(",")
    }
}

/// Why `SCHED_FIFO` was refused, and what allows it.
fn fifo_refusal(errno: Errno, priority: u8, rtprio: Option<u64>) -> String {
    if errno == Errno::PERM {
        let limit = rtprio.map_or("unlimited".to_owned(), |l| l.to_string());
        format!(
            "{errno}: SCHED_FIFO needs root, CAP_SYS_NICE (setcap cap_sys_nice+ep on the executable) or a real-time priority limit of at least {priority} (this process's is {limit}: `ulimit -r`, or an rtprio line in /etc/security/limits.conf); in a container, --cap-add SYS_NICE"
        )
    } else {
        format!("the system refused SCHED_FIFO ({errno})")
    }
}

/// Why `mlockall` was refused, and what allows it.
fn lock_memory_refusal(errno: Errno, memlock: Option<u64>) -> String {
    let limit = memlock.map_or("unlimited".to_owned(), |l| format!("{} KiB", l / 1024));
    if errno == Errno::PERM || errno == Errno::NOMEM || errno == Errno::AGAIN {
        format!(
            "{errno}: locking every page needs CAP_IPC_LOCK, or a locked-memory limit above the process's size (this process's is {limit}: `ulimit -l`, or a memlock line in /etc/security/limits.conf)"
        )
    } else {
        format!("the system refused mlockall ({errno})")
    }
}

/// A CPU set as a list, `0-3,6`.
fn cpu_list(set: &CpuSet) -> String {
    let cpus: Vec<usize> = (0..CpuSet::MAX_CPU).filter(|&cpu| set.is_set(cpu)).collect();
    let mut ranges: Vec<String> = Vec::new();
    let mut start = 0;
    while start < cpus.len() {
        let mut end = start;
        while end + 1 < cpus.len() && cpus[end + 1] == cpus[end] + 1 {
            end += 1;
        }
        ranges.push(if end == start {
            cpus[start].to_string()
        } else {
            format!("{}-{}", cpus[start], cpus[end])
        });
        start = end + 1;
    }
    ranges.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(cpus: &[usize]) -> CpuSet {
        let mut set = CpuSet::new();
        for &cpu in cpus {
            set.set(cpu);
        }
        set
    }

    #[test]
    fn cpu_sets_read_as_ranges() {
        assert_eq!(cpu_list(&set(&[0, 1, 2, 3, 6, 8, 9])), "0-3,6,8-9");
        assert_eq!(cpu_list(&set(&[5])), "5");
        assert_eq!(cpu_list(&CpuSet::new()), "");
    }

    #[test]
    fn a_cpu_outside_the_allowed_set_is_refused_by_number() {
        let allowed = cpu_list(&sched_getaffinity(None).unwrap());
        for cpu in [CpuSet::MAX_CPU - 1, CpuSet::MAX_CPU + 5] {
            let placement = Placement {
                cpus: vec![cpu],
                ..Placement::default()
            };
            // In a thread of its own: a placement that applied would stay with the test thread.
            let outcome = std::thread::spawn(move || placement.apply()).join().unwrap();
            assert_eq!(
                outcome,
                Err(PlacementError::Cpu {
                    cpu,
                    allowed: allowed.clone()
                })
            );
        }
    }

    #[test]
    fn a_thread_placed_runs_where_and_how_it_was_placed() {
        let allowed = sched_getaffinity(None).unwrap();
        let last = (0..CpuSet::MAX_CPU).rev().find(|&c| allowed.is_set(c)).unwrap();
        let placement = Placement {
            cpus: vec![last],
            fifo_priority: Some(10),
            lock_memory: false,
        };
        let outcome = std::thread::spawn(move || {
            let applied = placement.apply();
            let policy = thread_priority::thread_schedule_policy();
            (applied, cpu_list(&sched_getaffinity(None).unwrap()), policy)
        })
        .join()
        .unwrap();
        match outcome {
            (Ok(()), cpus, policy) => {
                assert_eq!(cpus, last.to_string());
                assert_eq!(
                    policy.unwrap(),
                    ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo)
                );
            }
            // A machine that does not allow SCHED_FIFO says what it needs.
            (Err(PlacementError::FifoPriority { priority, why }), ..) => {
                assert_eq!(priority, 10);
                assert!(why.contains("CAP_SYS_NICE"), "{why}");
            }
            (Err(other), ..) => panic!("{other}"),
        }
        // The test thread itself was not moved.
        assert_eq!(cpu_list(&sched_getaffinity(None).unwrap()), cpu_list(&allowed));
    }

    #[test]
    fn priorities_outside_fifo_range_are_refused() {
        for priority in [0, 100, 255] {
            let placement = Placement {
                fifo_priority: Some(priority),
                ..Placement::default()
            };
            let err = std::thread::spawn(move || placement.apply())
                .join()
                .unwrap()
                .unwrap_err();
            assert_eq!(
                err.to_string(),
                format!("--fifo-priority {priority}: expected 1 to 99")
            );
        }
    }

    #[test]
    fn refusals_say_what_the_system_needs() {
        let fifo = fifo_refusal(Errno::PERM, 50, Some(0));
        assert!(
            fifo.contains("CAP_SYS_NICE") && fifo.contains("at least 50 (this process's is 0"),
            "{fifo}"
        );
        let lock = lock_memory_refusal(Errno::NOMEM, Some(8 << 20));
        assert!(
            lock.contains("CAP_IPC_LOCK") && lock.contains("this process's is 8192 KiB"),
            "{lock}"
        );
        assert_eq!(
            Placement::default().describe(),
            "time-shared on any CPU, memory pageable"
        );
        let placed = Placement {
            cpus: vec![1, 3],
            fifo_priority: Some(50),
            lock_memory: true,
        };
        assert_eq!(
            placed.describe(),
            "on CPU 1,3, SCHED_FIFO priority 50, memory locked"
        );
        assert!(Placement::default().is_default() && !placed.is_default());
    }
}
