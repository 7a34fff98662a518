//! The paper's Table 1, done properly: the distance and the volume penalty on the default
//! experiment's block, the cost of one contact evaluation and the force error of each
//! against a converged reference, on both backends; and the cost of one evaluation as the
//! lattice grows around a fixed tool.
//!
//! The scene ([`table1_scene`]): the default 10 x 5 x 7 cm, 510 g dough block with its
//! placeholder material given as moduli (so refining the lattice keeps the material), the
//! -x face held, and a tool pressing the middle of the +x face along -x at 2 cm/s for
//! 0.25 s (5 mm) then holding for 0.25 s. The volume tool is the paper's square prism
//! (1 x 1 cm base, 1.2 cm long); the distance tool is the point at the centre of the
//! prism's base. Penalties: `lambda = 2e6 N/m^3` for the prism and `lambda = 2e6 * 1 cm^2
//! = 200 N/m` for the point (the same stiffness for a flat contact), `mu = 1 N*s/m`.
//! The reference is the prism on the lattice refined twice over with 0.5 mm voxels (the
//! shape the paper's experiment used), so the distance penalty's error includes what a
//! point cannot represent, as in the paper.

use std::sync::Arc;
use std::time::Instant;

use crate::cpu::CpuStepper;
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, GpuStepper};
use crate::model::Model;
use crate::scene::{
    ConstraintKind, ConstraintSpec, MaterialSpec, NodeSelector, PenaltyKind, Scene, ShapeSpec,
    ToolSpec,
};
use crate::stepper::Stepper;

/// Press speed, m/s, and press time, s.
const SPEED_M_S: f64 = 0.02;
const PRESS_S: f64 = 0.25;
/// Prism length along the press, m (it reaches 5 mm in).
const PRISM_LENGTH_M: f64 = 0.012;

/// The Table 1 scene for `penalty` (`Distance` or `Volume`), the default lattice refined
/// `refine` times per axis, voxel edge `voxel_m` (volume only). With `static_depth_m`, the
/// tool stands still at that depth from t = 0 (for timing one evaluation).
pub fn table1_scene(
    penalty: PenaltyKind,
    refine: u64,
    voxel_m: f64,
    static_depth_m: Option<f64>,
) -> Result<Scene> {
    let mut s = Scene::default_scene();
    s.object.divisions = s.object.divisions.map(|d| d * refine);
    // The default per-link values at 1 cm spacing, as moduli: E = beta k / h.
    let beta = crate::model::neighbourhood_factor(s.object.neighbours);
    let h = 0.01;
    s.material = MaterialSpec {
        young: Some(beta * 40.0 / h),
        eta1: Some(beta * 0.2 / h),
        eta2: Some(beta * 30.0 / h),
        ..Default::default()
    };
    s.constraints = vec![ConstraintSpec {
        name: "wall".into(),
        nodes: NodeSelector::Named("-x".into()),
        kind: ConstraintKind::Fixed,
        keyframes: None,
    }];
    let (y, z, face) = (0.025, 0.035, 0.10);
    let (offset, shape, lambda, voxel) = match penalty {
        PenaltyKind::Volume => (
            0.5 * PRISM_LENGTH_M,
            ShapeSpec::Box {
                size: [PRISM_LENGTH_M, 0.01, 0.01],
            },
            2e6,
            Some(voxel_m),
        ),
        _ => (0.0, ShapeSpec::Point, 200.0, None),
    };
    let depth = SPEED_M_S * PRESS_S;
    let keyframes = match static_depth_m {
        Some(d) => vec![[0.0, face + offset - d, y, z]],
        None => vec![
            [0.0, face + offset, y, z],
            [PRESS_S, face + offset - depth, y, z],
        ],
    };
    s.tools = vec![ToolSpec {
        name: "tool".into(),
        shape,
        keyframes,
        orientation: None,
        penalty,
        lambda,
        mu: 1.0,
        voxel,
        friction: None,
    }];
    s.simulation.duration = 2.0 * PRESS_S;
    s.simulation.dt = 1e-4;
    s.output.every = Some(1e-3);
    // Substeps that keep the explicit integrator stable at this resolution.
    let crit = crate::model::stability::critical_step_s(&Model::from_scene(&s)?);
    s.simulation.substeps =
        crate::scene::Substeps::Count(((s.simulation.dt / (0.8 * crit)).ceil() as u64).max(1));
    s.validate()?;
    Ok(s)
}

/// The tool's force along the press (N, positive while the object pushes back) at every
/// output sample of a run, and the run's wall time (s).
pub fn press_force(scene: &Scene, stepper: &mut dyn Stepper) -> Result<(Vec<f64>, f64)> {
    let t0 = Instant::now();
    let (samples, _) = crate::run::record_samples(scene, stepper)?;
    let wall = t0.elapsed().as_secs_f64();
    Ok((samples.iter().map(|s| s.tool_force_n[0][0]).collect(), wall))
}

/// Mean and largest absolute difference of two force records, N.
pub fn force_error(f: &[f64], reference: &[f64]) -> (f64, f64) {
    let n = f.len().min(reference.len()).max(1);
    let d: Vec<f64> = f
        .iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs())
        .collect();
    (
        d.iter().sum::<f64>() / n as f64,
        d.iter().copied().fold(0.0, f64::max),
    )
}

/// Mean wall time of one contact evaluation on the CPU, s, at the stepper's current state
/// (repeated for at least `min_s` seconds).
pub fn cpu_contact_eval_s(st: &mut CpuStepper, min_s: f64) -> f64 {
    st.evaluate_contact();
    let t0 = Instant::now();
    let mut n = 0u64;
    let mut block = 16u64;
    loop {
        for _ in 0..block {
            st.evaluate_contact();
        }
        n += block;
        let t = t0.elapsed().as_secs_f64();
        // On a stop request the mean so far; the caller's next timing loop stops.
        if t >= min_s || crate::run::stop_requested() {
            return t / n as f64;
        }
        block *= 2;
    }
}

/// One row of the Table 1 report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Table1Row {
    /// `distance` or `volume`.
    pub penalty: String,
    /// Lattice intervals per axis.
    pub divisions: [u64; 3],
    /// Voxel edge, m (volume only).
    pub voxel_m: Option<f64>,
    /// Backend and adapter.
    pub backend: String,
    /// Wall time of one contact evaluation, us, at the end of the run (the tool held 5 mm
    /// in, the object deformed under it; GPU: the step time with the tool held 5 mm deep
    /// minus without it).
    pub contact_eval_us: f64,
    /// Wall time of one integration step of the same lattice without the tool on the same
    /// backend, us, measured in the same run (at 1x: the default lattice).
    pub lattice_step_us: f64,
    /// `contact_eval_us / lattice_step_us`: what the contact adds to a step, in steps.
    pub eval_per_step: f64,
    /// Wall time per simulated second of the whole run, s.
    pub wall_per_sim_s: f64,
    /// Mean absolute force error against the reference, N.
    pub mean_error_n: f64,
    /// Largest absolute force error, N.
    pub max_error_n: f64,
    /// The run's peak force, N.
    pub peak_n: f64,
}

/// Wall time of one integration step of `scene` without its tools (CPU), us.
pub fn cpu_bare_step_us(scene: &Scene, min_s: f64) -> Result<f64> {
    let mut bare = scene.clone();
    bare.tools.clear();
    let mut st = CpuStepper::new(Model::from_scene(&bare)?);
    let (n, t) = crate::bench::time_steps(&mut st, 64, min_s)?;
    Ok(t / n as f64 * 1e6)
}

/// The time per evaluation of a tool held at 5 mm depth in an undeformed lattice refined
/// `refine` times (CPU), us.
pub fn eval_us_at(penalty: PenaltyKind, refine: u64, voxel_m: f64, min_s: f64) -> Result<f64> {
    let s = table1_scene(penalty, refine, voxel_m, Some(0.005))?;
    let mut st = CpuStepper::new(Model::from_scene(&s)?);
    Ok(cpu_contact_eval_s(&mut st, min_s) * 1e6)
}

/// Cost of one contact evaluation as the lattice grows around the same tool, held 5 mm
/// deep in the undeformed lattice (CPU).
#[derive(Debug, Clone, serde::Serialize)]
pub struct GrowthRow {
    /// Refinement of the default lattice per axis.
    pub refine: u64,
    /// Its nodes.
    pub nodes: u64,
    /// The distance tool's evaluation, us.
    pub distance_eval_us: f64,
    /// The volume tool's evaluation (1 mm voxels), us.
    pub volume_eval_us: f64,
    /// One integration step of that lattice without a tool, us (same run).
    pub lattice_step_us: f64,
}

/// The whole Table 1 report: the reference, one row per case and backend, the growth.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Table1Report {
    /// The reference's lattice intervals per axis.
    pub reference_divisions: [u64; 3],
    /// The reference's peak force, N.
    pub reference_peak_n: f64,
    /// The cases.
    pub rows: Vec<Table1Row>,
    /// Evaluation cost against lattice size.
    pub growth: Vec<GrowthRow>,
}

fn penalty_name(p: PenaltyKind) -> &'static str {
    if p == PenaltyKind::Volume {
        "volume"
    } else {
        "distance"
    }
}

/// Runs the Table 1 cases: the reference (the prism on the default lattice refined
/// `reference_refine` times, 0.5 mm voxels, CPU f64), then the distance and volume
/// penalties at 1x (1 mm and 0.5 mm voxels) and at `reference_refine` x on the CPU and,
/// with `ctx`, at 1x on the GPU (the device's pipelines, compiled once); then the
/// growth of one evaluation's cost with the lattice. `min_time_s` bounds each timing.
pub fn table1_report(
    ctx: Option<Arc<GpuContext>>,
    reference_refine: u64,
    min_time_s: f64,
) -> Result<Table1Report> {
    if !(1..=4).contains(&reference_refine) {
        return Err(Error::invalid("reference_refine", "must be 1 to 4"));
    }
    let rr = reference_refine;
    let ref_scene = table1_scene(PenaltyKind::Volume, rr, 5e-4, None)?;
    let ref_model = Model::from_scene(&ref_scene)?;
    eprintln!(
        "reference: prism, {:?} divisions, 0.5 mm voxels, {} substeps (CPU f64) ...",
        ref_scene.object.divisions, ref_model.substeps
    );
    let mut st = CpuStepper::new(ref_model);
    let (reference, _) = press_force(&ref_scene, &mut st)?;
    let gpu_stepper = |scene: &Scene| -> Result<Option<GpuStepper>> {
        ctx.as_ref()
            .map(|c| GpuStepper::new(c.clone(), Model::from_scene(scene)?))
            .transpose()
    };
    let cases = [
        (PenaltyKind::Distance, 1, 1e-3),
        (PenaltyKind::Volume, 1, 1e-3),
        (PenaltyKind::Volume, 1, 5e-4),
        (PenaltyKind::Distance, rr, 1e-3),
        (PenaltyKind::Volume, rr, 1e-3),
    ];
    let mut rows = Vec::new();
    for (pen, refine, voxel) in cases {
        let scene = table1_scene(pen, refine, voxel, None)?;
        let mut st = CpuStepper::new(Model::from_scene(&scene)?);
        let (f, wall) = press_force(&scene, &mut st)?;
        let (mean, max) = force_error(&f, &reference);
        let eval = cpu_contact_eval_s(&mut st, 0.2 * min_time_s) * 1e6;
        let step_us = cpu_bare_step_us(&scene, 0.2 * min_time_s)?;
        let peak = f.iter().copied().fold(0.0, f64::max);
        let voxel_m = (pen == PenaltyKind::Volume).then_some(voxel);
        rows.push(Table1Row {
            penalty: penalty_name(pen).into(),
            divisions: scene.object.divisions,
            voxel_m,
            backend: st.backend_name(),
            contact_eval_us: eval,
            lattice_step_us: step_us,
            eval_per_step: eval / step_us.max(1e-9),
            wall_per_sim_s: wall / scene.simulation.duration,
            mean_error_n: mean,
            max_error_n: max,
            peak_n: peak,
        });
        if refine != 1 {
            continue;
        }
        let Some(mut g) = gpu_stepper(&scene)? else {
            continue;
        };
        let (fg, wall_g) = press_force(&scene, &mut g)?;
        let (mean, max) = force_error(&fg, &reference);
        // The contact's share of a step: with the tool held 5 mm deep, minus without.
        let held = table1_scene(pen, refine, voxel, Some(0.005))?;
        let mut bare = held.clone();
        bare.tools.clear();
        let (mut with, mut without) = match (gpu_stepper(&held)?, gpu_stepper(&bare)?) {
            (Some(a), Some(b)) => (a, b),
            _ => continue,
        };
        let (n1, t1) = crate::bench::time_steps(&mut with, 64, min_time_s)?;
        let (n0, t0) = crate::bench::time_steps(&mut without, 64, min_time_s)?;
        let bare_us = t0 / n0 as f64 * 1e6;
        let eval_g = ((t1 / n1 as f64) - (t0 / n0 as f64)).max(0.0) * 1e6;
        rows.push(Table1Row {
            penalty: penalty_name(pen).into(),
            divisions: scene.object.divisions,
            voxel_m,
            backend: g.backend_name(),
            contact_eval_us: eval_g,
            lattice_step_us: bare_us,
            eval_per_step: eval_g / bare_us.max(1e-9),
            wall_per_sim_s: wall_g / scene.simulation.duration,
            mean_error_n: mean,
            max_error_n: max,
            peak_n: fg.iter().copied().fold(0.0, f64::max),
        });
    }
    let mut growth = Vec::new();
    for refine in [1, 2, 4] {
        let nodes: u64 = Scene::default_scene()
            .object
            .divisions
            .iter()
            .map(|x| x * refine + 1)
            .product();
        growth.push(GrowthRow {
            refine,
            nodes,
            distance_eval_us: eval_us_at(PenaltyKind::Distance, refine, 1e-3, 0.2 * min_time_s)?,
            volume_eval_us: eval_us_at(PenaltyKind::Volume, refine, 1e-3, 0.2 * min_time_s)?,
            lattice_step_us: cpu_bare_step_us(
                &table1_scene(PenaltyKind::Volume, refine, 1e-3, Some(0.005))?,
                0.2 * min_time_s,
            )?,
        });
    }
    Ok(Table1Report {
        reference_divisions: ref_scene.object.divisions,
        reference_peak_n: reference.iter().copied().fold(0.0, f64::max),
        rows,
        growth,
    })
}

impl Table1Report {
    /// The report as Markdown: the reference line, the table of cases, the growth table.
    pub fn markdown(&self) -> String {
        use std::fmt::Write;
        let mut out = String::new();
        let d = self.reference_divisions;
        let _ = writeln!(
            out,
            "reference peak force {:.4} N (prism, {d:?} divisions, 0.5 mm voxels)\n",
            self.reference_peak_n
        );
        out.push_str(
            "| penalty | divisions | voxel (mm) | backend | us per contact evaluation | us per lattice step | evaluation / step | wall s per sim s | mean error (N) | max error (N) | peak (N) |\n",
        );
        out.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
        for r in &self.rows {
            let d = r.divisions;
            let _ = writeln!(
                out,
                "| {} | {}x{}x{} | {} | {} | {:.2} | {:.2} | {:.2} | {:.3} | {:.4} | {:.4} | {:.4} |",
                r.penalty,
                d[0],
                d[1],
                d[2],
                r.voxel_m
                    .map(|v| format!("{}", v * 1e3))
                    .unwrap_or("-".into()),
                r.backend.split(" (").next().unwrap_or(""),
                r.contact_eval_us,
                r.lattice_step_us,
                r.eval_per_step,
                r.wall_per_sim_s,
                r.mean_error_n,
                r.max_error_n,
                r.peak_n
            );
        }
        out.push_str(
            "\nHeld 5 mm deep in the undeformed lattice:\n\n| lattice | nodes | distance us/eval | volume us/eval (1 mm voxels) | volume / distance | us per lattice step | volume eval / step |\n",
        );
        out.push_str("|---|---|---|---|---|---|---|\n");
        for g in &self.growth {
            let _ = writeln!(
                out,
                "| default x{} | {} | {:.2} | {:.2} | {:.1} | {:.2} | {:.2} |",
                g.refine,
                g.nodes,
                g.distance_eval_us,
                g.volume_eval_us,
                g.volume_eval_us / g.distance_eval_us.max(1e-9),
                g.lattice_step_us,
                g.volume_eval_us / g.lattice_step_us.max(1e-9)
            );
        }
        out
    }

    /// The report as JSON lines: one per case, then one per growth row.
    pub fn json_lines(&self) -> String {
        let mut out = String::new();
        for r in &self.rows {
            out.push_str(&serde_json::to_string(r).unwrap_or_default());
            out.push('\n');
        }
        for g in &self.growth {
            out.push_str(&serde_json::to_string(g).unwrap_or_default());
            out.push('\n');
        }
        out
    }
}
