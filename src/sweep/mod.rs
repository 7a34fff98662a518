//! Speed against error (`rheotouch sweep`): one or more scenes run over a grid of lattice
//! refinements, integrator steps, integrators, voxel sizes and backends; each run's wall
//! time per simulated second against its force error relative to a converged reference,
//! as a table (Markdown and CSV) and a plot with the Pareto front marked.
//!
//! Refining a lattice must not change the material or the contact: per-link `k`, `c1`,
//! `c2` are turned into moduli at the scene's own spacing (`E = beta k / h`, the same
//! conversion the scene format documents), and the node-wise penalties of plates and the
//! floor (N/m and N*s/m per node) are scaled with the area a surface node stands for
//! (by the ratio of the surface node counts, about `1 / f^2` for a refinement `f`), so
//! that their sum over the surface stays. Distance (N/m) and volume (N/m^3) penalties need no
//! scaling. The reference is the finest lattice of the grid (times `reference_refine`),
//! on the CPU (f64), symplectic, at the smallest step of the grid split into the substeps
//! its stability estimate asks for, with the finest voxels: the most accurate run the grid
//! describes. Errors are the largest (and RMS) difference of the tools' forces (the
//! constraint reactions for a scene without tools) over the common sample times, relative
//! to the reference's peak.

mod report;

pub use report::{markdown, plot, write_csv};

use std::sync::Arc;
use std::time::Instant;

use crate::cpu::CpuStepper;
use crate::error::{Error, Result};
use crate::gpu::{GpuContext, GpuStepper};
use crate::model::{LinkWeights, Model, stability};
use crate::output::chatter;
use crate::scene::{IntegratorKind, MaterialSpec, PenaltyKind, Scene, Substeps};
use crate::stepper::{Sample, Stepper};

/// A backend a sweep runs on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SweepBackend {
    /// The f64 CPU stepper.
    Cpu,
    /// The f32 GPU stepper.
    Gpu,
}

/// The grid a sweep covers.
#[derive(Debug, Clone)]
pub struct SweepGrid {
    /// Lattice refinements: each axis's divisions times this (1 = the scene's own).
    pub refinements: Vec<f64>,
    /// Integrator steps, s (each must divide the scene's output interval).
    pub steps_s: Vec<f64>,
    /// Integrators.
    pub integrators: Vec<IntegratorKind>,
    /// Voxel edges for the volume tools, m (empty: the scene's own).
    pub voxels_m: Vec<f64>,
    /// Backends.
    pub backends: Vec<SweepBackend>,
    /// Simulated time per run, s (default: the scene's duration).
    pub duration_s: Option<f64>,
    /// The reference's refinement over the grid's finest (1 = the finest grid lattice).
    pub reference_refine: f64,
    /// Link weightings to compare (empty: each scene's own). The reference always uses
    /// cell weights, so every weighting is measured against the same converged run.
    pub weights: Vec<LinkWeights>,
}

/// Seconds after a keyframe corner left out of [`SweepRow::max_error_smooth`] (where the
/// force changes steeply, a sample's error is mostly its timing) and of the chatter off
/// corners.
pub use crate::keyframes::CORNER_WINDOW_S;

/// One run of a sweep.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SweepRow {
    /// Scene name (file stem) and its tools' penalties.
    pub scene: String,
    /// The tools' penalty methods, `+`-joined (`-` without tools).
    pub penalty: String,
    /// Lattice refinement over the scene's own.
    pub refinement: f64,
    /// Intervals per axis.
    pub divisions: [u64; 3],
    /// Lattice points.
    pub nodes: usize,
    /// `symplectic` or `implicit`.
    pub integrator: String,
    /// The scene's step `dt`, s.
    pub dt_s: f64,
    /// Substeps per `dt` (1 unless the reference needed more).
    pub substeps: u64,
    /// Voxel edge of the volume tools, m (`None` without them).
    pub voxel_m: Option<f64>,
    /// `cpu` or `gpu (adapter)`.
    pub backend: String,
    /// `ok`, `unstable` (over the critical step: not run), `diverged`, or an error.
    pub status: String,
    /// Wall time per simulated second, s (< 1 is faster than real time).
    pub wall_per_sim_s: Option<f64>,
    /// Largest force error over the run, relative to the reference's peak.
    pub max_error: Option<f64>,
    /// RMS force error, relative to the reference's peak.
    pub rms_error: Option<f64>,
    /// Largest force error outside the [`CORNER_WINDOW_S`] after each keyframe corner,
    /// relative to the reference's peak.
    pub max_error_smooth: Option<f64>,
    /// `cell` or `uniform` link weights.
    pub link_weights: String,
    /// Mean conjugate-gradient iterations per step (CPU implicit runs).
    pub cg_iterations: Option<f64>,
    /// The run's chatter off corners: the largest over its tools of the largest second
    /// difference of force between samples outside the [`CORNER_WINDOW_S`] after each
    /// keyframe corner, relative to that tool's peak
    /// ([`Chatter`](crate::output::chatter::Chatter)).
    pub chatter: Option<f64>,
    /// On the Pareto front of (wall time, largest error) over every row.
    pub pareto: bool,
}

impl SweepRow {
    /// Whether the run keeps 1 kHz force updates in real time under `max_error`: the step
    /// at most 1 ms, faster than real time, and the error under the bound.
    pub fn meets(&self, max_error: f64) -> bool {
        self.dt_s <= 1e-3 + 1e-12
            && self.wall_per_sim_s.is_some_and(|w| w <= 1.0)
            && self.max_error.is_some_and(|e| e < max_error)
    }
}

/// The scene refined `f` times per axis with the material and the penalties kept (see the
/// module documentation). Needs a 3D lattice for per-link parameters.
pub fn refine(scene: &Scene, f: f64) -> Result<Scene> {
    if !(f > 0.0 && f.is_finite()) {
        return Err(Error::BadOption {
            option: "--refine".into(),
            message: format!(
                "{}: a refinement must be a positive number of times per axis",
                crate::scene::validate::num(f)
            ),
        });
    }
    let mut s = scene.clone();
    let o = &scene.object;
    s.object.divisions = o.divisions.map(|d| {
        if d == 0 {
            0
        } else {
            ((d as f64 * f).round() as u64).max(1)
        }
    });
    let m = &scene.material;
    if let (Some(k), Some(c1), Some(c2)) = (m.k, m.c1, m.c2) {
        if o.divisions.contains(&0) {
            return Err(Error::invalid(
                "material",
                "refining a flat or line lattice with per-link k, c1, c2 would change the \
                 material; give the scene a 3D lattice",
            ));
        }
        let h = Model::from_scene(scene)?.lattice.mean_spacing_m();
        let beta = crate::model::neighbourhood_factor(o.neighbours);
        s.material = MaterialSpec {
            young: Some(beta * k / h),
            eta1: Some(beta * c1 / h),
            eta2: Some(beta * c2 / h),
            link_weights: m.link_weights,
            ..Default::default()
        };
    }
    // The node-wise penalties act per surface node. With cell weights a node stands for
    // its share of a cell face, so the penalty per area is kept: lambda and mu scale with
    // the cell face across the plane's dominant axis. With uniform weights every surface
    // node counts once, so their sum over the surface is kept.
    let spacing = |sc: &Scene| -> [f64; 3] {
        std::array::from_fn(|a| {
            let d = sc.object.divisions[a];
            if d == 0 {
                1.0
            } else {
                sc.object.size[a] / d as f64
            }
        })
    };
    let (h0, h1) = (spacing(scene), spacing(&s));
    let cell = scene.material.link_weights == crate::model::LinkWeights::Cell;
    let surface = |sc: &Scene| -> f64 {
        let d = sc.object.divisions;
        let (n, _, _) = crate::model::lattice::counts(d, sc.object.neighbours);
        let inner: u64 = d.iter().map(|&d| d.saturating_sub(1)).product();
        (n - inner) as f64
    };
    let nodes_ratio = surface(scene) / surface(&s);
    let ratio = |normal: [f64; 3]| -> f64 {
        if !cell {
            return nodes_ratio;
        }
        let bits = crate::model::weights::plane_share_bits(normal, crate::model::LinkWeights::Cell);
        (0..3)
            .filter(|&a| bits & crate::model::weights::boundary_bit(a) != 0)
            .map(|a| h1[a] / h0[a])
            .product()
    };
    for t in &mut s.tools {
        if let (PenaltyKind::Nodes, crate::scene::ShapeSpec::Plate { normal }) =
            (t.penalty, &t.shape)
        {
            let r = ratio(*normal);
            t.lambda *= r;
            t.mu *= r;
        }
    }
    if let Some(fl) = &mut s.floor {
        let r = ratio(fl.normal);
        fl.lambda *= r;
        fl.mu *= r;
    }
    s.validate()?;
    Ok(s)
}

/// The tools' penalties of a scene, `+`-joined.
fn penalties(scene: &Scene) -> String {
    if scene.tools.is_empty() {
        return "-".into();
    }
    scene
        .tools
        .iter()
        .map(|t| match t.penalty {
            PenaltyKind::Nodes => "nodes",
            PenaltyKind::Distance => "distance",
            PenaltyKind::Volume => "volume",
        })
        .collect::<Vec<_>>()
        .join("+")
}

fn has_volume(scene: &Scene) -> bool {
    scene.tools.iter().any(|t| t.penalty == PenaltyKind::Volume)
}

/// A run's force record: per sample time (us) the force vectors compared.
type Record = Vec<(i64, Vec<[f64; 3]>)>;

/// Runs `scene` on `stepper`, keeping its force record bounded (every sample of a short
/// run; of a long one every `stride`-th, [`Thinned`](crate::output::Thinned)), so a sweep's
/// memory does not grow with the duration; runs with the same sample times keep the same
/// ones.
fn record_forces(
    scene: &Scene,
    stepper: &mut dyn Stepper,
    tools: bool,
) -> Result<(Record, crate::run::RunSummary)> {
    let mut kept = crate::output::Thinned::<(i64, Vec<[f64; 3]>)>::default();
    let summary = crate::run::run_scene(
        scene,
        stepper,
        &mut [&mut crate::run::OnSample(|s: &Sample| {
            let f = if tools {
                s.tool_force_n.clone()
            } else {
                s.constraint_force_n.clone()
            };
            kept.push(((s.time_s * 1e6).round() as i64, f));
            Ok(())
        })],
    )?;
    Ok((kept.into_rows(), summary))
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// The errors of a run against the reference.
struct Errors {
    /// Largest difference, N.
    max: f64,
    /// RMS difference, N.
    rms: f64,
    /// Largest difference outside the corner windows, N.
    max_smooth: f64,
    /// The reference's peak, N.
    peak: f64,
}

/// Differences of `a` from `reference`; `corners_us` are the keyframe corners (us), the
/// [`CORNER_WINDOW_S`] after each left out of [`Errors::max_smooth`].
fn errors(a: &Record, reference: &Record, corners_us: &[i64]) -> Errors {
    let r: std::collections::HashMap<i64, &Vec<[f64; 3]>> =
        reference.iter().map(|(t, f)| (*t, f)).collect();
    let peak = reference
        .iter()
        .flat_map(|(_, f)| f.iter().map(|v| norm(*v)))
        .fold(0.0, f64::max);
    let window = (CORNER_WINDOW_S * 1e6).round() as i64;
    let (mut max, mut max_smooth, mut sum, mut n) = (0.0f64, 0.0f64, 0.0, 0usize);
    for (t, f) in a {
        if let Some(g) = r.get(t) {
            let near = corners_us.iter().any(|&c| *t >= c && *t <= c + window);
            for (x, y) in f.iter().zip(g.iter()) {
                let d = norm([x[0] - y[0], x[1] - y[1], x[2] - y[2]]);
                max = max.max(d);
                if !near {
                    max_smooth = max_smooth.max(d);
                }
                sum += d * d;
                n += 1;
            }
        }
    }
    Errors {
        max,
        rms: (sum / n.max(1) as f64).sqrt(),
        max_smooth,
        peak,
    }
}

/// The keyframe times of a scene's tools and moving constraints, us.
fn corner_times_us(scene: &Scene) -> Vec<i64> {
    scene
        .keyframe_corners_s()
        .into_iter()
        .map(|t| (t * 1e6).round() as i64)
        .collect()
}

impl SweepGrid {
    /// Refuses an empty or non-positive grid (NaN, infinite, negative values), naming the
    /// flag and the value as given.
    pub fn validate(&self) -> Result<()> {
        // The grid comes from flags: a refusal names the flag and the value as given (NaN
        // too), not a scene key.
        let bad = |option: &str, message: String| -> Result<()> {
            Err(Error::BadOption {
                option: format!("sweep {option}"),
                message,
            })
        };
        for (option, empty) in [
            ("--refine", self.refinements.is_empty()),
            ("--dt", self.steps_s.is_empty()),
            ("--integrator", self.integrators.is_empty()),
            ("--backend", self.backends.is_empty()),
        ] {
            if empty {
                bad(option, "no values given".into())?;
            }
        }
        let positive = |v: f64| v > 0.0 && v.is_finite();
        for &f in &self.refinements {
            if !positive(f) {
                bad(
                    "--refine",
                    format!("{f}: each refinement must be a positive number"),
                )?;
            }
        }
        if !(self.reference_refine >= 1.0 && self.reference_refine.is_finite()) {
            bad(
                "--reference-refine",
                format!("{}: must be a number of at least 1", self.reference_refine),
            )?;
        }
        for &dt in &self.steps_s {
            if !positive(dt) {
                bad(
                    "--dt",
                    format!("{dt}: each time step must be a positive number of seconds"),
                )?;
            }
        }
        for &v in &self.voxels_m {
            if !positive(v) {
                bad(
                    "--voxel",
                    format!("{v}: each voxel edge must be a positive length in m"),
                )?;
            }
        }
        if let Some(d) = self.duration_s
            && !positive(d)
        {
            bad(
                "--duration",
                format!("{d}: must be a positive number of seconds"),
            )?;
        }
        Ok(())
    }
}

/// Runs every point of `grid` on every scene. `progress` gets one line per run.
pub fn sweep(
    scenes: &[(String, Scene)],
    grid: &SweepGrid,
    gpu: Option<Arc<GpuContext>>,
    mut progress: impl FnMut(&str),
) -> Result<Vec<SweepRow>> {
    grid.validate()?;
    let finest = grid.refinements.iter().copied().fold(0.0, f64::max);
    let smallest_dt = grid.steps_s.iter().copied().fold(f64::INFINITY, f64::min);
    let mut rows = Vec::new();
    for (name, base) in scenes {
        let mut base = base.clone();
        if let Some(d) = grid.duration_s {
            base.simulation.duration = d;
        }
        let every = base.output.every.unwrap_or(base.simulation.dt);
        base.output.every = Some(every);
        for &dt in &grid.steps_s {
            let ratio = every / dt;
            if (ratio - ratio.round()).abs() > 1e-6 * ratio.max(1.0) || ratio < 1.0 - 1e-9 {
                return Err(Error::BadOption {
                    option: "sweep --dt".into(),
                    message: format!(
                        "{dt} s does not divide the output interval {every} s of {name} \
                         (every run is sampled at the same times)"
                    ),
                });
            }
        }
        let vol = has_volume(&base);
        if !vol && !grid.voxels_m.is_empty() {
            progress(&format!(
                "notice: --voxel: {name} has no volume tool, so the voxel sizes change \
                 nothing there (each of its points runs once)"
            ));
        }
        let voxels: Vec<Option<f64>> = if vol && !grid.voxels_m.is_empty() {
            grid.voxels_m.iter().map(|&v| Some(v)).collect()
        } else {
            vec![None]
        };
        let with_voxel = |s: &mut Scene, v: Option<f64>| {
            if let Some(v) = v {
                for t in &mut s.tools {
                    if t.penalty == PenaltyKind::Volume {
                        t.voxel = Some(v);
                    }
                }
            }
        };
        // The reference.
        let corners = corner_times_us(&base);
        let mut cell_base = base.clone();
        cell_base.material.link_weights = LinkWeights::Cell;
        let mut reference = refine(&cell_base, finest * grid.reference_refine)?;
        reference.simulation.dt = smallest_dt;
        reference.simulation.integrator = IntegratorKind::Symplectic;
        reference.simulation.substeps = Substeps::Auto(crate::scene::AutoWord::Auto);
        let finest_voxel = voxels
            .iter()
            .flatten()
            .copied()
            .fold(f64::INFINITY, f64::min);
        with_voxel(
            &mut reference,
            finest_voxel.is_finite().then_some(finest_voxel),
        );
        reference.validate()?;
        let ref_model = Model::from_scene(&reference)?;
        progress(&format!(
            "{name}: reference {:?} divisions, dt {:e} s x {} substeps, CPU f64",
            reference.object.divisions, reference.simulation.dt, ref_model.substeps
        ));
        if let Some(n) = crate::run::long_run_notice(&reference, &ref_model) {
            progress(&format!(
                "notice: the reference run: {n}; Ctrl-C stops the sweep"
            ));
        }
        let tools = !base.tools.is_empty();
        let mut st = CpuStepper::new(ref_model);
        let fref = match record_forces(&reference, &mut st, tools) {
            Ok((record, _)) => record,
            // Stopped by a signal: the runs finished so far are the result.
            Err(Error::Interrupted { .. }) => break,
            Err(e) => return Err(e),
        };

        let weightings = if grid.weights.is_empty() {
            vec![base.material.link_weights]
        } else {
            grid.weights.clone()
        };
        for &weights in &weightings {
            let mut base = base.clone();
            base.material.link_weights = weights;
            for &f in &grid.refinements {
                for &voxel in &voxels {
                    for &integrator in &grid.integrators {
                        for &dt in &grid.steps_s {
                            let mut s = refine(&base, f)?;
                            s.simulation.dt = dt;
                            s.simulation.substeps = Substeps::Count(1);
                            s.simulation.integrator = integrator;
                            with_voxel(&mut s, voxel);
                            s.validate()?;
                            let model = Model::from_scene(&s)?;
                            for &backend in &grid.backends {
                                let mut row = SweepRow {
                                    scene: name.clone(),
                                    penalty: penalties(&s),
                                    refinement: f,
                                    divisions: s.object.divisions,
                                    nodes: model.lattice.node_count(),
                                    integrator: integrator.name().into(),
                                    dt_s: dt,
                                    substeps: 1,
                                    voxel_m: voxel.or_else(|| {
                                        s.tools.iter().find_map(|t| t.voxel).filter(|_| vol)
                                    }),
                                    backend: "cpu".into(),
                                    status: "ok".into(),
                                    wall_per_sim_s: None,
                                    max_error: None,
                                    rms_error: None,
                                    max_error_smooth: None,
                                    link_weights: weights.name().into(),
                                    cg_iterations: None,
                                    chatter: None,
                                    pareto: false,
                                };
                                if backend == SweepBackend::Gpu {
                                    match &gpu {
                                        Some(ctx) => {
                                            row.backend = format!("gpu ({})", ctx.info.name)
                                        }
                                        None => continue,
                                    }
                                }
                                if stability::guard(&model, dt).is_some() {
                                    row.status = "unstable".into();
                                } else {
                                    let timed = |st: &mut dyn Stepper| {
                                        let t0 = Instant::now();
                                        let r = record_forces(&s, st, tools);
                                        (r, t0.elapsed().as_secs_f64())
                                    };
                                    let (outcome, wall) = match backend {
                                        SweepBackend::Cpu => {
                                            let mut c = CpuStepper::new(model.clone());
                                            let out = timed(&mut c);
                                            row.cg_iterations = c.solve_stats().map(|st| {
                                                st.total_iterations as f64
                                                    / (c.step_count().max(1)) as f64
                                            });
                                            out
                                        }
                                        SweepBackend::Gpu => {
                                            let Some(ctx) = &gpu else {
                                                continue;
                                            };
                                            // The device's pipelines are compiled once.
                                            match GpuStepper::new(ctx.clone(), model.clone()) {
                                                Ok(mut g) => timed(&mut g),
                                                Err(e) => (Err(e), 0.0),
                                            }
                                        }
                                    };
                                    match outcome {
                                        Ok((record, summary)) => {
                                            row.wall_per_sim_s = Some(wall / s.simulation.duration);
                                            row.chatter = (!summary.chatter.is_empty())
                                                .then(|| chatter::worst(&summary.chatter, true));
                                            let e = errors(&record, &fref, &corners);
                                            let p = e.peak.max(1e-300);
                                            row.max_error = Some(e.max / p);
                                            row.rms_error = Some(e.rms / p);
                                            row.max_error_smooth = Some(e.max_smooth / p);
                                        }
                                        Err(Error::Diverged { .. }) => {
                                            row.status = "diverged".into()
                                        }
                                        Err(Error::Interrupted { .. }) => {
                                            // Stopped by a signal: this run is not kept.
                                            mark_pareto(&mut rows);
                                            return Ok(rows);
                                        }
                                        Err(e) => row.status = e.to_string(),
                                    }
                                }
                                progress(&format!(
                                    "{name} x{f} {:?} {} dt {dt:e} {}: {}{}",
                                    row.divisions,
                                    row.integrator,
                                    row.backend,
                                    row.status,
                                    match (row.wall_per_sim_s, row.max_error) {
                                        (Some(w), Some(e)) =>
                                            format!(", {w:.3} s per s, error {:.2} %", 100.0 * e),
                                        _ => String::new(),
                                    }
                                ));
                                rows.push(row);
                            }
                        }
                    }
                }
            }
        }
    }
    mark_pareto(&mut rows);
    Ok(rows)
}

/// Marks the rows no other row beats in both wall time and largest error.
pub fn mark_pareto(rows: &mut [SweepRow]) {
    let pts: Vec<Option<(f64, f64)>> = rows
        .iter()
        .map(|r| r.wall_per_sim_s.zip(r.max_error))
        .collect();
    for i in 0..rows.len() {
        let Some((w, e)) = pts[i] else { continue };
        rows[i].pareto = !pts.iter().enumerate().any(|(j, q)| {
            j != i && q.is_some_and(|(w2, e2)| w2 <= w && e2 <= e && (w2 < w || e2 < e))
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Refining keeps the weighting and, with cell weights, the plates' penalty per area
    /// (a 2x refinement quarters the per-node value), with uniform weights their sum over
    /// the surface nodes.
    #[test]
    fn refining_keeps_the_weighting_and_the_penalty_per_area() {
        let mut base = Scene::default_scene();
        let r = refine(&base, 2.0).unwrap();
        assert_eq!(r.material.link_weights, LinkWeights::Cell);
        assert!((r.tools[0].lambda / base.tools[0].lambda - 0.25).abs() < 1e-12);
        base.material.link_weights = LinkWeights::Uniform;
        let r = refine(&base, 2.0).unwrap();
        assert_eq!(r.material.link_weights, LinkWeights::Uniform);
        // The ratio of the surface node counts, exactly: 11 x 6 x 8 nodes (10 x 5 x 7
        // cells) have 528 - 9 x 4 x 6 = 312 on the surface, 21 x 11 x 15 nodes 3465 -
        // 19 x 9 x 13 = 1242.
        let surface = |n: [u64; 3]| {
            n.iter().map(|d| d + 1).product::<u64>() - n.iter().map(|d| d - 1).product::<u64>()
        };
        assert_eq!((surface([10, 5, 7]), surface([20, 10, 14])), (312, 1242));
        let ratio = r.tools[0].lambda / base.tools[0].lambda;
        assert!((ratio - 312.0 / 1242.0).abs() < 1e-12, "{ratio}");
    }
}
