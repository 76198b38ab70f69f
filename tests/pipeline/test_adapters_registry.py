"""The adapter registry: a new logger format is one module with @register, and one test like this."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import ingestion as ingest
from pipeline.adapters import ADAPTERS, adapter_name, load_channel_map, register
from pipeline.adapters.base import ChannelMapError, SourceRun, kind_of_name, si_factor, sniff
from pipeline.adapters.tabular import map_chunk, vehicle_metadata
from pipeline.dataset import read_run
from test_ingest_support import small_config, write_map


def test_builtin_formats_are_registered():
    assert {"sim", "csv", "parquet", "mat", "eth_imu_gnss"} <= set(ADAPTERS)


def test_table_format_picks_the_reader_by_extension(tmp_path):
    cmap = load_channel_map(write_map(tmp_path / "map.yaml"))
    assert [adapter_name(Path(f"x{s}"), "vehicle", cmap) for s in (".csv", ".parquet", ".mat")] == \
        ["csv", "parquet", "mat"]
    assert adapter_name(Path("x.parquet"), "sim", None) == "sim"


def test_a_new_format_is_one_registered_function(tmp_path):
    """A toy 'space separated, fixed 200 Hz' logger registered here and ingested end to end."""

    @register("toy_ssv", (".ssv",))
    def open_toy(path, cmap, chunk_rows):
        raw = pd.read_csv(path, sep=" ")
        return SourceRun(source="vehicle", metadata=vehicle_metadata(path, cmap),
                         chunks=iter([map_chunk(raw, cmap, cmap.factors(), path, 0)]),
                         sample_rate_Hz=cmap.sample_rate_Hz)

    try:
        path = tmp_path / "toy_20261203.ssv"
        n = 400
        pd.DataFrame({"spd": np.full(n, 10.0), "ay": np.zeros(n)}).to_csv(path, sep=" ", index=False)
        cmap = load_channel_map(write_map(tmp_path / "toy.yaml", format="toy_ssv", time=None, sample_rate_Hz=200.0,
                                          label_column=None, speed={"source": "spd", "unit": "m_s"},
                                          channels=[{"source": "ay", "name": "body_lateral_acc_m_s2",
                                                     "unit": "m_s2"}]))
        s = ingest.run(small_config(), [path], tmp_path / "ds", channel_map=cmap)
        df, meta = read_run(tmp_path / "ds", s.ingested[0])
        assert len(df) == 200 and meta["date"] == "2026-12-03"  # 2 s at 100 Hz; date from the file name
        np.testing.assert_allclose(df["distance_m"].iloc[-1], 10.0 * 1.99, rtol=1e-12)
    finally:
        ADAPTERS.pop("toy_ssv")


def test_units_and_name_kinds():
    assert kind_of_name("bogie1_lateral_acc_m_s2") == "acceleration"
    assert kind_of_name("ws1_yaw_rate_rad_s") == "angular_rate"
    assert kind_of_name("speed_m_s") == "velocity" and kind_of_name("distance_m") == "length"
    assert kind_of_name("ws1_creep_moment_Nm") == "moment" and kind_of_name("ws1_gravitational_force_N") == "force"
    assert si_factor("km_h", "speed_m_s", "x") == pytest.approx(1 / 3.6, rel=1e-15)
    assert si_factor("mdps", "body_yaw_rate_rad_s", "x") == pytest.approx(np.pi / 180e3, rel=1e-15)
    assert si_factor("g", "body_lateral_acc_m_s2", "x") == 9.80665  # standard gravity (CGPM 1901)
    with pytest.raises(ChannelMapError, match="needs a velocity"):
        si_factor("m_s2", "speed_m_s", "x")


def test_sniff_tells_formats_apart(tmp_path):
    import scipy.io

    (tmp_path / "a.csv").write_text("a,b\n1,2\n")
    pd.DataFrame({"a": [1.0]}).to_parquet(tmp_path / "a.parquet")
    scipy.io.savemat(tmp_path / "a.mat", {"a": np.arange(3.0)})
    (tmp_path / "e").write_bytes(b"")
    (tmp_path / "z").write_bytes(bytes(range(256)))
    assert [sniff(tmp_path / n) for n in ("a.csv", "a.parquet", "a.mat", "e", "z")] == \
        ["text", "parquet", "mat5", "empty", "binary"]
