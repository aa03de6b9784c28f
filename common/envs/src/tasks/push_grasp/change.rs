//! Change detection between consecutive depth heightmaps (docs/reference.md §5).

use armada_core::config::PushGraspSimConfig;

/// Cells whose height changed by more than `change_min_m` and at most `change_max_m`,
/// comparing raw heightmaps (NaN for empty cells counts as no change).
pub fn changed_cells(prev: &[f32], next: &[f32], cfg: &PushGraspSimConfig) -> usize {
    let (lo, hi) = (cfg.change_min_m as f32, cfg.change_max_m as f32);
    prev.iter()
        .zip(next)
        .filter(|(a, b)| {
            let d = (*a - *b).abs();
            d.is_finite() && d >= lo && d <= hi
        })
        .count()
}

/// docs/reference.md §5: the scene changed when more than `change_min_cells` cells changed.
pub fn scene_changed(prev: &[f32], next: &[f32], cfg: &PushGraspSimConfig) -> bool {
    changed_cells(prev, next, cfg) > cfg.change_min_cells
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_as_reference() {
        let cfg = PushGraspSimConfig::default();
        let prev = vec![0.0f32; 1000];
        let mut next = prev.clone();
        for v in next.iter_mut().take(301) {
            *v = 0.02;
        }
        assert!(scene_changed(&prev, &next, &cfg));
        next[0] = 0.0;
        assert!(
            !scene_changed(&prev, &next, &cfg),
            "exactly 300 is not more than 300"
        );
        let tiny: Vec<f32> = vec![0.005; 1000];
        assert_eq!(changed_cells(&prev, &tiny, &cfg), 0, "below 1 cm is noise");
        let huge: Vec<f32> = vec![0.5; 1000];
        assert_eq!(changed_cells(&prev, &huge, &cfg), 0, "above 30 cm is noise");
        let nan = vec![f32::NAN; 1000];
        assert_eq!(changed_cells(&prev, &nan, &cfg), 0);
    }
}
