//! Volts to and from the card's 12-bit codes, for every HG input range and both D/A
//! ranges. The convention is comedi's (`comedi_to_phys`): `volts = min + (max - min) *
//! code / 4095`, so code 0 is the range's minimum and 4095 its maximum. Conversions
//! to codes clamp into the range; NaN is refused.

/// The largest 12-bit code.
pub const MAX_CODE: u16 = 4095;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RangeError {
    #[error("{what} is NaN")]
    NotANumber { what: String },
    #[error("{code} is not a PCL-818HG input range code (0 to 9)")]
    UnknownInputRange { code: i64 },
    #[error("{code} is not a D/A range (0: 0 to 5 V, 1: 0 to 10 V)")]
    UnknownOutputRange { code: i64 },
}

/// A closed voltage span `[min, max]` mapped onto codes 0..=4095.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub min: f64,
    pub max: f64,
}

impl Span {
    /// One code step (V).
    pub fn lsb(self) -> f64 {
        (self.max - self.min) / f64::from(MAX_CODE)
    }

    pub fn to_volts(self, code: u16) -> f64 {
        self.min + f64::from(code.min(MAX_CODE)) * self.lsb()
    }

    /// The nearest code, clamped into the span; `what` names the quantity in the error.
    pub fn to_code(self, volts: f64, what: &str) -> Result<u16, RangeError> {
        if volts.is_nan() {
            return Err(RangeError::NotANumber {
                what: what.to_owned(),
            });
        }
        let code = ((volts - self.min) / self.lsb())
            .round()
            .clamp(0.0, f64::from(MAX_CODE));
        Ok(code as u16)
    }
}

/// The PCL-818HG's input ranges; the discriminant is the code written to the range register.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputRange {
    Bipolar5 = 0,
    Bipolar0_5 = 1,
    Bipolar0_05 = 2,
    Bipolar0_005 = 3,
    Unipolar10 = 4,
    Unipolar1 = 5,
    Unipolar0_1 = 6,
    Unipolar0_01 = 7,
    Bipolar10 = 8,
    Bipolar1 = 9,
}

impl InputRange {
    pub const ALL: [InputRange; 10] = [
        Self::Bipolar5,
        Self::Bipolar0_5,
        Self::Bipolar0_05,
        Self::Bipolar0_005,
        Self::Unipolar10,
        Self::Unipolar1,
        Self::Unipolar0_1,
        Self::Unipolar0_01,
        Self::Bipolar10,
        Self::Bipolar1,
    ];

    pub fn from_code(code: i64) -> Result<Self, RangeError> {
        usize::try_from(code)
            .ok()
            .and_then(|i| Self::ALL.get(i).copied())
            .ok_or(RangeError::UnknownInputRange { code })
    }

    /// The code for the range register (also comedi's range index on this card).
    pub fn code(self) -> u8 {
        self as u8
    }

    pub fn span(self) -> Span {
        let (limit, bipolar) = match self {
            Self::Bipolar5 => (5.0, true),
            Self::Bipolar0_5 => (0.5, true),
            Self::Bipolar0_05 => (0.05, true),
            Self::Bipolar0_005 => (0.005, true),
            Self::Unipolar10 => (10.0, false),
            Self::Unipolar1 => (1.0, false),
            Self::Unipolar0_1 => (0.1, false),
            Self::Unipolar0_01 => (0.01, false),
            Self::Bipolar10 => (10.0, true),
            Self::Bipolar1 => (1.0, true),
        };
        Span {
            min: if bipolar { -limit } else { 0.0 },
            max: limit,
        }
    }
}

/// The D/A's two ranges: the card's internal -5 V reference, or an external -10 V one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutputRange {
    Unipolar5 = 0,
    Unipolar10 = 1,
}

impl OutputRange {
    pub fn from_code(code: i64) -> Result<Self, RangeError> {
        match code {
            0 => Ok(Self::Unipolar5),
            1 => Ok(Self::Unipolar10),
            _ => Err(RangeError::UnknownOutputRange { code }),
        }
    }

    pub fn span(self) -> Span {
        Span {
            min: 0.0,
            max: if self == Self::Unipolar5 { 5.0 } else { 10.0 },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every input range as the PCL-818HG manual's table lists it, written out independently
    /// of `span()`: (code, min, max).
    const HG_TABLE: [(i64, f64, f64); 10] = [
        (0, -5.0, 5.0),
        (1, -0.5, 0.5),
        (2, -0.05, 0.05),
        (3, -0.005, 0.005),
        (4, 0.0, 10.0),
        (5, 0.0, 1.0),
        (6, 0.0, 0.1),
        (7, 0.0, 0.01),
        (8, -10.0, 10.0),
        (9, -1.0, 1.0),
    ];

    #[test]
    fn every_input_range_matches_the_manual_and_round_trips_within_one_lsb() {
        for (code, min, max) in HG_TABLE {
            let range = InputRange::from_code(code).unwrap();
            assert_eq!(i64::from(range.code()), code);
            let span = range.span();
            assert_eq!((span.min, span.max), (min, max), "range {code}");
            let lsb = (max - min) / 4095.0;
            for i in 0..=1000 {
                let volts = min + (max - min) * f64::from(i) / 1000.0;
                let back = span.to_volts(span.to_code(volts, "x").unwrap());
                // Rounding to the nearest code: within half an LSB, so surely within one.
                assert!(
                    (back - volts).abs() <= 0.5 * lsb + 1e-15,
                    "range {code}: {volts} -> {back}"
                );
            }
        }
    }

    #[test]
    fn both_output_ranges_round_trip_and_clamp() {
        for (code, max) in [(0, 5.0), (1, 10.0)] {
            let span = OutputRange::from_code(code).unwrap().span();
            assert_eq!((span.min, span.max), (0.0, max));
            for i in 0..=4095u16 {
                assert_eq!(span.to_code(span.to_volts(i), "u").unwrap(), i);
            }
            assert_eq!(span.to_code(-1.0, "u").unwrap(), 0);
            assert_eq!(span.to_code(max + 3.0, "u").unwrap(), 4095);
            assert_eq!(span.to_code(f64::INFINITY, "u").unwrap(), 4095);
        }
    }

    #[test]
    fn known_codes() {
        // 0..5 V: 2 V is 2 / 5 * 4095 = 1638 (1638.0 exactly); 0..10 V: 1.3 V is 532.35 -> 532.
        assert_eq!(
            OutputRange::Unipolar5.span().to_code(2.0, "u").unwrap(),
            1638
        );
        assert_eq!(
            InputRange::Unipolar10.span().to_code(1.3, "y").unwrap(),
            532
        );
        // +-5 V: 0 V lies between codes 2047 (-0.00122 V) and 2048 (+0.00122 V): 2047.5 rounds up.
        assert_eq!(InputRange::Bipolar5.span().to_code(0.0, "y").unwrap(), 2048);
    }

    #[test]
    fn nan_and_unknown_codes_are_refused_by_name() {
        let error = OutputRange::Unipolar5
            .span()
            .to_code(f64::NAN, "heater voltage u")
            .unwrap_err();
        assert_eq!(error.to_string(), "heater voltage u is NaN");
        assert!(InputRange::from_code(10)
            .unwrap_err()
            .to_string()
            .contains("10 is not a PCL-818HG input range code"));
        assert!(OutputRange::from_code(2).is_err());
    }
}
