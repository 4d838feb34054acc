"""Reference latency of a terrain model file under onnxruntime, one thread, single windows.

Run right after `terrain bench` on the same file, in the same command, so both numbers come from
the same machine state:

    terrain bench --model models/haptr2-light.onnx && \
        python3 common/training/scripts/onnxruntime_latency.py models/haptr2-light.onnx

Needs `pip install onnxruntime numpy`.
"""

import json
import sys
import time

import numpy as np
import onnxruntime as ort


def main(path, runs=2000, warmup=100):
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    session = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
    meta = json.loads(session.get_modelmeta().custom_metadata_map["terrain.model_metadata"])
    length, channels = meta["window_length"], len(meta["channel_names"])
    mean = np.array(meta["normalisation"]["mean"], dtype=np.float32)
    std = np.array(meta["normalisation"]["std"], dtype=np.float32)
    rng = np.random.default_rng(0)
    windows = (mean + std * rng.standard_normal((64, 1, length, channels))).astype(np.float32)
    times = []
    for i in range(runs + warmup):
        window = windows[i % len(windows)]
        started = time.perf_counter_ns()
        session.run(["probabilities"], {"windows": window})
        elapsed = time.perf_counter_ns() - started
        if i >= warmup:
            times.append(elapsed / 1e3)
    p50, p90, p99 = np.percentile(times, [50, 90, 99])
    print(f"onnxruntime {ort.__version__}, 1 thread, {runs} single-window runs of {path}:")
    print(f"p50 {p50:.1f} us, p90 {p90:.1f} us, p99 {p99:.1f} us, max {max(times):.1f} us")


if __name__ == "__main__":
    main(sys.argv[1])
