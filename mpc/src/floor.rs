//! Where the prediction model can be trusted along the heater axis. An identified blend
//! extrapolates below the heater voltages its experiments visited, and may there claim
//! that less heating warms the air (the shipped set's rest output at `u = 0` lies above
//! its output at 0.2 V). A controller that believes it chatters between the two sides of
//! that false minimum, so the MPC's lower bound is put where the model's rest output
//! starts to rise with the heater voltage at every fan voltage. Rising is not enough:
//! the heater's power goes as u^2, so a plant's gain vanishes at 0 V, and a blend can rise
//! there by a hair. Linearised there, the program's sensitivity to the heater is about
//! zero and changes with the plan; the MPC then chatters from sample to sample (0.01 to
//! 0.09 V, 2.4 V of total variation within 10 s, on a commissioned rig with the floor at
//! 0). Every step above the floor rises by at least [`MIN_RISE_SHARE`] of the largest.

use multimodel::{equilibrium, Armax, Validity};

/// The grid of heater voltages searched (V).
pub const GRID: f64 = 0.05;

/// The least rise of the rest output over one step of the grid above the floor, as a share
/// of the largest rise at that fan voltage. On a plant whose rest output goes as u^2 from
/// 0 to 2 V the floor is then 0.15 V, where the heater gives 0.6 % of its largest power.
pub const MIN_RISE_SHARE: f64 = 0.05;

/// One grid step past the smallest voltage of the grid from 0 to `u_max` above which the
/// blend's rest output rises with every step of the grid by at least [`MIN_RISE_SHARE`]
/// of its largest rise, at each fan voltage of `fans`;
/// `None` when there is none below `u_max` (or the blend has no rest somewhere).
pub fn rising_floor(
    locals: &[Armax],
    validity: &Validity,
    u_max: f64,
    fans: &[f64],
) -> Option<f64> {
    let points = (u_max / GRID + 1e-9).floor() as usize;
    let mut floor = 0usize;
    for &v in fans {
        let rest: Vec<f64> = (0..=points)
            .map(|i| equilibrium(locals, validity, [i as f64 * GRID, v]))
            .collect::<Option<_>>()?;
        let largest = rest
            .windows(2)
            .map(|pair| pair[1] - pair[0])
            .fold(0.0, f64::max);
        let last_fall = rest
            .windows(2)
            .rposition(|pair| pair[1] - pair[0] <= MIN_RISE_SHARE * largest);
        if let Some(i) = last_fall {
            floor = floor.max(i + 1);
        }
    }
    let floor = if floor == 0 { 0 } else { floor + 1 };
    (floor < points).then(|| floor as f64 * GRID)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One first-order model y(k) = 0.5 y(k-1) + b u(k-1): it rests at y = 2 b u.
    fn model(b: f64) -> Armax {
        Armax {
            a: vec![-0.5],
            b: vec![vec![0.0, b], vec![0.0]],
            intercept: 0.0,
        }
    }

    /// Models of gains `b` at the heater centres `u`, `sigma_u` wide (v ignored by a huge
    /// sigma_v): their floor.
    fn floor_of(b: [f64; 2], u: [f64; 2], sigma_u: f64) -> Option<f64> {
        let validity = Validity {
            centres: vec![[u[0], 4.0], [u[1], 4.0]],
            sigma: [sigma_u, 1e9],
        };
        rising_floor(&[model(b[0]), model(b[1])], &validity, 2.0, &[3.0, 5.0])
    }

    /// The oracle on a closed form of the rest output: one grid step past the last step of
    /// 0 to 2 V on which it rises by at most 5 % of its largest rise.
    fn expected_floor(rest: impl Fn(f64) -> f64) -> f64 {
        let grid: Vec<f64> = (0..=40).map(|i| i as f64 * GRID).collect();
        let rises: Vec<f64> = grid.windows(2).map(|p| rest(p[1]) - rest(p[0])).collect();
        let largest = rises.iter().copied().fold(0.0, f64::max);
        rises
            .iter()
            .rposition(|&r| r <= 0.05 * largest)
            .map_or(0.0, |i| grid[i + 2])
    }

    #[test]
    fn the_floor_is_past_the_last_fall_of_the_rest_output() {
        // Two models, centres u = 0 and u = 1, with gains of opposite sign, blend into a
        // rest output that falls from u = 0 and rises beyond its minimum. By hand with
        // b = -1 at the first centre, +1 at the second, sigma_u 0.3: the rest is
        // 2 (w_2(u) - w_1(u)) u, w_2 = 1 / (1 + exp((0.5 - u) / 0.09)), which falls until
        // about u = 0.30 and then rises: the floor is past that.
        let floor = floor_of([-1.0, 1.0], [0.0, 1.0], 0.3).unwrap();
        let expected = expected_floor(|u| 2.0 * (2.0 / (1.0 + ((0.5 - u) / 0.09).exp()) - 1.0) * u);
        assert!(
            (floor - expected).abs() < 1e-12 && (0.25..0.45).contains(&floor),
            "{floor} against {expected}"
        );
        // A model whose rest rises everywhere alike has its floor at 0.
        assert_eq!(floor_of([1.0, 1.0], [0.0, 1.0], 1.0), Some(0.0));
    }

    #[test]
    fn a_rest_output_that_rises_by_a_hair_near_zero_is_below_the_floor() {
        // b = 0 at the centre u = 0 and b = 1 at u = 4, sigma_u 1: the rest is 2 w_2(u) u
        // with w_2 = 1 / (1 + exp(4 (2 - u))), rising everywhere (so the floor of a rest
        // that merely rises is 0), by 4e-5 over the first step and 0.244 over the last. By
        // the closed form, the last step rising by at most 5 % of that is the one from 1.00
        // to 1.05 V (0.0100, the next 0.0126): the floor is 1.1 V.
        let floor = floor_of([0.0, 1.0], [0.0, 4.0], 1.0).unwrap();
        let expected = expected_floor(|u| 2.0 * u / (1.0 + (4.0 * (2.0 - u)).exp()));
        assert!(
            (floor - expected).abs() < 1e-12 && (floor - 1.1).abs() < 1e-12,
            "{floor} against {expected}"
        );
    }
}
