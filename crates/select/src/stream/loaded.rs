//! The scenes whose data the exact walk runs on: those kept from pass 1 ([`Keep`]: the best
//! ranked, which the walk opens first), and any others it opens, loaded in further passes over
//! just their groups ([`Loaded::extend`]).

use std::cmp::Ordering;
use std::collections::{BTreeSet, HashMap};

use super::groups::{Read, load_group};
use super::{Form, Walker};
use crate::config::Criterion;
use crate::error::StreamError;
use crate::pool::Pool;
use crate::strategies::{Fine, SelectContext, Selection};

/// Bytes of scene data pass 1 keeps for the walk (scores and detections of the best ranked
/// scenes); beyond them the walk's scenes are read again.
pub(super) const KEEP_BYTES: usize = 64 << 20;

/// The walks' rank order: key descending, then scene ascending.
fn rank(a: &(f64, u32), b: &(f64, u32)) -> Ordering {
    b.0.total_cmp(&a.0).then(a.1.cmp(&b.1))
}

/// Pass 1's choice of scenes to keep: the `cap` best ranked seen so far, with their data
/// (at most 1.25 `cap` held between compactions).
pub(super) struct Keep {
    cap: usize,
    criterion: Option<Criterion>,
    /// The best `cap` (key, scene) so far (unordered).
    top: Vec<(f64, u32)>,
    /// Kept scene data: a pool and the pool scene of each of its scenes, with its rank key.
    parts: Vec<(Pool, Vec<(f64, u32)>)>,
    held: usize,
}

impl Keep {
    /// Room for about `bytes` of `like`'s scenes ([`KEEP_BYTES`]); nothing for the random
    /// walks (their order is not a rank of the data).
    pub fn new(like: &Pool, criterion: Option<Criterion>, form: Form, bytes: usize) -> Self {
        // Scores, detections, scene columns and index entries (~16 detections a scene).
        let per_scene = like.hw() * 4 + 512;
        let cap = if matches!(form, Form::Random(_)) { 0 } else { bytes / per_scene };
        Self { cap, criterion, top: Vec::new(), parts: Vec::new(), held: 0 }
    }

    /// Offers a group's eligible scenes `local` (indices into `pool`, the group's) with their
    /// rank keys `ranks` (same order; empty for the random walks).
    pub fn offer(&mut self, pool: &Pool, local: &[usize], ranks: &[(f64, u32)]) {
        if self.cap == 0 || ranks.is_empty() {
            return;
        }
        self.top.extend_from_slice(ranks);
        if self.top.len() > self.cap {
            self.top.select_nth_unstable_by(self.cap - 1, rank);
            self.top.truncate(self.cap);
        }
        let worst = *self.top.iter().max_by(|a, b| rank(a, b)).expect("not empty");
        let admitted: Vec<usize> = (0..local.len()).filter(|&j| rank(&ranks[j], &worst).is_le()).collect();
        if admitted.is_empty() {
            return;
        }
        let part = Pool::gather(pool, self.criterion, admitted.iter().map(|&j| (pool, local[j])));
        self.held += admitted.len();
        self.parts.push((part, admitted.iter().map(|&j| ranks[j]).collect()));
        if self.held > self.cap + self.cap / 4 {
            self.compact(worst);
        }
    }

    /// Drops the kept scenes that fell below `worst`.
    fn compact(&mut self, worst: (f64, u32)) {
        let criterion = self.criterion;
        self.held = 0;
        for (pool, ranks) in &mut self.parts {
            let stay: Vec<usize> = (0..ranks.len()).filter(|&i| rank(&ranks[i], &worst).is_le()).collect();
            if stay.len() < ranks.len() {
                let kept = Pool::gather(pool, criterion, stay.iter().map(|&i| (&*pool, i)));
                *pool = kept;
                *ranks = stay.iter().map(|&i| ranks[i]).collect();
            }
            self.held += ranks.len();
        }
        self.parts.retain(|(_, r)| !r.is_empty());
    }

    /// The kept scenes as the walk's first loaded pool.
    pub fn into_loaded(self, like: &Pool) -> Loaded {
        let parts: Vec<(Pool, Vec<u32>)> =
            self.parts.into_iter().map(|(p, r)| (p, r.into_iter().map(|(_, s)| s).collect())).collect();
        Loaded::join(like, self.criterion, &parts)
    }
}

/// The scenes loaded for the exact walk: one pool, and each pool scene's index in it.
pub(super) struct Loaded {
    pub pool: Pool,
    pub local: HashMap<u32, u32>,
}

impl Loaded {
    /// One pool of `parts` (a pool and the pool scene of each of its scenes), by scene id.
    fn join(like: &Pool, criterion: Option<Criterion>, parts: &[(Pool, Vec<u32>)]) -> Self {
        let mut order: Vec<(u32, usize, usize)> = parts
            .iter()
            .enumerate()
            .flat_map(|(p, (_, m))| m.iter().enumerate().map(move |(i, &s)| (s, p, i)))
            .collect();
        order.sort_unstable();
        let pool = Pool::gather(like, criterion, order.iter().map(|&(_, p, i)| (&parts[p].0, i)));
        let local = order.iter().enumerate().map(|(k, &(s, _, _))| (s, k as u32)).collect();
        Self { pool, local }
    }

    /// These scenes and `more`: a pass over just the groups holding those not loaded yet.
    pub fn extend(self, w: &Walker<'_>, more: &BTreeSet<u32>, read: &mut Read) -> Result<Self, StreamError> {
        let mut globals = vec![0; self.local.len()];
        for (&s, &i) in &self.local {
            globals[i as usize] = s;
        }
        let mut parts = vec![(self.pool, globals)];
        for g in w.groups {
            let members: Vec<u32> = g
                .members
                .iter()
                .copied()
                .filter(|s| more.contains(s) && !self.local.contains_key(s))
                .collect();
            if !members.is_empty() {
                parts.push((load_group(w.table, g, &members, w.criterion, w.ledger, read)?, members));
            }
        }
        Ok(Self::join(&w.table.pool, w.criterion, &parts))
    }

    fn to_local(&self, s: u32) -> u32 {
        self.local[&s]
    }

    /// A walk's selection with its scenes renumbered into the loaded pool.
    pub fn localise(&self, mut sel: Selection) -> Selection {
        for p in &mut sel.picks {
            p.scene = self.to_local(p.scene);
        }
        sel
    }

    /// The chunk walk's fill phase on the loaded pool.
    pub fn fill(&self, fine: &Fine, ctx: &SelectContext, w: crate::strategies::fine::Walked) -> Selection {
        let crate::strategies::fine::Walked { sel, spend, states, opened } = w;
        let w = crate::strategies::fine::Walked {
            sel: self.localise(sel),
            spend,
            states: states.into_iter().map(|(s, st)| (self.to_local(s), st)).collect(),
            opened: opened.into_iter().map(|s| self.to_local(s)).collect(),
        };
        let scores = self.pool.scores.as_deref().expect("loaded with scores");
        fine.fill(&self.pool, ctx, scores, w)
    }
}
