//! An estimate of the explicit (symplectic Euler) integrator's critical time step.
//!
//! At frequencies well above the links' relaxation rate `a = K / (C1 + C2)`, a
//! three-element link acts on its ends as a spring `K (C2 / (C1 + C2))^2` in parallel
//! with a damper `C1 C2 / (C1 + C2)`. For every node the stiffness and damping of its links
//! (and of a penalty contact on surface nodes) are bounded from above, Gershgorin-style,
//! by twice their sum (a link between two equal masses has the eigenvalue `2k`). Symplectic
//! Euler on `m x'' + c x' + k x = 0`, with the damping explicit, is stable for
//! `h < (2 / w) (sqrt(1 + z^2) - z)`, `w = sqrt(k / m)`, `z = c / (2 sqrt(k m))` (which is
//! `2 m / c` without a spring and `2 / w` without damping). The estimate is the smallest
//! such step over the nodes: conservative, since the bounds are upper bounds.
//!
//! The volume term adds, per node, its cells' rows of `bulk / V0 dV/dx dV/dx^T` (and
//! `bulk_viscosity` for the damping), bounded the same way.
//!
//! Friction on a plane adds a tangential spring (`lambda`) and damper (`mu`) orthogonal to
//! its normal penalty: the same bound. So does a distance or volume tool's friction (its
//! tangential spring is as stiff as its normal penalty, spread over the same nodes). With
//! the implicit integrator the links, every normal penalty (plates, the floor, distance and
//! volume tools), the volume term and the plates' and floor's friction (a sticking node's
//! anchor spring and damper; a sliding node's cone force has no stiffness) are in the
//! implicit system and set no limit; a distance or volume tool's friction stays explicit,
//! so only it counts.

use super::Model;

/// The estimated critical step of the model's integrator, s (infinite for a lattice with
/// nothing explicit to resonate).
pub fn critical_step_s(model: &Model) -> f64 {
    let lat = &model.lattice;
    let p = model.params;
    let implicit = model.integrator.is_implicit();
    let share = p.c2 / (p.c1 + p.c2);
    let (k_link, c_link) = if implicit {
        (0.0, 0.0)
    } else {
        (p.k * share * share, p.damping_n_s_per_m())
    };
    let f = lat.slots_per_node();
    // Plates and the floor as (share bits, lambda N/m, mu N*s/m), each scaled per node:
    // nothing with the implicit integrator, whose system holds their penalty and friction.
    let planes: Vec<(u32, f64, f64)> = if implicit {
        Vec::new()
    } else {
        model
            .plates
            .iter()
            .map(|pl| (pl.share_bits, pl.lambda, pl.mu))
            .chain(
                model
                    .floor
                    .iter()
                    .map(|fl| (fl.share_bits, fl.lambda, fl.mu)),
            )
            .collect()
    };
    // A distance tool can put its whole penalty on one corner; a volume tool's stiffness
    // on a node is about lambda (N/m^3) times the area the node stands for (a cell face),
    // its damping at most mu. Both can reach interior nodes (a tool deep inside).
    let (mut tool_k, mut tool_c) = (0.0f64, 0.0f64);
    let face = {
        let s = lat.spacing_m;
        (s[0] * s[1]).max(s[1] * s[2]).max(s[0] * s[2])
    };
    for t in &model.contact_tools {
        // Implicit: only a tool's friction (its tangential spring and damper) is explicit.
        if implicit && t.friction.is_none() {
            continue;
        }
        tool_k += match t.kind {
            super::ContactKind::Distance => t.lambda,
            super::ContactKind::Volume(_) => t.lambda * face,
        };
        tool_c += t.mu;
    }
    let mut h = f64::INFINITY;
    for i in 0..lat.node_count() {
        let mask = lat.node_mask[i];
        // The node's links, each counted with its cell weight.
        let links: f64 = (0..f)
            .map(|o| {
                let n = (mask & (1 << o) != 0) as u32 + (mask & (1 << (f + o)) != 0) as u32;
                n as f64 * super::weights::share(mask, model.offset_share_bits[o])
            })
            .sum();
        let mut k = 2.0 * links * k_link;
        let mut c = 2.0 * links * c_link;
        if mask & super::lattice::SURFACE_BIT != 0 {
            for &(bits, lambda, mu) in &planes {
                let w = super::weights::share(mask, bits);
                k += lambda * w;
                c += mu * w;
            }
        }
        k += tool_k;
        c += tool_c;
        if let (Some(vt), Some(grid), false) = (model.volume, model.grid, implicit) {
            let (kv, cv) = volume_bound(vt, &grid, lat.grid_index(i as u32));
            k += kv;
            c += cv;
        }
        h = h.min(stable_step(lat.mass_kg[i], k, c));
    }
    h
}

/// The volume term's stiffness (N/m) and damping (N*s/m) bounds on the node at grid point
/// `g`: per cell, the row of `bulk / V0 dV/dx dV/dx^T` summed in absolute value
/// (Gershgorin), at the rest shape, where `|dV/dx_k|` is a quarter of the three face areas.
fn volume_bound(vt: super::VolumeTerm, grid: &super::Grid, g: [u32; 3]) -> (f64, f64) {
    let s = grid.spacing_m;
    let gk = 0.25 * ((s.y * s.z).powi(2) + (s.x * s.z).powi(2) + (s.x * s.y).powi(2)).sqrt();
    let mut cells = 0u32;
    let [nx, ny, nz] = grid.cells;
    for k in 0..8 {
        let b = super::volume::corner_bits(k);
        let inside = (0..3).all(|a| {
            let c = g[a] as i64 - b[a] as i64;
            c >= 0 && c < [nx, ny, nz][a] as i64
        });
        cells += inside as u32;
    }
    let row = cells as f64 * gk * 8.0 * gk / vt.rest_volume_m3;
    (vt.bulk_pa * row, vt.bulk_viscosity_pa_s * row)
}

/// The stability guard: `None` when the model's step is under its integrator's estimated
/// critical step, else a warning that names both and the remedies.
pub fn guard(model: &Model, dt_s: f64) -> Option<String> {
    let critical = critical_step_s(model);
    if model.h_s <= critical {
        return None;
    }
    let substeps = (dt_s / (0.9 * critical)).ceil();
    let remedy = if model.integrator.is_implicit() {
        // Name what stays explicit with this integrator: what sets its limit.
        let explicit: Vec<String> = model
            .contact_tools
            .iter()
            .filter(|t| t.friction.is_some())
            .map(|t| format!("tool {}'s friction", t.name))
            .collect();
        format!(
            "{} stay explicit with it: lower their lambda or mu, or",
            if explicit.is_empty() {
                "the tools' friction".to_string()
            } else {
                explicit.join(", ")
            }
        )
    } else {
        "integrator = \"implicit\", or".to_string()
    };
    Some(format!(
        "the step {:.3e} s exceeds the {} integrator's estimated critical step {critical:.3e} s; \
         expect divergence ({remedy} use dt <= {:.3e} s, substeps = {substeps}, or \
         substeps = \"auto\")",
        model.h_s,
        model.integrator.kind.name(),
        0.9 * critical
    ))
}

/// Largest stable symplectic Euler step, s, for mass `m` (kg), stiffness `k` (N/m) and
/// damping `c` (N*s/m).
pub fn stable_step(m: f64, k: f64, c: f64) -> f64 {
    match (k > 0.0, c > 0.0) {
        (false, false) => f64::INFINITY,
        (false, true) => 2.0 * m / c,
        (true, _) => {
            let w = (k / m).sqrt();
            let z = c / (2.0 * (k * m).sqrt());
            2.0 / w * ((1.0 + z * z).sqrt() - z)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_of_the_damped_oscillator_bound() {
        assert!((stable_step(2.0, 0.0, 4.0) - 1.0).abs() < 1e-15);
        assert!((stable_step(1.0, 4.0, 0.0) - 1.0).abs() < 1e-15);
        assert!(stable_step(1.0, 4.0, 1.0) < 1.0);
        assert!(stable_step(1.0, 0.0, 0.0).is_infinite());
    }
}
