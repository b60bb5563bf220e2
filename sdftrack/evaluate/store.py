"""An append-only store of finished Monte Carlo runs, so an interrupted evaluation or sweep can resume.

Layout, inside the output folder::

    run-store/
      <key>/                  one folder per (scenario, methods, sdftrack version)
        scenario.json         what the key stands for (for people; not read back)
        run-000000.npz        one file per finished run
        run-000001.npz
        ...

The key is :func:`~sdftrack.evaluate.runner.results_key`: a hash of the scenario
(without ``runs``), the method names and the sdftrack version, so a changed scenario
never picks up stale runs. Each run file is written to a temporary name and renamed
into place (:func:`~sdftrack.io.atomic.atomic_open`), so a kill at any moment leaves
every run file either complete or absent. Arrays are stored as float64, so a run
read back is bit-identical to the one computed.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
import shutil
import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sdftrack import __version__
from sdftrack.evaluate.results import RunResult
from sdftrack.io.atomic import atomic_open, atomic_write_text
from sdftrack.scenario.schema import Scenario

#: Name of the store's folder inside an output folder.
STORE_FOLDER = "run-store"

_RUN_FILE = re.compile(r"run-(\d{6,})\.npz")
_GROUPS = {"errors_m": "e", "inside_two_sigma": "i", "offset_error_hz": "o"}


def run_result_arrays(result: RunResult) -> dict[str, np.ndarray]:
    """A run's result as named arrays (the track names listed in a JSON header)."""
    header = {"run": result.run, "confusion": result.confusion, "no_estimate": result.no_estimate}
    arrays: dict[str, np.ndarray] = {"bound_m": np.asarray(result.bound_m, dtype=np.float64)}
    for group, prefix in _GROUPS.items():
        names = list(getattr(result, group))
        header[group] = names
        for i, name in enumerate(names):
            arrays[f"{prefix}{i}"] = np.asarray(getattr(result, group)[name], dtype=np.float64)
    arrays["header"] = np.array(json.dumps(header))
    return arrays


def run_result_from_arrays(arrays) -> RunResult:
    """Inverse of :func:`run_result_arrays`."""
    header = json.loads(str(arrays["header"]))
    groups = {
        group: {name: arrays[f"{prefix}{i}"] for i, name in enumerate(header[group])}
        for group, prefix in _GROUPS.items()
    }
    confusion = {key: int(value) for key, value in header["confusion"].items()}
    no_estimate = {str(name): str(reason) for name, reason in header.get("no_estimate", {}).items()}
    return RunResult(
        int(header["run"]), **groups, bound_m=arrays["bound_m"], confusion=confusion, no_estimate=no_estimate
    )


class RunStore:
    """Finished runs on disk, one file per run, keyed by ``results_key`` (:mod:`~sdftrack.evaluate.runner`).

    Parameters
    ----------
    folder : path
        The store's folder (usually ``<output>/run-store``); created when first written.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    @classmethod
    def in_output(cls, output: str | Path) -> RunStore:
        """The store of an output folder."""
        return cls(Path(output) / STORE_FOLDER)

    def path(self, key: str, run: int) -> Path:
        """File of run ``run`` under ``key``."""
        return self.folder / key / f"run-{run:06d}.npz"

    def save(self, key: str, result: RunResult) -> Path:
        """Write one finished run (atomically; an existing file of that run is replaced)."""
        path = self.path(key, result.run)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(path, "wb") as stream:
            np.savez_compressed(stream, **run_result_arrays(result))
        return path

    def load(self, key: str) -> dict[int, RunResult]:
        """Every readable stored run under ``key``, by run index (an unreadable file is skipped: rerun)."""
        runs: dict[int, RunResult] = {}
        folder = self.folder / key
        if not folder.is_dir():
            return runs
        for path in sorted(folder.iterdir()):
            match = _RUN_FILE.fullmatch(path.name)
            if not match:
                continue
            try:
                data = path.read_bytes()
                with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
                    result = run_result_from_arrays(arrays)
            except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError):
                continue
            if result.run == int(match.group(1)):
                runs[result.run] = result
        return runs

    def count(self, key: str) -> int:
        """Number of run files under ``key``."""
        folder = self.folder / key
        return sum(1 for p in folder.iterdir() if _RUN_FILE.fullmatch(p.name)) if folder.is_dir() else 0

    def clear(self, key: str) -> None:
        """Forget every stored run under ``key``."""
        with contextlib.suppress(FileNotFoundError):
            shutil.rmtree(self.folder / key)

    def describe(self, key: str, scenario: Scenario, methods: Sequence[str]) -> None:
        """Write ``scenario.json`` of a key (what its runs were computed from), once."""
        path = self.folder / key / "scenario.json"
        if path.exists():
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        content = {
            "sdftrack_version": __version__,
            "methods": list(methods),
            "scenario": scenario.model_dump(mode="json", exclude={"runs"}),
        }
        atomic_write_text(path, json.dumps(content, indent=2) + "\n")
