"""onnxruntime's side of `terrain bench`: one thread, the same file and windows as the Rust
engines, timed in rounds the Rust side interleaves with its own.

Protocol on stdin / stdout (binary-safe, one line each):
  argv[1]            the ONNX file
  stdin, first line  "WINDOWS LENGTH CHANNELS", then WINDOWS x LENGTH x CHANNELS little-endian f32
  stdout             "ready" once the session is built
  stdin  "N START"   time N single-window runs starting at window START (wrapping)
  stdout             N nanosecond durations, space-separated
  stdin  "probe START" the probabilities of window START, space-separated (a parity check)
  stdin  "quit"
"""

import sys
import time

try:
    import numpy as np
    import onnxruntime as ort
except ImportError as error:  # the Rust side reports it and goes on without onnxruntime
    print(f"unavailable {error}", flush=True)
    sys.exit(0)


def main() -> None:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(sys.argv[1], options, providers=["CPUExecutionProvider"])
    stdin = sys.stdin.buffer
    count, length, channels = (int(v) for v in stdin.readline().split())
    raw = stdin.read(count * length * channels * 4)
    windows = np.frombuffer(raw, dtype="<f4").reshape(count, 1, length, channels).copy()
    name = session.get_inputs()[0].name
    outputs = [o.name for o in session.get_outputs()]
    probabilities = outputs.index("probabilities")
    session.run(None, {name: windows[0]})
    print(f"ready {ort.__version__}", flush=True)
    for line in stdin:
        words = line.split()
        if not words or words[0] == b"quit":
            break
        if words[0] == b"probe":
            start = int(words[1]) % count
            values = session.run(None, {name: windows[start]})[probabilities][0]
            print(" ".join(repr(float(v)) for v in values), flush=True)
            continue
        runs, start = int(words[0]), int(words[1])
        times = []
        for i in range(runs):
            window = windows[(start + i) % count]
            began = time.perf_counter_ns()
            session.run(None, {name: window})
            times.append(time.perf_counter_ns() - began)
        print(" ".join(map(str, times)), flush=True)


if __name__ == "__main__":
    main()
