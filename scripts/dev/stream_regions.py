#!/usr/bin/env python3
"""Where learning on changes a scored pair's error: for one scene and pair of a stream benchmark
run kept with its output bags (`stream_benchmark.py --keep-bags`), bad-1 with learning on against
off at the pair's last showing in each pass, split by the ground truth's image shift x_l - x_r,
the unit of the network's range (below the range its first stage resolves well, near its largest
output, beyond it), by texture (the mean |horizontal grey-level gradient| over a 9x9 window below
--flat grey levels: no signal for any matcher there), and by occlusion (the pixels the ground truth
says the right view does not see: no label, no photometric match). "Share of change": each
region's part of the pair's change in points. Then the same regions for learning on's second
pass against its first.

    .venv/bin/python scripts/stream_benchmark.py --rates 5 --trainer-ms 240 198 --scenes Midd1 Midd2 \
        --keep-bags --out runs/midd
    .venv/bin/python scripts/dev/stream_regions.py runs/midd --scene Midd1 --pair 1-5
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import make_bags as mb  # noqa: E402
import stream_benchmark as sb  # noqa: E402


def messages(bag, topic, stamps):
    """{stamp: array} of the 32FC1 or 8-bit images of `topic` at `stamps` (log times)."""
    out = {}
    with open(bag, 'rb') as f:
        for _, _, msg, dec in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=[topic]):
            if msg.log_time not in stamps:
                continue
            im = getattr(dec, 'image', dec)
            float_image = im.encoding == '32FC1'
            a = np.frombuffer(bytes(im.data), dtype=np.float32 if float_image else np.uint8)
            out[msg.log_time] = a.reshape(im.height, im.width) if float_image else a.reshape(im.height, im.width, -1)
    return out


def box_mean(a, k):
    """Mean over a k x k window (edges padded by replication)."""
    p = np.pad(a, k // 2, mode='edge')
    c = np.cumsum(np.cumsum(p, 0), 1)
    c = np.pad(c, ((1, 0), (1, 0)))
    return (c[k:, k:] - c[:-k, k:] - c[k:, :-k] + c[:-k, :-k]) / (k * k)


def occluded(raw):
    """Pixels of a left-view disparity map (image shifts, NaN where unknown) the right view does not
    see: a pixel to their right lands left of their match by more than 1 px, or their match falls
    outside the image."""
    target = np.arange(raw.shape[1])[None, :] - raw
    target = np.where(np.isfinite(target), target, np.inf)
    right_of = np.minimum.accumulate(target[:, ::-1], axis=1)[:, ::-1]  # over x' >= x
    right_of = np.concatenate([right_of[:, 1:], np.full((raw.shape[0], 1), np.inf)], axis=1)
    return (right_of < target - 1) | (target < 0)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('run', type=Path)
    ap.add_argument('--scene', required=True)
    ap.add_argument('--pair', default='1-5', help='a scored pair, i-j')
    ap.add_argument('--rate', type=float, default=5.0, help='the rate the stream was recorded at')
    ap.add_argument('--flat', type=float, default=2.0, help='texture below this many grey levels is flat')
    ap.add_argument('--near', type=float, default=100.0, help='shifts from here to the largest output are near it')
    ap.add_argument('--largest', type=float, default=112.0, help="the network's largest output shift (`sssmnet summary`, output_max_disparity)")
    a = ap.parse_args()
    run = json.loads((a.run / 'results.json').read_text())
    pair = tuple(int(v) for v in a.pair.split('-'))
    tag = f'{a.rate:g}hz'
    seq = sb.stream_order(run['scenes'], int(1e9 / a.rate))
    shown = {p: [s for s, p_, sc, pr, scored in seq if p_ == p and sc == a.scene and pr == pair and scored] for p in (1, 2)}
    if not shown[1]:
        sys.exit(f'{a.scene} {a.pair} is not a scored pair of this run')
    stamps = {shown[1][-1], shown[2][-1]}
    on_bag, off_bag = a.run / f'on_{tag}' / 'out.mcap', a.run / f'off_{tag}' / 'out.mcap'
    if not on_bag.exists():
        sys.exit(f'{on_bag}: none (run the benchmark with --keep-bags)')
    on = messages(on_bag, '/stereo/disparity', stamps)
    off = messages(off_bag, '/stereo/disparity', stamps)
    gt = messages(on_bag, '/stereo/disparity_gt', stamps)
    left = messages(on_bag, '/stereo/left/image_rect', stamps)
    frame = sb.pair_frame(mb.DATA, a.scene, *pair, run['scale'])
    # The network's range is in image shifts; the bags' ground truth is corrected (65 to 97 px
    # more on the Middlebury 2006 pairs 1-5 at third size), so the regions by disparity are taken
    # on the shift.
    shift = sb.ground_truth_shift(frame)
    occ = occluded(shift)
    by_pass = {}
    for p in (1, 2):
        t = shown[p][-1]
        g = gt[t]
        scored = np.isfinite(g) & (g > 0)
        bad = {k: (np.abs(d[t] - g) > 1) | ~np.isfinite(d[t]) for k, d in (('on', on), ('off', off))}
        grey = left[t].astype(np.float64).mean(-1)
        flat = box_mean(np.abs(np.diff(grey, axis=1, append=grey[:, -1:])), 9) < a.flat
        n = scored.sum()
        change = 100 * (bad['on'][scored].mean() - bad['off'][scored].mean())
        print(f'{a.scene} {a.pair}, pass {p}, last showing: bad-1 on {100 * bad["on"][scored].mean():.2f} '
              f'off {100 * bad["off"][scored].mean():.2f} ({change:+.2f}), {n} pixels with ground truth')
        print(f'  {"region":28s} {"share":>6s} {"on":>6s} {"off":>6s} {"share of change":>16s} {"mean d on - off":>16s}')
        regions = [(f'shift < {a.near:g}', shift < a.near), (f'shift {a.near:g} to {a.largest:g}', (shift >= a.near) & (shift < a.largest)),
                   (f'shift >= {a.largest:g}', shift >= a.largest), ('flat', flat), ('textured', ~flat),
                   (f'flat, shift < {a.near:g}', flat & (shift < a.near)), ('occluded', occ), ('visible', ~occ)]
        for name, sel in regions:
            s = scored & sel
            if not s.any():
                continue
            diff = on[t][s] - off[t][s]
            print(f'  {name:28s} {100 * s.sum() / n:5.1f}% {100 * bad["on"][s].mean():6.2f} {100 * bad["off"][s].mean():6.2f} '
                  f'{100 * (bad["on"][s].sum() - bad["off"][s].sum()) / n:+16.2f} {np.nanmean(diff):+16.2f}')
        by_pass[p] = bad['on'], scored, regions
    (bad1, scored, regions), (bad2, _, _) = by_pass[1], by_pass[2]
    n = scored.sum()
    print(f'learning on, second pass against the first: bad-1 {100 * bad1[scored].mean():.2f} -> {100 * bad2[scored].mean():.2f}')
    print(f'  {"region":28s} {"share":>6s} {"pass 1":>6s} {"pass 2":>6s} {"share of change":>16s}')
    for name, sel in regions:
        s = scored & sel
        if s.any():
            print(f'  {name:28s} {100 * s.sum() / n:5.1f}% {100 * bad1[s].mean():6.2f} {100 * bad2[s].mean():6.2f} '
                  f'{100 * (bad2[s].sum() - bad1[s].sum()) / n:+16.2f}')


if __name__ == '__main__':
    main()
