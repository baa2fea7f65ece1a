//! The watchdog: a thread that turns the heater off when no `fmi2DoStep` follows the
//! last one within its timeout (a master that hangs or dies between steps), and when a
//! step runs past its own bound (the step's samples at the wall clock, the largest
//! lateness allowed and the same timeout: a step that does not return). The card has no watchdog of its own.
//! The card is shared behind its mutex: a step holds it only for one register sequence at
//! a time, so the watchdog waits at most that long (the A/D's `conversion_timeout`). A
//! process that is stopped or killed stops this thread too: that is the guardian's half.
//! It stops when the FMU is terminated, reset or freed.

use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::rig::{self, SharedRig};

/// What the watchdog waits for.
#[derive(Debug, Default, Clone, Copy)]
enum Watch {
    /// Nothing yet: before the first step, and after it has acted.
    #[default]
    Idle,
    /// The next step, since the last one returned.
    Between(Instant),
    /// The step in progress to return by its deadline, `bound` after it began.
    InStep { deadline: Instant, bound: Duration },
}

#[derive(Debug, Default)]
struct State {
    watch: Watch,
    /// Why it acted, once it has: the step in progress or the next one ends with it, even
    /// before the card is free for the watchdog to turn the heater off.
    fired: Option<String>,
    stop: bool,
}

#[derive(Debug)]
pub struct Watchdog {
    shared: Arc<(Mutex<State>, Condvar)>,
    thread: Option<JoinHandle<()>>,
}

fn lock(shared: &Mutex<State>) -> std::sync::MutexGuard<'_, State> {
    shared
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Watchdog {
    /// Starts watching; it is armed by the first [`Watchdog::step_begins`].
    pub fn start(rig: SharedRig, timeout: Duration) -> std::io::Result<Watchdog> {
        let shared = Arc::new((Mutex::new(State::default()), Condvar::new()));
        let watched = Arc::clone(&shared);
        let thread = std::thread::Builder::new().name("hw_bridge watchdog".to_owned()).spawn(move || {
            let (state, wake) = &*watched;
            let mut guard = lock(state);
            while !guard.stop {
                let (deadline, reason) = match guard.watch {
                    Watch::Idle => {
                        guard = wake.wait(guard).unwrap_or_else(|p| p.into_inner());
                        continue;
                    }
                    Watch::Between(since) => (since + timeout, format!("watchdog: no fmi2DoStep within {} s of the last one", timeout.as_secs_f64())),
                    Watch::InStep { deadline, bound } => {
                        (deadline, format!("watchdog: fmi2DoStep has not returned within {} s (its samples at the wall clock, max_lateness and watchdog_timeout)", bound.as_secs_f64()))
                    }
                };
                let now = Instant::now();
                if now < deadline {
                    guard = wake.wait_timeout(guard, deadline - now).unwrap_or_else(|p| p.into_inner()).0;
                    continue;
                }
                guard.watch = Watch::Idle;
                guard.fired = Some(reason.clone());
                // The step may hold the card for a register sequence: wait for it without
                // holding the watch, so that the step can still report its end.
                drop(guard);
                let _ = rig::lock(&rig).heater_off(&reason);
                guard = lock(state);
            }
        })?;
        Ok(Watchdog {
            shared,
            thread: Some(thread),
        })
    }

    /// A step began that should return within `bound`.
    pub fn step_begins(&self, bound: Duration) {
        lock(&self.shared.0).watch = Watch::InStep {
            deadline: Instant::now() + bound,
            bound,
        };
        self.shared.1.notify_one();
    }

    /// Why the watchdog turned (or is turning) the heater off, if it has.
    pub fn fired(&self) -> Option<String> {
        lock(&self.shared.0).fired.clone()
    }

    /// A step returned: the master has `timeout` for the next one.
    pub fn step_ends(&self) {
        lock(&self.shared.0).watch = Watch::Between(Instant::now());
        self.shared.1.notify_one();
    }
}

impl Drop for Watchdog {
    fn drop(&mut self) {
        lock(&self.shared.0).stop = true;
        self.shared.1.notify_one();
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}
