"""Matplotlib without a display, and atomic PNG writes: one place for every figure."""

from __future__ import annotations

from pathlib import Path

from pipeline.storage import atomic_path


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed), imported lazily (it costs ~0.5 s)."""
    import matplotlib  # noqa: PLC0415 (lazy: heavy, and only figure commands need it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def save_png(fig, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` to ``path`` as PNG atomically (folders created) and close it."""
    path = Path(path)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    pyplot().close(fig)
    return path
