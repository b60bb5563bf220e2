"""CPU seconds of ``sdftrack track --method windowed`` by stage: imports, the windowed bank, sensing, the rest.

Usage (run from the checkout to time; ``PYTHONPATH`` set to it when that is not the installed one)::

    .venv/bin/python docs/scripts/windowed_track_stages.py log3600.csv out.csv

Wraps ``WindowedSolverBank.__init__``/``step`` and ``Pipeline._sense`` with ``time.process_time``; the
bank's first step (numba's import follows the bank's construction, its cache load the first step)
is reported apart. In builds before session 6 numba was imported with the pipeline (so within
"imports") and its cache loaded at the first full window (so within "steps").
"""

import contextlib
import resource
import sys
import time

t_start = time.process_time()
import sdftrack.cli as cli  # noqa: E402
import sdftrack.estimate.windowed as windowed  # noqa: E402
from sdftrack.estimate import pipeline  # noqa: E402

t_imported = time.process_time()
spent = {"init": 0.0, "first": 0.0, "steps": 0.0, "sensing": 0.0}
bank_class = windowed.WindowedSolverBank
original_init, original_step, original_sense = bank_class.__init__, bank_class.step, pipeline.Pipeline._sense
epochs = [0]


def init(self, *args, **kwargs):
    start = time.process_time()
    original_init(self, *args, **kwargs)
    spent["init"] += time.process_time() - start


def step(self, epoch):
    start = time.process_time()
    out = original_step(self, epoch)
    spent["first" if epochs[0] == 0 else "steps"] += time.process_time() - start
    epochs[0] += 1
    return out


def sense(self, *args, **kwargs):
    start = time.process_time()
    out = original_sense(self, *args, **kwargs)
    spent["sensing"] += time.process_time() - start
    return out


bank_class.__init__, bank_class.step, pipeline.Pipeline._sense = init, step, sense
log, out = sys.argv[1:3]
sys.argv = ["sdftrack", "track", log, "--carrier-hz", "9e8", "--emitter-altitude-m", "1.5"]
sys.argv += ["--method", "windowed", "--quiet", "-o", out]
with contextlib.suppress(SystemExit):  # typer ends with sys.exit
    cli.main()
total = time.process_time() - t_start
usage = resource.getrusage(resource.RUSAGE_SELF)
imports = t_imported - t_start
rest = total - imports - sum(spent.values())
print(windowed.__file__)
print(
    f"total {total:.2f} s CPU (rusage {usage.ru_utime + usage.ru_stime:.2f}); imports {imports:.2f}; "
    f"bank: construction {spent['init']:.2f}, first step {spent['first']:.2f}, other {epochs[0] - 1} steps "
    f"{spent['steps']:.2f} ({spent['steps'] / max(epochs[0] - 1, 1) * 1e3:.3f} ms each); "
    f"sensing {spent['sensing']:.2f}; rest {rest:.2f}"
)
