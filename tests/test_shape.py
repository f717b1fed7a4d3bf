"""jaxtalk.shape against an eigen-decomposition of the covariance (paper eqs. 4–10)."""

import numpy as np
import pytest
from reference import pca as ref_pca

from jaxtalk import synthetic
from jaxtalk.shape import ShapeModel


def viseme_like_shapes(rng, n=40):
    """Shapes from three underlying factors plus small noise: PCA should find three components."""
    base = [synthetic.face_points(256, opening=o, spread=s) for o, s in rng.uniform([0, -1], [1, 1], (n, 2))]
    shapes = np.stack(base) + rng.normal(0, 0.05, (n, 22, 2))
    return shapes.reshape(n, -1)


def test_matches_covariance_eigendecomposition(rng):
    x = viseme_like_shapes(rng)
    model = ShapeModel.fit(x, variance=0.99)
    mean, comps, vals, total = ref_pca(x, 0.99)
    assert model.n_components == len(vals)
    np.testing.assert_allclose(np.asarray(model.mean), mean, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(model.variances), vals, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(model.components), comps, atol=1e-8)
    np.testing.assert_allclose(float(model.total_variance), total, rtol=1e-10)


def test_keeps_enough_variance_and_no_more(rng):
    x = viseme_like_shapes(rng)
    model = ShapeModel.fit(x, variance=0.99)
    ratio = np.asarray(model.explained_variance_ratio)
    assert ratio.sum() >= 0.99
    assert ratio[:-1].sum() < 0.99
    assert 2 <= model.n_components <= 4


def test_project_reconstruct_round_trip(rng):
    x = viseme_like_shapes(rng)
    model = ShapeModel.fit(x, n_components=model_rank(x))
    b = model.project(x)
    np.testing.assert_allclose(np.asarray(model.reconstruct(b)).reshape(len(x), -1), x, atol=1e-9)
    pts = x.reshape(len(x), 22, 2)
    np.testing.assert_allclose(np.asarray(model.project(pts)), np.asarray(b), atol=1e-12)


def model_rank(x):
    return int(np.linalg.matrix_rank(x - x.mean(0)))


def test_components_orthonormal_and_sign_deterministic(rng):
    x = viseme_like_shapes(rng)
    m1 = ShapeModel.fit(x)
    m2 = ShapeModel.fit(x[rng.permutation(len(x))])
    e = np.asarray(m1.components)
    np.testing.assert_allclose(e @ e.T, np.eye(len(e)), atol=1e-10)
    np.testing.assert_allclose(np.asarray(m2.components), e, atol=1e-8)
    for row in e:
        assert row[np.argmax(np.abs(row))] > 0


def test_float32_close_to_reference(rng):
    x = viseme_like_shapes(rng)
    model = ShapeModel.fit(x.astype(np.float32))
    _, comps, vals, _ = ref_pca(x, 0.99)
    np.testing.assert_allclose(np.asarray(model.variances), vals, rtol=1e-3)
    np.testing.assert_allclose(np.asarray(model.components), comps, atol=1e-3)


@pytest.mark.parametrize(
    "samples, kwargs, match",
    [
        (np.zeros((1, 44)), {}, "s ≥ 2 samples"),
        (np.zeros((5, 43)), {}, r"samples: expected shape \(s, 2n\)"),
        (np.ones((5, 44)), {}, "all shapes are identical"),
        (np.full((5, 44), np.nan), {}, "samples: expected finite"),
        (np.random.default_rng(0).random((5, 44)), {"variance": 1.5}, "variance: expected a fraction"),
        (np.random.default_rng(0).random((5, 44)), {"n_components": 9}, "n_components: expected 1"),
    ],
)
def test_bad_input(samples, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ShapeModel.fit(samples, **kwargs)


def test_project_rejects_wrong_size(rng):
    model = ShapeModel.fit(viseme_like_shapes(rng))
    with pytest.raises(ValueError, match="shapes: expected trailing shape"):
        model.project(np.zeros((3, 10)))
