"""The peer: OpenSim's InverseKinematicsTool and InverseDynamicsTool on the bundled subject01
walking trial, given a Gait2354 ``.osim`` model (``--osim``). A stage of `python -m benchmarks`.
"""

from __future__ import annotations

import shutil
import tempfile
from importlib import resources
from pathlib import Path

from .timing import peak_rss_mb, timed
from .user_run import SUBJECT


def stage_opensim(osim: str | None) -> dict:
    """OpenSim's IK then ID tools on the bundled subject01 walk (needs a Gait2354 ``.osim``)."""
    try:
        import opensim
    except ImportError:
        return {"status": "not run: opensim is not installed (pip install opensim)"}
    info = {"version": opensim.__version__}
    if osim is None:
        return info | {
            "status": (
                "not run: no Gait2354 .osim model available: the opensim wheel ships none and the bundled "
                "trial has markers, forces and the marker set only; pass --osim PATH (e.g. the "
                "subject01_simbody.osim of the OpenSim Gait2354_Simbody example)"
            )
        }
    work = Path(tempfile.mkdtemp(prefix="gaitjax-opensim-"))
    with resources.as_file(resources.files(SUBJECT[0]).joinpath(*SUBJECT[1:])) as data:
        for name in (
            "subject01_walk1.trc",
            "subject01_walk1_grf.mot",
            "subject01_walk1_grf.xml",
            "gait2354_Scale_MarkerSet.xml",
        ):
            shutil.copy(Path(data) / name, work / name)
    model = opensim.Model(str(osim))
    if model.getMarkerSet().getSize() == 0:  # a scaled model carries its own placed markers
        model.updateMarkerSet(opensim.MarkerSet(str(work / "gait2354_Scale_MarkerSet.xml")))
    model.initSystem()
    markers = opensim.TimeSeriesTableVec3(str(work / "subject01_walk1.trc"))
    times = markers.getIndependentColumn()
    t0, t1, frames = times[0], times[-1], len(times)

    ik = opensim.InverseKinematicsTool()
    ik.setModel(model)
    ik.setMarkerDataFileName(str(work / "subject01_walk1.trc"))
    ik.setStartTime(t0)
    ik.setEndTime(t1)
    ik.setResultsDir(str(work))
    ik.setOutputMotionFileName(str(work / "ik.mot"))
    _, ik_s = timed(ik.run)

    idt = opensim.InverseDynamicsTool()
    idt.setModel(model)
    idt.setCoordinatesFileName(str(work / "ik.mot"))
    idt.setExternalLoadsFileName(str(work / "subject01_walk1_grf.xml"))
    idt.setLowpassCutoffFrequency(6.0)
    excluded = opensim.ArrayStr()
    excluded.append("Muscles")
    idt.setExcludedForces(excluded)
    idt.setStartTime(t0)
    idt.setEndTime(t1)
    idt.setResultsDir(str(work))
    idt.setOutputGenForceFileName("id.sto")
    _, id_s = timed(idt.run)
    shutil.rmtree(work, ignore_errors=True)
    return info | {
        "status": "ok",
        "model": str(osim),
        "frames": frames,
        "ik_s": ik_s,
        "id_s": id_s,
        "peak_rss_mb": peak_rss_mb(),
    }
