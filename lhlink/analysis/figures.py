"""The paper's figures as PNG images: Fig. 6's accuracy box plot, and per-file aligned tracks.

Drawn on matplotlib ``Figure`` objects with the Agg canvas, never through
pyplot: importing or calling this changes no global plotting state (a
notebook's backend stays what it was). Each returns the PNG's bytes; the
caller writes them (as ``lhlink.protocol.output`` writes every file).
"""
from __future__ import annotations

import io

import numpy as np

from .folders import FileResult, FolderResult


def _figure(**kwargs):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(**kwargs)
    FigureCanvasAgg(fig)
    return fig


def _png(fig, dpi: int) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)
    return buffer.getvalue()


def accuracy_boxplot(results: list[FolderResult]) -> bytes | None:
    """Fig. 6: the Euclidean error of every aligned point, one box per folder."""
    data = [(r.name, np.concatenate([f.alignment.error_m for f in r.files if f.alignment]))
            for r in results if any(f.alignment for f in r.files)]
    if not data:
        return None
    fig = _figure(figsize=(max(6, 1.3 * len(data)), 4.5))
    ax = fig.subplots()
    ax.boxplot([d[1] * 100 for d in data], whis=(0, 100))
    ax.set_xticks(range(1, len(data) + 1), [d[0].replace("_", "\n") for d in data], fontsize=8)
    ax.set_ylabel("Euclidean error [cm]")
    ax.set_title("Accuracy after spatiotemporal alignment")
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _png(fig, 120)


def aligned_track(folder: FolderResult, file: FileResult) -> bytes | None:
    """x, y, z of the aligned estimates over the mocap track, and the error over time."""
    a = file.alignment
    if a is None:
        return None
    fig = _figure(figsize=(9, 8))
    axes = fig.subplots(4, 1, sharex=True)
    mocap_t = (file.mocap.t_ms - file.mocap.t_ms[0]) / 1000
    for k, axis in enumerate("xyz"):
        ax = axes[k]
        ax.plot(mocap_t, file.mocap.position @ np.eye(3)[k], "g-", lw=1, label="motion capture")
        ax.plot(a.t_s, a.estimate[:, k], ".", ms=2, label=f"Lighthouse ({file.series.kind})")
        ax.set_ylabel(f"{axis} [m]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[3].plot(a.t_s[a.valid], a.error_m * 100, ".", ms=2, color="tab:red")
    axes[3].set_ylabel("error [cm]")
    axes[3].set_xlabel("time [s] (mocap clock)")
    fig.suptitle(f"{folder.name}/{file.name}: mean {a.mean_error_m * 100:.2f} cm, offsets "
                 f"{a.offsets_ms[0]:+.2f} / {a.offsets_ms[1]:+.2f} ms")
    fig.tight_layout()
    return _png(fig, 110)
