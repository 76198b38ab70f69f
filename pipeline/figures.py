"""Paper-style figures as PNG from simulated run files.

Inputs: a folder of run files (``adhesion simulate --out DIR``). Outputs: ``<out>/<figure>.png``.
Each figure is a function ``(runs_dir, out_path, args) -> Path`` registered in :data:`FIGURES`;
add a figure by writing one such function and one registry line.

    adhesion figures --runs data/runs --out figures            # every registered figure
    adhesion figures --runs data/runs --out figures --figure fig3
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Callable

import numpy as np

log = logging.getLogger(__name__)


def find_run(runs_dir: Path, scenario: str, speed_kmh: float, scale: float = 1.0, section: str | None = None,
             pass_index: int | None = None) -> Path:
    """The run file of a scenario at a speed and scale (first section in name order if not given)."""
    from pipeline.storage import read_parquet_metadata

    runs_dir = Path(runs_dir)
    hits = []
    for path in sorted(runs_dir.glob("*.parquet")):
        meta = read_parquet_metadata(path)
        # passes after the reference run within +-5 % of the nominal speed (configs/simulate.yaml)
        if (meta.get("scenario") == scenario and abs(meta.get("speed_kmh", -1) / speed_kmh - 1) <= 0.06
                and abs(meta.get("irregularity_scale", -1) - scale) < 1e-9
                and (section is None or meta.get("section") == section)
                and (pass_index is None or meta.get("pass_index") == pass_index)):
            hits.append(path)
    if not hits:
        raise FileNotFoundError(f"{runs_dir}: no run file with scenario {scenario!r}, {speed_kmh:g} km/h, "
                                f"irregularity scale {scale:g}" + (f", section {section}" if section else ""))
    return hits[0]


def fig3(runs_dir: Path, out_path: Path, args: argparse.Namespace) -> Path:
    """Paper Fig. 3 analogue: bogie lateral acceleration and wheelset 1 creep moment, dry vs very low."""
    import pandas as pd

    from pipeline.plotting import pyplot, save_png

    plt = pyplot()

    kw = dict(speed_kmh=args.speed_kmh, scale=args.irregularity_scale, section=args.section, pass_index=1)
    dry = pd.read_parquet(find_run(runs_dir, "constant_dry", **kw))
    vlow = pd.read_parquet(find_run(runs_dir, "constant_very_low", **kw))
    t0, t1 = args.t_start_s, args.t_start_s + args.window_s
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, col, label in ((axes[0], "bogie1_lateral_acc_m_s2", "bogie 1 lateral acceleration [m/s$^2$]"),
                           (axes[1], "ws1_creep_moment_Nm", "wheelset 1 creep moment [N m]")):
        for df, name, style in ((dry, "dry", "-"), (vlow, "very low", "--")):
            sel = (df["time_s"] >= t0) & (df["time_s"] < t1)
            rms = float(np.sqrt(np.mean(df[col] ** 2)))
            ax.plot(df["time_s"][sel], df[col][sel], style, lw=0.9, label=f"{name} (RMS {rms:.3g})")
        ax.set_ylabel(label)
        ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("time [s]")
    fig.suptitle(f"Dry against very low adhesion, {args.speed_kmh:g} km/h, irregularity scale "
                 f"{args.irregularity_scale:g} (cf. paper Fig. 3)")
    fig.tight_layout()
    return save_png(fig, out_path)


def _lazy(module: str, name: str) -> Callable[[Path, Path, argparse.Namespace], Path]:
    """A figure function imported only when it is made (keeps ``adhesion --help`` fast)."""
    def make(runs_dir: Path, out_path: Path, args: argparse.Namespace) -> Path:
        import importlib

        return getattr(importlib.import_module(module), name)(runs_dir, out_path, args)

    make.__doc__ = f"{module}.{name}"
    return make


#: figure name -> function(runs_dir, out_path, args) -> Path
FIGURES: dict[str, Callable[[Path, Path, argparse.Namespace], Path]] = {
    "fig3": fig3,
    "fig4": _lazy("pipeline.figures_features", "fig4"),
    "fig5": _lazy("pipeline.figures_features", "fig5"),
    "fig7": _lazy("pipeline.figures_features", "fig7"),
}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--runs", type=Path, required=True, help="folder of simulated run files")
    p.add_argument("--out", type=Path, required=True, help="output folder for the PNG files")
    p.add_argument("--figure", action="append", choices=sorted(FIGURES), help="figure(s) to make (default: all)")
    p.add_argument("--speed-kmh", type=float, default=200.0)
    p.add_argument("--irregularity-scale", type=float, default=1.0)
    p.add_argument("--section", default=None, help="track section (default: the first found)")
    p.add_argument("--t-start-s", type=float, default=10.0, help="start of the plotted window [s]")
    p.add_argument("--window-s", type=float, default=10.0, help="length of the plotted window [s]")


def run(runs_dir: Path, out_dir: Path, names: list[str], args: argparse.Namespace) -> list[Path]:
    """Make the named figures; returns their paths."""
    if not Path(runs_dir).is_dir():
        raise FileNotFoundError(f"{runs_dir}: runs folder not found")
    return [FIGURES[name](Path(runs_dir), Path(out_dir) / f"{name}.png", args) for name in names]


def run_cli(args: argparse.Namespace) -> int:
    paths = run(args.runs, args.out, args.figure or sorted(FIGURES), args)
    for p in paths:
        print(f"adhesion figures: wrote {p}")
    return 0
