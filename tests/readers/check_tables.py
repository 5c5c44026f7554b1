"""Reads Tessera's outputs with pyarrow, DuckDB and Polars exactly as an analyst would, and
checks them against the specs in schemas/tables/: column names in order, Arrow types,
nullability, and that the three readers agree on row counts.

usage: check_tables.py SCHEMAS_DIR DATASET_DIR BATCH_PARQUET
"""
import json
import pathlib
import sys

import duckdb
import polars as pl
import pyarrow as pa
import pyarrow.dataset as ds
import pyarrow.parquet as pq

PRIMITIVES = {
    "bool": pa.bool_(), "int8": pa.int8(), "int16": pa.int16(), "int32": pa.int32(), "int64": pa.int64(),
    "uint8": pa.uint8(), "uint16": pa.uint16(), "uint32": pa.uint32(), "uint64": pa.uint64(),
    "float32": pa.float32(), "float64": pa.float64(), "utf8": pa.string(),
    "timestamp[us,UTC]": pa.timestamp("us", tz="UTC"),
}


def arrow_type(t):
    if t.startswith("list<"):
        return pa.list_(pa.field("item", arrow_type(t[5:-1]), nullable=False))
    return PRIMITIVES[t]


def check_schema(name, schema, spec):
    names = [f["name"] for f in spec["fields"]]
    got = [n for n in schema.names if n not in spec.get("partitioning", [])]
    assert got == names, f"{name}: columns {got} != spec {names}"
    for f in spec["fields"]:
        field = schema.field(f["name"])
        assert field.type == arrow_type(f["type"]), f"{name}.{f['name']}: {field.type} != {f['type']}"
        assert field.nullable == f["nullable"], f"{name}.{f['name']}: nullable {field.nullable}"
    assert schema.metadata[b"tessera.schema_version"] == str(spec["version"]).encode()


def main(schemas, dataset, batch):
    schemas, dataset = pathlib.Path(schemas), pathlib.Path(dataset)
    for table in ["scenes", "regions", "detections"]:
        spec = json.loads((schemas / "tables" / f"{table}.json").read_text())
        t = ds.dataset(dataset / table, format="parquet", partitioning="hive").to_table()
        check_schema(table, pq.read_schema(next((dataset / table).rglob("*.parquet"))), spec)
        assert set(spec["partitioning"]) <= set(t.schema.names), f"{table}: hive keys missing"
        glob = f"{dataset / table}/**/*.parquet"
        n_duck = duckdb.sql(f"select count(*) from read_parquet('{glob}', hive_partitioning=true)").fetchall()[0][0]
        n_polars = pl.scan_parquet(glob, hive_partitioning=True).select(pl.len()).collect().item()
        assert t.num_rows == n_duck == n_polars, f"{table}: pyarrow {t.num_rows} duckdb {n_duck} polars {n_polars}"
        print(f"{table}: {t.num_rows} rows read alike by pyarrow, duckdb, polars")
    spec = json.loads((schemas / "tables" / "batches.json").read_text())
    check_schema("batches", pq.read_schema(batch), spec)
    jsonl = pathlib.Path(batch).with_suffix(".jsonl")
    rows = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert len(rows) == pq.read_metadata(batch).num_rows, "jsonl and parquet differ in rows"
    assert list(rows[0].keys()) == [f["name"] for f in spec["fields"]], "jsonl fields"
    print(f"batch: {len(rows)} rows, parquet and jsonl agree")


if __name__ == "__main__":
    main(*sys.argv[1:])
