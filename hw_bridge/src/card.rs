//! The PCL-818HG register protocol (DESIGN.md section 6, after comedi's `pcl818.c`):
//! one software-triggered A/D read, one D/A write, digital out. Every failure is an
//! error that names the channel and the register; the wait for a conversion is bounded.

use std::time::{Duration, Instant};

use crate::ports::{PortError, PortIo};
use crate::ranges::InputRange;

/// Register offsets from the base address.
pub mod reg {
    /// Read: A/D low byte (AD3..AD0 in bits 7..4, the channel in bits 3..0). Write: software trigger.
    pub const AD_LOW_TRIGGER: u16 = 0x00;
    /// Read: A/D high byte (AD11..AD4). Write: the input range of the channel last written to MUX.
    pub const AD_HIGH_RANGE: u16 = 0x01;
    /// Write: MUX, a channel (to set its range), then the scan `(last << 4) | first`.
    pub const MUX: u16 = 0x02;
    /// Digital output 0..7 (write), input 0..7 (read).
    pub const DO_LOW: u16 = 0x03;
    /// D/A channel 0: low nibble in bits 7..4, then the high byte, which latches.
    pub const DA_LOW: u16 = 0x04;
    pub const DA_HIGH: u16 = 0x05;
    /// Read: status (bit 4 INT, bit 5 MUX single-ended, bit 7 EOC). Write: clears INT.
    pub const STATUS: u16 = 0x08;
    /// Write: control; bits 1..0 select the trigger source (1 = software).
    pub const CONTROL: u16 = 0x09;
    /// Digital output 8..15.
    pub const DO_HIGH: u16 = 0x0B;
}

/// Status register bits.
pub const STATUS_INT: u8 = 1 << 4;
pub const STATUS_MUX_SINGLE_ENDED: u8 = 1 << 5;
pub const STATUS_EOC_BUSY: u8 = 1 << 7;
/// Control register: software trigger, no interrupts, no DMA.
pub const CONTROL_SOFTWARE_TRIGGER: u8 = 0x01;

#[derive(Debug, thiserror::Error)]
pub enum CardError {
    #[error("A/D channel {channel}: INT (bit 4 of the status register, base + 0x08) was not set within {timeout:?} of the software trigger")]
    ConversionTimeout { channel: u8, timeout: Duration },
    #[error("A/D channel {channel}: the A/D low register (base + 0x00) names channel {found} in bits 3..0")]
    WrongChannel { channel: u8, found: u8 },
    #[error(
        "A/D channel {channel} does not exist (the card has 16 single-ended channels, 0 to 15)"
    )]
    NoSuchChannel { channel: i64 },
    #[error("{register} register: {source}")]
    Port {
        register: &'static str,
        source: PortError,
    },
}

/// Checks a channel number given by a user.
pub fn channel(channel: i64) -> Result<u8, CardError> {
    u8::try_from(channel)
        .ok()
        .filter(|&c| c < 16)
        .ok_or(CardError::NoSuchChannel { channel })
}

/// One card behind its ports.
#[derive(Debug)]
pub struct Card<P> {
    ports: P,
    /// How long to wait for INT after a trigger.
    conversion_timeout: Duration,
}

impl<P: PortIo> Card<P> {
    pub fn new(ports: P, conversion_timeout: Duration) -> Self {
        Card {
            ports,
            conversion_timeout,
        }
    }

    pub fn ports(&self) -> &P {
        &self.ports
    }

    pub fn ports_mut(&mut self) -> &mut P {
        &mut self.ports
    }

    fn write(&mut self, register: &'static str, offset: u16, value: u8) -> Result<(), CardError> {
        self.ports
            .write(offset, value)
            .map_err(|source| CardError::Port { register, source })
    }

    fn read(&mut self, register: &'static str, offset: u16) -> Result<u8, CardError> {
        self.ports
            .read(offset)
            .map_err(|source| CardError::Port { register, source })
    }

    /// One software-triggered conversion of `channel` in `range`: the 12-bit code.
    pub fn read_ad(&mut self, channel: u8, range: InputRange) -> Result<u16, CardError> {
        self.write("control", reg::CONTROL, CONTROL_SOFTWARE_TRIGGER)?;
        self.write("MUX", reg::MUX, channel)?;
        self.write("range", reg::AD_HIGH_RANGE, range.code())?;
        self.write("MUX", reg::MUX, (channel << 4) | channel)?;
        self.write("status", reg::STATUS, 0)?;
        self.write("trigger", reg::AD_LOW_TRIGGER, 0)?;
        // The deadline is checked before each read, so the last read comes after it even if
        // the thread was preempted in between: a late wake-up is not a missing INT.
        let deadline = Instant::now() + self.conversion_timeout;
        loop {
            let expired = Instant::now() > deadline;
            if self.read("status", reg::STATUS)? & STATUS_INT != 0 {
                break;
            }
            if expired {
                return Err(CardError::ConversionTimeout {
                    channel,
                    timeout: self.conversion_timeout,
                });
            }
            std::hint::spin_loop();
        }
        let high = self.read("A/D high", reg::AD_HIGH_RANGE)?;
        let low = self.read("A/D low", reg::AD_LOW_TRIGGER)?;
        self.write("status", reg::STATUS, 0)?;
        let found = low & 0x0F;
        if found != channel {
            return Err(CardError::WrongChannel { channel, found });
        }
        Ok(((u16::from(high) << 8 | u16::from(low)) >> 4) & 0x0FFF)
    }

    /// Writes a 12-bit code to D/A channel 0: low nibble first, then the high byte, which latches.
    pub fn write_da(&mut self, code: u16) -> Result<(), CardError> {
        let code = code & 0x0FFF;
        self.write("D/A low", reg::DA_LOW, ((code & 0x0F) << 4) as u8)?;
        self.write("D/A high", reg::DA_HIGH, (code >> 4) as u8)
    }

    /// Writes the 16 digital outputs.
    pub fn write_do(&mut self, bits: u16) -> Result<(), CardError> {
        self.write("DO low", reg::DO_LOW, (bits & 0xFF) as u8)?;
        self.write("DO high", reg::DO_HIGH, (bits >> 8) as u8)
    }
}
