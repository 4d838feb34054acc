"""Follows a robot's predictions over Zenoh, from another machine, and prints each as a JSON line.

    python clients/python/examples/subscribe_zenoh.py --robot ROBOT --connect tcp/HOST:PORT

Any time, before or after the robot's bridge (`bridge forward`, or `pipeline run --bridge`)
is up: as a Zenoh client it waits for the bridge (connect/timeout_ms -1), and Zenoh
reconnects it by itself when a bridge comes back. On joining it asks the bridge what the model's classes and
modalities are (terrain/ROBOT/model) and for the latest predictions of each stream
(terrain/ROBOT/predictions/latest), then prints every message of terrain/ROBOT/** as it
comes. Stops when the bridge sends its last health message, after --silence seconds without
a message, or on Ctrl-C. Every line is {"kind": ..., "key": ..., "encoding": ..., "message": ...};
the bridge's messages are documented in docs/bridge.md.
"""

import argparse
import json
import queue
import sys
import time

import zenoh


def config(args: argparse.Namespace) -> zenoh.Config:
    """A client (or peer) that connects to --connect only, and waits for it."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(args.mode))
    conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    # A client gives up at once when nothing answers (Zenoh's default, timeout_ms 0): -1 tries
    # again for ever, after connect/retry/period_init_ms (1 s), times period_increase_factor
    # (2) each time, up to period_max_ms (4 s by default; 1 s here, to miss less of a run that
    # starts with its bridge).
    conf.insert_json5("connect/timeout_ms", "-1")
    conf.insert_json5("connect/retry", json.dumps({"period_max_ms": 1000}))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return conf


def line(kind: str, key: str, encoding: str, message) -> str:
    return json.dumps({"kind": kind, "key": key, "encoding": encoding, "message": message})


def ask(session: zenoh.Session, key: str, timeout: float):
    """The one JSON reply of the queryable at `key`, with its encoding, or None when none came
    within `timeout` seconds. Asked again every half second: a bridge that has just opened its
    session may not have declared its queryables yet."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for reply in session.get(key, timeout=0.5):
            if reply.ok is not None:
                return json.loads(reply.ok.payload.to_bytes()), str(reply.ok.encoding)
            print(f"subscribe_zenoh: {key}: {reply.err.payload.to_string()}", file=sys.stderr)
        time.sleep(0.1)
    return None


def kind_of(key: str, robot: str) -> str:
    rest = key[len(f"terrain/{robot}/") :]
    if rest.startswith("samples/"):
        return "sample"
    return {"predictions": "prediction", "predictions/end": "end", "health": "health"}.get(rest, rest)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robot", required=True, help="the robot's name: terrain/ROBOT/...")
    parser.add_argument("--connect", action="append", required=True, help="tcp/HOST:PORT of the bridge or a router (repeatable)")
    parser.add_argument("--mode", default="client", choices=["client", "peer"], help="Zenoh mode")
    parser.add_argument("--silence", type=float, default=30.0, help="seconds without a message after which to give up")
    args = parser.parse_args()

    session = zenoh.open(config(args))
    print(f"subscribe_zenoh: connected to {', '.join(args.connect)}", file=sys.stderr, flush=True)
    # The subscriber first: whatever is put while the queries run is not missed, and may come
    # twice (a prediction is named by its classifier_run, stream and window).
    heard = queue.Queue()
    subscriber = session.declare_subscriber(f"terrain/{args.robot}/**", heard.put)

    model = ask(session, f"terrain/{args.robot}/model", args.silence)
    if model is None:
        print(f"subscribe_zenoh: no bridge of {args.robot!r} answered terrain/{args.robot}/model", file=sys.stderr)
        return 1
    description, encoding = model
    print(line("model", f"terrain/{args.robot}/model", encoding, description), flush=True)
    latest = ask(session, f"terrain/{args.robot}/predictions/latest", args.silence)
    if latest is not None:
        predictions, encoding = latest
        for prediction in predictions:
            print(line("latest", f"terrain/{args.robot}/predictions/latest", encoding, prediction), flush=True)

    classes = description["classes"]
    while True:
        try:
            sample = heard.get(timeout=args.silence)
        except queue.Empty:
            print(f"subscribe_zenoh: nothing from {args.robot!r} for {args.silence} s", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            return 0
        key = str(sample.key_expr)
        message = json.loads(sample.payload.to_bytes())
        kind = kind_of(key, args.robot)
        print(line(kind, key, str(sample.encoding), message), flush=True)
        if kind == "prediction":
            best = max(range(len(classes)), key=lambda c: message["probabilities"][c])
            print(
                f"stream {message['stream']} window {message['window']}: {classes[best]} "
                f"({message['probabilities'][best]:.2f})",
                file=sys.stderr,
            )
        if kind == "health" and message.get("last"):
            subscriber.undeclare()
            session.close()
            return 0


if __name__ == "__main__":
    sys.exit(main())
