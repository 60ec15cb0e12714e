"""Matplotlib figures of a run (Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dashvo.outputs import write_with  # noqa: E402


def plot_trajectory(path: str | Path, positions: np.ndarray, title: str, unit: str = "units",
                    lost: np.ndarray | None = None) -> Path:
    """Top-down view (x right, z forward) of `positions` (N, 3), start and end marked;
    `lost` (N,) bool marks frames where tracking was lost."""
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    x, z = positions[:, 0], positions[:, 2]
    ax.plot(x, z, color="tab:blue", lw=1.8, label="dashvo")
    if lost is not None and lost.any():
        ax.scatter(x[lost], z[lost], s=10, color="tab:red", zorder=3, label="tracking lost")
    ax.scatter([x[0]], [z[0]], s=70, marker="o", color="tab:green", zorder=4, label="start")
    ax.scatter([x[-1]], [z[-1]], s=90, marker="X", color="black", zorder=4, label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"x, right [{unit}]")
    ax.set_ylabel(f"z, forward [{unit}]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()

    def save(tmp: Path) -> None:
        fig.savefig(tmp, format="png")

    try:
        return write_with(path, save)
    finally:
        plt.close(fig)
