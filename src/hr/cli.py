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
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import threading
import time
from pathlib import Path
from typing import NoReturn

from . import paths, profiles, runenv
from .runenv import RunSettings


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
        with tempfile.NamedTemporaryFile(dir=root, prefix=".hr-write-probe-"):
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
    pairs = [profiles.parse_assignment(a) for a in params]
    names = [k for k, _ in pairs]
    twice = sorted({k for k in names if names.count(k) > 1})
    if twice:
        raise profiles.ProfileError(f"-p: {twice[0]} given more than once; give each parameter once")
    return dict(pairs)


def _checked(args) -> tuple[profiles.Profile, dict, list[Path]]:
    """Every check of the command line, before any work: (profile, overrides, notebooks); a problem is
    one line and exit status 2."""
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
    if args.force and runenv.flag("HR_CACHE_ONLY"):
        _fail("--force: not with HR_CACHE_ONLY set (cache-only mode never rebuilds or removes an artifact)")
    try:
        from . import reference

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
    return cfg, overrides, selected


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    args.executor = args.executor or "local"
    cfg, overrides, selected = _checked(args)
    # the run's state, one object; the notebook kernels and their workers are told it for this run only
    run = RunSettings(output_root=Path(args.output_root) if args.output_root else None, executor=args.executor,
                      ray_address=args.ray_address, force_since=time.time() if args.force else None,
                      cache_only=runenv.flag("HR_CACHE_ONLY"), profile=cfg.name)
    if args.plan:
        return _plan(cfg, overrides, run)
    with runenv.exported(MPLBACKEND="Agg", **run.variables()):
        return _run(args, cfg, overrides, selected, run)


def _plan(cfg: profiles.Profile, overrides: dict, run: RunSettings) -> int:
    from .context import Context
    from .plan import describe, plan

    ctx = Context.create(cfg.name, overrides, run=run)
    print(describe(ctx, plan(ctx)))
    return 0


def _run(args, cfg: profiles.Profile, overrides: dict, selected: list[Path], run: RunSettings) -> int:
    from .context import Context

    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    code = _run_notebooks(cfg, overrides, selected, run)
    if code or args.no_report:
        return code
    from .report import build_html

    reports = paths.reports_dir(cfg.name, run.root)
    executed = [reports / nb.name for nb in notebooks() if (reports / nb.name).exists()]
    print(build_html(Context.create(cfg.name, overrides, run=run), executed, reports / "report.html", overrides, started))
    return 0


def _run_notebooks(cfg: profiles.Profile, overrides: dict, selected: list[Path], run: RunSettings) -> int:
    """Execute the notebooks in order, progress in this terminal; Ctrl-C stops with one line (130).
    What dead runs left is removed first, what this run made at the end."""
    from . import housekeeping

    reports = paths.reports_dir(cfg.name, run.root)
    reports.mkdir(parents=True, exist_ok=True)
    litter = [reports, paths.data_dir(cfg.name, run.root), paths.figures_dir(cfg.name, run.root), housekeeping.kernels_dir()]
    cleaned = housekeeping.clean(litter)
    if cleaned:
        print(f"hr: removed {len(cleaned)} temporary file(s) or folder(s) left by runs that no longer exist "
              f"(e.g. {cleaned[0].name})", file=sys.stderr, flush=True)
    progress_file = reports / f".progress-{os.getpid()}.jsonl"  # one per run: runs at once do not mix
    progress_file.write_text("")
    print(f"hr: profile {cfg.name}, {len(selected)} notebook(s), outputs under {run.root}", flush=True)
    t_all = time.perf_counter()
    offset = 0  # one progress file for the whole run: each notebook's lines are shown once
    costs: list[dict] = []  # the stages' cost lines (hr.costs), collected from the progress file
    timed: list[dict] = []
    try:
        with runenv.exported(HR_PROGRESS_FILE=str(progress_file)):
            for nb in selected:
                t0 = time.perf_counter()
                offset = _execute(nb, reports, cfg.name, overrides, progress_file, offset, costs)
                timed.append({"section": nb.stem, "wall_s": time.perf_counter() - t0})
    except KeyboardInterrupt:
        housekeeping.stop_children()
        print(f"hr: interrupted; every artifact finished so far is kept under {paths.data_dir(cfg.name, run.root)} and the "
              "previous executed notebooks and report are unchanged; run the same command again to resume",
              file=sys.stderr, flush=True)
        return 130
    finally:
        housekeeping.clean_own(litter)
    from . import costs as run_costs

    written = run_costs.write(paths.tables_dir(cfg.name, run.root), paths.figures_dir(cfg.name, run.root),
                              run_costs.table(costs, timed))
    print(f"hr: notebooks done in {time.perf_counter() - t_all:.0f} s; where the time went: {written}", flush=True)
    return 0


def _execute(nb: Path, reports: Path, profile: str, overrides: dict, progress_file: Path, offset: int = 0,
             costs: list | None = None) -> int:
    import papermill

    running = reports / f".running-{os.getpid()}"  # executed copies move into place only on success
    running.mkdir(exist_ok=True)
    tmp_out = running / nb.name
    print(f"hr: [{nb.stem}] running", flush=True)
    t0 = time.perf_counter()
    error: list[BaseException] = []

    def target():
        try:
            papermill.execute_notebook(
                str(nb), str(tmp_out), parameters={"profile": profile, "overrides": overrides},
                kernel_name="python3", kernel_manager_class="hr.kernel.CurrentEnvKernelManager",
                cwd=str(paths.NOTEBOOKS_DIR), progress_bar=False, log_output=False,
            )
        except BaseException as e:  # reported below, in the main thread
            error.append(e)

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    offset = _show_progress(worker, progress_file, offset, costs)
    if error:
        failed = reports / f"failed-{nb.name}"
        if tmp_out.exists():
            shutil.move(str(tmp_out), failed)
        shutil.rmtree(running, ignore_errors=True)
        e = error[0]
        summary = f"{getattr(e, 'ename', type(e).__name__)}: {getattr(e, 'evalue', str(e))}".strip()
        print(f"hr: [{nb.stem}] FAILED after {time.perf_counter() - t0:.0f} s: {summary.splitlines()[0]}",
              file=sys.stderr)
        print(f"hr: executed copy with the traceback: {failed}", file=sys.stderr)
        raise SystemExit(1)
    os.replace(tmp_out, reports / nb.name)
    shutil.rmtree(running, ignore_errors=True)
    (reports / f"failed-{nb.name}").unlink(missing_ok=True)  # an earlier failure of this notebook is outdated
    print(f"hr: [{nb.stem}] done in {time.perf_counter() - t0:.0f} s -> {reports / nb.name}", flush=True)
    return offset


def _show_progress(worker: threading.Thread, progress_file: Path, offset: int = 0, costs: list | None = None) -> int:
    """Show the progress lines the notebook's stages append after ``offset``: bars on a terminal, sparse lines
    in a log; stages' cost lines go to ``costs``; returns the offset read up to."""
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    bars: dict[str, tqdm] = {}
    last_quarter: dict[str, int] = {}
    while True:
        alive = worker.is_alive()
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
        worker.join(timeout=0.5)
    for bar in bars.values():
        bar.close()
    return offset
