//! The one interface every backend implements: advance a scene, accept tool poses without
//! blocking, and hand out samples of the contact and reaction forces.

use crate::error::Result;

/// Forces at one instant, in the scene's tool and constraint order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Sample {
    /// Simulated time, s.
    pub time_s: f64,
    /// Step counter at which the sample was taken.
    pub step: u64,
    /// Force the object exerts on each tool, N (what a force sensor on the tool reads).
    pub tool_force_n: Vec<[f64; 3]>,
    /// Each tool's penetration measure: for `nodes` penalty the deepest node's depth, m.
    pub tool_penetration: Vec<f64>,
    /// Force the object exerts on each constraint's support, N: the sum over the
    /// constrained nodes of every force acting on them (links, tools, floor, gravity).
    pub constraint_force_n: Vec<[f64; 3]>,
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

    /// True when every number in the sample is finite.
    pub fn is_finite(&self) -> bool {
        self.tool_force_n
            .iter()
            .chain(&self.constraint_force_n)
            .flatten()
            .chain(&self.tool_penetration)
            .all(|v| v.is_finite())
    }
}

/// A tool's pose set from outside (a haptic device), overriding its keyframes.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ToolState {
    /// Reference point of the tool, m.
    pub position_m: [f64; 3],
    /// Its velocity, m/s (enters the `mu * v` term).
    pub velocity_m_s: [f64; 3],
}

/// A time stepper for one scene. Implemented by the CPU reference path (and the GPU path).
pub trait Stepper: Send {
    /// Short name of the backend, e.g. `cpu (f64, 2 threads)`.
    fn backend_name(&self) -> String;
    /// Simulated time, s.
    fn time_s(&self) -> f64;
    /// Steps taken so far.
    fn step_count(&self) -> u64;
    /// The integrator step, s.
    fn step_s(&self) -> f64;
    /// Advances `steps` integration steps. Fails with [`crate::Error::Diverged`] when the
    /// state stops being finite or bounded; the state is then not to be used.
    fn advance(&mut self, steps: u64) -> Result<()>;
    /// The forces at the current time (computed if not yet known).
    fn sample(&mut self) -> Sample;
    /// The newest finished sample, if any, without blocking.
    fn latest_sample(&self) -> Option<Sample>;
    /// Overrides tool `tool`'s keyframes with an externally driven pose (`None` returns the
    /// tool to its keyframes). Never blocks.
    fn set_tool_state(&mut self, tool: usize, state: Option<ToolState>);
    /// Current node positions, m (rest position plus displacement).
    fn positions_m(&mut self) -> Vec<[f64; 3]>;
    /// Current node velocities, m/s.
    fn velocities_m_s(&mut self) -> Vec<[f64; 3]>;
}
