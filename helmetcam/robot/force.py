"""Contact force: the process values of force-controlled grinding and the force along the path.

Grinding at a constant contact force evens out scan error, part variation and disc wear.  The
force acts along the tool z axis, into the part (-n).  A cell file sets it (lengths mm, speeds
mm/s at this edge, SI inside)::

    [process]
    contact_force_n = 30          # 0 or absent: no force control
    force_ramp_mm = 1.5           # the force rises linearly over this length at the start of a pass
                                  # (default 0: the full force from the first contact point)
    force_speed_mm_s = 20         # largest TCP speed along the compliant (tool z) axis
    force_deviation_mm = 5        # largest deviation from the programmed path on the other axes

    [force]                       # KUKA only: the integrator's subroutines (KSS has no public syntax)
    krl_on = "FTC_ON"             # called with the force in N before each pass
    krl_off = "FTC_OFF"           # called after each pass

``--force-n`` on ``run`` and ``post`` overrides ``contact_force_n``.  ``force_profile`` gives the
force at every tool-path row (0 on transitions); post-processors switch force control on before
the first contact row of each pass and off after its last.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..errors import InputError

MM = 1e-3
G_MPS2 = 9.81
ANGLE_DEVIATION_RAD = np.radians(5.0)   # allowed rotation off the programmed path while in force mode


@dataclass(frozen=True)
class ForceSpec:
    """Force-control process values (SI).  ``force_n`` 0 means no force control."""

    force_n: float = 0.0
    ramp_m: float = 0.0
    speed_limit_mps: float = 0.02
    deviation_m: float = 0.005
    krl_on: str = ""
    krl_off: str = ""

    @property
    def active(self) -> bool:
        return self.force_n > 0

    def summary(self) -> dict:
        """The report.json / cell summary form (N, mm, mm/s)."""
        return {"contact_force_n": self.force_n, "ramp_mm": self.ramp_m / MM,
                "speed_limit_mm_s": self.speed_limit_mps / MM, "deviation_mm": self.deviation_m / MM,
                "krl_on": self.krl_on, "krl_off": self.krl_off}

    @classmethod
    def from_summary(cls, d: dict | None) -> "ForceSpec":
        d = dict(d or {})
        return cls(force_n=float(d.get("contact_force_n", 0.0) or 0.0), ramp_m=float(d.get("ramp_mm", 0.0)) * MM,
                   speed_limit_mps=float(d.get("speed_limit_mm_s", 20.0)) * MM,
                   deviation_m=float(d.get("deviation_mm", 5.0)) * MM,
                   krl_on=str(d.get("krl_on") or ""), krl_off=str(d.get("krl_off") or ""))

    def with_force(self, force_n: float | None) -> "ForceSpec":
        if force_n is None:
            return self
        d = asdict(self)
        d["force_n"] = float(force_n)
        return ForceSpec(**d)


def check_force(spec: ForceSpec, payload_kg: float, robot: str, where: str = "--force-n") -> None:
    """InputError for a force <= 0 (when given) or above what the robot carries (payload * g)."""
    if not np.isfinite(spec.force_n) or spec.force_n < 0:
        raise InputError(f"{where} {spec.force_n:g}: the contact force must be > 0 N (or absent: no force control)")
    if payload_kg > 0 and spec.force_n > payload_kg * G_MPS2:
        raise InputError(f"{where} {spec.force_n:g} N exceeds what robot {robot} carries "
                         f"({payload_kg:g} kg payload = {payload_kg * G_MPS2:.0f} N); use a smaller force")


def pass_lengths_m(positions_m: np.ndarray, kind: np.ndarray, pass_index: np.ndarray) -> dict:
    """{pass: arc length of its contact rows, m}."""
    out = {}
    c = np.asarray(kind) == 0
    for p in np.unique(np.asarray(pass_index)[c]):
        P = positions_m[c & (pass_index == p)]
        out[int(p)] = float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
    return out


def check_ramp(spec: ForceSpec, positions_m, kind, pass_index) -> None:
    """InputError when the ramp is longer than the shortest pass (it would never reach the force)."""
    if not spec.active or spec.ramp_m <= 0:
        return
    lengths = pass_lengths_m(np.asarray(positions_m), np.asarray(kind), np.asarray(pass_index))
    if not lengths:
        return
    p, shortest = min(lengths.items(), key=lambda kv: kv[1])
    if spec.ramp_m > shortest:
        raise InputError(f"[process] force_ramp_mm = {spec.ramp_m / MM:g} is longer than pass {p} "
                         f"({shortest / MM:.1f} mm); give a shorter ramp")


def force_profile(positions_m: np.ndarray, kind: np.ndarray, pass_index: np.ndarray, spec: ForceSpec) -> np.ndarray:
    """(N,) float64 force at every row, N: 0 on transitions; on a pass it rises linearly with the
    arc length s from the pass start, ``F * min(1, (s + h) / (ramp + h))`` with h the pass's first
    step (so the first contact row already presses a little), then stays at ``F``."""
    n = len(kind)
    out = np.zeros(n)
    if not spec.active:
        return out
    kind, pass_index = np.asarray(kind), np.asarray(pass_index)
    c = kind == 0
    start = np.r_[True, (pass_index[1:] != pass_index[:-1]) | ~c[:-1]] & c
    seg = np.r_[0.0, np.linalg.norm(np.diff(positions_m, axis=0), axis=1)]
    run = np.cumsum(start)
    for r in np.unique(run[c]):
        rows = np.flatnonzero(c & (run == r))
        s = np.r_[0.0, np.cumsum(seg[rows[1:]])]
        h = s[1] if len(s) > 1 else 0.0
        out[rows] = spec.force_n if spec.ramp_m <= 0 else spec.force_n * np.minimum(1.0, (s + h) / (spec.ramp_m + h))
    return out
