//! When a push-only action mask stops working: pushes that change nothing, counted
//! until the scene changes. After `sim.push-grasp.mask_push_only_patience` of them the
//! policy may grasp on the objects again ([`armada_nets::ActionMask::release_push_only`]),
//! for objects that no push makes graspable by the finger check.

use armada_core::wire::Primitive;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StuckPushes {
    patience: u32,
    count: u32,
}

impl StuckPushes {
    /// `patience` 0: never release.
    pub fn new(patience: u32) -> Self {
        Self { patience, count: 0 }
    }

    /// Whether the next action's mask should not be push-only.
    pub fn release(&self) -> bool {
        self.patience > 0 && self.count >= self.patience
    }

    /// After an action: a push without change counts, any change resets, a grasp
    /// without change keeps the count (grasps stay allowed until the scene changes).
    pub fn record(&mut self, primitive: Primitive, change: bool) {
        self.count = match (primitive, change) {
            (_, true) => 0,
            (Primitive::Push, false) => self.count + 1,
            (Primitive::Grasp, false) => self.count,
        };
    }

    /// A new run or episode.
    pub fn clear(&mut self) {
        self.count = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn releases_after_patience_until_the_scene_changes() {
        let mut s = StuckPushes::new(2);
        s.record(Primitive::Push, false);
        assert!(!s.release());
        s.record(Primitive::Push, false);
        assert!(s.release());
        s.record(Primitive::Grasp, false);
        assert!(
            s.release(),
            "a failed grasp without change keeps grasps allowed"
        );
        s.record(Primitive::Grasp, true);
        assert!(!s.release());
        s.record(Primitive::Push, false);
        s.record(Primitive::Push, false);
        s.clear();
        assert!(!s.release());
        let mut never = StuckPushes::new(0);
        (0..5).for_each(|_| never.record(Primitive::Push, false));
        assert!(!never.release());
    }
}
