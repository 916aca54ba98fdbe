"""Reading an .rrd back with Rerun's own reader (``rerun.chunk.RrdReader``), for the tests."""

from __future__ import annotations

import warnings
from collections import defaultdict
from pathlib import Path
from typing import Any

import pyarrow as pa

Rows = dict[str, list[dict[str, Any]]]


def read_rrd(path: Path) -> tuple[Rows, set[str]]:
    """Every row of every entity (entity path -> rows of {"t": robot_time s or None (static),
    component -> value}) and every timeline, read with Rerun's own reader."""
    from rerun.chunk import RrdReader

    rows: Rows = defaultdict(list)
    timelines: set[str] = set()
    with warnings.catch_warnings():  # a long-running command's file has no footer: expected
        warnings.filterwarnings("ignore", message="RRD file has no footer")
        chunks = list(RrdReader(path).stream())
    for chunk in chunks:
        timelines.update(chunk.timeline_names)
        b = chunk.to_record_batch()
        index = ("robot_time", "sim_time")  # durations [ns]: read as integers
        cols = {n: b.column(n).to_pylist() for n in b.schema.names
                if n not in ("rerun.controls.RowId", "log_time", *index)}
        ns = (b.column("robot_time").cast(pa.int64()).to_pylist()
              if "robot_time" in b.schema.names else [None] * b.num_rows)
        for i in range(b.num_rows):
            t = ns[i]
            rows[chunk.entity_path].append(
                {"t": None if t is None else t / 1e9, **{k: v[i] for k, v in cols.items()}})
    for r in rows.values():
        r.sort(key=lambda row: -1.0 if row["t"] is None else row["t"])
    return rows, timelines


def values(rows: Rows, entity: str, component: str) -> list[tuple[float | None, Any]]:
    """(robot_time, value) of every row of ``entity`` that has ``component`` (a batch: a list)."""
    return [(r["t"], r[component]) for r in rows[entity] if r.get(component) is not None]


def texts(rows: Rows, entity: str, component: str = "TextLog:text") -> list[tuple[Any, str]]:
    """A text log's (robot_time, text) (one text per row)."""
    return [(t, v[0]) for t, v in values(rows, entity, component)]
