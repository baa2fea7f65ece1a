//! Byte-wide port I/O at `base + offset`: the only access a card backend needs.

/// A failed port access; the message names the device, the offset and the reason.
#[derive(Debug, thiserror::Error)]
#[error("{device}: {direction} at offset {offset:#04x}: {reason}")]
pub struct PortError {
    pub device: String,
    pub direction: &'static str,
    pub offset: u16,
    pub reason: String,
}

/// The I/O region of one card: `offset` counts from the card's base address.
pub trait PortIo: Send {
    fn read(&mut self, offset: u16) -> Result<u8, PortError>;
    fn write(&mut self, offset: u16, value: u8) -> Result<(), PortError>;
}
