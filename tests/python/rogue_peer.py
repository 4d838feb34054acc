"""A rogue Zenoh peer for the end-to-end tests: it joins a far bridge's endpoint, watches the
robot's predictions and health go by, then puts forged, replayed, malformed and oversized
messages on the robot's key expressions, one of each kind the far side must refuse.

    python tests/python/rogue_peer.py ROBOT ENDPOINT [--ca CA] [--cert CERT --key KEY]
    python tests/python/rogue_peer.py ROBOT ENDPOINT --flood SECONDS
    python tests/python/rogue_peer.py ROBOT ENDPOINT --expect-refused [--ca CA] [--cert ...]

Prints one JSON line per message put, {"put": KEY, "expect": REASON}, and exits 0 once all
are put; 1 when the robot's messages do not come within 60 s. With --flood it does not wait
for the robot: it puts a malformed prediction every 50 ms for SECONDS, then exits 0. A `tls/`
ENDPOINT (or several, comma-separated) is joined with the given CA to check the far side and, when given, a certificate of
its own. With --expect-refused it only tries to join, as a client: it exits 0 when refused
(and prints why), 1 when let in.
"""

import argparse
import json
import sys
import time

import zenoh


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("robot")
    parser.add_argument("endpoint")
    parser.add_argument("--flood", type=float)
    parser.add_argument("--expect-refused", action="store_true")
    parser.add_argument("--ca")
    parser.add_argument("--cert")
    parser.add_argument("--key")
    args = parser.parse_args()
    robot, endpoint = args.robot, args.endpoint
    conf = zenoh.Config()
    conf.insert_json5("connect/endpoints", json.dumps(endpoint.split(",")))
    conf.insert_json5("scouting/multicast/enabled", "false")
    tls = {"root_ca_certificate": args.ca}
    if args.cert:
        tls.update(connect_certificate=args.cert, connect_private_key=args.key, enable_mtls=True)
    if args.ca:
        conf.insert_json5("transport/link/tls", json.dumps(tls))
    if args.expect_refused:
        conf.insert_json5("mode", '"client"')
        try:
            zenoh.open(conf).close()
        except zenoh.ZError as refused:
            print(json.dumps({"refused": str(refused)}), flush=True)
            return 0
        print("rogue_peer: let in", file=sys.stderr)
        return 1
    session = zenoh.open(conf)
    base = f"terrain/{robot}"
    if args.flood is not None:
        until = time.monotonic() + args.flood
        while time.monotonic() < until:
            session.put(f"{base}/predictions", "not a prediction")
            time.sleep(0.05)
        session.close()
        return 0
    predictions, health = [], []

    def heard(into):
        # Its own puts come back to it too, forged or not JSON at all: only the robot's count.
        def take(sample):
            try:
                into.append(json.loads(sample.payload.to_bytes()))
            except ValueError:
                pass

        return take

    session.declare_subscriber(f"{base}/predictions", heard(predictions))
    session.declare_subscriber(f"{base}/health", heard(health))
    deadline = time.monotonic() + 60
    while len(predictions) < 3 or not health:
        if time.monotonic() > deadline:
            print(f"rogue_peer: {len(predictions)} predictions and {len(health)} health messages in 60 s", file=sys.stderr)
            return 1
        time.sleep(0.05)

    first = predictions[0]
    ahead = first["window"] + 1_000_000

    def variant(**changes) -> str:
        forged = dict(first)
        forged.update(changes)
        return json.dumps(forged)

    end = {
        "publisher_run": first["publisher_run"],
        "stream": first["stream"],
        "stream_count": 4,
        "samples_sent": 1,
        "samples_unheard": 0,
        "contacts_announced": 0,
        "publisher_end_ns": 0,
        "classifier_run": first["classifier_run"],
        "samples_received": 1,
        "samples_missing": 0,
        "windows_published": first["window"],
        "windows_discarded": 0,
        "ticks_replayed": 1,
        "source_ticks": 1,
        "end_reason": 0,
    }
    forged_health = {key: 0 for key in health[-1]}
    forged_health.update(classifier_connected=False, last=True)
    messages = [
        (f"{base}/predictions", json.dumps(first), "replayed"),
        (f"{base}/predictions", variant(window=2**64 - 1), "out_of_range"),
        (f"{base}/predictions", variant(window=ahead, probabilities=[1 / 17] * 17), "out_of_range"),
        (f"{base}/predictions", variant(window=ahead, stream=70_000), "out_of_range"),
        (f"{base}/predictions", variant(window=ahead, probabilities=[1e39] + first["probabilities"][1:]), "not_finite"),
        (f"{base}/predictions", variant(window=ahead, **{"class": "lava"}), "unknown_class"),
        (f"{base}/predictions", variant(window=ahead, model_digest="0" * 16), "other_model"),
        (f"{base}/predictions", '{"window": 1, "class": ', "malformed"),
        (f"{base}/predictions", "x" * 100_000, "oversized"),
        # An end of a stream the run has not, and one that counts fewer windows than came.
        (f"{base}/predictions/end", json.dumps(dict(end, stream=9)), "out_of_range"),
        (f"{base}/predictions/end", json.dumps(end), "out_of_range"),
        # The bridge's last message, with counts below those it sent.
        (f"{base}/health", json.dumps(forged_health), "replayed"),
    ]
    for key, payload, expect in messages:
        # Blocking, not Zenoh's default of dropping what a busy link cannot take: every
        # message must reach the far side to be refused there.
        session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
        print(json.dumps({"put": key, "expect": expect}), flush=True)
    # Zenoh writes from its own tasks: a moment for the last ones before the session closes.
    time.sleep(1.0)
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
