"""Stage ``figures``: the paper-style figures as PNG from simulated run files.

Inputs: a folder of run files (``adhesion simulate --out DIR``). Outputs: ``<out>/<figure>.png``.
Each figure is a function ``(runs_dir, out_path, args) -> Path`` in :mod:`pipeline.report`,
registered in :data:`FIGURES`; add a figure by writing one such function and one registry line.

    adhesion figures --runs data/sim --out figures            # every registered figure
    adhesion figures --runs data/sim --out figures --figure fig3
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Callable

from pipeline.report import feature_figures, paper_figures

#: figure name -> function(runs_dir, out_path, args) -> Path
FIGURES: dict[str, Callable[[Path, Path, argparse.Namespace], Path]] = {
    "fig3": paper_figures.fig3,
    "fig4": feature_figures.fig4,
    "fig5": feature_figures.fig5,
    "fig7": feature_figures.fig7,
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
