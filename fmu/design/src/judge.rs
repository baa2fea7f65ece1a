//! The judge of control quality: a controller's setpoint steps measured against what the
//! plant allows ([`bound`](crate::bound)) and against the textbook first tuning
//! ([`simc`](crate::simc)), step by step.
//!
//! Its scenario ([`scenario`]): the fan held at one voltage, the loop at rest at the first
//! of [`FRACTIONS`] of the plant's range there (its output at rest from `u = 0` to `u_max`),
//! then a step to each next, held [`HOLD`] s. Each step is measured over its hold
//! ([`window_measures`]): 2 % settling time, overshoot, IAE, and the total variation of
//! `u` counting the move into the step; [`Row`]s of such measures are set beside each
//! step's bound and the SIMC PI's row of the same condition in [`markdown`].

use std::fmt::Write as _;

use crate::bound::{
    bang_then_hold, least_iae, minimum_time, Bound, BoundError, PowerLinear, StepTask,
};
use crate::loop_tuning::LoopPlant;
use crate::scenario::{Scenario, WindowMeasures};

/// The setpoints of the judge's scenario, as fractions of the plant's range.
pub const FRACTIONS: [f64; 5] = [0.3, 0.7, 0.45, 0.85, 0.2];

/// How long each setpoint holds (s).
pub const HOLD: f64 = 150.0;

/// At rest at the first setpoint before the first step (s).
pub const LEAD_IN: f64 = 10.0;

/// The fan voltage the judge holds unless told another (V).
pub const FAN: f64 = 3.8;

/// The judge's scenario at fan voltage `v` over the plant's `range` of outputs (V).
pub fn scenario([low, high]: [f64; 2], v: f64, sample_time: f64) -> Scenario {
    let at = |seconds: f64| (seconds / sample_time).round() as usize;
    let setpoints: Vec<(usize, f64)> = FRACTIONS
        .iter()
        .enumerate()
        .map(|(i, f)| {
            (
                if i == 0 {
                    0
                } else {
                    at(LEAD_IN + (i - 1) as f64 * HOLD)
                },
                low + f * (high - low),
            )
        })
        .collect();
    Scenario {
        samples: at(LEAD_IN + (FRACTIONS.len() - 1) as f64 * HOLD),
        setpoints,
        fan_nominal: v,
        pulses: vec![],
    }
}

/// The bounds of one step: the best bang-then-hold input, given a model linear in the
/// heating input the exact minimum time, and the least IAE any input allows.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepBound {
    pub r0: f64,
    pub r1: f64,
    pub bang_then_hold: Bound,
    pub minimum: Option<Bound>,
    /// Why the linear program gave no minimum, when it failed (bang-then-hold stands alone).
    pub minimum_failure: Option<String>,
    pub least_iae: f64,
}

impl StepBound {
    /// The tighter of the two (s).
    pub fn settling_time(&self) -> f64 {
        self.best().measures.settling_time
    }

    /// The input of the tighter of the two.
    pub fn best(&self) -> &Bound {
        match &self.minimum {
            Some(m) if m.measures.settling_time <= self.bang_then_hold.measures.settling_time => m,
            _ => &self.bang_then_hold,
        }
    }
}

/// The bounds of every step of `scenario` (no fan pulses) on the plant `start` gives.
pub fn bounds<P: LoopPlant>(
    start: &dyn Fn(f64, f64) -> P,
    scenario: &Scenario,
    u_max: f64,
    model: Option<&PowerLinear>,
    sample_time: f64,
) -> Result<Vec<StepBound>, BoundError> {
    scenario
        .windows()
        .into_iter()
        .map(|([from, to], [r0, r1])| {
            let task = StepTask {
                r0,
                r1,
                v: scenario.fan(from),
                u_max,
                samples: to - from,
                sample_time,
            };
            let bang = bang_then_hold(start, &task)?;
            let (minimum, minimum_failure) =
                match model.map(|m| minimum_time(start, m, &task, &bang)) {
                    Some(Ok(minimum)) => (Some(minimum), None),
                    Some(Err(failure)) => (None, Some(failure.to_string())),
                    None => (None, None),
                };
            Ok(StepBound {
                r0,
                r1,
                bang_then_hold: bang,
                minimum,
                minimum_failure,
                least_iae: least_iae(start, &task)?,
            })
        })
        .collect()
}

/// One controller's run under one condition (nominal, sensor noise, A/D resolution).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Row {
    pub controller: String,
    pub condition: String,
    pub windows: Vec<WindowMeasures>,
}

/// The name of the SIMC PI's rows, which the others are compared with.
pub const SIMC: &str = "SIMC PI";

fn list(values: impl Iterator<Item = f64>, decimals: usize) -> String {
    values
        .map(|v| {
            if v.is_finite() {
                format!("{v:.decimals$}")
            } else {
                "-".to_owned()
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The judge's tables in Markdown: the bounds of each step (and the least IAE), then per condition each
/// controller's measures step by step, with the ratios of its settling times to the bound
/// and of its IAE and total variation to the SIMC PI's of the same condition.
pub fn markdown(bounds: &[StepBound], rows: &[Row]) -> String {
    let mut md = String::from("| bound | 2 % settling (s) | overshoot % | IAE (V s) | total variation of u (V) |\n|---|---|---|---|---|\n");
    let bang: Vec<&Bound> = bounds.iter().map(|b| &b.bang_then_hold).collect();
    let exact: Vec<&Bound> = bounds.iter().filter_map(|b| b.minimum.as_ref()).collect();
    for (name, set) in [
        ("bang then hold", bang),
        ("minimum time (linear program)", exact),
    ] {
        if set.len() == bounds.len() {
            let m = |f: fn(&Bound) -> f64| list(set.iter().map(|b| f(b)), 1);
            let two = |f: fn(&Bound) -> f64| list(set.iter().map(|b| f(b)), 2);
            writeln!(
                md,
                "| {name} | {} | {} | {} | {} |",
                m(|b| b.measures.settling_time),
                m(|b| b.measures.overshoot_percent),
                two(|b| b.measures.iae),
                two(|b| b.variation)
            )
            .unwrap();
        }
    }
    writeln!(
        md,
        "| least IAE any input allows | | | {} | |",
        list(bounds.iter().map(|b| b.least_iae), 2)
    )
    .unwrap();
    for (i, failure) in bounds
        .iter()
        .enumerate()
        .filter_map(|(i, b)| Some((i, b.minimum_failure.as_ref()?)))
    {
        writeln!(
            md,
            "\nThe linear program of step {} failed ({failure}): its bound is bang-then-hold's.",
            i + 1
        )
        .unwrap();
    }
    let mut conditions: Vec<&str> = Vec::new();
    for row in rows {
        if !conditions.contains(&row.condition.as_str()) {
            conditions.push(&row.condition);
        }
    }
    for condition in conditions {
        let simc = rows
            .iter()
            .find(|r| r.condition == condition && r.controller == SIMC);
        writeln!(md, "\n{condition}:\n\n| controller | 2 % settling (s) | / bound | overshoot % | IAE (V s) | / SIMC | total variation of u (V) | / SIMC |\n|---|---|---|---|---|---|---|---|").unwrap();
        for row in rows.iter().filter(|r| r.condition == condition) {
            let w = &row.windows;
            let ratio = |f: fn(&WindowMeasures) -> f64| match simc {
                Some(s) => list(w.iter().zip(&s.windows).map(|(a, b)| f(a) / f(b)), 2),
                None => "-".to_owned(),
            };
            writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                row.controller,
                list(w.iter().map(|m| m.step.settling_time), 1),
                list(
                    w.iter()
                        .zip(bounds)
                        .map(|(m, b)| m.step.settling_time / b.settling_time()),
                    2
                ),
                list(w.iter().map(|m| m.step.overshoot_percent), 1),
                list(w.iter().map(|m| m.step.iae), 2),
                ratio(|m| m.step.iae),
                list(w.iter().map(|m| m.variation), 2),
                ratio(|m| m.variation),
            )
            .unwrap();
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scenario_holds_each_fraction_of_the_range() {
        // Range 1 to 3 V: setpoints 1.6, 2.4, 1.9, 2.7, 1.4 V; steps at 10, 160, 310, 460 s.
        let s = scenario([1.0, 3.0], 3.8, 0.1);
        let expected = [(0, 1.6), (100, 2.4), (1600, 1.9), (3100, 2.7), (4600, 1.4)];
        for ((k, r), (ek, er)) in s.setpoints.iter().zip(expected) {
            assert_eq!(*k, ek);
            assert!((r - er).abs() < 1e-12);
        }
        assert_eq!(s.samples, 6100);
        assert_eq!(s.windows().len(), 4);
        assert!(s.windows().iter().all(|([from, to], _)| to - from == 1500));
        assert_eq!(s.fan(3000), 3.8);
    }
}
