//! The guardian's half (the process `hw-bridge-guardian`): read its orders, open the card
//! again on its own, say `ready`, then wait on the channel (descriptor 3), the parent-death and termination
//! signals, and the heartbeat's deadline; write 0 V when one of them says the master can no
//! longer, report why, then hold the heater off ([`hold`]) until the FMU has turned it off
//! itself or is gone, and exit. The card's locked descriptor (4) is only held, never used.

use std::io::Write;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use super::{Orders, BEAT, CHANNEL_FD, HEATER_OFF, READY, REFUSED, STAND_DOWN, TOOK_OVER};
use crate::backends::{Backend, RealCard};
use crate::ranges::OutputRange;

/// How often the guardian tries to write 0 V before it gives up and says so.
const WRITE_ATTEMPTS: usize = 3;

/// How often a guardian that took over writes 0 V again while it holds (s).
pub const HOLD_PERIOD: Duration = Duration::from_millis(100);

/// What ended the watch.
#[derive(Debug, PartialEq)]
enum Ending {
    StandDown,
    Act(String),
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

/// One message of the FMU on the channel.
#[derive(Debug, PartialEq)]
enum Message {
    /// A heartbeat with the allowance until the next (s).
    Beat(f64),
    StandDown,
    HeaterOff,
    Unknown(u8),
}

/// The first whole message of `pending`, taken off it (None: none yet).
fn next_message(pending: &mut Vec<u8>) -> Option<Message> {
    let message = match *pending.first()? {
        BEAT if pending.len() >= 9 => Message::Beat(f64::from_le_bytes(
            pending[1..9].try_into().expect("8 bytes"),
        )),
        BEAT => return None,
        STAND_DOWN => Message::StandDown,
        HEATER_OFF => Message::HeaterOff,
        other => Message::Unknown(other),
    };
    pending.drain(
        ..if matches!(message, Message::Beat(_)) {
            9
        } else {
            1
        },
    );
    Some(message)
}

/// Waits for one of the reasons to act, or the order to stand down.
fn watch(channel: &mut UnixStream, signals: &OwnedFd, parent: libc::pid_t) -> Ending {
    let mut deadline: Option<(Instant, f64)> = None;
    let mut pending: Vec<u8> = Vec::new();
    loop {
        let timeout = deadline.map_or(-1, |(at, _)| {
            at.saturating_duration_since(Instant::now())
                .as_millis()
                .min(i32::MAX as u128) as i32
                + 1
        });
        let mut polled = [
            libc::pollfd {
                fd: channel.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: signals.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: poll on two valid pollfds.
        let ready = unsafe { libc::poll(polled.as_mut_ptr(), 2, timeout) };
        if ready < 0 {
            if std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Ending::Act(format!(
                "the guardian's poll failed: {}",
                std::io::Error::last_os_error()
            ));
        }
        if polled[1].revents != 0 {
            if let Some(signal) = next_signal(signals) {
                if signal as i32 != libc::SIGUSR1 {
                    return Ending::Act(format!("the guardian received {}", signal_name(signal)));
                }
                // SAFETY: getppid has no preconditions.
                if unsafe { libc::getppid() } != parent {
                    return Ending::Act(format!(
                        "the master (process {parent}) died (the kernel's parent-death signal)"
                    ));
                }
            }
        }
        if polled[0].revents != 0 {
            let mut buffer = [0u8; 256];
            match std::io::Read::read(channel, &mut buffer) {
                Ok(0) | Err(_) => {
                    let reason = "ended: its end of the guardian's channel closed";
                    return Ending::Act(format!("the master (process {parent}) {reason}"));
                }
                Ok(n) => pending.extend_from_slice(&buffer[..n]),
            }
            while let Some(message) = next_message(&mut pending) {
                match message {
                    Message::Beat(allowance) => {
                        let allowance = if allowance.is_finite() && allowance > 0.0 {
                            allowance.min(1e6)
                        } else {
                            0.0
                        };
                        deadline = Some((
                            Instant::now() + Duration::from_secs_f64(allowance),
                            allowance,
                        ));
                    }
                    Message::StandDown => return Ending::StandDown,
                    Message::HeaterOff => {
                        return Ending::Act(
                            "the FMU asked its guardian to turn the heater off".to_owned(),
                        )
                    }
                    Message::Unknown(other) => {
                        return Ending::Act(format!(
                            "the FMU sent the guardian a message it does not know ({other:#04x})"
                        ))
                    }
                }
            }
        } else if ready == 0 {
            if let Some((at, allowance)) = deadline {
                if Instant::now() >= at {
                    return Ending::Act(format!("no heartbeat from the FMU for {allowance} s: the master froze or was stopped"));
                }
            }
        }
    }
}

/// After taking over: writes 0 V again every [`HOLD_PERIOD`] until the FMU says it has
/// turned the heater off itself (it stands down, or asks for 0 V), its end of the channel
/// closes, the master dies or the guardian is told to end; then once more, and returns.
/// A master stopped around its own D/A write finishes that write when it goes on, after
/// the guardian's 0; held, the heater gets 0 again within the period even if the master
/// stops again before it hears the news.
fn hold(
    channel: &mut UnixStream,
    signals: &OwnedFd,
    parent: libc::pid_t,
    backend: &mut Backend,
    range: OutputRange,
) {
    let period = HOLD_PERIOD.as_millis() as i32;
    let mut pending: Vec<u8> = Vec::new();
    loop {
        let mut polled = [
            libc::pollfd {
                fd: channel.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
            libc::pollfd {
                fd: signals.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            },
        ];
        // SAFETY: poll on two valid pollfds.
        let ready = unsafe { libc::poll(polled.as_mut_ptr(), 2, period) };
        let failed =
            ready < 0 && std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted;
        let _ = heater_off(backend, range);
        if failed {
            return;
        }
        if polled[1].revents != 0 {
            // SAFETY: getppid has no preconditions.
            if next_signal(signals).is_some_and(|signal| {
                signal as i32 != libc::SIGUSR1 || unsafe { libc::getppid() } != parent
            }) {
                return;
            }
        }
        if polled[0].revents != 0 {
            let mut buffer = [0u8; 256];
            match std::io::Read::read(channel, &mut buffer) {
                Ok(0) | Err(_) => return,
                Ok(n) => pending.extend_from_slice(&buffer[..n]),
            }
            // Beats of a master that went on are skipped; any other message ends the hold.
            while let Some(message) = next_message(&mut pending) {
                if !matches!(message, Message::Beat(_)) {
                    return;
                }
            }
        }
    }
}

/// Writes 0 V to the heater; the last error if every attempt failed.
fn heater_off(backend: &mut Backend, range: OutputRange) -> Result<(), String> {
    let mut last = String::new();
    for _ in 0..WRITE_ATTEMPTS {
        match backend.write_volts(0.0, range) {
            Ok(_) => return Ok(()),
            Err(e) => last = e.to_string(),
        }
    }
    Err(last)
}

/// Logs a line to syslog (the journal of a lab machine), where it outlives the master.
fn syslog(line: &str) {
    if let Ok(text) = std::ffi::CString::new(line.replace('\0', " ")) {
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

/// A line to the FMU; a master gone is no reason to stop.
fn say(channel: &mut UnixStream, line: &str) {
    let _ = channel.write_all(format!("{line}\n").as_bytes());
}

/// The orders: the first line on the channel (never an argument, which any local user
/// could read in /proc, session number and all).
fn read_orders(channel: &mut UnixStream) -> Result<String, String> {
    match super::read_line(channel) {
        Ok(Some(line)) => {
            String::from_utf8(line).map_err(|_| "the orders are not UTF-8".to_owned())
        }
        Ok(None) => Err("the channel closed before the orders came".to_owned()),
        Err(e) => Err(format!("reading the orders: {e}")),
    }
}

/// The guardian's whole life, from its orders (the first line on its channel) to its exit status.
pub fn run() -> i32 {
    // SAFETY: descriptor 3 is the channel posix_spawn put there; F_GETFD only checks it.
    if unsafe { libc::fcntl(CHANNEL_FD, libc::F_GETFD) } < 0 {
        eprintln!("hw-bridge-guardian: no channel on descriptor {CHANNEL_FD}: it is started by the HwBridge FMU, not by hand");
        return 2;
    }
    // SAFETY: descriptor 3 is ours from here on.
    let mut channel = unsafe { UnixStream::from_raw_fd(CHANNEL_FD) };
    // SAFETY: getppid has no preconditions.
    let parent = unsafe { libc::getppid() };
    // A guardian in the background of a terminal with `stty tostop` is not stopped for
    // writing to it (the write fails instead).
    // SAFETY: setting a signal's disposition to SIG_IGN.
    unsafe { libc::signal(libc::SIGTTOU, libc::SIG_IGN) };
    let opened = read_orders(&mut channel)
        .and_then(|text| {
            serde_json::from_str::<Orders>(&text)
                .map_err(|e| format!("its orders are not understood: {e}"))
        })
        .and_then(|orders| {
            let range = OutputRange::from_code(orders.da_range).map_err(|e| e.to_string())?;
            let signals = signals()?;
            let backend = Backend::open_real(orders.card.clone(), range, Duration::from_millis(1))
                .map_err(|e| e.to_string())?;
            Ok((orders, range, signals, backend))
        });
    let (orders, range, signals, mut backend) = match opened {
        Ok(opened) => opened,
        Err(reason) => {
            say(&mut channel, &format!("{REFUSED}{reason}"));
            return 1;
        }
    };
    say(&mut channel, READY);
    // The master may have died before the parent-death signal was asked for.
    // SAFETY: getppid has no preconditions.
    let ending = if unsafe { libc::getppid() } != parent {
        Ending::Act(format!(
            "the master (process {parent}) died as its guardian started"
        ))
    } else {
        watch(&mut channel, &signals, parent)
    };
    let Ending::Act(reason) = ending else {
        return 0;
    };
    let outcome = match heater_off(&mut backend, range) {
        Ok(()) => format!(
            "heater off (0 V written to the D/A by the guardian, process {}): {reason}",
            std::process::id()
        ),
        Err(e) => format!("writing 0 V to the heater FAILED ({e}): {reason}"),
    };
    // The FMU first, at once: a master that goes on must learn of it before anything here
    // can block (a syslog daemon, a stopped terminal).
    say(&mut channel, &format!("{TOOK_OVER}{outcome}"));
    if let (Backend::Socket(card), RealCard::Socket { .. }) = (&mut backend, &orders.card) {
        let _ = card.ports_mut().note(&format!("guardian: {outcome}"));
    }
    syslog(&outcome);
    let _ = writeln!(std::io::stderr(), "hw-bridge-guardian: {outcome}");
    hold(&mut channel, &signals, parent, &mut backend, range);
    0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_framed_so_a_beats_payload_is_never_read_as_an_order() {
        // An allowance whose bytes hold STAND_DOWN ('X', 0x58) and HEATER_OFF ('O', 0x4f):
        // read byte by byte it would end the watch.
        let allowance = f64::from_le_bytes([STAND_DOWN, HEATER_OFF, 0, 0, 0, 0, 0xe0, 0x3f]);
        let mut pending = vec![BEAT];
        pending.extend_from_slice(&allowance.to_le_bytes());
        pending.push(STAND_DOWN);
        // Half a beat is no message yet.
        let mut half = pending[..5].to_vec();
        assert_eq!(next_message(&mut half), None);
        assert_eq!(half.len(), 5);
        assert_eq!(next_message(&mut pending), Some(Message::Beat(allowance)));
        assert_eq!(next_message(&mut pending), Some(Message::StandDown));
        assert_eq!(next_message(&mut pending), None);
        let mut unknown = vec![b'?'];
        assert_eq!(next_message(&mut unknown), Some(Message::Unknown(b'?')));
    }
}
