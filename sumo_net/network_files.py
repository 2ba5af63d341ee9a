"""A built network's files: their names, reading and checking them (:func:`read_network`: complete, intact,
not stale), and the cache folder the runners keep networks in (:func:`cache_dir`)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shlex
import tempfile
from dataclasses import dataclass
from pathlib import Path

from dobdrive.agent.errors import NetworkError
from dobdrive.sumo_net.network_config import BUILDER_VERSION, ROADS, NetworkConfig

__all__ = ["FILE_SUFFIXES", "NetworkFiles", "file_names", "file_digest", "read_network", "cache_dir"]

FILE_SUFFIXES = (".net.xml", ".rou.xml", ".sumocfg")  # named after the road: ellipse.net.xml, ...


@dataclass(frozen=True)
class NetworkFiles:
    """Paths of a built network."""

    folder: Path
    net: Path
    routes: Path
    additional: Path
    config: Path
    report: dict

    @property
    def max_lane_error_m(self) -> float:
        """Largest distance between the ego lane's centre line and the designed road [m]."""
        return float(self.report["ego_lane_max_error_m"])

    @property
    def edges(self) -> list[str]:
        return list(self.report["edges"])


def file_names(road: str) -> tuple[str, str, str, str]:
    """(network, routes, zones, configuration) file names of a built road (named after it; a character other than
    a letter, digit, ``.``, ``_`` or ``-`` in a plug-in road's name is ``_`` there)."""
    stem = re.sub(r"[^\w.-]", "_", road, flags=re.ASCII).lstrip(".") or "road"
    return f"{stem}.net.xml", f"{stem}.rou.xml", "crosswind.add.xml", f"{stem}.sumocfg"


def file_digest(path: Path) -> str:
    """SHA-256 of a file's content (hex)."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def read_network(folder: str | os.PathLike, expect: NetworkConfig | None = None,
                 rebuild_hint: str | None = None) -> NetworkFiles:
    """Open a built network folder; check it is complete, intact and (with ``expect``) not stale.

    Raises
    ------
    NetworkError
        Missing, unreadable or damaged files (their SHA-256 differs from the
        build's), or files built from another configuration.  ``rebuild_hint``
        (a ``dobdrive net build ...`` command) is named in the message.
    """
    folder = Path(folder)
    hint = (f"; rebuild it with: {rebuild_hint}" if rebuild_hint
            else f" (rebuild with: dobdrive net build --out {shlex.quote(str(folder))})")
    build_json = folder / "build.json"
    if not build_json.is_file():
        raise NetworkError(f"network: {build_json} is missing{hint}")
    try:
        report = json.loads(build_json.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise NetworkError(f"network: unreadable {build_json}: {exc}{hint}") from None
    if not _ours(report):
        raise NetworkError(f"network: {folder} was built by another dobdrive version{hint}")
    if expect is not None and report.get("config_digest") != expect.digest():
        raise NetworkError(f"network: {folder} is stale (built from another configuration){hint}")
    names = file_names(report["road"])
    _check_intact(folder, names, report.get("files") or {}, hint)
    net, routes, zones, sumocfg = (folder / name for name in names)
    return NetworkFiles(folder, net, routes, zones, sumocfg, report)


def _ours(report) -> bool:
    """A ``build.json`` of this builder's version, of a built-in road or of a sampled one (it has the geometry's
    digest)."""
    if not isinstance(report, dict) or report.get("builder_version") != BUILDER_VERSION:
        return False
    road = report.get("road")
    return road in ROADS or (isinstance(road, str) and isinstance(report.get("geometry_digest"), str))


def _check_intact(folder: Path, names, recorded: dict, hint: str) -> None:
    """:class:`NetworkError` for a file of ``names`` that is missing, unreadable or not what the build wrote
    (its SHA-256 is not the ``recorded`` one)."""
    for name in names:
        path = folder / name
        if not path.is_file():
            raise NetworkError(f"network: {path} is missing{hint}")
        try:
            actual = file_digest(path)
        except OSError as exc:
            raise NetworkError(f"network: unreadable {path}: {exc.strerror}{hint}") from None
        if recorded.get(name) != actual:
            raise NetworkError(f"network: {path} is damaged (its content changed since the build){hint}")


def cache_dir() -> Path:
    """Where the runners keep built networks ($DOBDRIVE_CACHE, else $XDG_CACHE_HOME/dobdrive, else ~/.cache/dobdrive)."""
    explicit = os.environ.get("DOBDRIVE_CACHE")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "dobdrive"


def _usable_cache() -> Path:
    """The cache folder, created if needed; :class:`NetworkError` naming DOBDRIVE_CACHE when it cannot be used."""
    folder = cache_dir()
    name = "DOBDRIVE_CACHE" if os.environ.get("DOBDRIVE_CACHE") else "the network cache (set DOBDRIVE_CACHE to move it)"
    if folder.exists() and not folder.is_dir():
        raise NetworkError(f"DOBDRIVE_CACHE: {name} {str(folder)!r} is a file, not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle, probe = tempfile.mkstemp(prefix=".probe.", dir=folder)
        os.close(handle)
        os.unlink(probe)
    except OSError as exc:
        raise NetworkError(f"DOBDRIVE_CACHE: cannot write in {name} {str(folder)!r} ({exc.strerror or exc})") from None
    return folder
