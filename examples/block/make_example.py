"""Generate the example block of ``examples/block`` (run once; the files are committed).

Two strips of four vertical photographs (f = 153 mm, 230 mm format, 1:9 800,
60 % forward and 30 % side overlap) over gently rolling ground, with the
auxiliary data of SAPGO-A (Wong 1974, §3.1–3.2):

* photo 1 held fixed at its true orientation, as the seeds did;
* four weighted control points at the corners (σ 5 cm, 5 cm, 10 cm);
* two check points, known exactly, left out of the adjustment;
* tracking: station positions of photos 2–8 (σ 0.5 m);
* stellar camera: attitudes of strip 1 (σ ω 10″, φ 20″, κ 10″);
* laser altimeter: ranges from photos 2 and 7 to the point nearest their nadir (σ 0.3 m);
* image coordinates perturbed by 5 µm; pass points without coordinates
  (sapgo intersects their approximations); photo orientations 5 m and
  0.3° from the truth.

Everything is drawn from ``numpy.random.default_rng(1974)``::

    python examples/block/make_example.py      # rewrites the CSV files beside it
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ARCSEC = np.pi / 180 / 3600


def rotation(om: float, ph: float, ka: float) -> np.ndarray:
    """M of Wong (1974) Eq. (4.1)."""
    so, co, sp, cp, sk, ck = np.sin(om), np.cos(om), np.sin(ph), np.cos(ph), np.sin(ka), np.cos(ka)
    return np.array([[cp * ck, co * sk + so * sp * ck, so * sk - co * sp * ck],
                     [-cp * sk, co * ck - so * sp * sk, so * ck + co * sp * sk],
                     [sp, -so * cp, co * cp]])


def image(st: np.ndarray, X: np.ndarray, f: float) -> np.ndarray:
    """Eq. (2.21) with x_p = y_p = 0."""
    c = rotation(*st[3:]).T @ (X - st[:3])
    return np.array([-f * c[0] / c[2], -f * c[1] / c[2]])


def write(name: str, header: list[str], rows: list[list], comment: str | None = None) -> None:
    with (HERE / name).open("w", newline="", encoding="utf-8") as fh:
        if comment:
            fh.write(f"# {comment}\n")
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def main() -> None:
    rng = np.random.default_rng(1974)
    f, fmt, H = 0.153, 0.230, 1500.0
    scale = H / f
    base, gap = 0.4 * fmt * scale, 0.7 * fmt * scale
    strips, per = 2, 4
    truth = np.array([[i * base, s * gap, H + rng.normal(0, 10.0), *rng.normal(0, np.radians(1.0), 3)]
                      for s in range(strips) for i in range(per)])
    half = 0.45 * fmt * scale
    xs = np.linspace(-half, (per - 1) * base + half, 4 * per)
    ys = np.linspace(-half, (strips - 1) * gap + half, 4 * strips + 1)
    ground = np.array([[x, y, 30.0 * np.sin(x / 900.0) + rng.normal(0, 5.0)] for x in xs for y in ys])
    obs = []
    for i, st in enumerate(truth):
        for j, X in enumerate(ground):
            xy = image(st, X, f)
            if np.all(np.abs(xy) < 0.45 * fmt):
                obs.append((i, j, xy))
    rays = np.bincount([j for _, j, _ in obs], minlength=len(ground))
    keep = np.flatnonzero(rays >= 2)
    new_id = {int(j): k + 1 for k, j in enumerate(keep)}
    ground = ground[keep]
    obs = [(i, new_id[j], xy) for i, j, xy in obs if j in new_id]
    pts = {k + 1: ground[k] for k in range(len(ground))}

    # Control at the corners of the block, check points inside.
    P = np.array(list(pts.values()))
    ids = np.array(list(pts.keys()))
    corner = [int(ids[np.argmin(s)]) for s in (P[:, 0] + P[:, 1], -P[:, 0] - P[:, 1], P[:, 0] - P[:, 1],
                                              -P[:, 0] + P[:, 1])]
    centre = P[:, :2].mean(axis=0)
    counts = np.bincount([j for _, j, _ in obs])
    inner = [int(k) for k in ids if counts[k] >= 4 and k not in corner]
    d = [np.linalg.norm(pts[k][:2] - centre - [0.3 * base, 0.0]) for k in inner]
    d2 = [np.linalg.norm(pts[k][:2] - centre + [0.9 * base, 0.2 * gap]) for k in inner]
    check = [inner[int(np.argmin(d))], inner[int(np.argmin(d2))]]
    ctrl_sigma = np.array([0.05, 0.05, 0.10])

    photos = []
    for i, st in enumerate(truth):
        approx = st if i == 0 else st + np.concatenate([rng.normal(0, 5.0, 3), rng.normal(0, np.radians(0.3), 3)])
        photos.append([i + 1, "rc30", *(f"{v:.3f}" for v in approx[:3]), *(f"{np.degrees(v):.6f}" for v in approx[3:])])
    write("photos.csv", ["photo", "camera", "X_c", "Y_c", "Z_c", "omega", "phi", "kappa"], photos,
          "approximate exterior orientation [m, deg]; photo 1 is held fixed (project.toml)")

    prow = []
    for k, X in pts.items():
        if k in corner:
            prow.append([k, "control", *(f"{v:.3f}" for v in X + rng.normal(0, ctrl_sigma))])
        elif k in check:
            prow.append([k, "check", *(f"{v:.3f}" for v in X)])
        else:
            prow.append([k, "pass", "", "", ""])
    write("points.csv", ["point", "role", "X", "Y", "Z"], prow,
          "control (measured), check (known) and pass points (no coordinates: intersected) [m]")

    write("image.csv", ["photo", "point", "x", "y"],
          [[i + 1, j, *(f"{1e3 * (v + rng.normal(0, 5e-6)):.4f}" for v in xy)] for i, j, xy in obs],
          "image coordinates [mm], σ 5 µm (project.toml)")
    write("stations.csv", ["photo", "X_c", "Y_c", "Z_c"],
          [[i + 1, *(f"{v:.3f}" for v in truth[i, :3] + rng.normal(0, 0.5, 3))] for i in range(1, len(truth))],
          "tracking: exposure-station positions [m], σ 0.5 m")
    att_sigma = np.array([10.0, 20.0, 10.0]) * ARCSEC
    write("attitudes.csv", ["photo", "omega", "phi", "kappa"],
          [[i + 1, *(f"{np.degrees(v):.6f}" for v in truth[i, 3:] + rng.normal(0, att_sigma))] for i in range(per)],
          "stellar camera: attitudes of strip 1 [deg], σ 10\", 20\", 10\"")
    rng_rows = []
    for i in (1, 6):
        seen = [j for p, j, _ in obs if p == i and j not in check]
        j = min(seen, key=lambda k: np.linalg.norm(pts[k][:2] - truth[i, :2]))
        rng_rows.append([i + 1, j, f"{np.linalg.norm(pts[j] - truth[i, :3]) + rng.normal(0, 0.3):.3f}"])
    write("ranges.csv", ["photo", "point", "range"], rng_rows, "laser altimeter: camera-to-ground ranges [m], σ 0.3 m")
    write("truth.csv", ["point", "X", "Y", "Z"], [[k, *(f"{v:.3f}" for v in X)] for k, X in pts.items()],
          "true ground coordinates [m] (not read by sapgo)")
    write("truth_photos.csv", ["photo", "X_c", "Y_c", "Z_c", "omega", "phi", "kappa"],
          [[i + 1, *(f"{v:.3f}" for v in st[:3]), *(f"{np.degrees(v):.6f}" for v in st[3:])]
           for i, st in enumerate(truth)], "true exterior orientation [m, deg] (not read by sapgo)")
    print(f"{len(truth)} photos, {len(pts)} points ({len(corner)} control, {len(check)} check), "
          f"{len(obs)} image observations")


if __name__ == "__main__":
    main()
