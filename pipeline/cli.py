"""The ``adhesion`` command line: one subcommand per pipeline stage.

Each stage module registered in :data:`COMMANDS` (``pipeline/stages/``) provides
``add_arguments(parser)`` and ``run_cli(args) -> int``. Only the chosen
subcommand's module is imported (a stage pulls in pandas, scipy and friends),
and stages import torch, mlflow and dask lazily, so ``adhesion --help`` is fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys

# Offline by default: no MLflow telemetry, no DVC analytics.
os.environ.setdefault("MLFLOW_DISABLE_TELEMETRY", "true")
os.environ.setdefault("DVC_NO_ANALYTICS", "1")

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "simulate": ("pipeline.stages.simulate", "simulate Mk.3 runs (one from flags, or a grid from --config)"),
    "ingest": ("pipeline.stages.ingest", "ingest simulator and logger runs into the partitioned dataset"),
    "inspect": ("pipeline.stages.inspect", "show what ingest sees in an export and write a draft channel map"),
    "features": ("pipeline.stages.featurize", "build the window feature table (S&G, KBF, statistics)"),
    "train": ("pipeline.stages.train", "train a classifier on the feature table (tracked in MLflow)"),
    "evaluate": ("pipeline.stages.evaluate", "evaluate trained models on leak-free splits"),
    "promote": ("pipeline.stages.promote", "move the MLflow 'champion' alias to a model version"),
    "score": ("pipeline.stages.score", "score track sections in batch (local processes or Dask)"),
    "retrain": ("pipeline.stages.retrain", "scheduled retraining with guarded champion/challenger promotion"),
    "wsp-events": ("pipeline.stages.wsp_events", "turn WSP braking telemetry into an events file (labels for retrain)"),
    "figures": ("pipeline.stages.figures", "make the paper-style figures (Figs. 3, 4, 5, 7) as PNG"),
    "dataset": ("pipeline.stages.dataset", "check a dataset's catalogue against its run files, or rebuild it (repair)"),
}


#: subcommands that may end their process with ``os._exit`` (:func:`entry`): each output is written, flushed
#: (fsync) and renamed before ``main`` returns, and nothing of theirs runs at exit
FAST_EXIT = frozenset({"score"})
#: modules whose atexit hooks must run (an MLflow run is ended by one): their presence keeps the normal exit;
#: distributed's (a cluster or client left open is closed by one) too, unless it was used only by engines of
#: ``pipeline.engines``, all closed (``dask_engines_closed``: workers stopped and joined)
_EXIT_HOOKS = ("mlflow",)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; with ``only``, just that subcommand's module is imported.

    Importing a stage module pulls in pandas, scipy and friends (seconds), so
    ``adhesion --help`` and each subcommand import only what they need.
    """
    parser = argparse.ArgumentParser(
        prog="adhesion",
        description="Low wheel/rail adhesion detection pipeline (Mk.3 coach, RSSB T959 methods).",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=help_text)
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # stage not built yet
            raise
        p = sub.add_parser(name, help=help_text, description=(module.__doc__ or help_text).strip().split("\n\n")[0])
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def _command_in(argv: list[str]) -> str:
    """The subcommand named in ``argv`` ('' when none)."""
    return next((a for a in argv if a in COMMANDS), "")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(only=_command_in(argv))
    args = parser.parse_args(argv)
    level = [logging.WARNING, logging.INFO, logging.DEBUG][min(args.verbose, 2)]
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args._module.run_cli(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, OSError) as exc:
        # Known user-facing errors: one clear line, no traceback (use -vv for it).
        if args.verbose >= 2:
            raise
        print(f"adhesion {args.command}: error: {exc}", file=sys.stderr)
        return 1


def can_exit_fast(argv: list[str]) -> bool:
    """Whether the process may end with ``os._exit`` after ``main(argv)`` returned (:data:`FAST_EXIT`)."""
    if _command_in(argv) not in FAST_EXIT or any(m in sys.modules for m in _EXIT_HOOKS):
        return False
    if "distributed" not in sys.modules:
        return True
    engines = sys.modules.get("pipeline.engines")
    return engines is not None and engines.dask_engines_closed()


def entry(argv: list[str] | None = None) -> None:
    """``main`` as a process: the exit status, and for :data:`FAST_EXIT` commands a fast exit.

    The interpreter's own exit after a scoring call (its modules, pandas, pyarrow and numpy, torn down
    one by one and the garbage collected) took 0.6-1.2 s wall, a third of a one-run call's start-up
    (docs/scoring.md). Once ``main`` has returned every output file is complete on disk, so after
    flushing stdout, stderr and the log handlers the process ends at once (``os._exit``).
    """
    argv = sys.argv[1:] if argv is None else list(argv)
    code = main(argv)
    if can_exit_fast(argv):
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
