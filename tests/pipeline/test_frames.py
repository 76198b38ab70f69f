"""pipeline.frames.ColumnFrame: the light run table, against pandas as the second route."""

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from pipeline.dataset import read_run_row
from pipeline.feature_table import remove_sensor_bias
from pipeline.frames import ColumnFrame


def _table():
    rng = np.random.default_rng(7)
    return pd.DataFrame({"time_s": np.arange(50) * 0.01, "distance_m": np.arange(50) * 0.5,
                         "adhesion_level": np.repeat(np.array([0, 3], dtype=np.int8), 25),
                         "bogie1_lateral_acc_m_s2": rng.normal(0.3, 1.0, 50),
                         "ws1_creep_moment_Nm": rng.normal(100.0, 5.0, 50)})


def test_from_arrow_is_what_to_pandas_gives():
    df = _table()
    t = pa.Table.from_pandas(df, preserve_index=False)
    f = ColumnFrame.from_arrow(t)
    assert len(f) == 50 and f.columns == tuple(df.columns) and "time_s" in f and "speed_m_s" not in f
    pd.testing.assert_frame_equal(f.to_pandas(), t.to_pandas(), check_exact=True)
    np.testing.assert_array_equal(f["adhesion_level"].to_numpy(float), df["adhesion_level"].to_numpy(float))
    assert np.nanmedian(f["distance_m"]) == np.nanmedian(df["distance_m"])  # the array protocol
    with pytest.raises(KeyError, match="speed_m_s"):
        f["speed_m_s"]


def test_nulls_are_nan_in_floats_and_refused_elsewhere():
    t = pa.table({"x": pa.array([1.0, None, 3.0]), "n": pa.array([1, 2, 3], pa.int8())})
    f = ColumnFrame.from_arrow(t)
    np.testing.assert_array_equal(f["x"].to_numpy(), t.to_pandas()["x"].to_numpy())  # NaN where null
    with pytest.raises(ValueError, match="column 'n' of type int8 has nulls"):
        ColumnFrame.from_arrow(pa.table({"n": pa.array([1, None], pa.int8())}))
    with pytest.raises(ValueError, match="different lengths"):
        ColumnFrame({"a": np.zeros(2), "b": np.zeros(3)})


def test_bias_removal_on_a_light_frame_matches_pandas():
    df = _table()
    a = remove_sensor_bias(df)
    b = remove_sensor_bias(ColumnFrame.from_arrow(pa.Table.from_pandas(df, preserve_index=False)))
    assert isinstance(b, ColumnFrame)
    pd.testing.assert_frame_equal(a, b.to_pandas(), check_exact=True)
    # a sensor channel loses its mean; truth-only channels and the level do not
    assert abs(b["bogie1_lateral_acc_m_s2"].to_numpy().mean()) < 1e-15
    np.testing.assert_array_equal(b["ws1_creep_moment_Nm"].to_numpy(), df["ws1_creep_moment_Nm"].to_numpy())


def test_read_run_row_light_reads_the_same_columns(tmp_path):
    df = _table()
    (tmp_path / "r.parquet").parent.mkdir(exist_ok=True)
    df.to_parquet(tmp_path / "r.parquet", index=False)
    heavy, _ = read_run_row(tmp_path, {"path": "r.parquet"}, columns=["time_s", "adhesion_level"])
    light, _ = read_run_row(tmp_path, {"path": "r.parquet"}, columns=["time_s", "adhesion_level"], light=True)
    assert isinstance(light, ColumnFrame)
    pd.testing.assert_frame_equal(heavy, light.to_pandas(), check_exact=True)
