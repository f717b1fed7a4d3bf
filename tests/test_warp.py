"""jaxtalk.warp against the NumPy reference, scipy and scikit-image; gradients, vmap, jit, errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import RBF as RefRBF
from reference import bicubic as ref_bicubic
from reference import bilinear as ref_bilinear
from reference import radii as ref_radii
from reference import sampling_map as ref_map
from reference import warp as ref_warp

from jaxtalk import synthetic, warp
from jaxtalk.warp import _programs


def spread_points(rng, n, lo=4.0, hi=40.0, min_gap=3.0):
    """n points in [lo, hi]² at least `min_gap` apart."""
    pts = []
    for _ in range(100_000):
        if len(pts) == n:
            break
        p = rng.uniform(lo, hi, 2)
        if all(np.hypot(*(p - q)) >= min_gap for q in pts):
            pts.append(p)
    assert len(pts) == n, "test setup: cannot place that many points"
    return np.array(pts)


def small_case(rng, n=6, h=30, w=44):
    src = spread_points(rng, n, 4.0, min(h, w) - 4.0, 3.5)
    dst = src + rng.normal(0, 2.0, src.shape)
    anchors = np.asarray(warp.border_anchors(h, w, per_side=3), np.float64)
    image = rng.random((h, w, 3))
    return image, src, dst, anchors


# ---------------------------------------------------------------- interpolation


@pytest.mark.parametrize("kernel", ["imq", "gaussian", "tps"])
def test_fit_reproduces_control_points_float32(rng, kernel):
    src = spread_points(rng, 22, 20, 230, 8).astype(np.float32)
    dst = (src + rng.normal(0, 6, src.shape)).astype(np.float32)
    rbf = warp.fit_rbf(src, dst, kernel=kernel)
    err = np.abs(np.asarray(warp.evaluate(rbf, src)) - dst).max()
    # TPS systems are far worse conditioned than IMQ ones; float32 keeps ~1e-3 px for them.
    assert err <= (1e-4 if kernel != "tps" else 2e-3), err


def test_radii_follow_eq3(rng):
    c = spread_points(rng, 15)
    np.testing.assert_allclose(np.asarray(warp.nearest_radii(jnp.asarray(c))), ref_radii(c), rtol=1e-12)


@pytest.mark.parametrize("kernel", ["imq", "gaussian", "tps"])
@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-10), (np.float32, 1e-5)])
def test_interpolant_matches_numpy_reference(rng, kernel, dtype, rtol):
    c = spread_points(rng, 12, 0, 60, 4)
    v = c + rng.normal(0, 3, c.shape)
    q = rng.uniform(-10, 70, (200, 2))
    rbf = warp.fit_rbf(c.astype(dtype), v.astype(dtype), kernel=kernel)
    got = np.asarray(warp.evaluate(rbf, q.astype(dtype)), np.float64)
    ref = RefRBF(c, v, kernel, polynomial="affine" if kernel == "tps" else "identity")(q)
    # compare displacements relative to their size: the field is what the RBF interpolates
    disp_ref = ref - q
    scale = np.abs(disp_ref).max()
    tol = rtol if kernel != "tps" or dtype == np.float64 else 2e-4
    assert np.abs((got - q) - disp_ref).max() <= tol * scale


def test_polynomial_none_fits_values_directly(rng):
    c = spread_points(rng, 8, 0, 30, 3)
    v = rng.normal(size=(8, 3))
    rbf = warp.fit_rbf(c, v, polynomial="none")
    np.testing.assert_allclose(np.asarray(warp.evaluate(rbf, c)), v, atol=1e-10)
    ref = RefRBF(c, v, "imq", polynomial="none")
    q = rng.uniform(0, 30, (50, 2))
    np.testing.assert_allclose(np.asarray(warp.evaluate(rbf, q)), ref(q), rtol=1e-10, atol=1e-12)


def test_imq_equals_scipy_rbfinterpolator_with_constant_radius(rng):
    scipy_interp = pytest.importorskip("scipy.interpolate")
    c = spread_points(rng, 20, 0, 100, 5)
    dst = c + rng.normal(0, 4, c.shape)
    r = 7.5
    rbf = warp.fit_rbf(c, dst, kernel="imq", radii=r)
    peer = scipy_interp.RBFInterpolator(c, dst - c, kernel="inverse_multiquadric", epsilon=1 / r, degree=-1)
    q = rng.uniform(-20, 120, (500, 2))
    np.testing.assert_allclose(np.asarray(warp.evaluate(rbf, q)), q + peer(q), rtol=0, atol=1e-8)


def test_gaussian_equals_scipy_gaussian_kernel(rng):
    scipy_interp = pytest.importorskip("scipy.interpolate")
    c = spread_points(rng, 15, 0, 50, 5)
    dst = c + rng.normal(0, 2, c.shape)
    r = 9.0
    rbf = warp.fit_rbf(c, dst, kernel="gaussian", radii=r)
    peer = scipy_interp.RBFInterpolator(c, dst - c, kernel="gaussian", epsilon=1 / r, degree=-1)
    q = rng.uniform(-10, 60, (300, 2))
    np.testing.assert_allclose(np.asarray(warp.evaluate(rbf, q)), q + peer(q), rtol=0, atol=1e-8)


def test_tps_equals_skimage_thin_plate_spline(rng):
    transform = pytest.importorskip("skimage.transform")
    c = spread_points(rng, 15, 0, 100, 6)
    dst = c + rng.normal(0, 4, c.shape)
    rbf = warp.fit_rbf(c, dst, kernel="tps")
    peer = transform.ThinPlateSplineTransform.from_estimate(c, dst)
    q = rng.uniform(-10, 110, (400, 2))
    # scikit-image solves its system in float32 (and adds 1e-8 inside the log): ~1e-4 px agreement
    np.testing.assert_allclose(np.asarray(warp.evaluate(rbf, q)), peer(q), rtol=0, atol=2e-3)


@settings(max_examples=25, deadline=None)
@given(st.integers(3, 30), st.integers(0, 2**31 - 1))
def test_property_control_points_reproduced(n, seed):
    rng = np.random.default_rng(seed)
    c = spread_points(rng, n, 0, 200, 2.0)
    v = c + rng.normal(0, 5, c.shape)
    rbf = warp.fit_rbf(c, v)
    assert np.abs(np.asarray(warp.evaluate(rbf, c)) - v).max() < 1e-8


# ---------------------------------------------------------------- maps and sampling


@pytest.mark.parametrize("kernel", ["imq", "tps"])
# at stride 4 no border anchor is within three cells of another; at stride 5, six are (their
# kernels are then exact in the patch too)
@pytest.mark.parametrize("stride, patch", [(1, None), (4, None), (5, None), (4, (14, 18)), (5, (14, 18))])
def test_sampling_map_matches_reference(rng, kernel, stride, patch):
    _, src, dst, anchors = small_case(rng)
    got = np.asarray(
        warp.sampling_map((30, 44), src, dst, anchors=anchors, kernel=kernel, grid=stride, patch=patch)
    )
    ref = ref_map(src, dst, anchors, 30, 44, kernel, stride, patch)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)


def test_sampling_map_float32_relative(rng):
    _, src, dst, anchors = small_case(rng)
    got = np.asarray(
        warp.sampling_map(
            (30, 44),
            src.astype(np.float32),
            dst.astype(np.float32),
            anchors=anchors.astype(np.float32),
            grid=1,
        ),
        np.float64,
    )
    ref = ref_map(src, dst, anchors, 30, 44)
    pix = np.stack(np.meshgrid(np.arange(44), np.arange(30)), -1)
    # relative to the displacement field (what is interpolated), plus float32 rounding of coordinates
    assert np.abs(got - ref).max() <= 1e-5 * np.abs(ref - pix).max() + 4e-6 * 44


def test_bilinear_matches_reference_including_border(rng):
    image = rng.random((9, 12, 2))
    coords = rng.uniform(-3, 15, (7, 5, 2))
    coords[0, 0] = (11.0, 8.0)  # the last pixel exactly
    got = np.asarray(warp.sample_bilinear(jnp.asarray(image), jnp.asarray(coords)))
    np.testing.assert_allclose(got, ref_bilinear(image, coords), atol=1e-12)


def test_warp_image_matches_reference(rng):
    image, src, dst, anchors = small_case(rng)
    got = np.asarray(warp.warp_image(image, src, dst, anchors=anchors, grid=1))
    np.testing.assert_allclose(got, ref_warp(image, src, dst, anchors), atol=1e-9)
    got32 = np.asarray(
        warp.warp_image(
            image.astype(np.float32),
            src.astype(np.float32),
            dst.astype(np.float32),
            anchors=anchors.astype(np.float32),
            grid=1,
        )
    )
    assert got32.dtype == np.float32
    assert np.abs(got32 - ref_warp(image, src, dst, anchors)).max() <= 1 / 255


def test_identity_warp_returns_image(rng):
    image, src, _, anchors = small_case(rng)
    out = np.asarray(warp.warp_image(image, src, src, anchors=anchors))
    np.testing.assert_allclose(out, image, atol=1e-9)


def test_warp_moves_content_to_dst():
    """A bright dot at src ends at dst: the direction convention of the whole engine."""
    image = np.zeros((64, 64, 1))
    image[20, 30] = 1.0  # (x, y) = (30, 20)
    src = np.array([[30.0, 20.0], [10.0, 50.0], [50.0, 50.0]])
    dst = np.array([[34.0, 26.0], [10.0, 50.0], [50.0, 50.0]])
    out = np.asarray(warp.warp_image(image, src, dst, grid=1))
    y, x = np.unravel_index(np.argmax(out[..., 0]), out.shape[:2])
    assert (x, y) == (34, 26)


# ---------------------------------------------------------------- coarse grid accuracy


FACE_CASES = [(0.0, 1.0, 0.0), (1.0, 0.0, -0.5), (0.3, 1.0, 0.5), (0.5, 0.2, -1.0)]


def face_error(size, opening0, opening1, spread, grid, patch="auto"):
    a = synthetic.face_anchors(size)
    p0 = synthetic.face_points(size, opening=opening0)
    p1 = synthetic.face_points(size, opening=opening1, spread=spread)
    dense = np.asarray(warp.sampling_map((size, size), p0, p1, anchors=a, grid=1))
    coarse = np.asarray(warp.sampling_map((size, size), p0, p1, anchors=a, grid=grid, patch=patch))
    return float(np.abs(coarse - dense).max())


@pytest.mark.parametrize("case", FACE_CASES)
def test_default_coarse_grid_within_half_pixel_on_faces(case, record_property):
    errors = {g: face_error(256, *case, grid=g) for g in (4, 8, 16)}
    record_property("max_error_px", errors)
    assert face_error(256, *case, grid="auto") < 0.5
    assert errors[4] <= errors[16] + 1e-9


def test_paper_plain_coarse_grid_is_worse_than_patched():
    """Why the default has a dense patch: the plain grid is off by pixels between the lips."""
    plain = face_error(256, 1.0, 0.0, -0.5, grid=8, patch=None)
    patched = face_error(256, 1.0, 0.0, -0.5, grid=8)
    assert plain > 2.0 > 0.5 > patched


@pytest.mark.slow
@pytest.mark.parametrize("size", [128, 512])
def test_default_coarse_grid_within_half_pixel_other_sizes(size):
    for case in FACE_CASES:
        assert face_error(size, *case, grid="auto") < 0.5


def map_of(src, dst, anchors, shape, options):
    """The backward map through the two programs, with options given directly."""
    parts = warp.map_fields(src, dst, anchors, None, shape=shape, options=options)
    return warp.maps_from_fields(parts, shape=shape, options=options)[0]


def window_face_error(size, opening0, opening1, spread):
    """Max map error of the static-window split (exact sharp kernels, coarse rest) against dense."""
    a = synthetic.face_anchors(size)
    p0 = synthetic.face_points(size, opening=opening0)
    p1 = synthetic.face_points(size, opening=opening1, spread=spread)
    stride = warp.auto_grid(size, size)
    win = warp.region_for((size, size), stride, p1[None], anchors=a)
    dense = np.asarray(warp.sampling_map((size, size), p0, p1, anchors=a, grid=1))
    args = (jnp.asarray(p0, jnp.float32), jnp.asarray(p1, jnp.float32), jnp.asarray(a, jnp.float32))
    windowed = np.asarray(map_of(*args, (size, size), warp.WarpOptions("imq", stride, win)))
    return float(np.abs(windowed - dense).max()), win


@pytest.mark.parametrize("case", FACE_CASES)
def test_static_window_within_half_pixel_on_faces(case):
    error, win = window_face_error(256, *case)
    assert error < 0.5
    # only the lips' sharp kernels (and anchors right beside them) are evaluated exactly
    assert 18 <= len(win.exact) < 22 + len(synthetic.face_anchors(256))
    assert win.origin[0] % 8 == 0 and win.origin[1] % 8 == 0


def test_static_window_split_is_exact_for_all_centres_exact():
    """With every centre in `exact` and the window the whole image, the split is the dense map."""
    size = 64
    a = synthetic.face_anchors(size)
    p0, p1 = synthetic.face_points(size, opening=0.2), synthetic.face_points(size, opening=0.9)
    n = len(p0) + len(a)
    win = warp.Region(size, size, tuple(range(n)), (0, 0))
    args = (jnp.asarray(p0, jnp.float32), jnp.asarray(p1, jnp.float32), jnp.asarray(a, jnp.float32))
    windowed = np.asarray(map_of(*args, (size, size), warp.WarpOptions("imq", 4, win)))
    dense = np.asarray(warp.sampling_map((size, size), p0, p1, anchors=a, grid=1))
    np.testing.assert_allclose(windowed, dense, atol=2e-3)


def test_region_for_marks_close_points_sharp_and_wide_ones_smooth():
    pts = np.array([[[10.0, 50.0], [12.0, 50.0], [60.0, 90.0], [100.0, 10.0]]])
    win = warp.region_for((128, 128), 8, pts)
    row, col = win.origin
    assert win.exact == (0, 1)  # the two points 2 px apart; the others are ≥ 3 cells from all
    assert row <= 50 - 24 and row + win.rows >= 50 + 24 and col == 0
    assert warp.region_for((128, 128), 1, pts) is None


def test_bicubic_sampling_equals_the_reference_and_reproduces_quadratics(rng):
    image = rng.random((9, 11, 2))
    coords = rng.uniform(-2, 13, (6, 7, 2))
    got = np.asarray(warp.sample_bicubic(jnp.asarray(image), jnp.asarray(coords)))
    np.testing.assert_allclose(got, ref_bicubic(image, coords), atol=1e-12)
    # away from the border the a = −½ kernel is exact on quadratics
    yy, xx = np.mgrid[0:12, 0:12].astype(np.float64)
    quad = (0.3 * xx**2 - 0.2 * xx * yy + yy + 2.0)[..., None]
    inner = rng.uniform(2, 9, (5, 5, 2))
    np.testing.assert_allclose(
        np.asarray(warp.sample_bicubic(jnp.asarray(quad), jnp.asarray(inner)))[..., 0],
        0.3 * inner[..., 0] ** 2 - 0.2 * inner[..., 0] * inner[..., 1] + inner[..., 1] + 2.0,
        atol=1e-10,
    )


def test_uint8_images_sample_like_float_ones(rng):
    img = rng.integers(0, 256, (20, 30, 3)).astype(np.uint8)
    coords = rng.uniform(-2, 32, (7, 9, 2)).astype(np.float32)
    as_int = np.asarray(warp.sample_bilinear(jnp.asarray(img), jnp.asarray(coords)))
    as_float = np.asarray(warp.sample_bilinear(jnp.asarray(img / 255.0, jnp.float32), jnp.asarray(coords)))
    assert as_int.dtype == np.float32
    np.testing.assert_allclose(as_int / 255.0, as_float, atol=1e-5)


# ---------------------------------------------------------------- transformations


def test_gradients_match_finite_differences(rng):
    image, src, dst, anchors = small_case(rng, n=5, h=20, w=24)
    weights = rng.normal(size=image.shape)

    def loss(img, s, d):
        out = _programs.sample(img, map_of(s, d, jnp.asarray(anchors), (20, 24), warp.WarpOptions("imq", 4)))
        return jnp.sum(out * weights)

    g_img, g_src, g_dst = jax.grad(loss, argnums=(0, 1, 2))(
        jnp.asarray(image), jnp.asarray(src), jnp.asarray(dst)
    )
    eps = 1e-6
    for arr, grad, which in ((src, g_src, 1), (dst, g_dst, 2)):
        for i, k in [(0, 0), (2, 1), (4, 0)]:
            plus, minus = arr.copy(), arr.copy()
            plus[i, k] += eps
            minus[i, k] -= eps
            args_p = [image, src, dst]
            args_m = [image, src, dst]
            args_p[which], args_m[which] = plus, minus
            fd = (loss(*map(jnp.asarray, args_p)) - loss(*map(jnp.asarray, args_m))) / (2 * eps)
            np.testing.assert_allclose(float(grad[i, k]), float(fd), rtol=1e-5, atol=1e-8)
    for y, x, ch in [(3, 4, 0), (10, 12, 2), (19, 23, 1)]:
        plus, minus = image.copy(), image.copy()
        plus[y, x, ch] += eps
        minus[y, x, ch] -= eps
        fd = (loss(jnp.asarray(plus), src, dst) - loss(jnp.asarray(minus), src, dst)) / (2 * eps)
        np.testing.assert_allclose(float(g_img[y, x, ch]), float(fd), rtol=1e-6, atol=1e-9)


def test_fit_weights_forward_and_reverse_derivatives_agree(rng):
    # the solve's derivative comes from `custom_linear_solve` (a, then aᵀ), not from the loop
    centres = spread_points(rng, 7, 0.0, 10.0, 1.0)
    values = rng.normal(size=(7, 2))

    def weights(c):
        return warp.fit_rbf(c, jnp.asarray(values), polynomial="affine").weights

    forward = np.asarray(jax.jacfwd(weights)(jnp.asarray(centres)))
    reverse = np.asarray(jax.jacrev(weights)(jnp.asarray(centres)))
    np.testing.assert_allclose(forward, reverse, rtol=1e-9, atol=1e-9)
    eps = 1e-6
    plus, minus = centres.copy(), centres.copy()
    plus[3, 1] += eps
    minus[3, 1] -= eps
    fd = (np.asarray(weights(jnp.asarray(plus))) - np.asarray(weights(jnp.asarray(minus)))) / (2 * eps)
    np.testing.assert_allclose(forward[:, :, 3, 1], fd, rtol=1e-5, atol=1e-7)


def test_public_warp_is_differentiable_under_grad(rng):
    image, src, dst, anchors = small_case(rng, n=4, h=16, w=16)
    g = jax.grad(lambda d: jnp.sum(warp.warp_image(image, src, d, anchors=anchors, grid=4)))(jnp.asarray(dst))
    assert np.all(np.isfinite(np.asarray(g))) and np.abs(np.asarray(g)).max() > 0


def test_vmap_over_point_sets_equals_loop(rng):
    image, src, dst, anchors = small_case(rng)
    batch = np.stack([dst + rng.normal(0, 1, dst.shape) for _ in range(5)])
    a = jnp.asarray(anchors)

    def one(d):
        return _programs.sample(
            jnp.asarray(image), map_of(jnp.asarray(src), d, a, (30, 44), warp.WarpOptions("imq", 4))
        )

    batched = np.asarray(jax.vmap(one)(jnp.asarray(batch)))
    looped = np.stack(
        [np.asarray(warp.warp_image(image, src, d, anchors=anchors, grid=4, patch=None)) for d in batch]
    )
    np.testing.assert_allclose(batched, looped, atol=1e-12)
    # and the public function itself under vmap
    pub = jax.vmap(lambda d: warp.warp_image(image, src, d, anchors=anchors, grid=4, patch=None))(
        jnp.asarray(batch)
    )
    np.testing.assert_allclose(np.asarray(pub), looped, atol=1e-12)


def test_no_recompilation_for_a_fixed_shape(rng):
    image, src, dst, anchors = small_case(rng)
    programs = (warp.map_fields, warp.maps_from_fields, _programs._sample_one)
    warp.warp_image(image, src, dst, anchors=anchors, grid=4, patch=(16, 16))
    before = [p._cache_size() for p in programs]
    assert min(before) >= 1  # the patched warp runs these programs
    for _ in range(4):
        d = dst + rng.normal(0, 0.5, dst.shape)
        warp.warp_image(rng.random(image.shape), src, d, anchors=anchors, grid=4, patch=(16, 16))
    assert [p._cache_size() for p in programs] == before


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(dst_points=np.array([[1.0, 1.0], [1.0, 1.0], [5.0, 9.0]])), "coincide"),
        (dict(dst_points=np.zeros((2, 2))), "expected 3 points"),
        (dict(src_points=np.array([[np.nan, 1.0], [2.0, 3.0], [4.0, 1.0]])), "src_points: expected finite"),
        (dict(dst_points=np.array([[np.inf, 1.0], [2.0, 3.0], [4.0, 1.0]])), "dst_points: expected finite"),
        (dict(src_points=np.zeros((3, 3))), r"src_points: expected an array of shape \(n, 2\)"),
        (dict(image=np.zeros((8, 8))), r"image: expected an image of shape \(H, W, C\)"),
        (dict(image=np.zeros((1, 8, 3))), "image: expected H ≥ 2"),
        (dict(kernel="cubic"), "kernel: expected one of"),
        (dict(grid=0), "grid: expected a positive integer"),
        (dict(grid=2.5), "grid: expected a positive integer"),
        (dict(radii=-1.0), r"radii: expected finite values > 0, got -1.0 at index \(0,\)"),
        (dict(radii=np.ones(5)), r"radii: expected a scalar or one value per control point, shape \(3,\)"),
        (dict(patch=(100, 4)), "patch: expected 1 ≤ rows"),
        (dict(anchors=np.array([[2.0, 3.0]])), "coincide"),
    ],
)
def test_bad_input_names_the_argument(kwargs, match):
    args = dict(
        image=np.zeros((16, 16, 3)),
        src_points=np.array([[2.0, 3.0], [8.0, 8.0], [12.0, 4.0]]),
        dst_points=np.array([[2.0, 3.0], [9.0, 8.0], [12.0, 5.0]]),
    )
    args.update(kwargs)
    image = args.pop("image")
    src = args.pop("src_points")
    dst = args.pop("dst_points")
    with pytest.raises(ValueError, match=match):
        warp.warp_image(image, src, dst, **args)


def test_fit_rbf_bad_input():
    c = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match="values: expected shape"):
        warp.fit_rbf(c, np.zeros((4, 2)))
    with pytest.raises(ValueError, match="polynomial: 'identity'"):
        warp.fit_rbf(c, np.zeros((3, 3)))
    with pytest.raises(ValueError, match=r"radii: expected a scalar or one value per control point"):
        warp.fit_rbf(c, c, radii=np.ones((3, 1)))
    with pytest.raises(ValueError, match="coincide"):
        warp.fit_rbf(np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="values: expected finite"):
        warp.fit_rbf(c, np.full((3, 2), np.nan))


def test_border_anchors_cover_corners():
    a = np.asarray(warp.border_anchors(10, 20, per_side=3))
    assert a.shape == (8, 2)
    for corner in [(0, 0), (19, 0), (0, 9), (19, 9)]:
        assert any(np.allclose(p, corner) for p in a)


def test_warp_batch_equals_loop_of_warp_image(rng):
    image, src, dst, anchors = small_case(rng)
    batch = np.stack([dst + rng.normal(0, 1, dst.shape) for _ in range(4)])
    looped = np.stack(
        [np.asarray(warp.warp_image(image, src, d, anchors=anchors, grid=4, patch=None)) for d in batch]
    )
    got = np.asarray(warp.warp_batch(image, src, batch, anchors=anchors, grid=4, patch=None))
    np.testing.assert_allclose(got, looped, atol=1e-12)
    # with the patch, one size for the batch; each member then matches warp_image with that size
    size = warp.auto_patch(30, 44, 4, np.array([[0.0, 0.0], np.ptp(batch, axis=1).max(axis=0)]))
    looped = np.stack(
        [np.asarray(warp.warp_image(image, src, d, anchors=anchors, grid=4, patch=size)) for d in batch]
    )
    np.testing.assert_allclose(
        np.asarray(warp.warp_batch(image, src, batch, anchors=anchors, grid=4)), looped, atol=1e-12
    )
    # a batch of images, each warped its own way (here the image and its negative)
    images = np.stack([image, 1 - image, image, 1 - image])
    looped = np.stack(
        [
            np.asarray(warp.warp_image(im, src, d, anchors=anchors, grid=4, patch=size))
            for im, d in zip(images, batch, strict=True)
        ]
    )
    got = np.asarray(warp.warp_batch(images, src, batch, anchors=anchors, grid=4))
    np.testing.assert_allclose(got, looped, atol=1e-12)


def test_warp_batch_under_jit_and_grad(rng):
    """Traced points take the device path of `warp_batch` (no host broadcast, no host checks)."""
    image, src, dst, anchors = small_case(rng)
    batch = np.stack([dst + rng.normal(0, 1, dst.shape) for _ in range(3)])
    for patch in (None, (16, 16)):
        eager = np.asarray(warp.warp_batch(image, src, batch, anchors=anchors, grid=4, patch=patch))
        traced = jax.jit(lambda s, d, p=patch: warp.warp_batch(image, s, d, anchors=anchors, grid=4, patch=p))
        np.testing.assert_allclose(
            np.asarray(traced(jnp.asarray(src), jnp.asarray(batch))), eager, atol=1e-12
        )
    grad = jax.grad(lambda s: jnp.sum(warp.warp_batch(image, s, batch, anchors=anchors, grid=4, patch=None)))
    g = np.asarray(grad(jnp.asarray(src)))
    assert g.shape == src.shape and np.all(np.isfinite(g)) and np.abs(g).max() > 0


def test_warp_batch_bad_input(rng):
    image, src, dst, _ = small_case(rng)
    with pytest.raises(ValueError, match="one batch size"):
        warp.warp_batch(np.stack([image] * 3), src, np.stack([dst] * 2))
    bad = np.stack([dst, dst.copy()])
    bad[1, 1] = bad[1, 0]
    with pytest.raises(ValueError, match=r"dst_points\[1\]: points 0 and 1 coincide"):
        warp.warp_batch(image, src, bad)
    nan = np.stack([dst, dst.copy()])
    nan[0, 2, 1] = np.nan
    with pytest.raises(ValueError, match="dst_points: expected finite"):
        warp.warp_batch(image, src, nan)
    with pytest.raises(ValueError, match=r"images: expected \(B, H, W, C\) images or one"):
        warp.warp_batch(image[..., 0], src, np.stack([dst] * 2))


CONCURRENT_BATCHES = """
import threading
import numpy as np, jax.numpy as jnp
from jaxtalk import warp
rng = np.random.default_rng(0)
image = jnp.asarray(rng.random((64, 64, 3)), jnp.float32)
base = rng.uniform(20, 44, (22, 2))
src = jnp.asarray(np.broadcast_to(base, (16, 22, 2)), jnp.float32)
dst = jnp.asarray(base + rng.normal(0, 1, (16, 22, 2)), jnp.float32)
anchors = warp.border_anchors(64, 64, per_side=8)
alone = np.asarray(warp.warp_batch(image, src, dst, anchors=anchors))
results = {}
def work(k):
    for _ in range(10):
        results[k] = np.asarray(warp.warp_batch(image, src, dst, anchors=anchors))
threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
for t in threads: t.start()
for t in threads: t.join()
assert all(np.array_equal(r, alone) for r in results.values()) and len(results) == 2
print("done")
"""


def test_batches_from_two_threads_at_once_finish(finishes):
    # A vmapped XLA CPU LAPACK solve never finishes here (both threads waiting, every XLA worker
    # idle); the warps' own elimination must not. A fresh process, so a hang is a timeout.
    finishes(CONCURRENT_BATCHES, 120, "two threads running warp_batch at once")


def test_a_warp_options_value_is_the_keywords_resolved():
    """`options=` gives the warps exactly what their kernel, grid and patch keywords mean; both at
    once is refused by name."""
    from jaxtalk import morph

    closed, opened = synthetic.face_points(64), synthetic.face_points(64, opening=1.0)
    anchors = synthetic.face_anchors(64)
    image = synthetic.draw_face(closed, 64)
    options = warp.WarpOptions.resolve((64, 64), kernel="gaussian", grid=4, focus=opened, anchors=anchors)
    by_keywords = warp.warp_image(image, closed, opened, kernel="gaussian", grid=4, anchors=anchors)
    assert np.array_equal(
        warp.warp_image(image, closed, opened, anchors=anchors, options=options), by_keywords
    )
    other = synthetic.draw_face(opened, 64)
    mid = 0.5 * (closed + opened)
    options = warp.WarpOptions.resolve((64, 64), kernel="gaussian", grid=4, focus=mid, anchors=anchors)
    assert np.array_equal(
        morph.morph(image, other, closed, opened, 0.5, anchors=anchors, options=options),
        morph.morph(image, other, closed, opened, 0.5, kernel="gaussian", grid=4, anchors=anchors),
    )
    with pytest.raises(
        ValueError, match="options: give a WarpOptions or the kernel, grid and patch keywords"
    ):
        warp.warp_image(image, closed, opened, grid=4, options=options)
    with pytest.raises(ValueError, match="options: expected a WarpOptions, got dict"):
        warp.sampling_map((64, 64), closed, opened, options={"kernel": "imq"})
