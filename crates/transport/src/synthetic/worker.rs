//! A synthetic worker: publishes a run of synthetic scenes (used by the example
//! `publish_synthetic` and by the multi-process tests, which re-execute themselves).

use std::time::Duration;

use super::{Preset, fill, meta, scene_id};
use crate::ScenePublisher;

/// Which scenes to publish.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Plan {
    /// Content seed.
    pub seed: u64,
    /// First scene index.
    pub first: u64,
    /// Scenes to publish.
    pub count: u64,
    /// Scene sizes.
    pub preset: Preset,
    /// Pause between scenes (0: as fast as the subscriber allows).
    pub pace: Duration,
}

/// What a run did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Scenes sent and delivered.
    pub sent: u64,
    /// Total time the sends waited (for a subscriber or for buffer space).
    pub waited: Duration,
    /// Longest single wait.
    pub max_wait: Duration,
}

/// Publishes the scenes of `plan`; stops at the first failure.
pub fn run(
    publisher: &ScenePublisher,
    plan: &Plan,
) -> Result<Summary, Box<dyn std::error::Error + Send + Sync>> {
    let worker = publisher.worker_id();
    let mut summary = Summary::default();
    for index in plan.first..plan.first + plan.count {
        let m = meta(plan.seed, worker, index);
        let mut loaned = publisher.loan(&m, plan.preset.dims(index))?;
        fill(&mut loaned.encoder(), plan.seed, scene_id(worker, index))?;
        let report = loaned.finish().send()?;
        summary.sent += 1;
        summary.waited += report.waited;
        summary.max_wait = summary.max_wait.max(report.waited);
        if !plan.pace.is_zero() {
            std::thread::sleep(plan.pace);
        }
    }
    Ok(summary)
}
