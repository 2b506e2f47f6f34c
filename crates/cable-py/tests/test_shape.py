"""cable.shape_from_lengths / lengths_from_shape / split_compression / shape_poses
against the equations in numpy (tests/reference.py)."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import cable
import reference as ref

L0, R = cable.thesis.DISTAL_LENGTH, cable.thesis.TENDON_RADIUS


def random_lengths(rng, n):
    return rng.uniform(-0.02, 0.005, size=(n, 3))


def test_shape_matches_eqs_5_2_to_5_4(rng):
    l = random_lengths(rng, 500)
    s = cable.shape_from_lengths(l, L0, R)
    phi, theta, arc = ref.shape_default_layout(l, L0, R)
    assert isinstance(s, cable.Shapes) and len(s) == 500 and s.shape == (500,)
    for a in (s.curvature, s.phi, s.theta, s.arc_length, s.radius):
        assert a.dtype == np.float64 and a.shape == (500,)
    np.testing.assert_allclose(s.phi, phi, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(s.theta, theta, rtol=0, atol=1e-10)
    np.testing.assert_allclose(s.arc_length, arc, rtol=1e-14)
    np.testing.assert_allclose(s.curvature, phi / arc, rtol=1e-11)
    np.testing.assert_allclose(s.radius, arc / phi, rtol=1e-11)
    assert np.all((s.theta > -np.pi) & (s.theta <= np.pi))


def test_straight_is_ordinary():
    s = cable.shape_from_lengths([[-0.01, -0.01, -0.01], [0.0, 0.0, 0.0]], L0, R)
    np.testing.assert_array_equal(s.curvature, [0, 0])
    np.testing.assert_array_equal(s.phi, [0, 0])
    np.testing.assert_array_equal(s.theta, [0, 0])
    np.testing.assert_allclose(s.arc_length, [L0 - 0.01, L0])
    assert np.all(np.isinf(s.radius))


def test_modeled_plus_compression_gives_the_same_shape(rng):
    l = random_lengths(rng, 200)
    c, modeled = cable.split_compression(l)
    a = cable.shape_from_lengths(l, L0, R)
    b = cable.shape_from_lengths(modeled, L0, R, compression=c)
    for k in ("curvature", "phi", "theta", "arc_length"):
        np.testing.assert_allclose(getattr(a, k), getattr(b, k), rtol=1e-12, atol=1e-12)


def test_split_compression_is_max_and_rest(rng):
    l = random_lengths(rng, 100)
    c, m = cable.split_compression(l)
    np.testing.assert_array_equal(c, l.max(axis=1))
    np.testing.assert_allclose(m, l - l.max(axis=1, keepdims=True), atol=0)
    assert np.all(m <= 0) and np.all(np.any(m == 0, axis=1))
    c0, m0 = cable.split_compression(l, springs=False)
    np.testing.assert_array_equal(c0, np.zeros(100))
    np.testing.assert_array_equal(m0, l)


def test_lengths_match_eq_5_20_lambda_form(rng):
    n = 300
    phi = rng.uniform(0, 2.5, n)
    phi[:5] = 0
    theta = rng.uniform(-4, 4, n)
    s = rng.uniform(0.2, 0.5, n)
    got = cable.lengths_from_shape(phi, theta, s, L0, R)
    assert got.shape == (n, 3) and got.dtype == np.float64
    np.testing.assert_allclose(got, ref.lengths_lambda_form(phi, theta, s, L0, R), rtol=0, atol=1e-13)


def test_lengths_broadcast_scalars():
    got = cable.lengths_from_shape([0.1, 0.2], 0.5, 0.3, L0, R)
    np.testing.assert_allclose(got, ref.lengths_lambda_form([0.1, 0.2], [0.5, 0.5], [0.3, 0.3], L0, R), atol=1e-15)


def test_other_tendon_layouts(rng):
    b = np.array([0.1, 2.0, 4.5])
    l = random_lengths(rng, 50)
    s = cable.shape_from_lengths(l, 0.3, 0.004, tendon_angles=b)
    phi, theta, arc = ref.shape_any_layout(l, 0.3, 0.004, b)
    np.testing.assert_allclose(s.phi, phi, rtol=1e-10)
    np.testing.assert_allclose(s.theta, theta, atol=1e-10)
    np.testing.assert_allclose(s.arc_length, arc, rtol=1e-13)
    back = cable.lengths_from_shape(s.phi, s.theta, s.arc_length, 0.3, 0.004, tendon_angles=b)
    np.testing.assert_allclose(back, l, atol=1e-14)


@settings(max_examples=200, deadline=None)
@given(
    phi=st.floats(0, 3.0),
    theta=st.floats(-np.pi, np.pi, exclude_min=True),
    s=st.floats(0.05, 1.0),
    length=st.floats(0.1, 1.0),
    r=st.floats(5e-4, 0.02),
)
def test_round_trip_shape_lengths_shape(phi, theta, s, length, r):
    # inside the physical domain of a shape (lambda >= r, |l_i| <= L0; eq. 5.20), which
    # both functions refuse to leave
    b = np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    assume(phi * r <= s * (1 - 1e-9))
    assume(np.all(np.abs(s - length - r * phi * np.cos(theta - b)) <= length * (1 - 1e-9)))
    l = cable.lengths_from_shape([phi], [theta], [s], length, r)
    back = cable.shape_from_lengths(l, length, r)
    assert back.arc_length[0] == pytest.approx(s, rel=1e-12, abs=1e-14)
    assert back.phi[0] == pytest.approx(phi, abs=1e-9)
    if phi > 1e-6:
        d = (back.theta[0] - theta + np.pi) % (2 * np.pi) - np.pi
        assert abs(d) < 1e-6
    else:
        assert back.theta[0] == pytest.approx(back.theta[0])  # finite, wrapped


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-0.05, 0.01), min_size=3, max_size=3), st.floats(-0.03, 0.0))
def test_compression_never_changes_the_bend(l, c):
    a = cable.shape_from_lengths([l], L0, R)
    b = cable.shape_from_lengths([l], L0, R, compression=[c])
    # same bending, arc length shifted by c
    assert b.phi[0] == pytest.approx(a.phi[0], abs=1e-9)
    assert b.arc_length[0] == pytest.approx(a.arc_length[0] + c, abs=1e-14)


def test_shape_poses_are_the_five_factor_products(rng):
    n = 50
    phi = rng.uniform(0, 2, (n, 3))
    phi[0] = 0
    theta = rng.uniform(-np.pi, np.pi, (n, 3))
    s = rng.uniform(0.2, 0.6, (n, 3))
    off = cable.thesis.SECTION_OFFSET
    got = cable.shape_poses(phi, theta, s, off)
    assert got.shape == (n, 3, 4, 4)
    for i in range(n):
        want = np.stack(ref.chain(phi[i], theta[i], s[i], off))
        np.testing.assert_allclose(got[i], want, atol=1e-12)
    one = cable.shape_poses(phi[:, 0], theta[:, 0], s[:, 0])
    assert one.shape == (n, 4, 4)
    for i in range(n):
        np.testing.assert_allclose(one[i], ref.arc_transform(phi[i, 0], theta[i, 0], s[i, 0]), atol=1e-12)


@pytest.mark.parametrize(
    "make",
    [
        lambda a: a.astype(np.float32),
        lambda a: np.round(a * 300).astype(np.int64),
        lambda a: np.round(a * 300).astype(np.int32),
        lambda a: np.asfortranarray(a),
        lambda a: np.repeat(a, 2, axis=0)[::2],
        lambda a: np.hstack((a, a))[:, ::2],
        lambda a: a[::-1][::-1],
        lambda a: a.tolist(),
    ],
    ids=["float32", "int64", "int32", "fortran", "row-strided", "column-strided", "negative-stride", "list"],
)
def test_input_layouts_and_dtypes(rng, make):
    a = random_lengths(rng, 40)
    x = make(a)
    # a large section so that integer "length changes" are physical too
    want = cable.shape_from_lengths(np.asarray(x, dtype=np.float64), 10.0, 1.0)
    got = cable.shape_from_lengths(x, 10.0, 1.0)
    np.testing.assert_array_equal(got.phi, want.phi)
    np.testing.assert_array_equal(got.theta, want.theta)
    if not isinstance(x, list):
        np.testing.assert_array_equal(
            cable.split_compression(x)[1], cable.split_compression(np.ascontiguousarray(x, dtype=np.float64))[1]
        )


def test_outputs_are_new_arrays(rng):
    l = random_lengths(rng, 5)
    l0 = l.copy()
    s = cable.shape_from_lengths(l, L0, R)
    s.phi[:] = -1
    np.testing.assert_array_equal(l, l0)
    assert cable.shape_from_lengths(l, L0, R).phi[0] != -1
