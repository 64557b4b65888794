"""The cohort manifest (TOML): subjects, their trials, and how each is analysed.

```toml
[defaults]                      # optional: for every trial unless it says otherwise
model = "whole-body"            # or "lower-body", or "sagittal" (then also side = "r" | "l");
                                # default: the model the marker map is for, as gaitjax analyze picks
cutoff = "auto"                 # or "residual", "dynamic", or a frequency in Hz
ends = "odd"                    # optional: how the low-pass extends a trial at its ends, or "curvature"
up = "z"                        # optional: the files' vertical axis, as gaitjax analyze --up
units = "mm"                    # optional: for marker files whose header declares none
uncertainty = "linear"          # optional: "off" (default), "linear" or "montecarlo" (gaitjax.uncertainty)
samples = 100                   # optional: the Monte Carlo's samples
cop_sd_mm = 5.0                 # optional: a source of the uncertainty other than its default (also
                                # marker_sd_mm, hip_centre_sd_mm, mass_cv, com_sd_mm, cutoff_sd:
                                # NOISE_OPTIONS)

[subjects.S01]
mass = 72.6                     # kg (required)
height = 1.80                   # m (required)
static = "S01/static.trc"       # optional: standing trial for the marker map's clusters
marker_map = "opensim-gait2354" # optional: a bundled map's name or a TOML file; else guessed
segments = "S01/segments.toml"  # optional: measured segment properties
fit = "motion"                  # optional: the dynamics pass over all the subject's trials together
                                # (segments shared, corrections per trial; gaitjax.fitting.fit_trials),
                                # "segments" (masses and centres of mass alone) or "off" (default)
fit_steps = 15                  # optional: the fit's most steps, as gaitjax analyze --fit-steps
fit_acceleration = 1000.0       # optional: the dynamics pass's acceleration weight, as --fit-acceleration

[subjects.S01.trials.walk1]
markers = "S01/walk1.trc"       # .c3d, .trc or .csv (required)
forces = "S01/walk1_grf.mot"    # .c3d, .mot (+ its .xml) or .csv (required)
```

Paths are relative to the manifest's folder. `load_manifest` refuses, before any work starts,
unknown keys, missing or ill-typed values, names that cannot be folder names, files that do
not exist and marker maps that are neither a bundled map's name nor a valid TOML map — naming
the manifest's line.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from ..uncertainty.noise import NOISE_OPTIONS, noise_model

__all__ = ["Manifest", "ManifestError", "TrialSpec", "load_manifest"]

_SUBJECT_KEYS = {
    "mass": float,
    "height": float,
    "static": Path,
    "marker_map": str,
    "segments": Path,
    "fit": str,
    "fit_steps": int,
    "fit_acceleration": float,
    "trials": dict,
}
_FITS = ("off", "motion", "segments")  # gaitjax.fitting.FIT_KINDS, or none
_TRIAL_KEYS = {
    "markers": Path,
    "forces": Path,
    "model": str,
    "side": str,
    "cutoff": (str, float),
    "ends": str,
    "up": str,
    "units": str,
    "uncertainty": str,
    "samples": int,
} | dict.fromkeys(NOISE_OPTIONS, float)
_MODELS = ("whole-body", "lower-body", "sagittal")
_CUTOFFS = ("auto", "residual", "dynamic")  # gaitjax.pipeline.condition.CUTOFF_METHODS
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class ManifestError(ValueError):
    """A manifest that cannot be run as written."""


@dataclass(frozen=True)
class TrialSpec:
    """Everything one trial's analysis needs (paths absolute); `noise`: the sources of the
    uncertainty the manifest sets, ``(option, value)`` pairs (`noise_model`'s arguments)."""

    subject: str
    trial: str
    markers: Path
    forces: Path
    mass: float
    height: float
    static: Path | None = None
    marker_map: str | None = None
    segments: Path | None = None
    model: str | None = None
    side: str = "r"
    cutoff: str | float = "auto"
    ends: str = "odd"
    up: str | None = None
    units: str | None = None
    uncertainty: str = "off"
    samples: int = 100
    noise: tuple[tuple[str, float], ...] = ()
    fit: str = "off"
    fit_steps: int | None = None
    fit_acceleration: float = 0.0

    @property
    def name(self) -> str:
        return f"{self.subject}/{self.trial}"


@dataclass(frozen=True)
class Manifest:
    """The cohort: `trials` in the manifest's order; `source` its path."""

    source: Path
    trials: tuple[TrialSpec, ...] = field(default_factory=tuple)

    @property
    def subjects(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(t.subject for t in self.trials))


def load_manifest(path) -> Manifest:
    """Read and check the manifest at `path` (module docstring); raises `ManifestError`."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise ManifestError(f"{path}: cannot read the manifest ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise ManifestError(
            f"{path}: not UTF-8 text (byte {e.start}: {e.reason}); a manifest is a TOML text file"
        ) from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:  # names the line and column itself (duplicate tables too)
        raise ManifestError(f"{path}: not valid TOML: {e}") from None
    where = _Locator(path, text)
    unknown = set(doc) - {"defaults", "subjects"}
    if unknown:
        raise where.error(
            sorted(unknown)[0], None, f"unknown section(s) {sorted(unknown)}; use [defaults] and [subjects.<name>]"
        )
    defaults = _section(doc.get("defaults", {}), _TRIAL_KEYS, "defaults", where)
    subjects = doc.get("subjects")
    if not isinstance(subjects, dict) or not subjects:
        raise where.error("subjects", None, "no [subjects.<name>] tables: a cohort needs at least one subject")
    root = path.parent
    trials = []
    for subject, spec in subjects.items():
        header = f"subjects.{subject}"
        _check_name(subject, header, where)
        if not isinstance(spec, dict):
            raise where.error(header, None, "must be a table ([subjects.<name>] with mass, height, trials)")
        spec = _section(spec, _SUBJECT_KEYS, header, where)
        for key in ("mass", "height"):
            if key not in spec:
                raise where.error(header, None, f"subject {subject!r} has no {key}")
            if not spec[key] > 0:
                raise where.error(header, key, f"{key} must be positive, got {spec[key]}")
        if spec.get("fit", "off") not in _FITS:
            raise where.error(header, "fit", f"fit must be one of {_FITS}, got {spec['fit']!r}")
        if "fit_steps" in spec:
            if spec.get("fit", "off") == "off":
                raise where.error(header, "fit_steps", 'fit_steps needs a fit: add fit = "motion" (or "segments")')
            if spec["fit_steps"] < 1:
                raise where.error(header, "fit_steps", f"fit_steps must be at least 1, got {spec['fit_steps']}")
        if "fit_acceleration" in spec:
            if spec.get("fit", "off") != "motion":
                raise where.error(
                    header, "fit_acceleration", 'fit_acceleration weighs the dynamics pass: add fit = "motion"'
                )
            if not spec["fit_acceleration"] >= 0:
                raise where.error(
                    header, "fit_acceleration", f"fit_acceleration must be 0 or more, got {spec['fit_acceleration']}"
                )
        if not spec.get("trials"):
            raise where.error(header, None, f"subject {subject!r} has no [subjects.{subject}.trials.<name>] tables")
        for name, trial in spec["trials"].items():
            theader = f"{header}.trials.{name}"
            _check_name(name, theader, where)
            if not isinstance(trial, dict):
                raise where.error(theader, None, "must be a table with markers and forces")
            trial = defaults | _section(trial, _TRIAL_KEYS, theader, where)
            for key in ("markers", "forces"):
                if key not in trial:
                    raise where.error(theader, None, f"trial {subject}/{name} has no {key} file")
            if trial.get("model", _MODELS[0]) not in _MODELS:
                raise where.error(theader, "model", f"model must be one of {_MODELS}, got {trial['model']!r}")
            if spec.get("fit", "off") != "off" and trial.get("model", _MODELS[0]) != _MODELS[0]:
                message = f"subject {subject!r}'s fit needs the whole-body model, not {trial['model']!r}"
                raise where.error(theader, "model", message)
            if trial.get("side", "r") not in ("r", "l"):
                raise where.error(theader, "side", f"side must be 'r' or 'l', got {trial['side']!r}")
            if trial.get("samples", 2) < 2:
                raise where.error(theader, "samples", f"samples must be at least 2, got {trial['samples']}")
            for key, allowed in (
                ("up", ("y", "z")),
                ("units", ("mm", "cm", "m")),
                ("uncertainty", ("off", "linear", "montecarlo")),  # gaitjax.uncertainty.METHODS
                ("ends", ("odd", "curvature")),  # gaitjax.pipeline.condition.ENDS
            ):
                if trial.get(key, allowed[0]) not in allowed:
                    raise where.error(theader, key, f"{key} must be one of {allowed}, got {trial[key]!r}")
            noise = tuple((k, float(trial[k])) for k in NOISE_OPTIONS if k in trial)
            for key, value in noise:
                try:
                    noise_model(**{key: value})
                except ValueError as e:
                    raise where.error(theader, key, str(e)) from None
            if noise and trial.get("uncertainty", "off") == "off":
                message = f'{noise[0][0]} sets a source of the moments\' uncertainty: add uncertainty = "linear"'
                raise where.error(theader, noise[0][0], message)
            files = {k: _existing(root, spec.get(k), header, k, where) for k in ("static", "segments")}
            files |= {k: _existing(root, trial[k], theader, k, where) for k in ("markers", "forces")}
            marker_map = spec.get("marker_map")
            if marker_map is not None and marker_map.endswith(".toml"):
                marker_map = str(_existing(root, marker_map, header, "marker_map", where))
            if marker_map is not None:
                _check_map(marker_map, header, where)
            keys = ("model", "side", "cutoff", "ends", "up", "units", "uncertainty", "samples")
            options = {k: trial[k] for k in keys if k in trial}
            trials.append(
                TrialSpec(
                    subject,
                    name,
                    mass=float(spec["mass"]),
                    height=float(spec["height"]),
                    marker_map=marker_map,
                    fit=spec.get("fit", "off"),
                    fit_steps=spec.get("fit_steps"),
                    fit_acceleration=float(spec.get("fit_acceleration", 0.0)),
                    noise=noise,
                    **files,
                    **options,
                )
            )
    return Manifest(path, tuple(trials))


def _check_map(marker_map: str, header: str, where: _Locator) -> None:
    """Refuse a marker map that is neither a bundled map's name nor a TOML map that parses."""
    from ..landmarks import MarkerMapError, load_marker_map

    try:
        load_marker_map(marker_map)
    except (MarkerMapError, OSError, ValueError) as e:
        raise where.error(header, "marker_map", str(e)) from None


def _section(table: dict, allowed: dict, header: str, where: _Locator) -> dict:
    for key, value in table.items():
        if key not in allowed:
            raise where.error(header, key, f"unknown key {key!r}; allowed: {', '.join(sorted(allowed))}")
        kind = allowed[key]
        if kind is float and not (isinstance(value, (int, float)) and not isinstance(value, bool)):
            raise where.error(header, key, f"{key} must be a number, got {value!r}")
        if kind in (str, Path) and not isinstance(value, str):
            raise where.error(header, key, f"{key} must be a string, got {value!r}")
        if kind is int and not (isinstance(value, int) and not isinstance(value, bool)):
            raise where.error(header, key, f"{key} must be a whole number, got {value!r}")
        if kind is dict and not isinstance(value, dict):
            raise where.error(header, key, f"{key} must be a table")
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if kind == (str, float) and not (value in _CUTOFFS or (number and value > 0)):
            choices = ", ".join(f"'{c}'" for c in _CUTOFFS)
            raise where.error(header, key, f"{key} must be {choices} or a positive frequency (Hz), got {value!r}")
    return dict(table)


def _check_name(name: str, header: str, where: _Locator) -> None:
    if not _NAME.match(name):
        raise where.error(
            header, None, f"the name {name!r} cannot be a folder name: use letters, digits, '_', '-', '.'"
        )


def _existing(root: Path, value, header: str, key: str, where: _Locator) -> Path | None:
    if value is None:
        return None
    p = (root / value).resolve()
    if not p.is_file():
        raise where.error(header, key, f"{key} file {value!r} does not exist (looked for {p})")
    return p


class _Locator:
    """Line numbers of tables and keys in the manifest's text, for the error messages."""

    def __init__(self, path: Path, text: str):
        self.path, self.lines = path, text.splitlines()

    def line(self, header: str, key: str | None) -> int | None:
        start = None
        for i, line in enumerate(self.lines):
            stripped = line.strip()
            if stripped.startswith("[") and stripped.strip("[]").replace(" ", "").replace('"', "") == header:
                start = i
                if key is None:
                    return i + 1
                continue
            if start is not None and key is not None:
                if stripped.startswith("["):
                    break
                if re.match(rf"^\s*\"?{re.escape(key)}\"?\s*=", line):
                    return i + 1
        if key is not None:  # a dotted key or an inline table: the first line that names it
            return next(
                (i + 1 for i, line in enumerate(self.lines) if re.search(rf"\b{re.escape(key)}\s*=", line)), None
            )
        return start + 1 if start is not None else None

    def error(self, header: str, key: str | None, message: str) -> ManifestError:
        line = self.line(header, key)
        at = f"{self.path}, line {line}" if line else str(self.path)
        return ManifestError(f"{at} ([{header}]{'' if key is None else ' ' + key}): {message}")
