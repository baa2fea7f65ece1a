//! Raw port I/O on Windows through a port-I/O driver's DLL, loaded at run time as `comedi`
//! loads libcomedi on Linux: inpoutx64's `Inp32` and `Out32` (`device` names the DLL:
//! `inpoutx64.dll` by default, then looked up only in the application's folder and in
//! system32, never in the current folder or on `PATH`, where anyone could plant one; or a
//! full path), one byte at `base + offset`. A missing DLL, one without those functions,
//! or a driver that is not open is refused with the reason. One process at a time drives
//! a card: a named mutex of its base address (`Global\hw-bridge-port-0x300`) exists while
//! it is open; a second one is refused. The FMU's guardian opens that mutex beside it
//! ([`Claim::Master`]), so that the card stays claimed while the guardian holds the heater
//! off after the master's end.

use windows_sys::Win32::Foundation::{
    CloseHandle, GetLastError, ERROR_ACCESS_DENIED, ERROR_ALREADY_EXISTS, HANDLE,
};
use windows_sys::Win32::System::Threading::{
    CreateMutexW, OpenMutexW, SYNCHRONIZATION_SYNCHRONIZE,
};

use super::{BackendError, Claim};
use crate::ports::{PortError, PortIo};

/// The DLL `device` names when it is empty.
pub const DEFAULT_DEVICE: &str = "inpoutx64.dll";

type Inp32 = unsafe extern "system" fn(port: i16) -> i16;
type Out32 = unsafe extern "system" fn(port: i16, data: i16);
type IsInpOutDriverOpen = unsafe extern "system" fn() -> i32;

pub struct DevicePort {
    inp: Inp32,
    out: Out32,
    /// Holds the card for this process; closed on drop.
    mutex: HANDLE,
    device: String,
    base_address: u64,
    _library: libloading::Library,
}

// SAFETY: the functions are plain exports of the DLL, which stays loaded with this value,
// and the mutex handle is used only to close it; one thread at a time (the rig's mutex).
unsafe impl Send for DevicePort {}

impl std::fmt::Debug for DevicePort {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DevicePort")
            .field("device", &self.device)
            .field("base_address", &self.base_address)
            .finish_non_exhaustive()
    }
}

/// The name of the card's mutex, NUL-terminated.
fn mutex_name(base_address: u64) -> Vec<u16> {
    format!("Global\\hw-bridge-port-{base_address:#x}")
        .encode_utf16()
        .chain([0])
        .collect()
}

/// The named mutex of the card at `base_address`, made by this process, or why not: it is
/// the mutex's existence that holds the card, not its ownership.
fn hold_card(base_address: u64) -> Result<HANDLE, String> {
    let name = mutex_name(base_address);
    // SAFETY: a NUL-terminated name; the handle and the last error are checked.
    let (mutex, error) = unsafe {
        (
            CreateMutexW(std::ptr::null(), 0, name.as_ptr()),
            GetLastError(),
        )
    };
    if mutex.is_null() && error == ERROR_ACCESS_DENIED {
        return Err(format!(
            "another user's process has the card at base {base_address:#x} open"
        ));
    }
    if mutex.is_null() {
        return Err(format!(
            "cannot create the card's mutex (Windows error {error})"
        ));
    }
    if error == ERROR_ALREADY_EXISTS {
        // SAFETY: the handle just created.
        unsafe { CloseHandle(mutex) };
        return Err(format!(
            "another process has the card at base {base_address:#x} open"
        ));
    }
    Ok(mutex)
}

/// The named mutex of the card at `base_address` that the guardian's master made, opened
/// beside it, or why not.
fn join_card(base_address: u64) -> Result<HANDLE, String> {
    let name = mutex_name(base_address);
    // SAFETY: a NUL-terminated name; the handle is checked.
    let mutex = unsafe { OpenMutexW(SYNCHRONIZATION_SYNCHRONIZE, 0, name.as_ptr()) };
    if mutex.is_null() {
        // SAFETY: no preconditions.
        let error = unsafe { GetLastError() };
        return Err(format!(
            "the master's claim on the card at base {base_address:#x} is not there (Windows error {error}): the master has let the card go"
        ));
    }
    Ok(mutex)
}

impl DevicePort {
    pub fn open(device: &str, base_address: u64, claim: Claim) -> Result<DevicePort, BackendError> {
        let refuse = |reason: String| BackendError::Open {
            backend: "port",
            device: device.to_owned(),
            reason,
        };
        // The application's folder, system32 and the folders added to the search: not the
        // current folder, not PATH.
        const LOAD_LIBRARY_SEARCH_DEFAULT_DIRS: u32 = 0x0000_1000;
        // SAFETY: loading a DLL runs its initialisation; inpoutx64's installs or opens its driver.
        let library = unsafe { libloading::os::windows::Library::load_with_flags(device, LOAD_LIBRARY_SEARCH_DEFAULT_DIRS) }
            .map_err(|e| refuse(format!("cannot load the port-I/O DLL ({e}); install inpoutx64, or name its DLL by its full path in device")))?;
        let library = libloading::Library::from(library);
        // SAFETY: the symbols are looked up by name with the types inpoutx64 documents.
        let (inp, out, is_open) = unsafe {
            let symbol = |name: &str| format!("{device} has no {name}: not inpoutx64's DLL?");
            (
                *library
                    .get::<Inp32>(b"Inp32\0")
                    .map_err(|_| refuse(symbol("Inp32")))?,
                *library
                    .get::<Out32>(b"Out32\0")
                    .map_err(|_| refuse(symbol("Out32")))?,
                *library
                    .get::<IsInpOutDriverOpen>(b"IsInpOutDriverOpen\0")
                    .map_err(|_| refuse(symbol("IsInpOutDriverOpen")))?,
            )
        };
        // SAFETY: a function of no arguments.
        if unsafe { is_open() } == 0 {
            return Err(refuse("its driver is not open (run the master once as administrator, so that inpoutx64 installs its driver)".to_owned()));
        }
        let mutex = match claim {
            Claim::Own => hold_card(base_address),
            Claim::Master => join_card(base_address),
        }
        .map_err(refuse)?;
        Ok(DevicePort {
            inp,
            out,
            mutex,
            device: device.to_owned(),
            base_address,
            _library: library,
        })
    }

    /// The I/O port of `offset`: the card's ports are 16-bit (`base + offset` below 0x10000).
    fn port(&self, direction: &'static str, offset: u16) -> Result<i16, PortError> {
        let port = self.base_address + u64::from(offset);
        u16::try_from(port)
            .map(|port| port as i16)
            .map_err(|_| PortError {
                device: format!("{} (base {:#x})", self.device, self.base_address),
                direction,
                offset,
                reason: format!("port {port:#x} is beyond the 16-bit I/O space"),
            })
    }
}

impl PortIo for DevicePort {
    fn read(&mut self, offset: u16) -> Result<u8, PortError> {
        let port = self.port("read", offset)?;
        // SAFETY: inpoutx64's Inp32 reads one port through its driver.
        Ok(unsafe { (self.inp)(port) } as u8)
    }

    fn write(&mut self, offset: u16, value: u8) -> Result<(), PortError> {
        let port = self.port("write", offset)?;
        // SAFETY: inpoutx64's Out32 writes one port through its driver.
        unsafe { (self.out)(port, i16::from(value)) };
        Ok(())
    }
}

impl Drop for DevicePort {
    fn drop(&mut self) {
        // SAFETY: the mutex handle hold_card created.
        unsafe { CloseHandle(self.mutex) };
    }
}
