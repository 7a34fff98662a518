//! The embedded default scene: the paper's compression experiment.

mod common;

use rheotouch::{Scene, Stepper};

#[test]
fn default_scene_is_symmetric_loads_relaxes_and_keeps_a_dent() {
    let s = Scene::default_scene();
    let mut st = common::stepper(&s);
    let (rows, _) = rheotouch::run::record_samples(&s, &mut st).unwrap();
    let peak = rows.iter().map(|r| r.peak_force_n()).fold(0.0, f64::max);
    assert!(peak > 1.0, "peak force {peak} N is implausibly small");

    // Equal and opposite by symmetry; no force across the plates' normal.
    for r in &rows {
        let (l, rt) = (r.tool_force_n[0], r.tool_force_n[1]);
        assert!(
            (l[0] + rt[0]).abs() <= 1e-9 * peak,
            "t = {}: {l:?} vs {rt:?}",
            r.time_s
        );
        for a in 1..3 {
            assert!(l[a].abs() <= 1e-9 * peak && rt[a].abs() <= 1e-9 * peak);
        }
        assert!(l[0] <= 0.0, "the object pushes the left plate towards -x");
    }
    let at = |t: f64| {
        let r = &rows[(t / 1e-3).round() as usize];
        assert!((r.time_s - t).abs() < 1e-9);
        -r.tool_force_n[0][0]
    };
    // Rises while loading (the plates stop at t = 1 s, where the dampers' share of the
    // force drops at once: the samples are right-continuous)...
    let loading: Vec<f64> = (1..10).map(|i| i as f64 * 0.1).chain([0.999]).collect();
    for w in loading.windows(2) {
        let (a, b) = (at(w[0]), at(w[1]));
        assert!(
            b > a,
            "loading: force fell from {a} to {b} N after t = {}",
            w[0]
        );
    }
    // ...relaxes while held, towards a lower level (after the first 20 ms, in which the
    // surface nodes, still moving at the plates' speed, are stopped by the penalty's
    // damper: `mu * closing speed` is negative for that moment)...
    let holding: Vec<f64> = [1.02]
        .into_iter()
        .chain((11..30).map(|i| i as f64 * 0.1))
        .chain([2.999])
        .collect();
    for w in holding.windows(2) {
        let (a, b) = (at(w[0]), at(w[1]));
        assert!(
            b < a,
            "holding: force rose from {a} to {b} N after t = {}",
            w[0]
        );
    }
    assert!(
        at(2.999) < 0.5 * at(1.02),
        "hold end {} N vs start {} N",
        at(2.999),
        at(1.02)
    );

    // ...and keeps a residual dent after the plates go back.
    let pos = st.positions_m().unwrap();
    let xmin = pos.iter().map(|p| p[0]).fold(f64::MAX, f64::min);
    let xmax = pos.iter().map(|p| p[0]).fold(f64::MIN, f64::max);
    let length = xmax - xmin;
    assert!(
        length < 0.09,
        "the block recovered to {length} m of its 0.10 m: no residual dent"
    );
    assert!(length > 0.03, "the block collapsed to {length} m");
    assert!(
        rows.last().unwrap().peak_force_n() < 1e-9,
        "plates are clear at the end"
    );
    eprintln!(
        "default scene: peak {peak:.4} N, at 1.02 s {:.4} N, at 2.999 s {:.4} N, final length {length:.4} m",
        at(1.02),
        at(2.999)
    );
}
