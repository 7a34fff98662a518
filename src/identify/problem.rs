//! What every optimiser fits: the six parameters, a scene with them, the simulated force
//! signal, the residuals against a measurement, and the noise floor of the data.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

use indicatif::ProgressBar;

use super::measured::{Measured, interpolate};
use super::phases::Phases;
use crate::cpu::CpuStepper;
use crate::error::{Error, Result};
use crate::model::Model;
use crate::run::{OnSample, run_scene};
use crate::scene::Scene;

/// How many parameters identification knows.
pub const NP: usize = 8;
/// The identified parameters, in this order (`bulk` and `bulk_viscosity`, the volume
/// term's, only where the scene has them: they are held otherwise).
pub const PARAM_NAMES: [&str; NP] = [
    "lambda",
    "mu",
    "k",
    "c1",
    "c2",
    "mass",
    "bulk",
    "bulk_viscosity",
];
/// Their units (per-link form; moduli scenes fit Pa and Pa*s instead of N/m and N*s/m).
pub const PARAM_UNITS: [&str; NP] = ["N/m", "N*s/m", "N/m", "N*s/m", "N*s/m", "kg", "Pa", "Pa*s"];
/// Their units in a moduli scene (`young` Pa, `eta1`, `eta2` Pa*s fitted as `k`, `c1`,
/// `c2`).
pub const MODULI_UNITS: [&str; NP] = [
    "N/m",
    "N*s/m",
    "young, Pa",
    "eta1, Pa*s",
    "eta2, Pa*s",
    "kg",
    "Pa",
    "Pa*s",
];

/// Whether parameter `i` is in `scene` (the volume term's only where it gives them).
pub fn param_present(scene: &Scene, i: usize) -> bool {
    match i {
        6 => scene.material.bulk.is_some(),
        7 => scene.material.bulk_viscosity.is_some(),
        _ => true,
    }
}

/// The units of the fitted parameters of `scene`.
pub fn param_units(scene: &Scene) -> [&'static str; NP] {
    if scene.material.k.is_none() && scene.material.young.is_some() {
        MODULI_UNITS
    } else {
        PARAM_UNITS
    }
}

/// Measured samples each phase needs at least.
pub const MIN_PHASE_SAMPLES: usize = 3;
/// How far from the starting guess a parameter may go (a factor either way).
pub const BOUND_FACTOR: f64 = 1e3;

/// `[lambda, mu, k, c1, c2, mass, bulk, bulk_viscosity]` of a scene (0 for an absent
/// volume term) (the first tool's penalty; `young`, `eta1`,
/// `eta2` in place of `k`, `c1`, `c2` when the scene gives moduli).
pub fn read_params(scene: &Scene) -> [f64; NP] {
    let t = scene.tools.first();
    let m = &scene.material;
    [
        t.map_or(0.0, |t| t.lambda),
        t.map_or(0.0, |t| t.mu),
        m.k.or(m.young).unwrap_or(0.0),
        m.c1.or(m.eta1).unwrap_or(0.0),
        m.c2.or(m.eta2).unwrap_or(0.0),
        scene.object.mass,
        m.bulk.unwrap_or(0.0),
        m.bulk_viscosity.unwrap_or(0.0),
    ]
}

/// A copy of `scene` with parameters `p` in [`PARAM_NAMES`] order (every tool gets the
/// same penalty; the volume term's, when `p` has them, only where the scene has the term).
pub fn with_params(scene: &Scene, p: &[f64]) -> Scene {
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
    let m = &mut s.material;
    if let (Some(_), Some(&b)) = (m.bulk, p.get(6)) {
        m.bulk = Some(b);
    }
    if let (Some(_), Some(&v)) = (m.bulk_viscosity, p.get(7)) {
        m.bulk_viscosity = Some(v);
    }
    s
}

/// The simulated force signal: the force the object exerts on tool `tool`, against the
/// tool's normal (positive while it pushes back), at the scene's output samples.
pub fn simulate(scene: &Scene, tool: usize, until_s: f64) -> Result<(Vec<f64>, Vec<f64>)> {
    let (t, f, _) = trace(scene, tool, until_s)?;
    Ok((t, f))
}

/// [`simulate`] on a testing machine of compliance `compliance_m_per_n` (m/N; 0: rigid,
/// the scene's keyframes as they are): see [`super::compliance`].
pub fn simulate_on(
    scene: &Scene,
    tool: usize,
    until_s: f64,
    compliance_m_per_n: f64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    if compliance_m_per_n == 0.0 {
        simulate(scene, tool, until_s)
    } else {
        super::compliance::trace(scene, tool, compliance_m_per_n, until_s)
    }
}

/// The deepest penetration measure of `tool` until `until_s` (m for the `nodes` and
/// `distance` penalties, m^3 for `volume`).
pub fn max_penetration(scene: &Scene, tool: usize, until_s: f64) -> Result<f64> {
    let (_, _, pen) = trace(scene, tool, until_s)?;
    Ok(pen.into_iter().fold(0.0, f64::max))
}

/// Times, s, the force along the tool's normal, N, and the penetration measure.
fn trace(scene: &Scene, tool: usize, until_s: f64) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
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
    let (mut t, mut f, mut pen) = (Vec::new(), Vec::new(), Vec::new());
    run_scene(
        &s,
        &mut st,
        &mut [&mut OnSample(|smp: &crate::Sample| {
            let ft = smp.tool_force_n[tool];
            t.push(smp.time_s);
            f.push(-(ft[0] * normal[0] + ft[1] * normal[1] + ft[2] * normal[2]));
            pen.push(smp.tool_penetration[tool]);
            Ok(())
        })],
    )?;
    Ok((t, f, pen))
}

/// Residuals `simulated - measured` at the measured samples inside `[t0, t1]`, N, the
/// scene on a machine of compliance `compliance_m_per_n` (m/N; 0: rigid).
pub fn residuals(
    scene: &Scene,
    tool: usize,
    m: &Measured,
    (t0, t1): (f64, f64),
    compliance_m_per_n: f64,
) -> Result<Vec<f64>> {
    let (ts, fs) = simulate_on(scene, tool, t1, compliance_m_per_n)?;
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

/// Standard deviation of the measurement noise, N, estimated from the data alone: the
/// second differences of the force remove any signal smooth at the sample rate (a line
/// exactly; this test's curvature leaves under 1e-3 N at 100 Hz) and leave
/// `1 + 4 + 1 = 6` times the noise variance; their median absolute value (robust to the
/// few samples at a kink, where the tool starts or stops) over `0.6745 sqrt(6)`. On white
/// noise this is unbiased with a spread of about 8 % for 300 samples. Samples are taken
/// as evenly spaced.
pub fn noise_sigma(m: &Measured) -> f64 {
    let f = &m.force_n;
    if f.len() < 8 {
        return 0.0;
    }
    let mut d: Vec<f64> = f
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).abs())
        .collect();
    let mid = d.len() / 2;
    let (_, median, _) = d.select_nth_unstable_by(mid, f64::total_cmp);
    *median / (0.674_489_75 * 6f64.sqrt())
}

/// The mean absolute error a perfect model leaves on noise of standard deviation
/// `sigma_n`: `sigma sqrt(2 / pi)`, N.
pub fn noise_floor_mae(sigma_n: f64) -> f64 {
    sigma_n * (2.0 / std::f64::consts::PI).sqrt()
}

/// Refuses a fit that cannot mean anything: no tool, a phase with fewer than
/// [`MIN_PHASE_SAMPLES`] measured samples, a parameter that is not positive.
pub fn check_inputs(scene: &Scene, measured: &Measured, phases: &Phases) -> Result<()> {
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
    // The volume term's parameters are checked once it is known which are free (a held
    // bulk viscosity may be zero).
    let initial = read_params(scene);
    if let Some(i) = initial[..6]
        .iter()
        .position(|v| !(*v > 0.0 && v.is_finite()))
    {
        return Err(Error::invalid(
            PARAM_NAMES[i],
            "must start positive to be identified in log space",
        ));
    }
    Ok(())
}

/// The residuals of one fit window as a function of the full parameter vector, counting
/// the simulations it runs (shared by the optimisers, their Jacobians and profiles, from
/// any thread).
pub struct Objective<'a> {
    /// The experiment, with the starting parameters.
    pub scene: &'a Scene,
    /// The measurement.
    pub measured: &'a Measured,
    /// The tool whose force was measured.
    pub tool: usize,
    /// Fit window, s.
    pub window: (f64, f64),
    /// The testing machine's compliance the simulations include, m/N (0: rigid).
    pub compliance_m_per_n: f64,
    /// Starting parameters (the bounds are [`BOUND_FACTOR`] either way of them).
    pub initial: [f64; NP],
    /// Simulations run so far.
    pub evaluations: AtomicU64,
    /// Progress: simulations and the best error so far.
    pub bar: ProgressBar,
    best_ssr: Mutex<f64>,
    /// The last point simulated and its residuals (an optimiser often asks again for
    /// the point it was given).
    memo: Mutex<Option<([f64; NP], Vec<f64>)>>,
}

impl<'a> Objective<'a> {
    /// The objective over `window` with the scene's parameters as the start.
    pub fn new(scene: &'a Scene, measured: &'a Measured, tool: usize, window: (f64, f64)) -> Self {
        Objective {
            scene,
            measured,
            tool,
            window,
            compliance_m_per_n: 0.0,
            initial: read_params(scene),
            evaluations: AtomicU64::new(0),
            bar: ProgressBar::hidden(),
            best_ssr: Mutex::new(f64::INFINITY),
            memo: Mutex::new(None),
        }
    }

    /// The same on a machine of compliance `compliance_m_per_n`, m/N.
    pub fn with_compliance(self, compliance_m_per_n: f64) -> Self {
        Objective {
            compliance_m_per_n,
            ..self
        }
    }

    /// The same with a progress bar.
    pub fn with_bar(self, bar: ProgressBar) -> Self {
        Objective { bar, ..self }
    }

    /// Samples in the window.
    pub fn samples(&self) -> usize {
        self.measured
            .time_s
            .iter()
            .filter(|t| **t >= self.window.0 && **t <= self.window.1)
            .count()
    }

    /// Whether `p` is within the bounds and finite (a parameter held at its start, such as
    /// an absent volume term's zero, is).
    pub fn in_bounds(&self, p: &[f64; NP]) -> bool {
        p.iter().zip(&self.initial).all(|(v, s)| {
            v.is_finite() && (v == s || (*v > 0.0 && (v / s).ln().abs() <= BOUND_FACTOR.ln()))
        })
    }

    /// Residuals `simulated - measured`, N; `None` out of bounds, or where the simulation
    /// fails (an unstable step, a non-finite force).
    pub fn residuals(&self, p: &[f64; NP]) -> Option<Vec<f64>> {
        if !self.in_bounds(p) {
            return None;
        }
        if let Ok(m) = self.memo.lock()
            && let Some((q, r)) = &*m
            && q == p
        {
            return Some(r.clone());
        }
        self.evaluations.fetch_add(1, Ordering::Relaxed);
        let r = residuals(
            &with_params(self.scene, p),
            self.tool,
            self.measured,
            self.window,
            self.compliance_m_per_n,
        )
        .ok()?;
        self.bar.inc(1);
        let e = ssr(&r);
        if let Ok(mut b) = self.best_ssr.lock()
            && e < *b
        {
            *b = e;
            self.bar
                .set_message(format!("best mean error {:.4} N", mae(&r)));
        }
        if !r.iter().all(|v| v.is_finite()) {
            return None;
        }
        if let Ok(mut m) = self.memo.lock() {
            *m = Some((*p, r.clone()));
        }
        Some(r)
    }

    /// Simulations run so far.
    pub fn count(&self) -> u64 {
        self.evaluations.load(Ordering::Relaxed)
    }
}

/// Sum of squares, N^2.
pub fn ssr(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_estimate_ignores_a_smooth_signal_and_finds_white_noise() {
        // A smooth signal with a kink (a ramp, then an exponential decay), plus noise of
        // a known standard deviation from a reproducible generator.
        let mut state = 12345u64;
        let mut gauss = || {
            let mut u = || {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            };
            let (a, b) = (u(), u());
            (-2.0 * a.ln()).sqrt() * (2.0 * std::f64::consts::PI * b).cos()
        };
        let t: Vec<f64> = (0..300).map(|i| i as f64 * 0.01).collect();
        let clean: Vec<f64> = t
            .iter()
            .map(|t| {
                if *t < 1.0 {
                    5.0 * t * t
                } else {
                    5.0 * (-(t - 1.0) / 0.7).exp()
                }
            })
            .collect();
        let m = |f: Vec<f64>| Measured {
            time_s: t.clone(),
            force_n: f,
            displacement_m: None,
        };
        // Curvature 10 N/s^2: second differences of 1e-3 N at 100 Hz, read as 6e-4 N.
        assert!(noise_sigma(&m(clean.clone())) < 1e-3);
        let sigma = 0.01;
        let noisy: Vec<f64> = clean.iter().map(|f| f + sigma * gauss()).collect();
        let est = noise_sigma(&m(noisy));
        assert!((est / sigma - 1.0).abs() < 0.15, "{est}");
    }
}
