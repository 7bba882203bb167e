"""Config sections of the trainer (`train:` in the YAML presets)."""

from __future__ import annotations

from pydantic import Field

from generator.config_base import Section


class TrainConfig(Section):
    """Training of the detector and the keypoint network (`binsight train`)."""

    seed: int = Field(0, ge=0)
