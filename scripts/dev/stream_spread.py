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
    misses = defaultdict(lambda: {'first': [], 'second': []})
    totals = [0, 0, 0, 0.0]
    for run in a.runs:
        r = json.loads((run / 'results.json').read_text())['rates'][tag]
        scenes = r['scenes']
        first = {s: v['last'] - v['first'] for s, v in scenes.items() if not v['last_below_first']}
        second = {s: v['second_pass'] - v['end_of_first_pass'] for s, v in scenes.items() if not v['second_pass_not_worse']}
        for s, d in first.items():
            misses[s]['first'].append(d)
        for s, d in second.items():
            misses[s]['second'].append(d)
        mean = r['mean_bad1']['on']
        cells = [f'{s} {d:+.2f}' for s, d in first.items()] + [f'{s} {d:+.2f} (2nd)' for s, d in second.items()]
        print(f'{run.name}: {len(scenes) - len(first)} / {len(scenes) - len(second)} / {mean:.2f} '
              f"(off {r['mean_bad1']['off']:.2f}); misses: {', '.join(cells) or 'none'}")
        totals = [totals[0] + len(scenes) - len(first), totals[1] + len(scenes) - len(second),
                  totals[2] + len(scenes), totals[3] + mean]
    n = len(a.runs)
    print(f'{n} runs: {totals[0]} of {totals[2]} first visits better, {totals[1]} second passes no worse, '
          f'mean bad-1 {totals[3] / n:.2f}')
    mean = lambda v: sum(v) / len(v)
    for s in sorted(misses, key=lambda s: -len(misses[s]['first']) - len(misses[s]['second'])):
        m = misses[s]
        parts = [f"first visit not better in {len(m[k])} ({mean(m[k]):+.2f})" if k == 'first'
                 else f"second pass worse in {len(m[k])} ({mean(m[k]):+.2f})" for k in ('first', 'second') if m[k]]
        print(f'  {s:11s} ' + '; '.join(parts))
    return 0


if __name__ == '__main__':
    sys.exit(main())
