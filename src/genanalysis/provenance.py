"""What a stage output was made from, so a workspace knows what is done without file times.

A record is the content digest of each input file, the settings the output depends on and the
stage's code version, as one canonical JSON string. A stage stores it with its output (an
``provenance`` entry of the .npz, a key of the JSON or checkpoint) and counts an item as done
when the stored record equals the one its inputs give now. So a copied or moved workspace keeps
its state whatever the copy did to modification times, a changed setting or input redoes exactly
what depends on it, and a damaged input is never mistaken for an old one.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from genanalysis.errors import WorkspaceError
from genanalysis.workspace import load_arrays

_digests: dict[tuple[str, int, int], str] = {}


def file_digest(path: str | Path) -> str | None:
    """SHA-1 of a file's bytes (None if it does not exist); cached per (path, size, mtime)
    within the process, so one checkpoint read by every shape is hashed once."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        return None
    key = (str(path.resolve()), st.st_size, st.st_mtime_ns)
    if key not in _digests:
        h = hashlib.sha1()
        with open(path, "rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _digests[key] = h.hexdigest()
    return _digests[key]


def record(stage: str, inputs: Mapping[str, str | Path | None], settings: Mapping[str, Any]) -> str:
    """The canonical record of an output of ``stage`` (e.g. ``"analysis/1"``: name and code
    version) made from ``inputs`` (name -> file, None for an input not used) and ``settings``."""
    digests = {name: None if p is None else file_digest(p) for name, p in inputs.items()}
    return json.dumps({"stage": stage, "inputs": digests, "settings": dict(settings)}, sort_keys=True,
                      separators=(",", ":"), default=str)


def as_array(rec: str) -> np.ndarray:
    """A record as a 0-d string array, to store in an .npz beside the output's arrays."""
    return np.array(rec)


def stored_in_npz(path: str | Path) -> str | None:
    """The record stored in an .npz, read with every array so that a damaged file (one that does not
    load in full) counts as having none; None also when the file is missing or has no record."""
    if not Path(path).exists():
        return None
    try:
        arrays = load_arrays(path, "stage output")
    except WorkspaceError:
        return None
    return str(arrays["provenance"]) if "provenance" in arrays else None
