"""A Zenoh subscriber that stalls, for the end-to-end tests: it joins the robot's endpoint,
subscribes to everything the robot's bridge puts, and once the first message comes it stops
taking any (its callback sleeps, which holds Zenoh's receiving task), with a small socket
buffer so that the robot's side of its link fills within moments.

    python tests/python/stalled_subscriber.py ROBOT ENDPOINT[,ENDPOINT...]

Prints `stalled` when it stops taking messages, then sleeps until killed.
"""

import json
import sys
import threading
import time

import zenoh


def main() -> int:
    robot, endpoints = sys.argv[1], sys.argv[2].split(",")
    conf = zenoh.Config()
    conf.insert_json5("connect/endpoints", json.dumps(endpoints))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/link/tcp/so_rcvbuf", "4096")
    session = zenoh.open(conf)
    first = threading.Event()

    def stall(_sample):
        if not first.is_set():
            first.set()
            print("stalled", flush=True)
        time.sleep(3600)

    session.declare_subscriber(f"terrain/{robot}/**", stall)
    time.sleep(3600)
    return 0


if __name__ == "__main__":
    sys.exit(main())
