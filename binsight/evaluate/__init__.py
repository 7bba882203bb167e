"""Scoring estimates against the ground truth, and the oracle's detections."""
