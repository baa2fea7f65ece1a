//! The layout of a serialised FMU state, as far as the fuzzers need it to craft one
//! (`fmu/runtime/src/state.rs`): 8 bytes of magic, a 2-byte version, the GUID's 2-byte
//! length and the GUID, the payload's 8-byte length, then the payload's 8-byte fields, and
//! an FNV-1a checksum of everything before it in the last 8 bytes. A field changed and the
//! checksum resealed is a blob the checksum cannot tell from a real one.

/// FNV-1a 64, the blob's checksum.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Where the 8-byte fields begin, and how many there are.
pub fn fields(blob: &[u8]) -> (usize, usize) {
    let payload = 12 + usize::from(u16::from_le_bytes([blob[10], blob[11]])) + 8;
    (payload, blob.len().saturating_sub(8 + payload) / 8)
}

/// Recomputes the checksum over the changed bytes.
pub fn reseal(blob: &mut [u8]) {
    let end = blob.len() - 8;
    let checksum = fnv1a(&blob[..end]);
    blob[end..].copy_from_slice(&checksum.to_le_bytes());
}

/// Sets field `field` (counted modulo the fields there are) to `value`, and reseals; a blob
/// without fields is left as it is.
pub fn set_field(blob: &mut [u8], field: usize, value: f64) {
    let (payload, count) = fields(blob);
    if count > 0 {
        let at = payload + 8 * (field % count);
        blob[at..at + 8].copy_from_slice(&value.to_le_bytes());
        reseal(blob);
    }
}
