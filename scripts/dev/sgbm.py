#!/usr/bin/env python3
"""OpenCV SGBM-3way baseline (what stereo_image_proc runs), with hole filling.

    sgbm.py bench                      time SGBM at 1242x375 (KITTI size), 741x500 and 450x375 on Motorcycle
    sgbm.py eval DIR.. [--scale S]     bad-0.5/1/2/3, EPE over non-occluded pixels (Middlebury
                                       convention; under "all", over every pixel with ground truth),
                                       JSON on stdout; disparity PNGs with --out
    sgbm.py labels DIR.. [--scale S]   SGBM's own confident pixels (its left-right check, uniqueness
                                       and speckle filter, no hole filling): density over the
                                       non-occluded pixels and bad-0.5/1 on the kept ones

Dev-only: the product does not use OpenCV. Metrics follow src/metrics.rs exactly.
"""
import argparse, json, os, sys, time
import numpy as np
import cv2

def sgbm(left, right, num_disp, uniqueness=10):
    num_disp = int(np.ceil(num_disp / 16.0) * 16)
    block = 5
    m = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num_disp, blockSize=block,
                              P1=8 * 3 * block * block, P2=32 * 3 * block * block,
                              disp12MaxDiff=1, uniquenessRatio=uniqueness, speckleWindowSize=100,
                              speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    d = m.compute(left, right).astype(np.float32) / 16.0
    return d

def fill_holes(d):
    """Invalid pixels take the smaller (farther) of the nearest valid values left and right on the
    row: the usual background fill for occlusions."""
    d = d.copy()
    invalid = d < 0
    h, w = d.shape
    for v in range(h):
        row, bad = d[v], invalid[v]
        if bad.all():
            row[:] = 0
            continue
        idx = np.arange(w)
        valid_idx = np.where(~bad)[0]
        left_i = np.maximum.accumulate(np.where(~bad, idx, -1))
        right_i = np.minimum.accumulate(np.where(~bad, idx, w)[::-1])[::-1]
        lv = np.where(left_i >= 0, row[np.clip(left_i, 0, w - 1)], np.inf)
        rv = np.where(right_i < w, row[np.clip(right_i, 0, w - 1)], np.inf)
        row[bad] = np.minimum(lv, rv)[bad]
    return d

def load_gt(path, scale):
    if path.endswith('.pfm'):
        with open(path, 'rb') as f:
            assert f.readline().strip() == b'Pf'
            w, h = map(int, f.readline().split())
            s = float(f.readline())
            a = np.frombuffer(f.read(), dtype='<f4' if s < 0 else '>f4').reshape(h, w)[::-1]
        a = np.where(np.isfinite(a), a, np.nan).astype(np.float32)
    else:
        a = cv2.imread(path, cv2.IMREAD_UNCHANGED).astype(np.float32) * scale
        a[a == 0] = np.nan
    return a

def resize_gt(a, w, h):
    H, W = a.shape
    ys = np.minimum(((np.arange(h) + 0.5) * H / h).astype(int), H - 1)
    xs = np.minimum(((np.arange(w) + 0.5) * W / w).astype(int), W - 1)
    return a[ys][:, xs] * (w / W)

def noc_mask(gl, gr):
    h, w = gl.shape
    u = np.arange(w)[None, :].repeat(h, 0)
    ur = np.round(u - gl)
    ok = np.isfinite(gl) & (ur >= 0) & (ur < w)
    dr = np.full_like(gl, np.nan)
    vs, us = np.nonzero(ok)
    dr[vs, us] = gr[vs, ur[vs, us].astype(int)]
    return ok & np.isfinite(dr) & (np.abs(gl - dr) <= 1)

def metrics(pred, gt, mask):
    sel = np.isfinite(gt) & (gt > 0) & mask
    g, p = gt[sel], pred[sel]
    miss = ~np.isfinite(p) | (p < 0)
    e = np.abs(p - g)
    out = {f'bad_{t}'.replace('.', '_'): float(100 * ((e > t) | miss).mean()) for t in (0.5, 1.0, 2.0, 3.0)}
    out = {'bad_0_5': out['bad_0_5'], 'bad_1': out['bad_1_0'], 'bad_2': out['bad_2_0'], 'bad_3': out['bad_3_0']}
    out['epe'] = float(e[~miss].mean())
    out['pixels'] = int(sel.sum())
    return out

def label_metrics(pred, gt, mask):
    """Sparse labels, as src/metrics.rs `label_quality`: a missing label is sparsity, not error."""
    sel = np.isfinite(gt) & (gt > 0) & mask
    g, p = gt[sel], pred[sel]
    kept = np.isfinite(p) & (p >= 0)
    e = np.abs(p[kept] - g[kept])
    return {'density': float(100 * kept.mean()), 'bad_0_5': float(100 * (e > 0.5).mean()),
            'bad_1': float(100 * (e > 1.0).mean()), 'pixels': int(sel.sum())}

def scenes(paths):
    for p in paths:
        if os.path.exists(os.path.join(p, 'view1.png')):
            yield os.path.basename(p.rstrip('/')), os.path.join(p, 'view1.png'), os.path.join(p, 'view5.png'), \
                os.path.join(p, 'disp1.png'), os.path.join(p, 'disp5.png'), 0.5
        elif os.path.exists(os.path.join(p, 'left.png')):
            yield os.path.basename(p.rstrip('/')), os.path.join(p, 'left.png'), os.path.join(p, 'right.png'), \
                os.path.join(p, 'disp_left.pfm'), None, 1.0
        else:
            for c in sorted(os.listdir(p)):
                if os.path.isdir(os.path.join(p, c)):
                    yield from scenes([os.path.join(p, c)])

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('cmd', choices=['bench', 'eval', 'labels'])
    ap.add_argument('--uniqueness', type=int, default=10)
    ap.add_argument('paths', nargs='*')
    ap.add_argument('--scale', type=float, default=1.0)
    ap.add_argument('--num-disp', type=int, default=128)
    ap.add_argument('--out')
    ap.add_argument('--runs', type=int, default=10)
    a = ap.parse_args()
    cv2.setNumThreads(os.cpu_count() or 1)
    if a.cmd == 'bench':
        root = os.path.join(os.path.dirname(__file__), '..', '..', '..', 'shared', 'data', 'motorcycle')
        l = cv2.imread(os.path.join(root, 'left.png')); r = cv2.imread(os.path.join(root, 'right.png'))
        res = {}
        for name, (w, h) in {'1242x375': (1242, 375), '741x500': (741, 500), '450x375': (450, 375)}.items():
            li, ri = cv2.resize(l, (w, h), interpolation=cv2.INTER_AREA), cv2.resize(r, (w, h), interpolation=cv2.INTER_AREA)
            sgbm(li, ri, a.num_disp)
            ts = []
            for _ in range(a.runs):
                t = time.perf_counter(); d = sgbm(li, ri, a.num_disp); ts.append(1e3 * (time.perf_counter() - t))
            ts.sort()
            res[name] = {'median_ms': ts[len(ts) // 2], 'num_disparities': a.num_disp, 'mode': 'SGBM_3WAY'}
        print(json.dumps(res, indent=1))
        return
    rows = []
    for name, lp, rp, glp, grp, gscale in scenes(a.paths):
        l, r = cv2.imread(lp), cv2.imread(rp)
        gl = load_gt(glp, gscale)
        gr = load_gt(grp, gscale) if grp and os.path.exists(grp) else None
        h, w = l.shape[:2]
        if a.scale != 1.0:
            W, H = round(w * a.scale), round(h * a.scale)
            l, r = cv2.resize(l, (W, H), interpolation=cv2.INTER_AREA), cv2.resize(r, (W, H), interpolation=cv2.INTER_AREA)
            gl = resize_gt(gl, W, H)
            gr = resize_gt(gr, W, H) if gr is not None else None
        t = time.perf_counter()
        raw = sgbm(l, r, a.num_disp, a.uniqueness)
        d = raw if a.cmd == 'labels' else fill_holes(raw)
        ms = 1e3 * (time.perf_counter() - t)
        mask = noc_mask(gl, gr) if gr is not None else np.ones_like(gl, bool)
        m = label_metrics(d, gl, mask) if a.cmd == 'labels' else metrics(d, gl, mask)
        if a.cmd == 'eval':
            m['all'] = metrics(d, gl, np.ones_like(gl, bool))  # every pixel with ground truth
        m.update(name=name, ms=ms)
        rows.append(m)
        if a.out:
            os.makedirs(a.out, exist_ok=True)
            cv2.imwrite(os.path.join(a.out, f'{name}_sgbm.png'), np.clip(d * 255 / max(1, np.nanmax(gl)), 0, 255).astype(np.uint8))
    keys = ('density', 'bad_0_5', 'bad_1', 'ms') if a.cmd == 'labels' else ('bad_0_5', 'bad_1', 'bad_2', 'bad_3', 'epe', 'ms')
    mean = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    print(json.dumps({'pairs': rows, 'mean': mean}, indent=1))

if __name__ == '__main__':
    main()
