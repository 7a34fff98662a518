//! A testing machine's compliance in a synthetic measurement: the frame, load cell and
//! fixtures give way under the force, so each tool stands back from where the crosshead
//! puts it by `y = C F` along its normal (`C` m/N, `F` the tool's force against its
//! normal), while the machine records the crosshead's travel. The fitted model has no such
//! spring: a measurement made this way tests what a fit does with physics it lacks.
//!
//! The machine is a massless spring in series with the tool, solved inside each step: the
//! step is taken from a copy of the state with a trial give `y`, and `g(y) = y - C F(y)`
//! is driven to zero by the secant method (per tool), the tool's velocity being the
//! crosshead's less `dy/dt` over the step (backward Euler, like the implicit integrator).
//! An explicit give (`y` from the previous step's force) would be unstable wherever
//! `C (k_contact + mu_contact / dt)` exceeds 1, which a stiff penalty reaches at any
//! compliance a fit would notice.

use crate::cpu::CpuStepper;
use crate::error::{Error, Result};
use crate::keyframes::Track;
use crate::model::Model;
use crate::scene::Scene;
use crate::stepper::{Stepper, ToolState};

/// The largest compliance accepted, m/N (a millimetre per millinewton: no testing
/// machine, nor a fixture).
pub const MAX_COMPLIANCE_M_PER_N: f64 = 1.0;
/// Secant iterations per step at most.
const MAX_ITERATIONS: usize = 60;
/// A step's give has converged when `|y - C F|` is under this, m.
const GIVE_TOLERANCE_M: f64 = 1e-12;

/// Refuses a compliance that is not zero or positive up to [`MAX_COMPLIANCE_M_PER_N`],
/// naming the option `option`.
pub fn check(compliance_m_per_n: f64, option: &str) -> Result<()> {
    let c = compliance_m_per_n;
    if (0.0..=MAX_COMPLIANCE_M_PER_N).contains(&c) {
        return Ok(());
    }
    Err(Error::BadOption {
        option: option.into(),
        message: format!(
            "{} m/N: must be zero (a rigid machine) or positive, at most \
             {MAX_COMPLIANCE_M_PER_N} m/N",
            crate::scene::validate::num(c)
        ),
    })
}

/// Each tool's force against its normal (positive while the object pushes it back), N.
fn normal_forces(st: &mut CpuStepper, normals: &[[f64; 3]]) -> Result<Vec<f64>> {
    let s = st.sample()?;
    Ok(normals
        .iter()
        .zip(&s.tool_force_n)
        .map(|(n, f)| -(f[0] * n[0] + f[1] * n[1] + f[2] * n[2]))
        .collect())
}

/// The sample times, s, and tool `tool`'s force against its normal, N, at every step
/// until `until_s`, of `scene` on a machine of compliance `compliance_m_per_n` (m/N,
/// every tool that pushes along a direction on its own spring; others follow their
/// keyframes).
pub fn trace(
    scene: &Scene,
    tool: usize,
    compliance_m_per_n: f64,
    until_s: f64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let c = compliance_m_per_n;
    check(c, "compliance")?;
    if tool >= scene.tools.len() {
        return Err(Error::invalid(
            "tool",
            format!("the scene has no tool {tool} to record"),
        ));
    }
    let mut s = scene.clone();
    s.simulation.duration = until_s;
    let mut st = CpuStepper::new(Model::from_scene(&s)?);
    let dt = st.step_s();
    let normals: Vec<[f64; 3]> = s
        .tools
        .iter()
        .map(|t| t.push_direction().unwrap_or([0.0; 3]))
        .collect();
    let tracks: Vec<Track> = s.tools.iter().map(|t| Track::new(&t.keyframes)).collect();
    let pushes: Vec<usize> = (0..normals.len())
        .filter(|&k| normals[k] != [0.0; 3])
        .collect();
    let steps = (until_s / dt).round() as u64;
    let mut give = vec![0.0; normals.len()];
    let (mut ts, mut fs) = (vec![0.0], vec![normal_forces(&mut st, &normals)?[tool]]);
    for k in 1..=steps {
        let t = k as f64 * dt;
        if crate::run::stop_requested() {
            return Err(Error::Interrupted { time_s: t - dt });
        }
        // One step from `st` with gives `y`: the stepper after it and g = y - C F.
        let attempt = |y: &[f64]| -> Result<(CpuStepper, Vec<f64>, Vec<f64>)> {
            let mut next = st.clone();
            for &i in &pushes {
                let n = normals[i];
                let (p, p0) = (tracks[i].at(t), tracks[i].at(t - dt));
                let pos: [f64; 3] = std::array::from_fn(|a| p[a] - n[a] * y[i]);
                let prev: [f64; 3] = std::array::from_fn(|a| p0[a] - n[a] * give[i]);
                let vel: [f64; 3] = std::array::from_fn(|a| (pos[a] - prev[a]) / dt);
                next.set_tool_state(i, Some(ToolState::at_position(pos, vel, t)));
            }
            next.advance(1)?;
            let f = normal_forces(&mut next, &normals)?;
            let g = (0..y.len()).map(|i| y[i] - c * f[i]).collect();
            Ok((next, f, g))
        };
        // g is increasing in each tool's give with slope at least 1 (the force falls as
        // the tool backs away), so the give the first attempt's force asks for,
        // `y - g(y)`, lies past the root: the two bracket it, and the Illinois variant of
        // regula falsi closes the bracket even across the kink where contact starts.
        let y_a = give.clone();
        let (mut best, mut f, g_a) = attempt(&y_a)?;
        let mut y = y_a.clone();
        let done = |g: &[f64]| pushes.iter().all(|&i| g[i].abs() <= GIVE_TOLERANCE_M);
        let mut converged = done(&g_a);
        let (mut lo, mut g_lo, mut hi, mut g_hi) = (y_a.clone(), g_a.clone(), y_a.clone(), g_a);
        for &i in &pushes {
            let other = lo[i] - g_lo[i];
            if g_lo[i] > 0.0 {
                lo[i] = other;
                g_lo[i] = f64::NAN;
            } else {
                hi[i] = other;
                g_hi[i] = f64::NAN;
            }
        }
        let mut side = vec![0i8; normals.len()];
        for _ in 0..MAX_ITERATIONS {
            if converged {
                break;
            }
            let trial: Vec<f64> = (0..normals.len())
                .map(|i| {
                    if g_lo[i].is_nan() {
                        lo[i]
                    } else if g_hi[i].is_nan() {
                        hi[i]
                    } else if g_hi[i] > g_lo[i] {
                        hi[i] - g_hi[i] * (hi[i] - lo[i]) / (g_hi[i] - g_lo[i])
                    } else {
                        0.5 * (lo[i] + hi[i])
                    }
                })
                .collect();
            let (next, f1, g) = attempt(&trial)?;
            (best, f, y) = (next, f1, trial.clone());
            converged = done(&g);
            for &i in &pushes {
                if g_lo[i].is_nan() || (!g_hi[i].is_nan() && g[i] <= 0.0) {
                    (lo[i], g_lo[i]) = (trial[i], g[i]);
                    if side[i] == -1 && !g_hi[i].is_nan() {
                        g_hi[i] *= 0.5;
                    }
                    side[i] = -1;
                } else {
                    (hi[i], g_hi[i]) = (trial[i], g[i]);
                    if side[i] == 1 && !g_lo[i].is_nan() {
                        g_lo[i] *= 0.5;
                    }
                    side[i] = 1;
                }
            }
        }
        if !converged {
            return Err(Error::BadOption {
                option: "compliance".into(),
                message: format!(
                    "{c} m/N: the machine's give does not settle at t = {t:.4} s in \
                     {MAX_ITERATIONS} iterations"
                ),
            });
        }
        st = best;
        give = y;
        ts.push(st.time_s());
        fs.push(f[tool]);
    }
    Ok((ts, fs))
}
