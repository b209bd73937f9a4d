#!/usr/bin/env python3
"""An independent DDS peer (Cyclone DDS, no ROS) that exercises the node's parameter services the
way `ros2 param` does, in either service layout, and checks the answers and /parameter_events.

usage: param_client.py --domain D --node /stereo/sssmnet --layout cyclone|plain --value 0.002

Prints one JSON line with what it saw; exits 0 when every check passed, 1 otherwise (with the
failed checks in the JSON), 2 on a setup error (e.g. the node never matched).
"""

import argparse
import json
import random
import sys
import time

from cyclonedds.core import Qos, Policy
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic
from cyclonedds.util import duration

import rcl_interfaces_idl as rcl
from e2e_common import SetupError, wait_until

# rmw_qos_profile_services_default; /parameter_events as rclcpp subscribes it.
SERVICE_QOS = Qos(
    Policy.Reliability.Reliable(duration(seconds=1)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(10),
)
EVENTS_QOS = Qos(
    Policy.Reliability.Reliable(duration(seconds=1)),
    Policy.Durability.Volatile,
    Policy.History.KeepLast(100),
)
MATCH_TIMEOUT_S = 20.0
REPLY_TIMEOUT_S = 10.0


class ServiceClient:
    """One service of the node, in one layout."""

    def __init__(self, dp, node_fqn, service, layout):
        self.layout = layout
        self.service = service
        types = rcl.SERVICES[service]
        self.req_type = types[(layout, "Request")]
        self.resp_type = types[(layout, "Response")]
        rq = Topic(dp, f"rq{node_fqn}/{service}Request", self.req_type, qos=SERVICE_QOS)
        rr = Topic(dp, f"rr{node_fqn}/{service}Reply", self.resp_type, qos=SERVICE_QOS)
        self.writer = DataWriter(dp, rq, qos=SERVICE_QOS)
        self.reader = DataReader(dp, rr, qos=SERVICE_QOS)
        # rmw_cyclonedds puts the client's publication handle here; any 64-bit id works as long as
        # the reply echoes it.
        self.guid = random.getrandbits(63)
        self.seq = 0

    def wait_matched(self):
        # A volatile writer's sample is lost unless the reader has matched (both directions).
        wait_until(
            lambda: self.writer.get_matched_subscriptions() and self.reader.get_matched_publications(),
            MATCH_TIMEOUT_S,
            f"{self.service} server to match",
        )

    def call(self, **fields):
        self.seq += 1
        if self.layout == "cyclone":
            fields = {"guid": self.guid, "seq": self.seq, **fields}
        self.writer.write(self.req_type(**fields))
        end = time.monotonic() + REPLY_TIMEOUT_S
        while time.monotonic() < end:
            for s in self.reader.take(N=10):
                if isinstance(s, InvalidSample):
                    continue  # a writer left; not a reply
                if self.layout == "cyclone" and (s.guid, s.seq) != (self.guid, self.seq):
                    raise AssertionError(f"{self.service}: reply header {(s.guid, s.seq)} != request {(self.guid, self.seq)}")
                return s
            time.sleep(0.01)
        raise SetupError(f"{self.service}: no reply within {REPLY_TIMEOUT_S}s")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--node", required=True)
    ap.add_argument("--layout", choices=["cyclone", "plain"], required=True)
    ap.add_argument("--value", type=float, required=True, help="new online_learning.learning_rate")
    ap.add_argument("--preset", required=True, help="the node's model.preset (its default)")
    args = ap.parse_args()

    failures = []
    seen = {"layout": args.layout}

    def check(cond, what):
        if not cond:
            failures.append(what)

    dp = DomainParticipant(args.domain)
    clients = {name: ServiceClient(dp, args.node, name, args.layout) for name in rcl.SERVICES}
    events_topic = Topic(dp, "rt/parameter_events", rcl.ParameterEvent, qos=EVENTS_QOS)
    events = DataReader(dp, events_topic, qos=EVENTS_QOS)
    try:
        for c in clients.values():
            c.wait_matched()
        wait_until(lambda: events.get_matched_publications(), MATCH_TIMEOUT_S, "/parameter_events writer")
        # Matching seen from this side does not mean the node's reply writer has matched our reader
        # yet (discovery is asynchronous on each side); a reply sent before that is lost.
        time.sleep(1.0)

        # list_parameters, recursive (what `ros2 param list` sends)
        r = clients["list_parameters"].call(prefixes=[], depth=0)
        names = list(r.result.names)
        seen["list_count"] = len(names)
        check("online_learning.learning_rate" in names, "list: learning_rate listed")
        check("qos.publisher.depth" in names, "list: nested qos names listed")
        check("online_learning" in r.result.prefixes, "list: prefixes")

        # get_parameters
        r = clients["get_parameters"].call(names=["online_learning.learning_rate", "model.preset"])
        got = [rcl.python_value(v) for v in r.values]
        seen["get_before"] = got
        check(len(got) == 2 and got[1] == args.preset, f"get: model.preset is {args.preset!r}")
        check(len(got) == 2 and isinstance(got[0], float), "get: learning_rate is a double")
        r = clients["get_parameters"].call(names=["no.such.parameter"])
        check(len(r.values) == 0, "get: undeclared name answers an empty list (rclcpp)")

        # get_parameter_types / describe_parameters
        r = clients["get_parameter_types"].call(names=["queue_size", "no.such.parameter"])
        check(list(r.types) == [rcl.INTEGER, rcl.NOT_SET], f"get_types: {list(r.types)}")
        r = clients["describe_parameters"].call(names=["online_learning.batch_size", "model.preset"])
        check(len(r.descriptors) == 2, "describe: two descriptors")
        if len(r.descriptors) == 2:
            ir = r.descriptors[0].integer_range
            check(len(ir) == 1 and (ir[0].from_value, ir[0].to_value) == (1, 16), "describe: batch_size range [1,16]")
            check(r.descriptors[1].read_only, "describe: model.preset read-only")

        # set_parameters: accepted, and announced on /parameter_events
        events.take(N=100)  # drop anything older
        r = clients["set_parameters"].call(parameters=[rcl.Parameter("online_learning.learning_rate", rcl.value(args.value))])
        seen["set_ok"] = [(x.successful, x.reason) for x in r.results]
        check(len(r.results) == 1 and r.results[0].successful, "set: valid learning_rate accepted")
        r = clients["get_parameters"].call(names=["online_learning.learning_rate"])
        check([rcl.python_value(v) for v in r.values] == [args.value], "set: new value read back")

        event = None
        end = time.monotonic() + REPLY_TIMEOUT_S
        while event is None and time.monotonic() < end:
            for e in events.take(N=10):
                if isinstance(e, InvalidSample):
                    continue
                for p in e.changed_parameters:
                    if p.name == "online_learning.learning_rate" and rcl.python_value(p.value) == args.value:
                        event = e
            time.sleep(0.01)
        check(event is not None, "/parameter_events: accepted change announced")
        if event is not None:
            seen["event_node"] = event.node
            check(event.node == args.node, f"/parameter_events: node {event.node}")

        # refusals, each with a reason
        bad = [
            ("online_learning.learning_rate", 0.5, "range"),
            ("online_learning.learning_rate", 1, "type"),
            ("model.preset", "paper", "read-only"),
            ("no.such.parameter", True, "not declared"),
        ]
        r = clients["set_parameters"].call(parameters=[rcl.Parameter(n, rcl.value(v)) for n, v, _ in bad])
        seen["refusals"] = [x.reason for x in r.results]
        check(len(r.results) == len(bad), "set: one result per parameter")
        for (n, v, word), res in zip(bad, r.results):
            check(not res.successful and word in res.reason, f"set {n}={v!r} refused mentioning '{word}': {res.reason!r}")
        r = clients["get_parameters"].call(names=["online_learning.learning_rate"])
        check([rcl.python_value(v) for v in r.values] == [args.value], "refused change left the value alone")

        # set_parameters_atomically: all or none
        r = clients["set_parameters_atomically"].call(parameters=[
            rcl.Parameter("publish_confidence", rcl.value(True)),
            rcl.Parameter("confidence_threshold", rcl.value(2.0)),
        ])
        check(not r.result.successful and "range" in r.result.reason, f"atomic: refused ({r.result.reason!r})")
        r = clients["get_parameters"].call(names=["publish_confidence"])
        check([rcl.python_value(v) for v in r.values] == [False], "atomic: nothing applied")
    except SetupError as e:
        print(json.dumps({**seen, "setup_error": str(e)}))
        return 2
    print(json.dumps({**seen, "failures": failures}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
