//! The pipeline's error type.

/// An error of the depth pipeline; the inner errors name the file or input.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// Loading or running the network failed.
    #[error(transparent)]
    Model(#[from] uwdepth_model::ModelError),
    /// An image, depth map or camera could not be used.
    #[error(transparent)]
    Core(#[from] uwdepth_core::CoreError),
    /// Preparing the network's inputs failed.
    #[error(transparent)]
    Data(#[from] uwdepth_data::DataError),
    /// Scoring a frame failed.
    #[error(transparent)]
    Eval(#[from] uwdepth_eval::EvalError),
    /// A ROS 2 bag or message could not be read or written.
    #[error(transparent)]
    Ros(#[from] uwdepth_ros::RosError),
    /// The inputs of a call do not fit together (sizes, an empty batch).
    #[error("{0}")]
    Input(String),
}

/// The pipeline's result type.
pub type Result<T, E = PipelineError> = std::result::Result<T, E>;
