//! Tests with known answers: analytic depth of a plane and a sphere, the image formation formula on a flat
//! patch, and consecutive frames of a preset sequence re-projecting into each other through the files on disk.
#![allow(clippy::unwrap_used)]

use std::path::Path;

use uwdepth_core::io::depth::read_depth;
use uwdepth_core::io::rgb::read_rgb;
use uwdepth_synth::heightfield::Heightfield;
use uwdepth_synth::material::Material;
use uwdepth_synth::math::{Mat3, Vec3};
use uwdepth_synth::render::{AMBIENT_FRACTION, encode_u8, render, render_radiance};
use uwdepth_synth::scene::{Object, Scene};
use uwdepth_synth::sequence::{Compression, frame_stem, read_tum_poses};
use uwdepth_synth::shapes::Shape;
use uwdepth_synth::trajectory::{DEFAULT_RATE_HZ, DEFAULT_SPEED_MPS};
use uwdepth_synth::*;

fn scratch(name: &str) -> uwdepth_testkit::ScratchDir {
    uwdepth_testkit::ScratchDir::new(&format!("synth-{name}"))
}

fn ideal(water: &str) -> RenderConfig {
    let mut config = RenderConfig::new(Water::preset(water).unwrap()).ideal();
    config.max_range_m = 50.0;
    config
}

/// A camera 2 m above the origin's seafloor, pitched 30° down towards +y.
fn tilted_pose() -> Pose {
    let pitch = 30f64.to_radians();
    Pose::looking(Vec3::new(0.0, 0.0, -8.0), Vec3::new(0.0, pitch.cos(), -pitch.sin()))
}

fn shot<'a>(k: &'a CameraIntrinsics, pose: &'a Pose) -> Shot<'a> {
    Shot { intrinsics: k, pose, time_s: 0.0, noise_seed: 0, exposure: 1.0 }
}

/// z-depth of the ray through `(u, v)` to the plane `n · p = c`, or `None` if it does not reach it.
fn plane_depth(k: &CameraIntrinsics, pose: &Pose, u: f64, v: f64, n: Vec3, c: f64) -> Option<f64> {
    let dir = pose.rotation.apply(k.unproject(u, v));
    let t = (c - n.dot(pose.position)) / n.dot(dir);
    (t > 0.0).then_some(t)
}

#[test]
fn a_plane_gives_the_analytic_depth_at_every_pixel() {
    let k = CameraIntrinsics::flsea_like();
    let pose = tilted_pose();
    let floor_z = -10.0;
    // The same plane as an analytic object and as a flat height field (the seafloor's code path).
    let plane = Object::new(Shape::Plane { point: Vec3::new(0.0, 0.0, floor_z), normal: Vec3::UP }, Material::Rock);
    let mut flat = Scene::from_objects(Vec::new(), 1);
    flat.heightfield = Some(Heightfield::sample(-60.0, -10.0, 0.25, 481, 401, |_, _| (floor_z, 0.0)));
    for scene in [Scene::from_objects(vec![plane], 1), flat] {
        let (depth, _) = render_radiance(&scene, &shot(&k, &pose), &ideal("jerlov-iii")).unwrap();
        let mut hits = 0;
        for row in 0..k.height {
            for col in 0..k.width {
                let got = f64::from(depth.as_slice()[row * k.width + col]);
                let range_ok = |t: f64| t * pose.rotation.apply(k.unproject(col as f64, row as f64)).length() < 50.0;
                match plane_depth(&k, &pose, col as f64, row as f64, Vec3::UP, floor_z).filter(|&t| range_ok(t)) {
                    Some(t) => {
                        assert!((got - t).abs() <= 1e-6 * t, "({row}, {col}): {got} vs {t}");
                        hits += 1;
                    }
                    None => assert_eq!(got, 0.0, "({row}, {col}) sees open water"),
                }
            }
        }
        assert!(hits > k.width * k.height / 2, "most of the image sees the plane: {hits}");
    }
    // Fronto-parallel at 4.25 m: the depth is 4.25 everywhere.
    let straight = Pose::looking(Vec3::ZERO, Vec3::new(0.0, 1.0, 0.0));
    let wall = Object::new(
        Shape::Plane { point: Vec3::new(0.0, 4.25, 0.0), normal: Vec3::new(0.0, -1.0, 0.0) },
        Material::Concrete,
    );
    let (depth, _) =
        render_radiance(&Scene::from_objects(vec![wall], 1), &shot(&k, &straight), &ideal("jerlov-iii")).unwrap();
    assert!(depth.as_slice().iter().all(|&d| (f64::from(d) - 4.25).abs() < 1e-6));
}

#[test]
fn a_sphere_has_exact_depth_and_silhouette() {
    let k = CameraIntrinsics::from_hfov(640, 480, 60.0).unwrap();
    let pose = Pose { rotation: Mat3::IDENTITY, position: Vec3::ZERO };
    let (center, radius) = (Vec3::new(0.4, -0.3, 5.0), 1.3);
    let sphere = Object::new(Shape::Sphere { center, radius }, Material::Rock);
    let (depth, _) =
        render_radiance(&Scene::from_objects(vec![sphere], 1), &shot(&k, &pose), &ideal("jerlov-i")).unwrap();
    let (mut inside, mut max_err) = (0, 0.0f64);
    for row in 0..k.height {
        for col in 0..k.width {
            let d = k.unproject(col as f64, row as f64);
            // |t d - c|² = r²: the near root.
            let (a, b, c) = (d.dot(d), -2.0 * d.dot(center), center.dot(center) - radius * radius);
            let disc = b * b - 4.0 * a * c;
            let got = f64::from(depth.as_slice()[row * k.width + col]);
            if disc.abs() < 1e-9 {
                continue; // grazing: either answer is right
            }
            if disc > 0.0 {
                let t = (-b - disc.sqrt()) / (2.0 * a);
                max_err = max_err.max((got - t).abs());
                inside += 1;
            } else {
                assert_eq!(got, 0.0, "({row}, {col}) is outside the silhouette");
            }
        }
    }
    eprintln!("sphere: {inside} pixels inside, max depth error {max_err:e} m");
    // The README quotes 2.4e-7 m (float32 rounding of the ray parameter); twice that is the bound.
    assert!(max_err <= 5e-7, "max depth error {max_err} m");
    assert!(inside > 10_000, "{inside}");
}

#[test]
fn a_flat_patch_has_the_colour_of_the_image_formation_formula() {
    let k = CameraIntrinsics::from_hfov(320, 240, 70.0).unwrap();
    let pose = tilted_pose();
    let albedo = [0.55, 0.5, 0.35];
    let floor_z = -10.0;
    let plane =
        Object::new(Shape::Plane { point: Vec3::new(0.0, 0.0, floor_z), normal: Vec3::UP }, Material::Uniform(albedo));
    for water_name in ["jerlov-i", "coastal-5c"] {
        let config = ideal(water_name);
        let water = config.water;
        // The veiling light at the camera's depth (8 m).
        let veil: [f64; 3] =
            std::array::from_fn(|c| water.veiling_light[c] * (-water.downwelling_per_m[c] * 8.0).exp());
        let mut s = shot(&k, &pose);
        s.exposure = 3.0;
        let frame = render(&Scene::from_objects(vec![plane.clone()], 1), &s, &config).unwrap();
        let mut checked = 0;
        for row in 0..k.height {
            for col in 0..k.width {
                let i = row * k.width + col;
                let dir = pose.rotation.apply(k.unproject(col as f64, row as f64));
                let expected: [f64; 3] = match plane_depth(&k, &pose, col as f64, row as f64, Vec3::UP, floor_z) {
                    Some(t) if t * dir.length() < 50.0 => {
                        let range = t * dir.length();
                        checked += 1;
                        std::array::from_fn(|c| {
                            // Facing up, so the whole downwelling light (ambient + direct) reaches it.
                            let e = (-water.downwelling_per_m[c] * -floor_z).exp()
                                * (AMBIENT_FRACTION + (1.0 - AMBIENT_FRACTION));
                            let j = albedo[c] * e;
                            j * (-water.direct_attenuation_per_m[c] * range).exp()
                                + veil[c] * (1.0 - (-water.backscatter_per_m[c] * range).exp())
                        })
                    }
                    _ => veil,
                };
                for (c, want) in expected.iter().enumerate() {
                    let got = f64::from(frame.radiance[i][c]);
                    assert!((got - want).abs() <= 1e-6 * want.max(1e-3), "{water_name} ({row},{col}) c{c}");
                    let byte = frame.rgb.as_raw()[i * 3 + c];
                    assert_eq!(byte, encode_u8(f64::from(frame.radiance[i][c] * 3.0), config.gamma));
                }
            }
        }
        assert!(checked > 30_000, "{checked}");
    }
}

fn small_sequence(seed: u64, frames: usize) -> SequenceConfig {
    let render = RenderConfig::new(Water::preset("jerlov-iii").unwrap());
    SequenceConfig {
        scene: SceneConfig {
            kind: SceneKind::Structures,
            seed,
            water_depth_m: 10.0,
            grid_spacing_m: 0.03,
            max_range_m: 12.0,
        },
        motion: Motion::Forward,
        frames,
        speed_mps: DEFAULT_SPEED_MPS,
        rate_hz: DEFAULT_RATE_HZ,
        intrinsics: CameraIntrinsics::flsea_like(),
        render: RenderConfig { max_range_m: 12.0, ..render },
        priors_per_frame: 300,
        map_points_per_frame: 0,
        prior_noise: 0.0,
        exposure: None,
        seed,
        compression: Compression::Deflate,
    }
}

/// Bilinear depth at `(u, v)` when all four neighbours are valid.
fn bilinear(depth: &uwdepth_core::DepthMap, u: f64, v: f64) -> Option<f64> {
    let (c0, r0) = (u.floor(), v.floor());
    if c0 < 0.0 || r0 < 0.0 || c0 as usize + 1 >= depth.width() || r0 as usize + 1 >= depth.height() {
        return None;
    }
    let (c0, r0, fu, fv) = (c0 as usize, r0 as usize, u - c0, v - r0);
    let w = depth.width();
    let d = |r: usize, c: usize| f64::from(depth.as_slice()[r * w + c]);
    let corners = [d(r0, c0), d(r0, c0 + 1), d(r0 + 1, c0), d(r0 + 1, c0 + 1)];
    if corners.iter().any(|&x| x <= 0.0) {
        return None;
    }
    Some(
        corners[0] * (1.0 - fu) * (1.0 - fv)
            + corners[1] * fu * (1.0 - fv)
            + corners[2] * (1.0 - fu) * fv
            + corners[3] * fu * fv,
    )
}

#[test]
fn consecutive_frames_reproject_into_each_other_through_the_written_files() {
    let out = scratch("reproject");
    let config = small_sequence(7, 2);
    write_sequence(&config, &out, |_| {}).unwrap();
    let poses = read_tum_poses(&out.join("poses.txt")).unwrap();
    assert_eq!(poses.len(), 2);
    assert!((poses[1].0 - 0.1).abs() < 1e-9, "timestamps at 10 Hz");
    let k: CameraIntrinsics = serde_json::from_slice(&std::fs::read(out.join("intrinsics.json")).unwrap()).unwrap();
    assert_eq!(k, config.intrinsics);
    let depth_path = |f: usize| out.join("depth").join(format!("{}_SeaErra_abs_depth.tif", frame_stem(f)));
    let (da, db) = (read_depth(&depth_path(0)).unwrap(), read_depth(&depth_path(1)).unwrap());
    let (pa, pb) = (&poses[0].1, &poses[1].1);
    let mut errors = Vec::new();
    for row in (0..k.height).step_by(3) {
        for col in (0..k.width).step_by(3) {
            let d = f64::from(da.as_slice()[row * k.width + col]);
            if d <= 0.0 {
                continue;
            }
            let world = pa.camera_to_world(k.unproject(col as f64, row as f64) * d);
            let in_b = pb.world_to_camera(world);
            let (u, v) = k.project(in_b);
            let Some(d_b) = bilinear(&db, u, v) else { continue };
            let back = pa.world_to_camera(pb.camera_to_world(k.unproject(u, v) * d_b));
            let (u2, v2) = k.project(back);
            errors.push(((u2 - col as f64).powi(2) + (v2 - row as f64).powi(2)).sqrt());
        }
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    eprintln!(
        "re-projection over {} pixels: median {median:.2e} px, 90th percentile {:.2e} px",
        errors.len(),
        errors[errors.len() * 9 / 10]
    );
    assert!(errors.len() > 20_000, "{} pixels checked", errors.len());
    // The README quotes a median of 6e-5 px (measured 6.17e-5); about twice that is the bound.
    assert!(median <= 1.3e-4, "median round-trip error {median} px");
    // The frames differ (the camera moved) and the RGB files are FLSea-sized 8-bit images.
    let rgb = |f: usize| read_rgb(&out.join("imgs").join(format!("{}.tiff", frame_stem(f)))).unwrap();
    assert_ne!(rgb(0), rgb(1));
    assert_eq!((rgb(0).width(), rgb(0).height()), (968, 608));
}

#[test]
fn a_seed_gives_identical_files_and_another_seed_different_ones() {
    let files = |dir: &Path| -> Vec<(String, Vec<u8>)> {
        let mut all = Vec::new();
        for sub in ["imgs", "depth", "features"] {
            let mut names: Vec<_> = std::fs::read_dir(dir.join(sub)).unwrap().map(|e| e.unwrap().path()).collect();
            names.sort();
            all.extend(names.into_iter().map(|p| (p.display().to_string(), std::fs::read(&p).unwrap())));
        }
        for name in ["poses.txt", "dataset.csv", "intrinsics.json", "synth.json"] {
            all.push((name.to_string(), std::fs::read(dir.join(name)).unwrap()));
        }
        all
    };
    let mut config = small_sequence(3, 2);
    config.intrinsics = CameraIntrinsics::from_hfov(320, 200, 70.0).unwrap();
    let (a, b, c) = (scratch("seed-a"), scratch("seed-b"), scratch("seed-c"));
    write_sequence(&config, &a, |_| {}).unwrap();
    rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap()
        .install(|| write_sequence(&config, &b, |_| {}))
        .unwrap();
    let strip = |v: Vec<(String, Vec<u8>)>, dir: &Path| -> Vec<(String, Vec<u8>)> {
        v.into_iter().map(|(n, bytes)| (n.replace(&dir.display().to_string(), ""), bytes)).collect()
    };
    assert_eq!(strip(files(&a), &a), strip(files(&b), &b), "same seed, 2 threads vs 1: identical files");
    config.seed = 4;
    config.scene.seed = 4;
    write_sequence(&config, &c, |_| {}).unwrap();
    let (fa, fc) = (files(&a), files(&c));
    assert_ne!(fa[0].1, fc[0].1, "another seed renders another image");
}
