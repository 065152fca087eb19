"""A griffe extension for the API reference: Sphinx roles in docstrings become links.

covermove's docstrings cross-reference with Sphinx roles (``:func:`step```, ``:class:`~covermove.x.Y```). Markdown
has no such roles, so this rewrites each into an *optional* autorefs link: a link where the target is documented,
plain code where it is not (never a broken link). Relative targets are looked up in the object's class, then in its
module. A line ending in reST's literal-block marker ``::`` ends in ``:``, as Sphinx prints it.
"""

from __future__ import annotations

import re
from typing import Any

from griffe import Extension, Object

ROLE = re.compile(r":(?:py:)?(func|class|meth|attr|data|mod|exc|obj):`(~?)([\w.]+)(\(\))?`")
LITERAL_MARKER = re.compile(r"(\S)::$", re.MULTILINE)  # reST's "text::" before a literal block reads "text:"


def _target(obj: Object, role: str, name: str) -> str:
    """The full path of a role's target: as written, or looked up in the object's class, then its module."""
    if name.startswith("covermove"):
        return name
    first, dot, rest = name.partition(".")
    scope = obj if obj.is_class else obj.parent
    for holder in (scope, obj.module) if role in ("meth", "attr") else (obj.module,):
        if holder is not None and first in holder.members:
            member = holder.members[first]
            return (member.target_path if member.is_alias else member.path) + dot + rest
    return name if dot else f"{obj.module.path}.{name}"


def rewrite(obj: Object, text: str) -> str:
    """``text`` with every Sphinx role replaced by an optional cross-reference."""

    def link(match: re.Match[str]) -> str:
        role, short, name, call = match.groups()
        shown = (name.rsplit(".", 1)[-1] if short else name) + (call or "")
        return f'<autoref identifier="{_target(obj, role, name)}" optional><code>{shown}</code></autoref>'

    return LITERAL_MARKER.sub(r"\1:", ROLE.sub(link, text))


class SphinxRoles(Extension):
    """Rewrite the Sphinx roles of every docstring in the loaded package."""

    def on_package(self, *, pkg: Object, **kwargs: Any) -> None:
        seen: set[int] = set()
        stack = [pkg]
        while stack:
            obj = stack.pop()
            if id(obj) in seen or obj.is_alias:
                continue
            seen.add(id(obj))
            if obj.docstring is not None:
                obj.docstring.value = rewrite(obj, obj.docstring.value)
            stack.extend(member for member in obj.members.values() if not member.is_alias)
