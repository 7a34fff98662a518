//! The renderer, offscreen (lavapipe in CI, where a missing adapter fails these tests):
//! frames of the default scene show the object where the camera says and the dent the
//! plates leave, and the vertex stage reads the displacements the physics wrote.

mod common;

use glam::DVec3;
use rheotouch::gpu::GpuStepper;
use rheotouch::view::FrameWriter;
use rheotouch::view::camera::Camera;
use rheotouch::view::render::BACKGROUND;
use rheotouch::{CpuStepper, Model, Stepper};

const W: u32 = 320;
const H: u32 = 240;

/// Whether pixel (x, y) differs from the background (the object, a tool or an arrow).
fn drawn(rgba: &[u8], x: usize, y: usize) -> bool {
    let i = 4 * (y * W as usize + x);
    (0..3).any(|c| (rgba[i + c] as f64 - common::srgb(BACKGROUND[c])).abs() > 12.0)
}

/// The bounding box (x0, y0, x1, y1) of the drawn pixels.
fn drawn_box(rgba: &[u8]) -> Option<(usize, usize, usize, usize)> {
    let mut b: Option<(usize, usize, usize, usize)> = None;
    for y in 0..H as usize {
        for x in 0..W as usize {
            if drawn(rgba, x, y) {
                b = Some(match b {
                    None => (x, y, x, y),
                    Some((x0, y0, x1, y1)) => (x0.min(x), y0.min(y), x1.max(x), y1.max(y)),
                });
            }
        }
    }
    b
}

/// The pixel box the camera projects the given points to.
fn projected_box(camera: &Camera, pts: &[DVec3]) -> (f64, f64, f64, f64) {
    let mut b = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in pts {
        let (x, y) = camera.project(*p, W, H).unwrap();
        b = (b.0.min(x), b.1.min(y), b.2.max(x), b.3.max(y));
    }
    b
}

fn corners(size: [f64; 3], f: impl Fn(DVec3) -> DVec3) -> Vec<DVec3> {
    (0..8)
        .map(|i| {
            f(DVec3::new(
                size[0] * (i & 1) as f64,
                size[1] * ((i >> 1) & 1) as f64,
                size[2] * (i >> 2) as f64,
            ))
        })
        .collect()
}

#[test]
fn default_scene_frames_show_the_object_and_the_dent() {
    let Some(ctx) = common::gpu() else { return };
    let scene = common::default_scene_until(2.0);
    let model = Model::from_scene(&scene).unwrap();
    let mut st = GpuStepper::new(ctx, model).unwrap();
    let dir = std::env::temp_dir().join(format!("rheotouch-view-{}", std::process::id()));
    let mut fw = FrameWriter::new(&st, &dir, W, H).unwrap();
    let size = rheotouch::view::render::box_size_m(st.model());
    fw.camera = Camera::front(size);
    fw.options.tools = false;
    let first = fw.render(&mut st, None).unwrap();
    let drawn_px = (0..(W * H) as usize)
        .filter(|&k| drawn(&first, k % W as usize, k / W as usize))
        .count();
    assert!(
        drawn_px > (W * H) as usize / 20,
        "blank frame: {drawn_px} pixels drawn"
    );
    // The object's pixels fill the box the camera projects its corners to.
    let (x0, y0, x1, y1) = drawn_box(&first).unwrap();
    let (px0, py0, px1, py1) = projected_box(&fw.camera, &corners(size, |p| p));
    eprintln!(
        "drawn ({x0}, {y0})-({x1}, {y1}), projected ({px0:.1}, {py0:.1})-({px1:.1}, {py1:.1})"
    );
    for (a, b) in [(x0, px0), (y0, py0), (x1, px1), (y1, py1)] {
        assert!((a as f64 - b).abs() <= 2.0, "drawn {a}, projected {b:.1}");
    }
    let c = fw
        .camera
        .project(DVec3::new(0.05, 0.0, 0.035), W, H)
        .unwrap();
    assert!(drawn(&first, c.0 as usize, c.1 as usize));

    // Hold (t = 2 s): each plate has pushed 2 cm in; the strip the left plate pressed
    // shows background now, and the frames differ there.
    let steps = (2.0 / st.step_s()).round() as u64;
    st.advance(steps).unwrap();
    st.finish().unwrap();
    let hold = fw.render(&mut st, None).unwrap();
    let strip = fw
        .camera
        .project(DVec3::new(0.008, 0.0, 0.035), W, H)
        .unwrap();
    let (sx, sy) = (strip.0 as usize, strip.1 as usize);
    assert!(drawn(&first, sx, sy), "the strip is object at t = 0");
    assert!(!drawn(&hold, sx, sy), "the strip is background in the hold");
    let changed = (0..(W * H) as usize)
        .filter(|&k| {
            let (x, y) = (k % W as usize, k / W as usize);
            drawn(&first, x, y) != drawn(&hold, x, y)
        })
        .count();
    eprintln!("{changed} pixels changed between t = 0 and the hold");
    assert!(changed > 200, "{changed}");
    // The frame files are written as PNG.
    let last = st.latest_sample().unwrap();
    let p = fw.write(&mut st, last.as_ref()).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_vertex_stage_reads_the_displacements_the_physics_wrote() {
    let Some(ctx) = common::gpu() else { return };
    let scene = common::block_scene(
        "name = \"p\"\nshape = { kind = \"point\" }\nkeyframes = [[0.0, 0.0, 0.0, 1.0]]\npenalty = \"distance\"\nlambda = 1.0\nmu = 0.0\n",
        false,
    );
    let model = Model::from_scene(&scene).unwrap();
    let lat = &model.lattice;
    // A known deformation: stretch x by 1.5, squash z to 0.75, shear y by 0.2 x.
    let deform = |p: DVec3| DVec3::new(1.5 * p.x, p.y + 0.2 * p.x, 0.75 * p.z);
    let disp: Vec<[f64; 3]> = lat
        .rest_m
        .iter()
        .map(|r| {
            let p = DVec3::from_array(*r);
            (deform(p) - p).to_array()
        })
        .collect();
    let zero = vec![[0.0; 3]; lat.node_count()];
    let ext = vec![0.0; lat.slot_count()];
    let size = rheotouch::view::render::box_size_m(&model);
    let camera = Camera::framing([1.5 * size[0], 1.2 * size[1], size[2]]);
    let expected = projected_box(&camera, &corners(size, deform));
    let mut images = Vec::new();
    // The GPU stepper's own buffer, read by the vertex stage; then the CPU path's upload.
    let mut gpu = GpuStepper::new(ctx, model.clone()).unwrap();
    gpu.set_state(&disp, &zero, &ext).unwrap();
    let mut cpu = CpuStepper::new(model);
    cpu.set_state(&disp, &zero, &ext).unwrap();
    let dir = std::env::temp_dir().join(format!("rheotouch-view-known-{}", std::process::id()));
    for st in [&mut gpu as &mut dyn Stepper, &mut cpu] {
        let mut fw = FrameWriter::new(st, &dir, W, H).unwrap();
        fw.camera = camera;
        fw.options.tools = false;
        let img = fw.render(st, None).unwrap();
        let (x0, y0, x1, y1) = drawn_box(&img).unwrap();
        for (a, b) in [
            (x0, expected.0),
            (y0, expected.1),
            (x1, expected.2),
            (y1, expected.3),
        ] {
            assert!(
                (a as f64 - b).abs() <= 2.0,
                "{}: drawn {a}, projected corner {b:.1}",
                st.backend_name()
            );
        }
        images.push(img);
    }
    // Both paths draw the same picture.
    let differ = images[0]
        .iter()
        .zip(&images[1])
        .filter(|(a, b)| (**a as i32 - **b as i32).abs() > 2)
        .count();
    assert!(
        differ < 50,
        "{differ} bytes differ between the GPU and CPU paths"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The panel drawn into headless frames (`run --frames --overlay`) is text: every
/// character it shows has a glyph, its lines have ink, and two frames whose time and force
/// lines differ differ above the plot. Drawn as empty boxes (no fonts), "t = 0.000 s" and
/// "t = 0.010 s" would be the same picture.
#[test]
fn the_frames_overlay_draws_readable_text() {
    if common::gpu().is_none() {
        return;
    }
    let (w, h) = (640u32, 400u32);
    let scene = common::default_scene_until(0.02);
    let mut st = CpuStepper::new(Model::from_scene(&scene).unwrap());
    let dir = std::env::temp_dir().join(format!("rheotouch-view-text-{}", std::process::id()));
    let mut fw = FrameWriter::new(&st, &dir, w, h).unwrap();
    fw.enable_overlay("default scene", &st);
    let s0 = st.sample().unwrap();
    fw.note_sample(&s0);
    let a = fw.render(&mut st, Some(&s0)).unwrap();
    assert_eq!(fw.missing_glyphs(), &[] as &[char]);
    st.advance(100).unwrap();
    let s1 = st.sample().unwrap();
    fw.note_sample(&s1);
    let b = fw.render(&mut st, Some(&s1)).unwrap();
    let px = |img: &[u8], x: u32, y: u32| {
        let k = 4 * (y * w + x) as usize;
        [img[k], img[k + 1], img[k + 2]]
    };
    // The panel is the right 300 pixels; the plot is its first row that is mostly light.
    let x0 = w - 300;
    let light_row = |y: u32| (x0..w).filter(|&x| px(&a, x, y)[0] > 240).count() > 100;
    let plot_top = (0..h).find(|&y| light_row(y)).expect("the plot's area");
    assert!(plot_top > 40, "plot at row {plot_top}");
    // Text above the plot: light glyph pixels on the dark panel (27 of 255).
    let ink = (0..plot_top)
        .flat_map(|y| (x0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| px(&a, x, y)[0] > 80)
        .count();
    assert!(ink > 500, "{ink} text pixels above the plot");
    let differ = (0..plot_top)
        .flat_map(|y| (x0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| {
            let (p, q) = (px(&a, x, y), px(&b, x, y));
            (0..3).any(|c| (p[c] as i32 - q[c] as i32).abs() > 40)
        })
        .count();
    assert!(
        differ > 20,
        "{differ} pixels differ between t = 0 and t = 0.01 s above the plot"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
