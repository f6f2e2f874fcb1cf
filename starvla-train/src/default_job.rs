//! What `starvla-train` runs with no arguments (`configs/default_job.yaml`, embedded): with the
//! `sim` feature, starvla-sim's scripted expert records demonstrations of MetaWorld button-press-topdown
//! (reused from `data/default-job` by later runs), a small VitOFT policy learns them from random
//! initialisation, and it is evaluated on held-out episodes (action error) and closed loop in the
//! simulator (success rate). Without `sim`: the built-in reach task ([`crate::builtin_reach`]).

/// The embedded config of the simulator job.
pub const DEFAULT_CONFIG: &str = include_str!("../../configs/default_job.yaml");
/// Expert demonstrations the default job trains on.
pub const DEFAULT_DEMOS: usize = 16;
/// Held-out demonstrations for the action error.
pub const DEFAULT_HELDOUT_DEMOS: usize = 2;
