"""Writes MCAP bags with independent tools for the Rust bag reader tests.

Usage: bag_fixtures.py OUTDIR

Writes, under OUTDIR:
  rosbags_v9/        rosbags.rosbag2.Writer, metadata v9, mcap storage, zstd chunks
  rosbags_v8/        rosbags.rosbag2.Writer, metadata v8, mcap storage, uncompressed chunks
  mcap_ros2.mcap     mcap_ros2.writer.Writer (messages encoded by mcap_ros2 from dicts)
  py_*.mcap          mcap.writer.Writer: chunked zstd / lz4 / none, unchunked, with and without
                     a summary, messages written out of time order
and manifest.json describing each bag: its topics and its messages in the order a log-time reader
must return them (by log time, ties in file order), with the CDR bytes as hex.
"""

import json
import sys
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, IndexType
from mcap.writer import Writer as McapWriter
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.LATEST)
IMAGE = "sensor_msgs/msg/Image"
INFO = "sensor_msgs/msg/CameraInfo"
IMAGE_TOPIC = "/left/image_raw"
INFO_TOPIC = "/left/camera_info"
BASE_NS = 1_700_000_000_000_000_000
INFINITE = QosTime(9223372036, 854775807)

IMAGE_QOS = Qos(
    QosHistory.KEEP_LAST,
    5,
    QosReliability.BEST_EFFORT,
    QosDurability.VOLATILE,
    INFINITE,
    INFINITE,
    QosLiveliness.AUTOMATIC,
    INFINITE,
    False,
)
INFO_QOS = Qos(
    QosHistory.KEEP_LAST,
    10,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    QosTime(0, 0),
    QosTime(0, 0),
    QosLiveliness.SYSTEM_DEFAULT,
    QosTime(0, 0),
    False,
)


def qos_json(q):
    return {
        "history": q.history.name.lower(),
        "depth": q.depth,
        "reliability": q.reliability.name.lower(),
        "durability": q.durability.name.lower(),
        "deadline": [q.deadline.sec, q.deadline.nsec],
        "lifespan": [q.lifespan.sec, q.lifespan.nsec],
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": [
            q.liveliness_lease_duration.sec,
            q.liveliness_lease_duration.nsec,
        ],
        "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions,
    }


def stamp(ns):
    return TS.types["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def header(ns, frame):
    return TS.types["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame)


def image(ns, rng, width=160, height=120):
    pixels = rng.integers(0, 256, size=width * height * 3, dtype=np.uint8)
    return TS.types[IMAGE](
        header=header(ns, "left"),
        height=height,
        width=width,
        encoding="rgb8",
        is_bigendian=0,
        step=width * 3,
        data=pixels,
    )


def camera_info(ns, i):
    roi = TS.types["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    f = 200.0 + i
    return TS.types[INFO](
        header=header(ns, "left"),
        height=120,
        width=160,
        distortion_model="plumb_bob",
        d=np.array([0.1, -0.2, 0.001, 0.002, 0.0], dtype=np.float64),
        k=np.array([f, 0, 80, 0, f, 60, 0, 0, 1], dtype=np.float64),
        r=np.eye(3, dtype=np.float64).reshape(9),
        p=np.array([f, 0, 80, -12.5, 0, f, 60, 0, 0, 0, 1, 0], dtype=np.float64),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def schedule(count, shuffle):
    """(topic, log_time, make) in write order. With `shuffle`, camera infos are written after
    the image that follows them in time, so writes (and chunks) are out of time order."""
    rng = np.random.default_rng(7)
    items = []
    for i in range(count):
        t = BASE_NS + i * 33_000_000
        items.append((IMAGE_TOPIC, IMAGE, t, lambda t=t: image(t, rng)))
        items.append((INFO_TOPIC, INFO, t - 5_000_000, lambda t=t, i=i: camera_info(t, i)))
    if not shuffle:
        items.sort(key=lambda x: x[2])
    else:
        items.reverse()  # everything backwards: the last chunk holds the earliest messages
    return items


def expected(written):
    """Log-time order, ties in write (= file) order."""
    order = sorted(range(len(written)), key=lambda i: (written[i]["log_time"], i))
    return [written[i] for i in order]


def record(topic, msgtype, log_time, publish_time, data):
    return {
        "topic": topic,
        "type": msgtype,
        "log_time": log_time,
        "publish_time": publish_time,
        "data": bytes(data).hex(),
    }


def topics_json(written, qos, schema_text=None):
    out = {}
    for topic, msgtype in ((IMAGE_TOPIC, IMAGE), (INFO_TOPIC, INFO)):
        out[topic] = {
            "type": msgtype,
            "count": sum(1 for m in written if m["topic"] == topic),
            "qos": [qos_json(q) for q in qos.get(topic, [])],
            "schema_text": None if schema_text is None else schema_text[msgtype],
        }
    return out


def write_rosbags(path, version, compressed):
    writer = Writer(path, version=version, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    written = []
    with writer:
        conns = {
            IMAGE_TOPIC: writer.add_connection(
                IMAGE_TOPIC, IMAGE, typestore=TS, offered_qos_profiles=[IMAGE_QOS]
            ),
            INFO_TOPIC: writer.add_connection(
                INFO_TOPIC, INFO, typestore=TS, offered_qos_profiles=[INFO_QOS]
            ),
        }
        # 40 images of 57 kB: several 1 MiB chunks.
        for topic, msgtype, t, make in schedule(40, shuffle=False):
            data = TS.serialize_cdr(make(), msgtype)
            writer.write(conns[topic], t, data)
            written.append(record(topic, msgtype, t, t, data))
    qos = {IMAGE_TOPIC: [IMAGE_QOS], INFO_TOPIC: [INFO_QOS]}
    return {
        "name": path.name,
        "path": str(path),
        "version": version,
        "topics": topics_json(written, qos),
        "messages": expected(written),
    }


def msgdefs():
    return {t: TS.generate_msgdef(t, ros_version=2)[0] for t in (IMAGE, INFO)}


def as_dict(msg):
    """rosbags message -> the plain dict mcap_ros2 encodes."""
    if hasattr(msg, "__dataclass_fields__"):
        return {k: as_dict(getattr(msg, k)) for k in msg.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(msg, np.ndarray):
        return msg.tolist()
    return msg


def write_mcap_ros2(path):
    defs = msgdefs()
    written = []
    with open(path, "wb") as f:
        writer = Ros2Writer(f, chunk_size=200_000)
        schemas = {t: writer.register_msgdef(t, defs[t]) for t in defs}
        encoders = {t: serialize_dynamic(t, defs[t])[t] for t in defs}
        for topic, msgtype, t, make in schedule(12, shuffle=False):
            msg = as_dict(make())
            writer.write_message(topic, schemas[msgtype], msg, log_time=t, publish_time=t + 1)
            written.append(record(topic, msgtype, t, t + 1, encoders[msgtype](msg)))
        writer.finish()
    return {
        "name": path.name,
        "path": str(path),
        "topics": topics_json(written, {}, defs),
        "messages": expected(written),
    }


QOS_V9 = {
    IMAGE_TOPIC: (
        "- history: keep_last\n  depth: 5\n  reliability: best_effort\n  durability: volatile\n"
        "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  liveliness: automatic\n"
        "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
        "  avoid_ros_namespace_conventions: false"
    ),
    # The v8 spelling, integers, in the same file: the reader must accept either.
    INFO_TOPIC: (
        "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 1\n"
        "  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n"
        "  liveliness: 0\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n"
        "  avoid_ros_namespace_conventions: false"
    ),
}


def write_py_mcap(path, compression, chunked, summary, shuffle):
    defs = msgdefs()
    written = []
    options = dict(
        chunk_size=150_000,
        compression=compression,
        use_chunking=chunked,
        enable_crcs=True,
        enable_data_crcs=True,
    )
    if not summary:
        options.update(
            repeat_channels=False,
            repeat_schemas=False,
            use_statistics=False,
            index_types=IndexType.NONE,
            use_summary_offsets=False,
        )
    with open(path, "wb") as f:
        writer = McapWriter(f, **options)
        writer.start(profile="ros2", library="bag_fixtures.py")
        schema_ids = {t: writer.register_schema(t, "ros2msg", defs[t].encode()) for t in defs}
        channels = {
            IMAGE_TOPIC: writer.register_channel(
                IMAGE_TOPIC, "cdr", schema_ids[IMAGE], {"offered_qos_profiles": QOS_V9[IMAGE_TOPIC]}
            ),
            INFO_TOPIC: writer.register_channel(
                INFO_TOPIC, "cdr", schema_ids[INFO], {"offered_qos_profiles": QOS_V9[INFO_TOPIC]}
            ),
        }
        for seq, (topic, msgtype, t, make) in enumerate(schedule(10, shuffle)):
            data = TS.serialize_cdr(make(), msgtype)
            writer.add_message(channels[topic], t, data, t - 1000, seq)
            written.append(record(topic, msgtype, t, t - 1000, data))
        writer.finish()
    qos = {IMAGE_TOPIC: [IMAGE_QOS], INFO_TOPIC: [INFO_QOS]}
    return {
        "name": path.name,
        "path": str(path),
        "topics": topics_json(written, qos, defs),
        "messages": expected(written),
        "has_summary": summary,
    }


def main():
    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    bags = [
        write_rosbags(out / "rosbags_v9", 9, compressed=True),
        write_rosbags(out / "rosbags_v8", 8, compressed=False),
        write_mcap_ros2(out / "mcap_ros2.mcap"),
    ]
    for name, compression, chunked, summary, shuffle in (
        ("py_zstd_summary", CompressionType.ZSTD, True, True, True),
        ("py_lz4_summary", CompressionType.LZ4, True, True, True),
        ("py_zstd_nosummary", CompressionType.ZSTD, True, False, True),
        ("py_none_nosummary", CompressionType.NONE, True, False, False),
        ("py_unchunked_summary", CompressionType.NONE, False, True, True),
        ("py_unchunked_nosummary", CompressionType.NONE, False, False, True),
    ):
        bags.append(write_py_mcap(out / f"{name}.mcap", compression, chunked, summary, shuffle))
    (out / "manifest.json").write_text(json.dumps({"bags": bags}))


if __name__ == "__main__":
    main()
