"""binsight validate: predict, estimate poses by every method, score and report."""
