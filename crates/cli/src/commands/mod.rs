//! One module per subcommand.

pub mod bench;
pub mod convert;
pub mod infer;
pub mod prior_maps;
