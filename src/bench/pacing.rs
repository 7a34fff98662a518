//! `rheotouch bench --pacing`: the servo loop's timing judged against the machine's. A bare
//! pacing loop (the servo's own pacing, [`HapticDevice::serve`], around a tick that does
//! nothing) and the servo loop of a haptic session on the default scene run in turn,
//! interleaved round by round, optionally with busy threads beside them; each round
//! reports the same statistics (overruns per minute: periods over 1.5 targets; period
//! jitter, `|period - target|`, median, 99th percentile and largest). On a shared VM both
//! vary from run to run by orders of magnitude; only the pair, measured in the same minutes,
//! says whether the servo loses ticks the machine would have given it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::error::{Error, Result};
use crate::haptics::device::{DeviceSpecs, DeviceState, HapticDevice, Wrench};
use crate::haptics::servo::TickTiming;
use crate::haptics::{HapticSetup, ScriptedDevice, run_session};
use crate::scene::Scene;

/// One round of one loop.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct PacingRow {
    /// 1, 2, ...
    pub round: usize,
    /// `"bare"` (pacing only) or `"servo"` (a haptic session's servo loop).
    pub kind: String,
    /// Busy threads running beside it.
    pub load_threads: usize,
    /// Its length, s.
    pub seconds: f64,
    /// Ticks run.
    pub ticks: u64,
    /// Periods longer than 1.5 targets.
    pub overruns: u64,
    /// Per minute.
    pub overruns_per_min: f64,
    /// Period jitter `|period - target|`: median, us.
    pub jitter_p50_us: f64,
    /// 99th percentile, us.
    pub jitter_p99_us: f64,
    /// Largest, us.
    pub jitter_max_us: f64,
}

/// A device that does nothing: its reads give the time, its writes go nowhere.
struct NullDevice {
    start: Instant,
}

impl HapticDevice for NullDevice {
    fn specs(&self) -> DeviceSpecs {
        DeviceSpecs::phantom_touch()
    }
    fn open(&mut self) -> Result<()> {
        self.start = Instant::now();
        Ok(())
    }
    fn read(&mut self) -> Result<DeviceState> {
        Ok(DeviceState {
            time_s: self.start.elapsed().as_secs_f64(),
            ..DeviceState::default()
        })
    }
    fn write_force(&mut self, _force_n: [f64; 3]) -> Result<()> {
        Ok(())
    }
    fn close(&mut self) -> Result<()> {
        Ok(())
    }
}

/// The bare pacing loop at `rate_hz` for `seconds`: ticks, overruns and the period
/// jitter's median, 99th percentile and largest (us), timed as the servo loop times itself.
pub fn bare_round(rate_hz: f64, seconds: f64) -> Result<(u64, u64, [f64; 3])> {
    let mut timing = TickTiming::new();
    let target = 1.0 / rate_hz;
    let mut ticks = 0u64;
    let mut last: Option<Instant> = None;
    let start = Instant::now();
    let mut device = NullDevice { start };
    device.open()?;
    let mut tick = |_r: Result<DeviceState>| {
        let now = Instant::now();
        if let Some(l) = last {
            timing.period((now - l).as_secs_f64(), target);
        }
        last = Some(now);
        ticks += 1;
        (Wrench::ZERO, start.elapsed().as_secs_f64() < seconds)
    };
    device.serve(rate_hz, &mut tick)?;
    let (p50, p99, max) = timing.jitter_us();
    Ok((ticks, timing.overruns, [p50, p99, max]))
}

/// Runs `rounds` rounds of `seconds` each: the bare loop, then the servo loop of a
/// scripted session on `scene` (CPU physics, a wide lag limit so that a slow round is
/// measured, not stopped), with `load_threads` busy threads beside both.
pub fn pacing_bench(
    scene: &Scene,
    seconds: f64,
    rounds: usize,
    load_threads: usize,
) -> Result<Vec<PacingRow>> {
    if !(seconds > 0.0 && seconds.is_finite()) || rounds == 0 {
        return Err(Error::invalid(
            "pacing",
            "needs a positive length and at least one round",
        ));
    }
    let mut scene = scene.clone();
    let mut h = scene.haptic.clone().unwrap_or_default();
    h.max_lag = Some(1e6);
    scene.haptic = Some(h);
    scene.simulation.duration = scene.simulation.duration.max(seconds);
    let busy = Arc::new(AtomicBool::new(true));
    let load: Vec<_> = (0..load_threads)
        .map(|_| {
            let busy = busy.clone();
            std::thread::spawn(move || {
                let mut x = 1u64;
                while busy.load(Ordering::Relaxed) {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                }
                x
            })
        })
        .collect();
    let out = (|| {
        let mut rows = Vec::new();
        for round in 1..=rounds {
            let specs = DeviceSpecs::phantom_touch();
            let setup = HapticSetup::new(&scene, &specs)?;
            let (ticks, overruns, j) = bare_round(setup.settings.rate_hz, seconds)?;
            rows.push(PacingRow {
                round,
                kind: "bare".into(),
                load_threads,
                seconds,
                ticks,
                overruns,
                overruns_per_min: overruns as f64 * 60.0 / seconds,
                jitter_p50_us: j[0],
                jitter_p99_us: j[1],
                jitter_max_us: j[2],
            });
            let device = ScriptedDevice::replaying_tool(&scene, &setup, specs);
            let stepper = Box::new(crate::CpuStepper::new(crate::Model::from_scene(&scene)?));
            let r = run_session(
                stepper,
                Box::new(device),
                &setup,
                Some(seconds),
                Arc::new(AtomicBool::new(false)),
                false,
            )?;
            let s = r.stats;
            rows.push(PacingRow {
                round,
                kind: "servo".into(),
                load_threads,
                seconds: s.duration_s,
                ticks: s.ticks,
                overruns: s.overruns,
                overruns_per_min: s.overruns_per_min,
                jitter_p50_us: s.jitter_p50_us,
                jitter_p99_us: s.jitter_p99_us,
                jitter_max_us: s.jitter_max_us,
            });
        }
        Ok(rows)
    })();
    busy.store(false, Ordering::Relaxed);
    for l in load {
        let _ = l.join();
    }
    out
}
