"""Hydra search-path plugin shipped with haul.

Adds, ahead of haul's packaged configs, the config folders of installed haul plugins
(``<plugin package>/conf``) and the user's own config folder: ``$HAUL_CONFIG_DIR`` if set,
else ``./conf`` when it exists.  A config there with the same group and name as a packaged
one replaces it; a new name adds an option (e.g. ``conf/dataset/mylab.yaml`` gives
``+dataset=mylab``).
"""
from __future__ import annotations

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class HaulSearchPathPlugin(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        # only for haul's own app, whose primary config is the package haul.config
        if not any(e.path in ("pkg://haul.config", "pkg://haul/config") for e in search_path.get_path()):
            return
        from haul.config_paths import extra_search_paths

        for provider, path in reversed(extra_search_paths()):
            search_path.prepend(provider=provider, path=path, anchor=None)
