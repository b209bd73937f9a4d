#!/usr/bin/env python3
"""Whether the pixels a depth edge hides from the right view could be labelled with the
background's disparity, as SGBM's hole filling does: per dev Middlebury scene at half size, the
ground truth of view 1 itself is taken as the labels outside its occlusions (the best labels a
matcher could give), each row's runs of occluded pixels between a background label d_b and a
foreground label d_f are filled with d_b where the run is at most d_f - d_b + SLACK wide (the
width an occlusion by that edge has), and the filled pixels are scored against the ground truth;
"bounded": the share of them whose ground truth lies between d_b - 1 and d_f + 1 (above d - 1 for
the columns the image's edge hides), the bounds of the experiment f7face1.
Occluded: view 1's disparity and view 5's disagree by more than 1 px (`metrics::non_occluded`).

    .venv/bin/python scripts/dev/occlusion_fill.py [--slack 0 2]
"""
import argparse
import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import make_bags as mb  # noqa: E402


def occluded(d1, d5):
    """Pixels of view 1 with ground truth whose match in view 5 disagrees by more than 1 px."""
    h, w = d1.shape
    xr = np.rint(np.arange(w)[None, :] - d1).astype(int)
    inside = (xr >= 0) & (d1 > 0)
    matched = np.where(inside, d5[np.arange(h)[:, None], np.clip(xr, 0, w - 1)], 0)
    return (d1 > 0) & ~(inside & (matched > 0) & (np.abs(matched - d1) <= 1))


def fill_row(row, slack, upper):
    """`row` (NaN: no label) with each run before a larger label filled by the label before it,
    where the run is no wider than the jump plus `slack`; a run from the row's start before a
    label d no wider than d plus `slack` gets d (the image's edge hides those columns). `upper`
    gets the label after each filled run (inf at the row's start)."""
    last = None
    for x in np.flatnonzero(np.isfinite(row)):
        start = 0 if last is None else last + 1
        if x > start:
            d_b = row[x] if last is None else row[last]
            jump = row[x] if last is None else row[x] - d_b
            if jump > 0 and x - start <= jump + slack:
                row[start:x] = d_b
                upper[start:x] = np.inf if last is None else row[x]
        last = x


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--slack', type=float, nargs='+', default=[0.0, 2.0])
    a = ap.parse_args()
    print(f'{"scene":11s} {"occluded":>8s} ' + ' '.join(f'{f"slack {s:g}: filled, bad-1, bounded":>38s}' for s in a.slack))
    for scene in mb.MB_SCENES:
        d = mb.DATA / 'middlebury' / scene
        d1 = np.asarray(Image.open(d / 'disp1.png'), np.float64) / 2
        d5 = np.asarray(Image.open(d / 'disp5.png'), np.float64) / 2
        occ = occluded(d1, d5)
        labels = np.where(~occ & (d1 > 0), d1, np.nan)
        cells = []
        for slack in a.slack:
            filled, upper = labels.copy(), np.full_like(labels, np.nan)
            for row, up in zip(filled, upper):
                fill_row(row, slack, up)
            got = occ & np.isfinite(filled)
            bad = np.abs(filled[got] - d1[got]) > 1
            bounded = (d1[got] >= filled[got] - 1) & (d1[got] <= upper[got] + 1)
            cells.append(f'{100 * got.sum() / occ.sum():12.1f} % {100 * bad.mean():9.1f} % {100 * bounded.mean():9.1f} %')
        print(f'{scene:11s} {100 * occ.sum() / (d1 > 0).sum():7.1f}% ' + ' '.join(f'{c:>38s}' for c in cells))


if __name__ == '__main__':
    main()
