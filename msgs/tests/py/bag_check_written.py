"""Checks bags written by the Rust BagWriter with independent readers.

Usage: bag_check_written.py MANIFEST

MANIFEST (JSON, written by the Rust test) lists bags: path, form ("file" or "dir"), chunk
compression ("zstd", "lz4" or ""), ros_distro, topics {name: {type, count, qos, type_hash,
schema_text}} and messages [{topic, log_time, publish_time, data (hex), text}] in log-time order.

Each bag is read with rosbags.rosbag2.Reader (directory or file), mcap.reader (raw records,
summary, metadata) and mcap_ros2.reader (decoding the std_msgs/msg/String messages). Prints one
line per bag and exits non-zero on the first mismatch.
"""

import json
import sys
from pathlib import Path

from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.rosbag2 import Reader
from rosbags.rosbag2.metadata import parse_qos
from ruamel.yaml import YAML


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


def check(cond, what):
    if not cond:
        raise AssertionError(what)


def expect_eq(actual, expected, what):
    check(actual == expected, f"{what}: got {actual!r}, expected {expected!r}")


def check_rosbags(bag, path):
    with Reader(path) as reader:
        conns = {c.topic: c for c in reader.connections}
        expect_eq(sorted(conns), sorted(bag["topics"]), "rosbags topics")
        for name, topic in bag["topics"].items():
            conn = conns[name]
            expect_eq(conn.msgtype, topic["type"], f"rosbags type of {name}")
            expect_eq(conn.msgcount, topic["count"], f"rosbags count of {name}")
            expect_eq(
                [qos_json(q) for q in conn.ext.offered_qos_profiles],
                [topic["qos"]],
                f"rosbags qos of {name}",
            )
            expect_eq(conn.ext.serialization_format, "cdr", f"rosbags format of {name}")
            if bag["form"] == "dir":
                expect_eq(conn.digest, topic["type_hash"] or "", f"rosbags hash of {name}")
            expect_eq(conn.msgdef.data, topic["schema_text"], f"rosbags msgdef of {name}")
        expect_eq(reader.message_count, len(bag["messages"]), "rosbags message_count")
        got = [
            (c.topic, t, bytes(raw).hex())
            for c, t, raw in reader.messages()
        ]
        want = [(m["topic"], m["log_time"], m["data"]) for m in bag["messages"]]
        expect_eq(got, want, "rosbags messages")
        if bag["form"] == "dir":
            expect_eq(reader.ros_distro, bag["ros_distro"], "rosbags ros_distro")


def check_mcap(bag, mcap_path):
    with open(mcap_path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        expect_eq(header.profile, "ros2", "header profile")
        check(header.library.startswith("sssmnet-msgs/"), f"library {header.library!r}")
        summary = reader.get_summary()
        check(summary is not None, "summary present")
        expect_eq(summary.statistics.message_count, len(bag["messages"]), "statistics count")
        check(summary.chunk_indexes, "chunk indexes present")
        for index in summary.chunk_indexes:
            expect_eq(index.compression, bag["compression"], "chunk compression")
            check(index.message_index_offsets, "message indexes after every chunk")
        channels = {c.topic: c for c in summary.channels.values()}
        for name, topic in bag["topics"].items():
            channel = channels[name]
            expect_eq(channel.message_encoding, "cdr", f"message encoding of {name}")
            schema = summary.schemas[channel.schema_id]
            expect_eq(schema.name, topic["type"], f"schema name of {name}")
            expect_eq(schema.encoding, "ros2msg", f"schema encoding of {name}")
            expect_eq(schema.data.decode(), topic["schema_text"], f"schema text of {name}")
            qos = parse_qos(channel.metadata["offered_qos_profiles"])
            expect_eq([qos_json(q) for q in qos], [topic["qos"]], f"channel qos of {name}")
            expect_eq(
                channel.metadata.get("topic_type_hash"), topic["type_hash"], f"hash of {name}"
            )
        got = [
            (c.topic, m.log_time, m.publish_time, m.data.hex())
            for _, c, m in reader.iter_messages(log_time_order=True)
        ]
        want = [(m["topic"], m["log_time"], m["publish_time"], m["data"]) for m in bag["messages"]]
        expect_eq(got, want, "mcap messages")
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        expect_eq(len(records), 1, "rosbag2 metadata records")
        meta = records[0].metadata
        expect_eq(sorted(meta), ["ROS_DISTRO", "serialized_metadata"], "rosbag2 record keys")
        expect_eq(meta["ROS_DISTRO"], bag["ros_distro"], "ROS_DISTRO")
        serialized = YAML(typ="safe").load(meta["serialized_metadata"])
        expect_eq(serialized["version"], 9, "serialized_metadata version")
        expect_eq(serialized["storage_identifier"], "mcap", "serialized storage_identifier")
        expect_eq(serialized["message_count"], len(bag["messages"]), "serialized message_count")
        expect_eq(
            serialized["relative_file_paths"], [Path(mcap_path).name], "serialized file paths"
        )


def check_mcap_ros2(bag, mcap_path):
    texts = [m["text"] for m in bag["messages"] if m["text"] is not None]
    decoded = [
        (m.channel.topic, m.log_time_ns, m.publish_time_ns, m.ros_msg.data)
        for m in read_ros2_messages(mcap_path)
        if m.schema.name == "std_msgs/msg/String"
    ]
    want = [
        (m["topic"], m["log_time"], m["publish_time"], m["text"])
        for m in bag["messages"]
        if m["text"] is not None
    ]
    check(texts, "the bag has String messages")
    expect_eq(decoded, want, "mcap_ros2 decoded String messages")


def check_metadata_yaml(bag, path):
    doc = YAML(typ="safe").load((path / "metadata.yaml").read_text())
    info = doc["rosbag2_bagfile_information"]
    expect_eq(info["version"], 9, "metadata.yaml version")
    expect_eq(info["storage_identifier"], "mcap", "storage_identifier")
    expect_eq(info["relative_file_paths"], [f"{path.name}_0.mcap"], "relative_file_paths")
    expect_eq(info["compression_format"], "", "compression_format")
    expect_eq(info["compression_mode"], "", "compression_mode")
    expect_eq(info["message_count"], len(bag["messages"]), "message_count")
    times = [m["log_time"] for m in bag["messages"]]
    expect_eq(info["starting_time"]["nanoseconds_since_epoch"], min(times), "starting_time")
    expect_eq(info["duration"]["nanoseconds"], max(times) - min(times), "duration")
    expect_eq(len(info["files"]), 1, "files")
    expect_eq(info["files"][0]["path"], f"{path.name}_0.mcap", "files[0].path")
    expect_eq(info["files"][0]["message_count"], len(bag["messages"]), "files[0].message_count")
    expect_eq(info["ros_distro"], bag["ros_distro"], "ros_distro")
    for entry in info["topics_with_message_count"]:
        meta = entry["topic_metadata"]
        topic = bag["topics"][meta["name"]]
        expect_eq(entry["message_count"], topic["count"], f"count of {meta['name']}")
        expect_eq(meta["type"], topic["type"], f"type of {meta['name']}")
        expect_eq(meta["serialization_format"], "cdr", "serialization_format")
        check(isinstance(meta["offered_qos_profiles"], list), "v9 qos is a list")
        check(isinstance(meta["offered_qos_profiles"][0]["history"], str), "v9 enum names")
        expect_eq(
            [qos_json(q) for q in parse_qos(meta["offered_qos_profiles"])],
            [topic["qos"]],
            f"metadata qos of {meta['name']}",
        )
        expect_eq(meta["type_description_hash"], topic["type_hash"] or "", "type hash")


def main():
    manifest = json.loads(Path(sys.argv[1]).read_text())
    for bag in manifest["bags"]:
        path = Path(bag["path"])
        try:
            check_rosbags(bag, path)
            mcap_path = path / f"{path.name}_0.mcap" if bag["form"] == "dir" else path
            check_mcap(bag, mcap_path)
            check_mcap_ros2(bag, mcap_path)
            if bag["form"] == "dir":
                check_metadata_yaml(bag, path)
        except Exception as exc:  # report which bag, then fail
            print(f"FAIL {path}: {type(exc).__name__}: {exc}", file=sys.stderr)
            sys.exit(1)
        print(f"ok {path} ({len(bag['messages'])} messages)")


if __name__ == "__main__":
    main()
