"""vsloss from Python: run experiments, simulate, replay logs, write estimators in Python.

Every result is a dict of numpy arrays with the columns of the CSV files the ``vsloss``
program writes (one array per column; empty fields are NaN, text columns are arrays of
str, true/false columns are bool). ``to_pandas`` turns one into a DataFrame when pandas is
installed.

Determinism: a run's records depend only on its configuration and seed. A Python
estimator is called with the GIL held; with one thread (``threads=1``) its results are
bit-identical from run to run. With several threads the runs of a case still get one
fresh estimator each from the factory, in parallel but serialised by the GIL: results are
identical to the one-thread ones as long as the estimator keeps its state in the object
(no module-level state, no shared random generator).
"""

from __future__ import annotations

import csv
import io
import json
import os
from typing import Any, Dict, Mapping, Optional, Union

import numpy as np

from . import _vsloss
from ._vsloss import ConfigError, estimators, register_estimator

__all__ = [
    "ConfigError",
    "estimators",
    "register_estimator",
    "run_experiment",
    "simulate",
    "export_log",
    "replay",
    "to_pandas",
    "LOG_COLUMNS",
]

#: Columns of the log format, in the order ``export_log`` writes the required ones.
LOG_COLUMNS = (
    "time", "point", "u", "v", "x", "y", "z",
    "qw", "qx", "qy", "qz",
    "r11", "r12", "r13", "r21", "r22", "r23", "r31", "r32", "r33",
    "vx", "vy", "vz", "wx", "wy", "wz", "true_depth",
)


def _column(values):
    if all(v in ("true", "false") for v in values):
        return np.array([v == "true" for v in values], dtype=bool)
    try:
        return np.array([float(v) if v != "" else np.nan for v in values], dtype=float)
    except ValueError:
        return np.array(values, dtype=str)


def _table(text: str) -> Dict[str, np.ndarray]:
    """A CSV text as a dict of column arrays."""
    rows = list(csv.reader(io.StringIO(text)))
    if not rows:
        return {}
    header, body = rows[0], rows[1:]
    return {name: _column([r[j] for r in body]) for j, name in enumerate(header)}


def to_pandas(table: Mapping[str, np.ndarray]):
    """A result table as a pandas DataFrame (needs pandas)."""
    import pandas as pd

    return pd.DataFrame(dict(table))


def run_experiment(
    path_or_toml_text: Union[str, os.PathLike],
    out: Optional[Union[str, os.PathLike]] = None,
    threads: Optional[int] = None,
    progress: bool = True,
    force: bool = False,
) -> Dict[str, Any]:
    """Runs an experiment file (or TOML text).

    Returns ``{"name", "summary": table, "samples": {case: table}, "records": {case:
    table}, "files": [...]}``: the summary (one row per case), the per-sample statistics
    of each case and the run-0 records of the single-run cases (and of the cases a record
    figure draws), as tables of arrays.
    With ``out`` the usual outputs are written there, as ``vsloss run --out`` does.
    Configuration errors raise ``ConfigError`` with the file:line:column message.
    """
    r = _vsloss.run_experiment(
        os.fspath(path_or_toml_text),
        None if out is None else os.fspath(out),
        threads,
        progress,
        force,
    )
    return {
        "name": r["name"],
        "summary": _table(r["summary_csv"]),
        "samples": {case: _table(t) for case, t in r["series_csv"].items()},
        "records": {case: _table(t) for case, t in r["records_csv"].items()},
        "files": list(r["files"]),
    }


def _config(scenario, estimator, sensors, losses):
    config = {"scenario": dict(scenario or {}), "sensors": dict(sensors or {}), "losses": dict(losses or {})}
    if isinstance(estimator, str):
        estimator = {"name": estimator}
    if isinstance(estimator, Mapping):
        config["estimator"] = dict(estimator)
        return config, None
    if not hasattr(estimator, "update"):
        raise TypeError("estimator: a dict {'name': ..., params}, a registered name, or an object with update()")
    return config, estimator


def simulate(
    scenario: Optional[Mapping] = None,
    estimator: Any = "paper-eq24",
    sensors: Optional[Mapping] = None,
    losses: Optional[Mapping] = None,
    seed: int = 0,
    run: int = 0,
) -> Dict[str, Any]:
    """One closed-loop run.

    ``scenario``, ``sensors`` and ``losses`` are the tables of an experiment's case (missing
    keys take the canonical values); ``estimator`` is ``{"name": ..., params}``, a
    registered name, or a Python object with ``update(observation)``. Returns the
    records (one row per sample and point: time, true and measured features, depths,
    estimates, status, poses, screws) as a table of arrays, plus ``"outcome"``.
    """
    config, obj = _config(scenario, estimator, sensors, losses)
    records, outcome = _vsloss._simulate(config, seed, run, obj, False)
    table = _table(records)
    table["outcome"] = json.loads(outcome)
    return table


def export_log(
    path: Optional[Union[str, os.PathLike]] = None,
    scenario: Optional[Mapping] = None,
    estimator: Any = "paper-eq24",
    sensors: Optional[Mapping] = None,
    losses: Optional[Mapping] = None,
    seed: int = 0,
    run: int = 0,
) -> str:
    """Simulates a run and returns it in the log format (and writes it to ``path``)."""
    config, obj = _config(scenario, estimator, sensors, losses)
    text, _ = _vsloss._simulate(config, seed, run, obj, True)
    if path is not None:
        tmp = f"{os.fspath(path)}.tmp{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    return text


def _log_text(arrays: Mapping[str, Any]) -> str:
    meta = dict(arrays.get("metadata", {}))
    columns = [c for c in LOG_COLUMNS if c in arrays]
    unknown = [k for k in arrays if k not in LOG_COLUMNS and k != "metadata"]
    if unknown:
        raise ConfigError(f"<arrays>: unknown column(s) {', '.join(unknown)} (known: {', '.join(LOG_COLUMNS)})")
    out = io.StringIO()
    for k, v in meta.items():
        if isinstance(v, (list, tuple, np.ndarray)):
            v = ",".join(str(x) for x in v)
        out.write(f"# {k} = {v}\n")
    out.write(",".join(columns) + "\n")
    data = [np.asarray(arrays[c]) for c in columns]
    n = len(data[0]) if data else 0
    for c, d in zip(columns, data):
        if len(d) != n:
            raise ConfigError(f"<arrays>: column `{c}` has {len(d)} values, `{columns[0]}` has {n}")

    def field(x):
        if isinstance(x, (float, np.floating)):
            return "" if np.isnan(x) else repr(float(x))
        return "" if x is None else str(x)

    for i in range(n):
        out.write(",".join(field(d[i]) for d in data) + "\n")
    return out.getvalue()


def replay(log: Union[str, os.PathLike, Mapping[str, Any]], estimator: Any) -> Dict[str, Any]:
    """Replays a recorded log through an estimator, in open loop.

    ``log`` is a log file path, or a dict of column arrays (the log format's columns)
    with an optional ``"metadata"`` dict (``focal``, ``sampling_period``, ...). Returns
    ``{"estimates": table, "summary": dict}``.
    """
    if isinstance(estimator, str):
        estimator = {"name": estimator}
    obj = None if isinstance(estimator, Mapping) else estimator
    spec = dict(estimator) if obj is None else None
    if isinstance(log, Mapping):
        estimates, summary = _vsloss._replay(_log_text(log), True, spec, obj)
    else:
        estimates, summary = _vsloss._replay(os.fspath(log), False, spec, obj)
    s = _table(summary)
    return {"estimates": _table(estimates), "summary": {k: v[0] for k, v in s.items()}}
