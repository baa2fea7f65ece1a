//! The `HwBridge` FMU: heater command `u` out through the D/A, the temperature sensor
//! `y` and the fan voltage `v` in through the A/D, paced to the wall clock.
//!
//! Each sample instant of a step (the runtime's clock rule): write `u` to the D/A, sleep
//! to the instant's absolute deadline (real time on), let the emulated rig advance one
//! sample, read `y` and `v`. Lateness, overruns and the heater's state are outputs. The
//! heater goes to 0 V on terminate, reset, free, every error, a caught panic, the overrun
//! limit, over-temperature, an implausible sensor reading, and when the watchdog sees
//! no step within its timeout. On a real card the guardian process turns it off too when
//! the master dies or freezes; each sample and each step's end is its heartbeat.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use fmu_runtime::{
    Model, ModelInfo, ModelResult, SampleClock, StateError, StateReader, StateWriter, StepOutcome,
    Values, Variable,
};
use serde::Deserialize;
use thermal_physics::{HeatingPlant, PlantParameters};

use crate::backends::RealCard;
use crate::backends::{Backend, BackendChoice, ComediSettings};
use crate::card;
use crate::emulator::{Access, EmulatorSettings, Fault, Wiring};
use crate::guardian::{self, Guardian};
#[cfg(unix)]
use crate::lock::lock_device;
use crate::pacing::{self, FifoScheduling, Lateness, Pacer};
use crate::ranges::{InputRange, OutputRange};
use crate::rig::{self, Rig, SharedRig};
use crate::watchdog::Watchdog;

/// The sensor gives 1 V per 20 degC.
pub const DEGC_PER_VOLT: f64 = 20.0;

/// `resources/parameters.json` of the FMU.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HwBridgeConfig {
    /// What the FMU is and where its defaults come from (shown in its documentation).
    pub source: String,
    /// The file in `resources/` with the emulated rig's plant, in the heating plant's format.
    pub emulated_plant: String,
}

/// The start value of the input `fan_setting` (V).
pub const FAN_SETTING_START: f64 = 4.0;

/// Value references, per type.
pub mod vr {
    // Reals
    pub const U: u32 = 0;
    pub const FAN_SETTING: u32 = 1;
    pub const Y: u32 = 2;
    pub const T: u32 = 3;
    pub const V: u32 = 4;
    pub const LATENESS: u32 = 5;
    pub const LATENESS_MAX: u32 = 6;
    pub const SAMPLE_TIME: u32 = 7;
    pub const REAL_TIME_FACTOR: u32 = 8;
    pub const MAX_LATENESS: u32 = 9;
    pub const OVER_TEMPERATURE: u32 = 10;
    pub const SENSOR_MIN: u32 = 11;
    pub const SENSOR_MAX: u32 = 12;
    pub const WATCHDOG_TIMEOUT: u32 = 13;
    pub const CONVERSION_TIMEOUT: u32 = 14;
    pub const EMULATOR_CONVERSION_DELAY: u32 = 15;
    pub const EMULATOR_U_START: u32 = 16;
    pub const EMULATOR_V_START: u32 = 17;
    pub const U_APPLIED: u32 = 18;
    // Integers
    pub const OVERRUNS: u32 = 0;
    pub const BASE_ADDRESS: u32 = 1;
    pub const SENSOR_CHANNEL: u32 = 2;
    pub const FAN_CHANNEL: u32 = 3;
    pub const SENSOR_RANGE: u32 = 4;
    pub const FAN_RANGE: u32 = 5;
    pub const DA_RANGE: u32 = 6;
    pub const OVERRUN_LIMIT: u32 = 7;
    pub const REALTIME_PRIORITY: u32 = 8;
    pub const EMULATOR_STUCK_BIT: u32 = 9;
    pub const COMEDI_AI_SUBDEVICE: u32 = 10;
    pub const COMEDI_AO_SUBDEVICE: u32 = 11;
    pub const COMEDI_AO_CHANNEL: u32 = 12;
    pub const COMEDI_AO_RANGE: u32 = 13;
    // Booleans
    pub const HEATER_ON: u32 = 0;
    pub const REAL_TIME: u32 = 1;
    pub const LOCK_MEMORY: u32 = 2;
    pub const DEVICE_MAY_BE_FILE: u32 = 3;
    pub const TRACE_OVERWRITE: u32 = 4;
    // Strings
    pub const BACKEND: u32 = 0;
    pub const DEVICE: u32 = 1;
    pub const COMEDI_LIBRARY: u32 = 2;
    pub const EMULATOR_FAULT: u32 = 3;
    pub const TRACE_FILE: u32 = 4;
    pub const GUARDIAN: u32 = 5;
    pub const RIG_FILE: u32 = 6;
}

/// The parameters, checked, as initialisation reads them.
#[derive(Debug, Clone)]
struct Settings {
    sample_time: f64,
    real_time: bool,
    /// Wall-clock seconds per sample.
    wall_period: f64,
    max_lateness: f64,
    overrun_limit: u32,
    over_temperature: f64,
    plausible: (f64, f64),
    watchdog_timeout: Duration,
    sensor: (u8, InputRange),
    fan: (u8, InputRange),
    output_range: OutputRange,
    realtime_priority: i32,
    lock_memory: bool,
}

fn integer(values: &Values, vr: u32, name: &str, min: i64, max: i64) -> ModelResult<i64> {
    let value = i64::from(values.integer(vr));
    if value < min || value > max {
        return Err(format!("parameter {name} = {value} is outside [{min}, {max}]").into());
    }
    Ok(value)
}

impl Settings {
    /// How long the guardian waits for the next heartbeat, given at each sample: the
    /// watchdog's timeout, or, when a sample's wait for its deadline takes more than half
    /// of that, the wait, the lateness allowed and half the timeout.
    fn sample_allowance(&self) -> Duration {
        let gap = if self.real_time {
            self.wall_period
        } else {
            0.0
        };
        let timeout = self.watchdog_timeout.as_secs_f64();
        Duration::from_secs_f64(timeout.max(gap + self.max_lateness + timeout / 2.0))
    }

    fn read(values: &Values) -> ModelResult<Settings> {
        let channel =
            |vr, name| -> ModelResult<u8> { Ok(card::channel(integer(values, vr, name, 0, 15)?)?) };
        let input_range = |vr, name| -> ModelResult<InputRange> {
            Ok(InputRange::from_code(integer(values, vr, name, 0, 9)?)?)
        };
        let sensor = (
            channel(vr::SENSOR_CHANNEL, "sensor_channel")?,
            input_range(vr::SENSOR_RANGE, "sensor_range")?,
        );
        let fan = (
            channel(vr::FAN_CHANNEL, "fan_channel")?,
            input_range(vr::FAN_RANGE, "fan_range")?,
        );
        if sensor.0 == fan.0 {
            return Err(format!("sensor_channel and fan_channel are both {}", sensor.0).into());
        }
        let plausible = (values.real(vr::SENSOR_MIN), values.real(vr::SENSOR_MAX));
        if plausible.0 >= plausible.1 {
            return Err(format!(
                "the plausible sensor range [sensor_min, sensor_max] = [{}, {}] V is empty",
                plausible.0, plausible.1
            )
            .into());
        }
        let sample_time = values.real(vr::SAMPLE_TIME);
        Ok(Settings {
            sample_time,
            real_time: values.boolean(vr::REAL_TIME),
            wall_period: sample_time / values.real(vr::REAL_TIME_FACTOR),
            max_lateness: values.real(vr::MAX_LATENESS),
            overrun_limit: integer(
                values,
                vr::OVERRUN_LIMIT,
                "overrun_limit",
                0,
                i64::from(i32::MAX),
            )? as u32,
            over_temperature: values.real(vr::OVER_TEMPERATURE),
            plausible,
            watchdog_timeout: Duration::from_secs_f64(values.real(vr::WATCHDOG_TIMEOUT)),
            sensor,
            fan,
            output_range: OutputRange::from_code(integer(values, vr::DA_RANGE, "da_range", 0, 1)?)?,
            realtime_priority: integer(values, vr::REALTIME_PRIORITY, "realtime_priority", 0, 99)?
                as i32,
            lock_memory: values.boolean(vr::LOCK_MEMORY),
        })
    }
}

/// The `device` parameter, or the backend's usual device when it is empty.
fn device(values: &Values, usual: &str) -> String {
    let device = values.string(vr::DEVICE);
    if device.is_empty() { usual } else { device }.to_owned()
}

fn unsigned(values: &Values, vr: u32, name: &str) -> ModelResult<u32> {
    Ok(integer(values, vr, name, 0, i64::from(i32::MAX))? as u32)
}

#[derive(Debug)]
pub struct HwBridge {
    plant: PlantParameters,
    settings: Option<Settings>,
    rig: Option<SharedRig>,
    watchdog: Option<Watchdog>,
    fifo: Option<FifoScheduling>,
    clock: SampleClock<2>,
    /// Samples taken since initialisation.
    samples: u64,
    /// The deadlines, from the first step on, and the sample they count from.
    pacer: Option<(Pacer, u64)>,
    lateness: Lateness,
    /// The last measurement: sensor and fan voltage (V).
    measured: (f64, f64),
    /// The inputs sampled at the instants of the current step.
    instants: Vec<[f64; 2]>,
    /// Warnings for the master, logged by the runtime as `fmi2Warning`.
    warnings: Vec<String>,
    /// Whether a move of `fan_setting` is still to be said to be ignored: on a real card,
    /// until this initialisation has said it.
    fan_setting_move_unsaid: bool,
    /// The trace file this instance created, which it may write again on a new initialisation.
    trace_created: Option<String>,
}

impl HwBridge {
    /// The emulator's trace of port accesses, oldest first (`None` on another backend).
    pub fn trace(&self) -> Option<Vec<Access>> {
        self.rig
            .as_ref()
            .and_then(|rig| rig::lock(rig).backend().emulator().map(|e| e.trace()))
    }

    /// SCHED_FIFO or mlockall refused, fan_setting ignored, a failed heater-off write:
    /// for the master's log, through the runtime.
    fn warn(&mut self, message: String) {
        self.warnings.push(message);
    }

    /// On a real card, says once per initialisation that `fan_setting` is ignored, when the
    /// master has moved it from its start value (a master that leaves it hears nothing).
    fn say_if_fan_setting_ignored(&mut self, values: &Values, fan_channel: u8) {
        if self.fan_setting_move_unsaid && values.real(vr::FAN_SETTING) != FAN_SETTING_START {
            self.fan_setting_move_unsaid = false;
            self.warn(format!("the input fan_setting = {} is ignored by the {} backend: the rig's fan is set by hand and read on A/D channel {fan_channel}", values.real(vr::FAN_SETTING), values.string(vr::BACKEND)));
        }
    }

    /// Heater off for `reason`, watchdog stopped, normal scheduling again. The rig stays
    /// (latched) so that its outputs and trace can still be read.
    fn shut_down(&mut self, reason: &str) {
        self.watchdog = None;
        let failed = self
            .rig
            .as_ref()
            .and_then(|rig| rig::lock(rig).heater_off(reason).err());
        if let Some(e) = failed {
            self.warn(format!("turning the heater off failed: {e}"));
        }
        self.fifo = None;
    }

    fn choice(&mut self, values: &Values, settings: &Settings) -> ModelResult<BackendChoice> {
        Ok(match values.string(vr::BACKEND) {
            "emulated" => {
                let trace_file = match values.string(vr::TRACE_FILE) {
                    "" => None,
                    path => {
                        let replace = values.boolean(vr::TRACE_OVERWRITE) || self.trace_created.as_deref() == Some(path);
                        let file = files::create_new(Path::new(path), replace).map_err(|e| match e {
                            files::FileError::Exists(_) if !replace => format!("cannot create trace_file {path}: {e}; trace_overwrite = true replaces it"),
                            e => format!("cannot create trace_file {path}: {e}"),
                        })?;
                        self.trace_created = Some(path.to_owned());
                        Some(file)
                    }
                };
                // The emulated rig starts at rest under parameters, as HeatingPlant does under
                // u_start and v_start, so that the first readings depend on no input.
                let u = settings.output_range.span();
                let u = u.to_volts(u.to_code(values.real(vr::EMULATOR_U_START), "emulator_u_start")?);
                let fan = values.real(vr::EMULATOR_V_START);
                let plant = match values.string(vr::RIG_FILE) {
                    "" => self.plant.clone(),
                    path => crate::emulator::read_rig(Path::new(path), &self.plant)?,
                };
                BackendChoice::Emulated(Box::new(EmulatorSettings {
                    plant: HeatingPlant::at_rest(plant, settings.sample_time, u, fan)?,
                    wiring: Wiring { sensor_channel: settings.sensor.0, fan_channel: settings.fan.0 },
                    output_range: settings.output_range,
                    conversion_delay: Duration::from_secs_f64(values.real(vr::EMULATOR_CONVERSION_DELAY)),
                    fault: Fault::parse(values.string(vr::EMULATOR_FAULT), i64::from(values.integer(vr::EMULATOR_STUCK_BIT)))?,
                    fan_setting: fan,
                    trace_file,
                }))
            }
            "port" => BackendChoice::Real(RealCard::Port {
                device: device(values, crate::backends::port::DEFAULT_DEVICE),
                base_address: integer(values, vr::BASE_ADDRESS, "base_address", 0, 0xFFFF)? as u64,
            }),
            "comedi" => BackendChoice::Real(RealCard::Comedi(ComediSettings {
                library: values.string(vr::COMEDI_LIBRARY).to_owned(),
                device: device(values, "/dev/comedi0"),
                ai_subdevice: unsigned(values, vr::COMEDI_AI_SUBDEVICE, "comedi_ai_subdevice")?,
                ao_subdevice: unsigned(values, vr::COMEDI_AO_SUBDEVICE, "comedi_ao_subdevice")?,
                ao_channel: unsigned(values, vr::COMEDI_AO_CHANNEL, "comedi_ao_channel")?,
                ao_range: unsigned(values, vr::COMEDI_AO_RANGE, "comedi_ao_range")?,
            })),
            "socket" => match values.string(vr::DEVICE) {
                "" => return Err("backend socket needs a device: unix:PATH or tcp:127.0.0.1:PORT, where hw-rig-emulator serves the card".into()),
                device => BackendChoice::Real(RealCard::Socket { device: device.to_owned(), session: 0 }),
            },
            other => return Err(crate::backends::BackendError::Unknown(other.to_owned()).into()),
        })
    }

    /// Opens the card and locks its device node before any access, turns the heater off,
    /// and starts the guardian of a real card.
    fn open(&mut self, values: &Values, settings: &Settings) -> ModelResult<Rig> {
        let choice = self.choice(values, settings)?;
        let name = choice.name();
        #[cfg(unix)]
        let device = choice.device().to_owned();
        let real = match &choice {
            BackendChoice::Real(card) => Some(card.clone()),
            BackendChoice::Emulated(_) => None,
        };
        let timeout = Duration::from_secs_f64(values.real(vr::CONVERSION_TIMEOUT));
        let backend = Backend::open(choice, settings.output_range, timeout)?;
        #[cfg(unix)]
        if let Some(fd) = backend.descriptor() {
            lock_device(fd, &device, values.boolean(vr::DEVICE_MAY_BE_FILE))
                .map_err(|reason| format!("backend {name}: cannot open {device}: {reason}"))?;
        }
        let mut rig = Rig::new(backend, settings.output_range)?;
        if let Some(card) = real {
            let card = match card {
                RealCard::Socket { device, .. } => RealCard::Socket {
                    device,
                    session: rig.backend().session(),
                },
                card => card,
            };
            let executable = match values.string(vr::GUARDIAN) {
                "" => {
                    guardian::beside_this_library().map_err(|e| format!("backend {name}: {e}"))?
                }
                path => path.into(),
            };
            let orders = guardian::Orders {
                card,
                da_range: settings.output_range as i64,
                master: std::process::id(),
            };
            #[cfg(unix)]
            let guardian = Guardian::start(&executable, &orders, rig.backend().descriptor());
            #[cfg(windows)]
            let guardian = Guardian::start(&executable, &orders);
            rig.guard(guardian.map_err(|e| format!("backend {name}: {e}"))?);
        }
        Ok(rig)
    }

    /// Reads the sensor and the fan, and checks the reading.
    fn measure(&mut self, rig: &mut Rig, settings: &Settings) -> ModelResult<Option<String>> {
        let y = rig.read(settings.sensor.0, settings.sensor.1)?;
        let v = rig.read(settings.fan.0, settings.fan.1)?;
        self.measured = (y, v);
        let (min, max) = settings.plausible;
        if !(min..=max).contains(&y) {
            return Ok(Some(format!(
                "implausible sensor reading y = {y} V on A/D channel {}, outside [sensor_min, sensor_max] = [{min}, {max}] V (sensor unplugged or broken?)",
                settings.sensor.0
            )));
        }
        let temperature = DEGC_PER_VOLT * y;
        if temperature > settings.over_temperature {
            return Ok(Some(format!(
                "over-temperature: T = {temperature} degC exceeds over_temperature = {} degC",
                settings.over_temperature
            )));
        }
        Ok(None)
    }

    /// Why the rig may not go on: the heater was turned off for good, or the watchdog has
    /// acted (it records why before the card is free for it to turn the heater off).
    fn stopped(&self, rig: &mut Rig) -> Option<String> {
        rig.halted()
            .or_else(|| self.watchdog.as_ref().and_then(Watchdog::fired))
    }

    /// One sample instant: `u` out, sleep to the deadline, the rig advances, `y` and `v` in.
    fn sample(
        &mut self,
        rig: &SharedRig,
        settings: &Settings,
        [u, fan]: [f64; 2],
    ) -> ModelResult<StepOutcome> {
        {
            let mut rig = rig::lock(rig);
            if let Some(reason) = rig.beat(settings.sample_allowance()) {
                return Ok(StepOutcome::Terminate(reason));
            }
            rig.write_heater(u)?;
            if let Some(reason) = rig.halted() {
                return Ok(StepOutcome::Terminate(reason));
            }
        }
        if settings.real_time {
            let (pacer, first) = *self
                .pacer
                .get_or_insert_with(|| (Pacer::starting_now(settings.wall_period), self.samples));
            self.lateness.record(
                pacer.wait_for(self.samples + 1 - first),
                settings.max_lateness,
            );
        }
        let mut rig = rig::lock(rig);
        // The watchdog or the guardian may have acted while this sample waited.
        if let Some(reason) = self.stopped(&mut rig) {
            return Ok(StepOutcome::Terminate(reason));
        }
        if let Some(emulator) = rig.backend_mut().emulator_mut() {
            emulator.advance(fan);
        }
        self.samples += 1;
        if let Some(reason) = self.measure(&mut rig, settings)? {
            return Ok(StepOutcome::Terminate(reason));
        }
        // The watchdog may have acted while this step ran too long.
        if let Some(reason) = self.stopped(&mut rig) {
            return Ok(StepOutcome::Terminate(reason));
        }
        if let Some(failure) = rig.backend().emulator().and_then(|e| e.trace_failure()) {
            return Err(failure.to_owned().into());
        }
        if self.lateness.overruns > settings.overrun_limit {
            return Ok(StepOutcome::Terminate(format!(
                "{} overruns (samples more than max_lateness = {} s late) exceed overrun_limit = {}; the last sample was {} s late",
                self.lateness.overruns, settings.max_lateness, settings.overrun_limit, self.lateness.last
            )));
        }
        Ok(StepOutcome::Continue)
    }

    fn run_instants(&mut self, rig: &SharedRig, settings: &Settings) -> ModelResult<StepOutcome> {
        let instants = std::mem::take(&mut self.instants);
        let mut outcome = Ok(StepOutcome::Continue);
        for &inputs in &instants {
            outcome = self.sample(rig, settings, inputs);
            if !matches!(outcome, Ok(StepOutcome::Continue)) {
                break;
            }
        }
        self.instants = instants;
        outcome
    }

    /// Opens the card, takes the first sample and starts the watchdog.
    fn open_and_check(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        let settings = Settings::read(values)?;
        self.fan_setting_move_unsaid = values.string(vr::BACKEND) != "emulated";
        self.say_if_fan_setting_ignored(values, settings.fan.0);
        let rig = Arc::new(Mutex::new(self.open(values, &settings)?));
        self.rig = Some(Arc::clone(&rig));
        if let Some(reason) = self.measure(&mut rig::lock(&rig), &settings)? {
            return Err(reason.into());
        }
        self.watchdog = Some(
            Watchdog::start(Arc::clone(&rig), settings.watchdog_timeout)
                .map_err(|e| format!("cannot start the watchdog thread: {e}"))?,
        );
        if settings.realtime_priority > 0 {
            match pacing::raise_to_fifo(settings.realtime_priority) {
                Ok(guard) => self.fifo = Some(guard),
                Err(message) => self.warn(message),
            }
        }
        if settings.lock_memory {
            if let Err(message) = pacing::lock_memory() {
                self.warn(message);
            }
        }
        self.clock = SampleClock::new(settings.sample_time, start_time);
        self.samples = 0;
        self.pacer = None;
        self.lateness = Lateness::default();
        self.settings = Some(settings);
        Ok(())
    }
}

impl Model for HwBridge {
    const INFO: ModelInfo = ModelInfo {
        model_name: "HwBridge",
        model_identifier: "hw_bridge",
        description: "The Advantech PCL-818HG card on the air heater rig (heater u through the D/A, sensor y and fan v through the A/D), paced to the wall clock; backends emulated (default: a register-level emulator wired to the heating plant), port and comedi",
        sample_time: 0.1,
        default_stop_time: 300.0,
        can_handle_variable_communication_step_size: true,
        single_instance: true,
    };

    type Config = HwBridgeConfig;

    /// The card is opened with parameters alone, and takes no sample before the first
    /// step: a master's writes of `u` or `fan_setting` in initialisation mode do not close
    /// and reopen it (its lock and its watchdog with it).
    const INITIALIZE_READS_INPUTS: bool = false;

    fn variables(_config: &HwBridgeConfig) -> Vec<Variable> {
        use Variable as V;
        vec![
            V::real_input(vr::U, "u", "V", 0.0, "Heater command, written to the D/A (clamped into its range)").range(0.0, 10.0),
            V::real_input(vr::FAN_SETTING, "fan_setting", "V", FAN_SETTING_START, "The emulated rig's fan knob (emulated backend only; a real rig's fan is set by hand)").range(3.0, 5.0),
            V::real_output(vr::Y, "y", "V", "Temperature sensor voltage read on the A/D (1 V per 20 degC)"),
            V::real_output(vr::T, "T", "degC", "Measured temperature, 20 y"),
            V::real_output(vr::V, "v", "V", "Fan voltage read on the A/D"),
            V::real_output(vr::U_APPLIED, "u_applied", "V", "Heater voltage the D/A holds: the last u written, clamped into the D/A's range and rounded to its code (0 once the heater is off)"),
            V::real_output(vr::LATENESS, "lateness", "s", "How late the last sample was taken after its deadline (wall clock)"),
            V::real_output(vr::LATENESS_MAX, "lateness_max", "s", "The largest lateness since initialisation"),
            V::real_parameter(vr::SAMPLE_TIME, "sample_time", "s", 0.1, "Sample time T of the loop").range(1e-4, 10.0),
            V::real_parameter(vr::REAL_TIME_FACTOR, "real_time_factor", "1", 1.0, "Simulated seconds per wall-clock second (1: wall clock; 10: ten times faster)").range(0.01, 1000.0),
            V::real_parameter(vr::MAX_LATENESS, "max_lateness", "s", 0.01, "A sample later than this (wall clock) is an overrun").range(0.0, 10.0),
            V::real_parameter(vr::OVER_TEMPERATURE, "over_temperature", "degC", 80.0, "Above this measured temperature the heater is turned off and the run ends"),
            V::real_parameter(vr::SENSOR_MIN, "sensor_min", "V", 0.25, "Lowest plausible sensor voltage (5 degC)"),
            V::real_parameter(vr::SENSOR_MAX, "sensor_max", "V", 6.0, "Highest plausible sensor voltage (120 degC); an unplugged input reads full scale"),
            V::real_parameter(vr::WATCHDOG_TIMEOUT, "watchdog_timeout", "s", 1.0, "The heater goes off when no fmi2DoStep follows the last one within this time, or when a step runs this long past its samples at the wall clock and max_lateness (wall clock)").range(1e-3, 3600.0),
            V::real_parameter(vr::CONVERSION_TIMEOUT, "conversion_timeout", "s", 1e-3, "How long an A/D read waits for INT before it fails").range(1e-6, 1.0),
            V::real_parameter(vr::EMULATOR_CONVERSION_DELAY, "emulator_conversion_delay", "s", 1e-5, "Emulated card: INT comes this long after the trigger").range(0.0, 1.0),
            V::real_parameter(vr::EMULATOR_U_START, "emulator_u_start", "V", 0.0, "Emulated rig: the heater voltage it rests under before the start").range(0.0, 2.0),
            V::real_parameter(vr::EMULATOR_V_START, "emulator_v_start", "V", 4.0, "Emulated rig: the fan voltage it rests under before the start").range(3.0, 5.0),
            V::integer_output(vr::OVERRUNS, "overruns", "Samples later than max_lateness since initialisation"),
            V::integer_parameter(vr::BASE_ADDRESS, "base_address", 0x300, "Port backend: the card's I/O base address"),
            V::integer_parameter(vr::SENSOR_CHANNEL, "sensor_channel", 0, "A/D channel of the temperature sensor"),
            V::integer_parameter(vr::FAN_CHANNEL, "fan_channel", 1, "A/D channel of the fan voltage"),
            V::integer_parameter(vr::SENSOR_RANGE, "sensor_range", 4, "HG input range code of the sensor channel (4: 0 to 10 V)"),
            V::integer_parameter(vr::FAN_RANGE, "fan_range", 4, "HG input range code of the fan channel (4: 0 to 10 V)"),
            V::integer_parameter(vr::DA_RANGE, "da_range", 0, "D/A range: 0 for 0 to 5 V (internal reference), 1 for 0 to 10 V"),
            V::integer_parameter(vr::OVERRUN_LIMIT, "overrun_limit", 10, "More overruns than this turn the heater off and end the run"),
            V::integer_parameter(vr::REALTIME_PRIORITY, "realtime_priority", 0, "1 to 99: run the master's stepping thread under SCHED_FIFO at this priority (0: normal scheduling)"),
            V::integer_parameter(vr::EMULATOR_STUCK_BIT, "emulator_stuck_bit", 15, "Emulated card, fault stuck_bit: the data word's bit (0 to 15) that reads 1"),
            V::integer_parameter(vr::COMEDI_AI_SUBDEVICE, "comedi_ai_subdevice", 0, "Comedi backend: analog input subdevice"),
            V::integer_parameter(vr::COMEDI_AO_SUBDEVICE, "comedi_ao_subdevice", 1, "Comedi backend: analog output subdevice"),
            V::integer_parameter(vr::COMEDI_AO_CHANNEL, "comedi_ao_channel", 0, "Comedi backend: analog output channel of the heater"),
            V::integer_parameter(vr::COMEDI_AO_RANGE, "comedi_ao_range", 0, "Comedi backend: range index of the analog output"),
            V::boolean_output(vr::HEATER_ON, "heater_on", "Whether the D/A holds a nonzero heater voltage now"),
            V::boolean_parameter(vr::REAL_TIME, "real_time", true, "Sleep to each sample's wall-clock deadline (off: as fast as the master steps)"),
            V::boolean_parameter(vr::LOCK_MEMORY, "lock_memory", false, "mlockall the process's memory (warns when refused)"),
            V::boolean_parameter(vr::TRACE_OVERWRITE, "trace_overwrite", false, "Let trace_file replace an existing ordinary file (never a link, a device or a file this process has mapped)"),
            V::boolean_parameter(vr::DEVICE_MAY_BE_FILE, "device_may_be_file", false, "For tests only: let the port backend drive an ordinary file in place of /dev/port (its bytes at the card's registers are overwritten); otherwise device must be a character device"),
            V::string_parameter(vr::BACKEND, "backend", "emulated", "emulated (the register-level emulator with the heating plant, in this process), port (raw port I/O: /dev/port, on Windows inpoutx64), comedi (Linux), or socket (a card served by hw-rig-emulator; Linux)"),
            V::string_parameter(vr::DEVICE, "device", "", "Device file; empty for the backend's usual one (/dev/port, /dev/comedi0; on Windows, port's is the DLL inpoutx64.dll); for socket, unix:PATH or tcp:127.0.0.1:PORT"),
            V::string_parameter(vr::COMEDI_LIBRARY, "comedi_library", "libcomedi.so.0", "Comedi backend: the library loaded at run time"),
            V::string_parameter(vr::EMULATOR_FAULT, "emulator_fault", "none", "Emulated card: none, int_stuck_low, wrong_channel, stuck_bit, sensor_unplugged or overheating"),
            V::string_parameter(vr::TRACE_FILE, "trace_file", "", "Emulated card: write every port access to this new CSV file (empty: none); an existing file is kept unless trace_overwrite is set, and a symbolic link is never followed"),
            V::string_parameter(vr::RIG_FILE, "rig_file", "", "Emulated card: another rig's physics, a JSON object of the HeatingPlant FMU's parameter names and values ({\"C\": 62, \"G\": 21, \"noise_std\": 0.004}); a name left out keeps the shipped plant's value (empty: the shipped plant)"),
            V::string_parameter(vr::GUARDIAN, "guardian", "", "Real cards (port, comedi, socket): the guardian executable that turns the heater off when the master dies or freezes; empty for hw-bridge-guardian beside the FMU's library"),
        ]
    }

    fn new(config: &HwBridgeConfig, resources: &Path) -> ModelResult<Self> {
        let plant = crate::emulator::read_plant(&resources.join(&config.emulated_plant))?;
        Ok(HwBridge {
            plant,
            settings: None,
            rig: None,
            watchdog: None,
            fifo: None,
            clock: SampleClock::new(0.1, 0.0),
            samples: 0,
            pacer: None,
            lateness: Lateness::default(),
            measured: (0.0, 0.0),
            instants: Vec::new(),
            warnings: Vec::new(),
            fan_setting_move_unsaid: false,
            trace_created: None,
        })
    }

    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        self.shut_down("the FMU is initialised again");
        self.rig = None;
        self.settings = None;
        let initialised = self.open_and_check(start_time, values);
        if let Err(error) = &initialised {
            self.shut_down(&error.to_string());
        }
        initialised
    }

    fn calculate_outputs(&mut self, values: &mut Values) {
        let (y, v) = self.measured;
        values.set_real(vr::Y, y);
        values.set_real(vr::T, DEGC_PER_VOLT * y);
        values.set_real(vr::V, v);
        let applied = self
            .rig
            .as_ref()
            .map_or(0.0, |rig| rig::lock(rig).heater_volts());
        values.set_real(vr::U_APPLIED, applied);
        values.set_real(vr::LATENESS, self.lateness.last);
        values.set_real(vr::LATENESS_MAX, self.lateness.max);
        values.integers[vr::OVERRUNS as usize] =
            i32::try_from(self.lateness.overruns).unwrap_or(i32::MAX);
        values.booleans[vr::HEATER_ON as usize] = self
            .rig
            .as_ref()
            .is_some_and(|rig| rig::lock(rig).heater_on());
    }

    fn do_step(&mut self, time: f64, h: f64, values: &mut Values) -> ModelResult<StepOutcome> {
        let (Some(rig), Some(settings)) = (self.rig.clone(), self.settings.clone()) else {
            return Err("the card is not open".into());
        };
        let stopped = self.stopped(&mut rig::lock(&rig));
        if let Some(reason) = stopped {
            return Ok(StepOutcome::Terminate(reason));
        }
        self.say_if_fan_setting_ignored(values, settings.fan.0);
        let mut instants = std::mem::take(&mut self.instants);
        instants.clear();
        self.clock.step(
            time + h,
            [values.real(vr::U), values.real(vr::FAN_SETTING)],
            |&inputs| instants.push(inputs),
        );
        if let Some(watchdog) = &self.watchdog {
            // Each sample at the wall clock (a sample waits for its deadline), one more for
            // the first deadline, the lateness allowed, and then, as between steps,
            // watchdog_timeout: a late sample is an overrun, not a step that does not return.
            let bound = settings.wall_period * (instants.len() + 1) as f64
                + settings.max_lateness
                + settings.watchdog_timeout.as_secs_f64();
            watchdog.step_begins(Duration::from_secs_f64(bound));
        }
        self.instants = instants;
        let outcome = self.run_instants(&rig, &settings);
        match &outcome {
            Ok(StepOutcome::Continue) => {
                let halted = rig::lock(&rig).beat(settings.watchdog_timeout);
                if let Some(reason) = halted {
                    self.shut_down(&reason);
                    return Ok(StepOutcome::Terminate(reason));
                }
                if let Some(watchdog) = &self.watchdog {
                    watchdog.step_ends();
                }
            }
            Ok(StepOutcome::Terminate(reason)) => self.shut_down(reason),
            Err(error) => self.shut_down(&error.to_string()),
        }
        outcome
    }

    fn save_state(&self, writer: &mut StateWriter) {
        self.clock.save(writer);
        writer.put_u64(self.samples);
        writer.put_f64s(&[
            self.lateness.last,
            self.lateness.max,
            f64::from(self.lateness.overruns),
            self.measured.0,
            self.measured.1,
        ]);
        let plant = self.rig.as_ref().and_then(|rig| {
            rig::lock(rig)
                .backend()
                .emulator()
                .map(|e| e.plant().state())
        });
        writer.put_bool(plant.is_some());
        if let Some(state) = plant {
            writer.put_u64(state.len() as u64);
            writer.put_f64s(&state);
        }
    }

    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        _values: &Values,
    ) -> Result<(), StateError> {
        self.clock.restore(reader)?;
        self.samples = reader.get_u64()?;
        let numbers = reader.get_f64s(5)?;
        self.lateness = Lateness {
            last: numbers[0],
            max: numbers[1],
            overruns: numbers[2] as u32,
        };
        self.measured = (numbers[3], numbers[4]);
        self.pacer = None;
        if reader.get_bool()? {
            let length = reader.get_u64()? as usize;
            let state = reader.get_f64s(length)?;
            let rig = self.rig.as_ref().ok_or(StateError::Damaged(
                "it holds an emulated plant, and no emulated card is open",
            ))?;
            let mut rig = rig::lock(rig);
            let emulator = rig.backend_mut().emulator_mut().ok_or(StateError::Damaged(
                "it holds an emulated plant, and the open card is real",
            ))?;
            emulator.plant_mut().set_state(&state).map_err(|_| {
                StateError::Damaged("its emulated plant state has the wrong length")
            })?;
        }
        Ok(())
    }

    fn enter_safe_state(&mut self) {
        self.shut_down("the FMU was terminated, reset, freed or failed");
    }

    fn take_warnings(&mut self) -> Vec<String> {
        std::mem::take(&mut self.warnings)
    }
}

impl Drop for HwBridge {
    fn drop(&mut self) {
        self.shut_down("the FMU was freed");
    }
}
