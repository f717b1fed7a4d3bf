"""The footage mode: a head's own takes kept by reference and played in runs (`jaxtalk.head.Footage`,
`jaxtalk.render._select.select_runs`), on a real GRID clip tracked onto the default head."""

import dataclasses
import itertools
import os
import shutil
import subprocess
import sys
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from jaxtalk import features, render
from jaxtalk.head import FOOTAGE, Footage, FootageError, Head, HeadError, default_head_path
from jaxtalk.plan import Plan
from jaxtalk.render import _select

CLIP = Path(__file__).parent / "data" / "grid" / "bbaf2n.mpg"
TRANSCRIPT = "bin blue at f two now"


# ------------------------------------------------------------------------------ selection
def _path_cost(path, pts, successors, targets, switch, shape, opening, prefer=None, own=0.0):
    """The cost of one path, written out plainly: target costs (less `own` for a `prefer`red
    frame) plus join costs."""
    n = pts.shape[1]
    gaps = [features.inner_gap(p[None])[0] for p in pts]
    total = 0.0
    for t, i in enumerate(path):
        wanted = features.inner_gap(targets[t][None])[0]
        total += ((pts[i] - targets[t]) ** 2).sum() / n + opening * (gaps[i] - wanted) ** 2
        if prefer is not None and prefer[i]:
            total -= own
        if t:
            j = path[t - 1]
            if successors[j] != i:
                total += switch + shape * ((pts[j] - pts[i]) ** 2).sum() / n
    return total


def test_runs_selection_is_the_least_cost_path_over_every_choice():
    """With every frame a candidate, `select_runs` finds the path that a search over all 7⁴ paths
    finds, whatever a cut costs and however much the background take's frames are preferred."""
    rng = np.random.default_rng(3)
    base = Head.load(default_head_path(), fitted=False).shape("AA").astype(np.float64)
    pts = base + rng.normal(0, 1.5, (7, *base.shape))
    successors = np.array([1, 2, 3, -1, 5, 6, -1])  # two takes: frames 0–3 and 4–6
    targets = pts[[4, 5, 6, 2]] + rng.normal(0, 0.3, (4, *base.shape))
    for switch in (0.5, 5.0, 60.0):
        got = _select.select_runs(pts, successors, targets, switch=switch, nearest=7, keep=7)
        costs = {p: _path_cost(p, pts, successors, targets, switch, 0.5, 2.0)
                 for p in itertools.product(range(7), repeat=4)}  # fmt: skip
        best = min(costs.values())
        assert costs[tuple(got)] == pytest.approx(best, rel=1e-9)
    prefer = np.array([False] * 4 + [True] * 3)  # take 2 is the background take
    for own in (3.0, 30.0):
        got = _select.select_runs(
            pts, successors, targets, switch=5.0, nearest=7, keep=7, prefer=prefer, own=own
        )
        costs = {p: _path_cost(p, pts, successors, targets, 5.0, 0.5, 2.0, prefer, own)
                 for p in itertools.product(range(7), repeat=4)}  # fmt: skip
        assert costs[tuple(got)] == pytest.approx(min(costs.values()), rel=1e-9)
    assert set(got.tolist()) <= {4, 5, 6}  # dear enough, only the background take's frames
    # cheap cuts follow the targets frame by frame; dear ones keep to runs (take 2 ends at frame 6)
    assert _select.select_runs(pts, successors, targets, switch=0.5, nearest=7, keep=7).tolist() == [
        4,
        5,
        6,
        2,
    ]
    dear = _select.select_runs(pts, successors, targets, switch=1e4, nearest=7, keep=7)
    assert dear.tolist() == [0, 1, 2, 3]


def test_a_run_goes_on_through_frames_that_are_not_among_the_nearest():
    """The successors of the best paths are candidates too: a take followed exactly stays one run
    even where other takes' frames crowd it out of each frame's nearest."""
    base = Head.load(default_head_path(), fitted=False).shape("AA").astype(np.float64)
    rng = np.random.default_rng(0)
    take = base + np.cumsum(rng.normal(0, 0.4, (10, *base.shape)), axis=0)
    crowd = np.repeat(take, 5, axis=0) + rng.normal(0, 0.3, (50, *base.shape))
    pts = np.concatenate([take, crowd])
    successors = np.concatenate([np.r_[np.arange(1, 10), -1], np.full(50, -1)])
    path = _select.select_runs(pts, successors, take + 0.2, nearest=3, keep=8)
    assert path.tolist() == list(range(10))


# ------------------------------------------------------------------------------ the file
def _small(video: Path) -> Footage:
    rng = np.random.default_rng(1)
    n = 6
    return Footage(
        (video,), np.array([0]), 25.0, np.zeros(n, np.int64), np.arange(n), np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)),
        rng.normal(100, 5, (n, 22, 2)).astype(np.float32), rng.normal(100, 5, (n, 6, 2)).astype(np.float32),
        np.zeros((6, 2), np.float32), np.zeros((1, 22, 2), np.float32),
    )  # fmt: skip


def test_footage_round_trip_keeps_videos_relative_and_names_what_is_wrong(tmp_path):
    video = tmp_path / "takes" / "a.mpg"
    video.parent.mkdir()
    shutil.copy(CLIP, video)
    f = _small(video)
    f.save(tmp_path / FOOTAGE)
    stored = np.load(tmp_path / FOOTAGE)
    assert str(stored["videos"][0]) == "takes/a.mpg"  # relative: the folder can move with its takes
    from jaxtalk.head import _footage

    back = _footage.load(tmp_path / FOOTAGE, 22)
    assert back.videos[0].resolve() == video.resolve()
    np.testing.assert_array_equal(back.points, f.points)
    assert back.successors().tolist() == [1, 2, 3, 4, 5, -1]
    assert back.frames(np.array([2])).shape == (1, 288, 360, 3)
    with pytest.raises(FootageError, match=r"points has shape \(6, 22, 2\), expected \(6, 20, 2\)"):
        _footage.load(tmp_path / FOOTAGE, 20)
    data = dict(np.load(tmp_path / FOOTAGE))
    np.savez(tmp_path / "shuffled.npz", **(data | {"frame": data["frame"][::-1].copy()}))
    with pytest.raises(FootageError, match=r"shuffled\.npz: frames must be in order"):
        _footage.load(tmp_path / "shuffled.npz", 22)
    np.savez(tmp_path / "partial.npz", **{k: v for k, v in data.items() if k != "matrices"})
    with pytest.raises(FootageError, match=r"partial\.npz: missing matrices"):
        _footage.load(tmp_path / "partial.npz", 22)
    video.unlink()
    gone = _footage.load(tmp_path / FOOTAGE, 22)
    with pytest.raises(FootageError, match=r"a\.mpg: the head's footage video is missing"):
        gone.frames(np.array([0]))


def test_a_head_without_footage_says_how_to_keep_it():
    with pytest.raises(
        ValueError, match=r"mode footage: the head 'grid-s1' keeps no footage .*capture footage"
    ):
        render.Synthesiser(Head.load(default_head_path(), footage=False), mode="footage")


# ------------------------------------------------------------------------ a real take
@pytest.fixture(scope="module")
def footage_folder(tmp_path_factory) -> Path:
    pytest.importorskip("dlib")
    folder = tmp_path_factory.mktemp("footage") / "head"
    # the shipped head without its own footage, so that the command writes this take's
    shutil.copytree(default_head_path(), folder, ignore=shutil.ignore_patterns("footage*"))
    cmd = [sys.executable, "-m", "jaxtalk.capture", "footage", "--head", str(folder),
           "--video", str(CLIP), "--transcript", TRANSCRIPT]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "frames of 1 takes, by reference" in done.stdout
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "footage.npz: exists already (use --force" in again.stderr
    return folder


@pytest.fixture(scope="module")
def footage_head(footage_folder):
    return Head.load(footage_folder)


def test_the_footage_keeps_every_tracked_frame_of_the_take(footage_head):
    f = footage_head.footage
    assert len(f.videos) == 1 and f.videos[0].resolve() == CLIP.resolve()
    assert len(f) >= 74 and f.frame[0] == 0  # the face is found in every frame of this clip
    # its points sit where the head's mouth is: the take is stabilised onto the head's layout
    mean = f.points.mean(axis=0)
    assert np.abs(mean - footage_head.shape("SIL")).mean() < 6.0


def _crop(frame: np.ndarray, matrix: np.ndarray, size) -> np.ndarray:
    """`frame` taken into the head's layout by `matrix`, bilinearly (scikit-image), as floats."""
    from skimage.transform import AffineTransform, warp

    inverse = AffineTransform(matrix=np.linalg.inv(matrix))
    return warp(frame.astype(np.float64), inverse, output_shape=size, order=1, preserve_range=True)


def _own_plan(f: Footage, span: np.ndarray) -> Plan:
    zeros = np.zeros(len(span), np.int64)
    return Plan(times=np.arange(len(span)) / f.fps, v0=zeros, v1=zeros, weight=np.zeros(len(span), np.float32),
                nearest=zeros, targets=f.points[span].astype(np.float32))  # fmt: skip


def test_the_footage_mode_plays_the_take_it_follows_sampled_once_from_its_video(footage_head):
    """Given the take's own shapes, the selection plays the take frame by frame, and each frame's
    mouth is the video frame taken into the head's layout by its matrix (a plain bilinear
    resampling, written here with scikit-image), in its own take's colour, on the silence
    image outside the mask (`still`)."""
    head, f = footage_head, footage_head.footage
    synth = render.Synthesiser(head, mode="footage")
    span = np.arange(20, 44)
    plan = _own_plan(f, span)
    assert synth.background(plan, still=True) is None
    assert synth.select(plan, still=True)[0].tolist() == span.tolist()
    frames = np.stack(list(synth.frames(plan, still=True)))
    assert frames.shape == (len(span), *head.size, 3)
    mask = head.mouth_mask()
    base = np.clip(np.round(head.image("SIL") * 255), 0, 255)
    assert np.abs(frames[:, mask == 0].astype(float) - base[mask == 0]).max() <= 1  # the still face
    inner = mask >= 0.999
    video = f.frames(span)
    errors = [np.abs(frames[k][inner] - _crop(video[k], f.matrices[i], head.size)[inner]).mean()
              for k, i in enumerate(span)]  # fmt: skip
    assert max(errors) < 1.0, errors  # rounding, and the outline by the ears taken to the usual one
    # and a frame of another time of the take is far from it: the check can fail
    other = _crop(video[0], f.matrices[span[0]], head.size)
    assert np.abs(frames[-1][inner] - other[inner]).mean() > 3.0


def test_the_footage_mode_shows_the_mouth_on_a_background_take_that_blinks_of_its_own(footage_head):
    """Without `still`, the face around the mouth is a recorded take, played from its first frame
    and made as the stabilised crops are; the mouth sits in the take's posture; and the living
    face composites no blinks on it, where the still face gets them."""
    from jaxtalk.speech import Interval

    head, f = footage_head, footage_head.footage
    synth = render.Synthesiser(head, mode="footage")
    span = np.arange(20, 44)
    plan = _own_plan(f, span)
    assert synth.background(plan, seed=3) == 0  # one take: it is the background
    np.testing.assert_allclose(synth.shown(plan), plan.targets + f.posture[0])
    frames = np.stack(list(synth.frames(plan)))
    mask = head.mouth_mask()
    outside = mask == 0
    behind = f.frames(np.arange(len(span)))  # the take from its start
    errors = [np.abs(frames[k][outside] - _crop(behind[k], f.matrices[k], head.size)[outside]).mean()
              for k in range(len(span))]  # fmt: skip
    assert max(errors) < 0.6, errors
    still = np.stack(list(synth.frames(plan, still=True)))
    assert np.abs(frames[:, outside].astype(float) - still[:, outside]).mean() > 3.0
    phones = (Interval("SIL", 0.0, 0.3), Interval("AA", 0.3, 6.0), Interval("SIL", 6.0, 10.0))
    long = _own_plan(f, np.arange(250) % len(f))  # 10 s: blinks are due
    _, on_take = synth.living_frames(long, phones, f.fps, motion=False, blinks=True, seed=1)
    _, on_still = render.Synthesiser(head, mode="samples").living_frames(long, phones, f.fps, motion=False,
                                                                         blinks=True, seed=1)  # fmt: skip
    assert on_take.blinks == [] and len(on_still.blinks) >= 1


def test_a_head_that_keeps_footage_renders_it_by_default_and_the_shipped_head_samples(footage_head):
    """``auto``, the default everywhere, is the head's own best mode: ``footage`` where the head
    keeps its takes, ``samples`` where it does not (the shipped head: GRID's videos are not in the
    package); the settings take it, and it renders the same frames as the mode it stands for."""
    from jaxtalk.render import RenderSettings, default_mode

    shipped = Head.load(default_head_path())
    assert default_mode(footage_head) == "footage" and default_mode(shipped) == "samples"
    assert RenderSettings.create({}).mode == render.DEFAULT_MODE == "auto"
    assert render.Synthesiser(footage_head).mode == "footage"
    assert render.Synthesiser(shipped, mode="auto").mode == "samples"
    f = footage_head.footage
    plan = _own_plan(f, np.arange(20, 36))
    auto = np.stack(list(render.Synthesiser(footage_head, mode="auto").frames(plan, seed=2)))
    named = np.stack(list(render.Synthesiser(footage_head, mode="footage").frames(plan, seed=2)))
    np.testing.assert_array_equal(auto, named)
    # and a head's footage is not what the samples mode shows: the check can fail
    samples = np.stack(list(render.Synthesiser(footage_head, mode="samples").frames(plan)))
    assert np.abs(auto.astype(float) - samples).mean() > 1.0


def test_a_head_with_footage_resizes_it_and_saves_it(footage_head, tmp_path):
    small = footage_head.resized(128)
    np.testing.assert_allclose(small.footage.points, footage_head.footage.points * 0.5, rtol=1e-6)
    np.testing.assert_allclose(
        small.footage.matrices[:, :2], footage_head.footage.matrices[:, :2] * 0.5, rtol=1e-6
    )
    footage_head.save(tmp_path / "copy")
    back = Head.load(tmp_path / "copy")
    assert back.footage.videos[0].resolve() == CLIP.resolve()  # outside the folder: absolute
    (tmp_path / "copy" / FOOTAGE).write_bytes(b"not a zip")
    with pytest.raises(HeadError, match=r"footage\.npz: not a footage file"):
        Head.load(tmp_path / "copy")


def test_a_take_with_a_frame_lost_is_never_the_one_behind_the_mouth(tmp_path):
    """Behind the mouth a take plays frame by frame: one with a frame lost in the middle would jump,
    so the seeds draw among the others (a take that starts late, its first frames lost, is whole)."""
    head = Head.load(default_head_path())
    shape = head.shape("SIL")
    clip = np.array([0] * 5 + [1] * 5 + [2] * 5)
    frame = np.r_[np.arange(5), [0, 1, 3, 4, 5], np.arange(3, 8)]  # take 1 lost frame 2
    n = len(clip)
    f = Footage((CLIP, CLIP, CLIP), np.zeros(3, np.int64), 25.0, clip, frame, np.tile(np.eye(3, dtype=np.float32), (n, 1, 1)),
                np.repeat(shape[None], n, 0), np.zeros((n, 6, 2), np.float32), np.zeros((6, 2), np.float32),
                np.zeros((3, 22, 2), np.float32))  # fmt: skip
    synth = render.Synthesiser(dataclasses.replace(head, footage=f), mode="footage")
    plan = _own_plan(f, np.arange(4))
    drawn = {synth.background(plan, seed=k) for k in range(40)}
    assert drawn == {0, 2}


def test_inside_a_bilabial_the_runs_close_the_lips_in_a_frame_that_closed_them():
    """A frame nearly shut is nearer a half-closed target than a shut one is; inside a bilabial
    (`closed`) the shut one is chosen, since an open real frame warped shut still shows its
    cavity."""
    from jaxtalk import features

    head = Head.load(default_head_path(), footage=False)
    shut, opened = head.shape("M").astype(np.float64), head.shape("AA").astype(np.float64)
    ajar = shut + 0.25 * (opened - shut)  # lips apart by more than SHUT of the width
    assert features.inner_gap_ratio(ajar) > _select.SHUT > features.inner_gap_ratio(shut)
    pts = np.stack([ajar, shut])
    target = (shut + 0.18 * (opened - shut))[None]
    lone = np.array([-1, -1])
    assert _select.select_runs(pts, lone, target).tolist() == [0]
    assert _select.select_runs(pts, lone, target, closed=np.array([True])).tolist() == [1]


def test_takes_are_decoded_alike_from_many_threads_at_once(monkeypatch):
    """The server renders on several threads from one head's footage: its decoded takes are
    shared, kept to `DECODED`, and every thread gets each take's own frames (four takes here,
    stretches of the test clip from frames 0, 10, 20 and 30)."""
    from concurrent.futures import ThreadPoolExecutor

    from jaxtalk._io import read_frames
    from jaxtalk.head import _footage

    monkeypatch.setattr(_footage, "DECODED", 2)
    n = 4
    f = Footage(
        (CLIP,) * 4, np.array([0, 10, 20, 30]), 25.0, np.repeat(np.arange(4), n), np.tile(np.arange(n), 4),
        np.tile(np.eye(3, dtype=np.float32), (4 * n, 1, 1)), np.zeros((4 * n, 22, 2), np.float32),
        np.zeros((4 * n, 6, 2), np.float32), np.zeros((6, 2), np.float32), np.zeros((4, 22, 2), np.float32),
    )  # fmt: skip
    takes = [0, 1, 2, 3] * 6
    with ThreadPoolExecutor(6) as pool:
        got = list(pool.map(lambda c: f.take(c)[2].copy(), takes))
    whole, _ = read_frames(CLIP)
    firsts = {c: whole[10 * c + 2] for c in range(4)}
    assert all(np.array_equal(g, firsts[c]) for g, c in zip(got, takes, strict=True))
    assert len(f._decoded) <= 2 and not f.take(3).flags.writeable
    assert not np.array_equal(firsts[0], firsts[1])  # the takes differ: the check can fail


def test_the_command_renders_a_footage_head_in_footage_by_default_and_warns_of_nothing(
    footage_folder, tmp_path
):
    """`python -m jaxtalk.render` on a head that keeps its takes: the footage mode, unasked, and a
    video that ffmpeg plays; decoding the takes while JAX runs prints no fork warning."""
    from jaxtalk.render import is_complete

    out = tmp_path / "x.mp4"
    cmd = [sys.executable, "-m", "jaxtalk.render", "--head", str(footage_folder), "--text", "Bin blue.",
           "-o", str(out)]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "mode footage" in done.stdout + done.stderr and "Warning" not in done.stderr, done.stderr
    assert is_complete(out)


def test_a_take_is_decoded_once_however_many_ask_and_a_failed_prefetch_says_so_when_asked(
    tmp_path, monkeypatch
):
    """`prefetch` decodes takes ahead on threads of its own; `take` waits for a take under way
    rather than decoding it again, and gets the frames `read_frames` reads; a take whose video is
    gone fails when it is asked for, naming the video, not on the prefetching thread."""
    from jaxtalk._io import decode_frames, read_frames

    video = tmp_path / "a.mpg"
    shutil.copy(CLIP, video)
    f = dataclasses.replace(_small(video), first=np.array([10]))  # a stretch from frame 10
    decodes = []
    real = Footage._decode
    monkeypatch.setattr(Footage, "_decode", lambda self, clip: decodes.append(clip) or real(self, clip))
    f.prefetch([0, 0])
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda _: f.take(0), range(8)))
    assert decodes == [0] and all(g is got[0] for g in got)
    whole, fps = read_frames(CLIP, 10, 6)
    np.testing.assert_array_equal(got[0], np.stack(whole))
    np.testing.assert_array_equal(decode_frames(CLIP, 10, 6, fps), got[0])
    assert not np.array_equal(got[0][0], read_frames(CLIP, 0, 1)[0][0])  # the stretch, not the start
    # a decode left under way by the parent of a forked process is decoded afresh, not waited for
    forked = _small(video)
    forked._decoding[0] = (os.getpid() + 1, Future())
    np.testing.assert_array_equal(forked.take(0), np.stack(read_frames(CLIP, 0, 6)[0]))
    gone = _small(tmp_path / "gone.mpg")
    gone.prefetch([0])
    with pytest.raises(FootageError, match=r"gone\.mpg: the head's footage video is missing"):
        gone.take(0)
    with pytest.raises(ValueError, match=r"README\.md: unreadable video"):
        decode_frames(Path(__file__).parents[1] / "README.md", 0, 5, 25.0)


def test_a_background_take_is_stabilised_once_and_the_frames_do_not_depend_on_it(footage_head):
    """The frames behind the mouth are sampled once per take and kept (`render._synth.BACKS`):
    an utterance longer than the take plays it back and forth from them, and the frames are the
    same whether they were made already, and whatever the chunk."""
    f = footage_head.footage
    plan = _own_plan(f, np.arange(100) % len(f))  # longer than the take: it plays back
    synth = render.Synthesiser(footage_head, mode="footage")
    first = np.stack(list(synth.frames(plan, seed=1)))
    entry = synth._backs[synth.background(plan, seed=1)]
    assert entry.done.all() and len(entry.own) == len(f)
    again = np.stack(list(synth.frames(plan, seed=1)))
    other = np.stack(list(render.Synthesiser(footage_head, mode="footage", chunk=7).frames(plan, seed=1)))
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, other)
    mask = footage_head.mouth_mask() == 0
    # played back: frame len(f) shows take frame len(f) − 2 behind the mouth, not frame 0
    n = len(f)
    assert np.abs(first[n][mask].astype(float) - first[n - 2][mask]).mean() < 0.01
    assert np.abs(first[n][mask].astype(float) - first[0][mask]).mean() > 1.0
