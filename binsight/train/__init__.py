"""Training the detector and the keypoint network on a BOP dataset, on CPU."""
