//! [`DepthEstimator`]: the model loaded once, then image + priors → [`DepthEstimate`] per frame or per batch.

use std::path::Path;

use uwdepth_core::camera::distortion::{PlumbBob, undistort_image, undistort_point};
use uwdepth_core::camera::{CameraIntrinsics, grid_to_image, image_to_grid};
use uwdepth_core::resize::resize_bilinear_f32;
use uwdepth_core::{DepthMap, Grid, Mask, RgbImage, SparsePoint};
use uwdepth_data::{LoadOptions, Sample, network_input};
use uwdepth_dense_priors::PriorMaps;
use uwdepth_dense_priors::fusion::fuse_with_priors;
use uwdepth_model::io::{batch_inputs, depth_grids};
use uwdepth_model::{Device, LoadReport, UdfNet};

use crate::error::{PipelineError, Result};

/// A sparse depth point in the pixel coordinates of the camera image given to
/// [`DepthEstimator::estimate`]: `u` is the column, `v` the row, pixel centres at whole numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImagePoint {
    /// Column (`u`, 0 = the centre of the left column).
    pub u: f64,
    /// Row (`v`, 0 = the centre of the top row).
    pub v: f64,
    /// Depth (z in the camera frame) in metres.
    pub depth_m: f64,
}

/// The sparse priors of one frame.
#[derive(Clone, Debug, PartialEq, Default)]
pub enum Priors {
    /// No priors: the all-zero null prior of the RGB-only checkpoints.
    #[default]
    None,
    /// Points in the prior grid (`row`, `col` in the 240x320 grid, as the priors CSVs hold them).
    Grid(Vec<SparsePoint>),
    /// Points in the camera image's pixel coordinates; mapped into the grid with
    /// [`uwdepth_core::camera::image_to_grid`].
    Image(Vec<ImagePoint>),
}

impl Priors {
    /// The points in grid coordinates for an image of `image_size` (width, height) and a grid of `grid_size`.
    pub fn to_grid(&self, image_size: (usize, usize), grid_size: (usize, usize)) -> Vec<SparsePoint> {
        match self {
            Self::None => Vec::new(),
            Self::Grid(points) => points.clone(),
            Self::Image(points) => points
                .iter()
                .map(|p| {
                    let (row, col) = image_to_grid(p.u, p.v, image_size, grid_size);
                    SparsePoint { row, col, depth_m: p.depth_m }
                })
                .collect(),
        }
    }
}

/// A frame of a camera with lens distortion `d` as the ideal pinhole camera `k` sees it: the image undistorted
/// (as OpenCV's `undistort`) and the priors moved by [`undistort_priors`]. Estimate on the result with `k`.
pub fn undistort_frame(
    image: &RgbImage,
    priors: &Priors,
    k: &CameraIntrinsics,
    d: &PlumbBob,
    grid_size: (usize, usize),
) -> Result<(RgbImage, Priors)> {
    Ok((undistort_image(image, k, d)?, undistort_priors(priors, k, d, grid_size)))
}

/// Priors of a distorted camera's raw image moved to the undistorted image: points in camera pixels as
/// OpenCV's `undistortPoints`, points in the grid taken as positions in the raw image's grid (as `uwdepth
/// priors` writes them from raw frames) and moved likewise.
pub fn undistort_priors(priors: &Priors, k: &CameraIntrinsics, d: &PlumbBob, grid_size: (usize, usize)) -> Priors {
    match priors {
        Priors::None => Priors::None,
        Priors::Image(points) => Priors::Image(
            points
                .iter()
                .map(|p| {
                    let (u, v) = undistort_point(p.u, p.v, k, d);
                    ImagePoint { u, v, depth_m: p.depth_m }
                })
                .collect(),
        ),
        Priors::Grid(points) => Priors::Grid(undistort_grid_points(points, k, d, grid_size)),
    }
}

/// Grid priors of a distorted camera's raw image moved to the undistorted image's grid ([`undistort_priors`]).
pub fn undistort_grid_points(
    points: &[SparsePoint],
    k: &CameraIntrinsics,
    d: &PlumbBob,
    grid_size: (usize, usize),
) -> Vec<SparsePoint> {
    let size = (k.width, k.height);
    points
        .iter()
        .map(|p| {
            let (u, v) = grid_to_image(p.row, p.col, size, grid_size);
            let (u, v) = undistort_point(u, v, k, d);
            let (row, col) = image_to_grid(u, v, size, grid_size);
            SparsePoint { row, col, depth_m: p.depth_m }
        })
        .collect()
}

/// How a [`DepthEstimator`] prepares its inputs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorOptions {
    /// Network input size, prior grid, prior subset size and seed (the reference's by default: 640x480 input,
    /// 240x320 grid, σ = 10 px, 200 priors, seed 0).
    pub load: LoadOptions,
    /// Whether to compute the per-pixel uncertainty σ (an extra pass over the bin probabilities).
    pub uncertainty: bool,
    /// Whether to fuse each prediction with its priors ([`DepthEstimate::fuse_with_priors`]).
    pub fuse_priors: bool,
}

impl Default for EstimatorOptions {
    fn default() -> Self {
        Self { load: LoadOptions::default(), uncertainty: true, fuse_priors: false }
    }
}

/// One frame as the network takes it (see [`DepthEstimator::prepare`]).
#[derive(Clone, Debug)]
pub struct NetworkInput {
    /// The image stretched to the input size (Pillow bicubic).
    pub rgb: RgbImage,
    /// The priors the maps were built from (grid coordinates, after the seeded subset).
    pub priors: Vec<SparsePoint>,
    /// S1 and S2.
    pub prior_maps: PriorMaps,
    /// The camera image's size (width, height).
    pub camera_size: (usize, usize),
}

/// A borrowed [`NetworkInput`]: what [`DepthEstimator::estimate_inputs`] runs.
#[derive(Clone, Copy, Debug)]
pub struct InputRef<'a> {
    /// The image at the network's input size.
    pub rgb: &'a RgbImage,
    /// S1 and S2 at the grid size.
    pub prior_maps: &'a PriorMaps,
    /// The priors S1 and S2 were made from (grid coordinates), for [`EstimatorOptions::fuse_priors`].
    pub priors: &'a [SparsePoint],
    /// The camera image's size (width, height).
    pub camera_size: (usize, usize),
}

impl NetworkInput {
    /// Borrowed.
    pub fn as_input(&self) -> InputRef<'_> {
        InputRef { rgb: &self.rgb, prior_maps: &self.prior_maps, priors: &self.priors, camera_size: self.camera_size }
    }
}

impl<'a> From<&'a Sample> for InputRef<'a> {
    /// A sample loaded from files ([`uwdepth_data::load_sample`]).
    fn from(sample: &'a Sample) -> Self {
        Self {
            rgb: &sample.rgb,
            prior_maps: &sample.prior_maps,
            priors: &sample.priors,
            camera_size: sample.original_size,
        }
    }
}

/// The depth of one frame.
#[derive(Clone, Debug)]
pub struct DepthEstimate {
    /// Metric depth (z in the camera frame) at the network's output resolution, the prior grid (240x320 rows x
    /// columns by default); grid pixel `(row, col)` covers the camera image as
    /// [`uwdepth_core::camera::grid_to_image`] maps it.
    pub depth_m: DepthMap,
    /// Per-pixel uncertainty in metres at the same resolution: the standard deviation of the depth under the
    /// pixel's probability over the depth bins (see [`UdfNet::forward_with_uncertainty`]). `None` unless
    /// [`EstimatorOptions::uncertainty`].
    pub sigma_m: Option<DepthMap>,
    /// Pixels whose depth is usable (finite and > 0).
    pub valid: Mask,
    /// The camera image's size (width, height).
    pub camera_size: (usize, usize),
}

impl DepthEstimate {
    /// The depth at the camera's resolution: bilinear with half-pixel centres (`align_corners=False`), so camera
    /// pixel `(u, v)` reads the grid at [`image_to_grid`]`(u, v)`; beyond the outermost grid pixel centres (the
    /// outer half grid pixel, about 1.5 camera pixels at 968x608) the edge values are held.
    pub fn depth_at_camera_m(&self) -> Result<DepthMap> {
        let (w, h) = self.camera_size;
        Ok(resize_bilinear_f32(&self.depth_m, w, h)?)
    }

    /// Fuses depth and σ with the priors the network got (`priors` in grid coordinates, `maps` their S1/S2):
    /// [`uwdepth_dense_priors::fusion`]'s alignment towards them, then the blend with S1 by S2. Returns whether
    /// any prior was usable (without one the estimate is left as it is).
    pub fn fuse_with_priors(&mut self, priors: &[SparsePoint], maps: &PriorMaps) -> Result<bool> {
        Ok(fuse_with_priors(&mut self.depth_m, self.sigma_m.as_mut(), priors, maps)?)
    }

    /// σ at the camera's resolution, as [`depth_at_camera_m`](Self::depth_at_camera_m).
    pub fn sigma_at_camera_m(&self) -> Result<Option<DepthMap>> {
        let (w, h) = self.camera_size;
        Ok(self.sigma_m.as_ref().map(|s| resize_bilinear_f32(s, w, h)).transpose()?)
    }
}

/// UDFNet loaded once, run on frames: the library form of `uwdepth infer`.
#[derive(Debug)]
pub struct DepthEstimator {
    model: UdfNet,
    device: Device,
    options: EstimatorOptions,
}

impl DepthEstimator {
    /// Loads UDFNet weights (the authors' `.pth` or a `.safetensors` checkpoint) for inference on `device`.
    /// The report lists keys of the file that UDFNet does not use.
    pub fn load(weights: &Path, device: &Device, options: EstimatorOptions) -> Result<(Self, LoadReport)> {
        let (model, report) = UdfNet::load(weights, device)?;
        Ok((Self::new(model, device.clone(), options), report))
    }

    /// From a model built for inference.
    pub fn new(model: UdfNet, device: Device, options: EstimatorOptions) -> Self {
        Self { model, device, options }
    }

    /// The options.
    pub fn options(&self) -> &EstimatorOptions {
        &self.options
    }

    /// The network's inputs for one camera image: the image stretched to the input size, the priors mapped into
    /// the grid, their seeded subset for frame `index` (as `uwdepth infer` numbers frames) and S1/S2.
    pub fn prepare(&self, image: &RgbImage, priors: &Priors, index: usize) -> Result<NetworkInput> {
        let load = &self.options.load;
        let camera_size = (image.width(), image.height());
        let grid = priors.to_grid(camera_size, (load.prior.width, load.prior.height));
        let usable: Vec<SparsePoint> = grid.into_iter().filter(SparsePoint::has_usable_depth).collect();
        let (rgb, priors, prior_maps) = network_input(image, &usable, index, load)?;
        Ok(NetworkInput { rgb, priors, prior_maps, camera_size })
    }

    /// Depth of one camera image with its priors. With `camera`, the image must have the intrinsics' size.
    pub fn estimate(
        &self,
        image: &RgbImage,
        priors: &Priors,
        camera: Option<&CameraIntrinsics>,
    ) -> Result<DepthEstimate> {
        if let Some(k) = camera {
            k.check_image_size(image.width(), image.height(), "the image given to estimate")?;
        }
        let input = self.prepare(image, priors, 0)?;
        let mut out = self.estimate_inputs(&[input.as_input()])?;
        out.pop().ok_or_else(|| PipelineError::Input("the network returned no depth".into()))
    }

    /// Depth of several frames in one forward pass (frame `k` of the batch uses the prior subset of index
    /// `first_index + k`). All images must have the same size.
    pub fn estimate_batch(&self, frames: &[(&RgbImage, &Priors)], first_index: usize) -> Result<Vec<DepthEstimate>> {
        let inputs = frames
            .iter()
            .enumerate()
            .map(|(k, (image, priors))| self.prepare(image, priors, first_index + k))
            .collect::<Result<Vec<_>>>()?;
        let refs: Vec<InputRef<'_>> = inputs.iter().map(NetworkInput::as_input).collect();
        self.estimate_inputs(&refs)
    }

    /// Runs prepared inputs in one forward pass.
    pub fn estimate_inputs(&self, inputs: &[InputRef<'_>]) -> Result<Vec<DepthEstimate>> {
        if inputs.is_empty() {
            return Err(PipelineError::Input("an empty batch".into()));
        }
        let pairs: Vec<_> = inputs.iter().map(|i| (i.rgb, i.prior_maps)).collect();
        let (rgb, prior) = batch_inputs(&pairs, &self.device)?;
        let out = if self.options.uncertainty {
            self.model.forward_with_uncertainty(rgb, prior)?
        } else {
            self.model.forward(rgb, prior)?
        };
        let depth = depth_grids(out.depth_m)?;
        let mut sigma = out.sigma_m.map(depth_grids).transpose()?.map(Vec::into_iter);
        depth
            .into_iter()
            .zip(inputs)
            .map(|(depth_m, input)| {
                let sigma_m = sigma.as_mut().and_then(Iterator::next);
                let valid = valid_mask(&depth_m)?;
                let mut estimate = DepthEstimate { depth_m, sigma_m, valid, camera_size: input.camera_size };
                if self.options.fuse_priors {
                    estimate.fuse_with_priors(input.priors, input.prior_maps)?;
                }
                Ok(estimate)
            })
            .collect()
    }
}

/// Pixels with a finite depth > 0.
fn valid_mask(depth_m: &DepthMap) -> Result<Mask> {
    let flags = depth_m.as_slice().iter().map(|d| d.is_finite() && *d > 0.0).collect();
    Ok(Grid::new(depth_m.width(), depth_m.height(), flags)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistorting_a_frame_moves_image_and_grid_priors_like_undistort_point() {
        let k = CameraIntrinsics { width: 64, height: 48, fx: 50.0, fy: 50.0, cx: 31.5, cy: 23.5 };
        let d = PlumbBob { k1: -0.3, k2: 0.1, p1: 0.002, p2: -0.001, k3: 0.0 };
        let image = RgbImage::new(64, 48, vec![100; 64 * 48 * 3]).unwrap();
        let at = ImagePoint { u: 5.0, v: 40.0, depth_m: 2.0 };
        let (_, moved) = undistort_frame(&image, &Priors::Image(vec![at]), &k, &d, (32, 24)).unwrap();
        let (u, v) = undistort_point(5.0, 40.0, &k, &d);
        assert_eq!(moved, Priors::Image(vec![ImagePoint { u, v, depth_m: 2.0 }]));
        let (row, col) = image_to_grid(5.0, 40.0, (64, 48), (32, 24));
        let grid = Priors::Grid(vec![SparsePoint { row, col, depth_m: 2.0 }]);
        let (undistorted, moved) = undistort_frame(&image, &grid, &k, &d, (32, 24)).unwrap();
        let (want_row, want_col) = image_to_grid(u, v, (64, 48), (32, 24));
        let Priors::Grid(points) = moved else { panic!("grid priors stay grid priors") };
        assert!((points[0].row - want_row).abs() < 1e-9 && (points[0].col - want_col).abs() < 1e-9);
        // Barrel distortion (k1 < 0): every ideal pixel samples inside the raw image.
        assert!(undistorted.as_raw().iter().all(|&v| v == 100));
        let pincushion = PlumbBob { k1: 0.3, ..d };
        let (undistorted, _) = undistort_frame(&image, &Priors::None, &k, &pincushion, (32, 24)).unwrap();
        assert_eq!(undistorted.pixel(0, 0), Some([0; 3]), "pincushion: the corners see outside the raw image");
    }
}
