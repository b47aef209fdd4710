"""Validation of recordings before they are written (placeholder: the recordings issue completes it)."""
from __future__ import annotations

from synbench.data.recording import Recording
from synbench.errors import UserError


def validate_recording(rec: Recording) -> None:
    """Raise UserError naming the file/row for: empty recording, NaN/inf labels, wrong image array."""
    if rec.images.shape[0] == 0:
        raise UserError(f"{rec.origin}: empty recording (no frames)")
