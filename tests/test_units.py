"""Triphone units: against a plain reference, built back from tracks of known trajectories, left
out sentence by sentence, in the parameter file, and in the renderer's plan (speech only)."""

import types

import jax.numpy as jnp
import numpy as np
import pytest
import reference
from test_context import config_refused, load_damaged
from test_fitting import fitting_utterance, make_sentences, true_params
from test_head import synthetic_head

from fitting import solve as S
from fitting import units as U
from fitting.data import Sentence
from fitting.evaluate import articulation
from jaxtalk import coarticulation, phones, render
from jaxtalk.coarticulation import FittedParams, Units

N_VIS = len(phones.VISEMES)
V = phones.VISEME_INDEX


@pytest.fixture(scope="module")
def head():
    return synthetic_head(96)


def key(*labels):
    return tuple(V[p] for p in labels)


def test_pull_equals_the_plain_reference(rng):
    k, n_pos = 3, 5
    labels = ["SIL", "B", "AA", "T", "IY", "SIL"]
    edges = np.array([0.0, 0.15, 0.22, 0.4, 0.47, 0.62, 0.9])
    keys = np.array([key("SIL", "B", "AA"), key("B", "AA", "T"), key("T", "IY", "SIL"), key("AA", "T", "UW")])
    units = Units(keys, np.array([1.0, 4.0, 2.0, 7.0]), rng.normal(size=(4, n_pos, k)), 0.6, 2.0)
    vis = np.array([V[p] for p in labels])
    times = np.arange(-0.1, 1.0, 0.01)
    want_t, want_s = reference.units_pull(units.keys, units.counts, units.means, units.weight, units.kappa,
                                          times, labels, edges[:-1], edges[1:], V)  # fmt: skip
    track = coarticulation.PhoneTrack.create(zip(labels, edges[:-1], edges[1:], strict=True))
    got_t, got_s = units.pull(times, track)
    np.testing.assert_allclose(got_t, want_t, atol=1e-12)
    np.testing.assert_allclose(got_s, want_s, atol=1e-12)
    # B, AA and IY have units, T's context (AA, T, IY) has none, silence never has
    held = track.viseme_at(times)
    assert np.array_equal(held, coarticulation.viseme_at(times, edges[:-1], edges[1:], vis))
    assert np.all(got_s[held == V["T"]] == 0) and np.all(got_s[held == V["SIL"]] == 0)
    assert np.allclose(got_s[held == V["AA"]], 0.6 * 4 / 6)
    # twice the head: twice the trajectory; the same strength
    np.testing.assert_allclose(units.pull(times, track, scale=2.0)[0], 2 * want_t)
    # weight 1, kappa 0: a frame under a unit becomes the unit's trajectory there
    full = Units(units.keys, units.counts, units.means, 1.0, 0.0)
    pcs = rng.normal(size=(len(times), k))
    out = full.apply(pcs, times, track)
    under = got_s > 0
    np.testing.assert_allclose(out[under], got_t[under], atol=1e-12)
    np.testing.assert_array_equal(out[~under], pcs[~under])


def known_trajectory(context, u):
    """(…, 2) a trajectory that depends only on a phone's context and the fraction u through it."""
    a, b, c = (float(v) for v in context)
    return np.stack([a + 0.1 * b + u * c, b - 2.0 * u + 0.01 * a * c], axis=-1)


def sentences_of(rng, n: int, fps: float = 100.0) -> list[Sentence]:
    """Tracks whose PCs (k = 2) follow `known_trajectory` of each phone, linear within a phone."""
    pool = ["B", "AA", "T", "IY", "M", "UW"]
    out = []
    for i in range(n):
        labels = ["SIL", *rng.choice(pool, size=4), "SIL"]
        widths = np.concatenate([[0.2], rng.uniform(0.08, 0.2, size=4), [0.2]])
        edges = np.concatenate([[0.0], np.cumsum(widths)])
        times = np.arange(0.0, edges[-1], 1.0 / fps)
        vis = [V[p] for p in labels]
        padded = [V["SIL"], *vis, V["SIL"]]
        pcs = np.zeros((len(times), 2))
        for m in range(len(labels)):
            inside = (times >= edges[m]) & (times < edges[m + 1])
            u = (times[inside] - edges[m]) / (edges[m + 1] - edges[m])
            pcs[inside] = known_trajectory(padded[m : m + 3], u)
        out.append(
            Sentence(f"s{i}", times, pcs, np.ones(len(times), bool), tuple(labels), edges[:-1], edges[1:])
        )
    return out


def test_units_recover_known_trajectories_and_leave_a_sentence_out(rng):
    sentences = sentences_of(rng, 12)
    observed = np.zeros((len(sentences), max(len(s.times) for s in sentences), 2))
    for i, s in enumerate(sentences):
        observed[i, : len(s.times)] = s.points
    options = U.UnitOptions(positions=5)
    occ = U.occurrences(sentences, observed, options.positions)
    units = U.units_from(occ, options)
    grid = np.linspace(0.0, 1.0, 5)
    seen = {}
    for s in sentences:
        padded = [V["SIL"], *s.visemes, V["SIL"]]
        for m, label in enumerate(s.phones):
            if label != "SIL":
                seen[tuple(padded[m : m + 3])] = seen.get(tuple(padded[m : m + 3]), 0) + 1
    assert {tuple(k) for k in units.keys.tolist()} == set(seen)
    for row, k in enumerate(units.keys.tolist()):
        assert units.counts[row] == seen[tuple(k)]
        # inside the phone (its ends fall between frames, where the neighbour's track begins) the
        # resampled straight line is the line itself
        np.testing.assert_allclose(units.means[row, 1:-1], known_trajectory(k, grid[1:-1]), atol=1e-9)
    # without sentence 3: the units of the other eleven
    left = U.units_from(occ, options, leave_out=3)
    others = [s for i, s in enumerate(sentences) if i != 3]
    direct = U.units_from(U.occurrences(others, np.delete(observed, 3, axis=0), 5), options)
    np.testing.assert_array_equal(left.keys, direct.keys)
    np.testing.assert_array_equal(left.counts, direct.counts)
    np.testing.assert_allclose(left.means, direct.means, atol=1e-12)
    # an occurrence near a lost frame does not count
    lost = sentences[0]
    tracked = lost.tracked.copy()
    tracked[np.searchsorted(lost.times, lost.start[2])] = False
    damaged = Sentence(lost.name, lost.times, lost.points, tracked, lost.phones, lost.start, lost.end)
    n_before = sum(1 for i, *_ in occ if i == 0)
    n_after = len(U.occurrences([damaged], observed[:1], 5))
    assert n_after < n_before


def test_units_in_the_parameter_file_and_the_plan(tmp_path, head, rng):
    model = head.shape_model
    k = model.n_components
    utt = fitting_utterance()
    labels = [p.label for p in utt.phones]
    padded = ["SIL", *labels, "SIL"]
    spoken = [m for m, p in enumerate(labels) if p != "SIL"]
    keys = np.array([key(*padded[m : m + 3]) for m in spoken])
    keys = np.unique(keys, axis=0)
    units = Units(keys, np.full(len(keys), 3.0), rng.normal(size=(len(keys), 4, k)), 1.0, 0.0)
    fp = FittedParams(true_params(k), model.mean, model.components, head.size, S.head_targets(head), {},
                      None, None, units)  # fmt: skip
    fp.save(tmp_path / "p.npz")
    back = FittedParams.load(tmp_path / "p.npz")
    np.testing.assert_array_equal(back.units.keys, units.keys)
    np.testing.assert_allclose(back.units.means, units.means, rtol=1e-6)  # stored as float32
    assert (back.units.weight, back.units.kappa) == (1.0, 0.0)
    # during speech the plan shows the units (weight 1), faded into the silences; the rest is the head's
    on = render.plan(utt, head, params=tmp_path / "p.npz")
    off = render.plan(utt, head, params=tmp_path / "p.npz", units=False)
    track = coarticulation.PhoneTrack.create(utt.phones)
    assert track.visemes.tolist() == [V[p] for p in labels] and track.labels == utt.labels
    target, strength = back.units.pull(on.times, track)
    weight = coarticulation.speech_weight(on.times, [(p.label, p.start, p.end) for p in utt.phones])

    def pcs(plan):
        return np.asarray(model.project(jnp.asarray(plan.targets.reshape(len(plan.times), -1))))

    w = (weight * strength)[:, None]
    np.testing.assert_allclose(pcs(on), pcs(off) + w * (target - pcs(off)), atol=2e-3)
    assert strength.max() == 1.0 and np.all(strength[weight == 0] == 0)
    # a file without units plans as before
    FittedParams(fp.params, model.mean, model.components, head.size, fp.targets, {}).save(tmp_path / "q.npz")
    np.testing.assert_array_equal(render.plan(utt, head, params=tmp_path / "q.npz").targets, off.targets)


@pytest.mark.parametrize(
    "damage, match",
    [
        (lambda d: d.pop("units_counts"), r"p2\.npz: incomplete units \(units_counts missing\)"),
        (lambda d: d.update(units_keys=d["units_keys"] + 100), r"p2\.npz: units_keys must be \(K, 3\)"),
        (lambda d: d.update(units_counts=d["units_counts"] * 0), r"p2\.npz: units_counts must be"),
        (
            lambda d: d.update(units_means=d["units_means"][:, :, :1]),
            r"p2\.npz: units_means must be of shape",
        ),
        (lambda d: d.update(units_means=d["units_means"] * np.nan), r"p2\.npz: units_means must be finite"),
        (lambda d: d.update(units_settings=np.array([1.5, 2.0])), r"p2\.npz: units_settings must be"),
    ],
)
def test_bad_units_in_a_parameter_file_names_them(tmp_path, head, rng, damage, match):
    model = head.shape_model
    k = model.n_components
    units = Units(np.array([key("SIL", "B", "AA")]), np.array([2.0]), rng.normal(size=(1, 3, k)), 0.5, 2.0)
    fp = FittedParams(true_params(k), model.mean, model.components, head.size, None, {}, None, None, units)
    load_damaged(fp, tmp_path, damage, match)


@pytest.mark.parametrize(
    "table, match",
    [
        ("[units]\nweight = 2\n", r"units\.weight: expected a number from 0 to 1"),
        ("[units]\nkappa = -1\n", r"units\.kappa: expected a number ≥ 0"),
        ("[units]\npositions = 1\n", r"units\.positions: expected an integer from 2 to 100"),
        ("[units]\nradius = 3\n", r"units: .*radius"),
        ("units = 3\n", r"units: expected a table \[units\]"),
    ],
)
def test_bad_units_config_names_the_file(tmp_path, table, match):
    config_refused(tmp_path, table, match)


def test_articulation_with_units_leaves_each_sentence_out(head, rng):
    """Measured on its own training tracks, the articulation sees each sentence drawn toward units
    without its own occurrences: with weight 1 and one sentence only, no unit is left, so the gain
    is the corrected blend's."""
    model = head.shape_model
    truth = true_params(model.n_components)
    fit = types.SimpleNamespace(params=truth, targets=S.head_targets(head))
    one = make_sentences(head, truth, rng, n=1, noise=0.3, fps=25)
    units = U.fit_units(one, head, options=U.UnitOptions(weight=1.0, kappa=0.0))
    assert len(units.keys) > 0
    with_units = articulation(fit, one, head, units=units)
    without = articulation(fit, one, head)
    np.testing.assert_allclose(with_units.gain, without.gain)
