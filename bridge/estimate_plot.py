"""The picture of ``imu-bridge replay --compare A B --plot FILE.png``: both estimates over time
and their difference, from a ``Comparison``.

Left column: roll and pitch, heading (0..360 deg) and NED position of A (solid) and B (dashed).
Right column: the differences B - A of the same quantities, with the geodesic attitude angle.
matplotlib is an optional extra (``pip install 'imu-bridge[plot]'``), imported only here and
only when a plot is asked for; drawing uses the Agg canvas, so no display is needed.
"""

from __future__ import annotations

import os

import numpy as np

from bridge.estimate_compare import Comparison

INSTALL_HINT = "pip install 'imu-bridge[plot]'"
FIGURE_SIZE_IN = (13.0, 9.0)
DPI = 100
_A_STYLE = {"linewidth": 1.0}
_B_STYLE = {"linewidth": 1.0, "linestyle": "--"}


class PlotUnavailableError(RuntimeError):
    """matplotlib is not installed; the message says how to install it."""


def _break_at_wraps(time_s: np.ndarray, angle_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``time_s`` and ``angle_deg`` with a NaN point where the angle wraps (a step over 180
    deg), so a wrapped angle is drawn without a line across the plot."""
    jumps = np.flatnonzero(np.abs(np.diff(angle_deg)) > 180.0) + 1
    return np.insert(time_s, jumps, np.nan), np.insert(angle_deg, jumps, np.nan)


def plot_comparison(
    comparison: Comparison,
    path: str | os.PathLike[str],
    name_a: str = "A",
    name_b: str = "B",
) -> None:
    """Draw ``comparison`` to the PNG file ``path``; ``PlotUnavailableError`` without matplotlib,
    ``OSError`` if the file cannot be written."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise PlotUnavailableError(
            f"--plot needs matplotlib, which is not installed: {INSTALL_HINT}"
        ) from None

    aligned = comparison.aligned
    t = aligned.a.time_s
    fig = Figure(figsize=FIGURE_SIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2, sharex=True)
    fig.suptitle(f"{name_b} (dashed) against {name_a} (solid)")

    att = axes[0][0]
    for column, label in ((0, "roll"), (1, "pitch")):
        (line,) = att.plot(t, aligned.a.euler_deg[:, column], label=f"{label} A", **_A_STYLE)
        att.plot(
            t,
            aligned.b.euler_deg[:, column],
            label=f"{label} B",
            color=line.get_color(),
            **_B_STYLE,
        )
    att.set_ylabel("attitude (deg)")
    att.legend(loc="upper right", fontsize="small", ncols=2)

    head = axes[1][0]
    for series, style, label in ((aligned.a, _A_STYLE, "A"), (aligned.b, _B_STYLE, "B")):
        heading_t, heading = _break_at_wraps(t, np.mod(series.euler_deg[:, 2], 360.0))
        head.plot(heading_t, heading, label=label, color="C2", **style)
    head.set_ylabel("heading (deg)")
    head.set_ylim(0.0, 360.0)
    head.set_yticks([0, 90, 180, 270, 360])
    head.legend(loc="upper right", fontsize="small")

    pos = axes[2][0]
    for column, label in ((0, "north"), (1, "east"), (2, "down")):
        (line,) = pos.plot(t, aligned.a.position_m[:, column], label=f"{label} A", **_A_STYLE)
        pos.plot(
            t,
            aligned.b.position_m[:, column],
            label=f"{label} B",
            color=line.get_color(),
            **_B_STYLE,
        )
    pos.set_ylabel("position NED (m)")
    pos.legend(loc="upper left", fontsize="small", ncols=3)

    d_att = axes[0][1]
    d_att.plot(t, aligned.attitude_deg, label="attitude angle", color="k", linewidth=1.0)
    d_att.plot(t, aligned.euler_deg[:, 0], label="roll B - A", linewidth=1.0)
    d_att.plot(t, aligned.euler_deg[:, 1], label="pitch B - A", linewidth=1.0)
    d_att.set_ylabel("attitude difference (deg)")
    d_att.legend(loc="upper right", fontsize="small")

    d_head = axes[1][1]
    d_head.plot(*_break_at_wraps(t, aligned.euler_deg[:, 2]), color="C2", linewidth=1.0)
    d_head.set_ylim(-180.0, 180.0)
    d_head.set_yticks([-180, -90, 0, 90, 180])
    d_head.set_ylabel("heading B - A (deg)")

    d_pos = axes[2][1]
    d_pos.plot(
        t, np.linalg.norm(aligned.position_m, axis=1), color="k", linewidth=1.0, label="|B - A|"
    )
    d_pos.set_ylabel("position difference (m)")
    d_pos.legend(loc="upper left", fontsize="small")

    for ax in axes[2]:
        ax.set_xlabel("time (s, device clock)")
    for row in axes:
        for ax in row:
            ax.grid(True, linewidth=0.3)
    fig.savefig(os.fspath(path), format="png")
