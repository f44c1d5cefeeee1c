"""``helmetcam bench synth``: is the simulated scanner realistic and its ground truth exact?

For each shape: point count and time, noise RMS of the part against the exact surface (target:
the configured 0.05 mm within 20%), sticker areas empty, clutter separated from the part by more
than the 1.5 mm segmentation threshold, density variation from overlapping views.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import cKDTree

from ..progress import Progress
from .common import Check, finish


def run(args, progress: Progress) -> dict:
    from ..synth import LABELS, SynthOptions, simulate
    shapes = ["hemisphere"] if args.quick else ["hemisphere", "m1", "pasgt", "stahlhelm"]
    checks, cases = [], {}
    for shape in shapes:
        t0 = time.perf_counter()
        s = simulate(SynthOptions(shape=shape, seed=args.seed))
        dt = time.perf_counter() - t0
        part = s.labels <= LABELS["marker_edge"]
        clean = s.labels == LABELS["part"]
        d = s.surface.closest(s.points_m[clean])[3]
        rms_mm = float(np.sqrt(np.mean(d ** 2)) * 1e3)
        tree = cKDTree(s.points_m[part])
        under = sum(len(tree.query_ball_point(np.array(m["centre_mm"]) * 1e-3, 0.8 * m["radius_mm"] * 1e-3))
                    for m in s.truth["markers"])
        gap_mm = float(tree.query(s.points_m[s.labels >= LABELS["bracket"]])[0].min() * 1e3)
        k = tree.query(s.points_m[part][::50], k=9)[0][:, -1]
        density_ratio = float(np.percentile(k, 90) / np.percentile(k, 10))
        cases[shape] = {"n_points": len(s.points_m), "time_s": dt, "noise_rms_mm": rms_mm,
                        "points_under_markers": under, "clutter_gap_mm": gap_mm,
                        "density_p90_p10": density_ratio, "counts": s.truth["counts"]}
        checks += [
            Check(shape, "points", "180k-240k", len(s.points_m), "", 180_000 <= len(s.points_m) <= 240_000),
            Check(shape, "noise RMS", "0.025-0.06", rms_mm, "mm", 0.025 <= rms_mm <= 0.06),
            Check(shape, "points under stickers", "0", under, "", under == 0),
            Check(shape, "clutter gap", "> 1.5", gap_mm, "mm", gap_mm > 1.5),
            Check(shape, "density spread p90/p10", "> 1.2", density_ratio, "", density_ratio > 1.2),
        ]
        progress.say(f"[bench.synth] {shape}: {len(s.points_m)} points in {dt:.2f} s")
    return finish("synth", args.out, checks, {"cases": cases}, quiet=args.json)
