//! Runs a scene through a stepper sample by sample, handing each sample to the run's
//! observers (the outputs are observers: CSV, VTK, frames, progress, records).

use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};

use crate::error::{Error, Result};
use crate::output::chatter::{Chatter, ChatterMeter};
use crate::output::columns;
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
    /// Each tool's chatter over the output samples (the largest second difference of its
    /// force against its peak), in the scene's tool order.
    pub chatter: Vec<Chatter>,
    /// Each tool's largest penetration over the samples, in the scene's tool order (m,
    /// or m^3 for a volume tool: see [`Sample::tool_penetration`]).
    pub peak_penetration: Vec<f64>,
}

impl RunSummary {
    /// Steps per wall-clock second.
    pub fn steps_per_s(&self) -> f64 {
        self.steps as f64 / self.wall_s.max(1e-12)
    }
}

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

/// What watches a run: the CSV, VTK snapshots, frames, the progress bar, a record in
/// memory. [`run_scene`] hands every observer each sample (with its row of the record's
/// [`columns`](crate::output::columns::columns), computed once) and, where it asks, the state at
/// snapshot times.
pub trait RunObserver {
    /// Simulated seconds between the states this observer wants to see (`None`: none).
    fn state_every_s(&self) -> Option<f64> {
        None
    }

    /// The state at simulated time `t_s`: the first sample time at or after each multiple
    /// of the run's snapshot interval (the smallest any observer asks for; an observer
    /// with a longer one skips the times it does not want).
    fn state(&mut self, _t_s: f64, _stepper: &mut dyn Stepper) -> Result<()> {
        Ok(())
    }

    /// Each sample in order, with its values in the record's columns.
    fn sample(&mut self, _sample: &Sample, _row: &[f64]) -> Result<()> {
        Ok(())
    }

    /// Whether this observer asks the run to stop (looked at before each sample and
    /// every [`STOP_CHECK_STEPS`] steps within one): the run then ends as on
    /// [`request_stop`], with [`Error::Interrupted`], but only this run (the Python
    /// bindings stop a run on Ctrl-C this way).
    fn wants_stop(&mut self) -> bool {
        false
    }

    /// The run has ended (finished, stopped or failed).
    fn end(&mut self) {}
}

/// Whether a stop was requested for every run ([`request_stop`]) or by an observer.
fn asked_to_stop(observers: &mut [&mut dyn RunObserver]) -> bool {
    stop_requested() || observers.iter_mut().any(|o| o.wants_stop())
}

/// An observer of each sample alone, from a closure.
pub struct OnSample<F: FnMut(&Sample) -> Result<()>>(pub F);

impl<F: FnMut(&Sample) -> Result<()>> RunObserver for OnSample<F> {
    fn sample(&mut self, sample: &Sample, _row: &[f64]) -> Result<()> {
        (self.0)(sample)
    }
}

/// A progress bar on stderr for runs of more than 100 samples (hidden otherwise).
pub struct Progress(ProgressBar);

impl Progress {
    /// A bar over `scene`'s samples, shown when `show` is set and the run is long enough.
    pub fn new(scene: &Scene, show: bool) -> Progress {
        let n = scene.sample_count();
        Progress(if show && n > 100 {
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
        })
    }
}

impl RunObserver for Progress {
    fn sample(&mut self, _sample: &Sample, _row: &[f64]) -> Result<()> {
        self.0.inc(1);
        Ok(())
    }

    fn end(&mut self) {
        self.0.finish_and_clear();
    }
}

/// Runs `scene` on `stepper` from its current state to the scene's duration.
///
/// Every observer sees every sample (t = 0, then every `output.every`) in order; samples
/// arrive as the backend finishes them (a GPU runs ahead of its samples). A diverged state
/// stops the run with [`Error::Diverged`] after every good sample before it was handed
/// over. Observers that ask for states ([`RunObserver::state_every_s`]) get the stepper
/// at the snapshot times.
pub fn run_scene(
    scene: &Scene,
    stepper: &mut dyn Stepper,
    observers: &mut [&mut dyn RunObserver],
) -> Result<RunSummary> {
    let result = drive(scene, stepper, observers).map_err(|e| explain_runaway(e, scene, stepper));
    for o in observers.iter_mut() {
        o.end();
    }
    result
}

/// A divergence whose lattice moved off as a whole (its nodes displaced more than 10
/// object sizes on average, deformed by less than half of one) is the model's physics,
/// not a numerical blow-up: [`Error::LeftPlace`], saying whether it fell under gravity or
/// was thrown. Anything else is returned as it was.
fn explain_runaway(e: Error, scene: &Scene, stepper: &mut dyn Stepper) -> Error {
    let Error::Diverged { time_s, .. } = &e else {
        return e;
    };
    let t = *time_s;
    let Ok(x) = stepper.positions_m() else {
        return e;
    };
    let rest = &stepper.model().lattice.rest_m;
    if x.is_empty() || x.len() != rest.len() {
        return e;
    }
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let n = x.len() as f64;
    let mut mean = [0.0f64; 3];
    for (p, r) in x.iter().zip(rest) {
        for a in 0..3 {
            mean[a] += (p[a] - r[a]) / n;
        }
    }
    let deform = x
        .iter()
        .zip(rest)
        .map(|(p, r)| norm([0, 1, 2].map(|a| p[a] - r[a] - mean[a])))
        .fold(0.0f64, f64::max);
    let extent = stepper.model().lattice.extent_m().max(1e-3);
    let moved = norm(mean);
    if !(deform.is_finite() && moved.is_finite() && deform < 0.5 * extent && moved > 10.0 * extent)
    {
        return e;
    }
    let what = match scene.simulation.gravity.acceleration() {
        Some(g) if (0..3).map(|a| mean[a] * g[a]).sum::<f64>() > 0.9 * norm(g) * moved => format!(
            "it fell {moved:.3} m as a whole in {t:.3} s (free fall: g t^2 / 2 = {:.3} m), \
             deformed by only {deform:.2e} m: gravity acts and nothing holds it (put a \
             [floor] under it or fix a face with a [[constraint]])",
            0.5 * norm(g) * t * t
        ),
        _ => format!(
            "it moved {moved:.3} m as a whole, deformed by only {deform:.2e} m: something \
             threw it off (a tool that starts inside it, or a constraint that drags it)"
        ),
    };
    Error::LeftPlace { time_s: t, what }
}

fn drive(
    scene: &Scene,
    stepper: &mut dyn Stepper,
    observers: &mut [&mut dyn RunObserver],
) -> Result<RunSummary> {
    let start = Instant::now();
    let n = scene.sample_count();
    let per = stepper.model().steps_per_sample;
    let cols = columns::columns(stepper.model());
    let snapshot_every_s = observers
        .iter()
        .filter_map(|o| o.state_every_s())
        .reduce(f64::min);
    let mut summary = RunSummary {
        steps: 0,
        samples: 0,
        wall_s: 0.0,
        peak_force_n: 0.0,
        peak_time_s: 0.0,
        chatter: Vec::new(),
        peak_penetration: vec![0.0; stepper.model().tool_slots.len()],
    };
    let mut meter = ChatterMeter::new(
        stepper.model().tool_slots.len(),
        &scene.keyframe_corners_s(),
    );
    let mut last_t = 0.0f64;
    let mut row = Vec::with_capacity(cols.len());
    let mut deliver = |samples: Vec<Sample>,
                       summary: &mut RunSummary,
                       observers: &mut [&mut dyn RunObserver]|
     -> Result<()> {
        for s in samples {
            last_t = s.time_s;
            let peak = s.peak_force_n();
            if peak > summary.peak_force_n {
                summary.peak_force_n = peak;
                summary.peak_time_s = s.time_s;
            }
            meter.push(&s);
            for (p, &q) in summary.peak_penetration.iter_mut().zip(&s.tool_penetration) {
                *p = p.max(q);
            }
            columns::fill_row(&cols, &s, &mut row);
            for o in observers.iter_mut() {
                o.sample(&s, &row)?;
            }
            summary.samples += 1;
        }
        Ok(())
    };
    let first_step = stepper.step_count();
    let mut next_snapshot = 0.0f64;
    let mut stopped = false;
    for k in 0..=n {
        if asked_to_stop(observers) {
            stopped = true;
            break;
        }
        if let Some(every) = snapshot_every_s {
            let t = stepper.time_s();
            if t + 1e-9 * every >= next_snapshot {
                for o in observers.iter_mut() {
                    if o.state_every_s().is_some() {
                        o.state(t, stepper)?;
                    }
                }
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
        deliver(stepper.poll_samples()?, &mut summary, observers)?;
        queued?;
        let mut left = steps - first;
        while left > 0 {
            if asked_to_stop(observers) {
                stopped = true;
                break;
            }
            let piece = left.min(STOP_CHECK_STEPS);
            stepper.advance(piece)?;
            left -= piece;
        }
    }
    // Everything queued is delivered whole (after a stop too: the outputs then hold
    // complete rows).
    let finished = stepper.finish();
    deliver(stepper.poll_samples()?, &mut summary, observers)?;
    finished?;
    if stopped || stop_requested() {
        return Err(Error::Interrupted { time_s: last_t });
    }
    summary.chatter = meter.chatter().to_vec();
    summary.steps = stepper.step_count() - first_step;
    summary.wall_s = start.elapsed().as_secs_f64();
    Ok(summary)
}

/// Integration steps past which a run says how long it will take before it starts.
pub const LONG_RUN_STEPS: f64 = 1e8;

/// For a run of more than [`LONG_RUN_STEPS`] steps, what it will take: the step count and
/// the time at 5e7 link updates per second (a 2-core CPU's order); `None` for a shorter
/// one. A tiny `dt` or a huge substep count would otherwise run for hours without a word.
pub fn long_run_notice(scene: &Scene, model: &crate::model::Model) -> Option<String> {
    let steps = scene.sample_count() as f64 * model.steps_per_sample as f64;
    if steps <= LONG_RUN_STEPS {
        return None;
    }
    let hours = steps * model.lattice.link_count().max(1) as f64 / 5e7 / 3600.0;
    Some(format!(
        "{steps:.2e} integration steps of {:.3e} s for {} s simulated: at 5e7 link updates \
         per second (this CPU's order) about {hours:.1} h",
        model.h_s,
        crate::scene::validate::num(scene.simulation.duration)
    ))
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
        &mut [&mut OnSample(|s: &Sample| {
            samples.push(s.clone());
            Ok(())
        })],
    )?;
    Ok((samples, summary))
}
