//! Runs a scene through a stepper sample by sample, handing each sample to a callback.

use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use crate::error::{Error, Result};
use crate::scene::Scene;
use crate::stepper::{Sample, Stepper};

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Integration steps taken.
    pub steps: u64,
    /// Samples produced (including t = 0).
    pub samples: u64,
    /// Wall-clock time, s.
    pub wall_s: f64,
    /// Largest force magnitude over the run, N.
    pub peak_force_n: f64,
    /// Time of the peak, s.
    pub peak_time_s: f64,
}

impl RunSummary {
    /// Steps per wall-clock second.
    pub fn steps_per_s(&self) -> f64 {
        self.steps as f64 / self.wall_s.max(1e-12)
    }
}

/// Runs `scene` on `stepper` from its current state to the scene's duration. `on_sample`
/// sees every sample (t = 0, then every `output.every`) before the run goes on; a sample
/// that is not finite stops the run with [`Error::Diverged`] before it reaches
/// `on_sample`. `progress` shows a bar on a terminal for runs longer than a moment.
pub fn run_scene(
    scene: &Scene,
    stepper: &mut dyn Stepper,
    progress: bool,
    mut on_sample: impl FnMut(&Sample, &mut dyn Stepper) -> Result<()>,
) -> Result<RunSummary> {
    let start = Instant::now();
    let n = scene.sample_count();
    let per = scene.steps_per_sample();
    let bar = if progress && n > 100 {
        let b = ProgressBar::new(n);
        b.set_style(
            ProgressStyle::with_template(
                "{bar:40} {pos}/{len} samples, {elapsed} elapsed, ETA {eta} {msg}",
            )
            .expect("static template"),
        );
        b
    } else {
        ProgressBar::hidden()
    };
    let mut summary = RunSummary {
        steps: 0,
        samples: 0,
        wall_s: 0.0,
        peak_force_n: 0.0,
        peak_time_s: 0.0,
    };
    let first_step = stepper.step_count();
    for k in 0..=n {
        let s = stepper.sample();
        if !s.is_finite() {
            return Err(Error::Diverged {
                step: s.step,
                time_s: s.time_s,
                what: "a force became non-finite".into(),
                dt_s: stepper.step_s(),
            });
        }
        let peak = s.peak_force_n();
        if peak > summary.peak_force_n {
            summary.peak_force_n = peak;
            summary.peak_time_s = s.time_s;
        }
        on_sample(&s, stepper)?;
        summary.samples += 1;
        if k < n {
            stepper.advance(per)?;
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    summary.steps = stepper.step_count() - first_step;
    summary.wall_s = start.elapsed().as_secs_f64();
    Ok(summary)
}
