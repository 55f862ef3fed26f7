"""Tables and figures of the tracking chapter (06): the runs of Figs. 5-8, Table III's spread, the error
budget, the phase split, the filter constant and a still of a rerun recording."""

from __future__ import annotations

import os
from collections.abc import Sequence

import numpy as np

from tpf import AngleModel, RunResult, ThermalModel

from .show import Table
from .studies import CONTROLLERS, SeedTable, error_budget, lowpass_floor_rms, phase_split_rms

__all__ = ["plot_run", "seed_spread_table", "phase_table", "budget_table", "plot_tau", "read_rrd_layout",
           "read_rrd_series", "plot_rerun_still"]


def plot_run(result: RunResult):
    """:meth:`tpf.RunResult.plot` without its title (the figure's caption says what it is)."""
    fig = result.plot()
    fig.axes[0].set_title("")
    return fig


def seed_spread_table(table: SeedTable) -> Table:
    """Mean, standard deviation, minimum and maximum of Table III over the seeds but the printed one [deg]."""
    rows = []
    for kind, f in table.rms:
        v = table.others(kind, f)
        rows.append((kind, f, v.mean(), v.std(ddof=1), v.min(), v.max()))
    return Table(["controller", "f [Hz]", "mean [deg]", "sd [deg]", "min [deg]", "max [deg]"], rows,
                 ["", ".2f", ".3f", ".0e", ".3f", ".3f"], caption=table.seed_label())


def phase_table(runs: dict[tuple[str, float], RunResult], frequencies: Sequence[float]) -> Table:
    """The RMS error of the heating and the cooling half of each run, the share of the heating samples at
    V_max and of the cooling samples at V_min, and the phase lag (:func:`tpfbook.studies.phase_split_rms`)."""
    rows = []
    for f in frequencies:
        for kind in CONTROLLERS:
            r = runs[(kind, float(f))]
            s = phase_split_rms(r)
            rows.append((kind, f, s["heating"], s["cooling"], 100 * s["heating_at_vmax"],
                         100 * s["cooling_at_vmin"], r.phase_lag_s()))
    return Table(["controller", "f [Hz]", "RMS heating [deg]", "RMS cooling [deg]",
                  "heating samples at V_max [%]", "cooling samples at V_min [%]", "phase lag [s]"],
                 rows, ["", ".2f", ".2f", ".2f", ".0f", ".0f", ".1f"])


def budget_table(thermal: ThermalModel, angle: AngleModel, frequencies: Sequence[float], seed: int = 1,
                 tau_s: float = 0.7) -> Table:
    """:func:`tpfbook.studies.error_budget` of the proposed controller at each frequency, with the floor of
    eq. (3)'s filter; the share at V_max is of all the run's samples."""
    rows = []
    for f in frequencies:
        for row in error_budget(thermal, angle, f, seed=seed):
            rows.append((row.variant, f, row.rms_deg, 100 * row.saturated_fraction, row.max_fibre_C))
        rows.append(("low-pass floor of eq. (3)", f, lowpass_floor_rms(f, tau_s), None, None))
    return Table(["proposed controller", "f [Hz]", "RMS [deg]", "all samples at V_max [%]",
                  "max fibre [°C]"], rows, ["", ".2f", ".2f", ".0f", ".1f"])


def plot_tau(taus: Sequence[float], tau_rms: dict[tuple[str, float], np.ndarray],
             paper_rms: dict[float, float] | None = None):
    """RMS error against eq. (3)'s ``tau`` for each run (:func:`tpfbook.studies.tau_study`), the floor of each
    frequency and the paper's proposed row at 0.7 s (a star and a diamond, beside each other: they nearly
    coincide)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    tt = np.linspace(0.05, max(taus) + 0.05, 100)
    freqs = list(dict.fromkeys(f for _, f in tau_rms))
    for j, f in enumerate(freqs):
        c = f"C{j}"
        ax.plot(taus, tau_rms[("proposed", f)], "o-", color=c, label=f"proposed, {f} Hz")
        ax.plot(taus, tau_rms[("feedback", f)], "s:", color=c, label=f"feedback, {f} Hz")
        ax.plot(tt, [lowpass_floor_rms(f, t) for t in tt], "--", color=c, lw=0.8, label=f"floor, {f} Hz")
        if paper_rms is not None:
            ax.plot([0.7 + 0.03 * (2 * j - 1)], [paper_rms[f]], "*D"[j], color=c, ms=12 - 5 * j, mec="k",
                    mew=0.5, label=f"paper, proposed, {f} Hz")
    ax.set_xlabel(r"filter constant $\tau$ [s]")
    ax.set_ylabel("RMS error [deg]")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    fig.tight_layout()
    return fig


def read_rrd_layout(path: str | os.PathLike) -> list[tuple[str, str]]:
    """``(origin, title)`` of the time-series views of a recording's blueprint, in the order it stacks them."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    views: dict[str, tuple[str, str]] = {}
    order: list[str] = []
    for store in reader.blueprints():
        for chunk in reader.stream(store=store).to_chunks():
            b = chunk.to_record_batch()
            names = b.schema.names
            if "ContainerBlueprint:contents" in names:
                order = [str(v).strip("/") for v in b.column("ContainerBlueprint:contents").to_pylist()[-1]]
            if "ViewBlueprint:space_origin" in names and "ViewBlueprint:display_name" in names:
                origin = b.column("ViewBlueprint:space_origin").to_pylist()[-1][0]
                title = b.column("ViewBlueprint:display_name").to_pylist()[-1][0]
                views[str(chunk.entity_path).strip("/")] = (str(origin).strip("/"), str(title))
    return [views[v] for v in order if v in views] or list(views.values())


def read_rrd_series(path: str | os.PathLike) -> dict[str, tuple[np.ndarray, np.ndarray, str, str]]:
    """Entity path -> ``(time [s], values, display name, colour '#rrggbb')`` of a recording's scalar series,
    read back with rerun's own reader."""
    from rerun.chunk import RrdReader

    data: dict[str, list] = {}
    style: dict[str, tuple[str, str]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        b = chunk.to_record_batch()
        entity = str(chunk.entity_path).strip("/")
        if "SeriesLines:names" in b.schema.names:
            rgba = int(b.column("SeriesLines:colors").to_pylist()[0][0])
            style[entity] = (b.column("SeriesLines:names").to_pylist()[0][0], f"#{rgba >> 8:06x}")
        elif "Scalars:scalars" in b.schema.names and "time" in chunk.timeline_names:
            t = b.column("time").cast("int64").to_numpy() * 1e-9
            v = np.array([x[0] for x in b.column("Scalars:scalars").to_pylist()])
            data.setdefault(entity, []).append((t, v))
    out = {}
    for entity, parts in data.items():
        t, v = (np.concatenate(x) for x in zip(*parts))
        name, colour = style.get(entity, (entity, "#cccccc"))
        out[entity] = (t, v, name, colour)
    return out


def plot_rerun_still(path: str | os.PathLike, time_s: float | None = None):
    """A still of a recording in the layout of rerun's viewer, drawn with matplotlib (not a screenshot): one
    time-series view per view of its blueprint, titled as there and stacked on the shared time axis, with the
    series' own names and colours; a vertical line marks the time cursor (``time_s``, default: the end)."""
    import matplotlib.pyplot as plt

    layout, series = read_rrd_layout(path), read_rrd_series(path)
    fig, axes = plt.subplots(len(layout), 1, figsize=(10, 1.9 * len(layout)), sharex=True)
    for ax, (origin, title) in zip(np.atleast_1d(axes), layout):
        for entity, (t, v, name, colour) in series.items():
            if entity.split("/", 1)[0] == origin:
                ax.plot(t, v, color=colour, lw=1.0, label=name)
                t_end = t[-1]
        ax.axvline(t_end if time_s is None else time_s, color="0.4", lw=1)
        ax.set_title(title, loc="left", fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(color="0.9", lw=0.5)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0), frameon=False)
    np.atleast_1d(axes)[-1].set_xlabel("time [s]")
    fig.tight_layout()
    return fig
