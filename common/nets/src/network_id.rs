//! Which network a checkpoint or a weight broadcast holds. Each network's name is
//! written and parsed only here; checkpoints (`meta.network`) and weight broadcasts
//! carry it, and learners, actors and `armada eval` compare typed ids.

use armada_core::Task;
use armada_core::config::{ExtractorKind, NetPreset};

/// A network of one task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NetworkId {
    /// The push-grasp Q-networks of a preset (`net.push-grasp.preset`).
    PushGrasp(NetPreset),
    /// The pick-place SAC networks with an image extractor
    /// (`net.pick-place.extractor`).
    PickPlace(ExtractorKind),
}

impl NetworkId {
    /// Every network.
    pub const ALL: [NetworkId; 5] = [
        NetworkId::PushGrasp(NetPreset::Reference),
        NetworkId::PushGrasp(NetPreset::Compact),
        NetworkId::PushGrasp(NetPreset::Tiny),
        NetworkId::PickPlace(ExtractorKind::Compact),
        NetworkId::PickPlace(ExtractorKind::NatureCnn),
    ];

    /// The task the network acts in.
    pub fn task(&self) -> Task {
        match self {
            NetworkId::PushGrasp(_) => Task::PushGrasp,
            NetworkId::PickPlace(_) => Task::PickPlace,
        }
    }

    /// The name checkpoints and broadcasts carry.
    pub fn name(&self) -> &'static str {
        match self {
            NetworkId::PushGrasp(NetPreset::Reference) => "reference",
            NetworkId::PushGrasp(NetPreset::Compact) => "compact",
            NetworkId::PushGrasp(NetPreset::Tiny) => "tiny",
            NetworkId::PickPlace(ExtractorKind::Compact) => "sac-compact",
            NetworkId::PickPlace(ExtractorKind::NatureCnn) => "sac-naturecnn",
        }
    }

    /// The network `name` stands for in `task`; None for a name no network has.
    pub fn parse(task: Task, name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|id| id.task() == task && id.name() == name)
    }
}

impl std::fmt::Display for NetworkId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} / {}", self.task().as_str(), self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_name_is_unique_and_parses_back_in_its_task_only() {
        for id in NetworkId::ALL {
            assert_eq!(NetworkId::parse(id.task(), id.name()), Some(id));
            let other = match id.task() {
                Task::PushGrasp => Task::PickPlace,
                Task::PickPlace => Task::PushGrasp,
            };
            assert_eq!(NetworkId::parse(other, id.name()), None);
        }
        let mut names: Vec<_> = NetworkId::ALL.iter().map(|i| i.name()).collect();
        names.sort();
        names.dedup();
        assert_eq!(names.len(), NetworkId::ALL.len());
        assert_eq!(NetworkId::parse(Task::PushGrasp, "Compact"), None);
    }
}
