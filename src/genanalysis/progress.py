"""Progress bars: tqdm's on a terminal; none in a pipe or log file, and none with ``--quiet``.

Every module takes ``tqdm`` from here instead of from tqdm itself. A bar a caller disables
stays disabled; otherwise it is drawn only when its stream is a terminal (tqdm's
``disable=None``), so logs of batch jobs hold the stage lines, not carriage-return noise.
"""

from __future__ import annotations

from tqdm import tqdm as _tqdm

QUIET = False
"""True: no bar at all (the CLI's ``--quiet``)."""


class tqdm(_tqdm):  # noqa: N801 - a drop-in for tqdm.tqdm
    def __init__(self, *args, disable: bool | None = False, **kwargs):
        super().__init__(*args, disable=True if (disable or QUIET) else None, **kwargs)
