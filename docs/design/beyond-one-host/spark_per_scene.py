"""PySpark local mode calling a Rust per-scene function (pyo3 + pyo3-arrow, Arrow C data interface).

Two shapes: mapInArrow over partitions hash-partitioned by scene_id (whole partition gathered so
no scene is split across Arrow batches), and groupBy(scene_id).applyInArrow (one call per scene).
Both are compared with a pure-Python computation of the same per-scene sums.
Usage: spark_per_scene.py N_SCENES REGIONS_PER_SCENE
"""
import json, random, sys, time
import pyarrow as pa

n_scenes, per = int(sys.argv[1]), int(sys.argv[2])
rng = random.Random(7)
rows = [(s * 7919, rng.random() * 3, rng.random()) for s in range(n_scenes) for _ in range(per)]
rng.shuffle(rows)
table = pa.table({"scene_id": pa.array([r[0] for r in rows], pa.int64()),
                  "est_cost": pa.array([r[1] for r in rows], pa.float64()),
                  "det_entropy": pa.array([r[2] for r in rows], pa.float64())})
expect = {}
for sid, c, e in rows:
    a = expect.setdefault(sid, [0, 0.0, 0.0]); a[0] += 1; a[1] += c; a[2] += e

import tessera_spark_probe as ext  # the Rust extension
from pyspark.sql import SparkSession
t0 = time.time()
spark = (SparkSession.builder.master("local[2]").appName("per-scene").config("spark.ui.enabled", "false")
         .config("spark.sql.shuffle.partitions", "4").getOrCreate())
res = {"session_s": round(time.time() - t0, 1)}
df = spark.createDataFrame(table.to_pandas()).repartition(4, "scene_id")
df.cache().count()
OUT = "scene_id long, regions int, cost double, entropy double"


def per_partition(batches):
    batches = list(batches)
    if not batches:
        return
    whole = pa.Table.from_batches(batches).combine_chunks().to_batches()[0]
    yield ext.per_scene(whole).cast(pa.schema([("scene_id", pa.int64()), ("regions", pa.int32()),
                                               ("cost", pa.float64()), ("entropy", pa.float64())]))


def per_group(t):
    b = ext.per_scene(t.combine_chunks().to_batches()[0])
    return pa.Table.from_batches([b]).cast(pa.schema([("scene_id", pa.int64()), ("regions", pa.int32()),
                                                      ("cost", pa.float64()), ("entropy", pa.float64())]))


def check(got):
    bad = 0
    for r in got:
        e = expect[r["scene_id"]]
        if r["regions"] != e[0] or abs(r["cost"] - e[1]) > 1e-9 or abs(r["entropy"] - e[2]) > 1e-9:
            bad += 1
    return {"scenes": len(got), "expected": len(expect), "mismatches": bad}


for name, make in [("mapInArrow", lambda: df.mapInArrow(per_partition, OUT)),
                   ("applyInArrow", lambda: df.groupBy("scene_id").applyInArrow(per_group, OUT))]:
    t = time.time(); got = [r.asDict() for r in make().collect()]
    res[name] = {"s": round(time.time() - t, 2), **check(got)}
print(json.dumps(res))
spark.stop()
