"""Generate the calibration example: the seeds' RBV camera on a goniometer.

A return-beam-vidicon camera (f ≈ 126 mm, 16.2° field of view across the
diagonal of its 25.36 mm square format) with 81 reseau points in a 9×9 array,
set up on a travelling-telescope goniometer slightly misaligned. The reseau
plate deviates from its nominal grid by ±1.5 µm; the comparator measures the
reseau coordinates with ±2 µm (two points, re-measured on a worse setting,
with ±4 µm, given in the table's own σ columns); the goniometer reads the
horizontal and vertical angles with ±2″, recorded in D:M:S to 0.01″. The
lens has a little radial distortion (6 µm at the corners).

Run from the repository root (fixed seed, so the files are reproducible)::

    .venv/bin/python examples/calibration/make_example.py

It writes ``reseau.csv`` (read by ``project.toml``) and ``truth.csv`` (the
true camera, which sapgo does not read).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from sapgo.calibrate import directional_angles, reseau_grid
from sapgo.io.calibration_project import format_dms_colon

HERE = Path(__file__).resolve().parent
SEED = 1975

# The true camera, in SI units (m, rad; k1 in m⁻²).
X_P, Y_P, F = 0.0153e-3, -0.0087e-3, 126.034e-3
CORNER = 0.5 * np.sqrt(2) * 25.36e-3          # radial distance of the corner reseau points
K1 = 6e-6 / CORNER ** 3                         # 6 µm of radial distortion at the corners
OMEGA, PHI, KAPPA = np.radians([7.5 / 60, -(4 + 10 / 60) / 60, 41 / 60 + 20 / 3600])
PLATE_SIGMA, XY_SIGMA, WORSE_SIGMA, ANGLE_SIGMA = 1.5e-6, 2e-6, 4e-6, np.radians(2 / 3600)
WORSE = (23, 59)                                # reseau points measured on the worse setting


def main() -> None:
    rng = np.random.default_rng(SEED)
    nominal = reseau_grid()                      # 9 × 9 over the 25.36 mm format
    n = len(nominal)
    true_xy = nominal + PLATE_SIGMA * rng.standard_normal((n, 2))
    interior = np.tile([X_P, Y_P, F, K1], (n, 1))
    orientation = np.tile([OMEGA, PHI, KAPPA], (n, 1))
    angles, _ = directional_angles(interior, orientation, true_xy)
    ids = [f"{1 + i // 9}{1 + i % 9}" for i in range(n)]   # row, column: 11 … 99
    sig = np.full(n, XY_SIGMA)
    for k in WORSE:
        sig[ids.index(str(k))] = WORSE_SIGMA
    measured = true_xy + sig[:, None] * rng.standard_normal((n, 2))
    observed = angles + ANGLE_SIGMA * rng.standard_normal((n, 2))
    with (HERE / "reseau.csv").open("w", newline="", encoding="utf-8") as fh:
        fh.write("# RBV camera reseau sighted through the lens with a goniometer (examples/calibration/make_example.py)\n"
                 "# x, y: comparator [mm]; alpha, beta: horizontal and vertical angle [D:M:S]; sx, sy [um] where\n"
                 "# a point's own sigma differs from the manifest's default\n")
        wr = csv.writer(fh, lineterminator="\n")
        wr.writerow(["id", "x", "y", "alpha", "beta", "sx", "sy"])
        for i in range(n):
            own = sig[i] != XY_SIGMA
            wr.writerow([ids[i], f"{measured[i, 0] * 1e3:.4f}", f"{measured[i, 1] * 1e3:.4f}",
                         format_dms_colon(observed[i, 0]), format_dms_colon(observed[i, 1]),
                         f"{sig[i] * 1e6:g}" if own else "", f"{sig[i] * 1e6:g}" if own else ""])
    with (HERE / "truth.csv").open("w", newline="", encoding="utf-8") as fh:
        wr = csv.writer(fh, lineterminator="\n")
        wr.writerow(["parameter", "value", "unit"])
        for name, value, unit in (("x_p", X_P * 1e3, "mm"), ("y_p", Y_P * 1e3, "mm"), ("f", F * 1e3, "mm"),
                                  ("k1", K1 * 1e-6, "mm^-2"), ("omega", np.degrees(OMEGA), "deg"),
                                  ("phi", np.degrees(PHI), "deg"), ("kappa", np.degrees(KAPPA), "deg")):
            wr.writerow([name, f"{value:.10g}", unit])


if __name__ == "__main__":
    main()
