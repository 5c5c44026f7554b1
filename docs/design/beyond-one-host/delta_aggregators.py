"""Three aggregators append to one Delta table on S3; each is kill -9'd at random points and
restarted; with S3_RESTART_PID set (ev/moto_s3.py's pid) the S3 listener is also restarted
at random points. Afterwards every scene must be in the table exactly once.

Exactly-once comes from the log alone: aggregator `agg-i` commits batch k with the data file's
`add` and `txn(appId=agg-i, version=k)` in one commit; on (re)start it reads its txn version v
and resumes at v+1. Batches are deterministic here (batch k of agg-i is a fixed scene range),
standing in for Tessera's redelivery of unacknowledged scenes.

Usage: delta_aggregators.py driver URI ENDPOINT BATCHES SEED
       delta_aggregators.py agg    URI ENDPOINT BATCHES I
"""
import json, os, random, signal, subprocess, sys, time, uuid
import pyarrow as pa, pyarrow.parquet as pq

SCENES_PER_BATCH = 16


def opts(ep):
    return {"AWS_ENDPOINT_URL": ep, "AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "testtest",
            "AWS_REGION": "us-east-1", "AWS_ALLOW_HTTP": "true", "conditional_put": "etag"}


def scenes(i, k):
    base = (i * 1_000_000) + k * SCENES_PER_BATCH
    return list(range(base, base + SCENES_PER_BATCH))


def retry(f):
    for attempt in range(100):
        try:
            return f()
        except Exception:
            if attempt == 99:
                raise
            time.sleep(0.2)


def agg(uri, ep, batches, i):
    import boto3
    from deltalake import DeltaTable
    from deltalake.exceptions import CommitFailedError
    from deltalake.transaction import AddAction, CommitProperties, Transaction
    s3 = boto3.client("s3", endpoint_url=ep, aws_access_key_id="test", aws_secret_access_key="testtest",
                      region_name="us-east-1")
    bucket, prefix = uri[5:].split("/", 1)
    app = f"agg-{i}"
    dt = retry(lambda: DeltaTable(uri, storage_options=opts(ep)))
    done = dt.transaction_version(app) or 0
    for k in range(done + 1, batches + 1):
        t = pa.table({"scene_id": pa.array(scenes(i, k), pa.int64()),
                      "model_version": pa.array(["m1"] * SCENES_PER_BATCH),
                      "aggregator": pa.array([i] * SCENES_PER_BATCH, pa.int32())})
        buf = pa.BufferOutputStream(); pq.write_table(t, buf); data = buf.getvalue().to_pybytes()
        name = f"part-{app}-{k:06}-{uuid.uuid4().hex[:8]}.parquet"  # an orphan if we die before the commit
        retry(lambda: s3.put_object(Bucket=bucket, Key=f"{prefix}/{name}", Body=data))
        add = AddAction(path=name, size=len(data), partition_values={}, modification_time=int(time.time() * 1000),
                        data_change=True, stats=json.dumps({"numRecords": SCENES_PER_BATCH}))
        while True:
            try:
                dt.create_write_transaction([add], mode="append", schema=dt.schema(),
                                            commit_properties=CommitProperties(app_transactions=[Transaction(app, k)]))
                break
            except Exception as e:  # CommitFailedError, or the store went away mid-commit
                # Retries ran out against the other aggregators, the outcome is unknown (the
                # server restarted), or our own earlier attempt at batch k is already in the
                # log: the txn version decides.
                time.sleep(0.2)
                dt = retry(lambda: DeltaTable(uri, storage_options=opts(ep)))
                if (dt.transaction_version(app) or 0) >= k:
                    break
        retry(dt.update_incremental)
    sys.exit(0)


def driver(uri, ep, batches, seed):
    from deltalake import DeltaTable, write_deltalake
    rng = random.Random(seed)
    empty = pa.table({"scene_id": pa.array([], pa.int64()), "model_version": pa.array([], pa.string()),
                      "aggregator": pa.array([], pa.int32())})
    write_deltalake(uri, empty, storage_options=opts(ep))
    me = [sys.executable, os.path.abspath(__file__), "agg", uri, ep, str(batches)]
    procs = {i: subprocess.Popen(me + [str(i)]) for i in range(3)}
    kills, restarts, t0 = 0, 0, time.time()
    restart_pid = int(os.environ.get("S3_RESTART_PID", "0"))
    while procs:
        time.sleep(rng.uniform(0.5, 3.0))
        if restart_pid and rng.random() < 0.3:
            os.kill(restart_pid, signal.SIGUSR1); restarts += 1  # S3 listener down mid-commit
        for i, p in list(procs.items()):
            if p.poll() is not None:
                if p.returncode == 0:
                    del procs[i]
                else:
                    raise SystemExit(f"aggregator {i} failed: {p.returncode}")
        if procs and time.time() - t0 < 600:
            i = rng.choice(list(procs))
            procs[i].kill(); procs[i].wait(); kills += 1       # kill -9
            procs[i] = subprocess.Popen(me + [str(i)])
    dt = DeltaTable(uri, storage_options=opts(ep))
    ids = dt.to_pyarrow_dataset().to_table(columns=["scene_id"])["scene_id"].to_pylist()
    expect = sorted(s for i in range(3) for k in range(1, batches + 1) for s in scenes(i, k))
    from collections import Counter
    c = Counter(ids)
    res = {"kills": kills, "s3_restarts": restarts, "seconds": round(time.time() - t0, 1), "version": dt.version(),
           "rows": len(ids), "expected": len(expect), "duplicated": sum(1 for v in c.values() if v > 1),
           "missing": len(set(expect) - set(c)), "txn": {f"agg-{i}": dt.transaction_version(f"agg-{i}") for i in range(3)}}
    print(json.dumps(res))
    print("EXACTLY ONCE" if sorted(ids) == expect else "VIOLATION")


if __name__ == "__main__":
    mode, uri, ep, batches, x = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
    (driver if mode == "driver" else agg)(uri, ep, batches, x)
