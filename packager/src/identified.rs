//! The parameter sets that the identification pipeline produces from the heating plant:
//! the NARMAX plant's local models and the single ARMAX model. `cargo xtask package`
//! runs the pipeline (deterministic: fixed seeds), so the FMUs always ship what the
//! current code identifies; `cargo xtask identify` writes the same files with a report.

use identification::pipeline::{identify, Experiments, Identification, Setting};
use multimodel::Armax;
use design::{tune_pid, StepSpec, Tuned};
use multimodel::PidFilter;
use thermo_models::armax_plant::ArmaxConfig;
use thermo_models::controller::{ControllerConfig, LocalControllerConfig};
use thermo_models::narmax_plant::{LocalModelConfig, NarmaxConfig};

/// The paper's section 3.3 set, which the NARMAX FMU also ships; the identified set is
/// padded to its shape too, so that either fits the FMU's interface.
pub const PAPER_NARMAX: &str = "fmu/models/resources/narmax_paper.json";

/// The paper's section 5 controllers D11, D12, D21, D22, which the multiple-model
/// controller FMU ships as `paper.json`.
pub const PAPER_CONTROLLERS: &str = "fmu/models/resources/controllers_paper.json";

/// The heating plant's default parameters, as the FMU ships them.
pub const HEATING_PLANT: &str = "fmu/models/resources/heating_plant.json";

/// Reads and checks a heating-plant parameter file (as the HeatingPlant FMU ships it).
pub fn read_plant(path: &std::path::Path) -> Result<thermal_physics::PlantParameters, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let config = fmu_runtime::parse_config::<thermo_models::HeatingPlant>(&text, &path.display().to_string())?;
    config.plant.check().map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(config.plant)
}

/// Runs the paper's identification on the heating plant with the given parameters.
pub fn identify_heating_plant(plant: thermal_physics::PlantParameters) -> Result<Identification, String> {
    let setting = Setting::paper(plant);
    let experiments = Experiments::generate(&setting).map_err(|e| format!("heating plant: {e}"))?;
    identify(&setting, &experiments).map_err(|e| e.to_string())
}

fn padded(x: &[f64], length: usize) -> Vec<f64> {
    x.iter().copied().chain(std::iter::repeat(0.0)).take(length.max(x.len())).collect()
}

/// The NARMAX plant's parameter file: the better of local and global learning.
pub fn narmax_config(identification: &Identification, root: &std::path::Path) -> Result<NarmaxConfig, String> {
    let path = root.join(PAPER_NARMAX);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let paper = fmu_runtime::parse_config::<thermo_models::NarmaxPlant>(&text, PAPER_NARMAX)?;
    let (method, locals, validity) = identification.best_local_models().map_err(|e| e.to_string())?;
    let longest = |f: fn(&LocalModelConfig) -> usize| paper.models.iter().map(f).max().unwrap_or(0);
    let (na, nbu, nbv) = (longest(|m| m.a.len()), longest(|m| m.b_u.len()), longest(|m| m.b_v.len()));
    let [sigma_u, sigma_v] = validity.sigma;
    let o = identification.orders;
    Ok(NarmaxConfig {
        source: format!(
            "Identified on the heating plant (resources of HeatingPlant.fmu, 0.005 V sensor noise) by `cargo xtask identify`: \
             four local ARMAX models (na = {}, nb = {:?}, nk = {:?}, nc = {}) by {method}, sigma_u = {sigma_u:.3}, sigma_v = {sigma_v:.3} \
             chosen on the selection experiment; validation NRMSE {:.4} (single ARMAX: {:.4}).",
            o.na, o.nb, o.nk, o.nc,
            if method == "global learning" { identification.global_learning_errors.nrmse } else { identification.local_learning_errors.nrmse },
            identification.single_errors.nrmse,
        ),
        y_offset: identification.y_offset,
        sigma_u,
        sigma_v,
        models: locals
            .iter()
            .zip(&identification.centres)
            .enumerate()
            .map(|(i, (model, centre)): (usize, (&Armax, &[f64; 2]))| LocalModelConfig {
                name: format!("M{}", i + 1),
                u_c: centre[0],
                v_c: centre[1],
                a: padded(&model.a, na),
                b_u: padded(&model.b[0], nbu),
                b_v: padded(&model.b[1], nbv),
                intercept: model.intercept,
            })
            .collect(),
    })
}

/// The identified single model as an ARMAX plant parameter file. Its intercept `c`
/// becomes part of the offset: `A(q)(y - y0) = B u + c` is `A(q)(y - y0 - c / A(1)) = B u`.
pub fn single_config(identification: &Identification) -> ArmaxConfig {
    let model = &identification.single.model;
    let a_at_one = 1.0 + model.a.iter().sum::<f64>();
    let o = identification.orders;
    ArmaxConfig {
        source: format!(
            "Identified on the heating plant by `cargo xtask identify` from the full-range experiment (na = {}, nb = {:?}, nk = {:?}, nc = {}, \
             extended least squares); validation NRMSE {:.4}, fit {:.1} %. y_offset includes the intercept divided by A(1).",
            o.na, o.nb, o.nk, o.nc, identification.single_errors.nrmse, identification.single_errors.fit_percent,
        ),
        y_offset: identification.y_offset + model.intercept / a_at_one,
        a: model.a.clone(),
        b_u: model.b[0].clone(),
        b_v: model.b[1].clone(),
    }
}

/// The operating point the single PID is tuned at: mid-range heater, nominal fan.
pub const NOMINAL: [f64; 2] = [1.0, 4.0];

fn tuned_local(name: String, centre: [f64; 2], tuned: &Tuned) -> LocalControllerConfig {
    let filter = PidFilter::from_gains(tuned.kp, tuned.ki, tuned.kd, StepSpec::HEATER.sample_time);
    LocalControllerConfig { name, u_c: centre[0], v_c: centre[1], a: filter.a, b: filter.b }
}

fn describe_tuning(tuned: &Tuned) -> String {
    let m = tuned.measures;
    format!(
        "Kp = {:.4}, Ki = {:.4} 1/s, Kd = {:.4} s (overshoot {:.1} %, settling {:.1} s on the model)",
        tuned.kp, tuned.ki, tuned.kd, m.overshoot_percent, m.settling_time
    )
}

/// The single PID, tuned on the identified single ARMAX model at [`NOMINAL`].
pub fn pid_config(identification: &Identification) -> ControllerConfig {
    let spec = StepSpec::HEATER;
    let tuned = tune_pid(&identification.single.model, NOMINAL, &spec);
    ControllerConfig {
        source: format!(
            "Tuned by `cargo xtask package` on the single ARMAX model identified on the heating plant, at u = {}, v = {} V: \
             Nelder-Mead on the IAE of a {} V setpoint step under {} % overshoot and {} s settling bounds (fmu/design). {}.",
            NOMINAL[0], NOMINAL[1], spec.step, spec.max_overshoot_percent, spec.max_settling_time, describe_tuning(&tuned)
        ),
        u_min: spec.limits[0],
        u_max: spec.limits[1],
        u_start: 0.0,
        sigma_u: 0.0,
        sigma_v: 0.0,
        controllers: vec![tuned_local("PID".to_owned(), NOMINAL, &tuned)],
    }
}

/// The multiple-model controller: one PID tuned on each local model of local learning at
/// its regime's centre (each a linearisation of the plant in its regime, which is what a
/// local design needs; the local models of global learning fit well only together, in the
/// blend), blended with the widths of the shipped NARMAX set. Local learning's own widths
/// are narrow along v, and a controller that switches abruptly between local gains that
/// differ several times, scheduled on its own last output, cycles on the plant.
pub fn multiple_controller_config(identification: &Identification) -> Result<ControllerConfig, String> {
    let spec = StepSpec::HEATER;
    let locals: Vec<multimodel::Armax> = identification.local.iter().map(|f| f.model.clone()).collect();
    if let Some(i) = locals.iter().position(|m| m.unstable_pole().is_some()) {
        return Err(format!("local model {} of local learning is unstable: no controller can be tuned on it", i + 1));
    }
    let validity = identification.global_validity();
    let tuned: Vec<Tuned> = locals.iter().zip(&validity.centres).map(|(model, &centre)| tune_pid(model, centre, &spec)).collect();
    let details: Vec<String> = tuned.iter().enumerate().map(|(i, t)| format!("D{}: {}", i + 1, describe_tuning(t))).collect();
    Ok(ControllerConfig {
        source: format!(
            "Tuned by `cargo xtask package` on each local model of local learning at its regime's centre, \
             blended with the widths of the NARMAX plant's set, as the single PID: {}.",
            details.join("; ")
        ),
        u_min: spec.limits[0],
        u_max: spec.limits[1],
        u_start: 0.0,
        sigma_u: validity.sigma[0],
        sigma_v: validity.sigma[1],
        controllers: tuned.iter().zip(&validity.centres).enumerate().map(|(i, (t, &c))| tuned_local(format!("D{}", i + 1), c, t)).collect(),
    })
}
