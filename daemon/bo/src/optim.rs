//! A thin wrapper around argmin's L-BFGS for unconstrained minimisation of a closure that returns
//! the cost and its gradient together (bounds are handled by the callers' transforms).

use std::cell::RefCell;

use argmin::core::{CostFunction, Error, Executor, Gradient, State};
use argmin::solver::linesearch::MoreThuenteLineSearch;
use argmin::solver::quasinewton::LBFGS;
use nalgebra::DVector;

/// Memory of the L-BFGS Hessian approximation (the field notes' recommendation).
const LBFGS_MEMORY: usize = 7;

/// The last evaluation: point, cost, gradient.
type Evaluation = (DVector<f64>, f64, DVector<f64>);

/// Cost with gradient, computed together and cached because argmin asks for them separately at
/// the same point.
struct Problem<F> {
    f: F,
    cache: RefCell<Option<Evaluation>>,
}

impl<F: Fn(&DVector<f64>) -> (f64, DVector<f64>)> Problem<F> {
    fn eval(&self, x: &DVector<f64>) -> (f64, DVector<f64>) {
        if let Some((cx, c, g)) = self.cache.borrow().as_ref()
            && cx == x
        {
            return (*c, g.clone());
        }
        let (c, g) = (self.f)(x);
        // Non-finite values would derail the line search: report a wall instead.
        let (c, g) = if c.is_finite() && g.iter().all(|v| v.is_finite()) {
            (c, g)
        } else {
            (1e30, DVector::zeros(x.len()))
        };
        *self.cache.borrow_mut() = Some((x.clone(), c, g.clone()));
        (c, g)
    }
}

impl<F: Fn(&DVector<f64>) -> (f64, DVector<f64>)> CostFunction for Problem<F> {
    type Param = DVector<f64>;
    type Output = f64;
    fn cost(&self, x: &Self::Param) -> Result<f64, Error> {
        Ok(self.eval(x).0)
    }
}

impl<F: Fn(&DVector<f64>) -> (f64, DVector<f64>)> Gradient for Problem<F> {
    type Param = DVector<f64>;
    type Gradient = DVector<f64>;
    fn gradient(&self, x: &Self::Param) -> Result<DVector<f64>, Error> {
        Ok(self.eval(x).1)
    }
}

/// Stopping tolerances of one L-BFGS run, in the units of the cost.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Tolerances {
    /// Stop when the gradient norm falls below this.
    pub grad: f64,
    /// Stop when the cost changes by less than this between iterations.
    pub cost: f64,
}

/// For costs of order 1 to 100 (negative log likelihoods, the MAP objective): changes below
/// 1e-7 are far below what moves a decision.
pub(crate) const LIKELIHOOD_TOLERANCES: Tolerances = Tolerances {
    grad: 1e-6,
    cost: 1e-7,
};

/// For EI, whose values can be 1e-6 and less: tight.
pub(crate) const ACQUISITION_TOLERANCES: Tolerances = Tolerances {
    grad: 1e-12,
    cost: 1e-15,
};

/// Minimises `f` from `x0` with L-BFGS (More-Thuente line search, memory 7) for at most
/// `max_iters` iterations. Returns the best point found and its cost; if the solver fails (for
/// instance a line search that finds no descent from a stationary start), the start point.
pub(crate) fn minimise<F>(
    f: F,
    x0: DVector<f64>,
    max_iters: u64,
    tol: Tolerances,
) -> (DVector<f64>, f64)
where
    F: Fn(&DVector<f64>) -> (f64, DVector<f64>),
{
    let problem = Problem {
        f,
        cache: RefCell::new(None),
    };
    let (c0, g0) = problem.eval(&x0);
    if g0.iter().all(|v| *v == 0.0) || max_iters == 0 {
        return (x0, c0);
    }
    let solver = LBFGS::new(MoreThuenteLineSearch::new(), LBFGS_MEMORY);
    let solver = match solver
        .with_tolerance_grad(tol.grad)
        .and_then(|s| s.with_tolerance_cost(tol.cost))
    {
        Ok(s) => s,
        Err(_) => return (x0, c0),
    };
    let run = Executor::new(problem, solver)
        .configure(|s| s.param(x0.clone()).max_iters(max_iters))
        .run();
    match run {
        Ok(res) => {
            let best_cost = res.state().get_best_cost();
            match res.state().get_best_param() {
                Some(p) if best_cost.is_finite() && best_cost <= c0 => (p.clone(), best_cost),
                _ => (x0, c0),
            }
        }
        Err(_) => (x0, c0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimises_a_shifted_quadratic() {
        let f = |x: &DVector<f64>| {
            let d = x - DVector::from_vec(vec![1.0, -2.0]);
            (d.dot(&d), 2.0 * d)
        };
        let (x, c) = minimise(f, DVector::zeros(2), 100, ACQUISITION_TOLERANCES);
        assert!(c < 1e-12, "cost {c}");
        assert!((x[0] - 1.0).abs() < 1e-6 && (x[1] + 2.0).abs() < 1e-6);
    }

    #[test]
    fn returns_the_start_at_a_stationary_point() {
        let f = |x: &DVector<f64>| (x.dot(x), 2.0 * x);
        let (x, c) = minimise(f, DVector::zeros(3), 100, ACQUISITION_TOLERANCES);
        assert_eq!(c, 0.0);
        assert_eq!(x, DVector::zeros(3));
    }
}
