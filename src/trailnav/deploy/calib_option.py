"""The ``--calib DIR`` option's check, shared by every command that takes it (no heavy imports: it runs before a
network, a camera or a simulator is loaded)."""

from __future__ import annotations

from pathlib import Path

from ..errors import BadInputError

INT8_BACKEND = "openvino-int8"


def check_calib(backend: str | None, calib: str | Path | None) -> None:
    """An option that would do nothing is an error, and so is a folder that is not there."""
    if calib is None:
        return
    if backend != INT8_BACKEND:
        raise BadInputError(f"--calib goes with --backend {INT8_BACKEND}")
    if not Path(calib).is_dir():
        raise BadInputError(f"{calib}: calibration folder does not exist")
