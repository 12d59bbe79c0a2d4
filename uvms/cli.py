"""The ``uvms`` command.

Subcommands are registered in :data:`COMMANDS`: each entry is a function that adds its own
argparse sub-parser and sets ``handler`` (``handler(args) -> int``) on it. A later subcommand
(``run``, ``design``, ``report``, ``up``) is one more function and one more entry.

Exit status: 0 success, 1 a command that ran but could not do its job (e.g. a module not there
yet), 2 bad input (the errors go to stderr, one per line, never a traceback).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable, Sequence
from typing import Any

from uvms import __version__
from uvms.core.argtypes import int_at_least, positive_number, positive_seconds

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


def _bench_function(name: str) -> Callable[..., dict[str, Any]]:
    import uvms.benchmarks as bench

    return getattr(bench, name)


def _print_json(result: Any) -> None:
    print(json.dumps(result, indent=2, default=str))


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    s = _load(args.scenario)
    fn = _bench_function("bench_sim")
    _print_json(fn(s, args.seconds))
    return EXIT_OK


def _cmd_bench_controller(args: argparse.Namespace) -> int:
    from uvms.runner import DesignRefused

    s = _load(args.scenario)
    fn = _bench_function("bench_controller")
    try:
        result = fn(s, args.steps)
    except DesignRefused as exc:
        _err(f"uvms bench controller: {exc}")
        _err("The bench runs the scenario's own closed loop: pick a scenario `uvms design` accepts.")
        return EXIT_BAD_INPUT
    _print_json(result)
    return EXIT_OK


def _cmd_bench_bus(args: argparse.Namespace) -> int:
    s = _load(args.scenario)
    fn = _bench_function("bench_bus")
    _print_json(fn(s, realtime_s=args.realtime_seconds, realtime=not args.no_realtime))
    return EXIT_OK


def _cmd_bench_console(args: argparse.Namespace) -> int:
    s = _load(args.scenario)
    from uvms.nodes import console_description
    from uvms.benchmarks import bench_console

    _print_json(bench_console(console_description(s), s.name, clients=args.clients, seconds=args.seconds,
                             rounds=args.rounds, realtime=not args.no_realtime, load=args.load))
    return EXIT_OK


def _cmd_bench_campaign(args: argparse.Namespace) -> int:
    s = _load(args.scenario)
    fn = _bench_function("bench_campaign")
    _print_json(fn(s, runs=args.runs, duration_s=args.duration, workers=tuple(range(1, args.max_workers + 1))))
    return EXIT_OK


_positive_float = positive_seconds


_RT_AUTO = object()  # --rt-priority not given: the process's default (not a string: argparse would parse it)


def _rt_priority(text: str) -> int | None:
    from uvms.bus.sched import parse_rt_priority

    try:
        return parse_rt_priority(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{e}, got {text!r}") from None


def _cpu_spec(text: str) -> str:
    from uvms.bus.sched import cpu_set

    try:
        cpu_set(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{e}, got {text!r}") from None
    return text


_positive_int = int_at_least(1)
_nonnegative_int = int_at_least(0)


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
    a = kinds.add_parser("bus", help="bus round trips (raw Zenoh vs ours), lockstep loop, real-time deadline misses (JSON)")
    a.add_argument("--scenario", default="paper-sim", metavar="FILE|NAME", help="default: paper-sim")
    a.add_argument("--realtime-seconds", type=_positive_float, default=60.0, metavar="S",
                   help="length of the real-time run (default 60)")
    a.add_argument("--no-realtime", action="store_true",
                   help="plant loop and controller at normal priority (default: SCHED_FIFO when allowed)")
    a.set_defaults(handler=_cmd_bench_bus)
    a = kinds.add_parser("console", help="telemetry per websocket client (20 clients) and the loop's deadline misses with and without them (JSON)")
    a.add_argument("--scenario", default="paper-sim", metavar="NAME", help="default: paper-sim")
    a.add_argument("--clients", type=_positive_int, default=20, metavar="N", help="websocket clients (default 20)")
    a.add_argument("--seconds", type=_positive_float, default=20.0, metavar="S", help="length of each phase (default 20)")
    a.add_argument("--rounds", type=_positive_int, default=2, metavar="N",
                   help="pairs of phases, run without/with, with/without, ... (default 2)")
    a.add_argument("--no-realtime", action="store_true",
                   help="plant and controller at normal priority (default: SCHED_FIFO when allowed)")
    a.add_argument("--load", type=_nonnegative_int, default=0, metavar="N",
                   help="a busy machine on purpose: N processes spinning at normal priority for the whole "
                        "bench (default 0; the clients then run at normal priority too)")
    a.set_defaults(handler=_cmd_bench_console)
    a = kinds.add_parser("campaign", help="campaign runs per minute on the embedded Dask cluster, 1 worker and more, "
                                          "and the scaling efficiency (JSON)")
    a.add_argument("--scenario", default="paper-sim", metavar="FILE|NAME", help="default: paper-sim")
    a.add_argument("--runs", type=_positive_int, default=200, metavar="N", help="runs per cluster size (default 200)")
    a.add_argument("--duration", type=_positive_float, default=10.0, metavar="S", help="simulated seconds per run (default 10)")
    a.add_argument("--max-workers", type=_positive_int, default=2, metavar="N",
                   help="measure clusters of 1 to N workers (default 2)")
    a.set_defaults(handler=_cmd_bench_campaign)


# --------------------------------------------------------------------------------------------
# uvms soak
# --------------------------------------------------------------------------------------------


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt in the main thread while inside (a long command's finally
    blocks then stop what it started); the handler before is put back after."""
    import signal

    def _terminate(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        previous = None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _cmd_soak(args: argparse.Namespace) -> int:
    import os
    from pathlib import Path

    out = Path(args.out) if args.out else None
    if out is not None and (out.is_dir() or not out.parent.is_dir() or not os.access(out.parent, os.W_OK)):
        # said now, not after an hour of soak
        _err(f"uvms soak: --out {args.out}: not a file in a writable folder; give a file path whose folder exists")
        return EXIT_BAD_INPUT
    s = _load(args.scenario)
    from uvms.nodes import console_description
    from uvms.benchmarks.soak import soak

    try:
        with _sigterm_as_interrupt():  # stopped early: its processes are stopped too (soak's finally)
            result = soak(console_description(s), args.scenario, minutes=args.minutes, clients=args.clients,
                          action_every_s=args.action_every, realtime=not args.no_realtime, lockstep=args.lockstep,
                          breach_every_s=args.breach_every)
    except KeyboardInterrupt:
        _err("uvms soak: stopped before its end (Ctrl-C or SIGTERM): its processes were stopped; no figures")
        return 130
    if out is not None:
        out.write_text(json.dumps(result, indent=2, default=str) + "\n")
    _print_json(result)
    return EXIT_OK


def _add_soak(sub: Any) -> None:
    text = ("run the whole system for M minutes in real time with console clients and periodic operator "
            "actions; report memory, file descriptors, deadline misses, breaches, dropped frames, the "
            "recording's size and the alarms (JSON)")
    p = sub.add_parser("soak", help=text, description=text[0].upper() + text[1:] + ".")
    p.add_argument("--minutes", type=positive_number, default=60.0, metavar="M",
                   help="how long the plant runs, minutes (default 60; fractions allowed, e.g. 0.5)")
    p.add_argument("--clients", type=_positive_int, default=3, metavar="K", help="websocket telemetry clients (default 3)")
    p.add_argument("--scenario", default="tank", metavar="FILE|NAME", help="default: tank")
    p.add_argument("--action-every", type=_positive_float, default=20.0, metavar="S",
                   help="an operator action every S seconds: a trajectory, a parameter change, a takeover, in turn (default 20)")
    p.add_argument("--breach-every", type=_positive_float, default=None, metavar="S",
                   help="every S seconds a provoked breach and its recovery: an operator injects a thruster "
                        "stuck at its limit for 1 s, the law breaches and retracts, the pilot resets and arms, "
                        "the controller approaches and tracks again (default: none)")
    p.add_argument("--lockstep", action="store_true",
                   help="the plant steps when its command is in hand, at most at real-time speed (a loaded "
                        "machine slows the run down instead of degrading the control)")
    p.add_argument("--no-realtime", action="store_true",
                   help="plant and controller at normal priority (default: SCHED_FIFO when allowed)")
    p.add_argument("--out", metavar="FILE", help="also write the JSON to FILE")
    p.set_defaults(handler=_cmd_soak)


# --------------------------------------------------------------------------------------------
# uvms run / design / report
# --------------------------------------------------------------------------------------------


def _scenario_with_sets(args: argparse.Namespace) -> Any:
    from uvms.scenario import parse_sets, with_overrides

    s = _load(args.scenario)
    sets = parse_sets(getattr(args, "set", None))
    if getattr(args, "duration", None) is not None:
        sets["duration_s"] = args.duration
    return with_overrides(s, sets) if sets else s


def _cmd_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvms.runner import DesignRefused, execute_run

    s = _scenario_with_sets(args)
    out = Path(args.out)
    try:
        status, summary = execute_run(s, out, recording=not args.no_recording, report_figures=args.report,
                                      stop_on_breach=args.stop_on_breach, csv=args.csv)
    except DesignRefused as exc:
        _err(f"uvms run: {exc}")
        _err("Change the [performance] envelopes, the initial state, the control period or the sensing "
             "([timing], [sensors], [controller.design]); `uvms design` shows every check.")
        return EXIT_BAD_INPUT
    fb = summary["first_breach"]
    lo, hi = summary["force_range_N"]
    verdict = "held its envelopes" if summary["ok"] else (
        f"BREACH on {fb['channel']} at t = {fb['t_s']:.3f} s" if fb else "left an envelope (see summary.json)")
    print(f"{s.name} [{summary['mode']}]: {verdict}; f in [{lo:.3f}, {hi:.3f}] N; "
          f"{summary['sim_time_s']:.1f} s simulated in {summary['wall_time_s']:.1f} s "
          f"({summary['real_time_factor']:.1f}x); outputs in {out}/")
    return status


def _add_run(sub: Any) -> None:
    p = sub.add_parser("run", help="run a scenario offline and write its outputs",
                       description="Run a scenario in closed loop (no bus) and write timeseries.parquet (and "
                                   "timeseries.csv with --csv), summary.json, scenario.toml and run.rrd into --out. Exit 0 when the envelopes held, 1 on a "
                                   "breach, 2 for bad input.")
    p.add_argument("--scenario", required=True, metavar="FILE|NAME", help="a built-in name (uvms scenarios) or a TOML file")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created)")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="override duration_s")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key, e.g. contact.stiffness=900 (repeatable)")
    p.add_argument("--no-recording", action="store_true", help="skip run.rrd")
    p.add_argument("--csv", action="store_true", help="also write timeseries.csv (the same columns as timeseries.parquet)")
    p.add_argument("--report", action="store_true", help="also draw the paper's figures 4-7 (as uvms report)")
    p.add_argument("--stop-on-breach", action="store_true", help="stop at the first breach instead of running on in the safe behaviour")
    p.set_defaults(handler=_cmd_run)


def _cmd_design(args: argparse.Namespace) -> int:
    from uvms.runner import build_controller, design_report
    from uvms.compose import plant_from_scenario
    import numpy as np

    s = _scenario_with_sets(args)
    plant = plant_from_scenario(s, np.random.default_rng(s.seed))
    ctrl = build_controller(s, plant)
    rep = design_report(s, plant, ctrl.params)
    p = ctrl.params
    from uvms.controller.design import design_knowledge

    know = design_knowledge(s.controller_settings())
    print(f"{s.summary()}")
    print(f"design knowledge ([controller.design]; declared: {', '.join(know.declared) or 'none, all nominal'}): "
          f"stiffness bound {know.stiffness_bound_Npm:.4g} N/m, inertia lower bounds "
          f"{np.array2string(know.inertia_lower, precision=3)}, actuator lags {np.array2string(know.actuator_lag_s, precision=3)} s")
    print(f"gains: k = {np.array2string(np.asarray(p.k), precision=4)}")
    print(f"       K_zeta = {np.array2string(np.asarray(p.K_zeta), precision=4)}")
    print(f"velocity envelopes: rho_zeta0 = {np.array2string(np.asarray(p.rho_zeta0), precision=4)}")
    print(f"                    rho_zeta_inf = {np.array2string(np.asarray(p.rho_zeta_inf), precision=4)}")
    print(rep)
    if not rep.ok:
        _err("infeasible: " + "; ".join(f"{c.name} ({c.channel}): {c.detail}" for c in rep.violations))
        return EXIT_BAD_INPUT
    return EXIT_OK


def _add_design(sub: Any) -> None:
    p = sub.add_parser("design", help="check a scenario's feasibility (section 3) and show the designed gains",
                       description="The design assistant (the paper's Level I-a): every feasibility condition of "
                                   "section 3 and the sampled-data gains. Exit 2 when a condition fails.")
    p.add_argument("scenario", metavar="FILE|NAME")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key (repeatable)")
    p.set_defaults(handler=_cmd_design, duration=None)


def _cmd_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvms.report import main_report

    d = Path(args.run_dir)
    if not (d / "timeseries.parquet").is_file() and not (d / "timeseries.csv").is_file():
        _err(f"uvms report: no timeseries.parquet or timeseries.csv in {d}; give a directory written by "
             "`uvms run --out DIR`")
        return EXIT_BAD_INPUT
    for path in main_report(d):
        print(path)
    return EXIT_OK


def _add_report(sub: Any) -> None:
    p = sub.add_parser("report", help="draw the paper's figures 4-7 from a run directory (PNG)")
    p.add_argument("run_dir", metavar="DIR")
    p.set_defaults(handler=_cmd_report)


# --------------------------------------------------------------------------------------------
# uvms sim / controller / up: the bus processes
# --------------------------------------------------------------------------------------------


def _bus_cfg(args: argparse.Namespace) -> Any:
    from uvms.bus.session import bus_config_from_args
    from uvms.scenario import ScenarioError

    try:
        return bus_config_from_args(args)
    except ValueError as exc:
        raise ScenarioError([str(exc)], "bus flags") from None


def _sched_args(args: argparse.Namespace, rt_default: int | None) -> dict:
    from uvms.bus.sched import cpu_set

    prio = rt_default if args.rt_priority is _RT_AUTO else args.rt_priority
    return {"rt_priority": prio, "cpus": cpu_set(args.cpu)}


def _cmd_sim(args: argparse.Namespace) -> int:
    from uvms.bus.sched import PLANT_RT_PRIORITY
    from uvms.nodes import run_plant

    if args.max_speed is not None and not args.lockstep:
        _err("uvms sim: --max-speed paces a lockstep run: add --lockstep (in real time the plant runs at 1x)")
        return EXIT_BAD_INPUT
    # lockstep has no deadline to keep: it waits for each command anyway
    sched = _sched_args(args, None if args.lockstep else PLANT_RT_PRIORITY)
    return run_plant(_scenario_with_sets(args), _bus_cfg(args), args.lockstep, args.command_timeout, **sched,
                     max_speed=args.max_speed)


def _cmd_controller(args: argparse.Namespace) -> int:
    from uvms.bus.sched import CONTROLLER_RT_PRIORITY
    from uvms.nodes import run_controller

    return run_controller(_scenario_with_sets(args), _bus_cfg(args), args.arm, args.telemetry_every,
                          pilot_timeout_s=args.pilot_timeout, stale_after_s=args.stale_after,
                          **_sched_args(args, CONTROLLER_RT_PRIORITY))


def _cmd_up(args: argparse.Namespace) -> int:
    from uvms.nodes import up

    s = _scenario_with_sets(args)  # validate here: a bad file fails before any process starts
    del s
    return up(args.scenario, args.set, _bus_cfg(args), args.lockstep, args.duration, users_file=args.users,
              realtime=not args.no_realtime, demo=args.demo, console_args=_console_security_argv(args))


def _console_security_argv(args: argparse.Namespace) -> list[str]:
    """``uvms up``'s console flags (its address and security flags), checked as the console
    checks them (exit 2 naming the flag and the rule, before any process starts), as the
    console's command line."""
    from uvms.server.main import check_security_arguments, security_argv

    check_security_arguments(args._parser, args)
    if args.demo and args.certfile:
        args._parser.error("--demo with --certfile: the demo pilot calls the console at 127.0.0.1 and "
                           "cannot check its certificate there; drop one of the two flags")
    return ["--host", args.console_host, *security_argv(args)]


def _add_bus_processes(sub: Any) -> None:
    from uvms.bus.session import add_bus_arguments

    for name, helptext, handler in (
        ("sim", "the plant as a bus process (real time, or --lockstep)", _cmd_sim),
        ("controller", "the controller as a bus process", _cmd_controller),
        ("up", "the whole system on loopback: plant and controller processes, status lines", _cmd_up),
    ):
        p = sub.add_parser(name, help=helptext, description=helptext)
        p.add_argument("--scenario", default="paper-sim", metavar="FILE|NAME", help="default: paper-sim")
        p.add_argument("--duration", type=_positive_float, metavar="S", help="override duration_s")
        p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key (repeatable)")
        if name in ("sim", "up"):
            p.add_argument("--lockstep", action="store_true",
                           help="step only when the command for the current sample has arrived (deterministic)")
        if name == "sim":
            p.add_argument("--max-speed", type=positive_number, default=None, metavar="X",
                           help="with --lockstep: at most X simulated seconds per second (default: as fast "
                                "as the controller answers; 1 to watch it at real-time speed)")
            p.add_argument("--command-timeout", type=_positive_float, default=None, metavar="PERIODS",
                           help="watchdog: go safe when the command is older than this many control periods "
                                "(default: 0.05 s, the rig adapter's setting; a late command meanwhile is counted)")
        if name == "up":
            p.add_argument("--demo", action="store_true",
                           help="a demo pilot (the console user \"demo\") takes control through the console, "
                                "arms once the plant runs and hands control to the first operator who asks "
                                "(nothing else arms: without it, take control and arm in the console)")
            p.add_argument("--users", metavar="FILE",
                           help="the console's users file (default $XDG_CONFIG_HOME/uvms/users.toml; a first "
                                "start creates it with user admin and prints a one-time password)")
        if name in ("sim", "controller"):
            p.add_argument("--rt-priority", type=_rt_priority, default=_RT_AUTO, metavar="N|off",
                           help="run at SCHED_FIFO priority N, 1-99 (default: "
                                + ("50 in real time, off in lockstep" if name == "sim" else "49")
                                + "); off: normal priority. Needs CAP_SYS_NICE or an rtprio limit; "
                                  "without, the process says so and runs at normal priority")
            p.add_argument("--cpu", type=_cpu_spec, default="first" if name == "sim" else "any",
                           metavar="N|first|last|any",
                           help="keep to this CPU (default: " + ("the first, when there are two or more: "
                                "the console keeps to the last" if name == "sim" else "any") + ")")
        if name == "up":
            p.add_argument("--no-realtime", action="store_true",
                           help="run the plant and the controller at normal priority (default: SCHED_FIFO "
                                "when allowed, see uvms sim --help)")
            from uvms.server.main import add_security_arguments

            g = p.add_argument_group("the console (handed on to it, see python -m uvms.server --help)")
            g.add_argument("--console-host", default="127.0.0.1", metavar="ADDR",
                           help="the address the console serves on (default 127.0.0.1; 0.0.0.0: every "
                                "interface, then name its other names with --allowed-host)")
            add_security_arguments(g)
            p.set_defaults(_parser=p)
        if name == "controller":
            p.add_argument("--arm", action="store_true", help="arm at start (default: start disarmed)")
            p.add_argument("--telemetry-every", type=_positive_int, default=10, metavar="N",
                           help="publish telemetry every N samples (default 10: 100 Hz at 1 kHz)")
            p.add_argument("--pilot-timeout", type=_positive_float, default=None, metavar="S",
                           help="an arm under a pilot lease disarms when no Pilot naming a holder "
                                "arrived for S seconds (default 1, or $UVMS_PILOT_TIMEOUT_S)")
            p.add_argument("--stale-after", type=_positive_float, default=0.1, metavar="S",
                           help="no State for S seconds: the state is stale, commanding stops and ops "
                                "needing a fresh state are refused (default 0.1; a test bench on a "
                                "shared, loaded machine may loosen it)")
        add_bus_arguments(p)
        p.set_defaults(handler=handler)


# --------------------------------------------------------------------------------------------
# uvms users add|list|remove|passwd|role: the console's users file
# --------------------------------------------------------------------------------------------


def _read_password(prompt: str) -> str | None:
    """A password from stdin when piped (its first line), else typed twice on the terminal;
    None when the terminal answer is empty (then one is generated)."""
    if not sys.stdin.isatty():
        return sys.stdin.readline().rstrip("\r\n")
    import getpass

    first = getpass.getpass(f"{prompt} (empty: generate a one-time password): ")
    if not first:
        return None
    if getpass.getpass("again: ") != first:
        raise ValueError("password: the two entries differ")
    return first


def _cmd_users(args: argparse.Namespace) -> int:
    from uvms.server.auth import UserError, UserStore, default_users_path

    store = UserStore(args.users or default_users_path())
    try:
        if args.action == "list":
            users = store.list()
            if not users:
                print(f"no users in {store.path}")
            for u in users:
                note = "  (one-time password: must change it)" if u["must_change"] else ""
                print(f"{u['name']:<32}  {u['role']:<8}{note}".rstrip())
        elif args.action == "add":
            pw = _read_password(f"password for {args.name}")
            got = store.add(args.name, args.role, pw or None)
            if pw:
                print(f"added {args.name} ({args.role}) to {store.path}")
            else:
                print(f"added {args.name} ({args.role}) to {store.path} with one-time password {got} "
                      "(to be changed at the first login)")
        elif args.action == "remove":
            store.remove(args.name)
            print(f"removed {args.name} from {store.path} (a running console ends their sessions at their "
                  "next request)")
        elif args.action == "passwd":
            if store.get(args.name) is None:
                raise UserError(f"name {args.name!r}: no such user")
            pw = _read_password(f"new password for {args.name}")
            got = store.set_password(args.name, pw or None)
            print(f"password of {args.name} changed" + ("" if pw else f": one-time password {got}"))
        elif args.action == "role":
            store.set_role(args.name, args.role)
            print(f"{args.name} is now {args.role}")
    except (UserError, ValueError) as e:
        _err(f"uvms users: {e}")
        return EXIT_BAD_INPUT
    return EXIT_OK


def _add_users(sub: Any) -> None:
    from uvms.server.auth import ROLES

    p = sub.add_parser("users", help="manage the console's users (names, roles, passwords)",
                       description="Manage the console's users file (argon2id hashes only, mode 0600). "
                                   "Passwords come from stdin when piped, else are typed (or generated: a "
                                   "one-time password the user must change at the first login).")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--users", metavar="FILE", help="the users file (default $XDG_CONFIG_HOME/uvms/users.toml)")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    actions.add_parser("list", parents=[common], help="list the users and their roles")
    a = actions.add_parser("add", parents=[common], help="add a user")
    a.add_argument("name")
    a.add_argument("--role", required=True, choices=ROLES)
    a = actions.add_parser("remove", parents=[common], help="remove a user")
    a.add_argument("name")
    a = actions.add_parser("passwd", parents=[common], help="set a user's password")
    a.add_argument("name")
    a = actions.add_parser("role", parents=[common], help="change a user's role")
    a.add_argument("name")
    a.add_argument("role", choices=ROLES)
    p.set_defaults(handler=_cmd_users)


# --------------------------------------------------------------------------------------------
# uvms rig / standin-rig: the ROS 2 rig adapter and a simulator standing in for the rig
# --------------------------------------------------------------------------------------------


def _cmd_rig(args: argparse.Namespace) -> int:
    from uvms.nodes import rig_estimator
    from uvms.rig.node import run_rig

    return run_rig(args.config, _bus_cfg(args), command_timeout_s=args.command_timeout,
                   input_timeout_s=args.input_timeout, duration_s=args.duration, robot_flag=args.robot,
                   estimator_factory=rig_estimator)


def _add_rig(sub: Any) -> None:
    from uvms.bus.session import add_bus_arguments

    p = sub.add_parser("rig", help="the ROS 2 rig adapter: the rig's topics (via zenoh-bridge-ros2dds) <-> our bus",
                       description="Bridge a ROS 2 rig to the bus (docs/rig.md): its odometry, joint states and "
                                   "force become our state, our command its body wrench (or thruster) and joint "
                                   "effort topics; zero efforts when commands stop.")
    p.add_argument("--config", required=True, metavar="RIG.TOML", help="the rig configuration (docs/rig.md)")
    p.add_argument("--command-timeout", type=_positive_float, default=0.05, metavar="S",
                   help="watchdog: zero efforts to the rig when no command arrived for this long (default 0.05 s)")
    p.add_argument("--input-timeout", type=_positive_float, default=None, metavar="S",
                   help="publish no state while the joint states or the force are older than this "
                        "(default: 2 x the command timeout, at least 0.1 s)")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="stop after this long (default: run until Ctrl-C)")
    add_bus_arguments(p)
    p.set_defaults(handler=_cmd_rig, robot=None)


def _cmd_standin_rig(args: argparse.Namespace) -> int:
    from uvms.nodes import RawScenarioPlant, ScenarioPlant
    from uvms.rig.config import load_rig_config
    from uvms.rig.errors import RigConfigError
    from uvms.rig.standin import run_standin

    try:
        cfg = load_rig_config(args.config)
    except RigConfigError as exc:
        _err(str(exc))
        return EXIT_BAD_INPUT
    raw = cfg.navigation.source == "raw"  # the rig's raw sensors: the plant with its sensor suite
    try:
        plant = (RawScenarioPlant if raw else ScenarioPlant)(_scenario_with_sets(args))
    except ValueError as exc:
        _err(f"uvms standin-rig: {exc}")
        return EXIT_BAD_INPUT
    return run_standin(cfg, plant, _bus_cfg(args), truth=not args.no_truth,
                       hold_s=args.hold, log_path=args.log, answer_wait_s=args.answer_wait or 0.0)


def _add_standin_rig(sub: Any) -> None:
    from uvms.bus.session import add_bus_arguments

    p = sub.add_parser("standin-rig", help="a simulated rig behind the ROS 2 topics of a rig configuration",
                       description="The scenario's plant behind exactly the rig's ROS 2 topics (raw Zenoh keys, "
                                   "CDR), in real time: a stand-in for testing `uvms rig` (docs/rig.md).")
    p.add_argument("--config", required=True, metavar="RIG.TOML", help="the rig configuration (docs/rig.md)")
    p.add_argument("--scenario", default="tank", metavar="FILE|NAME", help="the plant's scenario (default: tank)")
    p.add_argument("--duration", type=_positive_float, metavar="S", help="override duration_s")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="override a scenario key (repeatable)")
    p.add_argument("--hold", type=_positive_float, default=10.0, metavar="S",
                   help="hold the plant in place until the first non-zero command, at most this long (default 10 s)")
    p.add_argument("--answer-wait", type=_positive_float, default=None, metavar="S",
                   help="before stepping, wait up to S for the command answering the sample (default: "
                        "never, pure real time)")
    p.add_argument("--log", metavar="FILE", help="write every sample as CSV (true force, applied effort, ...)")
    p.add_argument("--no-truth", action="store_true", help="do not publish our Truth topic")
    add_bus_arguments(p)
    p.set_defaults(handler=_cmd_standin_rig, robot=None)


# --------------------------------------------------------------------------------------------
# uvms campaign FILE --out DIR / uvms campaign replay DIR RUN
# --------------------------------------------------------------------------------------------


def _cmd_campaign(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvms.campaign import load_campaign, run_campaign, summary_line

    target = args.target
    if target[0] == "replay":
        return _cmd_campaign_replay(args, target[1:])
    if len(target) != 1:
        _err(f"uvms campaign: expected one campaign FILE (or `replay DIR RUN`), got {' '.join(target)}")
        return EXIT_BAD_INPUT
    if args.out is None:
        _err("uvms campaign: --out DIR is required")
        return EXIT_BAD_INPUT
    if args.scheduler is not None and args.workers is not None:
        _err("uvms campaign: --workers sizes the embedded cluster; with --scheduler the cluster has its own")
        return EXIT_BAD_INPUT
    camp = load_campaign(target[0])
    out = Path(args.out)

    def engine():
        from uvms.campaign_dask import DaskEngine

        return DaskEngine(scheduler=args.scheduler, n_workers=args.workers)

    # a batch system's notice (SIGTERM): as Ctrl-C, finished rows written, cluster closed
    with _sigterm_as_interrupt():
        try:
            status, summary = run_campaign(camp, out, engine)
        except (OSError, TimeoutError) as exc:  # the scheduler cannot be reached, the disk is full, ...
            _err(f"uvms campaign: {type(exc).__name__}: {exc}")
            return EXIT_FAILED
    print(summary_line(summary, out))
    return status


def _cmd_campaign_replay(args: argparse.Namespace, rest: list[str]) -> int:
    from pathlib import Path

    from uvms.campaign import replay
    from uvms.runner import DesignRefused

    if len(rest) != 2 or not rest[1].isdigit():
        _err("uvms campaign replay: expected DIR RUN (RUN: the row's run number)")
        return EXIT_BAD_INPUT
    out, run = Path(rest[0]), int(rest[1])
    try:
        status, row, diff, same_code = replay(out, run)
    except DesignRefused as exc:
        _err(f"uvms campaign replay: {exc}")
        return EXIT_BAD_INPUT
    verdict = "held its envelopes" if row["ok"] else (
        f"BREACH on {row['first_breach_channel']} at t = {row['first_breach_t_s']:.3f} s"
        if row["first_breach_t_s"] is not None else "left an envelope")
    print(f"run {run}: {verdict}; smallest relative margin {row['margin_rel']:.4g} ({row['margin_rel_channel']}); "
          f"outputs in {out / f'replay-{run}'}/")
    if diff:
        why = "" if same_code else (" (the code changed since the campaign ran: code_sha256 in "
                                    f"{out}/campaign.json differs; the same code gives the same row)")
        _err(f"uvms campaign replay: the replay differs from the campaign's row in: {', '.join(diff)}{why}")
    else:
        print(f"run {run}: the same verdict and figures as the campaign's row, bit for bit")
    return status


def _add_campaign(sub: Any) -> None:
    p = sub.add_parser(
        "campaign", help="many varied runs of a scenario on Dask (results.parquet, summary.json, figures)",
        usage="uvms campaign FILE|NAME --out DIR [--workers N | --scheduler tcp://HOST:PORT]\n"
              "       uvms campaign replay DIR RUN",
        description="Run a campaign (docs/method.md, Campaigns): every run of the file's draws and grid, on an "
                    "embedded Dask LocalCluster or an existing cluster; rows go to DIR/results.parquet as they "
                    "finish, then DIR/summary.json and the figures. Rerunning the same command resumes it. "
                    "`replay DIR RUN` re-runs one row with every output of `uvms run` into DIR/replay-RUN/. "
                    "Exit 0 when every run held, 1 when any did not, 2 for bad input.")
    p.add_argument("target", nargs="+", metavar="FILE|NAME",
                   help="a campaign file, or a shipped one (paper-robustness); or: replay DIR RUN")
    p.add_argument("--out", metavar="DIR", help="output directory (created; an existing one of the same campaign resumes)")
    p.add_argument("--workers", type=_positive_int, metavar="N",
                   help="worker processes of the embedded cluster (default: one per CPU)")
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help="run on an existing Dask cluster (dask scheduler / dask worker) instead of an embedded one")
    p.set_defaults(handler=_cmd_campaign)


# --------------------------------------------------------------------------------------------
# uvms urdf PRESET
# --------------------------------------------------------------------------------------------


def _cmd_urdf(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvms.sim.presets import PRESETS, preset
    from uvms.sim.urdf import panel_urdf, robot_urdf

    if args.preset not in PRESETS:
        _err(f"uvms urdf: unknown robot preset {args.preset!r}; the presets are: {', '.join(PRESETS)}")
        return EXIT_BAD_INPUT
    params = preset(args.preset)
    text = panel_urdf(params) if args.panel else robot_urdf(params)
    if args.out in (None, "-"):
        sys.stdout.write(text)
        return EXIT_OK
    out = Path(args.out)
    if out.is_dir():
        _err(f"uvms urdf: --out {out} is a directory; give a file name, e.g. {out / (args.preset + '.urdf')}")
        return EXIT_BAD_INPUT
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(out)
    except OSError as exc:
        _err(f"uvms urdf: cannot write {out}: {exc.strerror or exc}; choose a writable --out")
        return EXIT_FAILED
    what = "the panel" if args.panel else f"the {args.preset} robot"
    _err(f"uvms urdf: wrote {what} to {out}")
    return EXIT_OK


def _add_urdf(sub: Any) -> None:
    p = sub.add_parser(
        "urdf", help="the robot of a preset as URDF (hull, thrusters, arm, tool; or the panel)",
        description="Write the URDF of a robot preset (sim/urdf.py): the hull, the thrusters where the allocation "
                    "has them, every arm link and joint (arm_joint_1..n), the DH frames and the tool; root "
                    "base_link = the body frame (FRD, docs/conventions.md). The console's 3D view and the Rerun "
                    "recordings draw the same file; a ROS 2 rig can give it to robot_state_publisher. "
                    "--panel writes the panel instead (root world). Exit 2 for an unknown preset.")
    p.add_argument("preset", metavar="PRESET", help="a robot preset: paper-auv or tank")
    p.add_argument("--out", "-o", metavar="FILE", help="write to FILE (default: standard output)")
    p.add_argument("--panel", action="store_true", help="the panel (root world, NED) instead of the robot")
    p.set_defaults(handler=_cmd_urdf)


def _cmd_export(args: argparse.Namespace) -> int:
    from pathlib import Path

    from uvms.export import export_mcap

    try:
        path, counts = export_mcap(Path(args.run_dir), Path(args.out) if args.out else None)
    except FileNotFoundError as exc:
        _err(f"uvms export mcap: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:
        _err(f"uvms export mcap: cannot write {args.out or Path(args.run_dir) / 'run.mcap'}: "
             f"{exc.strerror or exc}; choose a writable --out")
        return EXIT_FAILED
    size = path.stat().st_size / 1e6
    print(f"uvms export mcap: wrote {path} ({size:.1f} MB: " +
          ", ".join(f"{n} {t}" for t, n in counts.items()) + "); open it in Foxglove")
    return EXIT_OK


def _add_export(sub: Any) -> None:
    p = sub.add_parser("export", help="export a run directory for other tools (mcap: Foxglove, ROS 2)",
                       description="Export a run directory written by `uvms run --out DIR`.")
    fmt = p.add_subparsers(dest="format", required=True, metavar="FORMAT")
    m = fmt.add_parser("mcap", help="one MCAP file (JSON messages with their schemas) for Foxglove and ROS 2 users",
                       description="Write RUN as MCAP (uvms/export.py): /uvms/sample (every column of "
                                   "timeseries.parquet, every row), /tf (world -> vehicle, NED as the run's "
                                   "columns, at most every 20 ms), /uvms/events (foxglove.Log); times are the "
                                   "run's simulated time. Exit 2 when RUN is not a run directory.")
    m.add_argument("run_dir", metavar="RUN", help="a directory written by `uvms run --out RUN`")
    m.add_argument("--out", "-o", metavar="FILE", help="default: RUN/run.mcap")
    m.set_defaults(handler=_cmd_export)


# --------------------------------------------------------------------------------------------
# The parser
# --------------------------------------------------------------------------------------------

COMMANDS: dict[str, Register] = {
    "scenarios": _add_scenarios,
    "scenario": _add_scenario,
    "run": _add_run,
    "design": _add_design,
    "report": _add_report,
    "bench": _add_bench,
    "soak": _add_soak,
    "bus": _add_bus_processes,
    "rig": _add_rig,
    "standin-rig": _add_standin_rig,
    "users": _add_users,
    "campaign": _add_campaign,
    "urdf": _add_urdf,
    "export": _add_export,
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
