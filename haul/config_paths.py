"""Where configs come from besides the packaged ``haul.config``: plugins and the user's folder."""
from __future__ import annotations

import importlib.resources
import importlib.util
import os
from pathlib import Path
from typing import List, Tuple

from haul.registry import plugin_entry_points

CONFIG_DIR_ENV = "HAUL_CONFIG_DIR"


def plugin_config_packages() -> List[str]:
    """``<top-level package>.conf`` of every installed haul plugin that ships one."""
    out: List[str] = []
    for ep in plugin_entry_points():
        top = ep.value.split(":")[0].split(".")[0]
        name = f"{top}.conf"
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            spec = None
        if spec is not None and name not in out:
            out.append(name)
    return out


def user_config_dir() -> Path | None:
    """``$HAUL_CONFIG_DIR``, else ``./conf`` if it is a folder, else None."""
    env = os.environ.get(CONFIG_DIR_ENV)
    if env:
        return Path(env).expanduser().resolve()
    here = Path.cwd() / "conf"
    return here.resolve() if here.is_dir() else None


def extra_search_paths() -> List[Tuple[str, str]]:
    """(provider, path) pairs in precedence order: user folder first, then plugins."""
    paths: List[Tuple[str, str]] = []
    user = user_config_dir()
    if user is not None:
        paths.append(("haul-user", f"file://{user}"))
    for pkg in plugin_config_packages():
        paths.append(("haul-plugin", f"pkg://{pkg}"))
    return paths
