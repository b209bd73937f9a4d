#!/usr/bin/env python3
"""What the drift guard said during each scene's visits: for a stream benchmark run in virtual time
(`stream_benchmark.py --trainer-ms`), per scene and pass, the guard's judgements of the weights
trained while the scene was in view (P published, W withheld, D discarded, with the mean error
on the held-back frames relative to the best published weights'), how many of the published were
worse than the best on those frames, and the bad-1 of the visit's first and last scored block.

    scripts/dev/stream_judgements.py runs/NAME [--scene Wood2] [--rate 5]

Reads `on_<rate>hz/summary.json` (`virtual_trainer.judgements`) or `on_<rate>hz_summary.json` (as
kept in benchmarks/stream_virtual/), and the per-frame errors `stream_passes.py` reads.
"""
import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import stream_benchmark as sb  # noqa: E402
from stream_passes import errors as frame_errors  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('run', type=Path)
    ap.add_argument('--scene', help='one scene (default: all)')
    ap.add_argument('--rate', type=float, default=5.0, help='the rate the stream was recorded at')
    a = ap.parse_args()
    results = json.loads((a.run / 'results.json').read_text())
    tag = f'on_{a.rate:g}hz'
    path = next((p for p in (a.run / tag / 'summary.json', a.run / f'{tag}_summary.json') if p.exists()), None)
    summary = json.loads(path.read_text()) if path else {}
    judgements = (summary.get('virtual_trainer') or {}).get('judgements')
    if judgements is None:
        sys.exit(f'{a.run}: no judgements (a run with --trainer-ms, by a program from 2026-12-23, night, on)')
    errors = frame_errors(a.run, a.rate)
    period = int(1e9 / a.rate)
    seq = sb.stream_order(results['scenes'], period)
    k = len(sb.SCORED)
    worse_published = 0
    for pass_ in (1, 2):
        for scene in results['scenes']:
            if a.scene and scene != a.scene:
                continue
            visit = [(s, ok) for s, p, sc, _, ok in seq if p == pass_ and sc == scene]
            begin, end = visit[0][0], visit[-1][0] + period
            scored = [s for s, ok in visit if ok]
            block = lambda part: sum(errors[s] for s in part if s in errors) / max(1, sum(s in errors for s in part))
            said = [(v, r) for t, _, v, r in judgements if begin <= t < end]
            worse = sum(v == 'published' and r is not None and r > 1 for v, r in said)
            worse_published += worse
            cells = ' '.join(f"{v[0].upper()}{'' if r is None else f'{r:.3f}'}" for v, r in said)
            print(f'pass {pass_} {scene:11s} bad-1 {block(scored[:k]):6.2f} -> {block(scored[-k:]):6.2f}; '
                  f'published worse than the best: {worse}; {cells}')
    print(f'published while worse than the best on the held-back frames: {worse_published}')


if __name__ == '__main__':
    main()
