//! Writing and reading `modelDescription.xml` with quick-xml's serde support.

use crate::ModelDescription;

/// A description that could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum XmlError {
    #[error("cannot write modelDescription.xml: {0}")]
    Write(#[from] quick_xml::SeError),
    #[error("cannot read modelDescription.xml: {0}")]
    Read(#[from] quick_xml::DeError),
}

impl ModelDescription {
    /// The XML text, UTF-8, indented by two spaces, ending in a newline.
    pub fn to_xml(&self) -> Result<String, XmlError> {
        let mut body = String::new();
        let mut serializer =
            quick_xml::se::Serializer::with_root(&mut body, Some("fmiModelDescription"))?;
        serializer.indent(' ', 2);
        serde::Serialize::serialize(self, serializer)?;
        Ok(format!(
            "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n{body}\n"
        ))
    }

    /// Parses XML text.
    pub fn from_xml(text: &str) -> Result<Self, XmlError> {
        Ok(quick_xml::de::from_str(text)?)
    }
}

/// The `dependencies` attribute: a whitespace-separated list of 1-based indices.
pub(crate) mod index_list {
    use serde::{de::Error, Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(
        list: &Option<Vec<u32>>,
        serializer: S,
    ) -> Result<S::Ok, S::Error> {
        let text = list
            .iter()
            .flatten()
            .map(u32::to_string)
            .collect::<Vec<_>>()
            .join(" ");
        serializer.serialize_str(&text)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(
        deserializer: D,
    ) -> Result<Option<Vec<u32>>, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.split_whitespace()
            .map(|item| {
                item.parse::<u32>().map_err(|_| {
                    D::Error::custom(format!("dependency index {item:?} is not a number"))
                })
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }
}
