"""Checkpoints of long runs: the whole engine state plus the run's own progress, so that a run
stopped by a crash, a time limit or Ctrl-C continues bit for bit instead of starting over.

File: a NumPy ``.npz`` without pickles, written atomically (:mod:`dem_core.io.atomic`), entries

    format           "ice-ridge-dem checkpoint"
    format_version   1
    kind             what run it belongs to ("punch", ...)
    fingerprint      sha256 (hex) of the run's inputs (scene and ridge); a checkpoint is only
                     continued by the run with the same inputs
    sim.<name>       :meth:`dem_core.engine.simulation.Simulation.save_state` entries
    run.<name>       the run's own arrays (output rows so far, counters)

Checkpoints carry no physics of their own: a continued run is the same run.
"""
from __future__ import annotations

import hashlib
import time as _time
import zipfile
from pathlib import Path

import numpy as np

from dem_core.io.atomic import atomic_path

__all__ = ["CheckpointError", "LongRun", "fingerprint", "save_checkpoint", "load_checkpoint",
           "read_checkpoint", "remove_stale_temporaries"]

FORMAT = "ice-ridge-dem checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be continued: the message names the file and the reason."""


def _path_digest(path: Path) -> str:
    """sha256 of a file's bytes, or of a folder's files (relative names and bytes)."""
    digest = hashlib.sha256()
    if path.is_file():
        digest.update(path.read_bytes())
    elif path.is_dir():
        for item in sorted(p for p in path.rglob("*") if p.is_file()):
            digest.update(str(item.relative_to(path)).encode() + b"\0" + item.read_bytes())
    else:
        digest.update(b"missing")
    return digest.hexdigest()


def _canonical(obj):
    """The content of ``obj`` for fingerprinting: dataclasses field by field (fields declared
    ``compare=False``, such as Scene.source, the file a scene was read from, are left out, and
    so are scene keys added later while at their default), paths
    by the content of the file or folder they name (never by where it lies), the rest by value."""
    import dataclasses
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return (type(obj).__name__,
                tuple((f.name, _canonical(getattr(obj, f.name)))
                      for f in dataclasses.fields(obj) if f.compare
                      and not (f.metadata.get("fingerprint_omits_default")
                               and getattr(obj, f.name) == f.default)))
    if isinstance(obj, Path):
        return ("file content", _path_digest(obj))
    if isinstance(obj, (list, tuple)):
        return tuple(_canonical(v) for v in obj)
    if isinstance(obj, dict):
        return tuple(sorted((repr(k), _canonical(v)) for k, v in obj.items()))
    return repr(obj)


def fingerprint(*parts) -> str:
    """sha256 (hex) over the content of each part (str, numbers, dataclasses such as a Scene,
    see :func:`_canonical`) and the bytes of each array part: equal inputs give equal
    fingerprints, wherever their files lie (a byte-identical copy of a scene continues the
    checkpoint of the original)."""
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            arr = np.ascontiguousarray(part)
            digest.update(arr.dtype.str.encode() + repr(arr.shape).encode() + arr.tobytes())
        else:
            digest.update(repr(_canonical(part)).encode())
        digest.update(b"\0")
    return digest.hexdigest()


def save_checkpoint(path, kind: str, inputs_fingerprint: str, sim_state: dict,
                    run_arrays: dict) -> Path:
    """Write the checkpoint atomically (a crash while writing keeps the previous one)."""
    entries = {"format": np.array(FORMAT), "format_version": np.array(FORMAT_VERSION),
               "kind": np.array(kind), "fingerprint": np.array(inputs_fingerprint)}
    entries.update({f"sim.{k}": np.asarray(v) for k, v in sim_state.items()})
    entries.update({f"run.{k}": np.asarray(v) for k, v in run_arrays.items()})
    path = Path(path)
    remove_stale_temporaries(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, **entries)
    return path


def remove_stale_temporaries(path) -> list[Path]:
    """Remove the temporaries of ``path`` that an earlier writer killed mid-write left behind
    (``.<name>.XXXX<suffix>`` of :func:`dem_core.io.atomic.atomic_path`; SIGKILL cannot be caught,
    so such a file can remain, while the checkpoint itself is intact: it is only ever replaced
    whole). One run writes a checkpoint, so any other temporary of it is stale. Returns them."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    stale = [p for p in path.parent.glob(f".{path.name}.*{path.suffix}") if p.is_file()]
    for p in stale:
        p.unlink(missing_ok=True)
    return stale


def _checked_entries(path: Path, kind: str) -> dict:
    """Every entry of a readable checkpoint of this format, version and kind. The names,
    dtypes and sizes are checked from the npz directory and the npy headers, and the header
    entries read, before any state array is (a crafted file is refused before it allocates)."""
    from dem_core.engine.limits import MEMORY_FRACTION, _physical_memory
    from dem_core.io.ridgefile import npz_directory
    directory = npz_directory(path, str(path), CheckpointError,
                              unreadable="not a readable checkpoint")
    header = ("format", "format_version", "kind", "fingerprint")
    odd = sorted(n for n in directory
                 if n not in header and not n.startswith(("sim.", "run.")))
    if odd:
        raise CheckpointError(f"{path}: not an ice-ridge-dem checkpoint (unexpected entries "
                              f"{', '.join(odd[:5])})")
    for name, (dtype, shape, size) in directory.items():
        if dtype.hasobject:
            raise CheckpointError(f"{path}: not a readable checkpoint (entry {name!r} holds "
                                  f"Python objects)")
        if name in header and (shape != () or size > 2**20):
            raise CheckpointError(f"{path}: not an ice-ridge-dem checkpoint (entry {name!r} "
                                  f"is not one small scalar)")
    total = sum(size for _, _, size in directory.values())
    if total > MEMORY_FRACTION * _physical_memory():
        raise CheckpointError(f"{path}: its arrays would take {total / 2**30:.3g} GiB, more "
                              f"than {MEMORY_FRACTION:g} of this machine's memory")
    try:
        with np.load(path, allow_pickle=False) as data:
            first = {k: data[k] for k in header if k in data.files}
            _check_header(path, first, kind)
            entries = {k: data[k] for k in data.files}
    except CheckpointError:
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise CheckpointError(f"{path}: not a readable checkpoint ({exc})") from None
    _check_header(path, entries, kind)
    return entries


def _check_header(path, entries: dict, kind: str) -> None:
    if str(entries.get("format", "")) != FORMAT:
        raise CheckpointError(f"{path}: not an ice-ridge-dem checkpoint")
    version = int(entries.get("format_version", -1))
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{path}: checkpoint format version {version}, this program "
                              f"reads version {FORMAT_VERSION}")
    if str(entries.get("kind", "")) != kind:
        raise CheckpointError(f"{path}: checkpoint of a {str(entries.get('kind'))!r} run, not of a "
                              f"{kind!r} run")


def read_checkpoint(path, kind: str) -> tuple[dict, dict]:
    """(sim_state, run_arrays) of a checkpoint of ``kind`` without the inputs' check: for
    looking at a run in progress (its rows so far, its state), not for continuing it."""
    return _split(_checked_entries(Path(path), kind))


def _split(entries: dict) -> tuple[dict, dict]:
    sim_state = {k[4:]: v for k, v in entries.items() if k.startswith("sim.")}
    run_arrays = {k[4:]: v for k, v in entries.items() if k.startswith("run.")}
    return sim_state, run_arrays


def load_checkpoint(path, kind: str, inputs_fingerprint: str) -> tuple[dict, dict]:
    """(sim_state, run_arrays) of a checkpoint written by :func:`save_checkpoint`.

    Raises CheckpointError naming the file when it is not a checkpoint, is damaged, has another
    format version, belongs to another kind of run, or to other inputs (scene or ridge changed).
    """
    path = Path(path)
    entries = _checked_entries(path, kind)
    if str(entries["fingerprint"]) != inputs_fingerprint:
        raise CheckpointError(f"{path}: checkpoint of a run with other inputs (the scene or "
                              "the ridge changed since it was written); delete it to start over")
    return _split(entries)


class LongRun:
    """The checkpoint side of a long run (ridge build, punch, ship run): resume, periodic saves
    every ``interval`` s of wall time, the save and stop on Ctrl-C or SIGTERM, the wall time
    across resumes. ``path`` None: no checkpoint (then only the interrupt is taken and the wall
    time counted). ``kind`` and ``key`` (:func:`fingerprint` of the run's inputs) as in
    :func:`save_checkpoint`. The run supplies ``save_state()`` -> (sim_state, run_arrays);
    ``run_arrays["wall_time"]`` is set here. ``wall_start``: the ``time.perf_counter()`` the
    wall time counts from (default: now), for a run whose set-up comes before its key is known."""

    def __init__(self, path, kind: str, key: str | None, interval: float,
                 save_state=None, wall_start: float | None = None):
        self.path, self.kind, self.key, self.interval = path, kind, key, float(interval)
        self.save_state = save_state
        self.wall_start = _time.perf_counter() if wall_start is None else float(wall_start)
        self.wall_before = 0.0
        self.last_save = self.wall_start

    def resume(self) -> tuple[dict, dict] | None:
        """(sim_state, run_arrays) of an existing checkpoint of these inputs (its wall time
        counted from here on), or None when there is none to continue."""
        if self.path is None or not Path(self.path).exists():
            return None
        state, run = load_checkpoint(self.path, self.kind, self.key)
        if "wall_time" in run:
            self.wall_before = float(run["wall_time"])
        return state, run

    def wall_time(self) -> float:
        """s of wall time of the whole run, earlier processes included."""
        return self.wall_before + _time.perf_counter() - self.wall_start

    def save(self) -> None:
        """Save the checkpoint now (nothing without a path)."""
        if self.path is None:
            return
        sim_state, run = self.save_state()
        run = dict(run, wall_time=np.float64(self.wall_time()))
        save_checkpoint(self.path, self.kind, self.key, sim_state, run)
        self.last_save = _time.perf_counter()

    def check(self, time: float) -> None:
        """At a consistent state: save when the interval is up; on Ctrl-C or SIGTERM (inside
        :func:`dem_core.engine.limits.deferred_interrupt`) save and raise
        :class:`dem_core.engine.limits.RunInterrupted` at simulated ``time`` s."""
        from dem_core.engine.limits import RunInterrupted, interrupt_requested
        if self.path is not None and _time.perf_counter() - self.last_save >= self.interval:
            self.save()
        if interrupt_requested():
            self.save()
            raise RunInterrupted(time, self.path)
