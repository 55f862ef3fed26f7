"""Rerun recordings of closed-loop runs: one ``send_columns`` per signal on the timeline ``time`` [s], one
plot per group of :data:`SERIES` (:func:`blueprint`). Open one with ``rerun FILE.rrd``."""

from __future__ import annotations

import os
import uuid
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .errors import ParameterError
from .safeio import atomic_write_bytes, check_free_space, check_writable_target

__all__ = ["Recordable", "SERIES", "GROUPS", "series_of", "groups_of", "blueprint", "recording_of", "notebook_viewer",
           "save_rrd"]

APPLICATION_ID = "tpf"

#: entity path -> (RunResult attribute, display name, RGB colour)
SERIES: dict[str, tuple[str, str, tuple[int, int, int]]] = {
    "angle/desired": ("theta_d_deg", "desired angle [deg]", (20, 20, 20)),
    "angle/measured": ("angle_deg", "measured angle [deg]", (31, 119, 180)),
    "angle/true": ("angle_true_deg", "true angle [deg]", (214, 39, 40)),
    "temperature/desired": ("dT_d_K", "desired rise [K]", (20, 20, 20)),
    "temperature/estimated": ("dT_est_K", "estimated rise [K]", (255, 127, 14)),
    "temperature/true": ("dT_true_K", "true rise [K]", (214, 39, 40)),
    "input/v_in": ("v_in_V", "V_in [V]", (44, 160, 44)),
    "input/u_ff": ("u_ff", "u_FF [V^2]", (140, 86, 75)),
    "input/u_fb": ("u_fb", "u_FB [V^2]", (148, 103, 189)),
    "sensor/r_tpf": ("R_ohm", "R_TPF [ohm]", (23, 190, 207)),
}


class Recordable(Protocol):
    """What a recording reads of a run (a :class:`tpf.RunResult` is one), with the arrays of :data:`SERIES`."""

    controller: str
    frequency_Hz: float | None
    time_s: np.ndarray
    meta: dict[str, Any]


#: The groups, in the order the viewer stacks their plots, with the plots' titles.
GROUPS: dict[str, str] = {"angle": "angle [deg]", "temperature": "temperature rise [K]", "input": "input",
                          "sensor": "sensor"}


def groups_of(entities) -> list[str]:
    """The top-level groups of entity paths: those of :data:`GROUPS` first, in its order, then any others."""
    tops = {str(e).strip("/").split("/", 1)[0] for e in entities}
    return [g for g in GROUPS if g in tops] + sorted(tops - set(GROUPS))


def blueprint(entities=SERIES):
    """A rerun blueprint: one time-series view per group of ``entities`` (its origin), stacked vertically."""
    import rerun.blueprint as rrb

    views = []
    for g in groups_of(entities):
        view = rrb.TimeSeriesView(origin=g, name=GROUPS.get(g, g))
        view.id = _stable_id(f"view/{g}")   # rerun draws random ids; a recording's layout is the same every time
        views.append(view)
    stack = rrb.Vertical(*views)
    stack.id = _stable_id("vertical")
    return rrb.Blueprint(stack, rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def _stable_id(name: str) -> uuid.UUID:
    return uuid.uuid5(uuid.NAMESPACE_URL, f"tpf/blueprint/{name}")


def series_of(result: Recordable) -> dict[str, np.ndarray]:
    """The arrays a recording holds, keyed by entity path."""
    return {path: np.asarray(getattr(result, attr), dtype=float) for path, (attr, _, _) in SERIES.items()}


def recording_of(result: Recordable, recording_id: str | None = None,
                 extra: dict[str, tuple[np.ndarray, str, tuple[int, int, int]]] | None = None):
    """``(stream, series)``: ``result`` logged into a new in-memory rerun stream (arguments as :func:`save_rrd`)."""
    import rerun as rr

    if recording_id is None:
        key = f"{result.controller}-{result.frequency_Hz}-{result.meta.get('seed')}"
        recording_id = str(uuid.uuid5(uuid.NAMESPACE_URL, f"tpf/{key}"))
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
    series = {p: (v, SERIES[p][1], SERIES[p][2]) for p, v in series_of(result).items()}
    series.update(extra or {})
    time = rr.TimeColumn("time", duration=np.asarray(result.time_s, dtype=float))
    for entity, (values, name, colour) in series.items():
        values = np.asarray(values, dtype=float)
        if values.shape != result.time_s.shape:
            rec.disconnect()
            raise ParameterError(f"series {entity} has {values.shape} values, expected {result.time_s.shape}")
        rec.log(entity, rr.SeriesLines(colors=[colour], names=[name], widths=[1.5]), static=True)
        rec.send_columns(entity, indexes=[time], columns=rr.Scalars.columns(scalars=values))
    return rec, series


def notebook_viewer(result: Recordable, width: int | str = "auto", height: int = 640,
                    extra: dict[str, tuple[np.ndarray, str, tuple[int, int, int]]] | None = None):
    """The rerun viewer of ``result`` in a notebook (``rerun-notebook``; its files from where
    ``RERUN_NOTEBOOK_ASSET`` says, ``serve-local``: no network)."""
    from rerun.notebook import Viewer

    rec, series = recording_of(result, extra=extra)
    return Viewer(width=width, height=height, recording=rec, blueprint=blueprint(series))


def save_rrd(result: Recordable, path: str | os.PathLike, recording_id: str | None = None,
             extra: dict[str, tuple[np.ndarray, str, tuple[int, int, int]]] | None = None, force: bool = False) -> Path:
    """Write ``result`` to a rerun ``.rrd`` file at ``path`` (replaced only with ``force``); returns the path. Encoded
    in memory, the free space checked, then written atomically (rerun's file sink can hang on a full disk).
    ``recording_id`` defaults to one derived from controller, frequency and seed; ``extra`` adds series: entity path ->
    (values, display name, RGB colour)."""
    path = check_writable_target(path, force=force, make_parents=True)
    rec, series = recording_of(result, recording_id, extra)
    memory = rec.memory_recording()   # the backlog of the unconnected stream, then the blueprint
    rec.send_blueprint(blueprint(series))
    data = memory.drain_as_bytes()    # flushes first; after disconnect() the sink would start a new stream
    rec.disconnect()
    if path.parent.is_dir():
        check_free_space(path, len(data))
    return atomic_write_bytes(path, data, force=force, make_parents=True)

