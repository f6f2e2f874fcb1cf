//! gym-aloha's contact rewards (`TransferCubeTask.get_reward`, `InsertionTask.get_reward` of
//! `tasks/sim.py`): which geom pairs are in contact, each pair *ordered* as MuJoCo lists it
//! (`(geom1, geom2)`; the Python code looks up `("red_box", "table")`, never the reverse).
//!
//! Transfer cube: 1 right finger touches the cube, 2 ... and the cube is off the table, 3 the
//! left finger touches it, 4 ... off the table. Insertion: 1 both grippers touch their objects,
//! 2 ... both objects off the table, 3 peg touches the socket, both off the table, 4 the peg
//! touches the socket's pin.

use crate::error::Result;
use crate::physics::{Kind, Physics};
use crate::tasks::aloha::task::AlohaTask;

/// The reward's top value; success is reaching it (`env.py`: `is_success = reward == 4`).
pub const MAX_REWARD: u32 = 4;

const LEFT_FINGER: &str = "vx300s_left/10_left_gripper_finger";
const RIGHT_FINGER: &str = "vx300s_right/10_right_gripper_finger";
const SOCKET: [&str; 4] = ["socket-1", "socket-2", "socket-3", "socket-4"];

/// Geom ids the reward reads.
#[derive(Debug, Clone)]
pub struct RewardGeoms {
    task: AlohaTask,
    left_finger: usize,
    right_finger: usize,
    table: usize,
    /// Transfer cube: the cube; insertion: the peg.
    object: usize,
    /// Insertion: the socket's four walls and its pin.
    socket: [usize; 4],
    pin: usize,
}

impl RewardGeoms {
    pub fn find(physics: &Physics, task: AlohaTask) -> Result<Self> {
        let g = |name: &str| physics.id(Kind::Geom, name);
        let (object, socket, pin) = match task {
            AlohaTask::TransferCube => (g("red_box")?, [usize::MAX; 4], usize::MAX),
            AlohaTask::Insertion => (g("red_peg")?, [g(SOCKET[0])?, g(SOCKET[1])?, g(SOCKET[2])?, g(SOCKET[3])?], g("pin")?),
        };
        Ok(Self { task, left_finger: g(LEFT_FINGER)?, right_finger: g(RIGHT_FINGER)?, table: g("table")?, object, socket, pin })
    }

    /// The reward of the contacts in `physics` (as computed by the last `mj_step1`/`mj_forward`).
    pub fn reward(&self, physics: &Physics) -> u32 {
        let pairs: Vec<(usize, usize)> = physics.contacts().iter().map(|&(a, b, _)| (a, b)).collect();
        let has = |a: usize, b: usize| pairs.contains(&(a, b));
        let socket_with = |b: usize| self.socket.iter().any(|&s| has(s, b));
        match self.task {
            AlohaTask::TransferCube => {
                let touch_left = has(self.object, self.left_finger);
                let touch_right = has(self.object, self.right_finger);
                let touch_table = has(self.object, self.table);
                let mut reward = 0;
                if touch_right {
                    reward = 1;
                }
                if touch_right && !touch_table {
                    reward = 2;
                }
                if touch_left {
                    reward = 3;
                }
                if touch_left && !touch_table {
                    reward = 4;
                }
                reward
            }
            AlohaTask::Insertion => {
                let touch_right = has(self.object, self.right_finger);
                let touch_left = socket_with(self.left_finger);
                let peg_table = has(self.object, self.table);
                let socket_table = socket_with(self.table);
                let peg_socket = self.socket.iter().any(|&s| has(self.object, s));
                let pin = has(self.object, self.pin);
                let mut reward = 0;
                if touch_left && touch_right {
                    reward = 1;
                }
                if touch_left && touch_right && !peg_table && !socket_table {
                    reward = 2;
                }
                if peg_socket && !peg_table && !socket_table {
                    reward = 3;
                }
                if pin {
                    reward = 4;
                }
                reward
            }
        }
    }
}
