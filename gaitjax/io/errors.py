"""Errors and warnings raised by the readers, writers and force-plate code.

Every message names the file, the marker or channel and the frames concerned, and says what to
change or pass.
"""

import warnings
from collections.abc import Iterator
from contextlib import contextmanager


class DataFileError(ValueError):
    """A data file cannot be read or written as asked (format, header, columns)."""


class UnitsError(DataFileError):
    """A file's units are missing, unknown or inconsistent."""


class MarkerError(DataFileError, KeyError):
    """A marker is missing, duplicated, or a marker set is not recognised."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class TimeBaseError(DataFileError):
    """Two signals do not share a time base (no overlap, another unit, irregular samples)."""


class ForcePlateError(DataFileError):
    """Force-plate parameters or channels are missing, unsupported or implausible."""


class AxesError(DataFileError):
    """A trial's points contradict the vertical axis its files were read with."""


class AssignmentError(DataFileError):
    """A plate's contact cannot be assigned to a foot."""


class OutputError(ValueError):
    """An output folder cannot be written (a file, not writable, holding other files)."""


class DataWarning(UserWarning):
    """Something in the input was handled in a way the user should know of."""


class PlateNotTouchedWarning(DataWarning):
    """A force plate never carries more than the contact threshold; it is left out."""


class RateWarning(DataWarning):
    """Two sampling rates are not integer multiples of each other."""


class EdgeWarning(DataWarning):
    """A force file ends (or starts) less than half a plate sample inside the marker frames; its
    edge sample is held there."""


@contextmanager
def collected_warnings() -> Iterator[list[str]]:
    """Collect the `DataWarning`s raised in the block as sentences (in the list yielded) instead
    of Python's warning printout, for `Result.warnings` and one clean line each."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", DataWarning)
        said: list[str] = []
        yield said
    for w in caught:
        if issubclass(w.category, DataWarning):
            said.append(str(w.message))
        else:  # anything else as Python would have shown it
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
