//! Raw port I/O through a device file (`/dev/port` by default): `pread`/`pwrite` of
//! one byte at `base + offset`. The kernel often refuses it (root or CAP_SYS_RAWIO is
//! needed; lockdown forbids it; some kernels have no `/dev/port`): each answer is named.

use std::fs::{File, OpenOptions};
use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::os::unix::fs::FileExt;

use super::BackendError;
use crate::ports::{PortError, PortIo};

/// The device file `device` names when it is empty.
pub const DEFAULT_DEVICE: &str = "/dev/port";

#[derive(Debug)]
pub struct DevicePort {
    file: File,
    device: String,
    base_address: u64,
}

/// What the kernel's answer means for raw port access.
pub fn explain(error: &io::Error) -> String {
    match error.raw_os_error() {
        Some(libc::ENOENT) => "no such file (ENOENT)".to_owned(),
        Some(libc::EACCES) => "permission denied (EACCES): raw port I/O needs root or CAP_SYS_RAWIO".to_owned(),
        Some(libc::EPERM) => {
            "operation not permitted (EPERM): the kernel refuses raw port access (kernel lockdown, or CAP_SYS_RAWIO missing)".to_owned()
        }
        Some(libc::ENOSYS) => "function not implemented (ENOSYS): this kernel provides no port I/O through this file".to_owned(),
        _ => error.to_string(),
    }
}

impl DevicePort {
    pub fn open(device: &str, base_address: u64) -> Result<DevicePort, BackendError> {
        let file = OpenOptions::new()
            .read(true)
            .write(true)
            .open(device)
            .map_err(|e| BackendError::Open {
                backend: "port",
                device: device.to_owned(),
                reason: explain(&e),
            })?;
        Ok(DevicePort {
            file,
            device: device.to_owned(),
            base_address,
        })
    }

    /// The descriptor open on the device, which the card's lock is taken on.
    pub fn descriptor(&self) -> RawFd {
        self.file.as_raw_fd()
    }

    fn error(&self, direction: &'static str, offset: u16, reason: String) -> PortError {
        PortError {
            device: format!("{} (base {:#x})", self.device, self.base_address),
            direction,
            offset,
            reason,
        }
    }
}

impl PortIo for DevicePort {
    fn read(&mut self, offset: u16) -> Result<u8, PortError> {
        let mut byte = [0u8];
        match self
            .file
            .read_at(&mut byte, self.base_address + u64::from(offset))
        {
            Ok(1) => Ok(byte[0]),
            Ok(_) => Err(self.error(
                "read",
                offset,
                "nothing to read there (end of file)".to_owned(),
            )),
            Err(e) => Err(self.error("read", offset, explain(&e))),
        }
    }

    fn write(&mut self, offset: u16, value: u8) -> Result<(), PortError> {
        match self
            .file
            .write_at(&[value], self.base_address + u64::from(offset))
        {
            Ok(1) => Ok(()),
            Ok(_) => Err(self.error("write", offset, "the byte was not written".to_owned())),
            Err(e) => Err(self.error("write", offset, explain(&e))),
        }
    }
}
