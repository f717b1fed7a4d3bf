"""jaxtalk.capture on real frames: dlib tracking, the 22 points, stabilisation, building a head."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dlib")
pytest.importorskip("face_recognition_models")

from jaxtalk.capture import build, tracking
from jaxtalk.head import Head

CLIP = Path(__file__).parent / "data" / "grid" / "bbaf2n.mpg"
TRANSCRIPT = "bin blue at f two now"


@pytest.fixture(scope="module")
def tracked():
    frames, fps = build.read_frames(CLIP)
    landmarks, found = tracking.Tracker().track(frames)
    return frames, fps, landmarks, found


def test_face_found_in_every_frame(tracked):
    frames, fps, landmarks, found = tracked
    assert len(frames) == 75 and fps == 25.0
    assert found.mean() >= 0.99
    assert np.all(np.isfinite(landmarks[found]))


def test_feature_points_sit_on_the_mouth_and_chin(tracked):
    _, _, landmarks, found = tracked
    pts = tracking.fdp_points(landmarks[found])
    # corners left/right of the middle, upper lip above lower, chin below the mouth
    assert np.all(pts[:, 2, 0] > pts[:, 0, 0]) and np.all(pts[:, 3, 0] < pts[:, 0, 0])
    assert np.all(pts[:, 0, 1] < pts[:, 1, 1]) and np.all(pts[:, 10, 1] <= pts[:, 11, 1] + 0.5)
    assert np.all(pts[:, 18, 1] > pts[:, 1, 1]) and np.all(pts[:, 19, 1] < pts[:, 18, 1])


def test_mirror_map_turns_a_flipped_face_back():
    """`tracking.MIRROR` is a permutation that undoes itself, and maps the landmarks of a frame
    flipped left to right onto the frame's own (unmapped, they are 20 px off)."""
    assert sorted(tracking.MIRROR) == list(range(68))
    assert [tracking.MIRROR[i] for i in tracking.MIRROR] == list(range(68))
    frames, _ = build.read_frames(CLIP, 30, 1)
    tracker = tracking.Tracker(average=False)
    frame = np.ascontiguousarray(frames[0])
    right = frame.shape[1] - 1
    own = tracker.landmarks(frame)
    flipped = tracker.landmarks(np.ascontiguousarray(frame[:, ::-1]))
    flipped[:, 0] = right - flipped[:, 0]
    assert np.abs(flipped[list(tracking.MIRROR)] - own).mean() < 1.0
    assert np.abs(flipped - own).mean() > 10.0


def test_averaged_landmarks_are_steadier_than_one_run(tracked):
    """The default tracker averages dlib's runs over shifted boxes and the mirrored frame: on the
    still frames of the leading silence its points move less from frame to frame than one run's
    whole pixels do, and it stays within a pixel of them."""
    frames, _, averaged, found = tracked
    single, found_single = tracking.Tracker(average=False).track(frames)
    np.testing.assert_array_equal(found, found_single)
    assert np.all(single[found] == np.round(single[found]))  # dlib's whole pixels
    assert not np.all(averaged[found] == np.round(averaged[found]))

    def jitter(landmarks):
        pts = tracking.fdp_points(landmarks[2:20, :])[:, :18]
        return float(np.sqrt(np.mean(np.sum(np.diff(pts, axis=0) ** 2, axis=-1))))

    assert jitter(averaged) < 0.8 * jitter(single)
    assert np.median(np.linalg.norm(averaged[found] - single[found], axis=-1)) < 1.0


def test_stabilised_rigid_points_stay_put_and_still_frames_are_quiet(tracked, record_property):
    frames, _, landmarks, found = tracked
    ref = tracking.reference_layout(landmarks[0, list(tracking.RIGID)], 256)
    mats = tracking.stabilising_transforms(landmarks, found, ref)
    rigid = np.stack(
        [tracking.apply(mats[i], landmarks[i, list(tracking.RIGID)]) for i in range(len(frames))]
    )
    err = np.linalg.norm(rigid - ref, axis=-1)
    assert np.median(err) < 2.0
    # jitter on still frames: the leading silence (mouth at rest, frames 2–20), frame to frame
    raw = tracking.smooth_zero_phase(tracking.fdp_points(landmarks), found, 3)
    pts = np.stack([tracking.apply(mats[i], raw[i]) for i in range(len(frames))])
    jitter = float(np.sqrt(np.mean(np.sum(np.diff(pts[2:20, :18], axis=0) ** 2, axis=-1))))
    record_property("still_jitter_px", jitter)
    assert jitter < 1.0, jitter


def test_zero_phase_smoothing_does_not_lag():
    t = np.arange(50.0)
    step = (t >= 25).astype(float)[:, None]
    out = tracking.smooth_zero_phase(step, np.ones(50, bool), 5)
    assert out[24, 0] < 0.5 < out[25, 0]  # the edge stays where it was
    assert out[22, 0] == 0 and out[27, 0] == 1


def test_separate_inner_lips():
    p = np.zeros((22, 2))
    p[:, 0] = np.arange(22) * 3.0
    p[10] = p[11] = (5.0, 7.0)
    q = tracking.separate_inner_lips(p)
    assert q[11, 1] - q[10, 1] == pytest.approx(tracking.MIN_LIP_GAP)


def lips_image(cavity: str | None):
    """A 60×80 crop: skin, red lips from row 20 to 40, and between rows 28 and 32 a dark cavity,
    white teeth, or (None) more lip; and 22 points whose inner lips sit 4 px apart as dlib's do."""
    img = np.full((60, 80, 3), (200, 160, 130), np.uint8)
    img[20:41, 15:65] = (190, 90, 95)
    if cavity == "dark":
        img[28:33, 20:60] = (60, 30, 30)
    elif cavity == "teeth":
        img[28:33, 20:60] = (230, 225, 215)
    p = np.zeros((22, 2))
    p[:, 0] = np.linspace(20, 60, 22)
    p[[0, 10, 11, 1], 0] = 40.0
    p[0, 1], p[10, 1], p[11, 1], p[1, 1] = 20.0, 28.0, 32.0, 40.0
    p[[14, 15], 1], p[[16, 17], 1] = 28.5, 31.5
    return img, p


@pytest.mark.parametrize("cavity", ["dark", "teeth"])
def test_open_mouth_keeps_its_inner_lips(cavity):
    img, p = lips_image(cavity)
    assert tracking.mouth_is_open(img, p) is True
    np.testing.assert_array_equal(tracking.refine_inner_lips(img, p), p)


def test_closed_mouth_gets_its_inner_lips_closed():
    img, p = lips_image(None)
    assert tracking.mouth_is_open(img, p) is False
    q = tracking.refine_inner_lips(img, p)
    for up, lo in tracking.INNER_PAIRS:
        assert q[lo, 1] - q[up, 1] == pytest.approx(tracking.MIN_LIP_GAP)
        assert q[lo, 1] + q[up, 1] == pytest.approx(p[lo, 1] + p[up, 1])  # about the same midpoint
    others = [i for i in range(22) if i not in {j for pair in tracking.INNER_PAIRS for j in pair}]
    np.testing.assert_array_equal(q[others], p[others])


def test_unusable_points_leave_the_lips_alone():
    img, p = lips_image(None)
    p[10] = np.nan
    assert tracking.mouth_is_open(img, p) is None
    p2 = lips_image(None)[1]
    p2[[0, 10, 11, 1], 0] = 79.0  # the column runs off the crop
    assert tracking.mouth_is_open(img, p2) is None


def test_build_a_head_and_tracks_from_one_clip(tmp_path):
    head, report = build.build_head(
        [(CLIP, TRANSCRIPT)], size=128, name="one-clip", tracks=tmp_path / "tracks"
    )
    assert report["tracked_fraction"] >= 0.99 and report["refinement"] is None  # dlib's points
    assert "SIL" in head.phones and "B" in head.phones
    head.save(tmp_path / "head")
    again = Head.load(tmp_path / "head")
    assert again.size == (128, 128)
    assert again.viseme_for("P") in ("B", "M", "P")
    # the speaker's head motion, measured on the clip, travels with the head
    assert again.idle is not None and again.idle.motion is not None and again.idle.size == (128, 128)
    assert 0 < report["idle"]["rms_translation"] < 10 and report["idle"]["clips"] == 1
    tracks = np.load(tmp_path / "tracks" / "bbaf2n.npz")
    assert tracks["points"].shape == (75, 22, 2) and tracks["tracked"].all()
    assert list(tracks["words"]) == TRANSCRIPT.split()
    index = json.loads((tmp_path / "tracks" / "index.json").read_text())
    assert index["clips"][0]["tracked_fraction"] == 1.0
    # the viseme images are pose-normalised by default; their points are the same either way
    assert report["pose_normalised"] is True
    plain, plain_report = build.build_head([(CLIP, TRANSCRIPT)], size=128, normalise_pose=False)

    def frames(rep):
        return {ph: [(v["clip"], v["frame"]) for v in items] for ph, items in rep["visemes"].items()}

    assert plain_report["pose_normalised"] is False and frames(plain_report) == frames(report)
    for ph in head.phones:
        np.testing.assert_array_equal(plain.points[ph], head.points[ph])
    change = [np.abs(plain.images[ph] - head.images[ph]).mean() for ph in head.phones]
    assert 0 < max(change) < 0.05  # warped a little, not replaced
    # the hair and background are the silence frame's (where dlib found the face in the crop)
    assert report["shared_background"] is True
    shared = [ph for ph, v in report["visemes"].items() if v[0]["background"] == "silence"]
    assert shared and "SIL" not in shared
    whole, whole_report = build.build_head([(CLIP, TRANSCRIPT)], size=128, share_background=False)
    assert {v[0]["background"] for v in whole_report["visemes"].values()} == {"own"}
    for ph in shared:
        img, own, sil = head.images[ph], whole.images[ph], head.images["SIL"]
        np.testing.assert_array_equal(img[:4], sil[:4])  # the top of the hair
        np.testing.assert_array_equal(img[64, 60:68], own[64, 60:68])  # the middle of the face
    # several samples per phone, each with its colour matched to the silence frame's face
    assert report["samples_per_phone"] == 1 and not head.samples
    many, many_report = build.build_head([(CLIP, TRANSCRIPT)], size=128, samples=3)
    assert many.samples and all(1 <= len(v) <= 2 for v in many.samples.values())
    for ph, items in many.samples.items():
        assert len(many_report["visemes"][ph]) == len(items) + 1
        for img, pts in items:
            assert img.shape == (128, 128, 3) and img.dtype == np.uint8 and pts.shape == (22, 2)
    shifts = [
        v["colour_shift"] for items in many_report["visemes"].values() for v in items if v["colour_shift"]
    ]
    assert shifts and max(abs(x) for s in shifts for x in s) > 0
    many.save(tmp_path / "many")
    assert Head.load(tmp_path / "many").samples.keys() == many.samples.keys()


def _clip(name, opening, eye_ratio, blink=False, turn=0.0):
    """A synthetic tracked clip of 10 frames at 25 fps saying AA over frames 3–6; `turn` moves the
    outline by the ears sideways by that many pixels (a head turned from the usual pose)."""
    from jaxtalk import synthetic
    from jaxtalk.speech.utterance import Interval

    n = 10
    pts = np.repeat(synthetic.face_points(256, opening=opening)[None], n, axis=0)
    ears = np.array([[40.0, 90], [42, 115], [46, 140], [210, 140], [214, 115], [216, 90]]) + np.array(
        [turn, 0]
    )
    outline = np.repeat(ears[None], n, axis=0)
    phones = (Interval("SIL", 0.0, 0.1), Interval("AA", 0.1, 0.26), Interval("SIL", 0.26, 0.4))
    return build.Clip(
        name, Path(f"{name}.mpg"), np.arange(n) / 25, pts, np.ones(n, bool), np.full(n, not blink),
        np.full(n, eye_ratio), outline, np.full(3, 128.0), np.repeat(np.eye(3)[None], n, axis=0), phones,
        (), 25.0,
    )  # fmt: skip


def _resting_clip(name, offset, n=30, speech=(0.4, 0.8)):
    """A synthetic tracked clip of `n` frames at 25 fps that says AA over `speech` (s), its points
    moved by `offset` (x, y) px throughout, and more so while it speaks."""
    from jaxtalk import synthetic
    from jaxtalk.speech.utterance import Interval

    times = np.arange(n) / 25
    pts = np.repeat(synthetic.face_points(256, opening=0.2)[None], n, axis=0) + np.asarray(offset)
    a, b = speech
    speaking = (times >= a) & (times < b)
    pts[speaking, :, 1] += 6.0  # the jaw drops while it speaks: not the take's posture
    phones = (Interval("SIL", 0.0, a), Interval("AA", a, b), Interval("SIL", b, n / 25))
    return build.Clip(
        name, Path(f"{name}.mpg"), times, pts, np.ones(n, bool), np.ones(n, bool), np.full(n, 0.3),
        np.zeros((n, 6, 2)), np.full(3, 128.0), np.repeat(np.eye(3)[None], n, axis=0), phones, (), 25.0,
    )  # fmt: skip


def test_each_takes_posture_is_its_rest_shape_from_the_takes_mean():
    """`take_posture`: the mean points of each clip's rest frames (away from speech and blinks),
    less the mean over the clips; a take whose offset is far beyond the others' is a fault and
    left out; fewer than two takes at rest give none."""
    from jaxtalk.capture import living as capture_living

    offsets = [(0.0, 0.0), (2.0, -1.0), (-1.0, 4.0)]
    clips = [_resting_clip(f"c{k}", o) for k, o in enumerate(offsets)]
    got = capture_living.take_posture(clips, [])
    want = np.asarray(offsets) - np.mean(offsets, axis=0)
    assert got.shape == (3, 22, 2) and got.dtype == np.float32
    np.testing.assert_allclose(got, np.repeat(want[:, None], 22, axis=1), atol=1e-4)
    # a blink's frames are not rest frames: a blink in the first clip's lead-in moves nothing
    blinking = capture_living.take_posture([_resting_clip("c0", (0.0, 0.0)), *clips[1:]], [(0, 0, 4)])
    np.testing.assert_allclose(blinking, got, atol=1e-4)
    # a take 40 px off (a tracking fault) is left out, and the rest are centred again
    faulty = capture_living.take_posture([*clips, _resting_clip("bad", (40.0, 0.0))], [])
    assert faulty.shape == (3, 22, 2)
    np.testing.assert_allclose(faulty, got, atol=1e-4)
    assert capture_living.take_posture(clips[:1], []) is None
    # a clip that speaks throughout has no rest frames and no posture
    talking = _resting_clip("talking", (1.0, 1.0), speech=(0.1, 1.1))
    assert capture_living.take_posture([clips[0], talking], []) is None


def test_viseme_frames_have_typically_open_eyes():
    """The medoid of an AA's occurrences is the middle opening; when its eyes are half closed
    (under 90 % of the corpus' usual eye aspect ratio) or blinking, another occurrence is taken."""
    shapes = (0.4, 0.6, 0.8)
    chosen = build.choose_visemes([_clip(f"c{k}", o, 0.3) for k, o in enumerate(shapes)])
    assert chosen["AA"][0] == 1
    drooping = [_clip("c0", 0.4, 0.3), _clip("c1", 0.6, 0.25), _clip("c2", 0.8, 0.3)]
    assert build.choose_visemes(drooping)["AA"][0] != 1
    blinking = [_clip("c0", 0.4, 0.3), _clip("c1", 0.6, 0.3, blink=True), _clip("c2", 0.8, 0.3)]
    assert build.choose_visemes(blinking)["AA"][0] != 1


def test_viseme_frames_have_the_usual_pose():
    """Of enough occurrences, one whose head is turned (outline by the ears more than
    POSE_TYPICAL px from the corpus median) is never the viseme, even when its lips are the most
    typical; where too few occurrences are in the usual pose, the nearest ones compete."""
    k = build.POSE_CANDIDATES
    openings = np.linspace(0.3, 0.9, 2 * k + 1)
    middle = k  # the medoid of evenly spread openings
    clips = [_clip(f"c{i}", o, 0.3, turn=8.0 if i == middle else 0.0) for i, o in enumerate(openings)]
    assert build.choose_visemes([_clip(f"c{i}", o, 0.3) for i, o in enumerate(openings)])["AA"][0] == middle
    assert build.choose_visemes(clips)["AA"][0] != middle
    # three clips, all but one turned: too few in the usual pose, so the medoid of the nearest
    few = [_clip("c0", 0.4, 0.3, turn=6.0), _clip("c1", 0.6, 0.3, turn=5.0), _clip("c2", 0.8, 0.3)]
    assert build.choose_visemes(few)["AA"][0] == 1
    # the usual pose is the median outline: that of c1 here
    assert [float(d[0]) for d in build.pose_deviation(few)] == pytest.approx([1.0, 0.0, 5.0])


def test_pose_normalised_crop():
    """With the outline already in its usual place the crop is the plain stabilised one; an
    outline 4 px off is moved onto the usual one (a dot drawn there follows), and the 22 points
    and the anchors stay where they are."""
    from jaxtalk import synthetic

    rng = np.random.default_rng(0)
    frame = (rng.random((300, 320, 3)) * 60 + 90).astype(np.uint8)
    matrix = np.array([[0.9, -0.1, 10.0], [0.1, 0.9, -5.0], [0, 0, 1]])
    points = synthetic.face_points(256).astype(np.float32)
    anchors = np.concatenate([[[80.0, 70], [176, 70], [128, 100]], build_border()])
    usual = np.array([[40.0, 90], [42, 115], [46, 140], [210, 140], [214, 115], [216, 90]])
    plain = tracking.crop(frame, matrix, 256).astype(int)
    same = build.pose_normalised_crop(frame, matrix, 256, points, usual, usual, anchors).astype(int)
    assert np.abs(same - plain).max() <= 1 and np.mean(same != plain) < 0.01
    # a dot in the frame where the crop's outline point 1 is; that point lies 4 px left of usual
    outline = usual - [4.0, 0.0]
    inv = np.linalg.inv(matrix)
    fx, fy = inv[:2, :2] @ outline[1] + inv[:2, 2]
    frame[:] = 0
    yy, xx = np.mgrid[:300, :320]
    frame[(xx - fx) ** 2 + (yy - fy) ** 2 <= 4] = 255
    moved = build.pose_normalised_crop(frame, matrix, 256, points, outline, usual, anchors)[..., 0]
    ys, xs = np.nonzero(moved > 128)
    assert abs(xs.mean() - usual[1, 0]) < 0.7 and abs(ys.mean() - usual[1, 1]) < 0.7
    # and a dot at a lip point (the outer lip's left corner) stays where the plain crop has it
    fx, fy = inv[:2, :2] @ points[3] + inv[:2, 2]
    frame[:] = 0
    frame[(xx - fx) ** 2 + (yy - fy) ** 2 <= 4] = 255
    kept = build.pose_normalised_crop(frame, matrix, 256, points, outline, usual, anchors)[..., 0]
    ys, xs = np.nonzero(kept > 128)
    assert abs(xs.mean() - points[3, 0]) < 0.7 and abs(ys.mean() - points[3, 1]) < 0.7


def test_face_mask_keeps_the_face_and_neck_and_nothing_else(tracked):
    """On a real frame: weight 1 on the face (inside the jaw line and up to the eyebrows) and on the
    neck below the chin, 0 at the top of the hair, the background beside the head and the bottom
    corners (the shoulders), and a soft edge in between."""
    frames, _, landmarks, _ = tracked
    lm = landmarks[0]
    shape = frames[0].shape[:2]
    m = build.face_mask(lm, shape)
    assert m.shape == shape and m.min() == 0.0 and m.max() == 1.0
    at = lambda xy: m[tuple(np.rint(xy[::-1]).astype(int))]  # noqa: E731
    for k in (8, 30, 48, 54, 19, 24, 36, 45):  # chin, nose tip, mouth corners, brows, eye corners
        assert at(lm[k]) == 1.0
    chin = lm[8]
    assert at(chin + np.array([0.0, 15.0])) == 1.0  # the neck
    top = lm[17:27, 1].min()
    assert m[: int(top - build.FACE_MARGIN - build.FACE_FEATHER - 1)].max() == 0.0  # the hair
    assert m[int(lm[30, 1]), : int(lm[0, 0] - build.FACE_MARGIN - build.FACE_FEATHER - 1)].max() == 0.0
    assert m[-1, 0] == 0.0 and m[-1, -1] == 0.0  # the shoulders
    # soft: no step between neighbouring pixels larger than one feather's slope (plus rounding)
    assert np.abs(np.diff(m, axis=0)).max() <= 1.0 / build.FACE_FEATHER + 0.05
    assert np.abs(np.diff(m, axis=1)).max() <= 1.0 / build.FACE_FEATHER + 0.05


def test_shared_background_takes_the_face_from_the_image_and_the_rest_from_the_background(tracked):
    frames, _, landmarks, _ = tracked
    image, background = frames[0], frames[40]
    out = build.shared_background(image, landmarks[0], background, margin=8.0, feather=10.0)
    m = build.face_mask(landmarks[0], image.shape[:2], margin=8.0, feather=10.0)
    assert out.dtype == np.uint8 and out.shape == image.shape
    assert np.array_equal(out[m == 1.0], image[m == 1.0])
    assert np.array_equal(out[m == 0.0], background[m == 0.0])
    between = (m > 0) & (m < 1)
    lo = np.minimum(image, background)[between].astype(int)
    hi = np.maximum(image, background)[between].astype(int)
    assert np.all((out[between] >= lo) & (out[between] <= hi))


def build_border():
    from jaxtalk.warp import border_anchors

    return np.asarray(border_anchors(256, 256, per_side=5), np.float64)


def make_video(path, frames, fps=25):
    import imageio.v2 as imageio

    with imageio.get_writer(str(path), fps=fps, codec="libx264", macro_block_size=1) as w:
        for f in frames:
            w.append_data(f)


def test_video_without_a_face(tmp_path):
    rng = np.random.default_rng(0)
    video = tmp_path / "noise.mp4"
    make_video(video, [rng.integers(0, 255, (96, 128, 3), dtype=np.uint8) for _ in range(10)])
    with pytest.raises(ValueError, match=r"no usable video.*noise\.mp4"):
        build.build_head([(video, "hello")], size=64)


def test_face_lost_for_part_of_a_clip_is_marked_missing_not_invented(tmp_path, capsys):
    import imageio_ffmpeg

    frames, fps = build.read_frames(CLIP)
    frames = np.array(frames)
    frames[20:30] = 0  # ten black frames: no face to find
    silent = tmp_path / "silent.mp4"
    make_video(silent, frames, fps=fps)
    video = tmp_path / "lost.mp4"  # the clip's own audio back in, for the alignment
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-i", str(silent), "-i", str(CLIP),
                    "-map", "0:v", "-map", "1:a", "-c:v", "copy", "-c:a", "aac", str(video)], check=True)  # fmt: skip
    build.build_head([(video, TRANSCRIPT)], size=128, tracks=tmp_path / "tracks")
    assert f"{video}: face lost in frames {list(range(20, 30))} (marked missing)" in capsys.readouterr().err
    tracks = np.load(tmp_path / "tracks" / "lost.npz")
    assert (
        not tracks["tracked"][20:30].any() and tracks["tracked"][:20].all() and tracks["tracked"][30:].all()
    )
    assert np.isnan(tracks["points"][20:30]).all() and np.isfinite(tracks["points"][:20]).all()


def test_transcript_that_does_not_fit_is_named_and_nothing_is_built():
    wrong = " ".join([TRANSCRIPT] * 8)  # 48 words for 3 s of speech
    with pytest.raises(
        ValueError, match=r"no usable video: .*bbaf2n\.mpg: transcript: .* does not fit the audio"
    ):
        build.build_head([(CLIP, wrong)], size=128)


def test_corrupt_video_is_a_clear_error(tmp_path):
    bad = tmp_path / "broken.mp4"
    bad.write_bytes(b"\x00\x00\x00 not really a video" * 100)
    with pytest.raises(ValueError, match=r"broken\.mp4: unreadable video"):
        build.read_frames(bad)


def test_capture_command_errors(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "jaxtalk.capture", "build", *args],
                              capture_output=True, text=True, timeout=300)  # fmt: skip

    proc = run("--video", str(tmp_path / "none.mp4"), "--transcript", "hi", "--out", str(tmp_path / "h"))
    assert (
        proc.returncode != 0 and "none.mp4: video not found" in proc.stderr and "Traceback" not in proc.stderr
    )
    proc = run("--video", str(CLIP), "--out", str(tmp_path / "h"))
    assert proc.returncode != 0 and "each --video needs its --transcript" in proc.stderr
    proc = run("--video", str(CLIP), "--transcript", TRANSCRIPT, "--out", str(tmp_path / "h"),
               "--cavity-darkness", "1.5")  # fmt: skip
    assert proc.returncode != 0 and "--cavity-darkness: expected a fraction in (0, 1)" in proc.stderr
    assert not (tmp_path / "h").exists()
    proc = run(
        "--video", str(CLIP), "--transcript", TRANSCRIPT, "--out", str(tmp_path / "h"), "--samples", "x"
    )
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert proc.stderr.startswith("error: argument --samples: invalid int value") and "--help" in proc.stderr
    # a failure after the tracking began leaves neither folder, nor a temporary one
    wrong = " ".join([TRANSCRIPT] * 8)
    proc = run("--video", str(CLIP), "--transcript", wrong, "--out", str(tmp_path / "h"),
               "--tracks", str(tmp_path / "t"))  # fmt: skip
    assert proc.returncode == 2 and "does not fit the audio" in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_capture_idle_adds_blinks_and_motion_to_a_head(tmp_path):
    import shutil

    from jaxtalk import living

    head_dir = tmp_path / "h"
    shutil.copytree(Path(__file__).parent / "data" / "heads" / "grid-s1-96", head_dir)

    def run(*args):
        cmd = [sys.executable, "-m", "jaxtalk.capture", "idle", "--head", str(head_dir), *args]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=300)

    proc = run("--video", str(CLIP), "--transcript", TRANSCRIPT)
    assert proc.returncode == 0, proc.stderr
    assert "wrote" in proc.stdout and "head motion" in proc.stdout and "RMS over 1 clip" in proc.stdout
    face = Head.load(head_dir).idle
    assert face.motion is not None and face.size == (96, 96)
    assert living.stationary(face.motion.coef[1, 0]) and face.stats["clips"] == 1
    again = run("--video", str(CLIP), "--transcript", TRANSCRIPT)
    assert again.returncode == 2 and "idle.npz: exists already (use --force" in again.stderr
    missing = run("--video", str(tmp_path / "none.mp4"), "--transcript", "hi", "--force")
    assert missing.returncode == 2 and "none.mp4: video not found" in missing.stderr


def test_inner_lip_thresholds_and_dlib_option(tmp_path):
    """Thresholds beyond anything a cavity gives close every mouth; ``lips=None`` keeps dlib's."""
    img, p = lips_image("dark")
    assert tracking.mouth_is_open(img, p, redness=0.9, darkness=0.99) is False
    q = tracking.refine_inner_lips(img, p, redness=0.9, darkness=0.99)
    assert q[11, 1] - q[10, 1] == pytest.approx(tracking.MIN_LIP_GAP)
    tr = tracking.Tracker()
    refined, _ = build.process_clip(CLIP, TRANSCRIPT, tr, None, 128)
    raw, _ = build.process_clip(CLIP, TRANSCRIPT, tr, None, 128, lips=None)
    gap = lambda c: c.points[:, 11, 1] - c.points[:, 10, 1]  # noqa: E731
    # the check only ever closes lips (to MIN_LIP_GAP), and does in a sentence with B and P
    assert np.all(gap(refined) <= np.maximum(gap(raw), tracking.MIN_LIP_GAP) + 1e-9)
    assert np.any(gap(refined) < gap(raw) - 0.5)
    np.testing.assert_array_equal(refined.points[:, :10], raw.points[:, :10])  # outer lips untouched


def _spoiled_clip(tmp_path):
    """The test clip with a hand over the mouth in frames 30–32 and frames 50–52 blurred, its own
    audio muxed back in."""
    import imageio_ffmpeg
    from skimage.filters import gaussian

    frames, fps = build.read_frames(CLIP)
    frames = np.array(frames)
    lm = tracking.Tracker(average=False).landmarks(frames[30])
    lo, hi = lm[48:68].min(axis=0).astype(int) - 5, lm[48:68].max(axis=0).astype(int) + 5
    frames[30:33, lo[1] : hi[1], lo[0] : hi[0]] = (205, 160, 140)
    for i in range(50, 53):
        frames[i] = np.clip(gaussian(frames[i] / 255.0, sigma=3, channel_axis=-1) * 255 + 0.5, 0, 255)
    silent = tmp_path / "silent.mp4"
    make_video(silent, frames, fps=fps)
    video = tmp_path / "spoiled.mp4"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-i", str(silent), "-i", str(CLIP),
                    "-map", "0:v", "-map", "1:a", "-c:v", "copy", "-c:a", "aac", str(video)], check=True)  # fmt: skip
    return video


def test_refined_tracking_keeps_dlibs_points_where_it_cannot_fit_and_says_where(tmp_path):
    """`Tracker(refine=head)`: the clip's speaker is the default head's, so its samples are the
    references. The refined lips move a little; a hand over the mouth and blurred frames keep
    the plain tracker's points exactly, and the report lists them."""
    from jaxtalk.head import load_default

    head = load_default()
    video = _spoiled_clip(tmp_path)
    layout = np.asarray(head.anchors[: len(tracking.RIGID)], np.float64)
    clip, _ = build.process_clip(video, TRANSCRIPT, tracking.Tracker(refine=head), layout, head.size[0])
    plain, _ = build.process_clip(video, TRANSCRIPT, tracking.Tracker(), layout, head.size[0])
    assert clip.tracked.all() and plain.refined is None
    kept = np.flatnonzero(~clip.refined)
    assert {30, 31, 32, 50, 51, 52} <= set(kept.tolist()) and len(kept) <= 12
    np.testing.assert_array_equal(clip.points[kept], plain.points[kept])
    move = np.linalg.norm(clip.points[:, :18] - plain.points[:, :18], axis=-1)[clip.refined]
    assert 0.2 < move.mean() < 2.0 and move.max() < 5.0
    np.testing.assert_array_equal(clip.points[:, 18:], plain.points[:, 18:])  # the chin is dlib's
    report = build.refinement_report([clip])
    assert report["kept_dlib"] == {"spoiled": kept.tolist()}
    assert report["refined_frames"] == 75 - len(kept) and report["tracked_frames"] == 75


def test_build_with_refined_lips(tmp_path):
    """`build_head(refine=True)`: a first head's samples refine the lips, and the head and tracks
    are made from the refined points."""
    head, report = build.build_head([(CLIP, TRANSCRIPT)], size=128, samples=3, refine=True,
                                    tracks=tmp_path / "tracks")  # fmt: skip
    r = report["refinement"]
    assert r["tracked_frames"] == 75 and r["refined_fraction"] >= 0.9
    tracks = np.load(tmp_path / "tracks" / "bbaf2n.npz")
    assert tracks["refined"].sum() == r["refined_frames"]
    # each viseme's points are its frame's refined points (inner lips kept apart, as always)
    for ph, items in report["visemes"].items():
        frame = items[0]["frame"]
        want = tracking.separate_inner_lips(tracks["points"][frame].astype(np.float64))
        np.testing.assert_allclose(head.points[ph], want, atol=1e-3)


def test_refine_settings_are_named():
    with pytest.raises(ValueError, match="refine: expected True, a Head or a Refiner, got str"):
        tracking.Tracker(refine="yes")
    with pytest.raises(ValueError, match="refine_lips: this Tracker was made without refine"):
        tracking.Tracker().refine_lips(np.zeros((1, 64, 64, 3), np.uint8), np.zeros((1, 22, 2)))
