//! Scenes are a pure function of (config, seed, index).

use tessera_sim::SimScene;

use crate::sim;

fn map_bits(s: &SimScene) -> Vec<u32> {
    s.anchor_map().iter().map(|p| p.to_bits()).collect()
}

#[test]
fn one_seed_gives_identical_scenes_and_anchor_maps() {
    let (a, b) = (sim(21, 1.0), sim(21, 1.0));
    for i in [0u64, 1, 24, 25, 999, 123_456_789] {
        let (sa, sb) = (a.scene(i), b.scene(i));
        assert_eq!(sa, sb, "scene {i}");
        assert_eq!(map_bits(&sa), map_bits(&sb), "anchor map of scene {i}");
        // Serialised form too (every public field).
        assert_eq!(serde_json::to_string(&sa).unwrap(), serde_json::to_string(&sb).unwrap());
    }
}

#[test]
fn random_access_equals_streaming_and_sharding() {
    let sim = sim(22, 0.5);
    let all: Vec<SimScene> = sim.scenes(0..60).collect();
    for (i, s) in all.iter().enumerate() {
        assert_eq!(s.scene_id.0, i as u64);
    }
    // Random access, in reverse order.
    for i in (0..60).rev().step_by(7) {
        assert_eq!(sim.scene(i), all[i as usize]);
    }
    // Two "workers" generating 0..37 and 37..60 give the same scenes as one run.
    let sharded: Vec<SimScene> = sim.scenes(0..37).chain(crate::sim(22, 0.5).scenes(37..60)).collect();
    assert_eq!(sharded, all);
    assert_eq!(map_bits(&sharded[41]), map_bits(&all[41]));
}

#[test]
fn different_seeds_differ() {
    let (a, b) = (sim(23, 1.0), sim(24, 1.0));
    let differing = (0..20).filter(|&i| a.scene(i).actors != b.scene(i).actors).count();
    assert!(differing >= 18, "only {differing} of 20 scenes differ");
    assert_ne!(map_bits(&a.scene(3)), map_bits(&b.scene(3)));
    // Neighbouring scenes differ too.
    assert_ne!(a.scene(5).actors, a.scene(6).actors);
}

#[test]
fn logs_group_consecutive_scenes_in_time() {
    let sim = sim(25, 1.0);
    let spl = sim.config().scenes_per_log as u64;
    let scenes: Vec<SimScene> = sim.scenes(0..3 * spl).collect();
    for w in scenes.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        let gap = b.timestamp_us - a.timestamp_us;
        if a.log_id == b.log_id {
            assert_eq!(b.index_in_log, a.index_in_log + 1);
            assert!((500_000..=1_000_000).contains(&gap), "gap {gap} µs within a log");
        } else {
            assert_eq!(b.log_id.0, a.log_id.0 + 1);
            assert_eq!(b.index_in_log, 0);
            assert!(gap > 10_000_000, "logs {gap} µs apart");
        }
        assert_eq!(sim.layout_of(a.scene_id.0), a.layout);
        assert_eq!(sim.log_of(a.scene_id.0), a.log_id);
    }
    assert_eq!(scenes[0].timestamp_us, sim.config().epoch_us);
}
