"""``task=list``: every registered component per registry, plugins included."""
from __future__ import annotations

from haul.help import options_listing
from haul.registry import KINDS
from haul.tasks.context import RunContext


def format_registries(reg) -> str:
    lines = []
    for kind in reg.kinds():
        r = reg[kind]
        lines.append(f"{kind} (config group: {KINDS[kind]}): {len(r)}")
        for e in r:
            origin = "" if e.origin == "haul" else f"  [{e.origin}]"
            doc = f"  {e.doc}" if e.doc else ""
            lines.append(f"  {e.name:<16}{doc}{origin}")
    if reg.plugins:
        lines.append("plugins: " + ", ".join(f"{n} ({v})" for n, v in reg.plugins))
    else:
        lines.append("plugins: none installed")
    for _, msg in reg.failed_plugins:
        lines.append(f"FAILED {msg}")
    return "\n".join(lines)


def run(ctx: RunContext) -> None:
    ctx.echo(format_registries(ctx.registries))
    ctx.echo("\nconfig groups and their options:\n" + options_listing())
