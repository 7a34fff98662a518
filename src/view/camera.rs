//! An orbit camera: yaw and pitch about a target, a distance, a vertical field of view.
//! World units are metres; the world's z axis is up.

use glam::{DMat4, DVec3, Mat4};

/// An orbiting perspective camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    /// The point looked at, m.
    pub target: DVec3,
    /// Rotation about the world z axis, rad (0 looks along +y).
    pub yaw: f64,
    /// Elevation, rad (positive looks down on the target).
    pub pitch: f64,
    /// Distance from the target, m.
    pub distance_m: f64,
    /// Vertical field of view, rad.
    pub fov_y: f64,
}

impl Camera {
    /// A camera framing a box from the origin to `size_m`, seen from the front (-y side),
    /// a little from above and the side.
    pub fn framing(size_m: [f64; 3]) -> Camera {
        let s = DVec3::from_array(size_m);
        let fov_y = 35f64.to_radians();
        let radius = 0.5 * s.length().max(1e-6);
        Camera {
            target: 0.5 * s,
            yaw: -0.5,
            pitch: 0.45,
            distance_m: 1.25 * radius / (0.5 * fov_y).sin(),
            fov_y,
        }
    }

    /// The same framing looking straight along +y (x to the right, z up).
    pub fn front(size_m: [f64; 3]) -> Camera {
        Camera {
            yaw: 0.0,
            pitch: 0.0,
            ..Camera::framing(size_m)
        }
    }

    /// Unit vector from the target to the eye.
    pub fn back(&self) -> DVec3 {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        DVec3::new(sy * cp, -cy * cp, sp)
    }

    /// The eye position, m.
    pub fn eye(&self) -> DVec3 {
        self.target + self.distance_m * self.back()
    }

    /// Screen-right and screen-up unit vectors in the world.
    pub fn right_up(&self) -> (DVec3, DVec3) {
        let back = self.back();
        let right = DVec3::Z.cross(back).normalize_or(DVec3::X);
        (right, back.cross(right))
    }

    /// Clip-from-world matrix for an aspect ratio (width / height).
    pub fn view_proj(&self, aspect: f64) -> DMat4 {
        let (_, up) = self.right_up();
        let view = DMat4::look_at_rh(self.eye(), self.target, up);
        let near = (0.01 * self.distance_m).max(1e-5);
        let far = 100.0 * self.distance_m;
        DMat4::perspective_rh(self.fov_y, aspect, near, far) * view
    }

    /// [`Camera::view_proj`] in f32, for a uniform buffer.
    pub fn view_proj_f32(&self, aspect: f64) -> Mat4 {
        self.view_proj(aspect).as_mat4()
    }

    /// Pixel coordinates (x right, y down, from the top-left corner) of a world point in a
    /// `width` x `height` image; `None` behind the camera.
    pub fn project(&self, p: DVec3, width: u32, height: u32) -> Option<(f64, f64)> {
        let c = self.view_proj(width as f64 / height as f64) * p.extend(1.0);
        if c.w <= 0.0 {
            return None;
        }
        let (x, y) = (c.x / c.w, c.y / c.w);
        Some((
            (x + 1.0) * 0.5 * width as f64,
            (1.0 - y) * 0.5 * height as f64,
        ))
    }

    /// Orbits by mouse motion: `dx`, `dy` in pixels (a full window width is half a turn).
    pub fn orbit(&mut self, dx: f64, dy: f64, width: f64) {
        let k = std::f64::consts::PI / width.max(1.0);
        self.yaw -= dx * k;
        self.pitch = (self.pitch + dy * k).clamp(-1.5, 1.5);
    }

    /// Pans the target by mouse motion in pixels (the point under the cursor follows it).
    pub fn pan(&mut self, dx: f64, dy: f64, height: f64) {
        let (right, up) = self.right_up();
        let m_per_px = 2.0 * self.distance_m * (0.5 * self.fov_y).tan() / height.max(1.0);
        self.target += (-dx * right + dy * up) * m_per_px;
    }

    /// Zooms by wheel steps (positive: closer).
    pub fn zoom(&mut self, steps: f64) {
        self.distance_m = (self.distance_m * 0.9f64.powf(steps)).max(1e-4);
    }
}

/// A camera's direction and distance as a person gives them (`--camera AZ,EL[,DIST]`):
/// azimuth about the world z axis in degrees (0: the eye on the -y side, 90: on the +x
/// side), elevation in degrees (positive: from above), distance from the target, m
/// (default: the framing's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraAngles {
    /// Azimuth, degrees.
    pub azimuth_deg: f64,
    /// Elevation, degrees (-85 to 85).
    pub elevation_deg: f64,
    /// Distance from the target, m.
    pub distance_m: Option<f64>,
}

impl CameraAngles {
    /// Parses `AZ,EL` or `AZ,EL,DIST` (degrees, degrees, m).
    pub fn parse(s: &str) -> Result<CameraAngles, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("{s:?}: expected AZIMUTH,ELEVATION[,DISTANCE] (deg, deg, m)"))?;
        if !(2..=3).contains(&v.len()) || v.iter().any(|x| !x.is_finite()) {
            return Err(format!(
                "{s:?}: expected two or three finite numbers: AZIMUTH,ELEVATION[,DISTANCE] (deg, deg, m)"
            ));
        }
        if v[1].abs() > 85.0 {
            return Err(format!("elevation {} deg: must be within -85 to 85", v[1]));
        }
        if v.len() == 3 && v[2] <= 0.0 {
            return Err(format!("distance {} m: must be positive", v[2]));
        }
        Ok(CameraAngles {
            azimuth_deg: v[0],
            elevation_deg: v[1],
            distance_m: v.get(2).copied(),
        })
    }

    /// `camera` turned and moved to these angles (its target and field of view kept).
    pub fn apply(&self, camera: Camera) -> Camera {
        Camera {
            yaw: self.azimuth_deg.to_radians(),
            pitch: self.elevation_deg.to_radians(),
            distance_m: self.distance_m.unwrap_or(camera.distance_m),
            ..camera
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_projects_to_the_image_centre_and_axes_go_the_right_way() {
        let c = Camera::front([0.1, 0.05, 0.07]);
        let (x, y) = c.project(c.target, 640, 480).unwrap();
        assert!((x - 320.0).abs() < 1e-9 && (y - 240.0).abs() < 1e-9);
        // Front view: +x is to the right, +z is up (smaller pixel y).
        let (xr, _) = c.project(c.target + DVec3::X * 0.01, 640, 480).unwrap();
        let (_, yu) = c.project(c.target + DVec3::Z * 0.01, 640, 480).unwrap();
        assert!(xr > 320.0 && yu < 240.0);
        // The framing keeps the whole box in view.
        for i in 0..8 {
            let p = DVec3::new(
                0.1 * (i & 1) as f64,
                0.05 * ((i >> 1) & 1) as f64,
                0.07 * (i >> 2) as f64,
            );
            let (x, y) = Camera::framing([0.1, 0.05, 0.07])
                .project(p, 640, 480)
                .unwrap();
            assert!((0.0..640.0).contains(&x) && (0.0..480.0).contains(&y));
        }
    }

    #[test]
    fn camera_angles_put_the_eye_where_they_say() {
        let c = CameraAngles::parse("90, 0")
            .unwrap()
            .apply(Camera::framing([0.1; 3]));
        assert!((c.back() - DVec3::X).length() < 1e-12);
        let c = CameraAngles::parse("0,30,0.5").unwrap().apply(c);
        assert!((c.back().z - 0.5).abs() < 1e-12 && c.back().y < 0.0);
        assert_eq!(c.distance_m, 0.5);
        for bad in ["1", "1,2,3,4", "a,b", "0,90", "0,0,-1", "nan,0"] {
            assert!(CameraAngles::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn pan_moves_the_target_in_the_view_plane_and_zoom_keeps_it() {
        let mut c = Camera::framing([0.1, 0.1, 0.1]);
        let t0 = c.target;
        c.pan(10.0, 0.0, 480.0);
        assert!((c.target - t0).dot(c.back()).abs() < 1e-12);
        let t1 = c.target;
        c.zoom(3.0);
        assert_eq!(c.target, t1);
        c.orbit(100.0, 5000.0, 640.0);
        assert!(c.pitch <= 1.5);
    }
}
