//! The comedi backend: `libcomedi.so.0` loaded at run time with libloading (no build-time
//! dependency), `comedi_open` on a device file, one `comedi_data_read` per input and one
//! `comedi_data_write` for the heater, with comedi's own range tables and conversions
//! (`comedi_get_range`, `comedi_get_maxdata`, `comedi_to_phys`, `comedi_from_phys`).
//! Comedi keeps the last D/A value on close, so the heater is written to 0 V first.

use std::ffi::{c_char, c_int, c_uint, c_void, CStr, CString};

use super::BackendError;
use crate::ranges::{InputRange, OutputRange};

/// `comedi_range` of comedilib.h.
#[repr(C)]
struct ComediRange {
    min: f64,
    max: f64,
    unit: c_uint,
}

/// Analog reference: ground (`AREF_GROUND`).
const AREF_GROUND: c_uint = 0;

type Handle = *mut c_void;

/// The functions used, resolved from the library.
struct Api {
    open: unsafe extern "C" fn(*const c_char) -> Handle,
    close: unsafe extern "C" fn(Handle) -> c_int,
    fileno: unsafe extern "C" fn(Handle) -> c_int,
    data_read: unsafe extern "C" fn(Handle, c_uint, c_uint, c_uint, c_uint, *mut c_uint) -> c_int,
    data_write: unsafe extern "C" fn(Handle, c_uint, c_uint, c_uint, c_uint, c_uint) -> c_int,
    get_range: unsafe extern "C" fn(Handle, c_uint, c_uint, c_uint) -> *const ComediRange,
    get_maxdata: unsafe extern "C" fn(Handle, c_uint, c_uint) -> c_uint,
    to_phys: unsafe extern "C" fn(c_uint, *const ComediRange, c_uint) -> f64,
    from_phys: unsafe extern "C" fn(f64, *const ComediRange, c_uint) -> c_uint,
    errno: unsafe extern "C" fn() -> c_int,
    strerror: unsafe extern "C" fn(c_int) -> *const c_char,
    /// Keeps the functions above valid.
    _library: libloading::Library,
}

impl Api {
    fn load(path: &str) -> Result<Api, String> {
        if path.trim().is_empty() {
            // dlopen of an empty name is the host program itself.
            return Err(
                "comedi_library is empty: name the library, libcomedi.so.0 by default".to_owned(),
            );
        }
        // SAFETY: loading comedilib runs no initialisers with preconditions; each symbol is
        // declared with the signature comedilib.h gives it.
        unsafe {
            let library =
                libloading::Library::new(path).map_err(|e| format!("cannot load {path}: {e}"))?;
            macro_rules! symbol {
                ($name:literal) => {
                    *library.get($name).map_err(|e| format!("{path}: {e}"))?
                };
            }
            Ok(Api {
                open: symbol!(b"comedi_open\0"),
                close: symbol!(b"comedi_close\0"),
                fileno: symbol!(b"comedi_fileno\0"),
                data_read: symbol!(b"comedi_data_read\0"),
                data_write: symbol!(b"comedi_data_write\0"),
                get_range: symbol!(b"comedi_get_range\0"),
                get_maxdata: symbol!(b"comedi_get_maxdata\0"),
                to_phys: symbol!(b"comedi_to_phys\0"),
                from_phys: symbol!(b"comedi_from_phys\0"),
                errno: symbol!(b"comedi_errno\0"),
                strerror: symbol!(b"comedi_strerror\0"),
                _library: library,
            })
        }
    }

    /// comedilib's message for its last error.
    fn last_error(&self) -> String {
        // SAFETY: comedi_strerror returns a static string (or NULL) for any code.
        unsafe {
            let text = (self.strerror)((self.errno)());
            if text.is_null() {
                "unknown error".to_owned()
            } else {
                CStr::from_ptr(text).to_string_lossy().into_owned()
            }
        }
    }
}

/// Where the rig is on a comedi device.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ComediSettings {
    /// The library file, `libcomedi.so.0` by default.
    pub library: String,
    pub device: String,
    pub ai_subdevice: u32,
    pub ao_subdevice: u32,
    pub ao_channel: u32,
    /// The D/A range index of the subdevice.
    pub ao_range: u32,
}

pub struct Comedi {
    api: Api,
    handle: Handle,
    settings: ComediSettings,
    ao_range: *const ComediRange,
    ao_maxdata: c_uint,
}

// SAFETY: the comedi handle is used by one thread at a time (the rig's mutex).
unsafe impl Send for Comedi {}

impl std::fmt::Debug for Comedi {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Comedi")
            .field("settings", &self.settings)
            .finish_non_exhaustive()
    }
}

impl Comedi {
    pub fn open(
        settings: ComediSettings,
        output_range: OutputRange,
    ) -> Result<Comedi, BackendError> {
        let refuse = |reason: String| BackendError::Open {
            backend: "comedi",
            device: settings.device.clone(),
            reason,
        };
        if cfg!(windows) {
            return Err(refuse("comedi is Linux's (its kernel drivers and libcomedi exist only there); on Windows use backend port through inpoutx64.dll".to_owned()));
        }
        let api = Api::load(&settings.library).map_err(refuse)?;
        let path = CString::new(settings.device.as_str())
            .map_err(|_| refuse("the device name contains a NUL byte".to_owned()))?;
        // SAFETY: a valid C string; the handle is checked for NULL.
        let handle = unsafe { (api.open)(path.as_ptr()) };
        if handle.is_null() {
            return Err(refuse(api.last_error()));
        }
        let mut comedi = Comedi {
            api,
            handle,
            settings,
            ao_range: std::ptr::null(),
            ao_maxdata: 0,
        };
        let (ao_sub, ao_channel, ao_range) = (
            comedi.settings.ao_subdevice,
            comedi.settings.ao_channel,
            comedi.settings.ao_range,
        );
        let (range, maxdata) = comedi.range(ao_sub, ao_channel, ao_range)?;
        let expected = output_range.span().max;
        // SAFETY: `range` came non-NULL from comedi_get_range and lives as long as the handle.
        let actual = unsafe { (*range).max };
        if (actual - expected).abs() > 1e-9 {
            return Err(comedi.error("comedi_get_range", format!("the D/A range {ao_range} of subdevice {ao_sub} ends at {actual} V, not the {expected} V of da_range")));
        }
        comedi.ao_range = range;
        comedi.ao_maxdata = maxdata;
        Ok(comedi)
    }

    /// The descriptor comedilib opened on the device, which the card's lock is taken on.
    pub fn descriptor(&self) -> c_int {
        // SAFETY: the handle came from comedi_open and is open until drop.
        unsafe { (self.api.fileno)(self.handle) }
    }

    fn error(&self, function: &'static str, reason: String) -> BackendError {
        BackendError::Comedi {
            device: self.settings.device.clone(),
            function,
            reason,
        }
    }

    fn range(
        &self,
        subdevice: u32,
        channel: u32,
        range: u32,
    ) -> Result<(*const ComediRange, c_uint), BackendError> {
        // SAFETY: the handle is open; comedi checks the indices and returns NULL or 0 on error.
        let (pointer, maxdata) = unsafe {
            (
                (self.api.get_range)(self.handle, subdevice, channel, range),
                (self.api.get_maxdata)(self.handle, subdevice, channel),
            )
        };
        if pointer.is_null() || maxdata == 0 {
            let reason = format!(
                "subdevice {subdevice}, channel {channel}, range {range}: {}",
                self.api.last_error()
            );
            return Err(self.error("comedi_get_range", reason));
        }
        Ok((pointer, maxdata))
    }

    pub fn read_volts(&mut self, channel: u8, range: InputRange) -> Result<f64, BackendError> {
        let subdevice = self.settings.ai_subdevice;
        let (table, maxdata) = self.range(subdevice, channel.into(), range.code().into())?;
        let mut data: c_uint = 0;
        // SAFETY: open handle, valid out pointer.
        let status = unsafe {
            (self.api.data_read)(
                self.handle,
                subdevice,
                channel.into(),
                range.code().into(),
                AREF_GROUND,
                &mut data,
            )
        };
        if status < 0 {
            return Err(self.error(
                "comedi_data_read",
                format!(
                    "A/D channel {channel} of subdevice {subdevice}: {}",
                    self.api.last_error()
                ),
            ));
        }
        // SAFETY: `table` is a range of this device.
        Ok(unsafe { (self.api.to_phys)(data, table, maxdata) })
    }

    /// The volts of a D/A code, by the output range's own table.
    pub fn output_volts(&self, code: u16) -> f64 {
        // SAFETY: `ao_range` is the device's range of the D/A channel, checked at opening.
        unsafe { (self.api.to_phys)(code.into(), self.ao_range, self.ao_maxdata) }
    }

    pub fn write_volts(&mut self, volts: f64) -> Result<u16, BackendError> {
        if volts.is_nan() {
            return Err(crate::ranges::RangeError::NotANumber {
                what: "heater voltage u".to_owned(),
            }
            .into());
        }
        let s = &self.settings;
        // SAFETY: open handle; `ao_range` is a range of this device.
        let (code, status) = unsafe {
            let code = (self.api.from_phys)(volts, self.ao_range, self.ao_maxdata);
            (
                code,
                (self.api.data_write)(
                    self.handle,
                    s.ao_subdevice,
                    s.ao_channel,
                    s.ao_range,
                    AREF_GROUND,
                    code,
                ),
            )
        };
        if status < 0 {
            return Err(self.error(
                "comedi_data_write",
                format!(
                    "D/A channel {} of subdevice {}: {}",
                    s.ao_channel,
                    s.ao_subdevice,
                    self.api.last_error()
                ),
            ));
        }
        Ok(u16::try_from(code).unwrap_or(u16::MAX))
    }
}

impl Drop for Comedi {
    fn drop(&mut self) {
        // SAFETY: the handle came from comedi_open and is closed once.
        unsafe {
            (self.api.close)(self.handle);
        }
    }
}
