"""A validation stopped mid-run resumes at the scene it was on: the finished scenes are not estimated
again, the report equals an uninterrupted run's, and the kept scenes go once the report is written."""

from __future__ import annotations

import json

import pytest
from synthetic_bop import make_dataset

import binsight.validate.run as vrun
from binsight.config.schema import load_config
from binsight.validate import resume


def _summary(out):
    s = json.loads((out / "summary.json").read_text())
    s.pop("seconds")
    return s


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("resume") / "data", n_scenes=3, n_views=2, size=(320, 256),
                        split="test", n_instances=3, seed=4)


def test_a_stopped_validation_estimates_only_the_scenes_it_had_not_finished(data, tmp_path, monkeypatch):
    cfg = load_config(None, ["validate.min_visib_fract=0.3"])
    vrun.validate(cfg, data, None, tmp_path / "clean", oracle_only=True, log=lambda *_: None)
    real, calls = vrun.estimate_scene, []

    def stop_at_the_third(ctx, scene, seen=None):
        calls.append(scene.scene_id)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(ctx, scene, seen)

    monkeypatch.setattr(vrun, "estimate_scene", stop_at_the_third)
    out = tmp_path / "report"
    with pytest.raises(KeyboardInterrupt):
        vrun.validate(cfg, data, None, out, oracle_only=True, log=lambda *_: None)
    assert not out.exists() and len(list(resume.cache_dir(out).glob("*.json"))) == 2
    calls.clear()
    vrun.validate(cfg, data, None, out, oracle_only=True, log=lambda *_: None)
    assert len(calls) == 1  # only the scene it was on
    assert _summary(out) == _summary(tmp_path / "clean")
    assert not resume.cache_dir(out).exists()


def test_a_kept_scene_of_another_config_or_a_changed_scene_is_estimated_again(data, tmp_path):
    out = tmp_path / "report"
    cache = resume.cache_dir(out)
    a = resume.run_key({"validate": {"seed": 1}}, None)
    b = resume.run_key({"validate": {"seed": 2}}, None)
    scene = sorted((data / "test").iterdir())[0]
    ka = resume.scene_key(a, scene)
    resume.save(cache, 0, ka, {"estimates": {}, "single_view": {}, "ours_by_views": {}, "seconds": {"ours": 1.0}})
    assert resume.load(cache, 0, ka) == {"estimates": {}, "single_view": {}, "ours_by_views": {},
                                         "seconds": {"ours": 1.0}}
    assert resume.load(cache, 0, resume.scene_key(b, scene)) is None
    (cache / "000000.json").write_text("{truncated")
    assert resume.load(cache, 0, ka) is None
