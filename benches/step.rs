//! Step throughput of the CPU reference path, in links per second.
//!
//! The lattices start with small random velocities (not from rest under gravity), so no
//! denormal numbers appear in the wave fronts and slow the arithmetic.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rheotouch::{CpuStepper, Model, Scene, Stepper};

fn lattice(points_per_axis: u64) -> CpuStepper {
    let d = points_per_axis - 1;
    let toml = format!(
        r#"
        [object]
        size = [0.1, 0.1, 0.1]
        divisions = [{d}, {d}, {d}]
        mass = 1.0
        neighbours = "full"
        [material]
        k = 40.0
        c1 = 0.2
        c2 = 30.0
        [simulation]
        dt = 1e-5
        duration = 1.0
        "#
    );
    let scene = Scene::from_toml_str(&toml, "bench").expect("bench scene");
    let mut st = CpuStepper::new(Model::from_scene(&scene).expect("bench model"));
    let n = st.model().lattice.node_count();
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    let vel: Vec<[f64; 3]> = (0..n)
        .map(|_| [1e-3 * next(), 1e-3 * next(), 1e-3 * next()])
        .collect();
    let ext = vec![0.0; st.model().lattice.slot_count()];
    st.set_state(&vec![[0.0; 3]; n], &vel, &ext);
    st
}

fn cpu_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("cpu_step");
    for p in [16u64, 32] {
        let mut st = lattice(p);
        let links = st.model().lattice.link_count() as u64;
        g.throughput(Throughput::Elements(links));
        g.bench_with_input(BenchmarkId::from_parameter(format!("{p}^3")), &p, |b, _| {
            b.iter(|| st.advance(1).expect("bench lattice stays bounded"))
        });
    }
    g.finish();
}

criterion_group!(benches, cpu_step);
criterion_main!(benches);
