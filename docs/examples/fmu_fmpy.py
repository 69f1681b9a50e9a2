"""The exported controller as an FMU in FMPy: validate it, drive it with the simulated
states, and close it with the plant.

Run from the repository root (FMPy: pip install -e ".[fmu]") on any export with an FMU:

    fxt export --preset tuned-case1 --control-period 0.01 --u-max 20 --fmu --out out/arm-fmu
    python docs/examples/fmu_fmpy.py out/arm-fmu

Its output, from one run, is docs/examples/fmu_fmpy.out.txt.
"""

import json
import os
import shutil
import sys

import jax

jax.config.update("jax_enable_x64", True)  # float64, as the command line uses

import numpy as np  # noqa: E402
from fmpy import extract, read_model_description  # noqa: E402
from fmpy.fmi2 import FMU2Slave  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

from fxt_jax.export import golden  # noqa: E402
from fxt_jax.export.closed_loop import close_loop  # noqa: E402
from fxt_jax.params.schema import from_dict  # noqa: E402
from fxt_jax.sim.metrics import summary_to_dict  # noqa: E402
from fxt_jax.sim.options import SimOptions  # noqa: E402

folder = sys.argv[1] if len(sys.argv) > 1 else "out/arm-fmu"
with open(os.path.join(folder, "export.json")) as fh:
    manifest = json.load(fh)  # what was exported: the set, Tc, the limit, the golden runs
path = os.path.join(folder, manifest["files"]["fmu"])

# 1. FMPy's validator (the XML schema, names, model structure, start values, units)
print(f"{path}: FMPy's validator: {validate_fmu(path) or 'no problems'}")
md = read_model_description(path)
for v in md.modelVariables:
    if v.causality in ("input", "output") or v.name in ("Tc", "u_max"):
        unit = f" [{v.unit}]" if v.unit else ""
        start = f" = {v.start}" if v.start is not None else ""
        print(f"  {v.causality:9} {v.name}{unit}{start}: {v.description}")
vr = {v.name: v.valueReference for v in md.modelVariables}
y_refs = [v.valueReference for v in md.modelVariables if v.causality == "input"]  # y[1..n]
tc = float(md.defaultExperiment.stepSize)


class FMUController:
    """The FMU through FMU2Slave, as a controller object: reset(y0), then step(y) -> u."""

    def __init__(self, path):
        self.dir = extract(path)
        self.fmu = FMU2Slave(
            guid=md.guid,
            unzipDirectory=self.dir,
            modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName="controller",
        )
        self.fmu.instantiate()
        self.started = False

    def reset(self, y0):
        if self.started:
            self.fmu.reset()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.setReal(y_refs, list(y0))  # fxt_init from the first y
        self.fmu.exitInitializationMode()
        self.k, self.started = 0, True

    def step(self, y):
        self.fmu.setReal(y_refs, list(y))  # y at t_k = k Tc
        (u,) = self.fmu.getReal([vr["u"]])  # the control for [t_k, t_k + Tc)
        self.fmu.doStep(currentCommunicationPoint=self.k * tc, communicationStepSize=tc)
        self.k += 1
        return u

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


controller = FMUController(path)

# 2. driven by the states of the JAX sampled-data loop (the golden file's runs)
table = golden.read_text(os.path.join(folder, manifest["files"]["golden"]))
for run in np.unique(table["run"]):
    rows = np.flatnonzero(table["run"] == run)
    controller.reset(table["y"][rows[0]])
    u = np.array([controller.step(table["y"][j]) for j in rows])
    want = table["u"][rows]
    rel = np.max(np.abs(u - want)) / np.max(np.abs(want))
    print(
        f"golden run {run}: {len(rows)} periods ({int(table['saturated'][rows].sum())} saturated), "
        f"max |u - u_JAX| / max |u_JAX| = {rel:.3g}"
    )

# 3. closed with the plant, integrated as the sampled-data loop does (RK4, dt = 1e-3)
p = from_dict(manifest["params"])
options = SimOptions(**manifest["golden_options"])
loop = close_loop(controller, p, tc, options)
traj, _ = golden.sampled_run(p, tc, manifest["u_max"], options=options)  # the JAX loop
jax_run = summary_to_dict(traj.summary)
print(
    f"FMU + plant: {loop.status}, settling time {loop.settling_time:.4g} s; JAX: "
    f"{jax_run['status']}, {jax_run['settling_time']:.4g} s; max |x - x_JAX| = "
    f"{np.max(np.abs(loop.x - np.asarray(traj.x))):.3g}, max |u - u_JAX| = "
    f"{np.max(np.abs(loop.u - np.asarray(traj.u))):.3g}"
)
controller.close()
