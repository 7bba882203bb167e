from pathlib import Path

import pytest

from binsight.config.schema import load_config
from binsight.io.errors import BinsightError

REPO = Path(__file__).resolve().parents[1]


def test_every_shipped_preset_validates():
    presets = sorted((REPO / "configs").glob("*.yaml"))
    assert presets
    for p in presets:
        load_config(p)


def test_set_overrides_a_nested_value_with_yaml_typing():
    cfg = load_config(sets=["cad.n_keypoints=12", "cad.units=inch", "cad.plausible_size_mm=[5, 100]"])
    assert cfg.cad.n_keypoints == 12
    assert cfg.cad.units == "inch"
    assert cfg.cad.plausible_size_mm == (5.0, 100.0)


def test_unknown_key_names_the_key_and_the_allowed_ones():
    with pytest.raises(BinsightError) as e:
        load_config(sets=["cad.n_keypionts=12"])
    msg = str(e.value)
    assert "cad.n_keypionts" in msg and "n_keypoints" in msg and "allowed keys" in msg


def test_out_of_range_value_names_key_value_and_bound():
    with pytest.raises(BinsightError) as e:
        load_config(sets=["cad.n_keypoints=2"])
    msg = str(e.value)
    assert "cad.n_keypoints" in msg and "2" in msg and "greater than or equal to 3" in msg


def test_bad_choice_lists_the_choices():
    with pytest.raises(BinsightError, match="'auto', 'mm', 'm' or 'inch'"):
        load_config(sets=["cad.units=cm"])


def test_yaml_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("cad: [1, 2\n")
    with pytest.raises(BinsightError, match="bad.yaml"):
        load_config(bad)
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("cad:\n  max_faces: -5\n")
    with pytest.raises(BinsightError, match=r"wrong.yaml.*cad.max_faces"):
        load_config(wrong)
    with pytest.raises(BinsightError, match="not found"):
        load_config(tmp_path / "missing.yaml")


def test_set_without_equals_is_refused():
    with pytest.raises(BinsightError, match="dotted.key=value"):
        load_config(sets=["cad.units"])


def test_a_depth_refinement_band_that_grows_is_refused_naming_the_section():
    with pytest.raises(BinsightError) as e:
        load_config(sets=["validate.depth_refine.tau_start_mm=2", "validate.depth_refine.tau_end_mm=3"])
    msg = str(e.value)
    assert "validate.depth_refine" in msg and "tau_end_mm must not exceed tau_start_mm" in msg


def test_a_config_stored_before_the_recipe_rename_loads_its_demo_section_as_recipe():
    from binsight.config.schema import Config

    cfg = Config.model_validate({"demo": {"train_scenes": 28}})
    assert cfg.recipe.train_scenes == 28
