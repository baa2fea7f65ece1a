//! The real-time loop in the Rust master, at ten times the wall clock, with each controller
//! it runs: it tracks the setpoint as the same loop with HeatingPlant.fmu does (within the
//! card's 12-bit quantisation), and its wall time is the simulated time divided by the factor.

use closed_loop::{Loop, Scenario, CASES, PAPER};
use real_time_loop::{Card, RealTimeLoop, CONTROLLERS};

/// One LSB of the sensor's 0..10 V range.
const LSB: f64 = 10.0 / 4095.0;

#[test]
fn the_real_time_loop_tracks_like_the_heating_plant_loop_and_keeps_time() {
    let dist = master::dist();
    // 60 s of Fig. 10: the first setpoint step and the first fan pulse, in 6 s.
    let scenario = Scenario {
        steps: 600,
        ..PAPER
    };
    let factor = 10.0;
    // Overruns are not what this test is about: a loaded machine must not end the run.
    let max_lateness = 1.0;
    for controller in &CONTROLLERS {
        let record = RealTimeLoop::load(&dist, controller)
            .unwrap()
            .run(
                &scenario,
                factor,
                max_lateness,
                &Card::default(),
                |_| Ok(()),
            )
            .unwrap();
        let pacing = record.pacing(factor, max_lateness);
        assert!(
            (pacing.wall - pacing.expected_wall).abs() < 0.03 * pacing.expected_wall,
            "{}: {pacing:?}",
            controller.name
        );
        let case = CASES
            .iter()
            .find(|c| c.controller == controller.name && c.parameter_file.is_none())
            .unwrap();
        let reference = Loop::load(&dist, "HeatingPlant", case)
            .unwrap()
            .run(&scenario)
            .unwrap();
        let worst = record
            .y
            .iter()
            .zip(&reference.y)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // The bridge quantises y and u (12 bits) and measures v one sample late at the pulse edges.
        assert!(
            worst < 4.0 * LSB,
            "{}: y differs from the HeatingPlant loop by {worst} V",
            controller.name
        );
        let reference_iae = reference
            .r
            .iter()
            .zip(&reference.y)
            .map(|(r, y)| (r - y).abs())
            .sum::<f64>()
            * 0.1;
        assert!(
            (record.iae() - reference_iae).abs() < 0.02 * reference_iae,
            "{}: IAE {} against {reference_iae}",
            controller.name,
            record.iae()
        );
    }
}
