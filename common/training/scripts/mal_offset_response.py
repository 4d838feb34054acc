#!/usr/bin/env python3
"""Why the Modality Attention Layer attends to the modality a payload corrupts.

Takes HAPTR2 model files (with the MAL, as `terrain train` exports them) and the test split of a
`terrain synth` directory, adds an offset of DELTA training standard deviations to every channel
of one modality of every window (the load of `terrain paper`'s sweep, here over the whole
window: a contact window is stance from its first sample), and prints, per model and offset:

- the mean attention weight on the offset modality;
- the offset that reaches the layer: the mean shift of that modality's squeezed series
  (kernel-1 convolution and BatchNorm) before its GELU;
- how the score gap answers a shift: with a constant shift c of modality F's squeezed series
  (after its GELU, which passes a positive shift nearly unchanged), every query moves by c * r
  (r: row F of the query projection) and F's key by c * u (u: the key projection summed over
  time), so the gap between F's attention score and another modality G's moves by
  c * lin + c^2 * quad, with lin = mean over windows and time steps of
  (q_t . u + r . (k_F - k_G)) / sqrt(M), from the clean windows, and quad = (r . u) / sqrt(M),
  from the weights alone; the last column is that prediction at the measured shift. Nothing in
  either term asks whether F is trustworthy: the signs training happened to leave decide
  whether an offset drives F's weight up or down.

    terrain synth --seed 0 --out runs/synth0
    python3 common/training/scripts/mal_offset_response.py runs/synth0 force MODEL.onnx ...

Needs numpy, onnx and onnxruntime (pip install onnx onnxruntime); a reference script, not
part of the product.
"""

import json
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import numpy_helper

DELTAS = [0.0, 0.5, 1.0, 1.5, 2.0]


def initialisers(model):
    return {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}


def mal_tensors(model):
    """Names in the exported graph: per modality the pre-GELU series (the Add after BatchNorm's
    Mul) and the query / key projection weights (the MatMuls right after the Concat)."""
    nodes = list(model.graph.node)
    by_output = {n.output[0]: n for n in nodes}
    pre_gelu = [by_output[n.input[0]].output[0] for n in nodes if n.op_type == "Erf"]
    # Erf's input is pre / sqrt(2); its producer's first input is the pre-GELU series.
    pre_gelu = [by_output[name].input[0] for name in pre_gelu]
    concat = next(n for n in nodes if n.op_type == "Concat")
    transpose = next(n for n in nodes if n.op_type == "Transpose" and n.input[0] == concat.output[0])
    query = next(n for n in nodes if n.op_type == "MatMul" and n.input[0] == concat.output[0])
    key = next(n for n in nodes if n.op_type == "MatMul" and n.input[0] == transpose.output[0])
    add_after = lambda matmul: next(n.output[0] for n in nodes if n.op_type == "Add" and n.input[0] == matmul.output[0])
    return pre_gelu, query.input[1], key.input[1], add_after(query), add_after(key)


def main():
    if len(sys.argv) < 4:
        print(__doc__, file=sys.stderr)
        sys.exit(2)
    synth, modality_name, files = sys.argv[1], sys.argv[2], sys.argv[3:]
    manifest = json.load(open(f"{synth}/manifest.json"))
    windows = np.load(f"{synth}/test.npz")["windows"].astype(np.float32)
    std = np.asarray(manifest["normalisation"]["std"], dtype=np.float32)
    modalities = manifest["info"]["modalities"] if "info" in manifest else manifest["modalities"]
    index = next(i for i, m in enumerate(modalities) if m["name"] == modality_name)
    channels = range(modalities[index]["channels"]["start"], modalities[index]["channels"]["end"])
    m = len(modalities)
    print(f"{len(windows)} test windows of {synth}; offset on {modality_name} (channels {list(channels)})\n")
    print("| model | lin | quad | offset (std) | weight on it | pre-GELU shift c | predicted gap move |")
    print("|---|---|---|---|---|---|---|")
    for path in files:
        model = onnx.load(path)
        pre_gelu, query_w, key_w, query_out, key_out = mal_tensors(model)
        weights = initialisers(model)
        r = weights[query_w][index]  # burn's [in, out] layout: row = input modality
        u = weights[key_w].sum(axis=0)
        quad = float(r @ u) / np.sqrt(m)
        for name in pre_gelu + [query_out, key_out]:
            model.graph.output.append(onnx.helper.make_tensor_value_info(name, onnx.TensorProto.FLOAT, None))
        session = ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"])
        outputs = [o.name for o in session.get_outputs()]
        clean = None
        lin = None
        for delta in DELTAS:
            x = windows.copy()
            for c in channels:
                x[:, :, c] += delta * std[c]
            result = dict(zip(outputs, session.run(None, {"windows": x})))
            weight = float(result["modality_weights"][..., index].mean())
            pre = result[pre_gelu[index]]
            if clean is None:
                clean = pre
                q, k = result[query_out], result[key_out]  # [n, L, M], [n, M (modality), M]
                others = [j for j in range(m) if j != index]
                gap_key = k[:, index, :] - k[:, others, :].mean(axis=1)  # [n, M]
                lin = float((q @ u).mean() + (gap_key @ r).mean()) / np.sqrt(m)
            shift = float((pre - clean).mean())
            predicted = shift * lin + shift * shift * quad
            print(f"| `{path}` | {lin:+.3f} | {quad:+.3f} | {delta:.1f} | {weight:.3f} | {shift:+.3f} | {predicted:+.3f} |")


if __name__ == "__main__":
    main()
