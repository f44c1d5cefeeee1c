"""A brimmed helmet with a concave corner, and the exact region a disc grinder cannot reach there.

``brodie`` (after the British WWI helmet) is a surface of revolution about the shape frame's z axis.
Its profile in the meridian half-plane (r, z), by arc length sigma from the crown:

    cap     a spherical cap of radius R_s down to the polar angle theta_e (convex)
    fillet  a concave circular arc of radius rho_f that turns the profile from the cap's slope
            (theta_e below horizontal) to horizontal: a torus section, the tight inner corner
    brim    a flat annulus of width w (normal +z)
    roll    a convex arc of radius rho_r turning down by theta_r: the rolled edge (a torus section)

The pieces join with a common tangent (C1); the rim (the roll's end) is at z = 0.  The profile is a
graph z = f(r), non-increasing for 0 <= r <= r_rim, so for a point at r the profile's tangent angle
is a function of r alone.  The chart is the one of ``shapes``: t = hypot(u, v) = sigma / L,
phi = atan2(v, u), so ``TrueSurface`` gives the exact closest point, normal and distance.

Accessibility ground truth (``BrimShape.inaccessible``), for the grinder model of the robot stage:

* tilt 0: the disc face lies in the tangent plane, centred on the contact point p (the TCP);
* tilt alpha > 0: the tool axis is tilted by alpha from the normal and p lies on the disc's rim
  (edge contact): the disc rises from p at alpha above the tangent plane.

The disc gouges when one of its points lies more than ``gouge_tol_m`` below the surface, measured
along z (material is under the graph; past the rim there is none).  On this surface of revolution
the worst points of a disc are those in the meridian plane through p: the disc's height above the
shape frame's z varies only along the meridian (its other in-plane direction is horizontal) and a
point off the meridian lies farther from the axis, where f is lower.  So the test is exact on the
meridian segment: tilt 0, the diameter [-R, R] along the profile tangent; tilt alpha, the diameter
[0, 2R] from p outwards or inwards, alpha above the tangent, for alpha on a 1 degree grid of the
allowed range (edge-contact discs turned off the meridian are not tried: on the fillet their rim
meets the concave direction, which needs a tilt of asin(R / rho_f) > 45 degrees to clear).  The
segment is sampled every 0.1 mm.  Only the disc is modelled, not the grinder body behind it.

With a 125 mm disc at tilt 0 this leaves out the fillet, the brim, the inner part of the roll and a
band of the cap above the fillet (sigma 95-184 mm of the 187 mm profile); a tilt up to 15 degrees
frees all but the middle of the fillet (19-42 degrees of its 58 degree turn), 30 degrees all of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEG = np.pi / 180
SAMPLE_M = 1e-4          # spacing of the disc samples along the meridian segment
TILT_GRID_RAD = 1 * DEG  # spacing of the tilts tried in an allowed range


@dataclass(frozen=True)
class BrimShape:
    """Profile parameters (metres, radians); see the module docstring."""

    name: str
    cap_radius_m: float
    cap_rad: float
    fillet_radius_m: float
    brim_m: float
    roll_radius_m: float
    roll_rad: float

    # -- profile ---------------------------------------------------------------------------
    def _knots(self):
        """Arc lengths at the piece ends (4,), the r of the piece ends (5,), z offset of the cap."""
        Rs, te, rf, w, rr, tr = (self.cap_radius_m, self.cap_rad, self.fillet_radius_m, self.brim_m,
                                 self.roll_radius_m, self.roll_rad)
        L = np.cumsum([Rs * te, rf * te, w, rr * tr])
        r1 = Rs * np.sin(te)
        r2 = r1 + rf * np.sin(te)
        r3 = r2 + w
        r4 = r3 + rr * np.sin(tr)
        z_brim = rr * (1 - np.cos(tr))                       # the rim (roll end) at z = 0
        z0 = z_brim + rf * (1 - np.cos(te)) - Rs * np.cos(te)  # sphere centre height
        return L, np.array([0.0, r1, r2, r3, r4]), z0, z_brim

    @property
    def length_m(self) -> float:
        return float(self._knots()[0][-1])

    @property
    def rim_radius_m(self) -> float:
        return float(self._knots()[1][-1])

    def profile(self, sigma):
        """(r, z, tau) at arc lengths sigma (any shape), tau the tangent angle from +r (radians)."""
        sg = np.asarray(sigma, np.float64)
        (L1, L2, L3, _), rk, z0, zb = self._knots()
        Rs, rf, rr = self.cap_radius_m, self.fillet_radius_m, self.roll_radius_m
        th = np.minimum(sg, L1) / Rs
        tau_f = -self.cap_rad + np.clip(sg - L1, 0, L2 - L1) / rf
        tau_r = -np.clip(sg - L3, 0, None) / rr
        r = np.select([sg <= L1, sg <= L2, sg <= L3],
                      [Rs * np.sin(th), rk[2] + rf * np.sin(tau_f), rk[2] + (sg - L2)],
                      rk[3] - rr * np.sin(tau_r))
        z = np.select([sg <= L1, sg <= L2, sg <= L3],
                      [z0 + Rs * np.cos(th), zb + rf - rf * np.cos(tau_f), np.full_like(sg, zb)],
                      zb - rr + rr * np.cos(tau_r))
        tau = np.select([sg <= L1, sg <= L2, sg <= L3], [-th, tau_f, np.zeros_like(sg)], tau_r)
        return r, z, tau

    def height(self, r):
        """f(r): the profile's z at distance r from the axis (NaN past the rim), metres."""
        r = np.abs(np.asarray(r, np.float64))
        _, rk, z0, zb = self._knots()
        Rs, rf, rr = self.cap_radius_m, self.fillet_radius_m, self.roll_radius_m
        with np.errstate(invalid="ignore"):
            out = np.select([r <= rk[1], r <= rk[2], r <= rk[3], r <= rk[4]],
                            [z0 + np.sqrt(np.maximum(Rs * Rs - r * r, 0)),
                             zb + rf - np.sqrt(np.maximum(rf * rf - (r - rk[2]) ** 2, 0)),
                             np.full_like(r, zb),
                             zb - rr + np.sqrt(np.maximum(rr * rr - (r - rk[3]) ** 2, 0))], np.nan)
        return out

    def tangent_angle(self, r):
        """The profile's tangent angle tau (radians, <= 0) at distance r from the axis."""
        r = np.clip(np.abs(np.asarray(r, np.float64)), 0, self.rim_radius_m)
        _, rk, _, _ = self._knots()
        Rs, rf, rr = self.cap_radius_m, self.fillet_radius_m, self.roll_radius_m
        return np.select([r <= rk[1], r <= rk[2], r <= rk[3]],
                         [-np.arcsin(np.clip(r / Rs, -1, 1)), np.arcsin(np.clip((r - rk[2]) / rf, -1, 1)),
                          np.zeros_like(r)], np.arcsin(np.clip((rk[3] - r) / rr, -1, 1)))

    def piece(self, r) -> np.ndarray:
        """(N,) int: 0 cap, 1 fillet, 2 brim, 3 roll, for points at distance r from the axis."""
        _, rk, _, _ = self._knots()
        return np.searchsorted(rk[1:4], np.abs(np.asarray(r, np.float64)), side="left").astype(np.int8)

    def eval_uv(self, u, v) -> np.ndarray:
        """(N, 3) surface points at chart coordinates (u, v), shape frame, metres."""
        u = np.asarray(u, np.float64)
        v = np.asarray(v, np.float64)
        t = np.hypot(u, v)
        L = self.length_m
        r, z, _ = self.profile(t * L)
        # r / t, smooth at the crown: on the cap r = R_s sin(tL/R_s), so r/t = L sinc(tL / (pi R_s))
        rt = np.where(t * L <= self._knots()[0][0], L * np.sinc(t * L / (np.pi * self.cap_radius_m)),
                      r / np.maximum(t, 1e-300))
        return np.stack([rt * u, rt * v, z], axis=-1)

    def params(self) -> dict:
        return {"kind": "brim", "name": self.name, "cap_radius_m": self.cap_radius_m, "cap_rad": self.cap_rad,
                "fillet_radius_m": self.fillet_radius_m, "brim_m": self.brim_m,
                "roll_radius_m": self.roll_radius_m, "roll_rad": self.roll_rad}

    # -- accessibility ground truth ------------------------------------------------------------
    def _gouges(self, r0, z0, ang, length_m, start_m, tol, chunk=4096):
        """(N,) bool: the segment from (r0, z0) at angle ``ang`` (radians from +r, in the meridian
        plane), from ``start_m`` to ``length_m`` along it, dips more than ``tol`` under the graph."""
        s = np.arange(start_m, length_m + 0.5 * SAMPLE_M, SAMPLE_M)
        out = np.zeros(len(r0), bool)
        for a in range(0, len(r0), chunk):
            b = slice(a, a + chunk)
            rr = r0[b, None] + s[None, :] * np.cos(ang[b])[:, None]
            zz = z0[b, None] + s[None, :] * np.sin(ang[b])[:, None]
            depth = self.height(rr) - zz
            out[b] = np.nanmax(np.where(np.isnan(depth), -np.inf, depth), axis=1) > tol
        return out

    def inaccessible(self, points_shape: np.ndarray, disc_radius_m: float, tilt_rad=(0.0, 0.0),
                     gouge_tol_m: float = 5e-5) -> np.ndarray:
        """(N,) bool: points (shape frame, on the surface: their distance from the axis decides)
        that no disc of radius ``disc_radius_m`` can touch without gouging, with the tool tilt in
        ``tilt_rad`` = (lo, hi) (see the module docstring for the contact model)."""
        p = np.asarray(points_shape, np.float64).reshape(-1, 3)
        R = float(disc_radius_m)
        lo, hi = float(tilt_rad[0]), float(tilt_rad[1])
        if not 0 <= lo <= hi < np.pi / 2:
            raise ValueError(f"tilt range {tilt_rad} must satisfy 0 <= lo <= hi < pi/2")
        r0 = np.minimum(np.hypot(p[:, 0], p[:, 1]), self.rim_radius_m)
        z0 = self.height(r0)
        tau = self.tangent_angle(r0)
        bad = np.ones(len(p), bool)
        if lo == 0:   # the flat disc centred on the point: both halves of the meridian diameter
            bad = self._gouges(r0, z0, tau, R, 0.0, gouge_tol_m) | self._gouges(r0, z0, tau + np.pi, R, 0.0,
                                                                                   gouge_tol_m)
        if hi > 0:    # edge contact at each tilt of the grid over [lo, hi] (lo = 0: from one step up)
            a0 = lo if lo > 0 else min(TILT_GRID_RAD, hi)
            for alpha in np.linspace(a0, hi, max(1, int(np.ceil((hi - a0) / TILT_GRID_RAD - 1e-9)) + 1)):
                for side in (1, -1):      # the disc outwards (+) or inwards (-) of the point
                    idx = np.flatnonzero(bad)
                    if not len(idx):
                        return bad
                    ang = tau[idx] + alpha if side > 0 else tau[idx] + np.pi - alpha
                    bad[idx] = self._gouges(r0[idx], z0[idx], ang, 2 * R, 0.0, gouge_tol_m)
        return bad


BRIM_SHAPES = {
    # Brodie-like: 330 mm across the rolled edge, 70 mm deep, a 10 mm fillet into a 30 mm brim
    "brodie": BrimShape("brodie", cap_radius_m=0.140, cap_rad=58 * DEG, fillet_radius_m=0.010, brim_m=0.030,
                        roll_radius_m=0.005, roll_rad=60 * DEG),
}
