"""Bundle adjustment of synthetic aerial blocks by sapgo and by Ceres (through
pycolmap's bundle adjuster), on identical data, in one run.

    python -m venv /tmp/bench && /tmp/bench/bin/pip install -e . pycolmap==4.2.1 pyceres==2.6
    /tmp/bench/bin/python bench/bundle_vs_ceres.py [--sizes 50 200 1000] [--repeat 3]

For each block: f = 0.15 m, 1:10 000 (H = 1500 m), 60 % forward and 30 % side
overlap, image σ 3 µm, control points held fixed, one interior orientation
held fixed; both solvers start from the same perturbed values. Printed per
block: photos, points, image observations; wall time of sapgo's solve, of
sapgo's σ for every camera and point, and of Ceres' solve (SPARSE_SCHUR, 2
threads), as medians over ``--repeat`` interleaved runs; their ratio; the
largest difference between the two solutions in units of sapgo's σ; and the
peak resident memory of each solver, measured in a child process.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from blocks import Block, make_block  # noqa: E402

SIGMA = 3e-6
PIXEL = 1e-5  # pixel size for Ceres [m]


def layout(photos: int) -> tuple[int, int]:
    strips = max(1, int(round(np.sqrt(photos / 2.5))))
    return strips, int(round(photos / strips))


def data(photos: int, seed: int = 0):
    strips, per = layout(photos)
    b = make_block(strips=strips, photos=per, f=0.15, height=1500.0, spacing_px=4, seed=seed)
    rng = np.random.default_rng(seed + 1)
    xy = b.xy + rng.normal(0, SIGMA, b.xy.shape)
    st0 = b.stations + np.concatenate([rng.normal(0, 2.0, (len(b.stations), 3)),
                                       rng.normal(0, 0.002, (len(b.stations), 3))], axis=1)
    pts0 = b.points + rng.normal(0, 1.0, b.points.shape)
    pts0[b.control] = b.points[b.control]
    return b, xy, st0, pts0


def run_sapgo(b: Block, xy, st0, pts0) -> dict:
    from sapgo.lsq import Problem, solve
    from sapgo.observations.image import image_group
    t0 = time.perf_counter()
    p = Problem(sigma0=SIGMA)
    p.add_parameters("stations", st0.copy())
    fixed = np.zeros(pts0.shape, bool)
    fixed[b.control] = True
    p.add_parameters("points", pts0.copy(), fixed=fixed, eliminate=True)
    p.add_parameters("cameras", b.interior, fixed=True)
    p.add_observations(image_group(b.photo, b.point, np.zeros(len(b.photo), int), xy,
                                   np.broadcast_to(np.eye(2) * SIGMA ** 2, (len(xy), 2, 2)),
                                   ids=[""] * len(xy)))
    r = solve(p, correction_tol=1e-4)
    t1 = time.perf_counter()
    sd_st, sd_pt = r.std("stations"), r.std("points")
    t2 = time.perf_counter()
    return {"solve": t1 - t0, "sigma": t2 - t1, "iterations": r.iterations, "status": r.status,
            "stations": r.values["stations"].tolist(), "points": r.values["points"].tolist(),
            "sd_stations": sd_st.tolist(), "sd_points": sd_pt.tolist(), "cost": r.cost}


def run_ceres(b: Block, xy, st0, pts0) -> dict:
    import pycolmap
    import pyceres
    from sapgo.geometry import angles_from_matrix, rotation_matrix
    t0 = time.perf_counter()
    rec = pycolmap.Reconstruction()
    f_px = b.interior[0, 2] / PIXEL
    cam = pycolmap.Camera(camera_id=1, model="PINHOLE", width=23000, height=23000,
                          params=[f_px, f_px, 11500.0, 11500.0])
    rec.add_camera_with_trivial_rig(cam)
    flip = np.diag([1.0, -1.0, -1.0])
    for i, s in enumerate(st0):
        R = flip @ rotation_matrix(*s[3:]).T          # COLMAP: cam_from_world, z forward, y down
        pose = pycolmap.Rigid3d(np.hstack([R, (-R @ s[:3])[:, None]]))
        keys = np.column_stack([xy[b.photo == i, 0] / PIXEL + 11500.0, -xy[b.photo == i, 1] / PIXEL + 11500.0])
        img = pycolmap.Image(name=str(i), keypoints=keys, camera_id=1, image_id=i + 1)
        rec.add_image_with_trivial_frame(img, pose)
    index_in_image = np.zeros(len(b.photo), int)
    for i in range(len(st0)):
        index_in_image[b.photo == i] = np.arange(int(np.sum(b.photo == i)))
    config = pycolmap.BundleAdjustmentConfig()
    point_ids = []
    for j in range(len(pts0)):
        track = pycolmap.Track()
        for o in np.flatnonzero(b.point == j):
            track.add_element(int(b.photo[o]) + 1, int(index_in_image[o]))
        pid = rec.add_point3D(pts0[j], track)
        point_ids.append(pid)
    for i in range(len(st0)):
        config.add_image(i + 1)
    config.set_constant_cam_intrinsics(1)
    for j in b.control:
        config.add_constant_point(point_ids[j])
    options = pycolmap.BundleAdjustmentOptions()
    options.refine_focal_length = False
    options.refine_principal_point = False
    options.refine_extra_params = False
    ba = pycolmap.create_default_ceres_bundle_adjuster(options, config, rec)
    so = pyceres.SolverOptions()
    so.linear_solver_type = pyceres.LinearSolverType.SPARSE_SCHUR
    so.num_threads = 2
    so.max_num_iterations = 100
    summary = pyceres.SolverSummary()
    t1 = time.perf_counter()
    pyceres.solve(so, ba.problem, summary)
    t2 = time.perf_counter()
    stations = []
    for i in range(len(st0)):
        pose = rec.image(i + 1).cam_from_world()
        R = flip.T @ pose.rotation.matrix()
        M = R.T
        Xc = -pose.rotation.matrix().T @ pose.translation
        stations.append([*Xc, *angles_from_matrix(M)])
    points = [rec.point3D(pid).xyz.tolist() for pid in point_ids]
    return {"setup": t1 - t0, "solve": t2 - t1, "iterations": summary.num_successful_steps,
            "stations": stations, "points": points}


def child(which: str, photos: int) -> dict:
    b, xy, st0, pts0 = data(photos)
    out = run_sapgo(b, xy, st0, pts0) if which == "sapgo" else run_ceres(b, xy, st0, pts0)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return out


def spawn(which: str, photos: int) -> dict:
    res = subprocess.run([sys.executable, __file__, "--child", which, str(photos)], capture_output=True, text=True)
    if res.returncode:
        raise RuntimeError(res.stderr)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 1000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", nargs=2)
    a = ap.parse_args()
    if a.child:
        print(json.dumps(child(a.child[0], int(a.child[1]))))
        return
    print(f"{'photos':>6} {'points':>7} {'obs':>7} | {'sapgo solve':>11} {'sapgo σ':>8} {'Ceres solve':>11} "
          f"{'ratio':>6} {'ratio incl. σ':>13} | {'max |Δ|/σ':>9} | {'RSS sapgo':>9} {'RSS Ceres':>9} MB")
    for n in a.sizes:
        b, *_ = data(n)
        runs_s, runs_c = [], []
        for _ in range(a.repeat):  # interleaved: the machine's speed drifts
            runs_s.append(spawn("sapgo", n))
            runs_c.append(spawn("ceres", n))
        ts = statistics.median(r["solve"] for r in runs_s)
        tsig = statistics.median(r["sigma"] for r in runs_s)
        tc = statistics.median(r["solve"] for r in runs_c)
        s, c = runs_s[0], runs_c[0]
        sd = np.concatenate([np.ravel(s["sd_stations"]), np.ravel(s["sd_points"])])
        dst = np.array(c["stations"]) - np.array(s["stations"])
        dst[:, 3:] = (dst[:, 3:] + np.pi) % (2 * np.pi) - np.pi
        diff = np.concatenate([dst.ravel(), (np.array(c["points"]) - np.array(s["points"])).ravel()])
        ok = sd > 0
        worst = float(np.max(np.abs(diff[ok]) / sd[ok]))
        print(f"{len(b.stations):>6} {len(b.points):>7} {len(b.photo):>7} | {ts:>10.2f}s {tsig:>7.2f}s {tc:>10.2f}s "
              f"{ts / tc:>6.2f} {(ts + tsig) / tc:>13.2f} | {worst:>9.2e} | {max(r['peak_rss_mb'] for r in runs_s):>9.0f} "
              f"{max(r['peak_rss_mb'] for r in runs_c):>9.0f}")


if __name__ == "__main__":
    main()
