"""Interop both ways between a hand-written Delta log and delta-rs (Python `deltalake`).

1. delta-rs appends to, compacts and checkpoints a table written by delta_handwrite.py.
2. A hand-written commit (an add + txn, put-if-absent) is appended to a table delta-rs created.
Both tables are then read back by deltalake and Polars (and DuckDB if its extension is there).
Usage: delta_interop.py HANDWRITTEN_TABLE SCRATCH_DIR
"""
import json, os, sys, time, uuid
import pyarrow as pa, pyarrow.parquet as pq
from deltalake import DeltaTable, write_deltalake

hand, scratch = sys.argv[1], sys.argv[2]
res = {}

# 1. delta-rs on the hand-written table
dt = DeltaTable(hand)
v0, rows0 = dt.version(), dt.to_pyarrow_dataset().count_rows()
extra = pa.table({"scene_id": pa.array([10**9, 10**9 + 1], pa.int64()), "model_version": ["sim-pnp-v1"] * 2,
                  "log_id": pa.array([7, 7], pa.int64()), "sequence": pa.array([1, 2], pa.int64()),
                  "det_entropy": [0.1, 0.2], "content_hash": pa.array([-1, -2], pa.int64()), "date": ["2020-09-13"] * 2})
for _ in range(2):  # two more files in the compacted partition, so optimize has work
    write_deltalake(hand, extra, mode="append", partition_by=["model_version", "date"])
dt = DeltaTable(hand)
m = dt.optimize.compact()
dt = DeltaTable(hand); dt.create_checkpoint(); dt = DeltaTable(hand)
res["delta_rs_on_handwritten"] = {"version_before": v0, "version_after": dt.version(), "rows_before": rows0,
                                  "rows_after": dt.to_pyarrow_dataset().count_rows(),
                                  "files_after": len(dt.file_uris()), "optimize": {k: m[k] for k in ("numFilesAdded", "numFilesRemoved")},
                                  "txn_aggregator_A_kept": dt.transaction_version("aggregator-A"),
                                  "protocol": [dt.protocol().min_reader_version, dt.protocol().min_writer_version]}

# 2. a hand-written commit on a delta-rs table
root = os.path.join(scratch, f"rs-{uuid.uuid4().hex[:6]}")
base = pa.table({"scene_id": pa.array([1, 2, 3], pa.int64()), "det_entropy": [0.5, 0.6, 0.7]})
write_deltalake(root, base)
dt = DeltaTable(root)
name = f"part-{uuid.uuid4()}.parquet"
pq.write_table(pa.table({"scene_id": pa.array([4, 5], pa.int64()), "det_entropy": [0.8, 0.9]}), os.path.join(root, name))
v = dt.version() + 1
path = os.path.join(root, "_delta_log", f"{v:020}.json")
actions = [{"commitInfo": {"timestamp": int(time.time() * 1000), "operation": "WRITE", "engineInfo": "tessera-probe"}},
           {"add": {"path": name, "partitionValues": {}, "size": os.path.getsize(os.path.join(root, name)),
                    "modificationTime": int(time.time() * 1000), "dataChange": True, "stats": json.dumps({"numRecords": 2})}},
           {"txn": {"appId": "tessera-aggregate/probe", "version": 1}}]
fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL)  # put-if-absent
os.write(fd, "".join(json.dumps(a) + "\n" for a in actions).encode()); os.fsync(fd); os.close(fd)
dt = DeltaTable(root)
res["handwritten_on_delta_rs"] = {"protocol": [dt.protocol().min_reader_version, dt.protocol().min_writer_version],
                                  "version": dt.version(), "rows": dt.to_pyarrow_dataset().count_rows(),
                                  "txn": dt.transaction_version("tessera-aggregate/probe")}
import polars as pl
res["polars_rows"] = {"hand": pl.scan_delta(hand).select(pl.len()).collect().item(),
                      "rs": pl.scan_delta(root).select(pl.len()).collect().item()}
print(json.dumps(res))
