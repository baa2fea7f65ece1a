//! The register protocol against the register map: golden sequences of one A/D read and
//! one D/A write on the emulator, each fault's named error, the port backend's bytes in
//! an ordinary file, and every backend's refusal message.

use std::time::Duration;

use hw_bridge::backends::{port, Backend, BackendChoice, BackendError, ComediSettings, RealCard};
use hw_bridge::card::{Card, CardError};
use hw_bridge::emulator::{Access, Direction, EmulatedRig, EmulatorSettings, Fault};
use hw_bridge::ranges::{InputRange, OutputRange};

const FAN: f64 = 4.0;

fn emulated_card(fault: Fault, conversion_delay: Duration) -> Card<EmulatedRig> {
    let rig = EmulatedRig::new(EmulatorSettings {
        conversion_delay,
        fault,
        ..EmulatorSettings::shipped_rig(1.0, FAN)
    });
    Card::new(rig, Duration::from_millis(1))
}

/// The trace as (direction, offset, byte).
fn accesses(trace: &[Access]) -> Vec<(char, u16, u8)> {
    trace
        .iter()
        .map(|a| {
            (
                if a.direction == Direction::Read {
                    'R'
                } else {
                    'W'
                },
                a.offset,
                a.value,
            )
        })
        .collect()
}

#[test]
fn one_ad_read_is_the_register_sequence_of_the_manual() {
    let mut card = emulated_card(Fault::None, Duration::ZERO);
    // The fan, 4.0 V, on channel 1 in range code 8 (+-10 V): (4 + 10) / 20 * 4095 = 2866.5, rounded to 2867
    // = 0xB33: high byte AD11..AD4 = 0xB3, low byte AD3..AD0 = 0x3 in bits 7..4 and the channel 1 in bits 3..0 = 0x31.
    let code = card.read_ad(1, InputRange::Bipolar10).unwrap();
    assert_eq!(code, 2867);
    assert_eq!(
        accesses(&card.ports().trace()),
        vec![
            ('W', 0x09, 0x01), // control: trigger source 1 = software
            ('W', 0x02, 0x01), // MUX: channel 1, to set its range
            ('W', 0x01, 0x08), // range register: code 8, +-10 V, for channel 1
            ('W', 0x02, 0x11), // MUX: scan from channel 1 (low nibble) to channel 1 (high nibble)
            ('W', 0x08, 0x00), // status: any value clears INT
            ('W', 0x00, 0x00), // A/D low: any value is a software trigger
            ('R', 0x08, 0x30), // status: INT (bit 4) set, MUX (bit 5) = 16 single-ended, EOC (bit 7) 0 = idle
            ('R', 0x01, 0xB3), // A/D high: AD11..AD4
            ('R', 0x00, 0x31), // A/D low: AD3..AD0, channel 1
            ('W', 0x08, 0x00), // status: clear INT
        ]
    );
}

#[test]
fn the_emulator_converts_the_sensor_in_the_range_its_register_holds() {
    let mut card = emulated_card(Fault::None, Duration::ZERO);
    let y = card.ports().plant().output();
    // 0..10 V: code = y / 10 * 4095; +-5 V: code = (y + 5) / 10 * 4095; each rounded.
    assert_eq!(
        card.read_ad(0, InputRange::Unipolar10).unwrap(),
        (y / 10.0 * 4095.0).round() as u16
    );
    assert_eq!(
        card.read_ad(0, InputRange::Bipolar5).unwrap(),
        ((y + 5.0) / 10.0 * 4095.0).round() as u16
    );
    // An unwired channel reads 0 V: code 0 in 0..10 V.
    assert_eq!(card.read_ad(5, InputRange::Unipolar10).unwrap(), 0);
}

#[test]
fn one_da_write_sends_the_low_nibble_first_and_latches_on_the_high_byte() {
    let mut card = emulated_card(Fault::None, Duration::ZERO);
    // 2 V on 0..5 V: 2 / 5 * 4095 = 1638 = 0x666: low register (code & 0xF) << 4 = 0x60, high (code >> 4) = 0x66.
    card.write_da(1638).unwrap();
    assert_eq!(
        accesses(&card.ports().trace()),
        vec![('W', 0x04, 0x60), ('W', 0x05, 0x66)]
    );
    assert_eq!(card.ports().da_code(), 1638);
}

#[test]
fn the_da_holds_its_old_value_until_the_high_byte_arrives() {
    let mut card = emulated_card(Fault::None, Duration::ZERO);
    use hw_bridge::ports::PortIo;
    card.write_da(0xFFF).unwrap();
    card.ports_mut().write(0x04, 0x00).unwrap();
    assert_eq!(card.ports().da_code(), 0xFFF);
}

#[test]
fn digital_out_writes_both_bytes() {
    let mut card = emulated_card(Fault::None, Duration::ZERO);
    card.write_do(0xA55A).unwrap();
    assert_eq!(
        accesses(&card.ports().trace()),
        vec![('W', 0x03, 0x5A), ('W', 0x0B, 0xA5)]
    );
    assert_eq!(card.ports().digital_out(), 0xA55A);
}

#[test]
fn no_conversion_without_the_software_trigger_selected() {
    use hw_bridge::ports::PortIo;
    let mut card = emulated_card(Fault::None, Duration::ZERO);
    let rig = card.ports_mut();
    // Control still 0 (power-on): a trigger write starts nothing, INT stays low.
    rig.write(0x00, 0).unwrap();
    assert_eq!(rig.read(0x08).unwrap() & 0x10, 0);
    rig.write(0x09, 1).unwrap();
    rig.write(0x00, 0).unwrap();
    assert_eq!(rig.read(0x08).unwrap() & 0x10, 0x10);
}

#[test]
fn int_comes_only_after_the_conversion_delay() {
    use hw_bridge::ports::PortIo;
    let mut card = emulated_card(Fault::None, Duration::from_millis(20));
    let rig = card.ports_mut();
    rig.write(0x09, 1).unwrap();
    rig.write(0x00, 0).unwrap();
    // Busy: EOC (bit 7) set, INT (bit 4) clear.
    assert_eq!(rig.read(0x08).unwrap() & 0x90, 0x80);
    std::thread::sleep(Duration::from_millis(25));
    assert_eq!(rig.read(0x08).unwrap() & 0x90, 0x10);
    // A write to the status register clears INT.
    rig.write(0x08, 0).unwrap();
    assert_eq!(rig.read(0x08).unwrap() & 0x10, 0);
}

#[test]
fn a_conversion_slower_than_the_timeout_fails_naming_channel_and_register() {
    let mut card = emulated_card(Fault::None, Duration::from_millis(50));
    let error = card.read_ad(0, InputRange::Unipolar10).unwrap_err();
    assert!(matches!(
        error,
        CardError::ConversionTimeout { channel: 0, .. }
    ));
}

#[test]
fn int_stuck_low_is_a_bounded_wait_and_a_named_error() {
    let mut card = emulated_card(Fault::IntStuckLow, Duration::ZERO);
    let started = std::time::Instant::now();
    let error = card
        .read_ad(0, InputRange::Unipolar10)
        .unwrap_err()
        .to_string();
    assert!(
        started.elapsed() < Duration::from_millis(500),
        "the wait was not bounded"
    );
    assert_eq!(error, "A/D channel 0: INT (bit 4 of the status register, base + 0x08) was not set within 1ms of the software trigger");
}

#[test]
fn a_wrong_channel_nibble_is_a_named_error() {
    let mut card = emulated_card(Fault::WrongChannel, Duration::ZERO);
    let error = card
        .read_ad(1, InputRange::Unipolar10)
        .unwrap_err()
        .to_string();
    assert_eq!(
        error,
        "A/D channel 1: the A/D low register (base + 0x00) names channel 2 in bits 3..0"
    );
}

#[test]
fn a_stuck_data_bit_reads_one() {
    let mut healthy = emulated_card(Fault::None, Duration::ZERO);
    let mut stuck = emulated_card(Fault::StuckBit(15), Duration::ZERO);
    let code = healthy.read_ad(0, InputRange::Unipolar10).unwrap();
    // Bit 15 of the data word is AD11, code bit 11.
    assert!(code < 2048);
    assert_eq!(
        stuck.read_ad(0, InputRange::Unipolar10).unwrap(),
        code | 0x800
    );
    // A stuck bit in the channel nibble shows as a wrong channel.
    let mut nibble = emulated_card(Fault::StuckBit(2), Duration::ZERO);
    assert!(matches!(
        nibble.read_ad(0, InputRange::Unipolar10),
        Err(CardError::WrongChannel {
            channel: 0,
            found: 4
        })
    ));
}

#[test]
fn an_unplugged_sensor_reads_full_scale() {
    let mut card = emulated_card(Fault::SensorUnplugged, Duration::ZERO);
    assert_eq!(card.read_ad(0, InputRange::Unipolar10).unwrap(), 4095);
}

#[test]
fn the_port_backend_writes_its_bytes_at_base_plus_offset() {
    let file = tempfile::NamedTempFile::new().unwrap();
    let device = file.path().to_str().unwrap().to_owned();
    let choice = BackendChoice::Real(RealCard::Port {
        device: device.clone(),
        base_address: 0x300,
    });
    let Backend::Port(mut card) =
        Backend::open(choice, OutputRange::Unipolar5, Duration::from_millis(1)).unwrap()
    else {
        panic!()
    };
    card.write_da(1638).unwrap();
    card.write_do(0xA55A).unwrap();
    let bytes = std::fs::read(file.path()).unwrap();
    // pwrite at 0x300 + offset: D/A low 0x60 at 0x304, high 0x66 at 0x305; DO 0x5A at 0x303, 0xA5 at 0x30B.
    assert_eq!(bytes.len(), 0x30C);
    assert_eq!(
        (bytes[0x303], bytes[0x304], bytes[0x305], bytes[0x30B]),
        (0x5A, 0x60, 0x66, 0xA5)
    );
    assert!(bytes[..0x303].iter().all(|&b| b == 0));
    // A file is no card: INT never comes, and the error names the channel and the register.
    let error = card
        .read_ad(3, InputRange::Unipolar10)
        .unwrap_err()
        .to_string();
    assert!(
        error.starts_with("A/D channel 3: INT (bit 4 of the status register"),
        "{error}"
    );
}

#[test]
fn the_port_backend_names_the_kernels_answer() {
    let missing = Backend::open(
        BackendChoice::Real(RealCard::Port {
            device: "/nonexistent/port".into(),
            base_address: 0x300,
        }),
        OutputRange::Unipolar5,
        Duration::from_millis(1),
    );
    assert_eq!(
        missing.unwrap_err().to_string(),
        "backend port: cannot open /nonexistent/port: no such file (ENOENT)"
    );
    // The other answers of open(2) on /dev/port, as the kernel gives them (this test must not touch a real port).
    let explain = |errno| port::explain(&std::io::Error::from_raw_os_error(errno));
    assert!(explain(libc::EACCES).starts_with("permission denied (EACCES)"));
    assert!(explain(libc::EPERM).contains("kernel lockdown"));
    assert!(explain(libc::ENOSYS).starts_with("function not implemented (ENOSYS)"));
}

#[cfg(unix)]
#[test]
fn the_port_backend_is_refused_a_file_without_permission() {
    // Root may open any file, so the refusal can only be seen as another user.
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } == 0 {
        eprintln!("skipped: running as root, which may open any file");
        return;
    }
    use std::os::unix::fs::PermissionsExt;
    let file = tempfile::NamedTempFile::new().unwrap();
    std::fs::set_permissions(file.path(), std::fs::Permissions::from_mode(0o400)).unwrap();
    let device = file.path().to_str().unwrap().to_owned();
    let error = Backend::open(
        BackendChoice::Real(RealCard::Port {
            device,
            base_address: 0x300,
        }),
        OutputRange::Unipolar5,
        Duration::from_millis(1),
    )
    .unwrap_err();
    assert!(
        error.to_string().contains("permission denied (EACCES)"),
        "{error}"
    );
}

fn comedi(library: &str, device: &str) -> Result<Backend, BackendError> {
    let settings = ComediSettings {
        library: library.into(),
        device: device.into(),
        ai_subdevice: 0,
        ao_subdevice: 1,
        ao_channel: 0,
        ao_range: 0,
    };
    Backend::open(
        BackendChoice::Real(RealCard::Comedi(settings)),
        OutputRange::Unipolar5,
        Duration::from_millis(1),
    )
}

#[test]
fn comedi_without_its_library_says_so() {
    let error = comedi("/nonexistent/libcomedi.so.0", "/dev/comedi0")
        .unwrap_err()
        .to_string();
    assert!(
        error.starts_with(
            "backend comedi: cannot open /dev/comedi0: cannot load /nonexistent/libcomedi.so.0: "
        ),
        "{error}"
    );
}

#[test]
fn comedi_without_the_device_says_so() {
    // Debian's libcomedi0; skipped where it is not installed, except under CI.
    if libloading_probe("libcomedi.so.0").is_err() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "libcomedi.so.0 is missing (apt-get install libcomedi0)"
        );
        eprintln!("skipped: libcomedi.so.0 is not installed (apt-get install libcomedi0)");
        return;
    }
    let error = comedi("libcomedi.so.0", "/nonexistent/comedi0")
        .unwrap_err()
        .to_string();
    assert!(
        error.starts_with("backend comedi: cannot open /nonexistent/comedi0: "),
        "{error}"
    );
    assert!(error.to_lowercase().contains("no such file"), "{error}");
}

fn libloading_probe(name: &str) -> Result<(), String> {
    // SAFETY: loading comedilib runs no initialisers with preconditions.
    unsafe {
        libloading::Library::new(name)
            .map(drop)
            .map_err(|e| e.to_string())
    }
}

#[test]
fn unknown_faults_and_bits_are_refused_by_name() {
    assert_eq!(
        Fault::parse("stuck_bit", 16).unwrap_err(),
        "emulator_stuck_bit 16 is not a bit of the 16-bit data word (0 to 15)"
    );
    assert!(Fault::parse("melted", 0)
        .unwrap_err()
        .starts_with("emulator_fault \"melted\" is not one of none, int_stuck_low"));
}
