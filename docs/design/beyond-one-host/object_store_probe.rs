// object_store 0.14 probe of an S3-compatible server (scratch binary; not part of the workspace).
// Cargo.toml [dependencies]: object_store = { version = "0.14", features = ["aws"] }, tokio = { version = "1", features = ["rt-multi-thread", "macros"] }, futures-util = "0.3", bytes = "1"
// Run: object_store_probe http://127.0.0.1:PORT BUCKET [COMMITS]   (COND=none: no with_conditional_put)
//! Probe of an S3-compatible server through object_store's S3 client.
//! Usage: p-os <endpoint> <bucket> [commits]
use std::time::Instant;

use object_store::aws::{AmazonS3Builder, S3ConditionalPut};
use object_store::path::Path;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload, UpdateVersion, WriteMultipart};

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    let endpoint = &args[1];
    let bucket = &args[2];
    let commits: usize = args.get(3).map(|s| s.parse().unwrap()).unwrap_or(50);
    let cond = std::env::var("COND").unwrap_or_else(|_| "etag".into());
    let mut b = AmazonS3Builder::new()
        .with_endpoint(endpoint)
        .with_bucket_name(bucket)
        .with_region("us-east-1")
        .with_access_key_id("test")
        .with_secret_access_key("testtest")
        .with_allow_http(true)
        .with_virtual_hosted_style_request(false);
    if cond == "etag" {
        b = b.with_conditional_put(S3ConditionalPut::ETagMatch);
    }
    let s = b.build().expect("build");
    let run = std::env::var("RUN").unwrap_or_else(|_| format!("{}", std::process::id()));
    let p = Path::from(format!("probe-{run}/_delta_log/00000000000000000000.json"));
    let create = PutOptions { mode: PutMode::Create, ..Default::default() };
    let r1 = s.put_opts(&p, PutPayload::from_static(b"first"), create.clone()).await;
    println!("put-if-absent #1: {:?}", r1.as_ref().map(|r| r.e_tag.clone()));
    let r2 = s.put_opts(&p, PutPayload::from_static(b"second"), create.clone()).await;
    println!("put-if-absent #2 (expect AlreadyExists): {}", match &r2 { Ok(_) => "OK (NOT HONOURED)".to_string(), Err(e) => format!("Err: {e}") });
    let got = s.get(&p).await.unwrap().bytes().await.unwrap();
    println!("content after #2: {:?}", String::from_utf8_lossy(&got));
    // If-Match
    if let Ok(r) = &r1 {
        let upd = |e: Option<String>| PutOptions { mode: PutMode::Update(UpdateVersion { e_tag: e, version: None }), ..Default::default() };
        let ok = s.put_opts(&p, PutPayload::from_static(b"third"), upd(r.e_tag.clone())).await;
        println!("if-match current etag: {}", match &ok { Ok(_) => "OK".to_string(), Err(e) => format!("Err: {e}") });
        let stale = s.put_opts(&p, PutPayload::from_static(b"fourth"), upd(r.e_tag.clone())).await;
        println!("if-match stale etag (expect Precondition): {}", match &stale { Ok(_) => "OK (NOT HONOURED)".to_string(), Err(e) => format!("Err: {e}") });
    }
    // multipart: 2 x 5 MiB + tail
    let mp = Path::from(format!("probe-{run}/big.bin"));
    let t = Instant::now();
    let up = s.put_multipart(&mp).await.expect("multipart start");
    let mut w = WriteMultipart::new_with_chunk_size(up, 5 * 1024 * 1024);
    let chunk = vec![7u8; 1024 * 1024];
    for _ in 0..11 { w.write(&chunk); }
    let mres = w.finish().await;
    let meta = s.head(&mp).await;
    println!("multipart 11 MiB: {:?} size={:?} in {:?}", mres.is_ok(), meta.map(|m| m.size), t.elapsed());
    // commit-like loop: N put-if-absent of small JSON files
    let mut times = Vec::with_capacity(commits);
    for i in 1..=commits {
        let cp = Path::from(format!("probe-{run}/_delta_log/{i:020}.json"));
        let t = Instant::now();
        s.put_opts(&cp, PutPayload::from(vec![b'x'; 600]), create.clone()).await.expect("commit put");
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!("put-if-absent of 600 B x{commits}: median {:.2} ms, p90 {:.2} ms", times[commits / 2], times[commits * 9 / 10]);
    // list
    let t = Instant::now();
    use futures_util::StreamExt;
    let n = s.list(Some(&Path::from(format!("probe-{run}/_delta_log")))).count().await;
    println!("list {n} objects in {:?}", t.elapsed());
}
