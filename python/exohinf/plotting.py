"""Figures in the paper's layout (Figs. 3–8): (a) the four states — real (blue), estimated
(green), setpoint (red); (b) the two torques — plus the tracking error and V(t)."""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from exohinf.sim import SimResult

STATE_LABELS = ("θ1 [deg]", "θ̇1 [deg/s]", "θ2 [deg]", "θ̇2 [deg/s]")


def plot_result(result: SimResult, title: str = "") -> Figure:
    """A 4×2 figure: states x1…x4 (left); torques u1, u2, joint errors and V(t) (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.t
    fig, axes = plt.subplots(4, 2, figsize=(11, 8.5), sharex=True, constrained_layout=True)
    for i, label in enumerate(STATE_LABELS):
        ax = axes[i, 0]
        ax.plot(t, np.degrees(result.x_ref[:, i]), color="red", lw=1.2, label="setpoint")
        ax.plot(t, np.degrees(result.x[:, i]), color="blue", lw=1.0, label="real")
        ax.plot(t, np.degrees(result.x_hat[:, i]), color="green", lw=0.8, ls="--", label="estimated")
        ax.set_ylabel(label)
    axes[0, 0].legend(loc="best", fontsize=8)
    axes[0, 0].set_title("(a) states")
    for j in range(2):
        axes[j, 1].plot(t, result.u[:, j], color="blue", lw=1.0)
        axes[j, 1].set_ylabel(f"u{j + 1} = τ{j + 1} [N·m]")
    axes[0, 1].set_title("(b) control inputs")
    error = np.degrees(result.x[:, [0, 2]] - result.x_ref[:, [0, 2]])
    axes[2, 1].plot(t, error[:, 0], lw=1.0, label="θ1 − θ1d")
    axes[2, 1].plot(t, error[:, 1], lw=1.0, label="θ2 − θ2d")
    axes[2, 1].set_ylabel("error [deg]")
    axes[2, 1].legend(loc="best", fontsize=8)
    v = np.maximum(result.V, np.finfo(float).tiny)
    axes[3, 1].semilogy(t, v, color="black", lw=1.0)
    axes[3, 1].set_ylabel("V = ½ eᵀPe")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    if title:
        fig.suptitle(textwrap.fill(title, 130), fontsize=9)
    return fig


def save_result_plot(result: SimResult, path: str | Path, title: str = "") -> Path:
    """Writes the figure of ``result`` to ``path`` (PNG by its suffix) and closes it."""
    import matplotlib.pyplot as plt

    fig = plot_result(result, title)
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
