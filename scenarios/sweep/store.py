"""Where a sweep's rows are kept: chunks written as they finish, one results file at the end, and resume.

Results are loss-free: finished rows are written in chunks into ``OUT.parts/``
(each chunk written to a temporary file and renamed), and consolidated into
``OUT`` (Parquet or CSV, by extension) at the end or on Ctrl-C.  ``--resume``
reads ``OUT`` and the chunks and runs only the missing rows; ``OUT.sweep.json``
holds the definition a resume must match.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

from dobdrive.agent.errors import ScenarioError
from dobdrive.scenarios.output.files import write_atomically
from dobdrive.scenarios.sweep.spec import SweepSpec

__all__ = ["read_results", "ResultStore"]


def _schema(parameters):
    import pyarrow as pa

    columns = [("case_id", pa.int64()), ("controller", pa.string())]
    columns += [(name, pa.float64()) for name in parameters]
    columns += [("status", pa.string()), ("stable", pa.bool_()), ("rms_lateral_m", pa.float64()),
                ("max_lateral_m", pa.float64()), ("unstable_at_s", pa.float64()), ("event", pa.string()),
                ("error", pa.string()), ("wall_s", pa.float64()), ("host", pa.string()), ("plant", pa.string()),
                ("path", pa.string())]
    return pa.schema(columns)


def _table(rows, parameters):
    import pyarrow as pa

    schema = _schema(parameters)
    return pa.table([pa.array([row.get(field.name) for row in rows], type=field.type) for field in schema],
                    schema=schema)


def _in_case_order(table) -> bool:
    """Whether the rows of ``table`` are sorted by (case_id, controller) already."""
    import numpy as np

    case = table.column("case_id").to_numpy()
    controller = table.column("controller").to_numpy()  # (objects: str, or None)
    if len(case) < 2:
        return True
    if np.any(case[1:] < case[:-1]):
        return False
    same = np.flatnonzero(case[1:] == case[:-1])
    return all(a is not None and b is not None and a <= b for a, b in zip(controller[same], controller[same + 1]))


def read_results(path) -> list[dict]:
    """Rows of a results file (Parquet or CSV by extension)."""
    path = Path(path)
    if path.suffix == ".csv":
        import pyarrow.csv as pacsv

        table = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(strings_can_be_null=True))
    else:
        import pyarrow.parquet as pq

        table = pq.read_table(path)
    return table.to_pylist()


def _checked_out(out) -> Path:
    """``out`` as a path to a ``.parquet`` or ``.csv`` file in a folder that exists."""
    path = Path(out)
    if path.suffix not in (".parquet", ".csv"):
        raise ScenarioError(f"out: must end in .parquet or .csv (got {str(out)!r})")
    if not path.parent.is_dir():
        raise ScenarioError(f"out: folder {str(path.parent)!r} does not exist")
    if path.is_dir():
        raise ScenarioError(f"out: {str(out)!r} is a folder, not a file")
    return path


class ResultStore:
    """Chunked, rename-safe result storage with resume.

    Parameters
    ----------
    out : path
        ``.parquet`` or ``.csv``.
    spec : SweepSpec
    resume, force : bool
        An existing ``out`` (or unconsolidated chunks) needs one of them.
    """

    def __init__(self, out, spec: SweepSpec, parameters, resume: bool = False, force: bool = False) -> None:
        self.out = _checked_out(out)
        self.parts = self.out.with_name(self.out.name + ".parts")
        self.meta = self.out.with_name(self.out.name + ".sweep.json")
        self.parameters = list(parameters)
        self.spec = spec
        self.digest = spec.digest()
        self.rows: list[dict] = []
        self._pending: list[dict] = []
        self._tables: list = []  # the chunks written, as tables (rows of a resumed file are not among them)
        self._chunk = 0
        self._last_flush = time.monotonic()
        self._take_over(out, resume, force)
        try:
            self.parts.mkdir(exist_ok=True)
            self._write_meta()
        except OSError as exc:
            raise ScenarioError(f"out: cannot write in {str(self.out.parent)!r} ({exc.strerror})") from None
        self._chunk = 1 + max([int(p.stem.split("-")[1]) for p in self.parts.glob("chunk-*.parquet")] or [0])

    def _take_over(self, out, resume: bool, force: bool) -> None:
        """What is there already: refused, resumed (its rows loaded) or, with ``force``, removed."""
        exists = self.out.exists() or self.parts.exists()
        if exists and not (resume or force):
            raise ScenarioError(f"out: {str(out)!r} exists (use --resume to finish it or --force to replace it)")
        if resume and exists:
            self._load_existing()
        elif force:
            for path in (self.out, self.meta):
                if path.exists():
                    path.unlink()
            shutil.rmtree(self.parts, ignore_errors=True)

    def _write_meta(self) -> None:
        text = json.dumps({"digest": self.digest, "sweep": self.spec.as_dict(), "parameters": self.parameters}, indent=1)
        write_atomically(self.meta, lambda tmp: Path(tmp).write_text(text))

    def _load_existing(self) -> None:
        try:
            meta = json.loads(self.meta.read_text())
        except (OSError, ValueError):
            raise ScenarioError(f"resume: {str(self.out)!r} has no readable {self.meta.name}; cannot check it "
                                "belongs to this sweep (use --force to replace it)") from None
        if meta.get("digest") != self.digest:
            raise ScenarioError(f"resume: {str(self.out)!r} was written by a different sweep "
                                "(other scenario, parameters, controllers, grid, ranges, seed or --batch); "
                                "use --force to replace it")
        rows = []
        if self.out.exists():
            rows.extend(read_results(self.out))
        for part in sorted(self.parts.glob("chunk-*.parquet")):
            rows.extend(read_results(part))
        unique = {}
        for row in rows:
            unique[(int(row["case_id"]), row["controller"])] = row
        self.rows = list(unique.values())

    def done(self) -> set[tuple[int, str]]:
        return {(int(r["case_id"]), r["controller"]) for r in self.rows}

    def add(self, row: dict, flush_rows: int = 64, flush_s: float = 2.0) -> None:
        self.rows.append(row)
        self._pending.append(row)
        if len(self._pending) >= flush_rows or time.monotonic() - self._last_flush > flush_s:
            self.flush()

    def extend(self, rows: list[dict]) -> None:
        """Rows that finished together (a batch): one chunk."""
        self.rows.extend(rows)
        self._pending.extend(rows)
        self.flush()

    def flush(self) -> None:
        """Write the pending rows as one chunk (temporary file, then rename)."""
        import pyarrow.parquet as pq

        self._last_flush = time.monotonic()
        if not self._pending:
            return
        table = _table(self._pending, self.parameters)
        write_atomically(self.parts / f"chunk-{self._chunk:06d}.parquet", lambda tmp: pq.write_table(table, tmp))
        self._tables.append(table)
        self._chunk += 1
        self._pending = []

    def consolidate(self) -> None:
        """All rows, sorted by (case_id, controller), into ``out``; the chunks are removed after."""
        self.flush()
        if sum(table.num_rows for table in self._tables) == len(self.rows):  # every row is in a chunk's table
            import pyarrow as pa

            table = pa.concat_tables(self._tables) if self._tables else _table([], self.parameters)
            if not _in_case_order(table):  # (a batch's chunks come in order: no sort, no pyarrow.compute)
                table = table.sort_by([("case_id", "ascending"), ("controller", "ascending")])
        else:
            rows = sorted(self.rows, key=lambda r: (int(r["case_id"]), r["controller"]))
            table = _table(rows, self.parameters)
        if self.out.suffix == ".csv":
            import pyarrow.csv as pacsv

            write_atomically(self.out, lambda tmp: pacsv.write_csv(table, tmp))
        else:
            import pyarrow.parquet as pq

            write_atomically(self.out, lambda tmp: pq.write_table(table, tmp))
        shutil.rmtree(self.parts, ignore_errors=True)
