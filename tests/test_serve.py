"""The server over real HTTP: ``python -m jaxtalk.serve`` on loopback (the `server` fixture of
conftest.py), its API, its errors, its queue and its streams."""

import io
import json
import subprocess
import sys
import time

import numpy as np
import pytest

httpx = pytest.importorskip("httpx")

from jaxtalk import speech  # noqa: E402
from jaxtalk.render import is_complete, write_wav  # noqa: E402
from jaxtalk.serve import Fragments  # noqa: E402


def _timeline(response) -> dict:
    return json.loads(response.headers["x-jaxtalk-timeline"])


def _decoded_frames(path) -> int:
    import imageio_ffmpeg

    out = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-v", "error", "-i", str(path), "-map", "0:v:0",
                          "-fps_mode", "passthrough", "-f", "framemd5", "-"], capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 0, out.stderr
    return sum(1 for line in out.stdout.splitlines() if line and not line.startswith("#"))


def test_health_heads_and_voices(server):
    url, _ = server
    health = httpx.get(f"{url}/api/health").json()
    assert health["status"] == "ok" and health["heads"] == ["grid-s1"] and health["capacity"] == 4
    heads = httpx.get(f"{url}/api/heads").json()
    assert heads["default"] == "grid-s1" and heads["default_mode"] == "samples"
    (head,) = heads["heads"]
    assert head["size"] == [256, 256] and head["visemes"] >= 20 and head["samples"] > head["visemes"]
    assert head["living"] is True and "path" not in head  # a head is a name, never a folder
    assert "footage" not in head["modes"] and head["default_mode"] == "samples"  # it keeps no footage
    voices = httpx.get(f"{url}/api/voices").json()
    ids = [v["id"] for v in voices["voices"]]
    assert ids[0] == voices["default"] == "en-us" and "en" in ids
    assert voices["max_chars"] == 300 and voices["max_upload"] == 2**20


def test_page_and_its_files_are_served_without_a_cdn(server):
    url, _ = server
    page = httpx.get(f"{url}/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "http://" not in page.text and "https://" not in page.text  # nothing from elsewhere
    for name in ("app.js", "style.css"):
        r = httpx.get(f"{url}/static/{name}")
        assert r.status_code == 200 and len(r.text) > 500
        assert "https://" not in r.text


def test_binds_loopback_only_by_default(server):
    psutil = pytest.importorskip("psutil")
    _, pid = server
    listening = [
        c.laddr for c in psutil.Process(pid).net_connections("inet") if c.status == psutil.CONN_LISTEN
    ]
    assert listening and all(addr.ip == "127.0.0.1" for addr in listening)


def test_render_returns_a_whole_mp4_with_its_timeline(server, tmp_path):
    url, _ = server
    r = httpx.post(f"{url}/api/render", json={"text": "Bob bought a big map.", "seed": 3}, timeout=60)
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "video/mp4" and "attachment" in r.headers["content-disposition"]
    path = tmp_path / "r.mp4"
    path.write_bytes(r.content)
    assert is_complete(path)
    timeline = _timeline(r)
    labels = [p["phone"] for p in timeline["phones"]]
    assert labels[1:3] == ["B", "AA"] and "M" in labels  # "Bob … map"
    n = timeline["metadata"]["frames"]
    assert n == round(timeline["metadata"]["duration"] * 25)
    assert _decoded_frames(path) == n


def test_stream_arrives_in_fragments_and_plays_whole(server, tmp_path):
    url, _ = server
    pieces, firsts = [], None
    fragments = Fragments()
    body = {
        "text": "Please put the red box on the table by the window now.",
        "motion": "still",
        "blinks": "off",
    }
    with httpx.stream("POST", f"{url}/api/stream", json=body, timeout=60) as r:
        assert r.status_code == 200
        assert r.headers["x-jaxtalk-mime"].startswith('video/mp4; codecs="avc1.')
        timeline = _timeline(r)
        for piece in r.iter_bytes():
            pieces.append(piece)
            if fragments.feed(piece) and firsts is None:
                firsts = len(pieces)
    n = timeline["metadata"]["frames"]
    assert fragments.init and fragments.frames == n
    assert firsts is not None and len(pieces) > firsts  # the first frame came before the last bytes
    path = tmp_path / "s.mp4"
    path.write_bytes(b"".join(pieces))
    assert is_complete(path) and _decoded_frames(path) == n
    audio, rate = speech.read_audio(path)
    assert abs(len(audio) / rate - n / 25) < 0.1 and np.abs(audio).max() > 0.05  # the speech is in it


def test_a_still_stream_is_the_same_for_the_same_seed(server):
    url, _ = server
    body = {"text": "Five small fish.", "seed": 11}
    a = httpx.post(f"{url}/api/stream", json=body, timeout=60)
    b = httpx.post(f"{url}/api/stream", json=body, timeout=60)
    assert a.status_code == b.status_code == 200 and a.content == b.content


def _wav_and_lab(tmp_path, text="Bob bought a big map."):
    utt = speech.say_text(text)
    wav, lab = tmp_path / "me.wav", tmp_path / "me.lab"
    write_wav(wav, utt.audio, utt.sample_rate)
    speech.write_lab(lab, utt.phones)
    return utt, wav, lab


def test_render_an_uploaded_recording_with_its_alignment(server, tmp_path):
    url, _ = server
    utt, wav, lab = _wav_and_lab(tmp_path)
    files = {"audio": ("me.wav", wav.read_bytes(), "audio/wav"), "alignment": ("me.lab", lab.read_bytes())}
    r = httpx.post(f"{url}/api/render", files=files, timeout=60)
    assert r.status_code == 200, r.text
    got = [(p["phone"], round(p["start"], 3)) for p in _timeline(r)["phones"]]
    assert got == [(p.label, round(p.start, 3)) for p in utt.phones]


def test_stream_an_uploaded_recording_with_its_transcript(server, tmp_path):
    url, _ = server
    _, wav, _ = _wav_and_lab(tmp_path, "Bob bought a big map.")
    files = {"audio": ("me.wav", wav.read_bytes(), "audio/wav")}
    r = httpx.post(f"{url}/api/stream", files=files, data={"transcript": "bob bought a big map"}, timeout=60)
    assert r.status_code == 200, r.text
    assert [w["word"].lower() for w in _timeline(r)["words"]] == ["bob", "bought", "a", "big", "map"]


LONG = "word " * 61  # 305 characters, over the test server's 300


@pytest.mark.parametrize(
    ("body", "field", "says"),
    [
        ({"text": ""}, "text", "empty"),
        ({"text": "   "}, "text", "empty"),
        ({"text": LONG}, "text", "at most 300 characters"),
        ({"text": 5}, "text", "expected a string"),
        ({}, "text", "expected what to say"),
        ({"text": "hi", "voice": "klingon"}, "voice", "expected one of en-us"),
        ({"text": "hi", "head": "nobody"}, "head", "expected one of grid-s1"),
        ({"text": "hi", "head": "/etc/passwd"}, "head", "expected one of grid-s1"),
        ({"text": "hi", "mode": "cartoon"}, "mode", "expected one of auto, samples"),
        ({"text": "hi", "rate": 20}, "rate", "80 … 450"),
        ({"text": "hi", "rate": "fast"}, "rate", "whole number"),
        ({"text": "hi", "motion": "dance"}, "motion", "natural, still"),
        ({"text": "hi", "blinks": "sometimes"}, "blinks", "on or off"),
        ({"text": "hi", "seed": -1}, "seed", "≥ 0"),
        ({"text": "hi", "path": "/tmp"}, "path", "unknown field"),
        ({"text": "hi", "transcript": "hi"}, "transcript", "only goes with an audio upload"),
    ],
)
@pytest.mark.parametrize("endpoint", ["render", "stream"])
def test_bad_json_is_a_400_naming_the_field(server, endpoint, body, field, says):
    url, _ = server
    r = httpx.post(f"{url}/api/{endpoint}", json=body, timeout=30)
    assert r.status_code == 400
    error = r.json()
    assert error["field"] == field and says in error["error"] and error["error"].startswith(field)


def test_bodies_that_are_not_json_or_forms(server):
    url, _ = server
    r = httpx.post(f"{url}/api/render", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 400 and r.json()["field"] == "body" and "not valid JSON" in r.json()["error"]
    r = httpx.post(f"{url}/api/render", json=["hello"])
    assert r.status_code == 400 and "JSON object" in r.json()["error"]
    r = httpx.post(f"{url}/api/render", content=b"hello", headers={"content-type": "text/plain"})
    assert r.status_code == 415 and "application/json or multipart/form-data" in r.json()["error"]
    r = httpx.get(f"{url}/api/render")
    assert r.status_code == 405 and "error" in r.json()
    r = httpx.get(f"{url}/api/nothing")
    assert r.status_code == 404 and "/api/nothing" in r.json()["error"]


def test_bad_uploads_are_400s_naming_the_field(server, tmp_path):
    url, _ = server
    _, wav, lab = _wav_and_lab(tmp_path)
    audio = ("me.wav", wav.read_bytes(), "audio/wav")

    def post(files, data=None):
        r = httpx.post(f"{url}/api/render", files=files, data=data, timeout=30)
        assert r.status_code == 400, r.text
        return r.json()

    e = post({"audio": ("notes.txt", b"these are not samples " * 50, "text/plain")}, {"transcript": "hi"})
    assert e["field"] == "audio" and "'notes.txt'" in e["error"] and str(tmp_path) not in e["error"]
    e = post({"audio": ("empty.wav", b"", "audio/wav")}, {"transcript": "hi"})
    assert e["field"] == "audio" and "empty" in e["error"]
    e = post({"audio": audio})
    assert e["field"] == "transcript" and "transcript or an alignment" in e["error"]
    e = post({"audio": audio, "alignment": ("me.csv", lab.read_bytes())})
    assert e["field"] == "alignment" and ".TextGrid, .lab or .align" in e["error"]
    late = "\n".join(f"{k * 10_000_000} {(k + 1) * 10_000_000} AA" for k in range(9))  # 9 s of phones
    e = post({"audio": audio, "alignment": ("long.lab", late.encode())})
    assert e["field"] == "alignment" and "'long.lab'" in e["error"] and "runs to 9.000 s" in e["error"]
    e = post({"audio": audio, "alignment": ("bad.lab", b"0 oops AA\n")})
    assert e["field"] == "alignment" and "'bad.lab'" in e["error"]
    e = post({"audio": audio, "alignment": ("me.lab", lab.read_bytes())}, {"text": "hi"})
    assert e["field"] == "text" and "not both" in e["error"]


def test_an_upload_over_the_limit_is_a_413(server):
    url, _ = server
    big = io.BytesIO(b"\0" * (2**20 + 200_000))  # the test server takes 1 MB
    r = httpx.post(f"{url}/api/render", files={"audio": ("big.wav", big, "audio/wav")},
                   data={"transcript": "hi"}, timeout=30)  # fmt: skip
    assert r.status_code == 413 and r.json()["field"] == "audio" and "1 MB" in r.json()["error"]


def test_a_burst_beyond_the_queue_is_refused_with_429(server):
    import asyncio

    url, _ = server
    text = "Every morning she reads new books about far away places. " * 5  # ~20 s of speech each

    async def burst():
        async with httpx.AsyncClient(timeout=120) as client:
            return await asyncio.gather(
                *(client.post(f"{url}/api/render", json={"text": text}) for _ in range(8))
            )

    responses = asyncio.run(burst())
    codes = sorted(r.status_code for r in responses)
    refused = [r for r in responses if r.status_code == 429]
    assert set(codes) == {200, 429} and codes.count(200) >= 4, codes  # 2 workers + 2 waiting
    assert all(r.headers["retry-after"] == "1" and r.json()["error"].startswith("busy") for r in refused)
    assert all(is_complete_bytes(r.content) for r in responses if r.status_code == 200)


def is_complete_bytes(data: bytes) -> bool:
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "v.mp4"
        path.write_bytes(data)
        return is_complete(path)


def test_a_client_that_goes_away_stops_its_render(server):
    url, _ = server
    before = httpx.get(f"{url}/api/health").json()["served"]
    text = "They found five small fish in that quiet lake. " * 6  # 15 s of video, 2 s to make
    with httpx.stream("POST", f"{url}/api/stream", json={"text": text}, timeout=60) as r:
        assert r.status_code == 200
        next(r.iter_bytes())  # the init segment; then hang up
    deadline = time.monotonic() + 20
    while httpx.get(f"{url}/api/health").json()["busy"] and time.monotonic() < deadline:
        time.sleep(0.1)
    health = httpx.get(f"{url}/api/health").json()
    assert health["busy"] == 0
    # stopped before its last frame: counted as cancelled, not as a stream served
    assert health["served"]["cancelled"] == before["cancelled"] + 1
    assert health["served"]["stream"] == before["stream"]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--head", "/no/such/head"], "no such head folder"),
        (["--port", "0"], "port number 1 … 65535"),
        (["--workers", "0"], "positive whole number"),
    ],
)
def test_command_line_errors(args, says):
    out = subprocess.run(
        [sys.executable, "-m", "jaxtalk.serve", *args], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 2 and says in out.stderr and "Traceback" not in out.stderr


def test_a_voice_of_its_own_rate_refuses_a_rate(server):
    import shutil

    if shutil.which("flite") is None:
        pytest.skip("flite is not installed")
    url, _ = server
    voices = {v["id"]: v for v in httpx.get(f"{url}/api/voices").json()["voices"]}
    assert voices["flite"]["rate"] is False and voices["en-us"]["rate"] is True
    r = httpx.post(f"{url}/api/render", json={"text": "hi", "voice": "flite", "rate": 200})
    assert r.status_code == 400 and r.json()["field"] == "rate" and "its own rate" in r.json()["error"]
    r = httpx.post(f"{url}/api/stream", json={"text": "Bob bought a map.", "voice": "flite"}, timeout=60)
    assert r.status_code == 200 and json.loads(r.headers["x-jaxtalk-timeline"])["metadata"][
        "source"
    ].startswith("flite")
