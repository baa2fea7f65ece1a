//! `dist/ClosedLoop.ssp` and `dist/ClosedLoopMpc.ssp`: the paper's closed loop (Fig. 10)
//! under the multiple-model controller and under the MPC, each as one System Structure and
//! Parameterization 1.0 file that a master runs with one call. `SystemStructure.ssd`
//! connects the scenario (setpoint and fan schedule), the heating plant and the controller,
//! and binds the parameters of the loop's starting point (at rest with the heater at 0.8 V
//! and the fan at 4 V, as in `examples/closed_loop`); the three FMUs are in `resources/`.
//! The connectors of the SSD are checked against the FMUs' own descriptions, so a renamed
//! variable fails the packaging, not the simulation.

use std::path::{Path, PathBuf};

use model_description::{Causality, ModelDescription};

use crate::package::{write_zip, PackageError, Packaged};

/// One SSP file `cargo xtask package` writes into `dist/`: the loop under one controller.
pub struct Variant {
    pub file: &'static str,
    /// The controller FMU's `modelName`.
    controller: &'static str,
    description: &'static str,
}

pub const VARIANTS: [Variant; 2] = [
    Variant {
        file: "ClosedLoop.ssp",
        controller: "MultipleModelController",
        description:
            "The heating plant under the multiple-model controller, the paper's Fig. 10 scenario",
    },
    Variant {
        file: "ClosedLoopMpc.ssp",
        controller: "MpcController",
        description:
            "The heating plant under the model-predictive controller, the paper's Fig. 10 scenario",
    },
];

/// Sample time of the loop and stop time of the scenario (s).
const STEP_SIZE: f64 = 0.1;
const STOP_TIME: f64 = 300.0;

/// One element of the system: its name, the FMU (`modelName`) and its bound parameters.
struct Component {
    name: &'static str,
    fmu: &'static str,
    parameters: &'static [(&'static str, f64)],
}

impl Variant {
    fn components(&self) -> [Component; 3] {
        [
            Component {
                name: "scenario",
                fmu: "Scenario",
                parameters: &[],
            },
            Component {
                name: "plant",
                fmu: "HeatingPlant",
                parameters: &[("u_start", 0.8), ("v_start", 4.0)],
            },
            Component {
                name: "controller",
                fmu: self.controller,
                parameters: &[("u_start", 0.8)],
            },
        ]
    }

    fn invalid(&self, message: String) -> PackageError {
        PackageError::Invalid {
            name: self.file.to_owned(),
            problems: vec![message],
        }
    }
}

/// `(from component, output, to component, input)`.
const CONNECTIONS: [(&str, &str, &str, &str); 5] = [
    ("scenario", "r", "controller", "r"),
    ("scenario", "v", "controller", "v"),
    ("scenario", "v", "plant", "v"),
    ("plant", "y", "controller", "y"),
    ("controller", "u", "plant", "u"),
];

/// The connectors of a component, `(name, kind)`, checked against its FMU's description.
fn connectors(
    variant: &Variant,
    component: &Component,
    description: &ModelDescription,
) -> Result<Vec<(&'static str, &'static str)>, PackageError> {
    let mut list: Vec<(&str, &str)> = Vec::new();
    for &(from, output, to, input) in &CONNECTIONS {
        for (end, name, kind) in [(from, output, "output"), (to, input, "input")] {
            if end == component.name && !list.contains(&(name, kind)) {
                list.push((name, kind));
            }
        }
    }
    list.extend(
        component
            .parameters
            .iter()
            .map(|&(name, _)| (name, "parameter")),
    );
    for &(name, kind) in &list {
        let causality = description
            .model_variables
            .variables
            .iter()
            .find(|v| v.name == name)
            .map(|v| v.causality);
        let expected = match kind {
            "output" => Causality::Output,
            "input" => Causality::Input,
            _ => Causality::Parameter,
        };
        if causality != Some(expected) {
            return Err(variant.invalid(format!(
                "{}.fmu has no {kind} {name:?} for component {:?}",
                component.fmu, component.name
            )));
        }
    }
    Ok(list)
}

/// The text of `SystemStructure.ssd`.
fn system_structure(
    variant: &Variant,
    descriptions: &[&ModelDescription],
) -> Result<String, PackageError> {
    let mut xml = String::from(concat!(
        r#"<?xml version="1.0" encoding="UTF-8"?>"#,
        "\n",
        r#"<ssd:SystemStructureDescription xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon" xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="ClosedLoop" generationTool="cargo xtask package">"#,
        "\n",
    ));
    xml += &format!(
        "  <ssd:System name=\"ClosedLoop\" description=\"{}\">\n    <ssd:Elements>\n",
        variant.description
    );
    for (component, description) in variant.components().iter().zip(descriptions) {
        xml += &format!(
            "      <ssd:Component name=\"{}\" type=\"application/x-fmu-sharedlibrary\" source=\"resources/{}.fmu\">\n        <ssd:Connectors>\n",
            component.name, component.fmu
        );
        for (name, kind) in connectors(variant, component, description)? {
            xml += &format!("          <ssd:Connector name=\"{name}\" kind=\"{kind}\"><ssc:Real/></ssd:Connector>\n");
        }
        xml += "        </ssd:Connectors>\n";
        if !component.parameters.is_empty() {
            xml += &format!(
                "        <ssd:ParameterBindings>\n          <ssd:ParameterBinding>\n            <ssd:ParameterValues>\n              <ssv:ParameterSet version=\"1.0\" name=\"{}\">\n                <ssv:Parameters>\n",
                component.name
            );
            for (name, value) in component.parameters {
                xml += &format!("                  <ssv:Parameter name=\"{name}\"><ssv:Real value=\"{value}\"/></ssv:Parameter>\n");
            }
            xml += "                </ssv:Parameters>\n              </ssv:ParameterSet>\n            </ssd:ParameterValues>\n          </ssd:ParameterBinding>\n        </ssd:ParameterBindings>\n";
        }
        xml += "      </ssd:Component>\n";
    }
    xml += "    </ssd:Elements>\n    <ssd:Connections>\n";
    for (from, output, to, input) in CONNECTIONS {
        xml += &format!("      <ssd:Connection startElement=\"{from}\" startConnector=\"{output}\" endElement=\"{to}\" endConnector=\"{input}\"/>\n");
    }
    xml += "    </ssd:Connections>\n";
    xml += &format!(
        concat!(
            "    <ssd:Annotations>\n      <ssc:Annotation type=\"org.openmodelica\">\n        <oms:Annotations xmlns:oms=\"https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd\">\n",
            "          <oms:SimulationInformation>\n            <oms:FixedStepMaster description=\"oms-ma\" stepSize=\"{step}\"/>\n          </oms:SimulationInformation>\n",
            "        </oms:Annotations>\n      </ssc:Annotation>\n    </ssd:Annotations>\n",
        ),
        step = STEP_SIZE
    );
    xml += &format!("  </ssd:System>\n  <ssd:DefaultExperiment startTime=\"0\" stopTime=\"{STOP_TIME}\"/>\n</ssd:SystemStructureDescription>\n");
    Ok(xml)
}

/// Writes the variant's file into `dist` from the FMUs just packaged.
pub fn write_closed_loop(
    variant: &Variant,
    dist: &Path,
    packaged: &[Packaged],
) -> Result<PathBuf, PackageError> {
    let mut descriptions = Vec::new();
    let mut entries = Vec::new();
    for component in &variant.components() {
        let fmu = packaged
            .iter()
            .find(|p| p.name == component.fmu)
            .ok_or_else(|| variant.invalid(format!("{}.fmu was not packaged", component.fmu)))?;
        descriptions.push(&fmu.description);
        let bytes = std::fs::read(&fmu.path).map_err(|source| PackageError::Io {
            path: fmu.path.clone(),
            source,
        })?;
        entries.push((format!("resources/{}.fmu", component.fmu), bytes, false));
    }
    entries.push((
        "SystemStructure.ssd".to_owned(),
        system_structure(variant, &descriptions)?.into_bytes(),
        false,
    ));
    let path = dist.join(variant.file);
    write_zip(&path, entries)?;
    Ok(path)
}
