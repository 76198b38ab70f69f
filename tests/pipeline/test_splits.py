"""Splits by section and pass cannot leak; reference selection never picks the run itself."""

import pandas as pd
import pytest

from pipeline.references import ReferencePolicy, select_reference
from pipeline.splits import SplitConfig, assign_splits, split_views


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


def test_leaky_split_config_is_rejected():
    with pytest.raises(ValueError, match="leak"):
        SplitConfig(train_sections=["S01"], unseen_sections=["S01"])
    with pytest.raises(ValueError, match="leak"):
        SplitConfig(train_sections=["S01"], train_passes=[1, 2], repeat_passes=[2])
