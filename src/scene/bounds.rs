//! Bounds past which a scene value has no meaning (refused by validation, naming the key
//! and the bound), and values that are accepted but far outside what they model (a notice
//! each, [`Scene::notices`]).

use super::validate::num;
use super::*;

/// Largest object edge, m.
pub const MAX_SIZE_M: f64 = 100.0;
/// Largest object mass, kg.
pub const MAX_MASS_KG: f64 = 1e3;
/// Smallest object mass, kg.
pub const MIN_MASS_KG: f64 = 1e-9;
/// Largest link or damping coefficient (N/m, N*s/m, Pa, Pa*s).
pub const MAX_COEFFICIENT: f64 = 1e12;
/// Largest penalty stiffness (N/m, or N/m^3 for a volume penalty).
pub const MAX_PENALTY: f64 = 1e15;
/// Largest gravity component, m/s^2.
pub const MAX_GRAVITY_M_S2: f64 = 1e4;
/// Largest keyframe coordinate, m.
pub const MAX_POSITION_M: f64 = 1e3;

/// Refuses `v` above `max`, naming the key, the bound and what it stands for.
pub(super) fn at_most(field: &str, v: f64, max: f64, unit: &str, what: &str) -> Result<()> {
    if v > max {
        return Err(Error::invalid(
            field,
            format!(
                "{} {unit} is past any meaning: at most {} ({what})",
                num(v),
                num(max)
            ),
        ));
    }
    Ok(())
}

/// Coulomb coefficients above this get a notice ([`Scene::notices`]).
pub const MAX_USUAL_FRICTION: f64 = 2.0;

impl Scene {
    /// Values that are accepted but far outside what they model, one line each naming
    /// the key (a run prints them as notices).
    pub fn notices(&self) -> Vec<String> {
        let mut out = Vec::new();
        let frictions = self
            .tools
            .iter()
            .enumerate()
            .map(|(i, t)| {
                (
                    format!("tool[{i}] ({}).friction", t.name),
                    t.friction.as_ref(),
                )
            })
            .chain(
                self.floor
                    .iter()
                    .map(|f| ("floor.friction".to_string(), f.friction.as_ref())),
            );
        // Where `sample_count` had to stop short of the duration.
        let (every, duration) = (self.sample_interval_s(), self.simulation.duration);
        let last = self.sample_count() as f64 * every;
        if duration - last > 1e-6 * duration {
            let key = if self.output.every.is_some() {
                "output.every"
            } else {
                "simulation.dt"
            };
            out.push(format!(
                "simulation.duration = {} s is not a whole number of {key} = {} s ({} of \
                 them): the record stops at the last whole one, t = {} s",
                num(duration),
                num(every),
                num(duration / every),
                num(last)
            ));
        }
        for (key, f) in frictions {
            if let Some(super::FrictionSpec::Coulomb(c)) = f
                && *c > MAX_USUAL_FRICTION
            {
                out.push(format!(
                    "{key} = {}: real contacts have Coulomb coefficients of about 0.05 to 1.5; \
                     above {MAX_USUAL_FRICTION} the contact hardly ever slides (friction = \
                     \"stick\" says so directly)",
                    num(*c)
                ));
            }
        }
        out
    }
}
