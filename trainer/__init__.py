"""binsight trainer: datasets, networks, training, ONNX export and inference, validation."""
