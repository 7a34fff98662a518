//! From the device to the scene: the `[haptic]` mapping of positions, velocities and
//! orientations ([`DeviceMap`]), and the buttons ([`Buttons`]): a clutch that lets the
//! stylus move without moving the tool and re-indexes the workspace on release (as
//! CHAI3D's examples do), and a toggle that pauses the force.

use glam::{DQuat, DVec3};

/// Device frame to scene frame: `scene = offset + scale * rotation * device`; a stylus
/// orientation `q` (device frame) turns the tool to `rotation * q * rotation^-1 * base`, so
/// the stylus at rest (identity) leaves the tool at its keyframed orientation `base` and a
/// turn of the stylus about a device axis turns the tool about that axis seen in the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeviceMap {
    /// Scene metres per device metre.
    pub scale: f64,
    /// Scene position of the device origin, m.
    pub offset_m: DVec3,
    /// Device axes to scene axes.
    pub rotation: DQuat,
    /// The tool's orientation for the stylus at identity (its keyframed orientation at the
    /// session's start).
    pub base_orientation: DQuat,
}

impl DeviceMap {
    /// A device position (m) in the scene, m.
    pub fn position(&self, p: [f64; 3]) -> DVec3 {
        self.offset_m + self.scale * (self.rotation * DVec3::from_array(p))
    }

    /// A device velocity (m/s) in the scene, m/s.
    pub fn velocity(&self, v: [f64; 3]) -> DVec3 {
        self.scale * (self.rotation * DVec3::from_array(v))
    }

    /// A scene position (m) in the device frame, m.
    pub fn to_device(&self, p: DVec3) -> DVec3 {
        self.rotation.inverse() * ((p - self.offset_m) / self.scale)
    }

    /// The tool's orientation in the scene for a stylus orientation `q` (`[w, x, y, z]`,
    /// device frame).
    pub fn orientation(&self, q: [f64; 4]) -> DQuat {
        let q = quat(q);
        (self.rotation * q * self.rotation.inverse() * self.base_orientation).normalize()
    }

    /// A scene vector (a force, N, or a torque, N*m) in the device frame.
    pub fn vector_to_device(&self, v: DVec3) -> DVec3 {
        self.rotation.inverse() * v
    }
}

pub use crate::keyframes::wxyz;

/// A `[w, x, y, z]` quaternion as glam's, normalised (identity for a zero one).
pub fn quat(q: [f64; 4]) -> DQuat {
    let g = crate::keyframes::quat_wxyz(q);
    if g.length_squared() > 0.0 {
        g.normalize()
    } else {
        DQuat::IDENTITY
    }
}

/// The tool's pose in the scene as the device asks for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScenePose {
    /// Position, m.
    pub position_m: DVec3,
    /// Velocity, m/s.
    pub velocity_m_s: DVec3,
    /// Orientation (tool frame to scene), where the device reports one.
    pub orientation: Option<DQuat>,
    /// Angular velocity, rad/s (scene frame).
    pub angular_velocity_rad_s: DVec3,
}

/// What the buttons do this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ButtonEffect {
    /// The clutch is held: the tool stays where it was, the force is off.
    pub clutched: bool,
    /// The force is paused (toggled by the pause button).
    pub paused: bool,
}

/// The clutch and the pause toggle (button masks; 0 disables one).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Buttons {
    clutch_mask: u32,
    pause_mask: u32,
    /// The pause button was held at the previous tick (a toggle acts on the press).
    pause_was_held: bool,
    paused: bool,
    /// While clutched, the pose the tool is held at.
    frozen: Option<ScenePose>,
    /// Added to the mapped position since the last re-index, m.
    shift_m: DVec3,
    /// Turns the mapped orientation since the last re-index.
    turn: DQuat,
}

impl Buttons {
    /// Clutch on the buttons of `clutch_mask`, pause toggle on `pause_mask`.
    pub fn new(clutch_mask: u32, pause_mask: u32) -> Buttons {
        Buttons {
            clutch_mask,
            pause_mask,
            turn: DQuat::IDENTITY,
            ..Buttons::default()
        }
    }

    /// The pose the tool is to follow for the mapped device pose `dev` with `buttons` held.
    /// While the clutch is held the tool keeps the pose it had when the clutch closed (at
    /// rest); on release the workspace is re-indexed: position and orientation offsets
    /// make the tool go on from there.
    pub fn apply(&mut self, dev: ScenePose, buttons: u32) -> (ScenePose, ButtonEffect) {
        let pause_held = buttons & self.pause_mask != 0;
        if pause_held && !self.pause_was_held {
            self.paused = !self.paused;
        }
        self.pause_was_held = pause_held;
        let clutched = buttons & self.clutch_mask != 0;
        if !clutched && let Some(f) = self.frozen.take() {
            // Re-index: the tool goes on from where the clutch held it.
            self.shift_m = f.position_m - dev.position_m;
            if let (Some(qf), Some(qd)) = (f.orientation, dev.orientation) {
                self.turn = (qf * qd.inverse()).normalize();
            }
        }
        let shifted = ScenePose {
            position_m: dev.position_m + self.shift_m,
            velocity_m_s: dev.velocity_m_s,
            orientation: dev.orientation.map(|q| (self.turn * q).normalize()),
            angular_velocity_rad_s: self.turn * dev.angular_velocity_rad_s,
        };
        let out = if clutched {
            *self.frozen.get_or_insert(ScenePose {
                velocity_m_s: DVec3::ZERO,
                angular_velocity_rad_s: DVec3::ZERO,
                ..shifted
            })
        } else {
            shifted
        };
        (
            out,
            ButtonEffect {
                clutched,
                paused: self.paused,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f64, angle: f64) -> ScenePose {
        ScenePose {
            position_m: DVec3::new(x, 0.0, 0.0),
            velocity_m_s: DVec3::X,
            orientation: Some(DQuat::from_rotation_z(angle)),
            angular_velocity_rad_s: DVec3::Z,
        }
    }

    #[test]
    fn the_clutch_holds_the_tool_and_reindexes_on_release() {
        let mut b = Buttons::new(1, 2);
        let (p, e) = b.apply(pose(0.01, 0.1), 0);
        assert_eq!(p.position_m.x, 0.01);
        assert!(!e.clutched && !e.paused);
        // Clutch: the device moves 3 cm and turns 0.5 rad; the tool stays, at rest.
        let (p, e) = b.apply(pose(0.02, 0.2), 1);
        assert!(e.clutched);
        assert_eq!(p.position_m.x, 0.02);
        let (p, _) = b.apply(pose(0.05, 0.7), 1);
        assert_eq!(p.position_m.x, 0.02);
        assert_eq!(p.velocity_m_s, DVec3::ZERO);
        // Released: it goes on from where it was held, moving with the device again.
        let (p, e) = b.apply(pose(0.05, 0.7), 0);
        assert!(!e.clutched);
        assert!((p.position_m.x - 0.02).abs() < 1e-15);
        let q = p.orientation.unwrap();
        assert!(q.angle_between(DQuat::from_rotation_z(0.2)) < 1e-12);
        let (p, _) = b.apply(pose(0.06, 0.8), 0);
        assert!((p.position_m.x - 0.03).abs() < 1e-15);
        assert!(
            p.orientation
                .unwrap()
                .angle_between(DQuat::from_rotation_z(0.3))
                < 1e-12
        );
    }

    #[test]
    fn the_pause_button_toggles_on_each_press() {
        let mut b = Buttons::new(1, 2);
        let seq = [0, 2, 2, 0, 0, 2, 0];
        let paused: Vec<bool> = seq
            .iter()
            .map(|&m| b.apply(pose(0.0, 0.0), m).1.paused)
            .collect();
        assert_eq!(paused, [false, true, true, true, true, false, false]);
    }

    #[test]
    fn a_stylus_turn_turns_the_tool_about_the_same_scene_axis() {
        // Device z is scene -y (a quarter turn about x).
        let map = DeviceMap {
            scale: 1.0,
            offset_m: DVec3::ZERO,
            rotation: DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2),
            base_orientation: DQuat::from_rotation_y(0.3),
        };
        assert!(
            map.orientation([1.0, 0.0, 0.0, 0.0])
                .angle_between(map.base_orientation)
                < 1e-12
        );
        let turned = map.orientation(wxyz(DQuat::from_rotation_z(0.5)));
        let expect = DQuat::from_rotation_y(-0.5) * DQuat::from_rotation_y(0.3);
        assert!(turned.angle_between(expect) < 1e-12);
    }
}
