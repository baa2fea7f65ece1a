//! The watchdog: a thread that turns the heater off when no `fmi2DoStep` follows the
//! last one within its timeout (a master that hangs or dies between steps). The card
//! has no watchdog of its own. It counts only the time between steps, and stops when
//! the FMU is terminated, reset or freed.

use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::rig::{self, SharedRig};

#[derive(Debug, Default)]
struct State {
    /// When the last step returned; `None` before the first and during a step.
    last_step_end: Option<Instant>,
    stop: bool,
}

#[derive(Debug)]
pub struct Watchdog {
    shared: Arc<(Mutex<State>, Condvar)>,
    thread: Option<JoinHandle<()>>,
}

fn lock(shared: &Mutex<State>) -> std::sync::MutexGuard<'_, State> {
    shared.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Watchdog {
    /// Starts watching; it is armed by the first [`Watchdog::step_ends`].
    pub fn start(rig: SharedRig, timeout: Duration) -> std::io::Result<Watchdog> {
        let shared = Arc::new((Mutex::new(State::default()), Condvar::new()));
        let watched = Arc::clone(&shared);
        let thread = std::thread::Builder::new().name("hw_bridge watchdog".to_owned()).spawn(move || {
            let (state, wake) = &*watched;
            let mut guard = lock(state);
            while !guard.stop {
                guard = match guard.last_step_end {
                    None => wake.wait(guard).unwrap_or_else(|p| p.into_inner()),
                    Some(since) if since.elapsed() >= timeout => {
                        let reason = format!("watchdog: no fmi2DoStep within {} s of the last one", timeout.as_secs_f64());
                        let _ = rig::lock(&rig).heater_off(&reason);
                        guard.last_step_end = None;
                        guard
                    }
                    Some(since) => wake.wait_timeout(guard, timeout.saturating_sub(since.elapsed())).unwrap_or_else(|p| p.into_inner()).0,
                };
            }
        })?;
        Ok(Watchdog { shared, thread: Some(thread) })
    }

    /// A step began: the master is here.
    pub fn step_begins(&self) {
        lock(&self.shared.0).last_step_end = None;
    }

    /// A step returned: the master has `timeout` for the next one.
    pub fn step_ends(&self) {
        lock(&self.shared.0).last_step_end = Some(Instant::now());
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
