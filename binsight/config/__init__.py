"""The one config of a run: YAML presets and --set overrides, validated by pydantic sections."""
