"""Errors that the CLI turns into one line on stderr and exit status 2."""

from __future__ import annotations


class CovermoveError(ValueError):
    """Bad input: a scenario file, an override, a plan or a command-line value."""


class ScenarioError(CovermoveError):
    """A scenario that breaks a rule of docs/model.md §1.2, §4–§5; the message names the file, the key and the rule."""

    def __init__(self, source: str, key: str, rule: str) -> None:
        self.source, self.key, self.rule = source, key, rule
        super().__init__(f"{source}: {key}: {rule}")


class PlanError(CovermoveError):
    """A plan (speeds and guards) that does not fit its scenario."""


class ProblemTooLarge(CovermoveError):
    """A solver refused an instance whose estimated size exceeds its limits."""


class TrainingInterrupted(KeyboardInterrupt):
    """A training run stopped on SIGINT or SIGTERM after writing its checkpoint; ``--resume`` continues it.

    A :class:`KeyboardInterrupt`, so that code which catches errors (a reproduction's job runner) lets it through."""

    def __init__(self, signum: int, update: int, run_dir: object) -> None:
        import signal

        self.signum, self.update, self.run_dir = signum, update, run_dir
        name = signal.Signals(signum).name
        super().__init__(f"{name}: stopped after update {update}, checkpoint written; continue with --resume")
