//! The GUID as a fingerprint of the FMU's interface.
//!
//! The GUID is the SHA-256 of the description's XML with the `guid` attribute
//! emptied and every `start` value removed, laid out as a UUID. So a changed
//! interface (a variable added, renamed, retyped, given another unit, range,
//! causality or dependency, or a changed capability flag) gets a new GUID, while
//! new default values for the same parameters keep it.

use sha2::{Digest, Sha256};

use crate::{ModelDescription, XmlError};

impl ModelDescription {
    /// The GUID this description should carry, derived from its interface.
    pub fn derive_guid(&self) -> Result<String, XmlError> {
        let mut interface = self.clone();
        interface.guid.clear();
        for variable in &mut interface.model_variables.variables {
            variable.kind.clear_start();
        }
        let digest = Sha256::digest(interface.to_xml()?.as_bytes());
        let hex: String = digest[..16]
            .iter()
            .map(|byte| format!("{byte:02x}"))
            .collect();
        Ok(format!(
            "{{{}-{}-{}-{}-{}}}",
            &hex[0..8],
            &hex[8..12],
            &hex[12..16],
            &hex[16..20],
            &hex[20..32]
        ))
    }
}
