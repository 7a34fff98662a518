//! Time of one contact evaluation (CPU reference path) for the distance and the volume
//! penalty, as the lattice grows around the same tool: the paper's Table 1 timing (see
//! `rheotouch bench --contact` for the force errors and the GPU figures).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use rheotouch::bench::contact::table1_scene;
use rheotouch::cpu::CpuStepper;
use rheotouch::scene::PenaltyKind;
use rheotouch::{Model, Stepper};

fn contact_eval(c: &mut Criterion) {
    let mut g = c.benchmark_group("contact_eval");
    g.sample_size(20);
    for refine in [1u64, 2, 4] {
        for (name, pen) in [
            ("distance", PenaltyKind::Distance),
            ("volume_1mm", PenaltyKind::Volume),
        ] {
            let s = table1_scene(pen, refine, 1e-3, Some(0.005)).expect("table 1 scene");
            let mut st = CpuStepper::new(Model::from_scene(&s).expect("model"));
            let nodes = st.model().lattice.node_count();
            g.bench_with_input(
                BenchmarkId::new(name, format!("{nodes} nodes")),
                &refine,
                |b, _| b.iter(|| st.evaluate_contact()),
            );
        }
    }
    g.finish();
}

criterion_group!(benches, contact_eval);
criterion_main!(benches);
