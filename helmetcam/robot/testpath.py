"""A realistic grinding tool path on an exact helmet surface, for the robot tests and bench.

The planner (``helmetcam.plan``) makes the real paths; this module only builds a stand-in with the
same structure so the robot stage can be measured on its own: latitude rings of constant chart
radius t on ``helmetcam.shapes.true_surface`` spaced ``spacing_m`` apart along the meridian,
points ``step_m`` apart along each ring, alternate rings run in opposite directions, and between
rings a transition lifted ``lift_m`` off the surface (lift, move across, lower).
"""

from __future__ import annotations

import numpy as np

from ..types import CONTACT, TRANSITION, ToolPath


def _resample_closed(P: np.ndarray, step_m: float) -> np.ndarray:
    """Parameters (indices into a dense closed polyline P (M,3)) at equal arc length ~step_m."""
    seg = np.linalg.norm(np.diff(np.r_[P, P[:1]], axis=0), axis=1)
    s = np.r_[0, np.cumsum(seg)]
    n = max(8, int(round(s[-1] / step_m)))
    return np.interp(np.arange(n) * s[-1] / n, s, np.arange(len(P) + 1))


def ring_toolpath(shape: str = "m1", step_m: float = 0.002, spacing_m: float = 0.005, lift_m: float = 0.005,
                  feed_mps: float = 0.02, T_frame_shape: np.ndarray | None = None, t_max: float = 0.97,
                  max_rings: int | None = None) -> ToolPath:
    """Rings from the crown to ``t_max`` of the rim, in the frame of ``T_frame_shape`` (metres).

    Returns a ToolPath: contact points on the exact surface with exact normals, feeds along the
    ring; transitions (3 points: lift, across, lower) carry the pass they lead into.
    """
    from ..shapes import true_surface
    surf = true_surface(shape, T_frame_shape)
    # meridian arc length as a function of t (mean over phi) -> ring radii at spacing_m
    tt = np.linspace(0, t_max, 800)
    phis = np.linspace(-np.pi, np.pi, 24, endpoint=False)
    L = np.zeros_like(tt)
    for ph in phis:
        P = surf.eval(tt * np.cos(ph), tt * np.sin(ph))
        L += np.r_[0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
    L /= len(phis)
    rings_t = np.interp(np.arange(spacing_m, L[-1], spacing_m), L, tt)
    if max_rings:
        rings_t = rings_t[:max_rings]
    pos, nor, fee, pas, kin = [], [], [], [], []
    dense = np.linspace(-np.pi, np.pi, 2000, endpoint=False)
    prev_end = None
    for r, t in enumerate(rings_t):
        P = surf.eval(t * np.cos(dense), t * np.sin(dense))
        idx = _resample_closed(P, step_m)
        phi = np.interp(idx, np.arange(len(dense) + 1), np.r_[dense, np.pi])
        if r % 2:
            phi = phi[::-1]
        phi = np.r_[phi, phi[:1]]                       # close the ring
        u, v = t * np.cos(phi), t * np.sin(phi)
        p = surf.eval(u, v)
        n = surf.normal(u, v)
        f = np.gradient(p, axis=0)
        f -= np.sum(f * n, axis=1, keepdims=True) * n
        f /= np.linalg.norm(f, axis=1, keepdims=True)
        if prev_end is not None:
            (pe, ne, fe) = prev_end
            a = pe + lift_m * ne
            b = p[0] + lift_m * n[0]
            nm = ne + n[0]
            nm /= np.linalg.norm(nm)
            tr_p = np.array([a, 0.5 * (a + b) + 0.5 * lift_m * nm, b])
            tr_n = np.array([ne, nm, n[0]])
            d = b - a
            tr_f = np.array([fe, d, f[0]])
            tr_f[1] = tr_f[1] - np.dot(tr_f[1], nm) * nm
            tr_f[1] = tr_f[1] / max(np.linalg.norm(tr_f[1]), 1e-12) if np.linalg.norm(tr_f[1]) > 1e-9 else f[0]
            pos.append(tr_p); nor.append(tr_n); fee.append(tr_f)
            pas.append(np.full(3, r)); kin.append(np.full(3, TRANSITION))
        pos.append(p); nor.append(n); fee.append(f)
        pas.append(np.full(len(p), r)); kin.append(np.full(len(p), CONTACT))
        prev_end = (p[-1], n[-1], f[-1])
    return ToolPath(np.concatenate(pos), np.concatenate(nor), np.concatenate(fee), np.concatenate(pas),
                    np.concatenate(kin), feed_mps=feed_mps)


def demo_scan_frame() -> np.ndarray:
    """T_scan_shape of the demo helmet scan (samples/demo_helmet.ply), identity when unknown."""
    try:
        from pathlib import Path
        from ..synth import load_truth
        truth, surf = load_truth(Path(__file__).resolve().parents[2] / "samples" / "demo_helmet.ply")
        return np.asarray(surf.T_frame_shape)
    except Exception:  # the sample is optional for this stand-in
        return np.eye(4)
