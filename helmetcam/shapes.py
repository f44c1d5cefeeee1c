"""True surfaces with exact geometry: the hemisphere of the paper and three helmet styles.

Each shape is one smooth trimmed surface patch over the unit disk chart (u, v):

    t = hypot(u, v) in [0, 1],  phi = atan2(v, u),  theta = t * theta_rim(phi)
    S(u, v) = (a * s(theta) * sin(theta) cos(phi),  b * s(theta) * sin(theta) sin(phi),  c * cos(theta))

theta is the polar angle from the crown, ``theta_rim(phi)`` the trimmed rim (cut-outs), and
``s(theta)`` a flare of the skirt.  The chart is smooth at the crown (sin(theta)/theta is even),
so Gauss-Newton in (u, v) gives the exact closest point, normal and distance anywhere: the
ground truth for the repair and planning benchmarks.  All lengths here are metres; the shape
frame has z up through the crown and the rim near z = 0.

Shapes (sizes as real helmets):
  hemisphere  R = 100 mm, rim at the equator (the paper's validation part)
  m1          M1-like dome, 290 x 244 mm, plain rim just below the equator with a slight flare
  pasgt       PASGT-like shell, nape extended down, brow and ear cut-outs in the rim
  stahlhelm   Stahlhelm-like dome with a flared skirt, longer at the back and sides
  brodie      Brodie-like brimmed shell: a shallow dome, a tight concave fillet into a flat brim
              and a rolled edge, with the region a flat disc cannot reach (``shapes_brim``)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MM = 1e-3
DEG = np.pi / 180


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)  # C2 quintic


def _bump(phi, centre, half_width):
    """C2 bump: 1 at ``centre``, 0 beyond ``half_width`` (radians, periodic)."""
    d = np.abs((phi - centre + np.pi) % (2 * np.pi) - np.pi)
    return 1.0 - _smoothstep(d / half_width)


@dataclass(frozen=True)
class Shape:
    """Parameters of a shape (metres / radians).  See the module docstring for the formula."""

    name: str
    a_m: float
    b_m: float
    c_m: float
    rim_rad: float                       # base rim polar angle
    flare: float = 0.0                   # relative radial growth of the skirt
    flare_start_rad: float = np.pi       # polar angle where the flare begins
    flare_width_rad: float = 0.3
    cutouts: tuple = ()                  # ((centre_phi_rad, half_width_rad, depth_rad), ...)

    def theta_rim(self, phi):
        th = np.full_like(np.asarray(phi, np.float64), self.rim_rad)
        for centre, half_width, depth in self.cutouts:
            th = th - depth * _bump(phi, centre, half_width)
        return th

    def eval_uv(self, u, v) -> np.ndarray:
        """(N, 3) surface points at chart coordinates (u, v), shape frame, metres."""
        u = np.asarray(u, np.float64)
        v = np.asarray(v, np.float64)
        t = np.hypot(u, v)
        phi = np.arctan2(v, u)
        th_rim = self.theta_rim(phi)
        theta = t * th_rim
        sinc = np.sinc(theta / np.pi)  # sin(theta)/theta, smooth at 0
        s = 1.0 + self.flare * _smoothstep((theta - self.flare_start_rad) / self.flare_width_rad) ** 2
        x = self.a_m * s * sinc * th_rim * u
        y = self.b_m * s * sinc * th_rim * v
        z = self.c_m * np.cos(theta)
        return np.stack([x, y, z], axis=-1)

    def params(self) -> dict:
        return {"name": self.name, "a_m": self.a_m, "b_m": self.b_m, "c_m": self.c_m,
                "rim_rad": self.rim_rad, "flare": self.flare, "flare_start_rad": self.flare_start_rad,
                "flare_width_rad": self.flare_width_rad, "cutouts": [list(c) for c in self.cutouts]}


SHAPES: dict[str, Shape] = {
    "hemisphere": Shape("hemisphere", 0.100, 0.100, 0.100, 90 * DEG),
    "m1": Shape("m1", 0.145, 0.122, 0.165, 96 * DEG, flare=0.05, flare_start_rad=80 * DEG,
                flare_width_rad=16 * DEG),
    "pasgt": Shape("pasgt", 0.140, 0.118, 0.160, 106 * DEG, flare=0.04, flare_start_rad=84 * DEG,
                   flare_width_rad=22 * DEG,
                   cutouts=((0.0, 0.75, 18 * DEG), (np.pi / 2, 0.40, 11 * DEG), (-np.pi / 2, 0.40, 11 * DEG))),
    "stahlhelm": Shape("stahlhelm", 0.128, 0.110, 0.138, 122 * DEG, flare=0.26, flare_start_rad=78 * DEG,
                       flare_width_rad=40 * DEG, cutouts=((0.0, 1.1, 16 * DEG),)),
}


def shape_from_params(p: dict):
    """The Shape (or BrimShape, ``kind`` "brim") of a ``params()`` dict."""
    p = dict(p)
    if p.pop("kind", "dome") == "brim":
        from .shapes_brim import BrimShape
        return BrimShape(**p)
    p["cutouts"] = tuple(tuple(c) for c in p.get("cutouts", ()))
    return Shape(**p)


@dataclass
class TrueSurface:
    """Exact evaluation of a Shape placed in a frame: ``p_frame = T_frame_shape @ S(u, v)``.

    T_frame_shape: (4, 4) rigid transform, metres.
    """

    shape: Shape
    T_frame_shape: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        self._tree = None

    # -- evaluation in the shape frame ------------------------------------------------------
    def eval_shape(self, u, v) -> np.ndarray:
        """(N, 3) points of the surface at chart coordinates (u, v), shape frame, metres."""
        return self.shape.eval_uv(u, v)

    def _to_frame(self, p, is_vector=False):
        R, tr = self.T_frame_shape[:3, :3], self.T_frame_shape[:3, 3]
        return p @ R.T + (0 if is_vector else tr)

    def _to_shape(self, p):
        R, tr = self.T_frame_shape[:3, :3], self.T_frame_shape[:3, 3]
        return (p - tr) @ R

    def eval(self, u, v) -> np.ndarray:
        """(N, 3) surface points in the placed frame, metres."""
        return self._to_frame(self.eval_shape(u, v))

    def _jac(self, u, v, eps=1e-7):
        Su = (self.eval_shape(u + eps, v) - self.eval_shape(u - eps, v)) / (2 * eps)
        Sv = (self.eval_shape(u, v + eps) - self.eval_shape(u, v - eps)) / (2 * eps)
        return Su, Sv

    def normal_shape(self, u, v) -> np.ndarray:
        """(N, 3) unit outward normals in the shape frame."""
        Su, Sv = self._jac(u, v)
        n = np.cross(Su, Sv)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def normal(self, u, v) -> np.ndarray:
        return self._to_frame(self.normal_shape(u, v), is_vector=True)

    # -- sampling ----------------------------------------------------------------------------
    def area_weights(self, n_grid: int = 800):
        """Cell centres (u, v) of an n_grid^2 grid over the unit disk and their surface areas (m^2)."""
        g = (np.arange(n_grid) + 0.5) / n_grid * 2 - 1
        U, V = np.meshgrid(g, g, indexing="ij")
        keep = np.hypot(U, V) <= 1.0
        u, v = U[keep], V[keep]
        Su, Sv = self._jac(u, v)
        cell = (2.0 / n_grid) ** 2
        return u, v, np.linalg.norm(np.cross(Su, Sv), axis=-1) * cell, 2.0 / n_grid

    def area_m2(self) -> float:
        return float(self.area_weights(600)[2].sum())

    def sample(self, n: int, rng: np.random.Generator, n_grid: int = 1200):
        """n points uniformly by area: returns (points (n,3), normals (n,3), u (n,), v (n,)), frame."""
        u0, v0, w, du = self._cached_weights(n_grid)
        cells = rng.choice(len(w), size=int(n * 1.3) + 16, p=w / w.sum())
        u = u0[cells] + (rng.random(len(cells)) - 0.5) * du
        v = v0[cells] + (rng.random(len(cells)) - 0.5) * du
        ok = np.hypot(u, v) <= 1.0
        u, v = u[ok][:n], v[ok][:n]
        while len(u) < n:  # rare: top up
            more = self.sample(n - len(u), rng, n_grid)
            u, v = np.r_[u, more[2]], np.r_[v, more[3]]
        return self.eval(u, v), self.normal(u, v), u, v

    def _cached_weights(self, n_grid):
        key = ("w", n_grid)
        cache = self.__dict__.setdefault("_cache", {})
        if key not in cache:
            cache[key] = self.area_weights(n_grid)
        return cache[key]

    # -- closest point -----------------------------------------------------------------------
    def _seed_tree(self):
        if self._tree is None:
            n = 500
            g = (np.arange(n) + 0.5) / n * 2 - 1
            U, V = np.meshgrid(g, g, indexing="ij")
            keep = np.hypot(U, V) <= 1.0
            self._seed_uv = np.stack([U[keep], V[keep]], axis=1)
            from scipy.spatial import cKDTree
            self._tree = cKDTree(self.eval_shape(self._seed_uv[:, 0], self._seed_uv[:, 1]))
        return self._tree

    def closest(self, points: np.ndarray, iterations: int = 8):
        """Closest points on the trimmed surface.

        points: (N, 3) metres in the placed frame.
        Returns (closest (N,3) frame, normals (N,3) outward unit, distance (N,) unsigned metres,
        signed (N,) metres positive outside, on_rim (N,) bool: the closest point is on the rim).
        """
        q = self._to_shape(np.asarray(points, np.float64).reshape(-1, 3))
        tree = self._seed_tree()
        _, idx = tree.query(q, workers=-1)
        u, v = self._seed_uv[idx, 0].copy(), self._seed_uv[idx, 1].copy()
        on_rim = np.zeros(len(q), bool)
        for _ in range(iterations):
            S = self.eval_shape(u, v)
            Su, Sv = self._jac(u, v)
            r = q - S
            a11 = np.einsum("ij,ij->i", Su, Su)
            a12 = np.einsum("ij,ij->i", Su, Sv)
            a22 = np.einsum("ij,ij->i", Sv, Sv)
            b1 = np.einsum("ij,ij->i", Su, r)
            b2 = np.einsum("ij,ij->i", Sv, r)
            det = a11 * a22 - a12 * a12
            du = (a22 * b1 - a12 * b2) / det
            dv = (a11 * b2 - a12 * b1) / det
            u, v = u + du, v + dv
            t = np.hypot(u, v)
            out = t > 1.0
            on_rim = out
            u[out] /= t[out]
            v[out] /= t[out]
        # points whose foot lies on the rim: 1-D Newton along the rim angle
        if on_rim.any():
            phi = np.arctan2(v[on_rim], u[on_rim])
            qr = q[on_rim]
            for _ in range(iterations):
                eps = 1e-6
                c = self.eval_shape(np.cos(phi), np.sin(phi))
                cp = (self.eval_shape(np.cos(phi + eps), np.sin(phi + eps))
                      - self.eval_shape(np.cos(phi - eps), np.sin(phi - eps))) / (2 * eps)
                phi = phi + np.einsum("ij,ij->i", cp, qr - c) / np.maximum(np.einsum("ij,ij->i", cp, cp), 1e-18)
            u[on_rim], v[on_rim] = np.cos(phi), np.sin(phi)
        S = self.eval_shape(u, v)
        n = self.normal_shape(u, v)
        d_vec = q - S
        dist = np.linalg.norm(d_vec, axis=1)
        signed = np.einsum("ij,ij->i", d_vec, n)
        signed = np.where(on_rim, np.sign(signed) * dist, signed)
        return self._to_frame(S), self._to_frame(n, True), dist, signed, on_rim

    def inaccessible(self, points: np.ndarray, disc_radius_m: float, tilt_rad=(0.0, 0.0),
                     gouge_tol_m: float = 5e-5) -> np.ndarray:
        """(N,) bool: surface points (placed frame) a disc grinder cannot touch without gouging.

        Exact ground truth exists for shapes with a concave region (``brodie``: see
        ``helmetcam.shapes_brim.BrimShape.inaccessible`` for the contact model); the convex domes have none.
        """
        fn = getattr(self.shape, "inaccessible", None)
        if fn is None:
            raise ValueError(f"shape {self.shape.name!r} has no accessibility ground truth; use brodie")
        return fn(self._to_shape(np.asarray(points, np.float64).reshape(-1, 3)), disc_radius_m, tilt_rad, gouge_tol_m)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N,) unsigned distance (metres) of points (frame) to the trimmed surface."""
        return self.closest(points)[2]

    def rim_points(self, n: int = 2000) -> np.ndarray:
        """(n, 3) points along the real rim (t = 1), frame, metres."""
        phi = np.linspace(-np.pi, np.pi, n, endpoint=False)
        return self.eval(np.cos(phi), np.sin(phi))

    def distance_to_rim(self, points: np.ndarray, n: int = 1440) -> np.ndarray:
        """(N,) Euclidean distance (m) from points (frame) to the rim polyline."""
        from scipy.spatial import cKDTree
        return cKDTree(self.rim_points(n)).query(points)[0]

    def mesh(self, n_rings: int = 120, n_sectors: int = 360):
        """A triangle mesh of the true surface: (vertices (V,3) frame metres, faces (F,3) int64).

        Rings of constant t, the crown a single vertex; faces counter-clockwise seen from outside.
        """
        t = np.linspace(0, 1, n_rings + 1)[1:]
        phi = np.linspace(-np.pi, np.pi, n_sectors, endpoint=False)
        T, P = np.meshgrid(t, phi, indexing="ij")
        uv = np.r_[[[0.0, 0.0]], np.stack([(T * np.cos(P)).ravel(), (T * np.sin(P)).ravel()], 1)]
        verts = self.eval(uv[:, 0], uv[:, 1])
        faces = []
        j = np.arange(n_sectors)
        jn = (j + 1) % n_sectors
        faces.append(np.stack([np.zeros(n_sectors, int), 1 + j, 1 + jn], 1))
        for i in range(n_rings - 1):
            a = 1 + i * n_sectors
            b = a + n_sectors
            faces.append(np.stack([a + j, b + j, b + jn], 1))
            faces.append(np.stack([a + j, b + jn, a + jn], 1))
        return verts, np.concatenate(faces).astype(np.int64)


def _add_brim_shapes():
    from .shapes_brim import BRIM_SHAPES
    SHAPES.update(BRIM_SHAPES)


_add_brim_shapes()


def true_surface(name: str, T_frame_shape: np.ndarray | None = None) -> TrueSurface:
    """The TrueSurface of a named shape (see ``SHAPES``)."""
    if name not in SHAPES:
        from .errors import InputError
        raise InputError(f"unknown shape {name!r}; choose one of {', '.join(SHAPES)}")
    return TrueSurface(SHAPES[name], np.eye(4) if T_frame_shape is None else np.asarray(T_frame_shape))
