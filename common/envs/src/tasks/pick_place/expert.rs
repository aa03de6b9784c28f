//! A scripted controller for the whole task, acting through the same 7-D actions as a
//! policy: it is the hybrid mode's grasp-and-lift controller (seed 001's manual
//! logic), the physics check (an expert that succeeds shows the task can be done by
//! friction grasps), and the source of demonstrations.

use super::layout::Tray;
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
    /// The wrist joint (Panda joint 7) and its range, radians: a jaw is symmetric under
    /// half turns, so the controller picks the turn that keeps the wrist in range.
    pub wrist: f64,
    pub wrist_range: [f64; 2],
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
/// A carry that has not come closer for this many steps, within this distance of its
/// slot, ends there.
const STALL_STEPS: u32 = 10;
const STALL_RADIUS: f64 = 0.03;
/// Closest the wrist may come to its limits when turning the jaw, radians.
const WRIST_MARGIN: f64 = 0.3;
/// Farther than this horizontally from the next object, a low hand rises first.
const CLEAR_RADIUS: f64 = 0.03;
/// Position and yaw tolerances for leaving a phase.
const REACHED: f64 = 0.006;
const ALIGNED: f64 = 0.05;
/// Largest position action while lifting and while carrying an object sideways
/// (slower, so that it does not slip out of the fingers).
const LIFT_ACTION: f32 = 0.5;
/// The first centimetres of a lift go slower still.
const LIFT_START: f64 = 0.03;
const LIFT_START_ACTION: f32 = 0.15;
const CARRY_ACTION: f32 = 0.15;
/// Carrying speeds up by this much action per control step, slows down in proportion to
/// the distance left (action per step-length), and never crawls below the minimum.
const CARRY_RAMP: f32 = 0.03;
const CARRY_BRAKE: f32 = 0.25;
const CARRY_MIN_ACTION: f32 = 0.05;
/// Control steps spent closing / opening.
const GRIP_STEPS: u32 = 8;
/// The quarter-turned jaw is taken only when it gains this much wall clearance, metres.
const WALL_PREFERENCE: f64 = 0.005;
/// Control steps the hand holds still, open, at the grasp height before closing.
const SETTLE_STEPS: u32 = 2;

/// The scripted controller's state.
#[derive(Debug, Clone)]
pub struct ScriptedController {
    pub phase: Phase,
    timer: u32,
    /// Object estimate frozen when the descent starts (the hand hides the object).
    locked: Option<ObjectEstimate>,
    /// While carrying: the nearest the hand came to the slot, and control steps since.
    closest: f64,
    stalled: u32,
}

impl Default for ScriptedController {
    fn default() -> Self {
        Self::new()
    }
}

/// The yaw of a hand frame's jaw axis.
/// The jaw angle for an object in `tray`: its estimated one, or the one a quarter turn
/// away (every pick-place object fits the open jaw both ways) when that keeps the open
/// fingers (reaching `reach` from the centre) farther from the tray's walls. A finger
/// lowered against a wall is wedged there by the wall's friction and stays open while
/// the other one shoves the object off-centre.
pub fn wall_safe_yaw(t: &ObjectEstimate, tray: &Tray, reach: f64) -> f64 {
    if !tray.contains_xy(t.centre.x, t.centre.y) {
        return t.jaw_yaw;
    }
    let clearance = |yaw: f64| {
        let (c, s) = (yaw.cos(), yaw.sin());
        [1.0, -1.0]
            .iter()
            .map(|side| {
                let x = t.centre.x + side * reach * c - tray.centre[0];
                let y = t.centre.y + side * reach * s - tray.centre[1];
                (tray.half[0] - x.abs()).min(tray.half[1] - y.abs())
            })
            .fold(f64::MAX, f64::min)
    };
    let turned = t.jaw_yaw + std::f64::consts::FRAC_PI_2;
    if clearance(turned) > clearance(t.jaw_yaw) + WALL_PREFERENCE {
        turned
    } else {
        t.jaw_yaw
    }
}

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

/// The yaw turn (`e`, or `e ± π`: the same jaw line) that leaves the wrist farthest
/// inside its range. With the hand pointing down, a turn by δ about the world's z axis
/// turns joint 7 by −δ.
fn wrist_safe_turn(v: &ExpertView, e: f64) -> f64 {
    use std::f64::consts::PI;
    let [lo, hi] = v.wrist_range;
    let margin = |d: f64| {
        let q = v.wrist - d;
        (q - lo).min(hi - q)
    };
    // The shortest turn unless it brings the wrist within WRIST_MARGIN of a limit.
    if margin(e) >= WRIST_MARGIN {
        return e;
    }
    [e, e - PI, e + PI]
        .into_iter()
        .max_by(|a, b| margin(*a).total_cmp(&margin(*b)))
        .unwrap_or(e)
}

impl ScriptedController {
    pub fn new() -> Self {
        Self {
            phase: Phase::Above,
            timer: 0,
            locked: None,
            closest: f64::INFINITY,
            stalled: 0,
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
            w.z += wrist_safe_turn(v, jaw_error(y, hand_yaw(&v.hand)));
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
                let hand = v.hand.translation.vector;
                if (above.xy() - hand.xy()).norm() > CLEAR_RADIUS && hand.z < carry_z - 0.02 {
                    // Low and elsewhere (just after a release): straight up first, so
                    // the open fingers do not sweep through what was just placed.
                    let up = Vector3::new(hand.x, hand.y, carry_z);
                    return Self::towards(v, up, None, OPEN);
                }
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
                if self.timer >= SETTLE_STEPS + GRIP_STEPS {
                    self.phase = Phase::Lift;
                }
                // Hold still with the fingers open first: a hand still moving when the
                // fingers close drags one finger and shoves the object off-centre.
                // The hand holds the grip height (a zero command drifts upwards while
                // the arm settles) and does not move sideways.
                let grip = if self.timer <= SETTLE_STEPS {
                    OPEN
                } else {
                    CLOSE
                };
                let hand = v.hand.translation.vector;
                let hold = Vector3::new(hand.x, hand.y, grip_z);
                let mut a = Self::towards(v, hold, Some(t.jaw_yaw), grip);
                a[..2].fill(0.0);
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
                    self.timer = 0;
                }
                // Gently off the floor first, then faster.
                let started = v.hand.translation.z - grip_z < LIFT_START;
                let max = if started {
                    LIFT_START_ACTION
                } else {
                    LIFT_ACTION
                };
                Self::slow(Self::towards(v, goal, None, CLOSE), max)
            }
            Phase::Carry => {
                let p = v.place_at.unwrap_or(t.centre);
                let goal = Vector3::new(p.x, p.y, carry_z);
                let left = (goal - v.hand.translation.vector).norm();
                if left + 0.001 < self.closest {
                    self.closest = left;
                    self.stalled = 0;
                } else {
                    self.stalled += 1;
                }
                // Reached, or as near as the arm gets (an arm at its limits stalls a
                // centimetre short of a far slot): put it down here.
                let stuck = self.stalled >= STALL_STEPS && left < STALL_RADIUS;
                if Self::reached(v, goal) || stuck {
                    self.phase = Phase::Lower;
                    self.timer = 0;
                }
                // Speed up and slow down gradually: a sudden start or stop shakes the
                // object loose from a friction grasp.
                self.timer += 1;
                let dist = (goal - v.hand.translation.vector).norm() / v.position_scale;
                let max = (CARRY_RAMP * self.timer as f32)
                    .min(CARRY_BRAKE * dist as f32)
                    .clamp(CARRY_MIN_ACTION, CARRY_ACTION);
                Self::slow(Self::towards(v, goal, None, CLOSE), max)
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn view(wrist: f64) -> ExpertView {
        ExpertView {
            hand: Isometry3::identity(),
            target: ObjectEstimate {
                centre: Vector3::zeros(),
                half_height: 0.02,
                jaw_yaw: 0.0,
                colour: [0, 0, 0],
            },
            pinched: false,
            opening: 0.08,
            place_at: None,
            floor: 0.0,
            position_scale: 0.03,
            rotation_scale: 0.2,
            wrist,
            wrist_range: [-2.8973, 2.8973],
        }
    }

    #[test]
    fn jaw_turns_keep_the_wrist_in_range() {
        // Mid-range: the short turn.
        assert_eq!(wrist_safe_turn(&view(0.0), 0.5), 0.5);
        // A turn of +0.5 rad about z moves joint 7 by −0.5: from −2.6 that passes the
        // −2.897 limit, so the same jaw line is reached the other way round (−π).
        let t = wrist_safe_turn(&view(-2.6), 0.5);
        assert!((t - (0.5 - PI)).abs() < 1e-12, "{t}");
        let q = -2.6 - t;
        assert!(
            q < 2.8973 - WRIST_MARGIN && q > -2.8973 + WRIST_MARGIN,
            "{q}"
        );
        // Near the upper limit a negative turn flips the other way.
        let t = wrist_safe_turn(&view(2.7), -0.4);
        assert!((t - (-0.4 + PI)).abs() < 1e-12, "{t}");
    }
}
