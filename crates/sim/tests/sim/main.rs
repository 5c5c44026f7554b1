//! Integration tests of the scene simulator: statistics, determinism and validity.

mod determinism;
mod statistics;
mod validity;

use tessera_sim::{SimConfig, Simulator};

/// The default simulator with `seed`, optionally uninformative.
pub fn sim(seed: u64, informativeness: f64) -> Simulator {
    Simulator::new(SimConfig { informativeness, ..SimConfig::default() }, seed).expect("valid config")
}
