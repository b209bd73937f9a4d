#!/usr/bin/env python3
"""Which scored pairs a scene's first visit makes better or worse: per scene, over the runs given,
the mean change of bad-1 from the visit's first scored block to its last, pair by pair (the
benchmark's `last_below_first` averages the five). The stream's first frames of a visit are the
scored pairs with left view 1, which fill the scene's replay buffer, and the pair 5-6 comes last.

    scripts/dev/stream_pairs.py benchmarks/stream_guard/E[EFHJMN]_*/ [--rate 5]

Reads what `stream_passes.py` reads.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import make_bags as mb  # noqa: E402
import stream_benchmark as sb  # noqa: E402
from stream_passes import errors, runs_and_stream  # noqa: E402


def main():
    a, seq = runs_and_stream(__doc__)
    k = len(sb.SCORED)
    runs = [errors(run, a.rate) for run in a.runs]
    print(f'first visit, last block - first block, points of bad-1, mean of {len(runs)} run(s):')
    print(f'{"scene":12s} ' + ' '.join(f'{f"{i}-{j}":>5s}' for i, j in sb.SCORED))
    for scene in mb.MB_SCENES:
        scored = [(s, pair) for s, p, sc, pair, ok in seq if p == 1 and sc == scene and ok]
        first, last = dict((pair, s) for s, pair in scored[:k]), dict((pair, s) for s, pair in scored[-k:])
        cells = []
        for pair in sb.SCORED:
            d = [e[last[pair]] - e[first[pair]] for e in runs if first[pair] in e and last[pair] in e]
            cells.append(f'{sum(d) / len(d):+.2f}' if d else '  n/a')
        print(f'{scene:12s} ' + ' '.join(cells))
    return 0


if __name__ == '__main__':
    sys.exit(main())
