"""The ``--calib DIR`` option's check, shared by every command that takes it (no heavy imports: it runs before a
network, a camera or a simulator is loaded)."""

from __future__ import annotations

from pathlib import Path

from ..errors import BadInputError

INT8_BACKEND = "openvino-int8"


def check_calib(backend: str | None, calib: str | Path | None) -> None:
    """An option that would do nothing is an error, and so is a folder that is not there."""
    check_calib_with(calib, backend == INT8_BACKEND, f"--backend {INT8_BACKEND}")


def check_calib_with(calib: str | Path | None, quantizes: bool, needs: str) -> None:
    """The same check for commands that choose int8 their own way (``export --int8``, ``bench infer --backends``):
    ``quantizes`` says whether anything would read the frames, ``needs`` names the option that would."""
    if calib is None:
        return
    if not quantizes:
        raise BadInputError(f"--calib goes with {needs}")
    if not Path(calib).is_dir():
        raise BadInputError(f"{calib}: calibration folder does not exist")
