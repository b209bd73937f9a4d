#!/usr/bin/env python3
"""End-to-end peer (Cyclone DDS, no ROS) for the real `sssmnet node` with online learning: it plays
a camera (a real pair, a few frames a second), watches `trainer_steps` on /diagnostics and drives
`online_learning.enabled` through the parameter services, in one of the two request layouts
(param_client.ServiceClient). Two phases, run as two processes (one layout each: the layouts are
two different types under one topic name):

* `--phase pause` (use `--layout cyclone`): waits until the trainer has stepped (and times its
  pace), sets enabled=false, checks that `trainer_steps` grows by at most the step in flight over
  `--hold` seconds or 5 steps' time, whichever is longer, while disparities keep coming; an
  invalid value is refused with a reason and leaves the value alone; list/get answer.
* `--phase resume` (use `--layout plain`): checks the trainer is still paused, sets enabled=true
  and waits until `trainer_steps` grows again; an invalid value is refused with a reason.

usage: e2e_trainer.py --phase pause|resume --layout cyclone|plain --node /stereo/sssmnet
                      --domain D --ns /stereo --left L.rgb --right R.rgb --width W --height H
                      --focal F --baseline B --offset O [--hold 3]

Prints one JSON line; exits 0 when every check passed, 1 otherwise, 2 on a setup error.
"""

import argparse
import json
import sys
import time

from cyclonedds.domain import DomainParticipant

import rcl_interfaces_idl as rcl
from e2e_common import Camera, SetupError, add_camera_args
from param_client import ServiceClient
from rcl_interfaces_idl import Time

FRAME_PERIOD_S = 0.4
STEP_TIMEOUT_S = 180.0
ENABLED = "online_learning.enabled"


class Session:
    """The camera loop: publishes a frame every FRAME_PERIOD_S and keeps the newest diagnostics."""

    def __init__(self, cam):
        self.cam = cam
        self.k = 0
        self.next_frame = 0.0
        self.diag = {}
        self.diag_count = 0
        self.disparities = 0

    def pump(self, seconds):
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if now >= self.next_frame:
                # Wall-clock stamps, like a driver: they keep increasing across the two phases
                # (the synchronizer drops pairs older than the last one it emitted).
                ns = time.time_ns()
                self.cam.publish(Time(ns // 1_000_000_000, ns % 1_000_000_000))
                self.k += 1
                self.next_frame = now + FRAME_PERIOD_S
            self.disparities += len(self.cam.take_disparities())
            for d in self.cam.take_diagnostics():
                self.diag = d
                self.diag_count += 1
            if now >= end:
                return
            time.sleep(0.02)

    def steps(self):
        return int(self.diag.get("trainer_steps", "-1"))

    def fresh_diag(self, timeout=10.0):
        """Pumps until a /diagnostics message newer than now arrives; returns it."""
        count = self.diag_count
        end = time.monotonic() + timeout
        while self.diag_count == count:
            if time.monotonic() > end:
                raise SetupError(f"no /diagnostics within {timeout}s")
            self.pump(0.05)
        return self.diag

    def wait_steps_above(self, n, timeout=STEP_TIMEOUT_S):
        end = time.monotonic() + timeout
        while self.steps() <= n:
            if time.monotonic() > end:
                raise SetupError(f"trainer_steps stayed at {self.steps()} (<= {n}) for {timeout}s: {self.diag}")
            self.pump(0.1)
        return self.steps()


def set_param(client, name, v):
    r = client.call(parameters=[rcl.Parameter(name, rcl.value(v))])
    return [(x.successful, x.reason) for x in r.results]


def get_param(client, name):
    r = client.call(names=[name])
    return [rcl.python_value(v) for v in r.values]


def main():
    ap = argparse.ArgumentParser()
    add_camera_args(ap)
    ap.add_argument("--phase", choices=["pause", "resume"], required=True)
    ap.add_argument("--layout", choices=["cyclone", "plain"], required=True)
    ap.add_argument("--node", required=True)
    ap.add_argument("--hold", type=float, default=3.0, help="seconds trainer_steps must stay put")
    args = ap.parse_args()

    failures = []
    seen = {"phase": args.phase, "layout": args.layout}

    def check(cond, what):
        if not cond:
            failures.append(what)

    dp = DomainParticipant(args.domain)
    try:
        cam = Camera(dp, args)
        clients = {n: ServiceClient(dp, args.node, n, args.layout)
                   for n in ("set_parameters", "get_parameters", "list_parameters")}
        cam.wait_matched()
        for c in clients.values():
            c.wait_matched()
        s = Session(cam)
        s.fresh_diag()

        if args.phase == "pause":
            # The trainer's pace while enabled sets how long the pause must last to tell
            # "stopped" from "slow".
            n1 = s.wait_steps_above(0)
            t1 = time.monotonic()
            s.wait_steps_above(n1 + 1)
            step_s = (time.monotonic() - t1) / (s.steps() - n1)
            seen["steps_start"], seen["s_per_step"] = n1, round(step_s, 3)
            check(s.diag.get("online_learning_enabled") == "true", f"enabled before the pause: {s.diag}")
            seen["set_false"] = set_param(clients["set_parameters"], ENABLED, False)
            check([ok for ok, _ in seen["set_false"]] == [True], f"set enabled=false: {seen['set_false']}")
            check(get_param(clients["get_parameters"], ENABLED) == [False], "get after set false")
            # The first status published after the change says so; only the step in flight then
            # may still land.
            end = time.monotonic() + 10.0
            while s.diag.get("online_learning_enabled") != "false":
                if time.monotonic() > end:
                    raise SetupError(f"/diagnostics never showed the pause: {s.diag}")
                s.pump(0.05)
            at_pause, out_before, t = s.steps(), s.disparities, time.monotonic()
            seen["steps_at_pause"] = at_pause
            hold = max(args.hold, 5 * step_s)
            most = at_pause
            while time.monotonic() - t < hold:
                s.pump(0.1)
                most = max(most, s.steps())
            s.fresh_diag()
            most = max(most, s.steps())
            seen["hold_s"], seen["steps_after_hold"] = round(hold, 2), s.steps()
            check(most <= at_pause + 1, f"trainer_steps grew while disabled: {at_pause} -> {most} in {hold:.1f}s")
            seen["disparities_while_paused"] = s.disparities - out_before
            check(s.disparities > out_before, "no disparity while the trainer was paused")
            # Refusals carry a reason and change nothing.
            seen["refused_int"] = set_param(clients["set_parameters"], ENABLED, 1)
            seen["refused_rate"] = set_param(clients["set_parameters"], "online_learning.learning_rate", 0.5)
            for key, word in (("refused_int", "type"), ("refused_rate", "range")):
                r = seen[key]
                check(len(r) == 1 and not r[0][0] and word in r[0][1], f"{key}: {r}")
            check(get_param(clients["get_parameters"], ENABLED) == [False], "refused value changed enabled")
        else:
            d = s.fresh_diag()
            seen["steps_start"] = s.steps()
            check(d.get("online_learning_enabled") == "false", f"still paused at the start: {d}")
            s.pump(1.0)
            check(s.steps() == seen["steps_start"], f"trainer stepped before resume: {s.diag}")
            seen["refused_str"] = set_param(clients["set_parameters"], ENABLED, "yes")
            r = seen["refused_str"]
            check(len(r) == 1 and not r[0][0] and "type" in r[0][1], f"refused_str: {r}")
            seen["set_true"] = set_param(clients["set_parameters"], ENABLED, True)
            check([ok for ok, _ in seen["set_true"]] == [True], f"set enabled=true: {seen['set_true']}")
            check(get_param(clients["get_parameters"], ENABLED) == [True], "get after set true")
            t = time.monotonic()
            seen["steps_resumed"] = s.wait_steps_above(seen["steps_start"])
            seen["resume_s"] = round(time.monotonic() - t, 2)
            check(s.diag.get("online_learning_enabled") == "true", f"diagnostics after resume: {s.diag}")
            out_before = s.disparities
            s.pump(1.5)
            seen["disparities_while_training"] = s.disparities - out_before
            check(s.disparities > out_before, "no disparity while the trainer was running")

        r = clients["list_parameters"].call(prefixes=["online_learning"], depth=0)
        names = list(r.result.names)
        seen["listed"] = len(names)
        check(ENABLED in names and "online_learning.learning_rate" in names, f"list_parameters: {names}")
        seen["frames_sent"] = s.k
        seen["disparities"] = s.disparities
        seen["trainer_panics"] = s.diag.get("trainer_panics")
        check(s.diag.get("trainer_panics") == "0", f"trainer panics: {s.diag}")
    except SetupError as e:
        print(json.dumps({**seen, "setup_error": str(e)}))
        return 2
    print(json.dumps({**seen, "failures": failures}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
