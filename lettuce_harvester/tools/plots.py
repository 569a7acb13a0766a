"""PNG plots of a run: the paper's Fig. 5 (tip path over the heads) and Figs. 6-8 (d_lc
histograms with 5 mm bins). matplotlib is imported only here, with the Agg backend."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..sim.field import Field


def _plt():  # noqa: ANN202 - matplotlib.pyplot module
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trajectory(path: Path, fld: Field, tips: dict[str, np.ndarray]) -> None:
    """Fig. 5: harvest unit tip paths (one per controller) against the heads and weeds."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(5, 7))
    ax.scatter(fld.lettuce[:, 0], fld.lettuce[:, 1], s=80, c="green", marker="o",
               label="lettuce", zorder=3)
    if len(fld.weeds):
        ax.scatter(fld.weeds[:, 0], fld.weeds[:, 1], s=30, c="olive", marker="x", label="weeds")
    for name, tip in tips.items():
        ax.plot(tip[:, 0], tip[:, 1], lw=1.2, label=name)
    ax.set_xlabel("x (m, lateral)")
    ax.set_ylabel("y (m, along the row)")
    ax.set_title(f"Harvest unit tip trajectory: {fld.name}")
    ax.legend(loc="best", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_histogram(path: Path, d_lc_m: list[float | None], title: str) -> None:
    """Figs. 6-8: histogram of d_lc with 0.005 m bins."""
    plt = _plt()
    d = np.array([v for v in d_lc_m if v is not None], dtype=float)
    lim = max(0.03, float(np.abs(d).max()) + 0.005) if len(d) else 0.03
    edges = np.arange(-np.ceil(lim / 0.005) * 0.005, lim + 0.005, 0.005)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.hist(d, bins=edges, color="tab:blue", edgecolor="black")
    ax.set_xlabel("d_lc (m)")
    ax.set_ylabel("heads")
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
