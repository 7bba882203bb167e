"""Scene plans: which parts drop where, and the camera views over the bin."""
