"""``python run_all.py``: run the section notebooks with papermill, headless, then render the HTML report.

    python run_all.py                         # the quick profile, every notebook, then the report
    python run_all.py --profile smoke         # minutes; for tests
    python run_all.py -p ppo.final_timesteps=200000 --only 01_controllers
    python run_all.py --show-profile paper    # every parameter as name = value
    python run_all.py --force                 # rebuild every artifact this run touches
    python run_all.py --profile paper --plan  # what is cached, what is left and what it will cost

Everything the command line says is validated before any notebook starts: a bad profile, parameter name
or value stops within seconds with a one-line message and exit status 2, and nothing cached is touched.
A failing notebook stops the run (exit 1) with the error and the path of its executed copy; the previous
report and executed notebooks stay as they were.

SIGINT (Ctrl-C), SIGTERM (``kill``, a CI time limit, a scheduler) and SIGHUP (the terminal closed) stop a run
in any phase the same way: the notebook kernels and their pool workers are killed, the run's temporary files
removed, one line says what was kept, and the exit status is 128 + the signal (130, 143, 129).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import sys
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, NoReturn

from . import paths, runenv
from .runenv import RunSettings

if TYPE_CHECKING:
    from . import profiles

# --- stopping a run ----------------------------------------------------------------------------------------
# The handlers go in first thing in main(), before anything that takes time (profiles is imported there,
# not above). The first stop signal is recorded and raised as Interrupted in the main thread, which only
# waits while papermill (and the report) run in threads of their own; every wait loop also looks at the
# record (_check_stop), so a stop cannot be lost where library code swallows the exception (an
# ``except BaseException``, or a finalizer that Python runs in the main thread, where an exception is only
# printed). _stopped() is the one way out after a signal, whatever the phase.

STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")


class Interrupted(KeyboardInterrupt):
    """A stop signal (SIGINT, SIGTERM or SIGHUP) reached the driver."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class _Stop:
    signum: int | None = None  # the first stop signal received
    armed = False  # whether the handler raises (main() is running and its clean-up has not begun)
    previous: dict | None = None  # the handlers ours replaced, while ours are installed
    mask: set | None = None  # the signal mask before ours


_stop = _Stop()


class _RunState:
    """What a stop must know about the run so far."""

    def __init__(self) -> None:
        self.phase = "start-up"
        self.data: Path | None = None  # where the artifacts are kept
        self.report: Path | None = None
        self.litter: list[Path] = []  # the folders that hold the run's temporary files
        self.marker: str | None = None  # NAME=value in the environment of every kernel and worker of the run
        self.threads: list[threading.Thread] = []  # papermill's
        self.fingerprint = None  # a notebook's inputs' digest (hr.report.freshness.Checker.print_of); None: --force
        self.unchanged = False  # every selected notebook was current: nothing built, nothing run


_state = _RunState()


def _on_signal(signum: int, _frame: Any) -> None:
    if _stop.signum is None:
        _stop.signum = signum
        runenv.log_phase(f"signal {signal.Signals(signum).name}")
        if _stop.armed:
            raise Interrupted(signum)
    # a further signal while the run stops changes nothing: the stop is under way and takes a second or two


def _check_stop() -> None:
    """Raise Interrupted if a stop signal came and its exception did not get here."""
    if _stop.signum is not None and _stop.armed:
        raise Interrupted(_stop.signum)


def _install_stop_handlers() -> bool:
    """Handle the stop signals (SIGHUP not where it is ignored: ``nohup``) and unblock them (a launcher's
    blocked mask would keep them pending for ever); False if ours are in place or this is not the main thread."""
    if _stop.previous is not None or threading.current_thread() is not threading.main_thread():
        return False
    previous = {}
    for name in STOP_SIGNALS:
        sig = getattr(signal, name, None)
        if sig is not None and not (name == "SIGHUP" and signal.getsignal(sig) == signal.SIG_IGN):
            previous[sig] = signal.signal(sig, _on_signal)
    if hasattr(signal, "pthread_sigmask"):
        _stop.mask = signal.pthread_sigmask(signal.SIG_UNBLOCK, list(previous))
    _stop.previous, _stop.signum = previous, None
    return True


def _restore_stop_handlers() -> None:
    for sig, old in (_stop.previous or {}).items():
        signal.signal(sig, old if old is not None else signal.SIG_DFL)
    if _stop.mask is not None:
        signal.pthread_sigmask(signal.SIG_SETMASK, _stop.mask)
    _stop.previous = _stop.mask = None


@contextlib.contextmanager
def _deferred():
    """Statements that a stop must not cut in two (a file made and not yet removed): it takes effect after them."""
    armed, _stop.armed = _stop.armed, False
    try:
        yield
    finally:
        _stop.armed = armed
    _check_stop()


def _phase(name: str) -> None:
    _state.phase = name
    runenv.log_phase(name)


def _in_thread(fn: Callable[[], Any]) -> Any:
    """``fn()`` in a thread of its own while this one waits, ready for a stop signal; its result or exception."""
    out: list[Any] = []
    error: list[BaseException] = []

    def target() -> None:
        try:
            out.append(fn())
        except BaseException as e:  # re-raised below, in the main thread
            error.append(e)

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    while worker.is_alive():
        _check_stop()
        worker.join(timeout=0.25)
    _check_stop()
    if error:
        raise error[0]
    return out[0]


def _stopped() -> int:
    """The end of a run that a stop signal reached, in any phase: no kernel starts from now on, the run's
    kernels and their pool workers (and Ray's processes) are killed and waited for, its temporary files are
    removed (what the killed processes were writing too), one line on stderr; returns 128 + the signal."""
    signum = _stop.signum
    assert signum is not None
    _stop.armed = False
    import logging

    logging.disable(logging.CRITICAL)  # papermill and jupyter_client would log the kernel's death: one line is ours
    name = signal.Signals(signum).name
    runenv.log_phase(f"stopping ({name}) in phase: {_state.phase}")
    from . import housekeeping

    deadline = time.monotonic() + 1.2
    try:
        housekeeping.refuse_new_processes()
        if _state.marker:
            housekeeping.stop_descendants(_state.marker)
        executor = sys.modules.get(f"{__package__}.executor")
        if executor is not None:
            # the pools' own workers too, whatever the scan above saw: a worker it missed kept the interpreter's
            # exit waiting for the pool (8-9 s, 4 stops of 28 at a pool's start beside a CPU burner), in
            # concurrent.futures' exit handler, on a trial the stop had left it
            executor.shutdown(kill=True)
        kernel = sys.modules.get(f"{__package__}.kernel")  # imported in papermill's thread, maybe half-way
        if getattr(kernel, "cancel_clients", None) is not None and kernel.cancel_clients():
            # papermill's thread ends now (not at its next look at the dead kernel), after its clean-up; one
            # still importing papermill is not waited for: it can start no kernel any more
            for worker in _state.threads:
                worker.join(timeout=max(0.0, deadline - time.monotonic()))
        if _state.litter:
            housekeeping.clean_own(_state.litter)
            housekeeping.clean(_state.litter)  # what the killed kernel and workers were building
    except OSError:
        pass
    by = "" if signum == signal.SIGINT else f" by {name}"
    if _state.data is None:  # start-up: the arguments, the checks, --plan
        line = f"hr: interrupted{by} before any notebook started; nothing was run or changed"
    elif _state.phase == "report":
        line = (f"hr: interrupted{by} while building the report; every artifact is kept under {_state.data} and the "
                "previous report is unchanged; run the same command again to build it")
    elif _state.phase == "report written":
        line = f"hr: interrupted{by} after the report was written ({_state.report}); nothing is missing"
    else:
        line = (f"hr: interrupted{by}; every artifact finished so far is kept under {_state.data} and the "
                "previous executed notebooks and report are unchanged; run the same command again to resume")
    try:
        print(line, file=sys.stderr, flush=True)
    except (OSError, ValueError):  # the terminal is gone (SIGHUP)
        pass
    runenv.log_phase("stopped")
    return 128 + signum


# --- the command line --------------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (no usage block), exit status 2."""

    def error(self, message: str) -> NoReturn:
        _fail(message)


class _Once(argparse.Action):
    """A flag that takes one non-empty value and may be given once: a second or an empty value is refused
    (argparse would keep the last one silently)."""

    def __call__(self, _parser, namespace, values, option_string=None):
        if getattr(namespace, self.dest) is not None:
            _fail(f"{option_string}: given twice ({getattr(namespace, self.dest)!r}, then {values!r}); give it once")
        if not str(values).strip():
            _fail(f"{option_string}: empty value; {self.help}")
        setattr(namespace, self.dest, values)


class _Each(argparse.Action):
    """A repeatable flag whose values must be non-empty and distinct."""

    def __call__(self, _parser, namespace, values, option_string=None):
        seen = list(getattr(namespace, self.dest) or [])
        if not str(values).strip():
            _fail(f"{option_string}: empty value; {self.help}")
        if values in seen:
            _fail(f"{option_string}: {values!r} given twice")
        setattr(namespace, self.dest, seen + [values])


def _parser() -> argparse.ArgumentParser:
    from . import profiles

    p = _Parser(prog="run_all.py", description=__doc__.split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--profile", default=None, action=_Once,
                   help=f"one of {', '.join(profiles.PROFILE_NAMES)} (default: quick)")
    p.add_argument("-p", "--param", action=_Each, default=[], metavar="NAME=VALUE",
                   help="override one parameter (repeatable); see --show-profile for the names")
    p.add_argument("--only", action=_Each, default=[], metavar="NOTEBOOK",
                   help="run only this notebook (name, stem or number prefix; repeatable)")
    p.add_argument("--force", action="store_true", help="ignore the cache: rebuild every artifact this run needs")
    p.add_argument("--show-profile", metavar="NAME", action=_Once,
                   help=f"print every parameter of a profile ({', '.join(profiles.PROFILE_NAMES)}) and exit")
    p.add_argument("--output-root", metavar="DIR", action=_Once, help="write data/, figures/ and reports/ under DIR")
    p.add_argument("--no-report", action="store_true", help="execute the notebooks but skip the HTML report")
    p.add_argument("--plan", action="store_true",
                   help="print every stage, whether it is cached and its estimated cost; run nothing")
    p.add_argument("--executor", default=None, action=_Once, help="where independent trials run: local (default) or ray")
    p.add_argument("--ray-address", metavar="ADDR", action=_Once,
                   help="with --executor ray: join this cluster (default: a local one)")
    p.add_argument("--cpus", metavar="N", action=_Once,
                   help="with --plan: the wall time on a cluster of N CPUs (a positive integer), with its critical path")
    return p


def _fail(message: str, code: int = 2) -> NoReturn:
    print(f"run_all.py: error: {message}", file=sys.stderr)
    raise SystemExit(code)


def _writable_root(text: str) -> Path:
    """The output root as an absolute path, created if needed, after checking that files can be written
    there (a file, a read-only file system or an impossible path is refused before any work)."""
    import tempfile

    root = Path(text).expanduser().resolve()
    if root.exists() and not root.is_dir():
        _fail(f"--output-root: {root} is a file, not a folder")
    try:
        root.mkdir(parents=True, exist_ok=True)
        with _deferred(), tempfile.NamedTemporaryFile(dir=root, prefix=".hr-write-probe-"):
            pass
    except OSError as e:
        _fail(f"--output-root: cannot write under {root} ({e.strerror or e})")
    return root


def notebooks() -> list[Path]:
    return sorted(p for p in paths.NOTEBOOKS_DIR.glob("[0-9][0-9]_*.ipynb"))


def select_notebooks(only: list[str]) -> list[Path]:
    allnb = notebooks()
    if not only:
        return allnb
    chosen = []
    for name in only:
        hits = [nb for nb in allnb if name in (nb.name, nb.stem) or nb.stem.startswith(name)]
        if len(hits) != 1:
            _fail(f"--only: {name!r} matches {len(hits)} notebooks; allowed: {', '.join(nb.stem for nb in allnb)}")
        chosen.append(hits[0])
    return [nb for nb in allnb if nb in chosen]


def _overrides(params: list[str]) -> dict[str, str]:
    from . import profiles

    pairs = [profiles.parse_assignment(a) for a in params]
    names = [k for k, _ in pairs]
    twice = sorted({k for k in names if names.count(k) > 1})
    if twice:
        raise profiles.ProfileError(f"-p: {twice[0]} given more than once; give each parameter once")
    return dict(pairs)


def _checked(args) -> tuple[profiles.Profile, dict, list[Path]]:
    """Every check of the command line, before any work: (profile, overrides, notebooks); a problem is
    one line and exit status 2."""
    from .. import numerics
    from . import profiles

    try:
        # the report's numerical setting, in force before anything loads torch; kernels and workers inherit it
        numerics.use()
    except numerics.NumericsError as e:
        _fail(str(e))
    try:
        overrides = _overrides(args.param)
        if args.show_profile:
            text = profiles.load(args.show_profile, overrides).describe()
            try:
                print(text)
            except BrokenPipeError:  # `run_all.py --show-profile paper | head`
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise SystemExit(0)
        cfg = profiles.load(args.profile, overrides)
    except profiles.ProfileError as e:
        _fail(str(e))
    try:
        from .executor import check_executor

        check_executor(args.executor)
    except ValueError as e:
        _fail(str(e))
    if args.ray_address and args.executor != "ray":
        _fail("--ray-address: only with --executor ray")
    if args.cpus is not None:
        if not args.plan:
            _fail("--cpus: only with --plan (a run uses every CPU of its cluster)")
        if not (args.cpus.strip().isdigit() and int(args.cpus) > 0):
            _fail(f"--cpus: a positive integer, got {args.cpus!r}")
        args.cpus = int(args.cpus)
    if args.executor == "ray" and args.ray_address and not args.plan:
        from .executor import check_ray_address

        _phase("ray cluster")
        problem = check_ray_address(args.ray_address)  # unreachable, not answering, or no CPU: before any work
        if problem:
            _fail(problem)
    from .costs import COMPUTE_UNIT_VARIABLE, SIMULATOR_STEP_VARIABLE, compute_unit_s, simulator_step_s

    for variable, measure in ((SIMULATOR_STEP_VARIABLE, simulator_step_s), (COMPUTE_UNIT_VARIABLE, compute_unit_s)):
        if runenv.get(variable):
            try:
                measure()  # a bad value stops the run here, not after the first stage's build
            except ValueError as e:
                _fail(str(e))
    if args.force and runenv.flag("HR_CACHE_ONLY"):
        _fail("--force: not with HR_CACHE_ONLY set (cache-only mode never rebuilds or removes an artifact)")
    _phase("reference")
    from . import reference  # outside the try below: its except clause names the module

    try:
        reference.load()  # the paper's numbers: a YAML or schema error stops here, naming file and line
    except reference.ReferenceFileError as e:
        _fail(str(e))
    selected = select_notebooks(args.only)
    if not selected:
        _fail(f"no notebooks found under {paths.NOTEBOOKS_DIR}")
    if args.output_root:
        args.output_root = str(_writable_root(args.output_root))
    elif not args.plan:
        _writable_root(str(paths.REPO_ROOT))
    # --plan's simulator step, measured here, once, after every check and before any worker or kernel starts:
    # measured later, beside two busy workers, it came out about 1.7x slow and --plan priced every
    # simulator-bound stage at 0.5-0.65 of its cost (quick cold run at 277b843)
    _phase("simulator step")
    simulator_step_s()
    _phase("compute unit")  # the same for the rest of each job (hr.report.costs.compute_unit_s), about 0.1 s
    compute_unit_s()
    return cfg, overrides, selected


def main(argv: list[str] | None = None) -> int:
    """The driver; ``argv`` None: ``sys.argv`` (run_all.py), and the stop handlers stay in place until the
    process exits; a list: a call from other code, whose handlers are put back on return."""
    ours = _install_stop_handlers()
    if argv is None and runenv.get("HR_PHASE_LOG"):
        _diagnostics()
    global _state
    _state = _RunState()
    _stop.armed = True
    try:
        _check_stop()  # one that came before the line above
        return _main(argv)
    except BaseException:
        if _stop.signum is None:
            raise
        return _stopped()  # whatever the exception: the stop's own, or one it caused on its way
    finally:
        _stop.armed = False
        if ours and argv is not None:
            _restore_stop_handlers()
            import logging

            logging.disable(logging.NOTSET)  # as before _stopped()


def _diagnostics() -> None:
    """Under the stop tests (``HR_PHASE_LOG`` set): SIGUSR1 writes every thread's stack to stderr (a test whose
    driver did not exit asks for it), and the interpreter's exit is logged after threading's shutdown
    (concurrent.futures joins its pools there) and again as the last exit handler, so a stop that hangs says
    where."""
    import atexit
    import faulthandler

    faulthandler.register(signal.SIGUSR1, all_threads=True)
    atexit.register(runenv.log_phase, "exit: atexit done")  # registered first, runs last
    threading._register_atexit(runenv.log_phase, "exit: threads joined")  # type: ignore[attr-defined]


def _main(argv: list[str] | None) -> int:
    _phase("arguments")
    args = _parser().parse_args(argv)
    args.executor = args.executor or "local"
    _phase("checks")
    cfg, overrides, selected = _checked(args)
    # the run's state, one object; the notebook kernels and their workers are told it for this run only
    run = RunSettings(output_root=Path(args.output_root) if args.output_root else None, executor=args.executor,
                      ray_address=args.ray_address, force_since=time.time() if args.force else None,
                      cache_only=runenv.flag("HR_CACHE_ONLY"), profile=cfg.name)
    if args.plan:
        _phase("plan")
        return _plan(cfg, overrides, run, args.cpus)
    with runenv.exported(MPLBACKEND="Agg", **run.variables()):
        return _run(args, cfg, overrides, selected, run)


def _plan(cfg: profiles.Profile, overrides: dict, run: RunSettings, cpus: int | None = None) -> int:
    from .context import Context
    from .plan import describe, plan

    ctx = Context.create(cfg.name, overrides, run=run)
    print(describe(ctx, plan(ctx), cpus))
    return 0


def _run(args, cfg: profiles.Profile, overrides: dict, selected: list[Path], run: RunSettings) -> int:
    from .context import Context

    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    code = _run_notebooks(cfg, overrides, selected, run)
    if code or args.no_report:
        return code
    reports = paths.reports_dir(cfg.name, run.root)
    if _state.unchanged and (reports / "report.html").exists():
        print(reports / "report.html")  # every notebook as it was: so is the report built from them
        return 0
    _phase("report")
    executed = [reports / nb.name for nb in notebooks() if (reports / nb.name).exists()]

    def build() -> Path:
        from .page import build_html

        return build_html(Context.create(cfg.name, overrides, run=run), executed, reports / "report.html", overrides,
                          started)

    _state.report = _in_thread(build)  # a thread: nbconvert's code must not be where a stop signal lands
    _phase("report written")
    print(_state.report)
    return 0


def _run_notebooks(cfg: profiles.Profile, overrides: dict, selected: list[Path], run: RunSettings) -> int:
    """Execute the notebooks in order, progress in this terminal; a stop signal ends the run in main()
    (_stopped). What dead runs left (processes and files) is removed first, what this run made at the end."""
    from . import housekeeping

    housekeeping.allow_new_processes()
    _phase("housekeeping")
    reports = paths.reports_dir(cfg.name, run.root)
    reports.mkdir(parents=True, exist_ok=True)
    litter = [reports, paths.data_dir(cfg.name, run.root), paths.figures_dir(cfg.name, run.root), housekeeping.kernels_dir()]
    progress_file = reports / f".progress-{os.getpid()}.jsonl"  # one per run: runs at once do not mix
    _state.litter, _state.data = litter, paths.data_dir(cfg.name, run.root)
    _state.marker = f"HR_PROGRESS_FILE={progress_file}"  # every kernel and worker of this run has it
    orphans = housekeeping.stop_orphans()
    if orphans:
        print(f"hr: stopped {sum(map(len, orphans.values()))} process(es) still running for run(s) whose driver is gone "
              f"(driver pid {', '.join(map(str, sorted(orphans)))})", file=sys.stderr, flush=True)
    cleaned = housekeeping.clean(litter)
    if cleaned:
        print(f"hr: removed {len(cleaned)} temporary file(s) or folder(s) left by runs that no longer exist "
              f"(e.g. {cleaned[0].name})", file=sys.stderr, flush=True)
    print(f"hr: profile {cfg.name}, {len(selected)} notebook(s), outputs under {run.root}", flush=True)
    t_all = time.perf_counter()
    offset = 0  # one progress file for the whole run: each notebook's lines are shown once
    from . import costs as run_costs

    costs: list[dict] = []  # the stages' cost lines (hr.report.costs), collected from the progress file
    timed: list[dict] = []
    from . import freshness

    # a rerun that changes nothing does nothing: a notebook whose inputs are unchanged keeps its executed copy
    # (hr.report.freshness); --force runs every one
    checker = None if run.force_since is not None else freshness.Checker(
        cfg.name, overrides, paths.data_dir(cfg.name, run.root), paths.tables_dir(cfg.name, run.root), reports,
        AFTER_ALL_BEFORE)
    _state.fingerprint = checker.print_of if checker else None
    wanted = selected
    if checker is not None and not (stale := checker.stale(selected)):
        _state.unchanged = True
        print(f"hr: nothing changed since the last run: {len(selected)} executed notebook(s) kept, nothing built",
              flush=True)
        housekeeping.clean_own(litter)
        return 0
    if checker is not None and len(stale) < len(selected):
        print(f"hr: {len(selected) - len(stale)} notebook(s) unchanged since the last run, kept: "
              f"{', '.join(nb.stem for nb in selected if nb not in stale)}", flush=True)
        selected = stale
    try:
        progress_file.write_text("")
        with runenv.exported(HR_PROGRESS_FILE=str(progress_file)):
            built = not run.cache_only  # local pool or Ray cluster: every stage side by side first
            if built:
                offset = _build_phase(cfg, overrides, selected, run, progress_file, offset, costs)
                if checker is not None and len(selected) < len(wanted):  # a rebuilt artifact: every one is stale
                    selected = checker.stale(wanted)
            # with every stage built, two notebooks at a time (one core each: they load and plot); else one, so that
            # two notebooks never build the same artifact side by side
            from .executor import worker_count

            slots = min(2, worker_count(cfg.run.workers)) if built else 1
            previous = run_costs.notebook_seconds(paths.tables_dir(cfg.name, run.root))
            offset = _execute_all(selected, reports, cfg.name, overrides, progress_file, offset, costs, timed, slots,
                                  previous)
    finally:
        housekeeping.clean_own(litter)  # after a stop signal, _stopped() kills the kernel first and cleans again
    _phase("costs")

    written = run_costs.write(paths.tables_dir(cfg.name, run.root), paths.figures_dir(cfg.name, run.root),
                              run_costs.table(costs, timed))
    print(f"hr: notebooks done in {time.perf_counter() - t_all:.0f} s; where the time went: {written}", flush=True)
    return 0


def _build_phase(cfg: profiles.Profile, overrides: dict, selected: list[Path], run: RunSettings, progress_file: Path,
                 offset: int, costs: list) -> int:
    """Build every artifact the selected notebooks need before the first one starts, every stage side by side
    on the run's workers (:func:`hr.report.pipeline.build_all`); the notebooks then load them. In a thread of its
    own (the main thread waits, ready for a stop signal); a failed job ends the run here with its error."""
    t0 = time.perf_counter()
    sections = {nb.stem for nb in selected}
    error: list[BaseException] = []

    def target() -> None:
        try:
            from . import pipeline
            from .context import Context

            names = [s.name for s in pipeline.STAGES if s.section in sections]
            if names:
                pipeline.build_all(Context.create(cfg.name, overrides, run=run), names)
        except BaseException as e:  # reported below, in the main thread
            error.append(e)

    print("hr: [build] every stage the notebooks need, side by side", flush=True)
    _phase("build phase")
    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    offset = _show_progress(worker, progress_file, offset, costs)
    _check_stop()
    if error:
        from .executor import TrialFailed, log_failure, run_failure_log

        e = error[0]
        if isinstance(e, TrialFailed):  # names the trial, the cause and the log that holds its traceback
            first = str(e).splitlines()[0]
        else:  # not a trial's: the traceback to the run's log, the line names it
            import traceback

            first = (f"{type(e).__name__}: {e}".splitlines() or [type(e).__name__])[0]
            where = log_failure(run_failure_log(cfg.name, run.root), "build phase", first,
                                "".join(traceback.format_exception(e)))
            first = f"{first}; {where}"
        print(f"hr: [build] FAILED after {time.perf_counter() - t0:.0f} s: {first}", file=sys.stderr)
        print("hr: every artifact finished so far is kept; run the same command again to resume", file=sys.stderr)
        raise SystemExit(1)
    print(f"hr: [build] done in {time.perf_counter() - t0:.0f} s", flush=True)
    return offset


# notebooks that read what the notebooks before them write (the scorecard: every section's measured tables,
# hr.report.scorecard.PRODUCED_BY), so they start only once all before them are done
AFTER_ALL_BEFORE = ("07_scorecard",)


class _Notebook:
    """A notebook being executed by papermill in a thread of its own."""

    def __init__(self, nb: Path, reports: Path, profile: str, overrides: dict):
        self.nb, self.reports = nb, reports
        self.running = reports / f".running-{os.getpid()}-{nb.stem}"  # executed copies move into place on success
        self.running.mkdir(exist_ok=True)
        self.tmp_out = self.running / nb.name
        self.error: list[BaseException] = []
        self.t0 = time.perf_counter()
        from . import freshness

        self.print_ = _state.fingerprint(nb) if _state.fingerprint else None  # its inputs as it starts
        freshness.forget(reports / nb.name)
        print(f"hr: [{nb.stem}] running", flush=True)
        _phase(f"notebook {nb.stem}")
        self.thread = threading.Thread(target=self._target, args=(profile, overrides), daemon=True)
        _state.threads.append(self.thread)
        self.thread.start()

    def _target(self, profile: str, overrides: dict) -> None:
        try:
            import papermill  # here: the main thread runs none of papermill's or jupyter_client's code

            papermill.execute_notebook(
                str(self.nb), str(self.tmp_out), parameters={"profile": profile, "overrides": overrides},
                kernel_name="python3", kernel_manager_class="hr.report.kernel.CurrentEnvKernelManager",
                cwd=str(paths.NOTEBOOKS_DIR), progress_bar=False, log_output=False,
            )
        except BaseException as e:  # reported in the main thread
            self.error.append(e)
        finally:
            if _stop.signum is not None:  # stopped: what papermill saved on its way out goes too
                shutil.rmtree(self.running, ignore_errors=True)

    def wait(self) -> None:
        while self.thread.is_alive():
            _check_stop()
            self.thread.join(timeout=0.25)

    def finish(self) -> float:
        """The executed copy moved into place (seconds it took), or the failure reported (SystemExit(1))."""
        _check_stop()  # a stopped run is not a failed notebook
        nb, reports = self.nb, self.reports
        if self.error:
            failed = reports / f"failed-{nb.name}"
            if self.tmp_out.exists():
                shutil.move(str(self.tmp_out), failed)
            shutil.rmtree(self.running, ignore_errors=True)
            e = self.error[0]
            summary = f"{getattr(e, 'ename', type(e).__name__)}: {getattr(e, 'evalue', str(e))}".strip()
            print(f"hr: [{nb.stem}] FAILED after {time.perf_counter() - self.t0:.0f} s: {summary.splitlines()[0]}",
                  file=sys.stderr)
            print(f"hr: executed copy with the traceback: {failed}", file=sys.stderr)
            raise SystemExit(1)
        os.replace(self.tmp_out, reports / nb.name)
        if self.print_:
            from . import freshness

            freshness.record(reports / nb.name, self.print_)
        shutil.rmtree(self.running, ignore_errors=True)
        (reports / f"failed-{nb.name}").unlink(missing_ok=True)  # an earlier failure of this notebook is outdated
        seconds = time.perf_counter() - self.t0
        print(f"hr: [{nb.stem}] done in {seconds:.0f} s -> {reports / nb.name}", flush=True)
        return seconds


def _execute_all(selected: list[Path], reports: Path, profile: str, overrides: dict, progress_file: Path, offset: int,
                 costs: list, timed: list, slots: int = 2, previous: dict[str, float] | None = None) -> int:
    """Execute the notebooks, ``slots`` at a time (each in its own kernel; their stages are built already, so a
    notebook mostly starts its kernel, loads and plots: one core each), with two or more the longest first by
    ``previous`` (the seconds each took in the last run, :func:`hr.report.costs.notebook_seconds`; section order
    where none is known or one runs at a time), those of :data:`AFTER_ALL_BEFORE` once every notebook before
    them in section order is done (the ones after them start meanwhile). A failure ends the run once the
    notebooks under way are done (their executed copies are kept); returns the progress file's offset."""
    # one at a time the order changes nothing but which section runs (and fails) first: section order then
    todo, running, finished = (longest_first(selected, previous or {}) if slots > 1 else list(selected)), [], set()
    while todo or running:
        while len(running) < slots and (i := _next_startable(todo, selected, finished)) is not None:
            running.append(_Notebook(todo.pop(i), reports, profile, overrides))
        offset = _show_progress([r.thread for r in running], progress_file, offset, costs)
        done = [r for r in running if not r.thread.is_alive()]
        running = [r for r in running if r not in done]
        if any(r.error for r in done):  # the run ends: the notebooks under way finish first, then every failure
            for r in running:
                r.wait()
            done += running
            for r in done:
                if not r.error:
                    timed.append({"section": r.nb.stem, "wall_s": r.finish()})
            failures = [r for r in done if r.error]
            for r in failures[1:]:
                with contextlib.suppress(SystemExit):
                    r.finish()  # its line and executed copy too
            failures[0].finish()  # raises SystemExit(1)
        for r in done:
            timed.append({"section": r.nb.stem, "wall_s": r.finish()})
            finished.add(r.nb)
    return offset


def longest_first(selected: list[Path], previous: dict[str, float]) -> list[Path]:
    """``selected`` with the notebooks that took longest last time first, so that the two kernels finish together
    sooner (cached quick reruns, alternating with section order on one machine: 46.3 and 48.4 s against 48.1 and
    51.9 s); unknown ones keep their place in front, in section order (a notebook not timed yet may be long)."""
    if not previous:
        return list(selected)
    return sorted(selected, key=lambda nb: (nb.stem in previous, -previous.get(nb.stem, 0.0)))


def _next_startable(todo: list[Path], selected: list[Path], finished: set[Path]) -> int | None:
    """The index in ``todo`` of the first notebook that may start now: any, but one of :data:`AFTER_ALL_BEFORE`
    only once every notebook before it in ``selected`` is done (a later one need not wait behind it)."""
    for i, nb in enumerate(todo):
        if nb.stem not in AFTER_ALL_BEFORE or all(b in finished for b in selected[:selected.index(nb)]):
            return i
    return None


def _show_progress(workers: threading.Thread | list[threading.Thread], progress_file: Path, offset: int = 0,
                   costs: list | None = None) -> int:
    """Show the progress lines the notebook's stages append after ``offset``: bars on a terminal, sparse lines
    in a log; stages' cost lines go to ``costs``; returns the offset read up to."""
    from tqdm import tqdm

    workers = [workers] if isinstance(workers, threading.Thread) else list(workers)  # returns when one is done
    tty = sys.stderr.isatty()
    bars: dict[str, tqdm] = {}
    last_quarter: dict[str, int] = {}
    while True:
        _check_stop()  # every half second: a stop whose exception was swallowed still ends the run
        alive = all(w.is_alive() for w in workers)
        with open(progress_file) as fh:
            fh.seek(offset)
            chunk = fh.read()
        cut = chunk.rfind("\n") + 1
        offset += cut
        for line in chunk[:cut].splitlines():
            try:
                ev = json.loads(line)
            except ValueError:
                continue
            if "cost" in ev:
                if costs is not None:
                    costs.append(ev["cost"])
                continue
            if "notice" in ev:
                print(f"hr:   {ev['notice']}", file=sys.stderr, flush=True)
                continue
            stage, done, total = ev["stage"], ev["done"], max(ev["total"], 1)
            if stage not in last_quarter and stage not in bars:
                runenv.log_phase(f"stage {stage}")
            if tty:
                bar = bars.get(stage)
                if bar is None:
                    bar = bars[stage] = tqdm(total=total, desc=stage, file=sys.stderr, mininterval=1.0)
                bar.n = done
                bar.refresh()
                if done >= total:
                    bar.close()
            else:
                quarter = 4 * done // total
                if quarter != last_quarter.get(stage):
                    last_quarter[stage] = quarter
                    print(f"hr:   {stage}: {done}/{total}", file=sys.stderr, flush=True)
        if not alive:
            break
        if len(workers) == 1:
            workers[0].join(timeout=0.5)
        else:
            time.sleep(0.1)
    for bar in bars.values():
        bar.close()
    return offset
