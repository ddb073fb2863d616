"""Exception and warning types of torchdeblur.

Every error the library raises on bad input is a subclass of :class:`TorchDeblurError` and of
the built-in ``ValueError`` or ``TypeError``, so callers may catch either. Messages name the
argument, what was expected and what came.
"""

import os
import sys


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


def user_stacklevel() -> int:
    """The ``stacklevel`` that makes a warning raised by the caller of this function point at the
    first frame outside torchdeblur (the user's line), however deep inside the library it is raised.

    Example:
        >>> import warnings
        >>> def outside_the_package():   # a doctest's frames are not torchdeblur's files
        ...     warnings.warn("careful", TorchDeblurWarning, stacklevel=user_stacklevel())
        >>> with warnings.catch_warnings(record=True) as caught:
        ...     warnings.simplefilter("always")
        ...     outside_the_package()
        >>> caught[0].lineno   # the line that warns, the first frame outside torchdeblur
        2
    """
    package = os.path.dirname(os.path.abspath(__file__))
    frame, level = sys._getframe(1), 1
    while frame is not None and os.path.abspath(frame.f_code.co_filename).startswith(package + os.sep):
        frame, level = frame.f_back, level + 1
    return level
