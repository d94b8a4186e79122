//! One module per subcommand.

/// `--fuse-priors` of the commands that predict depth (infer, bag, ros2).
pub const FUSE_PRIORS_HELP: &str = "Fuse each depth map (and σ) with its priors: align it to them with a smooth \
factor field, then blend it with S1 by S2, so that it keeps the network's shape and takes the priors' depth where \
they are (docs/cli.md#fusing-depth-with-the-priors)";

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
