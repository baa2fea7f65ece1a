//! The backends the FMU talks to the card through, chosen by the `backend` parameter:
//! `emulated` (the register-level emulator in this process, the default), and the real
//! cards' [`RealCard`]: `port` (raw port I/O through a device file), `comedi` (libcomedi
//! loaded at run time) and `socket` (a card served by another process, `hw-rig-emulator`).
//! One that cannot open fails with a message naming the backend, the device and the reason.
//! On Windows `port` goes through inpoutx64's DLL (`inpout.rs`), `comedi` is refused, and
//! `socket` is not built (its card server, `hw-rig-emulator`, is Unix code).

pub mod comedi;
#[cfg(unix)]
pub mod port;
#[cfg(windows)]
#[path = "inpout.rs"]
pub mod port;
#[cfg(unix)]
pub mod socket;

use std::time::Duration;

use crate::card::{Card, CardError};
use crate::emulator::{EmulatedRig, EmulatorSettings};
use crate::ranges::{InputRange, OutputRange, RangeError};

pub use comedi::{Comedi, ComediSettings};
pub use port::DevicePort;
#[cfg(unix)]
pub use socket::SocketPort;

#[derive(Debug, thiserror::Error)]
pub enum BackendError {
    #[error("backend {backend}: cannot open {device}: {reason}")]
    Open {
        backend: &'static str,
        device: String,
        reason: String,
    },
    #[error("backend {0:?} is not one of emulated, port, comedi, socket")]
    Unknown(String),
    #[error(transparent)]
    Card(#[from] CardError),
    #[error(transparent)]
    Range(#[from] RangeError),
    #[error("backend comedi, {device}: {function}: {reason}")]
    Comedi {
        device: String,
        function: &'static str,
        reason: String,
    },
}

/// A card outside this process, and everything opening it takes: what the FMU opens, and
/// what its guardian opens again on its own.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum RealCard {
    Port {
        device: String,
        base_address: u64,
    },
    Comedi(ComediSettings),
    /// `session` 0 asks for the card; the guardian joins the FMU's.
    Socket {
        device: String,
        session: u64,
    },
}

/// Whose the card is once opened: the FMU's own claim (a second process is refused it), or
/// its master's, held beside it by the guardian. On Windows the claim is a named mutex
/// that `port` makes, or opens beside the FMU's; on Unix it is the lock on the device
/// node, which the FMU takes after opening and hands to its guardian as a descriptor, so
/// opening is the same for both there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim {
    Own,
    Master,
}

/// Which backend to open, with what only it needs.
#[derive(Debug)]
pub enum BackendChoice {
    Emulated(Box<EmulatorSettings>),
    Real(RealCard),
}

impl RealCard {
    /// The backend's name, as the `backend` parameter gives it.
    pub fn name(&self) -> &'static str {
        match self {
            RealCard::Port { .. } => "port",
            RealCard::Comedi(_) => "comedi",
            RealCard::Socket { .. } => "socket",
        }
    }

    /// The device it opens.
    pub fn device(&self) -> &str {
        match self {
            RealCard::Port { device, .. } | RealCard::Socket { device, .. } => device,
            RealCard::Comedi(settings) => &settings.device,
        }
    }
}

impl BackendChoice {
    pub fn name(&self) -> &'static str {
        match self {
            BackendChoice::Emulated(_) => "emulated",
            BackendChoice::Real(card) => card.name(),
        }
    }

    pub fn device(&self) -> &str {
        match self {
            BackendChoice::Emulated(_) => "the emulated card",
            BackendChoice::Real(card) => card.device(),
        }
    }
}

/// An open card.
#[derive(Debug)]
pub enum Backend {
    Emulated(Box<Card<EmulatedRig>>),
    Port(Card<DevicePort>),
    Comedi(Comedi),
    #[cfg(unix)]
    Socket(Card<SocketPort>),
}

impl Backend {
    /// Opens the chosen backend; `conversion_timeout` bounds each wait for an A/D conversion.
    pub fn open(
        choice: BackendChoice,
        output_range: OutputRange,
        conversion_timeout: Duration,
    ) -> Result<Backend, BackendError> {
        Ok(match choice {
            BackendChoice::Emulated(settings) => Backend::Emulated(Box::new(Card::new(
                EmulatedRig::new(*settings),
                conversion_timeout,
            ))),
            BackendChoice::Real(card) => {
                Backend::open_real(card, output_range, conversion_timeout, Claim::Own)?
            }
        })
    }

    pub fn open_real(
        card: RealCard,
        output_range: OutputRange,
        conversion_timeout: Duration,
        #[cfg_attr(unix, allow(unused_variables))] claim: Claim,
    ) -> Result<Backend, BackendError> {
        Ok(match card {
            RealCard::Port {
                device,
                base_address,
            } => {
                #[cfg(unix)]
                let port = DevicePort::open(&device, base_address)?;
                #[cfg(windows)]
                let port = DevicePort::open(&device, base_address, claim)?;
                Backend::Port(Card::new(port, conversion_timeout))
            }
            RealCard::Comedi(settings) => Backend::Comedi(Comedi::open(settings, output_range)?),
            #[cfg(unix)]
            RealCard::Socket { device, session } => Backend::Socket(Card::new(
                SocketPort::open(&device, session)?,
                conversion_timeout,
            )),
            #[cfg(windows)]
            RealCard::Socket { device, .. } => {
                let reason = "the socket backend is not built for Windows yet (its card server, hw-rig-emulator, is Unix code)";
                return Err(BackendError::Open {
                    backend: "socket",
                    device,
                    reason: reason.to_owned(),
                });
            }
        })
    }

    /// The session a socket backend was granted (0 for the others).
    pub fn session(&self) -> u64 {
        match self {
            #[cfg(unix)]
            Backend::Socket(card) => card.ports().session(),
            _ => 0,
        }
    }

    /// One A/D conversion of `channel` in `range` (V).
    pub fn read_volts(&mut self, channel: u8, range: InputRange) -> Result<f64, BackendError> {
        match self {
            Backend::Emulated(card) => Ok(range.span().to_volts(card.read_ad(channel, range)?)),
            Backend::Port(card) => Ok(range.span().to_volts(card.read_ad(channel, range)?)),
            #[cfg(unix)]
            Backend::Socket(card) => Ok(range.span().to_volts(card.read_ad(channel, range)?)),
            Backend::Comedi(comedi) => comedi.read_volts(channel, range),
        }
    }

    /// Writes `volts` (clamped into the range) to the heater's D/A; returns the code written.
    pub fn write_volts(&mut self, volts: f64, range: OutputRange) -> Result<u16, BackendError> {
        match self {
            Backend::Emulated(card) => write_card(card, volts, range),
            Backend::Port(card) => write_card(card, volts, range),
            #[cfg(unix)]
            Backend::Socket(card) => write_card(card, volts, range),
            Backend::Comedi(comedi) => comedi.write_volts(volts),
        }
    }

    /// The volts of a D/A code `write_volts` returned.
    pub fn output_volts(&self, code: u16, range: OutputRange) -> f64 {
        match self {
            Backend::Comedi(comedi) => comedi.output_volts(code),
            _ => range.span().to_volts(code),
        }
    }

    /// The descriptor open on the card's device node, or `None` for the emulator (its card
    /// is private to the process) and a socket (the process serving it holds the lock).
    #[cfg(unix)]
    pub fn descriptor(&self) -> Option<std::os::fd::RawFd> {
        match self {
            Backend::Emulated(_) | Backend::Socket(_) => None,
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

fn write_card<P: crate::ports::PortIo>(
    card: &mut Card<P>,
    volts: f64,
    range: OutputRange,
) -> Result<u16, BackendError> {
    let code = range.span().to_code(volts, "heater voltage u")?;
    card.write_da(code)?;
    Ok(code)
}
