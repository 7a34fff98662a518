//! Parameter identification (PAPER.md section 5): penalty coefficients on the loading
//! phase, link parameters and mass on the holding phase, then all together, by
//! Nelder-Mead (argmin) in log space with bounds. Each evaluation is a full simulation on
//! the CPU reference path; two starts of every stage run in parallel (rayon), and the
//! joint stage is restarted from its result until it stops gaining.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use argmin::core::{CostFunction, Executor, State};
use argmin::solver::neldermead::NelderMead;
use indicatif::ProgressBar;

use super::measured::{Measured, interpolate};
use super::phases::Phases;
use crate::cpu::CpuStepper;
use crate::error::{Error, Result};
use crate::model::Model;
use crate::run::run_scene;
use crate::scene::Scene;

/// The identified parameters, in this order.
pub const PARAM_NAMES: [&str; 6] = ["lambda", "mu", "k", "c1", "c2", "mass"];
/// Their units (per-link form; moduli scenes fit Pa and Pa*s instead of N/m and N*s/m).
pub const PARAM_UNITS: [&str; 6] = ["N/m", "N*s/m", "N/m", "N*s/m", "N*s/m", "kg"];
/// Measured samples each phase needs at least.
pub const MIN_PHASE_SAMPLES: usize = 3;
/// How far from the starting guess a parameter may go (a factor either way).
pub const BOUND_FACTOR: f64 = 1e3;

/// `[lambda, mu, k, c1, c2, mass]` of a scene (the first tool's penalty; `young`, `eta1`,
/// `eta2` in place of `k`, `c1`, `c2` when the scene gives moduli).
pub fn read_params(scene: &Scene) -> [f64; 6] {
    let t = scene.tools.first();
    let m = &scene.material;
    [
        t.map_or(0.0, |t| t.lambda),
        t.map_or(0.0, |t| t.mu),
        m.k.or(m.young).unwrap_or(0.0),
        m.c1.or(m.eta1).unwrap_or(0.0),
        m.c2.or(m.eta2).unwrap_or(0.0),
        scene.object.mass,
    ]
}

/// A copy of `scene` with parameters `p` (every tool gets the same penalty).
pub fn with_params(scene: &Scene, p: &[f64; 6]) -> Scene {
    let mut s = scene.clone();
    for t in &mut s.tools {
        t.lambda = p[0];
        t.mu = p[1];
    }
    let m = &mut s.material;
    if m.k.is_some() {
        (m.k, m.c1, m.c2) = (Some(p[2]), Some(p[3]), Some(p[4]));
    } else {
        (m.young, m.eta1, m.eta2) = (Some(p[2]), Some(p[3]), Some(p[4]));
    }
    s.object.mass = p[5];
    s
}

/// The simulated force signal: the force the object exerts on tool `tool`, against the
/// tool's normal (positive while it pushes back), at the scene's output samples.
pub fn simulate(scene: &Scene, tool: usize, until_s: f64) -> Result<(Vec<f64>, Vec<f64>)> {
    let mut s = scene.clone();
    s.simulation.duration = until_s;
    let normal = match s.tools.get(tool) {
        Some(t) => t.push_direction().ok_or_else(|| {
            Error::invalid(
                format!("tool[{tool}] ({})", t.name),
                "identification needs a tool that pushes along a direction: a plate, or a \
                 tool whose keyframes move",
            )
        })?,
        None => {
            return Err(Error::invalid(
                "tool",
                format!("the scene has no tool {tool} to identify against"),
            ));
        }
    };
    let mut st = CpuStepper::new(Model::from_scene(&s)?);
    let (mut t, mut f) = (Vec::new(), Vec::new());
    run_scene(
        &s,
        &mut st,
        false,
        None,
        |_, _| Ok(()),
        |smp| {
            let ft = smp.tool_force_n[tool];
            t.push(smp.time_s);
            f.push(-(ft[0] * normal[0] + ft[1] * normal[1] + ft[2] * normal[2]));
            Ok(())
        },
    )?;
    Ok((t, f))
}

/// Residuals `simulated - measured` at the measured samples inside `[t0, t1]`, N.
pub fn residuals(scene: &Scene, tool: usize, m: &Measured, t0: f64, t1: f64) -> Result<Vec<f64>> {
    let (ts, fs) = simulate(scene, tool, t1)?;
    Ok(m.time_s
        .iter()
        .zip(&m.force_n)
        .filter(|(t, _)| **t >= t0 && **t <= t1)
        .map(|(t, f)| interpolate(&ts, &fs, *t) - f)
        .collect())
}

/// Mean absolute error, N (the paper's metric).
pub fn mae(r: &[f64]) -> f64 {
    if r.is_empty() {
        0.0
    } else {
        r.iter().map(|v| v.abs()).sum::<f64>() / r.len() as f64
    }
}

/// The cost of one stage: sum of squared residuals over a window, as a function of the log
/// of the free parameters.
struct Stage<'a> {
    scene: &'a Scene,
    measured: &'a Measured,
    tool: usize,
    window: (f64, f64),
    free: &'a [usize],
    base: [f64; 6],
    start: [f64; 6],
    evals: &'a AtomicU64,
    best: &'a Mutex<f64>,
    bar: &'a ProgressBar,
}

impl Stage<'_> {
    fn full(&self, x: &[f64]) -> [f64; 6] {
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
                self.window.0,
                self.window.1,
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

/// Settings of an identification.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Tool whose force is compared with the measurement.
    pub tool: usize,
    /// Nelder-Mead iterations per start and stage.
    pub max_iters: u64,
    /// Show a progress bar.
    pub progress: bool,
    /// Parameters held at the scene's values (indices into [`PARAM_NAMES`]), e.g. a mass
    /// known from weighing.
    pub fixed: Vec<usize>,
}

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            tool: 0,
            max_iters: 200,
            progress: false,
            fixed: Vec::new(),
        }
    }
}

/// The result of an identification.
#[derive(Debug, Clone)]
pub struct Fit {
    /// Starting parameters.
    pub initial: [f64; 6],
    /// Fitted parameters.
    pub params: [f64; 6],
    /// One standard error of each parameter's logarithm (a relative uncertainty), from the
    /// Jacobian of the residuals; infinite when the data do not determine it, 0 for a
    /// parameter held fixed.
    pub log_sigma: [f64; 6],
    /// The phases used.
    pub phases: Phases,
    /// Mean absolute error on the loading phase, N.
    pub mae_loading_n: f64,
    /// Mean absolute error on the holding phase, N.
    pub mae_holding_n: f64,
    /// Mean absolute error over loading and holding, N.
    pub mae_overall_n: f64,
    /// The same before fitting, N.
    pub mae_initial_n: f64,
    /// Simulations run.
    pub evaluations: u64,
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

/// Identifies `[lambda, mu, k, c1, c2, mass]` of `scene` from `measured`.
pub fn identify(
    scene: &Scene,
    measured: &Measured,
    phases: &Phases,
    opts: &FitOptions,
) -> Result<Fit> {
    if scene.tools.is_empty() {
        return Err(Error::invalid(
            "tool",
            "identification needs a scene with a tool",
        ));
    }
    // Each stage needs samples to fit: a measurement that misses a phase would "succeed"
    // with nothing to compare there.
    let first = measured.time_s.first().copied().unwrap_or(0.0);
    let last = measured.time_s.last().copied().unwrap_or(0.0);
    for (name, (t0, t1)) in [("loading", phases.loading), ("holding", phases.holding)] {
        let n = measured
            .time_s
            .iter()
            .filter(|t| **t >= t0 && **t <= t1)
            .count();
        if n < MIN_PHASE_SAMPLES {
            return Err(Error::Data {
                path: "the measurement".into(),
                message: format!(
                    "{n} samples in the {name} phase ({t0:.3}-{t1:.3} s; the data cover \
                     {first:.3}-{last:.3} s): fitting needs at least {MIN_PHASE_SAMPLES} \
                     (record the whole test, or use --phases-from-data)"
                ),
            });
        }
    }
    let initial = read_params(scene);
    if let Some(i) = initial.iter().position(|v| *v <= 0.0) {
        return Err(Error::invalid(
            PARAM_NAMES[i],
            "must start positive to be identified in log space",
        ));
    }
    let evals = AtomicU64::new(0);
    let bar = if opts.progress {
        let b = ProgressBar::new(14 * opts.max_iters);
        b.set_style(
            indicatif::ProgressStyle::with_template("{spinner} {pos} simulations, {elapsed} {msg}")
                .expect("static template"),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let (l, h) = (phases.loading, phases.holding);
    // Loading identifies the penalty, holding the links and mass, then all together. Each
    // round runs two starts in parallel (the current point and one spread around it); the
    // joint stage is repeated from its result with a fresh simplex, since Nelder-Mead can
    // stall in a collapsed one, until a round gains less than 0.1 % (at most 4 rounds).
    let all: &[usize] = &[0, 1, 2, 3, 4, 5];
    let round =
        |p: &mut [f64; 6], free: &[usize], window: (f64, f64), spread: f64| -> Result<f64> {
            let best = Mutex::new(f64::INFINITY);
            let make = || Stage {
                scene,
                measured,
                tool: opts.tool,
                window,
                free,
                base: *p,
                start: initial,
                evals: &evals,
                best: &best,
                bar: &bar,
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
    let (penalty, links, all) = (keep(&[0, 1]), keep(&[2, 3, 4, 5]), keep(all));
    if all.is_empty() {
        return Err(Error::invalid(
            "identify",
            "every parameter is held fixed: nothing to fit",
        ));
    }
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
    bar.finish_and_clear();

    let window = (l.0, h.1);
    let fitted = with_params(scene, &p);
    let r_all = residuals(&fitted, opts.tool, measured, window.0, window.1)?;
    let r_init = residuals(scene, opts.tool, measured, window.0, window.1)?;
    let free = keep(&[0, 1, 2, 3, 4, 5]);
    let log_sigma = uncertainty(scene, measured, opts.tool, window, &p, &free, &r_all);
    Ok(Fit {
        initial,
        params: p,
        log_sigma,
        phases: *phases,
        mae_loading_n: mae(&residuals(&fitted, opts.tool, measured, l.0, l.1)?),
        mae_holding_n: mae(&residuals(&fitted, opts.tool, measured, h.0, h.1)?),
        mae_overall_n: mae(&r_all),
        mae_initial_n: mae(&r_init),
        evaluations: evals.load(Ordering::Relaxed) + 14,
    })
}

/// Standard errors of the free log-parameters from the Jacobian `J` of the residuals
/// (central differences in log space, the simulations in parallel): `cov = s^2 (J^T J)^-1`
/// with `s^2 = SSR / (n - free)`. Held parameters get 0.
fn uncertainty(
    scene: &Scene,
    m: &Measured,
    tool: usize,
    w: (f64, f64),
    p: &[f64; 6],
    free: &[usize],
    r: &[f64],
) -> [f64; 6] {
    use rayon::prelude::*;
    let d: f64 = 1e-3;
    let cols: Vec<Option<Vec<f64>>> = free
        .par_iter()
        .map(|&i| {
            let mut hi = *p;
            let mut lo = *p;
            hi[i] *= d.exp();
            lo[i] *= (-d).exp();
            let a = residuals(&with_params(scene, &hi), tool, m, w.0, w.1).ok()?;
            let b = residuals(&with_params(scene, &lo), tool, m, w.0, w.1).ok()?;
            Some(a.iter().zip(&b).map(|(x, y)| (x - y) / (2.0 * d)).collect())
        })
        .collect();
    let (n, k) = (r.len(), free.len());
    let mut out = [0.0; 6];
    if n <= k || cols.iter().any(Option::is_none) {
        for &i in free {
            out[i] = f64::INFINITY;
        }
        return out;
    }
    let cols: Vec<Vec<f64>> = cols.into_iter().flatten().collect();
    let jtj: Vec<Vec<f64>> = (0..k)
        .map(|i| {
            (0..k)
                .map(|j| cols[i].iter().zip(&cols[j]).map(|(a, b)| a * b).sum())
                .collect()
        })
        .collect();
    let s2 = r.iter().map(|v| v * v).sum::<f64>() / (n - k) as f64;
    let inv = invert(jtj);
    for (c, &i) in free.iter().enumerate() {
        let v = inv.as_ref().map_or(f64::NAN, |inv| s2 * inv[c][c]);
        out[i] = if v.is_finite() && v >= 0.0 {
            v.sqrt()
        } else {
            f64::INFINITY
        };
    }
    out
}

/// Inverse of a square matrix by Gauss-Jordan elimination with partial pivoting; `None`
/// when it is singular to working precision.
pub fn invert(mut a: Vec<Vec<f64>>) -> Option<Vec<Vec<f64>>> {
    let n = a.len();
    let scale = (0..n).map(|i| a[i][i].abs()).fold(0.0, f64::max);
    let mut inv: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|j| (i == j) as u8 as f64).collect())
        .collect();
    for c in 0..n {
        let piv = (c..n).max_by(|&x, &y| a[x][c].abs().total_cmp(&a[y][c].abs()))?;
        if a[piv][c].abs() <= 1e-14 * scale {
            return None;
        }
        a.swap(c, piv);
        inv.swap(c, piv);
        let d = a[c][c];
        for k in 0..n {
            a[c][k] /= d;
            inv[c][k] /= d;
        }
        for r in 0..n {
            if r != c {
                let f = a[r][c];
                for k in 0..n {
                    a[r][k] -= f * a[c][k];
                    inv[r][k] -= f * inv[c][k];
                }
            }
        }
    }
    Some(inv)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn inverts_a_known_matrix() {
        let mut a = [[0.0; 6]; 6];
        for i in 0..6 {
            a[i][i] = (i + 2) as f64;
            if i > 0 {
                a[i][i - 1] = 0.5;
                a[i - 1][i] = 0.5;
            }
        }
        let m: Vec<Vec<f64>> = a.iter().map(|r| r.to_vec()).collect();
        let inv = invert(m).unwrap();
        for i in 0..6 {
            for j in 0..6 {
                let v: f64 = (0..6).map(|k| a[i][k] * inv[k][j]).sum();
                assert!((v - (i == j) as u8 as f64).abs() < 1e-12);
            }
        }
        assert!(invert(vec![vec![1.0; 3]; 3]).is_none());
    }
}
