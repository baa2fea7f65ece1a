//! The card in another process: `hw-rig-emulator` started by the test, driven through the
//! `socket` backend by the same register protocol as the card in this process, one session
//! at a time, with every access in its trace under the accessing process's pid.

use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use hw_bridge::backends::{Backend, BackendChoice, RealCard, SocketPort};
use hw_bridge::card::Card;
use hw_bridge::ranges::{InputRange, OutputRange};

struct Emulator {
    child: Child,
    device: String,
    trace: std::path::PathBuf,
    _dir: tempfile::TempDir,
}

impl Drop for Emulator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn emulator(listen: &str, options: &[&str]) -> Emulator {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("trace.csv");
    let listen = listen.replace("DIR", dir.path().to_str().unwrap());
    let mut child = Command::new(env!("CARGO_BIN_EXE_hw-rig-emulator"))
        .args(["--listen", &listen, "--trace", trace.to_str().unwrap()])
        .args(options)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let device = line
        .trim()
        .strip_prefix("hw-rig-emulator: serving ")
        .unwrap_or_else(|| panic!("{line}"))
        .to_owned();
    Emulator {
        child,
        device,
        trace,
        _dir: dir,
    }
}

#[test]
fn the_card_in_another_process_reads_the_rig_at_rest_and_latches_the_da() {
    // Another rig (heater conductance 19, loss 0.8 W/K) at rest under 1 V and the fan at
    // 4 V: the sensor reads that plant's steady state.
    let rig = tempfile::NamedTempFile::new().unwrap();
    std::fs::write(rig.path(), r#"{"G": 19, "U": 0.8}"#).unwrap();
    let served = emulator(
        "unix:DIR/card.sock",
        &[
            "--u-start",
            "1.0",
            "--fan",
            "4.0",
            "--rig",
            rig.path().to_str().unwrap(),
        ],
    );
    let mut card = Card::new(
        SocketPort::open(&served.device, 0).unwrap(),
        Duration::from_millis(5),
    );
    let parameters = thermal_physics::PlantParameters {
        g: 19.0,
        u_loss: 0.8,
        ..Default::default()
    };
    let plant = thermal_physics::HeatingPlant::at_rest(parameters, 0.1, 1.0, 4.0).unwrap();
    assert_ne!(
        plant.output(),
        thermal_physics::HeatingPlant::at_rest(Default::default(), 0.1, 1.0, 4.0)
            .unwrap()
            .output()
    );
    let expected = InputRange::Unipolar10
        .span()
        .to_code(plant.output(), "y")
        .unwrap();
    assert_eq!(card.read_ad(0, InputRange::Unipolar10).unwrap(), expected);
    // The fan channel: 4 V in 0..10 V is 4 / 10 * 4095 = 1638.
    assert_eq!(card.read_ad(1, InputRange::Unipolar10).unwrap(), 1638);
    // 1.5 V on the 0..5 V D/A is code 1229 = 0x4CD: low byte 0xD0 (bits 3..0 in 7..4), high byte 0x4C.
    card.write_da(OutputRange::Unipolar5.span().to_code(1.5, "u").unwrap())
        .unwrap();
    let trace = std::fs::read_to_string(&served.trace).unwrap();
    let pid = std::process::id();
    let writes: Vec<&str> = trace
        .lines()
        .filter(|l| l.contains(",W,4,") || l.contains(",W,5,"))
        .collect();
    assert!(
        writes[0].ends_with(&format!(",{pid},W,4,208"))
            && writes[1].ends_with(&format!(",{pid},W,5,76")),
        "{writes:?}"
    );
    assert_eq!(
        trace.lines().next(),
        Some("time,pid,direction,offset,value")
    );
}

#[test]
fn one_session_holds_the_card_and_a_second_is_refused_naming_its_holder() {
    let served = emulator("tcp:127.0.0.1:0", &[]);
    let first = SocketPort::open(&served.device, 0).unwrap();
    let refusal = Backend::open(
        BackendChoice::Real(RealCard::Socket {
            device: served.device.clone(),
            session: 0,
        }),
        OutputRange::Unipolar5,
        Duration::from_millis(1),
    )
    .unwrap_err();
    assert_eq!(
        refusal.to_string(),
        format!(
            "backend socket: cannot open {}: the card is in use: held by process {}",
            served.device,
            std::process::id()
        )
    );
    // The guardian joins the session it is given; a made-up one is refused.
    let joined = SocketPort::open(&served.device, first.session()).unwrap();
    assert_eq!(joined.session(), first.session());
    let wrong = SocketPort::open(&served.device, first.session() ^ 1).unwrap_err();
    assert!(wrong.to_string().ends_with("is not the card's"), "{wrong}");
    // Once every connection of the session has closed, the card is free again.
    drop((first, joined));
    std::thread::sleep(Duration::from_millis(50));
    assert!(SocketPort::open(&served.device, 0).is_ok());
}

#[test]
fn an_emulator_that_is_gone_is_a_named_error_of_the_access() {
    let mut served = emulator("unix:DIR/card.sock", &[]);
    let mut card = Card::new(
        SocketPort::open(&served.device, 0).unwrap(),
        Duration::from_millis(5),
    );
    served.child.kill().unwrap();
    served.child.wait().unwrap();
    let error = card
        .read_ad(0, InputRange::Unipolar10)
        .unwrap_err()
        .to_string();
    // The first access of a read is the control register's write.
    assert!(
        error.contains(&format!("{}: write at offset 0x09: ", served.device)),
        "{error}"
    );
    let refused = SocketPort::open(&served.device, 0).unwrap_err().to_string();
    assert!(
        refused.starts_with(&format!("backend socket: cannot open {}: ", served.device)),
        "{refused}"
    );
}
