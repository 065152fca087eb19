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
