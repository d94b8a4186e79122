//! One module per subcommand.

pub mod bench;
pub mod prior_maps;
