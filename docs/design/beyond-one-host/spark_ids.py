"""pyspark local mode: start time; how uint64/uint32/uint16 vs int64 Parquet columns arrive; join/group on them;
and a Delta table read through its log (deltalake's file list) rather than the directory."""
import time, sys, json, os
t0 = time.time()
from pyspark.sql import SparkSession
spark = (SparkSession.builder.master("local[2]").appName("r19")
         .config("spark.ui.enabled", "false").config("spark.sql.shuffle.partitions", "4")
         .config("spark.driver.memory", "1g").getOrCreate())
t1 = time.time()
import pyarrow as pa, pyarrow.parquet as pq
d = "/tmp/r19-ids"; os.makedirs(d, exist_ok=True)
big = (1 << 64) - 5
pq.write_table(pa.table({
    "scene_u64": pa.array([1, 2, big], pa.uint64()), "scene_i64": pa.array([1, 2, big - (1 << 64)], pa.int64()),
    "u32": pa.array([1, 2, 4_000_000_000], pa.uint32()), "u16": pa.array([1, 2, 65535], pa.uint16()),
}), f"{d}/ids.parquet")
df = spark.read.parquet(f"{d}/ids.parquet")
res = {"spark_version": spark.version, "session_start_s": round(t1 - t0, 2),
       "types": {f.name: f.dataType.simpleString() for f in df.schema.fields},
       "values_u64": [str(r[0]) for r in df.select("scene_u64").collect()]}
# join & group on each key type (self-join)
for c in ["scene_u64", "scene_i64"]:
    t = time.time(); n = df.alias("a").join(df.alias("b"), c).groupBy(c).count().count()
    res[f"selfjoin_{c}"] = {"groups": n, "s": round(time.time() - t, 2)}
# Delta via deltalake's file list
if len(sys.argv) > 1:
    from deltalake import DeltaTable
    dt = DeltaTable(sys.argv[1])
    files = dt.file_uris()
    sdf = spark.read.parquet(*files)
    raw = spark.read.parquet(sys.argv[1])  # the directory, ignoring the log
    res["delta_via_log"] = {"files": len(files), "rows": sdf.count(), "cols": sdf.columns}
    res["delta_dir_ignoring_log_rows"] = raw.count()
print(json.dumps(res, indent=1))
spark.stop()
