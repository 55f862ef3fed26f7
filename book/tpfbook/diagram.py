"""The block diagram of the proposed controller (after Fig. 1 of Hayashi et al., 2019)."""

from __future__ import annotations

import matplotlib.pyplot as plt
from matplotlib.patches import Circle, FancyBboxPatch

__all__ = ["block_diagram"]


def block_diagram():
    """Draw the proposed controller's blocks, signals and equation numbers; returns the figure."""
    FF, FB, PLANT, SENSE = "#d9e8f6", "#fde3c8", "#e6e6e6", "#e2f0d9"

    fig, ax = plt.subplots(figsize=(12, 5.4))
    ax.set_xlim(-0.6, 13.0)
    ax.set_ylim(-1.7, 4.6)
    ax.axis("off")

    def box(x, y, text, colour, w=1.9, h=0.9):
        """A labelled block centred at (x, y); returns its edges."""
        ax.add_patch(FancyBboxPatch((x - w / 2, y - h / 2), w, h, boxstyle="round,pad=0.03",
                                    fc=colour, ec="0.2", lw=1.2))
        ax.text(x, y, text, ha="center", va="center", fontsize=9.5)
        return {"l": x - w / 2, "r": x + w / 2, "t": y + h / 2, "b": y - h / 2, "x": x, "y": y}

    def junction(x, y, text, r=0.22):
        ax.add_patch(Circle((x, y), r, fc="white", ec="0.2", lw=1.2))
        ax.text(x, y, text, ha="center", va="center", fontsize=11)
        return {"l": x - r, "r": x + r, "t": y + r, "b": y - r, "x": x, "y": y}

    def wire(points, label=None, where=0, offset=(0, 0.12), arrow=True, ls="-", colour="0.15", **kw):
        """A polyline through ``points``, with an arrow head on its last segment."""
        xs, ys = zip(*points)
        ax.plot(xs[:-1] if arrow else xs, ys[:-1] if arrow else ys, color=colour, lw=1.3, ls=ls)
        if arrow:
            ax.annotate("", xy=points[-1], xytext=points[-2],
                        arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.3, ls=ls, shrinkA=0, shrinkB=0))
        if label:
            (x0, y0), (x1, y1) = points[where], points[where + 1]
            ax.text((x0 + x1) / 2 + offset[0], (y0 + y1) / 2 + offset[1], label, ha="center", va="bottom",
                    fontsize=10, **kw)


    inv = box(1.9, 2.0, "inverse angle model\neqs. (3)-(4)", FF)
    ff = box(5.6, 3.35, "inverse thermal model\neqs. (8), (11)", FF, w=2.2)
    e = junction(4.2, 0.75, "")
    pi = box(5.8, 0.75, "PI controller\neqs. (9)-(10)", FB)
    su = junction(7.4, 2.0, "$\\Sigma$")
    sat = box(8.75, 2.0, "saturation\neq. (13)", PLANT, w=1.5)
    act = box(10.75, 2.0, "TPF actuator\n(virtual rig)", PLANT, w=1.7, h=1.0)
    bri = box(10.75, -0.75, "bridge and amplifier\neq. (14)", SENSE, w=2.1)
    est = box(7.4, -0.75, "temperature estimator\neq. (7)", SENSE, w=2.3)

    wire([(-0.4, 2.0), (inv["l"], 2.0)], r"$\theta_d$")
    split = 3.55
    wire([(inv["r"], 2.0), (split, 2.0)], r"$\Delta T_d$", arrow=False, offset=(0.0, 0.1))
    ax.plot(split, 2.0, "o", color="0.15", ms=4)
    wire([(split, 2.0), (split, ff["y"]), (ff["l"], ff["y"])])
    wire([(split, 2.0), (split, e["y"]), (e["l"], e["y"])])
    ax.text(e["l"] - 0.12, e["y"] + 0.08, "+", ha="right", va="bottom", fontsize=11)
    wire([(e["r"], e["y"]), (pi["l"], e["y"])], r"$e$", offset=(0, 0.04))
    wire([(ff["r"], ff["y"]), (su["x"], ff["y"]), (su["x"], su["t"])], r"$u_{FF}$")
    wire([(pi["r"], pi["y"]), (su["x"], pi["y"]), (su["x"], su["b"])], r"$u_{FB}$")
    ax.text(su["x"] - 0.32, su["y"], "eq. (12)", fontsize=8.5, color="0.3", ha="right", va="center")
    wire([(su["r"], 2.0), (sat["l"], 2.0)], r"$V_d^2$", offset=(0.05, 0.1))
    wire([(sat["r"], 2.0), (act["l"], 2.0)], r"$V_{in}$", offset=(0.0, 0.08))
    wire([(act["r"], 2.0), (12.8, 2.0)], r"$\theta$", offset=(0.35, 0.08))
    wire([(act["x"], act["b"]), (bri["x"], bri["t"])], r"$R_{TPF}$", offset=(0.45, -0.1))
    wire([(bri["l"], bri["y"]), (est["r"], est["y"])], r"$R_k$", offset=(0.0, 0.06))
    wire([(est["l"], est["y"]), (e["x"], est["y"]), (e["x"], e["b"])], r"$\Delta T_{ref}$", offset=(0.1, 0.06))
    ax.text(e["x"] + 0.12, e["b"] - 0.12, "$-$", ha="left", va="top", fontsize=12)
    # the estimator also needs the drive that was applied (eq. 7 uses dV^2)
    vx = 9.7
    ax.plot(vx, 2.0, "o", color="0.15", ms=4)
    wire([(vx, 2.0), (vx, 0.35), (8.0, 0.35), (8.0, est["t"])], r"applied $V_{in}$", where=1, offset=(0.0, 0.04))
    # the measured resistance also updates the feed-forward (eq. 11)
    rx = 9.2
    wire([(rx, bri["y"]), (rx, -1.45), (12.05, -1.45), (12.05, 4.25), (ff["x"], 4.25), (ff["x"], ff["t"])],
         r"measured $R_k$ (updates eq. (11))", where=3, offset=(0.0, 0.06), ls="--", colour="#1f5f99",
         color="#1f5f99")
    ax.plot(rx, bri["y"], "o", color="0.15", ms=4)

    ax.text(-0.4, 4.35, "feed-forward", color="#1f5f99", fontsize=10, weight="bold")
    ax.text(-0.4, -1.5, "estimated-temperature feedback", color="#b35806", fontsize=10, weight="bold")
    fig.tight_layout()
    return fig
