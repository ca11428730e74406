"""Training, ONNX export and the benchmark (needs the train extra: PyTorch)."""
