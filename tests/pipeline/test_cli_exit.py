"""pipeline.cli.entry: `python -m pipeline score` ends with a fast exit once every output is on disk.

Two routes to the same outputs: the command in a fresh process (fast exit: its printed summary must
still arrive, its files be complete) and ``cli.main`` in this one.
"""

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
from test_score_e2e import _fit_model, fleet  # noqa: F401 (the module fixture and its model)

from pipeline import cli

REPO = Path(__file__).resolve().parents[2]


def test_only_scoring_without_exit_hooks_exits_fast(monkeypatch):
    for name in (*cli._EXIT_HOOKS, "distributed"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    assert cli.can_exit_fast(["-v", "score", "--dataset", "d"])
    assert not cli.can_exit_fast(["train"]) and not cli.can_exit_fast(["retrain"]) and not cli.can_exit_fast([])
    monkeypatch.setitem(sys.modules, "mlflow", sys)  # an MLflow run is ended by an atexit hook: keep it
    assert not cli.can_exit_fast(["score"])


def test_score_process_exits_fast_with_complete_outputs(fleet, tmp_path, capsys):  # noqa: F811
    _fit_model(fleet)
    args = ["score", "--dataset", str(fleet / "ds"), "--model", str(fleet / "model"), "--workers", "1", "--no-report"]
    res = subprocess.run([sys.executable, "-m", "pipeline", *args, "--out", str(tmp_path / "proc")],
                         capture_output=True, text=True, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert res.returncode == 0, res.stderr
    assert cli.main([*args, "--out", str(tmp_path / "inproc")]) == 0
    here = capsys.readouterr().out
    assert "FLAG: 1 run(s) scored without a dry reference" in res.stdout  # flushed before the exit
    # the first line has the elapsed time, the last names the out folder
    assert res.stdout.splitlines()[1:-1] == here.splitlines()[1:-1] and len(res.stdout.splitlines()) > 3
    for name in ("windows.parquet", "sections.parquet", "timeline.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "proc" / name),
                                      pd.read_parquet(tmp_path / "inproc" / name))
    assert not [p for p in (tmp_path / "proc").rglob(".*")]  # every atomic write (.NAME.PID.*) was renamed


def test_dask_used_only_by_engines_all_closed_exits_fast(monkeypatch):
    import distributed  # noqa: F401

    from pipeline import engines

    monkeypatch.delitem(sys.modules, "mlflow", raising=False)
    monkeypatch.setattr(engines, "_OPEN_DASK", set())
    monkeypatch.setattr(engines, "_CLOSED_DASK", [0])
    assert not cli.can_exit_fast(["score"])  # distributed loaded, no engine of ours: its atexit hooks run
    with engines.make_engine("dask", n_workers=1, processes=False) as engine:
        assert dict(engine.map_unordered(abs, [-2])) == {0: 2}
        assert not cli.can_exit_fast(["score"])  # a cluster still open
    assert cli.can_exit_fast(["score"])
    monkeypatch.setitem(sys.modules, "mlflow", sys)
    assert not cli.can_exit_fast(["score"])


def test_dask_score_process_exits_fast_quietly_leaving_no_worker(fleet, tmp_path, capsys):  # noqa: F811
    """A LocalCluster of forked worker processes, then the fast exit: the same tables as the local engine in this
    process, no distributed INFO lines on stderr, and no process of its group left once it has exited."""
    _fit_model(fleet)
    args = ["score", "--dataset", str(fleet / "ds"), "--model", str(fleet / "model"), "--workers", "2", "--no-report"]
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", *args, "--engine", "dask", "--out",
                             str(tmp_path / "dask")], cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    out, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert "distributed" not in err and "INFO" not in err, err  # distributed's INFO lines went through our handler
    assert "engine dask" in out.splitlines()[0]
    try:  # the LocalCluster's workers (forked into the command's process group) were stopped and joined
        os.killpg(proc.pid, 0)
        left = True
    except ProcessLookupError:
        left = False
    assert not left, "a process of the dask scoring command outlived it"
    assert cli.main([*args, "--engine", "local", "--out", str(tmp_path / "local")]) == 0
    capsys.readouterr()
    for name in ("windows.parquet", "sections.parquet", "timeline.parquet"):
        pd.testing.assert_frame_equal(pd.read_parquet(tmp_path / "dask" / name),
                                      pd.read_parquet(tmp_path / "local" / name), check_exact=True)
