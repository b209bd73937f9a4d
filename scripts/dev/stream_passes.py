#!/usr/bin/env python3
"""What a scene's second visit starts from: per scene of a stream benchmark run, bad-1 of its
first scored pair (1-2) on the second pass against the same pair at the start of the first
pass's last block, and the second pass's last block against the first pass's (the benchmark's
`second_pass_not_worse`). With a set of weights per scene the second visit's first frame is
inferred with the weights the scene's memory kept, so the first difference is what was
published in the first visit's last second or after the scene left.

    scripts/dev/stream_passes.py benchmarks/stream_guard/BU_*/ [...] [--rate 5]

Reads `on_<rate>hz/frames.csv` (a run folder of scripts/stream_benchmark.py) or
`on_<rate>hz_frames.csv` (as kept in benchmarks/stream_guard/).
"""
import argparse
import csv
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import make_bags as mb  # noqa: E402
import stream_benchmark as sb  # noqa: E402


def errors(folder, rate):
    tag = f'{rate:g}hz'
    for path in (folder / f'on_{tag}' / 'frames.csv', folder / f'on_{tag}_frames.csv'):
        if path.exists():
            with path.open() as f:
                return {int(r['stamp_ns']): float(r['all_bad_1']) for r in csv.DictReader(f) if r['all_bad_1'] not in ('', 'NaN')}
    raise SystemExit(f'{folder}: no on_{tag}/frames.csv or on_{tag}_frames.csv')


def runs_and_stream(doc):
    """The command line of the stream dev scripts (run folders, `--rate`) described by `doc`, and
    the stream's frames in order (`stream_benchmark.stream_order`)."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('runs', type=Path, nargs='+')
    ap.add_argument('--rate', type=float, default=5.0, help='the rate the stream was recorded at')
    a = ap.parse_args()
    return a, sb.stream_order(mb.MB_SCENES, int(1e9 / a.rate))


def main():
    a, seq = runs_and_stream(__doc__)
    k = len(sb.SCORED)
    for run in a.runs:
        e = errors(run, a.rate)
        start, end, cells = 0, 0, []
        for scene in mb.MB_SCENES:
            scored = lambda p: [(s, pair) for s, p_, sc, pair, ok in seq if p_ == p and sc == scene and ok]
            first, second = scored(1), scored(2)
            last1 = {pair: e[s] for s, pair in first[-k:] if s in e}
            last2 = {pair: e[s] for s, pair in second[-k:] if s in e}
            s0, p0 = second[0]
            d_start = e[s0] - last1[p0] if s0 in e and p0 in last1 else float('nan')
            common = sorted(set(last1) & set(last2))
            d_end = sum(last2[p] - last1[p] for p in common) / len(common) if common else float('nan')
            start += d_start > 0
            end += d_end > 0
            cells.append(f'{scene} {d_start:+.2f} / {d_end:+.2f}')
        print(f'{run.name}: second visit worse at its first frame on {start} of {len(cells)} scenes, '
              f'at its end on {end} (first frame / end, points of bad-1)')
        print('   ' + '; '.join(cells))
    return 0


if __name__ == '__main__':
    sys.exit(main())
