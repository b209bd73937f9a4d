#!/usr/bin/env python3
"""Helpers of node/tests/ros_outputs.rs, independent of the Rust code under test:

    ros_outputs.py compress IN_BAG OUT_BAG CODEC      # CODEC: jpeg | png | mono-jpeg
    ros_outputs.py check_points BAG                   # prints a JSON report, exits 1 on a failure

`compress`: copies a bag written by replay_bags.py, replacing each `/stereo/{left,right}/image_rect`
(rgb8) with a `sensor_msgs/msg/CompressedImage` on `<topic>/compressed`, encoded by OpenCV as
image_transport's compressed plugin does (cv::imencode of the bgr8 image) and with its format string:
`rgb8; jpeg compressed bgr8` (jpeg), `bgr8; png compressed bgr8` (png, the original declared bgr8),
or `mono8; jpeg compressed ` (mono-jpeg: the grey image).

`check_points`: reads the bag with rosbags (AnyReader, Humble typestore) and checks every
`/stereo/points2` message against the `/stereo/disparity` and `/stereo/left/camera_info` of its
stamp and the left image: organised (height x width of the image), fields x y z rgb float32 at 0 4
8 12, point_step 16; every finite point reprojects through the left P to its own pixel and has
depth f*T/d' of the disparity at that pixel; every pixel without a positive finite disparity (or
beyond max_range, given by an optional third argument) is a NaN point; the rgb bytes are the left
image's pixel (b, g, r at offsets 12, 13, 14).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import StoragePlugin
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
IMAGES = ('/stereo/left/image_rect', '/stereo/right/image_rect')


def compress(src, dst, codec):
    dst = Path(dst)
    t = TYPESTORE.types
    with AnyReader([Path(src)], default_typestore=TYPESTORE) as reader, \
            Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for conn, ts, raw in reader.messages():
            topic, msgtype, data = conn.topic, conn.msgtype, raw
            if topic in IMAGES:
                img = reader.deserialize(raw, conn.msgtype)
                rgb = np.asarray(img.data, np.uint8).reshape(img.height, img.width, 3)
                bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
                if codec == 'jpeg':
                    ok, buf = cv2.imencode('.jpg', bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
                    fmt = 'rgb8; jpeg compressed bgr8'
                elif codec == 'png':
                    ok, buf = cv2.imencode('.png', bgr)
                    fmt = 'bgr8; png compressed bgr8'
                elif codec == 'mono-jpeg':
                    ok, buf = cv2.imencode('.jpg', cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
                    fmt = 'mono8; jpeg compressed '
                else:
                    sys.exit(f'unknown codec {codec}')
                assert ok
                msg = t['sensor_msgs/msg/CompressedImage'](header=img.header, format=fmt,
                                                          data=np.frombuffer(buf.tobytes(), np.uint8))
                topic, msgtype = topic + '/compressed', 'sensor_msgs/msg/CompressedImage'
                data = TYPESTORE.serialize_cdr(msg, msgtype)
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=TYPESTORE)
            writer.write(conns[topic], ts, bytes(data))


def stamp(msg):
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


def check_points(bag, max_range=0.0):
    by_topic = {}
    with AnyReader([Path(bag)], default_typestore=TYPESTORE) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic in ('/stereo/points2', '/stereo/disparity', '/stereo/left/camera_info',
                              '/stereo/left/image_rect'):
                msg = reader.deserialize(raw, conn.msgtype)
                by_topic.setdefault(conn.topic, {})[stamp(msg)] = msg
    clouds = by_topic.get('/stereo/points2', {})
    depths = []
    failures, report = [], {'clouds': len(clouds), 'valid_points': 0, 'nan_points': 0,
                            'max_reprojection_px': 0.0, 'max_depth_rel_error': 0.0}
    for t, pc in sorted(clouds.items()):
        disp, info, img = (by_topic[k][t] for k in
                           ('/stereo/disparity', '/stereo/left/camera_info', '/stereo/left/image_rect'))
        h, w = img.height, img.width
        fields = [(f.name, f.offset, f.datatype, f.count) for f in pc.fields]
        if fields != [('x', 0, 7, 1), ('y', 4, 7, 1), ('z', 8, 7, 1), ('rgb', 12, 7, 1)]:
            failures.append(f'{t}: fields {fields}')
        if (pc.height, pc.width, pc.point_step, pc.row_step, pc.is_bigendian) != (h, w, 16, 16 * w, False):
            failures.append(f'{t}: layout {pc.height}x{pc.width} step {pc.point_step}/{pc.row_step}')
            continue
        raw = np.asarray(pc.data, np.uint8).reshape(h, w, 16)
        xyz = raw[:, :, :12].copy().view('<f4').reshape(h, w, 3).astype(np.float64)
        d = np.asarray(disp.image.data, np.uint8).view('<f4').reshape(h, w).astype(np.float64)
        p = np.asarray(info.p, np.float64)
        fx, fy, cx, cy = p[0], p[5], p[2], p[6]
        f, tb = float(disp.f), float(disp.t)
        with np.errstate(divide='ignore', invalid='ignore'):
            z_expected = np.where(np.isfinite(d) & (d > 0), f * tb / d, np.nan)
        if max_range > 0:
            z_expected = np.where(z_expected <= max_range, z_expected, np.nan)
        finite = np.isfinite(xyz).all(axis=2)
        has_depth = np.isfinite(z_expected)
        if not np.array_equal(finite, has_depth):
            failures.append(f'{t}: {int((finite != has_depth).sum())} pixels where the point is finite '
                            f'but has no depth, or the reverse')
        if np.isnan(xyz[~finite]).sum() != 3 * int((~finite).sum()):
            failures.append(f'{t}: invalid points are not NaN in x, y and z')
        both = finite & has_depth
        vv, uu = np.nonzero(both)
        x, y, z = xyz[both, 0], xyz[both, 1], xyz[both, 2]
        u_re, v_re = fx * x / z + cx, fy * y / z + cy
        reproj = float(max(np.abs(u_re - uu).max(initial=0), np.abs(v_re - vv).max(initial=0)))
        rel = float((np.abs(z - z_expected[both]) / z_expected[both]).max(initial=0))
        report['max_reprojection_px'] = max(report['max_reprojection_px'], reproj)
        report['max_depth_rel_error'] = max(report['max_depth_rel_error'], rel)
        report['valid_points'] += int(both.sum())
        depths.append(z)
        report['nan_points'] += int((~finite).sum())
        if reproj > 1e-3:
            failures.append(f'{t}: a point reprojects {reproj} px away from its pixel')
        if rel > 1e-5:
            failures.append(f'{t}: depth differs from f*T/d by {rel} (relative)')
        if pc.is_dense != bool(finite.all()):
            failures.append(f'{t}: is_dense {pc.is_dense}')
        rgb = np.asarray(img.data, np.uint8).reshape(h, w, 3)
        if not np.array_equal(raw[:, :, 12:15], rgb[:, :, ::-1]):
            failures.append(f'{t}: rgb bytes are not the left image (b, g, r)')
    # Where the depths lie, so that a caller can pick a range limit that cuts some of them.
    report['median_depth'] = float(np.median(np.concatenate(depths))) if report['valid_points'] else None
    report['failures'] = failures
    print(json.dumps(report))
    sys.exit(1 if failures else 0)


def main():
    if len(sys.argv) == 5 and sys.argv[1] == 'compress':
        compress(sys.argv[2], sys.argv[3], sys.argv[4])
    elif len(sys.argv) in (3, 4) and sys.argv[1] == 'check_points':
        check_points(sys.argv[2], float(sys.argv[3]) if len(sys.argv) == 4 else 0.0)
    else:
        sys.exit(__doc__)


if __name__ == '__main__':
    main()
