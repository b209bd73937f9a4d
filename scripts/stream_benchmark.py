#!/usr/bin/env python3
"""Stream benchmark of live continual adaptation (a benchmark, not a test).

    .venv/bin/python scripts/stream_benchmark.py [--rates 5 15] [--scenes Art Books ...]
                                                 [--scale 0.6667] [--out runs/stream]
                                                 [--set NAME=VALUE ...] [--trainer-ms STEP ADMISSION]

The stream: each dev Middlebury scene becomes a short sequence of its rectified pairs (views 0-6:
pairs (i, i+k) of k = 1 to 4 baseline steps), scenes follow each other, and the whole sequence is
played twice. The ground truth of view 1 (disp1, for the pair 1-5) and of view 5 (disp5) scales with
the baseline, so the pairs whose left view is 1 (k = 1..4) and the pair 5-6 are scored: a scene's
sequence is those five scored pairs, its thirteen other pairs, then the five scored pairs again,
so that a scene's first and last frames are the same pairs. Scored over all pixels with ground
truth (no right-view ground truth for most pairs, so no non-occluded mask), bad-1 in percent.

With --trainer-ms the learning-on replays run the node's trainer in virtual time instead (`sssmnet
replay --trainer-ms`): deterministic, so two learning settings compare without the run-to-run
spread of which steps land when; the compute targets are then not measured (null).

The bag is recorded at the lowest rate of --rates; each rate is replayed with `sssmnet replay
--realtime --rate X` (the live node's threads, newest-wins hand-off and training budget), with
learning off and on. OpenCV SGBM-3way (hole filling) runs on every scored pair offline. Outputs in
--out: stream.mcap (kept with --keep-bags), one replay report per run, curves_<rate>hz.png
(per-frame bad-1: learning off grey, on red, SGBM blue; scene boundaries as ticks) and
results.json with the targets of the issue evaluated at each rate:
  - inference rate with learning on >= 80 % of learning off; trainer >= 1 step/s;
  - every scene: its last scored frames better than its first (learning on, first pass), and the
    mean relative gain;
  - no scene ends more than 10 % worse than learning off;
  - second pass: no scene worse than at the end of the first.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image as PilImage, ImageDraw

ROOT = Path(__file__).resolve().parent.parent
# SSSMNET_BIN: a copy of the program, so that a rebuild during a long run does not change it midway.
BIN = os.environ.get('SSSMNET_BIN', str(ROOT / 'target' / 'release' / 'sssmnet'))
sys.path.insert(0, str(ROOT / 'scripts'))
sys.path.insert(0, str(ROOT / 'scripts' / 'dev'))
import make_bags as mb  # noqa: E402  (the sample bags' camera model, messages and writer)
import sgbm as sg  # noqa: E402  (the SGBM baseline)

VIEWS = 7
KEEP_BAGS = False  # --keep-bags
TRAINER_MS = None  # --trainer-ms: (step, admission) of a virtual trainer
STEPS_BETWEEN_1_AND_5 = 4
SCORED = [(1, 2), (1, 3), (1, 4), (1, 5), (5, 6)]


def scene_pairs():
    """The pairs of one scene in stream order, and whether each is scored."""
    others = [(i, i + k) for k in range(1, 5) for i in range(VIEWS - k) if (i, i + k) not in SCORED]
    return [(p, True) for p in SCORED] + [(p, False) for p in others] + [(p, True) for p in SCORED]


def pair_frame(data, scene, i, j, scale):
    """The pair (view i, view j) of a scene at `scale` of the half-size data, as make_bags' Frame
    (ground truth None where the left view has none)."""
    d = data / 'middlebury' / scene
    left, right = mb.load_rgb(d / f'view{i}.png'), mb.load_rgb(d / f'view{j}.png')
    src_h, src_w = left.shape[:2]
    w, h = mb.round_half_up(src_w * scale), mb.round_half_up(src_h * scale)
    sx, sy = w / src_w, h / src_h
    k = (j - i) / STEPS_BETWEEN_1_AND_5  # baseline relative to the pair 1-5
    fx, fy = mb.MB_FOCAL_FULL * 0.5 * sx, mb.MB_FOCAL_FULL * 0.5 * sy
    dmin = float((d / 'dmin.txt').read_text().split()[0])
    offset = dmin * 0.5 * sx * k
    cam_l, cam_r = mb.stereo_rig(w, h, fx, fy, mb.MB_BASELINE_M * k, offset)
    gt = None
    if i in (1, 5):
        v = np.asarray(PilImage.open(d / f'disp{i}.png'), dtype=np.float64)
        v = mb.nearest_resize(v, w, h)
        gt = (v / 2.0 * sx * k + offset).astype(np.float32)
        gt[v == 0] = np.nan
    return mb.Frame(name=f'{scene} {i}-{j}', left=mb.area_resize(left, w, h), right=mb.area_resize(right, w, h),
                    cam_left=cam_l, cam_right=cam_r, gt_left=gt, gt_right=None, delta_d=0.5 * sx * k)


def ground_truth_shift(frame):
    """A frame's left ground truth as image shifts x_l - x_r, the unit the network and SGBM search in
    (the frames carry corrected disparities, d' = d + cx_r - cx_l)."""
    return frame.gt_left - (frame.cam_right.cx - frame.cam_left.cx)


def messages(frame, stamp):
    """make_bags' messages of a frame, without ground truth where it has none."""
    if frame.gt_left is None:
        frame = mb.Frame(**{**frame.__dict__, 'gt_left': np.zeros((1, 1), np.float32)})
        return [(k, m) for k, m in mb.frame_messages(frame, stamp) if k != 'gt_left']
    return mb.frame_messages(frame, stamp)


def stream_order(scenes, period_ns):
    """[(stamp, pass, scene, (i, j), scored)]: the stream's frames in order, without images."""
    seq = []
    for pass_ in (1, 2):
        for scene in scenes:
            for pair, scored in scene_pairs():
                seq.append((mb.EPOCH_NS + len(seq) * period_ns, pass_, scene, pair, scored))
    return seq


def build_stream(data, scenes, scale, period_ns):
    """The stream's order (`stream_order`) and the frames by (scene, i, j)."""
    seq = stream_order(scenes, period_ns)
    frames = {}
    for _, _, scene, (i, j), _ in seq:
        if (scene, i, j) not in frames:
            frames[(scene, i, j)] = pair_frame(data, scene, i, j, scale)
    return seq, frames


def write_stream(out, seq, frames):
    # A scratch bag: fast zstd instead of make_bags' level 19.
    mb.ZSTD_OPTIONS = {**mb.ZSTD_OPTIONS, mb.zstd.CompressionParameter.compression_level: 3}
    gen = ((stamp, frames[(scene, i, j)]) for stamp, _, scene, (i, j), _ in seq)
    return mb.write_bag(out, 'stream', gen, 'mcap', chunk_bytes=0, messages=messages)


def sgbm_errors(frames):
    """bad-1 (all pixels with ground truth) of SGBM-3way with hole filling, per scored pair."""
    out = {}
    for key, f in frames.items():
        if f.gt_left is None:
            continue
        gl = sg.cv2.cvtColor(f.left, sg.cv2.COLOR_RGB2GRAY)
        gr = sg.cv2.cvtColor(f.right, sg.cv2.COLOR_RGB2GRAY)
        gt = ground_truth_shift(f)
        num = max(16, float(np.nanmax(gt)) * 1.1)
        d = sg.fill_holes(sg.sgbm(gl, gr, num))
        out[key] = sg.metrics(d, gt, np.ones_like(gt, bool))['bad_1']
    return out


def replay(bag, out_dir, rate_factor, learning, extra, duration_s):
    out_dir.mkdir(parents=True, exist_ok=True)
    cmd = [BIN, 'replay', str(bag), '--params', str(ROOT / 'launch-configs' / 'default.yaml'),
           '--report', str(out_dir), '--summary', str(out_dir / 'summary.json'), '--report-images', '0']
    if TRAINER_MS is None:
        cmd += ['--realtime', '--rate', str(rate_factor)]
    elif learning:
        # The bag's time runs rate_factor times faster: the trainer's steps take that much more of it.
        cmd += ['--trainer-ms', *(str(ms * rate_factor) for ms in TRAINER_MS), '--threads', '2']
    else:
        cmd += ['--threads', '2']
    if KEEP_BAGS:
        # Only on request: compressing the bag takes CPU the node on the robot would not spend
        # (BENCHMARKS.md, "the output bag's cost").
        (out_dir / 'out.mcap').unlink(missing_ok=True)  # the replay does not overwrite a bag
        cmd += ['--out', str(out_dir / 'out.mcap')]
    cmd += ['--set', f'online_learning.enabled={"true" if learning else "false"}']
    for s in extra:
        cmd += ['--set', s]
    print('+', ' '.join(cmd), flush=True)
    subprocess.run(cmd, check=True, stderr=subprocess.DEVNULL)
    report = json.loads((out_dir / 'frames.json').read_text())
    errors = {f['stamp_ns']: f['metrics']['all']['bad_1'] for f in report['frames'] if f.get('metrics')}
    summary = report['summary']
    if TRAINER_MS is None:
        return errors, summary['realtime']
    # Virtual time: every frame inferred, the trainer's counts from its summary.
    vt = summary.get('virtual_trainer') or {}
    steps = vt.get('trainer_steps', 0)
    return errors, {'inferred_per_s': summary['frames_out'] / duration_s, 'trainer_steps': steps,
                    'trainer_steps_per_s': steps / duration_s, 'trainer_rollbacks': vt.get('trainer_rollbacks', 0),
                    'pairs_superseded': 0, 'diagnostics': vt}


def scene_targets(seq, on, off):
    """Per scene, comparisons over the pairs that came out on both sides (a realtime replay
    supersedes different frames in each run, and pairs of different baselines differ in error far
    more than adaptation changes them): the first and the last scored block of the first pass,
    the last block against learning off's, and the second pass against the last block."""
    def blocks(errors, pass_, scene):
        frames = [(s, pair) for s, p, sc, pair, scored in seq if p == pass_ and sc == scene and scored]
        take = lambda part: {pair: errors[s] for s, pair in part if s in errors}
        return take(frames[:len(SCORED)]), take(frames[-len(SCORED):]), take(frames)

    def compare(a, b):
        common = sorted(set(a) & set(b))
        if not common:
            return float('nan'), float('nan'), 0
        return float(np.mean([a[p] for p in common])), float(np.mean([b[p] for p in common])), len(common)

    rows = {}
    for scene in dict.fromkeys(sc for _, _, sc, _, _ in seq):
        first, last, _ = blocks(on, 1, scene)
        _, off_last, _ = blocks(off, 1, scene)
        _, _, second = blocks(on, 2, scene)
        f, l, n_fl = compare(first, last)
        l_on, l_off, n_off = compare(last, off_last)
        l2, s2, n_2 = compare(last, second)
        rows[scene] = {
            'first': f, 'last': l, 'pairs_first_last': n_fl,
            'last_on': l_on, 'last_off': l_off, 'pairs_on_off': n_off,
            'end_of_first_pass': l2, 'second_pass': s2, 'pairs_passes': n_2,
            # None: no pair came out on both sides (not evaluable at this rate).
            'last_below_first': bool(l < f) if n_fl else None,
            'within_10pct_of_off': bool(l_on <= 1.1 * l_off) if n_off else None,
            'second_pass_not_worse': bool(s2 <= l2) if n_2 else None,
        }
    return rows


def pass_differences(seq, on, off):
    """Per pass of the stream, the mean of bad-1 on minus off over the frames that came out in both
    runs, and how many did (each replay supersedes different frames, so the means over the
    frames that came out compare different pairs)."""
    out = {}
    for pass_ in (1, 2):
        common = [s for s, p, *_ in seq if p == pass_ and s in on and s in off]
        diff = float(np.mean([on[s] - off[s] for s in common])) if common else float('nan')
        out[f'pass_{pass_}'] = {'on_minus_off': diff, 'frames': len(common)}
    return out


def mean_relative_gain(scenes):
    """The mean over the scenes of (first - last) / first, learning on, first pass (the paper's
    protocol: 44 %)."""
    gains = [(v['first'] - v['last']) / v['first'] for v in scenes.values() if v['pairs_first_last'] and v['first'] > 0]
    return float(np.mean(gains)) if gains else float('nan')


def all_scenes(scenes, key):
    """True or False over the scenes where the comparison could be made, None if in none."""
    vals = [v[key] for v in scenes.values() if v[key] is not None]
    return all(vals) if vals else None


def plot(path, seq, curves, scene_starts):
    """Per-frame bad-1 against the stream's frame index: one polyline per curve."""
    w, h, m = 1200, 420, 40
    img = PilImage.new('RGB', (w, h), 'white')
    dr = ImageDraw.Draw(img)
    n = max(len(seq) - 1, 1)
    vals = [v for _, c, _ in curves for v in c.values() if np.isfinite(v)]
    top = max(vals) * 1.05 if vals else 100.0
    x_of = {s: m + (w - 2 * m) * k / n for k, (s, *_) in enumerate(seq)}
    y = lambda v: h - m - (h - 2 * m) * v / top
    dr.line([(m, h - m), (w - m, h - m)], fill='black')
    dr.line([(m, m), (m, h - m)], fill='black')
    for s, name in scene_starts:
        dr.line([(x_of[s], h - m), (x_of[s], h - m + 6)], fill='black')
        dr.text((x_of[s] + 2, h - m + 6), name[:4], fill='black')
    for tick in np.linspace(0, top, 5):
        dr.text((2, y(tick) - 5), f'{tick:.0f}', fill='black')
    for name, c, colour in curves:
        pts = [(x_of[s], y(v)) for s, *_ in seq if s in c and np.isfinite(v := c[s])]
        if len(pts) > 1:
            dr.line(pts, fill=colour, width=1)
        for x, yy in pts:  # the frames that came out (superseded ones have no point)
            dr.ellipse([x - 2, yy - 2, x + 2, yy + 2], fill=colour)
    legend = '   '.join(f'{name}' for name, _, _ in curves)
    dr.text((m + 5, 5), f'bad-1 % (all pixels with ground truth) per frame: {legend}', fill='black')
    for k, (name, _, colour) in enumerate(curves):
        dr.rectangle([w - 200, 8 + 14 * k, w - 190, 18 + 14 * k], fill=colour)
        dr.text((w - 185, 6 + 14 * k), name, fill='black')
    img.save(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--data', type=Path, default=mb.DATA)
    ap.add_argument('--scenes', nargs='+', default=mb.MB_SCENES)
    ap.add_argument('--scale', type=float, default=2 / 3, help='of the half-size data (2/3: third size)')
    ap.add_argument('--rates', type=float, nargs='+', default=[5.0, 15.0], help='frames per second')
    ap.add_argument('--out', type=Path, default=ROOT / 'runs' / 'stream')
    ap.add_argument('--set', action='append', default=[], help='a node parameter for both runs, NAME=VALUE')
    ap.add_argument('--keep-bags', action='store_true', help="write each replay's output bag and keep it with the stream's (about 1 GB; compressing it takes CPU time from the replay's trainer)")
    ap.add_argument('--trainer-ms', type=float, nargs=2, metavar=('STEP', 'ADMISSION'),
                    help='replay in virtual time instead (`replay --trainer-ms`, deterministic): a trainer whose step and '
                         'admission take these milliseconds at the lowest rate; for comparing learning settings, the '
                         'compute targets are not measured')
    a = ap.parse_args()
    global KEEP_BAGS, TRAINER_MS
    KEEP_BAGS = a.keep_bags
    TRAINER_MS = a.trainer_ms
    sg.cv2.setNumThreads(1)
    a.out.mkdir(parents=True, exist_ok=True)
    base = min(a.rates)
    seq, frames = build_stream(a.data, a.scenes, a.scale, int(1e9 / base))
    bag = write_stream(a.out, seq, frames)
    print(f'stream: {len(seq)} frames, {len(a.scenes)} scenes, {bag}', flush=True)
    by_pair = sgbm_errors(frames)
    sgbm = {s: by_pair[(sc, i, j)] for s, _, sc, (i, j), scored in seq if scored}
    scene_starts = [(seq[k][0], seq[k][2]) for k in range(len(seq)) if k == 0 or seq[k][2] != seq[k - 1][2]]
    results = {'frames': len(seq), 'scenes': a.scenes, 'scale': a.scale, 'parameters': a.set,
               'trainer_ms': a.trainer_ms, 'rates': {}}
    for rate in a.rates:
        tag = f'{rate:g}hz'
        duration_s = len(seq) / rate
        off, off_rt = replay(bag, a.out / f'off_{tag}', rate / base, False, a.set, duration_s)
        on, on_rt = replay(bag, a.out / f'on_{tag}', rate / base, True, a.set, duration_s)
        plot(a.out / f'curves_{tag}.png', seq,
             [('learning off', off, (130, 130, 130)), ('learning on', on, (210, 30, 30)),
              ('SGBM-3way', sgbm, (30, 60, 200))], scene_starts)
        scenes = scene_targets(seq, on, off)
        mean = lambda e: float(np.mean([e[s] for s, *_ in seq if s in e])) if e else float('nan')
        r = {
            'inferred_per_s': {'off': off_rt['inferred_per_s'], 'on': on_rt['inferred_per_s']},
            'inference_rate_kept': on_rt['inferred_per_s'] / max(off_rt['inferred_per_s'], 1e-9),
            'trainer_steps': on_rt['trainer_steps'], 'trainer_steps_per_s': on_rt['trainer_steps_per_s'],
            'trainer_rollbacks': on_rt['trainer_rollbacks'],
            'superseded': {'off': off_rt['pairs_superseded'], 'on': on_rt['pairs_superseded']},
            # Cores each role of thread used: inference, trainer, the replay's own (other), ended.
            'cpu_cores': {'off': off_rt.get('cpu_cores', {}), 'on': on_rt.get('cpu_cores', {})},
            'mean_bad1': {'off': mean(off), 'on': mean(on), 'sgbm': mean(sgbm)},
            'on_minus_off': pass_differences(seq, on, off),
            'mean_relative_gain': mean_relative_gain(scenes),
            'scenes': scenes,
            'targets': {
                # Not measured in virtual time (every frame is inferred, the steps take what was given).
                'inference_rate_at_least_80pct': None if a.trainer_ms else on_rt['inferred_per_s'] >= 0.8 * off_rt['inferred_per_s'],
                'trainer_at_least_1_step_per_s': None if a.trainer_ms else on_rt['trainer_steps_per_s'] >= 1.0,
                'every_scene_last_below_first': all_scenes(scenes, 'last_below_first'),
                'no_scene_10pct_worse_than_off': all_scenes(scenes, 'within_10pct_of_off'),
                'second_pass_not_worse': all_scenes(scenes, 'second_pass_not_worse'),
            },
            'diagnostics': on_rt['diagnostics'],
        }
        results['rates'][tag] = r
        print(f"{tag}: inferred/s off {r['inferred_per_s']['off']:.2f} on {r['inferred_per_s']['on']:.2f} "
              f"({100 * r['inference_rate_kept']:.0f} %), trainer {r['trainer_steps']} steps "
              f"({r['trainer_steps_per_s']:.2f}/s), mean bad-1 off {r['mean_bad1']['off']:.2f} "
              f"on {r['mean_bad1']['on']:.2f} SGBM {r['mean_bad1']['sgbm']:.2f}; cores used with learning on "
              f"{ {k: round(v, 2) for k, v in r['cpu_cores']['on'].items()} }; targets {r['targets']}", flush=True)
    (a.out / 'results.json').write_text(json.dumps(results, indent=2))
    print(f'wrote {a.out / "results.json"}')
    if not KEEP_BAGS and bag.is_file():
        # About 400 MB, rebuilt from the data by every run: kept, a few hundred runs filled the disk.
        bag.unlink()
    return 0


if __name__ == '__main__':
    sys.exit(main())
