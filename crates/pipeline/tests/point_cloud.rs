//! Point clouds against known geometry: rendered synthetic frames (exact z-depth from `uwdepth-synth`)
//! unprojected through the camera model land on the scene's surfaces, in the camera frame and, with the pose, in
//! the world frame; the filters drop what they say.
#![allow(clippy::unwrap_used)]

use uwdepth_core::geometry::Vec3;
use uwdepth_core::{Grid, RgbImage};
use uwdepth_pipeline::{CameraIntrinsics, CloudOptions, Pose, unproject};
use uwdepth_synth::material::Material;
use uwdepth_synth::render::render_radiance;
use uwdepth_synth::scene::{Object, Scene};
use uwdepth_synth::shapes::Shape;
use uwdepth_synth::{RenderConfig, Shot, Water};

fn render_depth(scene: &Scene, k: &CameraIntrinsics, pose: &Pose) -> Grid<f32> {
    let mut config = RenderConfig::new(Water::preset("jerlov-i").unwrap()).ideal();
    config.max_range_m = 50.0;
    let shot = Shot { intrinsics: k, pose, time_s: 0.0, noise_seed: 0, exposure: 1.0 };
    render_radiance(scene, &shot, &config).unwrap().0
}

fn grey(k: &CameraIntrinsics) -> RgbImage {
    RgbImage::new(k.width, k.height, vec![128; k.width * k.height * 3]).unwrap()
}

#[test]
fn a_rendered_sphere_unprojects_onto_the_sphere_in_the_camera_frame() {
    let k = CameraIntrinsics::from_hfov(320, 240, 60.0).unwrap();
    let (center, radius) = (Vec3::new(0.4, -0.3, 5.0), 1.3);
    let scene = Scene::from_objects(vec![Object::new(Shape::Sphere { center, radius }, Material::Rock)], 1);
    let depth = render_depth(&scene, &k, &Pose::IDENTITY);
    let cloud = unproject(&depth, None, &grey(&k), &k, &CloudOptions::default()).unwrap();
    let hits = depth.as_slice().iter().filter(|&&d| d > 0.0).count();
    assert_eq!(cloud.points.len(), hits, "one point per pixel with depth");
    assert!(hits > 5000, "{hits}");
    let worst = uwdepth_testkit::max_or_nan(cloud.points.iter().map(|p| {
        let [x, y, z] = p.xyz_m.map(f64::from);
        ((Vec3::new(x, y, z) - center).length() - radius).abs()
    }));
    // Measured 1.8e-7 m: f32 depth (2.4e-7 m rounding at 5 m) and f32 coordinates.
    assert!(worst <= 4e-7, "farthest point from the sphere: {worst:e} m");
    assert!(!cloud.in_world_frame && cloud.points.iter().all(|p| p.rgb == [128; 3]));
}

#[test]
fn a_rendered_seafloor_lands_on_the_plane_in_the_world_frame_and_filters_apply() {
    let k = CameraIntrinsics::from_hfov(256, 160, 70.0).unwrap();
    let pitch = 30f64.to_radians();
    let pose = Pose::looking(Vec3::new(1.0, -2.0, -8.0), Vec3::new(0.0, pitch.cos(), -pitch.sin()));
    let floor_z = -10.0;
    let plane = Object::new(Shape::Plane { point: Vec3::new(0.0, 0.0, floor_z), normal: Vec3::UP }, Material::Rock);
    let depth = render_depth(&Scene::from_objects(vec![plane], 1), &k, &pose);
    let world = CloudOptions { pose: Some(pose), ..CloudOptions::default() };
    let cloud = unproject(&depth, None, &grey(&k), &k, &world).unwrap();
    assert!(cloud.in_world_frame && cloud.points.len() > k.width * k.height / 2);
    let worst = uwdepth_testkit::max_or_nan(cloud.points.iter().map(|p| (f64::from(p.xyz_m[2]) - floor_z).abs()));
    // Measured 0: within the f32 rounding of 10 m (9.5e-7 m) every point is on the plane.
    assert!(worst <= 1e-6, "farthest point from the seafloor plane: {worst:e} m");

    // --max-depth and the σ threshold drop exactly the pixels beyond them.
    let max_depth_m = 6.0f32;
    let near = CloudOptions { max_depth_m: Some(max_depth_m), ..world };
    let want = depth.as_slice().iter().filter(|&&d| d > 0.0 && d <= max_depth_m).count();
    assert_eq!(unproject(&depth, None, &grey(&k), &k, &near).unwrap().points.len(), want);
    let sigma: Vec<f32> = (0..k.width * k.height).map(|i| (i % 10) as f32 * 0.1).collect();
    let sigma = Grid::new(k.width, k.height, sigma).unwrap();
    let sure = CloudOptions { max_sigma_m: Some(0.45), ..world };
    let cloud = unproject(&depth, Some(&sigma), &grey(&k), &k, &sure).unwrap();
    let want = (0..k.width * k.height).filter(|&i| depth.as_slice()[i] > 0.0 && i % 10 <= 4).count();
    assert_eq!(cloud.points.len(), want);
    assert!(cloud.has_sigma && cloud.points.iter().all(|p| p.sigma_m <= 0.45));
    assert!(unproject(&depth, None, &grey(&k), &k, &sure).is_err(), "a σ limit without σ");
}

#[test]
fn intrinsics_of_another_image_size_are_refused() {
    let k = CameraIntrinsics::from_hfov(320, 240, 60.0).unwrap();
    let depth = Grid::new(32, 24, vec![1.0f32; 32 * 24]).unwrap();
    let small = RgbImage::new(160, 120, vec![0; 160 * 120 * 3]).unwrap();
    let err = unproject(&depth, None, &small, &k, &CloudOptions::default()).unwrap_err().to_string();
    assert!(err.contains("160x120") && err.contains("320x240"), "{err}");
    // A low-resolution depth map of the right image: the intrinsics are resized to it.
    let cloud = unproject(&depth, None, &grey(&k), &k, &CloudOptions::default()).unwrap();
    assert_eq!(cloud.points.len(), 32 * 24);
    let corner = cloud.points[0].xyz_m;
    let (u, v) = (-0.5 + 0.5 * 10.0, -0.5 + 0.5 * 10.0); // grid (0, 0) is image (4.5, 4.5)
    let ray = k.unproject(u, v);
    assert!((f64::from(corner[0]) - ray.x).abs() < 1e-6 && (f64::from(corner[1]) - ray.y).abs() < 1e-6);
}
