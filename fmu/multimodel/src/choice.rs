//! Choices among named forms (the blending form, the scheduling point), read from a
//! parameter file by name: anything else is refused naming what was found and every name
//! allowed (`invalid type: integer `7`, expected the name of a blending form: "outputs",
//! "increments" or "gains"`), where serde's derived reading of an enum says only "expected
//! value".

use std::fmt;
use std::marker::PhantomData;

/// An enum of unit variants, each with a name.
pub trait Choice: Copy + Sized + 'static {
    /// What is chosen, for messages ("blending form").
    const WHAT: &'static str;
    fn all() -> &'static [Self];
    fn name(self) -> &'static str;
}

struct ChoiceVisitor<T>(PhantomData<T>);

impl<T: Choice> serde::de::Visitor<'_> for ChoiceVisitor<T> {
    type Value = T;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        let names: Vec<String> = T::all().iter().map(|c| format!("{:?}", c.name())).collect();
        let (last, rest) = names.split_last().expect("a choice has names");
        write!(
            f,
            "the name of a {}: {} or {last}",
            T::WHAT,
            rest.join(", ")
        )
    }

    fn visit_str<E: serde::de::Error>(self, name: &str) -> Result<T, E> {
        T::all()
            .iter()
            .copied()
            .find(|c| c.name() == name)
            .ok_or_else(|| E::invalid_value(serde::de::Unexpected::Str(name), &self))
    }
}

/// Reads a [`Choice`] from its name.
pub fn deserialize<'de, D: serde::Deserializer<'de>, T: Choice>(
    deserializer: D,
) -> Result<T, D::Error> {
    deserializer.deserialize_str(ChoiceVisitor(PhantomData))
}

/// Makes an enum with `ALL` and `name` a [`Choice`], read from a parameter file by name.
macro_rules! impl_choice {
    ($choice:ident, $what:literal) => {
        impl $crate::choice::Choice for $choice {
            const WHAT: &'static str = $what;
            fn all() -> &'static [Self] {
                &Self::ALL
            }
            fn name(self) -> &'static str {
                $choice::name(self)
            }
        }

        impl<'de> serde::Deserialize<'de> for $choice {
            fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
                $crate::choice::deserialize(deserializer)
            }
        }
    };
}
pub(crate) use impl_choice;

#[cfg(test)]
mod tests {
    use crate::{Blending, Scheduling};

    #[test]
    fn a_choice_is_read_by_its_name_and_anything_else_is_named_in_the_refusal() {
        assert_eq!(
            serde_json::from_str::<Blending>("\"gains\"").unwrap(),
            Blending::Gains
        );
        assert_eq!(
            serde_json::from_str::<Scheduling>("\"previous_output\"").unwrap(),
            Scheduling::PreviousOutput
        );
        let number = serde_json::from_str::<Blending>("7")
            .unwrap_err()
            .to_string();
        assert_eq!(number, "invalid type: integer `7`, expected the name of a blending form: \"outputs\", \"increments\" or \"gains\" at line 1 column 1");
        let word = serde_json::from_str::<Scheduling>("\"later\"")
            .unwrap_err()
            .to_string();
        assert_eq!(word, "invalid value: string \"later\", expected the name of a scheduling point: \"previous_output\", \"measurement\" or \"setpoint\" at line 1 column 7");
        assert!(serde_json::from_str::<Blending>("null")
            .unwrap_err()
            .to_string()
            .starts_with("invalid type: null, expected the name of a blending form"));
    }
}
