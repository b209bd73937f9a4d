#!/usr/bin/env python3
"""Helpers of node/tests/replay_hostile.rs: bags as other tools write them, with the `mcap` library
(independent of this repository's writer).

    hostile_bags.py record_all IN.mcap OUT.mcap

`record_all`: what `ros2 bag record -a` gives on a robot that already runs a depth node next to
publishers that disagree on a type: every message of IN (its schemas and channels as they are,
its own `/stereo/disparity` included), plus a second channel on `/stereo/disparity` of type
`sensor_msgs/msg/Image` and a second channel on `/stereo/left/image_rect` of type
`std_msgs/msg/String`, each with one message per left image. Prints a JSON object with the
message count per (topic, type).
"""
from __future__ import annotations

import json
import struct
import sys
from collections import Counter

from mcap.reader import make_reader
from mcap.writer import Writer

STRING_DEF = "string data\n"
IMAGE_DEF = (
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\n"
    "uint32 step\nuint8[] data\n"
    "================================================================================\n"
    "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
)


def cdr_string(text: str) -> bytes:
    b = text.encode() + b"\0"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(b)) + b


def record_all(src: str, dst: str) -> None:
    counts: Counter = Counter()
    with open(src, "rb") as fin, open(dst, "wb") as fout:
        reader = make_reader(fin)
        w = Writer(fout)
        w.start(profile="ros2", library="hostile_bags.py")
        schemas, channels = {}, {}
        s_img = w.register_schema("sensor_msgs/msg/Image", "ros2msg", IMAGE_DEF.encode())
        s_str = w.register_schema("std_msgs/msg/String", "ros2msg", STRING_DEF.encode())
        c_disp_img = w.register_channel("/stereo/disparity", "cdr", s_img, {"offered_qos_profiles": ""})
        c_left_str = w.register_channel("/stereo/left/image_rect", "cdr", s_str, {"offered_qos_profiles": ""})
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id], dict(channel.metadata)
                )
            w.add_message(channels[channel.id], message.log_time, message.data, message.publish_time, message.sequence)
            counts[f"{channel.topic} {schema.name}"] += 1
            if channel.topic == "/stereo/left/image_rect":
                # The same bytes under another type (an Image on the disparity topic) and a string.
                w.add_message(c_disp_img, message.log_time, message.data, message.publish_time)
                w.add_message(c_left_str, message.log_time, cdr_string("not an image"), message.publish_time)
                counts["/stereo/disparity sensor_msgs/msg/Image"] += 1
                counts["/stereo/left/image_rect std_msgs/msg/String"] += 1
        w.finish()
    print(json.dumps(counts))


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "record_all":
        record_all(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)


if __name__ == "__main__":
    main()
