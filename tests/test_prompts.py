"""Reading scripts (``capture prompts``) and finding their sentences in one take (`capture.script`),
on the shipped sentence list and on real speech (espeak-ng's, with pauses, a false start, a
re-read, a skipped sentence and one off the script)."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter

import numpy as np
import pytest

from jaxtalk import phones, speech
from jaxtalk.capture import prompts, script
from jaxtalk.speech.files import dictionary_phones


@pytest.fixture(scope="module")
def candidates():
    return [prompts.sentence(t) for t in prompts.read_sentences()]


def _recount(texts) -> Counter:
    """Phones of `texts` counted afresh from the dictionary, word by word."""
    c: Counter = Counter()
    for t in texts:
        for w in t.lower().replace(",", " ").replace(".", " ").replace("?", " ").replace("!", " ").split():
            c.update(p for p in dictionary_phones(w.strip("'")) if p != phones.SILENCE)
    return c


def test_the_shipped_list_states_its_licence_and_covers_every_phone(candidates):
    head = prompts.SENTENCES.read_text().splitlines()[:4]
    assert any("MIT" in line for line in head)
    assert len(candidates) >= 200
    said = Counter()
    for s in candidates:
        said.update(s.phones)
    spoken = [p for p in phones.VISEMES if p != phones.SILENCE]
    assert min(said[p] for p in spoken) >= 10, {p: said[p] for p in spoken if said[p] < 10}


def test_the_cover_says_every_phone_as_often_as_asked(candidates):
    need = prompts.needs()
    assert need["B"] == need["AA"] == 8 and need["ZH"] == 5
    chosen = prompts.choose(candidates, need)
    assert chosen.short == {}
    counts = _recount(s.text for s in chosen.sentences)
    assert all(counts[p] >= n for p, n in need.items()), {
        p: counts[p] for p, n in need.items() if counts[p] < n
    }
    # greedy on phones per second: far fewer sentences than the list, and none of them twice
    assert len(chosen.sentences) < len(candidates) / 4
    assert len({s.text for s in chosen.sentences}) == len(chosen.sentences)
    assert chosen.seconds == pytest.approx(sum(s.words / 2.5 + 1.0 for s in chosen.sentences))
    more = prompts.choose(candidates, prompts.needs(8))
    assert more.seconds > chosen.seconds and more.short == {}


def test_minutes_fill_the_script_up_to_its_length(candidates):
    need = prompts.needs()
    chosen = prompts.choose(candidates, need, minutes=4)
    assert 4 * 60 - max(s.seconds for s in candidates) < chosen.seconds <= 4 * 60
    assert chosen.short == {}
    with pytest.raises(ValueError, match=r"--minutes: covering every phone as asked takes \d\.\d minutes"):
        prompts.choose(candidates, need, minutes=0.2)


def test_a_list_without_a_phone_leaves_it_short(candidates):
    no_zh = [s for s in candidates if s.phones["ZH"] == 0]
    chosen = prompts.choose(no_zh, prompts.needs())
    assert chosen.short == {"ZH": 0}


def test_prompts_command_writes_a_script_that_reads_back(tmp_path):
    out = tmp_path / "prompts.txt"
    run = [sys.executable, "-m", "jaxtalk.capture", "prompts", "--minutes", "2", "--out", str(out)]
    proc = subprocess.run(run, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "sentences, about" in proc.stdout and "minutes read aloud" in proc.stdout
    text = out.read_text()
    assert text.startswith("# jaxtalk reading script:") and "MIT" in text
    read = script.read_script(out)
    body = [line for line in text.splitlines() if line and not line.startswith("#")]
    assert [p.text for p in read] == body
    assert 1.5 <= sum(len(p.text.split()) / 2.5 + 1.0 for p in read) / 60 <= 2.0


def test_prompts_command_errors_and_own_list(tmp_path, capsys):
    from jaxtalk.capture.__main__ import main

    out = tmp_path / "prompts.txt"
    out.write_text("mine\n")
    assert main(["prompts", "--out", str(out)]) == 2
    assert "exists already (use --force" in capsys.readouterr().err and out.read_text() == "mine\n"
    with pytest.raises(SystemExit):
        main(["prompts", "--at-least", "0", "--out", str(tmp_path / "x.txt")])
    assert "--at-least: expected at least 1" in capsys.readouterr().err
    assert main(["prompts", "--minutes", "0.1", "--out", str(tmp_path / "y.txt")]) == 2
    assert "takes 1.1 minutes of reading" in capsys.readouterr().err and not (tmp_path / "y.txt").exists()
    own = tmp_path / "mine.txt"
    own.write_text("A cat sat.\nThe dog ran.\n")
    assert main(["prompts", "--sentences", str(own), "--out", str(tmp_path / "z.txt"), "-q"]) == 0
    assert "warning: the list says ZH only 0 times" in capsys.readouterr().err
    assert f"from {own}" in (tmp_path / "z.txt").read_text()


def test_sentence_list_and_script_errors_name_the_file_and_line(tmp_path):
    dup = tmp_path / "dup.txt"
    dup.write_text("# a list\nOne two three.\nFour five.\none  two three.\n")
    with pytest.raises(ValueError, match=r"dup\.txt, line 4: the sentence of line 2 again"):
        prompts.read_sentences(dup)
    bad = tmp_path / "bad.txt"
    bad.write_text("# script\nA fine day.\n!!!\n")
    with pytest.raises(ValueError, match=r"bad\.txt, line 3: expected a sentence to read, got '!!!'"):
        script.read_script(bad)
    empty = tmp_path / "empty.txt"
    empty.write_text("# only comments\n\n")
    with pytest.raises(ValueError, match=r"empty\.txt: the script has no sentences"):
        script.read_script(empty)
    with pytest.raises(ValueError, match=r"nothing\.txt: script not found"):
        script.read_script(tmp_path / "nothing.txt")


def test_speech_spans_are_cut_at_the_pauses():
    rate = 16000
    rng = np.random.default_rng(0)
    parts, truth, t = [], [], 0.0
    for speech_s, pause_s in ((1.2, 0.8), (0.6, 0.2), (0.9, 1.5), (0.1, 0.7), (1.0, 0.6)):
        n = int(speech_s * rate)
        burst = np.sin(2 * np.pi * 180 * np.arange(n) / rate) * 0.3 * (1 + 0.5 * np.sin(np.arange(n) / 900))
        parts += [burst, np.zeros(int(pause_s * rate))]
        truth.append((t, t + speech_s))
        t += speech_s + pause_s
    audio = np.concatenate(parts) + rng.normal(0, 0.002, sum(len(p) for p in parts))
    spans = script.speech_spans(audio, rate)
    # the 0.2 s pause is inside a sentence (joined); the 0.1 s burst is too short to be speech
    want = [truth[0], (truth[1][0], truth[2][1]), truth[4]]
    assert len(spans) == 3
    for (a, b), (x, y) in zip(spans, want, strict=True):
        assert abs(a - x) < 0.04 and abs(b - y) < 0.04
    assert script.speech_spans(np.zeros(rate), rate) == []


@pytest.fixture(scope="module")
def take():
    """espeak-ng reading a script of five sentences (lines 2–6 of its file) with pauses, in one
    recording: line 2; a false start of line 3, then line 3; line 4 skipped; line 5; a sentence off
    the script; line 6; line 2 read again."""
    lines = ["Bob may pay a big bill by May.", "Five fine vans have a view of the valley.",
             "The boy found a noisy toy in the soil.", "She chose a cheap chair for the kitchen.",
             "Think through the theory three times."]  # fmt: skip
    said = {t: speech.say_text(t) for t in [*lines, "Zebras graze on the hazy hills."]}
    rate = said[lines[0]].sample_rate
    gap = np.zeros(int(0.9 * rate), np.float32)
    order = [lines[0], "start:" + lines[1], lines[1], lines[3], "Zebras graze on the hazy hills.", lines[4],
             lines[0]]  # fmt: skip
    pieces, where, t = [gap], [], len(gap) / rate
    for item in order:
        if item.startswith("start:"):
            utt = said[item[6:]]
            first_word = next(w for w in utt.words if w.label != phones.SILENCE)
            a = utt.audio[int(first_word.start * rate) : int(first_word.end * rate)]
        else:
            utt = said[item]
            spoken = [p for p in utt.phones if p.label != phones.SILENCE]
            a = utt.audio[int(spoken[0].start * rate) : int(spoken[-1].end * rate)]
        where.append((item, t, t + len(a) / rate))
        pieces += [a.astype(np.float32), gap]
        t += (len(a) + len(gap)) / rate
    audio = np.concatenate(pieces) + np.random.default_rng(1).normal(0, 1e-3, sum(map(len, pieces)))
    prompts_ = [script.Prompt(k + 2, text) for k, text in enumerate(lines)]
    return audio.astype(np.float32), rate, prompts_, where


def test_find_prompts_in_one_take(take):
    audio, rate, prompts_, where = take
    found = script.find_prompts(audio, rate, prompts_, source="take.wav")
    # line 2 read twice, at the start and at the end: the reading that fits better is kept (the
    # later where they fit alike), the other is left out
    kept = next(f for f in found.found if f.prompt.line == 2)
    assert [f.prompt.line for f in found.replaced] == [2]
    assert kept.score >= found.replaced[0].score
    assert {round(kept.speech[0]), round(found.replaced[0].speech[0])} == {
        round(where[0][1]),
        round(where[-1][1]),
    }
    assert [f.prompt.line for f in found.found if f.prompt.line != 2] == [3, 5, 6]
    true = {item: (a, b) for item, a, b in where}
    for f in found.found:
        a, b = (
            true[f.prompt.text]
            if f.prompt.line != 2
            else next((x, y) for _, x, y in (where[0], where[-1]) if abs(x - f.speech[0]) < 0.5)
        )
        assert abs(f.speech[0] - a) < 0.1 and abs(f.speech[1] - b) < 0.1, (f.prompt, f.speech, (a, b))
        assert f.clip[0] <= f.speech[0] and f.clip[1] >= f.speech[1]
        spoken = [p.label for p in f.utterance.phones if p.label != phones.SILENCE]
        assert len(spoken) >= 15
    # the false start and the sentence off the script fit nothing; line 4 was never read
    starts = sorted(a for a, _ in found.unmatched)
    assert len(starts) == 2
    assert abs(starts[0] - true["start:" + prompts_[1].text][0]) < 0.1
    assert abs(starts[1] - true["Zebras graze on the hazy hills."][0]) < 0.1
    assert 4 not in [f.prompt.line for f in found.found] and found.next == len(prompts_)
