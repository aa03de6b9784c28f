//! Running figures of a push-grasp training run, from its action records: grasp
//! success over the last `window` grasps (docs/reference.md §12: the training curve of plot.py,
//! here divided by the grasps in the window, not damped by the step), push-then-grasp
//! success (grasps whose previous action was a push), ε, episodes and clears.

use std::collections::VecDeque;

/// One point of the learning curve, after each action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    pub action: u64,
    pub grasp_success: f64,
    pub push_then_grasp: f64,
    pub epsilon: f64,
}

#[derive(Debug, Clone)]
pub struct TrainStats {
    window: usize,
    pub actions: u64,
    /// Actions of prior actors (counted in `actions`, in nothing else).
    pub prior_actions: u64,
    pub grasps: u64,
    pub grasp_successes: u64,
    pub pushes: u64,
    pub episodes: u64,
    pub clears: u64,
    pub epsilon: f64,
    recent_grasps: VecDeque<bool>,
    recent_ptg: VecDeque<bool>,
    last_was_push: std::collections::BTreeMap<String, bool>,
    pub curve: Vec<CurvePoint>,
}

/// What the stats need of one action.
pub struct ActionSummary<'a> {
    pub actor: &'a str,
    pub grasp: bool,
    pub success: bool,
    pub reset: bool,
    pub cleared: bool,
    pub epsilon: f64,
    /// Taken by a prior actor: counted as an action, left out of every rate and of
    /// the curve, which follow the network's actors.
    pub prior: bool,
}

fn rate(v: &VecDeque<bool>) -> f64 {
    if v.is_empty() {
        0.0
    } else {
        v.iter().filter(|&&s| s).count() as f64 / v.len() as f64
    }
}

impl TrainStats {
    pub fn new(window: usize) -> Self {
        Self {
            window: window.max(1),
            actions: 0,
            prior_actions: 0,
            grasps: 0,
            grasp_successes: 0,
            pushes: 0,
            episodes: 0,
            clears: 0,
            epsilon: 0.0,
            recent_grasps: VecDeque::new(),
            recent_ptg: VecDeque::new(),
            last_was_push: Default::default(),
            curve: vec![],
        }
    }

    pub fn add(&mut self, a: &ActionSummary) {
        self.actions += 1;
        if a.prior {
            self.prior_actions += 1;
            return;
        }
        self.epsilon = a.epsilon;
        let after_push = self.last_was_push.get(a.actor).copied().unwrap_or(false);
        if a.grasp {
            self.grasps += 1;
            self.grasp_successes += a.success as u64;
            push_window(&mut self.recent_grasps, a.success, self.window);
            if after_push {
                push_window(&mut self.recent_ptg, a.success, self.window);
            }
        } else {
            self.pushes += 1;
        }
        self.last_was_push
            .insert(a.actor.to_string(), !a.grasp && !a.reset);
        if a.reset {
            self.episodes += 1;
            self.clears += a.cleared as u64;
        }
        self.curve.push(CurvePoint {
            action: self.actions - self.prior_actions,
            grasp_success: self.grasp_success(),
            push_then_grasp: self.push_then_grasp(),
            epsilon: a.epsilon,
        });
    }

    /// Success rate of the last `window` grasps.
    pub fn grasp_success(&self) -> f64 {
        rate(&self.recent_grasps)
    }

    /// Success rate of the last `window` grasps that followed a push.
    pub fn push_then_grasp(&self) -> f64 {
        rate(&self.recent_ptg)
    }

    pub fn grasps_in_window(&self) -> usize {
        self.recent_grasps.len()
    }
}

fn push_window(v: &mut VecDeque<bool>, x: bool, n: usize) {
    v.push_back(x);
    while v.len() > n {
        v.pop_front();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn a(actor: &str, grasp: bool, success: bool) -> ActionSummary<'_> {
        ActionSummary {
            actor,
            grasp,
            success,
            reset: false,
            cleared: false,
            epsilon: 0.5,
            prior: false,
        }
    }

    #[test]
    fn prior_actions_count_as_actions_and_in_no_rate() {
        let mut s = TrainStats::new(10);
        s.add(&a("x", true, true));
        s.add(&ActionSummary {
            prior: true,
            reset: true,
            ..a("prior-0", true, false)
        });
        assert_eq!((s.actions, s.prior_actions), (2, 1));
        assert_eq!((s.grasps, s.grasps_in_window(), s.episodes), (1, 1, 0));
        assert_eq!(s.grasp_success(), 1.0);
        assert_eq!(s.curve.len(), 1);
    }

    #[test]
    fn windows_and_push_then_grasp() {
        let mut s = TrainStats::new(2);
        s.add(&a("x", true, true));
        s.add(&a("x", true, false));
        s.add(&a("x", true, false));
        assert_eq!(s.grasp_success(), 0.0, "only the last two grasps count");
        s.add(&a("x", false, false));
        s.add(&a("y", true, false)); // another actor's grasp does not follow x's push
        s.add(&a("x", true, true));
        assert_eq!(s.push_then_grasp(), 1.0);
        assert_eq!(s.grasps, 5);
        assert_eq!(s.curve.len(), 6);
    }
}
