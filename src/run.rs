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

/// Runs `scene` on `stepper` from its current state to the scene's duration.
///
/// `on_sample` sees every sample (t = 0, then every `output.every`) in order; samples
/// arrive as the backend finishes them (a GPU runs ahead of its samples). A diverged state
/// stops the run with [`Error::Diverged`] after every good sample before it was handed
/// over. When `snapshot_every_s` is given, `on_state` is called with the stepper at the
/// first sample time at or after each multiple of it (for VTK snapshots). `progress` shows
/// a bar on a terminal for runs longer than a moment.
/// Set when the process is asked to stop (the binary's signal handler sets it); every
/// [`run_scene`] then stops at the next sample boundary with [`Error::Interrupted`].
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Steps between two looks at [`stop_requested`] within one sample interval.
pub const STOP_CHECK_STEPS: u64 = 10_000;

/// Asks every running [`run_scene`] to stop at its next sample boundary. Only stores to an
/// atomic, so a signal handler may call it.
pub fn request_stop() {
    STOP.store(true, std::sync::atomic::Ordering::SeqCst);
}

/// Whether [`request_stop`] was called.
pub fn stop_requested() -> bool {
    STOP.load(std::sync::atomic::Ordering::Relaxed)
}

pub fn run_scene(
    scene: &Scene,
    stepper: &mut dyn Stepper,
    progress: bool,
    snapshot_every_s: Option<f64>,
    mut on_state: impl FnMut(f64, &mut dyn Stepper) -> Result<()>,
    mut on_sample: impl FnMut(&Sample) -> Result<()>,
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
    let last_t = std::cell::Cell::new(0.0f64);
    let mut deliver = |samples: Vec<Sample>, summary: &mut RunSummary| -> Result<()> {
        for s in samples {
            last_t.set(s.time_s);
            let peak = s.peak_force_n();
            if peak > summary.peak_force_n {
                summary.peak_force_n = peak;
                summary.peak_time_s = s.time_s;
            }
            on_sample(&s)?;
            summary.samples += 1;
        }
        Ok(())
    };
    let first_step = stepper.step_count();
    let mut next_snapshot = 0.0f64;
    for k in 0..=n {
        if stop_requested() {
            break;
        }
        if let Some(every) = snapshot_every_s {
            let t = stepper.time_s();
            if t + 1e-9 * every >= next_snapshot {
                on_state(t, stepper)?;
                while next_snapshot <= t + 1e-9 * every {
                    next_snapshot += every;
                }
            }
        }
        let steps = if k < n { per } else { 0 };
        // A long interval between samples goes in pieces, so that a stop request is
        // answered within one piece, not one sample interval.
        let first = steps.min(STOP_CHECK_STEPS);
        let queued = stepper.advance_sampled(first);
        deliver(stepper.poll_samples()?, &mut summary)?;
        queued?;
        let mut left = steps - first;
        while left > 0 && !stop_requested() {
            let piece = left.min(STOP_CHECK_STEPS);
            stepper.advance(piece)?;
            left -= piece;
        }
        bar.inc(1);
    }
    // Everything queued is delivered whole (after a stop too: the outputs then hold
    // complete rows).
    let finished = stepper.finish();
    deliver(stepper.poll_samples()?, &mut summary)?;
    finished?;
    bar.finish_and_clear();
    if stop_requested() {
        return Err(Error::Interrupted {
            time_s: last_t.get(),
        });
    }
    summary.steps = stepper.step_count() - first_step;
    summary.wall_s = start.elapsed().as_secs_f64();
    Ok(summary)
}

/// Runs `scene` on `stepper` to its duration and returns every sample, in order, with the
/// summary.
pub fn record_samples(
    scene: &Scene,
    stepper: &mut dyn Stepper,
) -> Result<(Vec<Sample>, RunSummary)> {
    let mut samples = Vec::new();
    let summary = run_scene(
        scene,
        stepper,
        false,
        None,
        |_, _| Ok(()),
        |s| {
            samples.push(s.clone());
            Ok(())
        },
    )?;
    Ok((samples, summary))
}
