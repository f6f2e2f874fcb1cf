//! LeRobot datasets: v2.0/v2.1 ([`v2`]) and v3.0 ([`v3`]) metadata into one [`meta::DatasetMeta`],
//! parquet columns ([`table`]), sample layout ([`modality`]) and the dataset itself ([`dataset`]).

pub mod codec;
pub mod dataset;
pub mod meta;
pub mod modality;
#[cfg(feature = "video")]
mod mp4_encoder;
pub mod table;
pub mod v2;
pub mod v3;
pub mod writer;

pub use dataset::{FrameInfo, LeRobotDataset};
pub use meta::{DatasetMeta, Episode, Feature, Info, Version};
pub use modality::KeySpec;
