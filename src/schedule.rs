//! The order of one step's phases, written once. The CPU stepper runs a [`Schedule`] phase
//! by phase, the GPU encoder dispatches it kernel by kernel, and the fused kernels' loop
//! bodies (`shaders/fused.wgsl`, `shaders/fused_implicit.wgsl`) call their kernels in the
//! order of an unsampled step's schedule (checked by `tests/shaders.rs`). A backend that
//! can do two phases in one pass says so with [`Folds`]; whether a fold applies to a step
//! is decided here, nowhere else.
//!
//! A step from time `t` to `t + h`:
//!
//! 1. [`Phase::ToolPoses`]: tools take their pose at `t`.
//! 2. [`Phase::Links`]: every link's force at `t` (its Voigt extension first moved on over
//!    the last step, unless it already is current).
//! 3. [`Phase::Cells`]: the volume term's cells at `t`.
//! 4. [`Phase::Contact`]: the distance and volume tools' penalties at `t`.
//! 5. [`Phase::Sample`] (sampled steps): the forces at `t`, reduced into a sample.
//! 6. The update to `t + h`: [`Phase::Nodes`] (symplectic Euler), [`Phase::Implicit`]
//!    (backward Euler: predicted link forces, the conjugate-gradient solve, the update),
//!    or [`Phase::LinksNodes`] (links and nodes in one pass), then [`Phase::EndOfStep`]
//!    (the step counter and the constraints' prescribed state at `t + h`).
//!
//! A sample taken without a step (`commit` off) runs 1-5 and then
//! [`Phase::ReleaseContact`] instead of 6.

/// One phase of a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Tools (and the GPU's kinematics slot) take their pose at the step's start.
    ToolPoses,
    /// Link forces at the step's start. `advance`: the stored Voigt extensions are the last
    /// step's and move on first (the GPU's link kernel reads this from the step's info).
    Links {
        /// Whether the stored Voigt extensions move on over the last step first.
        advance: bool,
    },
    /// The volume term's cells.
    Cells,
    /// The distance and volume tools' contact (voxel overlap, penalty, its spread).
    Contact,
    /// The sample: plate and constraint forces, contact results, health, reduced.
    Sample,
    /// The links' forces and the node update in one pass (an unsampled explicit step whose
    /// extensions move on: [`Folds::links_into_nodes`]).
    LinksNodes,
    /// The symplectic Euler node update.
    Nodes,
    /// The backward-Euler update: the implicit link pass, the right-hand side, the
    /// conjugate-gradient solve and the update.
    Implicit {
        /// The implicit link pass also moves the Voigt extensions on
        /// ([`Folds::voigt_into_implicit`]).
        advance_voigt: bool,
    },
    /// A sample taken without a step releases what the contact phase accumulated (the
    /// GPU's volume-tool node sums).
    ReleaseContact,
    /// The step counter moves on; constrained nodes take their prescribed state at the
    /// step's end.
    EndOfStep,
}

/// What kind of step is scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StepShape {
    /// The implicit integrator (else symplectic Euler).
    pub implicit: bool,
    /// The forces at the step's start are sampled.
    pub sample: bool,
    /// The step advances the state (else only a sample at the current time is taken).
    pub commit: bool,
    /// The stored Voigt extensions are the last step's (not yet current).
    pub advance_links: bool,
    /// The scene has constraints (their reactions read the link forces at the step's start).
    pub constraints: bool,
}

/// Which pairs of phases a backend can run as one pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Folds {
    /// The link pass folded into the node update ([`Phase::LinksNodes`]): an unsampled
    /// explicit step whose extensions move on (nothing else reads its link forces).
    pub links_into_nodes: bool,
    /// The link pass's Voigt update folded into the implicit link pass: an implicit step
    /// without constraints (no reaction reads the link forces at the step's start).
    pub voigt_into_implicit: bool,
}

impl Folds {
    /// No folds: every phase its own pass (the GPU's per-phase kernels).
    pub const NONE: Folds = Folds {
        links_into_nodes: false,
        voigt_into_implicit: false,
    };
    /// Every fold there is (the CPU stepper's default).
    pub const ALL: Folds = Folds {
        links_into_nodes: true,
        voigt_into_implicit: true,
    };
}

/// The most phases a step has.
const MAX_PHASES: usize = 8;

/// A step's phases in order (a fixed array: scheduling allocates nothing, the servo loop
/// steps through it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    phases: [Phase; MAX_PHASES],
    len: usize,
}

impl Schedule {
    fn push(&mut self, p: Phase) {
        self.phases[self.len] = p;
        self.len += 1;
    }

    /// The phases, in order.
    pub fn phases(&self) -> &[Phase] {
        &self.phases[..self.len]
    }
}

/// The phases of a step of `shape` on a backend that can fold `folds`.
pub fn step(shape: StepShape, folds: Folds) -> Schedule {
    let mut s = Schedule {
        phases: [Phase::EndOfStep; MAX_PHASES],
        len: 0,
    };
    let links_into_nodes = folds.links_into_nodes
        && shape.commit
        && !shape.implicit
        && !shape.sample
        && shape.advance_links;
    let voigt_into_implicit =
        folds.voigt_into_implicit && shape.commit && shape.implicit && !shape.constraints;
    s.push(Phase::ToolPoses);
    if !links_into_nodes && !voigt_into_implicit {
        s.push(Phase::Links {
            advance: shape.advance_links,
        });
    }
    s.push(Phase::Cells);
    s.push(Phase::Contact);
    if shape.sample {
        s.push(Phase::Sample);
    }
    if !shape.commit {
        s.push(Phase::ReleaseContact);
        return s;
    }
    s.push(if links_into_nodes {
        Phase::LinksNodes
    } else if shape.implicit {
        Phase::Implicit {
            advance_voigt: voigt_into_implicit && shape.advance_links,
        }
    } else {
        Phase::Nodes
    });
    s.push(Phase::EndOfStep);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shapes() -> impl Iterator<Item = StepShape> {
        (0..32u32).map(|b| StepShape {
            implicit: b & 1 != 0,
            sample: b & 2 != 0,
            commit: b & 4 != 0,
            advance_links: b & 8 != 0,
            constraints: b & 16 != 0,
        })
    }

    #[test]
    fn every_step_evaluates_the_forces_at_its_start_in_one_order() {
        for shape in shapes() {
            for folds in [Folds::NONE, Folds::ALL] {
                let p = step(shape, folds);
                let p = p.phases();
                assert_eq!(p[0], Phase::ToolPoses, "{shape:?}");
                let at = |q: Phase| p.iter().position(|&x| x == q);
                let (cells, contact) = (at(Phase::Cells).unwrap(), at(Phase::Contact).unwrap());
                assert!(cells < contact, "{shape:?}");
                // Sampled exactly when asked, after the forces and before the update.
                assert_eq!(at(Phase::Sample).is_some(), shape.sample, "{shape:?}");
                if let Some(s) = at(Phase::Sample) {
                    assert!(s > contact, "{shape:?}");
                }
                // A committed step ends with the update and its end; a sample alone
                // releases the contact and changes nothing.
                if shape.commit {
                    assert_eq!(p[p.len() - 1], Phase::EndOfStep);
                    assert!(matches!(
                        p[p.len() - 2],
                        Phase::Nodes | Phase::LinksNodes | Phase::Implicit { .. }
                    ));
                    assert_eq!(
                        matches!(p[p.len() - 2], Phase::Implicit { .. }),
                        shape.implicit
                    );
                } else {
                    assert_eq!(p[p.len() - 1], Phase::ReleaseContact);
                }
            }
        }
    }

    #[test]
    fn the_voigt_extensions_move_on_exactly_once_per_step_that_asks() {
        for shape in shapes() {
            for folds in [Folds::NONE, Folds::ALL] {
                let moves = step(shape, folds)
                    .phases()
                    .iter()
                    .filter(|p| {
                        matches!(
                            p,
                            Phase::Links { advance: true }
                                | Phase::LinksNodes
                                | Phase::Implicit {
                                    advance_voigt: true
                                }
                        )
                    })
                    .count();
                assert_eq!(moves, shape.advance_links as usize, "{shape:?} {folds:?}");
            }
        }
    }

    #[test]
    fn folds_apply_only_where_nothing_reads_the_folded_link_forces() {
        for shape in shapes() {
            let p = step(shape, Folds::ALL);
            let links = p.phases().iter().any(|p| matches!(p, Phase::Links { .. }));
            // A sample or a constraint's reaction reads the link forces at the step's
            // start: those steps keep their link pass.
            if !shape.commit
                || (shape.sample && !shape.implicit)
                || (shape.implicit && shape.constraints)
            {
                assert!(links, "{shape:?}");
            }
            assert_eq!(
                step(shape, Folds::NONE)
                    .phases()
                    .iter()
                    .filter(|p| matches!(p, Phase::Links { .. }))
                    .count(),
                1
            );
        }
    }
}
