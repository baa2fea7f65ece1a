//! The hardware bridge: the Advantech PCL-818HG card as an FMI 2.0 co-simulation FMU
//! that keeps real time (DESIGN.md section 6, issue 7).
//!
//! - [`ports`]: byte-wide port I/O at `base + offset`, the one thing a card backend needs;
//! - [`ranges`]: volts to and from 12-bit codes for every HG input range and both D/A ranges;
//! - [`card`]: the card's register protocol (one A/D read, one D/A write, digital out);
//! - [`emulator`]: a register-level emulator of the card wired to the heating plant;
//! - [`emulator_server`], [`wire`]: that emulator as a process of its own (`hw-rig-emulator`)
//!   and the bytes the `socket` backend speaks to it;
//! - [`backends`]: emulated, raw port I/O through a device file, comedi, and a socket;
//! - [`rig`]: the backend shared with the watchdog, with the heater's safety latch;
//! - [`pacing`]: absolute-deadline sleeping and lateness statistics;
//! - [`privilege`]: whether the process runs as root, which the rig programs refuse;
//! - [`watchdog`], [`lock`]: the heater goes off when the master goes away; one process per card;
//! - [`guardian`]: the heater goes off when the master's process dies or freezes, from a process of its own;
//! - [`model`]: the FMU itself, [`HwBridge`].
//!
//! On Windows the emulated backend, the pacing (a high-resolution waitable timer), the
//! watchdog, the guardian and every safety path of the FMU's own are the same; `port` goes
//! through inpoutx64's DLL (`backends/inpout.rs`) and a card is claimed by a named mutex,
//! `comedi` is refused, and the emulator process, the `socket` backend and the lock on a
//! device node are Unix code that Windows does not build.

pub mod backends;
pub mod card;
pub mod emulator;
#[cfg(unix)]
pub mod emulator_server;
pub mod guardian;
#[cfg(unix)]
pub mod lock;
pub mod model;
pub mod pacing;
pub mod ports;
pub mod privilege;
pub mod ranges;
pub mod rig;
pub mod watchdog;
#[cfg(unix)]
pub mod wire;

pub use model::HwBridge;
