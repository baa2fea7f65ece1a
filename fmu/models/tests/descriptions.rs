//! Every model's generated modelDescription is valid, round-trips through XML, and
//! matches the configuration shipped in its resources.

use fmu_runtime::{describe, load_config, Model};
use model_description::ModelDescription;
use std::path::Path;
use thermo_models::{ArmaxPlant, HeatingPlant, NarmaxPlant};

fn resources(file: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let source = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("resources")
        .join(file);
    std::fs::copy(source, dir.path().join(fmu_runtime::PARAMETER_FILE)).unwrap();
    dir
}

fn description_of<M: Model>(file: &str) -> ModelDescription {
    let dir = resources(file);
    let config = load_config::<M>(dir.path()).unwrap();
    describe::<M>(&config).unwrap()
}

fn assert_valid_and_round_trips(description: ModelDescription) {
    assert_eq!(description.validate(), vec![]);
    let xml = description.to_xml().unwrap();
    if std::env::var_os("PRINT_XML").is_some() {
        println!("{xml}");
    }
    assert_eq!(ModelDescription::from_xml(&xml).unwrap(), description);
    assert_eq!(description.derive_guid().unwrap(), description.guid);
}

#[test]
fn armax_description_is_valid_and_round_trips() {
    assert_valid_and_round_trips(description_of::<ArmaxPlant>("armax_plant.json"));
}

#[test]
fn heating_plant_description_is_valid_and_round_trips() {
    assert_valid_and_round_trips(description_of::<HeatingPlant>("heating_plant.json"));
}

#[test]
fn narmax_description_of_the_paper_set_is_valid_and_round_trips() {
    assert_valid_and_round_trips(description_of::<NarmaxPlant>("narmax_paper.json"));
}
