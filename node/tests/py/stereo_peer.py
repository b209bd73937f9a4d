#!/usr/bin/env python3
"""An independent DDS peer (Cyclone DDS, no ROS) for the node's topic side: publishes stereo
images and camera_infos like a camera driver (reliable, SystemDefault), subscribes `disparity`,
`depth` and /diagnostics, and checks that every good pair comes back stamped with its input stamp
and that bad inputs are counted with their reason.

usage: stereo_peer.py --domain D --ns /stereo --frames N

Prints one JSON line; exits 0 when every check passed, 1 otherwise, 2 on a setup error.
"""

import argparse
import json
import sys
import time

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from rcl_interfaces_idl import Time
from sensor_idl import CameraInfo, DiagnosticArray, DisparityImage, Header, Image, RegionOfInterest

RELIABLE = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile, Policy.History.KeepLast(10))
# Outputs are taken after all inputs are sent: keep them all.
READER = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile, Policy.History.KeepLast(1000))
W, H = 64, 48
MATCH_TIMEOUT_S = 20.0


def wait_until(pred, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    raise TimeoutError(f"timed out after {timeout}s waiting for {what}")


def image(stamp, frame, encoding="rgb8"):
    return Image(Header(stamp, frame), H, W, encoding, 0, W * 3, bytes(W * H * 3))


def info(stamp, frame, tx):
    f, cx, cy = 50.0, W / 2, H / 2
    return CameraInfo(
        Header(stamp, frame), H, W, "plumb_bob", [0.0] * 5,
        [f, 0, cx, 0, f, cy, 0, 0, 1], [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
        [f, 0, cx, tx, 0, f, cy, 0, 0, 0, 1, 0], 0, 0, RegionOfInterest(0, 0, 0, 0, False),
    )


def take(reader):
    return [s for s in reader.take(N=100) if not isinstance(s, InvalidSample)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--ns", default="/stereo")
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()
    ns = args.ns.rstrip("/")
    dp = DomainParticipant(args.domain)

    def writer(name, ty):
        return DataWriter(dp, Topic(dp, f"rt{ns}/{name}", ty, qos=RELIABLE), qos=RELIABLE)

    def reader(name, ty, absolute=False):
        topic = f"rt{name}" if absolute else f"rt{ns}/{name}"
        return DataReader(dp, Topic(dp, topic, ty, qos=RELIABLE), qos=READER)

    lw, rw = writer("left/image_rect", Image), writer("right/image_rect", Image)
    liw, riw = writer("left/camera_info", CameraInfo), writer("right/camera_info", CameraInfo)
    disp, depth = reader("disparity", DisparityImage), reader("depth", Image)
    diag = reader("/diagnostics", DiagnosticArray, absolute=True)
    try:
        for w in (lw, rw, liw, riw):
            wait_until(lambda: w.get_matched_subscriptions(), MATCH_TIMEOUT_S, "node subscriptions")
        for r in (disp, depth, diag):
            wait_until(lambda: r.get_matched_publications(), MATCH_TIMEOUT_S, "node publishers")
    except TimeoutError as e:
        print(json.dumps({"setup_error": str(e)}))
        return 2

    # Warm up until outputs come back on both topics: the peer seeing the node's writers does not
    # mean the node has seen the peer's readers yet, and a volatile writer's earlier samples are
    # lost to a reader it has not matched.
    warm_disp, warm_depth = set(), set()
    end = time.monotonic() + MATCH_TIMEOUT_S
    k = 0
    while not (warm_disp & warm_depth) and time.monotonic() < end:
        t = Time(500 + k, 0)
        k += 1
        liw.write(info(t, "left", 0.0))
        riw.write(info(t, "right", -5.0))
        lw.write(image(t, "left"))
        rw.write(image(t, "right"))
        time.sleep(0.1)
        warm_disp |= {d.header.stamp.sec for d in take(disp)}
        warm_depth |= {d.header.stamp.sec for d in take(depth)}
    if not (warm_disp & warm_depth):
        print(json.dumps({"setup_error": "no output came back during warm-up"}))
        return 2
    time.sleep(0.1)
    take(disp), take(depth)

    expected = []
    for i in range(args.frames):
        t = Time(1000 + i, 250_000_000)
        liw.write(info(t, "left", 0.0))
        riw.write(info(t, "right", -5.0))
        lw.write(image(t, "left"))
        rw.write(image(t, "right"))
        expected.append((t.sec, t.nanosec))
        time.sleep(0.03)
    # An unsupported encoding, then its orphaned partner (no_partner once the next pair goes out).
    bad = Time(2000, 0)
    lw.write(image(bad, "left", encoding="yuv422"))
    rw.write(image(bad, "right"))
    time.sleep(0.03)
    last = Time(2001, 0)
    lw.write(image(last, "left"))
    rw.write(image(last, "right"))
    expected.append((last.sec, last.nanosec))

    got_disp, got_depth, diag_values = [], [], {}
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        got_disp += [(d.header.stamp.sec, d.header.stamp.nanosec) for d in take(disp)]
        got_depth += [(d.header.stamp.sec, d.header.stamp.nanosec) for d in take(depth)]
        for a in take(diag):
            for s in a.status:
                if s.name.endswith(": stereo depth"):
                    diag_values = {kv.key: kv.value for kv in s.values}
        if (len(got_disp) >= len(expected) and len(got_depth) >= len(expected)
                and diag_values.get("drops_unsupported_encoding") == "1"
                and diag_values.get("drops_no_partner") == "1"):
            break
        time.sleep(0.02)

    failures = []
    if sorted(got_disp) != expected:
        failures.append(f"disparity stamps {sorted(got_disp)} != inputs {expected}")
    if sorted(got_depth) != expected:
        failures.append(f"depth stamps {sorted(got_depth)} != inputs {expected}")
    if diag_values.get("drops_unsupported_encoding") != "1":
        failures.append(f"diagnostics unsupported_encoding: {diag_values.get('drops_unsupported_encoding')}")
    if diag_values.get("drops_no_partner") != "1":
        failures.append(f"diagnostics no_partner: {diag_values.get('drops_no_partner')}")
    if "input_pair_rate_hz" not in diag_values:
        failures.append("diagnostics: no input rate")
    print(json.dumps({"warmup_pairs": k, "warm_disp": sorted(warm_disp), "warm_depth": sorted(warm_depth),
                      "disparities": len(got_disp), "depths": len(got_depth), "diagnostics": diag_values,
                      "failures": failures}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
