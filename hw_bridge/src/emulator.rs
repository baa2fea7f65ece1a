//! A register-level emulator of the PCL-818HG wired to the heating plant of eq. 3.1
//! ([`thermal_physics::HeatingPlant`]): the D/A voltage heats the simulated tube, one
//! A/D channel reads the simulated sensor and another the fan voltage, which the
//! emulated rig's fan knob sets. The plant advances one sample of simulated time when
//! told to ([`EmulatedRig::advance`]), so an emulated run is deterministic.
//!
//! The registers behave as the card's (see [`crate::card::reg`]): a write to the
//! trigger register starts a conversion only when the control register selects the
//! software trigger; INT is set a configurable delay later and cleared by a write to
//! the status register; the data word carries the channel in its low nibble; each
//! channel's range register is honoured; the D/A latches on its high byte. Every port
//! access is recorded (offset, direction, byte, time), and faults can be injected.

use std::collections::VecDeque;
use std::fs::File;
use std::io::Write;
use std::time::{Duration, Instant};

use thermal_physics::HeatingPlant;

use crate::card::{
    reg, CONTROL_SOFTWARE_TRIGGER, STATUS_EOC_BUSY, STATUS_INT, STATUS_MUX_SINGLE_ENDED,
};
use crate::ports::{PortError, PortIo};
use crate::ranges::{InputRange, OutputRange, MAX_CODE};

/// The heating plant's parameter file (`{"plant": {...}}`, as HeatingPlant.fmu's): the
/// emulated rig's physics, checked.
pub fn read_plant(path: &std::path::Path) -> Result<thermal_physics::PlantParameters, String> {
    #[derive(serde::Deserialize)]
    struct PlantFile {
        plant: thermal_physics::PlantParameters,
    }
    let text = files::read_text(path, fmu_runtime::PARAMETER_FILE_LIMIT)
        .map_err(|e| format!("cannot read the emulated plant {}: {e}", path.display()))?;
    let plant = serde_json::from_str::<PlantFile>(&text)
        .map_err(|e| {
            format!(
                "{} is not a heating-plant parameter file: {e}",
                path.display()
            )
        })?
        .plant;
    plant
        .check()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(plant)
}

/// Another rig's physics from a rig file: a JSON object of the HeatingPlant FMU's
/// parameter names and numbers (`{"C": 62, "G": 21, "noise_std": 0.004}`); a name left out
/// keeps `base`'s value.
pub fn read_rig(
    path: &std::path::Path,
    base: &thermal_physics::PlantParameters,
) -> Result<thermal_physics::PlantParameters, String> {
    let text = files::read_text(path, fmu_runtime::PARAMETER_FILE_LIMIT)
        .map_err(|e| format!("cannot read the rig file {}: {e}", path.display()))?;
    let changes: std::collections::BTreeMap<String, f64> =
        serde_json::from_str(&text).map_err(|e| {
            format!(
                "the rig file {} is not an object of parameter names and numbers: {e}",
                path.display()
            )
        })?;
    base.with_changes(changes.iter().map(|(name, &value)| (name.as_str(), value)))
        .map_err(|e| format!("the rig file {}: {e}", path.display()))
}

/// How many of the latest accesses the emulator keeps in memory.
pub const TRACE_CAPACITY: usize = 1 << 16;

/// A fault injected into the emulated card or rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fault {
    None,
    /// INT never comes: the conversion does not finish.
    IntStuckLow,
    /// The data word names the next channel instead of the one converted.
    WrongChannel,
    /// This bit (0..15) of the 16-bit data word always reads 1 (bits 0..3 are the channel nibble).
    StuckBit(u8),
    /// The sensor channel reads full scale, as an open input does.
    SensorUnplugged,
    /// The heater's triac is stuck on: the tube heats at the full D/A voltage whatever the code.
    Overheating,
}

impl Fault {
    /// Names accepted by the `emulator_fault` parameter.
    pub const NAMES: &'static str =
        "none, int_stuck_low, wrong_channel, stuck_bit, sensor_unplugged, overheating";

    pub fn parse(name: &str, stuck_bit: i64) -> Result<Fault, String> {
        Ok(match name {
            "none" | "" => Fault::None,
            "int_stuck_low" => Fault::IntStuckLow,
            "wrong_channel" => Fault::WrongChannel,
            "stuck_bit" => Fault::StuckBit(
                u8::try_from(stuck_bit)
                    .ok()
                    .filter(|&b| b < 16)
                    .ok_or(format!(
                    "emulator_stuck_bit {stuck_bit} is not a bit of the 16-bit data word (0 to 15)"
                ))?,
            ),
            "sensor_unplugged" => Fault::SensorUnplugged,
            "overheating" => Fault::Overheating,
            other => {
                return Err(format!(
                    "emulator_fault {other:?} is not one of {}",
                    Self::NAMES
                ))
            }
        })
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    Read,
    Write,
}

/// One port access.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Access {
    pub offset: u16,
    pub direction: Direction,
    pub value: u8,
    /// Wall-clock seconds since the emulator was built.
    pub time: f64,
    /// Plant samples simulated before the access.
    pub sample: u64,
}

/// Which A/D channel each rig signal is wired to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wiring {
    pub sensor_channel: u8,
    pub fan_channel: u8,
}

/// How the emulator is built.
#[derive(Debug)]
pub struct EmulatorSettings {
    pub plant: HeatingPlant,
    pub wiring: Wiring,
    pub output_range: OutputRange,
    pub conversion_delay: Duration,
    pub fault: Fault,
    pub fan_setting: f64,
    /// Also write every access to this file as CSV (`time,sample,direction,offset,value`).
    pub trace_file: Option<File>,
}

impl EmulatorSettings {
    /// The shipped plant (`PlantParameters::default()`, T = 0.1 s) at rest under `u` and the
    /// fan at `fan` (V); the sensor on channel 0, the fan on 1; D/A 0 to 5 V; INT at once; no
    /// fault, no trace file.
    pub fn shipped_rig(u: f64, fan: f64) -> EmulatorSettings {
        EmulatorSettings {
            plant: HeatingPlant::at_rest(thermal_physics::PlantParameters::default(), 0.1, u, fan)
                .expect("the shipped plant has a rest under the card's voltages"),
            wiring: Wiring {
                sensor_channel: 0,
                fan_channel: 1,
            },
            output_range: OutputRange::Unipolar5,
            conversion_delay: Duration::ZERO,
            fault: Fault::None,
            fan_setting: fan,
            trace_file: None,
        }
    }
}

#[derive(Debug)]
pub struct EmulatedRig {
    plant: HeatingPlant,
    wiring: Wiring,
    output_range: OutputRange,
    conversion_delay: Duration,
    fault: Fault,
    fan_setting: f64,
    control: u8,
    scan_first: u8,
    scan_last: u8,
    channel: u8,
    ranges: [u8; 16],
    int: bool,
    /// The data word of the conversion in progress, and when it started.
    converting: Option<(Instant, u16)>,
    word: u16,
    da_low: u8,
    da_code: u16,
    digital_out: u16,
    samples: u64,
    started: Instant,
    trace: VecDeque<Access>,
    trace_file: Option<File>,
    /// Why writing the trace file failed, once it did (it is not written after that).
    trace_failure: Option<String>,
}

impl EmulatedRig {
    pub fn new(settings: EmulatorSettings) -> Self {
        let mut rig = EmulatedRig {
            plant: settings.plant,
            wiring: settings.wiring,
            output_range: settings.output_range,
            conversion_delay: settings.conversion_delay,
            fault: settings.fault,
            fan_setting: settings.fan_setting,
            control: 0,
            scan_first: 0,
            scan_last: 0,
            channel: 0,
            ranges: [0; 16],
            int: false,
            converting: None,
            word: 0,
            da_low: 0,
            da_code: 0,
            digital_out: 0,
            samples: 0,
            started: Instant::now(),
            trace: VecDeque::with_capacity(TRACE_CAPACITY),
            trace_file: settings.trace_file,
            trace_failure: None,
        };
        rig.write_trace(format_args!("time,sample,direction,offset,value"));
        rig
    }

    /// Why writing `trace_file` failed, if it did.
    pub fn trace_failure(&self) -> Option<&str> {
        self.trace_failure.as_deref()
    }

    fn write_trace(&mut self, line: std::fmt::Arguments) {
        if let Some(file) = &mut self.trace_file {
            if let Err(e) = writeln!(file, "{line}") {
                self.trace_failure = Some(format!("writing trace_file failed: {e}"));
                self.trace_file = None;
            }
        }
    }

    /// One sample of simulated time with the fan knob at `fan_setting` (V).
    pub fn advance(&mut self, fan_setting: f64) {
        let span = self.output_range.span();
        let heater = if self.fault == Fault::Overheating {
            span.max
        } else {
            span.to_volts(self.da_code)
        };
        self.plant.step(heater, fan_setting);
        self.fan_setting = fan_setting;
        self.samples += 1;
    }

    /// The latest accesses, oldest first (at most [`TRACE_CAPACITY`]).
    pub fn trace(&self) -> Vec<Access> {
        self.trace.iter().copied().collect()
    }

    /// The code the D/A holds.
    pub fn da_code(&self) -> u16 {
        self.da_code
    }

    pub fn digital_out(&self) -> u16 {
        self.digital_out
    }

    pub fn plant(&self) -> &HeatingPlant {
        &self.plant
    }

    pub fn plant_mut(&mut self) -> &mut HeatingPlant {
        &mut self.plant
    }

    fn record(&mut self, offset: u16, direction: Direction, value: u8) {
        let access = Access {
            offset,
            direction,
            value,
            time: self.started.elapsed().as_secs_f64(),
            sample: self.samples,
        };
        if self.trace.len() == TRACE_CAPACITY {
            self.trace.pop_front();
        }
        self.trace.push_back(access);
        let direction = if direction == Direction::Read {
            "R"
        } else {
            "W"
        };
        self.write_trace(format_args!(
            "{:.9},{},{direction},{offset},{value}",
            access.time, access.sample
        ));
    }

    /// The analog voltage at an input channel now.
    fn analog(&self, channel: u8) -> f64 {
        if channel == self.wiring.sensor_channel {
            if self.fault == Fault::SensorUnplugged {
                f64::INFINITY
            } else {
                self.plant.output()
            }
        } else if channel == self.wiring.fan_channel {
            self.fan_setting
        } else {
            0.0
        }
    }

    fn start_conversion(&mut self) {
        let channel = self.channel;
        let range = InputRange::from_code(i64::from(self.ranges[channel as usize]))
            .unwrap_or(InputRange::Bipolar5);
        let code = range
            .span()
            .to_code(self.analog(channel), "analog input")
            .unwrap_or(MAX_CODE);
        let nibble = if self.fault == Fault::WrongChannel {
            (channel + 1) & 0x0F
        } else {
            channel
        };
        let mut word = code << 4 | u16::from(nibble);
        if let Fault::StuckBit(bit) = self.fault {
            word |= 1 << bit;
        }
        self.converting = Some((Instant::now(), word));
        self.channel = if channel == self.scan_last {
            self.scan_first
        } else {
            (channel + 1) & 0x0F
        };
    }

    /// Finishes a conversion whose delay has passed.
    fn settle(&mut self) {
        if let Some((since, word)) = self.converting {
            if since.elapsed() >= self.conversion_delay && self.fault != Fault::IntStuckLow {
                self.word = word;
                self.int = true;
                self.converting = None;
            }
        }
    }
}

impl PortIo for EmulatedRig {
    fn read(&mut self, offset: u16) -> Result<u8, PortError> {
        self.settle();
        let value = match offset {
            reg::AD_LOW_TRIGGER => (self.word & 0xFF) as u8,
            reg::AD_HIGH_RANGE => (self.word >> 8) as u8,
            reg::STATUS => {
                let busy = if self.converting.is_some() {
                    STATUS_EOC_BUSY
                } else {
                    0
                };
                let int = if self.int { STATUS_INT } else { 0 };
                busy | int | STATUS_MUX_SINGLE_ENDED
            }
            _ => 0,
        };
        self.record(offset, Direction::Read, value);
        Ok(value)
    }

    fn write(&mut self, offset: u16, value: u8) -> Result<(), PortError> {
        self.record(offset, Direction::Write, value);
        match offset {
            reg::AD_LOW_TRIGGER if self.control & 0x03 == CONTROL_SOFTWARE_TRIGGER => {
                self.start_conversion()
            }
            reg::AD_HIGH_RANGE => self.ranges[self.channel as usize] = value & 0x0F,
            reg::MUX => {
                self.scan_first = value & 0x0F;
                self.scan_last = value >> 4;
                self.channel = self.scan_first;
            }
            reg::DO_LOW => self.digital_out = (self.digital_out & 0xFF00) | u16::from(value),
            reg::DO_HIGH => self.digital_out = (self.digital_out & 0x00FF) | u16::from(value) << 8,
            reg::DA_LOW => self.da_low = value,
            reg::DA_HIGH => self.da_code = u16::from(value) << 4 | u16::from(self.da_low >> 4),
            reg::STATUS => self.int = false,
            reg::CONTROL => self.control = value,
            _ => {}
        }
        Ok(())
    }
}
