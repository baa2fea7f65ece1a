//! The quadratic program of one sample: `minimise 1/2 x' P x + q' x` over the block
//! values `x`, subject to `lower <= x_j <= upper` and, optionally, a rate limit on every
//! move `|x_j - x_(j-1)| <= rate` (with `x_(-1)` the voltage applied last).
//!
//! When the unconstrained minimiser `-P^-1 q` (a Cholesky solve) already satisfies every
//! constraint it is the solution, exactly, and no iteration is spent. Otherwise Clarabel
//! solves it (and its answer is clamped into the bounds, which an interior point meets only
//! to its tolerance, about 1e-8): a maintained, pure-Rust interior-point solver (no C toolchain, so the FMU
//! cross-builds as it is; deterministic, no threads), already the judge's LP solver. An
//! interior-point method gains little from a warm start and Clarabel offers none; the
//! warm start that matters here is the linearisation's (the last plan, shifted).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

/// One sample's quadratic program.
#[derive(Debug, Clone, PartialEq)]
pub struct Qp {
    pub p: DMatrix<f64>,
    pub q: DVector<f64>,
    pub bounds: [f64; 2],
    /// The largest move between consecutive blocks, if any.
    pub rate: Option<f64>,
    /// The value before the first block.
    pub previous: f64,
}

/// A solution and how many interior-point iterations it took (0: the unconstrained one).
#[derive(Debug, Clone, PartialEq)]
pub struct QpSolution {
    pub x: DVector<f64>,
    pub iterations: u32,
}

/// Why no solution came.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QpError {
    #[error("the cost's Hessian is not positive definite (or not finite)")]
    NotConvex,
    #[error("an input of the sample is not a finite number")]
    NotFinite,
    #[error("the solver stopped with status {status} after {iterations} iterations")]
    Solver { status: String, iterations: u32 },
}

/// Constraints are met when violated by no more than this (V).
const FEASIBILITY: f64 = 1e-12;

impl Qp {
    /// Whether `x` meets every constraint.
    pub fn feasible(&self, x: &DVector<f64>) -> bool {
        let [lower, upper] = self.bounds;
        let within = x
            .iter()
            .all(|&x| x >= lower - FEASIBILITY && x <= upper + FEASIBILITY);
        let moves = |rate: f64| {
            std::iter::once(self.previous)
                .chain(x.iter().copied())
                .zip(x.iter())
                .all(|(before, after)| (after - before).abs() <= rate + FEASIBILITY)
        };
        within && self.rate.is_none_or(moves)
    }

    /// The solution, with at most `max_iterations` interior-point iterations.
    pub fn solve(&self, max_iterations: u32) -> Result<QpSolution, QpError> {
        if !self.p.iter().chain(self.q.iter()).all(|x| x.is_finite()) {
            return Err(QpError::NotConvex);
        }
        let cholesky = self.p.clone().cholesky().ok_or(QpError::NotConvex)?;
        let unconstrained = -cholesky.solve(&self.q);
        if self.feasible(&unconstrained) {
            return Ok(QpSolution {
                x: unconstrained,
                iterations: 0,
            });
        }
        self.interior_point(max_iterations)
    }

    fn interior_point(&self, max_iterations: u32) -> Result<QpSolution, QpError> {
        let n = self.q.len();
        let (mut rows, mut cols, mut vals, mut b) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut row = |entries: &[(usize, f64)], bound: f64| {
            for &(col, value) in entries {
                rows.push(b.len());
                cols.push(col);
                vals.push(value);
            }
            b.push(bound);
        };
        let [lower, upper] = self.bounds;
        for j in 0..n {
            row(&[(j, 1.0)], upper);
            row(&[(j, -1.0)], -lower);
        }
        if let Some(rate) = self.rate {
            row(&[(0, 1.0)], rate + self.previous);
            row(&[(0, -1.0)], rate - self.previous);
            for j in 1..n {
                row(&[(j, 1.0), (j - 1, -1.0)], rate);
                row(&[(j, -1.0), (j - 1, 1.0)], rate);
            }
        }
        let constraints = CscMatrix::new_from_triplets(b.len(), n, rows, cols, vals);
        let upper_triangle: Vec<(usize, usize)> =
            (0..n).flat_map(|j| (0..=j).map(move |i| (i, j))).collect();
        let hessian = CscMatrix::new_from_triplets(
            n,
            n,
            upper_triangle.iter().map(|&(i, _)| i).collect(),
            upper_triangle.iter().map(|&(_, j)| j).collect(),
            upper_triangle
                .iter()
                .map(|&(i, j)| self.p[(i, j)])
                .collect(),
        );
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(max_iterations)
            .build()
            .expect("these settings are valid");
        let cones = [SupportedConeT::NonnegativeConeT(b.len())];
        let q: Vec<f64> = self.q.iter().copied().collect();
        let mut solver = DefaultSolver::new(&hessian, &q, &constraints, &b, &cones, settings)
            .map_err(|e| QpError::Solver {
                status: e.to_string(),
                iterations: 0,
            })?;
        solver.solve();
        let solution = &solver.solution;
        match solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = DVector::from_iterator(n, solution.x.iter().map(|x| x.clamp(lower, upper)));
                Ok(QpSolution {
                    x,
                    iterations: solution.iterations,
                })
            }
            status => Err(QpError::Solver {
                status: format!("{status:?}"),
                iterations: solution.iterations,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn qp(p: &[f64], q: &[f64], bounds: [f64; 2], rate: Option<f64>) -> Qp {
        let n = q.len();
        Qp {
            p: DMatrix::from_row_slice(n, n, p),
            q: DVector::from_row_slice(q),
            bounds,
            rate,
            previous: 0.0,
        }
    }

    #[test]
    fn inside_the_bounds_the_unconstrained_minimiser_is_exact() {
        // P = [[2, 1], [1, 2]], q = [-3, -3]: x = P^-1 [3, 3] = [1, 1], by hand.
        let s = qp(&[2.0, 1.0, 1.0, 2.0], &[-3.0, -3.0], [0.0, 5.0], None)
            .solve(50)
            .unwrap();
        assert_eq!(s.iterations, 0);
        assert!((s.x[0] - 1.0).abs() < 1e-15 && (s.x[1] - 1.0).abs() < 1e-15);
    }

    #[test]
    fn an_active_bound_is_met_and_the_rest_is_optimal() {
        // P = 2 I, q = [-6, -2]: unconstrained [3, 1]; with x <= 2 the separable cost puts
        // x = [2, 1] (each coordinate its own parabola, clipped).
        let s = qp(&[2.0, 0.0, 0.0, 2.0], &[-6.0, -2.0], [0.0, 2.0], None)
            .solve(50)
            .unwrap();
        assert!(s.iterations > 0);
        assert!(
            (s.x[0] - 2.0).abs() < 1e-7 && (s.x[1] - 1.0).abs() < 1e-7,
            "{:?}",
            s.x
        );
    }

    #[test]
    fn a_rate_limit_holds_every_move() {
        // Minimise (x0 - 3)^2 + (x1 - 3)^2 from previous 0 with moves of at most 1:
        // the best is x = [1, 2] (each as close to 3 as the chain of moves allows).
        let s = qp(&[2.0, 0.0, 0.0, 2.0], &[-6.0, -6.0], [0.0, 10.0], Some(1.0))
            .solve(50)
            .unwrap();
        assert!(
            (s.x[0] - 1.0).abs() < 1e-7 && (s.x[1] - 2.0).abs() < 1e-7,
            "{:?}",
            s.x
        );
    }

    #[test]
    fn too_few_iterations_and_a_hessian_that_is_not_convex_are_errors() {
        let limited = qp(&[2.0, 0.0, 0.0, 2.0], &[-6.0, -2.0], [0.0, 2.0], None).solve(1);
        assert!(
            matches!(limited, Err(QpError::Solver { ref status, iterations: 1 }) if status == "MaxIterations"),
            "{limited:?}"
        );
        assert_eq!(
            qp(&[1.0, 2.0, 2.0, 1.0], &[0.0, 0.0], [0.0, 1.0], None).solve(50),
            Err(QpError::NotConvex)
        );
        assert_eq!(
            qp(&[f64::NAN, 0.0, 0.0, 1.0], &[0.0, 0.0], [0.0, 1.0], None).solve(50),
            Err(QpError::NotConvex)
        );
    }
}
