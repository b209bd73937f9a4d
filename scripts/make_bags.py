#!/usr/bin/env python3
"""Builds the sample rosbag2 bags in bags/ from the real stereo data in ../shared/data.

    .venv/bin/python scripts/make_bags.py                      # bags/*.mcap, then verifies them
    .venv/bin/python scripts/make_bags.py --format dir         # rosbag2 directories instead
    .venv/bin/python scripts/make_bags.py --per-scene --out-dir /tmp/scenes   # one bag per scene
    .venv/bin/python scripts/make_bags.py --verify-only        # re-check the existing bags

Bags (see bags/README.md):
  motorcycle          20 frames of the Middlebury 2014 Motorcycle pair (741x500), 10 Hz
  middlebury_dev      the 13 Middlebury 2005/2006 scenes at third size, one frame each, 1 s apart;
                      split into middlebury_dev_a (first 7 scenes) and _b (the rest) when the single
                      bag would exceed SPLIT_BYTES
  middlebury_<Scene>  --per-scene only: one frame of one scene (not committed)

Topics: /stereo/{left,right}/image_rect (sensor_msgs/msg/Image, rgb8), /stereo/{left,right}/camera_info
(sensor_msgs/msg/CameraInfo), /stereo/disparity_gt and, where the data has it, /stereo/right/disparity_gt
(stereo_msgs/msg/DisparityImage, 32FC1, NaN = unknown). All messages of a frame share one stamp, and
log time == publish time == header stamp.

Ground-truth convention: the node's output convention (stereo_image_proc's): the pixel disparity
d = x_left - x_right corrected for the principal-point offset, d' = d - (cx_l - cx_r), so that
Z = f * T / d' with f = right P[0] and T = -P_r[3] / P_r[0] (metres) as in the DisparityImage.

Writing uses rosbags' rosbag2 Writer (MCAP storage, typestore ROS2_HUMBLE) with MCAP chunk
compression (zstd). rosbags closes a chunk after every 1 MiB and compresses it with zstd's defaults;
here its MCAP storage is subclassed so that chunks close only at frame boundaries once they hold
chunk_bytes, and are compressed with zstd level 19 and long-distance matching. That is what keeps the
Motorcycle bag small: its 20 identical frames sit in one chunk and compress to about one frame.
Output is byte-for-byte deterministic (no wall-clock data; single-threaded zstd).
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import cv2
import numpy as np
from PIL import Image as PilImage

from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_typestore

if sys.version_info >= (3, 14):
    from compression import zstd
else:
    from backports import zstd

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / 'shared' / 'data'
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)

T_IMAGE = 'sensor_msgs/msg/Image'
T_INFO = 'sensor_msgs/msg/CameraInfo'
T_DISP = 'stereo_msgs/msg/DisparityImage'
TOPICS = {
    'left_image': ('/stereo/left/image_rect', T_IMAGE),
    'left_info': ('/stereo/left/camera_info', T_INFO),
    'right_image': ('/stereo/right/image_rect', T_IMAGE),
    'right_info': ('/stereo/right/camera_info', T_INFO),
    'gt_left': ('/stereo/disparity_gt', T_DISP),
    'gt_right': ('/stereo/right/disparity_gt', T_DISP),
}
LEFT_FRAME = 'left_camera_optical_frame'
RIGHT_FRAME = 'right_camera_optical_frame'

EPOCH_NS = 1_700_000_000 * 10**9  # first stamp of every bag
SPLIT_BYTES = 6 * 10**6           # middlebury_dev is split above this size

# Middlebury 2005/2006 rig (vision.middlebury.edu/stereo/data/scenes2005|2006): f = 3740 px and
# baseline 160 mm at FULL size; dmin.txt = principal-point offset cx_r - cx_l at full size (Z = f*B /
# (d + dmin)). The scenes are crops of different widths (1252..1396) of the same camera, so f is scaled
# with the scale factor of each scene (full -> half -> third), not with the image width.
MB_FOCAL_FULL = 3740.0
MB_BASELINE_M = 0.160
MB_SCENES = ['Art', 'Books', 'Bowling1', 'Bowling2', 'Flowerpots', 'Lampshade1', 'Lampshade2',
             'Midd1', 'Midd2', 'Monopoly', 'Plastic', 'Wood1', 'Wood2']
MB_SPLIT_AT = 7  # middlebury_dev_a = the first 7 scenes in sorted order

# Middlebury 2014 Motorcycle at the 741x500 of the data (quarter size): f = 995 px, baseline 193 mm,
# cx_r - cx_l = 31.1 px.
MC_FOCAL = 995.0
MC_BASELINE_M = 0.193
MC_OFFSET = 31.1
MC_FRAMES = 20
MC_PERIOD_NS = 100_000_000  # 10 Hz

ZSTD_OPTIONS = {
    zstd.CompressionParameter.compression_level: 19,
    zstd.CompressionParameter.window_log: 24,  # 16 MiB: more than a Motorcycle frame (3.7 MB)
    zstd.CompressionParameter.enable_long_distance_matching: 1,
    zstd.CompressionParameter.nb_workers: 0,  # single-threaded: deterministic and light
}


# ----------------------------------------------------------------------------------------------
# Camera models and frames


@dataclass
class Camera:
    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    tx: float = 0.0  # P[3] = -fx * baseline for the right camera

    def info(self, stamp, frame_id):
        t = TYPESTORE.types
        return t[T_INFO](
            header=header(stamp, frame_id),
            height=self.height, width=self.width, distortion_model='plumb_bob',
            d=np.zeros(5, np.float64),
            k=np.array([self.fx, 0, self.cx, 0, self.fy, self.cy, 0, 0, 1], np.float64),
            r=np.eye(3, dtype=np.float64).ravel(),
            p=np.array([self.fx, 0, self.cx, self.tx, 0, self.fy, self.cy, 0, 0, 0, 1, 0], np.float64),
            binning_x=0, binning_y=0,
            roi=t['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                       do_rectify=False),
        )


def stereo_rig(width, height, fx, fy, baseline_m, offset):
    """Left and right camera with cx_l = width/2, cx_r = cx_l + offset, cy = height/2."""
    cx, cy = width / 2.0, height / 2.0
    left = Camera(width, height, fx, fy, cx, cy)
    right = Camera(width, height, fx, fy, cx + offset, cy, tx=-fx * baseline_m)
    return left, right


@dataclass
class Frame:
    name: str
    left: np.ndarray           # HxWx3 uint8, RGB
    right: np.ndarray
    cam_left: Camera
    cam_right: Camera
    gt_left: np.ndarray        # HxW float32, node convention d' = d + (cx_r - cx_l), NaN = unknown
    gt_right: np.ndarray | None
    delta_d: float


def area_resize(img, w, h):
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)


def nearest_resize(a, w, h):
    """Nearest sample: source index floor((i + 0.5) * src / dst)."""
    H, W = a.shape
    ys = np.minimum(np.floor((np.arange(h) + 0.5) * H / h).astype(np.int64), H - 1)
    xs = np.minimum(np.floor((np.arange(w) + 0.5) * W / w).astype(np.int64), W - 1)
    return a[ys][:, xs]


def round_half_up(x):
    return int(math.floor(x + 0.5))


def load_rgb(path):
    return np.asarray(PilImage.open(path).convert('RGB'), dtype=np.uint8)


def read_pfm(path):
    """PFM as float32 top-down rows (the file stores bottom-up rows)."""
    with open(path, 'rb') as f:
        kind = f.readline().strip()
        if kind != b'Pf':
            raise ValueError(f'{path}: only single-channel PFM (Pf) is supported, got {kind!r}')
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        a = np.frombuffer(f.read(4 * w * h), dtype='<f4' if scale < 0 else '>f4').reshape(h, w)
    return a[::-1].astype(np.float32)


def middlebury_frame(data, scene):
    d = data / 'middlebury' / scene
    left, right = load_rgb(d / 'view1.png'), load_rgb(d / 'view5.png')
    src_h, src_w = left.shape[:2]
    w, h = round_half_up(src_w * 2 / 3), round_half_up(src_h * 2 / 3)
    sx, sy = w / src_w, h / src_h  # half -> third size
    # full -> third: 1/2 (full -> half) times the half -> third factor
    fx, fy = MB_FOCAL_FULL * 0.5 * sx, MB_FOCAL_FULL * 0.5 * sy
    dmin = float((d / 'dmin.txt').read_text().split()[0])
    offset = dmin * 0.5 * sx  # cx_r - cx_l at third size
    cam_l, cam_r = stereo_rig(w, h, fx, fy, MB_BASELINE_M, offset)

    def gt(png):
        v = np.asarray(PilImage.open(png), dtype=np.float64)  # 8-bit, disparity = v/2 at half size
        v = nearest_resize(v, w, h)
        out = v / 2.0 * sx + offset  # scale to third size, then the principal-point correction
        out[v == 0] = np.nan  # 0 = unknown stays unknown
        return out.astype(np.float32)

    return Frame(
        name=scene, left=area_resize(left, w, h), right=area_resize(right, w, h),
        cam_left=cam_l, cam_right=cam_r, gt_left=gt(d / 'disp1.png'), gt_right=gt(d / 'disp5.png'),
        # the GT is integer/2 at half size: at third size the step is (1/2) * w/src_w (about 1/3 px)
        delta_d=0.5 * sx,
    )


def motorcycle_frame(data):
    d = data / 'motorcycle'
    left, right = load_rgb(d / 'left.png'), load_rgb(d / 'right.png')
    h, w = left.shape[:2]
    cam_l, cam_r = stereo_rig(w, h, MC_FOCAL, MC_FOCAL, MC_BASELINE_M, MC_OFFSET)
    raw = read_pfm(d / 'disp_left.pfm')
    if raw.shape != (h, w):
        raise ValueError(f'disp_left.pfm is {raw.shape}, images are {(h, w)}')
    gt = np.where(np.isfinite(raw), raw.astype(np.float64) + MC_OFFSET, np.nan).astype(np.float32)
    return Frame(
        name='Motorcycle', left=left, right=right, cam_left=cam_l, cam_right=cam_r,
        gt_left=gt, gt_right=None,  # no right-view ground truth in the data
        # the GT is float (sub-pixel, not quantised); 1/16 is the nominal step stereo_image_proc uses
        delta_d=1.0 / 16.0,
    )


# ----------------------------------------------------------------------------------------------
# Messages


def header(stamp_ns, frame_id):
    t = TYPESTORE.types
    return t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id)


def image_msg(stamp, frame_id, rgb):
    h, w = rgb.shape[:2]
    return TYPESTORE.types[T_IMAGE](
        header=header(stamp, frame_id), height=h, width=w, encoding='rgb8', is_bigendian=0,
        step=3 * w, data=np.ascontiguousarray(rgb, np.uint8).ravel())


def disparity_msg(stamp, frame_id, disp, cam_right, delta_d):
    t = TYPESTORE.types
    h, w = disp.shape
    finite = disp[np.isfinite(disp)]
    image = t[T_IMAGE](
        header=header(stamp, frame_id), height=h, width=w, encoding='32FC1', is_bigendian=0,
        step=4 * w, data=np.ascontiguousarray(disp, '<f4').view(np.uint8).ravel())
    return t[T_DISP](
        header=header(stamp, frame_id), image=image,
        f=float(cam_right.fx), t=float(-cam_right.tx / cam_right.fx),
        valid_window=t['sensor_msgs/msg/RegionOfInterest'](
            x_offset=0, y_offset=0, height=h, width=w, do_rectify=False),
        min_disparity=float(finite.min()) if finite.size else 0.0,
        max_disparity=float(finite.max()) if finite.size else 0.0,
        delta_d=float(delta_d))


def frame_messages(frame, stamp):
    """(topic key, message) of one frame, in write order."""
    out = [
        ('left_info', frame.cam_left.info(stamp, LEFT_FRAME)),
        ('left_image', image_msg(stamp, LEFT_FRAME, frame.left)),
        ('right_info', frame.cam_right.info(stamp, RIGHT_FRAME)),
        ('right_image', image_msg(stamp, RIGHT_FRAME, frame.right)),
        ('gt_left', disparity_msg(stamp, LEFT_FRAME, frame.gt_left, frame.cam_right, frame.delta_d)),
    ]
    if frame.gt_right is not None:
        out.append(('gt_right', disparity_msg(stamp, RIGHT_FRAME, frame.gt_right, frame.cam_right,
                                              frame.delta_d)))
    return out


# ----------------------------------------------------------------------------------------------
# Writing


class FramedMcapWriter(McapWriter):
    """rosbags' MCAP storage, with chunks closed only at frame boundaries and strong zstd."""

    def __init__(self, path, compression):
        super().__init__(path, CompressionMode.STORAGE)
        self.compression = 'zstd'
        self.compressor = partial(zstd.compress, options=ZSTD_OPTIONS)
        self.hold = True

    def close_chunk(self):
        if not self.hold:
            super().close_chunk()

    def end_frame(self, chunk_bytes):
        if self.chunk.bio.tell() >= chunk_bytes:
            self.hold = False
            super().close_chunk()
            self.hold = True

    def close(self, version, metadata):
        self.hold = False
        super().close(version, metadata)


class FramedWriter(Writer):
    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: FramedMcapWriter}


def write_bag(out_dir, name, frames, fmt, chunk_bytes, messages=None):
    """frames: iterable of (stamp_ns, Frame); messages(frame, stamp) gives the (topic key, message)
    pairs of a frame (default frame_messages). Returns the path written (file or directory)."""
    messages = messages or frame_messages
    out_dir.mkdir(parents=True, exist_ok=True)
    final = out_dir / (f'{name}.mcap' if fmt == 'mcap' else name)
    tmp = out_dir / f'.{name}.tmp'
    for p in (tmp, final):
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    bag_dir = tmp / name
    tmp.mkdir()
    try:
        writer = FramedWriter(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
        # STORAGE = MCAP chunk compression; metadata.yaml then reports no file/message compression
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        with writer:
            conns = {}
            for stamp, frame in frames:
                for key, msg in messages(frame, stamp):
                    if key not in conns:
                        topic, msgtype = TOPICS[key]
                        conns[key] = writer.add_connection(topic, msgtype, typestore=TYPESTORE)
                    writer.write(conns[key], stamp, TYPESTORE.serialize_cdr(msg, TOPICS[key][1]))
                writer.storage.end_frame(chunk_bytes)
        if fmt == 'mcap':
            (bag_dir / f'{name}.mcap').replace(final)
        else:
            bag_dir.replace(final)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def motorcycle_frames(data):
    frame = motorcycle_frame(data)
    return [(EPOCH_NS + i * MC_PERIOD_NS, frame) for i in range(MC_FRAMES)]


def middlebury_frames(data, scenes):
    """Scene i of MB_SCENES is stamped EPOCH + i s in every bag (whole, split or per scene)."""
    for scene in scenes:
        yield EPOCH_NS + MB_SCENES.index(scene) * 10**9, middlebury_frame(data, scene)


def bag_size(path):
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob('*') if p.is_file())
    return path.stat().st_size


# ----------------------------------------------------------------------------------------------
# Verification


def motorcycle_expected(data):
    """The left GT recomputed from the PFM, independently of the writer (NaN = unknown)."""
    with open(data / 'motorcycle' / 'disp_left.pfm', 'rb') as f:
        f.readline()
        W, H = map(int, f.readline().split())
        s = float(f.readline())
        raw = np.frombuffer(f.read(), '<f4' if s < 0 else '>f4').reshape(H, W)
    raw = np.flipud(raw).astype(np.float64)  # bottom-up rows
    return np.where(np.isfinite(raw), raw + MC_OFFSET, np.nan)


def middlebury_expected(data, scene, w, h, right_view):
    """The same for a Middlebury scene at third size: nearest sample by the exact integer index
    (2i+1)*src // (2*dst), value/2 scaled by w/W, plus dmin/2 scaled by w/W."""
    d = data / 'middlebury' / scene
    v = np.asarray(PilImage.open(d / ('disp5.png' if right_view else 'disp1.png'))).astype(np.int64)
    H, W = v.shape
    ys = np.minimum((2 * np.arange(h) + 1) * H // (2 * h), H - 1)
    xs = np.minimum((2 * np.arange(w) + 1) * W // (2 * w), W - 1)
    v = v[ys][:, xs]
    dmin = float((d / 'dmin.txt').read_text().split()[0])
    return np.where(v > 0, (v / 2 + dmin / 2) * (w / W), np.nan)


def compare_gt(got, exp):
    """(all equal within 1e-4 with the same unknown pixels, number of known pixels compared)."""
    same_mask = np.array_equal(np.isfinite(got), np.isfinite(exp))
    fin = np.isfinite(exp)
    close = bool(np.all(np.abs(got[fin] - exp[fin]) < 1e-4)) if same_mask else False
    return same_mask and close, int(fin.sum())


def probe_pixel(arr):
    """A finite pixel near the centre (deterministic)."""
    h, w = arr.shape
    ys, xs = np.nonzero(np.isfinite(arr))
    i = np.argmin((ys - h // 2) ** 2 + (xs - w // 2) ** 2)
    return int(ys[i]), int(xs[i])


def verify_bag(path, data, scenes_in_bag):
    """Reads the bag back with mcap_ros2 and with rosbags; prints a summary, returns problems."""
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    problems = []
    name = path.name.removesuffix('.mcap')
    mcap_file = path if path.is_file() else path / f'{name}.mcap'

    # 1) mcap + mcap-ros2-support
    counts, stamps_ok, frames = {}, True, {}
    for m in read_ros2_messages(str(mcap_file)):
        topic = m.channel.topic
        counts[topic] = counts.get(topic, 0) + 1
        st = m.ros_msg.header.stamp
        stamp = st.sec * 10**9 + st.nanosec
        if not (m.log_time_ns == m.publish_time_ns == stamp):
            stamps_ok = False
        frames.setdefault(stamp, {})[topic] = m.ros_msg
    n_frames = len(frames)

    # 2) rosbags AnyReader
    rb_counts = {}
    with AnyReader([path], default_typestore=TYPESTORE) as reader:
        for conn, ts, raw in reader.messages():
            rb_counts[conn.topic] = rb_counts.get(conn.topic, 0) + 1
        rb_types = {c.topic: c.msgtype for c in reader.connections}
        first_conn = {c.topic: c for c in reader.connections}
        # decode one left image and one GT with rosbags too
        for conn, ts, raw in reader.messages(connections=[first_conn['/stereo/disparity_gt']]):
            rb_gt = reader.deserialize(raw, conn.msgtype)
            break
    if counts != rb_counts:
        problems.append(f'{name}: per-topic counts differ: mcap {counts} rosbags {rb_counts}')
    expected_frames = len(scenes_in_bag) if scenes_in_bag else MC_FRAMES
    for topic, mtype in TOPICS.values():
        want = expected_frames if topic != '/stereo/right/disparity_gt' or scenes_in_bag else 0
        if counts.get(topic, 0) != want:
            problems.append(f'{name}: {topic}: {counts.get(topic, 0)} messages, expected {want}')
        if want and rb_types.get(topic) != mtype:
            problems.append(f'{name}: {topic} has type {rb_types.get(topic)}, expected {mtype}')
    if not stamps_ok:
        problems.append(f'{name}: log time, publish time and header stamp differ somewhere')
    if n_frames != expected_frames:
        problems.append(f'{name}: {n_frames} distinct stamps, expected {expected_frames}')

    shown = path.relative_to(ROOT) if path.is_relative_to(ROOT) else path
    print(f'{shown}: '
          f'{bag_size(path) / 1e6:.2f} MB, {sum(counts.values())} messages, {n_frames} frames')
    for topic, _ in TOPICS.values():
        if topic in counts:
            print(f'  {topic:30s} {counts[topic]:3d} (rosbags {rb_counts.get(topic, 0)})  {rb_types[topic]}')
    print(f'  stamps: log == publish == header: {stamps_ok}')

    for i, stamp in enumerate(sorted(frames)):
        f = frames[stamp]
        img, info_l, info_r = f['/stereo/left/image_rect'], f['/stereo/left/camera_info'], f['/stereo/right/camera_info']
        gt = f['/stereo/disparity_gt']
        w, h = img.width, img.height
        left = np.frombuffer(bytes(img.data), np.uint8)
        if img.encoding != 'rgb8' or img.step != 3 * w or left.size != 3 * w * h:
            problems.append(f'{name}@{stamp}: bad left image ({img.encoding}, step {img.step})')
        gtl = np.frombuffer(bytes(gt.image.data), '<f4').reshape(gt.image.height, gt.image.width)
        if (gt.image.width, gt.image.height) != (w, h) or gt.image.encoding != '32FC1':
            problems.append(f'{name}@{stamp}: GT size/encoding mismatch')
        off = info_r.p[2] - info_l.p[2]
        T = -info_r.p[3] / info_r.p[0]
        if abs(gt.f - info_r.p[0]) > 1e-3 or abs(gt.t - T) > 1e-6:
            problems.append(f'{name}@{stamp}: DisparityImage f/T do not match the right P')
        if not (info_l.header.frame_id == LEFT_FRAME and info_r.header.frame_id == RIGHT_FRAME
                and gt.header.frame_id == LEFT_FRAME):
            problems.append(f'{name}@{stamp}: frame ids')
        y, x = probe_pixel(gtl)
        if scenes_in_bag:
            scene = scenes_in_bag[i]
            exp_arr = middlebury_expected(data, scene, w, h, False)
            src = np.asarray(PilImage.open(data / 'middlebury' / scene / 'view1.png').convert('RGB'))
            img_ok = np.array_equal(left.reshape(h, w, 3), area_resize(src, w, h))
        else:
            scene = 'Motorcycle'
            exp_arr = motorcycle_expected(data)
            src = np.asarray(PilImage.open(data / 'motorcycle' / 'left.png').convert('RGB'))
            img_ok = np.array_equal(left.reshape(h, w, 3), src)
        exp = float(exp_arr[y, x])
        all_ok, n_cmp = compare_gt(gtl, exp_arr)
        if not all_ok:
            problems.append(f'{name}/{scene}: left GT differs from the source somewhere')
        got = float(gtl[y, x])
        gt_ok = abs(got - exp) < 1e-4
        if not gt_ok:
            problems.append(f'{name}/{scene}: GT({y},{x}) = {got}, source gives {exp}')
        if not img_ok:
            problems.append(f'{name}/{scene}: left image differs from the source')
        fin = np.isfinite(gtl)
        z = gt.f * gt.t / gtl[fin]
        line = (f'  {scene:10s} {w}x{h} f={gt.f:.2f} T={gt.t:.3f} off={off:.3f} '
                f'd\'=[{gt.min_disparity:.2f},{gt.max_disparity:.2f}] delta_d={gt.delta_d:.4f} '
                f'known={100 * fin.mean():.1f}% Z=[{z.min():.2f},{z.max():.2f}] m '
                f'GT({y},{x})={got:.4f} src={exp:.4f} {"ok" if gt_ok else "MISMATCH"} '
                f'all {n_cmp} known px {"ok" if all_ok else "MISMATCH"} '
                f'img={"ok" if img_ok else "DIFF"}')
        if '/stereo/right/disparity_gt' in f:
            gr = f['/stereo/right/disparity_gt']
            gtr = np.frombuffer(bytes(gr.image.data), '<f4').reshape(h, w)
            okr, n_r = compare_gt(gtr, middlebury_expected(data, scene, w, h, True))
            if not okr or gr.header.frame_id != RIGHT_FRAME:
                problems.append(f'{name}/{scene}: right GT differs from disp5.png (or frame id)')
            # non-occluded share under the left-right check within 1 px (raw disparity = d' - off)
            u = np.arange(w)[None, :].repeat(h, 0)
            ur = np.round(u - (gtl - off))
            ok = fin & (ur >= 0) & (ur < w)
            vs, us = np.nonzero(ok)
            dr = np.full_like(gtl, np.nan)
            dr[vs, us] = gtr[vs, ur[vs, us].astype(int)]
            noc = ok & np.isfinite(dr) & (np.abs(gtl - dr) <= 1)
            line += f' right GT {n_r} px {"ok" if okr else "MISMATCH"} noc={100 * noc.mean():.1f}%'
        if i == 0 or scenes_in_bag:
            print(line)
    if not scenes_in_bag and n_frames > 1:
        print(f'  ... {n_frames - 1} more frames, same content')
    rb_arr = np.frombuffer(bytes(rb_gt.image.data), '<f4')
    print(f'  rosbags decode of the first /stereo/disparity_gt: {rb_gt.image.width}x{rb_gt.image.height}, '
          f'{np.isfinite(rb_arr).sum()} finite, max {np.nanmax(rb_arr):.3f} (msg says {rb_gt.max_disparity:.3f})')
    return problems


# ----------------------------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--out-dir', type=Path,
                    help='default: bags/ of the repository (required with --per-scene)')
    ap.add_argument('--format', choices=['mcap', 'dir'], default='mcap',
                    help='single .mcap files (default) or rosbag2 directories with metadata.yaml')
    ap.add_argument('--data', type=Path, default=DATA)
    ap.add_argument('--per-scene', action='store_true',
                    help='write one bag per Middlebury scene (middlebury_<Scene>) instead of the samples')
    ap.add_argument('--only', choices=['motorcycle', 'middlebury'], help='write only these sample bags')
    ap.add_argument('--split', choices=['auto', 'always', 'never'], default='auto',
                    help=f'split middlebury_dev into _a/_b (auto: when over {SPLIT_BYTES / 1e6:g} MB)')
    ap.add_argument('--no-verify', action='store_true')
    ap.add_argument('--verify-only', action='store_true', help='check the bags already in --out-dir')
    a = ap.parse_args()
    if a.per_scene and a.out_dir is None:
        ap.error('--per-scene needs --out-dir (the per-scene bags are not committed)')
    cv2.setNumThreads(1)
    out, data, fmt = a.out_dir or ROOT / 'bags', a.data, a.format
    ext = '.mcap' if fmt == 'mcap' else ''

    plan = []  # (name, scenes or None for motorcycle)
    if a.per_scene:
        plan = [(f'middlebury_{s}', [s]) for s in MB_SCENES]
    else:
        if a.only in (None, 'motorcycle'):
            plan.append(('motorcycle', None))
        if a.only in (None, 'middlebury'):
            plan.append(('middlebury_dev', MB_SCENES))

    written = []
    for name, scenes in plan:
        if a.verify_only:
            if name == 'middlebury_dev' and not (out / f'{name}{ext}').exists():
                written += [(out / f'{name}_a{ext}', MB_SCENES[:MB_SPLIT_AT]),
                            (out / f'{name}_b{ext}', MB_SCENES[MB_SPLIT_AT:])]
            else:
                written.append((out / f'{name}{ext}', scenes))
            continue
        if scenes is None:
            # one chunk for the whole bag: the 20 identical frames compress to about one
            p = write_bag(out, name, motorcycle_frames(data), fmt, chunk_bytes=1 << 62)
            written.append((p, None))
            print(f'wrote {p} ({bag_size(p) / 1e6:.2f} MB)', flush=True)
            continue
        parts = [(name, scenes)]
        if name == 'middlebury_dev' and a.split != 'never':
            whole = None
            if a.split == 'auto':
                whole = write_bag(out, name, middlebury_frames(data, scenes), fmt, chunk_bytes=0)
                print(f'wrote {whole} ({bag_size(whole) / 1e6:.2f} MB)', flush=True)
            if whole is None or bag_size(whole) > SPLIT_BYTES:
                if whole is not None:
                    print(f'  over {SPLIT_BYTES / 1e6:g} MB: splitting', flush=True)
                    shutil.rmtree(whole) if whole.is_dir() else whole.unlink()
                parts = [(f'{name}_a', scenes[:MB_SPLIT_AT]), (f'{name}_b', scenes[MB_SPLIT_AT:])]
            else:
                written.append((whole, scenes))
                continue
        for part, sc in parts:
            # Middlebury: one chunk per frame (frames share nothing), so a reader can seek by frame
            p = write_bag(out, part, middlebury_frames(data, sc), fmt, chunk_bytes=0)
            written.append((p, sc))
            print(f'wrote {p} ({bag_size(p) / 1e6:.2f} MB)', flush=True)
        # a stale single bag or split from an earlier run must not stay next to the new ones
        if name == 'middlebury_dev':
            stale = [f'{name}{ext}'] if len(parts) > 1 else [f'{name}_a{ext}', f'{name}_b{ext}']
            for s in stale:
                sp = out / s
                if sp.is_dir():
                    shutil.rmtree(sp)
                elif sp.exists():
                    sp.unlink()

    if a.no_verify:
        return 0
    problems = []
    print()
    for p, scenes in written:
        problems += verify_bag(p, data, scenes)
    print()
    if problems:
        print('VERIFY FAILED:\n  ' + '\n  '.join(problems))
        return 1
    print(f'verify: {len(written)} bag(s) ok')
    return 0


if __name__ == '__main__':
    sys.exit(main())
