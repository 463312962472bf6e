"""``tls-assist run`` (frames -> JSON lines) and ``tls-assist replay`` (recorded detections -> JSON lines)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from pathlib import Path
from typing import IO, Iterator, Sequence

from tls_assist.cli.main import EXIT_FRAME_ERRORS, EXIT_OK, EXIT_USAGE, add_pipeline_options, pipeline_overrides
from tls_assist.cli.outputs import refuse_overwriting
from tls_assist.config import load_config
from tls_assist.errors import InputError, TlsAssistError
from tls_assist.pipeline import Pipeline, parse_replay_record
from tls_assist.types import VIEW_FALLBACK, VIEW_SINGLE, VIEWS, FrameResult


@contextlib.contextmanager
def _output(path: str | None) -> Iterator[IO[str]]:
    if path is None:
        yield sys.stdout
        return
    try:
        handle = open(path, "w", encoding="utf-8")
    except OSError as exc:
        hint = "; create its folder first" if not Path(path).parent.exists() else ""
        raise InputError(f"cannot write --out file {path}: {exc.strerror}{hint}") from None
    with handle:
        yield handle


def _emit(out: IO[str], result: FrameResult) -> None:
    out.write(json.dumps(result.to_record()) + "\n")
    out.flush()


def _progress(total: int | None, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", file=sys.stderr, disable=not enabled or None, dynamic_ncols=True)


def run_main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="tls-assist run",
        description="Detect traffic lights and signs and print one JSON line per frame. Single view: INPUT... "
                    "(images, folders of frames sorted by name, videos). Multi-view: --left, --front, --right.")
    parser.add_argument("inputs", nargs="*", metavar="INPUT", help="image, folder of frames or video (single view)")
    parser.add_argument("--left", metavar="PATH", help="front-left view (image, folder or video)")
    parser.add_argument("--front", metavar="PATH", help="front view, for multi-view input")
    parser.add_argument("--right", metavar="PATH", help="front-right view")
    parser.add_argument("--out", metavar="FILE", help="write the JSON lines here instead of stdout")
    parser.add_argument("--save-vis", metavar="DIR", help="write annotated frames (JPEG) to this folder")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    add_pipeline_options(parser)
    args = parser.parse_args(argv)

    multi = [args.left, args.front, args.right]
    if any(multi) and args.inputs:
        parser.error("give either INPUT... (single view) or --left/--front/--right (multi-view), not both")
    if any(multi) and not all(multi):
        parser.error("multi-view needs all of --left, --front and --right (each an image, folder or video)")
    if not any(multi) and not args.inputs:
        parser.error("no input: give images, folders or videos, or --left/--front/--right")

    from tls_assist import sources

    for path in args.inputs or multi:
        sources.check_input(path)
    inputs = [Path(p) for p in args.inputs or multi]
    refuse_overwriting({"--out": args.out, "--save-vis": args.save_vis},
                       [("the input", p) for p in inputs] + [("the input frame", f) for p in inputs
                                                              for f in sources.frame_files(p)])
    overrides = pipeline_overrides(args)
    overrides["preprocessing.colour_order"] = "bgr"  # frames come from OpenCV's decoders
    pipeline = Pipeline(load_config(args.config, overrides))
    vis_dir = _vis_dir(args.save_vis)

    if args.inputs:
        ticks = ((frame, None, None) for frame in sources.iter_frames(args.inputs))
        total = sources.count_frames(args.inputs)
    else:
        ticks = sources.iter_multi_view(args.left, args.front, args.right)
        total = sources.count_frames([args.front])

    failures = fallbacks = 0
    first_fallback = ""
    with _output(args.out) as out, _progress(total, not args.no_progress) as bar:
        for front, left, right in ticks:
            result = _step(pipeline, front, left, right)
            failures += result.error is not None
            if result.view == VIEW_FALLBACK:
                fallbacks += 1
                first_fallback = first_fallback or "; ".join(r for r in result.reasons if r.startswith("preproc"))
            _emit(out, result)
            if vis_dir is not None and result.image is not None:
                _save_vis(vis_dir, result)
            bar.update(1)
    if fallbacks:  # asked for a panorama and got the front view: say so where a user looks
        print(f"tls-assist run: {fallbacks} frame(s) were not stitched and fell back to the front view (the first: "
              f"{first_fallback}); see the 'reasons' of their records", file=sys.stderr)
    if failures:
        print(f"tls-assist run: {failures} frame(s) failed; see the 'error' field of their records", file=sys.stderr)
    return EXIT_FRAME_ERRORS if failures else EXIT_OK


def _step(pipeline: Pipeline, front, left, right) -> FrameResult:
    """One tick; an unreadable front frame becomes an error record, an unreadable side view a fallback."""
    if front.error is not None:
        return pipeline.failed(front.error, front.source)
    side = [None if f is None or f.image is None else f.image for f in (left, right)]
    result = pipeline.step(front.image, side[0], side[1], source=front.source)
    for name, view in (("left", left), ("right", right)):
        if view is not None and view.error is not None:
            result.reasons.append(f"preprocessing: {name} view unreadable: {view.error}")
    return result


def _vis_dir(path: str | None) -> Path | None:
    if path is None:
        return None
    target = Path(path)
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create --save-vis folder {target}: {exc.strerror}") from None
    if not os.access(target, os.W_OK):
        raise InputError(f"--save-vis folder {target} is not writable: give a folder you can write to")
    return target


def _save_vis(folder: Path, result: FrameResult) -> None:
    import cv2

    from tls_assist.visualize import annotate

    stem = Path(result.source.split("#")[0]).stem or "frame"
    target = folder / f"{result.frame:06d}_{stem}.jpg"
    if not cv2.imwrite(str(target), annotate(result.image, result)):
        raise InputError(f"cannot write annotated frame {target} (--save-vis): is the disk full or the folder gone? "
                         "The JSON lines so far are written")


def replay_main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="tls-assist replay",
        description="Run relevance, validation, sign filtering, prioritisation and messages on recorded detections: "
                    "one JSON object per line with 'detections' [{cls, conf, box}] and 'image_size' [height, width] "
                    "(the output of `tls-assist run` qualifies). Prints the same records as `run`.")
    parser.add_argument("file", metavar="FILE.jsonl", help="recorded detections, one JSON object per line ('-' = stdin)")
    parser.add_argument("--out", metavar="FILE", help="write the JSON lines here instead of stdout")
    add_pipeline_options(parser)
    args = parser.parse_args(argv)

    if args.file != "-":
        refuse_overwriting({"--out": args.out}, [("the input", args.file)])
    pipeline = Pipeline(load_config(args.config, pipeline_overrides(args)), load_detectors=False)
    if args.file == "-":
        lines: IO[bytes] = sys.stdin.buffer
    else:
        try:
            lines = open(args.file, "rb")  # decoded line by line: one bad byte costs its line, not the file
        except OSError as exc:
            print(f"tls-assist replay: error: cannot read {args.file}: {exc.strerror}", file=sys.stderr)
            return EXIT_USAGE
    failures = records = 0
    with lines, _output(args.out) as out:
        for number, raw in enumerate(lines, start=1):
            if not raw.strip():
                continue
            result = _replay_line(pipeline, raw, number)
            records += 1
            failures += result.error is not None
            _emit(out, result)
    if not records:
        print(f"tls-assist replay: error: {args.file} holds no records (one JSON object per line, as `tls-assist "
              "run` writes)", file=sys.stderr)
        return EXIT_USAGE
    if failures:
        print(f"tls-assist replay: {failures} line(s) failed; see the 'error' field of their records", file=sys.stderr)
    return EXIT_FRAME_ERRORS if failures else EXIT_OK


def _replay_line(pipeline: Pipeline, raw: bytes, number: int) -> FrameResult:
    try:
        data = json.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        data, error = None, f"line {number} is not UTF-8 text (byte {exc.start}): is this a JSON lines file?"
    except json.JSONDecodeError as exc:
        data, error = None, f"line {number} is not valid JSON: {exc.msg} at column {exc.colno}"
    else:
        error = None
    source = str(data.get("source", "")) if isinstance(data, dict) else ""
    if error is None:
        try:
            detections, size = parse_replay_record(data)
            view = data.get("view") or VIEW_SINGLE
            if view not in VIEWS:
                raise InputError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
            return pipeline.decide(detections, size, view=view, source=source)
        except TlsAssistError as exc:
            error = f"line {number}: {exc}"
    return pipeline.failed(error, source)
