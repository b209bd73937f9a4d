"""Shared by the end-to-end peers (e2e_*.py): a Cyclone DDS stand-in for a stereo camera driver
that publishes one real rectified pair (raw rgb8 files written by the Rust test) with its
camera_infos, and reads the node's disparity and /diagnostics. No ROS needed."""

import time

from cyclonedds.core import Policy, Qos
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from rcl_interfaces_idl import Time
from sensor_idl import CameraInfo, DiagnosticArray, DisparityImage, Header, Image, RegionOfInterest

# A camera driver's writers (reliable, volatile); the peer's readers keep everything.
WRITER_QOS = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
                 Policy.History.KeepLast(10))
READER_QOS = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile,
                 Policy.History.KeepLast(1000))
MATCH_TIMEOUT_S = 30.0


class SetupError(Exception):
    pass


def wait_until(pred, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.02)
    raise SetupError(f"timed out after {timeout}s waiting for {what}")


def add_camera_args(ap):
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--ns", default="/stereo")
    ap.add_argument("--left", required=True, help="raw rgb8 bytes, row-major, no padding")
    ap.add_argument("--right", required=True)
    ap.add_argument("--width", type=int, required=True)
    ap.add_argument("--height", type=int, required=True)
    ap.add_argument("--focal", type=float, required=True, help="px, both cameras")
    ap.add_argument("--baseline", type=float, required=True, help="m")
    ap.add_argument("--offset", type=float, required=True, help="cx_r - cx_l in px")


class Camera:
    """Publishes the pair on <ns>/{left,right}/{image_rect,camera_info}; reads <ns>/disparity and
    /diagnostics."""

    def __init__(self, dp, args):
        self.args = args
        ns = args.ns.rstrip("/")
        with open(args.left, "rb") as f:
            self.left_px = f.read()
        with open(args.right, "rb") as f:
            self.right_px = f.read()
        n = args.width * args.height * 3
        if len(self.left_px) != n or len(self.right_px) != n:
            raise SetupError(f"image files are {len(self.left_px)}/{len(self.right_px)} bytes, expected {n}")

        def writer(name, ty):
            return DataWriter(dp, Topic(dp, f"rt{ns}/{name}", ty, qos=WRITER_QOS), qos=WRITER_QOS)

        def reader(topic, ty):
            return DataReader(dp, Topic(dp, topic, ty, qos=WRITER_QOS), qos=READER_QOS)

        self.writers = [writer("left/camera_info", CameraInfo), writer("right/camera_info", CameraInfo),
                        writer("left/image_rect", Image), writer("right/image_rect", Image)]
        self.disparity = reader(f"rt{ns}/disparity", DisparityImage)
        self.diagnostics = reader("rt/diagnostics", DiagnosticArray)

    def wait_matched(self):
        # A volatile writer's samples are lost to a reader it has not matched yet.
        for w in self.writers:
            wait_until(lambda: w.get_matched_subscriptions(), MATCH_TIMEOUT_S, "node subscriptions")
        for r in (self.disparity, self.diagnostics):
            wait_until(lambda: r.get_matched_publications(), MATCH_TIMEOUT_S, "node publishers")

    def info(self, stamp, frame, right):
        a = self.args
        w, h, f = a.width, a.height, a.focal
        cx, cy = w / 2 + (a.offset if right else 0.0), h / 2
        tx = -f * a.baseline if right else 0.0
        return CameraInfo(
            Header(stamp, frame), h, w, "plumb_bob", [0.0] * 5,
            [f, 0, cx, 0, f, cy, 0, 0, 1], [1.0, 0, 0, 0, 1, 0, 0, 0, 1],
            [f, 0, cx, tx, 0, f, cy, 0, 0, 0, 1, 0], 0, 0, RegionOfInterest(0, 0, 0, 0, False),
        )

    def publish(self, stamp):
        a = self.args
        li, ri, lw, rw = self.writers
        li.write(self.info(stamp, "left_optical", False))
        ri.write(self.info(stamp, "right_optical", True))
        lw.write(Image(Header(stamp, "left_optical"), a.height, a.width, "rgb8", 0, a.width * 3, self.left_px))
        rw.write(Image(Header(stamp, "right_optical"), a.height, a.width, "rgb8", 0, a.width * 3, self.right_px))

    def take_disparities(self):
        return [s for s in self.disparity.take(N=100) if not isinstance(s, InvalidSample)]

    def take_diagnostics(self):
        """Key/values of the node's status in each /diagnostics array received, oldest first."""
        out = []
        for a in self.diagnostics.take(N=100):
            if isinstance(a, InvalidSample):
                continue
            for s in a.status:
                if s.name.endswith(": stereo depth"):
                    out.append({kv.key: kv.value for kv in s.values})
        return out

    def warm_up(self, timeout=60.0, period=0.3):
        """Publishes pairs stamped 500 + k s until one comes back: seeing the node's writer does not
        mean the node has matched our reader yet."""
        end = time.monotonic() + timeout
        k = 0
        while time.monotonic() < end:
            self.publish(Time(500 + k, 0))
            k += 1
            t = time.monotonic() + period
            while time.monotonic() < t:
                if self.take_disparities():
                    return k
                time.sleep(0.01)
        raise SetupError(f"no disparity came back within {timeout}s of warm-up ({k} pairs sent)")
