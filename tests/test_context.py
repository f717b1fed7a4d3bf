"""The phone-context correction of the blend: against a plain reference, fitted back from tracks
made with a known one, in the parameter file, and in the renderer's plan (speech only)."""

import types

import jax.numpy as jnp
import numpy as np
import pytest
import reference
from test_fitting import fitting_utterance, make_sentences, true_params
from test_head import synthetic_head

import fitting
from fitting import context as C
from fitting import solve as S
from jaxtalk import coarticulation, phones, render
from jaxtalk.coarticulation import Context, FittedParams

N_VIS = len(phones.VISEMES)


@pytest.fixture(scope="module")
def head():
    return synthetic_head(96)


def random_context(rng, k, reach=2, step=0.05, scale=1.0) -> Context:
    offsets = np.arange(-reach, reach + 1) * step
    return Context(
        offsets,
        scale * rng.normal(size=(len(offsets), N_VIS, k)),
        0.1 * rng.normal(size=(k, k)),
        scale * rng.normal(size=k),
    )


def test_viseme_at_takes_the_phone_holding_each_time():
    vis = np.array([phones.VISEME_INDEX[p] for p in ("SIL", "M", "AA", "SIL")])
    starts, ends = np.array([0.0, 0.2, 0.3, 0.5]), np.array([0.2, 0.3, 0.5, 0.7])
    got = coarticulation.viseme_at(np.array([-0.1, 0.0, 0.2, 0.299, 0.3, 0.69, 0.7, 2.0]), starts, ends, vis)
    want = ["SIL", "SIL", "M", "M", "AA", "SIL", "SIL", "SIL"]
    assert [phones.VISEMES[v] for v in got] == want
    assert coarticulation.viseme_at(np.zeros(3), [], [], []).tolist() == [phones.VISEME_INDEX["SIL"]] * 3


def test_correction_equals_the_plain_reference(rng):
    k = 3
    ctx = random_context(rng, k)
    labels = ["SIL", "B", "AA", "T", "IY", "SIL"]
    edges = np.array([0.0, 0.15, 0.22, 0.4, 0.47, 0.62, 0.9])
    vis = np.array([phones.VISEME_INDEX[p] for p in labels])
    times = np.arange(-0.1, 1.0, 0.02)
    pcs = rng.normal(size=(len(times), k))
    names = [phones.VISEMES[v] for v in vis]
    want = reference.context_correction(ctx.offsets, ctx.table, ctx.pcs, ctx.bias, pcs, times, names,
                                        edges[:-1], edges[1:], phones.VISEME_INDEX)  # fmt: skip
    track = coarticulation.PhoneTrack.create(zip(labels, edges[:-1], edges[1:], strict=True))
    assert np.array_equal(track.visemes, vis)
    got = ctx.correction(pcs, times, track)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # a head twice the size: the viseme terms and the bias scale, the blend's term is the blend's
    got2 = ctx.correction(2 * pcs, times, track, scale=2.0)
    np.testing.assert_allclose(got2, 2 * want, rtol=1e-12, atol=1e-12)
    # weight 0 leaves the blend, weight 1 adds all of it
    w = (times > 0.3).astype(float)
    out = ctx.apply(pcs, times, track, w)
    np.testing.assert_allclose(out, pcs + w[:, None] * want, atol=1e-12)


def test_fit_recovers_a_known_correction(head, rng):
    """Tracks made as the renderer makes them (the blend plus a known correction during speech):
    the ridge fit with no shrinkage predicts them to rounding."""
    model = head.shape_model
    k = model.n_components
    truth = true_params(k)
    static = S.head_targets(head)
    sentences = make_sentences(head, truth, rng, n=30, fps=50)
    known = random_context(rng, k, reach=2, step=0.04, scale=0.3)
    fit = types.SimpleNamespace(params=truth, targets=static)
    _, blend = C.fitted_blend(fit, sentences, head, rest_offset=False)
    moved = C.apply_context(known, sentences, blend)
    tracks = []
    for i, s in enumerate(sentences):
        pts = np.asarray(model.reconstruct(jnp.asarray(moved[i, : len(s.times)])))
        tracks.append(fitting.Sentence(s.name, s.times, pts, s.tracked, s.phones, s.start, s.end))
    options = C.ContextOptions(reach=2, step=0.04, ridge=0.0)
    got = C.fit_context(fit, tracks, head, options=options, rest_offset=False)
    np.testing.assert_allclose(got.offsets, known.offsets)
    batch, _ = C.fitted_blend(fit, tracks, head, rest_offset=False)
    mask = np.asarray(batch.mask)
    again = C.apply_context(got, tracks, blend)
    np.testing.assert_allclose(again[mask], np.asarray(batch.observed)[mask], atol=1e-6)
    assert np.abs(moved - blend)[mask].max() > 0.1  # the correction was not nothing
    # shrinkage pulls every coefficient but the intercept towards none
    shrunk = C.fit_context(fit, tracks, head, options=C.ContextOptions(reach=2, step=0.04, ridge=1e6),
                           rest_offset=False)  # fmt: skip
    assert np.abs(shrunk.table).max() < 0.05 * np.abs(known.table).max()
    assert np.abs(shrunk.pcs).max() < 0.05 * np.abs(known.pcs).max()


def test_context_in_the_parameter_file_and_the_plan(tmp_path, head, rng):
    model = head.shape_model
    k = model.n_components
    ctx = Context(np.array([-0.04, 0.0, 0.04]), np.zeros((3, N_VIS, k)), np.zeros((k, k)), np.full(k, 2.0))
    fp = FittedParams(
        true_params(k), model.mean, model.components, head.size, S.head_targets(head), {}, None, ctx
    )
    fp.save(tmp_path / "p.npz")
    back = FittedParams.load(tmp_path / "p.npz")
    np.testing.assert_allclose(back.context.bias, ctx.bias)
    np.testing.assert_allclose(back.context.offsets, ctx.offsets)
    # the plan adds it during speech and fades it out in the silences: the rest pose is the head's
    utt = fitting_utterance()
    on = render.plan(utt, head, params=tmp_path / "p.npz")
    off = render.plan(utt, head, params=tmp_path / "p.npz", context=False)
    weight = coarticulation.speech_weight(on.times, [(p.label, p.start, p.end) for p in utt.phones])
    delta = np.asarray(model.project(jnp.asarray(on.targets.reshape(len(on.times), -1)))) - np.asarray(
        model.project(jnp.asarray(off.targets.reshape(len(off.times), -1)))
    )
    # up to the final silence, where both ease onto the head's rest (render's `settle`)
    before = on.times < utt.phones[-1].start
    np.testing.assert_allclose(delta[before], np.outer(weight, np.full(k, 2.0))[before], atol=1e-3)
    assert weight[before].min() == 0 and weight.max() == 1
    np.testing.assert_allclose(on.targets[-1], off.targets[-1], atol=1e-4)
    # a file without it plans as the blend alone
    FittedParams(fp.params, model.mean, model.components, head.size, fp.targets, {}).save(tmp_path / "q.npz")
    np.testing.assert_array_equal(render.plan(utt, head, params=tmp_path / "q.npz").targets, off.targets)


@pytest.mark.parametrize(
    "damage, match",
    [
        (lambda d: d.pop("context_bias"), r"p2\.npz: incomplete context correction \(context_bias missing\)"),
        (
            lambda d: d.update(context_table=d["context_table"][:, :5]),
            r"p2\.npz: context_table must be finite",
        ),
        (lambda d: d.update(context_pcs=d["context_pcs"] * np.nan), r"p2\.npz: context_pcs must be finite"),
        (lambda d: d.update(context_offsets=d["context_offsets"] * 100), r"p2\.npz: context_offsets must be"),
    ],
)
def test_bad_context_in_a_parameter_file_names_it(tmp_path, head, rng, damage, match):
    model = head.shape_model
    k = model.n_components
    fp = FittedParams(true_params(k), model.mean, model.components, head.size, None, {}, None,
                      random_context(rng, k))  # fmt: skip
    load_damaged(fp, tmp_path, damage, match)


def load_damaged(fp: FittedParams, tmp_path, damage, match: str) -> None:
    """`fp` saved as p.npz, its arrays changed by `damage` into p2.npz: loading that is a
    `ValueError` matching `match`."""
    fp.save(tmp_path / "p.npz")
    data = dict(np.load(tmp_path / "p.npz"))
    damage(data)
    np.savez(tmp_path / "p2.npz", **data)
    with pytest.raises(ValueError, match=match):
        FittedParams.load(tmp_path / "p2.npz")


@pytest.mark.parametrize(
    "table, match",
    [
        ("[context]\nreach = -1\n", r"context\.reach: expected an integer from 0 to 50"),
        ("[context]\nstep = 0\n", r"context\.step: expected seconds"),
        ("[context]\nwidth = 3\n", r"context: .*width"),
        ("context = 3\n", r"context: expected a table \[context\]"),
    ],
)
def test_bad_context_config_names_the_file(tmp_path, table, match):
    config_refused(tmp_path, table, match)


def config_refused(tmp_path, text: str, match: str) -> None:
    """A fit config of `text` is refused with an error naming the file, then matching `match`."""
    from fitting.__main__ import read_config

    (tmp_path / "fit.toml").write_text(text)
    with pytest.raises(ValueError, match=rf"fit\.toml: {match}"):
        read_config(str(tmp_path / "fit.toml"))
