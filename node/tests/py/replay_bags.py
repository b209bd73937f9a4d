#!/usr/bin/env python3
"""Helpers of node/tests/replay.rs: builds small input bags with rosbags, and reads `sssmnet replay`
output bags back with both Python ROS 2 bag libraries.

    replay_bags.py write SPEC.json OUT      # OUT: `x.mcap` (single file) or a directory (rosbag2)
    replay_bags.py dump BAG OUT.json        # BAG: `.mcap` file or rosbag2 directory

`write`: the Middlebury 2014 Motorcycle pair (SPEC["data"], 741x500) resized to each frame's size
(images INTER_AREA; ground truth nearest-sampled and scaled by the width factor), with a camera model
scaled the same way (f = 995 px, baseline 193 mm, cx_r - cx_l = 31.1 px at 741x500). Messages of a
frame share one stamp; log time = header stamp. SPEC:

    {"data": DIR, "chunk_size": BYTES or null, "compression": "none" | "zstd",
     "right_info": true, "ground_truth": true,
     "frames": [{"size": [W, H], "stamp_ns": N,
                 "left_encoding": "rgb8" (or "yuv422", filled with mid-grey),
                 "right_size": [W, H] or null}, ...]}

It prints one JSON object: {"stamps": [...], "right_p": [[12 floats] per frame], ...}.

`dump`: per library ("rosbags": rosbags' AnyReader, Humble typestore; "mcap_ros2":
mcap_ros2.reader.read_ros2_messages over the MCAP file), the message count and header stamps of
every topic, and every field of each /stereo/disparity message (floats also as their float32 bit
patterns, data as hex), so the Rust side compares them with what it decodes itself.
"""
from __future__ import annotations

import json
import shutil
import struct
import sys
from pathlib import Path

import cv2
import numpy as np

from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode, StoragePlugin
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
T_IMAGE = 'sensor_msgs/msg/Image'
T_INFO = 'sensor_msgs/msg/CameraInfo'
T_DISP = 'stereo_msgs/msg/DisparityImage'
TOPICS = {
    'left_info': ('/stereo/left/camera_info', T_INFO),
    'left_image': ('/stereo/left/image_rect', T_IMAGE),
    'right_info': ('/stereo/right/camera_info', T_INFO),
    'right_image': ('/stereo/right/image_rect', T_IMAGE),
    'gt_left': ('/stereo/disparity_gt', T_DISP),
}
LEFT_FRAME = 'left_camera_optical_frame'
RIGHT_FRAME = 'right_camera_optical_frame'
MC_FOCAL, MC_BASELINE_M, MC_OFFSET = 995.0, 0.193, 31.1


def read_pfm(path):
    with open(path, 'rb') as f:
        if f.readline().strip() != b'Pf':
            raise ValueError(f'{path}: not a single-channel PFM')
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        a = np.frombuffer(f.read(4 * w * h), dtype='<f4' if scale < 0 else '>f4').reshape(h, w)
    return a[::-1].astype(np.float64)  # the file stores bottom-up rows


def nearest_resize(a, w, h):
    H, W = a.shape
    ys = np.minimum(np.floor((np.arange(h) + 0.5) * H / h).astype(np.int64), H - 1)
    xs = np.minimum(np.floor((np.arange(w) + 0.5) * W / w).astype(np.int64), W - 1)
    return a[ys][:, xs]


def header(stamp_ns, frame_id):
    t = TYPESTORE.types
    return t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9),
        frame_id=frame_id)


def roi(x=0, y=0, h=0, w=0):
    return TYPESTORE.types['sensor_msgs/msg/RegionOfInterest'](
        x_offset=x, y_offset=y, height=h, width=w, do_rectify=False)


def camera_info(stamp, frame_id, w, h, fx, fy, cx, cy, tx):
    return TYPESTORE.types[T_INFO](
        header=header(stamp, frame_id), height=h, width=w, distortion_model='plumb_bob',
        d=np.zeros(5, np.float64),
        k=np.array([fx, 0, cx, 0, fy, cy, 0, 0, 1], np.float64),
        r=np.eye(3, dtype=np.float64).ravel(),
        p=np.array([fx, 0, cx, tx, 0, fy, cy, 0, 0, 0, 1, 0], np.float64),
        binning_x=0, binning_y=0, roi=roi())


def image(stamp, frame_id, rgb, encoding='rgb8'):
    h, w = rgb.shape[:2]
    if encoding == 'rgb8':
        data, step = np.ascontiguousarray(rgb, np.uint8).ravel(), 3 * w
    elif encoding == 'yuv422':
        data, step = np.full(2 * w * h, 128, np.uint8), 2 * w
    else:
        raise ValueError(f'unknown encoding {encoding}')
    return TYPESTORE.types[T_IMAGE](
        header=header(stamp, frame_id), height=h, width=w, encoding=encoding, is_bigendian=0,
        step=step, data=data)


def disparity(stamp, frame_id, disp, f, t, delta_d):
    h, w = disp.shape
    finite = disp[np.isfinite(disp)]
    img = TYPESTORE.types[T_IMAGE](
        header=header(stamp, frame_id), height=h, width=w, encoding='32FC1', is_bigendian=0,
        step=4 * w, data=np.ascontiguousarray(disp, '<f4').view(np.uint8).ravel())
    return TYPESTORE.types[T_DISP](
        header=header(stamp, frame_id), image=img, f=float(f), t=float(t), valid_window=roi(0, 0, h, w),
        min_disparity=float(finite.min()), max_disparity=float(finite.max()), delta_d=float(delta_d))


class ChunkedMcapWriter(McapWriter):
    """rosbags' MCAP storage with a chosen chunk size (rosbags closes a chunk after 1 MiB)."""

    CHUNK_BYTES = None

    def write(self, connection, timestamp, data):
        super().write(connection, timestamp, data)
        if self.CHUNK_BYTES is not None and self.chunk.bio.tell() >= self.CHUNK_BYTES:
            self.close_chunk()


def write(spec_path, out):
    spec = json.loads(Path(spec_path).read_text())
    data = Path(spec['data'])
    left_src = cv2.cvtColor(cv2.imread(str(data / 'left.png')), cv2.COLOR_BGR2RGB)
    right_src = cv2.cvtColor(cv2.imread(str(data / 'right.png')), cv2.COLOR_BGR2RGB)
    gt_src = read_pfm(data / 'disp_left.pfm')
    src_h, src_w = left_src.shape[:2]
    out = Path(out)
    single = out.suffix == '.mcap'
    bag_dir = out.parent / f'.{out.name}.tmp' if single else out
    if bag_dir.exists():
        shutil.rmtree(bag_dir)

    class Storage(ChunkedMcapWriter):
        CHUNK_BYTES = spec.get('chunk_size')

    class W(Writer):
        STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: Storage}

    writer = W(bag_dir, version=9, storage_plugin=StoragePlugin.MCAP)
    if spec.get('compression', 'none') == 'zstd':
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    report = {'stamps': [], 'right_p': [], 'left_frame_ids': [], 'sizes': []}
    with writer:
        conns = {}

        def put(key, stamp, msg):
            topic, msgtype = TOPICS[key]
            if key not in conns:
                conns[key] = writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            writer.write(conns[key], stamp, TYPESTORE.serialize_cdr(msg, msgtype))

        for fr in spec['frames']:
            w, h = fr['size']
            stamp = int(fr['stamp_ns'])
            sx, sy = w / src_w, h / src_h
            fx, fy = MC_FOCAL * sx, MC_FOCAL * sy
            cx, cy, offset = w / 2.0, h / 2.0, MC_OFFSET * sx
            tx = -fx * MC_BASELINE_M
            left = cv2.resize(left_src, (w, h), interpolation=cv2.INTER_AREA)
            rw, rh = fr.get('right_size') or (w, h)
            right = cv2.resize(right_src, (rw, rh), interpolation=cv2.INTER_AREA)
            gt = nearest_resize(gt_src, w, h)
            gt = np.where(np.isfinite(gt), gt * sx + offset, np.nan).astype(np.float32)
            put('left_info', stamp, camera_info(stamp, LEFT_FRAME, w, h, fx, fy, cx, cy, 0.0))
            put('left_image', stamp, image(stamp, LEFT_FRAME, left, fr.get('left_encoding', 'rgb8')))
            if spec.get('right_info', True):
                put('right_info', stamp, camera_info(stamp, RIGHT_FRAME, w, h, fx, fy, cx + offset, cy, tx))
            put('right_image', stamp, image(stamp, RIGHT_FRAME, right))
            if spec.get('ground_truth', True):
                put('gt_left', stamp, disparity(stamp, LEFT_FRAME, gt, fx, MC_BASELINE_M, 1 / 16))
            report['stamps'].append(stamp)
            report['right_p'].append([fx, 0, cx + offset, tx, 0, fy, cy, 0, 0, 0, 1, 0])
            report['left_frame_ids'].append(LEFT_FRAME)
            report['sizes'].append([w, h])
    if single:
        if out.exists():
            out.unlink()
        (bag_dir / f'{bag_dir.name}.mcap').replace(out)
        shutil.rmtree(bag_dir)
    print(json.dumps(report))


def f32_bits(x):
    return struct.unpack('<I', struct.pack('<f', float(x)))[0]


def as_bytes(data):
    """uint8[] as rosbags (numpy array) or mcap_ros2 (bytes, or a list of ints) decode it."""
    if isinstance(data, (bytes, bytearray, memoryview)):
        return bytes(data)
    return np.asarray(data, np.uint8).tobytes()


def stamp_of(msg):
    st = msg.header.stamp
    return st.sec * 10**9 + st.nanosec


def disparity_fields(msg, log_time):
    im = msg.image
    return {
        'log_time': int(log_time),
        'stamp_sec': int(msg.header.stamp.sec), 'stamp_nanosec': int(msg.header.stamp.nanosec),
        'frame_id': msg.header.frame_id,
        'image_stamp_sec': int(im.header.stamp.sec), 'image_stamp_nanosec': int(im.header.stamp.nanosec),
        'image_frame_id': im.header.frame_id,
        'height': int(im.height), 'width': int(im.width), 'encoding': im.encoding,
        'is_bigendian': int(im.is_bigendian), 'step': int(im.step),
        'data_hex': as_bytes(im.data).hex(),
        'f_bits': f32_bits(msg.f), 't_bits': f32_bits(msg.t),
        'f': float(msg.f), 't': float(msg.t),
        'valid_window': [int(msg.valid_window.x_offset), int(msg.valid_window.y_offset),
                         int(msg.valid_window.height), int(msg.valid_window.width),
                         bool(msg.valid_window.do_rectify)],
        'min_disparity_bits': f32_bits(msg.min_disparity),
        'max_disparity_bits': f32_bits(msg.max_disparity),
        'delta_d_bits': f32_bits(msg.delta_d),
    }


def dump(bag, out):
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader

    bag = Path(bag)
    result = {'is_dir': bag.is_dir(), 'metadata_yaml': (bag / 'metadata.yaml').is_file() if bag.is_dir() else False}

    # rosbags (AnyReader picks its rosbag2 Reader for directories and single .mcap files alike)
    rb = {'counts': {}, 'stamps': {}, 'types': {}, 'disparity': []}
    with AnyReader([bag], default_typestore=TYPESTORE) as reader:
        rb['types'] = {c.topic: c.msgtype for c in reader.connections}
        for conn, ts, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            rb['counts'][conn.topic] = rb['counts'].get(conn.topic, 0) + 1
            rb['stamps'].setdefault(conn.topic, []).append(stamp_of(msg))
            if conn.msgtype == T_DISP and conn.topic == '/stereo/disparity':
                rb['disparity'].append(disparity_fields(msg, ts))
    result['rosbags'] = rb

    # mcap + mcap-ros2-support, directly on the MCAP file
    files = sorted(bag.glob('*.mcap')) if bag.is_dir() else [bag]
    mc = {'counts': {}, 'stamps': {}, 'types': {}, 'disparity': []}
    for f in files:
        for m in read_ros2_messages(str(f)):
            topic = m.channel.topic
            mc['types'][topic] = m.schema.name
            mc['counts'][topic] = mc['counts'].get(topic, 0) + 1
            mc['stamps'].setdefault(topic, []).append(stamp_of(m.ros_msg))
            if topic == '/stereo/disparity':
                mc['disparity'].append(disparity_fields(m.ros_msg, m.log_time_ns))
    result['mcap_ros2'] = mc
    Path(out).write_text(json.dumps(result))


def main():
    if len(sys.argv) == 4 and sys.argv[1] == 'write':
        write(sys.argv[2], sys.argv[3])
    elif len(sys.argv) == 4 and sys.argv[1] == 'dump':
        dump(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)


if __name__ == '__main__':
    main()
