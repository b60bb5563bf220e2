"""SigMF recordings: metadata checked with the ``sigmf`` package's schema validation, samples memory-mapped.

A recording is a ``NAME.sigmf-meta`` JSON file beside ``NAME.sigmf-data`` (raw
interleaved samples). What ``sdftrack dfs`` needs from it, each checked here:

- ``global.core:datatype``: one of :data:`SUPPORTED_DATATYPES` (complex, one channel);
- ``global.core:sample_rate`` [Hz] > 0;
- ``captures[0].core:datetime`` (UTC, ISO 8601) and ``captures[0].core:frequency``
  [Hz]: the time of sample ``captures[0].core:sample_start`` and the centre frequency
  the recording was tuned to (later captures, if any, must keep that frequency: a
  retune inside a recording is not supported);
- the data file holds a whole number of samples, at least as many as the captures
  and annotations of the metadata refer to.

Samples of integer datatypes are scaled to full scale 1 (``ci16``: /32768); floats
are taken as they are. :func:`read_samples` returns a block as complex64.

Any violation raises :class:`~sdftrack.io.errors.InputError` naming the file and
the field (``column`` holds the SigMF key).
"""

from __future__ import annotations

import datetime as dt
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from sdftrack.io.errors import InputError

__all__ = ["SUPPORTED_DATATYPES", "SigmfRecording", "data_path_of", "read_recording", "read_samples"]

#: Datatype -> (numpy component dtype, components per sample, scale to full scale 1, offset).
SUPPORTED_DATATYPES: dict[str, tuple[str, int, float, float]] = {
    "cf32_le": ("<f4", 2, 1.0, 0.0),
    "cf64_le": ("<f8", 2, 1.0, 0.0),
    "ci32_le": ("<i4", 2, 1.0 / 2**31, 0.0),
    "ci16_le": ("<i2", 2, 1.0 / 2**15, 0.0),
    "ci8": ("i1", 2, 1.0 / 2**7, 0.0),
    "cu8": ("u1", 2, 1.0 / 2**7, 127.5),
}


@dataclass(frozen=True)
class SigmfRecording:
    """What a SigMF recording's metadata says, checked.

    Attributes
    ----------
    meta_path, data_path : Path
        The metadata and data files.
    datatype : str
        ``core:datatype``.
    sample_rate_hz : float
        ``core:sample_rate`` [Hz].
    centre_frequency_hz : float
        ``core:frequency`` of the capture [Hz].
    start_utc : datetime
        UTC time of sample 0 of the data file [s resolution: microseconds].
    sample_count : int
        Samples in the data file.
    annotations : list of dict
        The metadata's annotations, as written.
    metadata : dict
        The whole metadata.
    """

    meta_path: Path
    data_path: Path
    datatype: str
    sample_rate_hz: float
    centre_frequency_hz: float
    start_utc: dt.datetime
    sample_count: int
    annotations: list
    metadata: dict

    @property
    def duration_s(self) -> float:
        """Length of the recording [s]."""
        return self.sample_count / self.sample_rate_hz

    @property
    def sample_bytes(self) -> int:
        component, count, _, _ = SUPPORTED_DATATYPES[self.datatype]
        return np.dtype(component).itemsize * count


def data_path_of(meta_path: str | os.PathLike[str]) -> Path:
    """The ``.sigmf-data`` file beside a ``.sigmf-meta`` file (or the path itself without the suffix)."""
    path = Path(meta_path)
    stem = path.name[: -len(".sigmf-meta")] if path.name.endswith(".sigmf-meta") else path.stem
    return path.with_name(stem + ".sigmf-data")


def _field_error(path: Path, field: str, message: str) -> InputError:
    return InputError(message, path=os.fspath(path), column=field)


def _schema_field(error) -> str:
    """The SigMF key a jsonschema error is about, e.g. ``captures[0].core:datetime``."""
    parts = []
    for item in list(error.absolute_path):
        parts.append(f"[{item}]" if isinstance(item, int) else ("." if parts else "") + str(item))
    field = "".join(parts)
    if error.validator == "required":
        missing = str(error.message).split("'")[1] if "'" in str(error.message) else ""
        field = f"{field}.{missing}" if field else missing
    return field or "(top level)"


def _parse_datetime(path: Path, field: str, text) -> dt.datetime:
    if not isinstance(text, str):
        raise _field_error(path, field, f"expected an ISO 8601 UTC time, got {text!r}")
    try:
        value = dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise _field_error(path, field, f"expected an ISO 8601 UTC time, got {text!r}") from None
    if value.tzinfo is None:
        raise _field_error(path, field, f"expected a UTC time (ending in Z), got {text!r} with no time zone")
    return value.astimezone(dt.UTC)


def read_recording(meta_path: str | os.PathLike[str]) -> SigmfRecording:
    """Read and check a recording's metadata and the size of its data file.

    Parameters
    ----------
    meta_path : path
        The ``.sigmf-meta`` file.

    Raises
    ------
    InputError
        Naming the file and the field for every problem listed in the module docstring.
    """
    import jsonschema
    from sigmf import schema as sigmf_schema
    from sigmf import validate as sigmf_validate

    path = Path(meta_path)
    try:
        metadata = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(f"cannot read the file: {exc.strerror or exc}", path=os.fspath(path)) from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not SigMF metadata (JSON): {exc}", path=os.fspath(path)) from None
    if not isinstance(metadata, dict):
        raise InputError("not SigMF metadata: expected a JSON object", path=os.fspath(path))
    try:
        sigmf_validate.validate(metadata, sigmf_schema.get_schema())
    except jsonschema.ValidationError as error:
        field = _schema_field(error)
        detail = error.message
        if error.validator == "pattern":  # the schema's regular expression says little to a person
            detail = f"{error.instance!r} does not have the form SigMF requires"
            if field.endswith("core:datetime"):
                detail += " (ISO 8601 UTC, e.g. 2026-01-01T00:00:00Z)"
        raise _field_error(path, field, f"fails SigMF validation: {detail}") from None
    global_info = metadata["global"]
    datatype = global_info["core:datatype"]
    if datatype not in SUPPORTED_DATATYPES:
        raise _field_error(
            path, "global.core:datatype", f"unsupported datatype {datatype!r}: expected one of "
            f"{', '.join(SUPPORTED_DATATYPES)} (complex samples, one channel)",
        )  # fmt: skip
    if global_info.get("core:num_channels", 1) != 1:
        raise _field_error(path, "global.core:num_channels", "only one-channel recordings are supported")
    sample_rate = global_info.get("core:sample_rate")
    if sample_rate is None:
        raise _field_error(path, "global.core:sample_rate", "missing: the sample rate [Hz] is needed")
    if not isinstance(sample_rate, int | float) or not np.isfinite(sample_rate) or sample_rate <= 0:
        raise _field_error(path, "global.core:sample_rate", f"expected a sample rate > 0 [Hz], got {sample_rate!r}")
    captures = metadata.get("captures") or []
    if not captures:
        raise _field_error(path, "captures", "no capture: core:datetime and core:frequency are needed")
    first = captures[0]
    if "core:datetime" not in first:
        raise _field_error(path, "captures[0].core:datetime", "missing: the UTC time of the first sample is needed")
    start_utc = _parse_datetime(path, "captures[0].core:datetime", first["core:datetime"])
    frequency = first.get("core:frequency")
    if frequency is None:
        raise _field_error(path, "captures[0].core:frequency", "missing: the centre frequency [Hz] is needed")
    for index, capture in enumerate(captures[1:], start=1):
        if capture.get("core:frequency", frequency) != frequency:
            raise _field_error(path, f"captures[{index}].core:frequency", "a retune is not supported")
    # core:datetime is the time of the capture's first sample: move it back to sample 0 of the file.
    start_utc -= dt.timedelta(seconds=first["core:sample_start"] / float(sample_rate))

    data_path = data_path_of(path)
    component, count, _, _ = SUPPORTED_DATATYPES[datatype]
    sample_bytes = np.dtype(component).itemsize * count
    try:
        size = data_path.stat().st_size
    except OSError as exc:
        raise InputError(f"cannot read the data file: {exc.strerror or exc}", path=os.fspath(data_path)) from None
    if size % sample_bytes:
        raise InputError(
            f"{size} bytes is not a whole number of {datatype} samples ({sample_bytes} bytes each): truncated?",
            path=os.fspath(data_path),
        )
    sample_count = size // sample_bytes
    needed, field = 0, ""
    for index, capture in enumerate(captures):
        if capture["core:sample_start"] >= needed:
            needed, field = capture["core:sample_start"] + 1, f"captures[{index}].core:sample_start"
    for index, annotation in enumerate(metadata.get("annotations") or []):
        end = annotation["core:sample_start"] + annotation.get("core:sample_count", 0)
        if end > needed:
            needed, field = end, f"annotations[{index}]"
    if sample_count < needed:
        raise _field_error(
            path, field, f"refers to sample {needed - 1}, but {data_path.name} holds only {sample_count} samples"
        )
    if sample_count == 0:
        raise InputError("the data file holds no samples", path=os.fspath(data_path))
    return SigmfRecording(
        meta_path=path,
        data_path=data_path,
        datatype=datatype,
        sample_rate_hz=float(sample_rate),
        centre_frequency_hz=float(frequency),
        start_utc=start_utc,
        sample_count=int(sample_count),
        annotations=list(metadata.get("annotations") or []),
        metadata=metadata,
    )


def read_samples(recording: SigmfRecording, start: int, stop: int) -> NDArray[np.complex64]:
    """Samples ``start:stop`` (zeros outside the file) as complex64, scaled to full scale 1.

    The block is memory-mapped for the read and unmapped after it, so the process's
    resident memory holds one block, not every page of the file read so far.
    """
    component, count, scale, offset = SUPPORTED_DATATYPES[recording.datatype]
    lo, hi = max(start, 0), min(stop, recording.sample_count)
    if hi <= lo:
        return np.zeros(stop - start, np.complex64)
    out = np.empty(stop - start, np.complex64)
    out[: lo - start] = 0
    out[hi - start :] = 0
    sample_bytes = np.dtype(component).itemsize * count
    mapped = np.memmap(recording.data_path, dtype=component, mode="r", offset=lo * sample_bytes, shape=(hi - lo, count))
    try:
        if recording.datatype == "cf32_le":
            out[lo - start : hi - start] = mapped.view("<c8")[:, 0]
        else:
            block = np.asarray(mapped, dtype=np.float32)
            if offset:
                block = block - np.float32(offset)
            if scale != 1.0:
                block = block * np.float32(scale)
            out[lo - start : hi - start] = block[:, 0] + 1j * block[:, 1]
    finally:
        mapped._mmap.close()
    return out
