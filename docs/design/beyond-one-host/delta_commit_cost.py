"""Per-commit cost of appending one small file to a Delta table through delta-rs (Python `deltalake`).

Three paths, each N commits, on a local directory or an S3 URI:
  write   : write_deltalake(mode="append")       -- delta-rs writes the Parquet file and commits
  commit  : create_write_transaction([AddAction]) -- a file written elsewhere (as Tessera's own
            writer would), delta-rs only commits the add + a txn action
  hand    : the JSON commit alone, written with put-if-absent (no delta library; local only)
Usage: delta_commit_cost.py URI N [endpoint]
"""
import json, os, sys, time, uuid
import pyarrow as pa, pyarrow.parquet as pq
from deltalake import DeltaTable, write_deltalake
from deltalake.transaction import AddAction, CommitProperties, Transaction

uri, n = sys.argv[1], int(sys.argv[2])
opts = None
if uri.startswith("s3://"):
    opts = {"AWS_ENDPOINT_URL": sys.argv[3], "AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "testtest",
            "AWS_REGION": "us-east-1", "AWS_ALLOW_HTTP": "true", "conditional_put": "etag"}
    import boto3
    s3 = boto3.client("s3", endpoint_url=sys.argv[3], aws_access_key_id="test", aws_secret_access_key="testtest",
                      region_name="us-east-1")


def batch(k):
    return pa.table({"scene_id": pa.array(range(k * 4, k * 4 + 4), pa.int64()),
                     "model_version": pa.array(["m1"] * 4), "det_entropy": pa.array([0.5] * 4, pa.float64())})


def med(x):
    x = sorted(x); return round(x[len(x) // 2] * 1e3, 2)


res = {}
# write path
t_uri = f"{uri}/write-{uuid.uuid4().hex[:6]}"
write_deltalake(t_uri, batch(0), storage_options=opts)
times = []
for k in range(1, n + 1):
    t = time.perf_counter(); write_deltalake(t_uri, batch(k), mode="append", storage_options=opts)
    times.append(time.perf_counter() - t)
res["write_deltalake_append_ms"] = {"median": med(times), "first10": med(times[:10]), "last10": med(times[-10:])}

# commit-only path: a long-lived DeltaTable, files written beforehand by pyarrow
c_uri = f"{uri}/commit-{uuid.uuid4().hex[:6]}"
write_deltalake(c_uri, batch(0), storage_options=opts)
dt = DeltaTable(c_uri, storage_options=opts)
times, put_times = [], []
for k in range(1, n + 1):
    name = f"part-{uuid.uuid4()}.parquet"
    buf = pa.BufferOutputStream(); pq.write_table(batch(k), buf); data = buf.getvalue().to_pybytes()
    t0 = time.perf_counter()
    if opts:
        bucket, key = c_uri[5:].split("/", 1); s3.put_object(Bucket=bucket, Key=f"{key}/{name}", Body=data)
    else:
        with open(os.path.join(c_uri, name), "wb") as f: f.write(data)
    t1 = time.perf_counter()
    add = AddAction(path=name, size=len(data), partition_values={}, modification_time=int(time.time() * 1000),
                    data_change=True, stats=json.dumps({"numRecords": 4}))
    dt.create_write_transaction([add], mode="append", schema=dt.schema(),
                                commit_properties=CommitProperties(app_transactions=[Transaction("agg-A", k)]))
    dt.update_incremental()  # the handle's snapshot does not follow its own commits
    t2 = time.perf_counter()
    put_times.append(t1 - t0); times.append(t2 - t1)
res["data_file_put_ms"] = med(put_times)
res["create_write_transaction_ms"] = {"median": med(times), "first10": med(times[:10]), "last10": med(times[-10:])}
dt = DeltaTable(c_uri, storage_options=opts)
res["check"] = {"version": dt.version(), "txn_agg_A": dt.transaction_version("agg-A"),
                "rows": dt.to_pyarrow_dataset().count_rows()}
t = time.perf_counter(); dt.create_checkpoint(); res["checkpoint_ms"] = round((time.perf_counter() - t) * 1e3, 1)
t = time.perf_counter(); DeltaTable(c_uri, storage_options=opts).version(); res["open_after_checkpoint_ms"] = round((time.perf_counter() - t) * 1e3, 1)
print(json.dumps(res))
