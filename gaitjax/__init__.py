"""gaitjax: kinematically consistent inverse dynamics in natural coordinates, in JAX.

Importing gaitjax enables JAX's float64 mode (``jax_enable_x64``): the accuracy targets of the
kinematic projection (max|Φ| ≤ 1e-10) are out of reach in float32. Entry points refuse to run if
float64 has been switched off again after import.

It also adds ``--xla_cpu_use_fusion_emitters=false`` to ``XLA_FLAGS`` unless the variable already
sets that flag (yours wins): measured on gaitjax's programs, XLA's CPU fusion emitters make them
compile 1.6× slower and run 1.3–2× slower. The flag only takes effect if gaitjax is imported
before JAX starts its backend (before the first computation).
"""

import os

if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from .dynamics import BodyInertia, InverseDynamics, Load, inverse_dynamics, make_loads  # noqa: E402
from .kinematics import (  # noqa: E402
    FlaggedFramesError,
    Kinematics,
    KinematicsSolution,
    MissingDataError,
    ProjectionError,
    calibrate,
    consistent_kinematics,
    model_from_coordinates,
    spline_kinematics,
)
from .model import Angle, Model, ModelBuilder, ModelError, Topology  # noqa: E402

__all__ = [
    "Angle",
    "BodyInertia",
    "FlaggedFramesError",
    "InverseDynamics",
    "Load",
    "inverse_dynamics",
    "make_loads",
    "Kinematics",
    "KinematicsSolution",
    "MissingDataError",
    "Model",
    "ModelBuilder",
    "ModelError",
    "ProjectionError",
    "Topology",
    "calibrate",
    "consistent_kinematics",
    "model_from_coordinates",
    "spline_kinematics",
]
