//! `validate()` against a hand-written description (not one our generator made): the valid
//! document passes, and each single edit that breaks one rule of FMI 2.0 section 2.2 is
//! reported, naming the place.

use model_description::ModelDescription;

/// A minimal valid co-simulation description: input u (index 1), parameter k (2),
/// output y (3) with direct feedthrough from u.
const VALID: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Gain" guid="{00000000-0000-0000-0000-000000000000}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="gain" canHandleVariableCommunicationStepSize="true"/>
  <UnitDefinitions><Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit></UnitDefinitions>
  <ModelVariables>
    <ScalarVariable name="u" valueReference="0" causality="input" variability="continuous"><Real unit="V" min="0" max="2" start="0"/></ScalarVariable>
    <ScalarVariable name="k" valueReference="1" causality="parameter" variability="fixed"><Real start="3"/></ScalarVariable>
    <ScalarVariable name="y" valueReference="2" causality="output" variability="continuous"><Real unit="V"/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs><Unknown index="3" dependencies="1"/></Outputs>
    <InitialUnknowns><Unknown index="3"/></InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>"#;

fn problems_after(from: &str, to: &str) -> Vec<String> {
    assert!(VALID.contains(from), "the fixture has no {from:?}");
    let xml = VALID.replacen(from, to, 1);
    let description = ModelDescription::from_xml(&xml).expect("the edited fixture still parses");
    description
        .validate()
        .iter()
        .map(ToString::to_string)
        .collect()
}

fn assert_reported(from: &str, to: &str, expected: &str) {
    let problems = problems_after(from, to);
    assert!(
        problems.iter().any(|p| p.contains(expected)),
        "editing {from:?} to {to:?}: expected a problem containing {expected:?}, got {problems:?}"
    );
}

#[test]
fn the_hand_written_description_is_valid() {
    assert_eq!(problems_after("", ""), Vec::<String>::new());
}

#[test]
fn header_rules() {
    assert_reported(r#"fmiVersion="2.0""#, r#"fmiVersion="3.0""#, "fmiVersion");
    assert_reported(
        r#"modelIdentifier="gain""#,
        r#"modelIdentifier="2gain""#,
        "modelIdentifier",
    );
}

#[test]
fn names_and_value_references_are_unique() {
    assert_reported(
        r#"name="k""#,
        r#"name="u""#,
        r#"variable "u": name is not unique"#,
    );
    assert_reported(
        r#"name="k" valueReference="1""#,
        r#"name="k" valueReference="0""#,
        "valueReference 0 is also used",
    );
}

#[test]
fn causality_variability_and_initial_combinations() {
    // A parameter cannot be continuous (FMI 2.0 table in section 2.2.7).
    assert_reported(
        r#"causality="parameter" variability="fixed""#,
        r#"causality="parameter" variability="continuous""#,
        "is not allowed",
    );
    // A parameter's initial must be exact.
    assert_reported(
        r#"causality="parameter" variability="fixed""#,
        r#"causality="parameter" variability="fixed" initial="calculated""#,
        "initial Calculated is not allowed",
    );
    // Inputs need a start; a calculated output must not have one.
    assert_reported(
        r#"min="0" max="2" start="0""#,
        r#"min="0" max="2""#,
        r#"variable "u": needs a start value"#,
    );
    assert_reported(
        r#"<Real unit="V"/>"#,
        r#"<Real unit="V" start="1"/>"#,
        "must not have a start value",
    );
}

#[test]
fn start_values_respect_their_range_and_units_are_declared() {
    assert_reported(
        r#"min="0" max="2" start="0""#,
        r#"min="0" max="2" start="5""#,
        "start 5 is outside [min, max]",
    );
    assert_reported(
        r#"min="0" max="2" start="0""#,
        r#"min="3" max="2" start="0""#,
        "min 3 is greater than max 2",
    );
    assert_reported(
        r#"<Real unit="V"/>"#,
        r#"<Real unit="degC"/>"#,
        r#"unit "degC" is not in UnitDefinitions"#,
    );
}

#[test]
fn model_structure_lists_exactly_the_outputs_with_valid_dependencies() {
    assert_reported(
        r#"<Outputs><Unknown index="3" dependencies="1"/></Outputs>"#,
        "",
        "ModelStructure/Outputs",
    );
    // An output may depend on inputs only, not on a parameter.
    assert_reported(
        r#"dependencies="1""#,
        r#"dependencies="2""#,
        "is not a known of this list",
    );
    assert_reported(
        r#"dependencies="1""#,
        r#"dependencies="9""#,
        "dependency 9 is not a variable",
    );
    assert_reported(
        r#"<InitialUnknowns><Unknown index="3"/></InitialUnknowns>"#,
        "",
        "ModelStructure/InitialUnknowns",
    );
}

#[test]
fn the_guid_fingerprints_the_interface_not_the_start_values() {
    let guid_of = |xml: &str| {
        ModelDescription::from_xml(xml)
            .unwrap()
            .derive_guid()
            .unwrap()
    };
    let original = guid_of(VALID);
    assert_eq!(
        original.len(),
        38,
        "{{8-4-4-4-12}} hex digits in braces: {original}"
    );
    assert_eq!(
        guid_of(&VALID.replacen(r#"<Real start="3"/>"#, r#"<Real start="4"/>"#, 1)),
        original
    );
    assert_ne!(
        guid_of(&VALID.replacen(r#"min="0" max="2""#, r#"min="0" max="3""#, 1)),
        original
    );
    assert_ne!(
        guid_of(&VALID.replacen(r#"name="k""#, r#"name="gain""#, 1)),
        original
    );
}

#[test]
fn an_enumeration_of_another_fmu_is_read_and_its_range_checked() {
    // As the Reference FMUs declare one (Feedthrough's Enumeration_input): a type of
    // TypeDefinitions, got and set as an Integer.
    let enumeration = r#"<ScalarVariable name="k" valueReference="1" causality="parameter" variability="fixed"><Enumeration declaredType="Option" min="1" max="2" start="1"/></ScalarVariable>"#;
    let xml = VALID.replacen(r#"<ScalarVariable name="k" valueReference="1" causality="parameter" variability="fixed"><Real start="3"/></ScalarVariable>"#, enumeration, 1);
    let xml = xml.replacen("<ModelVariables>", r#"<TypeDefinitions><SimpleType name="Option"><Enumeration><Item name="Option 1" value="1"/><Item name="Option 2" value="2"/></Enumeration></SimpleType></TypeDefinitions><ModelVariables>"#, 1);
    let description = ModelDescription::from_xml(&xml).expect("an Enumeration variable parses");
    let k = &description.model_variables.variables[1];
    assert_eq!(k.kind.type_name(), "Enumeration");
    let model_description::VariableKind::Enumeration(attributes) = &k.kind else {
        panic!("{k:?}")
    };
    assert_eq!(
        (
            attributes.declared_type.as_str(),
            attributes.min,
            attributes.max,
            attributes.start
        ),
        ("Option", Some(1), Some(2), Some(1))
    );
    assert!(
        description.validate().is_empty(),
        "{:?}",
        description.validate()
    );
    let out_of_range = ModelDescription::from_xml(&xml.replacen(
        r#"start="1"/></ScalarVariable>"#,
        r#"start="3"/></ScalarVariable>"#,
        1,
    ))
    .unwrap();
    assert!(
        out_of_range
            .validate()
            .iter()
            .any(|p| p.to_string().contains("start")),
        "{:?}",
        out_of_range.validate()
    );
}
