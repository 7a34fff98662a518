//! The previous optimiser, kept as `--method nelder-mead` for comparison: penalty
//! coefficients on the loading phase, link parameters and mass on the holding phase, then
//! all together, by Nelder-Mead (argmin) in log space with bounds. Each round runs two
//! starts in parallel (rayon); the joint stage is restarted from its result until it stops
//! gaining.

use crate::identify::problem::NP;
use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use indicatif::ProgressBar;

use super::measured::Measured;
use super::options::FitOptions;
use super::phases::Phases;
use super::problem::{BOUND_FACTOR, residuals, with_params};
use crate::error::{Error, Result};
use crate::scene::Scene;

/// The cost of one stage: sum of squared residuals over a window, as a function of the log
/// of the free parameters.
struct Stage<'a> {
    scene: &'a Scene,
    measured: &'a Measured,
    tool: usize,
    window: (f64, f64),
    compliance_m_per_n: f64,
    free: &'a [usize],
    base: [f64; NP],
    start: [f64; NP],
    evals: &'a AtomicU64,
    best: &'a Mutex<f64>,
    bar: &'a ProgressBar,
}

impl Stage<'_> {
    fn full(&self, x: &[f64]) -> [f64; NP] {
        let mut p = self.base;
        for (k, &i) in self.free.iter().enumerate() {
            p[i] = x[k].exp();
        }
        p
    }
}

impl CostFunction for Stage<'_> {
    type Param = Vec<f64>;
    type Output = f64;

    /// Never fails: a diverged or out-of-bounds candidate costs a large penalty, so the
    /// simplex moves away from it.
    fn cost(&self, x: &Self::Param) -> std::result::Result<f64, argmin::core::Error> {
        let p = self.full(x);
        let out = self
            .free
            .iter()
            .map(|&i| ((p[i] / self.start[i]).ln().abs() - BOUND_FACTOR.ln()).max(0.0))
            .sum::<f64>();
        let cost = if out > 0.0 || p.iter().any(|v| !v.is_finite()) {
            1e30 * (1.0 + out)
        } else {
            match residuals(
                &with_params(self.scene, &p),
                self.tool,
                self.measured,
                self.window,
                self.compliance_m_per_n,
            ) {
                Ok(r) => r.iter().map(|v| v * v).sum::<f64>(),
                Err(_) => 1e30,
            }
        };
        self.evals.fetch_add(1, Ordering::Relaxed);
        if let Ok(mut b) = self.best.lock()
            && cost < *b
        {
            *b = cost;
            let n = self.measured.time_s.len().max(1) as f64;
            self.bar
                .set_message(format!("best RMS {:.4} N", (cost / n).sqrt()));
        }
        self.bar.inc(1);
        Ok(cost)
    }
}

/// One Nelder-Mead run of a stage from `x0` (log of the free parameters).
fn run_stage(stage: Stage, x0: Vec<f64>, max_iters: u64) -> Result<(Vec<f64>, f64)> {
    let n = x0.len();
    let mut simplex = vec![x0.clone()];
    for i in 0..n {
        let mut v = x0.clone();
        v[i] += 0.5f64.ln().abs();
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-10)
        .map_err(|e| Error::invalid("identify", format!("optimiser set-up: {e}")))?;
    let res = Executor::new(stage, solver)
        .configure(|s| s.max_iters(max_iters))
        .run()
        .map_err(|e| Error::invalid("identify", format!("the optimiser failed: {e}")))?;
    let best = res.state().get_best_param().cloned().unwrap_or(x0);
    Ok((best, res.state().get_best_cost()))
}

/// The Nelder-Mead fit of the free parameters (those not in `opts.fixed`) from `initial`.
pub fn fit(
    scene: &Scene,
    measured: &Measured,
    phases: &Phases,
    opts: &FitOptions,
    initial: [f64; NP],
    evals: &AtomicU64,
    bar: &ProgressBar,
) -> Result<[f64; NP]> {
    let (l, h) = (phases.loading, phases.holding);
    // Loading identifies the penalty, holding the links and mass, then all together. Each
    // round runs two starts in parallel (the current point and one spread around it); the
    // joint stage is repeated from its result with a fresh simplex, since Nelder-Mead can
    // stall in a collapsed one, until a round gains less than 0.1 % (at most 4 rounds).
    let all: &[usize] = &[0, 1, 2, 3, 4, 5, 6, 7];
    let round =
        |p: &mut [f64; NP], free: &[usize], window: (f64, f64), spread: f64| -> Result<f64> {
            let best = Mutex::new(f64::INFINITY);
            let make = || Stage {
                scene,
                measured,
                tool: opts.tool,
                window,
                compliance_m_per_n: opts.compliance_m_per_n,
                free,
                base: *p,
                start: initial,
                evals,
                best: &best,
                bar,
            };
            let x0: Vec<f64> = free.iter().map(|&i| p[i].ln()).collect();
            let x1: Vec<f64> = x0
                .iter()
                .enumerate()
                .map(|(k, v)| v + if k % 2 == 0 { spread } else { -spread })
                .collect();
            let (a, b) = rayon::join(
                || run_stage(make(), x0, opts.max_iters),
                || run_stage(make(), x1, opts.max_iters),
            );
            let (a, b) = (a?, b?);
            let (x, cost) = if a.1 <= b.1 { a } else { b };
            for (k, &i) in free.iter().enumerate() {
                p[i] = x[k].exp();
            }
            Ok(cost)
        };
    let keep = |set: &[usize]| -> Vec<usize> {
        set.iter()
            .copied()
            .filter(|i| !opts.fixed.contains(i))
            .collect()
    };
    let (penalty, links, all) = (keep(&[0, 1]), keep(&[2, 3, 4, 5, 6, 7]), keep(all));
    let mut p = initial;
    if !penalty.is_empty() {
        round(&mut p, &penalty, l, 0.4)?;
    }
    if !links.is_empty() {
        round(&mut p, &links, h, 0.4)?;
    }
    let mut cost = round(&mut p, &all, (l.0, h.1), 0.4)?;
    for _ in 0..3 {
        let next = round(&mut p, &all, (l.0, h.1), 0.1)?;
        let gained = next < 0.999 * cost;
        cost = cost.min(next);
        if !gained {
            break;
        }
    }
    Ok(p)
}
