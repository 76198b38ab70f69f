"""`adhesion inspect`: what ingest sees in an unknown export, and a draft map that gets it in."""

from __future__ import annotations

import pandas as pd
import yaml

from pipeline import ingestion as ingest
from pipeline.adapters import load_channel_map
from pipeline.cli import main
from pipeline.inspection import column_type, inspect_file
from test_ingest_formats import _measurement_car
from test_ingest_recording import write_phone_recording
from test_ingest_support import small_config


def test_column_types():
    assert column_type(pd.Series(["1764576000000000000", "1764576000020000000"])) == "epoch time [ns]"
    assert column_type(pd.Series(["1.5", "2"])) == "number"
    assert column_type(pd.Series(["130+0663.25", "130+0663.50"])) == "chainage km+m"
    assert column_type(pd.Series(["60.9761° N"])) == "coordinate text"
    assert column_type(pd.Series(["2026-12-01T08:00:00Z"])) == "ISO time"
    assert column_type(pd.Series(["56;", "57;"])) == "number with stray characters (value_strip)"
    assert column_type(pd.Series(["True", "False"])).startswith("boolean")
    assert column_type(pd.Series([None, "NaN", ""])) == "all-NaN"


def test_inspect_a_measurement_car_export(tmp_path, rng, capsys):
    path = tmp_path / "export.csv"
    _measurement_car(path, rng)
    rep = inspect_file(path)
    assert rep.header_index == 2 and rep.delimiter == "," and rep.encoding.startswith("utf-8-sig")
    assert rep.columns["Chainage"] == "chainage km+m" and rep.columns["Latitude"] == "coordinate text"
    assert rep.axis == "Time [s]" and abs(rep.rate_Hz - 200.0) < 0.01 and rep.jitter_pct < 0.1
    out = tmp_path / "draft.yaml"
    assert main(["inspect", str(path), "--map-out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "header row: line 3 (after 2 preamble line(s))" in text and "200.000 Hz" in text
    draft = yaml.safe_load(out.read_text())
    assert draft["skip_rows"] == 2 and draft["time"] == {"source": "Time [s]", "unit": "s"}
    assert draft["value_strip"] == ";" and draft["speed"]["source"] == "Speed [km/h]"


def test_inspect_a_phone_folder_drafts_a_recording_map_that_ingests(tmp_path, rng):
    rec = tmp_path / "2026-12-01_08-00-00"
    write_phone_recording(rec, rng)
    out = tmp_path / "draft.yaml"
    assert main(["inspect", str(rec), "--map-out", str(out)]) == 0
    draft = yaml.safe_load(out.read_text())
    assert draft["format"] == "recording"
    files = {f["file"]: f for f in draft["recording"]["files"]}
    assert files["Location.csv"]["slow"] and files["Location.csv"]["speed"]["source"] == "speed"
    assert files["Accelerometer.csv"]["time"] == {"source": "time", "unit": "ns", "epoch": True}
    assert set(draft["recording"]["ignore"]) == {"Metadata.csv", "Annotation.csv"}
    draft["vehicle"] = "phone-1"  # what a user edits; the *_TODO names already load (unit 1)
    out.write_text(yaml.safe_dump(draft))
    s = ingest.run(small_config(), [rec], tmp_path / "ds", channel_map=load_channel_map(out))
    assert len(s.ingested) == 1 and s.rejected == [], s.rejected
