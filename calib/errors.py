"""Typed errors, one family per layer. Only the CLI turns them into exit codes and one-line messages.

Every error carries a message that names the problem and, where there is one, the fix
(``no CameraInfo on /cam: pass --intrinsics cam.yaml``).
"""


class CalibError(Exception):
    """Base of every error calib raises on purpose. ``exit_code`` is what the CLI returns."""

    exit_code = 1


class InputError(CalibError):
    """The user's input (a flag, a file, a prior) is wrong or unusable."""


class LogError(InputError):
    """A log cannot be opened or decoded: unknown format, missing topics, bad messages."""


class IntrinsicsError(InputError):
    """No usable camera intrinsics (missing CameraInfo, bad intrinsics file)."""


class SyncError(InputError):
    """LiDAR scans and images cannot be paired within the tolerance."""


class GeometryError(CalibError):
    """A geometric computation cannot be done (not a rigid transform, too few points for PnP)."""


class PipelineError(CalibError):
    """The run cannot produce a calibration (no frames left, PnP failed on every frame)."""


class WeightsError(CalibError):
    """Model weights are missing, corrupt (sha256 mismatch) or do not fit the architecture."""


class OutputError(CalibError):
    """An output folder or file cannot be written."""
