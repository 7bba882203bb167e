"""ONNX export of a run and the onnxruntime predictor over views."""
