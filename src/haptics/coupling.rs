//! Virtual coupling (`[haptic] coupling = "virtual"`): a spring-damper between the device's
//! pose and a simulated tool of its own mass, as in Colgate's virtual coupling and the
//! haptics libraries built on it (CHAI3D, iMSTK). The simulated tool moves under the
//! coupling and the contact and is what the physics sees; the device feels only the
//! coupling, so the stiffness the hand can feel is bounded by the coupling's, whatever the
//! contact's, and the coupling's damper takes out the energy that sampling and the
//! physics' lag put into the contact.
//!
//! One servo period `h` (semi-implicit: the coupling and the contact's stiffness along its
//! normal `n` taken at the end of the period, so that it is stable for any stiffness):
//!
//! ```text
//! (m/h + k_c h + b_c) v' + k_e h (n . v') n = (m/h) v + k_c (x_d - x) + b_c v_d + F_e
//! x' = x + h v'
//! F_hand = k_c (x' - x_d) + b_c (v' - v_d)
//! ```
//!
//! with `m` the tool's mass (kg), `k_c` (N/m) and `b_c` (N*s/m) the coupling, `x_d`, `v_d`
//! the device's pose mapped into the scene, `F_e` the contact force on the tool at `x` and
//! `k_e` its stiffness (the servo loop's local contact model).

use glam::DVec3;

use super::mapping::ScenePose;

/// The coupling's parameters (scene units).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CouplingParams {
    /// Spring, N/m.
    pub stiffness_n_per_m: f64,
    /// Damper, N*s/m.
    pub damping_n_s_per_m: f64,
    /// The simulated tool's mass, kg.
    pub tool_mass_kg: f64,
}

impl CouplingParams {
    /// The coupling for a device that renders `k_n_per_m` (N/m, scene units) stably,
    /// served at `rate_hz`: the spring at that stiffness, the tool's mass `mass_kg` (default:
    /// the mass that puts the coupling's natural frequency at a tenth of the servo rate,
    /// well resolved by the servo's step) and the damper critical for that mass.
    pub fn for_device(k_n_per_m: f64, rate_hz: f64, mass_kg: Option<f64>) -> CouplingParams {
        let omega = 2.0 * std::f64::consts::PI * rate_hz / 10.0;
        let m = mass_kg.unwrap_or(k_n_per_m / (omega * omega));
        CouplingParams {
            stiffness_n_per_m: k_n_per_m,
            damping_n_s_per_m: 2.0 * (k_n_per_m * m).sqrt(),
            tool_mass_kg: m,
        }
    }
}

/// The contact as the simulated tool feels it at its position.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ContactLoad {
    /// Force of the object on the tool, N.
    pub force_n: DVec3,
    /// Its stiffness along the force's direction, N/m.
    pub stiffness_n_per_m: f64,
}

/// The simulated tool.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualTool {
    params: CouplingParams,
    state: Option<(DVec3, DVec3)>,
}

impl VirtualTool {
    /// A tool that starts at the device's first pose, at rest.
    pub fn new(params: CouplingParams) -> VirtualTool {
        VirtualTool {
            params,
            state: None,
        }
    }

    /// The tool's position (m), once it has one.
    pub fn position_m(&self) -> Option<DVec3> {
        self.state.map(|s| s.0)
    }

    /// One servo period of `h_s` s (module docs) towards the device pose `device` under
    /// `contact` (evaluated at [`VirtualTool::position_m`]): the tool's new pose (the
    /// device's orientation, its own position and velocity) and the force on the hand
    /// (N, scene frame).
    pub fn step(
        &mut self,
        device: &ScenePose,
        contact: ContactLoad,
        h_s: f64,
    ) -> (ScenePose, DVec3) {
        let p = self.params;
        let (x, v) = *self.state.get_or_insert((device.position_m, DVec3::ZERO));
        let (xd, vd) = (device.position_m, device.velocity_m_s);
        let alpha = p.tool_mass_kg / h_s + p.stiffness_n_per_m * h_s + p.damping_n_s_per_m;
        let rhs = (p.tool_mass_kg / h_s) * v
            + p.stiffness_n_per_m * (xd - x)
            + p.damping_n_s_per_m * vd
            + contact.force_n;
        let mag = contact.force_n.length();
        let v_new = if mag > 0.0 && contact.stiffness_n_per_m > 0.0 {
            // (alpha I + beta n n^T)^-1 = (I - beta / (alpha + beta) n n^T) / alpha.
            let n = contact.force_n / mag;
            let beta = contact.stiffness_n_per_m * h_s;
            (rhs - (beta / (alpha + beta)) * rhs.dot(n) * n) / alpha
        } else {
            rhs / alpha
        };
        let x_new = x + h_s * v_new;
        self.state = Some((x_new, v_new));
        let hand = p.stiffness_n_per_m * (x_new - xd) + p.damping_n_s_per_m * (v_new - vd);
        (
            ScenePose {
                position_m: x_new,
                velocity_m_s: v_new,
                ..*device
            },
            hand,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device(x: f64, v: f64) -> ScenePose {
        ScenePose {
            position_m: DVec3::new(x, 0.0, 0.0),
            velocity_m_s: DVec3::new(v, 0.0, 0.0),
            orientation: None,
            angular_velocity_rad_s: DVec3::ZERO,
        }
    }

    #[test]
    fn in_free_space_the_tool_follows_and_the_hand_feels_its_inertia_only() {
        let p = CouplingParams::for_device(1260.0, 1000.0, None);
        // A tenth of the servo rate, critically damped.
        let omega = (p.stiffness_n_per_m / p.tool_mass_kg).sqrt();
        assert!((omega - 2.0 * std::f64::consts::PI * 100.0).abs() < 1e-9);
        assert!((p.damping_n_s_per_m - 2.0 * p.tool_mass_kg * omega).abs() < 1e-12);
        let mut t = VirtualTool::new(p);
        let h = 1e-3;
        // The device moves at 0.1 m/s: with the damper on the relative velocity, the tool
        // settles to the device's velocity, one servo step's travel behind (the
        // semi-implicit step), where spring and damper cancel: no force on the hand.
        let mut hand = DVec3::ZERO;
        let mut pose = device(0.0, 0.0);
        for k in 0..400 {
            let x = 0.1 * k as f64 * h;
            (pose, hand) = t.step(&device(x, 0.1), ContactLoad::default(), h);
        }
        assert!(
            (pose.velocity_m_s.x - 0.1).abs() < 1e-6,
            "{:?}",
            pose.velocity_m_s
        );
        assert!(hand.length() < 1e-4, "{hand:?}");
    }

    #[test]
    fn against_a_stiff_wall_the_hand_feels_the_coupling_not_the_wall() {
        let p = CouplingParams::for_device(1000.0, 1000.0, None);
        let mut t = VirtualTool::new(p);
        let h = 1e-3;
        // A wall at x = 0 of 1e6 N/m (far above the coupling); the device held 5 mm inside.
        let k_wall = 1e6;
        let mut hand = DVec3::ZERO;
        for _ in 0..2000 {
            let x = t.position_m().map_or(0.0, |p| p.x);
            let load = ContactLoad {
                force_n: DVec3::new(-k_wall * x.max(0.0), 0.0, 0.0),
                stiffness_n_per_m: if x > 0.0 { k_wall } else { 0.0 },
            };
            hand = t.step(&device(0.005, 0.0), load, h).1;
        }
        // At rest: the coupling's spring over (nearly) the whole 5 mm, the tool at the wall.
        let x = t.position_m().unwrap().x;
        assert!(x > 0.0 && x < 0.005 * 1000.0 / k_wall * 1.01, "{x}");
        assert!((hand.x + 1000.0 * (0.005 - x)).abs() < 1e-6, "{hand:?}");
    }
}
