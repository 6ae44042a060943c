"""Ellipsoidal coordinates on a transverse Mercator grid in the Krumm format
(``[Ellipsoid]``, ``[Coordinates,Bdms,Ldms]``), projected through pyproj.

Every network here is written by the test: a synthetic one on GRS 80 whose
observations are simulated on the UTM grid (the reader takes observations as
grid observations, unreduced) and which must adjust back to the truth; the
projection is checked against pyproj's own UTM definitions (EPSG:25832,
EPSG:32633, EPSG:32733, an independent code path: an EPSG projected CRS, not
the reader's ``+proj=tmerc`` string) and against the worked example of Snyder,
*Map Projections — A Working Manual* (USGS Prof. Paper 1395, 1987, p. 269:
Clarke 1866, φ = 40°30' N, λ = 73°30' W, λ0 = 75° W, k0 = 0.9996 →
x = 127 106.5 m, y = 4 484 124.4 m).
"""

from __future__ import annotations

import math
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

import numpy as np
import pytest

from sapgo.errors import InputError
from sapgo.io.krumm import ELLIPSOIDS, krumm_problem, read_krumm
from sapgo.lsq import solve

needs_pyproj = pytest.mark.skipif(find_spec("pyproj") is None,
                                  reason="pyproj is not installed (pip install 'sapgo[crs]'): ellipsoidal "
                                         "coordinates cannot be projected, so their tests are skipped")

ARCSEC = math.pi / (180.0 * 3600.0)


def write(tmp_path: Path, text: str, name: str = "net.dat") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def dms(deg: float, places: int = 6) -> str:
    """Degrees as ``d°m's.s"`` (sign in front), rounded to ``places`` decimals of a second."""
    sign = "-" if deg < 0 else ""
    total = round(abs(deg) * 3600.0, places)
    d, rest = divmod(total, 3600.0)
    m, s = divmod(rest, 60.0)
    return f"{sign}{int(d)}°{int(m)}'{s:.{places}f}\""


def parse_dms(text: str) -> float:
    """Degrees of a string written by :func:`dms` (what the file says, not what was meant)."""
    sign = -1.0 if text.startswith("-") else 1.0
    d, rest = text.lstrip("-").split("°")
    m, rest = rest.split("'")
    return sign * (int(d) + int(m) / 60.0 + float(rest.rstrip('"')) / 3600.0)


# -- the projection against independent definitions --------------------------------------------------------

@needs_pyproj
@pytest.mark.parametrize("ellipsoid, epsg_geo, epsg_grid, meridian, northing, points", [
    # WGS 84 / UTM 33N and 33S: both hemispheres, the zone's edges and beyond.
    ("wgs84", "EPSG:4326", "EPSG:32633", "15°0'0\"", 0.0,
     [(48.2, 15.5), (0.5, 12.0), (70.0, 18.0), (35.0, 21.5), (60.0, 9.0)]),
    ("WGS84", "EPSG:4326", "EPSG:32733", "15°0'0\"", 10_000_000.0,
     [(-33.9, 18.4), (-0.5, 17.9), (-60.0, 12.1)]),
    # ETRS89 / UTM 32N: GRS 80, by the collection's name for it and by its own.
    ("grs80a", "EPSG:4258", "EPSG:25832", "9°0'0\"", 0.0, [(48.137, 11.575), (54.3, 6.1), (47.0, 13.9)]),
    ("grs80", "EPSG:4258", "EPSG:25832", "9°0'0\"", 0.0, [(52.5, 9.0), (-1.0, 8.0)]),
])
def test_grid_equals_the_epsg_utm_zone(tmp_path, ellipsoid, epsg_geo, epsg_grid, meridian, northing, points):
    import pyproj

    rows = "\n".join(f"P{k} {dms(b)} {dms(l)}" for k, (b, l) in enumerate(points))
    p = write(tmp_path, f"[Ellipsoid,dms]\n{ellipsoid} {meridian} 0.9996 500000 {northing:.0f}\n"
                        f"[Coordinates,Bdms,Ldms]\n{rows}\n[Distances]\nP0 P1 1000 0.01\n")
    net = read_krumm(p)
    t = pyproj.Transformer.from_crs(epsg_geo, epsg_grid, always_xy=True)
    for k, (b, l) in enumerate(points):
        e, n = t.transform(parse_dms(dms(l)), parse_dms(dms(b)))
        x, y = net.coordinates[net.ids.index(f"P{k}"), :2]
        assert abs(x - e) < 1e-6 and abs(y - n) < 1e-6, (points[k], x - e, y - n)


@needs_pyproj
def test_snyder_worked_example():
    """Snyder's UTM example on Clarke 1866, to the 0.1 m it is printed to."""
    from sapgo.io.krumm import KrummProjection

    a, rf, _ = ELLIPSOIDS["clarke1866"]
    proj = KrummProjection("clarke1866", a, (2.0 - 1.0 / rf) / rf, rf, math.radians(-75.0), 0.9996)
    x, y = proj.to_grid(math.radians(40.5), math.radians(-73.5))
    assert float(x) == pytest.approx(127_106.5, abs=0.05) and float(y) == pytest.approx(4_484_124.4, abs=0.05)
    lat, lon = proj.to_geographic(x, y)
    assert float(lat) == pytest.approx(math.radians(40.5), abs=1e-12)
    assert float(lon) == pytest.approx(math.radians(-73.5), abs=1e-12)


@needs_pyproj
def test_leick_conventions_meridian_beyond_180_ids_with_numbers_and_units(tmp_path):
    """The conventions of Leick's files (made-up points in their region): 291°
    (= 69° W) for λ0 and L, ``id@n``, e² given explicitly — the same grid as
    −69°, −68.8…°, degrees or gon in the header, B and L columns swapped."""
    pts = [("Mark#A", 44.85, 291.15), ("Trav-1", 44.87, 291.2), ("Trav-2", 44.88, 291.3)]
    obs = "[HorizontalDistances]\nMark#A Trav-1 4300.0 0.002 0.05\nTrav-1 Trav-2 8000.0\n"
    leick = write(tmp_path, "[Ellipsoid,dms]\n6378137.000 0.00669438002 291°0'0\" 0.9996\n"
                            "[Coordinates,Bdms,Ldms]\n"
                            + "".join(f"{pid}@{k + 1} {dms(b, 4)} {dms(l, 4)}  % H\n" for k, (pid, b, l) in
                                      enumerate(pts)) + obs, "leick.dat")
    west = write(tmp_path, "[Ellipsoid,deg]\n6378137.000 0.00669438002 -69 0.9996\n[Coordinates,Ldeg,Bdeg]\n"
                           + "".join(f"{pid} {parse_dms(dms(l, 4)) - 360:.12f} {parse_dms(dms(b, 4)):.12f}\n"
                                     for pid, b, l in pts) + obs, "west.dat")
    gon = write(tmp_path, "[Ellipsoid,gon]\n6378137.000 0.00669438002 323.333333333333333 0.9996\n"
                          "[Coordinates,Bgon,Lgon]\n"
                          + "".join(f"{pid} {parse_dms(dms(b, 4)) / 0.9:.13f} {parse_dms(dms(l, 4)) / 0.9:.13f}\n"
                                    for pid, b, l in pts) + obs, "gon.dat")
    a, b, c = read_krumm(leick), read_krumm(west), read_krumm(gon)
    assert a.ids == ["Mark#A", "Trav-1", "Trav-2"] == b.ids == c.ids
    assert a.geographic["Trav-1"].label == "2" and b.geographic["Trav-1"].label == ""
    # 0.15° east of 291° at 44.85° N: 11.8 km east, 4967 km north (no false easting or northing).
    assert 11_500 < a.coordinates[0, 0] < 12_100 and 4_966_000 < a.coordinates[0, 1] < 4_968_000
    np.testing.assert_allclose(a.coordinates[:, :2], b.coordinates[:, :2], rtol=0, atol=1e-6)
    np.testing.assert_allclose(a.coordinates[:, :2], c.coordinates[:, :2], rtol=0, atol=1e-6)
    assert math.isnan(a.coordinates[0, 2])
    g = a.geographic["Mark#A"]
    assert g.latitude == pytest.approx(math.radians(parse_dms(dms(pts[0][1], 4))), abs=1e-15)
    assert g.longitude == pytest.approx(math.radians(parse_dms(dms(pts[0][2], 4))), abs=1e-15)
    assert g.line == 4 and math.isnan(g.height)
    d = a.projection.definition
    for part in ("+proj=tmerc", "+a=6378137.0", "+es=0.00669438002", "+lon_0=-69.0 ", "+k_0=0.9996", "+x_0=0.0",
                 "+y_0=0.0"):
        assert part in d, d
    assert a.projection.line == 2 and a.projection.ellipsoid == ""


@needs_pyproj
def test_named_ellipsoid_equals_its_a_and_inverse_flattening(tmp_path):
    rows = "[Coordinates,Bdms,Ldms]\nA 48°0'0\" 12°0'0\" 512.25\nB 48°1'0\" 12°2'0\"\n[Distances]\nA B 3000 0.01\n"
    named = read_krumm(write(tmp_path, "[Ellipsoid,dms]\nBessel 13°0'0\" 1.0\n" + rows, "a.dat"))
    explicit = read_krumm(write(tmp_path, "[Ellipsoid,dms]\n6377397.155 299.1528128 13°0'0\" 1.0\n" + rows, "b.dat"))
    np.testing.assert_allclose(named.coordinates[:, :2], explicit.coordinates[:, :2], rtol=0, atol=1e-9)
    assert named.projection.ellipsoid == "Bessel" and "+rf=299.1528128" in named.projection.definition
    # h is the point's H; west of λ0 x is negative (no false easting).
    assert named.coordinates[0, 2] == 512.25 and named.geographic["A"].height == 512.25
    assert named.coordinates[0, 0] < 0 and named.coordinates[1, 0] < 0


# -- a synthetic network: simulated on the grid, adjusted back to the truth --------------------------------

@needs_pyproj
def test_synthetic_network_on_the_utm_grid_adjusts_to_the_truth(tmp_path):
    import pyproj

    rng = np.random.default_rng(20240611)
    truth_bl = {"A": (48.13000, 11.56000), "B": (48.15500, 11.61000), "C": (48.11500, 11.60500),
                "D": (48.14800, 11.57500), "E": (48.12800, 11.63500)}
    written = {p: (dms(b), dms(l)) for p, (b, l) in truth_bl.items()}
    to_utm = pyproj.Transformer.from_crs("EPSG:4258", "EPSG:25832", always_xy=True)   # ETRS89 / UTM 32N
    truth = {p: np.array(to_utm.transform(parse_dms(l), parse_dms(b))) for p, (b, l) in written.items()}
    sd, sa = 0.002, 1.0 * ARCSEC

    def bearing(p: str, q: str) -> float:
        d = truth[q] - truth[p]
        return math.atan2(d[0], d[1])

    pairs = [("A", "B"), ("A", "C"), ("A", "D"), ("B", "D"), ("B", "E"), ("C", "E"), ("C", "D"), ("D", "E"),
             ("A", "E")]
    dist = "".join(f"{p} {q} {np.linalg.norm(truth[q] - truth[p]) + rng.normal(0, sd):.5f} {sd}\n"
                   for p, q in pairs)
    triples = [("A", "B", "C"), ("A", "C", "D"), ("B", "D", "E"), ("C", "E", "A"), ("D", "A", "E"),
               ("E", "C", "B"), ("C", "A", "D"), ("D", "B", "C")]
    # Clockwise from the backsight to the foresight, as [Angles] reads them.
    beta = [(bearing(s, f) - bearing(s, b)) % (2 * math.pi) + rng.normal(0, sa) for s, b, f in triples]
    ang = "".join(f"{s} {b} {f} {dms(math.degrees(v), 4)} 1\"\n" for (s, b, f), v in zip(triples, beta))
    # The free points' B, L are approximate (off by ~0.1", 3 m): the observations must move them.
    coords = "".join(f"{p}@{k} {b} {l}\n" if p in "AB" else f"{p}@{k} {dms(parse_dms(b) + 3e-5)} "
                     f"{dms(parse_dms(l) - 2e-5)}\n" for k, (p, (b, l)) in enumerate(written.items(), start=1))
    text = ("[Project]\nsynthetic UTM 32 network\n[Ellipsoid,dms]\ngrs80 9°0'0\" 0.9996 500000 0\n"
            f"[Coordinates,Bdms,Ldms]\n{coords}[Datum]\nfix xA yA xB yB\n[Sigma0]\n1\n"
            f"[Distances]\n{dist}[Angles,dms,s]\n{ang}")
    net = read_krumm(write(tmp_path, text))
    assert net.projection.false_easting == 500000.0 and set(net.geographic) == set(truth_bl)
    r = solve(krumm_problem(net))
    assert r.converged and r.redundancy == len(pairs) + len(triples) - 6
    est = r.values["points"]
    sig = r.std("points", scale="a priori")
    for p in "CDE":
        i = net.ids.index(p)
        dev = est[i, :2] - truth[p]
        assert np.all(np.abs(dev) < 4 * sig[i, :2]), (p, dev, sig[i, :2])
        assert np.all(sig[i, :2] < 0.005)
    # Fixed points keep their projected truth; the residuals fit the stated σ.
    np.testing.assert_allclose(est[net.ids.index("B"), :2], truth["B"], rtol=0, atol=1e-6)
    assert 0.3 < r.sigma0 / r.sigma0_apriori < 1.8
    w = r.outlier_test().statistic
    assert np.nanmax(np.abs(w)) < 3.29


# -- malformed sections: one line naming file, line and field ------------------------------------------------

ELL = "[Ellipsoid,dms]\ngrs80a 291°0'0\" 0.9996\n"                       # lines 1-2
GEO = "[Coordinates,Bdms,Ldms]\nP 44°51'40.5\" 291°10'10.5\"\nQ 44°53'00.5\" 291°13'00.5\"\n"   # 3-5
OBS = "[Distances]\nP Q 4500.0 0.01\n"


@needs_pyproj
@pytest.mark.parametrize("text, line, field, words", [
    (ELL + GEO.replace("44°51'40.5\"", "44°61'42.44\""), 4, "B", "below 60"),
    (ELL + GEO.replace("44°51'40.5\"", "44.51.42"), 4, "B", "'44.51.42' is not a number"),
    (ELL + GEO.replace("291°10'10.5\"", "291°10'10.5x"), 4, "L", "degrees, minutes, seconds"),
    (ELL + GEO.replace("44°51'40.5\"", "95°0'0\""), 4, "B", "±90°"),
    (ELL + GEO.replace("44°51'40.5\"", "-90°0'0.1\""), 4, "B", "±90°"),
    (ELL + GEO.replace("291°10'10.5\"", "361°0'0\""), 4, "L", "±360°"),
    (ELL + GEO.replace("\nQ 44°53'00.5\" 291°13'00.5\"", "\nQ 44°53'00.5\""), 5, None, "expected 'id B L [h]'"),
    (ELL + GEO.replace("291°13'00.5\"", "291°13'00.5\" 12x"), 5, "h", "not a number"),
    (ELL + GEO + "[Coordinates]\nP 0 0\n", 7, "id", "listed twice"),
    ("[Ellipsoid,dms]\ngrs80a\n" + GEO, 2, "central_meridian", "central_meridian is missing"),
    ("[Ellipsoid,dms]\ngrs80a 291°0'0\"\n" + GEO, 2, "scale_factor", "scale_factor is missing"),
    ("[Ellipsoid,dms]\n6378137 0.00669438002 291°0'0\"\n" + GEO, 2, "scale_factor", "missing"),
    ("[Ellipsoid,dms]\ngrs80a 291°0'0\" 0.9996 500000\n" + GEO, 2, "false_northing", "missing"),
    ("[Ellipsoid,dms]\ngrs80a 291°0'0\" 0.9996 0 0 7\n" + GEO, 2, None, "got 6 fields"),
    ("[Ellipsoid,dms]\ngrs81 291°0'0\" 0.9996\n" + GEO, 2, "ellipsoid", "known: grs80, grs80a, wgs84"),
    ("[Ellipsoid,dms]\ngrs80a 291°0'0 0.9996\n" + GEO, 2, "central_meridian", "degrees, minutes, seconds"),
    ("[Ellipsoid,dms]\ngrs80a 400°0'0\" 0.9996\n" + GEO, 2, "central_meridian", "±360°"),
    ("[Ellipsoid,dms]\ngrs80a 291°0'0\" 9996\n" + GEO, 2, "scale_factor", "0.9996 in UTM"),
    ("[Ellipsoid,dms]\n-6378137 0.0067 291°0'0\" 0.9996\n" + GEO, 2, "a", "positive"),
    ("[Ellipsoid,dms]\n6378137 1 291°0'0\" 0.9996\n" + GEO, 2, "e2", "inverse flattening"),
    ("[Ellipsoid,foo]\ngrs80a 291 0.9996\n" + GEO, 1, None, "unknown angle unit"),
    (ELL + "grs80 291°0'0\" 0.9996\n" + GEO, 3, None, "one line"),
    (ELL + ELL + GEO, 3, None, "second [Ellipsoid]"),
    (ELL + "[Coordinates,Bfoo,Ldms]\nP 1 2\nQ 1 3\n", 3, None, "unknown unit 'foo' of B"),
    (ELL + "[Coordinates,Bdms]\nP 1 2\nQ 1 3\n", 3, None, "[Coordinates,B<unit>,L<unit>]"),
    (GEO, 1, None, "need an [Ellipsoid] section"),
    ("[Coordinates]\nP 0 0\nQ 100 0\n" + ELL, 4, None, "without ellipsoidal coordinates is not supported"),
    (ELL + GEO + "[SpatialDistances]\nP Q 4500.0 0.01\n", 3, None, "3-D network"),
    # 109° from the central meridian: beyond the fold of the projection.
    (ELL + GEO.replace("291°10'10.5\"", "40°0'0\""), 4, "L", "109.0° of longitude from the central meridian"),
    # On the equator 90° off: PROJ's singularity.
    (ELL + GEO.replace("44°51'40.5\" 291°10'10.5\"", "0°0'0\" 20°59'59\""), 4, "L",
     "cannot be projected to the grid of [Ellipsoid] (line 2)"),
])
def test_malformed_sections_name_file_line_field(tmp_path, text, line, field, words):
    p = write(tmp_path, text + OBS)
    with pytest.raises(InputError) as exc:
        krumm_problem(read_krumm(p))
    e = exc.value
    assert e.file == str(p) and e.line == line and e.field == field, str(e)
    assert words in str(e) and "\n" not in str(e), str(e)
    assert "problems" not in str(e), str(e)          # the one reason, not a cascade
    assert str(e).startswith(f"{p}:{line}")


@needs_pyproj
def test_every_named_ellipsoid_projects(tmp_path):
    for name in ELLIPSOIDS:
        net = read_krumm(write(tmp_path, f"[Ellipsoid,deg]\n{name} 9 0.9996\n[Coordinates,Bdeg,Ldeg]\nP 48 10\n"
                                         "Q 48.01 10\n" + OBS))
        a, rf, _ = ELLIPSOIDS[name]
        assert 6.37e6 < a < 6.38e6 and 290 < rf < 300, name
        # 0.01° of latitude is 1.11 km on any of them.
        assert 1105 < net.coordinates[1, 1] - net.coordinates[0, 1] < 1115, name


# -- pyproj is optional -----------------------------------------------------------------------------------

def test_without_pyproj_the_file_is_refused_in_one_line(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyproj", None)       # `import pyproj` raises ImportError
    p = write(tmp_path, ELL + GEO + OBS)
    with pytest.raises(InputError) as exc:
        read_krumm(p)
    msg = str(exc.value)
    assert exc.value.line == 3 and exc.value.field is None and "\n" not in msg
    assert "[Coordinates,Bdms,Ldms]" in msg and "pip install 'sapgo[crs]'" in msg and "problems" not in msg
    # Plane networks do not need it.
    plane = read_krumm(write(tmp_path, "[Coordinates]\nP 0 0\nQ 4500.0 0\n[Datum]\nfix P\n" + OBS, "plane.dat"))
    assert plane.projection is None and plane.geographic == {}


def test_the_command_line_does_not_import_pyproj(tmp_path):
    plane = write(tmp_path, "[Coordinates]\nP 0 0\nQ 4500.0 0\n[Datum]\nfix P\n" + OBS)
    code = ("import sys\nfrom sapgo.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "from sapgo.io.krumm import read_krumm\n"
            f"read_krumm({str(plane)!r})\n"
            "print('pyproj imported:', 'pyproj' in sys.modules, file=sys.stderr)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "pyproj imported: False" in out.stderr, out.stderr
