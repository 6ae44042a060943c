"""GNU Gama's gama-local XML: reading, writing, the round trips, the
conventions of ``axes-xy`` and ``angles``, and hostile input.

The networks here are written for these tests (no Gama data is copied). The
conventions the tests encode, from Gama's manual and its linearisation: for
``axes-xy="ab"`` the file's x axis points to a and y to b (``ne`` = x north);
``angles="left-handed"`` observations are clockwise, ``right-handed``
counter-clockwise; an azimuth is from north in the sense of the angles; the
orientation of a set is the bearing of its zero direction from the x axis in
the sense of the angles.

Tests marked ``PENDING_KINDS`` adjust vectors and observed coordinates, the
kinds that ``krumm_problem`` is being extended to; they skip (saying so) until
it accepts them and then run unchanged.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import re
import shutil
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from sapgo.cli import main
from sapgo.errors import InputError
from sapgo.io import gama_xml as gx
from sapgo.io.gama_xml import gama_xml_text, parse_gama_xml, read_gama_xml, read_network, write_gama_xml
from sapgo.io.krumm import KrummCluster, KrummNetwork, KrummObservation, krumm_problem, read_krumm
from sapgo.lsq import solve

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "krumm-networks"
NETWORKS = sorted(DATA.glob("*/*.dat")) if DATA.is_dir() else []
NS = gx.NAMESPACE
GON = math.pi / 200.0
CC = GON * 1e-4
ARCSEC = math.pi / 648000.0


# -- helpers ------------------------------------------------------------------------

def doc(body: str, network: str = "", po: str = "", head: str = "") -> str:
    """A gama-local document around a <points-observations> body."""
    return (f'<?xml version="1.0"?>\n{head}<gama-local xmlns="{NS}">\n<network{network}>\n'
            f'<points-observations{po}>\n{body}\n</points-observations>\n</network>\n</gama-local>\n')


def parse(text: str) -> KrummNetwork:
    return parse_gama_xml(text.encode("utf-8"), "t.xml")


def obs_key(o: KrummObservation) -> tuple:
    return (o.kind, o.points, o.value, o.sigma, o.from_dh, o.to_dh)


def assert_same_network(a: KrummNetwork, b: KrummNetwork, *, sigma0: bool = True, orientations: bool = True,
                        observations: bool = True):
    """Field by field, bit for bit; line numbers and the path aside."""
    assert a.project == b.project and a.source == b.source
    assert a.dimension == b.dimension
    assert a.ids == b.ids
    assert np.array_equal(a.coordinates, b.coordinates, equal_nan=True)
    assert a.fixed == b.fixed and a.free == b.free
    if sigma0:
        assert a.sigma0 == b.sigma0 and a.sigma0_unit == b.sigma0_unit
    if observations:
        assert [obs_key(o) for o in a.observations] == [obs_key(o) for o in b.observations]
    if orientations:
        assert a.orientations == b.orientations
    assert len(a.clusters) == len(b.clusters)
    for ca, cb in zip(a.clusters, b.clusters):
        assert ca.members == cb.members
        assert np.array_equal(ca.covariance, cb.covariance)
    assert a.conditions == b.conditions and a.extra_unknowns == b.extra_unknowns


def new_kinds_supported() -> bool:
    """Whether krumm_problem adjusts vector and observed-coordinate observations yet."""
    net = KrummNetwork(path="probe", dimension=3, ids=["A", "B"],
                       coordinates=np.array([[0.0, 0.0, 0.0], [10.0, 5.0, 1.0]]), fixed={"A": {"x", "y", "z"}})
    net.observations = [KrummObservation(f"vector d{c}", ("A", "B"), v, 0.001, 1)
                        for c, v in zip("xyz", (10.0, 5.0, 1.0))]
    net.observations.append(KrummObservation("coordinate z", ("B",), 1.0, 0.01, 2))
    net.clusters = [KrummCluster((0, 1, 2), np.eye(3) * 1e-6, 1)]
    try:
        solve(krumm_problem(net))
    except Exception:
        return False
    return True


PENDING_KINDS = pytest.mark.skipif(
    not new_kinds_supported(),
    reason="PENDING: krumm_problem does not adjust 'vector d*' / 'coordinate *' observations yet (the Krumm "
           "extension in progress); this test runs unchanged once it does")


# -- a sapgo-native network with every feature ------------------------------------------

TRUTH = {"A": (0.0, 0.0, 100.0), "B": (1000.0, 0.0, 110.0), "C": (1000.0, 1200.0, 121.0),
         "D": (-200.0, 900.0, 105.0), "E": (500.0, 500.0, 131.0), "F": (300.0, 1500.0, 98.0)}
ORIENT = {"A": 0.3, "E": 4.4}


def _az(s, t):
    return math.atan2(t[0] - s[0], t[1] - s[1]) % (2 * math.pi)


def native_network(*, pending: bool = True) -> KrummNetwork:
    """3-D network, A and B fixed; values from TRUTH plus small deterministic
    errors so that the adjustment does work. With ``pending``: a GNSS vector
    and observed coordinates too (clusters with correlations)."""
    rng = np.random.default_rng(7)
    ids = list(TRUTH)
    P = {k: np.array(v) for k, v in TRUTH.items()}
    approx = np.array([P[k] + ([0.0, 0.0, 0.0] if k in "AB" else rng.normal(0, 0.05, 3)) for k in ids])
    obs: list[KrummObservation] = []
    line = iter(range(1, 10_000))

    def add(kind, pts, value, sigma, fdh=0.0, tdh=0.0):
        obs.append(KrummObservation(kind, pts, float(value), float(sigma), next(line), fdh, tdh))

    def e(s):
        return float(rng.normal(0, s))

    for a, b in [("A", "C"), ("B", "D"), ("C", "E"), ("D", "E"), ("E", "F"), ("C", "F")]:
        add("distance", (a, b), np.hypot(*(P[b] - P[a])[:2]) + e(0.003), 0.003)
    d = P["E"] - P["A"]
    add("slope distance", ("A", "E"), math.sqrt(d[0] ** 2 + d[1] ** 2 + (d[2] + 1.2 - 1.5) ** 2) + e(0.003),
        0.003, 1.5, 1.2)
    for st, targets in (("A", "BCDE"), ("E", "ABCDF")):
        for t in targets:
            add("direction", (st, t), (_az(P[st], P[t]) - ORIENT[st]) % (2 * math.pi) + e(3e-5), 3e-5)
    add("angle", ("C", "B", "D"), (_az(P["C"], P["D"]) - _az(P["C"], P["B"])) % (2 * math.pi) + e(2e-5), 2e-5,
        1.45, 0.0)
    add("azimuth", ("B", "E"), _az(P["B"], P["E"]) + e(1e-5), 1e-5)
    for a, b in (("A", "E"), ("B", "C"), ("D", "F")):
        d = P[b] - P[a]
        add("zenith angle", (a, b), math.atan2(math.hypot(d[0], d[1]), d[2]) + e(2e-5), 2e-5)
    for a, b in (("A", "C"), ("C", "D"), ("D", "E"), ("E", "F")):
        add("height difference", (a, b), P[b][2] - P[a][2] + e(0.002), 0.002)
    net = KrummNetwork(path="native", project="A test network", source="written for sapgo's tests",
                       dimension=3, ids=ids, coordinates=approx, fixed={"A": {"x", "y", "z"}, "B": {"x", "y", "z"}},
                       sigma0=1.0, observations=obs)
    # correlated distances: a cluster in one <obs>
    i, j = 0, 1
    c = np.array([[obs[i].sigma ** 2, 0.3 * obs[i].sigma * obs[j].sigma],
                  [0.3 * obs[i].sigma * obs[j].sigma, obs[j].sigma ** 2]])
    net.clusters.append(KrummCluster((i, j), c, obs[i].line))
    # correlated levelling
    k = [n for n, o in enumerate(obs) if o.kind == "height difference"][:2]
    s = [obs[n].sigma for n in k]
    net.clusters.append(KrummCluster(tuple(k), np.array([[s[0] ** 2, -0.2 * s[0] * s[1]],
                                                         [-0.2 * s[0] * s[1], s[1] ** 2]]), obs[k[0]].line))
    if pending:
        d = P["F"] - P["D"]
        start = len(obs)
        for comp, v in zip("xyz", d):
            add(f"vector d{comp}", ("D", "F"), v + e(0.002), 0.002)
        L = np.array([[2.0, 0, 0], [0.8, 1.5, 0], [0.3, -0.4, 2.5]]) * 1e-3
        cv = L @ L.T
        for n in range(3):
            obs[start + n] = dataclasses.replace(obs[start + n], sigma=float(math.sqrt(cv[n, n])))
        net.clusters.append(KrummCluster((start, start + 1, start + 2), cv, obs[start].line))
        start = len(obs)
        for comp, v in zip("xyz", P["E"]):
            add(f"coordinate {comp}", ("E",), v + e(0.01), 0.01)
        L = np.array([[1.0, 0, 0], [0.5, 0.9, 0], [0.0, 0.2, 1.2]]) * 1e-2
        cv = L @ L.T
        for n in range(3):
            obs[start + n] = dataclasses.replace(obs[start + n], sigma=float(math.sqrt(cv[n, n])))
        net.clusters.append(KrummCluster((start, start + 1, start + 2), cv, obs[start].line))
    return net


UNIT = {"n": (0.0, 1.0), "e": (1.0, 0.0), "s": (0.0, -1.0), "w": (-1.0, 0.0)}


def variant_xml(net: KrummNetwork, axes: str, handed: str, orientation: bool = True) -> str:
    """The network written by hand in another convention: file x = P·u_a,
    y = P·u_b; counter-clockwise angles for right-handed; values in gon,
    standard deviations in mm and cc, covariances in their products."""
    ua, ub = UNIT[axes[0]], UNIT[axes[1]]
    T = np.array([[ua[0], ua[1], 0.0], [ub[0], ub[1], 0.0], [0.0, 0.0, 1.0]])   # file = T · (e, n, up)
    ccw = handed == "right-handed"
    az_x = math.atan2(ua[0], ua[1]) % (2 * math.pi)      # azimuth of the file's x axis

    def gon(v):
        return repr(((-v if ccw else v) % (2 * math.pi)) / GON)

    lines = []
    for i, pid in enumerate(net.ids):
        x, y, z = (float(c) for c in T @ net.coordinates[i])
        fix = ' fix="xyz"' if pid in net.fixed else ' adj="xyz"'
        lines.append(f'<point id="{pid}" x="{x!r}" y="{y!r}" z="{z!r}"{fix}/>')
    clustered = {m: c for c, cl in enumerate(net.clusters) for m in cl.members}
    obs = net.observations
    for n, o in enumerate(obs):
        if n in clustered:
            continue
        dh = (f' from_dh="{o.from_dh!r}"' if o.from_dh else "") + (
            (f' bs_dh="{o.to_dh!r}"' if o.kind == "angle" else f' to_dh="{o.to_dh!r}"') if o.to_dh else "")
        if o.kind == "direction":
            continue
        if o.kind in ("distance", "slope distance", "height difference"):
            tag = {"distance": "distance", "slope distance": "s-distance", "height difference": "dh"}[o.kind]
            el = f'<{tag} from="{o.points[0]}" to="{o.points[1]}" val="{o.value!r}" stdev="{o.sigma * 1e3!r}"{dh}/>'
            lines.append(f"<height-differences>{el}</height-differences>" if tag == "dh" else f"<obs>{el}</obs>")
        elif o.kind == "angle":
            lines.append(f'<obs><angle from="{o.points[0]}" bs="{o.points[1]}" fs="{o.points[2]}" val="{gon(o.value)}" '
                         f'stdev="{o.sigma / CC!r}"{dh}/></obs>')
        elif o.kind == "azimuth":
            lines.append(f'<obs><azimuth from="{o.points[0]}" to="{o.points[1]}" val="{gon(o.value)}" '
                         f'stdev="{o.sigma / CC!r}"/></obs>')
        elif o.kind == "zenith angle":
            lines.append(f'<obs><z-angle from="{o.points[0]}" to="{o.points[1]}" val="{o.value / GON!r}" '
                         f'stdev="{o.sigma / CC!r}"/></obs>')
    for st in dict.fromkeys(o.points[0] for o in obs if o.kind == "direction"):
        att = ""
        if orientation and st in ORIENT:
            # bearing of the circle's zero from the x axis, in the sense of the angles
            og = (az_x - ORIENT[st]) if ccw else (ORIENT[st] - az_x)
            att = f' orientation="{(og % (2 * math.pi)) / GON!r}"'
        lines.append(f'<obs from="{st}"{att}>')
        lines += [f'  <direction to="{o.points[1]}" val="{gon(o.value)}" stdev="{o.sigma / CC!r}"/>'
                  for o in obs if o.kind == "direction" and o.points[0] == st]
        lines.append("</obs>")
    for cl in net.clusters:
        kinds = {obs[m].kind for m in cl.members}
        cov = np.asarray(cl.covariance)
        if kinds <= {"distance", "height difference"}:
            tag = "obs" if "distance" in kinds else "height-differences"
            el = "distance" if tag == "obs" else "dh"
            lines.append(f"<{tag}>")
            lines += [f'<{el} from="{obs[m].points[0]}" to="{obs[m].points[1]}" val="{obs[m].value!r}"/>'
                      for m in cl.members]
            C = cov * 1e6
        else:
            T3 = np.kron(np.eye(len(cl.members) // 3), T)
            C = T3 @ cov @ T3.T * 1e6
            o0 = obs[cl.members[0]]
            v = [float(c) for c in T @ np.array([obs[m].value for m in cl.members])]
            if kinds == {"vector dx", "vector dy", "vector dz"}:
                lines += ["<vectors>", f'<vec from="{o0.points[0]}" to="{o0.points[1]}" dx="{v[0]!r}" '
                          f'dy="{v[1]!r}" dz="{v[2]!r}"/>']
                tag = "vectors"
            else:
                lines += ["<coordinates>", f'<point id="{o0.points[0]}" x="{v[0]!r}" y="{v[1]!r}" z="{v[2]!r}"/>']
                tag = "coordinates"
        n = len(cl.members)
        lines.append(f'<cov-mat dim="{n}" band="{n - 1}">')
        lines += [" ".join(repr(float(C[r, k])) for k in range(r, n)) for r in range(n)]
        lines += ["</cov-mat>", f"</{tag}>"]
    return doc("\n".join(lines), network=f' axes-xy="{axes}" angles="{handed}"')


AXES = ["ne", "sw", "es", "wn", "en", "nw", "se", "ws"]


def _adjust(net: KrummNetwork):
    res = solve(krumm_problem(net))
    assert res.converged, res.message
    return res


@pytest.fixture(scope="module")
def native_result():
    return _adjust(native_network(pending=False))


@pytest.mark.parametrize("handed", ["left-handed", "right-handed"])
@pytest.mark.parametrize("axes", AXES)
def test_each_convention_adjusts_like_the_native_network(axes, handed, native_result):
    net = parse(variant_xml(native_network(pending=False), axes, handed))
    # the file's conventions are gone: east, north, clockwise
    np.testing.assert_allclose(net.coordinates, native_network(pending=False).coordinates, atol=1e-9)
    for k, o in ORIENT.items():
        assert abs((net.orientations[k] - o + math.pi) % (2 * math.pi) - math.pi) < 1e-12
    res = _adjust(net)
    np.testing.assert_allclose(res.values["points"], native_result.values["points"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.std("points"), native_result.std("points"), rtol=1e-7, atol=1e-12)
    # the file keeps Gama's default sigma-apr of 10: compare σ0 against its a-priori value
    assert res.sigma0 / res.sigma0_apriori == pytest.approx(native_result.sigma0 / native_result.sigma0_apriori,
                                                            rel=1e-8)


@pytest.mark.parametrize("handed", ["left-handed", "right-handed"])
@pytest.mark.parametrize("axes", AXES)
def test_each_convention_reads_vectors_and_coordinates_in_east_north(axes, handed):
    ref = native_network()
    net = parse(variant_xml(ref, axes, handed))
    got = {(o.kind, o.points): o for o in net.observations}
    for o in ref.observations:
        if o.kind.startswith(("vector", "coordinate")):
            g = got[(o.kind, o.points)]
            assert g.value == pytest.approx(o.value, abs=1e-9) and g.sigma == pytest.approx(o.sigma, rel=1e-12)
    for cl in ref.clusters[2:]:
        k = [n for n, o in enumerate(net.observations) if (o.kind, o.points) ==
             (ref.observations[cl.members[0]].kind, ref.observations[cl.members[0]].points)][0]
        mine = next(c for c in net.clusters if c.members[0] == k)
        np.testing.assert_allclose(mine.covariance, cl.covariance, rtol=1e-12, atol=1e-20)


@PENDING_KINDS
@pytest.mark.parametrize("handed", ["left-handed", "right-handed"])
@pytest.mark.parametrize("axes", ["ne", "sw", "en", "ws"])
def test_each_convention_adjusts_vectors_and_coordinates_like_native(axes, handed):
    ref = _adjust(native_network())
    res = _adjust(parse(variant_xml(native_network(), axes, handed)))
    np.testing.assert_allclose(res.values["points"], ref.values["points"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(res.std("points"), ref.std("points"), rtol=1e-7, atol=1e-12)


def test_defaults_of_the_schema_are_ne_and_clockwise():
    net = parse(doc('<point id="A" x="100" y="200" fix="xy"/><point id="B" x="100" y="500" adj="xy"/>'
                    '<point id="C" x="400" y="200" adj="xy"/>'
                    '<obs from="A"><azimuth to="B" val="100" stdev="10"/><distance to="B" val="300" stdev="1"/>'
                    '<distance to="C" val="300" stdev="1"/><angle bs="B" fs="C" val="300" stdev="10"/></obs>'))
    # x north, y east: A lies 200 m east and 100 m north of the origin; B due east of A, C due north
    assert net.coordinates[:, :2].tolist() == [[200.0, 100.0], [500.0, 100.0], [200.0, 400.0]]
    assert net.observations[0].value == 100 * GON                  # east: 100 gon clockwise from north
    assert net.observations[3].value == 300 * GON                  # east to north: 300 gon clockwise
    res = _adjust(net)
    assert float(np.max(np.abs(res.values["points"] - net.coordinates[:, :2]))) < 1e-9


def test_sw_and_counter_clockwise_conversions():
    net = parse(doc('<point id="A" x="10" y="20" z="5" fix="xyz"/><point id="B" x="0" y="0" z="0" adj="xyz"/>'
                    '<obs from="A"><direction to="B" val="50" stdev="10"/>'
                    '<azimuth to="B" val="100" stdev="10"/><z-angle to="B" val="110" stdev="10"/></obs>'
                    '<vectors><vec from="A" to="B" dx="1" dy="2" dz="3"/>'
                    '<cov-mat dim="3" band="1">4 1 9 -2 16</cov-mat></vectors>',
                    network=' axes-xy="sw" angles="right-handed"'))
    # x south, y west: east = -y, north = -x
    assert net.coordinates[0].tolist() == [-20.0, -10.0, 5.0]
    d, az, z, vx, vy, vz = net.observations
    assert d.value == -50 * GON and az.value == -100 * GON   # counter-clockwise, negated
    assert z.value == 110 * GON                              # zenith angles keep their value
    assert (vx.value, vy.value, vz.value) == (-2.0, -1.0, 3.0)
    # the covariance follows: file (dx, dy, dz) → (−dy, −dx, dz)
    C = np.array([[4, 1, 0], [1, 9, -2], [0, -2, 16]]) * 1e-6
    T = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, 1]])
    np.testing.assert_array_equal(net.clusters[0].covariance, T @ C @ T.T)


# -- units, defaults, clusters ---------------------------------------------------------

def test_units_defaults_and_band_covariance():
    net = parse(doc(
        '<point id="A" x="0" y="0" z="100" fix="xyz"/><point id="B" x="1000" y="0" z="90" adj="xyz"/>'
        '<point id="C" x="0" y="2000" z="80" adj="XYZ"/>'
        '<obs from="A" from_dh="1.5">'
        '  <direction to="B" val="0"/><direction to="C" val="100-00-00.5"/>'
        '  <distance to="B" val="1000.01"/><s-distance to="C" val="2000.2" to_dh="1.2"/>'
        '  <z-angle to="B" val="99.5" from_dh="1.6"/>'
        '</obs>'
        '<obs><angle from="A" bs="B" fs="C" val="100" stdev="3" bs_dh="0.2" fs_dh="0.3"/></obs>'
        '<height-differences><dh from="A" to="B" val="-10.003" dist="4"/>'
        '  <dh from="B" to="C" val="-9.99" stdev="1.5"/></height-differences>'
        '<obs><distance from="B" to="C" val="2236.1"/><distance from="A" to="C" val="2000.1"/>'
        '  <distance from="A" to="B" val="1000.02"/>'
        '  <cov-mat dim="3" band="1">\n 9 1.5\n 16 -2\n 25\n </cov-mat></obs>',
        po=' direction-stdev="10" distance-stdev="5 3 1" zenith-angle-stdev="20"',
        network=' axes-xy="en"'))
    o = net.observations
    assert net.sigma0 == 10.0            # no <parameters>: Gama's default
    assert o[0].sigma == 10 * CC and o[0].from_dh == 1.5
    assert o[1].value == pytest.approx((100 + 0.5 / 3600) * math.pi / 180, abs=1e-15)
    assert o[1].sigma == 10 * ARCSEC     # a value in degrees takes the default in arc-seconds
    assert o[2].sigma == pytest.approx((5 + 3 * 1.00001) * 1e-3, rel=1e-15)
    assert o[3].kind == "slope distance" and o[3].to_dh == 1.2 and o[3].from_dh == 1.5
    assert o[4].from_dh == 1.6 and o[4].sigma == 20 * CC
    assert o[5].points == ("A", "B", "C") and o[5].to_dh == 0.2 and o[5].sigma == 3 * CC
    assert o[6].sigma == pytest.approx(10 * math.sqrt(4) * 1e-3, rel=1e-15)   # sigma-apr·√dist[km] mm
    assert o[7].sigma == 1.5e-3
    C = net.clusters[0].covariance
    # mm² to m² exactly (correctly rounded), not as 25 × 1e-6 in floating point
    np.testing.assert_array_equal(C, np.array([[9e-6, 1.5e-6, 0], [1.5e-6, 16e-6, -2e-6], [0, -2e-6, 25e-6]]))
    assert [obs_key(x)[:2] for x in o[8:]] == [("distance", ("B", "C")), ("distance", ("A", "C")),
                                              ("distance", ("A", "B"))]
    assert [x.sigma for x in o[8:]] == [3e-3, 4e-3, 5e-3]
    assert net.clusters[0].members == (8, 9, 10)
    assert net.free == {}      # constrained C beside a fixed A: an ordinary unknown, as in Gama
    assert net.dimension == 3


def test_sigma_apr_applies_to_later_levelling_and_constrained_points_make_the_datum():
    net = parse(doc('<point id="A" z="100" adj="Z"/><point id="B" z="90" adj="Z"/><point id="C" z="95" adj="z"/>'
                    '<height-differences><dh from="A" to="B" val="-10" dist="0.25"/>'
                    '<dh from="B" to="C" val="5" dist="1"/><dh from="C" to="A" val="5.01" dist="1"/>'
                    '</height-differences>').replace("<points-observations>",
                                                     '<parameters sigma-apr="2"/><points-observations>'))
    assert net.sigma0 == 2.0 and net.dimension == 1
    assert [o.sigma for o in net.observations] == [pytest.approx(1e-3), pytest.approx(2e-3), pytest.approx(2e-3)]
    assert net.free == {"A": {"z"}, "B": {"z"}} and net.fixed == {}
    res = _adjust(net)
    assert res.problem.datum is not None


def test_description_splits_into_project_and_source():
    net = parse(doc('<point id="A" x="0" y="0" fix="xy"/><point id="B" x="1" y="1" adj="xy"/>'
                    '<obs><distance from="A" to="B" val="1.4" stdev="1"/></obs>')
                .replace("<network>", "<network><description>\n  Title &amp; more\n\n  Source one\n"
                         "  <!-- a comment -->line two\n\n  para\n</description>"))
    assert net.project == "Title & more"
    assert net.source == "Source one\nline two\n\npara"
    again = parse(gama_xml_text(net))
    assert (again.project, again.source) == (net.project, net.source)


# -- exact numbers ---------------------------------------------------------------------

@pytest.mark.parametrize("units", [(gx._M,), (gx._MM,), (gx._GON,), (gx._CC,), (gx._ARCSEC,),
                                   (gx._MM, gx._MM), (gx._CC, gx._CC), (gx._MM, gx._CC)],
                         ids=["m", "mm", "gon", "cc", "arcsec", "mm2", "cc2", "mm-cc"])
def test_every_float_reads_back_bit_for_bit(units):
    rng = np.random.default_rng(3)
    values = np.concatenate([rng.uniform(-7, 7, 3000), 10.0 ** rng.uniform(-20, 8, 3000),
                             [0.0, -0.0, 1e-300, 5e-324, 1e300, math.pi, 2 * math.pi, 0.1]])
    for v in values:
        text = gx._encode(float(v), units)
        assert "+" not in text and gx._NUMBER.fullmatch(text), text
        back = gx._decode(text, units)
        assert back == v and math.copysign(1, back) == math.copysign(1, v), (v, text)


def test_short_numbers_read_as_gama_and_the_krumm_reader_read_them():
    # up to 15 digits: double × factor, as gama-local and read_krumm compute
    for text in ("63.9347", "0.0025", "399.99999", "12.5"):
        assert gx._decode(text, (gx._GON,)) == float(text) * (math.pi / 200.0)
    assert gx._encode(float("63.9347") * (math.pi / 200.0), (gx._GON,)) == "63.9347"
    assert gx._encode(0.026, (gx._MM,)) == "26"


def test_dms_angles_match_the_krumm_reader(tmp_path):
    k = tmp_path / "k.dat"
    k.write_text("[Coordinates]\nA 0 0\nB 100 0\nC 0 100\n[Datum]\nfix xA yA xB yB\n"
                 "[Winkel,dms,s]\nA B C 270°12'34.5\" 2.1\n")
    x = doc('<point id="A" x="0" y="0" fix="xy"/><point id="B" x="100" y="0" fix="xy"/>'
            '<point id="C" x="0" y="100" adj="xy"/>'
            '<obs><angle from="A" bs="B" fs="C" val="270-12-34.5" stdev="2.1"/></obs>', network=' axes-xy="en"')
    a, b = read_krumm(k).observations[0], parse(x).observations[0]
    assert (a.value, a.sigma) == (b.value, b.sigma)


# -- round trips -------------------------------------------------------------------------

def test_native_network_round_trips_exactly():
    net = native_network()
    net.orientations = {}
    text = gama_xml_text(net)
    back = parse(text)
    assert_same_network(net, back)
    # and once more: the text is a fixed point
    assert gama_xml_text(back) == text


def test_foreign_xml_round_trips_exactly():
    first = parse(variant_xml(native_network(), "sw", "right-handed", orientation=False))
    again = parse(gama_xml_text(first))
    assert_same_network(first, again)


def test_krumm_to_xml_and_back_round_trips(tmp_path):
    k = tmp_path / "n.dat"
    k.write_text("""[Project]
Test & <network>
[Source]
hand-written
[Coordinates]
A 0 0 100
B 1000 0 102
C 1000 1000 104
D 0 1000 101
[Datum]
free xA yA xB yB xC yC xD yD
fix zA
[Sigma0]
1
[Directions]
A B 0.0 0.001
A C 50.0021
A D 100.0003
C A 0.0
C B 100.0012
C D 50.0007
[Distances]
A B 1000.003 0.003
A D 999.997
B C 999.998
A C 1414.219
[LevelledHeightDifferences]
A B 2.001 1000 0.002
B C 1.998 1000
[Azimuth]
A B 100.0004 0.002
""")
    net = read_krumm(k)
    out = tmp_path / "n.xml"
    write_gama_xml(net, out)
    back = read_gama_xml(out)
    assert_same_network(net, back)
    r1, r2 = _adjust(net), _adjust(back)
    assert np.array_equal(r1.values["points"], r2.values["points"])
    assert np.array_equal(r1.std("points"), r2.std("points"))


def _krumm_params():
    if not NETWORKS:
        return [pytest.param(None, marks=pytest.mark.skip(reason=f"Krumm network data not found at {DATA} "
                                                                  "(../shared/data is absent)"))]
    return [pytest.param(p, id=p.stem) for p in NETWORKS]


@pytest.mark.parametrize("path", _krumm_params())
def test_published_networks_convert_and_adjust_identically(path):
    net = read_krumm(path)
    text = gama_xml_text(net)
    back = parse_gama_xml(text.encode(), str(path.with_suffix(".xml")))
    vertical = "VerticalAngle" in path.stem
    assert_same_network(net, back, sigma0=False, orientations=False, observations=not vertical)
    # σ0 in Gama's units of the standard deviations (mm, cc): the weights σ0²/σ² stay sapgo's
    expected = {None: net.sigma0, "m": net.sigma0 * 1e3}.get(net.sigma0_unit, net.sigma0 / CC)
    assert back.sigma0 == pytest.approx(expected, rel=1e-12) and back.sigma0_unit is None
    if vertical:
        # vertical angles become zenith angles π/2 − e; everything else is as read
        for a, b in zip(net.observations, back.observations):
            if a.kind == "vertical angle":
                assert b.kind == "zenith angle" and b.value == pytest.approx(math.pi / 2 - a.value, abs=1e-15)
                assert (b.sigma, b.points, b.from_dh, b.to_dh) == (a.sigma, a.points, a.from_dh, a.to_dh)
            else:
                assert obs_key(a) == obs_key(b)
    r1, r2 = _adjust(net), _adjust(back)
    if net.sigma0_unit is None and not vertical:
        # nothing was converted: the same problem, bit for bit
        assert np.array_equal(r1.values["points"], r2.values["points"])
        assert np.array_equal(r1.std("points"), r2.std("points"))
    else:
        np.testing.assert_allclose(r2.values["points"], r1.values["points"], rtol=1e-13, atol=1e-9)
        np.testing.assert_allclose(r2.std("points"), r1.std("points"), rtol=1e-10, atol=1e-15)
    assert r2.sigma0 / r2.sigma0_apriori == pytest.approx(r1.sigma0 / r1.sigma0_apriori, rel=1e-10)
    schema_check(text)


def test_krumm_conversion_matches_krumm2gama_in_meaning():
    path = DATA / "2D" / "Ghilani16_2_DistanceAngleAzimuth_fix.dat"
    if not path.exists():
        pytest.skip(f"reference network not found: {path} (../shared/data is absent)")
    root = ET.fromstring(gama_xml_text(read_krumm(path)))
    net = root.find(f"{{{NS}}}network")
    assert net.get("axes-xy") == "en" and net.get("angles") == "left-handed"
    pts = {p.get("id"): p for p in root.iter(f"{{{NS}}}point")}
    assert pts["Q"].get("fix") == "xy" and pts["R"].get("adj") == "xy"
    assert (pts["R"].get("x"), pts["R"].get("y")) == ("1003.06", "2640.01")
    dist = next(root.iter(f"{{{NS}}}distance"))
    assert (dist.get("from"), dist.get("to"), dist.get("val"), dist.get("stdev")) == ("Q", "R", "1640.016", "26")
    az = next(root.iter(f"{{{NS}}}azimuth"))
    assert float(az.get("val")) == pytest.approx((6 / 60 + 24.5 / 3600) / 0.9, abs=1e-12)   # 0°06'24.5" in gon
    assert float(az.get("stdev")) == pytest.approx(0.001 / 0.324, rel=1e-12)              # arc-seconds → cc


# -- the written document against the schema ----------------------------------------------

_XSD = {  # element: (attributes, children) — gama-local.xsd 1.00
    "gama-local": (set(), {"network"}),
    "network": ({"axes-xy", "angles", "epoch"}, {"description", "parameters", "points-observations"}),
    "description": (set(), set()),
    "parameters": ({"sigma-apr", "conf-pr", "tol-abs", "sigma-act", "update-constrained-coordinates",
                    "algorithm", "language", "encoding", "angles", "latitude", "ellipsoid", "cov-band"}, set()),
    "points-observations": ({"distance-stdev", "direction-stdev", "angle-stdev", "zenith-angle-stdev",
                             "azimuth-stdev"}, {"point", "obs", "coordinates", "height-differences", "vectors"}),
    "point": ({"id", "x", "y", "z", "fix", "adj"}, set()),
    "obs": ({"from", "orientation", "from_dh"}, {"direction", "distance", "angle", "s-distance", "z-angle",
                                                 "azimuth", "cov-mat"}),
    "cov-mat": ({"dim", "band"}, set()),
    "direction": ({"to", "val", "stdev", "from_dh", "to_dh"}, set()),
    "distance": ({"from", "to", "val", "stdev", "from_dh", "to_dh"}, set()),
    "angle": ({"from", "bs", "fs", "val", "stdev", "from_dh", "bs_dh", "fs_dh"}, set()),
    "s-distance": ({"from", "to", "val", "stdev", "from_dh", "to_dh"}, set()),
    "z-angle": ({"from", "to", "val", "stdev", "from_dh", "to_dh"}, set()),
    "azimuth": ({"from", "to", "val", "stdev", "from_dh", "to_dh"}, set()),
    "height-differences": (set(), {"dh", "cov-mat"}),
    "dh": ({"from", "to", "val", "stdev", "dist"}, set()),
    "coordinates": (set(), {"point", "cov-mat"}),
    "vectors": (set(), {"vec", "cov-mat"}),
    "vec": ({"from", "to", "dx", "dy", "dz", "from_dh", "to_dh"}, set()),
}
_NMTOKEN_ATTRS = {("direction", "val"), ("angle", "val"), ("z-angle", "val"), ("azimuth", "val")}
_DOUBLE = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")


def schema_check(text: str) -> None:
    """The written document obeys gama-local.xsd's structure and types."""
    root = ET.fromstring(text)

    def walk(el, parent):
        assert el.tag.startswith(f"{{{NS}}}")
        name = el.tag[len(NS) + 2:]
        attrs, children = _XSD[name]
        assert set(el.attrib) <= attrs, (name, el.attrib)
        kids = [k.tag[len(NS) + 2:] for k in el]
        assert set(kids) <= children, (name, kids)
        if "cov-mat" in kids:
            assert kids.index("cov-mat") == len(kids) - 1
        if name in ("coordinates", "vectors"):
            assert kids and kids[-1] == "cov-mat"
        if name == "cov-mat":
            dim, band = int(el.get("dim")), int(el.get("band"))
            assert len(el.text.split()) == dim * (band + 1) - band * (band + 1) // 2
            assert all(_DOUBLE.fullmatch(t) for t in el.text.split())
        for a, v in el.attrib.items():
            if a in ("id", "from", "to", "bs", "fs", "fix", "adj", "axes-xy", "angles", "sigma-act",
                     "update-constrained-coordinates"):
                continue
            if (name, a) in _NMTOKEN_ATTRS:
                assert re.fullmatch(r"[\w.\-:]+", v), (name, a, v)
            assert _DOUBLE.fullmatch(v), (name, a, v)
        for a in ("fix", "adj"):
            if a in el.attrib:
                assert el.get(a) in ("xy", "XY", "z", "Z", "xyz", "XYZ", "XYz", "xyZ")
        for k in el:
            walk(k, name)

    walk(root, None)


def test_written_documents_follow_the_schema(tmp_path):
    schema_check(gama_xml_text(native_network()))
    xsd = Path(__file__).with_name("gama-local.xsd")
    if shutil.which("xmllint") and xsd.exists():   # a copy Gama ships, if a developer puts one here
        f = tmp_path / "n.xml"
        write_gama_xml(native_network(), f)
        assert subprocess.run(["xmllint", "--noout", "--schema", str(xsd), str(f)]).returncode == 0


# -- the command line ------------------------------------------------------------------

def test_cli_converts_and_adjusts_either_format(tmp_path, capsys):
    path = DATA / "2D" / "Wolf_DistanceDirectionAngle_free.dat"
    if not path.exists():
        pytest.skip(f"reference network not found: {path} (../shared/data is absent)")
    xml = tmp_path / "w.xml"
    assert main(["network", str(path), "--gama-xml", str(xml)]) == 0
    assert "wrote" in capsys.readouterr().out
    # detected by content: an XML file named .dat, a Krumm file named .txt
    disguised = tmp_path / "w.dat"
    disguised.write_bytes(xml.read_bytes())
    krumm = tmp_path / "w.txt"
    krumm.write_bytes(path.read_bytes())
    docs = []
    for f in (krumm, disguised):
        js = tmp_path / (f.name + ".json")
        assert main(["network", str(f), "--json", str(js), "--quiet"]) == 0
        docs.append(json.loads(js.read_text()))
    a, b = ({p["point"]: p for p in d["points"]} for d in docs)
    for pid in a:
        for c in ("x", "y", "sx", "sy"):
            assert b[pid][c] == pytest.approx(a[pid][c], rel=1e-12, abs=1e-12)
    assert docs[1]["datum"] == docs[0]["datum"]


def test_cli_gama_xml_refuses_other_outputs_and_its_input(tmp_path, capsys):
    k = tmp_path / "n.dat"
    k.write_text("[Coordinates]\nA 0 0\nB 100 0\n[Datum]\nfix xA yA\n[Distances]\nA B 100 0.01\n")
    assert main(["network", str(k), "--gama-xml", str(tmp_path / "o.xml"), "--json", str(tmp_path / "o.json")]) == 2
    assert "--gama-xml" in capsys.readouterr().err
    assert main(["network", str(k), "--gama-xml", str(k)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "network file read" in err
    assert not (tmp_path / "o.xml").exists() and not (tmp_path / "o.json").exists()
    assert k.read_text().startswith("[Coordinates]")


HOSTILE = {
    "syntax error": ('<point id="A" x="0" y="0" fix="xy">\n', 7, "not well-formed"),
    "wrong root": (None, 2, "root element is <network>"),
    "gama output": ("OUTPUT", 2, "adjustment output"),
    "unknown element": ('<point id="A" x="0" y="0" fix="xy"/>\n<pointt id="B"/>', 6, "<pointt>"),
    "unknown attribute": ('<point id="A" x="0" y="0" fix="xy" colour="red"/>', 5, "<point colour>"),
    "missing attribute": ('<point id="A" x="0" y="0" fix="xy"/>\n<obs><distance from="A" to="B"/></obs>', 6,
                          "<distance val>"),
    "bad number": ('<point id="A" x="0" y="1O0" fix="xy"/>', 5, "<point y>"),
    "NaN": ('<point id="A" x="NaN" y="0" fix="xy"/>', 5, "<point x>"),
    "infinite": ('<point id="A" x="1e999" y="0" fix="xy"/>', 5, "out of range"),
    "unknown point": ('<point id="A" x="0" y="0" fix="xy"/>\n<obs>\n<distance from="A" to="Q" val="1" '
                      'stdev="1"/></obs>', 7, "<distance to>"),
    "missing stdev": ('<point id="A" x="0" y="0" fix="xy"/><point id="B" x="1" y="0" adj="xy"/>\n'
                      '<obs><distance from="A" to="B" val="1"/></obs>', 6, "no standard deviation"),
    "not positive definite": ('<point id="A" x="0" y="0" fix="xy"/><point id="B" x="1" y="0" adj="xy"/>\n'
                              '<obs><distance from="A" to="B" val="1"/><distance from="B" to="A" val="1"/>\n'
                              '<cov-mat dim="2" band="1">1 2 1</cov-mat></obs>', 7, "not positive definite"),
    "cov-mat size": ('<point id="A" x="0" y="0" fix="xy"/><point id="B" x="1" y="0" adj="xy"/>\n'
                     '<obs><distance from="A" to="B" val="1"/>\n<cov-mat dim="2" band="0">1 1</cov-mat></obs>', 7,
                     "<cov-mat dim>"),
    "dh in obs": ('<point id="A" z="0" fix="z"/>\n<obs><dh from="A" to="B" val="1"/></obs>', 6, "0.91"),
    "text": ('<point id="A" x="0" y="0" fix="xy"/> stray words', 5, "not allowed in <points-observations>"),
    "no type": ('<point id="A" x="0" y="0" fix="xy"/>\n<point id="B" x="1" y="0"/>\n'
                '<obs><distance from="A" to="B" val="1" stdev="1"/></obs>', 6, "neither fixed nor adjusted"),
    "no coordinates": ('<point id="A" x="0" y="0" fix="xy"/>\n<point id="B" adj="xy"/>\n'
                       '<obs><distance from="A" to="B" val="1" stdev="1"/></obs>', 6, "no approximate"),
    "bad dms": ('<point id="A" x="0" y="0" fix="xy"/><point id="B" x="1" y="0" adj="xy"/>\n'
                '<obs><azimuth from="A" to="B" val="10-75-00" stdev="1"/></obs>', 6, "below 60"),
    "entity expansion": ("LAUGHS", 2, "internal subset"),
    "external entity": ("EXTERNAL", 4, "&ext;"),
}


def _hostile_text(case: str) -> str:
    body, _, _ = HOSTILE[case]
    if body is None:
        return '<?xml version="1.0"?>\n<network/>\n'
    if body == "OUTPUT":
        return f'<?xml version="1.0"?>\n<gama-local-adjustment xmlns="{NS}-adjustment"/>\n'
    if body == "LAUGHS":
        ents = "".join(f'<!ENTITY l{i} "{"&l%d;" % (i - 1) * 10}">\n' for i in range(1, 30))
        return (f'<?xml version="1.0"?>\n<!DOCTYPE gama-local [\n<!ENTITY l0 "lol">\n{ents}]>\n'
                '<gama-local>&l29;</gama-local>')
    if body == "EXTERNAL":
        return (f'<?xml version="1.0"?>\n<!DOCTYPE gama-local SYSTEM "file:///etc/passwd">\n<gama-local xmlns="{NS}">\n'
                '<network>&ext;</network></gama-local>')
    return doc(body)


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_xml_is_one_line_exit_2_nothing_written(case, tmp_path, capsys):
    _, line, words = HOSTILE[case]
    bad = tmp_path / "bad.xml"
    bad.write_text(_hostile_text(case), encoding="utf-8")
    out, js, gx_out = tmp_path / "out", tmp_path / "o.json", tmp_path / "g.xml"
    t0 = time.perf_counter()
    assert main(["network", str(bad), "--out", str(out), "--json", str(js)]) == 2
    assert main(["network", str(bad), "--gama-xml", str(gx_out)]) == 2
    assert time.perf_counter() - t0 < 5
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 2 and lines[0] == lines[1], err
    assert f"bad.xml:{line}" in lines[0] and words in lines[0], lines[0]
    assert not out.exists() and not js.exists() and not gx_out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.xml"]


def test_errors_name_file_line_and_element():
    with pytest.raises(InputError) as e:
        parse(doc('<point id="A" x="0" y="0" fix="xy"/>\n<obs>\n<distance from="A" to="A" val="1" stdev="1"/>'
                  '</obs>'))
    assert (e.value.file, e.value.line, e.value.field) == ("t.xml", 7, "<distance to>")


# -- what cannot be written -------------------------------------------------------------

def _small() -> KrummNetwork:
    net = KrummNetwork(path="s.dat", dimension=2, ids=["A", "B", "C"],
                       coordinates=np.array([[0.0, 0, np.nan], [100.0, 0, np.nan], [0, 100.0, np.nan]]),
                       fixed={"A": {"x", "y"}, "B": {"x", "y"}})
    net.observations = [KrummObservation("distance", ("A", "C"), 100.0, 0.01, 5),
                        KrummObservation("distance", ("B", "C"), 141.4, 0.01, 6),
                        KrummObservation("direction", ("A", "B"), 0.0, 1e-5, 7),
                        KrummObservation("direction", ("A", "C"), 1.5, 1e-5, 8)]
    return net


@pytest.mark.parametrize("spoil, words", [
    (lambda n: setattr(n, "conditions", ["xC = yC"]), "condition"),
    (lambda n: setattr(n, "extra_unknowns", ["scale"]), "additional unknown"),
    (lambda n: n.observations.append(KrummObservation("gravity", ("A", "B"), 1.0, 1.0, 9)), "'gravity'"),
    (lambda n: setattr(n, "fixed", {"A": {"x", "y"}, "B": {"x"}}), "fixed x without y"),
    (lambda n: n.clusters.append(KrummCluster((2,), np.eye(1) * 1e-10, 7)), "directions of set 1 at station 'A'"),
    (lambda n: n.observations.append(KrummObservation("height difference", ("A", "B"), 1.0, 0.01, 9)) or
     n.clusters.append(KrummCluster((0, 4), np.eye(2) * 1e-4, 5)), "<height-differences> and <obs>"),
    (lambda n: setattr(n, "ids", ["A", "B b ", "C"]), "XML token"),
])
def test_inexpressible_networks_are_refused_in_one_line(spoil, words):
    net = _small()
    gama_xml_text(net)          # the unspoilt network is fine
    spoil(net)
    with pytest.raises(InputError) as e:
        gama_xml_text(net)
    assert words in str(e.value) and "\n" not in str(e.value) and "cannot write as gama-local XML" in str(e.value)


def test_refused_conversion_on_the_command_line_writes_nothing(tmp_path, capsys):
    k = tmp_path / "n.dat"
    k.write_text("[Coordinates]\nA 0 0\nB 100 0\n[Datum]\nfix xA yA xB\n[Distances]\nA B 100 0.01\n")
    target = tmp_path / "n.xml"
    assert main(["network", str(k), "--gama-xml", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "x without y" in err
    assert not target.exists()


def test_write_to_a_file_object_and_read_network_detects_formats(tmp_path):
    buf = io.StringIO()
    write_gama_xml(_small(), buf)
    f = tmp_path / "plain.txt"
    f.write_text(buf.getvalue())
    assert [obs_key(o) for o in read_network(f).observations] == [obs_key(o) for o in _small().observations]
    k = tmp_path / "k.xml.dat"
    k.write_text("[Coordinates]\nA 0 0\nB 100 0\n[Datum]\nfix xA yA\n[Distances]\nA B 100 0.01\n")
    assert read_network(k).observations[0].value == 100.0


# -- the Krumm sections of the extended reader ---------------------------------------------

EXTENDED_KRUMM = """[Project]
Baselines, correlated distances and a weighted datum
[Coordinates]
A 0 0 100
B 1000 0 102
C 1000 1000 104
D 0 1000 101
[Datum]
fix A
dyn
xB 1e-4
yB 2e-5 1e-4
[Sigma0]
1
[3DBaseline]
A C 1000.002 999.998 4.001 0.002 0.002 0.003
B D -1000.001 1000.003 -0.998 4e-6 1e-6 0 4e-6 0 9e-6
[CorrelatedDistances]
A B 1000.001 1e-5
B C 999.999 2e-6 1e-5
[TrigonometricHeightDifferences]
A D 1.003 0.005 1.5 1.6
[Distances]
C D 1000.002 0.003
"""


def _extended(tmp_path: Path) -> KrummNetwork:
    k = tmp_path / "ext.dat"
    k.write_text(EXTENDED_KRUMM)
    try:
        return read_krumm(k)
    except InputError as exc:
        pytest.skip(f"PENDING: the Krumm reader does not read these sections yet ({exc}); this test runs "
                    "unchanged once it does")


def test_extended_krumm_sections_convert_and_adjust_alike(tmp_path):
    net = _extended(tmp_path)
    kinds = [o.kind for o in net.observations]
    assert {"vector dx", "coordinate x", "trigonometric height difference"} <= set(kinds)
    text = gama_xml_text(net)
    schema_check(text)
    back = parse(text)
    trig = kinds.index("trigonometric height difference")
    t, b = net.observations[trig], back.observations[trig]
    # written as Gama's <dh>: H_to − H_from = ΔH − h_t + h_i
    assert b.kind == "height difference" and b.value == pytest.approx(t.value - t.to_dh + t.from_dh, abs=1e-15)
    assert b.sigma == t.sigma
    rest = [n for n in range(len(kinds)) if n != trig]
    assert [obs_key(net.observations[n]) for n in rest] == [obs_key(back.observations[n]) for n in rest]
    assert [c.members for c in net.clusters] == [c.members for c in back.clusters]
    for ca, cb in zip(net.clusters, back.clusters):
        assert np.array_equal(ca.covariance, cb.covariance)
    assert net.fixed == back.fixed and net.free == back.free and net.dimension == back.dimension
    r1, r2 = _adjust(net), _adjust(back)
    np.testing.assert_allclose(r2.values["points"], r1.values["points"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r2.std("points"), r1.std("points"), rtol=1e-9, atol=1e-15)


def test_observation_units_are_those_of_the_xml_file():
    if "sigma_unit" not in {f.name for f in dataclasses.fields(KrummObservation)}:
        pytest.skip("PENDING: KrummObservation has no unit fields yet")
    net = parse(doc('<point id="A" x="0" y="0" fix="xy"/><point id="B" x="1" y="1" adj="xy"/>'
                    '<point id="C" x="0" y="1" adj="xy"/>'
                    '<obs from="A"><direction to="B" val="50" stdev="10"/><direction to="C" val="0-00-00" '
                    'stdev="3"/><distance to="B" val="1.4" stdev="1"/></obs>'))
    assert [(o.unit, o.sigma_unit) for o in net.observations] == [("gon", "cc"), ("dms", "s"), ("m", "mm")]


def test_kinds_gama_cannot_hold_are_refused():
    net = _small()
    net.observations.append(KrummObservation("position angle", ("A", "B", "C"), 1.0, 1e-5, 12))
    with pytest.raises(InputError) as e:
        gama_xml_text(net)
    assert "'position angle'" in str(e.value) and e.value.line == 12


def test_krumm2gama_output_reads_as_its_krumm_input(tmp_path):
    """FORMAT.md shows a Krumm file and what krumm2gama-local made of it: the
    two read to the same network (up to the order of the observations)."""
    fmt = DATA / "FORMAT.md"
    if not fmt.exists():
        pytest.skip(f"{fmt} not found (../shared/data is absent)")
    text = fmt.read_text(encoding="utf-8")
    start = text.index("[Project]")
    krumm_text = text[start:text.index("```", start)]
    xml_text = text[text.index("<?xml"):text.index("</gama-local>") + len("</gama-local>")]
    k = tmp_path / "k.dat"
    k.write_text(krumm_text, encoding="utf-8")
    a, b = read_krumm(k), parse_gama_xml(xml_text.encode("utf-8"), "k.xml")
    assert (a.project, a.source) == (b.project, b.source)
    assert a.ids == b.ids and np.array_equal(a.coordinates, b.coordinates, equal_nan=True)
    assert a.fixed == b.fixed and a.free == b.free and a.dimension == b.dimension and a.sigma0 == b.sigma0
    assert sorted(map(obs_key, a.observations)) == sorted(map(obs_key, b.observations))


def test_old_files_with_a_system_doctype_and_no_namespace_are_read():
    text = ('<?xml version="1.0" ?>\n<!DOCTYPE gama-local SYSTEM "http://www.gnu.org/software/gama/gama-local.dtd">'
            '\n<gama-local>\n<network axes-xy="sw">\n<points-observations>\n'
            '<point id="1" y="644498.590" x="1054980.484" fix="xy"/>\n<point id="2" y="643654.101" x="1054933.801"'
            ' adj="XY"/>\n<obs from="1"><distance to="2" val="845.777" stdev="5.0"/></obs>\n'
            '</points-observations>\n</network>\n</gama-local>\n')
    net = parse(text)
    assert net.coordinates[0, :2].tolist() == [-644498.59, -1054980.484]
    assert net.fixed == {"1": {"x", "y"}} and net.free == {}     # constrained 2 beside a fixed 1


def test_unknown_encoding_in_the_declaration_is_one_line(tmp_path, capsys):
    # Found by bench/fuzz.py: expat passes the declared encoding to Python's codecs.
    f = tmp_path / "net.xml"
    f.write_text('<?xml version="1.0" encoding="XY"?>\n<gama-local/>\n')
    from sapgo.cli import main
    assert main(["network", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "encoding" in err and "net.xml:1" in err
    assert not (tmp_path / "o").exists()


# -- approximate coordinates computed on reading (gama-local test files give none) ------

def _gon(rad: float) -> float:
    return math.degrees(rad) / 0.9 % 400.0


def _approx_network(body: str, axes: str = "ne") -> bytes:
    return (f'<?xml version="1.0"?>\n<gama-local xmlns="{NS}">\n<network axes-xy="{axes}">\n'
            f'<parameters sigma-apr="1"/>\n<points-observations distance-stdev="1" direction-stdev="1" '
            f'angle-stdev="1" azimuth-stdev="1">\n{body}\n</points-observations>\n</network>\n</gama-local>\n'
            ).encode()


# True positions (x north, y east, z), for exact observations in axes-xy="ne".
_TRUE = {"A": (0.0, 0.0, 100.0), "B": (0.0, 500.0, 120.0), "P": (300.0, 200.0, 110.0), "Q": (-200.0, 350.0, 90.0)}


def _bearing(a: str, b: str) -> float:
    (xa, ya, _), (xb, yb, _) = _TRUE[a], _TRUE[b]
    return math.atan2(yb - ya, xb - xa)


def _dist(a: str, b: str) -> float:
    (xa, ya, _), (xb, yb, _) = _TRUE[a], _TRUE[b]
    return math.hypot(xb - xa, yb - ya)


def _points(adjusted: str, with_approx: bool, cls: str = "xy") -> str:
    out = []
    for k, (x, y, z) in _TRUE.items():
        if k in adjusted:
            coords = (f'x="{x}" y="{y}" ' if "xy" in cls else "") + (f'z="{z}" ' if "z" in cls else "")
            out.append(f'<point id="{k}" {coords if with_approx else ""}adj="{cls}"/>')
        else:
            out.append(f'<point id="{k}" x="{x}" y="{y}" z="{z}" fix="{cls}"/>')
    return "\n".join(out)


def _adjusted(data: bytes) -> tuple[KrummNetwork, np.ndarray]:
    net = parse_gama_xml(data, "approx.xml")
    res = solve(krumm_problem(net))
    assert res.converged
    return net, res.values["points"]


@pytest.mark.parametrize("case", ["polar", "intersection", "azimuth polar", "angle polar"])
def test_approximate_plane_coordinates(case: str) -> None:
    # gama-local computes approximate coordinates; the test files (the
    # Charamza variants, triangle-1, ...) give none for the adjusted points.
    o = 0.3   # orientation of A's set [rad]
    obs = {
        "polar": (f'<obs from="A"><direction to="B" val="{_gon(_bearing("A", "B") - o)}"/>'
                  f'<direction to="P" val="{_gon(_bearing("A", "P") - o)}"/>'
                  f'<distance to="P" val="{_dist("A", "P")}"/></obs>\n'
                  f'<obs from="P"><distance to="B" val="{_dist("P", "B")}"/>'
                  f'<direction to="A" val="0"/><direction to="B" val="{_gon(_bearing("P", "B") - _bearing("P", "A"))}"/>'
                  '</obs>'),
        "intersection": (f'<obs from="A"><direction to="B" val="0"/>'
                         f'<direction to="P" val="{_gon(_bearing("A", "P") - _bearing("A", "B"))}"/></obs>\n'
                         f'<obs from="B"><direction to="A" val="0"/>'
                         f'<direction to="P" val="{_gon(_bearing("B", "P") - _bearing("B", "A"))}"/></obs>'),
        "azimuth polar": (f'<obs from="B"><azimuth to="P" val="{_gon(_bearing("B", "P"))}"/></obs>\n'
                          f'<obs from="P"><distance to="B" val="{_dist("P", "B")}"/>'
                          f'<distance to="A" val="{_dist("P", "A")}"/></obs>'),
        "angle polar": (f'<obs from="A"><angle bs="B" fs="P" val="{_gon(_bearing("A", "P") - _bearing("A", "B"))}"/>'
                        f'<distance to="P" val="{_dist("A", "P")}"/></obs>\n'
                        f'<obs from="B"><distance to="P" val="{_dist("B", "P")}"/></obs>'),
    }[case]
    for axes in ("ne", "sw"):
        # the same network in other axes: x, y negated ("sw" = x south, y west)
        sgn = 1.0 if axes == "ne" else -1.0
        with_pts, bare_pts = ("\n".join(t for t in _points("P", given).splitlines() if 'id="Q"' not in t)
                              for given in (True, False))
        if sgn < 0:
            def neg(t: str) -> str:
                return re.sub(r'([xy])="(-?[\d.]+)"', lambda m: f'{m[1]}="{-float(m[2])}"', t)
            with_pts, bare_pts = neg(with_pts), neg(bare_pts)
        net, bare = _adjusted(_approx_network(bare_pts + "\n" + obs, axes))
        assert np.isfinite(net.coordinates[net.ids.index("P"), :2]).all()
        _, given = _adjusted(_approx_network(with_pts + "\n" + obs, axes))
        np.testing.assert_allclose(bare, given, atol=1e-6)
        i = net.ids.index("P")
        np.testing.assert_allclose(bare[i], [200.0, 300.0], atol=1e-6)   # east, north: the same network


def test_approximate_heights_and_vectors() -> None:
    # heights along height differences (both ways), positions along vectors
    dh = ('<height-differences>\n<dh from="A" to="P" val="10" stdev="1"/>\n<dh from="Q" to="P" val="20" stdev="1"/>\n'
          '<dh from="B" to="Q" val="-30" stdev="1"/>\n</height-differences>')
    net, bare = _adjusted(_approx_network(_points("PQ", False, "z") + "\n" + dh))
    np.testing.assert_allclose(net.coordinates[[net.ids.index("P"), net.ids.index("Q")], 2], [110.0, 90.0])
    np.testing.assert_allclose(bare[[net.ids.index("P"), net.ids.index("Q")], 0], [110.0, 90.0], atol=1e-9)
    vec = ('<vectors>\n<vec from="A" to="P" dx="300" dy="200" dz="10"/>\n<vec from="Q" to="P" dx="500" dy="-150" '
           'dz="20"/>\n<cov-mat dim="6" band="0">1 1 1 1 1 1</cov-mat>\n</vectors>')
    net, bare = _adjusted(_approx_network(_points("PQ", False, "xyz") + "\n" + vec))
    i, j = net.ids.index("P"), net.ids.index("Q")
    np.testing.assert_allclose(net.coordinates[[i, j]], [[200.0, 300.0, 110.0], [350.0, -200.0, 90.0]])
    np.testing.assert_allclose(bare[[i, j]], [[200.0, 300.0, 110.0], [350.0, -200.0, 90.0]], atol=1e-9)


def test_approximate_unreachable_point_still_refused() -> None:
    # a distance alone gives no position: refused, saying what sapgo computes
    body = _points("P", False) + f'\n<obs from="A"><distance to="P" val="{_dist("A", "P")}"/></obs>'
    with pytest.raises(InputError, match="no approximate x, y .*polar points and intersections"):
        parse_gama_xml(_approx_network(body), "approx.xml")


def test_two_direction_sets_at_one_station_have_two_orientations(tmp_path):
    """Gama's model: every <obs> with directions is a set with its own
    orientation (a station observed in two sessions). Noise-free directions
    with different set orientations adjust to the truth exactly, both
    orientations are recovered, and the sets survive a round trip."""
    from sapgo.io.gama_xml import gama_xml_text, read_gama_xml
    from sapgo.io.krumm import krumm_problem
    from sapgo.lsq import solve
    pts = {"A": (0.0, 0.0), "B": (1000.0, 0.0), "C": (0.0, 1000.0), "D": (1000.0, 1000.0), "P": (400.0, 600.0)}
    az = lambda a, b: math.atan2(pts[b][0] - pts[a][0], pts[b][1] - pts[a][1])  # noqa: E731
    gon = lambda r: repr(round((r * 200 / math.pi) % 400, 12))  # noqa: E731
    o1, o2 = 0.3, 1.7               # the two sets' orientations at P [rad]
    set1 = "".join(f'<direction to="{t}" val="{gon(az("P", t) - o1)}" stdev="10"/>' for t in "AB")
    set2 = "".join(f'<direction to="{t}" val="{gon(az("P", t) - o2)}" stdev="10"/>' for t in "CDA")
    dist = "".join(f'<distance from="P" to="{t}" val="{math.dist(pts["P"], pts[t])!r}" stdev="1"/>' for t in "AB")
    points = "".join(f'<point id="{k}" x="{v[1]}" y="{v[0]}" fix="xy"/>' for k, v in pts.items() if k != "P")
    xml = (f'<gama-local xmlns="http://www.gnu.org/software/gama/gama-local"><network><points-observations>'
           f'{points}<point id="P" x="603" y="397" adj="xy"/>\n<obs from="P">{set1}</obs>\n'
           f'<obs from="P">{set2}</obs>\n<obs>{dist}</obs></points-observations></network></gama-local>')
    f = tmp_path / "sets.xml"
    f.write_text(xml)
    net = read_gama_xml(f)
    assert [o.direction_set for o in net.observations if o.kind == "direction"] == [0, 0, 1, 1, 1]
    res = solve(krumm_problem(net))
    assert res.problem.parameter_sets["orientations"].ids == ["P", "P (set 2)"]
    np.testing.assert_allclose(res.values["points"][net.ids.index("P")], pts["P"], atol=1e-8)
    o = np.mod(res.values["orientations"][:, 0], 2 * math.pi)
    np.testing.assert_allclose(o, [o1, o2], atol=1e-10)
    back = tmp_path / "back.xml"
    back.write_text(gama_xml_text(net))
    again = read_gama_xml(back)
    assert [o.direction_set for o in again.observations] == [o.direction_set for o in net.observations]
    assert gama_xml_text(again).count('<obs from="P">') == 2


def test_sixty_seconds_reads_as_the_next_minute(tmp_path):
    # GNU Gama's own inputs write rounded values such as 187-33-60.00.
    from sapgo.io.gama_xml import read_gama_xml
    base = ('<gama-local xmlns="http://www.gnu.org/software/gama/gama-local"><network><points-observations>'
            '<point id="A" x="0" y="0" fix="xy"/><point id="B" x="100" y="0" adj="xy"/>'
            '<point id="C" x="0" y="100" fix="xy"/>'
            '<obs><angle from="A" bs="C" fs="B" val="{}" stdev="10"/><distance from="A" to="B" val="100" stdev="1"/>'
            '</obs></points-observations></network></gama-local>')
    a, b = tmp_path / "a.xml", tmp_path / "b.xml"
    a.write_text(base.format("89-59-60.00"))
    b.write_text(base.format("90-00-00"))
    va = [o.value for o in read_gama_xml(a).observations if o.kind == "angle"]
    vb = [o.value for o in read_gama_xml(b).observations if o.kind == "angle"]
    assert va == pytest.approx(vb, abs=1e-15)
    a.write_text(base.format("89-59-60.01"))
    with pytest.raises(Exception, match="seconds at most 60"):
        read_gama_xml(a)


# -- resection and distance intersection on reading -------------------------------------

# True positions (east, north) for exact observations; A–D known, P unknown.
_RES = {"A": (0.0, 0.0), "B": (800.0, 100.0), "C": (300.0, 900.0), "D": (-400.0, 600.0), "P": (250.0, 350.0)}


def _res_bearing(a: str, b: str, pos: dict = _RES) -> float:
    return math.atan2(pos[b][0] - pos[a][0], pos[b][1] - pos[a][1])


def _res_network(obs: str, given: bool = False, pos: dict = _RES) -> bytes:
    pts = "\n".join(f'<point id="{k}" x="{n!r}" y="{e!r}" fix="xy"/>' for k, (e, n) in pos.items() if k != "P")
    e, n = pos["P"]
    pts += f'\n<point id="P" {f"x={chr(34)}{n!r}{chr(34)} y={chr(34)}{e!r}{chr(34)} " if given else ""}adj="xy"/>'
    return _approx_network(pts + "\n" + obs)


def _res_set(targets: str, o: float, pos: dict = _RES) -> str:
    return ('<obs from="P">' + "".join(f'<direction to="{t}" val="{_gon(_res_bearing("P", t, pos) - o)!r}"/>'
                                       for t in targets) + "</obs>")


def _res_adjusts_as_given(obs: str, pos: dict = _RES) -> None:
    net = parse_gama_xml(_res_network(obs, pos=pos), "res.xml")
    i = net.ids.index("P")
    np.testing.assert_allclose(net.coordinates[i, :2], pos["P"], atol=1e-6)
    res = solve(krumm_problem(net))
    given = solve(krumm_problem(parse_gama_xml(_res_network(obs, True, pos), "res.xml")))
    assert res.converged and given.converged
    np.testing.assert_allclose(res.values["points"], given.values["points"], atol=1e-6)
    np.testing.assert_allclose(res.values["points"][i], pos["P"], atol=1e-6)


@pytest.mark.parametrize("targets", ["ABC", "ABCD", "DBAC"])
@pytest.mark.parametrize("o", [0.0, 1.234, -2.9])
def test_resection_recovers_the_station(targets: str, o: float) -> None:
    # a station with a direction set to 3 or 4 known points, any orientation
    _res_adjusts_as_given(_res_set(targets, o))


def test_resection_from_chained_angles() -> None:
    a = lambda b, f: _gon(_res_bearing("P", f) - _res_bearing("P", b))  # noqa: E731
    _res_adjusts_as_given(f'<obs from="P"><angle bs="A" fs="B" val="{a("A", "B")!r}"/>'
                          f'<angle bs="B" fs="C" val="{a("B", "C")!r}"/></obs>')


def test_resection_skips_the_danger_circle() -> None:
    # P on the circle through A, B, C: undetermined; D off it rescues the set
    ring = {k: (500 * math.sin(t), 500 * math.cos(t)) for k, t in zip("ABCP", (0.1, 1.9, 4.0, 5.3))}
    ring["D"] = (-1200.0, 300.0)
    assert gx._resection([ring[t] for t in "ABC"], [_res_bearing("P", t, ring) for t in "ABC"]) is None
    near = dict(ring, P=(ring["P"][0] * 1.001, ring["P"][1] * 1.001))
    assert gx._resection([near[t] for t in "ABC"], [_res_bearing("P", t, near) for t in "ABC"]) is None
    with pytest.raises(InputError) as e:
        parse_gama_xml(_res_network(_res_set("ABC", 0.7, ring), pos=ring), "res.xml")
    assert "\n" not in str(e.value) and "no approximate x, y" in str(e.value) and "resections" in str(e.value)
    _res_adjusts_as_given(_res_set("ABCD", 0.7, ring), ring)


def _res_dist(targets: str) -> str:
    return "".join(f'<obs><distance from="P" to="{t}" val="{math.dist(_RES["P"], _RES[t])!r}"/></obs>'
                   for t in targets)


def test_distance_intersection_resolved_by_a_third_distance() -> None:
    _res_adjusts_as_given(_res_dist("ABC"))


def test_distance_intersection_resolved_by_a_direction() -> None:
    # a bearing from C (its set oriented on D) to P; no distance C-P
    ray = (f'<obs from="C"><direction to="D" val="0"/>'
           f'<direction to="P" val="{_gon(_res_bearing("C", "P") - _res_bearing("C", "D"))!r}"/></obs>')
    _res_adjusts_as_given(_res_dist("AB") + ray)
    # or the angle between two known targets of P's own set
    _res_adjusts_as_given(_res_dist("AB") + _res_set("CD", 0.4))


def test_distance_intersection_unresolved_stays_refused() -> None:
    with pytest.raises(InputError, match="no approximate x, y .*distance intersections") as e:
        parse_gama_xml(_res_network(_res_dist("AB")), "res.xml")
    assert "\n" not in str(e.value)
    assert gx._circle_intersections((0.0, 0.0), 100.0, (300.0, 0.0), 100.0) is None   # circles apart
