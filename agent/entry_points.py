"""Plug-ins by entry point, the parts every kind shares (plants: :mod:`dobdrive.agent.plant_plugins`, roads:
:mod:`dobdrive.agent.road_plugins`): which are installed, and calling one with every failure one line."""

from __future__ import annotations

import pkgutil

__all__ = ["installed_plugins", "call_plugin"]


def installed_plugins(group: str, builtins) -> dict[str, str]:
    """The installed entry points of ``group``: name -> ``"package.module:callable"`` (none imported).

    Read from the installed distributions' metadata each time; one named like a built-in (in ``builtins``) is
    left out: the built-in wins.
    """
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=group) if ep.name not in builtins}


def call_plugin(label: str, target: str, arguments: dict, error: type[Exception]):
    """Import ``target`` (``"package.module:callable"``) and call it with ``arguments`` as keywords.

    Raises
    ------
    error
        The target does not import (``"<label> does not import: ..."``) or raised (``"<label> raised: ..."``);
        one line, the plug-in's exception named.
    """
    try:
        factory = pkgutil.resolve_name(target)
    except Exception as exc:  # the user's package: any failure to import is reported, as one line
        raise error(f"{label} does not import: {type(exc).__name__}: {exc}") from None
    try:
        return factory(**arguments)
    except Exception as exc:
        raise error(f"{label} raised: {type(exc).__name__}: {exc}") from None
