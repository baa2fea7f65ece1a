//! Real time: sleeping to absolute deadlines, counted from the start (never from the last
//! wake-up, so lateness does not accumulate), lateness statistics, and the optional
//! real-time scheduling and memory locking that the system may refuse. The clock, the
//! sleep and the scheduling are the platform's (`platform` below): on Linux
//! `clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`, SCHED_FIFO and `mlockall`; on Windows
//! a high-resolution waitable timer (`CREATE_WAITABLE_TIMER_HIGH_RESOLUTION`, or
//! `timeBeginPeriod(1)` where that is refused), and neither of the other two.

pub use platform::{lock_memory, monotonic_ns, raise_to_fifo, sleep_until, FifoScheduling};

/// The deadlines of one run: sample `n` is due at `origin + n * period`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacer {
    origin_ns: i64,
    period_ns: f64,
}

impl Pacer {
    /// Sample 0 is due now; `period` is in wall-clock seconds.
    pub fn starting_now(period: f64) -> Pacer {
        Pacer {
            origin_ns: monotonic_ns(),
            period_ns: period * 1e9,
        }
    }

    pub fn deadline_ns(&self, sample: u64) -> i64 {
        self.origin_ns + (sample as f64 * self.period_ns).round() as i64
    }

    /// Sleeps to the deadline of `sample`; returns the lateness of the wake-up (s, >= 0).
    pub fn wait_for(&self, sample: u64) -> f64 {
        let deadline = self.deadline_ns(sample);
        sleep_until(deadline);
        (monotonic_ns() - deadline).max(0) as f64 * 1e-9
    }
}

/// Whether a sample `lateness` seconds late is an overrun: later than `limit`.
pub fn is_overrun(lateness: f64, limit: f64) -> bool {
    lateness > limit
}

/// Lateness of the samples of one run, and how many were later than allowed.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Lateness {
    pub last: f64,
    pub max: f64,
    pub overruns: u32,
}

impl Lateness {
    /// Counts one sample `lateness` seconds late; an overrun if later than `limit`.
    pub fn record(&mut self, lateness: f64, limit: f64) {
        self.last = lateness;
        self.max = self.max.max(lateness);
        if is_overrun(lateness, limit) {
            self.overruns += 1;
        }
    }
}

/// p-quantile (0..=1) of samples, by the nearest rank; NaN for none.
pub fn quantile(samples: &[f64], p: f64) -> f64 {
    if samples.is_empty() {
        return f64::NAN;
    }
    let mut sorted = samples.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    sorted[rank - 1]
}

#[cfg(unix)]
mod platform {
    /// Nanoseconds on CLOCK_MONOTONIC.
    pub fn monotonic_ns() -> i64 {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid out pointer; CLOCK_MONOTONIC always exists on Linux.
        unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
        ts.tv_sec * 1_000_000_000 + ts.tv_nsec
    }

    /// Sleeps until the absolute CLOCK_MONOTONIC instant `deadline_ns` (returns at once if it passed).
    pub fn sleep_until(deadline_ns: i64) {
        let ts = libc::timespec {
            tv_sec: deadline_ns.div_euclid(1_000_000_000),
            tv_nsec: deadline_ns.rem_euclid(1_000_000_000),
        };
        // SAFETY: a valid timespec; a signal (EINTR) only makes us sleep again to the same instant.
        while unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        } == libc::EINTR
        {}
    }

    /// The scheduling policy of the calling thread before it was raised to SCHED_FIFO;
    /// restored on drop.
    #[derive(Debug)]
    pub struct FifoScheduling {
        policy: libc::c_int,
        param: libc::sched_param,
    }

    /// Raises the calling thread to SCHED_FIFO at `priority` (1..99), or says why not.
    pub fn raise_to_fifo(priority: i32) -> Result<FifoScheduling, String> {
        let mut param = libc::sched_param { sched_priority: 0 };
        // SAFETY: pid 0 is the calling thread; valid pointers.
        let policy = unsafe {
            let policy = libc::sched_getscheduler(0);
            libc::sched_getparam(0, &mut param);
            policy
        };
        let fifo = libc::sched_param {
            sched_priority: priority,
        };
        // SAFETY: as above.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &fifo) } != 0 {
            let error = std::io::Error::last_os_error();
            return Err(format!("SCHED_FIFO at priority {priority} refused ({error}); running under the normal scheduler"));
        }
        Ok(FifoScheduling { policy, param })
    }

    impl Drop for FifoScheduling {
        fn drop(&mut self) {
            // SAFETY: restores what sched_getscheduler gave for this thread.
            unsafe { libc::sched_setscheduler(0, self.policy, &self.param) };
        }
    }

    /// Locks the process's memory (`mlockall(MCL_CURRENT | MCL_FUTURE)`), or says why not.
    pub fn lock_memory() -> Result<(), String> {
        // SAFETY: no pointers.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            let error = std::io::Error::last_os_error();
            return Err(format!(
                "mlockall refused ({error}); page faults may delay samples"
            ));
        }
        Ok(())
    }
}

#[cfg(windows)]
mod platform {
    use std::cell::RefCell;
    use std::sync::OnceLock;
    use std::time::Instant;

    use windows_sys::Win32::Foundation::{CloseHandle, HANDLE, WAIT_OBJECT_0};
    use windows_sys::Win32::Media::{timeBeginPeriod, timeEndPeriod};
    use windows_sys::Win32::System::Threading::{
        CreateWaitableTimerExW, SetWaitableTimer, WaitForSingleObject,
        CREATE_WAITABLE_TIMER_HIGH_RESOLUTION, TIMER_ALL_ACCESS,
    };

    /// Nanoseconds since the first call in this process (`QueryPerformanceCounter`, through `Instant`).
    pub fn monotonic_ns() -> i64 {
        static ORIGIN: OnceLock<Instant> = OnceLock::new();
        ORIGIN.get_or_init(Instant::now).elapsed().as_nanos() as i64
    }

    /// A waitable timer of this thread, closed when the thread ends; `raised` when the
    /// system's timer resolution was raised for it (and is lowered again on drop).
    struct Timer {
        handle: HANDLE,
        raised: bool,
    }

    impl Timer {
        /// High resolution where the system offers it (Windows 10, 1803 on); otherwise an
        /// ordinary timer, with the system's timer resolution raised to 1 ms.
        fn new() -> Timer {
            // SAFETY: no attributes, no name; the handle is checked.
            let high = unsafe {
                CreateWaitableTimerExW(
                    std::ptr::null(),
                    std::ptr::null(),
                    CREATE_WAITABLE_TIMER_HIGH_RESOLUTION,
                    TIMER_ALL_ACCESS,
                )
            };
            if !high.is_null() {
                return Timer {
                    handle: high,
                    raised: false,
                };
            }
            // SAFETY: as above, without the flag; timeBeginPeriod takes a number.
            unsafe {
                let raised = timeBeginPeriod(1) == 0;
                Timer {
                    handle: CreateWaitableTimerExW(
                        std::ptr::null(),
                        std::ptr::null(),
                        0,
                        TIMER_ALL_ACCESS,
                    ),
                    raised,
                }
            }
        }

        /// Waits about `left` ns (never much longer); false if the timer could not be used.
        fn wait(&self, left: i64) -> bool {
            if self.handle.is_null() {
                return false;
            }
            // Negative: a time relative to now, in 100 ns units.
            let due = -(left / 100).max(1);
            // A wait longer than the time left and 100 ms means the timer failed to fire.
            let bound = u32::try_from(left / 1_000_000 + 100).unwrap_or(u32::MAX);
            // SAFETY: a valid timer handle and due time, no completion routine.
            unsafe {
                SetWaitableTimer(self.handle, &due, 0, None, std::ptr::null(), 0) != 0
                    && WaitForSingleObject(self.handle, bound) == WAIT_OBJECT_0
            }
        }
    }

    impl Drop for Timer {
        fn drop(&mut self) {
            // SAFETY: the handle this timer created; the period it raised.
            unsafe {
                if !self.handle.is_null() {
                    CloseHandle(self.handle);
                }
                if self.raised {
                    timeEndPeriod(1);
                }
            }
        }
    }

    thread_local! {
        static TIMER: RefCell<Option<Timer>> = const { RefCell::new(None) };
    }

    /// Sleeps until `deadline_ns` on [`monotonic_ns`] (returns at once if it passed): the
    /// timer is set to the time left, again until the deadline has passed; where the timer
    /// cannot be made or fails, `std::thread::sleep` waits instead.
    pub fn sleep_until(deadline_ns: i64) {
        TIMER.with(|timer| {
            let mut timer = timer.borrow_mut();
            let timer = timer.get_or_insert_with(Timer::new);
            loop {
                let left = deadline_ns - monotonic_ns();
                if left <= 0 {
                    return;
                }
                if !timer.wait(left) {
                    std::thread::sleep(std::time::Duration::from_nanos(left as u64));
                }
            }
        });
    }

    /// Nothing to restore: Windows is never raised.
    #[derive(Debug)]
    pub struct FifoScheduling;

    /// SCHED_FIFO is Linux's; on Windows the thread stays at its priority.
    pub fn raise_to_fifo(priority: i32) -> Result<FifoScheduling, String> {
        Err(format!("realtime_priority {priority}: SCHED_FIFO is Linux's, and this is Windows; running at the normal priority"))
    }

    /// `mlockall` is Linux's; on Windows the memory stays pageable.
    pub fn lock_memory() -> Result<(), String> {
        Err(
            "lock_memory: mlockall is Linux's, and this is Windows; page faults may delay samples"
                .to_owned(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deadlines_count_from_the_origin() {
        let pacer = Pacer {
            origin_ns: 1_000,
            period_ns: 1e8,
        };
        // 1000 ns + 3 * 0.1 s.
        assert_eq!(pacer.deadline_ns(3), 300_001_000);
        // 10,000 samples of 0.1 s are 1000 s exactly, with no drift from adding 0.1 repeatedly.
        assert_eq!(pacer.deadline_ns(10_000), 1_000_000_001_000);
    }

    #[test]
    fn a_wake_up_is_never_before_its_deadline() {
        let pacer = Pacer::starting_now(0.002);
        for sample in 1..=5 {
            pacer.wait_for(sample);
            assert!(monotonic_ns() >= pacer.deadline_ns(sample));
        }
    }

    #[test]
    fn lateness_counts_overruns_above_the_limit() {
        let mut lateness = Lateness::default();
        for late in [0.001, 0.02, 0.005, 0.03] {
            lateness.record(late, 0.01);
        }
        assert_eq!(
            lateness,
            Lateness {
                last: 0.03,
                max: 0.03,
                overruns: 2
            }
        );
    }

    #[cfg(unix)]
    #[test]
    fn a_refused_scheduler_says_why() {
        // Priority 0 is outside SCHED_FIFO's 1..99 for everyone, root included: EINVAL.
        let refusal = raise_to_fifo(0).unwrap_err();
        assert!(
            refusal.starts_with("SCHED_FIFO at priority 0 refused (Invalid argument"),
            "{refusal}"
        );
        assert!(refusal.ends_with("running under the normal scheduler"));
    }

    #[test]
    fn nearest_rank_quantiles() {
        // Nearest rank of 1..=100: p50 is the 50th value, p99 the 99th.
        let samples: Vec<f64> = (1..=100).rev().map(f64::from).collect();
        assert_eq!(
            (
                quantile(&samples, 0.5),
                quantile(&samples, 0.99),
                quantile(&samples, 1.0)
            ),
            (50.0, 99.0, 100.0)
        );
    }
}
