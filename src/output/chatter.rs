//! Chatter: the largest second difference of each tool's force over the output samples,
//! relative to the tool's peak.
//!
//! A force that follows a smooth press changes slope slowly: between samples `h` apart its
//! second difference `|F(t+h) - 2 F(t) + F(t-h)|` is about `h^2 |F''|`, a small fraction
//! of the peak (a ramp to the peak over `T` that stops gives `h / T` once, at the corner).
//! A tool that loses and regains contact, or a penalty stiffer than the step resolves,
//! makes the force jump from one sample to the next and back: a second difference of the
//! order of the peak itself, which a hand feels as buzzing. A penalty with damping also
//! jumps by `mu v` where contact begins and a scripted tool's speed changes at its keyframe
//! corners: the figure off corners leaves out the [`CORNER_WINDOW_S`] after each.

pub use crate::keyframes::CORNER_WINDOW_S;
use crate::stepper::Sample;

/// One tool's chatter over a run (or a window of it).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct Chatter {
    /// Largest force magnitude over the samples, N.
    pub peak_n: f64,
    /// Largest second difference of the force vector over consecutive samples,
    /// `|F(t+h) - 2 F(t) + F(t-h)|`, N.
    pub second_difference_n: f64,
    /// Time of the middle sample of that second difference, s.
    pub at_s: f64,
    /// The largest second difference whose middle sample is not within the
    /// [`CORNER_WINDOW_S`] after a keyframe corner (nor after t = 0), N.
    pub off_corners_n: f64,
}

impl Chatter {
    /// The second difference as a fraction of the peak (0 for a tool that never touched).
    pub fn relative(&self) -> f64 {
        self.of_peak(self.second_difference_n)
    }

    /// The second difference off corners as a fraction of the peak.
    pub fn relative_off_corners(&self) -> f64 {
        self.of_peak(self.off_corners_n)
    }

    fn of_peak(&self, n: f64) -> f64 {
        if self.peak_n > 0.0 {
            n / self.peak_n
        } else {
            0.0
        }
    }
}

/// The largest relative chatter over a run's tools (off corners, or over the whole run).
pub fn worst(chatter: &[Chatter], off_corners: bool) -> f64 {
    chatter
        .iter()
        .map(|c| {
            if off_corners {
                c.relative_off_corners()
            } else {
                c.relative()
            }
        })
        .fold(0.0, f64::max)
}

/// Measures every tool's [`Chatter`] as samples arrive, in order.
#[derive(Debug, Clone, Default)]
pub struct ChatterMeter {
    /// Per tool: the last two forces (oldest first), N, with the newer one's time, s.
    last: Vec<([[f64; 3]; 2], f64)>,
    seen: u64,
    corners_s: Vec<f64>,
    chatter: Vec<Chatter>,
}

impl ChatterMeter {
    /// A meter for samples of `tools` tools whose scripted motions have corners at
    /// `corners_s` (s; t = 0 is always one).
    pub fn new(tools: usize, corners_s: &[f64]) -> ChatterMeter {
        let mut corners_s = corners_s.to_vec();
        corners_s.push(0.0);
        ChatterMeter {
            last: vec![([[0.0; 3]; 2], 0.0); tools],
            seen: 0,
            corners_s,
            chatter: vec![Chatter::default(); tools],
        }
    }

    /// The next sample in time order.
    pub fn push(&mut self, sample: &Sample) {
        for (i, f) in sample.tool_force_n.iter().enumerate().take(self.last.len()) {
            let c = &mut self.chatter[i];
            let magnitude = norm(f);
            if magnitude > c.peak_n {
                c.peak_n = magnitude;
            }
            let ([a, b], t_b) = self.last[i];
            let near_corner = self
                .corners_s
                .iter()
                .any(|&c| t_b >= c - 1e-9 && t_b <= c + CORNER_WINDOW_S + 1e-9);
            if self.seen >= 2 {
                let d = [
                    f[0] - 2.0 * b[0] + a[0],
                    f[1] - 2.0 * b[1] + a[1],
                    f[2] - 2.0 * b[2] + a[2],
                ];
                let d = norm(&d);
                if d > c.second_difference_n {
                    c.second_difference_n = d;
                    c.at_s = t_b;
                }
                if !near_corner && d > c.off_corners_n {
                    c.off_corners_n = d;
                }
            }
            self.last[i] = ([b, *f], sample.time_s);
        }
        self.seen += 1;
    }

    /// Every tool's chatter over the samples pushed so far, in the scene's tool order.
    pub fn chatter(&self) -> &[Chatter] {
        &self.chatter
    }
}

fn norm(v: &[f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Every tool's chatter over the samples whose time lies in `[from_s, to_s]`, relative to
/// the peak over the same samples (no corners but t = 0).
pub fn chatter_between(samples: &[Sample], from_s: f64, to_s: f64) -> Vec<Chatter> {
    let tools = samples.first().map_or(0, |s| s.tool_force_n.len());
    let mut meter = ChatterMeter::new(tools, &[]);
    for s in samples
        .iter()
        .filter(|s| s.time_s >= from_s && s.time_s <= to_s)
    {
        meter.push(s);
    }
    meter.chatter
}

/// Every tool's chatter over all of `samples`.
pub fn chatter(samples: &[Sample]) -> Vec<Chatter> {
    chatter_between(samples, f64::NEG_INFINITY, f64::INFINITY)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, fx: f64) -> Sample {
        Sample {
            time_s: t,
            step: 0,
            tool_force_n: vec![[fx, 0.0, 0.0]],
            tool_penetration: vec![0.0],
            tool_point_m: vec![None],
            tool_torque_n_m: vec![[0.0; 3]],
            constraint_force_n: vec![],
            max_displacement_m: 0.0,
            max_speed_m_s: 0.0,
        }
    }

    /// A quadratic force has the second difference `2 a h^2` everywhere; a ramp that stops
    /// has `slope * h` at its corner; an alternating force has four times its amplitude.
    #[test]
    fn second_differences_of_known_waveforms() {
        let h = 1e-3;
        let quad: Vec<Sample> = (0..=100)
            .map(|k| {
                let t = k as f64 * h;
                sample(t, 3.0 * t * t)
            })
            .collect();
        let c = chatter(&quad)[0];
        assert!((c.second_difference_n - 6.0 * h * h).abs() < 1e-15, "{c:?}");
        assert!((c.peak_n - 0.03).abs() < 1e-15);

        let ramp: Vec<Sample> = (0..=100)
            .map(|k| {
                let t = k as f64 * h;
                sample(t, 2.0 * t.min(0.05))
            })
            .collect();
        let c = chatter(&ramp)[0];
        assert!((c.second_difference_n - 2.0 * h).abs() < 1e-12, "{c:?}");
        assert!((c.at_s - 0.05).abs() < 1e-12, "{c:?}");
        assert!((c.relative() - 0.02).abs() < 1e-10, "{c:?}");
        assert_eq!(
            c.off_corners_n, c.second_difference_n,
            "0.05 s is no corner here"
        );
        let mut meter = ChatterMeter::new(1, &[0.05]);
        ramp.iter().for_each(|s| meter.push(s));
        let c = meter.chatter()[0];
        assert!(
            c.off_corners_n < 1e-12,
            "a ramp is straight off its corner: {c:?}"
        );

        let buzz: Vec<Sample> = (0..=100)
            .map(|k| {
                sample(
                    k as f64 * h,
                    1.0 + 0.1 * if k % 2 == 0 { 1.0 } else { -1.0 },
                )
            })
            .collect();
        let c = chatter(&buzz)[0];
        assert!((c.second_difference_n - 0.4).abs() < 1e-12, "{c:?}");
        let window = chatter_between(&buzz, 0.0, 0.0015)[0];
        assert_eq!(
            window.second_difference_n, 0.0,
            "two samples have no second difference"
        );
    }

    /// A tool that never touches reports zero, not NaN.
    #[test]
    fn an_untouched_tool_has_no_chatter() {
        let idle: Vec<Sample> = (0..10).map(|k| sample(k as f64 * 1e-3, 0.0)).collect();
        let c = chatter(&idle)[0];
        assert_eq!(c.relative(), 0.0);
        assert_eq!(c.peak_n, 0.0);
    }
}
