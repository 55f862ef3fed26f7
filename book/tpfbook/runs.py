"""Reading rerun recordings back (the chapters check what :func:`tpf.save_rrd` wrote)."""

from __future__ import annotations

import os

__all__ = ["read_rrd_counts", "read_rrd_views"]


def read_rrd_counts(path: str | os.PathLike) -> dict[str, int]:
    """Entity path -> number of scalar samples on the ``time`` timeline, read with rerun's own reader."""
    from rerun.chunk import RrdReader

    counts: dict[str, int] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.is_static or "time" not in chunk.timeline_names:
            continue
        if "Scalars:scalars" not in chunk.to_record_batch().schema.names:
            continue
        entity = str(chunk.entity_path).lstrip("/")
        counts[entity] = counts.get(entity, 0) + int(chunk.num_rows)
    return counts


def read_rrd_views(path: str | os.PathLike) -> dict[str, str]:
    """Space origin -> view class of the views in a recording's blueprint."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    views: dict[str, str] = {}
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            batch = chunk.to_record_batch()
            names = batch.schema.names
            if "ViewBlueprint:space_origin" not in names or "ViewBlueprint:class_identifier" not in names:
                continue
            for origin, kind in zip(batch.column("ViewBlueprint:space_origin").to_pylist(),
                                    batch.column("ViewBlueprint:class_identifier").to_pylist()):
                if origin and kind:
                    views[str(origin[0]).strip("/")] = str(kind[0])
    return views
