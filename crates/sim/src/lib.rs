//! Tessera's **scene simulator**: simulated driving scenes, their ground truth, and the
//! simulated outputs of a perception-and-prediction (P&P) model, so that Tessera can be run
//! end to end without a fleet, a labelled dataset or a GPU.
//!
//! Nothing here is a trained model. Every number is drawn from hand-written distributions
//! chosen to reproduce the *statistics that make fine-grained selection matter* in Segal et
//! al., "Just Label What You Need": heavy-tailed actor counts (empty roads to parking lots
//! with 100+ parked cars), a long tail of behaviours (mostly stationary, rare U-turns), and
//! model uncertainty that concentrates where the paper's model is uncertain.
//!
//! # Design
//!
//! * **A pure function of `(config, seed, index)`.** [`Simulator::scene`] derives every random
//!   stream it uses from the seed and the scene index (log-level streams from the seed and the
//!   log index) with SplitMix64 hashing into xoshiro256++ (`rng`). Scenes can therefore be
//!   generated in any order, by any number of worker processes (`tessera worker sim --first K
//!   --scenes N`), and give the same bytes as one sequential run. [`Simulator::scenes`]
//!   streams a range in constant memory.
//! * **Logs.** Scene `i` belongs to log `i / scenes_per_log`. A log shares a traffic density
//!   and an appearance vector, its layout follows a persistent Markov chain (every scene's
//!   marginal is the configured layout share), and its scenes are 0.5–1 s apart. Actors are
//!   drawn independently per scene (no tracking across scenes).
//! * **Ground truth** (`scene`, `streets`, `behaviour`). Each scene is one of four
//!   [`SimLayout`]s built from axis-aligned streets, junctions and a parking lot, with pools of
//!   non-overlapping slots (kerbside, lot, lanes, stop lines). The actor count is Poisson with
//!   a log-normal (log × scene) density, so 100,000 scenes hold ≈ 2 million actors. Each
//!   [`SimActor`] has a class, box, action, speed, future trajectory, occlusion (angular
//!   shadowing by nearer actors plus static occluders) and LiDAR points (∝ 1/distance², ×
//!   visibility).
//! * **Simulated model outputs** (`detector`, `anchors`, `embedding`). The detector's
//!   confidence follows the LiDAR points; actors below the threshold are missed, and false
//!   positives are scattered over the extent. Mixture-weight entropy follows behavioural
//!   ambiguity (parked ≈ one-hot, U-turns ≈ uniform). The dense anchor map is **rendered on
//!   demand** into the caller's buffer ([`SimScene::fill_anchor_map`]) from a compact blob
//!   list, never stored, so 100k scenes are cheap and a worker can write straight into shared
//!   memory.
//! * **Informativeness.** [`SimConfig::informativeness`] = 1 makes the model's uncertainty
//!   track true difficulty; 0 draws it from the pool's marginal, independently of the actor,
//!   with the same level, so tests can show that selection quality depends on it. Ground
//!   truth does not depend on it (separate random streams), so the two settings are paired.
//! * **Simulator-only metadata** — [`SimDetection::matched_track`], [`SimActor::difficulty`],
//!   [`SimActor::context`] — is for tests and evaluation; a real inference worker has none of
//!   it.
//!
//! Determinism: the generator core is integer arithmetic and exact conversions; the
//! distributions use `std`'s `ln`/`exp`/`sin`/`cos`, which are identical for one binary on one
//! machine (and may differ in the last ulp across platforms' maths libraries).
//!
//! ```
//! use tessera_sim::{SimConfig, Simulator};
//!
//! let sim = Simulator::new(SimConfig::default(), 7).unwrap();
//! let scene = sim.scene(42);
//! let mut map = vec![0.0f32; sim.anchor_map_len()];
//! scene.fill_anchor_map(&mut map).unwrap();
//! assert!(map.iter().all(|p| (0.0..=1.0).contains(p)));
//! assert_eq!(sim.scenes(40..43).nth(2).unwrap(), scene);
//! ```

mod actor;
mod anchors;
mod behaviour;
mod class;
mod config;
mod detector;
mod embedding;
mod export;
mod map;
mod message;
mod rng;
mod scene;
mod simulator;
mod streets;
mod track;

pub use actor::{SimActor, SimDifficulty};
pub use anchors::AnchorMapError;
pub use class::SimClass;
pub use config::{ActionShares, LayoutShares, SimConfig, SimConfigError, TRACK_IDS_PER_SCENE};
pub use detector::{SimDetection, SimOutputs};
pub use export::{ExportError, ExportOptions, ExportSummary, encode_scene, export, label_rows};
pub use message::{SIM_MODEL_VERSION, SimMessageError};
pub use rng::SimRng;
pub use scene::{SimCounts, SimScene};
pub use simulator::Simulator;
pub use streets::{SimContext, SimLayout};
pub use track::{PAST_STEP_S, PAST_STEPS, SimArea, SimMap, SimStreet};
