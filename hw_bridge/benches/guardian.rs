//! What the guardian and the card in another process cost, printed (nothing asserted):
//!
//! - one heartbeat (`Guardian::beat`: a 9-byte `send` on the socket pair to the running
//!   guardian), side by side with the bare reference: the same `send` to a thread that
//!   drains it, no guardian;
//! - one sample's card accesses (A/D of the sensor and the fan, D/A of the heater) on the
//!   `socket` backend against `hw-rig-emulator`, and on the emulator in this process.
//!
//! Medians of 5 rounds, the two of each pair alternated in the same run.
//! `cargo bench -p hw-bridge --bench guardian`. The time from a master's death or freeze
//! to the guardian's 0 V is measured with real masters by `examples/guardian_latency.py`.

use std::io::{BufRead, Read};
use std::os::unix::net::UnixStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hw_bridge::backends::{RealCard, SocketPort};
use hw_bridge::card::Card;
use hw_bridge::emulator::{EmulatedRig, EmulatorSettings};
use hw_bridge::guardian::{Guardian, Orders};
use hw_bridge::ports::PortIo;
use hw_bridge::ranges::InputRange;

const ROUNDS: usize = 5;
const BEATS: usize = 200_000;
const SAMPLES: usize = 20_000;

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

/// ns per call of `f`, over `n` calls.
fn per_call(n: usize, mut f: impl FnMut()) -> f64 {
    let start = Instant::now();
    for _ in 0..n {
        f();
    }
    start.elapsed().as_nanos() as f64 / n as f64
}

fn one_sample<P: PortIo>(card: &mut Card<P>, code: u16) {
    std::hint::black_box(card.read_ad(0, InputRange::Unipolar10).expect("sensor"));
    std::hint::black_box(card.read_ad(1, InputRange::Unipolar10).expect("fan"));
    card.write_da(code).expect("heater");
}

fn main() {
    let dir = tempfile::tempdir().expect("a folder");
    let device = format!("unix:{}", dir.path().join("card.sock").display());
    let mut emulator = Command::new(env!("CARGO_BIN_EXE_hw-rig-emulator"))
        .args(["--listen", &device])
        .stdout(Stdio::piped())
        .spawn()
        .expect("hw-rig-emulator starts");
    let mut line = String::new();
    std::io::BufReader::new(emulator.stdout.take().expect("piped"))
        .read_line(&mut line)
        .expect("it says where it serves");

    let port = SocketPort::open(&device, 0).expect("the card opens");
    let orders = Orders {
        card: RealCard::Socket {
            device: device.clone(),
            session: port.session(),
        },
        da_range: 0,
        master: std::process::id(),
    };
    let guardian = Guardian::start(
        std::path::Path::new(env!("CARGO_BIN_EXE_hw-bridge-guardian")),
        &orders,
        None,
    )
    .expect("the guardian starts");
    let mut socket_card = Card::new(port, Duration::from_millis(5));
    let mut local_card = Card::new(
        EmulatedRig::new(EmulatorSettings::shipped_rig(0.0, 4.0)),
        Duration::from_millis(5),
    );

    // The reference: a bare 9-byte send on a socket pair to a thread that drains it.
    let (sender, mut drained) = UnixStream::pair().expect("a socket pair");
    std::thread::spawn(move || {
        let mut buffer = [0u8; 4096];
        while drained.read(&mut buffer).is_ok_and(|n| n > 0) {}
    });
    let bare = |stream: &UnixStream| {
        let message = [b'B'; 9];
        // SAFETY: send from a live buffer on an open socket.
        unsafe {
            libc::send(
                std::os::fd::AsRawFd::as_raw_fd(stream),
                message.as_ptr().cast(),
                9,
                libc::MSG_NOSIGNAL,
            )
        };
    };

    let (mut beats, mut sends, mut socket_samples, mut local_samples) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for _ in 0..ROUNDS {
        beats.push(per_call(BEATS, || guardian.beat(Duration::from_secs(1))));
        sends.push(per_call(BEATS, || bare(&sender)));
        socket_samples.push(per_call(SAMPLES, || one_sample(&mut socket_card, 0)));
        local_samples.push(per_call(SAMPLES, || one_sample(&mut local_card, 0)));
    }
    println!("| what | ns per call (median of {ROUNDS} rounds) |\n|---|---|");
    println!(
        "| heartbeat to the guardian (Guardian::beat) | {:.0} |",
        median(beats)
    );
    println!(
        "| bare 9-byte send on a socket pair (reference) | {:.0} |",
        median(sends)
    );
    println!(
        "| one sample's card accesses, socket backend to hw-rig-emulator | {:.0} |",
        median(socket_samples)
    );
    println!(
        "| one sample's card accesses, emulator in this process | {:.0} |",
        median(local_samples)
    );
    drop(guardian);
    let _ = emulator.kill();
    let _ = emulator.wait();
}
