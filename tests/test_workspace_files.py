"""Workspace files: strict JSON and the permissions of atomic writes."""

from __future__ import annotations

import json
import os

import numpy as np

from genanalysis.workspace import atomic_save_npz, atomic_write_json, read_json


def test_json_is_strict_with_nan_written_as_null(tmp_path):
    path = tmp_path / "metrics.json"
    atomic_write_json(path, {"mean": float("nan"), "per": [1.0, np.float64("inf"), np.nan], "n": np.int64(3),
                             "a": np.array([0.5, np.nan])})
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"mean": None, "per": [1.0, None, None], "n": 3, "a": [0.5, None]}
    assert read_json(path)["per"][0] == 1.0


def test_atomic_writes_take_the_umask_not_0600(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_json(tmp_path / "a.json", {"x": 1})
        atomic_save_npz(tmp_path / "b.npz", x=np.zeros(2))
    finally:
        os.umask(old)
    for name in ("a.json", "b.npz"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644
    assert not list(tmp_path.glob(".*tmp*"))


def test_a_workspace_of_a_workspace_is_the_same_and_records_are_keyed_by_id(tmp_path):
    from genanalysis.workspace import Workspace

    ws = Workspace(tmp_path / "ws")
    assert Workspace(ws) == ws and Workspace(str(ws.root)).root == ws.root
    ws.write_shapes([{"id": 7, "split": "train"}, {"id": "b", "split": "test"}])
    assert list(ws.records_by_id()) == ["7", "b"] and ws.records_by_id()["7"]["split"] == "train"
