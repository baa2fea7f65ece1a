//! The guardian's half (the process `hw-bridge-guardian`): read its orders, open the card
//! again on its own, say `ready`, then wait on its channel, the master's end and the
//! heartbeat's deadline (the platform's `Watched` turns each into an [`Event`]); write 0 V
//! when one of them says the master can no longer, report why, then hold the heater off
//! ([`hold`]) until the FMU has turned it off itself or is gone, and exit. On Unix the
//! card's locked descriptor (4) is only held, never used; on Windows the guardian holds the
//! card's named mutex open beside the master's.

use std::io::Write;
use std::time::{Duration, Instant};

use super::platform::Watched;
use super::{Orders, BEAT, HEATER_OFF, READY, REFUSED, STAND_DOWN, TOOK_OVER};
use crate::backends::{Backend, Claim};
use crate::ranges::OutputRange;

/// How often the guardian tries to write 0 V before it gives up and says so.
const WRITE_ATTEMPTS: usize = 3;

/// How often a guardian that took over writes 0 V again while it holds (s).
pub const HOLD_PERIOD: Duration = Duration::from_millis(100);

/// What the guardian's wait ended on.
#[derive(Debug)]
pub enum Event {
    /// Bytes from the FMU.
    Received(Vec<u8>),
    /// The master is gone, for this reason.
    MasterGone(String),
    /// The guardian itself was told to end (a signal), for this reason.
    Told(String),
    /// The wait failed.
    Failed(String),
    /// Nothing within the wait (or an interruption).
    Quiet,
}

/// What ended the watch.
#[derive(Debug, PartialEq)]
enum Ending {
    StandDown,
    Act(String),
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
fn watch(watched: &mut Watched) -> Ending {
    if let Some(reason) = watched.master_gone() {
        return Ending::Act(reason);
    }
    let mut deadline: Option<(Instant, f64)> = None;
    let mut pending: Vec<u8> = Vec::new();
    loop {
        let wait = deadline.map(|(at, _)| at.saturating_duration_since(Instant::now()));
        match watched.next(wait) {
            Event::MasterGone(reason) | Event::Told(reason) | Event::Failed(reason) => {
                return Ending::Act(reason)
            }
            Event::Received(bytes) => pending.extend_from_slice(&bytes),
            Event::Quiet => {}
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
        if let Some((at, allowance)) = deadline {
            if Instant::now() >= at {
                return Ending::Act(format!(
                    "no heartbeat from the FMU for {allowance} s: the master froze or was stopped"
                ));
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
fn hold(watched: &mut Watched, backend: &mut Backend, range: OutputRange) {
    let mut pending: Vec<u8> = Vec::new();
    loop {
        let event = watched.next(Some(HOLD_PERIOD));
        let _ = heater_off(backend, range);
        match event {
            Event::MasterGone(_) | Event::Told(_) | Event::Failed(_) => return,
            Event::Received(bytes) => pending.extend_from_slice(&bytes),
            Event::Quiet => {}
        }
        // Beats of a master that went on are skipped; any other message ends the hold.
        while let Some(message) = next_message(&mut pending) {
            if !matches!(message, Message::Beat(_)) {
                return;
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

/// The orders read and understood, the master watched and the card opened again.
fn take_orders(watched: &mut Watched) -> Result<(OutputRange, Backend), String> {
    let line = match watched.orders() {
        Ok(Some(line)) => line,
        Ok(None) => return Err("the channel closed before the orders came".to_owned()),
        Err(e) => return Err(format!("reading the orders: {e}")),
    };
    let text = String::from_utf8(line).map_err(|_| "the orders are not UTF-8".to_owned())?;
    let orders = serde_json::from_str::<Orders>(&text)
        .map_err(|e| format!("its orders are not understood: {e}"))?;
    let range = OutputRange::from_code(orders.da_range).map_err(|e| e.to_string())?;
    watched.watch_master(orders.master)?;
    let backend = Backend::open_real(orders.card, range, Duration::from_millis(1), Claim::Master)
        .map_err(|e| e.to_string())?;
    Ok((range, backend))
}

/// The guardian's whole life, from its orders (the first line on its channel) to its exit status.
pub fn run() -> i32 {
    let mut watched = match Watched::open() {
        Ok(watched) => watched,
        Err(reason) => {
            eprintln!("hw-bridge-guardian: {reason}");
            return 2;
        }
    };
    let (range, mut backend) = match take_orders(&mut watched) {
        Ok(taken) => taken,
        Err(reason) => {
            watched.say(&format!("{REFUSED}{reason}"));
            return 1;
        }
    };
    watched.say(READY);
    let Ending::Act(reason) = watch(&mut watched) else {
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
    watched.say(&format!("{TOOK_OVER}{outcome}"));
    #[cfg(unix)]
    if let Backend::Socket(card) = &mut backend {
        let _ = card.ports_mut().note(&format!("guardian: {outcome}"));
    }
    #[cfg(unix)]
    super::platform::log(&outcome);
    let _ = writeln!(std::io::stderr(), "hw-bridge-guardian: {outcome}");
    hold(&mut watched, &mut backend, range);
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
