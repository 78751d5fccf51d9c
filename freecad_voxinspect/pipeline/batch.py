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
  and the batch goes on; only bad batch arguments (missing CAD, no scans, an unknown ``align``) raise;
- ``align`` (``datums`` | ``bestfit``, as ``voxinspect inspect --align``) goes to every cavity's inspection; each
  cavity's ``alignment.method`` says it, and so do :attr:`BatchResult.align` and the report's header. A cavity
  whose results name another frame fails rather than passing for one evaluated as asked.
"""

from __future__ import annotations

import concurrent.futures as cf
import glob
import hashlib
import importlib
import json
import logging
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.common.interpreter import python_executable  # noqa: F401  (also this module's API)
from freecad_voxinspect.common.progress import Cancelled, ProgressFn, null_progress
from freecad_voxinspect.common.vocabulary import ALIGN_MODES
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
    #: {output name: error} for the outputs that could not be written (none of them is left half-written)
    output_errors: dict = field(default_factory=dict)
    #: True when the history already held this very campaign (same part, mould, date, CAD, plan and scans)
    duplicate: bool = False
    #: the frame of the datum-referenced characteristics of every cavity (:data:`ALIGN_MODES`, ``--align``)
    align: str = ALIGN_MODES[0]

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
        from freecad_voxinspect.pipeline.inspection import inspect_files

        return inspect_files
    if isinstance(inspect_fn, str):
        module, _, name = inspect_fn.partition(":")
        try:
            return getattr(importlib.import_module(module), name or "inspect_files")
        except (ImportError, AttributeError) as exc:
            raise InputError(f"cannot load the inspection function '{inspect_fn}': {exc}",
                             field="inspect_fn") from None
    return inspect_fn


def check_align(align) -> str:
    """``align`` if it is one of :data:`ALIGN_MODES`, else an :class:`InputError` naming the choices."""
    if not isinstance(align, str) or align not in ALIGN_MODES:
        raise InputError(f"unknown alignment {align!r} (use {' or '.join(ALIGN_MODES)})", field="align")
    return align


def _takes_align(fn) -> bool:
    """Whether the inspection function ``fn`` accepts an ``align`` keyword (by name or through ``**options``)."""
    import inspect as _inspect

    try:
        params = _inspect.signature(fn).parameters.values()
    except (TypeError, ValueError):
        return False
    return any(p.kind is p.VAR_KEYWORD or (p.name == "align" and p.kind is not p.POSITIONAL_ONLY) for p in params)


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
                   progress: ProgressFn = null_progress, readers: tuple = (), *, align: str = ALIGN_MODES[0]) -> tuple:
    """Inspect one cavity (runs in a worker): ``(results | None, error | None, seconds)``; never raises
    except :class:`Cancelled`. ``readers``: the modules that registered CAD readers in the batch process
    (:func:`freecad_voxinspect.nominal.readers.providers`), imported first in a fresh worker. ``align`` is
    passed to the inspection function; one that takes no ``align`` is called without it for the default
    ("datums", what it did before the option existed) and fails the cavity for any other mode; results whose
    ``alignment.method`` names another frame fail the cavity (never a bestfit result passing for datums)."""
    t0 = time.perf_counter()
    try:
        if readers:
            from freecad_voxinspect.nominal.readers import load_providers

            load_providers(readers)
        fn = _resolve_inspect(inspect_fn)
        options = {"seed": seed, "progress": progress}
        if _takes_align(fn):
            options["align"] = align
        elif align != ALIGN_MODES[0]:
            raise VoxInspectError(f"the inspection function {getattr(fn, '__name__', fn)!r} takes no 'align' "
                                  f"argument: cannot inspect with --align {align}")
        results = fn(cad, scan, plan, **options)
        if not isinstance(results, dict):
            raise VoxInspectError(f"the inspection returned {type(results).__name__}, not a results dict")
        frame = results.get("alignment")
        used = frame.get("method") if isinstance(frame, dict) else None
        if used is not None and used != align:
            raise VoxInspectError(f"the inspection evaluated the datums in the '{used}' frame, not '{align}' as asked")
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


PARENT_POLL_S = 0.5


def _watch_parent(parent_pid: int, poll: float = PARENT_POLL_S) -> None:
    """End this worker as soon as the batch process that started it is gone (``kill -9`` of the batch must
    not leave workers inspecting for nobody, ~150 MB each): Linux's PR_SET_PDEATHSIG where available, and
    a daemon thread that polls the parent pid (covers the race before prctl and non-Linux systems)."""
    import threading

    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            pass

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(poll)

    if os.getppid() != parent_pid:
        os._exit(1)
    threading.Thread(target=watch, name="voxinspect-parent-watch", daemon=True).start()


def _init_worker(parent_pid: int | None = None) -> None:
    """Worker start-up: one OpenMP/BLAS thread per inspection (no oversubscription, the same arithmetic
    whatever the worker count); set before the inspection imports numpy/open3d. The worker ends itself
    when the batch process ``parent_pid`` dies."""
    for name in THREAD_ENV:
        os.environ[name] = "1"
    if parent_pid is not None:
        _watch_parent(parent_pid)


def _process_pool(workers: int) -> cf.ProcessPoolExecutor:
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    exe = python_executable()
    if exe != sys.executable:
        ctx.set_executable(exe)
    return cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                  initargs=(os.getpid(),))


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


def _run_parallel(executor, tasks: list, inspect_fn, on_done, align: str = ALIGN_MODES[0]) -> list:
    """Submit all tasks, call ``on_done`` as each completes; returns the tasks whose worker died."""
    from freecad_voxinspect.nominal.readers import providers

    prov = providers()
    futures = {executor.submit(inspect_cavity, inspect_fn, *t[1:], readers=prov, align=align): t for t in tasks}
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


def _inspect_all(tasks: list, inspect_fn, workers: int, scheduler, progress: ProgressFn,
                 align: str = ALIGN_MODES[0]) -> dict:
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
            _run_parallel(executor, tasks, inspect_fn, on_done, align)
        finally:
            executor.shutdown(wait=False)
            if client is not None:
                client.close()
        return done
    if workers <= 0:
        for k, task in enumerate(tasks):
            def sub(f, stage, k=k, name=task[0]):
                progress(0.9 * (k + max(0.0, min(1.0, f))) / n, f"{name}: {stage}")
            on_done(task, inspect_cavity(inspect_fn, *task[1:], progress=sub, align=align))
        return done
    pool = _process_pool(min(workers, n))
    try:
        broken = _run_parallel(pool, tasks, inspect_fn, on_done, align)
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    # a worker died (segfault, OOM kill): rerun the unfinished cavities one per fresh process,
    # so only the cavity that really crashes is reported as failed
    for task in sorted(t for t in broken if t[0] not in done):
        single = _process_pool(1)
        try:
            from freecad_voxinspect.nominal.readers import providers

            res = single.submit(inspect_cavity, inspect_fn, *task[1:], readers=providers(), align=align).result()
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
        from freecad_voxinspect.nominal.readers import load_nominal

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
    """Plan characteristics as dicts (used when no cavity could be inspected); [] without a plan. They carry
    the absolute limits of the one rule (results.py: a basic / reference dimension has none)."""
    if the_plan is None:
        return []
    from freecad_voxinspect.results import CharacteristicResult

    out = []
    for c in the_plan.characteristics:
        r = CharacteristicResult.from_characteristic(c)
        out.append(dict(id=c.id, characteristic=c.characteristic, features=list(c.features), nominal=c.nominal,
                        lower=c.lower, upper=c.upper, lower_limit=r.lower_limit, upper_limit=r.upper_limit))
    return out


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


def write_cavity_results(out_dir: Path, outcomes: Sequence[CavityOutcome], keep: Iterable = ()) -> Path:
    """``results/<cavity>.json`` for each inspected cavity, each written atomically; every other
    ``results/*.json`` — a failed cavity's, or one of a scan not given in this run — is removed, so the folder
    holds exactly this run's results (``keep``: paths never removed, e.g. the run's inputs)."""
    from freecad_voxinspect.common.outputs import write_text

    res_dir = out_dir / "results"
    if res_dir.exists() and not res_dir.is_dir():
        raise InputError("is not a folder (the batch writes results/<cavity>.json there)", path=res_dir,
                         field="out")
    res_dir.mkdir(parents=True, exist_ok=True)
    keep = {Path(k).resolve() for k in keep}
    written = set()

    def drop_others():
        for old in res_dir.glob("*.json"):
            if old.name not in written and old.resolve() not in keep and old.is_file():
                old.unlink()

    try:
        for o in outcomes:
            if o.ok:
                path = res_dir / f"{o.cavity}.json"
                write_text(path, json.dumps(o.results, indent=2, allow_nan=True) + "\n")
                written.add(path.name)
    except BaseException:
        drop_others()  # no result of an older run may pass for one of this run
        raise
    drop_others()
    return res_dir


def _check_text(value: str, what: str, field: str, path=None) -> None:
    from freecad_voxinspect.common.outputs import control_characters

    bad = control_characters(value)
    if bad:
        raise InputError(f"{what} {value!r} contains control characters ({', '.join(bad)}); rename it",
                         path=path, field=field)


def _validate_names(scan_paths: Sequence[Path], the_plan, plan_path, mould: str, part: str | None) -> None:
    """Refuse names that no report, CSV or XML file can carry faithfully — before any cavity is inspected."""
    for p in scan_paths:
        _check_text(p.stem, "the cavity name (scan file name)", "scans", path=p)
    if the_plan is not None:
        for c in the_plan.characteristics:
            _check_text(str(c.id), "the characteristic id", "id", path=plan_path)
            for f in c.features:
                _check_text(str(f), f"the feature of characteristic {c.id!r}", "features", path=plan_path)
    _check_text(mould or "", "the mould name", "mould")
    _check_text(part or "", "the part name", "part")


def _write_output(name: str, path: Path | None, errors: dict, writer):
    """Run ``writer()`` for one output; on failure remove ``path`` (no stale or partial file survives), record
    the error under ``name`` and go on with the other outputs."""
    from freecad_voxinspect.common.outputs import remove_quietly

    try:
        return writer()
    except Cancelled:
        raise
    except Exception as exc:  # one output failing must not lose the others (nor the history)
        log.debug("writing %s failed", name, exc_info=True)
        if path is not None:
            remove_quietly(path)
        errors[name] = str(exc) if isinstance(exc, VoxInspectError) else f"{type(exc).__name__}: {exc}"
        return None


def run_batch(cad, plan, scans, out_dir, workers: int = 1, scheduler=None,
              progress: ProgressFn = null_progress, inspect_fn=None, *, seed: int = 0, db=None,
              mould: str = "", note: str = "", date: str | None = None, part: str | None = None,
              align: str = ALIGN_MODES[0]) -> BatchResult:
    """Inspect every scan (one per cavity) against ``cad``/``plan`` and write the comparison into ``out_dir``.

    ``scans``: a glob pattern, a path or a list of them; ``workers``: processes (0 = in-process);
    ``scheduler``: a Dask scheduler address (or Client/LocalCluster) instead of local processes;
    ``inspect_fn``: ``f(cad, scan, plan, *, seed, progress) -> results dict`` (default
    ``inspect.inspect_files``; must be picklable for workers); ``db``: history database (default
    ``out_dir/voxinspect.sqlite``); ``mould``/``note``/``date``: the campaign (``date`` ISO 8601); ``align``
    (:data:`ALIGN_MODES`, ``voxinspect inspect --align``): the frame every cavity's datum-referenced
    characteristics are evaluated in.

    Checked before any cavity is inspected: the arguments, the output paths (no folder, device or input where
    a file goes), the names (no control characters in cavity names or characteristic ids) and the history
    database (opened, its schema checked, a lock reported). Every output is written atomically; one that
    fails is removed and listed in ``output_errors`` while the others and the history are still written. A
    campaign identical to one already recorded (same part, mould, date, CAD, plan and scan contents) is not
    recorded twice: ``duplicate`` is True and ``campaign`` is the earlier id.
    """
    from freecad_voxinspect.pipeline import history
    from freecad_voxinspect.report import ReportMeta, write_report, write_summary_csv
    from freecad_voxinspect.common.outputs import check_output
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
    align = check_align(align)
    date = history.parse_date(date, field="date")
    scan_paths = resolve_scans(scans)
    out_dir = Path(out_dir).expanduser().resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("output folder is a file", path=out_dir, field="out")
    db_path = out_dir / history.DEFAULT_DB_NAME if db is None else Path(db).expanduser().resolve()
    inputs = [p for p in (cad, plan, *scan_paths) if p is not None]
    for name in OUTPUT_FILES:  # a folder, a device or an input where an output goes: refused before any work
        check_output(out_dir / name, inputs, "out", mkdir=False)
    for p in scan_paths:
        if p.parent == out_dir / "results" and p.suffix.lower() == ".json":
            raise InputError("is in the output's results/ folder, which the batch rewrites", path=p, field="scans")
    check_output(db_path, inputs, "db", mkdir=False)

    progress(0.0, "reading the CAD and the plan")
    the_plan, nominal = _load_cad_and_plan(cad, plan)
    _validate_names(scan_paths, the_plan, plan or cad, mould, part)
    history.check_db(db_path)  # a bad, locked or foreign --db: one error now, not after the inspection
    fingerprint = history.campaign_fingerprint(part or "", mould, date, cad, plan,
                                               {p.stem: p for p in scan_paths})
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = [(p.stem, str(cad), str(p), None if plan is None else str(plan), cavity_seed(p.stem, seed))
             for p in scan_paths]
    done = _inspect_all(tasks, inspect_fn, workers, scheduler, progress, align)
    outcomes = tuple(CavityOutcome(t[0], t[2], *done[t[0]][:2], seconds=done[t[0]][2]) for t in tasks)
    for o in outcomes:
        if not o.ok:
            log.info("cavity %s failed: %s", o.cavity, o.error)

    progress(0.9, "summary")
    fallback = [] if any(o.ok for o in outcomes) else _plan_characteristics(the_plan)
    part = part or next((str(o.results.get("part") or "") for o in outcomes if o.ok), "") or cad.stem
    summary = summarize(outcomes, part=part, characteristics=fallback)
    campaign_date = date or history.now_iso()
    errors: dict = {}
    files = {"results": _write_output("results/", None, errors,
                                      lambda: write_cavity_results(out_dir, outcomes, keep=inputs))}
    files["summary_csv"] = _write_output("summary.csv", out_dir / "summary.csv", errors,
                                         lambda: write_summary_csv(summary, out_dir / "summary.csv"))
    progress(0.92, "report")
    meta = ReportMeta(part=summary.part, mould=mould, date=campaign_date, note=note, cad=str(cad),
                      plan=str(plan) if plan else "", align=align)
    rep = _write_output("report.pdf/report.html", out_dir / "report.pdf", errors,
                        lambda: write_report(summary, out_dir, meta))
    if rep is None:  # neither page may survive from an older run
        from freecad_voxinspect.common.outputs import remove_quietly

        remove_quietly(out_dir / "report.html")
        rep = {"pdf": None, "html": None}
    files["report_html"], files["report_pdf"] = rep["html"], rep["pdf"]
    progress(0.97, "QIF results")
    files["results_qif"] = _write_output(
        "results.qif", out_dir / "results.qif", errors,
        lambda: write_results_qif(summary, out_dir / "results.qif", _plan_qif_document(the_plan, nominal),
                                  date=campaign_date, mould=mould, note=note))
    progress(0.99, "history")
    # identical = the same inputs (hashed before the work) and the same outcome: a rerun after a crashed
    # worker or with another voxinspect that changes a verdict is a new campaign, not a duplicate
    outcome_key = ";".join(sorted(f"{m.cavity}|{m.characteristic}|{m.verdict}" for m in summary.measurements)
                           + sorted(f"{c}|failed" for c in summary.errors))
    # the default frame adds nothing, so campaigns recorded before --align existed (all "datums") still match
    frame = "" if align == ALIGN_MODES[0] else f"|align={align}"
    fingerprint = hashlib.sha256(f"{fingerprint}|{outcome_key}{frame}".encode("utf-8")).hexdigest()
    known = history.find_campaign(db_path, fingerprint)
    campaign = history.record_campaign(db_path, summary, part=summary.part, mould=mould, date=campaign_date,
                                       note=note, cad=str(cad), plan=str(plan) if plan else "",
                                       fingerprint=fingerprint)
    duplicate = known is not None and campaign == known
    if duplicate:
        log.info("campaign %s already in %s: not recorded again", campaign, db_path)
    files["db"] = db_path
    progress(1.0, f"{len(outcomes) - len(summary.errors)}/{len(outcomes)} cavities inspected")
    return BatchResult(out_dir=out_dir, summary=summary, outcomes=outcomes, files=files, campaign=campaign,
                       seconds=time.perf_counter() - t0, output_errors=errors, duplicate=duplicate, align=align)


__all__ = ["BatchResult", "CavityOutcome", "cavity_seed", "check_align", "resolve_scans", "inspect_cavity",
           "run_batch"]
