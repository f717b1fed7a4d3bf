"""``python -m jaxtalk.capture build``: a head folder and lip tracks from videos with transcripts;
``python -m jaxtalk.capture idle``: a head's blinks, head motion and takes' postures, measured on its
videos; ``python -m jaxtalk.capture footage``: a head's takes kept by reference, for the ``footage``
mode.

Examples::

    # the default head, from GRID speaker s1 (transcripts from the corpus grammar)
    python -m jaxtalk.capture build --grid ../shared/data/grid_s1 --out jaxtalk/data/heads/grid-s1 \\
        --tracks tracks/grid-s1
    # your own videos
    python -m jaxtalk.capture build --video me1.mp4 --transcript "what I said first" \\
        --video me2.mp4 --transcript "and then this" --out my-head
    # a reading script that covers every viseme, then one take of you reading it
    python -m jaxtalk.capture prompts --minutes 3 --out prompts.txt
    python -m jaxtalk.capture build --video take.mp4 --script prompts.txt --out my-head
    # the blinks and head motion of an existing head, from the videos it was built from
    python -m jaxtalk.capture idle --head jaxtalk/data/heads/grid-s1 --grid ../shared/data/grid_s1
    # keep a head's footage (its takes by reference) for the renderer's footage mode
    python -m jaxtalk.capture footage --head my-head --video me1.mp4 --transcript "what I said first"
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from jaxtalk import _cli, _io

GRID_ATTRIBUTION = (
    "Built from speaker s1 of the GRID audio-visual sentence corpus: M. Cooke, J. Barker, "
    "S. Cunningham, X. Shao, 'An audio-visual corpus for speech perception and automatic speech "
    "recognition', J. Acoust. Soc. Am. 120:2421-2424, 2006."
)


def main(argv: list[str] | None = None) -> int:
    import warnings

    from jaxtalk.capture import tracking  # numpy only: dlib is imported when a tracker is made

    _io.plain_warnings()
    # the aligner and ffmpeg are started with subprocess (fork + exec at once): JAX's warning about
    # forks that keep running Python does not apply
    warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)

    parser = _cli.Parser(prog="python -m jaxtalk.capture", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build a head folder (and lip tracks) from videos")
    b.add_argument("--grid", type=Path, help="a GRID speaker folder (video/*.mpg; transcripts from the ids)")
    b.add_argument("--limit", type=int, help="use only the first N GRID videos")
    b.add_argument("--video", action="append", default=[], help="a video of the person speaking (repeatable)")
    b.add_argument("--transcript", action="append", default=[], help="what the matching --video says")
    b.add_argument(
        "--script", type=Path,
        help="a reading script (from `prompts`) that every --video reads, in one take or several",
    )  # fmt: skip
    b.add_argument("--out", required=True, type=Path, help="head folder to write")
    b.add_argument("--tracks", type=Path, help="folder for the lip tracks of every video")
    b.add_argument(
        "--size", type=int, default=256, help="side of the stabilised crop in pixels (default 256)"
    )
    b.add_argument("--name", help="name of the head (default: the output folder's name)")
    b.add_argument(
        "--cavity-redness", type=float, default=tracking.CAVITY_REDNESS,
        help="how much less red than the lips an open mouth's inside is, in (R-G)/(R+G+B) "
        "(default %(default)s)",
    )  # fmt: skip
    b.add_argument(
        "--cavity-darkness", type=float, default=tracking.CAVITY_DARKNESS,
        help="or how much darker, as a fraction of the lips' luminance (default %(default)s)",
    )  # fmt: skip
    b.add_argument(
        "--dlib-inner-lips", action="store_true",
        help="keep dlib's inner-lip landmarks as they are (they never quite close)",
    )  # fmt: skip
    b.add_argument(
        "--refine", action="store_true",
        help="refine the lip points by analysis-by-synthesis against a first build's own samples "
        "(about twice as long; frames it cannot fit keep dlib's, listed in build-report.json)",
    )  # fmt: skip
    b.add_argument(
        "--keep-pose", action="store_true",
        help="keep each viseme's plain stabilised crop (default: its outline by the ears is warped "
        "onto the usual one)",
    )  # fmt: skip
    b.add_argument(
        "--keep-background", action="store_true",
        help="keep each viseme's frame whole (default: its hair, background and shoulders are the "
        "silence frame's, so that they do not flicker between visemes)",
    )  # fmt: skip
    b.add_argument(
        "--samples", type=int, default=8,
        help="real frames kept per phone for the renderer's samples mode (default 8; 1: the viseme only)",
    )  # fmt: skip
    b.add_argument(
        "--keep-colour", action="store_true",
        help="keep each frame's own colour (default: every face is matched to the silence frame's)",
    )  # fmt: skip
    b.add_argument(
        "--allow-mixed", action="store_true",
        help="accept videos of another person than the first video's (refused by default)",
    )  # fmt: skip
    b.add_argument(
        "--strict", action="store_true",
        help="fail when the head lacks a bilabial, labiodental, open- or rounded-vowel viseme",
    )  # fmt: skip
    b.add_argument("--force", action="store_true", help="replace an existing head folder (and --tracks)")
    b.add_argument("-q", "--quiet", action="store_true")
    i = sub.add_parser(
        "idle",
        help="measure a head's blinks, head motion and takes' postures on its videos (writes idle.npz)",
    )
    _head_videos(i, "the head folder the videos built")
    i.add_argument("--force", action="store_true", help="replace the head's idle.npz")
    i.add_argument("-q", "--quiet", action="store_true")
    f = sub.add_parser(
        "footage", help="keep every tracked frame of a head's videos by reference (writes footage.npz)"
    )
    _head_videos(f, "the head folder the videos are of")
    f.add_argument("--skip-held-out", action="store_true",
                   help="leave out the videos of the sentences the head's fit holds out")  # fmt: skip
    f.add_argument("--force", action="store_true", help="replace the head's footage.npz")
    f.add_argument("-q", "--quiet", action="store_true")
    pr = sub.add_parser("prompts", help="write a reading script that covers every viseme")
    pr.add_argument("--out", required=True, type=Path, help="the script file to write")
    pr.add_argument("--minutes", type=float, help="fill the script up to about this reading time")
    pr.add_argument("--at-least", type=int, default=5,
                    help="times each phone is said (default 5; bilabials, open vowels 8)")  # fmt: skip
    pr.add_argument("--sentences", type=Path, help="choose from this list (one a line) instead of jaxtalk's")
    pr.add_argument("--force", action="store_true", help="replace an existing file")
    pr.add_argument("-q", "--quiet", action="store_true")
    args = parser.parse_args(argv)
    if args.command == "idle":
        return _idle(args, parser)
    if args.command == "footage":
        return _footage(args, parser)
    if args.command == "prompts":
        return _prompts(args, parser)
    if args.samples < 1:
        parser.error(f"--samples: expected at least 1, got {args.samples}")
    if args.size < 64:
        parser.error(f"--size: expected at least 64 pixels, got {args.size}")
    for opt in ("cavity_redness", "cavity_darkness"):
        value = getattr(args, opt)
        if not (0.0 < value < 1.0):
            parser.error(f"--{opt.replace('_', '-')}: expected a fraction in (0, 1), got {value}")
    sources, meta = _sources(args, parser)
    for path, _ in sources:
        if not path.is_file():
            print(f"error: {path}: video not found", file=sys.stderr)
            return 2
    found_script = None
    try:
        with _io.Outputs(overwrite=args.force) as out:
            # the head folder and the tracks appear together, complete, or not at all
            folder = out.folder(args.out, "--out", parents=True)
            tracks = out.folder(args.tracks, "--tracks", parents=True) if args.tracks else None
            from jaxtalk.capture.build import build_head

            if args.script is not None:
                sources, found_script = _find_script(args.script, [p for p, _ in sources], args.quiet)

            head, report = build_head(
                sources, size=args.size, name=args.name or args.out.name, tracks=tracks,
                progress=not args.quiet and sys.stderr.isatty(), **meta,
                lips=None if args.dlib_inner_lips else (args.cavity_redness, args.cavity_darkness),
                normalise_pose=not args.keep_pose, share_background=not args.keep_background,
                samples=args.samples, match_colour=not args.keep_colour, allow_mixed=args.allow_mixed,
                strict=args.strict, refine=args.refine,
            )  # fmt: skip
            head.save(folder)
            if found_script is not None:
                report["script"] = found_script
                _script_cover(found_script, report)
            _write_notes(folder, args, head, report, meta)
    except (ValueError, RuntimeError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        n_samples = len(head.phones) + sum(len(v) for v in head.samples.values())
        print(f"wrote {args.out}: {len(head.phones)} visemes, {n_samples} samples; "
              f"missing (borrowed): {report['missing_phones']}")  # fmt: skip
        print(f"tracked {report['tracked_fraction'] * 100:.2f} % of {report['frames']} frames")
        if report["refinement"] is not None:
            r = report["refinement"]
            kept = sum(len(v) for v in r["kept_dlib"].values())
            share = f"{r['refined_fraction'] * 100:.2f} % of {r['tracked_frames']} tracked frames"
            print(f"lips refined in {share}"
                  + (f"; {kept} kept dlib's (build-report.json: refinement)" if kept else ""))  # fmt: skip
        cover = report["coverage"]["phones"]
        few = sorted(p for p, c in cover.items() if p in head.phones and c["samples"] < 3)
        print(f"coverage: {len(head.phones)} of {len(cover)} visemes of their own"
              + (f"; under 3 samples: {', '.join(few)}" if few else ""))  # fmt: skip
        if report["coverage"]["borrowed"]:
            print("  borrowed: " + ", ".join(f"{p} from {cover[p]['borrows']} ({cover[p]['from_class']})"
                                             for p in report["coverage"]["borrowed"]))  # fmt: skip
        for key, what in (("centre", "at the frame nearest the centre"), ("apex", "at the apex frame")):
            closed = (report[f"bpm_closed_fraction_{key}"] or 0) * 100
            opened = (report[f"aa_ae_open_fraction_{key}"] or 0) * 100
            print(
                f"{what}: B/P/M closed in {closed:.1f} % of {report['bpm_occurrences']}, "
                f"AA/AE open in {opened:.1f} % of {report['aa_ae_occurrences']}"
            )
    return 0


def _write_notes(folder: Path, args, head, report: dict, meta: dict) -> None:
    """The build report, and the README of a head with an attribution, in the head folder."""
    (folder / "build-report.json").write_text(json.dumps(report, indent=1) + "\n")
    if meta["attribution"]:
        (folder / "README.md").write_text(
            f"# Head `{head.name}`\n\n{meta['source']}. Licence: {meta['licence']}.\n\n"
            f"{meta['attribution']}\n\n"
            "Rebuilt by `python -m jaxtalk.capture build "
            + ("--grid <GRID speaker folder>" if args.grid else "...")
            + f" --out {args.out.name}`; `build-report.json` records which sentence and frame each "
            "viseme came from and the tracking figures."
            + (
                " Every viseme keeps its face from its own frame and takes the hair, background and "
                "shoulders of `SIL.png`, so that they stay still while the head speaks."
                if report.get("shared_background")
                else ""
            )
            + (
                " Every face is matched to the recordings' usual skin colour, and the samples are"
                " stored losslessly. When it speaks, only the mouth, jaw and chin come from each"
                " frame's sample; the eyes, brows, hair and cheeks are `SIL.png`'s.\n"
                if head.face == "continuous"
                else "\n"
            )
        )


def _sources(args, parser) -> tuple[list[tuple[Path, str]], dict]:
    """The (video, transcript) pairs of --video/--transcript and --grid, and the head's metadata
    (with --script, the transcripts are empty: the script's sentences are found in the videos)."""
    if getattr(args, "script", None) is not None:
        if args.transcript or args.grid:
            parser.error("--script: give the takes as --video only (no --transcript or --grid with it)")
        if not args.video:
            parser.error("--script: give the take (or takes) that read it as --video")
        meta = {"source": "user videos", "licence": "", "attribution": ""}
        return [(Path(v), "") for v in args.video], meta
    if len(args.video) != len(args.transcript):
        parser.error("each --video needs its --transcript (give them in pairs)")
    sources = [(Path(v), t) for v, t in zip(args.video, args.transcript, strict=True)]
    meta = {"source": "user videos", "licence": "", "attribution": ""}
    if args.grid:
        from jaxtalk.speech import grid_transcript

        videos = sorted((args.grid / "video").glob("*.mpg"))[: args.limit]
        if not videos:
            parser.error(f"--grid: no video/*.mpg under {args.grid}")
        sources += [(v, grid_transcript(v.stem)) for v in videos]
        meta = {"source": f"GRID corpus speaker s1, {len(videos)} sentences", "licence": "CC BY 4.0",
                "attribution": GRID_ATTRIBUTION}  # fmt: skip
    if not sources:
        parser.error("nothing to measure: give --grid or --video/--transcript pairs")
    return sources, meta


def _prompts(args, parser) -> int:
    from jaxtalk.capture import prompts

    if args.at_least < 1:
        parser.error(f"--at-least: expected at least 1, got {args.at_least}")
    if args.minutes is not None and not args.minutes > 0:
        parser.error(f"--minutes: expected a positive number of minutes, got {args.minutes}")
    if args.out.exists() and not args.force:
        print(f"error: {args.out}: exists already (use --force to replace it)", file=sys.stderr)
        return 2
    try:
        texts = prompts.read_sentences(args.sentences)
        candidates = []
        for k, text in enumerate(texts):
            try:
                candidates.append(prompts.sentence(text))
            except ValueError as err:
                where = args.sentences or "the sentence list"
                raise ValueError(f"{where}: sentence {k + 1}: {err}") from None
        more = {p: max(n, args.at_least) for p, n in prompts.MORE.items()}
        script = prompts.choose(candidates, prompts.needs(args.at_least, more), minutes=args.minutes)
        text = script.text()
        if args.sentences is not None:
            text = text.replace(f"# Sentences: {prompts.LICENCE}.", f"# Sentences: from {args.sentences}.")
        with _io.atomic_path(args.out) as tmp:
            tmp.write_text(text)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for p, n in script.short.items():
        print(f"warning: the list says {p} only {n} times in all, fewer than the {script.need[p]} asked",
              file=sys.stderr)  # fmt: skip
    if not args.quiet:
        least = min(script.counts[p] for p in script.need)
        print(f"wrote {args.out}: {len(script.sentences)} sentences, about {script.seconds / 60:.1f} "
              f"minutes read aloud; every phone at least {least} times")  # fmt: skip
    return 0


#: Stretches of sound shorter than this (seconds) that fit no sentence are counted, not listed.
SHORT_NOISE = 0.8


def _find_script(path: Path, videos: list[Path], quiet: bool):
    """The `build.Segment` of each script sentence found in the takes, and what was found (for
    the build report); warnings name the sentences not found and the speech that fits none."""
    from jaxtalk.capture import script
    from jaxtalk.capture.build import Segment
    from jaxtalk.speech import read_audio

    prompts = script.read_script(path)
    segments, found, scores, unmatched, reread = {}, {}, {}, [], []
    start = 0
    for video in videos:
        audio, rate = read_audio(video)
        search = script.find_prompts(audio, rate, prompts, start=start, source=video.name)
        start = search.next
        # the readings left out first: of two that fit alike, the one find_prompts kept wins
        for f in search.replaced + search.found:
            score = f.score
            line = f.prompt.line
            where = {"video": str(video), "start": round(f.speech[0], 2), "end": round(f.speech[1], 2),
                     "clip": [round(f.clip[0], 3), round(f.clip[1], 3)]}  # fmt: skip
            if line in scores:
                reread.append(line)
                if score < scores[line]:
                    continue
            scores[line] = score
            name = f"{video.stem}-line{line:03d}"
            segments[line] = Segment(video, f.prompt.text, f.clip[0], f.clip[1], name)
            found[line] = {"line": line, "text": f.prompt.text} | where
        for a, b in search.unmatched:
            unmatched.append({"video": str(video), "start": round(a, 2), "end": round(b, 2)})
            if b - a >= SHORT_NOISE:
                print(f"warning: {video}: the speech at {a:.1f}–{b:.1f} s fits no sentence of {path} "
                      "(a false start, or words off the script); left out", file=sys.stderr)  # fmt: skip
    short = [u for u in unmatched if u["end"] - u["start"] < SHORT_NOISE]
    if short:
        what = "sound fits" if len(short) == 1 else "sounds fit"
        print(f"warning: {len(short)} short {what} no sentence (under {SHORT_NOISE} s: breaths, clicks, "
              "false starts); left out, and listed in build-report.json", file=sys.stderr)  # fmt: skip
    for line in sorted(set(reread)):
        f = found[line]
        print(f"warning: {path}, line {line}: read more than once; the reading that fits best, at "
              f"{f['start']:.1f} s in {f['video']}, is kept", file=sys.stderr)  # fmt: skip
    missing = [p for p in prompts if p.line not in found]
    for p in missing:
        print(f"warning: {path}, line {p.line}: {p.text!r} not found in the take; skipped", file=sys.stderr)
    if not found:
        raise ValueError(f"{path}: none of its {len(prompts)} sentences was found in " +
                         ", ".join(str(v) for v in videos))  # fmt: skip
    if not quiet:
        again = f" ({len(set(reread))} read more than once: the best reading kept)" if reread else ""
        print(f"found {len(found)} of the {len(prompts)} sentences of {path}{again}")
    report = {
        "file": str(path),
        "sentences": len(prompts),
        "found": [found[line] for line in sorted(found)],
        "not_found": [{"line": p.line, "text": p.text} for p in missing],
        "read_again": sorted(set(reread)),
        "unmatched_speech": unmatched,
    }
    return [segments[line] for line in sorted(segments)], report


def _script_cover(found: dict, report: dict) -> None:
    """For each critical viseme class the head lacks, the script's sentences that were not found and
    would have covered it (recorded in the report, and said)."""
    from jaxtalk import phones
    from jaxtalk.capture import prompts

    suggestions = {}
    for cls in report["coverage"]["missing_critical"]:
        members = set(phones.VISEME_CLASSES[cls])
        lines = [p for p in found["not_found"] if members & set(prompts.sentence(p["text"]).phones)]
        if lines:
            suggestions[cls] = [p["line"] for p in lines]
            said = "; ".join(f"line {p['line']}: {p['text']!r}" for p in lines[:3])
            print(f"warning: sentences of the script not found that would cover {cls}: {said}",
                  file=sys.stderr)  # fmt: skip
    found["would_cover"] = suggestions


def _head_videos(p, head_help: str) -> None:
    """The options of a command that measures an existing head's videos (``idle``, ``footage``)."""
    p.add_argument("--head", required=True, type=Path, help=head_help)
    p.add_argument("--grid", type=Path, help="a GRID speaker folder (video/*.mpg; transcripts from the ids)")
    p.add_argument("--limit", type=int, help="use only the first N GRID videos")
    p.add_argument("--video", action="append", default=[], help="a video of the person speaking (repeatable)")
    p.add_argument("--transcript", action="append", default=[], help="what the matching --video says")
    p.add_argument("--script", type=Path, help="the reading script every --video reads (one take)")
    p.add_argument("--allow-mixed", action="store_true", help="accept videos of another person")


def _sources_into(args, parser, target: Path) -> list[tuple[Path, str]] | None:
    """The videos a command measures for a file of an existing head (`target`): None, said on
    stderr, where a video is missing or `target` exists without --force."""
    sources, _ = _sources(args, parser)
    for path, _ in sources:
        if not path.is_file():
            print(f"error: {path}: video not found", file=sys.stderr)
            return None
    if target.exists() and not args.force:
        print(f"error: {target}: exists already (use --force to replace it)", file=sys.stderr)
        return None
    return sources


def _idle(args, parser) -> int:
    from jaxtalk import living
    from jaxtalk.head import Head, HeadError

    target = args.head / living.IDLE
    sources = _sources_into(args, parser, target)
    if sources is None:
        return 2
    try:
        head = Head.load(args.head, fitted=False)
        from jaxtalk.capture.build import measure_idle

        if args.script is not None:
            sources, _ = _find_script(args.script, [p for p, _ in sources], args.quiet)

        measured = measure_idle(sources, head, progress=not args.quiet and sys.stderr.isatty(),
                                allow_mixed=args.allow_mixed)  # fmt: skip
        measured.save(target)
    except (ValueError, RuntimeError, HeadError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        st = measured.stats
        blinks = measured.blinks
        said = (f"{len(blinks.sequences)} blinks kept of {st['blinks_complete']} seen whole, "
                f"{st['blink_rate']:.1f} a minute, {st['blink_mean_duration'] * 1000:.0f} ms on average"
                if blinks is not None else "no blinks found")  # fmt: skip
        clips = f"{st['clips']} clip{'s' if st['clips'] != 1 else ''}"
        posture = (f"; {st['posture_takes']} takes' postures, {st['posture_rms_px']:.2f} px RMS"
                   if measured.posture is not None else "")  # fmt: skip
        print(f"wrote {target}: {said}; head motion {st['rms_translation']:.2f} px, "
              f"{st['rms_rotation_deg']:.2f}° RMS over {clips}{posture}")  # fmt: skip
    return 0


def _footage(args, parser) -> int:
    from jaxtalk.head import FOOTAGE, Head, HeadError

    target = args.head / FOOTAGE
    sources = _sources_into(args, parser, target)
    if sources is None:
        return 2
    try:
        head = Head.load(args.head, fitted=args.skip_held_out, footage=False)
        if args.skip_held_out:
            if head.fitted is None:
                parser.error(f"--skip-held-out: {args.head} has no fitted parameters, so no held-out list")
            held = set(head.fitted.info.get("held_out", []))
            sources = [(p, t) for p, t in sources if p.stem not in held]
        from jaxtalk.capture.build import measure_footage

        if args.script is not None:
            sources, _ = _find_script(args.script, [p for p, _ in sources], args.quiet)
        footage = measure_footage(sources, head, progress=not args.quiet and sys.stderr.isatty(),
                                  allow_mixed=args.allow_mixed)  # fmt: skip
        with _io.Outputs(overwrite=True) as out:
            footage.save(out.file(target, "--head"))
    except (ValueError, RuntimeError, HeadError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(f"wrote {target}: {len(footage)} frames of {len(footage.videos)} takes, by reference")
    return 0


if __name__ == "__main__":
    sys.exit(main())
