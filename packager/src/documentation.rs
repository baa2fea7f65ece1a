//! `documentation/index.html` of an FMU: what it is, its variables with units,
//! its parameters and where their values come from.

use model_description::{Causality, ModelDescription, VariableKind};

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn optional<T: ToString>(x: Option<T>) -> String {
    x.map(|x| x.to_string()).unwrap_or_default()
}

/// One table row per variable: name, causality, variability, type, unit, start, min, max, description.
fn variable_rows(description: &ModelDescription) -> String {
    let mut rows = String::new();
    for v in &description.model_variables.variables {
        let (unit, start, min, max) = match &v.kind {
            VariableKind::Real(r) => (
                r.unit.clone().unwrap_or_default(),
                optional(r.start),
                optional(r.min),
                optional(r.max),
            ),
            VariableKind::Integer(i) => (
                String::new(),
                optional(i.start),
                optional(i.min),
                optional(i.max),
            ),
            VariableKind::Enumeration(e) => (
                e.declared_type.clone(),
                optional(e.start),
                optional(e.min),
                optional(e.max),
            ),
            VariableKind::Boolean(b) => (
                String::new(),
                optional(b.start),
                String::new(),
                String::new(),
            ),
            VariableKind::String(s) => (
                String::new(),
                s.start.clone().unwrap_or_default(),
                String::new(),
                String::new(),
            ),
        };
        let cells = [
            v.name.clone(),
            format!("{:?}", v.causality).to_lowercase(),
            format!("{:?}", v.variability).to_lowercase(),
            v.kind.type_name().to_owned(),
            unit,
            start,
            min,
            max,
            v.description.clone().unwrap_or_default(),
        ];
        rows.push_str("<tr>");
        for cell in cells {
            rows.push_str(&format!("<td>{}</td>", escape(&cell)));
        }
        rows.push_str("</tr>\n");
    }
    rows
}

/// The page for one FMU; `parameters` is the text of its `resources/parameters.json`.
pub fn documentation(description: &ModelDescription, parameters: &str) -> String {
    let source = serde_json::from_str::<serde_json::Value>(parameters)
        .ok()
        .and_then(|v| v["source"].as_str().map(str::to_owned))
        .unwrap_or_else(|| "not stated in the parameter file".to_owned());
    let count = |c: Causality| {
        description
            .model_variables
            .variables
            .iter()
            .filter(|v| v.causality == c)
            .count()
    };
    let step = description
        .default_experiment
        .as_ref()
        .and_then(|e| e.step_size)
        .unwrap_or_default();
    format!(
        r#"<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{name}</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:0.2em 0.5em}}</style>
</head>
<body>
<h1>{name}</h1>
<p>{what}</p>
<p>FMI 2.0 co-simulation FMU, modelIdentifier <code>{identifier}</code>, GUID <code>{guid}</code>:
{inputs} inputs, {outputs} outputs, {parameters_count} parameters.</p>
<h2>Communication steps</h2>
<p>Sample time T = {step} s. {rule}</p>
<h2>Parameters and their source</h2>
<p>The default values of the parameters are read at instantiation from <code>resources/parameters.json</code>. Source: {source}</p>
<h2>Variables</h2>
<table>
<tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>unit</th><th>start</th><th>min</th><th>max</th><th>description</th></tr>
{rows}</table>
<h2>Behaviour on errors</h2>
<p>Every refused call is logged through the master's logger (category <code>logStatusError</code>) with the reason and returns
<code>fmi2Error</code>; the instance then accepts only fmi2Get*, fmi2SetFMUstate, fmi2Reset and fmi2FreeInstance.
Inputs and parameters outside their declared range, or NaN, are refused by name.</p>
</body>
</html>
"#,
        name = escape(&description.model_name),
        what = escape(description.description.as_deref().unwrap_or_default()),
        identifier = escape(&description.co_simulation.model_identifier),
        guid = escape(&description.guid),
        inputs = count(Causality::Input),
        outputs = count(Causality::Output),
        parameters_count = count(Causality::Parameter),
        rule = escape(fmu_runtime::clock::STEP_RULE),
        source = escape(&source),
        rows = variable_rows(description),
    )
}
