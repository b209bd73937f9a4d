#!/usr/bin/env python3
"""An independent DDS peer (Cyclone DDS, no ROS) that checks what ROS 2 graph tools (`ros2 node
info`, `ros2 service list`) would learn about the node's parameter services: it reads
`ros_discovery_info` (rmw_dds_common/msg/ParticipantEntitiesInfo), finds the node's entry, and
checks that the request reader (`rq/<node>/<service>Request`) and reply writer
(`rr/<node>/<service>Reply`) of each service, as DCPSSubscription/DCPSPublication discover them
on the node's participant, are among the node's reader/writer GIDs. The node's `/parameter_events`
writer, which ros2-client always announced, is checked the same way as a control.

usage: discovery_info_peer.py --domain D --node /stereo/sssmnet

Prints one JSON line with what it saw; exits 0 when every check passed, 1 otherwise (with the
missing endpoints in the JSON), 2 on a setup error (the node or its endpoints never appeared).
"""

import argparse
import json
import sys
import time

from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

from rcl_interfaces_idl import SERVICES
from rmw_dds_common_idl import Gid, ParticipantEntitiesInfo

# Reliable and transient-local, as rmw subscribes it (a late joiner gets each participant's latest
# sample); deeper than rmw's history, so that no participant's sample is replaced between polls.
DISCOVERY_QOS = Qos(
    Policy.Reliability.Reliable(duration(seconds=1)),
    Policy.Durability.TransientLocal,
    Policy.History.KeepLast(100),
)
TIMEOUT_S = 20.0


def gid_bytes(gid: Gid) -> bytes:
    return bytes(gid.data)


class Graph:
    """What the peer has discovered so far: each participant's latest entities info, and the
    endpoints by (participant GUID, topic)."""

    def __init__(self, dp):
        self.info_reader = DataReader(dp, Topic(dp, "ros_discovery_info", ParticipantEntitiesInfo, qos=DISCOVERY_QOS),
                                      qos=DISCOVERY_QOS)
        self.pub_reader = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
        self.sub_reader = BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)
        self.infos = {}  # participant GUID -> [NodeEntitiesInfo]
        self.writers = {}  # (participant GUID, topic) -> {endpoint GUID}
        self.readers = {}

    def poll(self):
        for s in self.info_reader.take(N=100):
            if not isinstance(s, InvalidSample):
                self.infos[gid_bytes(s.gid)] = s.node_entities_info_seq
        for reader, seen in ((self.pub_reader, self.writers), (self.sub_reader, self.readers)):
            for s in reader.take(N=1000):
                if not isinstance(s, InvalidSample):
                    seen.setdefault((s.participant_key.bytes, s.topic_name), set()).add(s.key.bytes)

    def node(self, ns, name):
        """(participant GUID, NodeEntitiesInfo) of the node, or None."""
        for participant, nodes in self.infos.items():
            for n in nodes:
                if (n.node_namespace, n.node_name) == (ns, name):
                    return participant, n
        return None


def check(graph, ns, name, fqn):
    """(missing expected endpoints, details); missing is None while something is not discovered."""
    found = graph.node(ns, name)
    if found is None:
        return None, {"node": "not in ros_discovery_info"}
    participant, info = found
    announced_readers = {gid_bytes(g) for g in info.reader_gid_seq}
    announced_writers = {gid_bytes(g) for g in info.writer_gid_seq}
    expected = [("writer", "rt/parameter_events")]
    for s in SERVICES:
        expected += [("reader", f"rq{fqn}/{s}Request"), ("writer", f"rr{fqn}/{s}Reply")]
    missing, undiscovered = [], []
    for kind, topic in expected:
        endpoints = (graph.readers if kind == "reader" else graph.writers).get((participant, topic), set())
        announced = announced_readers if kind == "reader" else announced_writers
        if not endpoints:
            undiscovered.append(f"{kind} {topic}")
        elif not endpoints & announced:
            missing.append(f"{kind} {topic}")
    details = {"announced_readers": len(announced_readers), "announced_writers": len(announced_writers),
               "undiscovered": undiscovered, "missing": missing}
    return (None if undiscovered else missing), details


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--node", required=True, help="fully qualified node name")
    args = ap.parse_args()
    fqn = args.node.rstrip("/")
    ns, _, name = fqn.rpartition("/")
    ns = ns or "/"

    graph = Graph(DomainParticipant(args.domain))
    end = time.monotonic() + TIMEOUT_S
    missing, details = None, {}
    # Entities info may come before the node has announced everything: wait for a passing one.
    while time.monotonic() < end:
        graph.poll()
        missing, details = check(graph, ns, name, fqn)
        if missing == []:
            break
        time.sleep(0.05)
    print(json.dumps({"ok": missing == [], **details}))
    if missing is None:
        sys.exit(2)
    sys.exit(0 if not missing else 1)


if __name__ == "__main__":
    main()
