"""Reads a running pipeline's predictions and prints each as a JSON line.

    python clients/python/examples/read_predictions.py --prefix PREFIX [--declared]

From the lossy terrain/predictions/live by default, which never holds the classifier up (a
reader that falls behind loses the oldest, and sees how many from the window numbers); with
--declared as a reader of the lossless terrain/predictions that the run declared
(`pipeline run --prediction-readers 1`). Stops when every stream of a run has ended, or on
Ctrl-C; the last line counts what was taken and missed.
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import iceoryx2 as iox2  # noqa: E402

import terrain_client  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--prefix", required=True, help="the run's iceoryx2 prefix")
    parser.add_argument("--declared", action="store_true", help="read the lossless topic as a declared reader")
    parser.add_argument("--name", default="python-reader", help="this reader's node name")
    args = parser.parse_args()

    node = terrain_client.node(args.prefix, args.name)
    reader = terrain_client.Reader(node, declared=args.declared)
    print(f"{args.name}: listening on prefix {args.prefix!r}", file=sys.stderr, flush=True)
    next_window = {}
    taken = missed = 0
    ended = set()
    stream_count = None
    while stream_count is None or len(ended) < stream_count:
        try:
            reader.wait(0.1)
            node.wait(iox2.Duration.from_millis(0))
        except iox2.NodeWaitFailure:
            break
        for p in reader.predictions():
            key = (p.classifier_run, p.publisher_run, p.stream_id)
            gap = max(0, p.window_sequence - next_window.get(key, 0))
            next_window[key] = max(next_window.get(key, 0), p.window_sequence + 1)
            taken += 1
            missed += gap
            line = {
                "stream": p.stream_id,
                "publisher_run": p.publisher_run,
                "window": p.window_sequence,
                "first_sample": p.first_sample_sequence,
                "last_sample": p.last_sample_sequence,
                "class_index": p.class_index,
                "probabilities": list(p.probabilities[: p.class_count]),
                "model": p.model.text(),
                "missed": gap,
            }
            print(json.dumps(line), flush=True)
        for end in reader.ends():
            key = (end.classifier_run, end.stream.publisher_run, end.stream.stream_id)
            missed += max(0, end.windows_published - next_window.pop(key, 0))
            ended.add(key)
            stream_count = end.stream.stream_count
    print(json.dumps({"summary": {"taken": taken, "missed": missed, "ends": len(ended)}}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
