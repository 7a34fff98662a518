//! Levenberg-Marquardt (the `levenberg-marquardt` crate, MINPACK's trust-region method) on
//! the log of the free parameters. The Jacobian's columns are forward differences, one
//! simulation per free parameter, run in parallel; the fit stops when the Gauss-Newton
//! step that remains is within a tenth of a standard error (its predicted reduction of the
//! sum of squares under 1 % of the noise variance estimated from the data), since the
//! data cannot tell points that close apart. Several starts, spread over a space-filling
//! (Halton) design around the scene's values, guard against a local minimum: the scene's
//! start runs first, and the others (in parallel) only when its residuals do not look like
//! the noise alone ([`at_floor`]).

use crate::identify::problem::NP;
use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicBool, Ordering};

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt, TerminationReason};
use nalgebra::{DMatrix, DVector, Dyn, Owned};
use rayon::prelude::*;

use super::problem::{Objective, mae, ssr};

/// Forward-difference step of the Jacobian, in the log of a parameter (0.01 %).
pub const JACOBIAN_STEP: f64 = 1e-4;
/// The fit stops when the remaining Gauss-Newton step's predicted reduction of the sum of
/// squares is under this fraction of the noise variance: the step is within
/// `sqrt(0.01) = 0.1` standard errors.
pub const FLOOR_STEP2: f64 = 0.01;
/// The fit also stops when the last [`STALL_ITERATIONS`] iterations together reduced the
/// sum of squares by less than this fraction of the noise variance: a gain the noise
/// cannot tell from none (a parameter moving along a valley the data do not resolve).
pub const STALL_GAIN: f64 = 0.1;
/// See [`STALL_GAIN`].
pub const STALL_ITERATIONS: usize = 2;
/// The starts after the first lie within this factor either way of the scene's values.
pub const START_SPREAD: f64 = 2.0;
/// Whether residuals `r` look like the noise alone (standard deviation `sigma_n`): their
/// RMS within three standard errors of `sigma` (`sigma (1 + 3 / sqrt(2 n))`) and none
/// beyond the largest of `n` Gaussian samples (`sigma (sqrt(2 ln n) + 1.5)`: a few
/// samples the model misses, such as a transient, fail it). A fit that passes has found
/// the model, and no other start can do better than the noise.
pub fn at_floor(r: &[f64], sigma_n: f64) -> bool {
    let n = r.len() as f64;
    if r.is_empty() || sigma_n.is_nan() || sigma_n <= 0.0 {
        return false;
    }
    let rms = (ssr(r) / n).sqrt();
    let top = r.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    rms <= sigma_n * (1.0 + 3.0 / (2.0 * n).sqrt())
        && top <= sigma_n * ((2.0 * n.ln()).sqrt() + 1.5)
}

/// Why a run stopped.
#[derive(Debug, Clone, PartialEq)]
pub enum Stop {
    /// The remaining step is within a tenth of a standard error (noise floor).
    NoiseFloor,
    /// The last iterations gained less than the noise can resolve.
    Stalled,
    /// The optimiser's own tolerances (relative change of the parameters or of the sum of
    /// squares at machine precision).
    Converged,
    /// The iteration limit was reached first: not converged.
    IterationLimit,
    /// Another start reached the noise floor first.
    Cancelled,
    /// The optimiser stopped on a numerical problem.
    Failed(String),
    /// A signal asked the process to stop: the best point so far, not converged.
    Interrupted,
}

impl Stop {
    /// In words, for the report.
    pub fn describe(&self) -> String {
        match self {
            Stop::NoiseFloor => {
                "converged: the remaining step is within 0.1 standard errors (noise floor)".into()
            }
            Stop::Stalled => format!(
                "converged: the last {STALL_ITERATIONS} iterations gained less than \
                 {STALL_GAIN} noise variances (noise floor)"
            ),
            Stop::Converged => "converged (the optimiser's tolerances)".into(),
            Stop::IterationLimit => {
                "NOT converged: the iteration limit was reached (raise --iters)".into()
            }
            Stop::Cancelled => "stopped: another start reached the noise floor".into(),
            Stop::Failed(why) => format!("stopped: {why}"),
            Stop::Interrupted => {
                "INTERRUPTED by a signal: the best point so far, not converged".into()
            }
        }
    }
}

/// One Levenberg-Marquardt run.
#[derive(Debug, Clone)]
pub struct Run {
    /// Where it started.
    pub start: [f64; NP],
    /// Where it ended.
    pub params: [f64; NP],
    /// Residuals there, N.
    pub residuals: Vec<f64>,
    /// Whether the scene simulates there (if not, `residuals` is a large placeholder).
    pub simulated: bool,
    /// The Jacobian of the residuals there with respect to the log of the free
    /// parameters (one column each, in the order of `free`), N.
    pub jacobian: DMatrix<f64>,
    /// Jacobians computed (iterations).
    pub iterations: usize,
    /// Why it stopped.
    pub stop: Stop,
}

impl Run {
    /// Mean absolute error, N.
    pub fn mae(&self) -> f64 {
        mae(&self.residuals)
    }
}

/// The parameters at `x`, the log of each free parameter relative to `base` (so a start
/// is `x = 0`, and a trust region of 1 is a factor `e` in every parameter alike).
fn full(base: &[f64; NP], free: &[usize], x: &DVector<f64>) -> [f64; NP] {
    let mut p = *base;
    for (k, &i) in free.iter().enumerate() {
        p[i] = base[i] * x[k].exp();
    }
    p
}

/// The Jacobian at `x` by forward differences (backward where the forward point does not
/// simulate), the columns in parallel; `None` when neither does.
pub fn jacobian(
    obj: &Objective,
    base: &[f64; NP],
    free: &[usize],
    x: &DVector<f64>,
    r0: &[f64],
) -> Option<DMatrix<f64>> {
    let cols: Vec<Option<Vec<f64>>> = (0..free.len())
        .into_par_iter()
        .map(|c| {
            [JACOBIAN_STEP, -JACOBIAN_STEP].into_iter().find_map(|h| {
                let mut xh = x.clone();
                xh[c] += h;
                let r = obj.residuals(&full(base, free, &xh))?;
                Some(r.iter().zip(r0).map(|(a, b)| (a - b) / h).collect())
            })
        })
        .collect();
    let cols: Vec<Vec<f64>> = cols.into_iter().collect::<Option<_>>()?;
    Some(DMatrix::from_fn(r0.len(), free.len(), |i, j| cols[j][i]))
}

/// The reduction of the sum of squares the Gauss-Newton step from `r` would give, N^2.
fn predicted_reduction(j: &DMatrix<f64>, r: &[f64]) -> f64 {
    let rv = DVector::from_column_slice(r);
    let svd = j.clone().svd(true, true);
    let tol = 1e-12 * svd.singular_values.max();
    match svd.solve(&rv, tol) {
        Ok(d) => (j * d).norm_squared(),
        Err(_) => f64::INFINITY,
    }
}

/// A point, its residuals, and whether it simulated.
type Evaluated = (DVector<f64>, Vec<f64>, bool);

struct Problem<'a> {
    obj: &'a Objective<'a>,
    free: &'a [usize],
    base: [f64; NP],
    x: DVector<f64>,
    /// Residuals at the last point asked for (the crate asks again at an accepted point).
    last: RefCell<Option<Evaluated>>,
    jac: RefCell<Option<(DVector<f64>, DMatrix<f64>)>>,
    /// The last accepted point and its residuals (where the fit stands when a signal
    /// stops it: the crate leaves its trial point in `x` then).
    accepted: RefCell<Option<(DVector<f64>, Vec<f64>)>>,
    iterations: Cell<usize>,
    /// Sum of squares at each accepted point, N^2.
    history: RefCell<Vec<f64>>,
    max_iterations: usize,
    noise_var: f64,
    trace: bool,
    cancel: &'a AtomicBool,
    stop: Cell<Option<Stop>>,
    /// Residual of a point that does not simulate: far above any real one, so that the
    /// trust region shrinks away from it.
    fail_value: f64,
}

impl Problem<'_> {
    /// Residuals at the current point and whether it simulated.
    fn current(&self) -> (Vec<f64>, bool) {
        if let Some((x, r, ok)) = &*self.last.borrow()
            && *x == self.x
        {
            return (r.clone(), *ok);
        }
        let (r, ok) = match self.obj.residuals(&full(&self.base, self.free, &self.x)) {
            Some(r) => (r, true),
            None => (vec![self.fail_value; self.obj.samples()], false),
        };
        *self.last.borrow_mut() = Some((self.x.clone(), r.clone(), ok));
        (r, ok)
    }
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Problem<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, x: &DVector<f64>) {
        self.x.copy_from(x);
    }

    fn params(&self) -> DVector<f64> {
        self.x.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        if crate::run::stop_requested() {
            self.stop.set(Some(Stop::Interrupted));
            return None;
        }
        Some(DVector::from_vec(self.current().0))
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        if crate::run::stop_requested() {
            self.stop.set(Some(Stop::Interrupted));
            return None;
        }
        if self.cancel.load(Ordering::Relaxed) {
            self.stop.set(Some(Stop::Cancelled));
            return None;
        }
        if self.iterations.get() >= self.max_iterations {
            self.stop.set(Some(Stop::IterationLimit));
            return None;
        }
        self.iterations.set(self.iterations.get() + 1);
        let (r0, ok) = self.current();
        if ok {
            *self.accepted.borrow_mut() = Some((self.x.clone(), r0.clone()));
        }
        let e0 = ssr(&r0);
        if self.trace {
            eprintln!(
                "iteration {}: sum of squares {e0:.6e} N^2, mean error {:.5} N at {:?}",
                self.iterations.get(),
                mae(&r0),
                full(&self.base, self.free, &self.x)
            );
        }
        let stalled = {
            let mut h = self.history.borrow_mut();
            h.push(e0);
            h.len() > STALL_ITERATIONS
                && h[h.len() - 1 - STALL_ITERATIONS] - e0 < STALL_GAIN * self.noise_var
        };
        if self.noise_var > 0.0 && stalled {
            self.stop.set(Some(Stop::Stalled));
            return None;
        }
        if !ok {
            self.stop.set(Some(Stop::Failed(
                "the simulation fails at this point".into(),
            )));
            return None;
        }
        let j = jacobian(self.obj, &self.base, self.free, &self.x, &r0);
        if crate::run::stop_requested() {
            self.stop.set(Some(Stop::Interrupted));
            return None;
        }
        let Some(j) = j else {
            self.stop.set(Some(Stop::Failed(
                "the simulation fails next to this point (Jacobian)".into(),
            )));
            return None;
        };
        *self.jac.borrow_mut() = Some((self.x.clone(), j.clone()));
        if self.noise_var > 0.0 && predicted_reduction(&j, &r0) <= FLOOR_STEP2 * self.noise_var {
            self.stop.set(Some(Stop::NoiseFloor));
            return None;
        }
        Some(j)
    }
}

/// Settings of a Levenberg-Marquardt fit.
#[derive(Debug, Clone, Copy)]
pub struct LmSettings {
    /// Jacobians (iterations) per start at most.
    pub max_iterations: usize,
    /// Standard deviation of the measurement noise, N (0: stop on the optimiser's
    /// tolerances only).
    pub noise_sigma_n: f64,
    /// Print each iteration to stderr.
    pub trace: bool,
}

/// One run from `start` over the parameters `free`.
pub fn run(
    obj: &Objective,
    free: &[usize],
    start: [f64; NP],
    settings: LmSettings,
    cancel: &AtomicBool,
) -> Run {
    let x0 = DVector::zeros(free.len());
    let scale = obj
        .measured
        .force_n
        .iter()
        .fold(1.0f64, |a, f| a.max(f.abs()));
    let problem = Problem {
        obj,
        free,
        base: start,
        x: x0,
        last: RefCell::new(None),
        jac: RefCell::new(None),
        accepted: RefCell::new(None),
        iterations: Cell::new(0),
        history: RefCell::new(Vec::new()),
        max_iterations: settings.max_iterations.max(1),
        noise_var: settings.noise_sigma_n * settings.noise_sigma_n,
        trace: settings.trace,
        cancel,
        stop: Cell::new(None),
        fail_value: 1e3 * scale,
    };
    // No column scaling: in log space every parameter is already dimensionless, and
    // MINPACK's scaling by the Jacobian's column norms would let a parameter the force
    // hardly depends on take huge steps (a factor 50 in the first iterations) into a
    // region where the model is far from linear. The first trust region is a factor e.
    let lm = LevenbergMarquardt::new()
        .with_ftol(1e-12)
        .with_xtol(1e-10)
        .with_gtol(1e-12)
        .with_stepbound(1.0)
        .with_scale_diag(false)
        .with_patience(1000);
    let (problem, report) = lm.minimize(problem);
    let stop = problem.stop.take().unwrap_or(match report.termination {
        TerminationReason::Converged { .. }
        | TerminationReason::Orthogonal
        | TerminationReason::ResidualsZero
        | TerminationReason::NoImprovementPossible(_) => Stop::Converged,
        TerminationReason::LostPatience => Stop::IterationLimit,
        other => Stop::Failed(format!("{other:?}")),
    });
    if stop == Stop::Interrupted {
        // Back to the last accepted point; no more simulations (they would stop at once).
        let (x, r) = problem
            .accepted
            .take()
            .unwrap_or_else(|| (DVector::zeros(free.len()), Vec::new()));
        let j = problem
            .jac
            .borrow()
            .as_ref()
            .filter(|(jx, _)| *jx == x)
            .map(|(_, j)| j.clone());
        let n = r.len();
        return Run {
            start,
            params: full(&start, free, &x),
            simulated: !r.is_empty(),
            residuals: r,
            jacobian: j.unwrap_or_else(|| DMatrix::zeros(n, free.len())),
            iterations: problem.iterations.get(),
            stop,
        };
    }
    let params = full(&start, free, &problem.x);
    let (residuals, ok) = problem.current();
    let cached = problem
        .jac
        .borrow()
        .as_ref()
        .filter(|(x, _)| *x == problem.x)
        .map(|(_, j)| j.clone());
    let jacobian = cached
        .or_else(|| ok.then(|| jacobian(obj, &start, free, &problem.x, &residuals))?)
        .unwrap_or_else(|| DMatrix::zeros(residuals.len(), free.len()));
    Run {
        start,
        params,
        residuals,
        simulated: ok,
        jacobian,
        iterations: problem.iterations.get(),
        stop,
    }
}

/// The `i`-th point (from 1) of the Halton sequence in base `b`, in (0, 1).
fn halton(mut i: usize, b: usize) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while i > 0 {
        f /= b as f64;
        r += f * (i % b) as f64;
        i /= b;
    }
    r
}

/// `n` starts: the scene's values, then points of a Halton design within
/// [`START_SPREAD`] either way of them in the free parameters.
pub fn starts(initial: &[f64; NP], free: &[usize], n: usize) -> Vec<[f64; NP]> {
    const PRIMES: [usize; NP] = [2, 3, 5, 7, 11, 13, 17, 19];
    (0..n.max(1))
        .map(|s| {
            let mut p = *initial;
            if s > 0 {
                for (d, &i) in free.iter().enumerate() {
                    // From the second point: the first in base 2 is the centre.
                    let u = halton(s + 1, PRIMES[d]);
                    p[i] *= ((2.0 * u - 1.0) * START_SPREAD.ln()).exp();
                }
            }
            p
        })
        .collect()
}

/// The multi-start fit: the scene's start, then, unless it reached the noise floor, the
/// other starts in parallel (each stopping once one of them reaches it). Returns every
/// run, the best (smallest sum of squares) first.
pub fn fit(obj: &Objective, free: &[usize], n_starts: usize, settings: LmSettings) -> Vec<Run> {
    let all = starts(&obj.initial, free, n_starts);
    let sigma = settings.noise_sigma_n;
    let cancel = AtomicBool::new(false);
    let first = run(obj, free, all[0], settings, &cancel);
    let mut runs = vec![first];
    if all.len() > 1 && !at_floor(&runs[0].residuals, sigma) && !crate::run::stop_requested() {
        let rest: Vec<Run> = all[1..]
            .par_iter()
            .map(|s| {
                let r = run(obj, free, *s, settings, &cancel);
                if at_floor(&r.residuals, sigma) {
                    cancel.store(true, Ordering::Relaxed);
                }
                r
            })
            .collect();
        runs.extend(rest);
    }
    // A run stopped before it had a point has no residuals: last.
    let key = |r: &Run| {
        if r.residuals.is_empty() {
            f64::INFINITY
        } else {
            ssr(&r.residuals)
        }
    };
    runs.sort_by(|a, b| key(a).total_cmp(&key(b)));
    runs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn halton_starts_fill_the_box_and_keep_the_first_and_the_held() {
        let init = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0];
        let s = starts(&init, &[0, 2, 3], 8);
        assert_eq!(s[0], init);
        for p in &s[1..] {
            for i in [1, 4, 5, 6, 7] {
                assert_eq!(p[i], init[i], "held parameters stay");
            }
            for i in [0, 2, 3] {
                let f = (p[i] / init[i]).ln().abs();
                assert!(f < START_SPREAD.ln() && f > 0.0);
            }
        }
        // Space filling: in each free dimension both halves of the range are used.
        for i in [0, 2, 3] {
            assert!(s[1..].iter().any(|p| p[i] > init[i]));
            assert!(s[1..].iter().any(|p| p[i] < init[i]));
        }
        assert_eq!(halton(1, 2), 0.5);
        assert_eq!(halton(3, 2), 0.75);
        assert!((halton(2, 3) - 2.0 / 3.0).abs() < 1e-15);
    }
}
