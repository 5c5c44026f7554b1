//! The true cost of a batch, from the labels that came back.
//!
//! The true cost is the [`CostModel`] applied to what the annotators did:
//!
//! * **each actor once per scene**: an actor returned through several requested regions of
//!   its scene (it straddles their border) is drawn once and costs once;
//! * `per_region` for every requested region, `per_scene` for every scene the batch opens;
//! * **an actor labeled by an earlier batch costs nothing again, and a scene opened by an
//!   earlier batch pays no `per_scene` again** ([`PriorLabels`], read from the ledger). The
//!   oracle still returns such an actor (it touches the region; the trainer needs it), but
//!   the labeling tool shows it pre-annotated from the earlier batch, so nobody draws it
//!   again. This is the selector's estimate rule too, so estimate and truth differ only by
//!   what the model missed or hallucinated. Pass [`PriorLabels::none`] to charge every
//!   returned actor (a contract that pays for re-drawing).
//!
//! Per region ([`RegionCost`], the ledger's `true_cost`): the cost of the actors **first
//! attributed** to it — each actor to the lowest-index requested region it came through —
//! plus `per_region`, plus `per_scene` on the scene's lowest-index region when the scene is
//! new. The regions' costs sum to the batch's.

use std::collections::{BTreeMap, HashSet};

use tessera_core::{ClassId, CostModel, LabelCount, RegionId};

use crate::ingest::Returned;
use crate::request::Request;

/// What earlier batches labeled: actors `(scene_id, track_id)` and opened scenes.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PriorLabels {
    /// Actors returned by earlier batches.
    pub actors: HashSet<(u64, u64)>,
    /// Scenes with a region in an earlier batch.
    pub opened: HashSet<u64>,
}

impl PriorLabels {
    /// Nothing labeled before.
    pub fn none() -> Self {
        Self::default()
    }
}

/// The true cost of one requested region.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegionCost {
    /// Scene.
    pub scene_id: u64,
    /// Region.
    pub region: RegionId,
    /// The selector's estimate.
    pub est_cost: f64,
    /// Cost of the actors first attributed to it, plus overheads.
    pub true_cost: f64,
    /// Actors first attributed to it and charged.
    pub actors: u32,
}

/// The true cost of a batch.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueCost {
    /// `cost_model.cost(&counts)`.
    pub total: f64,
    /// The selector's estimate, summed.
    pub estimated: f64,
    /// Charged actors by class, regions, newly opened scenes.
    pub counts: LabelCount,
    /// Distinct actors returned, (scene, track) once.
    pub returned_actors: u64,
    /// Of those, actors labeled by an earlier batch (not charged).
    pub relabeled_actors: u64,
    /// Per requested region, in request order (scene id, region index).
    pub regions: Vec<RegionCost>,
}

/// The true cost of `returned` for `request`. See the module docs.
pub fn true_cost(request: &Request, returned: &Returned, cm: &CostModel, prior: &PriorLabels) -> TrueCost {
    // Each actor's first (lowest-index) region: rows are in (scene, region, track) order.
    let mut first: BTreeMap<(u64, u64), (RegionId, ClassId)> = BTreeMap::new();
    for r in &returned.rows {
        let region = r.region.expect("validated returned labels name their region");
        first.entry((r.scene_id, r.track_id)).or_insert((region, r.class));
    }
    let mut attributed: BTreeMap<(u64, RegionId), (f64, u32)> = BTreeMap::new();
    let mut counts = LabelCount::default();
    let mut relabeled = 0;
    for (&(scene, track), &(region, class)) in &first {
        if prior.actors.contains(&(scene, track)) {
            relabeled += 1;
            continue;
        }
        counts.add_actor(class);
        let e = attributed.entry((scene, region)).or_default();
        e.0 += cm.actor_cost(class);
        e.1 += 1;
    }
    let mut regions = Vec::with_capacity(request.region_count());
    for s in &request.scenes {
        let new_scene = !prior.opened.contains(&s.scene_id);
        counts.scenes += u32::from(new_scene);
        for (k, q) in s.regions.iter().enumerate() {
            counts.regions += 1;
            let (actor_cost, actors) = attributed.get(&(s.scene_id, q.region)).copied().unwrap_or_default();
            let scene_cost = if k == 0 && new_scene { cm.per_scene } else { 0.0 };
            regions.push(RegionCost {
                scene_id: s.scene_id,
                region: q.region,
                est_cost: q.est_cost,
                true_cost: actor_cost + cm.per_region + scene_cost,
                actors,
            });
        }
    }
    TrueCost {
        total: cm.cost(&counts),
        estimated: regions.iter().map(|r| r.est_cost).sum(),
        counts,
        returned_actors: first.len() as u64,
        relabeled_actors: relabeled,
        regions,
    }
}
