"""The pose methods (ours, single-view, pose-level fusion) driving rust_core."""
