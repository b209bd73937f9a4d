#!/usr/bin/env python3
"""Does a signal the node has without ground truth see what an adaptation does to the pixels the
matcher leaves unlabelled? Reads `sssmnet eval --adapt-steps N --json` files (their per-pair
`guard` objects) and compares, over all their adaptations, each signal's change with the change
of the ground truth's bad-1 on the unlabelled pixels.

    scripts/dev/guard_signals.py benchmarks/guard_signals/*.json
"""
import json
import statistics
import sys

SIGNALS = ('lr_inconsistency_unlabelled', 'lr_inconsistency', 'proxy_bad_1')


def corr(a, b):
    ma, mb = statistics.mean(a), statistics.mean(b)
    sa = sum((x - ma) ** 2 for x in a) ** 0.5
    sb = sum((y - mb) ** 2 for y in b) ** 0.5
    return sum((x - ma) * (y - mb) for x, y in zip(a, b)) / (sa * sb)


rows = []
for path in sys.argv[1:]:
    for pair in json.load(open(path))['pairs']:
        g = pair.get('guard')
        if not g:
            continue
        split = g['ground_truth_split']
        gt = split['after']['unlabelled'] - split['before']['unlabelled']
        rows.append((path, pair['name'], gt, {s: g['after'][s] - g['before'][s] for s in SIGNALS}))
if not rows:
    sys.exit('no adaptation with a guard object in these files')
gt = [r[2] for r in rows]
worse = [r for r in rows if r[2] > 0]
print(f'{len(rows)} adaptations; the unlabelled pixels got worse on {len(worse)}')
for s in SIGNALS:
    d = [r[3][s] for r in rows]
    print(f'{s:30} correlation with the unlabelled change {corr(gt, d):+.3f}; '
          f'rose on {sum(r[3][s] > 0 for r in worse)} of those {len(worse)}, '
          f'on {sum(r[3][s] > 0 for r in rows if r[2] <= 0)} of the other {len(rows) - len(worse)}')
print('the largest losses on the unlabelled pixels (points of bad-1), and each signal\'s change:')
for path, name, g, d in sorted(rows, key=lambda r: -r[2])[:8]:
    print(f'  {name:24} {g:+6.2f}  ' + '  '.join(f'{s} {d[s]:+6.2f}' for s in SIGNALS))
