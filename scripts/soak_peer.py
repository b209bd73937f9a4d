#!/usr/bin/env python3
"""The camera side of scripts/soak.sh (Cyclone DDS, no ROS): publishes a real rectified pair
(Motorcycle, resized to --width x --height) with its camera_infos at --rate Hz for --duration
seconds, counts the node's disparities, keeps its newest /diagnostics, and samples the node's
resident memory (/proc/PID/status VmRSS) every --every seconds.

Prints one line per sample, then a summary, and exits 1 when memory grew after the replay buffer
filled by more than --rss-slack-mib (0 otherwise; 2 on a setup error).
"""

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import cv2
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "node/tests/py"))
from e2e_common import Camera, SetupError  # noqa: E402
from rcl_interfaces_idl import Time  # noqa: E402

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
# Motorcycle's rig at 741x500 (Middlebury 2014), scaled with the image.
MC_W, MC_FOCAL, MC_BASELINE, MC_OFFSET = 741.0, 995.0, 0.193, 31.1


def rss_mib(pid):
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--node-pid", type=int, required=True)
    ap.add_argument("--data", required=True, help="folder with left.png and right.png")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--rate", type=float, default=30.0)
    ap.add_argument("--width", type=int, default=640)
    ap.add_argument("--height", type=int, default=480)
    ap.add_argument("--every", type=float, default=10.0)
    ap.add_argument("--capacity", type=int, required=True, help="online_learning.replay_capacity of the node")
    ap.add_argument("--rss-slack-mib", type=float, default=64.0)
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="soak_"))
    s = args.width / MC_W
    for side in ("left", "right"):
        img = cv2.cvtColor(cv2.imread(str(Path(args.data) / f"{side}.png")), cv2.COLOR_BGR2RGB)
        img = cv2.resize(img, (args.width, args.height), interpolation=cv2.INTER_AREA)
        (tmp / f"{side}.rgb").write_bytes(img.tobytes())
    cam_args = argparse.Namespace(
        ns="/stereo", left=str(tmp / "left.rgb"), right=str(tmp / "right.rgb"), width=args.width,
        height=args.height, focal=MC_FOCAL * s, baseline=MC_BASELINE, offset=MC_OFFSET * s,
    )
    dp = DomainParticipant(args.domain)
    cam = Camera(dp, cam_args)
    try:
        cam.wait_matched()
        cam.warm_up(timeout=120.0, period=1.0)
    except SetupError as e:
        print(json.dumps({"setup_error": str(e)}))
        return 2

    period = 1.0 / args.rate
    t0 = time.monotonic()
    next_pub, next_sample = t0, t0
    sent = outputs = 0
    diag, level, message = {}, "?", ""
    samples = []
    print(f"{'t_s':>6} {'rss_mib':>8} {'sent':>6} {'outputs':>7} {'steps':>6} {'buffer':>6} "
          f"{'superseded':>10} {'drops_total':>11}  level: message", flush=True)
    while True:
        now = time.monotonic()
        if now - t0 >= args.duration:
            break
        if now >= next_pub:
            ns = time.time_ns()
            cam.publish(Time(ns // 1_000_000_000, ns % 1_000_000_000))
            sent += 1
            next_pub += period
            if next_pub < now:  # the peer fell behind: keep the rate, do not burst
                next_pub = now + period
        outputs += len(cam.take_disparities())
        for a in cam.diagnostics.take(N=100):
            if isinstance(a, InvalidSample):
                continue
            for st in a.status:
                if st.name.endswith(": stereo depth"):
                    diag = {kv.key: kv.value for kv in st.values}
                    level, message = LEVELS.get(st.level, str(st.level)), st.message
        if now >= next_sample:
            rss = rss_mib(args.node_pid)
            row = {
                "t_s": round(now - t0, 1), "rss_mib": round(rss, 1), "sent": sent, "outputs": outputs,
                "trainer_steps": int(diag.get("trainer_steps", 0)),
                "buffer_frames": int(diag.get("replay_buffer_frames", 0)),
                "level": level, "message": message, "diag": diag,
            }
            samples.append(row)
            print(f"{row['t_s']:>6.0f} {rss:>8.1f} {sent:>6} {outputs:>7} {row['trainer_steps']:>6} "
                  f"{row['buffer_frames']:>6} {diag.get('drops_superseded', '?'):>10} "
                  f"{diag.get('drops_total', '?'):>11}  {level}: {message}", flush=True)
            next_sample += args.every
        time.sleep(0.002)

    final = samples[-1]["diag"] if samples else diag
    drops = {k[len("drops_"):]: int(v) for k, v in final.items() if k.startswith("drops_") and k != "drops_total"}
    full_at = next((r for r in samples if r["buffer_frames"] >= args.capacity), None)
    summary = {
        "duration_s": args.duration, "rate_hz": args.rate, "size": [args.width, args.height],
        "pairs_sent": sent, "achieved_rate_hz": round(sent / args.duration, 2), "outputs_received": outputs,
        "trainer_steps": int(final.get("trainer_steps", 0)),
        "drops_by_reason_images": drops,
        "replay_buffer_frames": int(final.get("replay_buffer_frames", 0)),
        "replay_buffer_mib": final.get("replay_buffer_mib"),
        "last_level": level, "last_message": message,
        "rss_mib_start": samples[0]["rss_mib"] if samples else None,
        "rss_mib_end": samples[-1]["rss_mib"] if samples else None,
        "rss_mib_max": max((r["rss_mib"] for r in samples), default=None),
    }
    ok = True
    if full_at is None:
        summary["memory_flat"] = f"not checked: the replay buffer did not fill ({args.capacity} frames) within the run"
    else:
        after = [r["rss_mib"] for r in samples if r["t_s"] >= full_at["t_s"]]
        growth = max(after) - after[0]
        ok = growth <= args.rss_slack_mib
        summary["buffer_full_at_s"] = full_at["t_s"]
        summary["rss_growth_after_full_mib"] = round(growth, 1)
        summary["memory_flat"] = "yes" if ok else f"NO: grew {growth:.1f} MiB (> {args.rss_slack_mib}) after the buffer filled"
    print("SUMMARY " + json.dumps(summary), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
