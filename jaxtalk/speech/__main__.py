"""``python -m jaxtalk.speech``: text or recorded speech → audio + a timeline of phones and visemes.

Examples::

    python -m jaxtalk.speech "Hello world" --out hello.wav --timeline hello.json
    python -m jaxtalk.speech --audio me.wav --alignment me.TextGrid --timeline me.tsv
    python -m jaxtalk.speech --audio me.wav --transcript "what I said" --timeline me.json

Writes the audio (WAV) and the timeline (JSON, or TSV for any other suffix) and prints a table
of the phones to the terminal. Every file is written atomically.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxtalk import _io
from jaxtalk import phones as _phones
from jaxtalk.speech import alignment, espeak


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m jaxtalk.speech", description=__doc__.split("\n")[0])
    p.add_argument("text", nargs="?", help="text to speak with espeak-ng")
    p.add_argument("--audio", help="your own recording (WAV, FLAC, or any file ffmpeg reads)")
    p.add_argument("--alignment", help="phone alignment of --audio: .TextGrid, .lab or GRID .align")
    p.add_argument("--transcript", help="what --audio says: force-aligned with pocketsphinx")
    p.add_argument("--tier", help="TextGrid tier holding the phones (default: detected)")
    p.add_argument(
        "--engine",
        default="espeak",
        choices=("espeak", "flite", "festival"),
        help="TTS engine: espeak (embedded, default), or flite / festival if installed",
    )
    p.add_argument("--voice", default=None, help="voice (espeak-ng default en-us; flite -voice)")
    p.add_argument("--rate", type=int, default=espeak.DEFAULT_RATE, help="words per minute (default 175)")
    p.add_argument("--pitch", type=int, default=espeak.DEFAULT_PITCH, help="0 … 100 (default 50)")
    p.add_argument("--out", "-o", help="WAV file to write the audio to")
    p.add_argument("--timeline", help="timeline to write: .json, or .tsv")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("-q", "--quiet", action="store_true", help="do not print the phone table")
    return p


def _utterance(args, parser):
    if args.audio or args.alignment or args.transcript:
        if args.text:
            parser.error("give either text to speak, or --audio with --alignment or --transcript, not both")
        if args.alignment and args.transcript:
            parser.error("give --alignment or --transcript, not both")
        if not args.audio or not (args.alignment or args.transcript):
            parser.error("--audio goes with --alignment or --transcript (and they with --audio)")
        if args.transcript:
            from jaxtalk.speech import aligner

            return aligner.align_file(args.audio, args.transcript)
        return alignment.from_alignment(args.audio, args.alignment, tier=args.tier)
    if args.text is None:
        parser.error("nothing to do: give text to speak, or --audio and --alignment")
    from jaxtalk import speech

    return speech.say_text(args.text, engine=args.engine, voice=args.voice, rate=args.rate, pitch=args.pitch)


def _write_wav(path: str, utt, force: bool) -> None:
    import soundfile

    if not path.lower().endswith(".wav"):
        raise ValueError(f"--out: expected a .wav file name, got {path!r}")
    with _io.atomic_path(path, overwrite=force) as tmp:
        soundfile.write(str(tmp), utt.audio, utt.sample_rate, subtype="PCM_16", format="WAV")


def main(argv: list[str] | None = None) -> int:
    _io.plain_warnings()
    parser = _parser()
    args = parser.parse_args(argv)
    if args.timeline and Path(args.timeline).suffix.lower() not in (".json", ".tsv"):
        parser.error(f"--timeline: expected a .json or .tsv file name, got {args.timeline!r}")
    try:
        utt = _utterance(args, parser)
        if args.out:
            _write_wav(args.out, utt, args.force)
        if args.timeline:
            with _io.atomic_path(args.timeline, overwrite=args.force) as tmp:
                alignment.write_timeline(tmp, utt, sound_file=args.out)
    except (ValueError, RuntimeError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"{utt.source}: {utt.duration:.3f} s, {len(utt.phones)} phones, {len(utt.words)} words")
        print(f"{'start':>8} {'end':>8}  {'phone':5} viseme class")
        for p in utt.phones:
            print(f"{p.start:8.3f} {p.end:8.3f}  {p.label:5} {_phones.CLASS_OF[p.label]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
