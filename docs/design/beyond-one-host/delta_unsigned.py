"""Does a Delta table whose log declares long/integer accept Parquet files that store uint64/uint32/uint16?
Writes one file with unsigned physical columns + a hand-written log declaring signed types, then reads."""
import json, os, sys, uuid
import pyarrow as pa, pyarrow.parquet as pq
root = sys.argv[1]; os.makedirs(f"{root}/_delta_log", exist_ok=True)
t = pa.table({"scene_id": pa.array([1, 2, 3], pa.uint64()), "n": pa.array([1, 2, 4_000_000_000], pa.uint32()),
              "g": pa.array([1, 2, 65535], pa.uint16())})
pq.write_table(t, f"{root}/part-0.parquet")
schema = {"type": "struct", "fields": [{"name": "scene_id", "type": "long", "nullable": False, "metadata": {}},
          {"name": "n", "type": "long", "nullable": False, "metadata": {}},
          {"name": "g", "type": "integer", "nullable": False, "metadata": {}}]}
acts = [{"protocol": {"minReaderVersion": 1, "minWriterVersion": 2}},
        {"metaData": {"id": str(uuid.uuid4()), "format": {"provider": "parquet", "options": {}},
                      "schemaString": json.dumps(schema), "partitionColumns": [], "configuration": {}, "createdTime": 0}},
        {"add": {"path": "part-0.parquet", "partitionValues": {}, "size": os.path.getsize(f"{root}/part-0.parquet"),
                 "modificationTime": 0, "dataChange": True}}]
open(f"{root}/_delta_log/{0:020}.json", "w").write("".join(json.dumps(a) + "\n" for a in acts))
res = {}
try:
    from deltalake import DeltaTable
    tb = DeltaTable(root).to_pyarrow_table()
    res["deltalake"] = {f.name: str(f.type) for f in tb.schema} | {"n_max": max(tb["n"].to_pylist())}
except Exception as e: res["deltalake"] = f"ERR {type(e).__name__}: {str(e)[:200]}"
try:
    import polars as pl
    d = pl.read_delta(root); res["polars"] = {k: str(v) for k, v in d.schema.items()} | {"n_max": d["n"].max()}
except Exception as e: res["polars"] = f"ERR {type(e).__name__}: {str(e)[:200]}"
try:
    import duckdb, glob, duckdb_extension_delta as m
    p = glob.glob(os.path.join(os.path.dirname(m.__file__), "extensions", "*", "delta.duckdb_extension"))[0]
    c = duckdb.connect(); c.execute(f"LOAD '{p}'")
    r = c.execute(f"select typeof(any_value(scene_id)), typeof(any_value(n)), typeof(any_value(g)), max(n) from delta_scan('{root}')").fetchone()
    res["duckdb"] = r
except ImportError: pass
except Exception as e: res["duckdb"] = f"ERR {type(e).__name__}: {str(e)[:200]}"
print(json.dumps(res, default=str))
