#!/usr/bin/env python3
"""The spread of the stream benchmark's per-scene verdicts over several runs (other trainer
speeds, or other `online_learning.seed`s of one speed): per run, first visits better / second
passes no worse / mean bad-1 with learning on, and its misses; then per scene, in how many runs
its first visit was not better and its second pass worse, and by how much on average when it was.

    .venv/bin/python scripts/stream_benchmark.py --rates 5 --trainer-ms 496 277 \\
        --set online_learning.seed=1 --out runs/seed1_496
    .venv/bin/python scripts/dev/stream_spread.py runs/seed*_496 benchmarks/stream_virtual/scenereplay_496

Reads each run folder's `results.json`.
"""
import argparse
import json
import sys
from collections import defaultdict
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('runs', type=Path, nargs='+')
    ap.add_argument('--rate', type=float, default=5.0, help='the rate the stream was recorded at')
    a = ap.parse_args()
    tag = f'{a.rate:g}hz'
    # Per scene, the misses of each kind over the runs: how much worse, points of bad-1.
    misses = defaultdict(lambda: {'first': [], 'second': []})
    visits, means = 0, []
    for run in a.runs:
        r = json.loads((run / 'results.json').read_text())['rates'][tag]
        scenes = r['scenes']
        first = {s: v['last'] - v['first'] for s, v in scenes.items() if not v['last_below_first']}
        second = {s: v['second_pass'] - v['end_of_first_pass'] for s, v in scenes.items() if not v['second_pass_not_worse']}
        for kind, missed in (('first', first), ('second', second)):
            for s, d in missed.items():
                misses[s][kind].append(d)
        visits += len(scenes)
        means.append(r['mean_bad1']['on'])
        cells = [f'{s} {d:+.2f}' for s, d in first.items()] + [f'{s} {d:+.2f} (2nd)' for s, d in second.items()]
        print(f'{run.name}: {len(scenes) - len(first)} / {len(scenes) - len(second)} / {means[-1]:.2f} '
              f"(off {r['mean_bad1']['off']:.2f}); misses: {', '.join(cells) or 'none'}")
    missed = {kind: sum(len(m[kind]) for m in misses.values()) for kind in ('first', 'second')}
    print(f'{len(a.runs)} runs: {visits - missed["first"]} of {visits} first visits better, '
          f'{visits - missed["second"]} second passes no worse, mean bad-1 {sum(means) / len(means):.2f}')
    said = {'first': 'first visit not better', 'second': 'second pass worse'}
    for s in sorted(misses, key=lambda s: -len(misses[s]['first']) - len(misses[s]['second'])):
        parts = [f'{said[kind]} in {len(d)} ({sum(d) / len(d):+.2f})' for kind, d in misses[s].items() if d]
        print(f'  {s:11s} ' + '; '.join(parts))
    return 0


if __name__ == '__main__':
    sys.exit(main())
