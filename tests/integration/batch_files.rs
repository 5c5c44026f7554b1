//! A batch's files through the command line, as users hand them around: output paths in
//! every form, Parquet written by other tools in every common codec, and answers that leave
//! regions unaccounted for.

use std::path::{Path, PathBuf};
use std::process::Output;

use crate::util::{python, temp_dir, tessera, wait};

/// A small pool (40 scenes) scored into `dataset`, with a batch `b1` selected from it, every
/// command run from `dir` with bare output names (issue 15, item 9).
struct Pool {
    dir: PathBuf,
}

impl Pool {
    fn new(name: &str) -> Pool {
        let dir = temp_dir(name);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("sim.json"), r#"{"anchor_rows": 50, "anchor_cols": 50}"#).unwrap();
        let pool = Pool { dir };
        pool.ok(&["sim", "--scenes", "40", "--seed", "9", "--config", "sim.json", "--out", "pool"]);
        let svc = format!("bf{}{name}", std::process::id());
        let agg = pool
            .cmd(&[
                "aggregate",
                "--out",
                "dataset",
                "--service",
                &svc,
                "--expect",
                "40",
                "--idle-exit",
                "120",
            ])
            .spawn()
            .unwrap();
        let worker = pool
            .cmd(&[
                "worker",
                "sim",
                "--service",
                &svc,
                "--scenes",
                "40",
                "--seed",
                "9",
                "--config",
                "sim.json",
            ])
            .spawn()
            .unwrap();
        assert!(wait(worker, "worker").status.success());
        let o = wait(agg, "aggregator");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        pool.ok(&["select", "--data", "dataset", "--budget", "30", "--out", "batches", "--batch-id", "b1"]);
        pool
    }

    fn cmd(&self, args: &[&str]) -> std::process::Command {
        let mut c = tessera();
        c.current_dir(&self.dir)
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        c
    }

    fn run(&self, args: &[&str]) -> Output {
        self.cmd(args).output().unwrap()
    }

    /// Runs and asserts success; returns stderr.
    fn ok(&self, args: &[&str]) -> String {
        let o = self.run(args);
        let err = String::from_utf8_lossy(&o.stderr).into_owned();
        assert!(o.status.success(), "tessera {args:?}: {err}");
        err
    }

    fn path(&self, name: &str) -> String {
        self.dir.join(name).to_str().unwrap().to_owned()
    }

    fn oracle(&self, out: &str) -> String {
        self.ok(&[
            "oracle",
            "--batch",
            "batches/b1.parquet",
            "--truth",
            "pool/labels",
            "--data",
            "dataset",
            "--out",
            out,
        ])
    }

    fn ingest(&self, labels: &str, ledger: &str, extra: &[&str]) -> Output {
        let mut args = vec!["labels", "ingest", "--batch", "batches/b1.parquet", "--labels", labels];
        args.extend(["--ledger", ledger, "--data", "dataset"]);
        args.extend(extra);
        self.run(&args)
    }
}

/// The "recorded: true cost …" line of a successful ingest, without the ledger's path.
fn recorded(o: &Output) -> String {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let line = err.lines().find(|l| l.contains("recorded: true cost")).unwrap_or_else(|| panic!("{err}"));
    line.split(" -> ").next().unwrap().to_owned()
}

/// Issue 15, item 9: `tessera oracle --out bare.parquet` wrote the file, then failed syncing the
/// directory `""`. Every output path form works: bare, relative, absolute (the pool itself was
/// built with bare names for `sim`, `aggregate` and `select`).
#[test]
fn issue_15_9_every_output_path_form_works() {
    let pool = Pool::new("issue-15-9-paths");
    let absolute = pool.path("abs/returned.parquet");
    for out in ["bare.parquet", "rel/sub/returned.parquet", absolute.as_str()] {
        pool.oracle(out);
        let file = if Path::new(out).is_absolute() { PathBuf::from(out) } else { pool.dir.join(out) };
        assert!(file.is_file(), "{out} written");
    }
    let abs_batches = pool.path("abs-batches");
    for out in ["bare-batches", "rel/batches", abs_batches.as_str()] {
        pool.ok(&["select", "--data", "dataset", "--budget", "30", "--out", out, "--batch-id", "b1"]);
        let dir = if Path::new(out).is_absolute() { PathBuf::from(out) } else { pool.dir.join(out) };
        assert!(dir.join("b1.parquet").is_file() && dir.join("b1.summary.json").is_file(), "{out}");
    }
    let abs_ledger = pool.path("abs-ledger");
    let first = recorded(&pool.ingest("bare.parquet", "ledger", &[]));
    for ledger in ["rel/ledger", abs_ledger.as_str()] {
        assert_eq!(recorded(&pool.ingest("bare.parquet", ledger, &[])), first, "{ledger}");
    }
    std::fs::remove_dir_all(&pool.dir).unwrap();
}

/// Issue 15, item 6: snappy-compressed Parquet was refused ("Disabled feature at compile time:
/// snap"). Ground truth and returned labels rewritten by pyarrow (default snappy; gzip, lz4,
/// brotli, zstd), Polars (default zstd) and DuckDB (default snappy) are read, and give the same
/// answer and the same ledger as Tessera's own files.
#[test]
fn issue_15_6_parquet_from_pyarrow_polars_and_duckdb_reads_in_every_common_codec() {
    let pool = Pool::new("issue-15-6-codecs");
    let said = pool.oracle("returned.parquet");
    let empty_regions = said.split(" empty)").next().and_then(|s| s.rsplit('(').next()).unwrap();
    let any_empty = empty_regions.trim() != "0";
    let expected = recorded(&pool.ingest("returned.parquet", "ledger-tessera", &[]));
    let script = r#"
import sys, pathlib, pyarrow.parquet as pq, polars as pl, duckdb
src, out = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
table = pq.read_table(src)  # keeps the footer metadata (tessera.empty_regions)
pq.write_table(table, out / "pyarrow-default.parquet")
for codec in ["gzip", "lz4", "brotli", "zstd", "snappy"]:
    pq.write_table(table, out / f"pyarrow-{codec}.parquet", compression=codec)
    assert pq.ParquetFile(out / f"pyarrow-{codec}.parquet").metadata.row_group(0).column(0).compression.lower() == codec
pl.read_parquet(src).write_parquet(out / "polars-default.parquet")
duckdb.sql(f"COPY (SELECT * FROM read_parquet('{src}')) TO '{out / 'duckdb-default.parquet'}' (FORMAT parquet)")
empty = table.schema.metadata[b"tessera.empty_regions"].decode()
duckdb.sql(f"COPY (SELECT * FROM read_parquet('{src}')) TO '{out / 'duckdb-kv.parquet'}' (FORMAT parquet, KV_METADATA {{'tessera.empty_regions': '{empty}'}})")
truth, by_polars = pathlib.Path(sys.argv[3]), pathlib.Path(sys.argv[3] + "-polars")
truth.mkdir(parents=True, exist_ok=True)
by_polars.mkdir(parents=True, exist_ok=True)
for f in sorted(pathlib.Path(sys.argv[4]).rglob("*.parquet")):
    pq.write_table(pq.read_table(f), truth / f.name)
    pl.read_parquet(f).write_parquet(by_polars / f.name)
"#;
    let o = python()
        .current_dir(&pool.dir)
        .args(["-c", script, "returned.parquet", "rewritten", "truth-snappy", "pool/labels"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // pyarrow kept the file's empty-region declaration, and DuckDB writes it when asked; Polars
    // and a plain DuckDB COPY drop it, so their files need the caller's declaration.
    for name in
        ["pyarrow-default", "pyarrow-gzip", "pyarrow-lz4", "pyarrow-brotli", "pyarrow-zstd", "pyarrow-snappy"]
    {
        let got =
            recorded(&pool.ingest(&format!("rewritten/{name}.parquet"), &format!("ledger-{name}"), &[]));
        assert_eq!(got, expected, "{name}");
    }
    for name in ["polars-default", "duckdb-default"] {
        let labels = format!("rewritten/{name}.parquet");
        if any_empty {
            let refused = pool.ingest(&labels, &format!("ledger-{name}"), &[]);
            assert_eq!(
                refused.status.code(),
                Some(1),
                "{name}: {}",
                String::from_utf8_lossy(&refused.stderr)
            );
        }
        let got = recorded(&pool.ingest(&labels, &format!("ledger-{name}"), &["--unlisted-empty"]));
        assert_eq!(got, expected, "{name}");
    }
    // The ground truth, rewritten by pyarrow (snappy) or Polars (zstd, large_string and
    // large_list layouts), answers the batch as Tessera's own files do.
    for truth in ["truth-snappy", "truth-snappy-polars"] {
        let out = format!("from-{truth}.parquet");
        let args =
            ["oracle", "--batch", "batches/b1.parquet", "--truth", truth, "--data", "dataset", "--out", &out];
        assert_eq!(pool.ok(&args), said.replace("returned.parquet", &out), "{truth}");
        assert_eq!(recorded(&pool.ingest(&out, &format!("ledger-{truth}"), &[])), expected, "{truth}");
    }
    std::fs::remove_dir_all(&pool.dir).unwrap();
}

/// Issue 15, item 5, through the command line: an empty labels file used to lock every
/// requested region as labeled at cost 0. It is refused (exit 1, nothing recorded) unless the
/// caller declares the regions empty.
#[test]
fn issue_15_5_an_empty_labels_file_is_refused_unless_declared_empty() {
    let pool = Pool::new("issue-15-5-empty");
    std::fs::write(pool.dir.join("empty.jsonl"), "").unwrap();
    let o = pool.ingest("empty.jsonl", "ledger", &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("empty.jsonl") && err.contains("not declared empty"), "{err}");
    assert!(
        !pool.dir.join("ledger").exists()
            || tessera_testkit::files_under(&pool.dir.join("ledger")).is_empty()
    );
    let got = recorded(&pool.ingest("empty.jsonl", "ledger", &["--unlisted-empty"]));
    assert!(got.contains("true cost 0.00") && got.contains("0 actors returned"), "{got}");
    std::fs::remove_dir_all(&pool.dir).unwrap();
}
