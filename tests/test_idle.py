"""The living face (`jaxtalk.living`): blink placement, blink compositing, the motion model and the
motion warp, the head's ``idle.npz``, and still mode."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from jaxtalk import living, render
from jaxtalk.head import Head, HeadError, default_head_path, load_default
from jaxtalk.speech.utterance import Interval, Utterance

LABELS = "SIL B AA B B AO T AH B IH G M AE P SIL M AA M AA P AA SIL".split()


def utterance(seconds: float = 4.0) -> Utterance:
    n = len(LABELS)
    edges = np.linspace(0.0, seconds, n + 1)
    phones = tuple(
        Interval(p, float(a), float(b)) for p, a, b in zip(LABELS, edges[:-1], edges[1:], strict=True)
    )
    return Utterance(np.zeros(round(16000 * seconds), np.float32), 16000, phones)


def toy_blinks(rate: float = 40.0) -> living.Blinks:
    rng = np.random.default_rng(1)
    sequences = tuple(rng.integers(0, 255, (n, 10, 20, 3), dtype=np.uint8) for n in (5, 7, 9))
    mask = np.ones((10, 20), np.float32)
    return living.Blinks(sequences, (20, 30, 40, 60), mask, rate, np.array([0.2, 0.28, 0.36]), 25.0)


def toy_motion() -> living.Motion:
    coef = np.zeros((2, 4, 2))
    coef[..., 0], coef[..., 1] = 1.6, -0.7
    sigma = np.array([[0.05, 0.05, 0.001, 0.0005], [0.1, 0.1, 0.002, 0.001]])
    return living.Motion(coef, sigma, np.array([48.0, 40.0]), 25.0)


def test_blink_placement_is_deterministic_and_avoids_bilabial_closures():
    blinks = toy_blinks(rate=60.0)
    utt = utterance(30.0)
    closures = living.closures(utt.phones)
    assert len(closures) == LABELS.count("B") + LABELS.count("P") + LABELS.count("M")
    placements = []
    for seed in range(20):
        a = living.place_blinks(blinks, 750, 25.0, np.random.default_rng(seed), closures)
        b = living.place_blinks(blinks, 750, 25.0, np.random.default_rng(seed), closures)
        assert a == b
        placements.append(a)
        for first, k in a:
            assert first >= 0
            start, end = first / 25.0, first / 25.0 + len(blinks.sequences[k]) / blinks.fps
            assert start < 30.0
            assert not any(start < hi and end > lo for lo, hi in closures), (seed, first, k)
    assert len({tuple(p) for p in placements}) == 20  # seeds differ
    counts = [len(p) for p in placements]
    assert 10 < np.mean(counts) < 40  # 60 a minute over 30 s, less what the closures push out


def test_blink_rate_and_durations_follow_the_statistics_without_closures():
    blinks = toy_blinks(rate=20.0)
    rng = np.random.default_rng(0)
    n = sum(len(living.place_blinks(blinks, 25 * 600, 25.0, rng)) for _ in range(4))  # 40 minutes
    assert 20.0 * 40 * 0.9 < n < 20.0 * 40 * 1.1
    # three-second videos keep the rate too: a blink that would run past the end is a shorter one
    placed = [living.place_blinks(blinks, 75, 25.0, rng) for _ in range(800)]
    assert 20.0 * 40 * 0.9 < sum(len(p) for p in placed) < 20.0 * 40 * 1.1
    assert all(0 <= f < 75 for p in placed for f, k in p)
    assert sum(f + len(blinks.sequences[k]) > 75 for p in placed for f, k in p) < 0.1 * 800  # a few cut


def test_composited_blink_changes_only_the_masked_box_and_returns_to_the_frame():
    blinks = toy_blinks()
    frame = np.full((96, 96, 3), 120, np.uint8)
    first = living.composite_blink(frame, blinks, 1, 0.0)
    np.testing.assert_array_equal(first, frame)  # the first frame of a sequence is its open eyes
    middle = living.composite_blink(frame, blinks, 1, 3 / 25.0)
    changed = np.any(middle != frame, axis=-1)
    assert changed.any() and not changed[:20].any() and not changed[30:].any()
    assert not changed[:, :40].any() and not changed[:, 60:].any()
    assert living.blink_frame(blinks, 1, 7 / 25.0) is None


def test_a_moved_frame_has_no_pixel_from_outside_the_image():
    rng = np.random.default_rng(3)
    frame = rng.integers(60, 200, (64, 80, 3), dtype=np.uint8)
    pose = living.pose_matrix(np.array([6.0, -5.0, np.radians(4.0), np.log(0.95)]), (40.0, 32.0))
    moved = living.move(frame, pose)
    assert moved.shape == frame.shape and moved.dtype == np.uint8
    assert moved.min() >= frame.min() and moved.max() <= frame.max()  # no black (or any) border
    flat = np.full((64, 80, 3), (200, 100, 50), np.uint8)
    np.testing.assert_array_equal(living.move(flat, pose), flat)
    np.testing.assert_array_equal(living.move(frame, np.eye(3)), frame)


def test_motion_params_and_pose_matrix_are_inverse():
    pivot = np.array([120.0, 90.0])
    params = np.array([[1.5, -0.5, 0.02, 0.01], [-2.0, 1.0, -0.03, -0.02], [0.5, -0.5, 0.01, 0.01]])
    stabilising = np.linalg.inv(living.pose_matrix(params, pivot)) @ living.pose_matrix(
        [[3.0, 2.0, 0.1, 0.05]], pivot
    )
    got = living.motion_params(stabilising, np.ones(3, bool), pivot)
    mean = living.similarity_matrix(living.similarity_params(stabilising).mean(axis=0))
    np.testing.assert_allclose(living.pose_matrix(got, pivot), mean @ np.linalg.inv(stabilising), atol=1e-9)
    # the pose relative to the mean: the given poses less (nearly) their mean
    np.testing.assert_allclose(got - got.mean(axis=0), params - params.mean(axis=0), atol=0.02)


def test_fitted_motion_recovers_an_autoregressive_process():
    truth = toy_motion()
    rng = np.random.default_rng(5)
    speech = [np.arange(200) % 100 > 30 for _ in range(30)]
    series = [living.motion_path(truth, s, 25.0, rng) for s in speech]
    fitted = living.fit_motion(series, speech, order=2, pivot=truth.pivot, fps=25.0)
    np.testing.assert_allclose(fitted.coef[:, :2], truth.coef[:, :2], atol=0.08)
    np.testing.assert_allclose(fitted.sigma, truth.sigma, rtol=0.15)
    again = living.motion_path(fitted, speech[0], 25.0, np.random.default_rng(9))
    np.testing.assert_array_equal(
        again, living.motion_path(fitted, speech[0], 25.0, np.random.default_rng(9))
    )


def test_blink_events_in_an_eye_aspect_ratio():
    ear = np.full(60, 0.3)
    ear[10:14] = [0.26, 0.15, 0.12, 0.25]  # a whole blink: 10–13
    ear[30:32] = [0.1, 0.26]  # another, 30–31
    ear[0:2] = [0.1, 0.2]  # cut by the start
    tracked = np.ones(60, bool)
    tracked[45] = False
    ear[44] = 0.1  # next to a lost frame: counted, not kept
    ear[50:52] = [0.2, 0.2]  # not deep enough: under 75 % of the median, never under 60 %
    ear[20:27] = 0.1  # too long: 7 frames of lowered lids are 0.28 s, over a `longest` of 0.2 s
    complete, partial = living.blink_events(ear, tracked, 25.0, longest=0.2)
    assert complete == [(10, 13), (30, 31)] and partial == 2


def test_idle_file_round_trip_resize_and_errors(tmp_path):
    face = living.Idle(toy_blinks(), toy_motion(), (96, 96), {"blink_rate": 40.0})
    face.save(tmp_path / "idle.npz")
    back = living.load(tmp_path / "idle.npz", (96, 96))
    assert back.stats == {"blink_rate": 40.0} and back.blinks.box == (20, 30, 40, 60)
    for a, b in zip(back.blinks.sequences, face.blinks.sequences, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.motion.coef, face.motion.coef)
    half = back.resized(0.5)
    assert half.size == (48, 48) and half.blinks.sequences[0].shape[1:3] == half.blinks.mask.shape
    assert half.motion.sigma[0, 0] == pytest.approx(0.025) and half.motion.sigma[0, 2] == pytest.approx(0.001)
    with pytest.raises(ValueError, match=r"idle\.npz: size: made for a head of \[96, 96\]"):
        living.load(tmp_path / "idle.npz", (128, 128))
    unstable = dataclasses.replace(face.motion, coef=np.ones((2, 4, 2)))
    dataclasses.replace(face, motion=unstable).save(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=r"bad\.npz: motion_coef: the rest model of dx is not stationary"):
        living.load(tmp_path / "bad.npz", (96, 96))
    posture = np.random.default_rng(3).normal(0.0, 2.0, (4, 22, 2)).astype(np.float32)
    dataclasses.replace(face, posture=posture).save(tmp_path / "posed.npz")
    posed = living.load(tmp_path / "posed.npz", (96, 96))
    np.testing.assert_array_equal(posed.posture, posture)
    np.testing.assert_allclose(posed.resized(0.5).posture, 0.5 * posture, rtol=1e-6)
    assert back.posture is None and back.resized(0.5).posture is None
    for bad in (posture[:1], posture[..., :1], np.full((4, 22, 2), np.nan, np.float32), posture + 50.0):
        dataclasses.replace(face, posture=bad).save(tmp_path / "bad.npz")
        with pytest.raises(ValueError, match=r"bad\.npz: posture_offsets: expected \(N ≥ 2, n, 2\) finite"):
            living.load(tmp_path / "bad.npz", (96, 96))


needs_idle = pytest.mark.skipif(
    not (default_head_path() / living.IDLE).is_file(), reason="the shipped head has no idle.npz"
)


@needs_idle
def test_the_shipped_heads_blinks_stay_above_the_mouth():
    head = load_default()
    y1 = head.idle.blinks.box[1]
    mouth_top = min(p[:, 1].min() for p in head.points.values())
    assert y1 < mouth_top - 20
    nose_tip = head.anchors[7]
    assert y1 < nose_tip[1]


@needs_idle
def test_the_shipped_heads_postures_are_centred_takes_of_a_few_pixels():
    """The GRID s1 head's postures: its 128 training sentences' rest shapes, less their mean;
    a few pixels each (GRID s1's spread is 2.5 px RMS), none a tracking fault."""
    posture = load_default().idle.posture
    assert posture.shape == (128, 22, 2)
    assert np.abs(posture.mean(axis=0)).max() < 1e-3
    each = np.sqrt((posture**2).sum(-1).mean(-1))
    assert 1.5 < np.sqrt(np.mean(each**2)) < 4.0 and each.max() < 10.0


@needs_idle
def test_still_without_blinks_gives_the_frozen_heads_frames_and_natural_moves():
    head = load_default()
    frozen = dataclasses.replace(head, idle=None)
    utt = utterance(3.0)
    still = render.render_utterance(utt, head, mode="linear", motion="still", blinks=False)
    want = render.render_utterance(utt, frozen, mode="linear")
    np.testing.assert_array_equal(still.frames, want.frames)
    face = render.render_utterance(utt, head, mode="linear", seed=4)
    again = render.render_utterance(utt, head, mode="linear", seed=4)
    np.testing.assert_array_equal(face.frames, again.frames)
    other = render.render_utterance(utt, head, mode="linear", seed=5)
    assert not np.array_equal(face.frames, other.frames)
    assert face.animation.poses is not None and not np.array_equal(face.frames, still.frames)
    blinked = render.render_utterance(utt, head, mode="linear", motion="still", seed=4)
    for first, _ in blinked.animation.blinks:  # a blink changes only the eye region
        diff = np.any(blinked.frames[first + 2] != still.frames[first + 2], axis=-1)
        rows = np.flatnonzero(diff.any(axis=1))
        y0, y1, _, _ = head.idle.blinks.box
        assert rows.size == 0 or (rows.min() >= y0 and rows.max() < y1)


def test_heads_without_idle_data_are_still_and_bad_settings_are_named(tmp_path):
    head = Head.load(default_head_path())
    frozen = dataclasses.replace(head, idle=None)
    r = render.render_utterance(utterance(1.0), frozen, mode="nearest")
    assert r.animation.poses is None and r.animation.blinks == []
    with pytest.raises(ValueError, match="motion: expected one of natural, still, got 'wobbly'"):
        render.render_utterance(utterance(1.0), frozen, motion="wobbly")
    with pytest.raises(ValueError, match="blinks: expected on or off, got 'sometimes'"):
        render.say("hi", frozen, blinks="sometimes")
    with pytest.raises(ValueError, match="seed: expected a whole number ≥ 0, got -1"):
        render.say("hi", frozen, seed=-1)
    proc = subprocess.run([sys.executable, "-m", "jaxtalk.render", "--text", "hi", "-o", str(tmp_path / "x.mp4"),
                           "--motion", "wobbly"], capture_output=True, text=True)  # fmt: skip
    assert proc.returncode == 2 and "--motion: expected one of natural, still, got 'wobbly'" in proc.stderr


def _posed_head(offsets) -> Head:
    head = load_default()
    idle = head.idle if head.idle is not None else living.Idle(None, None, head.size)
    return dataclasses.replace(head, idle=dataclasses.replace(idle, posture=np.asarray(offsets, np.float32)))


def test_a_posed_plan_sits_as_one_recorded_take_picked_by_the_seed():
    """`living.posed` moves every target of a plan by one of the head's recorded postures, picked
    by the seed and the utterance; a head without postures keeps the plan; the renderer does not
    pose by default, and the frames follow the plan they are given."""
    offsets = np.zeros((3, 22, 2), np.float32)
    offsets[0, :, 1], offsets[1, :, 0], offsets[2, :, 1] = 2.0, -2.0, -2.0  # lower, left, higher
    head = _posed_head(offsets)
    plain = dataclasses.replace(head, idle=dataclasses.replace(head.idle, posture=None))
    utt = utterance(1.5)
    mean = render.plan(utt, head)
    drawn = set()
    for seed in range(12):
        offset = living.posture(head.idle, utt.phones, seed=seed)
        k = int(np.argmin(np.abs(offsets - offset).sum(axis=(1, 2))))
        np.testing.assert_array_equal(offset, offsets[k])
        np.testing.assert_array_equal(offset, living.posture(head.idle, utt.phones, seed=seed))
        p = living.posed(mean, head.idle, utt.phones, seed=seed)
        np.testing.assert_allclose(p.targets, mean.targets + offsets[k], atol=1e-5)
        np.testing.assert_array_equal(p.times, mean.times)
        drawn.add(k)
    assert len(drawn) >= 2  # the seed picks among the takes
    assert living.posed(mean, plain.idle, utt.phones) is mean and living.posed(mean, None, utt.phones) is mean
    rendered = render.render_utterance(utt, head, seed=1)
    np.testing.assert_array_equal(rendered.plan.targets, mean.targets)
    synth = render.Synthesiser(head)
    moved = np.stack(list(synth.frames(living.posed(mean, head.idle, utt.phones, seed=1))))
    assert not np.array_equal(moved, np.stack(list(synth.frames(mean))))


def test_postures_of_another_number_of_points_are_named_by_the_head(tmp_path):
    import shutil

    shutil.copytree(default_head_path(), tmp_path / "h")
    idle = living.load(tmp_path / "h" / living.IDLE, Head.load(default_head_path()).size)
    dataclasses.replace(idle, posture=np.zeros((3, 20, 2), np.float32)).save(tmp_path / "h" / living.IDLE)
    with pytest.raises(HeadError, match=r"idle\.npz: posture_offsets: offsets of 20 points, the head has 22"):
        Head.load(tmp_path / "h")


def test_a_damaged_idle_file_is_named_by_the_head(tmp_path):
    import shutil

    shutil.copytree(default_head_path(), tmp_path / "h")
    (tmp_path / "h" / living.IDLE).write_bytes(b"not a zip")
    with pytest.raises(HeadError, match=r"idle\.npz: not a file of blinks and head motion"):
        Head.load(tmp_path / "h")


@pytest.mark.parametrize(
    "damage, match",
    [
        ({"format": np.float64("nan")}, r"idle\.npz: format: expected 1, got nan"),
        ({"size": np.array([np.inf, 256.0])}, r"idle\.npz: size: made for a head of \[inf, 256\.0\]"),
    ],
)
def test_idle_format_and_size_that_are_not_integers_are_named(tmp_path, damage, match):
    """A format or size of NaN or infinity is said, with the file, not a conversion error."""
    import shutil

    shutil.copytree(default_head_path(), tmp_path / "h")
    path = tmp_path / "h" / living.IDLE
    data = dict(np.load(path))
    data.update(damage)
    with open(path, "wb") as f:
        np.savez(f, **data)
    with pytest.raises(HeadError, match=match):
        Head.load(tmp_path / "h")
