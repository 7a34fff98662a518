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
    #[default]
    Equal,
    /// Every point gets the mass of the volume it represents: along each axis with
    /// divisions, end points weigh half of interior points (so a corner of a 3D lattice
    /// holds 1/8 of an interior point). Refines consistently.
    Volume,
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
