//! The backends the FMU talks to the card through, chosen by the `backend` parameter:
//! `emulated` (the register-level emulator, the default), `port` (raw port I/O through
//! a device file) and `comedi` (libcomedi loaded at run time). One that cannot open
//! fails with a message naming the backend, the device and the reason.

pub mod comedi;
pub mod port;

use std::time::Duration;

use crate::card::{Card, CardError};
use crate::emulator::{EmulatedRig, EmulatorSettings};
use crate::ranges::{InputRange, OutputRange, RangeError};

pub use comedi::{Comedi, ComediSettings};
pub use port::DevicePort;

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("backend {backend}: cannot open {device}: {reason}")]
    Open { backend: &'static str, device: String, reason: String },
    #[error("backend {0:?} is not one of emulated, port, comedi")]
    Unknown(String),
    #[error(transparent)]
    Card(#[from] CardError),
    #[error(transparent)]
    Range(#[from] RangeError),
    #[error("backend comedi, {device}: {function}: {reason}")]
    Comedi { device: String, function: &'static str, reason: String },
}

/// Which backend to open, with what only it needs.
#[derive(Debug)]
pub enum BackendChoice {
    Emulated(Box<EmulatorSettings>),
    Port { device: String, base_address: u64 },
    Comedi(ComediSettings),
}

impl BackendChoice {
    /// The backend's name, as the `backend` parameter gives it.
    pub fn name(&self) -> &'static str {
        match self {
            BackendChoice::Emulated(_) => "emulated",
            BackendChoice::Port { .. } => "port",
            BackendChoice::Comedi(_) => "comedi",
        }
    }

    /// The device it opens.
    pub fn device(&self) -> &str {
        match self {
            BackendChoice::Emulated(_) => "the emulated card",
            BackendChoice::Port { device, .. } => device,
            BackendChoice::Comedi(settings) => &settings.device,
        }
    }
}

/// An open card.
#[derive(Debug)]
pub enum Backend {
    Emulated(Box<Card<EmulatedRig>>),
    Port(Card<DevicePort>),
    Comedi(Comedi),
}

impl Backend {
    /// Opens the chosen backend; `conversion_timeout` bounds each wait for an A/D conversion.
    pub fn open(choice: BackendChoice, output_range: OutputRange, conversion_timeout: Duration) -> Result<Backend, BackendError> {
        Ok(match choice {
            BackendChoice::Emulated(settings) => Backend::Emulated(Box::new(Card::new(EmulatedRig::new(*settings), conversion_timeout))),
            BackendChoice::Port { device, base_address } => Backend::Port(Card::new(DevicePort::open(&device, base_address)?, conversion_timeout)),
            BackendChoice::Comedi(settings) => Backend::Comedi(Comedi::open(settings, output_range)?),
        })
    }

    /// One A/D conversion of `channel` in `range` (V).
    pub fn read_volts(&mut self, channel: u8, range: InputRange) -> Result<f64, BackendError> {
        match self {
            Backend::Emulated(card) => Ok(range.span().to_volts(card.read_ad(channel, range)?)),
            Backend::Port(card) => Ok(range.span().to_volts(card.read_ad(channel, range)?)),
            Backend::Comedi(comedi) => comedi.read_volts(channel, range),
        }
    }

    /// Writes `volts` (clamped into the range) to the heater's D/A; returns the code written.
    pub fn write_volts(&mut self, volts: f64, range: OutputRange) -> Result<u16, BackendError> {
        match self {
            Backend::Emulated(card) => write_card(card, volts, range),
            Backend::Port(card) => write_card(card, volts, range),
            Backend::Comedi(comedi) => comedi.write_volts(volts),
        }
    }

    /// The descriptor open on the card's device node, or `None` for the emulator (its card
    /// is private to the process).
    pub fn descriptor(&self) -> Option<std::os::fd::RawFd> {
        match self {
            Backend::Emulated(_) => None,
            Backend::Port(card) => Some(card.ports().descriptor()),
            Backend::Comedi(comedi) => Some(comedi.descriptor()),
        }
    }

    pub fn emulator(&self) -> Option<&EmulatedRig> {
        match self {
            Backend::Emulated(card) => Some(card.ports()),
            _ => None,
        }
    }

    pub fn emulator_mut(&mut self) -> Option<&mut EmulatedRig> {
        match self {
            Backend::Emulated(card) => Some(card.ports_mut()),
            _ => None,
        }
    }
}

fn write_card<P: crate::ports::PortIo>(card: &mut Card<P>, volts: f64, range: OutputRange) -> Result<u16, BackendError> {
    let code = range.span().to_code(volts, "heater voltage u")?;
    card.write_da(code)?;
    Ok(code)
}
