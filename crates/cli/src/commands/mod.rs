//! One module per subcommand.

pub mod bench;
pub mod infer;
pub mod prior_maps;
