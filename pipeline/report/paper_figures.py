"""The paper's Fig. 3 from simulated run files, and how figures find their runs.

Each figure is a function ``(runs_dir, out_path, args) -> Path``, registered in
:mod:`pipeline.stages.figures`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.report.plotting import pyplot, save_png
from pipeline.storage import read_parquet_metadata


def find_run(runs_dir: Path, scenario: str, speed_kmh: float, scale: float = 1.0, section: str | None = None,
             pass_index: int | None = None) -> Path:
    """The run file of a scenario at a speed and scale (first section in name order if not given)."""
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
