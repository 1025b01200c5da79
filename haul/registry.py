"""One small, explicit registry mechanism shared by every component kind.

A :class:`Registry` maps names to components (classes or factories) of one kind.
:class:`Registries` holds one registry per kind.  Nothing registers itself at
import time: the core's own components are added by :func:`haul.components.register`
and every plugin's by the ``register(registries)`` function its ``haul.plugins``
entry point names.  :func:`build_registries` builds a fresh, fully populated set;
:func:`get_registries` caches one per process.
"""
from __future__ import annotations

import importlib.metadata
import inspect
import logging
import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable, Dict, Iterator, List, Optional, Tuple

log = logging.getLogger(__name__)

#: Entry-point group that plugins declare in their ``pyproject.toml``.
ENTRY_POINT_GROUP = "haul.plugins"

#: Registry kinds, and the Hydra config group that mirrors each one.
KINDS: Dict[str, str] = {
    "sources": "dataset",
    "skeletons": "skeleton",
    "features": "features",
    "aligners": "aligner",
    "encoders": "encoder",
    "classifiers": "classifier",
    "robots": "robot",
    "playback": "playback",
}


#: reStructuredText roles and literals in a docstring's first sentence (``task=list`` shows it plain)
_ROLE = re.compile(r":[a-z]+:`~?(?:[\w.]*\.)?([^`]+)`")
_LITERAL = re.compile(r"``([^`]+)``|`([^`]+)`")


def doc_line(doc: str, limit: int = 120) -> str:
    """The first sentence of a docstring's first paragraph, plain (roles and literals unmarked),
    cut before an aside past ``limit`` characters: a component's one-line description."""
    from haul.help import short

    para = " ".join(inspect.cleandoc(doc).split("\n\n")[0].split())  # cleandoc: blank lines of spaces too
    para = _LITERAL.sub(lambda m: m.group(1) or m.group(2), _ROLE.sub(r"\1", para))
    m = re.search(r"(?<!\bal)(?<!\be\.g)(?<!\bi\.e)\.\s+(?=[A-Z(])", para)
    return short((para[:m.start()] if m else para).rstrip(" .;:"), limit)


class RegistryError(KeyError):
    """A name that is unknown to, or already taken in, a registry."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


@dataclass
class Entry:
    """One registered component."""

    name: str
    obj: Any
    origin: str
    doc: str = ""


class Registry:
    """Names to components of one kind.

    Parameters
    ----------
    kind : str
        What the registry holds, e.g. ``"encoders"``; used in error messages.
    """

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._entries: Dict[str, Entry] = {}

    def add(self, name: str, obj: Any, *, origin: str = "haul", doc: Optional[str] = None) -> Any:
        """Register ``obj`` under ``name``; refuse a name that is taken.

        Returns ``obj`` so that it can be used as ``x = reg.add("x", X)``.
        """
        if not isinstance(name, str) or not name:
            raise RegistryError(f"{self.kind}: a component name must be a non-empty string, got {name!r}")
        if name in self._entries:
            prev = self._entries[name]
            raise RegistryError(
                f"{self.kind}: the name {name!r} is already registered by {prev.origin} "
                f"({_qualname(prev.obj)}); {origin} tried to register {_qualname(obj)} under the same name"
            )
        if doc is None:
            doc = doc_line(getattr(obj, "__doc__", None) or "")
        self._entries[name] = Entry(name, obj, origin, doc)
        return obj

    def get(self, name: str) -> Any:
        """Return the component registered under ``name``."""
        try:
            return self._entries[name].obj
        except KeyError:
            known = ", ".join(sorted(self._entries)) or "none"
            raise RegistryError(f"{self.kind}: no component named {name!r}; known: {known}") from None

    def entry(self, name: str) -> Entry:
        self.get(name)
        return self._entries[name]

    def names(self) -> List[str]:
        return sorted(self._entries)

    def create(self, cfg: Any, group: str, **extra: Any) -> Any:
        """Instantiate the component named by ``cfg.name`` with the group's other keys.

        Parameters
        ----------
        cfg : DictConfig or mapping
            One config group's node, e.g. ``cfg.encoder``.
        group : str
            The config group, for error messages (``encoder.name``, ``encoder``).
        **extra
            Keywords added by the caller (``random_state``, ``dtype``, ``device``).

        Raises
        ------
        haul.errors.ConfigError
            Naming ``<group>.name`` for an unknown component and ``<group>`` for rejected keys.
        """
        from omegaconf import OmegaConf

        from haul.errors import ConfigError

        node = OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg)
        try:
            cls = self.get(node.get("name"))
        except RegistryError as exc:
            raise ConfigError(f"{group}.name", str(exc)) from None
        kwargs = {k: v for k, v in node.items() if k != "name"}
        try:
            return cls(**kwargs, **extra)
        except (TypeError, ValueError, KeyError) as exc:
            msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
            name = str(node.get("name"))
            raise ConfigError(group, msg if msg.startswith(name) else f"{name}: {msg}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[Entry]:
        return iter(self._entries[n] for n in self.names())

    def __len__(self) -> int:
        return len(self._entries)


class Registries:
    """One :class:`Registry` per kind in :data:`KINDS`, as attributes."""

    def __init__(self) -> None:
        self._by_kind = {kind: Registry(kind) for kind in KINDS}
        self.plugins: List[Tuple[str, str]] = []  # (entry point name, value) of loaded plugins
        self.failed_plugins: List[Tuple[str, str]] = []  # (entry point name, message)

    def __getattr__(self, kind: str) -> Registry:
        by_kind = self.__dict__.get("_by_kind", {})
        if kind in by_kind:
            return by_kind[kind]
        raise AttributeError(f"no registry kind {kind!r}; kinds: {', '.join(KINDS)}")

    def __getitem__(self, kind: str) -> Registry:
        return getattr(self, kind)

    def kinds(self) -> List[str]:
        return list(self._by_kind)


def plugin_entry_points() -> List[importlib.metadata.EntryPoint]:
    """Installed ``haul.plugins`` entry points, sorted by name."""
    eps = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return sorted(eps, key=lambda ep: ep.name)


def _load_plugin(reg: Registries, ep: importlib.metadata.EntryPoint) -> None:
    try:
        fn: Callable[[Registries], None] = ep.load()
    except Exception as exc:  # a broken install must not take haul down: say which one, go on
        msg = f"plugin {ep.name!r} ({ep.value}) failed to import and is skipped: {type(exc).__name__}: {exc}"
        log.warning("%s", msg)
        reg.failed_plugins.append((ep.name, msg))
        return
    if not callable(fn):
        msg = f"plugin {ep.name!r} ({ep.value}) is skipped: its entry point must name a register(registries) function"
        log.warning("%s", msg)
        reg.failed_plugins.append((ep.name, msg))
        return
    origin = f"plugin {ep.name!r}"
    try:
        fn(_Scoped(reg, origin))
    except Exception as exc:  # a failing register must not take haul down either: undo its additions, go on
        for kind in reg.kinds():
            r = reg[kind]
            for name in [e.name for e in r if e.origin == origin]:
                del r._entries[name]
        msg = f"plugin {ep.name!r} ({ep.value}) failed to register and is skipped: {type(exc).__name__}: {exc}"
        log.warning("%s", msg)
        reg.failed_plugins.append((ep.name, msg))
        return
    reg.plugins.append((ep.name, ep.value))


class _Scoped:
    """View of :class:`Registries` that stamps every ``add`` with its origin."""

    def __init__(self, reg: Registries, origin: str) -> None:
        self._reg = reg
        self._origin = origin

    def __getattr__(self, kind: str) -> "_ScopedRegistry":
        return _ScopedRegistry(getattr(self._reg, kind), self._origin)

    def __getitem__(self, kind: str) -> "_ScopedRegistry":
        return getattr(self, kind)


@dataclass
class _ScopedRegistry:
    registry: Registry
    origin: str

    def add(self, name: str, obj: Any, *, doc: Optional[str] = None) -> Any:
        return self.registry.add(name, obj, origin=self.origin, doc=doc)

    def __getattr__(self, attr: str) -> Any:
        return getattr(self.registry, attr)


def build_registries(load_plugins: bool = True) -> Registries:
    """A fresh set of registries holding the core components and, optionally, every plugin's."""
    from haul import components

    reg = Registries()
    components.register(_Scoped(reg, "haul"))
    if load_plugins:
        for ep in plugin_entry_points():
            _load_plugin(reg, ep)
    return reg


@lru_cache(maxsize=1)
def get_registries() -> Registries:
    """The process-wide registries (built once, read-only by convention)."""
    return build_registries()


def _qualname(obj: Any) -> str:
    mod = getattr(obj, "__module__", None)
    name = getattr(obj, "__qualname__", None) or type(obj).__name__
    return f"{mod}.{name}" if mod else name
