"""jaxtalk.coarticulation against the NumPy reference of eqs. 11–12; properties; gradients; errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import blend as ref_blend
from reference import dominance as ref_dominance
from reference import linear as ref_linear
from reference import step as ref_step

from jaxtalk import coarticulation as co


def utterance(rng, m=12, n_visemes=6, n_pcs=3):
    durations = rng.uniform(0.05, 0.2, m)
    ends = np.cumsum(durations)
    starts = ends - durations
    visemes = rng.integers(0, n_visemes, m)
    targets = rng.normal(size=(n_visemes, n_pcs))
    params = co.DominanceParams(
        alpha=jnp.asarray(rng.uniform(0.5, 2.0, (n_visemes, n_pcs))),
        theta_anticipation=jnp.asarray(rng.uniform(5, 40, (n_visemes, n_pcs))),
        theta_carryover=jnp.asarray(rng.uniform(5, 40, (n_visemes, n_pcs))),
        c=jnp.asarray(rng.uniform(0.7, 1.5, (n_visemes, n_pcs))),
    )
    times = np.linspace(-0.05, ends[-1] + 0.05, 60)
    return visemes, starts, ends, targets, params, times


def ref_args(params):
    return [np.asarray(getattr(params, f)) for f in ("alpha", "theta_anticipation", "theta_carryover", "c")]


def test_dominance_follows_eq11_with_the_written_convention(rng):
    *_, params, _ = utterance(rng)
    a, ta, tc, c = ref_args(params)
    for tau in (-0.13, -0.01, 0.0, 0.02, 0.2):
        got = np.asarray(co.dominance(params, jnp.asarray(2), jnp.asarray(tau)))
        want = [ref_dominance(a[2, p], ta[2, p], tc[2, p], c[2, p], tau) for p in range(3)]
        np.testing.assert_allclose(got, want, rtol=1e-12)
    # before the centre (τ > 0) θ← governs, after it θ→
    fast_before = co.DominanceParams(
        params.alpha, params.theta_anticipation * 10, params.theta_carryover, params.c
    )
    assert np.all(
        co.dominance(fast_before, 2, jnp.asarray(0.05)) < co.dominance(params, 2, jnp.asarray(0.05))
    )
    np.testing.assert_allclose(
        co.dominance(fast_before, 2, jnp.asarray(-0.05)), co.dominance(params, 2, jnp.asarray(-0.05))
    )


@pytest.mark.parametrize("dtype, rtol", [(np.float64, 1e-10), (np.float32, 1e-5)])
def test_blend_matches_reference(rng, dtype, rtol):
    visemes, starts, ends, targets, params, times = utterance(rng)
    seg = co.Segments.create(visemes, starts, ends, dtype=dtype)
    p = jax.tree_util.tree_map(lambda x: x.astype(dtype), params)
    got = np.asarray(co.blend(seg, targets.astype(dtype), p, times.astype(dtype), half_window=32))
    ref = ref_blend(visemes, starts, ends, targets, *ref_args(params), times)
    np.testing.assert_allclose(got, ref, rtol=rtol, atol=rtol * np.abs(ref).max())


def test_window_changes_nothing_at_ordinary_rates(rng):
    """Windowing is exact to ~1e-7 for decays no slower than θ = 15 s⁻¹ with c ≥ 0.8."""
    visemes, starts, ends, targets, _, times = utterance(rng, m=60)
    params = co.DominanceParams(
        alpha=jnp.asarray(rng.uniform(0.5, 2.0, targets.shape)),
        theta_anticipation=jnp.asarray(rng.uniform(15, 60, targets.shape)),
        theta_carryover=jnp.asarray(rng.uniform(15, 60, targets.shape)),
        c=jnp.asarray(rng.uniform(0.8, 1.5, targets.shape)),
    )
    seg = co.Segments.create(visemes, starts, ends)
    full = np.asarray(co.blend(seg, targets, params, times, half_window=64))
    windowed = np.asarray(co.blend(seg, targets, params, times))
    np.testing.assert_allclose(windowed, full, atol=1e-7 * np.abs(full).max())
    ref = ref_blend(visemes, starts, ends, targets, *ref_args(params), times)
    np.testing.assert_allclose(full, ref, rtol=1e-10, atol=1e-12)


def test_padding_changes_nothing(rng):
    visemes, starts, ends, targets, params, times = utterance(rng)
    a = co.blend(co.Segments.create(visemes, starts, ends), targets, params, times)
    b = co.blend(co.Segments.create(visemes, starts, ends, pad_to=40), targets, params, times)
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-12)


def test_weights_sum_to_one(rng):
    visemes, starts, ends, _, params, times = utterance(rng)
    _, w = co.blend_weights(co.Segments.create(visemes, starts, ends, pad_to=20), params, jnp.asarray(times))
    np.testing.assert_allclose(np.asarray(w.sum(axis=1)), 1.0, atol=1e-12)


def test_large_alpha_passes_through_target(rng):
    visemes, starts, ends, targets, params, _ = utterance(rng)
    k = 5
    alpha = np.asarray(params.alpha).copy()
    visemes = visemes.copy()
    visemes[k] = 0
    visemes[visemes == 0] = 1
    visemes[k] = 0
    alpha[0] = 1e12
    strong = co.DominanceParams(
        jnp.asarray(alpha), params.theta_anticipation, params.theta_carryover, params.c
    )
    centre = 0.5 * (starts[k] + ends[k])
    out = np.asarray(co.blend(co.Segments.create(visemes, starts, ends), targets, strong, np.array([centre])))
    np.testing.assert_allclose(out[0], targets[0], atol=1e-9)


def test_huge_theta_gives_a_step_function(rng):
    visemes, starts, ends, targets, _, times = utterance(rng)
    sharp = co.default_params(6, 3, theta=1e6, dtype=jnp.float64)
    seg = co.Segments.create(visemes, starts, ends)
    centres = 0.5 * (starts + ends)
    # away from the midpoints between centres the blend is the nearest centre's target
    mid = 0.5 * (centres[1:] + centres[:-1])
    t = np.array([x for x in times if np.min(np.abs(x - mid)) > 0.005])
    nearest = np.array([targets[visemes[np.argmin(np.abs(centres - x))]] for x in t])
    np.testing.assert_allclose(np.asarray(co.blend(seg, targets, sharp, t)), nearest, atol=1e-9)


def test_far_from_every_segment_is_finite(rng):
    visemes, starts, ends, targets, params, _ = utterance(rng)
    seg = co.Segments.create(visemes, starts, ends)
    out = np.asarray(co.blend(seg, targets, params, np.array([-1000.0, 1e4])))
    assert np.all(np.isfinite(out))  # eq. 12 as written would be 0/0 here
    # with equal parameters and c > 1, far away the nearest segment dominates
    same = co.default_params(6, 3, c=2.0, dtype=jnp.float64)
    out = np.asarray(co.blend(seg, targets, same, np.array([-1000.0, 1e4])))
    np.testing.assert_allclose(out[0], targets[visemes[0]], atol=1e-9)
    np.testing.assert_allclose(out[1], targets[visemes[-1]], atol=1e-9)


def test_ten_minute_utterance_is_finite():
    rng = np.random.default_rng(1)
    m = 6000
    d = rng.uniform(0.06, 0.14, m)
    ends = np.cumsum(d)
    seg = co.Segments.create(rng.integers(0, 41, m), ends - d, ends)
    times = np.arange(0, ends[-1], 1 / 25)
    assert len(times) >= 25 * 590
    out = co.blend(seg, rng.normal(size=(41, 3)), co.default_params(41, 3, dtype=jnp.float64), times)
    assert out.shape == (len(times), 3) and np.all(np.isfinite(np.asarray(out)))


def test_linear_and_step_baselines_match_reference(rng):
    visemes, starts, ends, targets, _, times = utterance(rng)
    seg = co.Segments.create(visemes, starts, ends, pad_to=16)
    np.testing.assert_allclose(
        np.asarray(co.linear(seg, targets, times)),
        ref_linear(visemes, starts, ends, targets, times),
        atol=1e-12,
    )
    np.testing.assert_allclose(
        np.asarray(co.step(seg, targets, times)), ref_step(visemes, starts, ends, targets, times), atol=1e-12
    )


def test_gradients_match_finite_differences(rng):
    visemes, starts, ends, targets, params, times = utterance(rng, m=8)
    seg = co.Segments.create(visemes, starts, ends)
    w = jnp.asarray(rng.normal(size=(len(times), 3)))
    times = jnp.asarray(times)

    def loss(p, tg):
        return jnp.sum(w * co._dominance._blend(seg, tg, p, times, 8))

    gp, gt = jax.grad(loss, argnums=(0, 1))(params, jnp.asarray(targets))
    eps = 1e-6
    for field in ("alpha", "theta_anticipation", "theta_carryover", "c"):
        base = np.asarray(getattr(params, field))
        for idx in [(visemes[0], 0), (visemes[3], 2)]:
            plus, minus = base.copy(), base.copy()
            plus[idx] += eps
            minus[idx] -= eps
            fp = loss(dataclass_replace(params, field, plus), jnp.asarray(targets))
            fm = loss(dataclass_replace(params, field, minus), jnp.asarray(targets))
            fd = (fp - fm) / (2 * eps)
            np.testing.assert_allclose(float(getattr(gp, field)[idx]), float(fd), rtol=1e-5, atol=1e-9)
    idx = (visemes[2], 1)
    plus, minus = targets.copy(), targets.copy()
    plus[idx] += eps
    minus[idx] -= eps
    fd = (loss(params, jnp.asarray(plus)) - loss(params, jnp.asarray(minus))) / (2 * eps)
    np.testing.assert_allclose(float(gt[idx]), float(fd), rtol=1e-6)


def dataclass_replace(params, field, value):
    import dataclasses

    return dataclasses.replace(params, **{field: jnp.asarray(value)})


def test_gradient_finite_at_segment_centre(rng):
    visemes, starts, ends, targets, params, _ = utterance(rng, m=5)
    seg = co.Segments.create(visemes, starts, ends)
    centre = jnp.asarray([0.5 * (starts[2] + ends[2])])
    low_c = co.DominanceParams(
        params.alpha, params.theta_anticipation, params.theta_carryover, params.c * 0.5
    )
    g = jax.grad(lambda p: jnp.sum(co._dominance._blend(seg, jnp.asarray(targets), p, centre, 8)))(low_c)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree_util.tree_leaves(g))


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: co.Segments.create([0, 1], [0.0, 0.1], [0.1, 0.1]), "end: segment 1 ends"),
        (lambda: co.Segments.create([0, 1], [0.0, 0.05], [0.1, 0.2]), "start: segment 1 starts"),
        (lambda: co.Segments.create([], [], []), "at least one segment"),
        (
            lambda: co.Segments.create([0, 7], [0.0, 0.1], [0.1, 0.2], n_visemes=3),
            "viseme: segment 1 has index 7",
        ),
        (lambda: co.Segments.create([0.5], [0.0], [0.1]), "integer viseme indices"),
        (lambda: co.Segments.create([0], [0.0], [np.nan]), "finite times"),
        (lambda: co.Segments.create([0, 1], [0.0, 0.1], [0.1, 0.2], pad_to=1), "pad_to"),
    ],
)
def test_bad_segments(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize(
    "args, kwargs, match",
    [
        ((0, 3), {}, "n_visemes: expected a positive integer, got 0"),
        ((41, 2.5), {}, "n_pcs: expected a positive integer, got 2.5"),
        ((41, 3), dict(theta=0.0), "theta: expected a finite value > 0"),
        ((41, 3), dict(c=float("nan")), "c: expected a finite value > 0"),
    ],
)
def test_default_params_bad_input(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        co.default_params(*args, **kwargs)


def test_bad_params_and_shapes(rng):
    visemes, starts, ends, targets, params, times = utterance(rng)
    seg = co.Segments.create(visemes, starts, ends)
    bad = co.DominanceParams(
        params.alpha.at[0, 0].set(0.0), params.theta_anticipation, params.theta_carryover, params.c
    )
    with pytest.raises(ValueError, match=r"params.alpha: expected finite values > 0"):
        co.blend(seg, targets, bad, times)
    neg = co.DominanceParams(params.alpha, params.theta_anticipation, params.theta_carryover, -params.c)
    with pytest.raises(ValueError, match=r"params.c: expected finite values > 0"):
        co.blend(seg, targets, neg, times)
    with pytest.raises(ValueError, match=r"params.alpha: expected shape"):
        co.blend(seg, targets[:, :2], params, times)
    with pytest.raises(ValueError, match=r"segments\.viseme: indices must lie"):
        co.blend(seg, targets[:2], jax.tree_util.tree_map(lambda x: x[:2], params), times)
    with pytest.raises(ValueError, match="times: expected a 1-D"):
        co.blend(seg, targets, params, times[:, None])
    with pytest.raises(ValueError, match="times: expected finite"):
        co.blend(seg, targets, params, np.array([np.nan]))
    # the window alone (what a fit computes once) checks its times too
    with pytest.raises(ValueError, match="times: expected a 1-D"):
        co.window(seg, times[:, None])
    with pytest.raises(ValueError, match="times: expected finite"):
        co.window(seg, np.array([np.inf]))


def test_window_weights_are_the_blend_weights(rng):
    visemes, starts, ends, targets, params, times = utterance(rng)
    seg = co.Segments.create(visemes, starts, ends)
    index, weights = co.blend_weights(seg, params, jnp.asarray(times))
    win = co.window(seg, times)
    np.testing.assert_array_equal(win.index, index)
    np.testing.assert_allclose(co.window_weights(params, win), weights, rtol=1e-12, atol=1e-15)
    # the blend from them is eq. 12
    blended = jnp.sum(co.window_weights(params, win) * targets[win.viseme], axis=1)
    np.testing.assert_allclose(blended, co.blend(seg, targets, params, times), rtol=1e-10, atol=1e-12)
