"""Every on-disk name of a workspace (DESIGN §3), and atomic writes.

Stage entry points are the only code that reads or writes a workspace; they get
their paths from :class:`Workspace` and write through the ``atomic_*`` helpers
(temporary file in the same folder, then rename), so an interrupted stage never
leaves a half-written output that a later run would take as complete.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from genanalysis.config import Config, load_config
from genanalysis.errors import WorkspaceError


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The file gets the mode a plain ``open`` would give (0666 less the umask), not the 0600 of
    the temporary file, so colleagues on a shared machine can read the results.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def atomic_write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def atomic_write_json(path: str | Path, obj: Any) -> None:
    """Strict JSON: NaN and infinities (an undefined mean, a missing part) are written as null."""
    atomic_write_text(path, json.dumps(_finite(obj), indent=2, default=_json_default, allow_nan=False) + "\n")


def _finite(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _finite(obj.tolist())
    if isinstance(obj, np.floating):
        return _finite(float(obj))
    return obj


_DAMAGED = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, pickle.UnpicklingError)


def load_arrays(path: str | Path, what: str) -> dict[str, np.ndarray] | np.ndarray:
    """Every array of an .npz (dict) or the array of an .npy, read in full.

    A truncated or otherwise damaged file is a WorkspaceError naming it ("unreadable <what>"),
    never a zipfile / pickle traceback.
    """
    path = Path(path)
    try:
        if path.suffix == ".npz":
            with np.load(path) as data:
                return {k: data[k] for k in data.files}
        return np.load(path)
    except _DAMAGED as err:
        reason = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise WorkspaceError(f"unreadable {what} ({reason}); it is redone by the stage that writes it", path) \
            from None


def is_readable(path: str | Path) -> bool:
    """Whether ``path`` exists and :func:`load_arrays` reads it (stages redo a damaged output)."""
    try:
        load_arrays(path, "file")
    except WorkspaceError:
        return False
    return True


def atomic_save_npz(path: str | Path, **arrays: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)


def atomic_save_npy(path: str | Path, array: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.save(f, array)


def atomic_torch_save(path: str | Path, obj: Any) -> None:
    import torch

    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def read_json(path: str | Path) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise WorkspaceError("missing", path) from None
    except json.JSONDecodeError as err:
        raise WorkspaceError(f"not valid JSON ({err.msg})", path) from None


@dataclass(frozen=True)
class Workspace:
    """Paths of one workspace folder."""

    root: Path

    def __init__(self, root: "str | Path | Workspace"):
        object.__setattr__(self, "root", root.root if isinstance(root, Workspace) else Path(root))

    # -- top-level files ---------------------------------------------------
    @property
    def config_json(self) -> Path:
        return self.root / "config.json"

    @property
    def shapes_json(self) -> Path:
        return self.root / "shapes.json"

    @property
    def metrics_json(self) -> Path:
        return self.root / "metrics.json"

    # -- per-shape outputs -------------------------------------------------
    @property
    def samples_dir(self) -> Path:
        return self.root / "samples"

    def samples(self, shape_id: str) -> Path:
        return self.samples_dir / f"{shape_id}.npz"

    def builtin_data(self, family: str) -> Path:
        """Folder of the procedural shapes that ``prepare builtin:<family>`` writes."""
        return self.root / "data" / family

    @property
    def checkpoints_dir(self) -> Path:
        return self.root / "checkpoints"

    def checkpoint(self, step: int) -> Path:
        return self.checkpoints_dir / f"step_{step}.pt"

    @property
    def last_checkpoint(self) -> Path:
        return self.checkpoints_dir / "last.pt"

    @property
    def tto_checkpoint(self) -> Path:
        """Weights fine-tuned by test-time optimisation (the trained last.pt stays intact)."""
        return self.checkpoints_dir / "tto.pt"

    @property
    def latents_dir(self) -> Path:
        return self.root / "latents"

    def latent(self, shape_id: str) -> Path:
        return self.latents_dir / f"{shape_id}.npy"

    @property
    def reconstructions_dir(self) -> Path:
        return self.root / "reconstructions"

    def reconstruction(self, shape_id: str) -> Path:
        return self.reconstructions_dir / f"{shape_id}.ply"

    def reconstruction_meta(self, shape_id: str) -> Path:
        return self.reconstructions_dir / f"{shape_id}.json"

    @property
    def analysis_dir(self) -> Path:
        return self.root / "analysis"

    def analysis(self, shape_id: str) -> Path:
        return self.analysis_dir / f"{shape_id}.npz"

    @property
    def matches_dir(self) -> Path:
        return self.root / "matches"

    def match(self, source_id: str, target_id: str) -> Path:
        return self.matches_dir / f"{source_id}__{target_id}.npz"

    @property
    def segmentation_dir(self) -> Path:
        return self.root / "segmentation"

    def segmentation_labels(self, shape_id: str) -> Path:
        """Part label per analysis sample, (n,) int."""
        return self.segmentation_dir / "labels" / f"{shape_id}.npy"

    @property
    def segmentation_summary(self) -> Path:
        return self.segmentation_dir / "summary.json"

    def segmentation_overseg(self, shape_id: str) -> Path:
        """Over-segment id per analysis sample, (n,) int."""
        return self.segmentation_dir / "overseg" / f"{shape_id}.npy"

    def segmentation_input_labels(self, shape_id: str) -> Path:
        """Part label per input point (point clouds) or face (meshes), in input order, (P,) int."""
        return self.segmentation_dir / "input" / f"{shape_id}.npy"

    def segmentation_ply(self, shape_id: str) -> Path:
        """The input shape (normalised frame) with its part labels, as PLY."""
        return self.segmentation_dir / "ply" / f"{shape_id}.ply"

    @property
    def exported_labels_dir(self) -> Path:
        """Default folder of ``export-labels``: ``<id>.txt``, one label per input point or face."""
        return self.segmentation_dir / "export"

    @property
    def transfer_dir(self) -> Path:
        """Outputs of ``transfer-labels`` / ``transfer-keypoints`` / ``transfer-attribute``."""
        return self.root / "transfer"

    def transfer_labels(self, shape_id: str) -> Path:
        """Transferred part label per input point or face, one integer a line."""
        return self.transfer_dir / "labels" / f"{shape_id}.txt"

    def transfer_keypoints(self, shape_id: str) -> Path:
        """Transferred keypoints of one target (JSON)."""
        return self.transfer_dir / "keypoints" / f"{shape_id}.json"

    def transfer_attribute(self, name: str, shape_id: str) -> Path:
        """Transferred per-point / per-vertex / per-face array ``name`` of one target (.npy)."""
        return self.transfer_dir / "attributes" / name / f"{shape_id}.npy"

    @property
    def interpolations_dir(self) -> Path:
        return self.root / "interpolations"

    @property
    def interpolations_nr_dir(self) -> Path:
        """Interpolations of a model trained without the regulariser (comparison)."""
        return self.root / "interpolations_nr"

    def interpolation_dir(self, source_id: str, target_id: str, nr: bool = False) -> Path:
        """Folder of ``<k>.ply`` meshes along the code segment from source to target."""
        base = self.interpolations_nr_dir if nr else self.interpolations_dir
        return base / f"{source_id}__{target_id}"

    @property
    def logs_dir(self) -> Path:
        return self.root / "logs"

    @property
    def train_log(self) -> Path:
        """CSV of training losses: step, data, kl, reg, total, lr."""
        return self.logs_dir / "train.csv"

    @property
    def report_html(self) -> Path:
        """The interactive report, one self-contained HTML file."""
        return self.root / "report.html"

    # -- reading -----------------------------------------------------------
    def require(self, path: Path, what: str, hint: str) -> Path:
        """Return ``path`` or raise a WorkspaceError naming the missing stage output."""
        if not path.exists():
            raise WorkspaceError(f"no {what} (run `{hint}` first)", path)
        return path

    def read_config(self) -> Config:
        self.require(self.config_json, "config", "genanalysis prepare")
        return load_config(self.config_json)

    def write_config(self, cfg: Config) -> None:
        atomic_write_json(self.config_json, cfg.to_dict())

    def read_shapes(self) -> list[dict[str, Any]]:
        """Records of ``shapes.json``: id, source, format, category, split, center, scale, ..."""
        self.require(self.shapes_json, "shape list", "genanalysis prepare")
        data = read_json(self.shapes_json)
        if not isinstance(data, list):
            raise WorkspaceError("must hold a JSON list of shape records", self.shapes_json)
        return data

    def records_by_id(self) -> dict[str, dict[str, Any]]:
        """The records of ``shapes.json`` keyed by their (string) id, in file order."""
        return {str(r["id"]): r for r in self.read_shapes()}

    def coded_ids(self, shape_ids: list[str] | None, what: str) -> list[str]:
        """``shape_ids`` checked against shapes.json; None: every shape with a code in latents/."""
        known = [str(r["id"]) for r in self.read_shapes()]
        if shape_ids is None:
            shape_ids = [i for i in known if self.latent(i).exists()]
            if not shape_ids:
                raise WorkspaceError(f"no codes to {what} (run `genanalysis fit` first)", self.latents_dir)
        unknown = [i for i in shape_ids if i not in set(known)]
        if unknown:
            raise WorkspaceError(f"unknown shape id(s): {', '.join(unknown)}", self.shapes_json)
        return list(shape_ids)

    def write_shapes(self, records: list[dict[str, Any]]) -> None:
        atomic_write_json(self.shapes_json, records)

    def update_metrics(self, entries: dict[str, Any]) -> dict[str, Any]:
        """Merge ``entries`` (metric name -> {protocol, value, ...}) into metrics.json."""
        current = read_json(self.metrics_json) if self.metrics_json.exists() else {}
        current.update(entries)
        atomic_write_json(self.metrics_json, current)
        return current


def parse_shard(text: str | None) -> tuple[int, int]:
    """``"i/N"`` -> (i, N) with 0 <= i < N; None -> (0, 1)."""
    if text is None:
        return 0, 1
    try:
        i, n = (int(part) for part in text.split("/"))
    except ValueError:
        raise WorkspaceError(f"--shard must look like i/N, got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise WorkspaceError(f"--shard {text}: need 0 <= i < N")
    return i, n


def shard_items(items: list[Any], shard: tuple[int, int]) -> list[Any]:
    """The items of shard i of N (every N-th item starting at i)."""
    i, n = shard
    return items[i::n]
