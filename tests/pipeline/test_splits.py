"""Splits by section and pass cannot leak; reference selection never picks the run itself."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fleet_synthetic import DAMPERS, SPECTRA, fleet_splits, fleet_table

from pipeline.config import ConfigError
from pipeline.references import ReferencePolicy, select_reference
from pipeline.splits import TEST_SPLITS, SplitConfig, assign_splits, family_folds, split_views, unit_hash


def _catalogue():
    rows = []
    for section in ("S01", "S04"):
        for speed in (27.78, 55.56):
            for scale in (0.5, 1.0):
                for pass_index, scenario in ((0, "constant_dry"), (1, "constant_dry"), (1, "constant_wet"),
                                             (2, "constant_dry")):
                    rows.append(dict(run_id=f"{section}-{speed:.0f}-{scale}-{pass_index}-{scenario}", section=section,
                                     speed_m_s=speed * (1.03 if pass_index == 2 else 1.0), irregularity_scale=scale,
                                     pass_index=pass_index, scenario=scenario, source="sim"))
    return pd.DataFrame(rows)


def test_reference_is_dry_same_section_nearest_speed_never_itself():
    cat = _catalogue()
    for row in cat.to_dict("records"):
        ref = select_reference(cat, row)
        assert ref is not None and ref != row["run_id"]
        r = cat.set_index("run_id").loc[ref]
        assert r["section"] == row["section"] and r["scenario"] == "constant_dry"
        assert r["irregularity_scale"] == row["irregularity_scale"]
        assert abs(r["speed_m_s"] / row["speed_m_s"] - 1) <= 0.10
        if row["pass_index"] != 0:
            assert r["pass_index"] == 0  # the dedicated reference pass wins ties


def test_no_reference_when_section_unknown_or_speed_too_far():
    cat = _catalogue()
    assert select_reference(cat, dict(run_id="x", section="S99", speed_m_s=27.78, irregularity_scale=1.0)) is None
    assert select_reference(cat, dict(run_id="x", section="S01", speed_m_s=40.0, irregularity_scale=1.0),
                            policy=ReferencePolicy(max_speed_difference=0.05)) is None


def test_splits_do_not_overlap_and_views_cover_speeds():
    cat = _catalogue()
    table = cat.loc[cat.index.repeat(3)].reset_index(drop=True).assign(misalignment_s=0.0)
    mis = table[table["pass_index"] == 2].assign(misalignment_s=1.0)
    table = pd.concat([table, mis], ignore_index=True)
    cfg = SplitConfig(train_sections=["S01"], train_passes=[0, 1], repeat_passes=[2], unseen_sections=["S04"])
    names = assign_splits(table, cfg)
    train_runs = set(table.loc[names == "train", "run_id"])
    for split in ("repeat_track", "unseen_track", "misaligned_1s"):
        assert train_runs.isdisjoint(set(table.loc[names == split, "run_id"])), split
    assert set(table.loc[names == "unseen_track", "section"]) == {"S04"}
    views = split_views(table, cfg)
    assert {"repeat_track@100kmh", "repeat_track@200kmh", "unseen_track@scale0.5"} <= set(views)
    assert len(views["repeat_track@100kmh"]) + len(views["repeat_track@200kmh"]) == len(views["repeat_track"])


def test_breakdowns_of_too_few_runs_are_dropped_and_their_windows_stay_in_the_split():
    # one more repeat pass alone at 240 km/h (nearest-50 band 250), as the fleet grid's 220 km/h cells jittered
    # to 225-231 km/h made one-run @250kmh breakdowns that decided the worst split (docs/models.md)
    cat = _catalogue()
    extra = cat[cat["run_id"] == "S01-28-1.0-2-constant_dry"].assign(run_id="S01-240kmh-2", speed_m_s=240 / 3.6)
    table = pd.concat([cat, extra], ignore_index=True)
    table = table.loc[table.index.repeat(3)].reset_index(drop=True)
    every = SplitConfig(train_sections=["S01"], train_passes=[0, 1], repeat_passes=[2], unseen_sections=["S04"])
    assert every.breakdown_min_runs == 1  # the default: every breakdown, as before
    v1, v2 = split_views(table, every), split_views(table, replace(every, breakdown_min_runs=2))
    assert table.iloc[v1["repeat_track@250kmh"]]["run_id"].nunique() == 1
    assert set(v1) - set(v2) == {"repeat_track@250kmh"}  # every other breakdown holds >= 2 runs
    for name, rows in v2.items():
        np.testing.assert_array_equal(rows, v1[name])
    assert "S01-240kmh-2" in set(table.iloc[v2["repeat_track"]]["run_id"])
    with pytest.raises(ValueError, match="breakdown_min_runs"):
        replace(every, breakdown_min_runs=0)


def test_leaky_split_config_is_rejected():
    with pytest.raises(ValueError, match="leak"):
        SplitConfig(train_sections=["S01"], unseen_sections=["S01"])
    with pytest.raises(ValueError, match="leak"):
        SplitConfig(train_sections=["S01"], train_passes=[1, 2], repeat_passes=[2])


# --------------------------------------------------------------------------- issue 10: the fleet splits
@pytest.fixture(scope="module")
def fleet():
    return fleet_table(np.random.default_rng(20261216), windows=2)


def _runs(table, names, split):
    return set(table.loc[names == split, "run_id"])


def test_fleet_splits_no_run_in_two_splits_and_nothing_held_out_trains(fleet):
    cfg = fleet_splits()
    names = assign_splits(fleet, cfg)
    # every window of a run has the same split: no run is in two splits
    assert (fleet.assign(split=names).groupby("run_id")["split"].nunique() == 1).all()
    present = set(names) - {""}
    assert {"train", "validation", *TEST_SPLITS} <= present
    train = _runs(fleet, names, "train")
    val = _runs(fleet, names, "validation")
    for split in present - {"train", "validation"}:
        assert train.isdisjoint(_runs(fleet, names, split)) and val.isdisjoint(_runs(fleet, names, split)), split
    assert train.isdisjoint(val)
    t = fleet[names == "train"]
    # held-out vehicle, sections and condition bands never train
    assert "mk3-007" not in set(t["vehicle_id"]) and set(t["section"]) <= {"S01", "S02"}
    assert not ((t["speed_m_s"] * 3.6 > 130) & (t["speed_m_s"] * 3.6 < 180)).any()
    assert not ((t["irregularity_scale"] > 0.6) & (t["irregularity_scale"] < 0.9)).any()
    # the 160 km/h and 0.75 runs on training sections of training vehicles are interpolated_conditions
    inter = fleet[names == "interpolated_conditions"]
    assert set(np.round(inter["speed_m_s"] * 3.6 / 10) * 10) | set(inter["irregularity_scale"]) >= {160.0, 0.75}
    assert set(fleet.loc[names == "unseen_vehicle", "vehicle_id"]) == {"mk3-007"}
    # validation: about 20 % of the training-pass runs (hashed), only from training sections and passes
    v = fleet[names == "validation"]
    assert set(v["section"]) <= {"S01", "S02"} and set(v["pass_index"]) <= {0, 1}
    frac = len(val) / (len(val) + len(train))
    assert 0.15 < frac < 0.25, frac  # binomial: n ~ 300 runs, 3 sigma ~ 0.07


def test_validation_by_vehicle_holds_whole_vehicles(fleet):
    cfg = fleet_splits(validation={"by": "vehicle", "fraction": 0.3, "seed": 1})
    names = assign_splits(fleet, cfg)
    val_vehicles = set(fleet.loc[names == "validation", "vehicle_id"])
    assert val_vehicles and val_vehicles.isdisjoint(set(fleet.loc[names == "train", "vehicle_id"]))


def test_validation_and_unseen_vehicle_draws_are_independent_with_one_seed():
    vehicles = pd.DataFrame({"run_id": [f"r{i}" for i in range(400)], "vehicle_id": [f"v{i}" for i in range(400)],
                             "section": "S01", "pass_index": 1, "speed_m_s": 27.8, "irregularity_scale": 1.0})
    cfg = fleet_splits(validation={"by": "vehicle", "fraction": 0.15, "seed": 0},
                       unseen_vehicle={"vehicles": [], "fraction": 0.2, "seed": 0}, train_sections=["S01"])
    counts = assign_splits(vehicles, cfg).value_counts()
    # independent draws: about 20 % unseen, and 15 % of the other 80 % validation (binomial, n = 400)
    assert 50 < counts["unseen_vehicle"] < 110 and 25 < counts["validation"] < 75, counts.to_dict()


def test_hash_draw_is_stable_when_keys_are_added(rng):
    keys = pd.Series([f"run{i}" for i in range(2000)])
    h = unit_hash(keys, seed=3)
    more = unit_hash(pd.concat([keys, pd.Series(["new1", "new2"])], ignore_index=True), seed=3)
    assert np.array_equal(h.to_numpy(), more.to_numpy()[:2000])  # no run moves when the table grows
    assert 0.17 < (h < 0.2).mean() < 0.23  # binomial, n = 2000: 3 sigma = 0.027
    assert not np.array_equal(h.to_numpy(), unit_hash(keys, seed=4).to_numpy())


def test_unseen_vehicle_fraction_never_takes_the_nominal_vehicle(fleet):
    cfg = fleet_splits(unseen_vehicle={"vehicles": [], "fraction": 0.99, "never": ["mk3-000"]})
    names = assign_splits(fleet, cfg)
    assert set(fleet.loc[names == "train", "vehicle_id"]) == {"mk3-000"}


def test_a_fold_for_every_family_value_and_none_of_it_in_training(fleet):
    cfg = fleet_splits()
    folds, skipped = family_folds(fleet, cfg)
    assert skipped == []
    expected = {f"unseen_family:damper_model={d}" for d in DAMPERS} | {f"unseen_family:track_spectrum={s}"
                                                                         for s in SPECTRA} \
        | {"unseen_family:creep_model=polach", "unseen_family:creep_model=kalker_she"}
    assert {f.name for f in folds} == expected
    full = assign_splits(fleet, cfg)
    for f in folds:
        seen = fleet[f.keep]
        sub = assign_splits(seen.reset_index(drop=True), cfg)
        # the fold's training set (what training.run sees) has no window of the held-out family ...
        assert f.value not in set(seen.loc[sub.to_numpy() == "train", f.axis])
        # ... and splits exactly like the full table (a run's split depends on itself only)
        assert np.array_equal(sub.to_numpy(), full[f.keep].to_numpy())
        test = fleet.iloc[f.test]
        assert set(test[f.axis]) == {f.value} and set(full.iloc[f.test]) <= set(TEST_SPLITS)
        assert set(test["run_id"]).isdisjoint(set(seen["run_id"]))
        val = fleet.iloc[f.validation]
        assert f.value not in set(val[f.axis]) and set(full.iloc[f.validation]) == {"validation"}


def test_no_family_columns_no_folds_and_splits_as_before():
    cat = _catalogue()
    table = cat.loc[cat.index.repeat(2)].reset_index(drop=True).assign(misalignment_s=0.0)
    old = SplitConfig(train_sections=["S01"], unseen_sections=["S04"])
    new = fleet_splits(train_sections=["S01"], unseen_sections=["S04"], validation={"fraction": 0.0},
                       interpolated_conditions={})
    assert family_folds(table, new) == ([], [])
    assert np.array_equal(assign_splits(table, old).to_numpy(), assign_splits(table, new).to_numpy())


def test_fold_skipped_when_an_axis_has_one_value(fleet):
    one = fleet.assign(creep_model="polach")
    folds, skipped = family_folds(one, fleet_splits(unseen_family={"axes": ["creep_model"]}))
    assert folds == [] and len(skipped) == 1 and "creep_model=polach" in skipped[0]


def test_bad_split_config_names_the_key():
    with pytest.raises(ConfigError, match="validation.by"):
        fleet_splits(validation={"by": "section"})
    with pytest.raises(ConfigError, match="speed_bands_kmh"):
        fleet_splits(interpolated_conditions={"speed_bands_kmh": [[180, 130]]})
    with pytest.raises(ConfigError, match="test_splits"):
        fleet_splits(unseen_family={"axes": ["damper_model"], "test_splits": ["train"]})
