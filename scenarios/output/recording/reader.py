"""Reading a recording back from its .rrd file: whether it is whole (:func:`check_recording`), a signal
(:func:`read_signal`), its entities (:func:`entity_paths`) and its blueprint's views (:func:`blueprint_views`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dobdrive.agent.errors import RecordingError


def check_recording(path) -> None:
    """:class:`RecordingError` (one line) unless ``path`` is a complete, readable rerun recording."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"file: no recording at {str(path)!r}")
    with open(path, "rb") as handle:
        magic = handle.read(4)
    if magic[:3] != b"RRF":
        raise RecordingError(f"file: {str(path)!r} is not a rerun recording (.rrd)")
    import warnings

    import rerun.chunk as rrc

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "no footer": said below, in one line, if the file is damaged
            for _ in rrc.RrdReader(str(path)).stream():
                pass
    except Exception as exc:  # noqa: BLE001 - the reader raises RuntimeError / ValueError on a damaged file
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"file: {str(path)!r} is a damaged or truncated recording ({reason})") from None


def read_signal(path, signal: str, label: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a full-rate signal back from a recording: (sim_time [s], values)."""
    import rerun.chunk as rrc

    times, values = [], []
    entity = f"/signals/{signal}/{label}"
    for chunk in rrc.RrdReader(str(path)).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        t = batch.column(names.index("sim_time")).cast("int64").to_numpy() * 1e-9
        v = np.concatenate([np.asarray(x, dtype=float) for x in batch.column(names.index("Scalars:scalars")).to_pylist()])
        times.append(t)
        values.append(v)
    if not times:
        return np.zeros(0), np.zeros(0)
    t = np.concatenate(times)
    order = np.argsort(t, kind="stable")
    return t[order], np.concatenate(values)[order]


def blueprint_views(path) -> dict[str, dict]:
    """The views of a recording's default blueprint, read back from the .rrd: {display name: {"origin",
    "contents" (the entity expressions), "bounds" (a 2D view's visual bounds, or None)}}."""
    import rerun.chunk as rrc

    reader = rrc.RrdReader(str(path))
    fields: dict[str, dict] = {}
    for entry in reader.blueprints():
        for chunk in reader.stream(store=entry):
            batch = chunk.to_record_batch()
            view = "/".join(chunk.entity_path.split("/")[:3])
            for column, key in (("ViewBlueprint:display_name", "name"), ("ViewBlueprint:space_origin", "origin"),
                                ("ViewContents:query", "contents"), ("VisualBounds2D:range", "bounds")):
                if column in batch.schema.names:
                    value = batch.column(column).to_pylist()[-1]
                    fields.setdefault(view, {})[key] = value if key == "contents" else value[0]
    return {f["name"]: {"origin": f.get("origin"), "contents": f.get("contents", []), "bounds": f.get("bounds")}
            for f in fields.values() if "name" in f}


def entity_paths(path) -> set[str]:
    """Every entity path in a recording."""
    import rerun.chunk as rrc

    return {chunk.entity_path for chunk in rrc.RrdReader(str(path)).stream()}
