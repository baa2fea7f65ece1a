//! What an outsider can reach, fuzzed (issue 27) with proptest's runner, each target for
//! `THERMO_FUZZ_SECONDS` (5 by default, in the suite; more for a campaign) of generated cases
//! from a fixed seed, so that a run is reproducible and a failure shrinks to a small input:
//! - the log reader of `cargo xtask identify` (any text: an experiment or a clear error);
//! - the Scenario table and the NARMAX plant's parameter file (mutations of the shipped one);
//! - the FMU-state deserialiser, through the C ABI of ArmaxPlant.fmu and NarmaxPlant.fmu (a
//!   valid blob with fields set to extreme values and bytes changed, its checksum resealed:
//!   each restore and the step after it return);
//! - the Scope's HTTP request handling on a live server (any bytes: an answer or a close
//!   within the I/O timeout, and the server serves on);
//! - the card emulator's socket protocol on a live server (any bytes, valid requests among
//!   them: well-formed answers, the connection closed once the client has finished, and the
//!   card served on).
//! Each prints the cases it ran.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use fmu_runtime::Model;
use integration_tests::raw::RawFmu;
use master::fmu_file;
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

fn budget() -> Duration {
    let seconds = std::env::var("THERMO_FUZZ_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(5.0);
    Duration::from_secs_f64(seconds)
}

/// Runs `test` on cases of `strategy` for `budget`; returns the number of cases run.
fn fuzz<S: Strategy>(
    name: &str,
    budget: Duration,
    strategy: S,
    test: impl Fn(S::Value) -> Result<(), TestCaseError>,
) -> u64 {
    let started = Instant::now();
    let (mut cases, mut round) = (0u64, 0u8);
    while started.elapsed() < budget {
        let config = Config {
            cases: 64,
            failure_persistence: None,
            ..Config::default()
        };
        let seed = [round; 32];
        let mut runner =
            TestRunner::new_with_rng(config, TestRng::from_seed(RngAlgorithm::ChaCha, &seed));
        if let Err(failure) = runner.run(&strategy, &test) {
            panic!("{name}: {failure}");
        }
        cases += 64;
        round = round.wrapping_add(1);
    }
    println!(
        "{name}: {cases} cases in {:.0} s",
        started.elapsed().as_secs_f64()
    );
    cases
}

#[test]
fn logs_of_any_text_are_read_or_refused() {
    let text = prop_oneof![
        any::<String>(),
        "[0-9a-z,.+eE\\-\\r\\n \\t]{0,300}",
        "[0-9,.\\-\\n]{0,300}".prop_map(|rows| format!("time,u,v,y\n{rows}")),
    ];
    fuzz("logs", budget(), text, |text| {
        if let Ok(log) = identification::Experiment::parse_csv(&text, "fuzz.csv") {
            let n = log.len();
            prop_assert!(log.time.len() == n && log.u.len() == n && log.v.len() == n);
            prop_assert!(log
                .time
                .iter()
                .chain(&log.u)
                .chain(&log.v)
                .chain(&log.y)
                .all(|x| x.is_finite()));
        }
        Ok(())
    });
}

#[test]
fn scenario_tables_of_any_text_are_read_or_refused() {
    fuzz(
        "scenario tables",
        budget(),
        prop_oneof![any::<String>(), "[0-9.eE+\\-; \\tnaif\\x1b]{0,200}"],
        |text| {
            if let Ok(rows) = thermo_models::scenario::parse_table(&text) {
                prop_assert!(rows.windows(2).all(|pair| pair[1].time > pair[0].time));
                prop_assert!(rows
                    .iter()
                    .all(|row| (0.0..=10.0).contains(&row.r) && (0.0..=10.0).contains(&row.v)));
            }
            Ok(())
        },
    );
}

/// The NARMAX plant's shipped parameter file and its resources folder, unzipped.
fn narmax_resources() -> (tempfile::TempDir, String) {
    let dir = tempfile::tempdir().unwrap();
    let file = std::fs::File::open(fmu_file("NarmaxPlant")).unwrap();
    zip::ZipArchive::new(file)
        .unwrap()
        .extract(dir.path())
        .unwrap();
    let text = std::fs::read_to_string(dir.path().join("resources/parameters.json")).unwrap();
    (dir, text)
}

#[test]
fn parameter_files_changed_anywhere_are_loaded_or_refused() {
    // A number of the shipped file replaced by an extreme one, or a byte cut out or put in.
    let (dir, shipped) = narmax_resources();
    let resources = dir.path().join("resources");
    let numbers: Vec<(usize, usize)> = {
        let bytes = shipped.as_bytes();
        let mut spans = Vec::new();
        let mut k = 0;
        while k < bytes.len() {
            if bytes[k] == b'-' || bytes[k].is_ascii_digit() {
                let start = k;
                while k < bytes.len() && (bytes[k].is_ascii_digit() || b"-+.eE".contains(&bytes[k]))
                {
                    k += 1;
                }
                spans.push((start, k));
            }
            k += 1;
        }
        spans
    };
    let extreme = prop_oneof![
        Just("0".to_owned()),
        Just("-0".to_owned()),
        Just("1e308".to_owned()),
        Just("-1e308".to_owned()),
        Just("1e-320".to_owned()),
        Just("18446744073709551615".to_owned()),
        Just("\"x\"".to_owned()),
        Just("[]".to_owned()),
        Just("null".to_owned()),
        any::<f64>()
            .prop_filter("finite", |x| x.is_finite())
            .prop_map(|x| x.to_string()),
    ];
    let change = (
        0..numbers.len(),
        extreme,
        0..shipped.len(),
        any::<u8>(),
        0..3u8,
    );
    fuzz(
        "parameter files",
        budget(),
        change,
        |(which, value, at, byte, kind)| {
            let text = match kind {
                0 => {
                    let (start, end) = numbers[which];
                    format!("{}{value}{}", &shipped[..start], &shipped[end..])
                }
                1 => String::from_utf8_lossy(
                    &[
                        shipped.as_bytes()[..at].to_vec(),
                        shipped.as_bytes()[at + 1..].to_vec(),
                    ]
                    .concat(),
                )
                .into_owned(),
                _ => String::from_utf8_lossy(
                    &[
                        shipped.as_bytes()[..at].to_vec(),
                        vec![byte],
                        shipped.as_bytes()[at..].to_vec(),
                    ]
                    .concat(),
                )
                .into_owned(),
            };
            if let Ok(config) =
                fmu_runtime::parse_config::<thermo_models::NarmaxPlant>(&text, "fuzz.json")
            {
                let _ = thermo_models::NarmaxPlant::new(&config, &resources);
            }
            Ok(())
        },
    );
}

/// A serialized state of `fmu` after five steps.
fn state_blob(fmu: &RawFmu) -> Vec<u8> {
    // SAFETY: the instance is used and freed here; every pointer is valid for its call.
    unsafe {
        let c = fmu.instantiate(None);
        assert!(!c.is_null());
        assert_eq!((fmu.f.setup_experiment)(c, 0, 0.0, 0.0, 0, 0.0), 0);
        assert_eq!((fmu.f.enter_initialization_mode)(c), 0);
        assert_eq!((fmu.f.exit_initialization_mode)(c), 0);
        for k in 0..5 {
            assert_eq!((fmu.f.do_step)(c, k as f64 * 0.1, 0.1, 1), 0);
        }
        let mut state = std::ptr::null_mut();
        assert_eq!((fmu.f.get_fmu_state)(c, &mut state), 0);
        let mut size = 0;
        assert_eq!((fmu.f.serialized_fmu_state_size)(c, state, &mut size), 0);
        let mut blob = vec![0u8; size];
        assert_eq!(
            (fmu.f.serialize_fmu_state)(c, state, blob.as_mut_ptr().cast(), size),
            0
        );
        (fmu.f.free_fmu_state)(c, &mut state);
        (fmu.f.free_instance)(c);
        blob
    }
}

#[test]
fn crafted_state_blobs_are_restored_or_refused_and_every_step_returns() {
    for name in ["ArmaxPlant", "NarmaxPlant"] {
        let fmu = RawFmu::load(&fmu_file(name)).unwrap();
        let blob = state_blob(&fmu);
        let (payload, fields) = integration_tests::state_blob::fields(&blob);
        let extreme = prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(-f64::INFINITY),
            Just(1e300),
            Just(-1e300),
            Just(0.0),
            Just(-1.0),
            any::<f64>()
        ];
        let change = (
            prop::collection::vec((0..fields, extreme), 1..4),
            prop::collection::vec((payload..blob.len() - 8, any::<u8>()), 0..3),
        );
        // The budget shared between the two FMUs.
        fuzz(
            &format!("{name} states"),
            budget() / 2,
            change,
            |(numbers, bytes)| {
                let mut crafted = blob.clone();
                for (field, value) in numbers {
                    let at = payload + 8 * field;
                    crafted[at..at + 8].copy_from_slice(&value.to_le_bytes());
                }
                for (at, byte) in bytes {
                    crafted[at] = byte;
                }
                integration_tests::state_blob::reseal(&mut crafted);
                // SAFETY: a fresh instance, every pointer valid for its call; freed at the end.
                unsafe {
                    let c = fmu.instantiate(None);
                    (fmu.f.setup_experiment)(c, 0, 0.0, 0.0, 0, 0.0);
                    (fmu.f.enter_initialization_mode)(c);
                    (fmu.f.exit_initialization_mode)(c);
                    let mut state = std::ptr::null_mut();
                    if (fmu.f.deserialize_fmu_state)(
                        c,
                        crafted.as_ptr().cast(),
                        crafted.len(),
                        &mut state,
                    ) == 0
                    {
                        if (fmu.f.set_fmu_state)(c, state) == 0 {
                            let mut time = 0.0;
                            (fmu.f.get_real_status)(c, 2, &mut time);
                            let started = Instant::now();
                            (fmu.f.do_step)(c, time, 0.1, 1);
                            prop_assert!(
                                started.elapsed() < Duration::from_secs(5),
                                "a step after a restored state took {:?}",
                                started.elapsed()
                            );
                        }
                        (fmu.f.free_fmu_state)(c, &mut state);
                    }
                    (fmu.f.free_instance)(c);
                }
                fmu.take_log();
                Ok(())
            },
        );
    }
}

#[test]
fn any_bytes_sent_to_the_scope_get_an_answer_or_a_close_in_time() {
    let ring: scope::http::SharedRing = Arc::new(Mutex::new(scope::ring::Ring::with_capacity(100)));
    let any_port: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let mut settings = scope::http::ServerSettings::new(any_port, "<p>page</p>".into());
    settings.io_timeout = Duration::from_millis(200);
    let server = scope::http::Server::start(settings, ring).unwrap();
    let address = server.address();
    let host = format!("Host: {address}\r\n");
    let pieces = prop_oneof![
        Just("GET ".to_owned()),
        Just("HEAD ".to_owned()),
        Just("POST ".to_owned()),
        Just("/ ".to_owned()),
        Just("/events ".to_owned()),
        Just("HTTP/1.1\r\n".to_owned()),
        Just(host),
        Just("Host: evil\r\n".to_owned()),
        Just("Transfer-Encoding: chunked\r\nContent-Length: 5\r\n".to_owned()),
        Just("\r\n".to_owned()),
        Just("\n".to_owned()),
        Just("x".repeat(5000)),
        any::<String>(),
        prop::collection::vec(any::<u8>(), 0..64)
            .prop_map(|b| String::from_utf8_lossy(&b).into_owned()),
    ];
    fuzz(
        "scope requests",
        budget(),
        (prop::collection::vec(pieces, 0..12), any::<bool>()),
        |(pieces, hang_up)| {
            let request = pieces.concat();
            let mut socket = TcpStream::connect(address).unwrap();
            socket
                .set_read_timeout(Some(Duration::from_secs(2)))
                .unwrap();
            let _ = socket.write_all(request.as_bytes());
            // Half the clients end their side, half leave it open (the head deadline then answers).
            if hang_up {
                let _ = socket.shutdown(std::net::Shutdown::Write);
            }
            let started = Instant::now();
            let mut first = [0u8; 9];
            let answered = match socket.read(&mut first) {
                Ok(n) => n == 0 || first[..n].starts_with(&b"HTTP/1.1 "[..n]),
                Err(e) => e.kind() == std::io::ErrorKind::ConnectionReset,
            };
            prop_assert!(answered, "no answer and no close to {request:?}");
            prop_assert!(
                started.elapsed() < Duration::from_secs(1),
                "{:?} for {request:?}",
                started.elapsed()
            );
            Ok(())
        },
    );
    let mut socket = TcpStream::connect(address).unwrap();
    socket
        .write_all(format!("GET / HTTP/1.1\r\nHost: {address}\r\n\r\n").as_bytes())
        .unwrap();
    let mut text = String::new();
    socket.read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 200 OK"), "{text}");
}

#[test]
fn any_bytes_sent_to_the_card_emulator_get_answers_and_a_close() {
    use hw_bridge::emulator::{EmulatedRig, EmulatorSettings};
    use hw_bridge::emulator_server::{serve, Knob, Listener, ServerSettings};
    use hw_bridge::wire::Request;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("card.sock");
    let listener = std::os::unix::net::UnixListener::bind(&path).unwrap();
    let rig = EmulatedRig::new(EmulatorSettings {
        conversion_delay: Duration::from_micros(10),
        ..EmulatorSettings::shipped_rig(0.0, 4.0)
    });
    std::thread::spawn(move || {
        serve(
            Listener::Unix(listener),
            rig,
            ServerSettings {
                sample_time: 0.1,
                factor: 100.0,
                fan: Knob::at(4.0),
                trace: None,
            },
        )
    });
    let request = prop_oneof![
        (prop_oneof![Just(0u64), any::<u64>()], any::<u32>())
            .prop_map(|(session, pid)| Request::Hello { session, pid }.encode()),
        any::<u16>().prop_map(|offset| Request::Read { offset }.encode()),
        (0u16..16, any::<u8>())
            .prop_map(|(offset, value)| Request::Write { offset, value }.encode()),
        any::<String>().prop_map(|text| Request::Note(text).encode()),
        prop::collection::vec(any::<u8>(), 0..24),
    ];
    fuzz(
        "card emulator requests",
        budget(),
        prop::collection::vec(request, 0..16),
        |requests| {
            let bytes = requests.concat();
            let mut socket = std::os::unix::net::UnixStream::connect(&path).unwrap();
            socket
                .set_read_timeout(Some(Duration::from_secs(1)))
                .unwrap();
            let _ = socket.write_all(&bytes);
            let _ = socket.shutdown(std::net::Shutdown::Write);
            let started = Instant::now();
            let mut answers = Vec::new();
            let closed = socket.read_to_end(&mut answers);
            prop_assert!(
                closed.is_ok(),
                "no close within 1 s after {bytes:?}: {closed:?}"
            );
            // One answer per request, as the server decodes them: accepted with the payload of
            // its kind, or refused; bytes that are no request get one refusal, then the close.
            let (mut sent, mut got) = (&bytes[..], &answers[..]);
            loop {
                let answer = match Request::decode(&mut sent) {
                    Ok(None) => break,
                    Ok(Some(Request::Hello { .. })) => {
                        hw_bridge::wire::answer::<8>(&mut got).map(|a| a.map(|_| ()))
                    }
                    Ok(Some(Request::Read { .. })) => {
                        hw_bridge::wire::answer::<1>(&mut got).map(|a| a.map(|_| ()))
                    }
                    Ok(Some(_)) => hw_bridge::wire::answer::<0>(&mut got).map(|a| a.map(|_| ())),
                    Err(_) => {
                        let refusal = hw_bridge::wire::answer::<0>(&mut got);
                        prop_assert!(
                            matches!(refusal, Ok(Err(_))),
                            "{refusal:?} for bytes that are no request: {bytes:?}"
                        );
                        break;
                    }
                };
                prop_assert!(
                    answer.is_ok(),
                    "a cut or malformed answer after {bytes:?}: {answers:?}"
                );
            }
            prop_assert!(got.is_empty(), "answers left over after {bytes:?}: {got:?}");
            prop_assert!(started.elapsed() < Duration::from_secs(1));
            Ok(())
        },
    );
    // The card is served on: a new session joins (once the last case's has been left) and reads.
    let device = format!("unix:{}", path.display());
    let until = Instant::now() + Duration::from_secs(2);
    let port = loop {
        match hw_bridge::backends::SocketPort::open(&device, 0) {
            Ok(port) => break port,
            Err(e) if Instant::now() < until => drop(e),
            Err(e) => panic!("{e}"),
        }
    };
    let mut card = hw_bridge::card::Card::new(port, Duration::from_millis(50));
    card.read_ad(1, hw_bridge::ranges::InputRange::Unipolar10)
        .unwrap();
}
