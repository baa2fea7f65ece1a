//! The open card as the FMU and its watchdog share it: the backend, the code the
//! heater's D/A holds, the safety latch, and the guardian of a real card. Once the heater
//! has been turned off for a reason, the latch refuses every further access, so the last
//! D/A write is code 0 and nothing is written after it until the FMU opens the card again.
//! When the guardian has written that 0 (the master froze and went on), the FMU writes
//! its own 0 after it and latches.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use crate::backends::{Backend, BackendError};
use crate::guardian::{Guardian, News};
use crate::ranges::{InputRange, OutputRange};

#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("the heater was turned off ({0}); the card is not touched again until the FMU is initialised anew")]
    Halted(String),
    #[error(transparent)]
    Backend(#[from] BackendError),
}

#[derive(Debug)]
pub struct Rig {
    backend: Backend,
    output_range: OutputRange,
    heater_code: u16,
    /// Why the heater was turned off for good, once it was.
    halted: Option<String>,
    guardian: Option<Guardian>,
}

/// The rig behind the mutex that the watchdog thread shares.
pub type SharedRig = Arc<Mutex<Rig>>;

/// Locks the rig even if a panic poisoned the mutex: turning the heater off must always work.
pub fn lock(rig: &SharedRig) -> MutexGuard<'_, Rig> {
    rig.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Rig {
    /// Takes over an open card and writes 0 V to the heater.
    pub fn new(backend: Backend, output_range: OutputRange) -> Result<Rig, RigError> {
        let mut rig = Rig {
            backend,
            output_range,
            heater_code: 0,
            halted: None,
            guardian: None,
        };
        rig.heater_code = rig.backend.write_volts(0.0, output_range)?;
        Ok(rig)
    }

    fn check(&self) -> Result<(), RigError> {
        match &self.halted {
            Some(reason) => Err(RigError::Halted(reason.clone())),
            None => Ok(()),
        }
    }

    /// Hands the heater to `guardian` too, from now until the latch closes.
    pub fn guard(&mut self, guardian: Guardian) {
        self.guardian = Some(guardian);
    }

    /// Takes in what the guardian did. Whether it turned the heater off or vanished, the
    /// FMU writes 0 V too and latches: the FMU cannot know whether one of its own writes
    /// came after the guardian's 0 (a guardian sent SIGTERM acts while the master runs),
    /// and a second 0 is harmless.
    fn hear_guardian(&mut self) {
        match self.guardian.as_mut().and_then(Guardian::news) {
            Some(News::TookOver(reason)) => {
                let _ = self.heater_off(&format!("the guardian took over: {reason}"));
            }
            Some(News::Vanished(reason)) => {
                let _ = self.heater_off(&reason);
            }
            None => {}
        }
    }

    /// A heartbeat for the guardian, which acts if none follows within `allowance`;
    /// returns why the rig is halted, if it is (the guardian may have acted meanwhile).
    pub fn beat(&mut self, allowance: Duration) -> Option<String> {
        if let Some(guardian) = &self.guardian {
            guardian.beat(allowance);
        }
        self.halted()
    }

    /// Writes the heater; afterwards, [`Rig::halted`] says whether the guardian had acted.
    pub fn write_heater(&mut self, volts: f64) -> Result<(), RigError> {
        self.check()?;
        self.heater_code = self.backend.write_volts(volts, self.output_range)?;
        self.hear_guardian();
        Ok(())
    }

    pub fn read(&mut self, channel: u8, range: InputRange) -> Result<f64, RigError> {
        self.check()?;
        Ok(self.backend.read_volts(channel, range)?)
    }

    /// Turns the heater off for `reason` and latches; a second call does nothing. Returns
    /// the error of the D/A write if that failed (the latch holds all the same).
    pub fn heater_off(&mut self, reason: &str) -> Result<(), BackendError> {
        self.hear_guardian();
        if self.halted.is_some() {
            return Ok(());
        }
        self.halted = Some(reason.to_owned());
        let written = self.backend.write_volts(0.0, self.output_range);
        if let Ok(code) = written {
            self.heater_code = code;
        }
        if let Some(guardian) = &mut self.guardian {
            guardian.stand_down(written.is_ok());
        }
        written.map(|_| ())
    }

    /// The heater voltage the D/A holds: its code in volts.
    pub fn heater_volts(&self) -> f64 {
        self.backend
            .output_volts(self.heater_code, self.output_range)
    }

    /// Whether the D/A holds a nonzero code.
    pub fn heater_on(&self) -> bool {
        self.heater_code != 0
    }

    /// Why the heater was turned off for good, if it was (by the guardian too).
    pub fn halted(&mut self) -> Option<String> {
        self.hear_guardian();
        self.halted.clone()
    }

    pub fn backend(&self) -> &Backend {
        &self.backend
    }

    pub fn backend_mut(&mut self) -> &mut Backend {
        &mut self.backend
    }
}
