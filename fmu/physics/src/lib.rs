//! The physics of the air heater, free of any FFI: the semi-physical energy balance of
//! eq. 3.1 with its transport delays ([`heating_plant`]) and the seeded measurement
//! noise ([`noise`]). The heating-plant FMU and the identification experiments both run it.

pub mod heating_plant;
pub mod noise;

pub use heating_plant::{
    HeatingPlant, PlantError, PlantParameters, SampleMap, DEGC_PER_VOLT, DELAYS, MAX_DELAY,
    NON_NEGATIVE, POSITIVE, QUANTITIES,
};
pub use noise::GaussianNoise;
