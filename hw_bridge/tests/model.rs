//! The HwBridge model on the emulated card, driven as the runtime drives it: the same
//! numbers as the heating plant within the A/D quantisation, every safety path on the
//! emulator's trace, overrun accounting with stalled steps, the watchdog.

use std::path::Path;
use std::time::Duration;

use fmu_runtime::{Model, StepOutcome, Values};
use hw_bridge::emulator::{Access, Direction};
use hw_bridge::model::{vr, HwBridgeConfig};
use hw_bridge::HwBridge;
use thermal_physics::{HeatingPlant, PlantParameters};

const T: f64 = 0.1;

fn config() -> HwBridgeConfig {
    HwBridgeConfig {
        source: String::new(),
        emulated_plant: "heating_plant.json".into(),
    }
}

fn resources() -> &'static Path {
    Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fmu/models/resources"
    ))
}

/// The store the runtime builds from the variable table's start values.
fn start_values() -> Values {
    Values::from_starts(&HwBridge::variables(&config()))
}

/// A bridge on the emulated card, initialised at t = 0 after `configure`.
fn bridge(configure: impl FnOnce(&mut Values)) -> (HwBridge, Values, Result<(), String>) {
    let mut values = start_values();
    values.booleans[vr::REAL_TIME as usize] = false;
    values.reals[vr::EMULATOR_CONVERSION_DELAY as usize] = 0.0;
    configure(&mut values);
    let mut model = HwBridge::new(&config(), resources()).unwrap();
    let initialised = model
        .initialize(0.0, &mut values)
        .map_err(|e| e.to_string());
    (model, values, initialised)
}

fn step(model: &mut HwBridge, values: &mut Values, k: usize) -> Result<StepOutcome, String> {
    let outcome = model
        .do_step(k as f64 * T, T, values)
        .map_err(|e| e.to_string());
    model.calculate_outputs(values);
    outcome
}

/// The safety property: the last two writes set the D/A to code 0, low byte then high
/// byte, and nothing is written after them.
fn assert_left_safe(trace: &[Access]) {
    let writes: Vec<(u16, u8)> = trace
        .iter()
        .filter(|a| a.direction == Direction::Write)
        .map(|a| (a.offset, a.value))
        .collect();
    assert!(writes.len() >= 2, "no writes in the trace");
    assert_eq!(
        &writes[writes.len() - 2..],
        &[(0x04, 0), (0x05, 0)],
        "the last writes are not D/A code 0"
    );
}

fn plant_parameters() -> PlantParameters {
    let text = std::fs::read_to_string(resources().join("heating_plant.json")).unwrap();
    let file: serde_json::Value = serde_json::from_str(&text).unwrap();
    serde_json::from_value(file["plant"].clone()).unwrap()
}

#[test]
fn the_emulated_rig_gives_the_heating_plant_within_the_ad_quantisation() {
    let (mut model, mut values, initialised) = bridge(|values| {
        values.reals[vr::U as usize] = 0.8;
        values.reals[vr::EMULATOR_U_START as usize] = 0.8;
    });
    initialised.unwrap();
    // The heating plant of eq. 3.1 itself, stepped with the same (u, v); u as the D/A
    // holds it: 0..5 V in 4095 steps.
    let da = |u: f64| (u / 5.0 * 4095.0).round() * 5.0 / 4095.0;
    let mut plant = HeatingPlant::at_rest(plant_parameters(), T, da(0.8), 4.0).unwrap();
    let half_lsb = 0.5 * 10.0 / 4095.0;
    let mut worst: f64 = 0.0;
    for k in 0..600 {
        let u = 0.8 + 0.6 * ((k / 50) % 3) as f64 * if k % 7 == 0 { 0.9 } else { 1.0 };
        let fan = if (200..300).contains(&k) { 4.8 } else { 4.0 };
        values.reals[vr::U as usize] = u;
        values.reals[vr::FAN_SETTING as usize] = fan;
        assert_eq!(
            step(&mut model, &mut values, k).unwrap(),
            StepOutcome::Continue
        );
        plant.step(da(u), fan);
        let difference = (values.real(vr::Y) - plant.output()).abs();
        worst = worst.max(difference);
        assert!(
            difference <= half_lsb + 1e-12,
            "sample {k}: y = {} V, the plant gives {} V",
            values.real(vr::Y),
            plant.output()
        );
        assert!((values.real(vr::V) - fan).abs() <= half_lsb + 1e-12);
    }
    assert!(worst > 0.0, "the A/D did not quantise at all");
    assert!(values.boolean(vr::HEATER_ON));
}

#[test]
fn terminate_reset_free_and_errors_leave_the_heater_off() {
    // enter_safe_state is what the runtime calls on each of them; the trace must end with D/A 0.
    let (mut model, mut values, initialised) = bridge(|values| values.reals[vr::U as usize] = 1.5);
    initialised.unwrap();
    for k in 0..5 {
        step(&mut model, &mut values, k).unwrap();
    }
    assert!(values.boolean(vr::HEATER_ON));
    model.enter_safe_state();
    let trace = model.trace().unwrap();
    assert_left_safe(&trace);
    model.calculate_outputs(&mut values);
    assert!(!values.boolean(vr::HEATER_ON));
    // A second call (free after terminate) writes nothing more.
    model.enter_safe_state();
    assert_eq!(model.trace().unwrap(), trace);
    // And a step after it touches nothing: it reports why the heater is off.
    match step(&mut model, &mut values, 5).unwrap() {
        StepOutcome::Terminate(reason) => assert!(
            reason.contains("terminated, reset, freed or failed"),
            "{reason}"
        ),
        other => panic!("{other:?}"),
    }
    assert_eq!(model.trace().unwrap(), trace);
}

#[test]
fn int_stuck_low_refuses_initialisation_with_its_register_and_leaves_the_heater_off() {
    let (model, _, initialised) =
        bridge(|values| values.strings[vr::EMULATOR_FAULT as usize] = "int_stuck_low".into());
    let error = initialised.unwrap_err();
    assert!(
        error.starts_with(
            "A/D channel 0: INT (bit 4 of the status register, base + 0x08) was not set"
        ),
        "{error}"
    );
    assert_left_safe(&model.trace().unwrap());
}

#[test]
fn a_wrong_channel_refuses_initialisation_and_leaves_the_heater_off() {
    let (model, _, initialised) =
        bridge(|values| values.strings[vr::EMULATOR_FAULT as usize] = "wrong_channel".into());
    assert_eq!(
        initialised.unwrap_err(),
        "A/D channel 0: the A/D low register (base + 0x00) names channel 1 in bits 3..0"
    );
    assert_left_safe(&model.trace().unwrap());
}

#[test]
fn an_unplugged_sensor_or_a_stuck_bit_is_an_implausible_reading() {
    for fault in ["sensor_unplugged", "stuck_bit"] {
        let (model, _, initialised) =
            bridge(|values| values.strings[vr::EMULATOR_FAULT as usize] = fault.into());
        let error = initialised.unwrap_err();
        assert!(
            error.starts_with("implausible sensor reading y = "),
            "{fault}: {error}"
        );
        assert!(
            error.contains("outside [sensor_min, sensor_max] = [0.25, 6] V"),
            "{fault}: {error}"
        );
        assert_left_safe(&model.trace().unwrap());
    }
}

#[test]
fn an_overheating_rig_trips_the_over_temperature_limit() {
    let (mut model, mut values, initialised) =
        bridge(|values| values.strings[vr::EMULATOR_FAULT as usize] = "overheating".into());
    initialised.unwrap();
    let mut reason = None;
    for k in 0..1000 {
        if let StepOutcome::Terminate(why) = step(&mut model, &mut values, k).unwrap() {
            reason = Some((k, why));
            break;
        }
    }
    let (k, reason) = reason.expect("the over-temperature limit never tripped");
    assert!(
        reason.starts_with("over-temperature: T = ")
            && reason.ends_with("exceeds over_temperature = 80 degC"),
        "{reason}"
    );
    // Measured T is just above 80 degC at the trip.
    assert!(
        values.real(vr::T) > 80.0 && values.real(vr::T) < 82.0,
        "T = {} at sample {k}",
        values.real(vr::T)
    );
    assert_left_safe(&model.trace().unwrap());
    assert!(!values.boolean(vr::HEATER_ON));
}

#[test]
fn stalled_steps_count_overruns_and_the_limit_turns_the_heater_off() {
    let (mut model, mut values, initialised) = bridge(|values| {
        values.booleans[vr::REAL_TIME as usize] = true;
        values.reals[vr::REAL_TIME_FACTOR as usize] = 10.0; // 10 ms per sample
        values.reals[vr::MAX_LATENESS as usize] = 0.015;
        values.integers[vr::OVERRUN_LIMIT as usize] = 1;
    });
    initialised.unwrap();
    assert_eq!(
        step(&mut model, &mut values, 0).unwrap(),
        StepOutcome::Continue
    );
    // The master stalls 40 ms: the next sample's deadline (10 ms after the last) is 30 ms past.
    std::thread::sleep(Duration::from_millis(40));
    assert_eq!(
        step(&mut model, &mut values, 1).unwrap(),
        StepOutcome::Continue
    );
    assert_eq!(values.integer(vr::OVERRUNS), 1);
    assert!(
        values.real(vr::LATENESS) >= 0.025,
        "lateness {}",
        values.real(vr::LATENESS)
    );
    std::thread::sleep(Duration::from_millis(40));
    match step(&mut model, &mut values, 2).unwrap() {
        StepOutcome::Terminate(reason) => assert!(reason.starts_with("2 overruns (samples more than max_lateness = 0.015 s late) exceed overrun_limit = 1"), "{reason}"),
        other => panic!("{other:?}"),
    }
    assert_eq!(values.integer(vr::OVERRUNS), 2);
    assert_left_safe(&model.trace().unwrap());
}

#[test]
fn deadlines_count_from_the_start_so_one_late_sample_is_caught_up() {
    let (mut model, mut values, initialised) = bridge(|values| {
        values.booleans[vr::REAL_TIME as usize] = true;
        values.reals[vr::REAL_TIME_FACTOR as usize] = 10.0;
        values.reals[vr::MAX_LATENESS as usize] = 0.005;
    });
    initialised.unwrap();
    let started = std::time::Instant::now();
    step(&mut model, &mut values, 0).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    for k in 1..20 {
        step(&mut model, &mut values, k).unwrap();
    }
    // 20 samples of 10 ms from the first step: 200 ms, however the stall fell (the samples due
    // at 20, 30, 40, 50 ms are taken at once, 40, 30, 20, 10 ms late); counted from each wake-up
    // instead it would be 250 ms or more.
    let elapsed = started.elapsed().as_secs_f64();
    assert!(
        (0.199..0.240).contains(&elapsed),
        "20 samples took {elapsed} s"
    );
    assert!(values.integer(vr::OVERRUNS) >= 4);
}

#[test]
fn the_watchdog_turns_the_heater_off_when_the_master_stops_calling() {
    let (mut model, mut values, initialised) = bridge(|values| {
        values.reals[vr::U as usize] = 1.5;
        values.reals[vr::WATCHDOG_TIMEOUT as usize] = 0.05;
    });
    initialised.unwrap();
    for k in 0..3 {
        step(&mut model, &mut values, k).unwrap();
    }
    let before = model.trace().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let after = model.trace().unwrap();
    assert_eq!(
        after.len(),
        before.len() + 2,
        "the watchdog wrote nothing, or more than the D/A"
    );
    assert_left_safe(&after);
    match step(&mut model, &mut values, 3).unwrap() {
        StepOutcome::Terminate(reason) => assert_eq!(
            reason,
            "watchdog: no fmi2DoStep within 0.05 s of the last one"
        ),
        other => panic!("{other:?}"),
    }
    assert_eq!(model.trace().unwrap(), after);
    assert!(!values.boolean(vr::HEATER_ON));
}

#[test]
fn the_watchdog_does_not_count_the_time_inside_a_step() {
    // 100 ms samples in real time, a watchdog of 50 ms: each step sleeps longer than the timeout.
    let (mut model, mut values, initialised) = bridge(|values| {
        values.booleans[vr::REAL_TIME as usize] = true;
        values.reals[vr::WATCHDOG_TIMEOUT as usize] = 0.05;
    });
    initialised.unwrap();
    for k in 0..4 {
        assert_eq!(
            step(&mut model, &mut values, k).unwrap(),
            StepOutcome::Continue
        );
    }
}

#[test]
fn bad_parameters_are_refused_by_name() {
    type Configure = fn(&mut Values);
    let cases: [(&str, Configure); 5] = [
        (
            "backend \"usb\" is not one of emulated, port, comedi, socket",
            |v| v.strings[vr::BACKEND as usize] = "usb".into(),
        ),
        ("parameter sensor_range = 12 is outside [0, 9]", |v| {
            v.integers[vr::SENSOR_RANGE as usize] = 12
        }),
        ("parameter fan_channel = 16 is outside [0, 15]", |v| {
            v.integers[vr::FAN_CHANNEL as usize] = 16
        }),
        ("sensor_channel and fan_channel are both 0", |v| {
            v.integers[vr::FAN_CHANNEL as usize] = 0
        }),
        ("parameter da_range = 2 is outside [0, 1]", |v| {
            v.integers[vr::DA_RANGE as usize] = 2
        }),
    ];
    for (message, configure) in cases {
        assert_eq!(bridge(configure).2.unwrap_err(), message);
    }
}

#[test]
fn the_port_backend_locks_its_device_node_and_names_the_holder() {
    let dir = tempfile::tempdir().unwrap();
    let device = dir.path().join("port");
    std::fs::write(&device, []).unwrap();
    let configure = |values: &mut Values| {
        values.strings[vr::BACKEND as usize] = "port".into();
        values.strings[vr::DEVICE as usize] = device.to_str().unwrap().into();
        values.booleans[vr::DEVICE_MAY_BE_FILE as usize] = true;
        // A program that links the library has no guardian beside it: cargo builds this one.
        values.strings[vr::GUARDIAN as usize] = env!("CARGO_BIN_EXE_hw-bridge-guardian").into();
    };
    let holder = std::fs::File::open(&device).unwrap();
    hw_bridge::lock::lock_device(
        std::os::fd::AsRawFd::as_raw_fd(&holder),
        "the holder's",
        true,
    )
    .unwrap();
    let error = bridge(configure).2.unwrap_err();
    let expected = format!(
        "backend port: cannot open {0}: the card is in use: {0} is locked by process {1}",
        device.display(),
        std::process::id()
    );
    assert_eq!(error, expected);
    drop(holder);
    // Without the lock it opens, and then finds no card in an ordinary file.
    let error = bridge(configure).2.unwrap_err();
    assert!(error.starts_with("A/D channel 0: INT"), "{error}");
    // Nothing was made beside the device.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}
