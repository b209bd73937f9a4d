#!/usr/bin/env python3
"""End-to-end peer (Cyclone DDS, no ROS) for the real `sssmnet node`: a camera driver publishing a
real stereo pair and a consumer of `disparity`. After a warm-up (until one output comes back), it
publishes N frames, one at a time, each stamped 1000 + i s + 123456789 ns, and waits for each
frame's disparity. It writes what it received for the Rust test to check against the ground truth:
OUT/result.json (every DisparityImage field but the pixels) and OUT/disp_<i>.bin (the image's
data bytes as received).

usage: e2e_stereo.py --domain D --ns /stereo --left L.rgb --right R.rgb --width W --height H
                     --focal F --baseline B --offset O --frames N --out DIR

Prints one JSON line; exits 0 when every frame's disparity came back, 1 otherwise, 2 on a setup
error.
"""

import argparse
import json
import os
import sys
import time

from cyclonedds.domain import DomainParticipant

from e2e_common import Camera, SetupError, add_camera_args
from rcl_interfaces_idl import Time

REPLY_TIMEOUT_S = 60.0


def describe(d):
    img = d.image
    return {
        "stamp": [d.header.stamp.sec, d.header.stamp.nanosec], "frame_id": d.header.frame_id,
        "image_stamp": [img.header.stamp.sec, img.header.stamp.nanosec],
        "width": img.width, "height": img.height, "encoding": img.encoding, "step": img.step,
        "is_bigendian": img.is_bigendian, "bytes": len(img.data),
        "f": d.f, "t": d.t, "min_disparity": d.min_disparity, "max_disparity": d.max_disparity,
        "delta_d": d.delta_d,
        "valid_window": [d.valid_window.x_offset, d.valid_window.y_offset, d.valid_window.width,
                         d.valid_window.height],
    }


def main():
    ap = argparse.ArgumentParser()
    add_camera_args(ap)
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    dp = DomainParticipant(args.domain)
    try:
        cam = Camera(dp, args)
        cam.wait_matched()
        t0 = time.monotonic()
        warm = cam.warm_up()
        warm_s = time.monotonic() - t0
    except SetupError as e:
        print(json.dumps({"setup_error": str(e)}))
        return 2

    frames, failures, latencies = [], [], []
    for i in range(args.frames):
        stamp = Time(1000 + i, 123_456_789)
        t = time.monotonic()
        cam.publish(stamp)
        got = None
        while got is None and time.monotonic() - t < REPLY_TIMEOUT_S:
            for d in cam.take_disparities():
                if (d.header.stamp.sec, d.header.stamp.nanosec) == (stamp.sec, stamp.nanosec):
                    got = d
                elif d.header.stamp.sec >= 1000:  # a late warm-up output (stamped 500 + k) is fine
                    failures.append(f"frame {i}: unexpected disparity stamped {d.header.stamp}")
            time.sleep(0.005)
        if got is None:
            failures.append(f"frame {i}: no disparity within {REPLY_TIMEOUT_S}s")
            continue
        latencies.append(round(time.monotonic() - t, 3))
        with open(os.path.join(args.out, f"disp_{i}.bin"), "wb") as f:
            f.write(bytes(got.image.data))
        frames.append({"index": i, **describe(got)})
    result = {"warmup_pairs": warm, "warmup_s": round(warm_s, 2), "latencies_s": latencies, "frames": frames,
              "failures": failures}
    with open(os.path.join(args.out, "result.json"), "w") as f:
        json.dump(result, f)
    print(json.dumps({k: v for k, v in result.items() if k != "frames"}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
