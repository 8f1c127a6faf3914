//! The loop thread's scheduling: real-time (`SCHED_FIFO`, priority [`FIFO_PRIORITY`]) while paced,
//! so that HTTP, stream and MAVLink work on the tokio workers cannot delay a deadline; the normal
//! policy while free-running, where the loop never sleeps and a real-time thread would take a core
//! from everyone. Where the OS refuses (no `CAP_SYS_NICE`, `RLIMIT_RTPRIO` of 0: a container, an
//! unprivileged user), the loop says so once in the log and runs at normal priority.

/// The real-time priority of the paced loop (1–99; low, above every normal thread).
pub const FIFO_PRIORITY: i32 = 10;

/// The policy the loop thread runs under.
#[derive(Debug, Default)]
pub struct Scheduling {
    fifo: bool,
    refused: bool,
}

impl Scheduling {
    /// Switches the calling thread to the policy for `paced` (a system call only on a change).
    pub fn apply(&mut self, paced: bool) {
        if paced == self.fifo || (paced && self.refused) {
            return;
        }
        match set_policy(paced) {
            Ok(()) => {
                self.fifo = paced;
                if paced {
                    tracing::info!(
                        priority = FIFO_PRIORITY,
                        "simulation loop: real-time scheduling (SCHED_FIFO)"
                    );
                }
            }
            Err(e) => {
                self.refused = true;
                tracing::warn!(error = %e, "simulation loop: real-time scheduling refused (needs CAP_SYS_NICE \\
                    or an RLIMIT_RTPRIO); running at normal priority, so load on this machine can delay its ticks");
            }
        }
    }
}

#[cfg(target_os = "linux")]
fn set_policy(fifo: bool) -> std::io::Result<()> {
    let (policy, priority) = if fifo { (libc::SCHED_FIFO, FIFO_PRIORITY) } else { (libc::SCHED_OTHER, 0) };
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: pthread_self() is the calling thread, and `param` lives for the call.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), policy, &raw const param) };
    if rc == 0 { Ok(()) } else { Err(std::io::Error::from_raw_os_error(rc)) }
}

#[cfg(not(target_os = "linux"))]
fn set_policy(_fifo: bool) -> std::io::Result<()> {
    Err(std::io::Error::other("real-time scheduling is only set on Linux"))
}
