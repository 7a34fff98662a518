//! The one interface every backend implements: advance a scene, accept tool poses without
//! blocking, and hand out samples of the contact and reaction forces without blocking.

use crate::error::{Error, Result};

/// Forces at one instant, in the scene's tool and constraint order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sample {
    /// Simulated time, s.
    pub time_s: f64,
    /// Step counter at which the sample was taken.
    pub step: u64,
    /// Force the object exerts on each tool, N (what a force sensor on the tool reads).
    pub tool_force_n: Vec<[f64; 3]>,
    /// Each tool's penetration measure: the deepest node's depth (m) for the `nodes`
    /// penalty, the depth (m) for `distance`, the overlap volume (m^3) for `volume`.
    pub tool_penetration: Vec<f64>,
    /// Each tool's contact point (`distance`) or overlap centroid (`volume`), m; `None`
    /// without contact and for plates.
    pub tool_point_m: Vec<Option<[f64; 3]>>,
    /// Torque the object exerts on each tool about the tool's centre, N*m: for a volume
    /// tool the sum over its overlapping voxels of their offset from the centre crossed
    /// with their (equal) share of the force; zero for plates and distance tools.
    pub tool_torque_n_m: Vec<[f64; 3]>,
    /// Force the object exerts on each constraint's support, N: the sum over the
    /// constrained nodes of every force acting on them (links, tools, floor, gravity).
    pub constraint_force_n: Vec<[f64; 3]>,
    /// Largest node displacement from rest, m (a health measure; infinite if any is not
    /// finite).
    pub max_displacement_m: f64,
    /// Largest node speed, m/s (infinite if any is not finite).
    pub max_speed_m_s: f64,
}

impl Sample {
    /// The largest force magnitude in the sample, N.
    pub fn peak_force_n(&self) -> f64 {
        self.tool_force_n
            .iter()
            .chain(&self.constraint_force_n)
            .map(|f| (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt())
            .fold(0.0, f64::max)
    }

    /// True when every force and penetration in the sample is finite.
    pub fn is_finite(&self) -> bool {
        self.tool_force_n
            .iter()
            .chain(&self.constraint_force_n)
            .flatten()
            .chain(&self.tool_penetration)
            .all(|v| v.is_finite())
    }
}

/// Bounds past which a state counts as diverged.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthLimits {
    /// Largest sane displacement, m (100 object sizes).
    pub max_displacement_m: f64,
    /// Largest sane distance a node moves in one step, m (the object's size).
    pub max_step_travel_m: f64,
    /// The integrator step, s.
    pub step_s: f64,
}

impl HealthLimits {
    /// Limits for an object whose largest extent is `extent_m` (m), stepped at `step_s` (s).
    pub fn new(extent_m: f64, step_s: f64) -> Self {
        let e = extent_m.max(1e-3);
        HealthLimits {
            max_displacement_m: 100.0 * e,
            max_step_travel_m: e,
            step_s,
        }
    }

    /// [`Error::Diverged`] when the sample's forces or state are not finite or bounded.
    pub fn check(&self, s: &Sample) -> Result<()> {
        let bad = |what: String| {
            Err(Error::Diverged {
                step: s.step,
                time_s: s.time_s,
                what,
                dt_s: self.step_s,
            })
        };
        if !s.max_displacement_m.is_finite() || !s.max_speed_m_s.is_finite() {
            return bad("a node position or velocity became non-finite".into());
        }
        if !s.is_finite() {
            return bad("a force became non-finite".into());
        }
        if s.max_displacement_m > self.max_displacement_m {
            return bad(format!(
                "a node is displaced {:.3e} m, over 100 object sizes (runaway)",
                s.max_displacement_m
            ));
        }
        if s.max_speed_m_s * self.step_s > self.max_step_travel_m {
            return bad(format!(
                "a node moves {:.3e} m per step, more than the object's size (runaway energy)",
                s.max_speed_m_s * self.step_s
            ));
        }
        Ok(())
    }
}

/// A tool's pose set from outside (a haptic device), overriding its keyframes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ToolState {
    /// Reference point of the tool at simulated time `time_s`, m.
    pub position_m: [f64; 3],
    /// Its velocity, m/s (enters the `mu * v` term). Between updates the tool moves on at
    /// this velocity: at time `t` it is at `position_m + velocity_m_s * (t - time_s)`, the
    /// extrapolation (forwards, or backwards for a step before `time_s`) capped at
    /// [`ToolState::MAX_EXTRAPOLATION_S`].
    pub velocity_m_s: [f64; 3],
    /// Simulated time (s) at which `position_m` holds.
    pub time_s: f64,
    /// The tool's orientation at `time_s` (tool frame to scene, quaternion `[w, x, y,
    /// z]`, unit); `None` keeps the keyframed orientation. Distance and volume tools only
    /// (a plate is a plane of fixed normal).
    pub orientation: Option<[f64; 4]>,
    /// Its angular velocity, rad/s (scene frame): between updates the orientation turns on
    /// at this rate, extrapolated as the position is.
    pub angular_velocity_rad_s: [f64; 3],
}

impl ToolState {
    /// Longest time a pose is extrapolated ahead, s.
    pub const MAX_EXTRAPOLATION_S: f64 = 0.01;

    /// A pose with position `position_m` (m) and velocity `velocity_m_s` (m/s) at
    /// `time_s` (s), the orientation left to the keyframes.
    pub fn at_position(position_m: [f64; 3], velocity_m_s: [f64; 3], time_s: f64) -> ToolState {
        ToolState {
            position_m,
            velocity_m_s,
            time_s,
            orientation: None,
            angular_velocity_rad_s: [0.0; 3],
        }
    }

    /// The position at simulated time `t_s` (s), m.
    pub fn position_at(&self, t_s: f64) -> [f64; 3] {
        let dt = self.extrapolation_s(t_s);
        std::array::from_fn(|a| self.position_m[a] + self.velocity_m_s[a] * dt)
    }

    /// The orientation at simulated time `t_s` (s), turned on along the angular velocity;
    /// `None` where the keyframes hold.
    pub fn orientation_at(&self, t_s: f64) -> Option<glam::DQuat> {
        let q = self.orientation?;
        let q = crate::keyframes::quat_wxyz(q).normalize();
        let w = glam::DVec3::from_array(self.angular_velocity_rad_s);
        let turn = w * self.extrapolation_s(t_s);
        Some((glam::DQuat::from_scaled_axis(turn) * q).normalize())
    }

    fn extrapolation_s(&self, t_s: f64) -> f64 {
        (t_s - self.time_s).clamp(-Self::MAX_EXTRAPOLATION_S, Self::MAX_EXTRAPOLATION_S)
    }
}

/// A time stepper for one scene, implemented by the CPU reference path and the GPU path.
///
/// Samples are queued by [`Stepper::advance_sampled`] and come back, in order, from
/// [`Stepper::poll_samples`] (never blocks) or after [`Stepper::finish`] (blocks until
/// every queued sample is done). A sample that shows divergence is not handed out: the
/// error comes from the next `advance*` or `finish` call instead.
pub trait Stepper: Send {
    /// Short name of the backend, e.g. `cpu (f64, 2 threads)`.
    fn backend_name(&self) -> String;
    /// The model being stepped.
    fn model(&self) -> &crate::Model;
    /// Simulated time, s, of the state the next step starts from.
    fn time_s(&self) -> f64;
    /// Steps taken (or queued) so far.
    fn step_count(&self) -> u64;
    /// The integrator step, s.
    fn step_s(&self) -> f64;
    /// Advances `steps` integration steps without sampling.
    fn advance(&mut self, steps: u64) -> Result<()>;
    /// Queues a sample of the forces at the current time, then advances `steps` steps.
    fn advance_sampled(&mut self, steps: u64) -> Result<()>;
    /// The samples finished since the last call, in order, without blocking. An error
    /// (a failed readback, a GPU fault) is returned, not dropped.
    fn poll_samples(&mut self) -> Result<Vec<Sample>>;
    /// Blocks until every queued sample is finished (see [`Stepper::poll_samples`]).
    fn finish(&mut self) -> Result<()>;
    /// The newest finished sample, if any, without blocking; an error as for
    /// [`Stepper::poll_samples`].
    fn latest_sample(&mut self) -> Result<Option<Sample>>;
    /// Overrides tool `tool`'s keyframes with an externally driven pose (`None` returns the
    /// tool to its keyframes). Never blocks; takes effect from the next step queued.
    fn set_tool_state(&mut self, tool: usize, state: Option<ToolState>);
    /// Current node positions, m (rest position plus displacement). May block; a failed
    /// readback is an error.
    fn positions_m(&mut self) -> Result<Vec<[f64; 3]>>;
    /// Current node velocities, m/s. May block; a failed readback is an error.
    fn velocities_m_s(&mut self) -> Result<Vec<[f64; 3]>>;

    /// Current node displacements from rest, m ([`Stepper::positions_m`] minus the rest
    /// positions). May block.
    fn displacements_m(&mut self) -> Result<Vec<[f64; 3]>> {
        let pos = self.positions_m()?;
        Ok(pos
            .iter()
            .zip(&self.model().lattice.rest_m)
            .map(|(p, r)| [p[0] - r[0], p[1] - r[1], p[2] - r[2]])
            .collect())
    }

    /// Changes the link parameters and the penalty of one tool while running (the
    /// viewer's live fields). Values are checked first: finite, non-negative,
    /// `c1 + c2 > 0`.
    fn set_live_parameters(&mut self, p: &LiveParams) -> crate::Result<()>;

    /// The stepper's state on a GPU, for a consumer on the same device (the renderer reads
    /// the displacement buffer in place); `None` for a CPU stepper.
    fn gpu(&self) -> Option<&dyn crate::gpu::GpuResident> {
        None
    }

    /// What the implicit solve did, where the backend counts it (the CPU's); `None` for
    /// the explicit integrator and backends that do not count.
    fn solve_stats(&self) -> Option<crate::cpu::SolveStats> {
        None
    }

    /// The forces at the current time, blocking until they are known.
    fn sample(&mut self) -> Result<Sample> {
        self.advance_sampled(0)?;
        self.finish()?;
        self.poll_samples()?
            .pop()
            .ok_or_else(|| Error::Gpu("a queued sample did not come back".into()))
    }
}

/// Parameters a running simulation may change (see [`Stepper::set_live_parameters`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveParams {
    /// The links' three-element parameters (N/m, N*s/m).
    pub link: crate::model::LinkParams,
    /// The scene tool whose penalty changes.
    pub tool: usize,
    /// Its penalty stiffness (N/m per node for plates, N/m distance, N/m^3 volume).
    pub lambda: f64,
    /// Its penalty damping, N*s/m.
    pub mu: f64,
}

impl LiveParams {
    /// The current values of `model` for `tool`.
    pub fn of(model: &crate::Model, tool: usize) -> LiveParams {
        let (lambda, mu) = match model.tool_slots.get(tool) {
            Some(crate::model::ToolSlot::Plate(i)) => {
                (model.plates[*i].lambda, model.plates[*i].mu)
            }
            Some(crate::model::ToolSlot::Contact(i)) => {
                (model.contact_tools[*i].lambda, model.contact_tools[*i].mu)
            }
            None => (0.0, 0.0),
        };
        LiveParams {
            link: model.params,
            tool,
            lambda,
            mu,
        }
    }

    /// Checks the values and applies them to `model` (coefficients recomputed for its
    /// step).
    pub fn apply(&self, model: &mut crate::Model) -> crate::Result<()> {
        let l = self.link;
        for (name, v) in [
            ("k", l.k),
            ("c1", l.c1),
            ("c2", l.c2),
            ("lambda", self.lambda),
            ("mu", self.mu),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(crate::Error::invalid(
                    name,
                    format!("{v} must be finite and >= 0"),
                ));
            }
        }
        if l.c1 + l.c2 <= 0.0 {
            return Err(crate::Error::invalid("c1 + c2", "must be positive"));
        }
        model.params = l;
        model.coeffs = crate::model::LinkCoeffs::new(&l, model.h_s);
        match model.tool_slots.get(self.tool) {
            Some(crate::model::ToolSlot::Plate(i)) => {
                model.plates[*i].lambda = self.lambda;
                model.plates[*i].mu = self.mu;
            }
            Some(crate::model::ToolSlot::Contact(i)) => {
                model.contact_tools[*i].lambda = self.lambda;
                model.contact_tools[*i].mu = self.mu;
            }
            None => return Err(crate::Error::invalid("tool", "no such tool")),
        }
        Ok(())
    }
}

/// Checks a full state's lengths against `model` before it is set: one displacement (m)
/// and one velocity (m/s) per node, one Voigt extension (m) per link slot (or none, to
/// keep the current ones), all finite.
pub fn check_state_lengths(
    model: &crate::Model,
    disp_m: &[[f64; 3]],
    vel_m_s: &[[f64; 3]],
    voigt_ext_m: &[f64],
) -> Result<()> {
    let nodes = model.lattice.node_count();
    let slots = model.lattice.slot_count();
    for (what, got, want) in [
        ("displacements", disp_m.len(), nodes),
        ("velocities", vel_m_s.len(), nodes),
    ] {
        if got != want {
            return Err(Error::invalid(
                "state",
                format!("{got} {what} given for a lattice of {want} nodes"),
            ));
        }
    }
    if !voigt_ext_m.is_empty() && voigt_ext_m.len() != slots {
        return Err(Error::invalid(
            "state",
            format!(
                "{} Voigt extensions given for a lattice of {slots} link slots",
                voigt_ext_m.len()
            ),
        ));
    }
    let finite = disp_m
        .iter()
        .chain(vel_m_s)
        .flatten()
        .all(|v| v.is_finite())
        && voigt_ext_m.iter().all(|v| v.is_finite());
    if !finite {
        return Err(Error::invalid("state", "holds a NaN or infinite value"));
    }
    Ok(())
}
