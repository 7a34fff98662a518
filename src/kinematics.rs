//! The one source of a step's kinematics: where each tool and each constrained node is,
//! and how fast it moves, at a time `t_s` (s), from the keyframes or from a live pose set
//! through [`crate::Stepper::set_tool_state`]. The CPU stepper, its implicit integrator
//! and the GPU's per-step upload all ask these functions, so the backends cannot drift.
//!
//! Velocities follow symplectic Euler's meaning: the velocity at `t` is the chord velocity
//! over the step that ended there, `(x(t) - x(t - h)) / h`; a live pose carries its own
//! velocity and is moved on along it ([`ToolState::position_at`]).

use glam::DVec3;

use crate::contact::ToolPose;
use crate::model::{Model, ToolSlot};
use crate::stepper::ToolState;

/// Plate `i`'s position (m) and velocity (m/s) at `t_s`; `live` overrides its keyframes.
pub fn plate_state(
    model: &Model,
    live: Option<ToolState>,
    i: usize,
    t_s: f64,
) -> ([f64; 3], [f64; 3]) {
    let h = model.h_s;
    let p = &model.plates[i];
    match live {
        Some(s) => (s.position_at(t_s), s.velocity_m_s),
        None => (p.track.at(t_s), p.track.chord_velocity(t_s - h, h)),
    }
}

/// Plate `i`'s position at `t_s`, m.
pub fn plate_position(model: &Model, live: Option<ToolState>, i: usize, t_s: f64) -> [f64; 3] {
    match live {
        Some(s) => s.position_at(t_s),
        None => model.plates[i].track.at(t_s),
    }
}

/// Distance or volume tool `i`'s pose at `t_s`; `live` overrides its position and velocity,
/// and its orientation where it carries one (else the keyframed orientation holds).
pub fn contact_pose(model: &Model, live: Option<ToolState>, i: usize, t_s: f64) -> ToolPose {
    let mut pose = model.contact_tools[i].pose_at(t_s, model.h_s);
    if let Some(s) = live {
        pose.position_m = DVec3::from_array(s.position_at(t_s));
        pose.velocity_m_s = DVec3::from_array(s.velocity_m_s);
        if let Some(q) = s.orientation_at(t_s) {
            pose.rotation = q;
        }
    }
    pose
}

/// Constraint `c`'s prescribed displacement (m) at `t_s` and velocity (m/s): the chord
/// velocity over the step that starts at `start_s` and ends at `t_s` (both given, so that
/// each caller keeps the exact times it steps on).
pub fn constraint_state(model: &Model, c: usize, t_s: f64, start_s: f64) -> ([f64; 3], [f64; 3]) {
    let track = &model.constraints[c].track;
    (track.at(t_s), track.chord_velocity(start_s, model.h_s))
}

/// Constraint `c`'s prescribed displacement at `t_s`, m.
pub fn constraint_position(model: &Model, c: usize, t_s: f64) -> [f64; 3] {
    model.constraints[c].track.at(t_s)
}

/// Every plate's position at `t_s` (m), in plate order, with the live poses `live` (in
/// scene tool order).
pub fn plate_positions(model: &Model, live: &[Option<ToolState>], t_s: f64) -> Vec<[f64; 3]> {
    let mut out = vec![[0.0; 3]; model.plates.len()];
    for (k, slot) in model.tool_slots.iter().enumerate() {
        if let ToolSlot::Plate(i) = *slot {
            out[i] = plate_position(model, live.get(k).copied().flatten(), i, t_s);
        }
    }
    out
}
