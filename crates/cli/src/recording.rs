//! `--rerun FILE.rrd`: the commands' Rerun recordings, when `uwdepth` is built with the `rerun` feature.

use std::path::Path;

use anyhow::Result;
use uwdepth_core::{RgbImage, SparsePoint};
use uwdepth_dense_priors::PriorMaps;
use uwdepth_pipeline::PointCloud;
use uwdepth_rerun::{Cloud, Frame, Priors};

/// Help of every command's `--rerun`.
pub const RERUN_HELP: &str = "Also record every frame into a Rerun file (.rrd): the image, the priors, S1/S2, the \
depth under the camera's pinhole model, σ, the point cloud and the trajectory (needs a uwdepth built with \
--features rerun; open it with the `rerun` viewer)";

/// A recording being written, or nothing when `--rerun` is not given.
pub struct Recorder {
    #[cfg(feature = "rerun")]
    recording: uwdepth_rerun::Recording,
}

impl Recorder {
    /// Starts the recording of `path`; without the `rerun` feature, an error saying how to build it.
    pub fn open(path: Option<&Path>, application: &'static str) -> Result<Option<Self>> {
        let Some(path) = path else { return Ok(None) };
        #[cfg(feature = "rerun")]
        {
            let recording = uwdepth_rerun::Recording::create(path, application)?;
            Ok(Some(Self { recording }))
        }
        #[cfg(not(feature = "rerun"))]
        {
            let _ = application;
            anyhow::bail!(
                "--rerun {}: this uwdepth was built without Rerun support; build it with \
                 `cargo build --release -p uwdepth --features rerun`",
                path.display()
            )
        }
    }

    /// Logs one frame.
    pub fn log(&mut self, frame: &Frame<'_>) -> Result<()> {
        #[cfg(feature = "rerun")]
        self.recording.log_frame(frame)?;
        #[cfg(not(feature = "rerun"))]
        let _ = frame;
        Ok(())
    }

    /// Closes the file and moves it under its name; prints where it is.
    pub fn finish(self) -> Result<()> {
        #[cfg(feature = "rerun")]
        {
            let frames = self.recording.frames();
            let path = self.recording.finish()?;
            println!("rerun: {} ({frames} frames)", path.display());
        }
        Ok(())
    }
}

/// A frame's network inputs as every command records them: the image at the input size, its priors in the grid
/// of the prior maps, and S1/S2. The caller adds the index, the depth and what else it has.
pub fn network_inputs<'a>(
    name: &'a str,
    rgb: &'a RgbImage,
    priors: &'a [SparsePoint],
    maps: &'a PriorMaps,
) -> Frame<'a> {
    let grid_size = (maps.s1_depth_m.width(), maps.s1_depth_m.height());
    Frame {
        name,
        rgb: Some(rgb),
        priors: Some(Priors { points: priors, grid_size }),
        s1_depth_m: Some(&maps.s1_depth_m),
        s2_proximity: Some(&maps.s2_proximity),
        ..Frame::default()
    }
}

/// A point cloud as recorded.
pub fn cloud(cloud: &PointCloud) -> Cloud<'_> {
    Cloud { points: &cloud.points, in_world_frame: cloud.in_world_frame }
}
