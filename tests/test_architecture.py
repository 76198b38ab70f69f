"""The architecture holds: import-linter's layer contracts, every pipeline module in a layer,
no oversized pipeline module, and dvc.yaml deps that cover what each stage really imports."""

from __future__ import annotations

import configparser
import subprocess
import sys
from pathlib import Path

import grimp
import pytest
import yaml

from pipeline.cli import COMMANDS

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("railsim", "features", "models", "pipeline")
MAX_PIPELINE_LINES = 400  # split a pipeline module before it grows past this (docs/architecture.md)


@pytest.fixture(scope="module")
def graph():
    return grimp.build_graph(*PACKAGES)


def _contracts() -> configparser.ConfigParser:
    cfg = configparser.ConfigParser()
    cfg.read(REPO / ".importlinter")
    return cfg


def test_import_linter_contracts_are_kept():
    # In a subprocess: import-linter reconfigures logging, which would disable this process's loggers.
    code = ("import sys; from importlinter.cli import lint_imports; "
            "sys.exit(lint_imports(config_filename='.importlinter', no_cache=True, no_logo=True))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_every_pipeline_module_sits_in_a_layer(graph):
    section = _contracts()["importlinter:contract:pipeline-layers"]
    layered = {name.strip() for line in section["layers"].split("\n") for name in line.replace("|", ":").split(":")
               if name.strip()}
    children = {m.split(".")[1] for m in graph.modules if m.startswith("pipeline.") and m.count(".") >= 1}
    assert children - layered == set(), "new pipeline modules must be added to a layer in .importlinter"
    assert layered - children == set(), ".importlinter names modules that do not exist"


def test_stage_modules_are_independent_and_complete(graph):
    listed = {m.strip() for m in _contracts()["importlinter:contract:stages-independent"]["modules"].split("\n")
              if m.strip()}
    stages = {m for m in graph.modules if m.startswith("pipeline.stages.")}
    assert listed == stages
    assert {module for module, _ in COMMANDS.values()} == stages  # one stage per subcommand, no more


def test_no_pipeline_module_over_the_size_limit():
    sizes = {str(p.relative_to(REPO)): len(p.read_text().splitlines()) for p in (REPO / "pipeline").rglob("*.py")}
    assert {p: n for p, n in sizes.items() if n > MAX_PIPELINE_LINES} == {}


def _module_file(module: str) -> str:
    path = REPO / Path(*module.split("."))
    return str((path / "__init__.py" if path.is_dir() else path.with_suffix(".py")).relative_to(REPO))


def _stage_module(cmd: str) -> str:
    words = cmd.split()
    assert words[0] == "adhesion", cmd
    return COMMANDS[words[1]][0]


#: the pipelines: the default one and the fleet grid experiment's (its paths are relative to fleet/)
DVC_FILES = ("dvc.yaml", "fleet/dvc.yaml")


def _dvc_stages():
    for dvc_file in DVC_FILES:
        folder = (REPO / dvc_file).parent
        stages = yaml.safe_load((REPO / dvc_file).read_text())["stages"]
        for name, stage in stages.items():
            body = stage.get("do", stage)
            # deps as paths from the repository root, whichever folder the dvc.yaml sits in
            deps = [str((folder / d).resolve().relative_to(REPO)) for d in body.get("deps", [])]
            yield f"{dvc_file}:{name}", body["cmd"], deps


@pytest.mark.parametrize("name, cmd, deps", list(_dvc_stages()), ids=[s[0] for s in _dvc_stages()])
def test_dvc_deps_cover_the_stage_imports(graph, name, cmd, deps):
    """Every project module the stage's command imports, directly or not, is a dep (file or folder)."""
    module = _stage_module(cmd)
    needed = {_module_file(m) for m in graph.find_upstream_modules(module) | {module}}
    dep_paths = [d.rstrip("/") for d in deps]

    def covered(path: str) -> bool:
        return any(path == d or path.startswith(d + "/") for d in dep_paths)

    missing = sorted(p for p in needed if not covered(p))
    assert missing == [], f"stage {name!r} does not list: {', '.join(missing)}"


def test_the_fleet_pipeline_runs_the_default_stages_on_existing_configs():
    """fleet/dvc.yaml: the same stages and subcommands as dvc.yaml, each --config/--splits file it names exists,
    and every dep outside fleet/ exists (a renamed module or config would otherwise surface only at repro)."""
    root = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    fleet = yaml.safe_load((REPO / "fleet/dvc.yaml").read_text())["stages"]
    assert list(fleet) == list(root)
    for name, stage in fleet.items():
        words = stage["cmd"].split()
        assert words[:2] == root[name]["cmd"].split()[:2], name
        for flag in ("--config", "--splits"):
            if flag in words:
                assert (REPO / "fleet" / words[words.index(flag) + 1]).is_file(), (name, flag)
        for dep in stage["deps"]:
            if dep.startswith("../"):
                assert (REPO / "fleet" / dep).exists(), (name, dep)
