//! The settings of an identification: the optimiser, its iterations and starts, the
//! parameters held fixed and the profiles wanted.

/// The optimiser.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Levenberg-Marquardt on the residual vector (default).
    #[default]
    LevenbergMarquardt,
    /// The staged Nelder-Mead (for comparison).
    NelderMead,
}

impl Method {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::LevenbergMarquardt => "levenberg-marquardt",
            Method::NelderMead => "nelder-mead",
        }
    }
}

/// Which parameters to profile after the fit (none by default).
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ProfileRequest {
    /// Every flagged parameter.
    pub flagged: bool,
    /// These too (indices into [`PARAM_NAMES`](super::problem::PARAM_NAMES)).
    pub params: Vec<usize>,
}

/// Settings of an identification.
#[derive(Debug, Clone)]
pub struct FitOptions {
    /// Tool whose force is compared with the measurement.
    pub tool: usize,
    /// Iterations: Jacobians per start (Levenberg-Marquardt) or Nelder-Mead iterations per
    /// start and stage.
    pub max_iters: u64,
    /// Show a progress bar.
    pub progress: bool,
    /// Parameters held at the scene's values (indices into [`PARAM_NAMES`](super::problem::PARAM_NAMES)), e.g. a mass
    /// known from weighing.
    pub fixed: Vec<usize>,
    /// The optimiser.
    pub method: Method,
    /// Starts of the multi-start (Levenberg-Marquardt): the scene's values, then a Halton
    /// design within a factor 2 of them, tried only when the first does not reach the
    /// noise floor.
    pub starts: usize,
    /// Profiles to compute after the fit.
    pub profile: ProfileRequest,
    /// Print each iteration (sum of squares, mean error, parameters) to stderr.
    pub trace: bool,
    /// The testing machine's compliance, m/N, simulated in series with every tool (see
    /// [`super::compliance`]); 0 for a rigid machine, where `lambda` takes up whatever
    /// compliance the machine has.
    pub compliance_m_per_n: f64,
}

/// Default Levenberg-Marquardt iterations per start.
pub const LM_ITERATIONS: u64 = 40;
/// Default Nelder-Mead iterations per stage and start.
pub const NM_ITERATIONS: u64 = 200;

impl Default for FitOptions {
    fn default() -> Self {
        FitOptions {
            tool: 0,
            max_iters: LM_ITERATIONS,
            progress: false,
            fixed: Vec::new(),
            method: Method::LevenbergMarquardt,
            starts: 8,
            profile: ProfileRequest::default(),
            trace: false,
            compliance_m_per_n: 0.0,
        }
    }
}
