"""File utilities every output goes through: probe before the work, write to a temporary file, rename.

A failed or interrupted command never truncates an existing output and never
leaves a temporary file behind (the temporary is removed on any exception,
Ctrl-C and SIGTERM included; the command line turns SIGTERM into the same
exception as Ctrl-C).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from dobdrive.agent.errors import ScenarioError

__all__ = ["check_writable", "check_output_folder", "write_atomically", "atomic_temporary", "publish",
           "safe_file_names", "report_study"]


def safe_file_names(names) -> list[str]:
    """File-name parts made from free text (case names such as "80 km/h, 1600 kg"): letters, digits, ``.``,
    ``-`` and ``_`` only (so never a ``/`` or a ``..`` that leaves the folder), unique, never empty or hidden."""
    import re

    out, seen = [], {}
    for name in names:
        safe = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._") or "case"
        seen[safe] = seen.get(safe, 0) + 1
        out.append(safe if seen[safe] == 1 else f"{safe}_{seen[safe]}")
    return out


def check_writable(path_text: str, field: str, suffixes: tuple[str, ...] = ()) -> Path:
    """Fail before any work if ``path_text`` cannot be written (missing folder, no permission, wrong suffix)."""
    path = Path(path_text)
    if suffixes and not path.name.lower().endswith(tuple(s.lower() for s in suffixes)):
        raise ScenarioError(f"{field}: {path_text!r} must end in {' or '.join(suffixes)}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ScenarioError(f"{field}: folder {str(folder)!r} does not exist")
    if path.is_dir():
        raise ScenarioError(f"{field}: {path_text!r} is a folder, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise ScenarioError(f"{field}: cannot write {path_text!r} (permission denied)")
    try:  # the temporary file the result will be written to, then renamed
        handle, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(handle)
        os.unlink(probe)
    except OSError as exc:
        raise ScenarioError(f"{field}: cannot write in {str(folder)!r} ({exc.strerror})") from None
    return path


def check_output_folder(path_text: str, field: str, create: bool = False) -> Path:
    """A folder outputs go into: it must exist (or be creatable with ``create``) and be writable."""
    path = Path(path_text)
    if path.exists() and not path.is_dir():
        raise ScenarioError(f"{field}: {path_text!r} is a file; give a folder")
    if not path.exists():
        if not create:
            raise ScenarioError(f"{field}: folder {path_text!r} does not exist")
        check_writable(str(path), field)
        try:
            path.mkdir()
        except OSError as exc:
            raise ScenarioError(f"{field}: cannot create {path_text!r} ({exc.strerror})") from None
    check_writable(str(path / "probe"), field)
    return path


def atomic_temporary(path: Path, suffix: str = ".tmp") -> str:
    """A new temporary file beside ``path`` (hidden name), for a write that is renamed onto ``path``."""
    handle, temporary = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent or ".")
    os.close(handle)
    return temporary


def publish(temporary: str, path: Path) -> None:
    """Rename a finished temporary file onto ``path`` with the usual permissions."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(temporary, 0o666 & ~umask)
    os.replace(temporary, path)


def write_atomically(path: Path, write, suffix: str = ".tmp") -> None:
    """Call ``write(temporary_path)`` and rename onto ``path``: a failed run never truncates ``path``."""
    path = Path(path)
    temporary = atomic_temporary(path, suffix)
    try:
        write(temporary)
        publish(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise


def report_study(data, text: str, findings, footer: str, plot_path: Path | None = None, draw=None,
                 as_json: bool = False) -> int:
    """How a study command ends: its plot written atomically (``draw(data, path)``), then ``data`` as JSON, or
    the ``text`` table, the ``findings`` as bullets and the ``footer`` in parentheses; exit status 0."""
    import json

    if plot_path:
        write_atomically(plot_path, lambda tmp: draw(data, tmp))
    if as_json:
        print(json.dumps(data))
        return 0
    print(text)
    print()
    for line in findings:
        print(f"- {line}")
    print(f"({footer}{'; plot: ' + str(plot_path) if plot_path else ''})")
    return 0
