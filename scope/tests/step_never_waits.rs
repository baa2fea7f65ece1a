//! A scope in a real-time loop never makes `fmi2DoStep` wait: Scope.fmu in a Rust master
//! (`fmi-master`), its ring holding an hour of samples, while sixteen `/events` clients
//! reconnect over and over (each asks for the whole backlog, which the server copies out of
//! the ring in chunks under its lock). A step that waited on that lock would sleep in the
//! kernel: the thread's count of voluntary context switches (`getrusage(RUSAGE_THREAD)`)
//! taken around every `fmi2DoStep` stays where it was. So does a step that faults on a
//! page never written before, while a client's thread starts or ends and holds the
//! process's memory map: the scope writes its buffers through when it makes them (a CI
//! run once saw one such switch in 5451 steps, before it did).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use master::{fmu_file, Instance, Library, Start};

const PORT: u16 = 18947;

fn voluntary_switches() -> i64 {
    // SAFETY: getrusage fills the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    assert_eq!(
        unsafe { libc::getrusage(libc::RUSAGE_THREAD, &mut usage) },
        0
    );
    usage.ru_nvcsw
}

#[test]
fn sixteen_reconnecting_clients_never_make_a_step_wait() {
    let lib = Library::load(&fmu_file("Scope")).unwrap();
    let parameters = [
        ("port", Start::Integer(i32::from(PORT))),
        ("history", Start::Real(3600.0)),
    ];
    let mut scope = Instance::with_parameters(&lib, "scope", 0.0, &parameters)
        .unwrap_or_else(|e| panic!("{e}"));
    let inputs: Vec<u32> = (1..=8)
        .map(|k| lib.value_reference("Real", &format!("in{k}")).unwrap())
        .collect();
    let mut t = 0.0;
    // The switches counted around fmi2DoStep alone.
    let mut step = |scope: &mut Instance, k: usize| {
        scope.set(&inputs, &[k as f64; 8]).unwrap();
        let before = voluntary_switches();
        assert_eq!(scope.do_step(t, 0.1), 0);
        let switches = voluntary_switches() - before;
        t += 0.1;
        switches
    };
    // An hour of samples: each new client's backlog is 36,000 of them.
    for k in 0..36_000 {
        step(&mut scope, k);
    }
    let stop = Arc::new(AtomicBool::new(false));
    let backlogs = Arc::new(AtomicUsize::new(0));
    let clients: Vec<_> = (0..16)
        .map(|_| {
            let (stop, backlogs) = (stop.clone(), backlogs.clone());
            std::thread::spawn(move || {
                let mut buffer = vec![0u8; 1 << 16];
                while !stop.load(Ordering::Relaxed) {
                    let Ok(mut socket) = TcpStream::connect(("127.0.0.1", PORT)) else {
                        continue;
                    };
                    let _ = socket.write_all(
                        format!("GET /events HTTP/1.1\r\nHost: 127.0.0.1:{PORT}\r\n\r\n")
                            .as_bytes(),
                    );
                    let _ = socket.set_read_timeout(Some(Duration::from_millis(500)));
                    let mut read = 0;
                    while read < 2_000_000 && !stop.load(Ordering::Relaxed) {
                        match socket.read(&mut buffer) {
                            Ok(0) | Err(_) => break,
                            Ok(n) => read += n,
                        }
                    }
                    backlogs.fetch_add(1, Ordering::Relaxed);
                }
            })
        })
        .collect();
    let started = Instant::now();
    let (mut steps, mut waited) = (0, 0);
    let mut k = 36_000;
    while started.elapsed() < Duration::from_secs(5) {
        waited += step(&mut scope, k);
        steps += 1;
        k += 1;
        std::thread::sleep(Duration::from_micros(500));
    }
    stop.store(true, Ordering::Relaxed);
    clients.into_iter().for_each(|c| c.join().unwrap());
    drop(scope);
    println!(
        "{steps} steps, {} backlogs streamed, {waited} voluntary context switches in fmi2DoStep",
        backlogs.load(Ordering::Relaxed)
    );
    assert!(
        backlogs.load(Ordering::Relaxed) >= 16,
        "the clients were served"
    );
    assert_eq!(waited, 0, "a step waited on the scope's server");
}
