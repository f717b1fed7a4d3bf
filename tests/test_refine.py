"""Lips refined by analysis-by-synthesis (`jaxtalk.capture.refine`): known shapes recovered on
rendered frames, gradients against finite differences, frames it cannot fit left as they were."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxtalk import features
from jaxtalk.capture import refine
from jaxtalk.head import load_default
from jaxtalk.warp import warp_image

INNER = slice(10, 18)


@pytest.fixture(scope="module")
def head():
    return load_default()


@pytest.fixture(scope="module")
def refiner(head):
    return refine.Refiner(head, reference="nearest", prior=0.2)


@pytest.fixture(scope="module")
def known(head, refiner):
    return make_known(head, refiner)


def make_known(head, refiner):
    """Frames of the head's own samples warped onto known shapes (a move along its shape model),
    and a start off them by a pixel a point, rounded as dlib's are."""
    rng = np.random.default_rng(3)
    model = head.shape_model
    modes = np.asarray(model.components).reshape(model.n_components, -1, 2)
    sd = np.sqrt(np.asarray(model.variances))
    picks, frames, truth = [], [], []
    for i in rng.permutation(len(refiner.images)):
        src = refiner.points[i]
        dst = src + np.tensordot(rng.normal(size=len(sd)) * sd * 0.2, modes, axes=1)
        if refiner.nearest(dst[None])[0] != i:
            continue  # each frame's reference is its own sample
        img = np.asarray(warp_image(refiner.images[i] / 255.0, src, dst, anchors=head.anchors))
        frames.append(np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8))
        truth.append(dst)
        picks.append(i)
        if len(picks) == 6:
            break
    truth = np.asarray(truth, np.float64)
    start = np.round(truth + rng.normal(0, 0.8, truth.shape))
    return np.stack(frames), truth, start, np.array(picks)


def rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a[:, INNER] - b[:, INNER]) ** 2, axis=-1))))


def test_known_shapes_are_recovered_on_rendered_frames(refiner, known):
    frames, truth, start, _ = known
    out = refiner.refine(frames, start)
    assert out.ok.sum() >= 5  # one may not converge within its steps: it keeps its start
    assert rmse(out.points, truth) < 0.6 * rmse(start, truth)
    gap = np.median(np.abs(features.inner_gap(out.points) - features.inner_gap(truth)))
    assert gap < 0.5 * np.median(np.abs(features.inner_gap(start) - features.inner_gap(truth)))
    np.testing.assert_array_equal(out.points[:, 18:], start[:, 18:])  # only the lips move


def test_photometric_gradients_agree_with_finite_differences(refiner, known, head):
    frames, _, start, picks = known
    grid = refiner.grid(start[:1])[0]
    grey = np.asarray(frames[0], np.float64) @ np.array([0.299, 0.587, 0.114]) / 255.0
    from jaxtalk.warp import sample_bilinear

    f = jnp.float64  # finite differences need the precision
    values = sample_bilinear(jnp.asarray(grey[..., None], f), jnp.asarray(grid, f))[:, 0]
    mean, comps, sd, perp = refiner.model
    args = (
        jnp.asarray(start[0], f),
        values,
        jnp.asarray(refiner.images[picks[0]]),
        jnp.asarray(refiner.points[picks[0]], f),
        jnp.asarray(grid, f),
        (jnp.asarray(mean, f), jnp.asarray(comps, f), jnp.asarray(sd, f), jnp.asarray(perp, f)),
        jnp.asarray(head.anchors, f),
        jnp.asarray(1.0, f),
        jnp.asarray(start[0][:18] + 0.5, f),
        jnp.asarray(0.3, f),
    )  # fmt: skip (with a temporal pull)
    theta = jnp.asarray(np.random.default_rng(0).normal(0, 0.3, 38), f)
    jac = jax.jacfwd(refine.residuals)(theta, *args)
    for seed in range(3):
        v = jnp.asarray(np.random.default_rng(seed).normal(size=38), f)
        eps = 1e-4
        fd = (refine.residuals(theta + eps * v, *args) - refine.residuals(theta - eps * v, *args)) / (2 * eps)
        jv = jac @ v
        assert float(jnp.linalg.norm(fd - jv) / jnp.linalg.norm(jv)) < 0.1


@pytest.mark.parametrize("spoil", ["no face", "hand over the mouth", "blurred"])
def test_a_frame_it_cannot_fit_keeps_the_trackers_points_and_is_flagged(refiner, known, spoil):
    from skimage.filters import gaussian

    frames, _, start, _ = known
    frame = frames[0].copy()
    p = start[0]
    if spoil == "no face":
        frame = np.random.default_rng(0).integers(0, 256, frame.shape, dtype=np.uint8)
    elif spoil == "hand over the mouth":
        lo, hi = p[:18].min(axis=0).astype(int) - 6, p[:18].max(axis=0).astype(int) + 6
        frame[lo[1] : hi[1], lo[0] : hi[0]] = (205, 160, 140)
    else:
        frame = np.clip(gaussian(frame / 255.0, sigma=8, channel_axis=-1) * 255, 0, 255).astype(np.uint8)
    out = refiner.refine(np.stack([frame, frames[1]]), np.stack([p, start[1]]))
    assert not out.ok[0] and out.ok[1]
    np.testing.assert_array_equal(out.points[0], p)


def test_the_appearance_model_flags_them_too(head, known):
    """The default reference (a linear appearance model, which gain and bias let fit more) also
    keeps the tracker's points for a frame of noise, a hand over the mouth and a blurred frame."""
    from skimage.filters import gaussian

    frames, _, start, _ = known
    p = start[0]
    lo, hi = p[:18].min(axis=0).astype(int) - 6, p[:18].max(axis=0).astype(int) + 6
    hand = frames[0].copy()
    hand[lo[1] : hi[1], lo[0] : hi[0]] = (205, 160, 140)
    blurred = np.clip(gaussian(frames[0] / 255.0, sigma=8, channel_axis=-1) * 255, 0, 255).astype(np.uint8)
    noise = np.random.default_rng(0).integers(0, 256, frames[0].shape, dtype=np.uint8)
    out = refine.Refiner(head).refine(
        np.stack([noise, hand, blurred, frames[1]]), np.stack([p, p, p, start[1]])
    )
    assert out.ok.tolist() == [False, False, False, True]
    np.testing.assert_array_equal(out.points[:3], np.stack([p, p, p]))


def test_the_temporal_pull_steadies_a_still_mouth(refiner, known):
    """With `temporal`, frames given as one run (`frames`) are solved again, each pulled toward its
    neighbours' first solves: on one still frame tracked six times from starts a pixel off, the
    lips move less from frame to frame; without `frames` it solves once, as without `temporal`."""
    import copy

    frames, truth, _, _ = known
    still = np.repeat(frames[:1], 6, axis=0)
    starts = np.round(truth[:1] + np.random.default_rng(5).normal(0, 0.8, (6, 22, 2)))
    alone = refiner.refine(still, starts)
    pulled = copy.copy(refiner)
    pulled.temporal = 1.0
    run = pulled.refine(still, starts, frames=np.arange(6))

    def jitter(points):
        return float(np.sqrt(np.mean(np.sum(np.diff(points[:, :18], axis=0) ** 2, axis=-1))))

    assert run.ok[1:-1].all() and jitter(run.points[1:-1]) < 0.9 * jitter(alone.points[1:-1])
    np.testing.assert_allclose(pulled.refine(still, starts).points, alone.points, atol=1e-4)
    with pytest.raises(ValueError, match=r"frames: expected \(6,\) frame numbers"):
        pulled.refine(still, starts, frames=np.arange(3))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"prior": -1}, "prior: expected a number at least 0"),
        ({"steps": 0}, "steps: expected a number 1 … 1000"),
        ({"reference": "best"}, "reference: expected one of appearance, nearest"),
        ({"max_cost": "high"}, "max_cost: expected a number"),
        ({"without": tuple(range(10_000))}, "without: leaves 0 of"),
        ({"temporal": -0.5}, "temporal: expected a number at least 0"),
    ],
)
def test_bad_settings_are_named(head, kwargs, match):
    with pytest.raises(ValueError, match=match):
        refine.Refiner(head, **kwargs)


def test_bad_frames_are_named(refiner, known):
    frames, _, start, _ = known
    with pytest.raises(ValueError, match=r"crops: expected \(n, 256, 256, 3\)"):
        refiner.refine(frames[:, :100], start)
    with pytest.raises(ValueError, match="points: expected"):
        refiner.refine(frames, start[:, :5])
    with pytest.raises(ValueError, match="finite points"):
        refiner.refine(frames[:1], np.full((1, 22, 2), np.nan))


def test_congealing_moves_the_samples_points_a_little_and_less_each_round(head):
    """Each round refines every fifth of the references against the rest: the lips move, by less
    in the second round than the first, and never far (nearest references: quick)."""
    small = refine.Refiner(head, reference="nearest", prior=0.2, without=tuple(range(40, 1000)))
    before = small.points.copy()
    first = small.congeal()
    second = small.congeal()
    assert np.all(np.isfinite(first)) and first.max() <= small.max_move
    assert np.median(second) < np.median(first)
    assert not np.array_equal(small.points, before)
    with pytest.raises(ValueError, match="congeal: expected a whole number of rounds"):
        refine.Refiner(head, congeal=-1)
