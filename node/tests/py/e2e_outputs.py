#!/usr/bin/env python3
"""End-to-end peer (Cyclone DDS, no ROS) for `sssmnet node` with `image_transport: compressed` and
`publish_point_cloud: true`: a camera driver publishing the pair as image_transport's compressed
plugin does (sensor_msgs/CompressedImage on <ns>/{left,right}/image_rect/compressed, OpenCV PNG of
the bgr8 image, format `rgb8; png compressed bgr8`), and a consumer of `disparity` and `points2`.

For each of N frames it waits for both outputs with the frame's stamp and checks the cloud: organised
(height x width), fields x y z rgb float32 at 0 4 8 12, point_step 16; each finite point reprojects
through the camera's P to its own pixel and has depth f*T/d' of the disparity at that pixel; the
others are NaN exactly where the disparity has no depth; rgb bytes are the left pixel (b, g, r).

usage: e2e_outputs.py (camera args as e2e_stereo.py) --frames N
Prints one JSON line; exits 0 when every check passed, 1 otherwise, 2 on a setup error.
"""

import argparse
import json
import sys
import time

import cv2
import numpy as np
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from e2e_common import READER_QOS, WRITER_QOS, Camera, SetupError, add_camera_args
from rcl_interfaces_idl import Time
from sensor_idl import CompressedImage, Header, PointCloud2

REPLY_TIMEOUT_S = 60.0


class CompressedCamera(Camera):
    def __init__(self, dp, args):
        super().__init__(dp, args)
        ns = args.ns.rstrip("/")

        def writer(name, ty):
            return DataWriter(dp, Topic(dp, f"rt{ns}/{name}", ty, qos=WRITER_QOS), qos=WRITER_QOS)

        # The raw image writers of Camera stay unused: the node subscribes the compressed topics only.
        self.writers = self.writers[:2] + [writer("left/image_rect/compressed", CompressedImage),
                                           writer("right/image_rect/compressed", CompressedImage)]
        self.points = DataReader(dp, Topic(dp, f"rt{ns}/points2", PointCloud2, qos=WRITER_QOS), qos=READER_QOS)
        shape = (args.height, args.width, 3)
        self.left_rgb = np.frombuffer(self.left_px, np.uint8).reshape(shape)

        def png(px):
            ok, buf = cv2.imencode(".png", cv2.cvtColor(np.frombuffer(px, np.uint8).reshape(shape), cv2.COLOR_RGB2BGR))
            assert ok
            return buf.tobytes()

        self.left_png, self.right_png = png(self.left_px), png(self.right_px)

    def publish(self, stamp):
        li, ri, lw, rw = self.writers
        li.write(self.info(stamp, "left_optical", False))
        ri.write(self.info(stamp, "right_optical", True))
        fmt = "rgb8; png compressed bgr8"
        lw.write(CompressedImage(Header(stamp, "left_optical"), fmt, self.left_png))
        rw.write(CompressedImage(Header(stamp, "right_optical"), fmt, self.right_png))


def check_cloud(i, pc, disp, args, left_rgb):
    failures = []
    h, w = args.height, args.width
    fields = [(f.name, f.offset, f.datatype, f.count) for f in pc.fields]
    if fields != [("x", 0, 7, 1), ("y", 4, 7, 1), ("z", 8, 7, 1), ("rgb", 12, 7, 1)]:
        failures.append(f"frame {i}: fields {fields}")
    if (pc.height, pc.width, pc.point_step, pc.row_step) != (h, w, 16, 16 * w) or len(pc.data) != 16 * w * h:
        return failures + [f"frame {i}: layout {pc.height}x{pc.width} step {pc.point_step}/{pc.row_step}"]
    if pc.header.frame_id != "left_optical":
        failures.append(f"frame {i}: frame_id {pc.header.frame_id}")
    raw = np.frombuffer(bytes(pc.data), np.uint8).reshape(h, w, 16)
    xyz = raw[:, :, :12].copy().view("<f4").reshape(h, w, 3).astype(np.float64)
    d = np.frombuffer(bytes(disp.image.data), "<f4").reshape(h, w).astype(np.float64)
    f, cx, cy = args.focal, w / 2, h / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        z_exp = np.where(np.isfinite(d) & (d > 0), float(disp.f) * float(disp.t) / d, np.nan)
    finite = np.isfinite(xyz).all(axis=2)
    if not np.array_equal(finite, np.isfinite(z_exp)):
        failures.append(f"frame {i}: finite points differ from the pixels with depth")
    vv, uu = np.nonzero(finite & np.isfinite(z_exp))
    if len(uu) == 0:
        failures.append(f"frame {i}: no valid point")
    x, y, z = (xyz[vv, uu, k] for k in range(3))
    reproj = max(np.abs(f * x / z + cx - uu).max(initial=0), np.abs(f * y / z + cy - vv).max(initial=0))
    rel = (np.abs(z - z_exp[vv, uu]) / z_exp[vv, uu]).max(initial=0)
    if reproj > 1e-3:
        failures.append(f"frame {i}: points reproject {reproj} px away from their pixels")
    if rel > 1e-5:
        failures.append(f"frame {i}: depth differs from f*T/d by {rel} (relative)")
    if not np.array_equal(raw[:, :, 12:15], left_rgb[:, :, ::-1]):
        failures.append(f"frame {i}: rgb bytes are not the left image's")
    return failures, {"valid_points": int(len(uu)), "max_reprojection_px": float(reproj), "max_depth_rel": float(rel)}


def main():
    ap = argparse.ArgumentParser()
    add_camera_args(ap)
    ap.add_argument("--frames", type=int, default=2)
    args = ap.parse_args()
    dp = DomainParticipant(args.domain)
    try:
        cam = CompressedCamera(dp, args)
        cam.wait_matched()
        cam.warm_up()
    except SetupError as e:
        print(json.dumps({"setup_error": str(e)}))
        return 2
    failures, stats = [], []
    for i in range(args.frames):
        stamp = Time(1000 + i, 123_456_789)
        key = (stamp.sec, stamp.nanosec)
        cam.publish(stamp)
        disp = cloud = None
        t = time.monotonic()
        while (disp is None or cloud is None) and time.monotonic() - t < REPLY_TIMEOUT_S:
            for dd in cam.take_disparities():
                if (dd.header.stamp.sec, dd.header.stamp.nanosec) == key:
                    disp = dd
            for pc in cam.points.take(N=100):
                if not isinstance(pc, InvalidSample) and (pc.header.stamp.sec, pc.header.stamp.nanosec) == key:
                    cloud = pc
            time.sleep(0.005)
        if disp is None or cloud is None:
            failures.append(f"frame {i}: disparity {disp is not None}, points2 {cloud is not None} within "
                            f"{REPLY_TIMEOUT_S}s")
            continue
        result = check_cloud(i, cloud, disp, args, cam.left_rgb)
        if isinstance(result, list):
            failures += result
        else:
            failures += result[0]
            stats.append(result[1])
    print(json.dumps({"frames": stats, "failures": failures}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
