//! # uwdepth-dense-priors
//!
//! Turns sparse depth points into the two dense prior channels UDFNet consumes (spec §2.5):
//! * **S1**: the depth of the nearest prior point, in metres (a nearest-neighbour mosaic);
//! * **S2**: `exp(-d² / 2σ²)`, the proximity to that point (1 on a point, σ = 10 px at 240x320).
//!
//! The maps are bit-identical with the authors' `get_depth_prior_from_features`, but computed with an exact
//! integer distance transform ([`nearest`]) in O(H·W) instead of the reference's K x H x W distance stack.
//! [`select_priors`] picks the seeded random subset of at most `max_priors` points. [`fusion`] combines a predicted
//! depth map with the priors it was made from.

pub mod fusion;
mod maps;
pub mod nearest;
mod subset;

pub use maps::{PriorMapConfig, PriorMaps, REFERENCE_HEIGHT, REFERENCE_WIDTH, prior_maps};
pub use subset::{DEFAULT_MAX_PRIORS, select_priors};
