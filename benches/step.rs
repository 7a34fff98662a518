//! Step throughput of both backends, in link updates per second.
//!
//! Lattices start with small random velocities (see `rheotouch::bench`), not from rest
//! under gravity, so no denormals slow the arithmetic. GPU iterations submit 16 steps and
//! wait for them, so the figure includes submission overhead but not per-step waits.

use std::sync::Arc;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rheotouch::Stepper;
use rheotouch::bench::{bench_scene, cpu_bench_stepper, gpu_bench_stepper};
use rheotouch::gpu::GpuContext;
use rheotouch::scene::Neighbourhood;

const SIZES: [u64; 3] = [16, 32, 64];

fn cpu_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("cpu_step");
    g.sample_size(10);
    for p in SIZES {
        let scene = bench_scene([p - 1; 3], Neighbourhood::Full).expect("bench scene");
        let mut st = cpu_bench_stepper(&scene).expect("bench stepper");
        g.throughput(Throughput::Elements(st.model().lattice.link_count() as u64));
        g.bench_with_input(BenchmarkId::from_parameter(format!("{p}^3")), &p, |b, _| {
            b.iter(|| st.advance(1).expect("bench lattice stays bounded"))
        });
        if p == 32 {
            // The GPU's two passes (links, then nodes) beside the default one-pass step
            // (`links_nodes.rs`): the same results, three times the bytes.
            st.set_one_pass(false);
            g.bench_with_input(
                BenchmarkId::new("two-pass", format!("{p}^3")),
                &p,
                |b, _| b.iter(|| st.advance(1).expect("bench lattice stays bounded")),
            );
        }
    }
    g.finish();
}

fn gpu_step(c: &mut Criterion) {
    let ctx = match GpuContext::new() {
        Ok(ctx) => Arc::new(ctx),
        Err(e) => {
            eprintln!("gpu_step skipped: {e}");
            return;
        }
    };
    let mut g = c.benchmark_group(format!("gpu_step ({})", ctx.info.name));
    g.sample_size(10);
    for p in SIZES {
        let scene = bench_scene([p - 1; 3], Neighbourhood::Full).expect("bench scene");
        let mut st = match gpu_bench_stepper(ctx.clone(), &scene) {
            Ok(st) => st,
            Err(e) => {
                eprintln!("gpu_step {p}^3 skipped: {e}");
                continue;
            }
        };
        g.throughput(Throughput::Elements(
            16 * st.model().lattice.link_count() as u64,
        ));
        g.bench_with_input(BenchmarkId::from_parameter(format!("{p}^3")), &p, |b, _| {
            b.iter(|| {
                st.advance(16).expect("bench lattice stays bounded");
                st.finish().expect("GPU finishes")
            })
        });
    }
    g.finish();
}

/// One implicit step of the default scene at dt = 1 ms, and of its lattice refined twice
/// (the sweep's 4 % lattice) and four times (40 x 20 x 28), on the CPU: the cost behind
/// docs/performance.md's sweep and implicit tables.
fn cpu_implicit_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("cpu_implicit_step_1ms");
    g.sample_size(10);
    for refine in [1.0, 2.0, 4.0] {
        let mut scene = rheotouch::sweep::refine(&rheotouch::Scene::default_scene(), refine)
            .expect("refined default scene");
        scene.simulation.dt = 1e-3;
        scene.simulation.integrator = rheotouch::scene::IntegratorKind::Implicit;
        let model = rheotouch::Model::from_scene(&scene).expect("model");
        let nodes = model.lattice.node_count();
        let mut st = rheotouch::CpuStepper::new(model);
        // Into the press, so contact and the solve are representative.
        st.advance(300).expect("implicit press stays bounded");
        g.throughput(Throughput::Elements(nodes as u64));
        g.bench_with_input(
            BenchmarkId::from_parameter(format!("{nodes} nodes")),
            &refine,
            |b, _| b.iter(|| st.advance(1).expect("implicit press stays bounded")),
        );
        if refine == 2.0 {
            // At the haptic tolerance, f64 and the f32 solve (`solve_precision`).
            for precision in [
                rheotouch::scene::SolvePrecision::F64,
                rheotouch::scene::SolvePrecision::F32,
            ] {
                let mut s = scene.clone();
                s.simulation.tolerance = Some(1e-3);
                s.simulation.solve_precision = precision;
                let mut st =
                    rheotouch::CpuStepper::new(rheotouch::Model::from_scene(&s).expect("model"));
                st.advance(300).expect("implicit press stays bounded");
                g.bench_with_input(
                    BenchmarkId::new(
                        format!("tolerance 1e-3, {} solve", precision.name()),
                        format!("{nodes} nodes"),
                    ),
                    &refine,
                    |b, _| b.iter(|| st.advance(1).expect("implicit press stays bounded")),
                );
            }
            // The Voigt update as its own link pass (the GPU's) instead of inside the
            // implicit link pass.
            st.set_one_pass(false);
            g.bench_with_input(
                BenchmarkId::new("separate Voigt pass", format!("{nodes} nodes")),
                &refine,
                |b, _| b.iter(|| st.advance(1).expect("implicit press stays bounded")),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, cpu_step, gpu_step, cpu_implicit_step);
criterion_main!(benches);
