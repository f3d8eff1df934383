"""Frame conversions round-trip; gravity and Earth-rate values; attitude conventions."""
import numpy as np
import pytest

from fgnav import earth
from fgnav.transform import R_nb_to_euler, axes_to_R_bs, euler_jacobian_body, euler_to_R_nb, exp_so3, log_so3, wrap_deg


def test_geodetic_ecef_round_trip():
    rng = np.random.default_rng(1)
    lat = rng.uniform(-89, 89, 200)
    lon = rng.uniform(-180, 180, 200)
    h = rng.uniform(-100, 20000, 200)
    p = earth.geodetic_to_ecef(lat, lon, h)
    lat2, lon2, h2 = earth.ecef_to_geodetic(p)
    assert np.allclose(lat2, lat, atol=1e-9) and np.allclose(wrap_deg(lon2 - lon), 0, atol=1e-9)
    assert np.allclose(h2, h, atol=1e-5)


def test_working_frame_round_trip_far_from_origin():
    f = earth.LocalFrame(55.7, 37.5, 150.0)
    lat, lon, h = np.array([55.7, 58.0, 50.1]), np.array([37.5, 41.0, 30.0]), np.array([150.0, 3000.0, -20.0])
    p = f.geodetic_to_w(lat, lon, h)
    assert np.allclose(p[0], 0, atol=1e-6)
    lat2, lon2, h2 = f.w_to_geodetic(p)
    assert np.allclose(lat2, lat, atol=1e-10) and np.allclose(lon2, lon, atol=1e-10) and np.allclose(h2, h, atol=1e-6)


def test_R_en_columns_are_enu_unit_vectors():
    R = earth.R_en(30.0, 60.0)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-14) and np.isclose(np.linalg.det(R), 1.0)
    # up is the ellipsoid normal: the derivative of ECEF position with height
    d = earth.geodetic_to_ecef(30.0, 60.0, 1.0) - earth.geodetic_to_ecef(30.0, 60.0, 0.0)
    assert np.allclose(d, R[:, 2], atol=1e-9)
    dn = earth.geodetic_to_ecef(30.0 + 1e-6, 60.0, 0.0) - earth.geodetic_to_ecef(30.0, 60.0, 0.0)
    assert np.allclose(dn / np.linalg.norm(dn), R[:, 1], atol=1e-6)


def test_normal_gravity_reference_values():
    # WGS84 defining values at the equator and pole, and the free-air gradient ~3.086e-6 /s^2 per m
    assert np.isclose(earth.normal_gravity(0.0, 0.0), 9.7803253359, atol=1e-9)
    assert np.isclose(earth.normal_gravity(90.0, 0.0), 9.8321849378, atol=1e-9)
    grad = (earth.normal_gravity(45.0, 0.0) - earth.normal_gravity(45.0, 1000.0)) / 1000.0
    assert 3.07e-6 < grad < 3.09e-6


def test_gravity_in_working_frame_tilts_with_distance():
    f = earth.LocalFrame(55.7, 37.5, 150.0)
    g0 = f.gravity_w(np.zeros(3))
    assert np.allclose(g0[:2], 0, atol=1e-12)
    p = f.geodetic_to_w(55.7, 42.5, 150.0)  # ~300 km east
    g = f.gravity_w(p)
    tilt = np.degrees(np.arccos(-g[2] / np.linalg.norm(g)))
    assert 2.0 < tilt < 3.5  # a fixed tangent plane would be off by this much


def test_earth_rate_in_working_frame_is_constant_and_correct():
    f = earth.LocalFrame(45.0, 10.0, 0.0)
    w = f.omega_ie_w
    assert np.isclose(np.linalg.norm(w), earth.OMEGA_IE_RADPS)
    assert np.allclose(w, earth.earth_rate_n(45.0), atol=1e-18)


@pytest.mark.parametrize("rph", [(0, 0, 0), (10, -20, 30), (-170, 45, 359), (5, 89, 180)])
def test_euler_round_trip(rph):
    R = euler_to_R_nb(*rph)
    r, p, h = R_nb_to_euler(R)
    assert np.allclose(R @ R.T, np.eye(3))
    if abs(rph[1]) < 89:
        assert np.allclose(wrap_deg(np.array([r, p, h]) - np.array(rph)), 0, atol=1e-9)


def test_euler_conventions_are_the_documented_ones():
    fwd = np.array([1.0, 0, 0])
    # heading 90 deg: nose east; pitch up: nose up; roll positive: right side (-y) down
    assert np.allclose(euler_to_R_nb(0, 0, 90) @ fwd, [1, 0, 0], atol=1e-12)
    assert np.allclose(euler_to_R_nb(0, 0, 0) @ fwd, [0, 1, 0], atol=1e-12)
    assert euler_to_R_nb(0, 10, 0)[2] @ fwd > 0
    right = np.array([0, -1.0, 0])
    assert (euler_to_R_nb(10, 0, 0) @ right)[2] < 0


def test_axes_strings():
    assert np.allclose(axes_to_R_bs("FLU"), np.eye(3))
    R = axes_to_R_bs("FRD")
    assert np.allclose(R @ [0, 0, 1], [0, 0, -1]) and np.allclose(R @ [0, 1, 0], [0, -1, 0])
    assert np.allclose(axes_to_R_bs("RFU") @ [1, 0, 0], [0, -1, 0])
    for bad in ("FLD", "FFU", "XYZ", "FL"):
        with pytest.raises(ValueError):
            axes_to_R_bs(bad)


def test_euler_jacobian_matches_finite_differences():
    R = euler_to_R_nb(3.0, -7.0, 200.0)
    J = euler_jacobian_body(R)
    d = np.array([1e-6, -2e-6, 3e-6])
    e0 = np.array(R_nb_to_euler(R))
    e1 = np.array(R_nb_to_euler(R @ exp_so3(d)))
    # first order: the remainder is O(|d|^2) ~ 1e-11 rad
    assert np.allclose(np.radians(wrap_deg(e1 - e0)), J @ d, rtol=1e-4, atol=1e-10)
    assert np.allclose(log_so3(exp_so3(d)), d)
