"""jaxtalk.morph against the NumPy reference; fig. 2 properties; the §6.1 correction warp."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import morph as ref_morph
from reference import warp as ref_warp

from jaxtalk import morph, synthetic, warp


@pytest.fixture
def pair(rng):
    h, w = 28, 36
    p0 = np.array([[10.0, 10.0], [25.0, 9.0], [18.0, 18.0], [12.0, 22.0], [26.0, 21.0]])
    p1 = p0 + rng.normal(0, 2.0, p0.shape)
    anchors = np.asarray(warp.border_anchors(h, w, per_side=3), np.float64)
    return rng.random((h, w, 3)), rng.random((h, w, 3)), p0, p1, anchors


@pytest.mark.parametrize("t", [0.0, 0.3, 0.5, 1.0])
def test_morph_matches_reference(pair, t):
    i0, i1, p0, p1, a = pair
    got = np.asarray(morph.morph(i0, i1, p0, p1, t, anchors=a, grid=1))
    np.testing.assert_allclose(got, ref_morph(i0, i1, p0, p1, t, a), atol=1e-9)


def test_morph_matches_reference_on_coarse_grid(pair):
    i0, i1, p0, p1, a = pair
    got = np.asarray(morph.morph(i0, i1, p0, p1, 0.4, anchors=a, grid=4, patch=None))
    np.testing.assert_allclose(got, ref_morph(i0, i1, p0, p1, 0.4, a, stride=4), atol=1e-9)


def test_morph_float32_within_one_level(pair):
    i0, i1, p0, p1, a = pair
    f = np.float32
    got = np.asarray(
        morph.morph(i0.astype(f), i1.astype(f), p0.astype(f), p1.astype(f), 0.6, anchors=a.astype(f))
    )
    assert got.dtype == np.float32
    assert np.abs(got - ref_morph(i0, i1, p0, p1, 0.6, a)).max() <= 1 / 255


def test_morph_endpoints_are_the_images(pair):
    i0, i1, p0, p1, a = pair
    np.testing.assert_allclose(np.asarray(morph.morph(i0, i1, p0, p1, 0.0, anchors=a)), i0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(morph.morph(i0, i1, p0, p1, 1.0, anchors=a)), i1, atol=1e-9)


def test_morph_to_shape_is_two_warps_blended(pair):
    i0, i1, p0, p1, a = pair
    target = 0.5 * (p0 + p1) + np.array([0.5, -0.7])
    got = np.asarray(morph.morph_to_shape(i0, i1, p0, p1, target, 0.25, anchors=a, grid=1))
    ref = 0.75 * ref_warp(i0, p0, target, a) + 0.25 * ref_warp(i1, p1, target, a)
    np.testing.assert_allclose(got, ref, atol=1e-9)


def test_correction_warp_is_a_warp_from_linear_to_target(pair):
    i0, _, p0, p1, a = pair
    got = np.asarray(morph.correction_warp(i0, p0, p1, anchors=a, grid=1))
    np.testing.assert_allclose(got, ref_warp(i0, p0, p1, a), atol=1e-9)


def test_cross_dissolve_is_linear(pair):
    i0, i1, *_ = pair
    np.testing.assert_allclose(np.asarray(morph.cross_dissolve(i0, i1, 0.3)), 0.7 * i0 + 0.3 * i1, atol=1e-12)


def test_morph_beats_cross_dissolve_on_a_face():
    """Fig. 2e vs 2f: halfway between closed and open, the morph's mouth is one mouth, not two."""
    p0, p1 = synthetic.face_points(128), synthetic.face_points(128, opening=1.0)
    i0, i1 = synthetic.draw_face(p0, 128), synthetic.draw_face(p1, 128)
    a = synthetic.face_anchors(128)
    half = synthetic.draw_face(0.5 * (p0 + p1), 128)
    m = np.asarray(morph.morph(i0, i1, p0, p1, 0.5, anchors=a))
    c = np.asarray(morph.cross_dissolve(i0, i1, 0.5))
    (x0, y0), (x1, y1) = p1[:18].min(0).astype(int) - 2, p1[:18].max(0).astype(int) + 3
    mouth = (slice(y0, y1), slice(x0, x1))
    assert np.abs(m - half)[mouth].mean() < 0.65 * np.abs(c - half)[mouth].mean()


def test_morph_gradient_in_t_matches_finite_difference(pair):
    i0, i1, p0, p1, a = pair

    def f(t):
        return jnp.sum(morph.morph(i0, i1, p0, p1, t, anchors=a, grid=4, patch=None))

    t, eps = 0.37, 1e-6
    fd = (f(t + eps) - f(t - eps)) / (2 * eps)
    np.testing.assert_allclose(float(jax.grad(f)(t)), float(fd), rtol=1e-5)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda i0, i1, p0, p1: morph.morph(i0, i1, p0, p1, 1.5), r"t: expected a value in \[0, 1\]"),
        (lambda i0, i1, p0, p1: morph.morph(i0, i1, p0, p1, -0.1), r"t: expected a value in \[0, 1\]"),
        (
            lambda i0, i1, p0, p1: morph.morph(i0, i1[:-1], p0, p1, 0.5),
            "image1: expected the shape of image0",
        ),
        (lambda i0, i1, p0, p1: morph.morph(i0, i1, p0, p1[:-1], 0.5), "points1: expected 5 points"),
        (lambda i0, i1, p0, p1: morph.cross_dissolve(i0, i1, 2.0), r"t: expected a value in \[0, 1\]"),
        (
            lambda i0, i1, p0, p1: morph.morph_to_shape(i0, i1, p0, p1, p0[:3], 0.5),
            "target_points: expected 5",
        ),
        (
            lambda i0, i1, p0, p1: morph.morph_to_shape(i0, i1, p0, p1, p0, np.nan),
            r"weight: expected a value",
        ),
    ],
)
def test_bad_input(pair, call, match):
    i0, i1, p0, p1, _ = pair
    with pytest.raises(ValueError, match=match):
        call(i0, i1, p0, p1)
