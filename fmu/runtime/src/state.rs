//! The byte format of a saved FMU state (`fmi2GetFMUstate`, `fmi2SerializeFMUstate`).
//!
//! Layout, all integers little-endian:
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `b"THFMUST\0"` |
//! | 2 | format version ([`FORMAT_VERSION`]) |
//! | 2 + n | the GUID of the model that wrote it (length, UTF-8) |
//! | 8 + n | the payload (length, bytes): runtime fields, then the model's own |
//! | 8 | FNV-1a 64 checksum of everything before it |
//!
//! A blob of another model, another version, a wrong length or a wrong checksum
//! is rejected with a [`StateError`] that says which.

const MAGIC: &[u8; 8] = b"THFMUST\0";

/// Version of the layout above and of the runtime's part of the payload.
pub const FORMAT_VERSION: u16 = 1;

/// Why a state blob was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum StateError {
    #[error("the FMU state is not one of ours (no magic number)")]
    Foreign,
    #[error("the FMU state has format version {found}, this FMU reads version {expected}")]
    Version { found: u16, expected: u16 },
    #[error(
        "the FMU state was written by the model with GUID {found}, not by this one ({expected})"
    )]
    OtherModel { found: String, expected: String },
    #[error("the FMU state is truncated or damaged ({0})")]
    Damaged(&'static str),
    #[error("the FMU state is not one this FMU can be in: {0}")]
    Inconsistent(String),
}

/// Writes the payload of a state blob.
#[derive(Debug, Default)]
pub struct StateWriter {
    bytes: Vec<u8>,
}

impl StateWriter {
    pub fn put_u64(&mut self, x: u64) {
        self.bytes.extend_from_slice(&x.to_le_bytes());
    }

    pub fn put_f64(&mut self, x: f64) {
        self.bytes.extend_from_slice(&x.to_le_bytes());
    }

    pub fn put_bool(&mut self, x: bool) {
        self.bytes.push(u8::from(x));
    }

    pub fn put_f64s(&mut self, xs: &[f64]) {
        self.put_u64(xs.len() as u64);
        xs.iter().for_each(|&x| self.put_f64(x));
    }

    pub fn put_str(&mut self, s: &str) {
        self.put_u64(s.len() as u64);
        self.bytes.extend_from_slice(s.as_bytes());
    }

    /// The complete blob: header, this payload, checksum.
    pub(crate) fn seal(self, guid: &str) -> Vec<u8> {
        let mut blob = Vec::with_capacity(self.bytes.len() + guid.len() + 28);
        blob.extend_from_slice(MAGIC);
        blob.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        blob.extend_from_slice(&(guid.len() as u16).to_le_bytes());
        blob.extend_from_slice(guid.as_bytes());
        blob.extend_from_slice(&(self.bytes.len() as u64).to_le_bytes());
        blob.extend_from_slice(&self.bytes);
        let checksum = fnv1a(&blob);
        blob.extend_from_slice(&checksum.to_le_bytes());
        blob
    }
}

/// Reads the payload of a state blob.
#[derive(Debug)]
pub struct StateReader<'a> {
    bytes: &'a [u8],
    /// The time of the state, once the runtime has read and checked its part.
    time: f64,
}

impl<'a> StateReader<'a> {
    /// Checks the header and checksum of `blob` and returns a reader of its payload.
    pub(crate) fn open(blob: &'a [u8], guid: &str) -> Result<Self, StateError> {
        if blob.len() < MAGIC.len() || &blob[..MAGIC.len()] != MAGIC {
            return Err(StateError::Foreign);
        }
        let mut header = StateReader {
            bytes: &blob[MAGIC.len()..],
            time: f64::NAN,
        };
        let version = u16::from_le_bytes(header.take()?);
        if version != FORMAT_VERSION {
            return Err(StateError::Version {
                found: version,
                expected: FORMAT_VERSION,
            });
        }
        let guid_len = u16::from_le_bytes(header.take()?) as usize;
        let found = header.bytes(guid_len)?;
        if found != guid.as_bytes() {
            return Err(StateError::OtherModel {
                found: String::from_utf8_lossy(found).into_owned(),
                expected: guid.to_owned(),
            });
        }
        let payload_len = header.get_u64()? as usize;
        let payload = header.bytes(payload_len)?;
        let checksum = u64::from_le_bytes(header.take()?);
        if !header.bytes.is_empty() {
            return Err(StateError::Damaged("bytes after the checksum"));
        }
        if checksum != fnv1a(&blob[..blob.len() - 8]) {
            return Err(StateError::Damaged("checksum mismatch"));
        }
        Ok(StateReader {
            bytes: payload,
            time: f64::NAN,
        })
    }

    /// The time of the state being restored (finite once the runtime's part is read), so that
    /// a model's part can be checked against it.
    pub fn time(&self) -> f64 {
        self.time
    }

    pub(crate) fn set_time(&mut self, time: f64) {
        self.time = time;
    }

    fn bytes(&mut self, n: usize) -> Result<&'a [u8], StateError> {
        if self.bytes.len() < n {
            return Err(StateError::Damaged("shorter than its header says"));
        }
        let (head, tail) = self.bytes.split_at(n);
        self.bytes = tail;
        Ok(head)
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], StateError> {
        Ok(self.bytes(N)?.try_into().expect("slice of length N"))
    }

    pub fn get_u64(&mut self) -> Result<u64, StateError> {
        Ok(u64::from_le_bytes(self.take()?))
    }

    pub fn get_f64(&mut self) -> Result<f64, StateError> {
        Ok(f64::from_le_bytes(self.take()?))
    }

    pub fn get_bool(&mut self) -> Result<bool, StateError> {
        match self.take::<1>()? {
            [0] => Ok(false),
            [1] => Ok(true),
            _ => Err(StateError::Damaged("a Boolean that is neither 0 nor 1")),
        }
    }

    /// A length-prefixed list that must have exactly `expected` entries.
    pub fn get_f64s(&mut self, expected: usize) -> Result<Vec<f64>, StateError> {
        if self.get_u64()? != expected as u64 {
            return Err(StateError::Damaged("a list of the wrong length"));
        }
        (0..expected).map(|_| self.get_f64()).collect()
    }

    pub fn get_string(&mut self) -> Result<String, StateError> {
        let len = self.get_u64()? as usize;
        let bytes = self.bytes(len)?;
        String::from_utf8(bytes.to_vec())
            .map_err(|_| StateError::Damaged("a string that is not UTF-8"))
    }

    /// Succeeds only when the whole payload was read.
    pub fn finish(self) -> Result<(), StateError> {
        if self.bytes.is_empty() {
            Ok(())
        } else {
            Err(StateError::Damaged(
                "payload longer than this model's state",
            ))
        }
    }
}

/// FNV-1a, 64 bit: a checksum against truncation and accidental damage, not an adversary.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, &b| {
        (hash ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        let mut w = StateWriter::default();
        w.put_f64s(&[1.5, -2.25]);
        w.put_bool(true);
        w.put_str("hello");
        w.seal("{guid}")
    }

    #[test]
    fn round_trip() {
        let blob = sample();
        let mut r = StateReader::open(&blob, "{guid}").unwrap();
        assert_eq!(r.get_f64s(2).unwrap(), vec![1.5, -2.25]);
        assert!(r.get_bool().unwrap());
        assert_eq!(r.get_string().unwrap(), "hello");
        r.finish().unwrap();
    }

    #[test]
    fn every_truncation_is_rejected() {
        let blob = sample();
        for len in 0..blob.len() {
            assert!(
                StateReader::open(&blob[..len], "{guid}").is_err(),
                "length {len} accepted"
            );
        }
    }

    #[test]
    fn foreign_other_model_other_version_and_flipped_bit_are_rejected() {
        let blob = sample();
        assert_eq!(
            StateReader::open(b"not a state at all", "{guid}").unwrap_err(),
            StateError::Foreign
        );
        assert!(matches!(
            StateReader::open(&blob, "{other}").unwrap_err(),
            StateError::OtherModel { .. }
        ));
        let mut newer = blob.clone();
        newer[8] = 9;
        assert_eq!(
            StateReader::open(&newer, "{guid}").unwrap_err(),
            StateError::Version {
                found: 9,
                expected: 1
            }
        );
        let mut flipped = blob.clone();
        flipped[30] ^= 1;
        assert_eq!(
            StateReader::open(&flipped, "{guid}").unwrap_err(),
            StateError::Damaged("checksum mismatch")
        );
    }
}
