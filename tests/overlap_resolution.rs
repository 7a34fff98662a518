//! A volume tool's overlap against its voxels: a sphere pressed into the default block's
//! top face at a stiffness whose overlap is a few voxels' worth is reported as
//! under-resolved, with remedies that meet the rule; a softer one is not.

mod common;

use rheotouch::contact::resolution::{MIN_OVERLAP_VOXELS, under_resolved};
use rheotouch::{CpuStepper, Model, Scene, record_samples};

/// The default block (the paper's moduli, `-z` face held, 10 x 5 x 7 cells) and a 5 mm
/// sphere at 0.5 mm voxels pressed 3 mm into the middle of its top face over 0.3 s.
fn sphere_scene(lambda_n_m3: f64) -> Scene {
    common::sphere_press(
        [10, 5, 7],
        lambda_n_m3,
        "dt = 1e-4\nduration = 0.3\nsubsteps = \"auto\"",
    )
}

#[test]
fn a_stiff_sphere_is_under_resolved_and_a_soft_one_is_not() {
    // lambda = 1e9 N/m^3: about 0.4 N at 3 mm on this lattice is 4e-10 m^3 of overlap,
    // 3.2 voxels of 0.5 mm; at 1e7 the force is of the same order and the overlap a
    // hundred times larger.
    let mut peaks = Vec::new();
    for lambda in [1e9, 1e7] {
        let scene = sphere_scene(lambda);
        let model = Model::from_scene(&scene).unwrap();
        let mut cpu = CpuStepper::new(model.clone());
        let (samples, summary) = record_samples(&scene, &mut cpu).unwrap();
        let peak = samples
            .iter()
            .map(|s| s.tool_penetration[0])
            .fold(0.0, f64::max);
        assert_eq!(summary.peak_penetration, vec![peak], "the summary's peak");
        let force = summary.chatter[0].peak_n;
        assert!(force > 0.1, "the sphere presses: {force} N");
        peaks.push((
            lambda,
            peak,
            under_resolved(&model, &summary.peak_penetration),
        ));
    }
    let (_, stiff_peak, stiff) = &peaks[0];
    let voxel3 = 0.0005f64.powi(3);
    assert!(*stiff_peak / voxel3 < MIN_OVERLAP_VOXELS, "{stiff_peak}");
    assert_eq!(stiff.len(), 1, "{stiff:?}");
    let u = &stiff[0];
    assert_eq!(u.tool, "sphere");
    assert!((u.voxels() - stiff_peak / voxel3).abs() < 1e-9);
    assert!(
        u.voxel_for_overlap_m() < 0.0005,
        "a finer voxel: {}",
        u.voxel_for_overlap_m()
    );
    assert!(
        u.lambda_for_voxels_n_m3() < 1e9,
        "a softer tool: {}",
        u.lambda_for_voxels_n_m3()
    );
    let (_, soft_peak, soft) = &peaks[1];
    assert!(*soft_peak / voxel3 > MIN_OVERLAP_VOXELS, "{soft_peak}");
    assert!(soft.is_empty(), "{soft:?}");
}
