//! The guardian's Unix parts. The FMU's half starts the executable `hw-bridge-guardian`
//! (shipped beside the FMU's library) with `posix_spawn`, never a fork of the master, in a
//! process group of its own (a Ctrl-C to the master's group does not reach it), its channel
//! (one end of a socket pair) on descriptor 3 and the card's locked descriptor on 4, so
//! that the lock on the device node is held while either lives. The guardian's half waits
//! on that channel and on a signalfd of the parent-death and termination signals.

use std::ffi::CString;
use std::io::{ErrorKind, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::watch::Event;
use super::EXECUTABLE;

/// The descriptors the guardian finds its channel and the card's lock on.
pub const CHANNEL_FD: RawFd = 3;
pub const LOCK_FD: RawFd = 4;

/// The descriptor open on the card's device node, whose lock the guardian holds too.
pub type CardLock = Option<RawFd>;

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

/// The FMU's end of the channel to its running guardian.
#[derive(Debug)]
pub struct Link {
    channel: UnixStream,
    pid: libc::pid_t,
}

impl Link {
    /// Starts `executable` with its end of a new channel, and `lock` on descriptor 4.
    pub fn spawn(executable: &Path, lock: CardLock) -> Result<Link, String> {
        check_executable(executable)?;
        let (channel, theirs) =
            UnixStream::pair().map_err(|e| format!("cannot make the guardian's channel: {e}"))?;
        let pid = spawn(executable, theirs.as_raw_fd(), lock)?;
        channel
            .set_nonblocking(true)
            .map_err(|e| format!("cannot make the guardian's channel: {e}"))?;
        Ok(Link { channel, pid })
    }

    pub fn pid(&self) -> u32 {
        self.pid as u32
    }

    /// Sends `bytes` whole without waiting; false if the guardian is gone or not reading.
    pub fn send(&self, bytes: &[u8]) -> bool {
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

    /// Appends what the guardian has said to `pending`, waiting up to `wait` for it to say
    /// something; true once its end has closed.
    pub fn receive(&mut self, pending: &mut Vec<u8>, wait: Duration) -> Result<bool, String> {
        if !wait.is_zero() {
            let mut polled = libc::pollfd {
                fd: self.channel.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            let milliseconds = wait.as_millis().min(i32::MAX as u128) as i32;
            // SAFETY: poll on one valid pollfd.
            unsafe { libc::poll(&mut polled, 1, milliseconds) };
        }
        let mut buffer = [0u8; 512];
        loop {
            match self.channel.read(&mut buffer) {
                Ok(0) => return Ok(true),
                Ok(n) => pending.extend_from_slice(&buffer[..n]),
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(false),
                Err(e) => return Err(e.to_string()),
            }
        }
    }

    /// Closes the FMU's sending side: the guardian sees the end of its channel.
    pub fn close(&mut self) {
        let _ = self.channel.shutdown(std::net::Shutdown::Write);
    }

    /// Waits up to `within` for the guardian to exit, then kills it.
    pub fn reap(&mut self, within: Duration) {
        reap(self.pid, within);
    }
}

/// The guardian's side: its channel (descriptor 3) and, once it watches the master, the
/// master's process id and the signalfd of the parent-death and termination signals.
pub struct Watched {
    channel: UnixStream,
    signals: Option<OwnedFd>,
    master: libc::pid_t,
}

impl Watched {
    /// The channel posix_spawn put on descriptor 3, or why the guardian was started wrongly.
    pub fn open() -> Result<Watched, String> {
        // SAFETY: F_GETFD only checks that descriptor 3 is open.
        if unsafe { libc::fcntl(CHANNEL_FD, libc::F_GETFD) } < 0 {
            return Err(format!("no channel on descriptor {CHANNEL_FD}: it is started by the HwBridge FMU, not by hand"));
        }
        // A guardian in the background of a terminal with `stty tostop` is not stopped for
        // writing to it (the write fails instead).
        // SAFETY: setting a signal's disposition to SIG_IGN.
        unsafe { libc::signal(libc::SIGTTOU, libc::SIG_IGN) };
        Ok(Watched {
            // SAFETY: descriptor 3 is ours from here on.
            channel: unsafe { UnixStream::from_raw_fd(CHANNEL_FD) },
            signals: None,
            master: 0,
        })
    }

    /// The orders: the first line on the channel (never an argument, which any local user
    /// could read in /proc, session number and all).
    pub fn orders(&mut self) -> std::io::Result<Option<Vec<u8>>> {
        super::read_line(&mut self.channel)
    }

    /// A line to the FMU; a master gone is no reason to stop.
    pub fn say(&mut self, line: &str) {
        let _ = self.channel.write_all(format!("{line}\n").as_bytes());
    }

    /// Starts watching for the end of `master`, the process that started the guardian.
    pub fn watch_master(&mut self, master: u32) -> Result<(), String> {
        self.signals = Some(signals()?);
        self.master = master as libc::pid_t;
        Ok(())
    }

    /// Why the master is already gone, if it is: it may have died before the parent-death
    /// signal was asked for.
    pub fn master_gone(&self) -> Option<String> {
        // SAFETY: getppid has no preconditions.
        (unsafe { libc::getppid() } != self.master).then(|| {
            format!(
                "the master (process {}) died as its guardian started",
                self.master
            )
        })
    }

    /// The next thing that happens, waiting up to `wait` (for ever if `None`).
    pub fn next(&mut self, wait: Option<Duration>) -> Event {
        let timeout = wait.map_or(-1, |wait| {
            wait.as_millis().min(i32::MAX as u128 - 1) as i32 + 1
        });
        let signals = self.signals.as_ref().map_or(-1, AsRawFd::as_raw_fd);
        let mut polled = [
            libc::pollfd {
                fd: self.channel.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: signals,
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: poll on two pollfds (a negative descriptor is skipped).
        let ready = unsafe { libc::poll(polled.as_mut_ptr(), 2, timeout) };
        if ready < 0 {
            let error = std::io::Error::last_os_error();
            if error.kind() == ErrorKind::Interrupted {
                return Event::Quiet;
            }
            return Event::Failed(format!("the guardian's poll failed: {error}"));
        }
        if polled[1].revents != 0 {
            if let Some(signal) = self.signals.as_ref().and_then(next_signal) {
                if signal as i32 != libc::SIGUSR1 {
                    return Event::Told(format!("the guardian received {}", signal_name(signal)));
                }
                // SAFETY: getppid has no preconditions.
                if unsafe { libc::getppid() } != self.master {
                    return Event::MasterGone(format!(
                        "the master (process {}) died (the kernel's parent-death signal)",
                        self.master
                    ));
                }
            }
        }
        if polled[0].revents != 0 {
            let mut buffer = [0u8; 256];
            return match self.channel.read(&mut buffer) {
                Ok(0) | Err(_) => Event::MasterGone(format!(
                    "the master (process {}) ended: its end of the guardian's channel closed",
                    self.master
                )),
                Ok(n) => Event::Received(buffer[..n].to_vec()),
            };
        }
        Event::Quiet
    }
}

/// A signalfd for the parent-death and termination signals, which are blocked so that
/// they arrive only there.
fn signals() -> Result<OwnedFd, String> {
    // SAFETY: a sigset built with sigemptyset/sigaddset, blocked in this single-threaded
    // process, then read through a new signalfd that we own.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        for signal in [libc::SIGUSR1, libc::SIGTERM, libc::SIGINT, libc::SIGHUP] {
            libc::sigaddset(&mut set, signal);
        }
        libc::sigprocmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
        let fd = libc::signalfd(-1, &set, libc::SFD_CLOEXEC);
        if fd < 0 {
            return Err(format!("signalfd: {}", std::io::Error::last_os_error()));
        }
        // The kernel sends SIGUSR1 when the thread that started us ends; we then look
        // whether the whole master has (a thread of it ending is no reason to act).
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGUSR1 as libc::c_ulong);
        Ok(OwnedFd::from_raw_fd(fd))
    }
}

/// The number of the next signal in the signalfd.
fn next_signal(fd: &OwnedFd) -> Option<u32> {
    // SAFETY: a signalfd_siginfo is what a signalfd read returns, whole.
    unsafe {
        let mut info: libc::signalfd_siginfo = std::mem::zeroed();
        let size = std::mem::size_of::<libc::signalfd_siginfo>();
        (libc::read(fd.as_raw_fd(), (&raw mut info).cast(), size) == size as isize)
            .then_some(info.ssi_signo)
    }
}

fn signal_name(signal: u32) -> &'static str {
    match signal as i32 {
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGHUP => "SIGHUP",
        _ => "a signal",
    }
}

/// Logs a line to syslog (the journal of a lab machine), where it outlives the master.
pub fn log(line: &str) {
    if let Ok(text) = CString::new(line.replace('\0', " ")) {
        // SAFETY: a constant format and a NUL-terminated argument.
        unsafe {
            libc::syslog(
                libc::LOG_WARNING | libc::LOG_USER,
                c"hw-bridge-guardian: %s".as_ptr(),
                text.as_ptr(),
            )
        };
    }
}
