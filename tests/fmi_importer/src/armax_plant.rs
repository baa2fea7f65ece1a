//! The packaged ArmaxPlant FMU loaded and stepped by the `fmi` crate, its state saved and restored.

use fmi::fmi2::import::Fmi2Import;
use fmi::fmi2::instance::{CoSimulation, Common};
use fmi::traits::FmiStatus;
use master::fmu_file;

#[test]
fn the_fmi_crate_loads_and_steps_the_armax_plant() {
    let import: Fmi2Import =
        fmi::import::from_path(fmu_file("ArmaxPlant")).expect("fmi crate reads the FMU");
    let mut instance = import
        .instantiate_cs("fmi-crate", false, true)
        .expect("instantiates");
    instance.setup_experiment(None, 0.0, None).unwrap();
    instance.enter_initialization_mode().unwrap();
    // Value references: u = 0, v = 1, y = 2, T = 3 (Real); start_in_equilibrium = 0 (Boolean).
    instance.set_boolean(&[0], &[0]).unwrap();
    instance.exit_initialization_mode().unwrap();

    // Zero history (as if u = v = 0 before t = 0), then u(k) = 1 V and v(k) = 3 V for k >= 0:
    //   y'(0) = 0
    //   y'(1) = b_u1 u + b_v1 v = -0.000616 - 0.0048629 * 3 = -0.0152047
    //   y'(2) = 1.7722 y'(1) + (b_u1 + b_u2) + (b_v1 + b_v2) * 3
    //         = 1.7722 * -0.0152047 + 0.000829 + (-0.0000079) * 3 = -0.02614...
    // and y = 1.0 (offset) + y', T = 20 y.
    let y1 = -0.000616 - 0.0048629 * 3.0;
    let y2 = 1.7722 * y1 + (-0.000616 + 0.001445) + (-0.0048629 + 0.004855) * 3.0;
    let expected = [1.0, 1.0 + y1, 1.0 + y2];
    let mut t = 0.0;
    for (k, want) in expected.iter().enumerate() {
        instance.set_real(&[0, 1], &[1.0, 3.0]).unwrap();
        let mut out = [0.0; 2];
        instance.get_real(&[2, 3], &mut out).unwrap();
        assert!(
            (out[0] - want).abs() < 1e-12,
            "sample {k}: y = {}, expected {want}",
            out[0]
        );
        assert!(
            (out[1] - 20.0 * want).abs() < 1e-11,
            "sample {k}: T = {}",
            out[1]
        );
        instance.do_step(t, 0.1, true).unwrap();
        t += 0.1;
    }
    instance.terminate().unwrap();
}

#[test]
fn the_fmi_crate_saves_and_restores_state() {
    let import: Fmi2Import = fmi::import::from_path(fmu_file("ArmaxPlant")).unwrap();
    let mut instance = import
        .instantiate_cs("fmi-crate-state", false, true)
        .unwrap();
    instance.setup_experiment(None, 0.0, None).unwrap();
    instance.enter_initialization_mode().unwrap();
    instance.exit_initialization_mode().unwrap();
    let mut t = 0.0;
    let step = |instance: &mut fmi::fmi2::instance::InstanceCS, u: f64, t: &mut f64| {
        instance.set_real(&[0], &[u]).unwrap();
        instance.do_step(*t, 0.1, true).unwrap();
        *t += 0.1;
        let mut y = [0.0];
        instance.get_real(&[2], &mut y).unwrap();
        y[0]
    };
    for k in 0..20 {
        step(&mut instance, 0.1 * k as f64 % 2.0, &mut t);
    }
    let saved = instance.get_fmu_state().unwrap();
    let bytes = instance.serialize_fmu_state(&saved).unwrap();
    let t_saved = t;
    let first: Vec<f64> = (0..20)
        .map(|k| step(&mut instance, 1.5 - 0.05 * k as f64, &mut t))
        .collect();
    let restored = instance.deserialize_fmu_state(&bytes).unwrap();
    instance.set_fmu_state(&restored).ok().unwrap();
    t = t_saved;
    let again: Vec<f64> = (0..20)
        .map(|k| step(&mut instance, 1.5 - 0.05 * k as f64, &mut t))
        .collect();
    assert_eq!(first, again);
}
