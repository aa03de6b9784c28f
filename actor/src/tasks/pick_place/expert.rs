//! A scripted controller for the whole task, acting through the same 7-D actions as a
//! policy: it is the hybrid mode's grasp-and-lift controller (seed 001's manual
//! logic), the physics check (an expert that succeeds shows the task can be done by
//! friction grasps), and the source of demonstrations.

use super::perception::ObjectEstimate;
use nalgebra::{Isometry3, Vector3};

/// What the controller sees each control step.
#[derive(Debug, Clone, Copy)]
pub struct ExpertView {
    pub hand: Isometry3<f64>,
    pub target: ObjectEstimate,
    /// Both fingers touch the target.
    pub pinched: bool,
    pub opening: f32,
    /// Carry the object to this point (destination tray centre, floor height) and
    /// release it; `None`: lift and hold.
    pub place_at: Option<Vector3<f64>>,
    /// Lowest fingertip height allowed (above the tray floor).
    pub floor: f64,
    pub position_scale: f64,
    pub rotation_scale: f64,
}

/// The phases of one pick (and place).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Above,
    Descend,
    Close,
    Lift,
    Carry,
    Lower,
    Release,
    Retreat,
    Done,
}

/// Height above the object's top face of the approach point, metres.
const HOVER: f64 = 0.07;
/// Fingertips this far above the object's bottom when grasping, so that the fingers
/// hold nearly its whole height.
const GRIP_ABOVE_BOTTOM: f64 = 0.008;
/// Lift and carry height of the fingertips above the tray floor, metres.
const CARRY_HEIGHT: f64 = 0.16;
/// Position and yaw tolerances for leaving a phase.
const REACHED: f64 = 0.006;
const ALIGNED: f64 = 0.05;
/// Largest position action while lifting and while carrying an object sideways
/// (slower, so that it does not slip out of the fingers).
const LIFT_ACTION: f32 = 0.5;
const CARRY_ACTION: f32 = 0.1;
/// Control steps spent closing / opening.
const GRIP_STEPS: u32 = 8;

/// The scripted controller's state.
#[derive(Debug, Clone)]
pub struct ScriptedController {
    pub phase: Phase,
    timer: u32,
    /// Object estimate frozen when the descent starts (the hand hides the object).
    locked: Option<ObjectEstimate>,
}

impl Default for ScriptedController {
    fn default() -> Self {
        Self::new()
    }
}

/// The yaw of a hand frame's jaw axis.
fn hand_yaw(hand: &Isometry3<f64>) -> f64 {
    let x = hand.rotation * Vector3::x();
    x.y.atan2(x.x)
}

/// `a − b` wrapped into (−π/2, π/2]: a parallel jaw is symmetric under half turns.
fn jaw_error(a: f64, b: f64) -> f64 {
    let mut d = (a - b) % std::f64::consts::PI;
    if d > std::f64::consts::FRAC_PI_2 {
        d -= std::f64::consts::PI;
    } else if d <= -std::f64::consts::FRAC_PI_2 {
        d += std::f64::consts::PI;
    }
    d
}

impl ScriptedController {
    pub fn new() -> Self {
        Self {
            phase: Phase::Above,
            timer: 0,
            locked: None,
        }
    }

    /// Starts over for the next object.
    pub fn restart(&mut self) {
        *self = Self::new();
    }

    /// A proportional step towards `goal` and jaw yaw `yaw`, with the gripper command.
    fn towards(v: &ExpertView, goal: Vector3<f64>, yaw: Option<f64>, grip: f32) -> [f32; 7] {
        let d = (goal - v.hand.translation.vector) / v.position_scale;
        let mut a = [0f32; 7];
        for k in 0..3 {
            a[k] = d[k].clamp(-1.0, 1.0) as f32;
        }
        // Keep the hand pointing down: rotate its z axis back onto −z.
        let z = v.hand.rotation * Vector3::z();
        let tilt = z.cross(&Vector3::new(0.0, 0.0, -1.0));
        let mut w = tilt;
        if let Some(y) = yaw {
            w.z += jaw_error(y, hand_yaw(&v.hand));
        }
        for k in 0..3 {
            a[3 + k] = (w[k] / v.rotation_scale).clamp(-1.0, 1.0) as f32;
        }
        a[6] = grip;
        a
    }

    fn slow(mut a: [f32; 7], max: f32) -> [f32; 7] {
        for v in &mut a[..3] {
            *v = v.clamp(-max, max);
        }
        a
    }

    fn reached(v: &ExpertView, goal: Vector3<f64>) -> bool {
        (goal - v.hand.translation.vector).norm() < REACHED
    }

    /// The next action; `phase` says where the pick stands.
    pub fn act(&mut self, v: &ExpertView) -> [f32; 7] {
        const OPEN: f32 = 1.0;
        const CLOSE: f32 = -1.0;
        let t = self.locked.unwrap_or(v.target);
        let top = t.centre.z + t.half_height;
        let grip_z = (t.centre.z - t.half_height + GRIP_ABOVE_BOTTOM).max(v.floor);
        let above = Vector3::new(t.centre.x, t.centre.y, top + HOVER);
        let carry_z = v.floor + CARRY_HEIGHT;
        match self.phase {
            Phase::Above => {
                let aligned = jaw_error(t.jaw_yaw, hand_yaw(&v.hand)).abs() < ALIGNED;
                if Self::reached(v, above) && aligned {
                    self.phase = Phase::Descend;
                    self.locked = Some(v.target);
                }
                Self::towards(v, above, Some(t.jaw_yaw), OPEN)
            }
            Phase::Descend => {
                let goal = Vector3::new(t.centre.x, t.centre.y, grip_z);
                if Self::reached(v, goal) {
                    self.phase = Phase::Close;
                    self.timer = 0;
                }
                Self::towards(v, goal, Some(t.jaw_yaw), OPEN)
            }
            Phase::Close => {
                self.timer += 1;
                if self.timer >= GRIP_STEPS {
                    self.phase = Phase::Lift;
                }
                let mut a = Self::towards(v, v.hand.translation.vector, Some(t.jaw_yaw), CLOSE);
                a[..3].fill(0.0);
                a
            }
            Phase::Lift | Phase::Carry | Phase::Lower if !v.pinched => {
                // The object slipped out (or the grasp missed): open, back up, retry.
                self.phase = Phase::Retreat;
                Self::towards(v, v.hand.translation.vector, None, OPEN)
            }
            Phase::Lift => {
                let goal = Vector3::new(t.centre.x, t.centre.y, carry_z);
                if Self::reached(v, goal) {
                    self.phase = if v.place_at.is_some() {
                        Phase::Carry
                    } else {
                        Phase::Done
                    };
                }
                Self::slow(Self::towards(v, goal, None, CLOSE), LIFT_ACTION)
            }
            Phase::Carry => {
                let p = v.place_at.unwrap_or(t.centre);
                let goal = Vector3::new(p.x, p.y, carry_z);
                if Self::reached(v, goal) {
                    self.phase = Phase::Lower;
                }
                Self::slow(Self::towards(v, goal, None, CLOSE), CARRY_ACTION)
            }
            Phase::Lower => {
                let p = v.place_at.unwrap_or(t.centre);
                // Fingertips so that the object's bottom is just above the floor.
                let goal = Vector3::new(p.x, p.y, p.z + GRIP_ABOVE_BOTTOM + 0.01);
                if Self::reached(v, goal) {
                    self.phase = Phase::Release;
                    self.timer = 0;
                }
                Self::towards(v, goal, None, CLOSE)
            }
            Phase::Release => {
                self.timer += 1;
                if self.timer >= GRIP_STEPS {
                    self.phase = Phase::Retreat;
                }
                let mut a = Self::towards(v, v.hand.translation.vector, None, OPEN);
                a[..3].fill(0.0);
                a
            }
            Phase::Retreat => {
                let mut goal = v.hand.translation.vector;
                goal.z = carry_z;
                if Self::reached(v, goal) || v.hand.translation.z > carry_z - 0.01 {
                    self.phase = Phase::Done;
                }
                Self::towards(v, goal, None, OPEN)
            }
            Phase::Done => {
                let hold = if v.place_at.is_some() { OPEN } else { CLOSE };
                let mut a = Self::towards(v, v.hand.translation.vector, None, hold);
                a[..3].fill(0.0);
                a
            }
        }
    }
}
