//! Which gym-aloha task an environment runs, and what differs between the two: the objects'
//! joints and their seeded initial poses. Its own module so the scene (`bimanual`), the
//! scripted expert (`crate::experts::aloha`) and the environment (`super`) all read it without
//! a cycle.

use super::sampling;

/// Which of the two tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AlohaTask {
    TransferCube,
    Insertion,
}

impl AlohaTask {
    /// gym-aloha's `task` argument.
    pub fn name(self) -> &'static str {
        match self {
            AlohaTask::TransferCube => "transfer_cube",
            AlohaTask::Insertion => "insertion",
        }
    }
    /// Object qpos values after the 16 robot ones (one or two free joints).
    pub fn object_qpos(self) -> usize {
        match self {
            AlohaTask::TransferCube => 7,
            AlohaTask::Insertion => 14,
        }
    }
    /// The objects' initial free-joint poses for `seed` (gym-aloha's `reset(seed)`).
    pub fn sample(self, seed: u32) -> Vec<f64> {
        match self {
            AlohaTask::TransferCube => sampling::sample_box_pose(seed).to_vec(),
            AlohaTask::Insertion => {
                let (peg, socket) = sampling::sample_insertion_pose(seed);
                peg.iter().chain(&socket).copied().collect()
            }
        }
    }
}
