"""The ``covermove`` command line (SPEC §6). Heavy modules are imported inside the commands."""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path
from typing import Any, NoReturn

EXIT_BAD_INPUT = 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def _floats(text: str, what: str) -> list[float]:
    from covermove.errors import CovermoveError

    try:
        values = [float(x) for x in text.replace(" ", "").split(",") if x != ""]
    except ValueError:
        raise CovermoveError(f"{what}: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise CovermoveError(f"{what}: no values given")
    return values


def _rows(text: str, what: str) -> list[list[float]]:
    """Rows separated by ';', values by ','; e.g. ``"3,3;3,0"``."""
    return [_floats(row, what) for row in text.split(";") if row.strip()]


def _scenario(args: argparse.Namespace):
    from covermove.scenario import load_scenario

    overrides: dict[str, Any] = {"n_robots": getattr(args, "robots", None)}
    if getattr(args, "positions", None) is not None:
        overrides["positions"] = _floats(args.positions, "--positions")
    return load_scenario(args.scenario, **overrides)


def _save_plot(fig: Any, path: str) -> None:
    from covermove.plots import save_figure

    save_figure(fig, path)
    print(f"wrote {path}", file=sys.stderr)


# --------------------------------------------------------------------------- commands


def cmd_scenarios(args: argparse.Namespace) -> int:
    from covermove.scenario import PRESETS, load_scenario

    if args.scenario is None:
        print(f"{'preset':<8}{'route':>7}{'robots':>8}  adversaries (z-set, zone at reference)")
        for name in PRESETS:
            s = load_scenario(name)
            advs = "; ".join(
                f"{a.name} z∈{_set(a.positions)} zone [{a.zone(a.reference)[0]:g}, {a.zone(a.reference)[1]:g}]"
                for a in s.adversaries
            )
            print(f"{name:<8}{s.route_length:>7g}{s.n_robots:>8}  {advs}")
        return 0
    s = _scenario(args)
    print(f"scenario {s.name}: route [0, {s.route_length:g}], {s.n_robots} robots starting at {list(s.start)}")
    print(
        f"  max_speed {s.max_speed:g}, dt {s.dt:g}, time_penalty {s.time_penalty:g}, "
        f"guard_strength {s.guard_strength:g}, risk_scale {s.risk_scale:g}, max_steps {s.max_steps}, "
        f"allow_reverse {str(s.allow_reverse).lower()}"
    )
    for j, a in enumerate(s.adversaries):
        p = a.profile
        shape = (
            f"triangle left {p.left:g} right {p.right:g} peak {p.peak:g}"
            + (f" power {p.power:g}" if p.power != 1 else "")
            if p.kind == "triangle"
            else "table " + " ".join(f"({x:g}, {y:g})" for x, y in p.points)
        )
        lo, hi = a.zone(a.reference)
        print(f"  [{j}] {a.name}: z ∈ {_set(a.positions)}, reference {a.reference:g}, zone [{lo:g}, {hi:g}], {shape}")
    return 0


def _set(values: tuple[float, ...]) -> str:
    if len(values) > 3 and all(b - a == 1 for a, b in itertools.pairwise(values)):
        return f"{{{values[0]:g},…,{values[-1]:g}}}"
    return "{" + ",".join(f"{v:g}" for v in values) + "}"


def _report(result: Any, args: argparse.Namespace) -> None:
    if args.json:
        print(json.dumps(result.to_json()))
    else:
        print(
            f"{result.method} on {result.scenario.name} ({result.scenario.n_robots} robots, adversaries at "
            f"{', '.join(f'{z:g}' for z in result.positions)}): cost {result.cost:.4f} = risk {result.risk:.4f} "
            f"+ time {result.time_penalty:.4f}, {result.steps} steps, {result.solve_seconds:.3f} s"
        )
        if result.lower_bound is not None:
            print(f"  lower bound {result.lower_bound:.4f}, gap {result.gap:.2e}")
        if result.details.get("optimal_over_truncated_episodes") is False:
            print(
                "  optimal among crossings that finish within max_steps; by SPEC §1 a truncated episode (robots "
                f"that never arrive) is only bounded below by {result.details['truncation_bound']:g}"
            )
    if args.plot:
        from covermove.plots import plot_trajectory

        label = result.method + (f" ({result.details['mode']})" if "mode" in result.details else "")
        _save_plot(plot_trajectory(result.scenario, result.trajectory, method=label), args.plot)


def _check_plot_path(args: argparse.Namespace) -> None:
    from covermove.errors import CovermoveError
    from covermove.plots import SAVE_FORMATS

    if getattr(args, "plot", None) and Path(args.plot).suffix.lower() not in SAVE_FORMATS:
        raise CovermoveError(f"--plot: {args.plot}: unsupported figure format (use {', '.join(SAVE_FORMATS)})")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (value > 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def cmd_solve(args: argparse.Namespace) -> int:
    from covermove.errors import CovermoveError
    from covermove.solvers import solve

    _check_plot_path(args)
    scenario = _scenario(args)
    options: dict[str, Any] = {} if args.speed_levels is None else {"speed_levels": args.speed_levels}
    if args.max_transitions is not None:
        if args.method != "exact":
            raise CovermoveError("--max-transitions applies to --method exact only")
        options["max_transitions"] = args.max_transitions
    if args.move:
        from covermove.adaptation import run

        moves = []
        for text in args.move:
            step, _, positions = text.partition(":")
            if not step.strip().isdigit() or not positions:
                raise CovermoveError(f"--move: expected STEP:Z1,Z2,…, got {text!r}")
            moves.append((int(step), _floats(positions, "--move")))
        _report(run(scenario, args.method, moves, **options), args)
        return 0
    _report(solve(scenario, args.method, positions=None, **options), args)
    return 0


def _load_plan(path: str) -> dict[str, Any]:
    """A plan file: ``{speeds, guards?, positions?}`` or the JSON that ``solve --json`` prints."""
    from covermove.errors import CovermoveError

    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise CovermoveError(f"{path}: cannot read plan: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CovermoveError(f"{path}: malformed JSON: {exc}") from None
    if isinstance(data, dict) and isinstance(data.get("trajectory"), dict):  # the output of solve --json
        data = {**data["trajectory"], "positions": data.get("adversary_schedule", data.get("positions"))}
    if not isinstance(data, dict) or "speeds" not in data:
        raise CovermoveError(f"{path}: a plan needs 'speeds' (and optionally 'guards', 'positions')")
    for key in ("speeds", "guards"):
        rows = data.get(key)
        if rows is not None and not (isinstance(rows, list) and all(isinstance(r, list) for r in rows)):
            raise CovermoveError(f"{path}: {key}: expected a list of rows, one per step")
    z = data.get("positions")
    if z is not None:
        flat = z if not (isinstance(z, list) and z and isinstance(z[0], list)) else [v for row in z for v in row]
        if not isinstance(z, list) or not z or any(isinstance(v, bool) or not isinstance(v, int | float) for v in flat):
            raise CovermoveError(f"{path}: positions: expected adversary positions (one list, or one row per step)")
    return data


def _plan_trajectory(args: argparse.Namespace, plan: dict[str, Any]):
    """Replay a plan on the scenario of ``args``; the plan's own adversary positions unless ``--positions``."""
    from covermove.errors import CovermoveError
    from covermove.trajectory import replay

    scenario = _scenario(args)
    n = scenario.n_robots
    for key in ("speeds", "guards"):
        rows = plan.get(key)
        if rows is not None and any(len(r) != n for r in rows):
            raise CovermoveError(f"{key}: every row needs {n} values, one per robot")
    z = plan.get("positions") if args.positions is None else None
    if z is not None and len(z) and isinstance(z[0], list):
        z = z[: len(plan["speeds"])]  # a schedule: one row per step
    elif z is None:
        z = scenario.reference_positions
    return scenario, replay(scenario, z, plan["speeds"], plan.get("guards"))


def cmd_simulate(args: argparse.Namespace) -> int:
    from covermove.errors import CovermoveError
    from covermove.solvers import SolveResult

    plan: dict[str, Any] = _load_plan(args.plan) if args.plan else {}
    if args.speeds is not None:
        plan["speeds"] = _rows(args.speeds, "--speeds")
    if args.guards is not None:
        rows = _rows(args.guards, "--guards")
        if any(not float(g).is_integer() for row in rows for g in row):
            raise CovermoveError("--guards: guard indices must be integers (-1 = no guard)")
        plan["guards"] = [[int(g) for g in row] for row in rows]
    if "speeds" not in plan:
        raise CovermoveError("simulate needs --speeds or --plan")
    _check_plot_path(args)
    scenario, trajectory = _plan_trajectory(args, plan)
    z = tuple(float(v) for v in trajectory.adversary_positions[0]) if trajectory.steps else scenario.reference_positions
    _report(SolveResult("replay", scenario, z, trajectory, 0.0), args)
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from covermove import plots

    if args.plan:
        scenario, trajectory = _plan_trajectory(args, _load_plan(args.plan))
        fig = plots.plot_trajectory(scenario, trajectory)
    else:
        scenario = _scenario(args)
        fig = plots.plot_environment(scenario, scenario.reference_positions)
    _save_plot(fig, args.out)
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from covermove.report import compare

    methods = [m for m in args.methods.split(",") if m]
    compare(args.scenarios, methods, out=Path(args.out), n_robots=args.robots, speed_levels=args.speed_levels)
    return 0


# --------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="covermove",
        description="Plan how a team of robots crosses a route under adversarial risk (bounding overwatch).",
    )
    parser.add_argument("--version", action="version", version="covermove 0.1.0")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def scenario_args(p: argparse.ArgumentParser, positions: bool = True) -> None:
        p.add_argument("scenario", help="a preset (M1, M2, M3) or a TOML file")
        p.add_argument("--robots", type=int, metavar="N", help="number of robots (overrides the scenario)")
        if positions:
            p.add_argument("--positions", metavar="Z1,Z2,…", help="adversary positions (default: the reference)")

    def output_args(p: argparse.ArgumentParser) -> None:
        p.add_argument("--json", action="store_true", help="print one JSON object (SPEC §6)")
        p.add_argument("--plot", metavar="FILE", help="write the trajectory figure (png, pdf or svg)")

    p = sub.add_parser("scenarios", help="list the presets, or show one scenario")
    p.add_argument("scenario", nargs="?", help="a preset or a TOML file to show")
    p.add_argument("--robots", type=int, metavar="N", help=argparse.SUPPRESS)
    p.set_defaults(func=cmd_scenarios)

    p = sub.add_parser("solve", help="plan with a method and report the replayed cost")
    scenario_args(p)
    p.add_argument("--method", default="exact", help="exact, baseline or full-speed (default: exact)")
    p.add_argument(
        "--speed-levels", type=int, metavar="K", help="speed lattice {0, vmax/K, …, vmax} (default K = vmax)"
    )
    p.add_argument(
        "--max-transitions",
        type=_positive,
        metavar="T",
        help="exact: refuse problems above T transitions (default 2e9)",
    )
    p.add_argument(
        "--move",
        action="append",
        metavar="STEP:Z1,…",
        help="move the adversaries at STEP (repeatable): exact re-plans closed-loop, others keep their plan",
    )
    output_args(p)
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("simulate", help="replay a plan through the cost model and report its cost")
    scenario_args(p)
    p.add_argument("--speeds", metavar="ROWS", help='speeds per step, e.g. "3,3;3,0" (rows ";", robots ",")')
    p.add_argument("--guards", metavar="ROWS", help='guards per step, e.g. --guards="0,0;-1,0" (default: best)')
    p.add_argument("--plan", metavar="FILE", help="a JSON plan: {speeds, guards, positions} or solve --json output")
    output_args(p)
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("plot", help="draw a scenario's risk profiles, or a plan's trajectory with --plan")
    scenario_args(p)
    p.add_argument("--plan", metavar="FILE", help="a JSON plan or solve --json output: draw its trajectory")
    p.add_argument("--out", "-o", required=True, metavar="FILE", help="the figure to write (png, pdf or svg)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("compare", help="solve scenarios with several methods; write a cost table and figures")
    p.add_argument("scenarios", nargs="+", help="presets or TOML files")
    p.add_argument("--methods", default="exact,baseline,full-speed", help="comma-separated methods")
    p.add_argument("--robots", type=int, metavar="N", help="number of robots (overrides the scenarios)")
    p.add_argument("--speed-levels", type=int, metavar="K", help="speed lattice for exact and baseline")
    p.add_argument("--out", default="results", metavar="DIR", help="output folder (default: results)")
    p.set_defaults(func=cmd_compare)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from covermove.errors import CovermoveError

    try:
        return args.func(args)
    except CovermoveError as exc:
        print(f"covermove: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"covermove: error: {exc.filename or ''}: {exc.strerror}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
