"""Runtime: ONNX stepper with persistent LSTM state, in-betweener and the command line (no torch)."""
