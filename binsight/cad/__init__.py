"""CAD intake: units, repair, symmetry, keypoints, the evaluation model and the part's geometry."""
