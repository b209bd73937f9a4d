#!/usr/bin/env python3
"""Proxy labels on the 13 developer Middlebury scenes (third size, non-occluded pixels), side by
side in one run on the same pairs at 8 bits a channel: the project's semi-global matcher
(`sssmnet label`, what the trainer labels frames with, unfilled) and OpenCV SGBM-3way's own
confident pixels (its left-right check with disp12MaxDiff 1, uniqueness 10 and 25, speckle
filter; no hole filling). Ground truth only scores.

  .venv/bin/python scripts/evaluate_proxy.py [--out runs/proxy_eval] [--matcher '{p2: 150}']
"""
import argparse, json, os, subprocess, sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, '..', 'shared', 'data', 'middlebury')
BIN = os.path.join(ROOT, 'target', 'release', 'sssmnet')
SCALE = '0.6667'

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=os.path.join(ROOT, 'runs', 'proxy_eval'))
    ap.add_argument('--matcher', default='{}')
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    scenes = sorted(d for d in os.listdir(DATA) if os.path.isdir(os.path.join(DATA, d)))
    ours_json = os.path.join(a.out, 'matcher.json')
    # The matcher's own labels, unfilled, at 8 bits a channel as SGBM gets them (and the node).
    subprocess.run([BIN, 'label', '--data', DATA, '--scale', SCALE, '--matcher', a.matcher, '--fill', '0',
                    '--segments', '0', '--edge-margin', '0', '--json', ours_json],
                   check=True, stdout=subprocess.DEVNULL)
    ours = {p['name'].split('/')[0]: p for p in json.load(open(ours_json))['pairs']}
    sgbm = {}
    for u in (10, 25):
        out = subprocess.run([sys.executable, os.path.join(ROOT, 'scripts', 'dev', 'sgbm.py'), 'labels',
                              *[os.path.join(DATA, s) for s in scenes], '--scale', SCALE, '--uniqueness', str(u)],
                             check=True, capture_output=True, text=True).stdout
        sgbm[u] = {p['name']: p for p in json.loads(out)['pairs']}
    print(f"{'scene':<11} {'ours: density bad-1':>20} | {'SGBM u10: density bad-1':>24} | {'SGBM u25: density bad-1':>24}")
    rows = []
    for s in scenes:
        o, g10, g25 = ours[s]['labels'], sgbm[10][s], sgbm[25][s]
        rows.append({'scene': s, 'ours': o, 'ours_ms': ours[s]['ms'], 'sgbm_u10': g10, 'sgbm_u25': g25})
        print(f"{s:<11} {o['density']:10.1f} % {o['bad_1']:6.2f} | {g10['density']:14.1f} % {g10['bad_1']:6.2f} | "
              f"{g25['density']:14.1f} % {g25['bad_1']:6.2f}")
    mean = lambda k, m: sum(r[k][m] for r in rows) / len(rows)
    means = {k: {m: mean(k, m) for m in ('density', 'bad_0_5', 'bad_1')} for k in ('ours', 'sgbm_u10', 'sgbm_u25')}
    print(f"{'Mean':<11} {means['ours']['density']:10.1f} % {means['ours']['bad_1']:6.2f} | "
          f"{means['sgbm_u10']['density']:14.1f} % {means['sgbm_u10']['bad_1']:6.2f} | "
          f"{means['sgbm_u25']['density']:14.1f} % {means['sgbm_u25']['bad_1']:6.2f}")
    json.dump({'rows': rows, 'mean': means, 'matcher': json.load(open(ours_json))['matcher']},
              open(os.path.join(a.out, 'results.json'), 'w'), indent=1)

if __name__ == '__main__':
    main()
