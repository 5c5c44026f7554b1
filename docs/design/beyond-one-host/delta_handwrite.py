"""Write a Delta table by hand (no delta library): JSON commits + Parquet data + a V1 checkpoint.

It mirrors what Tessera's own writer would do: data files written by pyarrow (Tessera: parquet-rs),
one commit per scene batch with an `add` and a `txn` (appId = aggregator id, version = its
commit counter), commit files created with put-if-absent (local: O_EXCL), then a compaction
commit (`remove` x N + one `add`, dataChange=false) and a classic checkpoint + _last_checkpoint.

Usage: delta_handwrite.py TABLE_DIR N_COMMITS
Prints per-commit timings (ms) for the data write and the log write separately.
"""
import json, os, sys, time, uuid
import pyarrow as pa
import pyarrow.compute  # noqa: F401  (pa.compute, for the stats)
import pyarrow.parquet as pq

root, n = sys.argv[1], int(sys.argv[2])
os.makedirs(os.path.join(root, "_delta_log"), exist_ok=True)

# Ids as signed int64 (Delta has no unsigned type: long is "8-byte signed").
DATA = pa.schema([
    ("scene_id", pa.int64()), ("model_version", pa.string()), ("log_id", pa.int64()),
    ("sequence", pa.int64()), ("det_entropy", pa.float64()), ("content_hash", pa.int64()),
])
DELTA_SCHEMA = {"type": "struct", "fields": [
    {"name": f.name, "type": {"int64": "long", "string": "string", "double": "double"}[str(f.type)],
     "nullable": False, "metadata": {}} for f in DATA
] + [{"name": "date", "type": "string", "nullable": False, "metadata": {}}]}
MODEL = "sim-pnp-v1"


def now_ms():
    return int(time.time() * 1000)


def put_if_absent(path, text):
    """Atomic create-or-fail: write a temp file, then link(2) it (fails with EEXIST)."""
    tmp = f"{path}.{uuid.uuid4().hex}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
        f.flush(); os.fsync(f.fileno())
    try:
        os.link(tmp, path)
    finally:
        os.unlink(tmp)


def commit(version, actions):
    put_if_absent(os.path.join(root, "_delta_log", f"{version:020}.json"),
                  "".join(json.dumps(a, separators=(",", ":")) + "\n" for a in actions))


def stats(t):
    cols = ["scene_id", "log_id", "sequence", "det_entropy"]
    mn = {c: pa.compute.min(t[c]).as_py() for c in cols}
    mx = {c: pa.compute.max(t[c]).as_py() for c in cols}
    return json.dumps({"numRecords": t.num_rows, "minValues": mn, "maxValues": mx,
                       "nullCount": {c: 0 for c in cols}})


def write_data(t, date):
    rel = f"model={MODEL}/date={date}/part-{uuid.uuid4()}.parquet"
    full = os.path.join(root, rel)
    os.makedirs(os.path.dirname(full), exist_ok=True)
    pq.write_table(t, full, compression="zstd")
    return {"path": rel, "partitionValues": {"model_version": MODEL, "date": date},
            "size": os.path.getsize(full), "modificationTime": now_ms(), "dataChange": True,
            "stats": stats(t)}


# Partitioned by model_version and date: files hold neither column (as the hive layout today).
FILE_SCHEMA = pa.schema([f for f in DATA if f.name != "model_version"])
table_id = str(uuid.uuid4())
commit(0, [
    {"commitInfo": {"timestamp": now_ms(), "operation": "CREATE TABLE", "engineInfo": "tessera-probe"}},
    {"protocol": {"minReaderVersion": 1, "minWriterVersion": 2}},
    {"metaData": {"id": table_id, "format": {"provider": "parquet", "options": {}},
                  "schemaString": json.dumps(DELTA_SCHEMA), "partitionColumns": ["model_version", "date"],
                  "createdTime": now_ms(), "configuration": {}}},
])

data_ms, log_ms, adds = [], [], []
for k in range(1, n + 1):
    sid = k * 1000
    t = pa.table({
        "scene_id": pa.array(range(sid, sid + 4), pa.int64()),
        "log_id": pa.array([7] * 4, pa.int64()),
        "sequence": pa.array(range(k * 4, k * 4 + 4), pa.int64()),
        "det_entropy": pa.array([0.5, 1.0, 1.5, 2.0], pa.float64()),
        # a u64 hash reinterpreted as i64 (two's complement): equality is preserved
        "content_hash": pa.array([(0xF000_0000_0000_0000 + k - (1 << 64))] * 4, pa.int64()),
    }, schema=FILE_SCHEMA)
    t0 = time.perf_counter()
    add = write_data(t, "2020-09-13")
    t1 = time.perf_counter()
    commit(k, [
        {"commitInfo": {"timestamp": now_ms(), "operation": "WRITE", "operationParameters": {"mode": "Append"}}},
        {"add": add},
        {"txn": {"appId": "aggregator-A", "version": k, "lastUpdated": now_ms()}},
    ])
    t2 = time.perf_counter()
    data_ms.append((t1 - t0) * 1e3); log_ms.append((t2 - t1) * 1e3); adds.append(add)

# Compaction: one file with every row, removes for the N small ones, dataChange=false.
tables = [pq.read_table(os.path.join(root, a["path"]), schema=FILE_SCHEMA) for a in adds]
big = pa.concat_tables(tables)
cadd = write_data(big, "2020-09-13"); cadd["dataChange"] = False
ts = now_ms()
v = n + 1
commit(v, [{"commitInfo": {"timestamp": ts, "operation": "OPTIMIZE"}}, {"add": cadd}] + [
    {"remove": {"path": a["path"], "deletionTimestamp": ts, "dataChange": False,
                "extendedFileMetadata": True, "partitionValues": a["partitionValues"], "size": a["size"]}}
    for a in adds])

# Classic V1 checkpoint at version v: protocol, metaData, txn, live adds, tombstones.
m = pa.map_(pa.string(), pa.string())
CKPT = pa.schema([
    ("protocol", pa.struct([("minReaderVersion", pa.int32()), ("minWriterVersion", pa.int32())])),
    ("metaData", pa.struct([("id", pa.string()), ("name", pa.string()), ("description", pa.string()),
                            ("format", pa.struct([("provider", pa.string()), ("options", m)])),
                            ("schemaString", pa.string()), ("partitionColumns", pa.list_(pa.string())),
                            ("createdTime", pa.int64()), ("configuration", m)])),
    ("txn", pa.struct([("appId", pa.string()), ("version", pa.int64()), ("lastUpdated", pa.int64())])),
    ("add", pa.struct([("path", pa.string()), ("partitionValues", m), ("size", pa.int64()),
                       ("modificationTime", pa.int64()), ("dataChange", pa.bool_()), ("stats", pa.string()),
                       ("tags", m)])),
    ("remove", pa.struct([("path", pa.string()), ("deletionTimestamp", pa.int64()), ("dataChange", pa.bool_()),
                          ("extendedFileMetadata", pa.bool_()), ("partitionValues", m), ("size", pa.int64())])),
])
rows = [
    {"protocol": {"minReaderVersion": 1, "minWriterVersion": 2}},
    {"metaData": {"id": table_id, "name": None, "description": None,
                  "format": {"provider": "parquet", "options": []},
                  "schemaString": json.dumps(DELTA_SCHEMA), "partitionColumns": ["model_version", "date"],
                  "createdTime": ts, "configuration": []}},
    {"txn": {"appId": "aggregator-A", "version": n, "lastUpdated": ts}},
    {"add": {**{k: cadd[k] for k in ("path", "size", "modificationTime", "dataChange", "stats")},
             "partitionValues": list(cadd["partitionValues"].items()), "tags": None}},
] + [{"remove": {"path": a["path"], "deletionTimestamp": ts, "dataChange": False, "extendedFileMetadata": True,
                 "partitionValues": list(a["partitionValues"].items()), "size": a["size"]}} for a in adds]
full = {c: [r.get(c) for r in rows] for c in CKPT.names}
ck = pa.Table.from_pydict(full, schema=CKPT)
ckpath = os.path.join(root, "_delta_log", f"{v:020}.checkpoint.parquet")
pq.write_table(ck, ckpath)
with open(os.path.join(root, "_delta_log", "_last_checkpoint"), "w") as f:
    json.dump({"version": v, "size": len(rows), "sizeInBytes": os.path.getsize(ckpath),
               "numOfAddFiles": 1}, f)


def med(x):
    return sorted(x)[len(x) // 2]


print(json.dumps({"commits": n, "rows": big.num_rows, "version": v,
                  "data_file_ms_median": round(med(data_ms), 3), "commit_json_ms_median": round(med(log_ms), 3)}))
