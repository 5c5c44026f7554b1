//! Issue 15, item 12: a shutdown while the disk is full reports every accepted scene that
//! was not committed — the writer's queue and the commit waiting for space included — and
//! the status line counts them meanwhile. Its own test binary: giving up the wait for space
//! is process-wide.

mod common;

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use common::{RawPublisher, WATCHDOG, capture_logs, message, temp_dir, unique_config};
use tessera_aggregate::{AggregateConfig, AggregateError, Dataset, DatasetConfig, Status};
use tessera_core::CostModel;
use tessera_core::geometry::GridShape;
use tessera_store::layout::Partition;

#[test]
fn issue_15_12_a_full_disk_at_shutdown_counts_the_writer_backlog_as_not_committed() {
    assert!(Path::new("/dev/full").exists(), "this test needs /dev/full (Linux)");
    const SCENES: u64 = 40;
    capture_logs();
    let (transport, out) = (unique_config(), temp_dir("backlog"));
    let mut dataset = DatasetConfig::new(&out);
    dataset.roll_scenes = 8; // the first commit starts after 8 scenes, and waits for space
    let config = AggregateConfig {
        transport: transport.clone(),
        dataset,
        grid: GridShape::PAPER,
        cost: CostModel::PAPER,
        expect: None,
        idle_exit: Some(WATCHDOG),
    };
    let seen: Arc<Mutex<Option<Status>>> = Arc::default();
    let agg = {
        let seen = Arc::clone(&seen);
        std::thread::spawn(move || tessera_aggregate::run(config, &mut |s| *seen.lock().unwrap() = Some(*s)))
    };
    let wait_for = |what: &str, ok: &dyn Fn(&Status) -> bool| {
        let start = Instant::now();
        loop {
            if let Some(s) = *seen.lock().unwrap()
                && ok(&s)
            {
                return s;
            }
            assert!(start.elapsed() < WATCHDOG, "watchdog: {what}: {:?}", seen.lock().unwrap());
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    // The first status line comes after the dataset is open (which removes in-progress
    // files): now the regions file of the first commit can be made a full disk.
    wait_for("the service to start", &|_| true);
    let first = message(0, 61, 0);
    let partition = Partition::of("sim-v1", first.header.timestamp_us);
    let dir = out.join("regions").join(partition.dir());
    std::fs::create_dir_all(&dir).unwrap();
    std::os::unix::fs::symlink("/dev/full", dir.join(".inprogress-c00000000.parquet.tmp")).unwrap();
    let p = RawPublisher::open(&transport);
    for i in 0..SCENES {
        let m = message(i, 61, i);
        assert_eq!(m.header.timestamp_us / 86_400_000_000, first.header.timestamp_us / 86_400_000_000);
        p.send_message(&m);
    }
    let status = wait_for("every scene accepted, the commit waiting for space", &|s| {
        s.accepted == SCENES && s.scoring == 0 && s.waiting_for_space
    });
    assert_eq!(status.committed, 0);
    assert_eq!(status.pending, SCENES, "the status line counts the writer's backlog: {status:?}");
    tessera_store::space::give_up_waiting(); // what SIGTERM does
    match agg.join().unwrap() {
        Err(AggregateError::Uncommitted { pending, source }) => {
            assert_eq!(pending, SCENES, "every delivered scene is reported as not committed ({source})");
        }
        other => panic!("expected Uncommitted, got {other:?}"),
    }
    let (ds, rec) = Dataset::open(DatasetConfig::new(&out)).unwrap();
    assert_eq!((rec.commits, ds.committed_scenes()), (0, 0), "nothing committed, all can be re-sent");
    drop(ds);
    std::fs::remove_dir_all(&out).unwrap();
}
