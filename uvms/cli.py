"""The ``uvms`` command.

Subcommands are registered in :data:`COMMANDS`: each entry is a function that adds its own
argparse sub-parser and sets ``handler`` (``handler(args) -> int``) on it. A later subcommand
(``run``, ``design``, ``report``, ``up``) is one more function and one more entry.

Exit status: 0 success, 1 a command that ran but could not do its job (e.g. a module not there
yet), 2 bad input (the errors go to stderr, one per line, never a traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

from uvms import __version__

Handler = Callable[[argparse.Namespace], int]
Register = Callable[["argparse._SubParsersAction[argparse.ArgumentParser]"], None]

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _err(message: str) -> None:
    print(message, file=sys.stderr)


def _load(name_or_path: str) -> Any:
    """Load a scenario; a ScenarioError propagates to main(), which prints it and exits 2."""
    from uvms.scenario import load_scenario

    return load_scenario(name_or_path)


# --------------------------------------------------------------------------------------------
# uvms scenarios / uvms scenario check|show|schema
# --------------------------------------------------------------------------------------------


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from uvms.scenario import builtin_names, load_scenario

    names = builtin_names()
    width = max(map(len, names), default=0)
    for name in names:
        s = load_scenario(name)
        print(f"{name:<{width}}  {s.description or s.summary()}")
    return EXIT_OK


def _add_scenarios(sub: Any) -> None:
    p = sub.add_parser("scenarios", help="list the built-in scenarios", description="List the built-in scenarios.")
    p.set_defaults(handler=_cmd_scenarios)


def _cmd_scenario_check(args: argparse.Namespace) -> int:
    s = _load(args.scenario)
    print(f"ok: {s.summary()}")
    return EXIT_OK


def _cmd_scenario_show(args: argparse.Namespace) -> int:
    from uvms.scenario import dump_scenario

    sys.stdout.write(dump_scenario(_load(args.scenario)))
    return EXIT_OK


def _cmd_scenario_schema(args: argparse.Namespace) -> int:
    from uvms.scenario import scenario_json_schema

    print(json.dumps(scenario_json_schema(), indent=2))
    return EXIT_OK


def _add_scenario(sub: Any) -> None:
    p = sub.add_parser(
        "scenario", help="check or show a scenario file", description="Validate or print a scenario (docs/scenario.md)."
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    for action, handler, text in (
        ("check", _cmd_scenario_check, "validate a scenario: 'ok: ...' or its errors (exit 2)"),
        ("show", _cmd_scenario_show, "print the scenario as TOML with every default resolved"),
    ):
        a = actions.add_parser(action, help=text, description=text[0].upper() + text[1:] + ".")
        a.add_argument("scenario", metavar="FILE|NAME", help="a scenario file, or a built-in name (uvms scenarios)")
        a.set_defaults(handler=handler)
    a = actions.add_parser("schema", help="print the JSON schema of scenario files")
    a.set_defaults(handler=_cmd_scenario_schema)


# --------------------------------------------------------------------------------------------
# uvms bench sim|controller
# --------------------------------------------------------------------------------------------


def _bench_function(name: str) -> Callable[..., dict[str, Any]] | None:
    try:
        import uvms.bench as bench
    except ModuleNotFoundError as exc:
        if exc.name in ("uvms.bench",):
            _err("uvms bench: the benchmark module uvms.bench is not there yet (uvms/bench.py)")
        else:
            _err(f"uvms bench: uvms.bench cannot be imported: {exc}")
        return None
    except ImportError as exc:
        _err(f"uvms bench: uvms.bench cannot be imported: {exc}")
        return None
    fn = getattr(bench, name, None)
    if fn is None:
        _err(f"uvms bench: uvms.bench has no {name}() yet")
        return None
    return fn


def _print_json(result: Any) -> None:
    print(json.dumps(result, indent=2, default=str))


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    s = _load(args.scenario)
    fn = _bench_function("bench_sim")
    if fn is None:
        return EXIT_FAILED
    _print_json(fn(s, args.seconds))
    return EXIT_OK


def _cmd_bench_controller(args: argparse.Namespace) -> int:
    s = _load(args.scenario)
    fn = _bench_function("bench_controller")
    if fn is None:
        return EXIT_FAILED
    _print_json(fn(s, args.steps))
    return EXIT_OK


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not v > 0 or v != v or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {v}")
    return v


def _add_bench(sub: Any) -> None:
    p = sub.add_parser("bench", help="measure the speed of the plant or the controller")
    kinds = p.add_subparsers(dest="kind", metavar="KIND", required=True)
    a = kinds.add_parser("sim", help="simulate the plant alone and report its real-time factor (JSON)")
    a.add_argument("--scenario", default="paper-sim", metavar="FILE|NAME", help="default: paper-sim")
    a.add_argument("--seconds", type=_positive_float, default=10.0, metavar="S", help="simulated seconds (default 10)")
    a.set_defaults(handler=_cmd_bench_sim)
    a = kinds.add_parser("controller", help="time the control law's step (JSON)")
    a.add_argument("--scenario", default="paper-sim", metavar="FILE|NAME", help="default: paper-sim")
    a.add_argument("--steps", type=_positive_int, default=10000, metavar="N", help="control steps (default 10000)")
    a.set_defaults(handler=_cmd_bench_controller)


# --------------------------------------------------------------------------------------------
# The parser
# --------------------------------------------------------------------------------------------

COMMANDS: dict[str, Register] = {
    "scenarios": _add_scenarios,
    "scenario": _add_scenario,
    "bench": _add_bench,
}
"""Subcommand name -> the function that registers it. Add ``run``, ``design``, ``report``, ``up`` here."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="uvms",
        description="Prescribed-performance force/position control of underwater vehicle-manipulator systems.",
    )
    parser.add_argument("--version", action="version", version=f"uvms {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for register in COMMANDS.values():
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``uvms`` command; returns the exit status."""
    from uvms.scenario import ScenarioError

    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse: --help/--version (0) or a usage error (2)
        return int(exc.code) if isinstance(exc.code, int) else EXIT_BAD_INPUT
    handler: Handler = args.handler
    try:
        return handler(args)
    except ScenarioError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # `uvms scenario show x | head`
        return EXIT_OK
    except KeyboardInterrupt:
        _err("interrupted")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
