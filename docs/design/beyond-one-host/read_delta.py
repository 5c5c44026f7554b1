"""Open a Delta table with deltalake, Polars (and DuckDB when its delta extension loads); check rows."""
import sys, json
path, expect_rows = sys.argv[1], int(sys.argv[2])
out = {}
from deltalake import DeltaTable
dt = DeltaTable(path)
t = dt.to_pyarrow_table()
out["deltalake"] = {"version": dt.version(), "rows": t.num_rows, "files": len(dt.file_uris()),
                    "distinct_scene": len(set(t["scene_id"].to_pylist())),
                    "txn_aggregator_A": dt.transaction_version("aggregator-A"),
                    "types": {f.name: str(f.type) for f in t.schema}}
import polars as pl
df = pl.scan_delta(path).collect()
out["polars"] = {"rows": df.height, "schema": {k: str(v) for k, v in df.schema.items()}}
try:
    import duckdb
    con = duckdb.connect()
    con.execute("LOAD delta")
    r = con.execute(f"select count(*), count(distinct scene_id), typeof(any_value(scene_id)) from delta_scan('{path}')").fetchone()
    out["duckdb"] = {"version": duckdb.__version__, "rows": r[0], "distinct": r[1], "scene_id_type": r[2]}
except Exception as e:
    out["duckdb"] = f"{type(e).__name__}: {str(e)[:200]}"
print(json.dumps(out, indent=1))
ok = out["deltalake"]["rows"] == expect_rows and out["polars"]["rows"] == expect_rows
print("ALL OK" if ok else "MISMATCH")
