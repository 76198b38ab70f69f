"""Config loading: strict keys, safe YAML, physical validation."""

import pytest

from pipeline.config import ConfigError, load_adhesion_levels, load_vehicle, read_yaml
from railsim.params import AdhesionLevel


def test_mk3_derived_values(vehicle):
    # docs/design.md 3.1: 34,540 kg / 4 axles -> 84.7 kN axle load; 2 k_x b1^2 ~ 32 MN m/rad.
    assert vehicle.total_mass_kg == pytest.approx(34540.0, abs=0.5)
    assert vehicle.axle_load_N == pytest.approx(84.7e3, rel=2e-3)
    assert vehicle.primary_yaw_stiffness_Nm_rad == pytest.approx(31.8e6, rel=0.01)
    # Klingel: 2 pi sqrt(0.457 * 0.75 / 0.131) = 10.16 m (docs/design.md 3.8).
    assert vehicle.kinematic_wavelength_m == pytest.approx(10.16, abs=0.01)
    assert vehicle.wheelset_offsets_m == pytest.approx((0.0, 2.6, 16.0, 18.6))


def test_levels_in_order(levels):
    mus = [p.mu0 for p in levels.as_list()]
    assert mus == sorted(mus, reverse=True)
    assert levels["very low"] is levels.very_low
    assert levels[AdhesionLevel.WET] is levels.wet


def test_unknown_key_names_key_and_file(tmp_path):
    bad = tmp_path / "veh.yaml"
    text = (load_vehicle.__defaults__[0]).read_text() + "\nbody_mas_kg: 1\n"
    bad.write_text(text)
    with pytest.raises(ConfigError, match=r"veh\.yaml.*body_mas_kg"):
        load_vehicle(bad)


def test_physical_validation_names_field(tmp_path):
    bad = tmp_path / "levels.yaml"
    bad.write_text((load_adhesion_levels.__defaults__[0]).read_text().replace("mu0: 0.30", "mu0: 1.30"))
    with pytest.raises(ConfigError, match=r"levels\.yaml.*wet.*mu0"):
        load_adhesion_levels(bad)


def test_yaml_is_safe_loaded(tmp_path):
    evil = tmp_path / "evil.yaml"
    evil.write_text("a: !!python/object/apply:os.system ['echo pwned']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_yaml(evil)


def test_adhesion_level_parse():
    assert AdhesionLevel.parse("very_low") is AdhesionLevel.VERY_LOW
    assert AdhesionLevel.parse("Very Low") is AdhesionLevel.VERY_LOW
    assert AdhesionLevel.parse(1) is AdhesionLevel.WET
    with pytest.raises(ValueError, match="unknown adhesion level 'icy'"):
        AdhesionLevel.parse("icy")


def test_a_base_file_is_overridden_mapping_by_mapping(tmp_path):
    from dataclasses import asdict, replace

    from pipeline.training import load_train_config, read_with_base

    # the fleet's train config is the default one with three gradient-boosting keys and two sets replaced
    default, fleet = load_train_config(), load_train_config(load_train_config.__defaults__[0].parent / "train_fleet.yaml")
    changed = {"l2_regularization": 10.0, "ordinal": True, "calibration": "sigmoid"}
    assert fleet.gradient_boosting == replace(default.gradient_boosting, **changed)
    assert replace(fleet, gradient_boosting=default.gradient_boosting, gradient_boosting_by_set={}) == \
        replace(default, gradient_boosting_by_set={})
    # a set's overrides merge into the base's (body_imu keeps its trees from train.yaml)
    assert fleet.gradient_boosting_by_set["body_imu"]["max_leaf_nodes"] == \
        default.gradient_boosting_by_set["body_imu"]["max_leaf_nodes"]
    assert asdict(fleet)["cnn"] == asdict(default)["cnn"]
    # lists are replaced whole, a base may have a base, a cycle and a bad base are one-line errors
    (tmp_path / "a.yaml").write_text("x: {p: 1, q: [1, 2]}\ny: 1\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\nx: {q: [3]}\n")
    (tmp_path / "c.yaml").write_text("base: b.yaml\ny: 2\n")
    assert read_with_base(tmp_path / "c.yaml") == {"x": {"p": 1, "q": [3]}, "y": 2}
    (tmp_path / "d.yaml").write_text("base: e.yaml\n")
    (tmp_path / "e.yaml").write_text("base: d.yaml\n")
    with pytest.raises(ConfigError, match="base cycle"):
        read_with_base(tmp_path / "d.yaml")
    (tmp_path / "f.yaml").write_text("base: [a.yaml]\n")
    with pytest.raises(ConfigError, match=r"f\.yaml: base: expected a file name"):
        read_with_base(tmp_path / "f.yaml")
    (tmp_path / "g.yaml").write_text("base: missing.yaml\n")
    with pytest.raises(ConfigError, match=r"missing\.yaml: config file not found"):
        read_with_base(tmp_path / "g.yaml")
