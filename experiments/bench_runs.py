"""What the robustness benches share: the Dask executor they run on and their resumable results file.

- :func:`dask_executor`: a ``concurrent.futures`` executor on Dask distributed, as ``biped study``
  runs on (:func:`biped.experiments.study.run_on_dask`): a ``LocalCluster`` of ``workers``
  single-threaded processes, or an existing cluster at ``scheduler``, started by the first walk
  submitted. The experiments' drivers take any executor (a thread pool in the tests).
- :class:`ResultsFile`: a bench's CSV of walks (``robustness.csv``, ``largest.csv``), rewritten
  atomically after every walk that returns, so an interrupted run loses nothing and a rerun skips
  the walks it holds. Beside it ``<stem>.run.json`` records the settings that change a walk's
  outcome without being in its row (the steps, the controller gains); a rerun with other settings
  is refused rather than mixed, and ``fresh`` starts over. A CSV without that record (the committed
  outputs, written before the benches recorded their settings) is walked afresh.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import logging
import os
from collections.abc import Callable, Hashable, Iterable, Iterator
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from biped.control.formats.jsonio import write_text_atomic


class _OnDemand(Executor):
    """An executor started by its first :meth:`submit` (a run whose walks are all recorded starts
    no cluster)."""

    def __init__(self, start: Callable[[], Executor]):
        self._start, self._executor = start, None

    def submit(self, fn, /, *args, **kwargs):
        if self._executor is None:
            self._executor = self._start()
        return self._executor.submit(fn, *args, **kwargs)


@contextlib.contextmanager
def dask_executor(scheduler: str | None = None, workers: int | None = None,
                  progress: Callable[[str], None] | None = print) -> Iterator[Executor]:
    """A Dask client's ``concurrent.futures`` executor: a ``LocalCluster`` of ``workers``
    single-threaded processes (default: all cores) when ``scheduler`` is None, else the cluster at
    that address (``tcp://host:port``), whose workers must have ``biped`` installed. The cluster
    is started (or connected to) by the first task submitted, and closed on leaving."""
    if scheduler is not None and workers is not None:
        raise ValueError("--workers sizes the local cluster; an existing cluster (--scheduler) keeps its own")
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"--workers: must be at least 1, got {n}")
    with contextlib.ExitStack() as stack:

        def start() -> Executor:
            from distributed import Client, LocalCluster

            if scheduler is not None:
                client = stack.enter_context(Client(scheduler, timeout="20s"))
                if progress:
                    progress(f"dask cluster {scheduler}: {len(client.scheduler_info()['workers'])} workers")
            else:
                cluster = stack.enter_context(LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                           dashboard_address=":0", silence_logs=logging.ERROR))
                client = stack.enter_context(Client(cluster))
                if progress:
                    progress(f"dask local cluster: {n} worker process(es), 1 thread each")
            return client.get_executor(pure=False)

        try:
            yield _OnDemand(start)
        except BaseException:  # Ctrl-C: a quiet shutdown (the finished walks are saved)
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
            raise


class ResultsFile:
    """A CSV of walks, one row each, keyed by ``key(row)``; written whole and atomically by
    :meth:`add`. ``parse`` converts a row read back (strings) to the types the tables need (the
    written text of a value read back is the text it was read from). ``config``: the run's
    settings, recorded in ``<stem>.run.json``; a different recorded one is a ValueError naming
    the settings that differ, unless ``fresh`` (then the file's walks are dropped)."""

    def __init__(self, path: str | Path, fields: list[str], key: Callable[[dict], Hashable],
                 parse: Callable[[dict], dict] = dict, config: dict | None = None, fresh: bool = False,
                 order: Callable[[list[Hashable]], Iterable[Hashable]] | None = None):
        self.path = Path(path)
        self.fields, self.key, self.order = fields, key, order
        self.config_path = self.path.with_name(self.path.stem + ".run.json")
        self.rows: dict[Hashable, dict] = {}
        config = dict(config or {})
        old = json.loads(self.config_path.read_text()) if self.config_path.is_file() else None
        if old is not None and not fresh:
            diff = sorted(k for k in set(old) | set(config) if old.get(k) != config.get(k))
            if diff:
                raise ValueError(f"{self.path}: holds walks with another {', '.join(diff)} "
                                 f"({self.config_path.name}); start afresh (--fresh) or use another --out")
            if self.path.is_file():
                with open(self.path, newline="") as f:
                    for r in csv.DictReader(f):
                        r = parse(r)
                        self.rows[key(r)] = r
        if old is None or fresh or not self.path.is_file():
            self._write()  # a results file of this run only, before its record says so
        write_text_atomic(self.config_path, json.dumps(config, indent=1, sort_keys=True) + "\n")

    def __contains__(self, key: Hashable) -> bool:
        return key in self.rows

    def get(self, key: Hashable) -> dict | None:
        return self.rows.get(key)

    def add(self, row: dict) -> None:
        """Record a finished walk and rewrite the file."""
        self.rows[self.key(row)] = row
        self._write()

    def _write(self) -> None:
        keys = list(self.rows)
        if self.order is not None:
            first = [k for k in self.order(keys) if k in self.rows]
            keys = list(dict.fromkeys(first + keys))
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=self.fields, extrasaction="ignore")
        w.writeheader()
        for k in keys:
            w.writerow(self.rows[k])
        write_text_atomic(self.path, buf.getvalue())


def parse_walk(row: dict) -> dict:
    """A walk's row read back from a CSV: ``steps`` an int, ``fell`` a bool, ``cot`` a float or
    None (the fields the tables read; ``seed`` an int where there is one); the rest as written."""
    r: dict[str, Any] = dict(row)
    r["steps"], r["fell"] = int(r["steps"]), r["fell"] == "True"
    if "seed" in r:
        r["seed"] = int(r["seed"])
    if "cot" in r:
        r["cot"] = float(r["cot"]) if r["cot"] else None
    return r


__all__ = ["ResultsFile", "dask_executor", "parse_walk"]
