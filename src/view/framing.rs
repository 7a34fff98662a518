//! Where to look: the side of the object a tool acts on, how deep the tools go (the scale
//! of the colour map and of the camera's choice), and the camera that looks at that side.
//!
//! A tool's reach into the box is found along its keyframed path (every key and 64 even
//! samples between the first and the last): at each pose the tool's world bounding box is
//! compared with the object's rest box, and where they overlap, the depth through each of
//! the six faces is the overlap along that face's axis measured from that face; the dent's
//! depth is the smallest of the six (the face the tool came through), the side is that
//! face's outward normal. A point tool inside the box has a zero extent and the same rule
//! gives the nearest face. A path that never reaches the box gives the side the tool
//! starts on (the dominant axis from the box to it) and a zero depth.

use glam::{DQuat, DVec3};

use super::camera::Camera;
use crate::model::{Model, ToolSlot};

/// How a tool meets the object's box.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// Unit outward normal of the face the tool comes through (an axis direction).
    pub side: DVec3,
    /// The deepest reach through that face along the path, m (0: never reaches the box).
    pub depth_m: f64,
}

/// The world half extents of a box of local half extents `half` turned by `rot`, m.
pub fn rotated_half_extents(rot: DQuat, half: DVec3) -> DVec3 {
    let m = glam::DMat3::from_quat(rot);
    DVec3::new(
        m.row(0).abs().dot(half),
        m.row(1).abs().dot(half),
        m.row(2).abs().dot(half),
    )
}

/// The face (outward normal) and depth by which a box of centre `c` and half extents `s`
/// (m) reaches into the box from the origin to `size` (m), or `None` where they do not
/// overlap.
pub fn reach(size: DVec3, c: DVec3, s: DVec3) -> Option<(DVec3, f64)> {
    let lo = c - s;
    let hi = c + s;
    if (0..3).any(|a| hi[a] < 0.0 || lo[a] > size[a]) {
        return None;
    }
    let mut best: Option<(DVec3, f64)> = None;
    for a in 0..3 {
        let axis = DVec3::AXES[a];
        // Through the + face: from the box's top down to the tool's low end; through the
        // - face: from the bottom up to its high end.
        for (normal, depth) in [(axis, size[a] - lo[a]), (-axis, hi[a])] {
            let depth = depth.clamp(0.0, size[a]);
            if best.is_none_or(|b| depth < b.1) {
                best = Some((normal, depth));
            }
        }
    }
    best
}

/// The dominant axis direction from the box (origin to `size`, m) towards `p` (m); `None`
/// inside the box.
pub fn side_towards(size: DVec3, p: DVec3) -> Option<DVec3> {
    let q = p.clamp(DVec3::ZERO, size);
    let v = p - q;
    if v.length_squared() == 0.0 {
        return None;
    }
    let a = v.abs().max_position();
    Some(DVec3::AXES[a] * v[a].signum())
}

/// Times at which a path is inspected: its keys and 64 even samples over its span, s.
fn path_times(keys: &[f64], other: &[f64]) -> Vec<f64> {
    let mut t: Vec<f64> = keys.iter().chain(other).copied().collect();
    let (t0, t1) = t
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    for i in 0..=64 {
        t.push(t0 + (t1 - t0) * i as f64 / 64.0);
    }
    t
}

/// How scene tool `k` of `model` meets the object (module docs): a distance or volume
/// tool by its shape's bounding box along its path, a plate by its plane's travel into
/// the box (its side is the one it pushes from).
pub fn approach(model: &Model, k: usize) -> Option<Approach> {
    let size = DVec3::from_array(super::render::box_size_m(model));
    match *model.tool_slots.get(k)? {
        ToolSlot::Contact(i) => {
            let t = &model.contact_tools[i];
            let half = t.shape.half_extents_m();
            let mut best: Option<Approach> = None;
            for time in path_times(t.track.key_times_s(), t.orientation.key_times_s()) {
                let c = DVec3::from_array(t.track.at(time));
                let s = rotated_half_extents(t.orientation.at(time), half);
                if let Some((side, depth_m)) = reach(size, c, s)
                    && best.is_none_or(|b| depth_m > b.depth_m)
                {
                    best = Some(Approach { side, depth_m });
                }
            }
            best.or_else(|| {
                let c = DVec3::from_array(t.track.at(0.0));
                side_towards(size, c).map(|side| Approach { side, depth_m: 0.0 })
            })
        }
        ToolSlot::Plate(i) => {
            let p = &model.plates[i];
            let n = DVec3::from_array(p.normal);
            let mut depth_m: f64 = 0.0;
            for time in path_times(p.track.key_times_s(), &[]) {
                let at = DVec3::from_array(p.track.at(time));
                for c in 0..8 {
                    let corner = DVec3::new(
                        size.x * (c & 1) as f64,
                        size.y * ((c >> 1) & 1) as f64,
                        size.z * (c >> 2) as f64,
                    );
                    depth_m = depth_m.max(-(corner - at).dot(n));
                }
            }
            let a = n.abs().max_position();
            Some(Approach {
                side: -DVec3::AXES[a] * n[a].signum(),
                depth_m,
            })
        }
    }
}

/// The tool the default camera looks from: `driven` (the haptic device's tool) where it
/// is a distance or volume tool, else the scene's first such tool; `None` where the scene
/// has none (plates only: the default framing shows them).
pub fn camera_tool(model: &Model, driven: Option<usize>) -> Option<usize> {
    let contact = |k: usize| matches!(model.tool_slots.get(k), Some(ToolSlot::Contact(_)));
    driven
        .filter(|&k| contact(k))
        .or_else(|| (0..model.tool_slots.len()).find(|&k| contact(k)))
}

/// The deepest reach of any tool into the box, m: the colour map's scale for displacement
/// and penetration. A scene whose tools never reach the box gets 2 % of its largest side.
pub fn depth_scale_m(model: &Model) -> f64 {
    let deepest = (0..model.tool_slots.len())
        .filter_map(|k| approach(model, k))
        .map(|a| a.depth_m)
        .fold(0.0, f64::max);
    let size = DVec3::from_array(super::render::box_size_m(model));
    if deepest > 0.0 {
        deepest
    } else {
        0.02 * size.max_element().max(1e-6)
    }
}

/// Elevation of the contact camera over a side face, rad.
const SIDE_PITCH: f64 = 0.45;
/// Its turn off the face's normal, rad (the face seen obliquely, its dent in relief).
const SIDE_YAW: f64 = -0.5;
/// Elevation over the top (or under the bottom) face, rad.
const TOP_PITCH: f64 = 0.95;

/// The camera framing the box from the origin to `size_m` from `side` (a unit axis
/// direction, outward from the face to look at): over a side face at 0.45 rad of
/// elevation and turned 0.5 rad off its normal; over the top or under the bottom at
/// 0.95 rad. Same distance as [`Camera::framing`].
pub fn camera_from(size_m: [f64; 3], side: DVec3) -> Camera {
    let mut c = Camera::framing(size_m);
    if side.z.abs() > 0.5 {
        c.pitch = TOP_PITCH * side.z.signum();
        c.yaw = SIDE_YAW;
    } else {
        // back = (sin yaw, -cos yaw, 0) at zero pitch.
        c.yaw = side.x.atan2(-side.y) + SIDE_YAW;
        c.pitch = SIDE_PITCH;
    }
    c
}

/// The default camera for `model` (the window's and the frames'): from the side its
/// camera tool ([`camera_tool`]) acts on, or [`Camera::framing`] without one.
pub fn default_camera(model: &Model, driven: Option<usize>) -> Camera {
    let size = super::render::box_size_m(model);
    camera_tool(model, driven)
        .and_then(|k| approach(model, k))
        .map_or_else(|| Camera::framing(size), |a| camera_from(size, a.side))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reach_is_the_depth_through_the_face_the_tool_came_through() {
        let size = DVec3::new(0.1, 0.05, 0.07);
        // A 5 mm sphere 3 mm into the top face, off centre.
        let (side, d) = reach(size, DVec3::new(0.03, 0.02, 0.072), DVec3::splat(0.005)).unwrap();
        assert_eq!(side, DVec3::Z);
        assert!((d - 0.003).abs() < 1e-12);
        // The same through the -y face.
        let (side, d) = reach(size, DVec3::new(0.05, -0.002, 0.03), DVec3::splat(0.005)).unwrap();
        assert_eq!(side, -DVec3::Y);
        assert!((d - 0.003).abs() < 1e-12);
        // A point inside: the nearest face.
        let (side, d) = reach(size, DVec3::new(0.099, 0.02, 0.03), DVec3::ZERO).unwrap();
        assert_eq!(side, DVec3::X);
        assert!((d - 0.001).abs() < 1e-12);
        assert!(reach(size, DVec3::new(0.2, 0.0, 0.0), DVec3::splat(0.01)).is_none());
        assert_eq!(
            side_towards(size, DVec3::new(0.05, 0.02, 0.3)),
            Some(DVec3::Z)
        );
        assert_eq!(
            side_towards(size, DVec3::new(-0.05, 0.02, 0.03)),
            Some(-DVec3::X)
        );
        assert_eq!(side_towards(size, DVec3::new(0.05, 0.02, 0.03)), None);
        // A box turned 90 degrees about z swaps its x and y extents.
        let s = rotated_half_extents(
            DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2),
            DVec3::new(0.01, 0.002, 0.003),
        );
        assert!((s - DVec3::new(0.002, 0.01, 0.003)).length() < 1e-12);
    }

    #[test]
    fn the_contact_camera_looks_at_the_face_it_is_given() {
        let size = [0.1, 0.05, 0.07];
        let centre = 0.5 * DVec3::from_array(size);
        for side in [
            DVec3::X,
            -DVec3::X,
            DVec3::Y,
            -DVec3::Y,
            DVec3::Z,
            -DVec3::Z,
        ] {
            let c = camera_from(size, side);
            // The eye is on that face's side: it sees the face (its outward normal points
            // at the eye) and it is the face it looks at most squarely.
            let to_eye = (c.eye() - centre).normalize();
            assert!(to_eye.dot(side) > 0.5, "{side}: {to_eye}");
            for other in [DVec3::X, DVec3::Y, DVec3::Z] {
                for o in [other, -other] {
                    if o != side {
                        assert!(to_eye.dot(o) < to_eye.dot(side), "{side} vs {o}");
                    }
                }
            }
        }
    }
}
