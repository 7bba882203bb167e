"""docs/config.md is what the schema generates, every key says what it does, and `binsight config`
prints the config a run will use."""

from __future__ import annotations

from pathlib import Path

import yaml

from binsight.cli.main import main
from binsight.config.docs import config_reference, undocumented_keys
from binsight.config.schema import config_to_dict, load_config

REPO = Path(__file__).resolve().parents[1]


def test_docs_config_md_is_what_the_schema_generates():
    assert (REPO / "docs" / "config.md").read_text() == config_reference(), (
        "docs/config.md is stale: run `binsight config --docs docs/config.md`"
    )


def test_every_config_key_has_a_description():
    assert undocumented_keys() == []


def test_config_show_prints_the_resolved_config(capsys):
    preset = str(REPO / "configs" / "demo.yaml")
    assert main(["config", "--show", "--config", preset, "--set", "validate.threads=1"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown == config_to_dict(load_config(preset, ["validate.threads=1"]))
    assert shown["validate"]["threads"] == 1


def test_config_docs_writes_the_reference(tmp_path, capsys):
    assert main(["config", "--docs", str(tmp_path / "config.md")]) == 0
    assert (tmp_path / "config.md").read_text() == config_reference()


def test_config_with_an_unknown_key_exits_2_naming_it(capsys):
    assert main(["config", "--set", "validate.no_such_key=1"]) == 2
    assert "validate.no_such_key" in capsys.readouterr().err
