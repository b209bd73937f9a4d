#!/usr/bin/env python3
"""Whether a cheap appearance descriptor tells the dev Middlebury scenes apart while keeping the
views of each together, at the stream benchmark's size: the scene memory's colour histograms
(`src/scene_memory.rs`, Hellinger distance), histograms per horizontal band or grid cell (a
camera moving sideways keeps the rows' content), and grey thumbnails compared by normalised
correlation at the best horizontal shift. Per descriptor: the largest distance between two views
of one scene, and the smallest between two scenes.

    .venv/bin/python scripts/dev/scene_descriptors.py
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
import make_bags as mb  # noqa: E402

BINS = 8
STRIDE = 2  # as the memory samples
SCALE = 2 / 3  # the stream benchmark's, of the half-size data


def views(scene):
    out = []
    for i in range(7):
        img = mb.load_rgb(mb.DATA / 'middlebury' / scene / f'view{i}.png')
        h, w = img.shape[:2]
        out.append(mb.area_resize(img, mb.round_half_up(w * SCALE), mb.round_half_up(h * SCALE)) / 255.0)
    return out


def histograms(img, rows=1, cols=1):
    """Per cell of a rows x cols grid and per channel, the share of pixels in each bin; all sum to 1."""
    a = img[::STRIDE, ::STRIDE]
    h, w = a.shape[:2]
    parts = []
    for r in range(rows):
        for c in range(cols):
            cell = a[r * h // rows:(r + 1) * h // rows, c * w // cols:(c + 1) * w // cols]
            for ch in range(3):
                n = np.bincount(np.minimum((cell[..., ch] * BINS).astype(int), BINS - 1).ravel(), minlength=BINS)
                parts.append(n / n.sum() / (3 * rows * cols))
    return np.concatenate(parts)


def hellinger(p, q):
    return min(1.0, float(np.sqrt(0.5 * np.sum((np.sqrt(p) - np.sqrt(q)) ** 2))))


def thumbnail(img, w=32, h=24):
    return mb.area_resize(img.mean(axis=2), w, h)


def shifted_correlation(p, q, max_shift=6):
    """1 - the best normalised correlation of the overlapping columns over horizontal shifts."""
    best, w = -1.0, p.shape[1]
    for s in range(-max_shift, max_shift + 1):
        a, b = p[:, max(0, s):w + min(0, s)], q[:, max(0, -s):w - max(0, s)]
        a, b = a - a.mean(), b - b.mean()
        best = max(best, float((a * b).sum() / np.sqrt((a * a).sum() * (b * b).sum() + 1e-12)))
    return 1.0 - best


def main():
    images = {s: views(s) for s in mb.MB_SCENES}
    descriptors = {
        'histograms (the memory)': (lambda x: histograms(x), hellinger),
        'histograms, 4 bands': (lambda x: histograms(x, 4, 1), hellinger),
        'histograms, 2x2 grid': (lambda x: histograms(x, 2, 2), hellinger),
        'thumbnail 32x24, shift 6': (thumbnail, shifted_correlation),
    }
    for name, (describe, distance) in descriptors.items():
        d = {s: [describe(x) for x in images[s]] for s in mb.MB_SCENES}
        within = sorted(((max(distance(a, b) for a in d[s] for b in d[s]), s) for s in mb.MB_SCENES), reverse=True)
        between = sorted((min(distance(a, b) for a in d[s] for b in d[t]), s, t)
                         for i, s in enumerate(mb.MB_SCENES) for t in mb.MB_SCENES[i + 1:])
        print(f'{name}: views of one scene at most ' + ', '.join(f'{v:.3f} ({s})' for v, s in within[:2])
              + '; scenes at least ' + ', '.join(f'{v:.3f} ({s}-{t})' for v, s, t in between[:3])
              + '; the views of Midd2 at most ' + f"{dict((s, v) for v, s in within)['Midd2']:.3f}")


if __name__ == '__main__':
    main()
