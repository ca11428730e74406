"""A PyTorch generator rebuilt from an exported step graph's initializers: the shipped
model can seed a new training run (``train --init model.onnx``) or be timed in torch.
An int8 ``DynamicQuantizeLSTM`` is dequantised to float weights."""
from __future__ import annotations

import numpy as np
import torch

from usdinbetween.interchange.errors import ModelError

from .model import Generator, ModelConfig


def lstm_node_weights(m, inits) -> tuple:
    """The LSTMCell parameters (``gen.lstm.*``, torch gate order i, f, g, o) from the
    exported graph's ONNX LSTM node (W, R, B in gate order i, o, f, c), and whether the
    node is an int8 ``DynamicQuantizeLSTM`` (its weights dequantised here; W and R are
    stored transposed, (input, 4H), with per-tensor or per-gate scales)."""
    node = next((n for n in m.graph.node if n.op_type in ("LSTM", "DynamicQuantizeLSTM")), None)
    if node is None:
        return {}, False
    quantized = node.op_type == "DynamicQuantizeLSTM"
    W, R = inits[node.input[1]][0], inits[node.input[2]][0]
    if quantized:
        def deq(q, scale, zp):
            return ((q.astype(np.float32) - inits[zp][0].astype(np.float32)) * inits[scale][0]).T
        W, R = deq(W, node.input[8], node.input[9]), deq(R, node.input[10], node.input[11])
    H = R.shape[1]
    order = np.concatenate([np.arange(0, H), np.arange(2 * H, 3 * H), np.arange(3 * H, 4 * H), np.arange(H, 2 * H)])
    out = {"gen.lstm.weight_ih": W[order], "gen.lstm.weight_hh": R[order]}
    if len(node.input) > 3 and node.input[3]:
        B = inits[node.input[3]][0]
        out["gen.lstm.bias_ih"], out["gen.lstm.bias_hh"] = B[:4 * H][order], B[4 * H:][order]
    return out, quantized


def generator_from_onnx(path, model_config: dict | None = None) -> tuple[Generator, bool]:
    """(generator with the ONNX file's weights and normalisation, whether its LSTM was int8)."""
    try:
        import onnx
        from onnx import numpy_helper
    except ImportError:
        raise ModelError("rebuilding a PyTorch model from ONNX needs the onnx package (the train extra)") from None
    from usdinbetween.runtime.stepper import Stepper
    st = Stepper(str(path))
    m = onnx.load(str(path))
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    lstm, quantized = lstm_node_weights(m, inits)
    inits.update(lstm)
    cfg = ModelConfig.from_dict(model_config or st.meta["model_config"])
    gen = Generator(cfg, st.skeleton.offsets, st.skeleton.parents)
    new = {}
    for k, v in gen.state_dict().items():
        if k == "offsets":
            new[k] = v
            continue
        a = inits.get("gen." + k)
        if a is None and ("gen." + k + "_Transposed") in inits:   # onnxruntime's quantiser transposes Gemm B
            a = inits["gen." + k + "_Transposed"].T
        if a is None or tuple(a.shape) != tuple(v.shape):
            raise ModelError(f"{path}: cannot map ONNX initializers onto the PyTorch generator "
                             f"('gen.{k}' missing or reshaped)")
        new[k] = torch.from_numpy(np.array(a, dtype=np.float32))
    gen.load_state_dict(new)
    return gen, quantized
