"""An estimate's confidence as the probability that it is correct, from the calibration a validation
fitted (binsight/evaluate/scoring.py `calibration`) and wrote into the run's model card."""

from __future__ import annotations

import numpy as np


def calibrated(confidence: float, cal: dict | None) -> float:
    """The probability that an estimate of this confidence is correct; a 1e-6 share of the confidence keeps
    the ranking where the fit's steps tie. Without a calibration, the confidence itself."""
    if not cal:
        return float(confidence)
    p = float(np.interp(confidence, cal["confidence"], cal["probability"]))
    return (1 - 1e-6) * p + 1e-6 * float(confidence)
