//! `scripts/gpu-report.sh` (the one-shot device report) runs end to end on the
//! adapter at hand in its `--small` mode (lavapipe in CI; the contact report's minute of
//! reference runs is left out) and writes a report whose numbers hold together.

mod common;

use std::process::Command;

#[test]
fn the_device_report_runs_end_to_end() {
    if common::gpu().is_none() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("rheotouch-gpu-report-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/scripts/gpu-report.sh");
    let out = Command::new("bash")
        .arg(script)
        .args([
            "--small",
            "--skip",
            "contact",
            "--bin",
            env!("CARGO_BIN_EXE_rheotouch"),
        ])
        .arg("--out")
        .arg(&dir)
        .output()
        .expect("bash runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "the report failed: {stderr}\n{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for section in [
        "## Memory bandwidth and step throughput",
        "## GPU against CPU (`check`)",
        "## Sweep of the default scene on the GPU",
        "## Haptic session on the GPU",
        "## Contact report",
        "## Dispatches: per-phase against fused kernels",
    ] {
        assert!(md.contains(section), "report.md lacks {section}:\n{md}");
    }
    assert!(!md.contains("failed"), "{md}");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    for step in [
        "copy",
        "bench",
        "check_default",
        "check_prism",
        "sweep",
        "haptic",
        "dispatch",
    ] {
        assert_eq!(json["steps"][step]["exit"], 0, "{step}: {json}");
    }
    assert_eq!(json["steps"]["contact"]["exit"], "skipped");
    // The copy measures a bandwidth, and each bench row is a fraction of it (the step's
    // traffic model counts bytes a copy would move, so it stays under about 1).
    let peak = json["copy"]["bandwidth_gb_s"].as_f64().unwrap();
    assert!(peak > 0.0, "{json}");
    let rows = json["bench"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "{json}");
    for r in rows {
        let f = r["fraction_of_copy"].as_f64().unwrap();
        assert!(f > 0.0 && f < 1.5, "fraction {f} of the copy: {r}");
    }
    // GPU against CPU within the check's own tolerances.
    for scene in ["check_default", "check_prism"] {
        let c = &json[scene];
        assert!(
            c["max_position_dev_m"].as_f64().unwrap() <= c["position_tol_m"].as_f64().unwrap()
                && c["max_force_dev_n"].as_f64().unwrap() <= c["force_tol_n"].as_f64().unwrap(),
            "{scene}: {c}"
        );
    }
    // The session ran without faults (its rate is reported, not asserted: a loaded
    // machine runs fewer ticks in its second).
    let h = &json["haptic"];
    assert!(h["fault"].is_null(), "{h}");
    assert!(h["ticks"].as_u64().unwrap() > 0, "{h}");
    // Per integrator the CPU, the per-phase and the fused kernels; the fused ones take
    // one dispatch per batch (and the sample's), the per-phase ones two per explicit
    // step and 4 per solver iteration up to the cap.
    let d = json["dispatch"].as_array().unwrap();
    assert_eq!(d.len(), 6, "{json}");
    for pair in d.chunks(3) {
        let rate = |r: &serde_json::Value| r["dispatches_per_sim_s"].as_f64().unwrap();
        assert_eq!(pair[0]["path"], "cpu");
        assert_eq!(pair[1]["path"], "gpu per-phase");
        assert_eq!(pair[2]["path"], "gpu fused");
        assert!(rate(&pair[2]) * 4.0 <= rate(&pair[1]), "{pair:?}");
        assert!(md.contains(pair[2]["integrator"].as_str().unwrap()), "{md}");
    }
    // The solve table: gated, every iteration, and the model of the path before. The
    // gated path launches the fixed phases and 4 dispatches per iteration it ran (at most
    // one more than it used per step); the others launch everything they record.
    let s = json["solve"].as_array().unwrap();
    assert_eq!(s.len(), 3, "{json}");
    let f = |r: &serde_json::Value, k: &str| r[k].as_f64().unwrap();
    assert_eq!(s[0]["path"], "gated");
    assert_eq!(s[1]["path"], "every iteration");
    assert_eq!(s[2]["path"], "before (model)");
    let (gated, all, before) = (&s[0], &s[1], &s[2]);
    let iterations = f(gated, "iterations_per_step");
    assert!(iterations > 0.0, "{gated}");
    assert_eq!(iterations, f(all, "iterations_per_step"), "{s:?}");
    let fixed = f(gated, "dispatches_recorded_per_step") - 4.0 * 100.0;
    assert!(
        f(gated, "dispatches_launched_per_step") <= fixed + 4.0 * (iterations + 1.0),
        "{gated}"
    );
    assert_eq!(
        f(all, "dispatches_launched_per_step"),
        f(all, "dispatches_recorded_per_step")
    );
    assert_eq!(
        f(before, "dispatches_recorded_per_step"),
        fixed + 5.0 * 100.0
    );
    assert!(f(before, "solve_bytes_per_step") > f(gated, "solve_bytes_per_step"));
    assert!(md.contains("| 4x2x3 | 0.001 | gated |"), "{md}");
    let _ = std::fs::remove_dir_all(&dir);
}
