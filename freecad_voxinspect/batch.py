"""Batch comparison of all cavities of a mould: one scan per cavity, inspected in parallel, one report.

``run_batch`` inspects every scan with the inspect pipeline (``inspect.inspect_files`` unless another
``inspect_fn`` is given), then writes into the output folder: ``results/<cavity>.json``,
``summary.csv``, ``report.html``, ``report.pdf``, ``results.qif`` and appends the campaign to the history
database (``voxinspect.sqlite``).

Design:
- cavity name = the scan's file stem; cavities are processed in sorted order and each gets a seed
  derived from its name (SHA-256), so a cavity's result does not depend on which worker ran it or when;
- every inspection runs in a worker process with one OpenMP/BLAS thread (spawned, so FreeCAD or Qt in
  the parent are never forked): the same thread count whatever the number of workers, so results do not
  depend on it (beyond floating-point jitter of ~1e-12 mm, if any; ``summary.csv``
  is written to 1e-6 and is identical); ``workers=0`` runs in-process (debugging, or where no subprocess
  may be started). Scripts calling :func:`run_batch` with workers need the usual
  ``if __name__ == "__main__":`` guard (spawned workers re-import the main module);
- with ``scheduler="tcp://host:port"`` the same tasks go to a Dask distributed cluster through
  ``distributed.Client(scheduler).get_executor()`` (the ``concurrent.futures`` interface); the scan and CAD
  paths must then be readable by the workers;
- a cavity that fails (bad file, inspection error, even a crashed worker) becomes an error in the summary
  and the batch goes on; only bad batch arguments (missing CAD, no scans) raise.
"""

from __future__ import annotations

import concurrent.futures as cf
import glob
import hashlib
import importlib
import json
import logging
import os
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

from freecad_voxinspect.errors import InputError, VoxInspectError
from freecad_voxinspect.progress import Cancelled, ProgressFn, null_progress
from freecad_voxinspect.report.summary import CavityOutcome, Summary, summarize

log = logging.getLogger(__name__)

THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")
OUTPUT_FILES = ("summary.csv", "report.html", "report.pdf", "results.qif")


@dataclass(frozen=True)
class BatchResult:
    """What a batch produced: per-cavity outcomes (sorted), the summary and the files written."""

    out_dir: Path
    summary: Summary
    outcomes: tuple
    files: dict = field(default_factory=dict)
    campaign: int | None = None
    seconds: float = 0.0

    @property
    def failed(self) -> tuple:
        """Names of the cavities that could not be inspected."""
        return tuple(o.cavity for o in self.outcomes if not o.ok)

    def outcome(self, cavity: str) -> CavityOutcome:
        for o in self.outcomes:
            if o.cavity == cavity:
                return o
        raise KeyError(cavity)


def cavity_seed(cavity: str, seed: int = 0) -> int:
    """A 32-bit seed for ``cavity``, stable across runs, machines and worker counts."""
    digest = hashlib.sha256(f"{int(seed)}:{cavity}".encode("utf-8")).digest()
    return int.from_bytes(digest[:4], "little")


def resolve_scans(scans: str | os.PathLike | Iterable) -> list:
    """The scan files of a glob pattern, a path, or a list of either — sorted by cavity name (file stem)."""
    items = [scans] if isinstance(scans, (str, os.PathLike)) else list(scans)
    if not items:
        raise InputError("no scan files given", field="scans")
    found: list = []
    for item in items:
        text = os.fspath(item)
        if glob.has_magic(text):
            matches = sorted(glob.glob(os.path.expanduser(text)))
            if not matches:
                raise InputError(f"no scan file matches the pattern '{text}'", field="scans")
            found += [Path(m) for m in matches if not Path(m).is_dir()]
        else:
            p = Path(text).expanduser()
            if not p.exists():
                raise InputError("scan file not found", path=p, field="scans")
            if p.is_dir():
                raise InputError("is a directory; give a file or a pattern like 'dir/cavity_*.ply'", path=p,
                                 field="scans")
            found.append(p)
    by_name: dict = {}
    for p in found:
        p = p.resolve()
        other = by_name.get(p.stem)
        if other is not None and other != p:
            raise InputError(f"two scans give the same cavity name '{p.stem}': {other} and {p}", field="scans")
        by_name[p.stem] = p
    if not by_name:
        raise InputError("no scan files given", field="scans")
    return [by_name[k] for k in sorted(by_name)]


def _resolve_inspect(inspect_fn) -> Callable:
    """The per-cavity inspection function: default ``inspect.inspect_files``, or "module:function"."""
    if inspect_fn is None:
        from freecad_voxinspect.inspect import inspect_files

        return inspect_files
    if isinstance(inspect_fn, str):
        module, _, name = inspect_fn.partition(":")
        try:
            return getattr(importlib.import_module(module), name or "inspect_files")
        except (ImportError, AttributeError) as exc:
            raise InputError(f"cannot load the inspection function '{inspect_fn}': {exc}",
                             field="inspect_fn") from None
    return inspect_fn


def _jsonable(obj):
    """Plain-JSON copy of a results dict (numpy scalars/arrays → Python numbers/lists)."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if hasattr(obj, "tolist") and callable(obj.tolist):  # numpy arrays and scalars
        return _jsonable(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    return obj


def inspect_cavity(inspect_fn, cad: str, scan: str, plan: str | None, seed: int,
                   progress: ProgressFn = null_progress) -> tuple:
    """Inspect one cavity (runs in a worker): ``(results | None, error | None, seconds)``; never raises
    except :class:`Cancelled`."""
    t0 = time.perf_counter()
    try:
        fn = _resolve_inspect(inspect_fn)
        results = fn(cad, scan, plan, seed=seed, progress=progress)
        if not isinstance(results, dict):
            raise VoxInspectError(f"the inspection returned {type(results).__name__}, not a results dict")
        return _jsonable(results), None, time.perf_counter() - t0
    except Cancelled:
        raise
    except VoxInspectError as exc:
        return None, str(exc), time.perf_counter() - t0
    except MemoryError:
        return None, "out of memory while inspecting this scan", time.perf_counter() - t0
    except Exception as exc:  # any failure of one cavity must not stop the batch
        log.debug("cavity %s failed", scan, exc_info=True)
        return None, f"{type(exc).__name__}: {exc}", time.perf_counter() - t0


def _init_worker() -> None:
    """Worker start-up: one OpenMP/BLAS thread per inspection (no oversubscription, the same arithmetic
    whatever the worker count); set before the inspection imports numpy/open3d."""
    for name in THREAD_ENV:
        os.environ[name] = "1"


def python_executable() -> str:
    """A Python interpreter for worker processes (inside FreeCAD ``sys.executable`` is FreeCAD itself)."""
    exe = sys.executable or ""
    if os.path.basename(exe).lower().startswith("python"):
        return exe
    venv = Path(__file__).resolve().parents[1] / ".venv" / "bin" / "python"
    for cand in (str(venv), shutil.which(f"python{sys.version_info.major}.{sys.version_info.minor}"),
                 shutil.which("python3")):
        if cand and os.path.exists(cand):
            return cand
    raise VoxInspectError("no Python interpreter found for the worker processes; use workers=0")


def _process_pool(workers: int) -> cf.ProcessPoolExecutor:
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    exe = python_executable()
    if exe != sys.executable:
        ctx.set_executable(exe)
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)


def _dask_executor(scheduler):
    """(executor, client to close or None) for a scheduler address or an existing distributed Client."""
    try:
        import distributed
    except ImportError as exc:
        raise InputError("--scheduler needs the 'distributed' package", field="scheduler") from exc
    if isinstance(scheduler, distributed.Client):
        return scheduler.get_executor(pure=False), None
    address = getattr(scheduler, "scheduler_address", scheduler)  # a LocalCluster works too
    try:
        client = distributed.Client(address, set_as_default=False)  # timeout: distributed.comm.timeouts.connect
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler {address}: {exc}", field="scheduler") from None
    return client.get_executor(pure=False), client


def _run_parallel(executor, tasks: list, inspect_fn, on_done) -> list:
    """Submit all tasks, call ``on_done`` as each completes; returns the tasks whose worker died."""
    futures = {executor.submit(inspect_cavity, inspect_fn, *t[1:]): t for t in tasks}
    broken = []
    try:
        for fut in cf.as_completed(futures):
            task = futures[fut]
            try:
                res = fut.result()
            except cf.process.BrokenProcessPool:
                broken.append(task)
                continue
            except Exception as exc:  # e.g. a Dask worker lost, a pickling problem
                res = (None, f"worker failure: {type(exc).__name__}: {exc}", 0.0)
            on_done(task, res)
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    return broken


def _inspect_all(tasks: list, inspect_fn, workers: int, scheduler, progress: ProgressFn) -> dict:
    """{cavity: (results, error, seconds)} for every task (cavity, cad, scan, plan, seed)."""
    done: dict = {}
    n = len(tasks)

    def on_done(task, res):
        done[task[0]] = res
        state = "failed" if res[1] else "done"
        progress(0.9 * len(done) / n, f"{task[0]} {state} ({len(done)}/{n})")

    progress(0.0, f"inspecting {n} cavities")
    if scheduler is not None:
        executor, client = _dask_executor(scheduler)
        try:
            _run_parallel(executor, tasks, inspect_fn, on_done)
        finally:
            executor.shutdown(wait=False)
            if client is not None:
                client.close()
        return done
    if workers <= 0:
        for k, task in enumerate(tasks):
            def sub(f, stage, k=k, name=task[0]):
                progress(0.9 * (k + max(0.0, min(1.0, f))) / n, f"{name}: {stage}")
            on_done(task, inspect_cavity(inspect_fn, *task[1:], progress=sub))
        return done
    pool = _process_pool(min(workers, n))
    try:
        broken = _run_parallel(pool, tasks, inspect_fn, on_done)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    # a worker died (segfault, OOM kill): rerun the unfinished cavities one per fresh process,
    # so only the cavity that really crashes is reported as failed
    for task in sorted(t for t in broken if t[0] not in done):
        single = _process_pool(1)
        try:
            res = single.submit(inspect_cavity, inspect_fn, *task[1:]).result()
        except cf.process.BrokenProcessPool:
            res = (None, "the inspection crashed the worker process (segmentation fault or out of memory)", 0.0)
        finally:
            single.shutdown(wait=True)
        on_done(task, res)
    return done


def _load_cad_and_plan(cad: Path, plan: Path | None) -> tuple:
    """(plan, nominal) loaded once in the batch process, so a bad CAD or plan is one clear error before any
    cavity is inspected; either is None where this process cannot load it (e.g. no FreeCAD beside a Dask
    client) — the workers then report the problem per cavity."""
    the_plan = nominal = None
    try:
        from freecad_voxinspect.freecad.shapes import load_nominal

        nominal = load_nominal(cad)
    except VoxInspectError:
        raise
    except Exception as exc:
        log.info("CAD not loadable in the batch process: %s", exc)
    try:
        from freecad_voxinspect.plan import load_plan

        the_plan = load_plan(cad, plan)
    except VoxInspectError:
        raise
    except Exception as exc:
        log.info("plan not loadable in the batch process: %s", exc)
    if the_plan is not None and nominal is not None:
        from freecad_voxinspect.plan.model import validate_against_faces

        validate_against_faces(the_plan, nominal.face_names, path=plan or cad)
    return the_plan, nominal


def _plan_characteristics(the_plan) -> list:
    """Plan characteristics as dicts (used when no cavity could be inspected); [] without a plan."""
    if the_plan is None:
        return []
    return [dict(id=c.id, characteristic=c.characteristic, features=list(c.features), nominal=c.nominal,
                 lower=c.lower, upper=c.upper) for c in the_plan.characteristics]


def _plan_qif_document(the_plan, nominal):
    """The plan's own QIF document (``plan.qif``, faces typed from the nominal) so the results reuse its ids;
    None when the plan or its export is unavailable (the results then define the characteristics)."""
    if the_plan is None:
        return None
    try:
        from freecad_voxinspect.plan.qif import plan_document

        return plan_document(the_plan, nominal)
    except Exception as exc:
        log.info("plan QIF export not available, writing own definitions: %s", exc)
        return None


def write_cavity_results(out_dir: Path, outcomes: Sequence[CavityOutcome]) -> Path:
    """``results/<cavity>.json`` for each inspected cavity; a stale file of a failed cavity is removed."""
    res_dir = out_dir / "results"
    res_dir.mkdir(parents=True, exist_ok=True)
    for o in outcomes:
        path = res_dir / f"{o.cavity}.json"
        if o.ok:
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(o.results, indent=2, allow_nan=True) + "\n", encoding="utf-8")
            tmp.replace(path)
        elif path.exists():
            path.unlink()
    return res_dir


def run_batch(cad, plan, scans, out_dir, workers: int = 1, scheduler=None,
              progress: ProgressFn = null_progress, inspect_fn=None, *, seed: int = 0, db=None,
              mould: str = "", note: str = "", date: str | None = None, part: str | None = None) -> BatchResult:
    """Inspect every scan (one per cavity) against ``cad``/``plan`` and write the comparison into ``out_dir``.

    ``scans``: a glob pattern, a path or a list of them; ``workers``: processes (0 = in-process);
    ``scheduler``: a Dask scheduler address (or Client/LocalCluster) instead of local processes;
    ``inspect_fn``: ``f(cad, scan, plan, *, seed, progress) -> results dict`` (default
    ``inspect.inspect_files``; must be picklable for workers); ``db``: history database (default
    ``out_dir/voxinspect.sqlite``); ``mould``/``note``/``date``: the campaign.
    """
    from freecad_voxinspect import history
    from freecad_voxinspect.report import ReportMeta, write_report, write_summary_csv
    from freecad_voxinspect.report.qif_results import write_results_qif

    t0 = time.perf_counter()
    cad = Path(cad).expanduser().resolve()
    if not cad.is_file():
        raise InputError("CAD file not found", path=cad, field="cad")
    plan = None if plan in (None, "") else Path(plan).expanduser().resolve()
    if plan is not None and not plan.is_file():
        raise InputError("plan file not found", path=plan, field="plan")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise InputError(f"workers must be an integer ≥ 0, got {workers!r}", field="workers")
    scan_paths = resolve_scans(scans)
    out_dir = Path(out_dir).expanduser().resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("output folder is a file", path=out_dir, field="out")
    db_path = out_dir / history.DEFAULT_DB_NAME if db is None else Path(db).expanduser().resolve()

    progress(0.0, "reading the CAD and the plan")
    the_plan, nominal = _load_cad_and_plan(cad, plan)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(p.stem, str(cad), str(p), None if plan is None else str(plan), cavity_seed(p.stem, seed))
             for p in scan_paths]
    done = _inspect_all(tasks, inspect_fn, workers, scheduler, progress)
    outcomes = tuple(CavityOutcome(t[0], t[2], *done[t[0]][:2], seconds=done[t[0]][2]) for t in tasks)
    for o in outcomes:
        if not o.ok:
            log.info("cavity %s failed: %s", o.cavity, o.error)

    progress(0.9, "summary")
    fallback = [] if any(o.ok for o in outcomes) else _plan_characteristics(the_plan)
    part = part or next((str(o.results.get("part") or "") for o in outcomes if o.ok), "") or cad.stem
    summary = summarize(outcomes, part=part, characteristics=fallback)
    campaign_date = date or history.now_iso()
    files = {"results": write_cavity_results(out_dir, outcomes),
             "summary_csv": write_summary_csv(summary, out_dir / "summary.csv")}
    progress(0.92, "report")
    meta = ReportMeta(part=summary.part, mould=mould, date=campaign_date, note=note, cad=str(cad),
                      plan=str(plan) if plan else "")
    rep = write_report(summary, out_dir, meta)
    files["report_html"], files["report_pdf"] = rep["html"], rep["pdf"]
    progress(0.97, "QIF results")
    files["results_qif"] = write_results_qif(summary, out_dir / "results.qif", _plan_qif_document(the_plan, nominal),
                                             date=campaign_date, mould=mould, note=note)
    progress(0.99, "history")
    campaign = history.record_campaign(db_path, summary, part=summary.part, mould=mould, date=campaign_date,
                                       note=note, cad=str(cad), plan=str(plan) if plan else "")
    files["db"] = db_path
    progress(1.0, f"{len(outcomes) - len(summary.errors)}/{len(outcomes)} cavities inspected")
    return BatchResult(out_dir=out_dir, summary=summary, outcomes=outcomes, files=files, campaign=campaign,
                       seconds=time.perf_counter() - t0)


__all__ = ["BatchResult", "CavityOutcome", "cavity_seed", "resolve_scans", "inspect_cavity", "run_batch"]
