"""The pipeline on views without ground truth: a part's model (part.py) and the Estimator (estimator.py)."""
