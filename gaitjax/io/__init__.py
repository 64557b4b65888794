"""Reading and writing data files: C3D, TRC, OpenSim storage, CSV, JSON; force plates to feet.

The core never imports this package. Everything here is NumPy, SI units and the file's own lab
axes (with the up axis recorded); `to_lab` converts to one convention.
"""

from .c3d import AnalogTrial, C3dTrial, ForcePlate, read_c3d
from .errors import (
    AssignmentError,
    AxesError,
    DataFileError,
    DataWarning,
    EdgeWarning,
    ForcePlateError,
    MarkerError,
    OutputError,
    PlateNotTouchedWarning,
    RateWarning,
    TimeBaseError,
    UnitsError,
    collected_warnings,
)
from .files import read_forces, read_markers
from .folders import check_output_folder, replaced_folder
from .opensim import read_grf_mot, read_sto, write_grf_mot, write_sto
from .plates import (
    Contact,
    FootReactions,
    assign_plates,
    default_foot_markers,
    foot_reactions,
    resample_reactions,
)
from .tables import read_csv, read_csv_markers, read_csv_reactions, table_rows, write_csv, write_json_summary
from .trc import read_trc
from .trial import GroundReactions, MarkerTrial, Table, lab_rotation, reactions_from_wrench

__all__ = [
    "AnalogTrial",
    "AssignmentError",
    "AxesError",
    "C3dTrial",
    "Contact",
    "DataFileError",
    "DataWarning",
    "EdgeWarning",
    "FootReactions",
    "ForcePlate",
    "ForcePlateError",
    "GroundReactions",
    "MarkerError",
    "MarkerTrial",
    "OutputError",
    "PlateNotTouchedWarning",
    "RateWarning",
    "Table",
    "TimeBaseError",
    "UnitsError",
    "assign_plates",
    "check_output_folder",
    "collected_warnings",
    "default_foot_markers",
    "foot_reactions",
    "read_forces",
    "read_markers",
    "lab_rotation",
    "reactions_from_wrench",
    "read_c3d",
    "read_csv",
    "read_csv_markers",
    "read_csv_reactions",
    "read_grf_mot",
    "read_sto",
    "read_trc",
    "replaced_folder",
    "resample_reactions",
    "table_rows",
    "write_csv",
    "write_grf_mot",
    "write_json_summary",
    "write_sto",
]
