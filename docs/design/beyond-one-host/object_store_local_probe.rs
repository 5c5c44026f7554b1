// Scratch binary beside object_store_probe.rs (same dependencies). Run: object_store_local_probe DIR
//! object_store's LocalFileSystem: is PutMode::Create (put-if-absent) honoured, also under racing threads?
use std::sync::Arc;
use object_store::local::LocalFileSystem;
use object_store::path::Path;
use object_store::{ObjectStore, PutMode, PutOptions, PutPayload};

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let dir = std::env::args().nth(1).unwrap();
    std::fs::create_dir_all(&dir).unwrap();
    let s: Arc<dyn ObjectStore> = Arc::new(LocalFileSystem::new_with_prefix(&dir).unwrap());
    let create = PutOptions { mode: PutMode::Create, ..Default::default() };
    let p = Path::from("_delta_log/00000000000000000000.json");
    let a = s.put_opts(&p, PutPayload::from_static(b"a"), create.clone()).await;
    let b = s.put_opts(&p, PutPayload::from_static(b"b"), create.clone()).await;
    println!("first: {}, second: {}", a.is_ok(), match b { Ok(_) => "OK (NOT HONOURED)".into(), Err(e) => format!("Err: {e}") });
    let (keys, writers) = (200usize, 8usize);
    let mut hs = Vec::new();
    for w in 0..writers {
        let s = s.clone(); let create = create.clone();
        hs.push(tokio::spawn(async move {
            let mut won = vec![false; keys];
            for (k, slot) in won.iter_mut().enumerate() {
                let p = Path::from(format!("race/{k:020}.json"));
                *slot = s.put_opts(&p, PutPayload::from(format!("w{w}").into_bytes()), create.clone()).await.is_ok();
            }
            won
        }));
    }
    let mut wins = vec![0u32; keys];
    for h in hs { for (k, w) in h.await.unwrap().into_iter().enumerate() { wins[k] += w as u32; } }
    println!("{keys} keys x {writers} writers: keys with != 1 winner: {}", wins.iter().filter(|&&n| n != 1).count());
}
