"""The online graph epoch by epoch on one run, through the real pipeline (the graph's estimate feeds the sensing).

Run from the repository root::

    python docs/scripts/graph_epochs.py scenarios/suite/t08-signal-3uav.yaml RUN T0 T1 [EVERY]

Prints the last-judgement NLOS recall and false alarms of the run, then for every EVERY-th epoch in
[T0, T1] s: the graph's position error and std (sqrt of the trace of its position covariance) [m],
evaluate's bound [m], the true velocity [m/s], and per UAV the true and the last sensed state
(0 LOS, 1 OLOS, 2 NLOS). Check-half files are refused (docs/suite.md, "The rule").
"""

import sys

import numpy as np

from sdftrack.estimate.graph import GraphFusion
from sdftrack.estimate.pipeline import Pipeline
from sdftrack.evaluate.pcrlb import pcrlb_for_simulation
from sdftrack.evaluate.runner import tracking_context
from sdftrack.scenario.load import load_scenario
from sdftrack.simulate.run import simulate

path, run, t0, t1 = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
every = int(sys.argv[5]) if len(sys.argv) > 5 else 1
sc = load_scenario(path)
if sc.suite is not None and sc.suite.split == "check":
    raise SystemExit(f"{path}: a check-half scenario; it is only measured, by evaluate")
ctx = tracking_context(sc)
sim = simulate(sc, run)


class Spy:
    def __init__(self):
        self.g = GraphFusion(ctx)
        self.inputs = []
        self.out = {}

    def step(self, e):
        self.inputs.append(e)
        o = self.g.step(e)
        if "graph" in o:
            self.out[round(e.time_s, 3)] = o["graph"]
        return o

    def finish(self):
        return self.g.finish()

    def __getattr__(self, n):
        return getattr(self.g, n)


spy = Spy()
p = Pipeline(ctx, ["graph"], estimators={"graph": spy})
for t, rows in sim.measurements.epochs():
    p.step(t, rows)
truth = sim.truth
bound = pcrlb_for_simulation(sim, ctx)
last = {}
for e in spy.inputs:
    for u, s in zip(e.measurements.uav, e.sensed_state, strict=True):
        last[(round(e.time_s, 3), str(u))] = int(s)
    for r in e.rejudged:
        last[(round(r.time_s, 3), r.uav)] = r.state
keys = list(last)
tt = {}
for t, u in keys:
    tt[(t, u)] = int(truth.propagation[u][np.searchsorted(truth.time_s, t - 1e-6)])
tn = [k for k in keys if tt[k] != 2]
tp = [k for k in keys if tt[k] == 2]
print(f"last judgement: recall {np.mean([last[k] == 2 for k in tp]):.3f} FA {np.mean([last[k] == 2 for k in tn]):.3f}")
n = 0
for e in spy.inputs:
    t = round(e.time_s, 3)
    if not (t0 <= t <= t1):
        continue
    n += 1
    if n % every:
        continue
    k = np.searchsorted(truth.time_s, t - 1e-6)
    g = spy.out.get(t)
    err = np.linalg.norm(g.state[:2] - truth.emitter_position_m[k, :2]) if g is not None else np.nan
    sd = np.sqrt(np.trace(g.covariance[:2, :2])) if g is not None else np.nan
    st = " ".join(f"{u}:{tt[(t, str(u))]}{last[(t, str(u))]}" for u in e.measurements.uav)
    v = truth.emitter_velocity_mps[k, :2]
    print(f"{t:6.1f} err {err:7.1f} sd {sd:6.1f} bnd {bound[k]:6.1f} v=({v[0]:5.1f},{v[1]:5.1f}) {st}")
