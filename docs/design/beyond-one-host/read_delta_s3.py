"""Open a Delta table on the S3 test server with deltalake, Polars and DuckDB (delta + httpfs extensions from PyPI)."""
import glob, json, os, sys
uri, ep = sys.argv[1], sys.argv[2]
so = {"AWS_ENDPOINT_URL": ep, "AWS_ACCESS_KEY_ID": "test", "AWS_SECRET_ACCESS_KEY": "testtest",
      "AWS_REGION": "us-east-1", "AWS_ALLOW_HTTP": "true"}
out = {}
from deltalake import DeltaTable
dt = DeltaTable(uri, storage_options=so)
out["deltalake"] = {"version": dt.version(), "rows": dt.to_pyarrow_dataset().count_rows()}
import polars as pl
out["polars"] = {"rows": pl.scan_delta(uri, storage_options=so).select(pl.len()).collect().item()}
import duckdb
con = duckdb.connect()
for ext in ["httpfs", "delta"]:
    mod = __import__(f"duckdb_extension_{ext}")
    p = glob.glob(os.path.join(os.path.dirname(mod.__file__), "extensions", "*", f"{ext}.duckdb_extension"))[0]
    con.execute(f"LOAD '{p}'")
host = ep.split("://")[1]
con.execute(f"CREATE SECRET s (TYPE s3, KEY_ID 'test', SECRET 'testtest', REGION 'us-east-1', ENDPOINT '{host}', URL_STYLE 'path', USE_SSL false)")
try:
    out["duckdb"] = {"rows": con.execute(f"select count(*) from delta_scan('{uri}')").fetchone()[0]}
except Exception as e:
    out["duckdb"] = f"{type(e).__name__}: {str(e)[:300]}"
print(json.dumps(out))
