//! The card's emulator as a process of its own (`hw-rig-emulator`): the register-level
//! [`EmulatedRig`] served over [`crate::wire`] on a Unix socket or loopback TCP, so that
//! the FMU's `socket` backend, its guardian and the tests all drive one card in another
//! process, as they would a real one.
//!
//! - The rig advances in real time (one plant sample every `sample_time / factor` wall
//!   seconds), whatever its clients do: a master that stops does not stop the air heating.
//! - One session holds the card: the first client to ask for it, and whoever joins with its
//!   session number (the guardian) as the same user, where a Unix socket tells the user. Others are refused with the holders' pids until every
//!   connection of the session has closed. The D/A keeps its last code then, as the card's does.
//! - The trace has one line per access: CLOCK_MONOTONIC time, the accessing process's pid
//!   (the kernel's word on a Unix socket, the client's on TCP), direction, offset, byte;
//!   and the guardian's notes.

use std::fs::File;
use std::io::{self, BufReader, Write};
use std::net::TcpListener;
use std::os::fd::AsRawFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};

use crate::emulator::EmulatedRig;
use crate::pacing::{monotonic_ns, Pacer};
use crate::ports::PortIo;
use crate::wire::{self, Request};

/// The most connections served at once (a master and its guardian need two).
pub const MAX_CLIENTS: usize = 8;

/// A client that does not take its answer within this long is dropped.
const WRITE_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(1);

pub enum Listener {
    Unix(UnixListener),
    Tcp(TcpListener),
}

/// The rig's fan knob (V), which an operator turns while the rig runs: shared by the
/// server's clock and whoever turns it.
#[derive(Clone)]
pub struct Knob(Arc<AtomicU64>);

impl Knob {
    pub fn at(volts: f64) -> Knob {
        Knob(Arc::new(AtomicU64::new(volts.to_bits())))
    }

    pub fn turn(&self, volts: f64) {
        self.0.store(volts.to_bits(), Ordering::Relaxed);
    }

    pub fn volts(&self) -> f64 {
        f64::from_bits(self.0.load(Ordering::Relaxed))
    }
}

/// How the served rig runs.
pub struct ServerSettings {
    /// Simulated seconds per plant sample.
    pub sample_time: f64,
    /// Simulated seconds per wall-clock second.
    pub factor: f64,
    /// The fan knob.
    pub fan: Knob,
    /// The trace file, created by the caller.
    pub trace: Option<File>,
}

struct Session {
    number: u64,
    /// The live connections in it: (connection, pid).
    members: Vec<(u64, u32)>,
    /// The user who asked for the card, as the kernel gives it on a Unix socket: only that
    /// user may join (a session number that leaked lets nobody else in).
    uid: Option<u32>,
}

/// Who is at the other end of a connection, as the kernel says (Unix sockets only).
#[derive(Clone, Copy)]
struct Peer {
    pid: u32,
    uid: u32,
}

struct Card {
    rig: EmulatedRig,
    session: Option<Session>,
    trace: Option<File>,
    clients: usize,
    next_connection: u64,
}

impl Card {
    fn trace(&mut self, pid: u32, what: std::fmt::Arguments) {
        if let Some(file) = &mut self.trace {
            let time = monotonic_ns() as f64 * 1e-9;
            if let Err(e) = writeln!(file, "{time:.9},{pid},{what}") {
                eprintln!(
                    "hw-rig-emulator: writing the trace failed ({e}); it is not written any more"
                );
                self.trace = None;
            }
        }
    }

    /// Grants the card to a new session, or lets a connection join the session it names.
    fn join(
        &mut self,
        connection: u64,
        asked: u64,
        pid: u32,
        uid: Option<u32>,
    ) -> Result<u64, String> {
        match &mut self.session {
            Some(session)
                if asked == session.number
                    && session.uid.is_some_and(|owner| Some(owner) != uid) =>
            {
                Err(format!("session {asked} belongs to another user"))
            }
            Some(session) if asked == session.number => {
                session.members.push((connection, pid));
                Ok(session.number)
            }
            Some(session) if asked == 0 => {
                let pids: Vec<String> = session
                    .members
                    .iter()
                    .map(|(_, pid)| pid.to_string())
                    .collect();
                let noun = if pids.len() == 1 {
                    "process"
                } else {
                    "processes"
                };
                Err(format!(
                    "the card is in use: held by {noun} {}",
                    pids.join(", ")
                ))
            }
            _ if asked != 0 => Err(format!("session {asked} is not the card's")),
            _ => {
                let number = random_session();
                self.session = Some(Session {
                    number,
                    members: vec![(connection, pid)],
                    uid,
                });
                Ok(number)
            }
        }
    }

    fn leave(&mut self, connection: u64) {
        if let Some(session) = &mut self.session {
            session.members.retain(|&(c, _)| c != connection);
            if session.members.is_empty() {
                self.session = None;
            }
        }
    }
}

fn lock(card: &Mutex<Card>) -> MutexGuard<'_, Card> {
    card.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// A nonzero session number nobody can guess.
fn random_session() -> u64 {
    let mut bytes = [0u8; 8];
    // SAFETY: getrandom writes at most the buffer's length.
    let filled = unsafe { libc::getrandom(bytes.as_mut_ptr().cast(), bytes.len(), 0) };
    let number = u64::from_le_bytes(bytes);
    if filled == 8 && number != 0 {
        number
    } else {
        monotonic_ns() as u64 | 1
    }
}

/// The process and user at the other end of a Unix socket, as the kernel knows them.
fn peer(stream: &UnixStream) -> Option<Peer> {
    let mut credentials = libc::ucred {
        pid: 0,
        uid: 0,
        gid: 0,
    };
    let mut length = std::mem::size_of::<libc::ucred>() as libc::socklen_t;
    // SAFETY: SO_PEERCRED fills a ucred of the length given.
    let status = unsafe {
        libc::getsockopt(
            stream.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_PEERCRED,
            (&raw mut credentials).cast(),
            &mut length,
        )
    };
    (status == 0).then_some(Peer {
        pid: credentials.pid as u32,
        uid: credentials.uid,
    })
}

/// Serves one connection until it closes or breaks the protocol.
fn client(
    card: &Mutex<Card>,
    reader: Box<dyn io::Read + Send>,
    mut writer: Box<dyn Write + Send>,
    peer: Option<Peer>,
) {
    let connection = {
        let mut card = lock(card);
        card.next_connection += 1;
        card.next_connection
    };
    let mut reader = BufReader::new(reader);
    let mut member: Option<u32> = None;
    loop {
        let request = match Request::decode(&mut reader) {
            Ok(Some(request)) => request,
            Ok(None) => break,
            Err(e) => {
                let _ = wire::refuse(&mut writer, &e.to_string());
                break;
            }
        };
        let mut card = lock(card);
        // The answer is written with the card free, so that a client slow to read holds up no other.
        let mut answer = Vec::new();
        let _ = match (request, member) {
            (Request::Hello { session, pid }, None) => {
                let pid = peer.map_or(pid, |p| p.pid);
                match card.join(connection, session, pid, peer.map(|p| p.uid)) {
                    Ok(number) => {
                        member = Some(pid);
                        wire::accept(&mut answer, &number.to_le_bytes())
                    }
                    Err(refusal) => wire::refuse(&mut answer, &refusal),
                }
            }
            (Request::Hello { .. }, Some(_)) => {
                wire::refuse(&mut answer, "this connection has joined the card already")
            }
            (_, None) => wire::refuse(&mut answer, "join the card first (request H)"),
            (Request::Read { offset }, Some(pid)) => {
                let value = card.rig.read(offset).unwrap_or(0);
                card.trace(pid, format_args!("R,{offset},{value}"));
                wire::accept(&mut answer, &[value])
            }
            (Request::Write { offset, value }, Some(pid)) => {
                card.trace(pid, format_args!("W,{offset},{value}"));
                let _ = card.rig.write(offset, value);
                wire::accept(&mut answer, &[])
            }
            (Request::Note(text), Some(pid)) => {
                let text = text.replace([',', '\n', '\r'], ";");
                card.trace(pid, format_args!("N,,{text}"));
                wire::accept(&mut answer, &[])
            }
        };
        drop(card);
        let answered = writer.write_all(&answer);
        if answered.is_err() {
            break;
        }
    }
    let mut card = lock(card);
    card.leave(connection);
    card.clients -= 1;
}

/// Admits a connection if there is room, and serves it on a thread of its own.
fn admit(
    card: &Arc<Mutex<Card>>,
    reader: io::Result<Box<dyn io::Read + Send>>,
    mut writer: Box<dyn Write + Send>,
    peer: Option<Peer>,
) {
    let Ok(reader) = reader else { return };
    {
        let mut guard = lock(card);
        if guard.clients >= MAX_CLIENTS {
            drop(guard);
            let _ = wire::refuse(
                &mut writer,
                &format!("the emulator serves at most {MAX_CLIENTS} connections at once"),
            );
            return;
        }
        guard.clients += 1;
    }
    let card = Arc::clone(card);
    let served = Arc::clone(&card);
    let spawned = std::thread::Builder::new()
        .name("hw-rig-emulator client".to_owned())
        .spawn(move || client(&served, reader, writer, peer));
    if let Err(e) = spawned {
        lock(&card).clients -= 1;
        eprintln!("hw-rig-emulator: cannot start a client thread: {e}");
    }
}

/// A connection accepted, or `None` after saying why not (a client that gave up, no
/// descriptor left): the server serves on.
fn accepted<S>(stream: io::Result<S>) -> Option<S> {
    stream
        .map_err(|e| eprintln!("hw-rig-emulator: a connection was not accepted: {e}"))
        .ok()
}

/// Runs the rig in real time and serves it on `listener`, until the process ends.
pub fn serve(listener: Listener, rig: EmulatedRig, settings: ServerSettings) -> io::Result<()> {
    let card = Arc::new(Mutex::new(Card {
        rig,
        session: None,
        trace: settings.trace,
        clients: 0,
        next_connection: 0,
    }));
    if let Some(file) = &mut lock(&card).trace {
        writeln!(file, "time,pid,direction,offset,value")?;
    }
    let clock = Arc::clone(&card);
    let period = settings.sample_time / settings.factor;
    let knob = settings.fan;
    std::thread::Builder::new()
        .name("hw-rig-emulator clock".to_owned())
        .spawn(move || {
            let pacer = Pacer::starting_now(period);
            for sample in 1.. {
                pacer.wait_for(sample);
                lock(&clock).rig.advance(knob.volts());
            }
        })?;
    match listener {
        Listener::Unix(listener) => {
            for stream in listener.incoming() {
                let Some(stream) = accepted(stream) else {
                    continue;
                };
                let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
                let peer = peer(&stream);
                admit(
                    &card,
                    stream.try_clone().map(|s| Box::new(s) as _),
                    Box::new(stream),
                    peer,
                );
            }
        }
        Listener::Tcp(listener) => {
            for stream in listener.incoming() {
                let Some(stream) = accepted(stream) else {
                    continue;
                };
                let _ = stream.set_nodelay(true);
                let _ = stream.set_write_timeout(Some(WRITE_TIMEOUT));
                admit(
                    &card,
                    stream.try_clone().map(|s| Box::new(s) as _),
                    Box::new(stream),
                    None,
                );
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::emulator::EmulatorSettings;

    fn card() -> Card {
        Card {
            rig: EmulatedRig::new(EmulatorSettings::shipped_rig(0.0, 4.0)),
            session: None,
            trace: None,
            clients: 0,
            next_connection: 0,
        }
    }

    #[test]
    fn a_session_is_joined_by_its_number_and_its_user_and_freed_by_its_last_member() {
        let mut card = card();
        let number = card.join(1, 0, 100, Some(1000)).unwrap();
        assert_eq!(
            card.join(2, 0, 200, Some(1000)),
            Err("the card is in use: held by process 100".to_owned())
        );
        assert_eq!(
            card.join(2, number, 200, Some(1001)),
            Err(format!("session {number} belongs to another user"))
        );
        assert_eq!(
            card.join(2, number ^ 1, 200, Some(1000)),
            Err(format!("session {} is not the card's", number ^ 1))
        );
        assert_eq!(card.join(2, number, 101, Some(1000)), Ok(number));
        assert_eq!(
            card.join(3, 0, 300, None),
            Err("the card is in use: held by processes 100, 101".to_owned())
        );
        card.leave(1);
        assert!(card.join(3, 0, 300, None).is_err());
        card.leave(2);
        // Free again; a TCP client (no user known) asks and gets a new number.
        let again = card.join(3, 0, 300, None).unwrap();
        assert_ne!(again, 0);
        assert_eq!(card.join(4, again, 301, None), Ok(again));
    }
}
