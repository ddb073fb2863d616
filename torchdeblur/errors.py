"""Exception and warning types of torchdeblur.

Every error the library raises on bad input is a subclass of :class:`TorchDeblurError` and of
the built-in ``ValueError`` or ``TypeError``, so callers may catch either. Messages name the
argument, what was expected and what came.
"""


class TorchDeblurError(Exception):
    """Base class of every error raised by torchdeblur."""


class InputValueError(TorchDeblurError, ValueError):
    """An argument has the right type but a wrong value (range, finiteness, order)."""


class InputTypeError(TorchDeblurError, TypeError):
    """An argument has the wrong type or dtype."""


class ShapeError(InputValueError):
    """A tensor or array has the wrong number of dimensions or wrong sizes."""


class ImuFormatError(InputValueError):
    """An IMU log file could not be parsed (missing columns, text in numbers, empty file)."""


class ExposureError(InputValueError):
    """The exposure window is empty or not covered by the IMU log."""


class ProjectionError(InputValueError):
    """A homography sends a point behind the camera (homogeneous w <= 0)."""


class ConfigError(InputValueError):
    """A camera profile or pipeline config is unknown or malformed."""


class BudgetError(InputValueError):
    """No representation of the work fits the time or memory budget (the message names both)."""


class CalibrationError(InputValueError):
    """The observations cannot determine what a calibration was asked to fit (too few frames or
    matches, no rotation in the burst); the message names the parameter or the frames."""


class TorchDeblurWarning(UserWarning):
    """Questionable but usable input (e.g. gyro values that look like deg/s)."""
