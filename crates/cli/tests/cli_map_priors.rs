//! `uwdepth priors --map-points` on a synthetic sequence with a known answer: `uwdepth synth --map-points` samples
//! world points on the rendered surfaces; projected into every frame with its pose, the visible ones have the
//! rendered depth at their pixel, the ones the z-buffer drops are (nearly all) behind nearer surfaces, and bad
//! inputs are clear errors.
#![allow(clippy::unwrap_used)]

mod common;

use common::{s, scratch, uwdepth};
use uwdepth_core::camera::{CameraIntrinsics, grid_to_image};
use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::map_points::read_map_points;
use uwdepth_core::io::prior_csv::read_sparse_priors;
use uwdepth_sparse::map_projection::{ZBufferOptions, project_map_points};
use uwdepth_synth::read_tum_poses;

fn as_refs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// `infer --weights W --images DIR` and `extra`.
fn infer_args<'a>(weights: &'a std::path::Path, images: &'a std::path::Path, extra: &[&'a str]) -> Vec<&'a str> {
    [&["infer", "--weights", s(weights), "--images", s(images)][..], extra].concat()
}

fn run_ok(args: &[&str]) -> String {
    let run = uwdepth(args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    String::from_utf8_lossy(&run.stdout).into_owned()
}

#[test]
fn map_points_project_to_the_rendered_depth_and_hidden_ones_are_dropped() {
    let dir = scratch("map-priors");
    let seq = dir.join("seq");
    run_ok(&[
        "synth",
        "--scene",
        "structures",
        "--frames",
        "6",
        "--size",
        "320x200",
        "--priors",
        "0",
        "--map-points",
        "400",
        "--out",
        s(&seq),
    ]);
    let out = dir.join("priors");
    let (imgs, poses, k_path, map) =
        (seq.join("imgs"), seq.join("poses.txt"), seq.join("intrinsics.json"), seq.join("map_points.csv"));
    let stdout = run_ok(&[
        "priors",
        "--images",
        s(&imgs),
        "--poses",
        s(&poses),
        "--intrinsics",
        s(&k_path),
        "--map-points",
        s(&map),
        "--out",
        s(&out),
    ]);
    assert!(stdout.contains("6 of 6 frame(s) written"), "{stdout}");

    let k = CameraIntrinsics::read(&k_path).unwrap();
    let map_points = read_map_points(&map).unwrap();
    assert_eq!(map_points.len(), 6 * 400);
    let trajectory = read_tum_poses(&poses).unwrap();
    let (mut visible, mut agree, mut seen_by_render, mut dropped_visible) = (0usize, 0usize, 0usize, 0usize);
    for (i, (_, pose)) in trajectory.iter().enumerate() {
        let depth = read_depth(&seq.join(format!("depth/frame_{i:06}_SeaErra_abs_depth.tif"))).unwrap();
        let at = |u: f64, v: f64| f64::from(depth.as_slice()[(v.round() as usize) * k.width + u.round() as usize]);
        let priors = read_sparse_priors(&out.join(format!("frame_{i:06}_features.csv"))).unwrap().points;
        for p in &priors {
            let (u, v) = grid_to_image(p.row, p.col, (k.width, k.height), (320, 240));
            let rendered = at(u, v);
            visible += 1;
            // The nearest pixel's centre is up to half a pixel from the point: 2 % covers slanted surfaces.
            if rendered > 0.0 && (p.depth_m - rendered).abs() <= 0.02 * rendered {
                agree += 1;
            }
        }
        // Visible points (the rendered depth at their pixel is theirs) that the z-buffer dropped anyway.
        let all = ZBufferOptions { relative_tolerance: f64::INFINITY, ..ZBufferOptions::default() };
        let every = project_map_points(&map_points, pose, &k, &all).points;
        let kept = project_map_points(&map_points, pose, &k, &ZBufferOptions::default()).points;
        assert_eq!(kept.len(), priors.len());
        for p in &every {
            let rendered = at(p.u, p.v);
            if rendered > 0.0 && (rendered - p.depth_m).abs() < 0.02 * rendered {
                seen_by_render += 1;
                if !kept.contains(p) {
                    dropped_visible += 1;
                }
            }
        }
    }
    let agree_share = agree as f64 / visible as f64;
    let dropped_share = dropped_visible as f64 / seen_by_render as f64;
    eprintln!(
        "map priors: {visible} kept, {agree_share:.4} agree with the render; {dropped_share:.4} of visible dropped"
    );
    assert!(visible > 6 * 1500, "{visible}");
    // Measured 0.998 and 0.0195: a slanted floor changes depth by more than 20 % within 4 px near the horizon.
    assert!(agree_share >= 0.99, "kept points agreeing with the rendered depth: {agree_share}");
    assert!(dropped_share <= 0.04, "visible points the z-buffer dropped: {dropped_share}");
}

/// A sphere 3 m in front of a wall at 6 m: map points on the wall behind the sphere are hidden by the sphere's
/// own map points and dropped; the rest of the wall and the sphere are kept.
#[test]
fn points_behind_a_nearer_surface_are_dropped() {
    use uwdepth_core::camera::Pose;
    use uwdepth_core::geometry::Vec3;
    use uwdepth_core::io::map_points::MapPoint;
    use uwdepth_synth::material::Material;
    use uwdepth_synth::render::render_radiance;
    use uwdepth_synth::scene::{Object, Scene};
    use uwdepth_synth::shapes::Shape;
    use uwdepth_synth::{RenderConfig, Shot, Water};

    let k = CameraIntrinsics::from_hfov(320, 240, 60.0).unwrap();
    let pose = Pose::IDENTITY;
    let (center, radius) = (Vec3::new(0.0, 0.0, 3.0), 0.8);
    let wall = Shape::Plane { point: Vec3::new(0.0, 0.0, 6.0), normal: Vec3::new(0.0, 0.0, -1.0) };
    let sphere = Shape::Sphere { center, radius };
    let scene =
        Scene::from_objects(vec![Object::new(sphere, Material::Rock), Object::new(wall, Material::Concrete)], 1);
    let config = RenderConfig::new(Water::preset("jerlov-i").unwrap()).ideal();
    let shot = Shot { intrinsics: &k, pose: &pose, time_s: 0.0, noise_seed: 0, exposure: 1.0 };
    let depth = render_radiance(&scene, &shot, &config).unwrap().0;
    // The map: the sphere's visible surface every 3 px (from the render), and the whole wall every 5 px, as if
    // mapped from other viewpoints.
    let mut map = Vec::new();
    for row in (0..k.height).step_by(3) {
        for col in (0..k.width).step_by(3) {
            let z = f64::from(depth.as_slice()[row * k.width + col]);
            if z < 5.0 {
                map.push(MapPoint { position_m: k.unproject(col as f64, row as f64) * z, uncertainty_m: None });
            }
        }
    }
    let sphere_points = map.len();
    for row in (0..k.height).step_by(5) {
        for col in (0..k.width).step_by(5) {
            map.push(MapPoint { position_m: k.unproject(col as f64, row as f64) * 6.0, uncertainty_m: None });
        }
    }
    let kept = project_map_points(&map, &pose, &k, &ZBufferOptions::default()).points;
    let (mut behind, mut behind_dropped, mut open, mut open_kept) = (0, 0, 0, 0);
    for p in &map[sphere_points..] {
        let (u, v) = k.project(p.position_m);
        let covered = depth.as_slice()[(v.round() as usize) * k.width + u.round() as usize] < 5.0;
        let is_kept = kept.iter().any(|q| (q.u - u).abs() < 1e-9 && (q.v - v).abs() < 1e-9 && q.depth_m > 5.0);
        if covered {
            behind += 1;
            behind_dropped += usize::from(!is_kept);
        } else {
            open += 1;
            open_kept += usize::from(is_kept);
        }
    }
    let sphere_kept = kept.iter().filter(|q| q.depth_m < 5.0).count();
    eprintln!(
        "occlusion: {behind_dropped} of {behind} wall points behind the sphere dropped, {open_kept} of {open} kept"
    );
    assert!(behind > 100 && sphere_kept == sphere_points, "{behind} behind, {sphere_kept} of {sphere_points} kept");
    assert_eq!(behind_dropped, behind, "every wall point behind the sphere is dropped");
    // Wall points within 4 px outside the silhouette are dropped too (the splat covers them): measured 2259 of
    // 2331 kept.
    assert!(open_kept as f64 >= 0.95 * open as f64, "{open_kept} of {open} open wall points kept");
}

#[test]
fn bad_map_inputs_are_clear_errors() {
    let dir = scratch("map-priors-bad");
    let seq = dir.join("seq");
    run_ok(&["synth", "--frames", "3", "--size", "64x48", "--priors", "0", "--map-points", "50", "--out", s(&seq)]);
    let (imgs, poses, k, map) =
        (seq.join("imgs"), seq.join("poses.txt"), seq.join("intrinsics.json"), seq.join("map_points.csv"));
    let out = dir.join("out");
    let fails = |args: &[&str], want: &str| {
        let run = uwdepth(args);
        let err = String::from_utf8_lossy(&run.stderr).into_owned();
        assert!(!run.status.success() && err.contains(want), "{args:?}: {err}");
    };
    let base = |poses: &str, k: &str, map: &str| -> Vec<String> {
        ["priors", "--images", s(&imgs), "--poses", poses, "--intrinsics", k, "--map-points", map, "--out", s(&out)]
            .map(String::from)
            .to_vec()
    };
    // A trajectory shorter than the image list, without time stamps to match.
    let short = dir.join("short.txt");
    let text = std::fs::read_to_string(&poses).unwrap();
    let poses_only: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).take(2).collect();
    std::fs::write(&short, poses_only.join("\n")).unwrap();
    fails(&as_refs(&base(s(&short), s(&k), s(&map))), "2 poses for 3 images");
    // Time stamps that match no pose.
    let stamps = dir.join("stamps.txt");
    std::fs::write(&stamps, "0\n100\n200\n").unwrap();
    let mut args = base(s(&poses), s(&k), s(&map));
    args.extend(["--timestamps".into(), s(&stamps).into()]);
    fails(&as_refs(&args), "frame 1 (time 100) has no pose within 0.02 s");
    // Intrinsics of another size.
    let other = dir.join("other.json");
    std::fs::write(&other, r#"{"width": 640, "height": 480, "fx": 500, "fy": 500, "cx": 319.5, "cy": 239.5}"#).unwrap();
    fails(&as_refs(&base(s(&poses), s(&other), s(&map))), "the image is 64x48 but the intrinsics are for 640x480");
    // NaN in the map, with its line.
    let nan = dir.join("nan.csv");
    std::fs::write(&nan, "x,y,z\n1,2,3\nnan,0,0\n").unwrap();
    fails(&as_refs(&base(s(&poses), s(&k), s(&nan))), "nan.csv: line 3: position");
    // Every point behind every camera: each frame is skipped with a warning, and nothing written is an error.
    let behind = dir.join("behind.csv");
    let traj = read_tum_poses(&poses).unwrap();
    let p = traj[0].1.camera_to_world(uwdepth_core::geometry::Vec3::new(0.0, 0.0, -5.0));
    std::fs::write(&behind, format!("x,y,z\n{},{},{}\n", p.x, p.y, p.z)).unwrap();
    let run = uwdepth(&as_refs(&base(s(&poses), s(&k), s(&behind))));
    let err = String::from_utf8_lossy(&run.stderr).into_owned();
    assert!(!run.status.success() && err.contains("no map point is visible (1 behind the camera"), "{err}");
    // Map options without --map-points.
    fails(
        &[
            "priors",
            "--images",
            s(&imgs),
            "--poses",
            s(&poses),
            "--intrinsics",
            s(&k),
            "--timestamps",
            s(&stamps),
            "--out",
            s(&out),
        ],
        "--map-points",
    );
}

/// `infer --images --map-points` computes the priors inline, exactly as `priors --map-points` writes them.
#[test]
fn infer_with_map_points_equals_priors_then_infer() {
    uwdepth_testkit::require_shared!("infer_with_map_points_equals_priors_then_infer");
    let dir = scratch("map-infer");
    let seq = dir.join("seq");
    run_ok(&["synth", "--frames", "3", "--size", "320x200", "--priors", "0", "--map-points", "300", "--out", s(&seq)]);
    let (imgs, poses, k, map) =
        (seq.join("imgs"), seq.join("poses.txt"), seq.join("intrinsics.json"), seq.join("map_points.csv"));
    let weights = uwdepth_testkit::reference_path("uw_1.pth");
    let features = dir.join("features");
    run_ok(&[
        "priors",
        "--images",
        s(&imgs),
        "--poses",
        s(&poses),
        "--intrinsics",
        s(&k),
        "--map-points",
        s(&map),
        "--out",
        s(&features),
    ]);
    let (two_step, inline) = (dir.join("two-step"), dir.join("inline"));
    run_ok(&infer_args(&weights, &imgs, &["--priors-dir", s(&features), "--out", s(&two_step)]));
    let stdout = run_ok(&infer_args(
        &weights,
        &imgs,
        &["--map-points", s(&map), "--poses", s(&poses), "--intrinsics", s(&k), "--out", s(&inline)],
    ));
    assert!(stdout.contains("3 image(s) written") && stdout.contains("frames/s overall"), "{stdout}");
    for i in 0..3 {
        let name = format!("frame_{i:06}_depth.tif");
        let (a, b) = (read_depth(&two_step.join(&name)).unwrap(), read_depth(&inline.join(&name)).unwrap());
        assert_eq!(a.as_slice(), b.as_slice(), "{name}");
    }
    // Point clouds in the camera frame and, through each frame's pose, in the world frame.
    let (camera_cloud, world_cloud) = (dir.join("camera-cloud"), dir.join("world-cloud"));
    let source = ["--map-points", s(&map), "--poses", s(&poses), "--intrinsics", s(&k), "--point-cloud"];
    run_ok(&infer_args(&weights, &imgs, &[&source[..], &["--out", s(&camera_cloud)]].concat()));
    run_ok(&infer_args(
        &weights,
        &imgs,
        &[&source[..], &["--cloud-frame", "world", "--out", s(&world_cloud)]].concat(),
    ));
    let trajectory = read_tum_poses(&poses).unwrap();
    for (i, (_, pose)) in trajectory.iter().enumerate() {
        let name = format!("frame_{i:06}.ply");
        let cam = read_map_points(&camera_cloud.join(&name)).unwrap();
        let world = read_map_points(&world_cloud.join(&name)).unwrap();
        assert_eq!(cam.len(), world.len());
        let worst = uwdepth_testkit::max_or_nan(
            cam.iter().zip(&world).map(|(c, w)| (pose.camera_to_world(c.position_m) - w.position_m).length()),
        );
        // float32 coordinates some metres from the origin.
        assert!(worst <= 1e-5, "{name}: world points differ from the posed camera points by {worst:e} m");
    }
    // --map-points without --poses, or with --no-priors, is an error.
    let run = uwdepth(&infer_args(&weights, &imgs, &["--map-points", s(&map), "--intrinsics", s(&k)]));
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).contains("--poses"));
    let run = uwdepth(&infer_args(
        &weights,
        &imgs,
        &["--map-points", s(&map), "--poses", s(&poses), "--intrinsics", s(&k), "--no-priors"],
    ));
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).contains("exclude each other"));
}

/// `infer --poses` (triangulation) and `infer --stereo-right` compute the priors inline, exactly as
/// `priors --poses` and `priors --stereo` write them.
#[test]
fn infer_with_triangulation_and_stereo_equals_priors_then_infer() {
    uwdepth_testkit::require_shared!("infer_with_triangulation_and_stereo_equals_priors_then_infer");
    let dir = scratch("seq-infer");
    let weights = uwdepth_testkit::reference_path("uw_1.pth");
    let same_depth = |a: &std::path::Path, b: &std::path::Path, name: &str| {
        let (x, y) = (read_depth(&a.join(name)).unwrap(), read_depth(&b.join(name)).unwrap());
        assert_eq!(x.as_slice(), y.as_slice(), "{name}");
    };
    // Triangulation along a synthetic sequence, each frame with the one 2 before it.
    let seq = dir.join("seq");
    run_ok(&["synth", "--frames", "4", "--size", "320x200", "--priors", "0", "--out", s(&seq)]);
    let (imgs, poses, k) = (seq.join("imgs"), seq.join("poses.txt"), seq.join("intrinsics.json"));
    let features = dir.join("triangulated");
    run_ok(&[
        "priors",
        "--images",
        s(&imgs),
        "--poses",
        s(&poses),
        "--intrinsics",
        s(&k),
        "--gap",
        "2",
        "--out",
        s(&features),
    ]);
    let (two_step, inline) = (dir.join("tri-two-step"), dir.join("tri-inline"));
    // Frames 0 and 1 have no frame 2 before them: prior files only for 2 and 3.
    let listed = dir.join("later.csv");
    let line = |i: usize| {
        format!(
            "{},,{}\n",
            s(&imgs.join(format!("frame_{i:06}.tiff"))),
            s(&features.join(format!("frame_{i:06}_features.csv")))
        )
    };
    std::fs::write(&listed, format!("{}{}", line(2), line(3))).unwrap();
    run_ok(&["infer", "--weights", s(&weights), "--dataset", s(&listed), "--out", s(&two_step)]);
    let stdout = run_ok(&infer_args(
        &weights,
        &imgs,
        &["--poses", s(&poses), "--intrinsics", s(&k), "--gap", "2", "--out", s(&inline)],
    ));
    assert!(stdout.contains("2 image(s) written") && stdout.contains("2 skipped"), "{stdout}");
    for i in [2, 3] {
        same_depth(&two_step, &inline, &format!("frame_{i:06}_depth.tif"));
    }

    // A rectified stereo pair (Middlebury): the right image under the left's name in its own folder.
    let mb = uwdepth_testkit::shared_dir().join("data/middlebury-motorcycle");
    let (left, right) = (dir.join("left"), dir.join("right"));
    std::fs::create_dir_all(&left).unwrap();
    std::fs::create_dir_all(&right).unwrap();
    std::fs::copy(mb.join("motorcycle_left.png"), left.join("pair.png")).unwrap();
    std::fs::copy(mb.join("motorcycle_right.png"), right.join("pair.png")).unwrap();
    let rig = ["--focal-px", "994.978", "--baseline-m", "0.193001", "--doffs-px", "31.086"];
    let stereo_features = dir.join("stereo-features");
    run_ok(&[&["priors", "--stereo", s(&left), s(&right), "--out", s(&stereo_features)][..], &rig].concat());
    let (two_step, inline) = (dir.join("st-two-step"), dir.join("st-inline"));
    run_ok(&infer_args(&weights, &left, &["--priors-dir", s(&stereo_features), "--out", s(&two_step)]));
    run_ok(
        &[
            &[
                "infer",
                "--weights",
                s(&weights),
                "--images",
                s(&left),
                "--stereo-right",
                s(&right),
                "--out",
                s(&inline),
            ][..],
            &rig,
        ]
        .concat(),
    );
    same_depth(&two_step, &inline, "pair_depth.tif");
    // Two prior sources at once are refused.
    let run = uwdepth(
        &[
            &[
                "infer",
                "--weights",
                s(&weights),
                "--images",
                s(&left),
                "--stereo-right",
                s(&right),
                "--priors-dir",
                s(&stereo_features),
            ][..],
            &rig,
        ]
        .concat(),
    );
    assert!(!run.status.success() && String::from_utf8_lossy(&run.stderr).contains("give one prior source"));
}
