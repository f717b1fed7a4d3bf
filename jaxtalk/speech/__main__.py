"""``python -m jaxtalk.speech``: text or recorded speech → audio + a timeline of phones and visemes.

Examples::

    python -m jaxtalk.speech "Hello world" --out hello.wav --timeline hello.json
    python -m jaxtalk.speech --audio me.wav --alignment me.TextGrid --timeline me.tsv
    python -m jaxtalk.speech --audio me.wav --transcript "what I said" --timeline me.json
    python -m jaxtalk.speech "Hello there" --out hello.wav --cues hello.json --extended-shapes GX

Writes the audio (WAV), the timeline (JSON, or TSV for any other suffix) and Rhubarb Lip Sync's
mouth cues (TSV, XML, JSON or Moho DAT; ``-`` for standard output), and prints a table of the
phones to the terminal. Every file is written atomically. With ``--machine-readable`` the status
messages on stderr are JSON lines, as Rhubarb's ``--machineReadable`` ones.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxtalk import _cli, _events, _io, cues
from jaxtalk import phones as _phones
from jaxtalk.speech import espeak, files


class _Parser(_cli.Parser):
    """Usage errors as a failure event when the output is machine-readable."""

    events: _events.Events | None = None

    def error(self, message: str):
        if self.events is not None and self.events.machine_readable:
            self.events.failure(message)
            raise SystemExit(2)
        super().error(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="python -m jaxtalk.speech", description=__doc__.split("\n")[0])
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
    c = p.add_argument_group("mouth cues (Rhubarb Lip Sync's formats)")
    c.add_argument("--cues", help="cue file to write: .tsv, .xml, .json or .dat (- for standard output)")
    c.add_argument(
        "--cues-format", choices=cues.FORMATS, help="its format (default: from the suffix; tsv for -)"
    )
    c.add_argument(
        "--cues-from",
        choices=("lips", "phones"),
        default="lips",
        help="lips: the shape nearest the head's coarticulated lips (default); phones: the phone labels",
    )
    c.add_argument(
        "--extended-shapes",
        default="GHX",
        metavar="SHAPES",
        help='which of the extended shapes G, H, X to use (default GHX; "" for A-F only)',
    )
    c.add_argument("--cue-map", metavar="TOML", help="phone -> shape table (default: the one jaxtalk ships)")
    c.add_argument("--head", help="head whose lips drive --cues-from lips (default: the default head)")
    c.add_argument(
        "--dat-fps", type=float, default=24.0, help="frame rate of a .dat file (24 ... 100, default 24)"
    )
    c.add_argument(
        "--dat-preston-blair", action="store_true", help="Preston Blair's shape names in a .dat file"
    )
    p.add_argument(
        "--machine-readable",
        action="store_true",
        help="status messages on stderr as JSON lines (start, progress, success, failure, log)",
    )
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.add_argument("-q", "--quiet", action="store_true", help="do not print the phone table")
    return p


def _utterance(args, parser):
    if args.audio or args.alignment or args.transcript:
        if args.text:
            parser.error("text and --audio can't both be given: say a text, or use a recording")
        if args.alignment and args.transcript:
            parser.error("give --alignment or --transcript, not both")
        if not args.audio or not (args.alignment or args.transcript):
            parser.error("--audio goes with --alignment or --transcript (and they with --audio)")
        if args.transcript:
            from jaxtalk.speech import forced

            return forced.align_file(args.audio, args.transcript)
        return files.from_alignment(args.audio, args.alignment, tier=args.tier)
    if args.text is None:
        parser.error("nothing to do: give text to speak, or --audio and --alignment")
    from jaxtalk import speech

    return speech.say_text(args.text, engine=args.engine, voice=args.voice, rate=args.rate, pitch=args.pitch)


def _write_wav(tmp, utt) -> None:
    import soundfile

    soundfile.write(str(tmp), utt.audio, utt.sample_rate, subtype="PCM_16", format="WAV")


def _check_cue_options(args, parser) -> None:
    try:
        cues.format_of(args.cues, args.cues_format)
        cues.check_extended(args.extended_shapes, where="--extended-shapes")
        cues.check_dat_fps(args.dat_fps, where="--dat-fps")
    except ValueError as err:
        parser.error(str(err))
    if args.cues == "-" and not args.quiet:
        args.quiet = True  # standard output holds the cues, not the phone table


def _write_cues(args, utt, events, path) -> None:
    table = cues.load_cue_map(args.cue_map)
    if args.cues_from == "lips":
        made = cues.mouth_cues(utt, args.head, cue_map=table, extended_shapes=args.extended_shapes)
    else:
        made = cues.from_phones(utt.phones, utt.duration, cue_map=table, extended_shapes=args.extended_shapes)
    events.progress(0.9)
    sound = args.audio or args.out or ""
    cues.write(
        path,
        made,
        args.cues_format,
        overwrite=True,
        sound_file=str(Path(sound).absolute()) if sound else "",
        extended_shapes=args.extended_shapes,
        dat_fps=args.dat_fps,
        preston_blair=args.dat_preston_blair,
    )


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    events = _events.Events("--machine-readable" in argv)
    parser.events = events
    events.capture_warnings()
    args = parser.parse_args(argv)
    if args.timeline and Path(args.timeline).suffix.lower() not in (".json", ".tsv"):
        parser.error(f"--timeline: expected a .json or .tsv file name, got {args.timeline!r}")
    if args.cues:
        _check_cue_options(args, parser)
    elif args.cues_format or args.dat_preston_blair or args.cue_map:
        parser.error("--cues-format, --cue-map and --dat-preston-blair go with --cues")
    if args.out and not args.out.lower().endswith(".wav"):
        parser.error(f"--out: expected a .wav file name, got {args.out!r}")
    events.start(args.audio, **({"text": args.text} if args.text else {}))
    events.progress(0.0)
    try:
        with _io.Outputs(overwrite=args.force) as out:
            # every output claimed before any work: a path that cannot be written fails at once,
            # and the files appear together or not at all
            wav = out.file(args.out, "--out") if args.out else None
            timeline = out.file(args.timeline, "--timeline") if args.timeline else None
            cue_file = out.file(args.cues, "--cues") if args.cues and args.cues != "-" else args.cues
            utt = _utterance(args, parser)
            events.progress(0.5)
            if wav is not None:
                _write_wav(wav, utt)
            if timeline is not None:
                files.write_timeline(timeline, utt, sound_file=args.out)
            events.progress(0.7)
            if args.cues:
                _write_cues(args, utt, events, cue_file)
    except (ValueError, RuntimeError, OSError) as err:
        events.failure(str(err))
        return 2
    events.progress(1.0)
    if not args.quiet:
        print(f"{utt.source}: {utt.duration:.3f} s, {len(utt.phones)} phones, {len(utt.words)} words")
        print(f"{'start':>8} {'end':>8}  {'phone':5} viseme class")
        for p in utt.phones:
            print(f"{p.start:8.3f} {p.end:8.3f}  {p.label:5} {_phones.CLASS_OF[p.label]}")
    events.success()
    return 0


if __name__ == "__main__":
    sys.exit(main())
