//! Kinds the model is built from: which neighbours a point links to, how the mass is
//! shared, which integrator steps it. (The scene file names them; the model owns them.)

use serde::{Deserialize, Serialize};

/// Which lattice neighbours a point is linked to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Neighbourhood {
    /// The 6 axis neighbours (no shear resistance).
    Axis,
    /// Axis plus the 12 in-plane (face) diagonals: 18 neighbours.
    Face,
    /// Face plus the 8 body diagonals: 26 neighbours.
    #[default]
    Full,
}

/// How the object's mass is shared over its points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MassDistribution {
    /// Every point gets `mass / points` (the paper's choice).
    Equal,
    /// Every point gets the mass of the volume it represents: along each axis with
    /// divisions, end points weigh half of interior points (so a corner of a 3D lattice
    /// holds 1/8 of an interior point). Refines consistently; the default.
    #[default]
    Volume,
}

/// `material.link_weights`: how a link's `k`, `c1`, `c2` follow from the material values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LinkWeights {
    /// Cell-assembled (default): each link is the sum of the shares of the cells that
    /// contain it (an edge gets 1/4 of the value from each of its cells, a face diagonal
    /// 1/2, a body diagonal all of it), so interior links keep the material values and
    /// links in a boundary plane get 1/2 or 1/4 of them; the node penalties of plates and
    /// the floor take each surface node's share of its face likewise. A homogeneous
    /// strain is then an exact equilibrium at any resolution (see docs/model.md).
    #[default]
    Cell,
    /// Every link gets the material values and every surface node the full penalty: the
    /// paper's literal choice, kept to reproduce it. Its surface is too stiff by a margin
    /// that shrinks only as the spacing (first-order convergence).
    Uniform,
}

impl LinkWeights {
    /// The scene-file word.
    pub fn name(&self) -> &'static str {
        match self {
            LinkWeights::Cell => "cell",
            LinkWeights::Uniform => "uniform",
        }
    }
}

/// `simulation.solve_precision`: the arithmetic of the implicit solve's matrix products on
/// the CPU (the GPU's solve is f32 throughout, whatever this says).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SolvePrecision {
    /// Every product in f64: the CPU reference (default).
    #[default]
    F64,
    /// The conjugate-gradient products (`A v`: the links' `K_s (v_a - v_b)`) in f32 on f32
    /// copies of the link coefficients, displacements and the product's input, eight lanes
    /// per AVX2 operation instead of four; the right-hand side, the system's assembly, the
    /// solve's vectors and the state stay f64. An f32 product is exact to about 1e-7 of its
    /// terms, so it needs a tolerance of at least [`F32_SOLVE_MIN_TOLERANCE`].
    F32,
}

/// The smallest `simulation.tolerance` an f32 solve accepts: a hundred times the f32
/// products' rounding (about 1e-7 of the system's terms), under which the residual the
/// solve tracks would no longer be the residual of the f64 system.
pub const F32_SOLVE_MIN_TOLERANCE: f64 = 1e-5;

impl SolvePrecision {
    /// Whether a solve in this precision can honour `tolerance` (relative): any for f64,
    /// at least [`F32_SOLVE_MIN_TOLERANCE`] for f32.
    pub fn accepts(&self, tolerance: f64) -> bool {
        match self {
            SolvePrecision::F64 => true,
            SolvePrecision::F32 => tolerance >= F32_SOLVE_MIN_TOLERANCE,
        }
    }

    /// The scene-file word.
    pub fn name(&self) -> &'static str {
        match self {
            SolvePrecision::F64 => "f64",
            SolvePrecision::F32 => "f32",
        }
    }
}

/// `simulation.integrator`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IntegratorKind {
    /// Symplectic (semi-implicit) Euler: explicit, stable below the critical step.
    #[default]
    Symplectic,
    /// Backward Euler linearised once per step: links, plates and the floor implicit.
    Implicit,
}

impl IntegratorKind {
    /// The scene-file word.
    pub fn name(&self) -> &'static str {
        match self {
            IntegratorKind::Symplectic => "symplectic",
            IntegratorKind::Implicit => "implicit",
        }
    }
}
