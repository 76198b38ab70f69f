"""End-to-end tests of the `adhesion simulate` stage on tiny configs in a temporary folder."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline.cli import main
from pipeline.config import ConfigError, load_config
from pipeline.stages.simulate import DEFAULT_GRID as DEFAULT_GRID_PATH
from pipeline.stages.simulate import GridConfig, grid_specs
from pipeline.storage import read_parquet_metadata

TINY_GRID = """
duration_s: 0.5
speeds_kmh: [200.0]
irregularity_scales: [1.0]
scenarios: [constant_very_low, step_dry_to_very_low]
step_at_s: 0.25
train_sections: [S01]
unseen_sections: [S04]
repeat_passes: 1
"""

FAST_SIM = """
dt_s: 0.001
output_rate_Hz: 100.0
cutoff_Hz: 40.0
settle_s: 0.2
start_distance_m: 150.0
batch_size: 16
"""


@pytest.fixture
def configs(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text(TINY_GRID)
    sim = tmp_path / "sim.yaml"
    sim.write_text(FAST_SIM)
    return grid, sim


def test_grid_end_to_end(tmp_path, configs, capsys):
    grid, sim = configs
    out = tmp_path / "runs"
    assert main(["simulate", "--config", str(grid), "--simulator-config", str(sim), "--out", str(out)]) == 0
    files = sorted(out.glob("*.parquet"))
    # S01: reference + 2 conditions + 2 repeats; S04: reference + 2 conditions
    assert len(files) == 8
    assert not list(out.glob(".*"))  # no temporary files left behind
    df = pd.read_parquet(out / "S01_p1_step_dry_to_very_low_200kmh_sc100.parquet")
    meta = read_parquet_metadata(out / "S01_p1_step_dry_to_very_low_200kmh_sc100.parquet")
    assert len(df) == 50
    np.testing.assert_allclose(np.diff(df["time_s"]), 0.01, rtol=0, atol=1e-12)
    # Passes after the reference run within +-5 % of the nominal speed, constant within the run.
    assert abs(meta["speed_m_s"] / (200 / 3.6) - 1) <= 0.05 + 1e-12
    np.testing.assert_allclose(np.diff(df["distance_m"]), 0.01 * meta["speed_m_s"], rtol=1e-9)
    ref = read_parquet_metadata(out / "S01_p0_constant_dry_200kmh_sc100.parquet")
    assert ref["speed_m_s"] == pytest.approx(200 / 3.6, rel=1e-12) and not ref.get("degrade_fraction")
    assert df["adhesion_level"].dtype == np.int8
    assert df["adhesion_level"].iloc[0] == 0 and df["adhesion_level"].iloc[-1] == 3
    np.testing.assert_allclose(df["mu"].iloc[[0, -1]], [0.55, 0.038], rtol=1e-12)
    for k in range(1, 5):
        for q in ("lateral_creep_force_N", "creep_moment_Nm", "gravitational_force_N", "lateral_disp_m",
                  "lateral_vel_m_s", "yaw_rad", "yaw_rate_rad_s"):
            assert f"ws{k}_{q}" in df
    for j in (1, 2):
        for q in ("lateral_acc_m_s2", "lateral_disp_m", "lateral_vel_m_s", "yaw_rad", "yaw_rate_rad_s"):
            assert f"bogie{j}_{q}" in df and f"true_bogie{j}_{q}" in df
    assert {"body_lateral_disp_m", "body_lateral_vel_m_s", "body_lateral_acc_m_s2", "track_alignment_m"} <= set(df)
    assert df.notna().all().all()
    for key in ("run_id", "source", "vehicle", "section", "track_seed", "noise_seed", "pass_index",
                "speed_m_s", "speed_kmh", "irregularity_scale", "scenario", "duration_s", "sample_rate_Hz",
                "code_version"):
        assert key in meta
    assert meta["scenario"] == "step_dry_to_very_low" and meta["pass_index"] == 1 and meta["source"] == "sim"
    rep = read_parquet_metadata(out / "S01_p2_constant_very_low_200kmh_sc100.parquet")
    assert rep["degrade_fraction"] > 0 and abs(rep["speed_kmh"] / 200 - 1) <= 0.05 + 1e-12
    assert rep["noise_seed"] != meta["noise_seed"]


def test_single_run_flags_and_determinism(tmp_path, configs):
    _, sim = configs
    a, b = tmp_path / "a", tmp_path / "b"
    argv = ["simulate", "--simulator-config", str(sim), "--speed-kmh", "100", "--level", "wet",
            "--duration-s", "0.3", "--seed", "3", "--irregularity-scale", "0.5"]
    assert main(argv + ["--out", str(a)]) == 0
    assert main(argv + ["--out", str(b)]) == 0
    (fa,), (fb,) = list(a.glob("*.parquet")), list(b.glob("*.parquet"))
    assert fa.name == "S03_p1_constant_wet_100kmh_sc050.parquet"
    pd.testing.assert_frame_equal(pd.read_parquet(fa), pd.read_parquet(fb))


@pytest.mark.parametrize("argv, message", [
    (["--level", "sticky"], "unknown adhesion level"),
    (["--speed-kmh", "-5"], "--speed-kmh must be positive"),
    (["--step-to", "very_low"], "--step-to needs --step-at-s"),
])
def test_bad_flags_give_clear_error_and_write_nothing(tmp_path, configs, capsys, argv, message):
    _, sim = configs
    out = tmp_path / "runs"
    rc = main(["simulate", "--simulator-config", str(sim), "--duration-s", "0.2", "--out", str(out)] + argv)
    assert rc == 1
    assert message in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_unknown_config_key_names_the_key(tmp_path):
    bad = tmp_path / "grid.yaml"
    bad.write_text(TINY_GRID + "speeds_mph: [100]\n")
    with pytest.raises(ConfigError, match="speeds_mph"):
        load_config(GridConfig, bad)


def test_unknown_scenario_rejected(tmp_path):
    bad = tmp_path / "grid.yaml"
    bad.write_text(TINY_GRID.replace("constant_very_low", "constant_icy"))
    with pytest.raises(ConfigError, match="icy"):
        load_config(GridConfig, bad)


def test_unstable_run_raises_naming_the_run_and_writes_nothing(tmp_path, configs, capsys):
    """An absurd irregularity (x 200) drives the wheelsets beyond the flange clearance."""
    _, sim = configs
    out = tmp_path / "runs"
    rc = main(["simulate", "--simulator-config", str(sim), "--duration-s", "0.5", "--irregularity-scale", "200",
               "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1
    assert "unstable" in err and "S01_p1_constant_dry_200kmh_sc20000" in err
    assert not out.exists() or not any(out.iterdir())


def test_default_grid_has_reference_condition_and_repeat_passes():
    from pipeline.stages.simulate import DEFAULT_GRID

    specs = grid_specs(load_config(GridConfig, DEFAULT_GRID))
    passes = {(s.section, s.pass_index) for s in specs}
    assert {("S01", 0), ("S01", 1), ("S01", 2), ("S04", 0), ("S04", 1)} <= passes
    assert ("S04", 2) not in passes
    assert len({s.run_id for s in specs}) == len(specs)


def test_single_run_seed_is_the_grid_section_track():
    from pipeline.stages.simulate import single_spec

    grid = grid_specs(load_config(GridConfig, DEFAULT_GRID_PATH))
    s03 = next(s for s in grid if s.section == "S03")
    one = single_spec(200.0, "dry", 1.0, 3, 1.0)
    assert one.section == "S03" and one.track_seed == s03.track_seed


def test_output_does_not_depend_on_workers_or_batch_size(tmp_path, configs):
    """Same files (every column to 1e-9) with 1 or 2 worker processes and batches of 16 or 2 runs."""
    grid, sim = configs
    small = tmp_path / "sim_b2.yaml"
    small.write_text(FAST_SIM.replace("batch_size: 16", "batch_size: 2"))
    outs = {}
    for label, sim_cfg, workers in (("w1_b16", sim, "1"), ("w2_b16", sim, "2"), ("w2_b2", small, "2")):
        outs[label] = tmp_path / label
        assert main(["simulate", "--config", str(grid), "--simulator-config", str(sim_cfg), "--workers", workers,
                     "--out", str(outs[label])]) == 0
    names = sorted(p.name for p in outs["w1_b16"].glob("*.parquet"))
    assert len(names) == 8
    for label in ("w2_b16", "w2_b2"):
        assert sorted(p.name for p in outs[label].glob("*.parquet")) == names
        for name in names:
            ref, got = pd.read_parquet(outs["w1_b16"] / name), pd.read_parquet(outs[label] / name)
            assert list(got.columns) == list(ref.columns)
            for col in ref.columns:
                np.testing.assert_allclose(got[col].to_numpy(float), ref[col].to_numpy(float), rtol=1e-9,
                                           atol=1e-9 * np.abs(ref[col].to_numpy(float)).max(),
                                           err_msg=f"{label}/{name}: {col}")


def test_plan_batches_cover_every_run_once():
    from pipeline.sim_pool import plan_batches

    for n, bs, w in ((212, 256, 2), (212, 256, 1), (8, 16, 2), (5, 2, 3), (1, 256, 16)):
        batches = plan_batches(n, bs, w)
        covered = [i for b in batches for i in range(b.start, b.stop)]
        assert covered == list(range(n))
        assert max(b.stop - b.start for b in batches) <= bs
        if w > 1 and n >= 2 * w:
            assert len(batches) >= 2 * w  # every worker gets work, twice for balance
    assert plan_batches(0, 4, 2) == []
    with pytest.raises(ValueError):
        plan_batches(4, 0, 1)


TINY_FLEET = TINY_GRID + """
fleet_size: 3
fleet_seed: 11
track_spectra: [fra5, b176_high, b176_low, fra6]
"""


def test_fleet_grid_metadata_reaches_the_catalogue_and_does_not_depend_on_workers(tmp_path, configs):
    """A fleet grid: each run's vehicle draw and families in its file metadata and, after ingest, the catalogue."""
    from pipeline.dataset import read_catalogue

    _, sim = configs
    grid = tmp_path / "fleet.yaml"
    grid.write_text(TINY_FLEET)
    small = tmp_path / "sim_b2.yaml"
    small.write_text(FAST_SIM.replace("batch_size: 16", "batch_size: 2"))
    outs = {label: tmp_path / label for label in ("w1", "w2_b2")}
    assert main(["simulate", "--config", str(grid), "--simulator-config", str(sim), "--workers", "1",
                 "--out", str(outs["w1"])]) == 0
    assert main(["simulate", "--config", str(grid), "--simulator-config", str(small), "--workers", "2",
                 "--out", str(outs["w2_b2"])]) == 0
    names = sorted(p.name for p in outs["w1"].glob("*.parquet"))
    assert len(names) == 8
    vehicles = set()
    for name in names:
        a, b = pd.read_parquet(outs["w1"] / name), pd.read_parquet(outs["w2_b2"] / name)
        pd.testing.assert_frame_equal(a, b)   # same arithmetic whichever runs share a batch
        meta = read_parquet_metadata(outs["w1"] / name)
        vehicles.add(meta["vehicle_id"])
        assert meta["track_spectrum"] == ("fra5" if meta["section"] == "S01" else "fra6")  # S04: (4 - 1) % 4
        assert meta["damper_model"] in ("friction", "viscous", "hydraulic")
        assert meta["creep_model"] in ("polach", "kalker_she")
        assert isinstance(meta["variant_seed"], int) and meta["vehicle_params_json"].startswith("{")
        assert "body_yaw_rate_rad_s" in a and "true_body_yaw_rate_rad_s" in a
    assert len(vehicles) >= 2 and vehicles <= {"mk3-000", "mk3-001", "mk3-002", "mk3-003"}
    ds = tmp_path / "ds"
    assert main(["ingest", str(outs["w1"]), "--dataset", str(ds), "--source", "sim"]) == 0
    cat = read_catalogue(ds)
    assert cat["vehicle_id"].notna().all() and set(cat["vehicle_id"]) == vehicles
    assert set(cat["track_spectrum"]) == {"fra5", "fra6"}
    assert cat["variant_seed"].notna().all()


def test_default_grid_varies_vehicles_and_families_at_todays_size():
    """Issue 10: several vehicles and two alternatives on each family axis, on both sides of the split keys."""
    specs = grid_specs(load_config(GridConfig, DEFAULT_GRID_PATH))
    assert 220 <= len(specs) <= 240  # today's 212 + 21 interpolated runs of 60 s: dvc repro time does not grow
    train = [s for s in specs if s.section in ("S01", "S02", "S03")]
    unseen = [s for s in specs if s.section in ("S04", "S05")]
    for axis in (lambda s: s.vehicle.damper_model, lambda s: s.vehicle.creep_model, lambda s: s.track_spectrum):
        values = {axis(s) for s in specs}
        assert len(values) >= 2
        for v in values:  # leave-one-family-out: every value has training runs left when another is held out
            assert any(axis(s) == v for s in train) and any(axis(s) == v for s in unseen)
    assert len({s.vehicle.vehicle_id for s in specs}) >= 5
    # the dry reference of a cell mostly comes from another vehicle than the runs compared with it
    def cell(s):  # run ids end in the cell's nominal speed and scale: S01_p1_constant_wet_100kmh_sc050
        parts = s.run_id.split("_")
        return s.section, parts[-2], parts[-1]

    ref = {cell(s): s.vehicle.vehicle_id for s in specs if s.pass_index == 0}
    others = [s for s in specs if s.pass_index > 0]
    other_vehicle = sum(ref[cell(s)] != s.vehicle.vehicle_id for s in others)
    assert other_vehicle > 0.5 * len(others)


def test_fleet_config_is_continuous_and_large():
    from pipeline.config import CONFIG_DIR

    cfg = load_config(GridConfig, CONFIG_DIR / "simulate_fleet.yaml")
    specs = grid_specs(cfg)
    assert 1900 <= len(specs) <= 2100 and len({s.run_id for s in specs}) == len(specs)
    kmh = np.array([s.speed_m_s * 3.6 for s in specs if s.pass_index == 0])
    scale = np.array([s.irregularity_scale for s in specs])
    assert 60 <= kmh.min() and kmh.max() <= 220 and len(np.unique(np.round(kmh, 3))) > 50
    assert 0.3 <= scale.min() and scale.max() <= 1.3 and len(np.unique(scale)) > 50
    assert {s.track_spectrum for s in specs} == {"b176_low", "b176_high", "fra4", "fra5", "fra6"}
    for s in specs:  # the FRA class speed limits (and the fra4 scale cap) of the config
        lim = cfg.spectrum_limits.get(s.track_spectrum)
        if lim and s.pass_index == 0:
            assert s.speed_m_s * 3.6 <= lim[0] + 1e-9 and s.irregularity_scale <= lim[1] + 1e-12
    assert len({s.vehicle.vehicle_id for s in specs}) == 37   # mk3-000 and 36 drawn (3 of each damper x creep family)
    assert {s.pass_index for s in specs} == {0, 1, 2, 3}


def test_single_run_of_a_fleet_vehicle_on_another_spectrum(tmp_path, configs):
    """--vehicle-number / --track-spectrum: the same draw as the grid's vehicle of that number."""
    _, sim = configs
    out = tmp_path / "one"
    assert main(["simulate", "--simulator-config", str(sim), "--duration-s", "0.3", "--vehicle-number", "5",
                 "--track-spectrum", "fra6", "--out", str(out)]) == 0
    (f,) = list(out.glob("*.parquet"))
    meta = read_parquet_metadata(f)
    assert (meta["vehicle_id"], meta["damper_model"], meta["creep_model"], meta["track_spectrum"],
            meta["variant_seed"]) == ("mk3-005", "friction", "kalker_she", "fra6", 7005)  # (5-1) % 4, (5-1) // 4
    assert main(["simulate", "--simulator-config", str(sim), "--duration-s", "0.3", "--track-spectrum", "fra9",
                 "--out", str(tmp_path / "bad")]) == 1


UNSTABLE_GRID = """
duration_s: 0.5
speeds_kmh: [200.0]
irregularity_scales: [0.01, 1.0]
scenarios: [constant_very_low]
step_at_s: 0.25
train_sections: [S01]
unseen_sections: []
repeat_passes: 0
"""


@pytest.mark.parametrize("workers", ["1", "2"])
def test_unstable_runs_fail_the_call_or_are_set_aside_with_their_reason(tmp_path, workers, capsys):
    """A 0.1 mm wheelset-track limit that the scale-1.0 runs pass and the scale-0.01 runs do not
    (the displacement scales with the irregularity): by default the call fails naming the runs and the
    way out; with --unstable set-aside the stable runs are written, byte for byte as a call without
    the unstable ones writes them, and the others are listed with the simulator's reason."""
    import json
    import re

    grid = tmp_path / "grid.yaml"
    grid.write_text(UNSTABLE_GRID)
    sim = tmp_path / "sim.yaml"
    sim.write_text(FAST_SIM + "max_wheelset_lateral_m: 0.0001\n")
    base = ["simulate", "--config", str(grid), "--simulator-config", str(sim), "--workers", workers]
    assert main([*base, "--out", str(tmp_path / "fail")]) != 0
    assert re.search(r"error: simulation unstable .*_sc100.*--unstable set-aside", capsys.readouterr().err)
    assert not list((tmp_path / "fail").glob("*sc100.parquet"))
    out = tmp_path / "kept"
    assert main([*base, "--out", str(out), "--unstable", "set-aside"]) == 0
    assert "set aside 2 unstable run(s)" in capsys.readouterr().out
    kept = sorted(p.name for p in out.glob("*.parquet"))
    assert kept == ["S01_p0_constant_dry_200kmh_sc001.parquet", "S01_p1_constant_very_low_200kmh_sc001.parquet"]
    rejected = [json.loads(line) for line in (out / "rejected_runs.jsonl").read_text().splitlines()]
    assert [r["run_id"] for r in rejected] == ["S01_p0_constant_dry_200kmh_sc100", "S01_p1_constant_very_low_200kmh_sc100"]
    assert all(r["run_id"] in r["reason"] and "0.0001 m" in r["reason"] for r in rejected)
    # the stable runs alone, without the limit's victims in their batch: the same files' values
    grid.write_text(UNSTABLE_GRID.replace("[0.01, 1.0]", "[0.01]"))
    alone = tmp_path / "alone"
    assert main([*base, "--out", str(alone), "--unstable", "set-aside"]) == 0
    assert not (alone / "rejected_runs.jsonl").exists()
    for name in kept:
        pd.testing.assert_frame_equal(pd.read_parquet(out / name), pd.read_parquet(alone / name), check_exact=True)


_APART = """
import dataclasses, sys
from pipeline.sim_pool import _kernels, compile_kernels_apart, kernels_cached
from pipeline.stages.simulate import build_simulator
from railsim.scenarios import AdhesionProfile
from railsim.simulator import RunSpec
sim = build_simulator()
warm = RunSpec("w", 50.0, 0.01, AdhesionProfile.constant("dry"))
assert not kernels_cached(True)
compile_kernels_apart(sim, warm, lone=True)
assert kernels_cached(True)
sim.simulate_batch([warm] * 4)
sim.simulate_batch([warm])
for d in _kernels(True):
    hits, misses = sum(d.stats.cache_hits.values()), sum(d.stats.cache_misses.values())
    assert hits >= 1 and misses == 0, (d.py_func.__name__, hits, misses)
print("ok")
"""


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(), reason="needs fork")
def test_kernels_compiled_apart_are_loaded_from_the_cache_not_compiled_again(tmp_path):
    """With an empty numba cache (NUMBA_CACHE_DIR, a fresh clone), compile_kernels_apart's children fill it
    for every kernel the simulator runs, and the parent's own warm-up then loads each from the cache: cache
    hits, no misses (a miss would be a compile with the argument types the children did not cover)."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    out = subprocess.run([sys.executable, "-c", _APART], env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "ok"


def test_arrow_columns_are_pa_array_without_importing_pandas(tmp_path):
    """Two routes: sim_pool.arrow_column against pa.array (types, values, NaN as a value, a strided view,
    booleans), and a lone `adhesion simulate` run in a fresh interpreter that never imports pandas."""
    import os
    import subprocess
    import sys

    import pyarrow as pa

    from pipeline.sim_pool import arrow_column

    rng = np.random.default_rng(5)
    x = rng.standard_normal(101)
    x[[3, 50]] = np.nan
    cases = [x, x.astype(np.float32), x[::3], rng.integers(-4, 4, 37).astype(np.int8),
             rng.integers(0, 9, 12), np.array([], dtype=float), rng.random(9) < 0.5]
    for v in cases:
        got, ref = arrow_column(v), pa.array(v)
        assert got.type == ref.type and got.null_count == ref.null_count and len(got) == len(ref), v.dtype
        # Arrow's equals has NaN != NaN: compare the values as numpy does (NaN equal to NaN)
        np.testing.assert_array_equal(got.to_numpy(zero_copy_only=False), ref.to_numpy(zero_copy_only=False))
    assert arrow_column(x).null_count == 0  # NaN stays a value, as pa.array leaves it
    code = ("import sys; from pipeline.cli import main; "
            f"rc = main(['simulate', '--duration-s', '0.3', '--out', {str(tmp_path / 'one')!r}]); "
            "assert rc == 0; assert 'pandas' not in sys.modules, 'pandas imported'")
    repo = Path(__file__).resolve().parents[2]
    subprocess.run([sys.executable, "-c", code], check=True, cwd=repo, env={**os.environ, "PYTHONPATH": str(repo)})


def test_interpolated_cells_come_last_and_leave_the_other_runs_unchanged():
    """The interpolated_conditions runs of the default grid (issue 10: 160 km/h, irregularity 0.75) are added after
    every other run, so those keep their seeds and vehicles; each falls in the split's bands, on a training section."""
    import dataclasses

    from pipeline.splits import assign_splits, load_splits

    cfg = load_config(GridConfig, DEFAULT_GRID_PATH)
    assert cfg.interpolated_cells == [[160.0, 0.75]]
    specs = grid_specs(cfg)
    without = grid_specs(dataclasses.replace(cfg, interpolated_cells=[]))
    key = lambda s: (s.run_id, s.noise_seed, s.speed_m_s, s.track_seed, s.vehicle.vehicle_id)  # noqa: E731
    assert [key(s) for s in specs[:len(without)]] == [key(s) for s in without]
    extra = specs[len(without):]
    assert len(extra) == len(cfg.train_sections) * (1 + len(cfg.scenarios))
    assert {s.section for s in extra} == set(cfg.train_sections)
    assert all(s.irregularity_scale == 0.75 and 130 < s.speed_m_s * 3.6 < 180 for s in extra)
    # their split, from their metadata alone: interpolated_conditions (or unseen_vehicle, which comes first)
    table = pd.DataFrame({"run_id": [s.run_id for s in extra], "section": [s.section for s in extra],
                          "pass_index": [s.pass_index for s in extra], "vehicle_id": [s.vehicle.vehicle_id for s in extra],
                          "speed_m_s": [s.speed_m_s for s in extra], "irregularity_scale": [s.irregularity_scale for s in extra]})
    names = set(assign_splits(table, load_splits()))
    assert "interpolated_conditions" in names and names <= {"interpolated_conditions", "unseen_vehicle"}
    with pytest.raises(ValueError, match="interpolated_cells"):
        dataclasses.replace(cfg, interpolated_cells=[[160.0]])
