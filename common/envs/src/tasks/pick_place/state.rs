//! The 26-dimensional state vector of the pick-place observation (seed 001 §II).
//!
//! | index | content |
//! |---|---|
//! | 0–6 | joint angles, rad |
//! | 7–13 | joint speeds, rad/s |
//! | 14–16 | hand (fingertip centre) position, m |
//! | 17–19 | target object position (from perception by default), m |
//! | 20–22 | object − hand, m |
//! | 23–24 | finger openings (each finger's inner face from the hand centre), m |
//! | 25 | stage (0 approach, 1 descent, 2 grasp, 3 lift, 4 success) |

use nalgebra::Vector3;

/// Length of the state vector.
pub const STATE_DIM: usize = 26;
/// Length of the action vector: position change (3), rotation change (3), gripper (1).
pub const ACTION_DIM: usize = 7;

/// Offsets of the fields in the state vector.
pub mod index {
    pub const JOINTS: usize = 0;
    pub const JOINT_SPEEDS: usize = 7;
    pub const HAND: usize = 14;
    pub const OBJECT: usize = 17;
    pub const OBJECT_MINUS_HAND: usize = 20;
    pub const FINGERS: usize = 23;
    pub const STAGE: usize = 25;
}

/// Everything the state vector is made of.
pub struct StateParts<'a> {
    pub q: &'a [f64; 7],
    pub qd: &'a [f64; 7],
    pub hand: Vector3<f64>,
    pub object: Vector3<f64>,
    pub fingers: [f32; 2],
    pub stage: u8,
}

/// Packs the parts in the documented layout.
pub fn pack(p: &StateParts) -> [f32; STATE_DIM] {
    let mut s = [0f32; STATE_DIM];
    for i in 0..7 {
        s[index::JOINTS + i] = p.q[i] as f32;
        s[index::JOINT_SPEEDS + i] = p.qd[i] as f32;
    }
    let d = p.object - p.hand;
    for k in 0..3 {
        s[index::HAND + k] = p.hand[k] as f32;
        s[index::OBJECT + k] = p.object[k] as f32;
        s[index::OBJECT_MINUS_HAND + k] = d[k] as f32;
    }
    s[index::FINGERS] = p.fingers[0];
    s[index::FINGERS + 1] = p.fingers[1];
    s[index::STAGE] = p.stage as f32;
    s
}
