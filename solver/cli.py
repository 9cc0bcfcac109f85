"""Command-line entry point `vecomp`: compensate programs, list machines, serve the HTTP API.

Exit status: 0 on success, 2 on bad input (the messages are those of the service), 1 otherwise.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import json
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import IO, Any

from solver import __version__, kernels

BAD_INPUT = 2
PROGRESS_MIN_LINES = 2000  # show the progress bar (auto mode) from this many program lines


class BadInputError(Exception):
    """A problem with the command's input, reported as `vecomp: <title>: <detail>`, status 2."""

    def __init__(self, title: str, detail: str) -> None:
        super().__init__(f"{title}: {detail}")


# ---------------------------------------------------------------- input


def _read_text(path: str, what: str) -> str:
    try:
        if path == "-":
            return sys.stdin.buffer.read().decode("utf-8-sig")
        return Path(path).read_bytes().decode("utf-8-sig")
    except OSError as exc:
        raise BadInputError("Invalid input", f"{what}: cannot read {path}: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise BadInputError("Invalid input", f"{what}: {path} is not UTF-8 text ({exc})") from exc


def _read_json(path: str, what: str) -> Any:
    text = _read_text(path, what)
    try:
        return json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise BadInputError("Invalid request", f"{what}: {path} is not valid JSON: {exc}") from exc


def _validate(model: Any, data: Any, where: str) -> Any:
    """Validate `data` as type `model` (pydantic), with the service's messages."""
    from pydantic import TypeAdapter, ValidationError

    from service.problems import validation_detail, validation_errors

    try:
        return TypeAdapter(model).validate_python(data)
    except ValidationError as exc:
        records = validation_errors({**e, "loc": (where, *e["loc"])} for e in exc.errors())
        raise BadInputError("Invalid request", validation_detail(records)) from exc


def _machine(arg: str, settings: Any) -> Any:
    from service import convert, schemas

    if Path(arg).is_file() or arg == "-" or arg.endswith(".json"):
        spec = _validate(schemas.Machine, _read_json(arg, "machine"), "machine")
        return convert.resolve_machine(spec, settings)
    return convert.resolve_machine(arg, settings)


def _operations(path: str | None) -> list[Any]:
    from service import convert, schemas

    if path is None:
        return []
    data = _read_json(path, "operations")
    if isinstance(data, dict) and "operations" in data:
        data = data["operations"]
    specs = _validate(list[schemas.OperationSpec], data, "operations")
    return [convert.operation(s) for s in specs]


# ---------------------------------------------------------------- progress


class ProgressBar:
    """A plain-text progress bar on a stream (carriage returns on a terminal, lines elsewhere)."""

    def __init__(self, stream: IO[str], width: int = 40) -> None:
        self.stream = stream
        self.width = width
        self.start = time.monotonic()
        self.shown = -1
        self.tty = stream.isatty()

    def __call__(self, fraction: float) -> None:
        fraction = min(max(float(fraction), 0.0), 1.0)
        percent = int(fraction * 100)
        step = percent if self.tty else percent // 10 * 10
        if step == self.shown:
            return
        self.shown = step
        filled = int(fraction * self.width)
        bar = "#" * filled + "." * (self.width - filled)
        elapsed = time.monotonic() - self.start
        line = f"vecomp [{bar}] {percent:3d}% {elapsed:6.1f} s"
        self.stream.write(("\r" + line) if self.tty else (line + "\n"))
        self.stream.flush()

    def close(self) -> None:
        if self.tty and self.shown >= 0:
            self.stream.write("\n")
            self.stream.flush()


# ---------------------------------------------------------------- commands


def cmd_compensate(args: argparse.Namespace) -> int:
    from service import convert, schemas
    from service.settings import Settings
    from solver import api
    from solver.points import PointTable

    settings = Settings()
    program = _read_text(args.program, "program")
    machine = _machine(args.machine, settings)
    operations = _operations(args.operations)
    option_data: dict[str, Any] = {}
    if args.options is not None:
        option_data = _read_json(args.options, "options")
    if args.force:
        option_data = {**option_data, "force": True}
    if args.no_provenance:
        option_data = {**option_data, "provenance": False}
    if args.report is None:
        option_data.setdefault("include_points", False)
    opts = convert.options(_validate(schemas.Options, option_data, "options"), settings)

    show = args.progress == "on" or (
        args.progress == "auto" and program.count("\n") >= PROGRESS_MIN_LINES
    )
    bar = ProgressBar(sys.stderr) if show else None
    progress: Callable[[float], None] | None = bar
    try:
        result = api.compensate_program(
            program,
            machine,
            strategy=args.strategy or settings.default_strategy,
            operations=operations,
            options=opts,
            progress=progress,
        )
    finally:
        if bar is not None:
            bar.close()
    response = convert.compensation(result)
    _write_text(args.output, response.program)
    if args.report is not None:
        points = result.points if opts.include_points else None
        assert points is None or isinstance(points, PointTable)  # the core's columns
        # the service's JSON without the program, a record per line, written as it is made
        _write_chunks(args.report, convert.compensation_json(
            response, points, exclude={"program"}, one_per_line=True))  # fmt: skip
    s = response.summary
    flags = ", ".join(f"{k} {v}" for k, v in sorted(s.flags.items()) if v) or "none"
    print(
        f"vecomp: {s.strategy}: {s.compensated} of {s.points} points compensated; "
        f"flags: {flags}; l1 {s.l1_linear:.6g} mm, {s.l1_rotary:.6g} rad",
        file=sys.stderr,
    )
    for warning in response.warnings:
        print(f"vecomp: warning: {warning}", file=sys.stderr)
    return 0


def _write_chunks(path: str, chunks: Iterable[bytes]) -> None:
    """The pieces of a text, then a line feed, to `path` ("-": stdout)."""
    try:
        with (open(path, "wb") if path != "-" else contextlib.nullcontext(sys.stdout.buffer)) as f:
            for chunk in chunks:
                f.write(chunk)
            f.write(b"\n")
            f.flush()
    except OSError as exc:
        raise BadInputError("Invalid input", f"cannot write {path}: {exc.strerror}") from exc


def _write_text(path: str, text: str) -> None:
    if path == "-":
        sys.stdout.write(text)
        sys.stdout.flush()
        return
    try:
        Path(path).write_text(text, encoding="utf-8")
    except OSError as exc:
        raise BadInputError("Invalid input", f"cannot write {path}: {exc.strerror}") from exc


def cmd_machines(args: argparse.Namespace) -> int:
    from solver import api

    machines = api.bundled_machines()
    if args.json:
        print(json.dumps(machines, indent=2))
        return 0
    for name, data in sorted(machines.items()):
        axes = ",".join(str(a) for a in data.get("axes", {}))
        print(f"{name:24s} {data.get('topology', ''):12s} {axes:12s} {data.get('description', '')}")
    return 0


def cmd_samples(args: argparse.Namespace) -> int:
    from solver import api

    programs = api.sample_programs()
    if args.name is None:
        for name, text in sorted(programs.items()):
            print(f"{name:32s} {len(text.splitlines()):7d} lines")
        return 0
    if args.name not in programs:
        raise BadInputError("Not found", f"no sample program named {args.name!r}")
    sys.stdout.write(programs[args.name])
    return 0


def cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from service.settings import Settings

    settings = Settings()
    uvicorn.run(
        "service.main:app",
        host=args.host or settings.host,
        port=settings.port if args.port is None else args.port,
        workers=args.workers or settings.workers,
        log_level=args.log_level,
    )
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from service import convert, schemas
    from service.settings import Settings
    from solver.demo import report_html

    settings = Settings()
    program = _read_text(args.program, "program")
    machine = _machine(args.machine, settings)
    operations = _operations(args.operations)
    data = _read_json(args.options, "options") if args.options else {}
    opts = convert.options(_validate(schemas.Options, data, "options"), settings)
    _write_text(args.output, report_html(program, machine, operations, opts))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    if importlib.util.find_spec("solver.demo") is None:
        print(
            "vecomp demo: the demo is not part of this installation (no solver.demo module)",
            file=sys.stderr,
        )
        return 1
    demo = importlib.import_module("solver.demo")
    demo.run_demo(Path(args.output))
    return 0


# ---------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vecomp", description="Optimized volumetric error compensation of five-axis G-code."
    )
    version = f"vecomp {__version__} (kernels: {kernels.describe()})"
    parser.add_argument("--version", action="version", version=version)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    c = sub.add_parser("compensate", help="compensate a G-code program")
    c.add_argument("program", help="G-code file, or - for stdin")
    c.add_argument(
        "--machine",
        "-m",
        required=True,
        help="machine JSON file, or the name of a bundled machine (vecomp machines)",
    )
    c.add_argument(
        "--strategy",
        "-s",
        choices=("optimized", "regular"),
        default=None,
        help="default: optimized (VECOMP_DEFAULT_STRATEGY)",
    )
    c.add_argument("--operations", help="JSON file: a list of operations (lines, process, ...)")
    c.add_argument("--options", help="JSON file: compensation options (as in the HTTP API)")
    c.add_argument("--force", action="store_true", help="compensate an already compensated program")
    c.add_argument("--no-provenance", action="store_true", help="no provenance comment")
    c.add_argument("-o", "--output", default="-", help="output G-code file (default - : stdout)")
    c.add_argument("--report", help="write the summary and per-point results as JSON here")
    c.add_argument(
        "--progress",
        choices=("auto", "on", "off"),
        default="auto",
        help=f"progress bar on stderr (auto: from {PROGRESS_MIN_LINES} lines)",
    )
    c.set_defaults(func=cmd_compensate)

    s = sub.add_parser("serve", help="serve the HTTP API with uvicorn")
    s.add_argument("--host", default=None, help="default 127.0.0.1 (VECOMP_HOST)")
    s.add_argument("--port", type=int, default=None, help="default 8000 (VECOMP_PORT)")
    s.add_argument("--workers", type=int, default=None, help="default 1 (VECOMP_WORKERS)")
    s.add_argument("--log-level", default="info")
    s.set_defaults(func=cmd_serve)

    m = sub.add_parser("machines", help="list the bundled example machines")
    m.add_argument("--json", action="store_true", help="print the machine JSON objects")
    m.set_defaults(func=cmd_machines)

    p = sub.add_parser("samples", help="list the bundled sample programs, or print one")
    p.add_argument("name", nargs="?", help="print this sample program to stdout")
    p.set_defaults(func=cmd_samples)

    r = sub.add_parser("report", help="HTML report: regular against optimized on a program")
    r.add_argument("program", help="G-code file, or - for stdin")
    r.add_argument("--machine", "-m", required=True, help="machine JSON file or bundled name")
    r.add_argument("--operations", help="JSON file: a list of operations")
    r.add_argument("--options", help="JSON file: compensation options")
    r.add_argument("-o", "--output", default="-", help="output HTML file (default - : stdout)")
    r.set_defaults(func=cmd_report)

    d = sub.add_parser("demo", help="run the demonstration (figures and reports)")
    d.add_argument("-o", "--output", default="demo-output", help="output directory")
    d.set_defaults(func=cmd_demo)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from solver.errors import VecompError

    args = build_parser().parse_args(argv)
    try:
        status: int = args.func(args)
    except BadInputError as exc:
        print(f"vecomp: {exc}", file=sys.stderr)
        return BAD_INPUT
    except VecompError as exc:
        from service.problems import TITLES

        print(f"vecomp: {TITLES.get(exc.kind, 'Error')}: {exc}", file=sys.stderr)
        return BAD_INPUT if exc.status < 500 else 1
    except KeyboardInterrupt:
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
