"""fitting: lip-track datasets, the structured Jacobian, recovery of known parameters, bad input,
the parameter file and the renderer reading it, and the command line."""

import json
import subprocess
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_head import synthetic_head

import fitting
from fitting import model as M
from fitting import solve as S
from jaxtalk import coarticulation, phones, render
from jaxtalk.coarticulation import FittedParams

SAID = ["M", "AA", "IY", "OW", "T", "F"]  # visemes the synthetic sentences use
FPS = 100.0


def true_params(k: int) -> coarticulation.DominanceParams:
    """Known parameters: θ← and θ→ differ per viseme (and PC), α differs, c = 1."""
    n = len(phones.VISEMES)
    alpha = np.ones((n, k))
    ta = np.full((n, k), 30.0)
    tc = np.full((n, k), 30.0)
    for i, p in enumerate(SAID):
        v = phones.VISEME_INDEX[p]
        alpha[v] = [1.0, 2.0, 0.6, 1.5, 1.0, 0.8][i]
        ta[v] = [18.0, 40.0, 25.0, 12.0, 50.0, 30.0][i]
        tc[v] = [35.0, 20.0, 45.0, 28.0, 15.0, 60.0][i]
    return coarticulation.DominanceParams(*(jnp.asarray(a) for a in (alpha, ta, tc, np.ones((n, k)))))


def make_sentences(head, params, rng, n=30, noise=0.0, fps=FPS):
    """Sentences of random phones whose tracks follow the blend of `params`, plus Gaussian noise (px)."""
    model = head.shape_model
    static = S.head_targets(head)
    out = []
    for i in range(n):
        m = rng.integers(6, 10)
        labels = ["SIL", *rng.choice(SAID, m), "SIL"]
        dur = np.concatenate([[0.2], rng.uniform(0.06, 0.2, m), [0.2]])
        end = np.cumsum(dur)
        start = end - dur
        times = np.arange(0, end[-1], 1 / fps)
        vis = np.array([phones.VISEME_INDEX[p] for p in labels])
        seg = coarticulation.Segments.create(vis, start, end)
        pcs = np.asarray(coarticulation.blend(seg, jnp.asarray(static), params, jnp.asarray(times)))
        pts = np.asarray(model.reconstruct(jnp.asarray(pcs)))
        pts = pts + noise * rng.standard_normal(pts.shape)
        out.append(
            fitting.Sentence(f"s{i:03d}", times, pts, np.ones(len(times), bool), tuple(labels), start, end)
        )
    return out


@pytest.fixture(scope="module")
def head():
    return synthetic_head(96)


def plain_residuals(free, problem):
    """`fitting.model.residuals` differentiated by JAX alone, through the blend (no structured
    Jacobian): the reference the structured derivatives are checked against."""
    return jnp.concatenate(
        [M.data_residuals(free, problem), M.penalties(free, problem.priors, problem.weights)]
    )


def test_structured_jacobian_equals_forward_mode(head, rng):
    sentences = make_sentences(head, true_params(head.shape_model.n_components), rng, n=4, noise=0.2, fps=25)
    batch = fitting.make_batch(sentences, head.shape_model)
    static = S.head_targets(head)
    spread = S.spreads(batch)
    for fit_targets in (True, False):
        priors = M.Priors(fit_targets=fit_targets)
        y = jax.tree_util.tree_map(lambda a: 0.2 * jnp.asarray(rng.standard_normal(a.shape)), M.Free.zeros())
        weights = jnp.asarray(M.class_weights(S.seen_visemes(batch)))
        args = M.Problem(
            priors,
            jnp.asarray(static[:, 0]),
            jnp.asarray(spread[0]),
            batch.observed[..., 0],
            batch,
            weights,
        )
        np.testing.assert_allclose(M.residuals(y, args), plain_residuals(y, args), rtol=1e-12, atol=1e-12)
        fast = jax.jacfwd(M.residuals)(y, args)
        slow = jax.jacfwd(plain_residuals)(y, args)
        for a, b in zip(jax.tree_util.tree_leaves(fast), jax.tree_util.tree_leaves(slow), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-10)
        # reverse mode goes through the same rule (transposed)
        g_fast = jax.grad(lambda f, a=args: jnp.sum(M.residuals(f, a) ** 2))(y)
        g_slow = jax.grad(lambda f, a=args: jnp.sum(plain_residuals(f, a) ** 2))(y)
        for a, b in zip(jax.tree_util.tree_leaves(g_fast), jax.tree_util.tree_leaves(g_slow), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)


def _pc_problem(head, rng, n=4, fit_targets=True):
    """One PC's residual arguments on a few synthetic sentences, and a point away from the start."""
    sentences = make_sentences(head, true_params(head.shape_model.n_components), rng, n=n, noise=0.2, fps=25)
    batch = fitting.make_batch(sentences, head.shape_model)
    static, spread = S.head_targets(head), S.spreads(batch)
    priors = M.Priors(fit_targets=fit_targets)
    win = M.windows(batch, priors.half_window)
    weights = jnp.asarray(M.class_weights(S.seen_visemes(batch)))
    args = M.Problem(
        priors, jnp.asarray(static[:, 0]), jnp.asarray(spread[0]), batch.observed[..., 0], win, weights
    )
    y = jax.tree_util.tree_map(lambda a: 0.2 * jnp.asarray(rng.standard_normal(a.shape)), M.Free.zeros())
    return args, y, M.layout(win), sentences


def test_layout_lists_each_sentences_visemes(head, rng):
    args, _, lay, sentences = _pc_problem(head, rng)
    win = args.batch
    n_v = len(phones.VISEMES)
    for i, s in enumerate(sentences):
        said = sorted({phones.VISEME_INDEX[p] for p in s.phones})
        members = np.asarray(lay.members[i])
        assert list(members[members < n_v]) == said
        valid = np.asarray(win.blend.valid[i])
        slot = np.asarray(lay.slot[i])
        np.testing.assert_array_equal(members[slot[valid]], np.asarray(win.blend.viseme[i])[valid])
        assert np.all(slot[~valid] == lay.members.shape[1])


@pytest.mark.parametrize("fit_targets", [True, False])
def test_normal_equations_equal_those_of_the_forward_mode_jacobian(head, rng, fit_targets):
    """JᵀJ and Jᵀr from the per-sentence blocks equal those of `jax.jacfwd` of the plain residuals,
    and `residuals_gathered` has the residuals and the Jacobian of `residuals`."""
    from jax.flatten_util import ravel_pytree

    args, y, lay, _ = _pc_problem(head, rng, fit_targets=fit_targets)
    priors, weights = args.priors, args.weights
    flat, unravel = ravel_pytree(y)
    jac = np.asarray(jax.jacfwd(lambda x: plain_residuals(unravel(x), args))(flat))
    r = np.asarray(plain_residuals(y, args))
    jtj, jtr = M.normal_equations(y, args, lay)
    np.testing.assert_allclose(jtj, jac.T @ jac, rtol=1e-9, atol=1e-9 * np.abs(jac.T @ jac).max())
    np.testing.assert_allclose(jtr, jac.T @ r, rtol=1e-9, atol=1e-9 * np.abs(jac.T @ r).max())
    # the penalties' share computed once, as the solver passes it
    pen = M.penalty_gram(priors, weights)
    again = M.normal_equations(y, args, lay, pen)
    np.testing.assert_allclose(again[0], jtj, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(again[1], jtr, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(M.residuals_gathered(y, args), r, rtol=1e-12, atol=1e-12)
    gathered = jax.jacfwd(lambda x: M.residuals_gathered(unravel(x), args))(flat)
    np.testing.assert_allclose(gathered, jac, rtol=1e-9, atol=1e-10)


def test_structured_descent_takes_the_steps_of_optimistix_levenberg_marquardt(head, rng):
    """The normal equations formed once per accepted point give optimistix's own
    Levenberg–Marquardt iterates (`DampedNewtonDescent`, which rebuilds them at every step)."""
    args, _, lay, _ = _pc_problem(head, rng, n=6)
    outs = {}
    for solver in ("structured", "cholesky", "qr"):
        opts = S.SolverOptions(linear_solver=solver, max_steps=50)
        outs[solver] = S.solve_one(opts, M.Free.zeros(), args, lay)
    value, code, steps, c0, c1 = outs["structured"]
    assert int(code) == 0 and float(c1) < 0.5 * float(c0)
    for other in ("cholesky", "qr"):
        assert int(outs[other][2]) == int(steps)
        np.testing.assert_allclose(float(outs[other][4]), float(c1), rtol=1e-8)
        for a, b in zip(
            jax.tree_util.tree_leaves(outs[other][0]), jax.tree_util.tree_leaves(value), strict=True
        ):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


def test_normal_cholesky_solves_tall_least_squares(rng):
    import lineax as lx

    a, b = rng.standard_normal((300, 7)), rng.standard_normal(300)
    x = lx.linear_solve(lx.MatrixLinearOperator(jnp.asarray(a)), jnp.asarray(b), S.NormalCholesky()).value
    np.testing.assert_allclose(x, np.linalg.lstsq(a, b, rcond=None)[0], rtol=1e-10)
    # pytrees in and out, as optimistix's damped Jacobian [J; √λ I] has
    damp = 0.3

    def fn(y):
        return jnp.asarray(a[:, :4]) @ y["p"] + jnp.asarray(a[:, 4:]) @ y["q"], (damp * y["p"], damp * y["q"])

    struct = {"p": jax.ShapeDtypeStruct((4,), jnp.float64), "q": jax.ShapeDtypeStruct((3,), jnp.float64)}
    op = lx.FunctionLinearOperator(fn, struct)
    rhs = (jnp.asarray(b), (jnp.zeros(4), jnp.zeros(3)))
    y = lx.linear_solve(op, rhs, S.NormalCholesky()).value
    big = np.vstack([a, damp * np.eye(7)])
    want = np.linalg.lstsq(big, np.concatenate([b, np.zeros(7)]), rcond=None)[0]
    np.testing.assert_allclose(np.concatenate([y["p"], y["q"]]), want, rtol=1e-10)
    with pytest.raises(ValueError, match="tall"):
        lx.linear_solve(lx.MatrixLinearOperator(jnp.asarray(a.T)), jnp.asarray(b[:7]), S.NormalCholesky())


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_recovers_known_parameters_from_noisy_tracks(head, rng, precision):
    k = head.shape_model.n_components
    truth = true_params(k)
    noise = 0.05  # px per coordinate
    sentences = make_sentences(head, truth, rng, n=40, noise=noise)
    # start away from the truth: uniform θ = 30, α = 1, c = 1 for every viseme
    priors = M.Priors(fit_targets=False, shrink_viseme=1e-4, shrink_class=1e-4, shrink_global=1e-4)
    # float64: tight tolerances (the max norm: every parameter settled); float32: the defaults
    if precision == "float64":
        options = S.SolverOptions(rtol=1e-7, atol=1e-9, max_steps=200, norm="max", precision=precision)
    else:
        options = S.SolverOptions(precision=precision)
    with warnings.catch_warnings():
        warnings.simplefilter("error", S.FitWarning)
        fit = fitting.fit_coarticulation(sentences, head, priors=priors, options=options)
    assert fit.converged, fit.results
    assert all(r.final_cost < r.initial_cost for r in fit.results)
    # trajectory RMSE at the noise level: the residual per PC coordinate is the noise projected
    batch = fitting.make_batch(sentences, head.shape_model)
    pred = np.asarray(M.predict(fit.params, jnp.asarray(fit.static_targets), batch))
    err = (pred - np.asarray(batch.observed))[np.asarray(batch.mask)]
    rmse = np.sqrt(np.mean(err**2))
    assert rmse == pytest.approx(noise, rel=0.1)
    # identifiable parameters within 10 %: θ←, θ→ and α relative to the silence viseme's, on the
    # first PC (the one the visemes move most); α's overall scale cancels in eq. 12.
    sil = phones.VISEME_INDEX["SIL"]
    for p in SAID:
        v = phones.VISEME_INDEX[p]
        for name in ("theta_anticipation", "theta_carryover"):
            got, want = float(getattr(fit.params, name)[v, 0]), float(getattr(truth, name)[v, 0])
            assert got == pytest.approx(want, rel=0.1), (p, name, got, want)
        ratio = float(fit.params.alpha[v, 0] / fit.params.alpha[sil, 0])
        want = float(truth.alpha[v, 0] / truth.alpha[sil, 0])
        assert ratio == pytest.approx(want, rel=0.1), (p, "alpha", ratio, want)
        assert float(fit.params.c[v, 0]) == pytest.approx(1.0, rel=0.1)
    # a viseme never said takes its class's value: the (geometric) mean of the said members' (T, F
    # are said; D and CH are not: D's class is alveolar with T, CH's class has nobody said)
    said_alveolar = [phones.VISEME_INDEX["T"]]
    d = phones.VISEME_INDEX["D"]
    # (to the tolerance: the shrinkage here is 1e-4 against data terms of order 1, so the class
    # offsets are much less well determined than the rest, and the float32 solve stops sooner)
    tol = 1e-6 if precision == "float64" else 1e-2
    np.testing.assert_allclose(fit.free.u[:, d], np.mean(fit.free.u[:, said_alveolar], axis=1), atol=tol)
    ch = phones.VISEME_INDEX["CH"]
    assert np.all(np.isfinite(fit.free.u[:, ch]))


def test_fitting_targets_beats_static_targets_on_reduced_tracks(head, rng):
    """Tracked speech undershoots: tracks made with targets pulled towards the mean are fitted
    better when the targets are fitted too."""
    k = head.shape_model.n_components
    sentences = make_sentences(head, true_params(k), rng, n=20, noise=0.05, fps=25)
    model = head.shape_model
    mean = np.asarray(model.mean).reshape(-1, 2)
    shrunk = [
        fitting.Sentence(s.name, s.times, mean + 0.7 * (s.points - mean), s.tracked, s.phones, s.start, s.end)
        for s in sentences
    ]
    opts = S.SolverOptions(max_steps=60)
    with_t = fitting.fit_coarticulation(shrunk, head, options=opts)
    without = fitting.fit_coarticulation(shrunk, head, priors=M.Priors(fit_targets=False), options=opts)
    cost = lambda f: sum(r.final_cost for r in f.results)  # noqa: E731
    assert cost(with_t) < 0.5 * cost(without)


def test_divergent_solve_is_reported_and_keeps_good_parameters(head, rng):
    sentences = make_sentences(head, true_params(head.shape_model.n_components), rng, n=3, fps=25)
    opts = S.SolverOptions(solver="gradient-descent", learning_rate=1e6, max_steps=20)
    with pytest.warns(S.FitWarning, match="did not converge"):
        fit = fitting.fit_coarticulation(sentences, head, options=opts)
    assert not fit.converged
    assert all(r.message for r in fit.results if not r.converged)
    for leaf in jax.tree_util.tree_leaves(fit.params):
        assert np.all(np.isfinite(leaf)) and np.all(np.asarray(leaf) > 0)
    assert np.all(np.isfinite(fit.targets))
    assert all(r.final_cost <= r.initial_cost for r in fit.results)


@pytest.mark.parametrize("solver", ["gauss-newton", "bfgs"])
def test_other_solvers_reduce_the_cost(head, rng, solver):
    sentences = make_sentences(head, true_params(head.shape_model.n_components), rng, n=6, noise=0.05, fps=25)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.FitWarning)  # 40 steps is too few for BFGS to converge
        fit = fitting.fit_coarticulation(
            sentences, head, options=S.SolverOptions(solver=solver, max_steps=40)
        )
    assert all(r.final_cost < 0.8 * r.initial_cost for r in fit.results)


def test_unknown_solver_is_an_error(head, rng):
    sentences = make_sentences(head, true_params(head.shape_model.n_components), rng, n=2, fps=25)
    with pytest.raises(ValueError, match="solver: expected one of"):
        fitting.fit_coarticulation(sentences, head, options=S.SolverOptions(solver="adam"))
    with pytest.raises(ValueError, match="precision: expected one of float32, float64, got 'float16'"):
        fitting.fit_coarticulation(sentences, head, options=S.SolverOptions(precision="float16"))


def test_solve_runs_in_its_precision_whatever_x64_says(head, rng, monkeypatch):
    """`solve_pc` hands the jitted solve arrays of its precision, with x64 on (the suite's
    setting) or off, and both precisions reach the same cost on the same problem."""
    sentences = make_sentences(head, true_params(head.shape_model.n_components), rng, n=4, fps=25)
    batch = fitting.make_batch(sentences, head.shape_model)
    static, spread, priors = S.head_targets(head), S.spreads(batch), M.Priors()
    win = M.windows(batch, priors.half_window)
    weights, lay = M.class_weights(S.seen_visemes(batch)), M.layout(win)
    problem = M.Problem(priors, static[:, 0], spread[0], batch.observed[..., 0], win, weights)
    seen = []
    solve = S.solve_one

    def spy(options, *arrays):
        floats = [a.dtype for a in jax.tree_util.tree_leaves(arrays) if jnp.issubdtype(a.dtype, jnp.floating)]
        seen.append((options.precision, set(floats)))
        return solve(options, *arrays)

    monkeypatch.setattr(S, "solve_one", spy)
    costs = {}
    for x64 in (True, False):
        for precision in ("float32", "float64"):
            opts = S.SolverOptions(precision=precision)
            with jax.enable_x64(x64):
                value, code, _, c0, c1 = S.solve_pc(opts, M.Free.zeros(np.float32), problem, lay)
            assert code == 0 and value.u.dtype == np.float64 and c1 < c0
            assert seen[-1] == (precision, {jnp.dtype(precision)})
            costs.setdefault(precision, c1)
            assert c1 == costs[precision]  # the same program either way
    assert costs["float32"] == pytest.approx(costs["float64"], rel=1e-4)


# ------------------------------------------------------------------------------------------- data


def write_track(path, sentence, **override):
    fields = dict(points=sentence.points.astype(np.float32), times=sentence.times, tracked=sentence.tracked,
                  phones=np.array(sentence.phones), phone_start=sentence.start, phone_end=sentence.end)  # fmt: skip
    fields.update(override)
    fields = {k: v for k, v in fields.items() if v is not None}
    np.savez(path, **fields)


@pytest.fixture
def one_sentence(head, rng):
    return make_sentences(head, true_params(head.shape_model.n_components), rng, n=1, fps=25)[0]


@pytest.mark.parametrize(
    "override, match",
    [
        (dict(points=np.zeros((10, 20, 2))), "tracks have 20 points per frame, the head has 22"),
        (dict(phones=None), "missing phones"),
        (dict(times=None), "missing times"),
        (dict(points=np.zeros((10, 22))), r"points must have shape \(frames, n_points, 2\)"),
    ],
)
def test_bad_track_files_name_the_file(tmp_path, one_sentence, override, match):
    path = tmp_path / "bad.npz"
    write_track(path, one_sentence, **override)
    with pytest.raises(ValueError, match=match) as err:
        fitting.read_track(path, n_points=22)
    assert "bad.npz" in str(err.value)


def test_unknown_phone_is_named(tmp_path, one_sentence):
    labels = np.array(one_sentence.phones)
    labels[2] = "QX"
    write_track(tmp_path / "s.npz", one_sentence, phones=labels)
    with pytest.raises(ValueError, match=r"s\.npz: phone 2 is 'QX', which the head does not know"):
        fitting.read_track(tmp_path / "s.npz")


def test_corrupt_track_file(tmp_path):
    (tmp_path / "c.npz").write_bytes(b"not a zip")
    # plain bytes: numpy would take them for a pickle and suggest allow_pickle=True
    with pytest.raises(
        ValueError, match=r"c\.npz: not a lip-track file \(not an \.npz file: no zip archive\)$"
    ):
        fitting.read_track(tmp_path / "c.npz")
    with pytest.raises(ValueError, match=r"c\.npz: not a track folder \(a file, not a folder\)"):
        fitting.load_tracks(tmp_path / "c.npz")


def test_unusable_sentences_are_left_out_with_a_warning(tmp_path, one_sentence):
    s = one_sentence
    write_track(tmp_path / "good.npz", s)
    write_track(tmp_path / "nan.npz", s, points=np.full_like(s.points, np.nan))
    write_track(tmp_path / "short.npz", s, points=s.points[:1], times=s.times[:1], tracked=s.tracked[:1])
    with pytest.warns(fitting.TrackWarning) as record:
        got = fitting.load_tracks(tmp_path, n_points=22)
    assert [g.name for g in got] == ["good"]
    text = " ".join(str(w.message) for w in record)
    assert "nan.npz: no tracked frame" in text and "short.npz" in text and "shorter than one phone" in text
    (tmp_path / "good.npz").unlink()
    with (
        pytest.warns(fitting.TrackWarning),
        pytest.raises(ValueError, match="none of its 2 sentences is usable"),
    ):
        fitting.load_tracks(tmp_path)


def test_lost_frames_are_masked_not_invented(head, one_sentence):
    s = one_sentence
    pts = s.points.copy()
    pts[3:6] = np.nan
    lost = fitting.Sentence(s.name, s.times, pts, np.isfinite(pts).all(axis=(1, 2)), s.phones, s.start, s.end)
    batch = fitting.make_batch([lost], head.shape_model)
    assert not np.asarray(batch.mask)[0, 3:6].any() and np.asarray(batch.mask)[0, :3].all()
    assert np.all(np.isfinite(np.asarray(batch.observed)))


def test_split_is_by_sentence_and_reproducible(head, rng):
    sentences = make_sentences(head, true_params(head.shape_model.n_components), rng, n=10, fps=25)
    a_train, a_test = fitting.split(sentences, 0.3, seed=1)
    _, b_test = fitting.split(sentences, 0.3, seed=1)
    assert [s.name for s in a_test] == [s.name for s in b_test] and len(a_test) == 3
    assert not {s.name for s in a_train} & {s.name for s in a_test}


# ------------------------------------------------------------------------------ the parameter file


def test_parameter_file_round_trip_and_renderer_use(tmp_path, head, rng):
    k = head.shape_model.n_components
    model = head.shape_model
    truth = true_params(k)
    targets = S.head_targets(head) * 0.9
    FittedParams(truth, model.mean, model.components, head.size, targets, {"head": head.name}).save(
        tmp_path / "p.npz"
    )
    back = FittedParams.load(tmp_path / "p.npz")
    np.testing.assert_allclose(back.params.theta_carryover, truth.theta_carryover)
    np.testing.assert_allclose(back.targets, targets)
    assert back.info == {"head": head.name}
    # the renderer's plan changes with the parameters it is given
    utt = fitting_utterance()
    uniform = render.plan(utt, head, params="uniform")
    fitted = render.plan(utt, head, params=tmp_path / "p.npz")
    assert np.abs(uniform.targets - fitted.targets).max() > 0.1
    # a head with another shape model refuses them
    other = synthetic_head(96)
    other = type(other)(
        other.name, other.images, {p: v[::-1].copy() for p, v in other.points.items()}, other.anchors
    )
    with pytest.raises(ValueError, match="fitted for another shape model"):
        render.plan(utt, other, params=tmp_path / "p.npz")
    # and a scaled head rescales the targets
    small = head.resized(48)
    _, t48 = back.for_shape_model(small.shape_model, small.size)
    np.testing.assert_allclose(t48, targets * 0.5)


def fitting_utterance():
    from jaxtalk.speech import Interval, Utterance

    labels = ["SIL", "M", "AA", "IY", "SIL"]
    edges = [0.0, 0.2, 0.3, 0.5, 0.6, 0.8]
    phones_ = tuple(Interval(p, a, b) for p, a, b in zip(labels, edges[:-1], edges[1:], strict=True))
    return Utterance(phones=phones_, audio=np.zeros(12800, np.float32), sample_rate=16000)


@pytest.mark.parametrize(
    "damage, match",
    [
        (lambda d: d.pop("alpha"), "missing alpha"),
        (lambda d: d.update(c=-d["c"]), "c has values that are not finite and > 0"),
        (lambda d: d.update(visemes=d["visemes"][:-1]), "rows are for visemes"),
    ],
)
def test_bad_parameter_files(tmp_path, head, damage, match):
    model = head.shape_model
    FittedParams(true_params(model.n_components), model.mean, model.components, head.size).save(
        tmp_path / "p.npz"
    )
    data = dict(np.load(tmp_path / "p.npz"))
    damage(data)
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(ValueError, match=match):
        FittedParams.load(tmp_path / "bad.npz")


def test_default_head_ships_fitted_parameters():
    from jaxtalk.head import load_default

    head = load_default()
    assert head.fitted is not None
    info = head.fitted.info
    assert info["head"] == "grid-s1" and len(info["fitted_on"]) > 100 and len(info["held_out"]) > 20
    assert not set(info["fitted_on"]) & set(info["held_out"])
    params, targets = render.coarticulation_for(head)
    assert targets is not None and targets.shape == (len(phones.VISEMES), head.shape_model.n_components)
    # the fit moved the parameters away from the uniform start
    assert float(jnp.std(jnp.log(params.theta_anticipation))) > 0.05


# ------------------------------------------------------------------------------------ command line


def test_command_line_fits_and_the_renderer_reads_the_result(tmp_path, head, rng):
    from jaxtalk.head import Head, HeadError

    head_dir = tmp_path / "head"
    head.save(head_dir)
    # a parameter file left from an earlier build of the head (another shape model): the head is
    # refused as it is, but refitting it must not need the stale file
    other = synthetic_head(96)
    other = type(other)(
        other.name, other.images, {p: v[::-1].copy() for p, v in other.points.items()}, other.anchors
    )
    om = other.shape_model
    FittedParams(true_params(om.n_components), om.mean, om.components, other.size, S.head_targets(other),
                 {}).save(head_dir / "coarticulation.npz")  # fmt: skip
    with pytest.raises(HeadError, match="fitted for another shape model"):
        Head.load(head_dir)
    assert Head.load(head_dir, fitted=False).fitted is None
    tracks = tmp_path / "tracks"
    tracks.mkdir()
    for s in make_sentences(head, true_params(head.shape_model.n_components), rng, n=8, noise=0.1, fps=25):
        write_track(tracks / f"{s.name}.npz", s)
    out = tmp_path / "params.npz"
    cmd = [sys.executable, "-m", "fitting", "--tracks", str(tracks), "--head", str(head_dir), "--out", str(out),
           "--max-steps", "30", "--plots", str(tmp_path / "plots"), "--report", str(tmp_path / "r.json")]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    assert "| fitted |" in res.stdout and "| linear |" in res.stdout
    report = json.loads((tmp_path / "r.json").read_text())
    assert len(report["held_out"]) == 2 and len(report["fitted_on"]) == 6
    assert (tmp_path / "plots" / "dominance.png").stat().st_size > 10_000
    assert (tmp_path / "plots" / "sentence.png").stat().st_size > 10_000
    back = FittedParams.load(out)
    assert back.info["held_out"] == report["held_out"]
    # with the phone-context correction of configs/fit.toml, and its rows in the table
    assert "| fitted, context, articulation restored |" in res.stdout
    assert back.context is not None and back.info["context"]["reach"] == 6
    assert back.context.table.shape == (13, len(phones.VISEMES), head.shape_model.n_components)
    # and the triphone units of [units], with theirs
    assert "| fitted, context, units, articulation restored |" in res.stdout
    assert back.units is not None and back.info["units"]["weight"] == 0.5
    assert back.units.means.shape[1:] == (9, head.shape_model.n_components) and back.units.counts.min() >= 1
    # the file works with the renderer's --params
    render.plan(fitting_utterance(), head, params=out)
    # refuses to overwrite, and names bad input in one line
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "exists already" in again.stderr
    bad = subprocess.run(
        [*cmd[:4], str(tmp_path / "nowhere"), *cmd[5:], "--force"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "not a track folder" in bad.stderr and "Traceback" not in bad.stderr
    # a failed fit leaves its outputs as they were, with no temporary file beside them
    before = sorted(p.name for p in tmp_path.iterdir())
    bad = subprocess.run([*cmd[:4], str(tmp_path / "nowhere"), *cmd[5:], "--plots", str(tmp_path / "new" / "p"),
                          "--force"], capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and sorted(p.name for p in tmp_path.iterdir()) == before
    bad = subprocess.run(
        [*cmd[:8], str(tmp_path / "nodir" / "p.npz"), *cmd[9:]], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--out" in bad.stderr and "nodir does not exist" in bad.stderr
