"""Many closed-loop runs at once: :func:`simulate_batch` (parallel in Rust), its tidy
:class:`BatchResult`, and :func:`map_on_dask` for sweeps larger than one machine.

A :class:`Job` holds the arguments of one :func:`exohinf.simulate` call (plus ``tags``, labels
carried into the result). ``simulate_batch`` hands the jobs to exo-sim's batch runner, which
runs them on a rayon thread pool with the GIL released and returns one summary row per job —
the metrics of :meth:`exohinf.SimResult.metrics`, bit for bit those of the same run through
``simulate``, the outcome and the controller's compute time per tick — not the time series.
A job that fails (diverged plant, invalid configuration) is a row saying so, never an
exception of the batch; a malformed job (wrong type, bad shape) raises before anything runs.

Beyond one machine, :func:`map_on_dask` maps ``simulate_batch`` over chunks of jobs on a Dask
cluster (``client.map``); the jobs, or the plain descriptions a ``build`` function turns into
jobs on the workers, must pickle (``ExoParams`` does; the controller, reference, filter and
disturbance objects do not, so send descriptions and build on the worker — see
``exohinf.compare.build_job``).
"""

from __future__ import annotations

import csv
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from exohinf import _exohinf

__all__ = ["Job", "BatchResult", "METRIC_COLUMNS", "simulate_batch", "map_on_dask"]

#: The summary columns of every job, in order (the tag columns come first in a result).
METRIC_COLUMNS: tuple[str, ...] = (
    "outcome",
    "failure",
    "ticks",
    "wall_s",
    "rms_error_hip",
    "max_error_hip",
    "settling_band_hip",
    "settling_time_hip",
    "peak_torque_hip",
    "work_hip",
    "rms_error_knee",
    "max_error_knee",
    "settling_band_knee",
    "settling_time_knee",
    "peak_torque_knee",
    "work_knee",
    "control_energy",
    "error_energy",
    "disturbance_energy",
    "hinf_ratio",
    "control_not_ok",
    "estimator_fallbacks",
    "estimator_failures",
    "tick_median_us",
    "tick_p99_us",
    "tick_max_us",
    "tick_mean_us",
)

_STRING_COLUMNS = ("outcome", "failure")


@dataclass
class Job:
    """The arguments of one :func:`exohinf.simulate` run (same meaning, same defaults), plus
    ``tags``: labels (strings or numbers) copied into the job's row of the result."""

    plant: Any
    controller: Any
    reference: Any
    duration: float
    estimator: Any = None
    x0: npt.ArrayLike | None = None
    noise_std: float | npt.ArrayLike = 0.0
    disturbance: Any = None
    seed: int = 0
    dt: float | None = None
    substeps: int = 4
    delay: int = 0
    x_hat0: npt.ArrayLike | None = None
    faults: list[Any] | None = None
    tags: dict[str, Any] = field(default_factory=dict)


def _column(values: list[Any]) -> np.ndarray:
    """A NumPy column: float or int when every value is a number, else an object array."""
    if values and all(isinstance(v, (bool, np.bool_)) for v in values):
        return np.asarray(values, dtype=bool)
    if values and all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=np.int64)
    if values and all(isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float)
    out = np.empty(len(values), dtype=object)
    out[:] = values
    return out


class BatchResult:
    """One row per job: the tag columns (in order of first appearance), then
    :data:`METRIC_COLUMNS`. Angles in rad, torques in N·m, times in s, compute times in µs;
    counts are −1 for jobs without metrics (invalid configuration), metrics NaN.

    ``result["rms_error_hip"]`` is a column (NumPy array); ``to_pandas()`` gives a DataFrame,
    ``to_csv(path)`` a CSV every float of which reads back exactly (``read_csv``)."""

    def __init__(self, columns: Mapping[str, np.ndarray]) -> None:
        lengths = {len(v) for v in columns.values()}
        if len(lengths) > 1:
            raise ValueError(f"columns of different lengths: {sorted(lengths)}")
        self.columns: dict[str, np.ndarray] = dict(columns)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def __contains__(self, name: object) -> bool:
        return name in self.columns

    @property
    def names(self) -> list[str]:
        return list(self.columns)

    def __repr__(self) -> str:
        failed = int(np.count_nonzero(self.columns["outcome"] != "completed")) if "outcome" in self.columns else 0
        return f"BatchResult({len(self)} runs, {failed} not completed, columns: {', '.join(self.names)})"

    def rows(self) -> Iterator[dict[str, Any]]:
        """The rows as dicts."""
        for i in range(len(self)):
            yield {k: v[i] for k, v in self.columns.items()}

    def select(self, mask: npt.ArrayLike) -> BatchResult:
        """The rows where ``mask`` is true."""
        keep = np.asarray(mask, dtype=bool)
        return BatchResult({k: v[keep] for k, v in self.columns.items()})

    @staticmethod
    def concat(parts: Iterable[BatchResult]) -> BatchResult:
        """The rows of ``parts`` in order (missing tag columns filled with None)."""
        parts = [p for p in parts if len(p)]
        if not parts:
            return BatchResult({})
        names: list[str] = []
        for p in parts:
            names.extend(n for n in p.names if n not in names)
        columns = {}
        for n in names:
            values: list[Any] = []
            for p in parts:
                values.extend(p[n].tolist() if n in p else [None] * len(p))
            columns[n] = _column(values)
        return BatchResult(columns)

    def to_pandas(self) -> Any:
        """A ``pandas.DataFrame`` of the rows (pandas is needed: ``pip install exohinf[compare]``)."""
        import pandas as pd

        return pd.DataFrame(self.columns)

    def to_parquet(self, path: str | Path) -> Path:
        """Writes the rows as Parquet (needs pandas and pyarrow)."""
        path = Path(path)
        self.to_pandas().to_parquet(path, index=False)
        return path

    def to_csv(self, path: str | Path) -> Path:
        """Writes a header line and one line per run; floats as ``repr`` (exact round trip),
        NaN as ``nan``, None as an empty field. No pandas needed."""
        path = Path(path)

        def text(v: Any) -> str:
            if v is None:
                return ""
            if isinstance(v, (float, np.floating)):
                return repr(float(v))
            return str(v)

        with path.open("w", newline="", encoding="utf-8") as f:
            writer = csv.writer(f)
            writer.writerow(self.names)
            cols = [self.columns[n] for n in self.names]
            for i in range(len(self)):
                writer.writerow([text(c[i]) for c in cols])
        return path

    @staticmethod
    def read_csv(path: str | Path) -> BatchResult:
        """Reads a file written by :meth:`to_csv` (numbers back as numbers, exactly)."""
        with Path(path).open(newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader)
            raw: list[list[str]] = [[] for _ in header]
            for row in reader:
                for j, v in enumerate(row):
                    raw[j].append(v)

        def parse(v: str) -> Any:
            if v == "":
                return None
            for kind in (int, float):
                try:
                    return kind(v)
                except ValueError:
                    pass
            return v

        return BatchResult({n: _column([parse(v) for v in values]) for n, values in zip(header, raw)})


def _as_job(job: Job | Mapping[str, Any]) -> Job:
    if isinstance(job, Job):
        return job
    if isinstance(job, Mapping):
        return Job(**job)
    raise TypeError(f"a job must be an exohinf.batch.Job or a mapping of its fields, got {type(job).__name__}")


def _chunks(items: Iterable[Any], size: int) -> Iterator[list[Any]]:
    chunk: list[Any] = []
    for item in items:
        chunk.append(item)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def _run_chunk(jobs: list[Job], threads: int | None, timing: bool, Q: npt.ArrayLike | None, callback: Callable[[int], None] | None) -> BatchResult:
    data = _exohinf._simulate_batch(jobs, callback, threads=threads, timing=timing, Q=Q)
    columns: dict[str, np.ndarray] = {}
    names: list[str] = []
    for job in jobs:
        names.extend(k for k in job.tags if k not in names)
    for n in names:
        columns[n] = _column([job.tags.get(n) for job in jobs])
    for n in METRIC_COLUMNS:
        value = data[n]
        if n in _STRING_COLUMNS:
            arr = np.empty(len(value), dtype=object)
            arr[:] = value
            columns[n] = arr
        else:
            columns[n] = np.asarray(value)
    return BatchResult(columns)


def simulate_batch(
    jobs: Iterable[Job | Mapping[str, Any]],
    progress: bool = True,
    threads: int | None = None,
    timing: bool = True,
    Q: npt.ArrayLike | None = None,
    chunk: int = 4096,
    total: int | None = None,
) -> BatchResult:
    """Runs every job (a :class:`Job` or a mapping of its fields) in parallel in Rust and
    returns one summary row per job, in order.

    ``threads``: worker threads (default: rayon's, one per CPU or ``RAYON_NUM_THREADS``);
    ``progress``: a tqdm bar (updated from Rust about every 100 ms; no Python loop over runs or
    ticks); ``timing``: time each controller update (columns ``tick_*_us``); ``Q``: the state
    weight of ``error_energy`` (default I4, as ``SimResult.metrics``). Jobs are read and run
    ``chunk`` at a time, so ``jobs`` may be a generator of any length (``total``: its length,
    for the bar). Ctrl-C cancels the runs not yet started and raises ``KeyboardInterrupt``.
    A ``PythonController`` is refused (it would serialize on the GIL): use ``simulate``.
    """
    if chunk < 1:
        raise ValueError("chunk must be >= 1")
    if total is None and hasattr(jobs, "__len__"):
        total = len(jobs)  # type: ignore[arg-type]
    parts: list[BatchResult] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="simulate_batch", unit="run")
    try:
        base = 0
        for block in _chunks((_as_job(j) for j in jobs), chunk):
            callback = None
            if bar is not None:
                offset = base

                def callback(done: int, offset: int = offset) -> None:
                    bar.update(offset + done - bar.n)

            parts.append(_run_chunk(block, threads, timing, Q, callback))
            base += len(block)
    finally:
        if bar is not None:
            bar.close()
    return BatchResult.concat(parts) if len(parts) != 1 else parts[0]


def _dask_chunk(
    items: list[Any], build: Callable[[Any], Job] | None, threads: int | None, timing: bool, Q: npt.ArrayLike | None
) -> BatchResult:
    jobs = [build(item) for item in items] if build is not None else [_as_job(j) for j in items]
    return simulate_batch(jobs, progress=False, threads=threads, timing=timing, Q=Q, chunk=max(1, len(jobs)))


def map_on_dask(
    client: Any,
    jobs: Iterable[Any],
    chunk: int = 256,
    build: Callable[[Any], Job] | None = None,
    threads: int | None = None,
    timing: bool = True,
    Q: npt.ArrayLike | None = None,
) -> BatchResult:
    """Runs ``jobs`` on a Dask cluster: chunks of ``chunk`` items, one ``client.map`` task per
    chunk, each task one :func:`simulate_batch` call on its worker (``threads`` rayon threads
    there, default one per worker CPU — set it to the cores each task may use), the results
    gathered in order. ``build`` (a picklable function, e.g. :func:`exohinf.compare.build_job`)
    turns each item into a :class:`Job` on the worker; without it the items must be picklable
    jobs. Same rows, same numbers as ``simulate_batch`` on the same jobs (the compute-time
    columns aside).
    """
    if chunk < 1:
        raise ValueError("chunk must be >= 1")
    blocks = list(_chunks(jobs, chunk))
    if not blocks:
        return BatchResult({})
    futures = client.map(_dask_chunk, blocks, build=build, threads=threads, timing=timing, Q=Q, pure=False)
    return BatchResult.concat(client.gather(futures))

