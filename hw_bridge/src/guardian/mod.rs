//! The guardian: a small process beside the master that turns the heater off when the
//! master can no longer do it. The FMU's own guards (terminate, errors, the watchdog
//! thread) live in the master's process, so a `kill -9` or `TerminateProcess`, a crash
//! anywhere in it, or a freeze (`SIGSTOP`, a debugger's breakpoint, Ctrl-Z) silences them
//! all, and the D/A holds its last value. The guardian opens the card on its own and
//! writes 0 V:
//! - when the FMU's end of their channel closes (the master died); on Unix also when the
//!   kernel's parent-death signal comes (a child of the master still holding that end), on
//!   Windows when the master's process handle is signalled;
//! - when a heartbeat is overdue (the master froze, even between instructions);
//! - when the FMU asks it to (its own write of 0 V failed);
//! - on Unix, on SIGTERM, SIGINT or SIGHUP sent to the guardian itself (on Windows it runs
//!   without a console, so no console event reaches it, and `TerminateProcess`, like
//!   `SIGKILL`, cannot be caught).
//!
//! Then it tells the FMU (whose next step ends with the reason), notes why (in the trace
//! of a socket card, in syslog on Unix, and on its standard error), and holds the heater
//! off: it writes 0 V again every [`watch::HOLD_PERIOD`] until the FMU, having heard the
//! news and written its own 0 V, tells it to stand down, or the master is gone, or it is
//! told to end, or its channel fails. (A master stopped around its own D/A write finishes
//! that write when it goes on, after the guardian's 0; held, the heater is off again
//! within the period even if the master stops once more before it hears.) On a normal end
//! the FMU writes 0 V itself and tells the guardian to stand down.
//!
//! This module is the FMU's half and what both halves share: the orders, the messages
//! and their framing. The platform's own parts (starting the process, the channel, what
//! the guardian waits on) are in `unix.rs` and `windows.rs`; [`watch`] is the guardian's
//! half.

#[cfg_attr(unix, path = "unix.rs")]
#[cfg_attr(windows, path = "windows.rs")]
mod platform;
pub mod watch;

use std::io::{ErrorKind, Read};
use std::path::Path;
use std::time::{Duration, Instant};

use crate::backends::RealCard;

pub use platform::beside_this_library;
#[cfg(unix)]
pub use platform::CardLock;

/// The guardian executable's name (without the platform's `.exe`), beside the FMU's library.
pub const EXECUTABLE: &str = "hw-bridge-guardian";
/// How long the FMU waits for a starting guardian to open the card.
pub const START_TIMEOUT: Duration = Duration::from_secs(5);

/// Messages to the guardian: a heartbeat with the seconds it may wait for the next one
/// (`B`, then an `f64`), stand down without touching the card (`X`), or turn the heater off
/// and exit (`O`).
pub const BEAT: u8 = b'B';
pub const STAND_DOWN: u8 = b'X';
pub const HEATER_OFF: u8 = b'O';
/// The guardian's lines to the FMU.
pub const READY: &str = "ready";
pub const REFUSED: &str = "refused: ";
pub const TOOK_OVER: &str = "took over: ";

/// What the guardian is told at its start (the first line on its channel, as JSON).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Orders {
    pub card: RealCard,
    /// The D/A range code (0: 0 to 5 V, 1: 0 to 10 V).
    pub da_range: i64,
    /// The master's process id: the process whose end the guardian watches for.
    pub master: u32,
}

/// What the guardian did while the FMU was not looking.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum News {
    /// It wrote 0 V to the heater for this reason, and holds it off until it is stood down.
    TookOver(String),
    /// It ended without a word (killed): the heater is in the FMU's hands alone.
    Vanished(String),
}

/// The FMU's handle on its running guardian.
#[derive(Debug)]
pub struct Guardian {
    link: platform::Link,
    /// Bytes read from the guardian that end no line yet.
    pending: Vec<u8>,
    /// Set once it has stood down or vanished: nothing more is sent or heard.
    ended: bool,
    /// Set once it has reported taking over: it holds the heater off until it stands down.
    took_over: bool,
}

/// The longest line on the channel (the orders, the guardian's reports).
const MAX_LINE: usize = 64 * 1024;

/// One line from the channel, without its newline; `None` if it closes first. Read a byte at
/// a time, so that nothing after the line is taken from the stream.
fn read_line(channel: &mut impl Read) -> std::io::Result<Option<Vec<u8>>> {
    let (mut line, mut byte) = (Vec::new(), [0u8]);
    while line.len() <= MAX_LINE {
        match channel.read(&mut byte) {
            Ok(0) => return Ok(None),
            Ok(_) if byte[0] == b'\n' => return Ok(Some(line)),
            Ok(_) => line.push(byte[0]),
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Err(std::io::Error::new(
        ErrorKind::InvalidData,
        format!("a line longer than {MAX_LINE} bytes"),
    ))
}

impl Guardian {
    /// Starts `executable` to guard `orders.card` (on Unix holding the device node's
    /// locked descriptor `lock` too), and waits until it has opened the card.
    pub fn start(
        executable: &Path,
        orders: &Orders,
        #[cfg(unix)] lock: CardLock,
    ) -> Result<Guardian, String> {
        let orders = serde_json::to_string(orders).map_err(|e| e.to_string())? + "\n";
        #[cfg(unix)]
        let link = platform::Link::spawn(executable, lock)?;
        #[cfg(windows)]
        let link = platform::Link::spawn(executable)?;
        let mut guardian = Guardian {
            link,
            pending: Vec::new(),
            ended: false,
            took_over: false,
        };
        // The orders go on the channel, not in the arguments any local user could read.
        if !guardian.link.send(orders.as_bytes()) {
            guardian.ended = true;
            guardian.link.reap(Duration::ZERO);
            return Err(format!(
                "the guardian {} did not take its orders",
                executable.display()
            ));
        }
        match guardian.first_line() {
            Ok(line) if line == READY => Ok(guardian),
            Ok(line) => {
                guardian.ended = true;
                guardian.link.reap(Duration::from_secs(1));
                let reason = line.strip_prefix(REFUSED).unwrap_or(&line);
                Err(format!(
                    "the guardian {} could not open the card: {reason}",
                    executable.display()
                ))
            }
            Err(reason) => {
                guardian.ended = true;
                guardian.link.reap(Duration::ZERO);
                Err(format!(
                    "the guardian {} did not start: {reason}",
                    executable.display()
                ))
            }
        }
    }

    /// The guardian's first line, within [`START_TIMEOUT`]; what follows it stays pending.
    fn first_line(&mut self) -> Result<String, String> {
        let until = Instant::now() + START_TIMEOUT;
        loop {
            if let Some(end) = self.pending.iter().position(|&b| b == b'\n') {
                let line = String::from_utf8_lossy(&self.pending[..end]).into_owned();
                self.pending.drain(..=end);
                return Ok(line);
            }
            if self.pending.len() > MAX_LINE {
                return Err(format!("a line longer than {MAX_LINE} bytes"));
            }
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(format!(
                    "it did not open the card within {} s",
                    START_TIMEOUT.as_secs_f64()
                ));
            }
            if self.link.receive(&mut self.pending, left)? {
                return Err("it exited before it had opened the card".to_owned());
            }
        }
    }

    /// A heartbeat: the guardian acts if no other follows within `allowance`.
    pub fn beat(&self, allowance: Duration) {
        if !self.ended && !self.took_over {
            let mut message = [BEAT; 9];
            message[1..].copy_from_slice(&allowance.as_secs_f64().to_le_bytes());
            self.link.send(&message);
        }
    }

    /// Whether the guardian has acted or gone (once; `None` after that, and while it watches).
    pub fn news(&mut self) -> Option<News> {
        if self.ended || self.took_over {
            return None;
        }
        let closed = self
            .link
            .receive(&mut self.pending, Duration::ZERO)
            .unwrap_or(true);
        let text = String::from_utf8_lossy(&self.pending).into_owned();
        let report = text
            .lines()
            .find_map(|line| line.strip_prefix(TOOK_OVER))
            .map(str::to_owned);
        match (report, closed) {
            // It holds the heater off until the FMU, having written its own 0 V, stands it down.
            (Some(reason), _) => {
                self.took_over = true;
                Some(News::TookOver(reason))
            }
            (None, true) => {
                self.ended = true;
                self.link.reap(Duration::from_secs(1));
                Some(News::Vanished(format!(
                    "the guardian (process {}) ended without turning the heater off",
                    self.link.pid()
                )))
            }
            (None, false) => None,
        }
    }

    /// The FMU has turned the heater off itself (`heater_is_off`) and needs the guardian no
    /// more, or it could not, and the guardian writes 0 V before it exits.
    pub fn stand_down(&mut self, heater_is_off: bool) {
        if self.ended {
            return;
        }
        self.ended = true;
        self.link.send(&[if heater_is_off {
            STAND_DOWN
        } else {
            HEATER_OFF
        }]);
        // Nothing more will come: a guardian that acts on HEATER_OFF, or already holds,
        // sees the end of its channel once it has written its 0, and exits.
        self.link.close();
        self.link.reap(Duration::from_secs(2));
    }
}

impl Drop for Guardian {
    fn drop(&mut self) {
        self.stand_down(false);
    }
}
