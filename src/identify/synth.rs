//! Synthetic measurements: a scene's force waveform, resampled and with optional noise, in
//! the CSV shape of a texture analyser (`Time (s)`, `Force (N)`, `Distance (mm)`).

use std::path::Path;

use super::fit::simulate;
use super::measured::{Measured, interpolate};
use crate::error::{Error, Result};
use crate::scene::Scene;

/// Samples a synthetic measurement holds at most (three f64 columns each).
pub const MAX_SAMPLES: usize = 10_000_000;

/// Settings of a synthetic measurement.
#[derive(Debug, Clone)]
pub struct SynthOptions {
    /// Samples per second, Hz.
    pub rate_hz: f64,
    /// Standard deviation of the added Gaussian noise, N.
    pub noise_n: f64,
    /// Seed of the noise.
    pub seed: u64,
    /// Tool whose force is recorded.
    pub tool: usize,
    /// Record until this time, s (default: the scene's duration).
    pub until_s: Option<f64>,
    /// The testing machine's compliance, m/N: each tool stands back from its keyframed
    /// path by this times its force, while the distance column records the path (the
    /// crosshead). 0 for a rigid machine (see [`super::compliance`]).
    pub compliance_m_per_n: f64,
}

impl Default for SynthOptions {
    fn default() -> Self {
        SynthOptions {
            rate_hz: 100.0,
            noise_n: 0.0,
            seed: 1,
            tool: 0,
            until_s: None,
            compliance_m_per_n: 0.0,
        }
    }
}

/// Gaussian noise from SplitMix64 and the Box-Muller transform (reproducible by seed).
struct Noise(u64);

impl Noise {
    fn uniform(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    fn gaussian(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}

/// The largest noise `synthesize` adds, N.
pub const MAX_NOISE_N: f64 = 1000.0;

/// Simulates `scene` and samples its force (and the tool's travel along its normal).
pub fn synthesize(scene: &Scene, o: &SynthOptions) -> Result<Measured> {
    if !(o.rate_hz > 0.0 && o.rate_hz.is_finite()) {
        return Err(Error::BadOption {
            option: "synth --rate".into(),
            message: format!(
                "{} Hz: must be a positive number of samples per second",
                crate::scene::validate::num(o.rate_hz)
            ),
        });
    }
    if !(o.noise_n >= 0.0 && o.noise_n.is_finite()) {
        return Err(Error::BadOption {
            option: "synth --noise".into(),
            message: format!(
                "{} N: must be zero or a positive standard deviation in N",
                crate::scene::validate::num(o.noise_n)
            ),
        });
    }
    if o.noise_n > MAX_NOISE_N {
        return Err(Error::BadOption {
            option: "synth --noise".into(),
            message: format!(
                "{} N: at most {MAX_NOISE_N} N (noise a thousand times a dough sample's \
                 forces of a few newtons is no measurement)",
                crate::scene::validate::num(o.noise_n)
            ),
        });
    }
    super::compliance::check(o.compliance_m_per_n, "synth --compliance")?;
    let until = o.until_s.unwrap_or(scene.simulation.duration);
    if !(until > 0.0 && until.is_finite()) {
        return Err(Error::BadOption {
            option: "synth --until".into(),
            message: format!("{until} s: must be a positive number of seconds"),
        });
    }
    let samples = until * o.rate_hz;
    if samples > MAX_SAMPLES as f64 {
        return Err(Error::BadOption {
            option: "synth --rate".into(),
            message: format!(
                "{} Hz for {until} s is {samples:.3e} samples, over {MAX_SAMPLES} (about {} MiB \
                 of memory): lower the rate",
                o.rate_hz,
                MAX_SAMPLES * 24 / (1 << 20)
            ),
        });
    }
    let (ts, fs) = if o.compliance_m_per_n == 0.0 {
        simulate(scene, o.tool, until)?
    } else {
        super::compliance::trace(scene, o.tool, o.compliance_m_per_n, until)?
    };
    let tool = &scene.tools[o.tool];
    let normal = tool.push_direction().unwrap_or([1.0, 0.0, 0.0]);
    let l = 1.0;
    let track = crate::keyframes::Track::new(&tool.keyframes);
    let p0 = track.at(0.0);
    let mut noise = Noise(o.seed);
    let n = (until * o.rate_hz).floor() as usize;
    let mut m = Measured {
        time_s: Vec::with_capacity(n + 1),
        force_n: Vec::with_capacity(n + 1),
        displacement_m: Some(Vec::with_capacity(n + 1)),
    };
    for i in 0..=n {
        let t = i as f64 / o.rate_hz;
        let p = track.at(t);
        let travel =
            ((p[0] - p0[0]) * normal[0] + (p[1] - p0[1]) * normal[1] + (p[2] - p0[2]) * normal[2])
                / l;
        m.time_s.push(t);
        m.force_n
            .push(interpolate(&ts, &fs, t) + o.noise_n * noise.gaussian());
        if let Some(d) = m.displacement_m.as_mut() {
            d.push(travel);
        }
    }
    Ok(m)
}

/// Writes a measurement as `Time (s),Force (N),Distance (mm)`.
pub fn write_csv(m: &Measured, path: &Path) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let out = |e: csv::Error| Error::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    w.write_record(["Time (s)", "Force (N)", "Distance (mm)"])
        .map_err(out)?;
    for i in 0..m.time_s.len() {
        let d = m.displacement_m.as_ref().map_or(0.0, |d| d[i] * 1e3);
        w.write_record([
            format!("{}", m.time_s[i]),
            format!("{:.6}", m.force_n[i]),
            format!("{d:.6}"),
        ])
        .map_err(out)?;
    }
    let bytes = w.into_inner().map_err(|e| Error::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    })?;
    crate::output::atomic::write(path, &bytes)
}
