"""Writes readings into a running pipeline, as a sensor driver would, from a JSON-lines file.

    python clients/python/examples/write_readings.py --prefix PREFIX --readings FILE

Each line of FILE is one reading, in the order of sending:
`{"stream": 0, "sequence": 0, "sensor_time_ns": 0, "values": [...],
  "truth": {"contact": 0, "terrain": 2, "in_stance": 1}}` ("truth" optional: unknown). Lines
of one sequence number form a tick, sent together and then notified. The writer waits for
the classifier's answer to its hello, sends every reading (waiting for a full reader, as the
contract's lossless topic asks), and ends each stream with its counts.
"""

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import terrain_client  # noqa: E402
from terrain_client import EndOfStream, GroundTruth, SensorSample  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--prefix", required=True, help="the run's iceoryx2 prefix")
    parser.add_argument("--readings", required=True, help="JSON lines, one reading each")
    parser.add_argument("--name", default="python-writer", help="this writer's node name")
    parser.add_argument("--reader-timeout", type=float, default=60.0, help="seconds to wait for the classifier")
    args = parser.parse_args()

    with open(args.readings, encoding="utf-8") as file:
        readings = [json.loads(line) for line in file if line.strip()]
    streams = sorted({r["stream"] for r in readings})
    if streams != list(range(len(streams))):
        print(f"{args.readings}: streams {streams}: expected 0 to N-1", file=sys.stderr)
        return 1

    node = terrain_client.node(args.prefix, args.name)
    writer = terrain_client.Writer(node)
    print(f"{args.name}: waiting for the classifier on prefix {args.prefix!r}", file=sys.stderr, flush=True)
    writer.wait_for_readers(1, args.reader_timeout)
    run = terrain_client.monotonic_ns()
    sent = {s: 0 for s in streams}
    contacts = {s: 0 for s in streams}
    in_stance = {s: False for s in streams}
    tick = None
    for reading in readings:
        if tick is not None and reading["sequence"] != tick:
            writer.notify()
        tick = reading["sequence"]
        stream = reading["stream"]
        values = reading["values"]
        truth = GroundTruth.unknown()
        if "truth" in reading:
            t = reading["truth"]
            truth = GroundTruth(t["contact"], t["terrain"], t["in_stance"], 0)
        stance = truth.in_stance != 0
        if stance and not in_stance[stream]:
            contacts[stream] += 1
        in_stance[stream] = stance
        sample = SensorSample()
        sample.sequence = reading["sequence"]
        sample.sensor_time_ns = reading.get("sensor_time_ns", 0)
        sample.publisher_run = run
        sample.stream_id = stream
        sample.channel_count = len(values)
        for i, value in enumerate(values):
            sample.values[i] = value
        sample.evaluation_truth = truth
        sample.publish_time_ns = terrain_client.monotonic_ns()
        writer.send(sample)
        sent[stream] += 1
    writer.notify()
    for stream in streams:
        end = EndOfStream()
        end.samples_sent = sent[stream]
        end.samples_unheard = 0
        end.contacts_announced = contacts[stream]
        end.publish_time_ns = terrain_client.monotonic_ns()
        end.publisher_run = run
        end.stream_id = stream
        end.stream_count = len(streams)
        end.ticks_replayed = len({r["sequence"] for r in readings})
        end.source_ticks = end.ticks_replayed
        end.end_reason = terrain_client.END_SOURCE_END
        writer.send_end(end)
    print(f"{args.name}: sent {sum(sent.values())} readings on {len(streams)} streams", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
