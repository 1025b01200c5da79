"""``haul --help``: the page Hydra prints through ``hydra.help.template`` and ``--help GROUP``.

The template (``haul/config/hydra/help/haul.yaml``) interpolates ``${haul_help:tasks}`` and
``${haul_help:groups}``; this module registers that resolver, which lists every config group
on Hydra's search path (plugins' and ``./conf`` included) with its real options: the
structured-config schemas (``*_schema``) are left out.  An option's one-line description is the
first sentence of the comment block that opens its YAML file.

``python -m haul --help GROUP`` (e.g. ``--help encoder``) prints one group's options with their
descriptions; :func:`group_help` handles it before Hydra parses the command line.
"""
from __future__ import annotations

import importlib.resources
import re
import sys
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from omegaconf import OmegaConf

RESOLVER = "haul_help"
HIDDEN_SUFFIX = "_schema"
# Hydra groups worth showing a haul user (the rest stay behind --hydra-help)
HYDRA_GROUPS = ("hydra/launcher",)
NO_DESCRIPTION = "(no description: its YAML file has no opening comment)"


def _loader():
    from hydra.core.global_hydra import GlobalHydra

    return GlobalHydra.instance().config_loader()


def groups(loader=None) -> List[str]:
    """haul's config groups (top level, not Hydra's), sorted, then the shown Hydra groups."""
    from hydra.core.object_type import ObjectType

    loader = loader or _loader()
    names = [g for g in loader.list_groups("") if g != "hydra"
             and loader.get_group_options(g, ObjectType.CONFIG)]
    return sorted(names) + [g for g in HYDRA_GROUPS if loader.get_group_options(g, ObjectType.CONFIG)]


def options(group: str, loader=None) -> List[str]:
    """The selectable options of ``group`` (schemas left out)."""
    from hydra.core.object_type import ObjectType

    loader = loader or _loader()
    return sorted(o for o in loader.get_group_options(group, ObjectType.CONFIG) if not o.endswith(HIDDEN_SUFFIX))


def _yaml_text(source, config_path: str) -> Optional[str]:
    name = f"{config_path}.yaml"
    try:
        if source.scheme() == "file":
            return (Path(source.path) / name).read_text(encoding="utf-8")
        if source.scheme() == "pkg":
            return importlib.resources.files(source.path).joinpath(name).read_text(encoding="utf-8")
    except (OSError, ModuleNotFoundError, ValueError):
        return None
    return None


def first_sentence(text: str, limit: int = 100) -> str:
    """The first sentence of the comment block opening a YAML file ('' when there is none)."""
    block = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        block.append(line.lstrip("#").strip())
    s = " ".join(b for b in block if b)
    m = re.search(r"(?<!\bal)(?<!\be\.g)(?<!\bi\.e)[.;]\s+(?=[A-Z(`$])", s)
    s = (s[:m.start()] if m else s).rstrip(" .;:")
    return s if len(s) <= limit else s[:limit - 1].rstrip() + "…"


def short(text: str, limit: int = 80) -> str:
    """``text`` cut before its first aside (`` (``, ``; ``, ``: `` after 20 characters) when longer than ``limit``."""
    if len(text) <= limit:
        return text
    cuts = [i for i in (text.find(" (", 20), text.find("; ", 20), text.find(": ", 20)) if i > 0]
    text = text[:min(cuts)] if cuts else text
    return text if len(text) <= limit else text[:limit - 1].rstrip() + "…"


def describe(group: str, loader=None, limit: int = 100) -> Dict[str, str]:
    """``{option: one-line description}`` for ``group`` (the first source that has the option wins)."""
    loader = loader or _loader()
    out = {}
    for opt in options(group, loader):
        path = f"{group}/{opt}"
        for src in loader.get_sources():
            if src.is_config(path):
                text = _yaml_text(src, path)
                if text is not None:
                    out[opt] = first_sentence(text, limit)
                    break
        out.setdefault(opt, "")
    return out


def groups_listing(loader=None, width: int = 100) -> str:
    """One entry per group, ``  encoder         dmp, gmm, hmm``, wrapped to ``width``."""
    import textwrap

    loader = loader or _loader()
    lines = []
    for g in groups(loader):
        if g != "task":  # the tasks have their own section, with descriptions
            lines += textwrap.wrap(", ".join(options(g, loader)), width=width, initial_indent=f"  {g:<15} ",
                                   subsequent_indent=" " * 18, break_on_hyphens=False)
    return "\n".join(lines)


def tasks_listing(loader=None) -> str:
    loader = loader or _loader()
    return "\n".join(f"  task={t:<10} {short(d)}" for t, d in describe("task", loader).items())


def group_page(group: str, loader=None, header: bool = True) -> str:
    """``--help GROUP``: the group's options with their one-line descriptions."""
    loader = loader or _loader()
    desc = describe(group, loader, limit=300)
    if not desc:
        known = ", ".join(groups(loader))
        return f"haul: error: no config group {group!r}; groups: {known}"
    sel = f"+{group}" if group == "dataset" else group
    pkg = group.replace("/", ".")
    head = ([f"{group}: choose one option with {sel}=OPTION; set its keys with {pkg}.KEY=VALUE",
             f"(python -m haul {sel}=OPTION --cfg job -p {pkg} prints them)", ""] if header
            else [f"{group} ({sel}=OPTION):"])
    import textwrap

    w = max(len(o) for o in desc)
    for o, d in desc.items():
        head += textwrap.wrap(d or NO_DESCRIPTION, width=100, initial_indent=f"  {o:<{w}}  ",
                              subsequent_indent=" " * (w + 4), break_on_hyphens=False)
    return "\n".join(head)


def options_listing(loader=None) -> str:
    """Every group's options with descriptions (``task=list`` prints it after the registries)."""
    loader = loader or _loader()
    return "\n".join(group_page(g, loader, header=False) for g in groups(loader))


def _resolve(what: str) -> str:
    text = {"groups": groups_listing, "tasks": tasks_listing}[what]()
    return text.replace("$", "$$")  # the help template goes through string.Template


def _unlisted(what: str) -> str:
    return f"(python -m haul --help lists the {what})"


def register_resolver(listing: bool = True) -> None:
    """Make ``${haul_help:groups}`` and ``${haul_help:tasks}`` available to the help template.

    Hydra resolves the template while it merges the configs of every run, and listing the groups
    walks the whole search path (about a second); so with ``listing`` False (a run without
    ``--help``: :func:`wants_help`) the resolver gives a one-line pointer to ``--help`` instead."""
    OmegaConf.register_new_resolver(RESOLVER, _resolve if listing else _unlisted, replace=True)


def wants_help(argv: Sequence[str]) -> bool:
    """Whether the command line asks for Hydra's help page (``--help`` or ``-h``)."""
    return any(a in ("--help", "-h") for a in argv)


def _wants_group_help(argv: Sequence[str]) -> Optional[str]:
    if not wants_help(argv):
        return None
    bare = [a for a in argv if not a.startswith("-") and "=" not in a]
    return bare[0] if bare else None


def group_help(argv: Sequence[str]) -> Optional[int]:
    """When ``argv`` is ``--help GROUP``: print the group's page, return the exit status (else None)."""
    group = _wants_group_help(argv)
    if group is None:
        return None
    from hydra import initialize_config_module

    with initialize_config_module(config_module="haul.config", version_base=None):
        page = group_page(group.replace(".", "/"))
    bad = page.startswith("haul: error:")
    print(page, file=sys.stderr if bad else sys.stdout)
    return 2 if bad else 0
