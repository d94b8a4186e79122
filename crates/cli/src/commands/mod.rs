//! One module per subcommand.

pub mod bag;
pub mod bench;
pub mod convert;
pub mod eval;
pub mod infer;
pub mod prior_maps;
pub mod priors;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod synth;
pub mod train;
