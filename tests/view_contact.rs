//! What a person sees of a contact, offscreen (lavapipe in CI, where a missing adapter
//! fails these tests; the camera checks need no adapter): the default camera looks at the
//! face a tool presses, frames of the paper's prism show the press where the physics put
//! it, a sphere tool renders round, and the legend's text is drawn.

mod common;

use glam::DVec3;
use rheotouch::view::FrameWriter;
use rheotouch::view::camera::Camera;
use rheotouch::view::colour::ColourMap;
use rheotouch::view::framing::{approach, default_camera};
use rheotouch::view::render::{BACKGROUND, LatticeMesh, box_size_m};
use rheotouch::{CpuStepper, Model, Stepper};

fn pixel(img: &[u8], w: u32, x: u32, y: u32) -> [f64; 3] {
    let k = 4 * (y * w + x) as usize;
    [img[k] as f64, img[k + 1] as f64, img[k + 2] as f64]
}

fn differs(a: [f64; 3], b: [f64; 3], by: f64) -> bool {
    (0..3).any(|c| (a[c] - b[c]).abs() > by)
}

/// A scene with a 5 mm sphere that starts 2 cm off face `side` of the default block and
/// presses 3 mm into its middle over 0.2 s.
fn sphere_on(side: DVec3) -> Model {
    let size = DVec3::new(0.1, 0.05, 0.07);
    let c = 0.5 * size;
    let a = side.abs().max_position();
    let face = c + side * (0.5 * size[a]);
    let start = face + side * 0.025;
    let end = face + side * (0.005 - 0.003);
    let text = format!(
        r#"
[object]
size = [0.1, 0.05, 0.07]
divisions = [10, 5, 7]
mass = 0.51
[material]
young = 10800.0
eta1 = 54.0
eta2 = 8100.0
[[tool]]
name = "ball"
shape = {{ kind = "sphere", radius = 0.005 }}
keyframes = [[0.0, {}, {}, {}], [0.2, {}, {}, {}]]
penalty = "volume"
voxel = 0.001
lambda = 1.0e7
mu = 0.5
[simulation]
dt = 1e-4
duration = 0.3
"#,
        start.x, start.y, start.z, end.x, end.y, end.z
    );
    Model::from_scene(&common::scene(&text)).unwrap()
}

#[test]
fn the_default_camera_looks_at_the_face_the_tool_presses() {
    for side in [
        DVec3::X,
        -DVec3::X,
        DVec3::Y,
        -DVec3::Y,
        DVec3::Z,
        -DVec3::Z,
    ] {
        let model = sphere_on(side);
        let a = approach(&model, 0).unwrap();
        assert_eq!(a.side, side);
        // The sphere's lowest point goes 3 mm in.
        assert!((a.depth_m - 0.003).abs() < 1e-9, "{side}: {}", a.depth_m);
        let cam = default_camera(&model, None);
        let back = cam.back();
        let axis = back.abs().max_position();
        assert_eq!(
            DVec3::AXES[axis] * back[axis].signum(),
            side,
            "{side}: the eye is along {back}"
        );
        // The pressed point is in view and in front of the eye.
        let size = box_size_m(&model);
        let centre = 0.5 * DVec3::from_array(size);
        let pressed = centre + side * (0.5 * (side.abs().dot(DVec3::from_array(size))));
        let (x, y) = cam.project(pressed, 640, 480).unwrap();
        assert!((0.0..640.0).contains(&x) && (0.0..480.0).contains(&y));
    }
    // Plates only (the default scene): the framing from the front, as before.
    let model = Model::from_scene(&common::default_scene_until(0.1)).unwrap();
    assert_eq!(
        default_camera(&model, None),
        Camera::framing(box_size_m(&model))
    );
}

/// The paper's prism at t = 0 and in the hold (t = 0.4 s, 5 mm in): the pixels that
/// change in the 3D view cover at least the boundary triangles that face the camera and
/// whose corners moved by a quarter of the colour map's range or more (there the
/// displacement colour is far from the rest colour: the ramp's green channel goes from
/// 0.0002 to 0.106, linear), as the camera projects them, and without the tools 90 % of
/// those pixels change.
#[test]
fn prism_frames_show_the_press_where_the_physics_put_it() {
    if common::gpu().is_none() {
        return;
    }
    let (w, h) = (640u32, 400u32);
    let scene = rheotouch::Scene::from_path(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenes/prism.toml"
    )))
    .unwrap();
    let mut st = CpuStepper::new(Model::from_scene(&scene).unwrap());
    let dir = common::scratch("view-contact", "prism");
    let mut fw = FrameWriter::new(&st, &dir, w, h).unwrap();
    fw.enable_overlay("prism", &st);
    assert_eq!(fw.options.colour, ColourMap::Displacement);
    let s0 = st.sample().unwrap();
    fw.note_sample(&s0);
    let first = fw.render(&mut st, Some(&s0)).unwrap();
    assert_eq!(fw.missing_glyphs(), &[] as &[char]);
    let steps = (0.4 / st.step_s()).round() as u64;
    st.advance(steps).unwrap();
    let s1 = st.sample().unwrap();
    fw.note_sample(&s1);
    let hold = fw.render(&mut st, Some(&s1)).unwrap();
    assert_eq!(fw.missing_glyphs(), &[] as &[char]);
    let vw = fw.view_width();
    assert!(vw < w, "the panel takes its share");
    let changed = |a: &[u8], b: &[u8], inside: &dyn Fn(u32, u32) -> bool| {
        (0..h)
            .flat_map(|y| (0..vw).map(move |x| (x, y)))
            .filter(|&(x, y)| inside(x, y))
            .filter(|&(x, y)| differs(pixel(a, w, x, y), pixel(b, w, x, y), 12.0))
            .count()
    };
    let all = changed(&first, &hold, &|_, _| true);
    // The triangles that must have changed colour: every corner moved by a quarter of the
    // colour map's range or more, facing the eye.
    let model = st.model().clone();
    let range = ColourMap::Displacement.range(&model);
    let disp = Stepper::displacements_m(&mut st).unwrap();
    let lat = &model.lattice;
    let pos =
        |i: u32| DVec3::from_array(lat.rest_m[i as usize]) + DVec3::from_array(disp[i as usize]);
    let eye = fw.camera.eye();
    let centre = 0.5 * DVec3::from_array(box_size_m(&model));
    let mut tris: Vec<[(f64, f64); 3]> = Vec::new();
    for t in LatticeMesh::of(&model).triangles.chunks(3) {
        let moved = t
            .iter()
            .all(|&i| DVec3::from_array(disp[i as usize]).length() >= 0.25 * range[1]);
        let p = [pos(t[0]), pos(t[1]), pos(t[2])];
        let n = (p[1] - p[0]).cross(p[2] - p[0]);
        let mid = (p[0] + p[1] + p[2]) / 3.0;
        // Outward (away from the box's centre) and towards the eye.
        let n = n * n.dot(mid - centre).signum();
        if moved && n.dot(eye - mid) > 0.0 {
            tris.push(p.map(|x| fw.camera.project(x, vw, h).unwrap()));
        }
    }
    let inside = |x: u32, y: u32| {
        let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
        tris.iter().any(|q| {
            let e =
                |a: (f64, f64), b: (f64, f64)| (b.0 - a.0) * (py - a.1) - (b.1 - a.1) * (px - a.0);
            let s = [e(q[0], q[1]), e(q[1], q[2]), e(q[2], q[0])];
            s.iter().all(|&v| v >= 0.0) || s.iter().all(|&v| v <= 0.0)
        })
    };
    let expected = (0..h)
        .flat_map(|y| (0..vw).map(move |x| (x, y)))
        .filter(|&(x, y)| inside(x, y))
        .count();
    let view = (vw * h) as f64;
    eprintln!(
        "changed {all} pixels ({:.2} % of the view); the triangles moved by a quarter of \
         the range or more cover {expected} ({:.2} %)",
        100.0 * all as f64 / view,
        100.0 * expected as f64 / view
    );
    assert!(
        expected > 200,
        "the press moved no visible triangle: {expected} pixels"
    );
    assert!(all >= expected, "{all} pixels changed, {expected} expected");
    // Without the tools (whose motion and ghost change pixels of their own), the colour
    // alone changes those pixels.
    fw.options.tools = false;
    let mut st0 = CpuStepper::new(Model::from_scene(&scene).unwrap());
    let bare0 = fw.render(&mut st0, None).unwrap();
    let bare1 = fw.render(&mut st, None).unwrap();
    let there = changed(&bare0, &bare1, &inside);
    eprintln!("without the tools, {there} of those {expected} pixels changed");
    assert!(
        there as f64 >= 0.9 * expected as f64,
        "{there} of {expected} pixels of the dent changed colour"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A sphere in front of the camera, at its target: its silhouette is the disc of angular
/// radius asin(r / d), whose area in pixels is pi (H/2 tan(asin(r/d)) / tan(fov/2))^2.
#[test]
fn a_sphere_tool_renders_round() {
    if common::gpu().is_none() {
        return;
    }
    let (w, h) = (480u32, 360u32);
    let scene = common::block_scene(
        "name = \"ball\"\nshape = { kind = \"sphere\", radius = 0.004 }\nkeyframes = [[0.0, 0.5, 0.5, 0.5]]\npenalty = \"volume\"\nvoxel = 0.0005\nlambda = 1e6\nmu = 0.0\n",
        false,
    );
    let mut st = CpuStepper::new(Model::from_scene(&scene).unwrap());
    let dir = common::scratch("view-contact", "ball");
    let mut fw = FrameWriter::new(&st, &dir, w, h).unwrap();
    fw.options.colour = ColourMap::Plain;
    let r = 0.004;
    let d = 0.03;
    fw.camera = Camera {
        target: DVec3::splat(0.5),
        yaw: 0.3,
        pitch: 0.2,
        distance_m: d,
        ..Camera::framing([0.01; 3])
    };
    let img = fw.render(&mut st, None).unwrap();
    let bg = BACKGROUND.map(common::srgb);
    let mut area = 0usize;
    let (mut x0, mut x1, mut y0, mut y1) = (w, 0, h, 0);
    for y in 0..h {
        for x in 0..w {
            if differs(pixel(&img, w, x, y), bg, 12.0) {
                area += 1;
                (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
            }
        }
    }
    let rho = (0.5 * h as f64) * (r / d).asin().tan() / (0.5 * fw.camera.fov_y).tan();
    let disc = std::f64::consts::PI * rho * rho;
    eprintln!(
        "silhouette {area} pixels against {disc:.0}; {}x{} pixels across against {:.1}",
        x1 - x0 + 1,
        y1 - y0 + 1,
        2.0 * rho
    );
    // A 32-sided outline holds 99.4 % of its circle; the pixel edge adds about the
    // perimeter's half-pixel band either way.
    assert!(
        (area as f64 / disc - 1.0).abs() < 0.03,
        "{area} against {disc:.0}"
    );
    for across in [x1 - x0 + 1, y1 - y0 + 1] {
        assert!(
            (across as f64 - 2.0 * rho).abs() <= 2.0,
            "{across} against {:.1}",
            2.0 * rho
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
