"""Sample-based synthesis: heads with several samples per phone, unit selection, the restored
articulation strength, and the builder's choice and colour matching of samples."""

import numpy as np
import pytest
from test_head import SHAPES, synthetic_head

from jaxtalk import coarticulation, phones, render, synthetic
from jaxtalk.capture import build
from jaxtalk.head import Head, HeadError, sample_appearance
from jaxtalk.render import _select
from jaxtalk.speech.utterance import Interval, Utterance

OPENINGS = (0.2, 0.5, 0.8)  # the AA samples of the synthetic head with samples


def head_with_samples(size=96) -> Head:
    """The synthetic head with three more AA samples, each a drawn face of another opening."""
    head = synthetic_head(size)
    extra = []
    for o in OPENINGS:
        pts = synthetic.face_points(size, opening=o).astype(np.float32)
        extra.append((np.clip(synthetic.draw_face(pts, size) * 255 + 0.5, 0, 255).astype(np.uint8), pts))
    return Head(head.name, head.images, head.points, head.anchors, samples={"AA": extra})


# ------------------------------------------------------------------------------ the head format


def test_samples_round_trip_and_stack(tmp_path):
    head = head_with_samples()
    head.save(tmp_path / "h")
    assert (tmp_path / "h" / "samples.json").is_file() and (
        tmp_path / "h" / "samples" / "AA-3.webp"
    ).is_file()
    loaded = Head.load(tmp_path / "h")
    assert [len(v) for v in loaded.samples.values()] == [3]
    images, points, rows = loaded.stack_samples()
    n_own = len(loaded.phones)
    assert images.shape == (n_own + 3, 96, 96, 3) and images.dtype == np.uint8
    assert list(rows[n_own:]) == [phones.VISEME_INDEX["AA"]] * 3
    for k, o in enumerate(OPENINGS):
        np.testing.assert_allclose(points[n_own + k], synthetic.face_points(96, opening=o), atol=0.006)
        assert np.array_equal(images[n_own + k], head.samples["AA"][k][0])  # stored losslessly
    aa = loaded.sample_rows()[phones.VISEME_INDEX["AA"]]
    assert len(aa) == 4 and aa[0] == loaded.phones.index("AA")
    # a phone that borrows (B from M) has the samples of the one it borrows
    assert list(loaded.sample_rows()[phones.VISEME_INDEX["B"]]) == [loaded.phones.index("M")]
    small = loaded.resized(48)
    assert small.samples["AA"][0][0].shape == (48, 48, 3)
    # the appearance distances are cached in the folder, and are those measured afresh
    assert (tmp_path / "h" / "samples-appearance.npy").is_file()
    np.testing.assert_allclose(loaded.sample_appearance(), head.sample_appearance(), rtol=1e-5)
    fresh = sample_appearance(images, points, loaded.anchors)  # from the images read back
    # (the viseme images are floats rounded on their way to PNG: a level at most)
    assert np.abs(fresh - loaded.sample_appearance()).max() < 0.01 * loaded.sample_appearance().max()
    assert small.sample_appearance().shape == (n_own + 3, n_own + 3)


@pytest.mark.parametrize(
    "edit, match",
    [
        (
            lambda d: d["samples"]["AA"][0].update(points=[[1.0, 2.0]]),
            r"AA sample 1: points of shape \(1, 2\)",
        ),
        (lambda d: d["samples"]["AA"][1].update(image="samples/nothere.jpg"), "nothere.jpg: missing image"),
        (lambda d: d["samples"].update(B=[]), "samples for 'B', which has no viseme image"),
        (lambda d: d.update(format=7), "format 7, expected 1"),
    ],
)
def test_bad_samples_files_name_the_file(tmp_path, edit, match):
    import json

    head_with_samples().save(tmp_path / "h")
    path = tmp_path / "h" / "samples.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))
    with pytest.raises(HeadError, match=match):
        Head.load(tmp_path / "h")


# ------------------------------------------------------------------------------ unit selection


def table(openings=(0.0, 0.3, 0.6, 0.9), size=96):
    pts = np.stack([synthetic.face_points(size, opening=o) for o in openings]).astype(np.float32)
    images = np.stack([synthetic.draw_face(p, size) for p in pts])
    images = np.clip(images * 255 + 0.5, 0, 255).astype(np.uint8)
    rows = [np.arange(len(openings))] * len(phones.VISEMES)  # every viseme may show any sample
    return _select.SampleTable.create(pts, rows, sample_appearance(images, pts)), pts


def near(n):
    v = np.zeros(n, np.int64)
    return (v, v, v)


def test_selection_picks_the_sample_whose_shape_is_wanted():
    tab, pts = table(size=256)  # the default head's size, for which the default costs are set
    targets = np.concatenate([np.repeat(pts[2][None], 6, 0), np.repeat(pts[0][None], 6, 0)])
    path = _select.select(tab, targets, near(12))
    # where the wanted shape jumps, one frame may pass through the sample in between
    assert list(path[:6]) == [2] * 6 and list(path[7:]) == [0] * 5 and path[6] in (0, 1)
    # and with the shapes a frame apart, every frame shows exactly the sample it wants
    wanted = [3, 3, 2, 2, 1, 1, 0, 0]
    assert list(_select.select(tab, pts[wanted], near(8))) == wanted


def test_the_join_cost_keeps_one_sample_on_a_constant_target():
    """Between two samples, the wanted shape a hair nearer one and then the other: with no join
    cost the choice flip-flops every frame, with it the choice stays put."""
    tab, pts = table((0.4, 0.6))
    mid = 0.5 * (pts[0] + pts[1])
    wobble = np.array([[0.0, 0.05]]) * np.where(np.arange(20) % 2, 1.0, -1.0)[:, None, None]
    targets = mid[None] + wobble  # alternately nearer the more open and the more closed sample
    free = _select.select(tab, targets, near(20), switch=0.0, shape=0.0, appearance=0.0)
    assert len(np.unique(free)) == 2 and np.count_nonzero(np.diff(free)) >= 15
    kept = _select.select(tab, targets, near(20))
    assert len(np.unique(kept)) == 1


def test_viterbi_finds_the_cheapest_path_against_brute_force(rng):
    import itertools

    cost = rng.uniform(0, 3, (5, 3))
    candidates = np.tile(np.arange(3), (5, 1))
    join = rng.uniform(0, 2, (3, 3))
    np.fill_diagonal(join, 0.0)

    def total(path):
        return cost[np.arange(5), path].sum() + sum(join[a, b] for a, b in itertools.pairwise(path))

    best = min(itertools.product(range(3), repeat=5), key=total)
    assert list(_select.viterbi(cost, candidates, join)) == list(best)


def test_crossfade_blends_at_a_change():
    a, b, w = _select.crossfade(np.array([3, 3, 3, 5, 5, 5]), frames=2)
    assert list(a) == [3, 3, 3, 3, 5, 5] and list(b) == [3, 3, 5, 5, 5, 5]
    np.testing.assert_allclose(w, [0, 0, 0.25, 0.75, 0, 0])
    a, b, w = _select.crossfade(np.array([3, 3, 3, 5, 5, 5]), frames=1)
    assert list(a) == [3, 3, 3, 3, 5, 5] and list(b) == [3, 3, 3, 5, 5, 5]
    np.testing.assert_allclose(w, [0, 0, 0, 0.5, 0, 0])


def test_samples_mode_shows_the_sample_whose_shape_the_frame_wants():
    """An utterance of AA alone, its coarticulated shape the middle AA sample's: the samples mode
    shows that sample itself, warped onto its own shape (nearly no warp), where the one-image modes
    warp the AA viseme (opening 1.0) far from where it was drawn."""
    head = head_with_samples()
    utt = Utterance(np.zeros(8000, np.float32), 16000, (Interval("AA", 0.0, 0.5),))
    p = render.plan(utt, head, params="uniform")
    wanted = synthetic.face_points(96, opening=0.5).astype(np.float32)
    p = render.Plan(p.times, p.v0, p.v1, p.weight, p.nearest, np.repeat(wanted[None], len(p.times), 0))
    synth = render.Synthesiser(head, mode="samples")
    a, b, _ = synth.select(p)
    assert set(a) == set(b) == {len(head.phones) + 1}  # the second extra sample: opening 0.5
    frames = np.stack(list(synth.frames(p)))
    sample = head.samples["AA"][1][0].astype(float)
    assert np.abs(frames[3].astype(float) - sample).mean() < 1.0
    viseme = np.stack(list(render.Synthesiser(head, mode="coarticulated").frames(p)))
    assert np.abs(viseme[3].astype(float) - sample).mean() > np.abs(frames[3].astype(float) - sample).mean()


def test_a_cross_fade_blends_two_samples_where_the_choice_changes():
    head = head_with_samples()
    utt = Utterance(np.zeros(8000, np.float32), 16000, (Interval("AA", 0.0, 0.5),))
    p = render.plan(utt, head, params="uniform")
    shapes = [synthetic.face_points(96, opening=o).astype(np.float32) for o in (0.2, 0.8)]
    wanted = np.stack([shapes[0]] * 6 + [shapes[1]] * 6)
    p = render.Plan(p.times[:12], p.v0[:12], p.v1[:12], p.weight[:12], p.nearest[:12], wanted)
    cut = render.Synthesiser(head, mode="samples")
    faded = render.Synthesiser(head, mode="samples", selection={"fade": 2})
    a, _, w = cut.select(p)
    assert not np.any(w) and len(set(a)) == 2  # a cut: every frame one sample
    _, _, w = faded.select(p)
    assert np.count_nonzero(w) == 2 and set(np.round(w[w > 0], 2)) == {0.25, 0.75}
    frames = np.stack(list(faded.frames(p)))
    assert frames.shape == (12, 96, 96, 3) and not np.array_equal(frames[5], np.stack(list(cut.frames(p)))[5])


def test_an_old_head_has_one_sample_per_viseme_in_the_samples_mode():
    head = synthetic_head()
    images, _, rows = head.stack_samples()
    assert len(images) == len(SHAPES) and len(set(rows)) == len(SHAPES)
    utt = Utterance(np.zeros(8000, np.float32), 16000, (Interval("M", 0.0, 0.2), Interval("AA", 0.2, 0.5)))
    frames = list(render.Synthesiser(head, mode="samples").frames(render.plan(utt, head)))
    assert len(frames) == 12 and frames[0].shape == (96, 96, 3)


# ------------------------------------------------------------------------------ articulation


def test_restored_articulation_has_the_measured_moments(rng):
    """A smoothed, shrunken copy of a trajectory, compensated, has the original's mean and
    variance on every PC (global-variance compensation as moment matching)."""
    real = np.cumsum(rng.normal(size=(400, 3)), axis=0) * [1.0, 0.5, 2.0] + [3.0, -1.0, 0.0]
    kernel = np.ones(9) / 9
    model = np.stack([np.convolve(real[:, k], kernel, mode="same") for k in range(3)], axis=1) * 0.6 + 0.4
    art = coarticulation.Articulation.measure(model, real)
    assert np.all(art.gain > 1)
    out = art.apply(model)
    np.testing.assert_allclose(out.std(axis=0), real.std(axis=0), rtol=1e-10)
    np.testing.assert_allclose(out.mean(axis=0), real.mean(axis=0), atol=1e-9)
    np.testing.assert_allclose(art.apply(model, weight=np.zeros(len(model))), model)  # weight 0: unchanged
    # one gain for every PC, from a feature of them: the feature gets the measured spread back
    feature = lambda pcs: pcs @ np.array([0.5, 1.0, -0.25])  # noqa: E731
    one = coarticulation.Articulation.measure(model, real, feature)
    assert len(set(one.gain)) == 1
    np.testing.assert_allclose(feature(one.apply(model)).std(), feature(real).std(), rtol=1e-10)
    np.testing.assert_allclose(one.apply(model).mean(axis=0), real.mean(axis=0), atol=1e-9)


def test_speech_weight_fades_out_in_the_silences():
    spans = [("SIL", 0.0, 0.3), ("AA", 0.3, 0.6), ("SIL", 0.6, 1.0)]
    w = coarticulation.speech_weight(np.array([0.0, 0.2, 0.25, 0.4, 0.65, 0.9]), spans, fade=0.1)
    np.testing.assert_allclose(w, [0.0, 0.0, 0.5, 1.0, 0.5, 0.0], atol=1e-12)


def test_articulation_in_the_parameter_file(tmp_path):
    from jaxtalk.coarticulation import FittedParams

    k = 3
    params = coarticulation.default_params(len(phones.VISEMES), k)
    art = coarticulation.Articulation(np.zeros(k), np.ones(k), np.full(k, 1.3), np.array([0.5, 0.0, -0.5]))
    fp = FittedParams(params, np.zeros(44), np.eye(k, 44), (96, 96), None, {}, art)
    fp.save(tmp_path / "p.npz")
    back = FittedParams.load(tmp_path / "p.npz")
    np.testing.assert_allclose(back.articulation.gain, art.gain)
    np.testing.assert_allclose(back.articulation.posture, art.posture)
    # the posture is added during speech, not in the fit's rest-aligned frame
    pcs = np.zeros((2, k))
    np.testing.assert_allclose(
        back.articulation.apply(pcs) - back.articulation.apply(pcs, posture=False), [art.posture] * 2
    )
    data = dict(np.load(tmp_path / "p.npz"))
    data["articulation_gain"] = np.array([1.0, -1.0, 1.0])
    np.savez(tmp_path / "bad.npz", **data)
    with pytest.raises(ValueError, match=r"bad\.npz: articulation must be finite"):
        FittedParams.load(tmp_path / "bad.npz")


# ------------------------------------------------------------------------------ the builder


def test_spread_takes_the_medoid_first_and_one_shape_from_each_cluster(rng):
    centres = np.array([0.0, 10.0, 20.0])
    sizes = (12, 6, 6)
    shapes = np.concatenate([c + rng.normal(0, 0.3, (n, 22, 2)) for c, n in zip(centres, sizes, strict=True)])
    chosen = build._spread(shapes, 3)
    flat = shapes.reshape(len(shapes), -1)
    medoid = int(np.argmin(np.sqrt(((flat[:, None] - flat[None]) ** 2).sum(-1)).sum(1)))
    assert chosen[0] == medoid
    assert sorted(int(np.round(shapes[i].mean() / 10)) for i in chosen) == [0, 1, 2]
    assert build._spread(shapes[:2], 5)[0] in (0, 1) and len(build._spread(shapes[:2], 5)) == 2


def test_colour_matching_brings_a_face_to_the_reference_colour():
    """A face drawn with a warmer skin than the reference's comes out with the reference's skin
    colour on the face, and the background is left alone."""
    size = 128
    pts = synthetic.face_points(size).astype(np.float32)
    ref = np.clip(synthetic.draw_face(pts, size) * 255 + 0.5, 0, 255).astype(np.uint8)
    warm = np.clip(ref.astype(float) * [1.08, 0.97, 0.9] + [6, 0, -4], 0, 255).astype(np.uint8)
    landmarks = _face_landmarks(size)
    out, shift = build.matched_colour(warm, landmarks, pts, build.skin_colour(ref, landmarks, pts))
    skin = build._skin(landmarks, pts, (size, size))
    before = np.abs(warm[skin].mean(0) - ref[skin].mean(0)).max()
    after = np.abs(out[skin].mean(0) - ref[skin].mean(0)).max()
    assert before > 5 and after < 1.0 and max(abs(v) for v in shift) > 1
    assert np.array_equal(out[0, 0], warm[0, 0])  # the corner lies outside the face


def _face_landmarks(size):
    """dlib-like 68 landmarks of the synthetic face: a jaw line and eyebrows around it."""
    t = np.linspace(0, np.pi, 17)
    jaw = np.stack([size / 2 - 0.32 * size * np.cos(t), 0.45 * size + 0.38 * size * np.sin(t)], 1)
    brows = np.stack([np.linspace(0.25, 0.75, 10) * size, np.full(10, 0.3 * size)], 1)
    rest = np.tile([[size / 2, size / 2]], (41, 1))
    return np.concatenate([jaw, brows, rest])


# ------------------------------------------------------------------------------ one continuous face


def _still_face_utterance() -> Utterance:
    return Utterance(np.zeros(16000, np.float32), 16000, (
        Interval("SIL", 0.0, 0.1), Interval("M", 0.1, 0.25), Interval("AA", 0.25, 0.55),
        Interval("IY", 0.55, 0.8), Interval("SIL", 0.8, 1.0),
    ))  # fmt: skip


def test_the_mouth_mask_holds_every_lip_and_chin_point_and_spares_the_eyes():
    head = head_with_samples()
    mask = head.mouth_mask()
    assert mask.shape == head.size and mask.dtype == np.float32 and 0.0 <= mask.min() and mask.max() <= 1.0
    pts = np.concatenate([head.stack_points().reshape(-1, 2), *(p for _, p in head.samples["AA"])])
    assert np.all(mask[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)] == 1.0)
    eyes = np.round(head.anchors[:2]).astype(int)  # the synthetic face's eyes
    assert np.all(mask[eyes[:, 1], eyes[:, 0]] == 0.0)
    assert np.any((mask > 0.1) & (mask < 0.9)), "the seam fades rather than cuts"
    bigger = head_with_samples(size=192)
    # the margins scale (the moving outline that a mask leaves out is the drawing's own at each size)
    assert bigger.mouth_mask(outline=False).sum() == pytest.approx(
        4 * head.mouth_mask(outline=False).sum(), rel=0.1
    )


def test_the_default_heads_mouth_mask_leaves_out_the_neck_outline_that_jumps_between_samples():
    """The shipped head's samples show the neck's side and the collar a little differently each
    (the body turns under the stabilised face): the mask leaves out where that outline moves, so
    there the frames keep the silence image's, and it keeps the lips and chin whole."""
    from jaxtalk.head import load_default
    from jaxtalk.head._model import OUTLINE_SHARE

    head = load_default(fitted=False)
    mask, before = head.mouth_mask(), head.mouth_mask(outline=False)
    moving = (head.outline_motion() >= OUTLINE_SHARE) & (before > 0.9)
    assert moving.sum() > 100, "the neck's outline lay inside the mask before"
    assert np.all(mask[moving] == 0.0)
    images, points, _ = head.stack_samples()
    grey = images.astype(np.float32).mean(-1)
    assert grey[:, moving].std(0).mean() > 2 * grey[:, mask == 1.0].std(0).mean()  # it jumps
    pts = np.round(points.reshape(-1, 2)).astype(int)
    assert np.all(mask[pts[:, 1], pts[:, 0]] == 1.0)
    assert 0.8 < mask.sum() / before.sum() < 1.0
    assert np.all(mask <= before + 1e-6)


def test_the_default_heads_mouth_mask_takes_in_the_skin_up_to_the_nostrils_but_not_the_nose():
    """The skin between the lips and the nose moves with the lips (and carries the camera's grain,
    new every frame): it comes from the sample, at full weight; the nose's tip and the eyes stay
    the silence image's."""
    from jaxtalk.head import load_default

    head = load_default(fitted=False)
    mask = head.mouth_mask()
    lip = head.points["SIL"][head.point_names.index("8.1")]  # the upper lip's outer middle
    tip = head.anchors[7]  # the nose's tip
    between = np.round((lip + tip) / 2).astype(int)
    assert mask[between[1], between[0]] == 1.0
    assert mask[round(float(tip[1])), round(float(tip[0]))] == 0.0
    eyes = np.round(head.anchors[:4]).astype(int)
    assert np.all(mask[eyes[:, 1], eyes[:, 0]] == 0.0)
    assert mask.sum() > 1.2 * head.mouth_mask(grow=10.0).sum()  # more than the lips' near margin


def test_a_continuous_face_is_the_silence_image_away_from_the_mouth():
    """Away from the mouth's mask a continuous face's frames are the silence image, every frame,
    exactly; the whole face of each chosen sample differs there (the samples are other drawings)."""
    import dataclasses

    whole = head_with_samples()
    moved = {p: [(np.roll(im, 3, axis=1), pt) for im, pt in items] for p, items in whole.samples.items()}
    whole = dataclasses.replace(whole, samples=moved)  # the samples' eyes sit elsewhere
    continuous = dataclasses.replace(whole, face="continuous")
    utt = _still_face_utterance()
    away = continuous.mouth_mask() == 0.0
    silence = np.clip(np.round(continuous.images["SIL"] * 255), 0, 255).astype(np.uint8)
    frames = render.render_utterance(utt, continuous, params="uniform", motion="still", blinks=False).frames
    assert np.all(frames[:, away] == silence[away])
    inside = continuous.mouth_mask() == 1.0
    assert len({frames[t][inside].tobytes() for t in range(len(frames))}) > 3, "the mouth moves"
    plain = render.render_utterance(utt, whole, params="uniform", motion="still", blinks=False).frames
    assert np.abs(plain[:, away].astype(int) - silence[away]).max() > 20


def test_the_face_setting_round_trips_and_a_bad_one_is_named(tmp_path):
    import dataclasses

    head = dataclasses.replace(head_with_samples(), face="continuous")
    head.save(tmp_path / "h")
    assert Head.load(tmp_path / "h").face == "continuous"
    assert 'face = "continuous"' in (tmp_path / "h" / "head.toml").read_text()
    head_with_samples().save(tmp_path / "old")
    assert "face" not in (tmp_path / "old" / "head.toml").read_text()
    assert Head.load(tmp_path / "old").face == "whole"  # a head without the key renders as before
    toml = tmp_path / "h" / "head.toml"
    toml.write_text(toml.read_text().replace('face = "continuous"', 'face = "half"'))
    with pytest.raises(HeadError, match=r"head\.toml: face must be one of whole, continuous, got 'half'"):
        Head.load(tmp_path / "h")
