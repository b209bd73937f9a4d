#!/usr/bin/env python3
"""Peer of node/tests/dds_health.rs (Cyclone DDS, no ROS): sends --frames pairs to the node, waits
for a /diagnostics status that counts them, and asks set_parameters for values that must be
refused (+-inf, NaN, a 1 MB string) in the rmw_cyclonedds layout.

usage: health_peer.py --domain D --frames N

Prints one JSON line with the status (level, message, drops_*) and the refusal reasons; exits 0,
or 2 on a setup error (the Rust side checks the values).
"""

import argparse
import json
import sys
import time

from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

import rcl_interfaces_idl as rcl
from param_client import ServiceClient
from rcl_interfaces_idl import Time
from sensor_idl import CameraInfo, DiagnosticArray, Image
from stereo_peer import MATCH_TIMEOUT_S, READER, RELIABLE, image, info, take, wait_until


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--frames", type=int, default=40)
    args = ap.parse_args()
    dp = DomainParticipant(args.domain)

    def writer(name, ty):
        return DataWriter(dp, Topic(dp, f"rt/stereo/{name}", ty, qos=RELIABLE), qos=RELIABLE)

    lw, rw = writer("left/image_rect", Image), writer("right/image_rect", Image)
    liw, riw = writer("left/camera_info", CameraInfo), writer("right/camera_info", CameraInfo)
    diag = DataReader(dp, Topic(dp, "rt/diagnostics", DiagnosticArray, qos=RELIABLE), qos=READER)
    client = ServiceClient(dp, "/stereo/sssmnet", "set_parameters", "cyclone")
    try:
        for w in (lw, rw, liw, riw):
            wait_until(lambda: w.get_matched_subscriptions(), MATCH_TIMEOUT_S, "node subscriptions")
        wait_until(lambda: diag.get_matched_publications(), MATCH_TIMEOUT_S, "node /diagnostics")
        client.wait_matched()
        time.sleep(1.0)  # the node's side of the match
    except TimeoutError as e:
        print(json.dumps({"setup_error": str(e)}))
        return 2

    for k in range(args.frames):
        t = Time(1000 + k, 0)
        liw.write(info(t, "left", 0.0))
        riw.write(info(t, "right", -5.0))
        lw.write(image(t, "left"))
        rw.write(image(t, "right"))
        time.sleep(0.02)
    status = None
    end = time.monotonic() + 20.0
    while time.monotonic() < end:
        for a in take(diag):
            for s in a.status:
                values = {kv.key: kv.value for kv in s.values}
                if s.name.endswith(": stereo depth") and int(values.get("pairs_total", 0)) >= args.frames // 2:
                    if status is None or int(values["pairs_total"]) > int(status["values"]["pairs_total"]):
                        status = {"level": s.level, "message": s.message, "values": values}
        if status is not None and int(status["values"]["pairs_total"]) >= args.frames:
            break
        time.sleep(0.05)

    bad = [
        ("confidence_threshold", float("inf")),
        ("online_learning.learning_rate", float("-inf")),
        ("online_learning.rollback_factor", float("nan")),
        ("checkpoint.dir", "x" * (1 << 20)),
    ]
    r = client.call(parameters=[rcl.Parameter(n, rcl.value(v)) for n, v in bad])
    refusals = [{"name": n, "successful": x.successful, "reason": x.reason} for (n, _), x in zip(bad, r.results)]
    print(json.dumps({"status": status, "refusals": refusals}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
