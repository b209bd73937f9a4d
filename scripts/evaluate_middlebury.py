#!/usr/bin/env python3
"""The paper's Table 3 protocol on the 13 developer Middlebury scenes (third size, non-occluded):

  (a) the shipped weights as they are, (b) after N online self-supervised iterations on each scene
  alone (default 100, section 4), (c) OpenCV SGBM-3way with hole filling, all in the same run, all
  on the resized pairs at 8 bits a channel, as a camera delivers frames (`sssmnet eval` rounds
  them unless `--float`; SGBM resizes the 8-bit files with cv2.INTER_AREA).

Prints bad-0.5 / bad-1 per scene and the mean row, writes results.json and per-scene disparity and
error PNGs under --out. Usage (after scripts/setup.sh):

  .venv/bin/python scripts/evaluate_middlebury.py [--weights weights/realtime.safetensors] [--steps 100]
"""
import argparse, json, os, subprocess, sys, time
from concurrent.futures import ThreadPoolExecutor

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DATA = os.path.join(ROOT, '..', 'shared', 'data', 'middlebury')
# SSSMNET_BIN: a copy of the program, so that a rebuild during a long run does not change it midway.
BIN = os.environ.get('SSSMNET_BIN', os.path.join(ROOT, 'target', 'release', 'sssmnet'))
SCALE = '0.6667'  # half size -> third size (../shared/README.md)

def sssmnet_eval(scene, weights, steps, out, extra):
    js = os.path.join(out, f'{scene}_steps{steps}.json')
    cmd = [BIN, 'eval', '--data', os.path.join(DATA, scene), '--scale', SCALE, '--json', js,
           '--png', os.path.join(out, f'steps{steps}'), '--adapt-steps', str(steps)] + extra
    if weights:
        cmd += ['--weights', weights]
    t = time.time()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    r = json.load(open(js))['pairs'][0]
    return r['metrics']['noc'], time.time() - t, r.get('adapt_seconds', 0.0)

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--weights', default=None, help='default: the shipped weights of the default preset (DEFAULT_PRESET, node/src/pipeline/settings.rs)')
    ap.add_argument('--steps', type=int, default=100)
    ap.add_argument('--scenes', nargs='*', default=None)
    ap.add_argument('--out', default=os.path.join(ROOT, 'runs', 'middlebury_eval'))
    ap.add_argument('--adapt-lr', default='3e-3')
    ap.add_argument('--adapt-w-volume', default='1')
    ap.add_argument('--adapt-w-max-depth', default='0')
    ap.add_argument('--adapt-w-proxy', default='0.1')
    ap.add_argument('--threads', default=None)
    ap.add_argument('--guided', action='store_true',
                    help="guided inference: the semi-global matcher's confident disparities steer the network (src/guidance.rs)")
    ap.add_argument('--no-local-match', action='store_true',
                    help="score the network's estimate without the local matching around it (model.local_match, src/matcher/local.rs)")
    ap.add_argument('--jobs', type=int, default=1, help='scenes evaluated at once (with --threads 1: one per core)')
    ap.add_argument('--inference-stages', default=None,
                    help="coarse-to-fine stages run at inference (model.inference_stages; 0 = all; default: eval's, the node's)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    scenes = a.scenes or sorted(d for d in os.listdir(DATA) if os.path.isdir(os.path.join(DATA, d)))
    extra = ['--adapt-lr', a.adapt_lr, '--adapt-w-volume', a.adapt_w_volume, '--adapt-w-max-depth', a.adapt_w_max_depth,
             '--adapt-w-proxy', a.adapt_w_proxy] + (['--threads', a.threads] if a.threads else []) \
        + (['--guided'] if a.guided else []) + (['--no-local-match'] if a.no_local_match else []) \
        + (['--inference-stages', a.inference_stages] if a.inference_stages else [])
    sgbm = json.loads(subprocess.run([sys.executable, os.path.join(ROOT, 'scripts', 'dev', 'sgbm.py'), 'eval',
                                      *[os.path.join(DATA, s) for s in scenes], '--scale', SCALE,
                                      '--out', os.path.join(a.out, 'sgbm')],
                                     check=True, capture_output=True, text=True).stdout)
    sgbm = {p['name']: p for p in sgbm['pairs']}
    def one(s):
        base, _, _ = sssmnet_eval(s, a.weights, 0, a.out, extra)
        tuned, wall, adapt_s = sssmnet_eval(s, a.weights, a.steps, a.out, extra)
        print(f"{s:<11} pretrained {base['bad_0_5']:6.2f} {base['bad_1']:6.2f} | {a.steps} it. {tuned['bad_0_5']:6.2f} "
              f"{tuned['bad_1']:6.2f} ({adapt_s:5.1f} s) | SGBM {sgbm[s]['bad_0_5']:6.2f} {sgbm[s]['bad_1']:6.2f}", flush=True)
        return {'scene': s, 'pretrained': base, 'online': tuned, 'sgbm': sgbm[s], 'adapt_seconds': adapt_s}
    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        rows = list(pool.map(one, scenes))
    mean = lambda k, m: sum(r[k][m] for r in rows) / len(rows)
    print('\nbad-0.5 / bad-1 (%, non-occluded, third size)')
    print(f"{'scene':<11} {'pretrained':>15} {'online-tuned':>15} {'SGBM-3way':>15}")
    for r in rows:
        print(f"{r['scene']:<11} {r['pretrained']['bad_0_5']:7.2f} {r['pretrained']['bad_1']:7.2f} "
              f"{r['online']['bad_0_5']:7.2f} {r['online']['bad_1']:7.2f} {r['sgbm']['bad_0_5']:7.2f} {r['sgbm']['bad_1']:7.2f}")
    means = {k: {m: mean(k, m) for m in ('bad_0_5', 'bad_1')} for k in ('pretrained', 'online', 'sgbm')}
    print(f"{'Mean':<11} {means['pretrained']['bad_0_5']:7.2f} {means['pretrained']['bad_1']:7.2f} "
          f"{means['online']['bad_0_5']:7.2f} {means['online']['bad_1']:7.2f} {means['sgbm']['bad_0_5']:7.2f} {means['sgbm']['bad_1']:7.2f}")
    rel = 100 * (1 - means['online']['bad_1'] / max(1e-9, means['pretrained']['bad_1']))
    print(f"online tuning lowers mean bad-1 by {rel:.1f}% relative (paper: 44%); "
          f"mean adaptation time {sum(r['adapt_seconds'] for r in rows) / len(rows):.1f} s for {a.steps} iterations")
    json.dump({'rows': rows, 'mean': means, 'relative_bad1_reduction_pct': rel, 'steps': a.steps, 'jobs': a.jobs,
               'threads': a.threads, 'guided': a.guided, 'local_match': not a.no_local_match,
               'inference_stages': a.inference_stages,
               'adapt': {'lr': float(a.adapt_lr), 'w_volume': float(a.adapt_w_volume), 'w_max_depth': float(a.adapt_w_max_depth),
                         'w_proxy': float(a.adapt_w_proxy)},
               'weights': a.weights or 'the shipped weights of the default preset'}, open(os.path.join(a.out, 'results.json'), 'w'), indent=1)

if __name__ == '__main__':
    main()
