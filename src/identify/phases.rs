//! Splitting a compression test into its loading, holding and unloading phases
//! (PAPER.md sections 4 and 5).

use super::measured::Measured;
use crate::scene::Scene;

/// Phase time windows, s: `(start, end)` each.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Phases {
    /// The tool moves into the object.
    pub loading: (f64, f64),
    /// The tool is still.
    pub holding: (f64, f64),
    /// The tool goes back (not used for identification); empty when not recorded.
    pub unloading: (f64, f64),
}

/// Phases from the first tool's keyframes: loading is the first stretch of motion, holding
/// the rest that follows, unloading the next motion. Windows are clipped to
/// `[0, end_s]`. `None` when the tool never moves, or never stops.
pub fn from_scene(scene: &Scene, end_s: f64) -> Option<Phases> {
    let k = &scene.tools.first()?.keyframes;
    let moving = |w: &[[f64; 4]]| (1..4).any(|c| (w[1][c] - w[0][c]).abs() > 1e-15);
    let segs: Vec<(f64, f64, bool)> = k
        .windows(2)
        .map(|w| (w[0][0], w[1][0], moving(w)))
        .collect();
    let first = segs.iter().position(|s| s.2)?;
    let mut i = first;
    while i < segs.len() && segs[i].2 {
        i += 1;
    }
    let load = (segs[first].0, segs[i.min(segs.len()) - 1].1);
    let hold_end = segs[i..].iter().find(|s| s.2).map_or(end_s, |s| s.0);
    let clip = |t: f64| t.min(end_s).max(0.0);
    Some(Phases {
        loading: (clip(load.0), clip(load.1)),
        holding: (clip(load.1), clip(hold_end)),
        unloading: (clip(hold_end), end_s.max(clip(hold_end))),
    })
}

/// Phases from measured data: from the displacement when the file has it (moving where the
/// speed exceeds 5 % of its largest value), else from the force (loading up to the peak,
/// holding to the end: the paper recorded until just before unloading).
pub fn from_data(m: &Measured) -> Phases {
    let end = *m.time_s.last().unwrap_or(&0.0);
    let start = m.time_s[0];
    if let Some(d) = &m.displacement_m {
        let speed: Vec<f64> = (1..d.len())
            .map(|i| ((d[i] - d[i - 1]) / (m.time_s[i] - m.time_s[i - 1])).abs())
            .collect();
        let vmax = speed.iter().cloned().fold(0.0, f64::max);
        if vmax > 0.0 {
            let moving = |i: usize| speed[i] > 0.05 * vmax;
            if let Some(a) = (0..speed.len()).find(|&i| moving(i)) {
                let b = (a..speed.len())
                    .find(|&i| !moving(i))
                    .unwrap_or(speed.len());
                let c = (b..speed.len()).find(|&i| moving(i)).unwrap_or(speed.len());
                let t = |i: usize| m.time_s[i.min(m.time_s.len() - 1)];
                return Phases {
                    loading: (t(a), t(b)),
                    holding: (t(b), t(c)),
                    unloading: (t(c), end),
                };
            }
        }
    }
    let peak = m
        .force_n
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(0, |(i, _)| i);
    let tp = m.time_s[peak];
    Phases {
        loading: (start, tp),
        holding: (tp, end),
        unloading: (end, end),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_phases_match_the_protocol() {
        let p = from_scene(&Scene::default_scene(), 5.0).unwrap();
        assert_eq!(p.loading, (0.0, 1.0));
        assert_eq!(p.holding, (1.0, 3.0));
        assert_eq!(p.unloading, (3.0, 5.0));
        let p = from_scene(&Scene::default_scene(), 2.5).unwrap();
        assert_eq!(p.holding, (1.0, 2.5));
    }

    #[test]
    fn phases_from_displacement_and_from_force() {
        let t: Vec<f64> = (0..=400).map(|i| i as f64 * 0.01).collect();
        let d: Vec<f64> = t
            .iter()
            .map(|&t| {
                if t < 1.0 {
                    0.02 * t
                } else if t < 3.0 {
                    0.02
                } else {
                    0.02 - 0.02 * (t - 3.0)
                }
            })
            .collect();
        let f: Vec<f64> = t
            .iter()
            .map(|&t| if t < 1.0 { t } else { (-(t - 1.0)).exp() })
            .collect();
        let m = Measured {
            time_s: t.clone(),
            force_n: f.clone(),
            displacement_m: Some(d),
        };
        let p = from_data(&m);
        assert!(
            (p.loading.0 - 0.0).abs() < 0.011 && (p.loading.1 - 1.0).abs() < 0.011,
            "{p:?}"
        );
        assert!((p.holding.1 - 3.0).abs() < 0.011, "{p:?}");
        let m = Measured {
            time_s: t,
            force_n: f,
            displacement_m: None,
        };
        let p = from_data(&m);
        assert!(
            (p.loading.1 - 1.0).abs() < 0.011 && p.holding.1 == 4.0,
            "{p:?}"
        );
    }
}
