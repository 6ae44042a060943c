"""Small synthetic aerial blocks with known truth, for tests."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sapgo.geometry.camera import collinearity
from sapgo.lsq import Problem
from sapgo.observations.image import image_group


@dataclass
class Block:
    stations: np.ndarray      # (p, 6) true exterior orientation
    points: np.ndarray        # (q, 3) true ground points
    interior: np.ndarray      # (1, 3) x_p, y_p, f
    photo: np.ndarray         # (n,) observation → photo
    point: np.ndarray         # (n,) observation → point
    xy: np.ndarray            # (n, 2) error-free image coordinates
    control: np.ndarray       # indices of control points


def make_block(strips: int = 2, photos: int = 5, f: float = 0.153, fmt: float = 0.23,
               height: float = 1500.0, overlap: float = 0.6, sidelap: float = 0.3, spacing_px: int = 5,
               seed: int = 0) -> Block:
    rng = np.random.default_rng(seed)
    scale = height / f
    base = (1 - overlap) * fmt * scale
    gap = (1 - sidelap) * fmt * scale
    st = []
    for s in range(strips):
        for i in range(photos):
            st.append([i * base, s * gap, height + rng.normal(0, 10), *rng.normal(0, np.radians(1.0), 3)])
    st = np.array(st)
    half = 0.45 * fmt * scale
    xs = np.linspace(-half, (photos - 1) * base + half, spacing_px * photos)
    ys = np.linspace(-half, (strips - 1) * gap + half, spacing_px * strips + 1)
    pts = np.array([[x, y, rng.normal(0, 20.0)] for x in xs for y in ys])
    io = np.array([[0.0, 0.0, f]])
    # Candidate photo–point pairs within the footprint radius (plus margin for
    # tilt and relief), not all pairs: a 1000-photo block has 10⁷ of those.
    from scipy.spatial import cKDTree
    radius = 0.8 * fmt * scale
    near = cKDTree(st[:, :2]).query_ball_point(pts[:, :2], radius)
    Q = np.repeat(np.arange(len(pts)), [len(v) for v in near])
    P = np.concatenate([np.asarray(v, dtype=int) for v in near]) if len(Q) else np.zeros(0, int)
    xy, *_ = collinearity(st[P], pts[Q], np.repeat(io, len(P), axis=0))
    seen = np.all(np.abs(xy) < fmt / 2, axis=1)
    P, Q, xy = P[seen], Q[seen], xy[seen]
    rays = np.bincount(Q, minlength=len(pts))
    keep = np.flatnonzero(rays >= 2)
    remap = -np.ones(len(pts), dtype=int)
    remap[keep] = np.arange(keep.size)
    ok = remap[Q] >= 0
    pts = pts[keep]
    P, Q, xy = P[ok], remap[Q[ok]], xy[ok]
    corner = np.array([np.argmin(pts[:, 0] + pts[:, 1]), np.argmax(pts[:, 0] + pts[:, 1]),
                       np.argmin(pts[:, 0] - pts[:, 1]), np.argmax(pts[:, 0] - pts[:, 1]),
                       np.argmin(np.abs(pts[:, 0] - pts[:, 0].mean()) + np.abs(pts[:, 1] - pts[:, 1].mean()))])
    return Block(st, pts, io, P, Q, xy, np.unique(corner))


def block_problem(b: Block, *, image_sigma: float = 5e-6, control_sigma: float = 0.05, seed: int = 1,
                  eliminate: bool = True, start_noise: float = 1.0) -> tuple[Problem, np.ndarray, np.ndarray]:
    """Perturbed observations and approximations; returns the problem and the
    measured image coordinates and control."""
    rng = np.random.default_rng(seed)
    xy = b.xy + rng.normal(0, image_sigma, b.xy.shape)
    ctrl = b.points[b.control] + rng.normal(0, control_sigma, (b.control.size, 3))
    p = Problem(sigma0=image_sigma)
    st0 = b.stations + np.concatenate([rng.normal(0, 5.0 * start_noise, (len(b.stations), 3)),
                                       rng.normal(0, 0.005 * start_noise, (len(b.stations), 3))], axis=1)
    p.add_parameters("stations", st0, components=("X_c", "Y_c", "Z_c", "omega", "phi", "kappa"))
    p.add_parameters("points", b.points + rng.normal(0, 3.0 * start_noise, b.points.shape),
                     components=("X", "Y", "Z"), eliminate=eliminate)
    p.add_parameters("cameras", b.interior, components=("x_p", "y_p", "f"), fixed=True)
    p.add_observations(image_group(b.photo, b.point, np.zeros(len(b.photo), int), xy,
                                   np.broadcast_to(np.eye(2) * image_sigma ** 2, (len(xy), 2, 2)),
                                   ids=[f"{i}/{j}" for i, j in zip(b.photo, b.point)]))
    p.add_prior("points", b.control, ctrl, np.broadcast_to(np.eye(3) * control_sigma ** 2, (b.control.size, 3, 3)),
                name="ground control")
    return p, xy, ctrl
