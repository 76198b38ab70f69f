"""The features stage on real simulator output: reference handling, the raw-only path, S&G sign."""

import dataclasses

import numpy as np
import pandas as pd
import pytest

from pipeline.config import CONFIG_DIR, load_vehicle
from pipeline.feature_config import load_featurize_config, with_noise_densities
from pipeline.feature_table import featurize_run
from pipeline.stages.simulate import build_simulator, single_spec


@pytest.fixture(scope="module")
def runs():
    """A dry and a very-low 200 km/h run over the same section (12 s each, seeded)."""
    sim = build_simulator()
    specs = [dataclasses.replace(single_spec(200.0, level, 12.0, seed=3, scale=1.0), run_id=f"r_{level}")
             for level in ("dry", "very_low")]
    results = sim.simulate(specs)
    return {r.metadata["run_id"]: (r.to_frame(), r.metadata) for r in results}


@pytest.fixture(scope="module")
def cfg():
    c = with_noise_densities(load_featurize_config(), CONFIG_DIR / "sensors.yaml")
    return dataclasses.replace(c, misalignments_s=[])


def test_very_low_is_weaker_than_its_dry_reference(runs, cfg):
    (dry, dmeta), (vlow, vmeta) = runs["r_dry"], runs["r_very_low"]
    f = featurize_run(vlow, vmeta, dry, dmeta, cfg, load_vehicle())
    t = f.table
    assert t["has_reference"].all() and (t["reference_run_id"] == "r_dry").all()
    assert (t["label"] == 3).all() and np.allclose(t["label_fraction"], 1.0)
    # docs/design.md 4 / paper Fig. 7: M < 0 when the current run is weaker than the reference; on our simulator
    # the bogie accelerometer reads about -0.5 at very low against dry (docs/features.md).
    m = t["sg_magnitude__bogie1_lateral_acc_m_s2"]
    assert m.median() < -0.3
    # the same run against itself is M = P = 0 in every window (invariant of eqs. 5-10)
    same = featurize_run(dry, dmeta, dry, dmeta, cfg, load_vehicle()).table
    np.testing.assert_allclose(same["sg_magnitude__bogie1_lateral_acc_m_s2"], 0.0, atol=1e-12)
    np.testing.assert_allclose(same["sg_phase__bogie1_lateral_acc_m_s2"], 0.0, atol=1e-6)


def test_raw_only_path_gives_the_same_windows(runs, cfg):
    (dry, dmeta), (vlow, vmeta) = runs["r_dry"], runs["r_very_low"]
    full = featurize_run(vlow, vmeta, dry, dmeta, cfg, load_vehicle())
    raw_only = featurize_run(vlow, vmeta, dry, dmeta, cfg, load_vehicle(), tabular=False)
    np.testing.assert_array_equal(full.raw, raw_only.raw)
    assert full.table["has_kbf"].all() and not raw_only.table["has_kbf"].any()  # says what it skipped
    for col in raw_only.table.columns.drop("has_kbf"):
        assert col in full.table
        np.testing.assert_array_equal(full.table[col].to_numpy(), raw_only.table[col].to_numpy())
    assert not any(c.startswith(("sg_", "kbf_", "rms__")) for c in raw_only.table.columns)
    # raw windows: each channel, then its aligned reference; 5 s at 50 Hz
    assert full.raw.shape == (len(full.table), 2 * len(cfg.raw_channels), 250)


def test_without_reference_only_reference_free_features(runs, cfg):
    vlow, vmeta = runs["r_very_low"]
    t = featurize_run(vlow, vmeta, None, None, cfg, load_vehicle()).table
    assert not t["has_reference"].any() and (t["reference_run_id"] == "").all()
    assert t.filter(like="sg_magnitude__").isna().all().all()
    assert np.isfinite(t["kbf_M_rms__ws1_Nm"]).all() and np.isfinite(t["rms__bogie1_lateral_acc_m_s2"]).all()


def test_missing_channel_is_a_clear_error(runs, cfg):
    # the channels asked for (a sensor set's) must be in the run; without channels, a run fills what it can
    vlow, vmeta = runs["r_very_low"]
    with pytest.raises(ValueError, match="missing channel.*bogie1_lateral_acc_m_s2"):
        featurize_run(vlow.drop(columns=["bogie1_lateral_acc_m_s2"]), vmeta, None, None, cfg, load_vehicle(),
                      channels=["bogie1_lateral_acc_m_s2", "bogie2_lateral_acc_m_s2"])
    t = featurize_run(vlow.drop(columns=["bogie1_lateral_acc_m_s2"]), vmeta, None, None, cfg, load_vehicle()).table
    assert t["rms__bogie1_lateral_acc_m_s2"].isna().all() and np.isfinite(t["rms__bogie2_lateral_acc_m_s2"]).all()


def test_kbf_estimator_smoother_or_filter(runs, cfg):
    # configs/features.yaml kbf_estimator: both estimators selectable; each equals its features.kbf route
    from features.kbf import estimate_creep_forces
    from features.sprague_geers import sprague_geers
    from pipeline.feature_table import remove_sensor_bias
    from pipeline.kbf_features import estimator_model, kbf_estimates

    vehicle = load_vehicle()
    dry = remove_sensor_bias(runs["r_dry"][0])
    model = estimator_model(vehicle, cfg)
    Y = np.column_stack([dry[n].to_numpy(float) for n in model.measurement_names])
    truth = runs["r_dry"][0]["ws1_creep_moment_Nm"].to_numpy()[200:]
    combined = {}
    for estimator in ("filter", "smoother"):
        est = kbf_estimates(dry, vehicle, dataclasses.replace(cfg, kbf_estimator=estimator))["ws1_M_Nm"]
        ref = estimate_creep_forces(model, Y, 1.0 / cfg.sample_rate_Hz, smooth=estimator == "smoother")["ws1_M_Nm"]
        np.testing.assert_allclose(est, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
        combined[estimator] = sprague_geers(truth, est[200:]).combined
    # the smoother uses the whole run: closer to the simulator's true moment (S&G combined, the Table IV metric;
    # measured 0.094 smoother, 0.115 filter on this 12 s run)
    assert combined["smoother"] < combined["filter"] < 0.3, combined
    with pytest.raises(ValueError, match="kbf_estimator must be 'filter'.*got 'rts'"):
        dataclasses.replace(cfg, kbf_estimator="rts")


def test_shared_memo_gives_the_same_misaligned_copies(runs, cfg):
    """Two routes: the misaligned copies computed with one ``shared`` memo (what the features stage does)
    against each computed alone; the memo refuses a call on other inputs."""
    import pandas as pd

    (dry, dmeta), (vlow, vmeta) = runs["r_dry"], runs["r_very_low"]
    vehicle = load_vehicle()
    shared: dict = {}
    for delay in (0.0, 0.4, 1.0):
        with_memo = featurize_run(vlow, vmeta, dry, dmeta, cfg, vehicle, ref_delay_s=delay, shared=shared)
        alone = featurize_run(vlow, vmeta, dry, dmeta, cfg, vehicle, ref_delay_s=delay)
        pd.testing.assert_frame_equal(with_memo.table, alone.table, check_exact=True)
        np.testing.assert_array_equal(with_memo.raw, alone.raw)
    with pytest.raises(ValueError, match="other inputs"):  # another run
        featurize_run(dry, dmeta, dry, dmeta, cfg, vehicle, shared=shared)
    with pytest.raises(ValueError, match="other inputs"):  # the same run with fewer channels
        featurize_run(vlow, vmeta, dry, dmeta, cfg, vehicle, channels=["bogie1_lateral_acc_m_s2"], shared=shared)
    with pytest.raises(ValueError, match="other inputs"):  # another config
        featurize_run(vlow, vmeta, dry, dmeta, dataclasses.replace(cfg), vehicle, shared=shared)


def test_light_column_frames_give_the_same_features_as_dataframes(runs, cfg):
    # the scorer of a raw-window model reads runs as pipeline.frames.ColumnFrame (numpy from Arrow): the same
    # table and raw windows as from pandas; a tabular call converts them and matches too
    import pyarrow as pa

    from pipeline.frames import ColumnFrame

    (dry, dmeta), (vlow, vmeta) = runs["r_dry"], runs["r_very_low"]

    def light(df):
        return ColumnFrame.from_arrow(pa.Table.from_pandas(df, preserve_index=False))

    for tabular in (False, True):
        a = featurize_run(vlow, vmeta, dry, dmeta, cfg, load_vehicle(), tabular=tabular)
        b = featurize_run(light(vlow), vmeta, light(dry), dmeta, cfg, load_vehicle(), tabular=tabular)
        pd.testing.assert_frame_equal(a.table, b.table, check_exact=True)
        np.testing.assert_array_equal(a.raw, b.raw)
    assert "sg_magnitude__bogie1_lateral_acc_m_s2" in b.table  # the tabular call really ran


def test_maximum_likelihood_adhesion_factor_separates_dry_from_very_low(runs, cfg):
    # features/creep_ml.py on the simulator: the dry run's whole-run adhesion factor within 30 % of Polach's
    # (kA + kS) / 2 of configs/adhesion_levels.yaml (measured 0.896 / 0.851 on wheelsets 1 / 2 against 0.70),
    # and every very-low window well below every dry window (measured 0.095-0.19 against 0.83-0.99)
    from pipeline.config import load_adhesion_levels
    from railsim.params import AdhesionLevel

    (dry, dmeta), (vlow, vmeta) = runs["r_dry"], runs["r_very_low"]
    dry_p = load_adhesion_levels()[AdhesionLevel.DRY]
    t_dry = featurize_run(dry, dmeta, dry, dmeta, cfg, load_vehicle()).table
    t_vl = featurize_run(vlow, vmeta, dry, dmeta, cfg, load_vehicle()).table
    for k in (1, 2):
        whole = np.exp(t_dry[f"creep_ml_log_kappa_run__ws{k}"])
        assert whole.nunique() == 1
        assert abs(whole.iloc[0] / (0.5 * (dry_p.kA + dry_p.kS)) - 1.0) < 0.3
        assert t_vl[f"creep_ml_log_kappa__ws{k}"].max() < t_dry[f"creep_ml_log_kappa__ws{k}"].min() - np.log(3.0)
