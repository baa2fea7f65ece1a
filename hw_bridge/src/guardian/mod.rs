//! The guardian: a small process beside the master that turns the heater off when the
//! master can no longer do it. The FMU's own guards (terminate, errors, the watchdog
//! thread) live in the master's process, so a `kill -9`, a segfault anywhere in it, or a
//! `SIGSTOP` (a debugger's breakpoint, Ctrl-Z) silences them all, and the D/A holds its
//! last value. The guardian opens the card on its own and writes 0 V:
//! - when the FMU's end of their socket pair closes (the master died), or the kernel's
//!   parent-death signal comes (a child of the master still holding that end);
//! - when a heartbeat is overdue (the master froze, even between instructions);
//! - when the FMU asks it to (its own write of 0 V failed);
//! - on SIGTERM, SIGINT or SIGHUP sent to the guardian itself.
//!
//! Then it tells the FMU (whose next step ends with the reason), notes why in the trace of
//! a socket card, in syslog and on its standard error, and holds the heater off: it writes
//! 0 V again every [`watch::HOLD_PERIOD`] until the FMU, having heard the news and written
//! its own 0 V, tells it to stand down, or the master is gone, or it is told to end (SIGTERM,
//! SIGINT, SIGHUP), or its channel fails. (A master stopped around its
//! own D/A write finishes that write when it goes on, after the guardian's 0; held, the
//! heater is off again within the period even if the master stops once more before it
//! hears.) On a normal end the FMU writes 0 V itself and tells the guardian to stand down.
//!
//! This module is the FMU's half: starting the executable `hw-bridge-guardian` (shipped
//! beside the FMU's library) with `posix_spawn`, never a fork of the master, in a process
//! group of its own (a Ctrl-C to the master's group does not reach it), its channel on
//! descriptor 3 (its orders the first line there) and the card's locked descriptor on 4, so that the lock on the device node
//! is held while either lives. [`watch`] is the guardian's half.
//!
//! On Windows the guardian would wait on the master's process handle
//! (`WaitForSingleObject`) in place of the socket pair's end of file; not built yet.

pub mod watch;

use std::ffi::CString;
use std::io::{ErrorKind, Read};
use std::os::fd::{AsRawFd, OwnedFd, RawFd};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::backends::RealCard;

/// The guardian executable's name, beside the FMU's library.
pub const EXECUTABLE: &str = "hw-bridge-guardian";
/// The descriptors the guardian finds its channel and the card's lock on.
pub const CHANNEL_FD: RawFd = 3;
pub const LOCK_FD: RawFd = 4;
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
    channel: UnixStream,
    pid: libc::pid_t,
    /// Bytes read from the guardian that end no line yet.
    pending: Vec<u8>,
    /// Set once it has stood down or vanished: nothing more is sent or heard.
    ended: bool,
    /// Set once it has reported taking over: it holds the heater off until it stands down.
    took_over: bool,
}

/// The executable beside the shared library (or program) this code is linked into.
pub fn beside_this_library() -> Result<PathBuf, String> {
    let mut info: libc::Dl_info = unsafe { std::mem::zeroed() };
    // SAFETY: dladdr only reads the address of a function of this library.
    let found = unsafe { libc::dladdr(beside_this_library as *const libc::c_void, &mut info) };
    if found == 0 || info.dli_fname.is_null() {
        return Err("cannot find the file of the FMU's library (dladdr)".to_owned());
    }
    // SAFETY: dladdr gives a NUL-terminated path that lives as long as the library.
    let library = Path::new(std::ffi::OsStr::from_bytes(
        unsafe { std::ffi::CStr::from_ptr(info.dli_fname) }.to_bytes(),
    ));
    let library = std::fs::canonicalize(library).map_err(|e| {
        format!(
            "cannot resolve the FMU's library {}: {e}",
            library.display()
        )
    })?;
    Ok(library.with_file_name(EXECUTABLE))
}

/// Checks that `executable` can be started; an FMU unpacked by a master that drops the
/// archive's permissions (Python's zipfile does) gets its owner's execute bit back.
fn check_executable(executable: &Path) -> Result<(), String> {
    let metadata = std::fs::metadata(executable).map_err(|e| format!("the guardian {} cannot be found ({e}); it ships beside the FMU's library, and a real card is not driven without it", executable.display()))?;
    if !metadata.is_file() {
        return Err(format!(
            "the guardian {} is {}, not an executable file",
            executable.display(),
            files::kind_name(metadata.file_type())
        ));
    }
    let mode = metadata.permissions().mode();
    if mode & 0o111 == 0 {
        // SAFETY: geteuid has no preconditions.
        let ours = std::os::unix::fs::MetadataExt::uid(&metadata) == unsafe { libc::geteuid() };
        if !ours {
            return Err(format!(
                "the guardian {} is not executable, and not this user's to make so",
                executable.display()
            ));
        }
        std::fs::set_permissions(executable, std::fs::Permissions::from_mode(mode | 0o100))
            .map_err(|e| {
                format!(
                    "the guardian {} is not executable and cannot be made so: {e}",
                    executable.display()
                )
            })?;
    }
    Ok(())
}

/// A copy of `fd` at 10 or above, closed on exec: the source of a `dup2` onto 3 or 4 that
/// is never already 3 or 4 (a `dup2` onto itself would keep close-on-exec).
fn high_copy(fd: RawFd) -> Result<OwnedFd, String> {
    // SAFETY: F_DUPFD_CLOEXEC on an open descriptor returns a new one that we own.
    let copy = unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 10) };
    if copy < 0 {
        return Err(format!(
            "cannot copy a descriptor for the guardian: {}",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: `copy` is a new descriptor owned by nobody else.
    Ok(unsafe { std::os::fd::FromRawFd::from_raw_fd(copy) })
}

/// `posix_spawn` of `executable`, `channel` as descriptor 3 and `lock` as 4, in a new
/// process group, with no signal blocked.
fn spawn(executable: &Path, channel: RawFd, lock: Option<RawFd>) -> Result<libc::pid_t, String> {
    let path = CString::new(executable.as_os_str().as_bytes()).map_err(|_| {
        format!(
            "the guardian's path {} holds a NUL byte",
            executable.display()
        )
    })?;
    let channel = high_copy(channel)?;
    let lock = lock.map(high_copy).transpose()?;
    let argv = [path.as_ptr().cast_mut(), std::ptr::null_mut()];
    extern "C" {
        static environ: *const *mut libc::c_char;
    }
    let mut pid: libc::pid_t = 0;
    // SAFETY: the file actions and attributes are initialised before use and destroyed
    // after; every pointer handed to posix_spawn lives until it returns.
    let status = unsafe {
        let mut actions: libc::posix_spawn_file_actions_t = std::mem::zeroed();
        let mut attributes: libc::posix_spawnattr_t = std::mem::zeroed();
        libc::posix_spawn_file_actions_init(&mut actions);
        libc::posix_spawnattr_init(&mut attributes);
        libc::posix_spawn_file_actions_adddup2(&mut actions, channel.as_raw_fd(), CHANNEL_FD);
        if let Some(lock) = &lock {
            libc::posix_spawn_file_actions_adddup2(&mut actions, lock.as_raw_fd(), LOCK_FD);
        }
        let mut no_signals: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut no_signals);
        libc::posix_spawnattr_setsigmask(&mut attributes, &no_signals);
        libc::posix_spawnattr_setpgroup(&mut attributes, 0);
        libc::posix_spawnattr_setflags(
            &mut attributes,
            (libc::POSIX_SPAWN_SETPGROUP | libc::POSIX_SPAWN_SETSIGMASK) as libc::c_short,
        );
        let status = libc::posix_spawn(
            &mut pid,
            path.as_ptr(),
            &actions,
            &attributes,
            argv.as_ptr(),
            environ,
        );
        libc::posix_spawn_file_actions_destroy(&mut actions);
        libc::posix_spawnattr_destroy(&mut attributes);
        status
    };
    if status != 0 {
        return Err(format!(
            "cannot start the guardian {}: {}",
            executable.display(),
            std::io::Error::from_raw_os_error(status)
        ));
    }
    Ok(pid)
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

/// Waits up to `within` for `pid` to exit, then kills it; reaps it either way.
fn reap(pid: libc::pid_t, within: Duration) {
    let until = Instant::now() + within;
    loop {
        let mut status = 0;
        // SAFETY: waitpid on our own child.
        let reaped = unsafe { libc::waitpid(pid, &mut status, libc::WNOHANG) };
        if reaped != 0 {
            return;
        }
        if Instant::now() >= until {
            // SAFETY: our own child, not yet reaped, so the pid is still its.
            unsafe {
                libc::kill(pid, libc::SIGKILL);
                libc::waitpid(pid, &mut status, 0);
            }
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

impl Guardian {
    /// Starts `executable` to guard `orders.card`, whose device node's locked descriptor
    /// (`lock`) it holds too, and waits until it has opened the card.
    pub fn start(
        executable: &Path,
        orders: &Orders,
        lock: Option<RawFd>,
    ) -> Result<Guardian, String> {
        check_executable(executable)?;
        let (channel, theirs) =
            UnixStream::pair().map_err(|e| format!("cannot make the guardian's channel: {e}"))?;
        let orders = serde_json::to_string(orders).map_err(|e| e.to_string())? + "\n";
        let pid = spawn(executable, theirs.as_raw_fd(), lock)?;
        drop(theirs);
        let mut guardian = Guardian {
            channel,
            pid,
            pending: Vec::new(),
            ended: false,
            took_over: false,
        };
        // The orders go on the channel, not in the arguments any local user could read.
        if !guardian.send(orders.as_bytes()) {
            guardian.ended = true;
            reap(pid, Duration::ZERO);
            return Err(format!(
                "the guardian {} did not take its orders",
                executable.display()
            ));
        }
        match guardian.first_line() {
            Ok(line) if line == READY => {}
            Ok(line) => {
                guardian.ended = true;
                reap(pid, Duration::from_secs(1));
                let reason = line.strip_prefix(REFUSED).unwrap_or(&line);
                return Err(format!(
                    "the guardian {} could not open the card: {reason}",
                    executable.display()
                ));
            }
            Err(reason) => {
                guardian.ended = true;
                reap(pid, Duration::ZERO);
                return Err(format!(
                    "the guardian {} did not start: {reason}",
                    executable.display()
                ));
            }
        }
        guardian
            .channel
            .set_nonblocking(true)
            .map_err(|e| e.to_string())?;
        Ok(guardian)
    }

    fn first_line(&mut self) -> Result<String, String> {
        self.channel
            .set_read_timeout(Some(START_TIMEOUT))
            .map_err(|e| e.to_string())?;
        match read_line(&mut self.channel) {
            Ok(Some(line)) => Ok(String::from_utf8_lossy(&line).into_owned()),
            Ok(None) => Err("it exited before it had opened the card".to_owned()),
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                Err(format!(
                    "it did not open the card within {} s",
                    START_TIMEOUT.as_secs_f64()
                ))
            }
            Err(e) => Err(e.to_string()),
        }
    }

    fn send(&self, bytes: &[u8]) -> bool {
        // SAFETY: send on our open socket; MSG_NOSIGNAL: a gone guardian is an error, not a SIGPIPE.
        let sent = unsafe {
            libc::send(
                self.channel.as_raw_fd(),
                bytes.as_ptr().cast(),
                bytes.len(),
                libc::MSG_NOSIGNAL | libc::MSG_DONTWAIT,
            )
        };
        sent == bytes.len() as isize
    }

    /// A heartbeat: the guardian acts if no other follows within `allowance`.
    pub fn beat(&self, allowance: Duration) {
        if !self.ended && !self.took_over {
            let mut message = [BEAT; 9];
            message[1..].copy_from_slice(&allowance.as_secs_f64().to_le_bytes());
            self.send(&message);
        }
    }

    /// Whether the guardian has acted or gone (once; `None` after that, and while it watches).
    pub fn news(&mut self) -> Option<News> {
        if self.ended || self.took_over {
            return None;
        }
        let mut buffer = [0u8; 512];
        let closed = loop {
            match self.channel.read(&mut buffer) {
                Ok(0) => break true,
                Ok(n) => self.pending.extend_from_slice(&buffer[..n]),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => break false,
                Err(_) => break true,
            }
        };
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
                reap(self.pid, Duration::from_secs(1));
                Some(News::Vanished(format!(
                    "the guardian (process {}) ended without turning the heater off",
                    self.pid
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
        self.send(&[if heater_is_off {
            STAND_DOWN
        } else {
            HEATER_OFF
        }]);
        // Nothing more will come: a guardian that acts on HEATER_OFF, or already holds,
        // sees the end of its channel once it has written its 0, and exits.
        let _ = self.channel.shutdown(std::net::Shutdown::Write);
        reap(self.pid, Duration::from_secs(2));
    }
}

impl Drop for Guardian {
    fn drop(&mut self) {
        self.stand_down(false);
    }
}
