"""jaxtalk.speech: real espeak-ng synthesis, alignment files, audio, the timeline, the command line."""

import difflib
import itertools
import json
import re
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from jaxtalk import speech
from jaxtalk.speech import files
from jaxtalk.speech.utterance import TILING_TOLERANCE, Interval, Utterance

DATA = Path(__file__).parent / "data" / "grid"
CLIP, CLIP_ALIGN = DATA / "bbaf2n.mpg", DATA / "bbaf2n.align"


def tiles(utt: Utterance) -> bool:
    total = sum(p.duration for p in utt.phones)
    gaps = all(abs(a.end - b.start) < 1e-9 for a, b in zip(utt.phones, utt.phones[1:], strict=False))
    return abs(total - utt.duration) <= TILING_TOLERANCE and gaps and utt.phones[0].start == 0.0


# ------------------------------------------------------------------------------------ espeak


@pytest.mark.parametrize(
    "sentence, min_ratio",
    [
        ("place red by p seven soon", 1.0),
        ("lay green with m nine again", 1.0),
        ("set white in z zero please", 1.0),
        ("she sells sea shells", 1.0),
        ("the quick brown fox jumps over the lazy dog", 0.95),  # espeak: dog = D AA G
    ],
)
def test_espeak_phones_match_cmudict(sentence, min_ratio):
    utt = speech.say_text(sentence)
    spoken = [p for p in utt.labels if p != "SIL"]
    cmu = [p for w in sentence.split() for p in files.dictionary_phones(w)]
    assert difflib.SequenceMatcher(a=spoken, b=cmu).ratio() >= min_ratio, (spoken, cmu)
    assert tiles(utt)
    assert utt.sample_rate == 22050 and utt.audio.dtype == np.float32
    assert 0.05 < np.abs(utt.audio).max() <= 1.0


def test_espeak_words_and_timing():
    utt = speech.say_text("Bob bought purple marbles.")
    assert [w.label for w in utt.words] == ["Bob", "bought", "purple", "marbles"]
    assert all(a.end <= b.start + 1e-9 for a, b in zip(utt.words, utt.words[1:], strict=False))
    first_b = next(p for p in utt.phones if p.label == "B")
    assert abs(utt.words[0].start - first_b.start) < 1e-9
    # audio is silent in the leading silence and loud inside the vowels
    sr = utt.sample_rate
    vowel = next(p for p in utt.phones if p.label == "AA")
    loud = np.sqrt(np.mean(utt.audio[int(vowel.start * sr) : int(vowel.end * sr)] ** 2))
    lead = utt.phones[0]
    quiet = np.sqrt(np.mean(utt.audio[: max(1, int(lead.end * sr))] ** 2))
    assert loud > 10 * quiet


def test_rate_voice_and_pitch_change_the_speech():
    slow = speech.say_text("a talking head", rate=120)
    fast = speech.say_text("a talking head", rate=300)
    assert fast.duration < 0.7 * slow.duration
    rp = speech.say_text("car", voice="en-gb-x-rp")
    us = speech.say_text("car", voice="en-us")
    assert "R" in us.labels and "R" not in rp.labels
    low, high = speech.say_text("aah", pitch=10), speech.say_text("aah", pitch=90)
    assert not np.array_equal(low.audio[:2000], high.audio[:2000])


def test_thread_safe():
    ref = speech.say_text("the same sentence twice")
    results = [None] * 4

    def run(i):
        results[i] = speech.say_text("the same sentence twice")

    threads = [threading.Thread(target=run, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for r in results:
        # espeak-ng keeps internal state (pitch flutter) from call to call within a process, so
        # repeated calls differ by up to a few hundred samples (what came before in the process
        # decides); the phones are the same, and a corrupted synthesis would be far off
        assert r.labels == ref.labels and abs(len(r.audio) - len(ref.audio)) < 0.02 * len(ref.audio)
        assert tiles(r)


def test_same_text_in_a_fresh_process_gives_identical_audio(tmp_path):
    for name in ("a.wav", "b.wav"):
        assert (
            run_cli("identical input, identical output", "--out", str(tmp_path / name), "-q").returncode == 0
        )
    assert (tmp_path / "a.wav").read_bytes() == (tmp_path / "b.wav").read_bytes()


def test_same_text_twice_in_one_process_gives_identical_audio():
    """espeak-ng's state carries from one synthesis into the next unless the library is reloaded
    (its samples and phones drifted by a few samples per call): a manifest or a notebook saying a
    sentence twice must get the same speech."""
    text = "The quick brown fox jumps over the lazy dog."
    first = speech.say_text(text)
    speech.say_text("Something else, said in between, faster.", rate=220)
    again = speech.say_text(text)
    assert np.array_equal(first.audio, again.audio)
    assert first.phones == again.phones and first.words == again.words


def test_long_text_works():
    words = " ".join(["alpha bravo charlie delta echo foxtrot golf hotel india juliet"] * 200)  # 2,000 words
    utt = speech.say_text(words)
    assert utt.duration > 400 and tiles(utt)
    assert len(utt.words) >= 1900


@pytest.mark.slow
def test_ten_thousand_words():
    words = " ".join(["speech researchers reach for it first"] * 1667)  # 10,002 words
    utt = speech.say_text(words)
    assert tiles(utt) and utt.duration > 1800


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(text=""), "text: expected something to say"),
        (dict(text="   \n\t"), "text: expected something to say"),
        (dict(text="\x00\x01"), "text: expected something to say"),
        (dict(text="..."), "espeak-ng produced no speech"),
        (dict(text="hi", voice="xx-nonexistent"), "voice: espeak-ng has no voice"),
        (dict(text="hi", rate=20), "rate: expected 80"),
        (dict(text="hi", pitch=200), "pitch: expected 0"),
    ],
)
def test_espeak_bad_input(kwargs, match):
    text = kwargs.pop("text")
    with pytest.raises(ValueError, match=match):
        speech.say_text(text, **kwargs)


def test_non_latin_text_is_spoken_not_dropped():
    utt = speech.say_text("☃ café")
    assert len([p for p in utt.labels if p != "SIL"]) > 4


# ------------------------------------------------------------------------------- alignment


def test_textgrid_round_trip_long_and_short(tmp_path):
    utt = speech.say_text("purple marbles")
    for short in (False, True):
        path = tmp_path / f"a{int(short)}.TextGrid"
        speech.write_textgrid(path, utt.phones, utt.words, duration=utt.duration, short=short)
        phones, words = speech.read_textgrid(path)
        assert [p.label for p in phones] == list(utt.labels)
        np.testing.assert_allclose([p.end for p in phones], [p.end for p in utt.phones], atol=1e-6)
        assert [w.label for w in words] == [w.label for w in utt.words]


def test_textgrid_tier_by_name_or_detection(tmp_path):
    from praatio import textgrid

    tg = textgrid.Textgrid()
    tg.addTier(textgrid.IntervalTier("speaker", [(0.0, 1.0, "Ann")], 0, 1.0))
    tg.addTier(textgrid.IntervalTier("segs", [(0.0, 0.4, "b"), (0.4, 1.0, "aa")], 0, 1.0))
    path = tmp_path / "x.TextGrid"
    tg.save(str(path), format="long_textgrid", includeBlankSpaces=True)
    phones, _ = speech.read_textgrid(path)
    assert [p.label for p in phones] == ["B", "AA"]
    phones, _ = speech.read_textgrid(path, tier="segs")
    assert len(phones) == 2


def test_textgrid_without_phone_tier_lists_tiers(tmp_path):
    from praatio import textgrid

    tg = textgrid.Textgrid()
    tg.addTier(textgrid.IntervalTier("speaker", [(0.0, 1.0, "Ann Smith")], 0, 1.0))
    tg.addTier(textgrid.IntervalTier("notes", [(0.0, 1.0, "hello there")], 0, 1.0))
    path = tmp_path / "x.TextGrid"
    tg.save(str(path), format="long_textgrid", includeBlankSpaces=True)
    with pytest.raises(speech.AlignmentError, match=r"no phone tier.*'speaker', 'notes'"):
        speech.read_textgrid(path)
    with pytest.raises(speech.AlignmentError, match="no tier 'phones'; the tiers are 'speaker', 'notes'"):
        speech.read_textgrid(path, tier="phones")


def test_htk_lab_round_trip(tmp_path):
    utt = speech.say_text("a talking head")
    path = tmp_path / "a.lab"
    speech.write_lab(path, utt.phones)
    first = path.read_text().split("\n")[1].split()
    assert int(first[0]) == round(utt.phones[1].start * 1e7)  # HTK 100 ns units
    phones = speech.read_lab(path)
    assert [p.label for p in phones] == list(utt.labels)
    np.testing.assert_allclose([p.start for p in phones], [p.start for p in utt.phones], atol=1e-7)


def test_festival_lab_end_times(tmp_path):
    path = tmp_path / "f.lab"
    path.write_text(
        "separator ;\nnfields 1\n#\n0.100 125 pau\n0.250 125 hh\n0.400 125 ax\n0.550 125 l\n0.800 125 ow\n"
    )
    phones = speech.read_lab(path)
    assert [(p.label, p.start, p.end) for p in phones] == [
        ("SIL", 0.0, 0.1), ("HH", 0.1, 0.25), ("AH", 0.25, 0.4), ("L", 0.4, 0.55), ("OW", 0.55, 0.8)
    ]  # fmt: skip


def test_grid_align_words_and_dictionary_phones():
    words = speech.read_grid_align(CLIP_ALIGN)
    assert [w.label for w in words] == ["bin", "blue", "at", "f", "two", "now"]
    assert abs(words[0].start - 23750 / 25000) < 1e-9
    utt = speech.from_alignment(CLIP, CLIP_ALIGN)
    assert utt.labels[:4] == ("SIL", "B", "IH", "N") and tiles(utt)
    assert abs(utt.duration - 3.0) < 0.05 and utt.sample_rate == 44100


@pytest.mark.parametrize(
    "content, match",
    [
        ("0 1000000 b\n500000 2000000 aa\n", r"a\.lab:2: overlapping phones"),
        ("1000000 2000000 b\n0 1000000 aa\n", r"a\.lab:2: unsorted phones"),
        ("-100 1000000 b\n", r"a\.lab:1: negative time"),
        ("0 1000000 B\n1000000 2000000 XQ\n", r"a\.lab:2: unknown phone label 'XQ'"),
        ("0 1000000\n", r"a\.lab:1: expected 'start end label'"),
        ("0 abc B\n", r"a\.lab:1: expected a number, got 'abc'"),
        ("", r"a\.lab: no intervals"),
    ],
)
def test_bad_lab_files(tmp_path, content, match):
    path = tmp_path / "a.lab"
    path.write_text(content)
    with pytest.raises(speech.AlignmentError, match=match):
        speech.read_lab(path)


def test_bad_audio_inputs(tmp_path):
    with pytest.raises(ValueError, match=r"missing\.wav: audio file not found"):
        speech.read_audio(tmp_path / "missing.wav")
    empty = tmp_path / "empty.wav"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match=r"empty\.wav: the audio file is empty"):
        speech.read_audio(empty)
    text = tmp_path / "notes.wav"
    text.write_text("this is not audio at all\n" * 50)
    with pytest.raises(ValueError, match=r"notes\.wav: (not an audio|cannot decode)"):
        speech.read_audio(text)


def test_audio_and_alignment_of_different_lengths(tmp_path):
    utt = speech.say_text("hi")
    import soundfile

    wav = tmp_path / "hi.wav"
    soundfile.write(str(wav), utt.audio, utt.sample_rate)
    with pytest.raises(speech.AlignmentError, match=r"runs to 2\.120 s but the audio hi\.wav lasts"):
        speech.from_alignment(wav, CLIP_ALIGN)


def test_timeline_json_and_tsv(tmp_path):
    utt = speech.say_text("hello world")
    speech.write_timeline(tmp_path / "t.json", utt, sound_file="hello.wav")
    data = json.loads((tmp_path / "t.json").read_text())
    assert data["metadata"]["soundFile"] == "hello.wav"
    assert [r["phone"] for r in data["phones"]] == list(utt.labels)
    assert data["phones"][1]["visemeClass"] == "velar"  # HH
    phones, words = speech.read_timeline(tmp_path / "t.json")
    assert [p.label for p in phones] == list(utt.labels) and len(words) == 2
    speech.write_timeline(tmp_path / "t.tsv", utt)
    lines = (tmp_path / "t.tsv").read_text().splitlines()
    assert lines[0] == "start\tend\tphone\tviseme_class" and len(lines) == len(utt.phones) + 1


def test_utterance_rejects_bad_phones():
    audio = np.zeros(1000, np.float32)
    with pytest.raises(ValueError, match="unknown phone 'XX'"):
        Utterance(audio, 1000, (Interval("XX", 0.0, 1.0),))
    with pytest.raises(ValueError, match="expected to cover the audio"):
        Utterance(audio, 1000, (Interval("SIL", 0.0, 0.5),))


# ------------------------------------------------------------------------------- command line


def run_cli(*args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "jaxtalk.speech", *args], capture_output=True, text=True, timeout=120, cwd=cwd
    )


def test_cli_text_to_wav_and_timeline(tmp_path):
    proc = run_cli("Hello world", "--out", str(tmp_path / "h.wav"), "--timeline", str(tmp_path / "h.json"))
    assert proc.returncode == 0, proc.stderr
    assert "HH" in proc.stdout and "velar" in proc.stdout
    audio, rate = speech.read_audio(tmp_path / "h.wav")
    data = json.loads((tmp_path / "h.json").read_text())
    assert abs(len(audio) / rate - data["metadata"]["duration"]) < 1e-3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.json", "h.wav"]


def test_cli_audio_with_alignment(tmp_path):
    proc = run_cli(
        "--audio", str(CLIP), "--alignment", str(CLIP_ALIGN), "--timeline", str(tmp_path / "g.tsv"), "-q"
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "g.tsv").read_text().splitlines()[1].startswith("0.0000\t")


@pytest.mark.parametrize(
    "args, match",
    [
        (["", "--out", "x.wav"], "text: expected something to say"),
        (["hi", "--out", "x.mp3"], "--out: expected a .wav"),
        (["hi", "--timeline", "x.csv"], "--timeline: expected a .json or .tsv"),
        (["hi", "--voice", "zz-none"], "no voice 'zz-none'"),
        (["--audio", "nope.wav", "--alignment", "nope.lab"], "nope.wav: audio file not found"),
        (["--audio", "x.wav"], "--audio goes with --alignment or --transcript"),
        (["--audio", "x.wav", "--alignment", "a.lab", "--transcript", "hi"], "not both"),
        (["hi", "--out", "missing-dir/x.wav"], "does not exist"),
        (
            ["hi", "--out", "x.wav", "--cues", "nodir/c.json"],
            "--cues nodir/c.json: the folder nodir does not exist",
        ),
        (["hi", "--out", "x.wav", "--timeline", "nodir/t.json"], "--timeline nodir/t.json: the folder"),
        (["hi", "--audio", "x.wav", "--transcript", "hi"], "text and --audio can't both be given"),
        (["hi", "--rate", "quick"], "argument --rate: invalid int value: 'quick'"),
    ],
)
def test_cli_bad_input_is_one_clear_line(tmp_path, args, match):
    proc = run_cli(*args, cwd=tmp_path)
    assert proc.returncode == 2
    assert match in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_cli_writes_all_its_files_or_none(tmp_path):
    """An existing cue file refuses the whole command: the WAV and timeline are not written
    either; with --force all three are, and the timeline and cues end where the audio does."""
    import json

    import soundfile

    (tmp_path / "c.json").write_text("mine")
    args = ["Bob bought a big map", "--out", "x.wav", "--timeline", "t.json", "--cues", "c.json"]
    proc = run_cli(*args, cwd=tmp_path)
    assert proc.returncode == 2 and "c.json: exists already" in proc.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["c.json"] and (tmp_path / "c.json").read_text() == "mine"
    assert run_cli(*args, "--force", "-q", cwd=tmp_path).returncode == 0
    audio = soundfile.info(str(tmp_path / "x.wav")).duration
    timeline = json.loads((tmp_path / "t.json").read_text())
    cues = json.loads((tmp_path / "c.json").read_text())
    assert abs(timeline["phones"][-1]["end"] - audio) < 0.002
    assert (
        abs(cues["metadata"]["duration"] - audio) < 0.011
        and cues["mouthCues"][-1]["end"] == cues["metadata"]["duration"]
    )
    assert (
        timeline["phones"][-1]["phone"] == "SIL"
        and timeline["phones"][-1]["end"] - timeline["phones"][-1]["start"] >= 0.199
    )


def test_cli_refuses_to_overwrite_without_force(tmp_path):
    out = tmp_path / "h.wav"
    out.write_bytes(b"precious")
    proc = run_cli("hi", "--out", str(out))
    assert proc.returncode != 0 and "exists already" in proc.stderr
    assert out.read_bytes() == b"precious"
    assert run_cli("hi", "--out", str(out), "--force").returncode == 0
    assert out.stat().st_size > 1000


# ------------------------------------------------------------------------------- forced alignment


def test_grid_transcript_from_id():
    assert speech.grid_transcript("bbaf2n") == "bin blue at f two now"
    assert speech.grid_transcript("SWWZ9S") == "set white with z nine soon"
    with pytest.raises(ValueError, match="GRID letters are a–z without w"):
        speech.grid_transcript("bbawzn")
    with pytest.raises(ValueError, match="six-letter GRID id"):
        speech.grid_transcript("bbaf2")


def test_stops_after_a_pause_get_a_closure_of_plausible_length():
    from jaxtalk.speech import forced
    from jaxtalk.speech.utterance import Interval

    iv = Interval
    phones = [iv("SIL", 0.0, 0.50), iv("B", 0.50, 0.54), iv("IH", 0.54, 0.60), iv("N", 0.60, 0.65),
              iv("SIL", 0.65, 0.69), iv("P", 0.69, 0.72), iv("AA", 0.72, 0.80), iv("T", 0.80, 0.83),
              iv("SIL", 0.83, 0.90), iv("K", 0.90, 1.30), iv("AA", 1.30, 1.40)]  # fmt: skip
    words = [iv("bin", 0.50, 0.65), iv("pot", 0.69, 0.83), iv("car", 0.90, 1.40)]
    out, new_words = forced._trim_closures(phones, words)
    # release-only B after a long pause: extended back to MIN_CLOSURE, the pause and word follow
    assert out[1].start == pytest.approx(0.54 - forced.MIN_CLOSURE) and out[0].end == out[1].start
    assert new_words[0].start == out[1].start
    # after a 40 ms pause the stop takes at most half of it
    assert out[5].start == pytest.approx(0.67) and out[4].end == pytest.approx(0.67)
    # a stop after a vowel is left alone; one stretched over the pause is cut to MAX_CLOSURE
    assert (out[7].start, out[7].end) == (0.80, 0.83)
    assert out[9].start == pytest.approx(1.30 - forced.MAX_CLOSURE) and new_words[2].start == out[9].start
    # still a tiling of the same span
    assert all(a.end == pytest.approx(b.start) for a, b in itertools.pairwise(out))


def test_stops_are_centred_on_their_closure_at_the_release_burst():
    from jaxtalk.speech import forced
    from jaxtalk.speech.utterance import Interval as iv

    rate = 16000
    rng = np.random.default_rng(0)
    t = np.arange(int(1.0 * rate)) / rate
    audio = 0.3 * np.sin(2 * np.pi * 180 * t) * (t < 0.40)  # a vowel, then the closure (silence)
    audio = audio + 1e-4 * rng.standard_normal(len(t))
    burst = 0.50
    release = (t >= burst) & (t < 0.56)
    audio[release] += 0.05 * rng.standard_normal(int(release.sum()))  # aspiration
    click = (t >= burst) & (t < burst + 0.005)
    audio[click] += 0.3 * rng.standard_normal(int(click.sum()))  # the burst
    audio += 0.3 * np.sin(2 * np.pi * 180 * t) * (t >= 0.56)  # the next vowel
    phones = [iv("AA", 0.0, 0.47), iv("P", 0.47, 0.56), iv("AA", 0.56, 0.80), iv("T", 0.80, 0.85),
              iv("SIL", 0.85, 1.0)]  # fmt: skip
    words = [iv("ap", 0.0, 0.56), iv("at", 0.56, 0.85)]
    out, new_words = forced._cut_at_bursts(phones, words, audio.astype(np.float32), rate)
    p = out[1]
    # the burst is found to the ms; the stop ends just after it and its closure is lengthened
    assert p.end == pytest.approx(burst + forced.BURST_RELEASE, abs=0.003)
    assert p.start == pytest.approx(burst - forced.BURST_CLOSURE, abs=0.003)
    assert 0.5 * (p.start + p.end) < burst - 0.015  # the centre lies in the closure
    # the neighbours and the words follow; the aspiration goes to the vowel
    assert out[0].end == p.start and out[2].start == p.end
    assert new_words[0].end == p.end and new_words[1].start == p.end
    # a stop without a burst (the T in steady voicing) is left alone
    assert (out[3].start, out[3].end) == (0.80, 0.85)
    assert all(a.end == pytest.approx(b.start) for a, b in itertools.pairwise(out))
    # nothing to find in silence
    same, _ = forced._cut_at_bursts(phones, words, np.zeros(rate, np.float32), rate)
    assert same == phones
    # two stops in a row ("at p"): each is cut at its own burst, the boundaries move once each
    audio = 0.3 * np.sin(2 * np.pi * 180 * t) * ((t < 0.33) | (t >= 0.60)) + 1e-4 * rng.standard_normal(
        len(t)
    )
    for b in (0.40, 0.55):
        click = (t >= b) & (t < b + 0.005)
        audio[click] += 0.3 * rng.standard_normal(int(click.sum()))
    phones = [iv("AE", 0.0, 0.35), iv("T", 0.35, 0.47), iv("P", 0.47, 0.60), iv("IY", 0.60, 1.0)]
    words = [iv("at", 0.0, 0.47), iv("p", 0.47, 1.0)]
    out, new_words = forced._cut_at_bursts(phones, words, audio.astype(np.float32), rate)
    assert out[1].end == pytest.approx(0.40 + forced.BURST_RELEASE, abs=0.003)
    assert out[2].start == out[1].end and out[2].end == pytest.approx(0.55 + forced.BURST_RELEASE, abs=0.003)
    assert new_words[0].end == out[1].end and new_words[1].start == out[2].start
    assert all(a.end == pytest.approx(b.start) for a, b in itertools.pairwise(out))


def test_forced_alignment_of_a_real_grid_clip():
    utt = speech.from_transcript(CLIP, "Bin blue, at F two now!")
    assert [w.label for w in utt.words] == ["bin", "blue", "at", "f", "two", "now"]
    ref = speech.read_grid_align(CLIP_ALIGN)
    errors = [abs(a.start - b.start) for a, b in zip(utt.words, ref, strict=True)]
    errors += [abs(a.end - b.end) for a, b in zip(utt.words, ref, strict=True)]
    assert np.median(errors) < 0.05, errors
    assert tiles(utt) and utt.sample_rate == 44100
    spoken = [p for p in utt.labels if p != "SIL"]
    assert spoken[:3] == ["B", "IH", "N"] and spoken[-2:] == ["N", "AW"]


def test_weak_forms_are_alternatives_to_the_dictionary_form():
    from jaxtalk.speech import forced

    decoder, _ = forced._get_decoder()
    assert decoder.lookup_word("at") == "AE T" and decoder.lookup_word("at(2)") == "AH T"
    forced._add_weak_forms(decoder)  # again: nothing added twice
    assert decoder.lookup_word("at(3)") is None
    # a word whose weak form CMUdict already has is left alone
    assert decoder.lookup_word("that(2)") == "DH AH T" and decoder.lookup_word("that(3)") is None


GRID_VIDEO = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "video"


@pytest.mark.skipif(not GRID_VIDEO.is_dir(), reason="the shared GRID s1 data is absent")
@pytest.mark.parametrize("uid, vowel", [("lbayzp", "AH"), ("swao4n", "AE"), ("bbaf2n", "AE")])
def test_the_audio_chooses_between_the_strong_and_the_weak_at(uid, vowel):
    """'lay blue at y zero please' says /ət/ in 30 ms; 'set white at o four now' a full /æt/."""
    utt = speech.from_transcript(GRID_VIDEO / f"{uid}.mpg", files.grid_transcript(uid))
    (at,) = [w for w in utt.words if w.label == "at"]
    inside = [p.label for p in utt.phones if at.start <= p.start < at.end]
    assert inside == [vowel, "T"], inside


def test_an_alignment_does_not_depend_on_what_was_aligned_before():
    """pocketsphinx carries state from one utterance to the next; every alignment starts a
    fresh stream, so it equals the alignment of a decoder that never saw anything else."""
    from jaxtalk.speech import forced

    grid = speech.from_transcript(CLIP, "bin blue at f two now")
    other = speech.say_text("Kick the ball straight and follow through.")
    forced.align(other.audio, other.sample_rate, "Kick the ball straight and follow through.")
    again = speech.from_transcript(CLIP, "bin blue at f two now")
    saved = dict(forced._decoders)
    forced._decoders.clear()  # a decoder that has aligned nothing yet
    try:
        fresh = speech.from_transcript(CLIP, "bin blue at f two now")
    finally:
        forced._decoders.clear()
        forced._decoders.update(saved)
    assert grid.phones == again.phones == fresh.phones and grid.words == fresh.words


def test_alignment_retries_with_wider_beams(monkeypatch):
    """Where the default beams find no path (half of a set of espeak-ng sentences did), the
    aligner retries with equal, then wider, beams; the result is the wider decoder's own."""
    from jaxtalk.speech import forced

    text = "Help the woman get back to her feet."
    utt = speech.say_text(text)
    plain = forced._passes
    tried = []

    def failing_default(decoder, pcm):
        beam = next(b for b, (d, _) in forced._decoders.items() if d is decoder)
        tried.append(beam)
        return None if beam in (None, forced.RETRY_BEAMS[0]) else plain(decoder, pcm)

    monkeypatch.setattr(forced, "_passes", failing_default)
    found = forced.align(utt.audio, utt.sample_rate, text)
    assert tried[:2] == [None, forced.RETRY_BEAMS[0]] and len(tried) > 2
    assert [w.label for w in found.words] == ["help", "the", "woman", "get", "back", "to", "her", "feet"]
    # against espeak-ng's own phone boundaries: paired by label, the spoken phones start within
    # a few frames of where the synthesiser put them (its stops have shorter closures than the
    # aligner gives them: `benchmarks/aligner.py --espeak`)
    a, b = [p.label for p in utt.phones], [p.label for p in found.phones]
    errors = [
        abs(found.phones[m.b + k].start - utt.phones[m.a + k].start)
        for m in difflib.SequenceMatcher(a=a, b=b, autojunk=False).get_matching_blocks()
        for k in range(m.size)
        if a[m.a + k] != "SIL"
    ]
    assert len(errors) >= 0.8 * sum(p != "SIL" for p in a) and np.median(errors) < 0.06, errors
    monkeypatch.setattr(forced, "_passes", lambda decoder, pcm: None)
    with pytest.raises(
        ValueError, match=r"does not fit the audio \(no alignment found, beams down to 1e-150"
    ):
        forced.align(utt.audio, utt.sample_rate, text)


def test_forced_alignment_adds_words_missing_from_the_dictionary(tmp_path):
    import soundfile

    utt = speech.say_text("the zorblaxian talking head")
    wav = tmp_path / "z.wav"
    soundfile.write(str(wav), utt.audio, utt.sample_rate)
    aligned = speech.from_transcript(wav, "the zorblaxian talking head")
    assert [w.label for w in aligned.words] == ["the", "zorblaxian", "talking", "head"]


def test_transcript_that_does_not_fit_the_audio():
    # wide beams force almost any words onto speech: what comes out is warned about by name
    for wrong, why in (
        ("place red by p seven soon", r"\d+ % of its phones got the 30 ms minimum, over 45 %"),
        ("a", r"1 phones for 0\.\d+ s of speech, \d+ ms each"),
    ):
        with pytest.warns(UserWarning, match=rf"bbaf2n\.mpg: the transcript may not fit the audio \({why}\)"):
            speech.from_transcript(CLIP, wrong)
    with pytest.raises(ValueError, match="does not fit the audio"):
        speech.from_transcript(CLIP, " ".join(["seven"] * 80))
    with pytest.raises(ValueError, match="transcript: expected words"):
        speech.from_transcript(CLIP, " ,.; ")


def test_cli_warning_is_one_line():
    proc = run_cli("--audio", str(CLIP), "--transcript", "place red by p seven soon", "-q")
    assert proc.returncode == 0
    (line,) = proc.stderr.splitlines()  # one line: no file, line number or source of Python's
    pattern = r"warning: bbaf2n\.mpg: the transcript may not fit the audio \(\d+ % of its phones got .*\)"
    assert re.fullmatch(pattern, line), line


def test_cli_audio_with_transcript(tmp_path):
    proc = run_cli(
        "--audio", str(CLIP), "--transcript", "bin blue at f two now", "--timeline", str(tmp_path / "t.json")
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "t.json").read_text())
    assert [w["word"] for w in data["words"]] == ["bin", "blue", "at", "f", "two", "now"]


# ------------------------------------------------------------------------------- system engines


@pytest.mark.parametrize("engine", ["flite", "festival"])
def test_system_engine(engine):
    from jaxtalk.speech import system

    if not system.available(engine):
        pytest.skip(f"{engine} is not installed on this machine")
    utt = speech.say_text("Bob bought purple marbles", engine=engine)
    spoken = [p for p in utt.labels if p != "SIL"]
    cmu = [p for w in "bob bought purple marbles".split() for p in files.dictionary_phones(w)]
    assert difflib.SequenceMatcher(a=spoken, b=cmu).ratio() > 0.85, spoken
    assert tiles(utt) and utt.duration > 1.0


@pytest.mark.parametrize("engine", ["flite", "festival"])
def test_system_engine_missing_is_a_clear_error(engine, monkeypatch):

    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(RuntimeError, match=f"{engine}: not installed.*apt-get install {engine}"):
        speech.say_text("hi", engine=engine)


def test_unknown_engine():
    with pytest.raises(ValueError, match="engine: expected one of espeak, flite, festival"):
        speech.say_text("hi", engine="sam")


def test_synthetic_speech_ends_with_a_rest_tail():
    """TTS stops within a few ms of the last phone; the utterance gets 0.2 s of silence, in the
    audio and the phones alike."""
    from jaxtalk.speech.utterance import REST_TAIL

    raw = speech.synthesize("Bob bought a big map")
    utt = speech.say_text("Bob bought a big map")
    last = utt.phones[-1]
    assert last.label == "SIL" and last.duration >= REST_TAIL - 1 / utt.sample_rate
    assert abs(last.end - utt.duration) < 1e-9 and utt.duration > raw.duration
    n = len(raw.audio)
    assert np.array_equal(utt.audio[:n], raw.audio) and not utt.audio[n:].any()
    assert utt.phones[:-1] == raw.phones[:-1] and utt.words == raw.words


def test_ending_at_rest_pads_extends_or_leaves_alone():
    from jaxtalk.speech.utterance import Interval, Utterance, ending_at_rest

    def utt(labels_ends):
        phones, t = [], 0.0
        for label, end in labels_ends:
            phones.append(Interval(label, t, end))
            t = end
        return Utterance(np.ones(round(t * 1000), np.float32), 1000, tuple(phones))

    spoken = ending_at_rest(utt([("SIL", 0.1), ("B", 0.2), ("AA", 0.4)]))  # ends on a vowel
    assert spoken.labels == ("SIL", "B", "AA", "SIL") and spoken.phones[-1] == Interval("SIL", 0.4, 0.6)
    assert len(spoken.audio) == 600 and not spoken.audio[400:].any()
    short = ending_at_rest(utt([("AA", 0.3), ("SIL", 0.35)]))  # 50 ms of silence: lengthened
    assert short.labels == ("AA", "SIL") and short.phones[-1] == Interval("SIL", 0.3, 0.5)
    long = utt([("AA", 0.3), ("SIL", 0.6)])  # enough already
    assert ending_at_rest(long) is long
