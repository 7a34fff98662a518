//! Piecewise-linear keyframe tracks: `[t, x, y, z]` rows, strictly increasing in `t`.
//! Before the first key the first value holds; after the last key the last value holds.

/// Seconds after a keyframe corner (a tool or constraint changing speed) in which the force
/// may change steeply by design: left out of the sweep's error off corners and of the
/// chatter off corners.
pub const CORNER_WINDOW_S: f64 = 0.010;

/// A validated piecewise-linear track of 3-vectors over time (s).
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    times_s: Vec<f64>,
    values: Vec<[f64; 3]>,
}

impl Track {
    /// Builds a track from `[t, x, y, z]` rows. The caller has validated that the rows are
    /// non-empty, finite and strictly increasing in time (see `scene::validate`).
    pub fn new(rows: &[[f64; 4]]) -> Self {
        Track {
            times_s: rows.iter().map(|r| r[0]).collect(),
            values: rows.iter().map(|r| [r[1], r[2], r[3]]).collect(),
        }
    }

    /// A track that holds one value for all time.
    pub fn constant(v: [f64; 3]) -> Self {
        Track {
            times_s: vec![0.0],
            values: vec![v],
        }
    }

    /// The value at time `t_s` (s), linearly interpolated.
    pub fn at(&self, t_s: f64) -> [f64; 3] {
        let n = self.times_s.len();
        if t_s <= self.times_s[0] {
            return self.values[0];
        }
        if t_s >= self.times_s[n - 1] {
            return self.values[n - 1];
        }
        // First key strictly after t.
        let j = self.times_s.partition_point(|&k| k <= t_s);
        let (t0, t1) = (self.times_s[j - 1], self.times_s[j]);
        let w = (t_s - t0) / (t1 - t0);
        let (a, b) = (self.values[j - 1], self.values[j]);
        [
            a[0] + w * (b[0] - a[0]),
            a[1] + w * (b[1] - a[1]),
            a[2] + w * (b[2] - a[2]),
        ]
    }

    /// The mean velocity (units/s) over `[t_s, t_s + h_s]`: the chord slope. For a
    /// piecewise-linear track sampled on steps that land on its keys, this is exact.
    pub fn chord_velocity(&self, t_s: f64, h_s: f64) -> [f64; 3] {
        let a = self.at(t_s);
        let b = self.at(t_s + h_s);
        [
            (b[0] - a[0]) / h_s,
            (b[1] - a[1]) / h_s,
            (b[2] - a[2]) / h_s,
        ]
    }

    /// The keys' times, s.
    pub fn key_times_s(&self) -> &[f64] {
        &self.times_s
    }

    /// Time of the last key, s.
    pub fn end_time_s(&self) -> f64 {
        *self.times_s.last().expect("track is never empty")
    }
}

/// The quaternion `[w, x, y, z]` (the order of scene files, devices and poses) as glam's.
pub fn quat_wxyz(q: [f64; 4]) -> glam::DQuat {
    glam::DQuat::from_xyzw(q[1], q[2], q[3], q[0])
}

/// glam's quaternion as `[w, x, y, z]`.
pub fn wxyz(q: glam::DQuat) -> [f64; 4] {
    [q.w, q.x, q.y, q.z]
}

/// A validated orientation track: `[t, w, x, y, z]` quaternion keys (tool frame to world),
/// normalised, interpolated by slerp (the shorter way), held before the first key and
/// after the last.
#[derive(Debug, Clone, PartialEq)]
pub struct OrientationTrack {
    times_s: Vec<f64>,
    values: Vec<glam::DQuat>,
}

impl OrientationTrack {
    /// From `[t, w, x, y, z]` rows (validated: non-empty, finite, increasing, non-zero).
    pub fn new(rows: &[[f64; 5]]) -> Self {
        OrientationTrack {
            times_s: rows.iter().map(|r| r[0]).collect(),
            values: rows
                .iter()
                .map(|r| quat_wxyz([r[1], r[2], r[3], r[4]]).normalize())
                .collect(),
        }
    }

    /// No rotation, for all time.
    pub fn identity() -> Self {
        OrientationTrack {
            times_s: vec![0.0],
            values: vec![glam::DQuat::IDENTITY],
        }
    }

    /// The keys' times, s.
    pub fn key_times_s(&self) -> &[f64] {
        &self.times_s
    }

    /// The orientation at `t_s` (s).
    pub fn at(&self, t_s: f64) -> glam::DQuat {
        let n = self.times_s.len();
        if t_s <= self.times_s[0] {
            return self.values[0];
        }
        if t_s >= self.times_s[n - 1] {
            return self.values[n - 1];
        }
        let j = self.times_s.partition_point(|&k| k <= t_s);
        let (t0, t1) = (self.times_s[j - 1], self.times_s[j]);
        self.values[j - 1].slerp(self.values[j], (t_s - t0) / (t1 - t0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_slerps() {
        let half = std::f64::consts::FRAC_1_SQRT_2;
        let t = OrientationTrack::new(&[[0.0, 1.0, 0.0, 0.0, 0.0], [1.0, half, 0.0, 0.0, half]]);
        let q = t.at(0.5);
        let x = q * glam::DVec3::X;
        let a = std::f64::consts::FRAC_PI_4;
        assert!((x - glam::DVec3::new(a.cos(), a.sin(), 0.0)).length() < 1e-12);
        assert_eq!(t.at(5.0), t.at(1.0));
    }

    #[test]
    fn interpolates_and_holds() {
        let t = Track::new(&[[1.0, 0.0, 0.0, 0.0], [2.0, 2.0, -2.0, 4.0]]);
        assert_eq!(t.at(0.0), [0.0, 0.0, 0.0]);
        assert_eq!(t.at(1.5), [1.0, -1.0, 2.0]);
        assert_eq!(t.at(9.0), [2.0, -2.0, 4.0]);
        let v = t.chord_velocity(1.25, 0.5);
        assert!((v[0] - 2.0).abs() < 1e-12 && (v[2] - 4.0).abs() < 1e-12);
        assert_eq!(t.chord_velocity(5.0, 0.1), [0.0, 0.0, 0.0]);
    }
}
