"""Material removal: Preston's law integrated along the timed tool path over the surface mesh.

Preston: the removal rate at a point under the tool is ``k_p * p * v_rel`` (k_p the Preston
coefficient, 1/Pa; p the contact pressure, Pa; v_rel the speed of the disc's face over the part,
m/s), so the depth ground at a surface point is ``k_p * v_rel * integral of p dt`` while the tool
footprint covers it.  The footprint moves along each contact segment (two consecutive contact points
of a pass) at the segment's speed: its length over its duration, the duration taken from the
trajectory's time stamps (``trajectory.csv``), or from the planned feed when there is no trajectory.

Footprints (``Footprint``), in the tangent frame of a segment (u along the feed, y across):

* ``strip`` (default, the paper's assumption): uniform pressure over ``width_m`` across the feed
  (the line width) and ``length_m`` along it.
* ``disc``: the contact patch of a disc pressed on the part, a circle of ``radius_m`` with a
  ``uniform`` or ``hertz`` (elliptical, elastic contact) pressure profile; ``pressure_pa`` is the
  mean over the patch.

For each (segment, vertex) pair the time integral is exact (the overlap of the footprint's chord
with the segment, times the pressure, analytic for both profiles), so a straight pass of constant
speed gives the same depth all along, and pass ends ramp down over the footprint's length.  The
pairs are visited by a compiled kernel over a grid of the vertices (``helmetcam.removal.kernel``).  Vertices facing away from the tool (normal below 60 deg
to it) or more than the footprint's half-size off the tangent plane are not ground.

Nominal depth: the depth of an ideal raster of parallel passes ``d_w`` apart at the feed,
``k_p * v_rel * F / (v_feed * d_w)`` with F the footprint's force (integral of p).  The summary
measures the surface at least ``d_w / 2`` from the rim (the mesh boundary), shares by area.
SI inside; the summary is in mm and shares.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import InputError

MM = 1e-3
FOOTPRINTS = ("strip", "disc")
PROFILES = ("uniform", "hertz")


@dataclass(frozen=True)
class Footprint:
    """The tool's contact footprint (metres).

    kind: ``strip`` or ``disc``.  width_m / length_m: the strip across / along the feed (None: the
    plan's line width / the strip's width).  radius_m: the disc's contact-patch radius (None: half
    the line width).  profile: the disc's pressure profile, ``uniform`` or ``hertz``.
    """

    kind: str = "strip"
    width_m: float | None = None
    length_m: float | None = None
    radius_m: float | None = None
    profile: str = "uniform"


@dataclass(frozen=True)
class RemovalOptions:
    """Preston coefficient k_p (1/Pa), mean contact pressure (Pa), disc face speed over the part
    (m/s) and the footprint.  Defaults: a resin-bonded disc on mild steel at 50 kPa and 30 m/s."""

    footprint: Footprint = field(default_factory=Footprint)
    preston_k_per_pa: float = 1e-12
    pressure_pa: float = 50e3
    v_rel_mps: float = 30.0


@dataclass(frozen=True, eq=False)
class RemovalResult:
    """depth_m: (V,) float64 depth ground at each surface vertex (m).  nominal_m: the ideal raster's
    depth.  interior: (V,) bool, vertices at least d_w/2 from the rim.  vertex_area_m2: (V,) the
    area each vertex stands for.  summary: JSON-able figures (mm, shares)."""

    depth_m: np.ndarray
    nominal_m: float
    interior: np.ndarray
    vertex_area_m2: np.ndarray
    summary: dict


# ----------------------------------------------------------------------------- options
def check_options(opts: RemovalOptions, line_width_m: float, part_size_m: float) -> RemovalOptions:
    """The options with the footprint's sizes resolved from the line width; InputError when bad."""
    fp = opts.footprint
    if fp.kind not in FOOTPRINTS:
        raise InputError(f"unknown footprint kind {fp.kind!r}; use one of {', '.join(FOOTPRINTS)}")
    if fp.profile not in PROFILES:
        raise InputError(f"unknown disc pressure profile {fp.profile!r}; use one of {', '.join(PROFILES)}")
    for name, v in (("Preston coefficient k_p", opts.preston_k_per_pa), ("pressure", opts.pressure_pa),
                    ("disc speed v_rel", opts.v_rel_mps)):
        if not np.isfinite(v) or v <= 0:
            raise InputError(f"{name} {v:g} must be > 0; give a positive value")
    if not np.isfinite(line_width_m) or line_width_m <= 0:
        raise InputError(f"line width {line_width_m / MM:g} mm must be > 0")
    width = fp.width_m if fp.width_m is not None else line_width_m
    length = fp.length_m if fp.length_m is not None else width
    radius = fp.radius_m if fp.radius_m is not None else 0.5 * line_width_m
    for name, v in (("strip width", width), ("strip length", length), ("disc contact radius", radius)):
        if not np.isfinite(v) or v <= 0:
            raise InputError(f"footprint {name} {v / MM:g} mm must be > 0")
    size = max(width, length) if fp.kind == "strip" else 2 * radius
    if size > part_size_m:
        raise InputError(f"the {fp.kind} footprint ({size / MM:.1f} mm) is larger than the part "
                         f"({part_size_m / MM:.1f} mm across); use a smaller footprint")
    return replace(opts, footprint=replace(fp, width_m=width, length_m=length, radius_m=radius))


def footprint_force_n(fp: Footprint, pressure_pa: float) -> float:
    """Integral of the contact pressure over the (resolved) footprint, N."""
    if fp.kind == "strip":
        return pressure_pa * fp.width_m * fp.length_m
    return pressure_pa * np.pi * fp.radius_m ** 2


# ----------------------------------------------------------------------------- the integral
def _segments(tp, t_s, feed_mps: float):
    """Contact segments: start (S, 3), unit direction, unit normal, length (m), speed (m/s)."""
    c = tp.kind == 0
    ok = c[:-1] & c[1:] & (tp.pass_index[:-1] == tp.pass_index[1:])
    i = np.flatnonzero(ok)
    a, b = tp.positions_m[i], tp.positions_m[i + 1]
    d = b - a
    L = np.linalg.norm(d, axis=1)
    keep = L > 1e-12
    i, a, d, L = i[keep], a[keep], d[keep], L[keep]
    t = d / L[:, None]
    n = tp.normals[i] + tp.normals[i + 1]
    n -= np.sum(n * t, axis=1)[:, None] * t
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-30)[:, None]
    if t_s is None:
        v = np.full(len(i), feed_mps)
    else:
        dt = np.asarray(t_s, np.float64)[i + 1] - np.asarray(t_s, np.float64)[i]
        v = L / np.maximum(dt, 1e-9)
    return a, t, n, L, v


def removal_depth(surface, tp, t_s, opts: RemovalOptions, line_width_m: float):
    """(V,) depth (m) of every vertex of ``surface`` (metres, the tool path's frame) ground along the
    contact segments of ``tp``; ``t_s`` (N,) time stamps per tool-path row, or None (planned feed).
    ``opts``: resolved by ``check_options``."""
    from .kernel import DISC_HERTZ, DISC_UNIFORM, STRIP, dwell_per_vertex
    fp = opts.footprint
    a, t, n, L, v = _segments(tp, t_s, tp.feed_mps)
    if fp.kind == "strip":
        half_y, half_u, kind = 0.5 * fp.width_m, 0.5 * fp.length_m, STRIP
    else:
        half_y = half_u = fp.radius_m
        kind = DISC_HERTZ if fp.profile == "hertz" else DISC_UNIFORM
    dwell = dwell_per_vertex(surface.vertices_m, surface.vertex_normals, a, t, n, L, v, kind, half_y, half_u,
                             max(half_y, half_u))
    return dwell * (opts.preston_k_per_pa * opts.pressure_pa * opts.v_rel_mps)


# ----------------------------------------------------------------------------- rim and areas
def vertex_areas(surface) -> np.ndarray:
    """(V,) a third of the area of the faces around each vertex (m^2)."""
    V, F = surface.vertices_m, surface.faces
    if not len(F):
        return np.full(len(V), 1.0 / max(len(V), 1))
    third = np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1) / 6.0
    return np.bincount(F.ravel(), weights=np.repeat(third, 3), minlength=len(V))


def rim_distance(surface, upper_m: float = np.inf, spacing_m: float = 0.2 * MM, points=None) -> np.ndarray:
    """(V,) distance (m) of each vertex (or of ``points`` (N, 3) when given) to the rim: the
    mesh's boundary edges, sampled every ``spacing_m``; inf for a closed mesh and beyond ``upper_m``."""
    from scipy.spatial import cKDTree
    F = surface.faces
    V = surface.vertices_m
    X = V if points is None else np.asarray(points, np.float64).reshape(-1, 3)
    if not len(F):
        return np.full(len(X), np.inf)
    from ..plan.prepared import boundary_edges
    b = boundary_edges(np.asarray(F, np.int64), len(V))
    if not len(b):
        return np.full(len(X), np.inf)
    p, q = V[b[:, 0]], V[b[:, 1]]
    k = np.maximum(np.ceil(np.linalg.norm(q - p, axis=1) / spacing_m).astype(int), 1)
    seg = np.repeat(np.arange(len(b)), k)
    frac = (np.arange(k.sum()) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    samples = p[seg] + frac[:, None] * (q - p)[seg]
    samples = np.vstack([samples, q])
    return cKDTree(samples).query(X, distance_upper_bound=upper_m)[0]


def _weighted_quantile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    order = np.argsort(x)
    cw = np.cumsum(w[order])
    return float(x[order][min(np.searchsorted(cw, q * cw[-1]), len(x) - 1)])


# ----------------------------------------------------------------------------- the stage
def compute(surface, tp, opts: RemovalOptions, line_width_m: float, t_s=None, feed_mps: float | None = None,
            part_size_m: float | None = None) -> RemovalResult:
    """The removal map of a tool path on a surface (both metres, one frame).

    tp: the ToolPath (contact segments ground); t_s: (N,) time stamps of its rows (trajectory), or
    None to time the contact segments at the planned feed (``feed_mps``, default tp.feed_mps);
    line_width_m: the plan's d_w (strip width, nominal depth, rim margin).
    Raises InputError for bad options (see ``check_options``)."""
    V = surface.vertices_m
    if part_size_m is None:
        part_size_m = float(np.max(np.ptp(V, axis=0))) if len(V) else 0.0
    opts = check_options(opts, line_width_m, part_size_m)
    if t_s is not None and len(t_s) != len(tp):
        raise InputError(f"{len(t_s)} trajectory rows for {len(tp)} tool-path rows; "
                         "run `helmetcam run` again so they match")
    feed = tp.feed_mps if feed_mps is None else feed_mps
    if feed_mps is not None and feed_mps != tp.feed_mps:
        from ..types import ToolPath
        tp = ToolPath(tp.positions_m, tp.normals, tp.feeds, tp.pass_index, tp.kind, feed_mps, tp.frame)
    depth = removal_depth(surface, tp, t_s, opts, line_width_m)
    nominal = (opts.preston_k_per_pa * opts.v_rel_mps * footprint_force_n(opts.footprint, opts.pressure_pa)
               / (feed * line_width_m))
    area = vertex_areas(surface)
    interior = rim_distance(surface, line_width_m) >= 0.5 * line_width_m
    summary = summarize(depth, nominal, area, interior)
    fp = opts.footprint
    summary.update({
        "times": "trajectory" if t_s is not None else "planned feed",
        "feed_mm_s": feed / MM, "line_width_mm": line_width_m / MM,
        "footprint": {"kind": fp.kind, **({"width_mm": fp.width_m / MM, "length_mm": fp.length_m / MM}
                                          if fp.kind == "strip" else
                                          {"radius_mm": fp.radius_m / MM, "profile": fp.profile})},
        "preston_k_per_pa": opts.preston_k_per_pa, "pressure_pa": opts.pressure_pa, "v_rel_mps": opts.v_rel_mps})
    if t_s is None:
        summary["note"] = "no trajectory: contact segments timed at the planned feed"
    return RemovalResult(depth, nominal, interior, area, summary)


def summarize(depth_m: np.ndarray, nominal_m: float, area_m2: np.ndarray, interior: np.ndarray) -> dict:
    """Figures of a depth map over the interior (area-weighted): mean, p1, p99 (mm), shares."""
    w = area_m2[interior]
    x = depth_m[interior]
    out = {"nominal_mm": nominal_m / MM, "n_vertices": int(len(depth_m)), "interior_vertices": int(interior.sum()),
           "interior_area_share": float(w.sum() / max(area_m2.sum(), 1e-30))}
    if not len(x) or w.sum() <= 0:
        out.update({"mean_mm": None, "p1_mm": None, "p99_mm": None, "within_10pct": None,
                    "above_1_5x": None, "below_0_5x": None})
        return out
    r = x / nominal_m
    W = w.sum()
    out.update({"mean_mm": float(np.sum(w * x) / W / MM), "p1_mm": _weighted_quantile(x, w, 0.01) / MM,
                "p99_mm": _weighted_quantile(x, w, 0.99) / MM,
                "within_10pct": float(w[np.abs(r - 1) <= 0.1].sum() / W),
                "above_1_5x": float(w[r > 1.5].sum() / W), "below_0_5x": float(w[r < 0.5].sum() / W),
                "max_ratio": float(r.max()), "min_ratio": float(r.min())})
    return out


# ----------------------------------------------------------------------------- cell and CLI
_CELL_KEYS = {"footprint", "preston_k_per_pa", "pressure_kpa", "v_rel_m_s", "strip_width_mm", "strip_length_mm",
              "contact_radius_mm", "profile"}


def options_from_cell(path) -> RemovalOptions:
    """RemovalOptions from the ``[removal]`` table of a cell file (defaults for absent keys)::

        [removal]
        footprint = "strip"         # or "disc"
        preston_k_per_pa = 1e-12
        pressure_kpa = 50
        v_rel_m_s = 30
        strip_width_mm = 5          # default: the line width
        strip_length_mm = 5         # default: the strip width
        contact_radius_mm = 2.5     # disc; default: half the line width
        profile = "uniform"         # disc: uniform or hertz
    """
    import tomllib
    from pathlib import Path
    d = RemovalOptions()
    if path is None or not Path(path).is_file():
        return d
    try:
        sec = tomllib.loads(Path(path).read_text()).get("removal", {})
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        raise InputError(f"{path}: not a valid TOML cell file; fix it") from None
    if not isinstance(sec, dict):
        raise InputError(f"{path}: [removal] must be a table")
    unknown = sorted(set(sec) - _CELL_KEYS)
    if unknown:
        raise InputError(f"{path}: unknown [removal] key {unknown[0]!r}; known: {', '.join(sorted(_CELL_KEYS))}")

    def num(key, scale, default):
        if key not in sec:
            return default
        v = sec[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise InputError(f"{path}: [removal] {key} must be a number, got {v!r}; fix the cell file")
        return float(v) * scale

    fp = Footprint(kind=str(sec.get("footprint", "strip")), width_m=num("strip_width_mm", MM, None),
                   length_m=num("strip_length_mm", MM, None), radius_m=num("contact_radius_mm", MM, None),
                   profile=str(sec.get("profile", "uniform")))
    return RemovalOptions(fp, num("preston_k_per_pa", 1.0, d.preston_k_per_pa),
                          num("pressure_kpa", 1e3, d.pressure_pa), num("v_rel_m_s", 1.0, d.v_rel_mps))


def add_removal_arguments(p) -> None:
    """Command-line overrides of the cell's [removal] table."""
    g = p.add_argument_group("removal map")
    g.add_argument("--footprint", default=None, help="tool footprint: strip (default) or disc")
    g.add_argument("--preston-k-per-pa", type=float, default=None, help="Preston coefficient k_p (1/Pa)")
    g.add_argument("--pressure-kpa", type=float, default=None, help="mean contact pressure")
    g.add_argument("--v-rel-m-s", type=float, default=None, help="speed of the disc face over the part")
    g.add_argument("--contact-radius-mm", type=float, default=None, help="disc footprint: contact patch radius")
    g.add_argument("--profile", default=None, help="disc footprint pressure profile: uniform or hertz")


def options_from_args(args, cell_path=None) -> RemovalOptions:
    """The cell's [removal] options with the command line's overrides."""
    o = options_from_cell(cell_path)
    fp = o.footprint
    g = lambda name: getattr(args, name, None)  # noqa: E731
    fp = replace(fp, kind=g("footprint") or fp.kind, profile=g("profile") or fp.profile,
                 radius_m=g("contact_radius_mm") * MM if g("contact_radius_mm") is not None else fp.radius_m)
    return RemovalOptions(fp, g("preston_k_per_pa") if g("preston_k_per_pa") is not None else o.preston_k_per_pa,
                          g("pressure_kpa") * 1e3 if g("pressure_kpa") is not None else o.pressure_pa,
                          g("v_rel_m_s") if g("v_rel_m_s") is not None else o.v_rel_mps)
