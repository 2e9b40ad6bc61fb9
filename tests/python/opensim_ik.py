"""OpenSim 4.6 inverse kinematics with all markers (the MO approach), the
reference column of podokin's accuracy and speed benchmarks (issue 5).

Usage: python opensim_ik.py DIR

DIR holds what podokin wrote:
  model.osim   the model (podokin's export, crate::model::export_osim)
  markers.trc  the marker frames to solve (thesis names, mm)

Every marker of the model found in the TRC is a task of weight 1 (OpenSim's
InverseKinematicsTool, default accuracy 1e-5, no coordinate tasks). Writes
DIR/ik.mot and prints one JSON object on stdout:
  {"coordinates": [names], "q": [[value per coordinate] per frame]
   (rad for rotations, m for translations), "times": [...],
   "seconds": wall time of tool.run()}
"""
import json
import os
import sys
import time

import opensim as osim


def names(labels):
    """OpenSim returns labels as a tuple or as an ArrayStr."""
    if hasattr(labels, "getSize"):
        return [labels.get(i) for i in range(labels.getSize())]
    return list(labels)


def main(d):
    osim.Logger.setLevelString("error")
    model = osim.Model(os.path.join(d, "model.osim"))
    model.initSystem()
    trc = osim.TimeSeriesTableVec3(os.path.join(d, "markers.trc"))
    labels = set(names(trc.getColumnLabels()))
    times = list(trc.getIndependentColumn())
    tasks = osim.IKTaskSet()
    mset = model.getMarkerSet()
    for i in range(mset.getSize()):
        name = mset.get(i).getName()
        if name in labels:
            t = osim.IKMarkerTask()
            t.setName(name)
            t.setApply(True)
            t.setWeight(1.0)
            tasks.cloneAndAppend(t)
    tool = osim.InverseKinematicsTool()
    tool.setModel(model)
    tool.setMarkerDataFileName(os.path.join(d, "markers.trc"))
    tool.set_IKTaskSet(tasks)
    tool.setStartTime(times[0])
    tool.setEndTime(times[-1])
    out = os.path.join(d, "ik.mot")
    tool.setOutputMotionFileName(out)
    tool.set_report_marker_locations(False)
    tool.set_report_errors(False)
    t0 = time.perf_counter()
    tool.run()
    seconds = time.perf_counter() - t0
    sto = osim.Storage(out)
    # IK writes rotations in degrees; convert back to the model's units
    model.initSystem()
    if sto.isInDegrees():
        model.getSimbodyEngine().convertDegreesToRadians(sto)
    labels = names(sto.getColumnLabels())[1:]
    q, tt = [], []
    for k in range(sto.getSize()):
        sv = sto.getStateVector(k)
        data = sv.getData()
        q.append([data.get(j) for j in range(data.getSize())])
        tt.append(sv.getTime())
    print(json.dumps({"coordinates": labels, "q": q, "times": tt, "seconds": seconds}))


if __name__ == "__main__":
    main(sys.argv[1])
