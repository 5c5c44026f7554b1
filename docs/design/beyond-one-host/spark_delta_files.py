"""Spark (no Delta jars) reads a partitioned Delta table through its log: deltalake gives the live files,
Spark reads them with basePath so the hive partition columns (model, date) come back from the paths."""
import json, sys
import pyarrow as pa
from deltalake import DeltaTable, write_deltalake
root = sys.argv[1]
for k in range(5):
    write_deltalake(root, pa.table({"scene_id": pa.array(range(k * 10, k * 10 + 10), pa.int64()),
                                    "model": ["m1"] * 10, "date": ["2020-09-13"] * 10}),
                    mode="append", partition_by=["model", "date"])
dt = DeltaTable(root); dt.optimize.compact(); dt = DeltaTable(root)
from pyspark.sql import SparkSession
spark = SparkSession.builder.master("local[1]").config("spark.ui.enabled", "false").getOrCreate()
files = dt.file_uris()
df = spark.read.option("basePath", root).parquet(*files)
print(json.dumps({"live_files": len(files), "rows_via_log": df.count(), "columns": df.columns,
                  "rows_reading_the_directory": spark.read.parquet(root).count()}))
spark.stop()
