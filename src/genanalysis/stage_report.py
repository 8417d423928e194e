"""What a stage did, in one shape for every stage (``run`` prints it the same way for each)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class StageReport:
    """The outcome of one stage call.

    ``done``: the items made or remade now (shape ids, ``a:b`` pairs, or the stage's one
    output); ``skipped``: those found already done; ``failed``: item -> one-line problem
    (the rest of the collection is still processed); ``details``: the stage's own
    figures (a checkpoint path, the number of parts, ...). ``report["key"]`` reads a field
    or a detail.
    """

    stage: str
    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    details: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> Any:
        if key in ("stage", "done", "skipped", "failed"):
            return getattr(self, key)
        return self.details[key]

    def __contains__(self, key: str) -> bool:
        return key in ("stage", "done", "skipped", "failed") or key in self.details

    def get(self, key: str, default: Any = None) -> Any:
        try:
            return self[key]
        except KeyError:
            return default

    @property
    def worked(self) -> bool:
        """Whether anything was (re)computed."""
        return bool(self.done)

    def summary(self) -> str:
        """``"3 made, 9 already done, 1 failed"`` (the parts that are not zero)."""
        parts = [f"{len(self.done)} made"] if self.done else []
        parts += [f"{len(self.skipped)} already done"] if self.skipped else []
        parts += [f"{len(self.failed)} failed"] if self.failed else []
        return ", ".join(parts) or "nothing to do"
