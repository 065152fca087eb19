"""The method registry: what every planning method declares, so the CLI, reports and experiments need not know it.

A method is one module with ``plan(scenario, adversary_positions, **options) -> Plan``; a closed-loop method also
has ``policy(scenario, **options) -> Policy``, and a method that knows its work up front has
``estimate(scenario, **options) -> WorkEstimate``, which refuses (:class:`~covermove.errors.ProblemTooLarge`) what
its ``plan`` would refuse. Its :class:`Method` entry declares its options (the CLI builds its flags and their
validation from them), whether it is closed-loop and the optional packages it needs; what gaps are measured against
is :mod:`covermove.ruler`'s to say. Adding a method is adding a module and a :func:`register` call; nothing else
changes.

The options are declared here, not in the solver modules, so that the command line builds its parser without
importing numpy or a solver (``covermove --help`` stays fast; ``benchmarks/cli_startup.py``).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Protocol, runtime_checkable

from covermove import checks
from covermove.errors import CovermoveError


@dataclass(frozen=True)
class Option:
    """One option a method takes: a Python keyword, its CLI flag, its rule (:mod:`covermove.checks`) and help."""

    name: str  # the keyword, e.g. "speed_levels"; the flag is --speed-levels
    rule: checks.Check  # checks a Python value and reads command-line text
    help: str
    metavar: str = "VALUE"
    label: str | None = None  # how messages name it (default: its keyword), e.g. "speed levels K"

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    def check(self, value: Any) -> Any:
        """The validated value, or a one-line error naming the option."""
        return self.rule(value, self.label or self.name)


@runtime_checkable
class WorkEstimate(Protocol):
    """What a method's ``estimate`` returns: the estimated wall time and a one-line description of the work."""

    @property
    def seconds(self) -> float: ...

    def describe(self) -> str: ...


@dataclass(frozen=True)
class Method:
    """A planning method and what it declares about itself."""

    name: str
    module: str  # defines plan(scenario, adversary_positions, **options) -> Plan
    summary: str
    options: tuple[Option, ...] = ()
    closed_loop: bool = False  # the module also defines policy(scenario, **options) -> Policy
    requires: tuple[tuple[str, str], ...] = ()  # optional packages: (import name, pip extra)
    argument: str | None = None  # "name:ARG" passes ARG as this option (e.g. "run_dir" for policy:RUN_DIR)

    @property
    def option_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.options)

    def check_options(self, options: Mapping[str, Any]) -> dict[str, Any]:
        """Validated options; one this method does not take is an error that names what it takes."""
        by_name = {o.name: o for o in self.options}
        checked: dict[str, Any] = {}
        for key, value in options.items():
            if key == self.argument:
                checked[key] = value
                continue
            if key not in by_name:
                takes = ", ".join(by_name) or "no options"
                raise CovermoveError(f"method {self.name!r} does not take {key!r} (it takes: {takes})")
            checked[key] = by_name[key].check(value)
        return checked

    def load(self) -> ModuleType:
        """The method's module, once its optional packages are importable."""
        for package, extra in self.requires:
            try:
                importlib.import_module(package)
            except ImportError:
                raise CovermoveError(
                    f"method {self.name!r} needs the package {package}: pip install 'covermove[{extra}]'"
                ) from None
        return importlib.import_module(self.module)

    def estimate(self, scenario: Any, **options: Any) -> WorkEstimate | None:
        """The work of this method's plan for ``scenario`` (a :class:`~covermove.route.scenario.Scenario`) with
        these options, before any is done: ``None`` for a method without an up-front estimate.

        Raises :class:`~covermove.errors.ProblemTooLarge` (one line, with the estimate) where the method's plan
        would refuse the problem at once (it applies the same check), and
        :class:`~covermove.errors.CovermoveError` for an option the method does not take or a bad value.
        """
        checked = self.check_options(options)
        estimate = getattr(self.load(), "estimate", None)
        return None if estimate is None else estimate(scenario, **checked)

    def policy(self, scenario: Any, **options: Any) -> Any:
        """The closed-loop policy (a :data:`covermove.route.trajectory.Policy`) of a closed-loop method."""
        if not self.closed_loop:
            raise CovermoveError(f"method {self.name!r} is open-loop: it has no feedback policy")
        return self.load().policy(scenario, **self.check_options(options))


METHODS: dict[str, Method] = {}
"""Method name → its declaration, in registration order."""


def register(method: Method) -> Method:
    """Add a method to the registry (its name must be new)."""
    if method.name in METHODS:
        raise ValueError(f"method {method.name!r} is already registered")
    METHODS[method.name] = method
    return method


def get_method(spec: str) -> tuple[Method, dict[str, Any]]:
    """The method named by ``spec`` (``"exact"``, or ``"policy:RUN_DIR"`` for a method that takes an argument)
    and the options the argument sets."""
    if not isinstance(spec, str):
        raise CovermoveError(f"a method name is a string, got {type(spec).__name__}")
    name, colon, argument = spec.partition(":")
    method = METHODS.get(name)
    if method is None:
        raise CovermoveError(f"unknown method {spec!r} (known: {', '.join(method_specs())})")
    if method.argument is None and colon:
        raise CovermoveError(f"method {name!r} takes no ':' argument")
    if method.argument is not None:
        if not argument:
            raise CovermoveError(f"method {name!r} needs an argument: {name}:{method.argument.upper()}")
        return method, {method.argument: argument}
    return method, {}


def method_specs() -> list[str]:
    """How each method is named on the command line (``policy:RUN_DIR`` for one with an argument)."""
    return [m.name + (f":{m.argument.upper()}" if m.argument else "") for m in METHODS.values()]


def all_options(methods: Iterable[Method] | None = None) -> dict[str, Option]:
    """Every option of the given methods (default: all), by name, first declaration wins."""
    out: dict[str, Option] = {}
    for method in METHODS.values() if methods is None else methods:
        for option in method.options:
            out.setdefault(option.name, option)
    return out


# --------------------------------------------------------------------------- the options


SPEED_LEVELS = Option(
    "speed_levels",
    checks.integer(1, 10**6),
    "speed lattice {0, vmax/K, …, vmax}: K intervals, K+1 speeds (default K = vmax)",
    "K",
    "speed levels K",
)
MAX_TRANSITIONS = Option(
    "max_transitions",
    checks.POSITIVE,
    "refuse problems above T transitions (defaults: exact 1e11, groups 2e10 over all splits)",
    "T",
)
KERNEL_CHOICES = ("auto", "numba", "numpy")
KERNEL = Option(
    "kernel",
    checks.choice(*KERNEL_CHOICES),
    "the exact solver's sweep: auto (default: the numpy sweep where its estimate is below the compiled kernel's "
    "with its start-up, else the kernel), numba (the compiled kernel) or numpy (the reference)",
    "NAME",
)
GROUPS = Option(
    "groups",
    checks.integer(1, 64),
    "the group planner: robots move in at most K groups (default 3; docs/model.md §3.5)",
    "K",
    "groups K",
)


def check_memory_limit(value: Any) -> float:
    """The lattice solvers' ``memory_limit`` (bytes; a Python keyword of their ``plan``, not a command-line flag)."""
    return checks.POSITIVE(value, "memory_limit")


DEFAULT_METHOD = "exact"
COMPARED_BY_DEFAULT = ("exact", "baseline", "full-speed")

register(
    Method(
        "exact",
        "covermove.solvers.exact",
        "the certified optimum over the speed lattice (dynamic programming); closed-loop",
        options=(SPEED_LEVELS, MAX_TRANSITIONS, KERNEL),
        closed_loop=True,
    )
)
register(
    Method(
        "groups",
        "covermove.solvers.groups",
        "the exact optimum over plans in which the robots move in at most K groups (any team size); closed-loop",
        options=(GROUPS, SPEED_LEVELS, MAX_TRANSITIONS),
        closed_loop=True,
    )
)
register(
    Method(
        "baseline",
        "covermove.solvers.baseline",
        "the paper's naive baseline: one common speed per step, greedy guards",
        options=(SPEED_LEVELS,),
    )
)
register(Method("full-speed", "covermove.solvers.full_speed", "every robot at full speed, best guards per step"))
register(
    Method(
        "policy",
        "covermove.learning.policy",
        "a team trained by covermove train (deterministic actions); closed-loop",
        closed_loop=True,
        requires=(("torch", "rl"),),
        argument="run_dir",
    )
)

MAX_TIME_LIMIT = 1e20
"""The largest time limit (seconds): SCIP's ``limits/time`` takes no more."""


TIME_LIMIT = Option(
    "time_limit",
    checks.number(0, MAX_TIME_LIMIT, open_low=True),
    "wall-clock limit of an optimiser in seconds (minlp default 600, the paper's protocol; surrogate 60, checked "
    "between trials)",
    "SECONDS",
)
WARM_START = Option(
    "warm_start",
    checks.choice("none", "baseline", "exact"),
    "start the MINLP from this method's plan: none, baseline or exact (default baseline; within the time limit)",
    "METHOD",
)
HORIZON = Option(
    "horizon",
    checks.integer(1, 10**5),
    "steps the open-loop optimisers plan over (minlp default: n × the fastest crossing, at least the warm start's "
    "length; surrogate default: max_steps)",
    "T",
    "horizon T",
)
BUDGET = Option(
    "budget",
    checks.integer(1, 10**6),
    "trials (cost evaluations) the surrogate optimiser may spend, the full-speed trial included (default 200)",
    "N",
)
SEED = Option("seed", checks.SEED, "random seed of a stochastic method (default 0)", "S")


register(
    Method(
        "minlp",
        "covermove.solvers.minlp",
        "the open-loop MINLP over a horizon, solved by SCIP (global, with a dual bound); time-limited",
        options=(TIME_LIMIT, WARM_START, HORIZON),
        requires=(("pyscipopt", "minlp"),),
    )
)
register(
    Method(
        "surrogate",
        "covermove.solvers.surrogate",
        "surrogate-model optimisation of the open-loop speeds (Optuna's Gaussian process), best guards per step",
        options=(TIME_LIMIT, BUDGET, HORIZON, SEED),
        requires=(("optuna", "surrogate"), ("scipy", "surrogate"), ("torch", "surrogate")),
    )
)
