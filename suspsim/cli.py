"""The `suspsim` command line: parsing and printing only (logic lives in campaign/runner).

Importing this module imports typer and the standard library only: each command imports
what it needs (the configuration, the campaign, numba, xarray) when it runs, so that
`--version`, `--help`, `config` and the shell's completion answer in a fraction of a
second (tests/test_cli_startup.py checks which modules they load).
"""

from __future__ import annotations

import enum
import os
import shlex
import shutil
import signal
import sys
import textwrap
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from .provenance import version_text

app = typer.Typer(add_completion=True, no_args_is_help=True, rich_markup_mode="markdown",
                  context_settings={"help_option_names": ["-h", "--help"]},
                  help="suspsim: rheology of dense suspensions by DEM(-PFV).")

EXIT_INTERRUPTED = 75  # EX_TEMPFAIL: stopped on request with a checkpoint, run again
_MAIN = False  # true when this module is the program (main()), not called in-process
# the job-array index variables, in the order they are looked at, with the index of the
# campaign's first task (docs/batch.md): SLURM and PBS arrays take the ranges they are
# given (ask for 0-(N-1)); SGE and LSF arrays start at 1, so index 1 is task 0
ARRAY_TASK_VARIABLES = {"SLURM_ARRAY_TASK_ID": 0, "PBS_ARRAYID": 0, "PBS_ARRAY_INDEX": 0,
                        "SGE_TASK_ID": 1, "LSB_JOBINDEX": 1}
# values that mean "this job is not an array job": SGE sets SGE_TASK_ID=undefined, LSF sets
# LSB_JOBINDEX=0 in every job that is not part of an array
NOT_AN_ARRAY = {"SGE_TASK_ID": ("undefined",), "LSB_JOBINDEX": ("0",)}


def array_task(environ) -> tuple[int, str] | None:
    """(task, variable) from the first job-array variable set in `environ`, or None when
    none is (or it says the job is not an array job); ValueError naming the variable for
    a value that is not a non-negative integer or an index below the scheduler's first."""
    for var, first in ARRAY_TASK_VARIABLES.items():
        if var not in environ:
            continue
        value = environ[var].strip()
        if value in NOT_AN_ARRAY.get(var, ()):
            return None
        if not (value.isascii() and value.isdigit()):
            raise ValueError(f"${var} = {environ[var]!r} is not a job-array index (a whole "
                             f"number >= {first}); unset it, or give --task N")
        if int(value) < first:
            raise ValueError(f"${var} = {value}: {var.split('_')[0]} array indices start at "
                             f"{first} (index {first} is task 0); unset it, or give --task N")
        return int(value) - first, var
    return None

CampaignArg = Annotated[Path, typer.Argument(help="campaign TOML file")]
OutOpt = Annotated[
    Path | None, typer.Option("--out", help="output folder (default results/CAMPAIGN/)")
]

FitUnsteadyOpt = Annotated[
    bool, typer.Option("--fit-unsteady", help="fit Boyer's law to the runs without a steady "
                       "state (status unsteady) too; by default they are left out")
]
BulkOpt = Annotated[
    bool, typer.Option("--bulk", help="compare with Boyer's law and fit it at the bulk "
                       "values (I_v_bulk from the central shear rate, phi_bulk) instead of "
                       "the nominal ones (I_v_measured, phi)")
]


class Executor(enum.StrEnum):
    """Where the runs of `suspsim run` go (shown as choices in the help)."""

    local = "local"
    dask = "dask"


def _print_version(value: bool) -> None:
    if value:
        typer.echo(version_text())
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_print_version, is_eager=True,
                           help="print the version (and git commit) and exit")
    ] = False,
) -> None:
    """suspsim: rheology of dense suspensions by DEM(-PFV)."""


def _load(path: Path, expand: bool = True):
    from .campaign_file import load_campaign
    from .config import ConfigError

    try:
        return load_campaign(path, expand=expand)
    except ConfigError as exc:
        _log(f"error: {exc}")
        raise typer.Exit(2) from None


def _log(msg: str) -> None:
    from .progress import terminal_safe

    typer.echo(terminal_safe(msg), err=True)


def _fmt(pair) -> str:
    from .uncertainty import pm

    return pm(*pair)


def terminal_width() -> int:
    """Columns of the terminal (COLUMNS, else the terminal's own; 100 when neither)."""
    return shutil.get_terminal_size((100, 24)).columns


def _table(rows: list[list[str]], width: int | None = None,
           optional: tuple[str, ...] = ()) -> str:
    """Plain text of a table (first row: the header) that fits `width` columns (default
    the terminal's): rich wraps cells at spaces only (a column is never narrower than its
    longest word, so no number or run id is split; a value ± error goes onto two lines
    when its column must narrow). When even that is too wide, the `optional` columns are
    left out, last first, and a line says which."""
    import io as _io

    from rich.console import Console
    from rich.table import Table

    from .progress import terminal_safe

    rows = [[terminal_safe(c, newlines=False) for c in r] for r in rows]
    width = width or terminal_width()
    header, body = rows[0], rows[1:]
    keep = list(range(len(header)))

    def longest_word(k: int) -> int:  # the header whole: a name is not wrapped
        return max(len(header[k]), *(len(w) for r in body for w in (r[k].split() or [""])))

    def needed() -> int:
        return sum(longest_word(k) + 1 for k in keep)  # each with its padding

    dropped = []
    for name in reversed(optional):
        if needed() <= width:
            break
        if name in header and header.index(name) in keep:
            keep.remove(header.index(name))
            dropped.append(name)
    # each column its longest word, then the room left to the columns that want more, in
    # order, up to their longest cell (rich's own shrinking may cut a word)
    widths = {k: longest_word(k) for k in keep}
    room = width - needed()
    for k in keep:
        more = min(max(len(r[k]) for r in rows) - widths[k], max(room, 0))
        widths[k] += more
        room -= more
    table = Table(box=None, pad_edge=False, show_edge=False, header_style="",
                  padding=(0, 1, 0, 0), collapse_padding=True)
    for k in keep:
        table.add_column(header[k], width=widths[k], overflow="fold")
    for row in body:
        table.add_row(*(row[k] for k in keep))
    out = _io.StringIO()
    Console(file=out, width=width, no_color=True, highlight=False, markup=False, emoji=False,
            color_system=None, soft_wrap=False).print(table)
    text = "\n".join(line.rstrip() for line in out.getvalue().splitlines())
    if dropped:
        note = (f"({', '.join(reversed(dropped))} left out to fit {width} columns: a wider "
                "terminal shows them; the datasets hold every value)")
        text += "\n" + "\n".join(textwrap.wrap(note, width))
    return text


def _lines(rows: list[list[str]]) -> str:
    """A table as one aligned line per row, never wrapped (`list`: a run per line, to
    grep; its last column, the detail, runs on past the terminal's width)."""
    from .progress import terminal_safe

    rows = [[terminal_safe(c, newlines=False) for c in r] for r in rows]
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]))]
    return "\n".join(" ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)


def _client_command_line(paths: dict) -> str:
    """This command line with the given path arguments (as typed -> absolute) replaced, for
    the runs a Dask worker computes elsewhere."""
    typed = {str(k): str(v) for k, v in paths.items() if k is not None}
    args = []
    for arg in sys.argv[1:]:
        key, eq, value = arg.partition("=")
        if eq and key.startswith("--") and value in typed:
            args.append(f"{key}={typed[value]}")
        else:
            args.append(typed.get(arg, arg))
    return shlex.join([Path(sys.argv[0]).name if sys.argv else "suspsim", *args])


def _label_cells(entry, columns) -> list[str]:
    return [str(entry.labels.get(c, "")) for c in columns]


@app.command()
def run(
    campaign_file: CampaignArg,
    out: OutOpt = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="processes")] = 1,
    threads: Annotated[
        int, typer.Option("--threads", min=1,
                          help="numba threads per run (per worker); results are bit-identical "
                          "for a given thread count, not across thread counts")
    ] = 1,
    task: Annotated[
        int | None,
        typer.Option("--task", help="run only this task index (job arrays); default: "
                     "$SLURM_ARRAY_TASK_ID or $PBS_ARRAYID / $PBS_ARRAY_INDEX (as given), "
                     "$SGE_TASK_ID or $LSB_JOBINDEX (minus 1: their arrays start at 1) when "
                     "set (docs/batch.md)"),
    ] = None,
    executor: Annotated[
        Executor, typer.Option("--executor", help="local (serial or --workers) or a Dask "
                               "cluster (--scheduler)")
    ] = Executor.local,
    scheduler: Annotated[
        str | None, typer.Option("--scheduler", help="Dask scheduler address")
    ] = None,
    checkpoint_every: Annotated[
        float, typer.Option("--checkpoint-every", min=1.0,
                            help="seconds of wall time between checkpoints of a run")
    ] = 300.0,
    log_every: Annotated[
        float, typer.Option("--log-every", min=0.0,
                            help="when stderr is not a terminal (batch logs): seconds between "
                            "the progress lines of the running runs; 0 for none")
    ] = 60.0,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="no progress and no informational "
                           "messages: only warnings, errors and the final summary")
    ] = False,
    extend_to: Annotated[
        float | None,
        typer.Option("--extend-to", help="shear the runs (all, or --task's) to this strain "
                     "where the campaign asks for less, e.g. one that ended unsteady: a "
                     "finished run continues from its final state, and the campaign as "
                     "written then counts its longer dataset as finished (0 < strain ≤ "
                     "1000, as loading.strain)"),
    ] = None,
) -> None:
    """Run every run of the campaign that has no finished result yet.

    A run checkpoints every --checkpoint-every seconds and on SIGTERM, SIGINT, SIGHUP or
    SIGUSR1 (then the command exits with code 75); the same command resumes it. On SLURM,
    --signal=B:USR1@120 with `exec suspsim run ...` in the batch script (or
    --signal=USR1@120 with `srun suspsim run ...`) asks for a checkpoint two minutes before
    the time limit. A failed run does not stop
    the others; the command then exits with code 1. Each run uses --threads numba threads
    (pair loops split in fixed chunks, one per thread); a warning is printed when threads x
    workers exceeds the cores.

    Progress goes to stderr: on a terminal, a campaign bar (runs done / running / failed,
    time left) and a line per running run; otherwise (a batch log) a line per running run
    every --log-every seconds with its strain, steps/s and time left."""
    from .numba_env import numba_threads_problem

    problem = numba_threads_problem()  # before numba is imported: nothing has started
    if problem:
        _log(f"error: {problem}")
        raise typer.Exit(2)
    if extend_to is not None and not 0.0 < extend_to <= 1000.0:
        _log(f"error: --extend-to {extend_to:g}: a strain must be in (0, 1000], as "
             "loading.strain")
        raise typer.Exit(2)
    from . import campaign as camp
    from .progress import CampaignProgress
    from .runner import StopFlag, stop_on_signals

    display = CampaignProgress(stream=sys.stderr, log_every=log_every, quiet=quiet)
    log = display.log
    if task is None:
        try:
            found = array_task(os.environ)
        except ValueError as exc:
            _log(f"error: {exc}")
            raise typer.Exit(2) from None
        if found is not None:
            task, var = found
            shift = f" = {os.environ[var].strip()} - {ARRAY_TASK_VARIABLES[var]}" if (
                ARRAY_TASK_VARIABLES[var]) else ""
            log(f"task {task} from ${var}{shift}")
    # one task: its run alone is built (`validate` checks them all)
    campaign = _load(campaign_file, expand=task is None)
    out_dir = out or camp.default_out_dir(campaign)
    command_line = None
    if executor == Executor.dask:  # the workers run elsewhere: paths as this client sees them
        out_dir = out_dir.absolute()
        command_line = _client_command_line({campaign_file: campaign_file.absolute(),
                                             out: out_dir})
    done_rows = []
    stop = StopFlag()
    try:
        # the stop signals are caught from here to the process's end: one between two
        # runs stops the campaign, one after a run's checkpoint is a no-op
        with stop_on_signals(stop, restore=not _MAIN):
            outcomes = camp.run_campaign(
                campaign, out_dir, task=task, workers=workers, executor=executor.value,
                scheduler=scheduler, checkpoint_every=checkpoint_every, log=log,
                threads=threads, on_outcome=lambda e, o: done_rows.append((e, o))
                if o.status in camp.FINISHED else None, progress=display,
                command_line=command_line, stop=stop, extend_to=extend_to,
            )
    except camp.InfeasibleRuns as exc:
        _log(f"error: {campaign_file}: {exc}")
        raise typer.Exit(2) from None
    except (IndexError, ValueError) as exc:
        _log(f"error: {exc}")
        raise typer.Exit(2) from None
    if done_rows:
        cols = camp.label_columns([e for e, _ in done_rows])
        rows = [["task", "run_id", *cols, "mu", "phi", "I", "I_v", "T_y [Pa]", "status"]]
        for e, o in sorted(done_rows, key=lambda r: r[0].task):
            st = o.steady
            rows.append([str(e.task), e.run_id, *_label_cells(e, cols), _fmt(st["mu"]),
                         _fmt(st["phi"]), _fmt(st["I"]), _fmt(st["I_v"]), _fmt(st["T_y"]),
                         o.status])
        typer.echo(_table(rows, optional=("I", "T_y [Pa]")))
        unsteady = [(e, o) for e, o in done_rows if o.status == "unsteady"]
        for e, o in unsteady:
            _log(f"warning: task {e.task} ({e.run_id}) has no steady state: {o.message}")
    typer.echo(f"results in {out_dir}/runs/")
    held = [o for o in outcomes if o.status == "skipped" and o.message.startswith("held")]
    if held:
        typer.echo(f"note: {len(held)} run(s) held by other live processes, skipped: tasks "
                   + ", ".join(str(o.task) for o in held) + " (`suspsim list` shows them)",
                   err=True)
    if any(o.status == "interrupted" for o in outcomes):
        typer.echo("interrupted: checkpoints written; run the same command to resume", err=True)
        raise typer.Exit(EXIT_INTERRUPTED)
    failed = [o for o in outcomes if o.status == "failed"]
    if failed:
        lost = [str(o.task) for o in failed if not o.recorded]
        if not lost:
            where = "their datasets say why"
        elif len(lost) == len(failed):
            where = "no dataset could be written: see the messages above"
        else:
            where = (f"no dataset for task{'s' * (len(lost) > 1)} {', '.join(lost)}: see the "
                     "messages above; the others' datasets say why")
        typer.echo(f"error: {len(failed)} run(s) failed: tasks "
                   + ", ".join(str(o.task) for o in failed)
                   + f" ({where}; retry one with --task)", err=True)
        raise typer.Exit(1)


@app.command()
def validate(campaign_file: CampaignArg) -> None:
    """Check the campaign file and print the expanded runs; run nothing."""
    from . import campaign as camp
    from .campaign_file import expansion_error

    campaign = _load(campaign_file, expand=False)
    _threads_note()
    # every run is built, resolved and its cell checked, one at a time: only its printed
    # row is kept (a sweep of 100 000 runs is checked in bounded memory)
    found, problems, warnings, cells = [], [], [], {}
    try:
        for task, p in enumerate(campaign.iter_expand()):
            e = camp.RunEntry(task, p.config, p.labels, Path("."))
            r = e.spec
            problem = camp.cell_problem_of(e, cells, p.run_id)
            if problem:
                problems.append(problem)
            found.append((str(task), p.run_id, e.labels, f"{r.pressure:.4g}",
                          f"{r.viscosity:.4g}", f"{r.shear_rate:.4g}",
                          f"{r.law.stiffness:.4g}"))
            warnings += [f"warning: task {task} ({p.run_id}): {w}"
                         for w in r.warnings()]
    except ValueError as exc:
        _log(f"error: {expansion_error(campaign_file, exc)}")
        raise typer.Exit(2) from None
    if problems:
        _log(f"error: {campaign_file}: cannot build " + "; ".join(problems))
        raise typer.Exit(2)
    cols: list[str] = []
    for row in found:
        cols += [k for k in row[2] if k not in cols]
    rows = [["task", "run_id", *cols, "P [Pa]", "eta [Pa s]", "shear rate [1/s]",
             "kappa [Pa]"]]
    rows += [[task, rid, *[str(labels.get(c, "")) for c in cols], *rest]
             for task, rid, labels, *rest in found]
    typer.echo(_table(rows))
    typer.echo(f"{len(found)} runs")
    for w in warnings:
        typer.echo(w, err=True)


def _threads_note() -> None:
    """A warning when numba runs with its default thread count here because the
    NUMBA_NUM_THREADS of the environment is refused, which `run` stops on."""
    from .numba_env import numba_threads_problem

    problem = numba_threads_problem()
    if problem:
        _log(f"warning: {problem}; `suspsim run` stops on it (ignored here)")


@app.command("list")
def list_runs(campaign_file: CampaignArg, out: OutOpt = None) -> None:
    """One line per run: task, run id, what varies, status."""
    from . import campaign as camp

    campaign = _load(campaign_file)
    items = camp.entries(campaign, out or camp.default_out_dir(campaign))
    _threads_note()
    camp.adopt_renamed(items, _log)
    cols = camp.label_columns(items)
    rows = [["task", "run_id", *cols, "status", "detail"]]
    for e in items:
        st, detail = camp.status(e)
        rows.append([str(e.task), e.run_id, *_label_cells(e, cols), st, detail])
    typer.echo(_lines(rows))


@app.command()
def collect(
    source: Annotated[Path, typer.Argument(
        help="campaign output folder, or a campaign TOML file (then exactly its runs)")],
    campaign_name: Annotated[
        str | None, typer.Option("--campaign", help="with a folder: collect only the runs "
                                 "of this campaign (dataset attribute campaign)")
    ] = None,
    out: Annotated[
        Path | None, typer.Option("--out", help="with a campaign file: its output folder "
                                  "(default results/CAMPAIGN/)")
    ] = None,
    include: Annotated[
        list[Path] | None, typer.Option(
            "--include", help="a collected dataset (steady.nc) made elsewhere whose runs "
            "are added, the same selection applying; a run also in DIR is taken from DIR "
            "(repeatable)")
    ] = None,
    fit_unsteady: FitUnsteadyOpt = False,
    bulk: BulkOpt = False,
    output: Annotated[
        Path | None, typer.Option("--output", help="where to write the collected dataset "
                                  "(default DIR/steady.nc; e.g. when DIR is read-only)")
    ] = None,
) -> None:
    """Merge finished runs into DIR/steady.nc: all runs of the folder DIR (warns when it
    holds several campaigns or runs of none), those of --campaign NAME, or exactly the
    runs of a campaign file (warns about those it does not find), with those of the
    --include files. Unreadable datasets are moved aside as NAME.corrupt, for `run` to
    recompute."""
    from . import campaign as camp
    from . import files
    from .collect import collect as collect_runs

    if source.is_file():
        if campaign_name is not None:
            typer.echo("error: --campaign goes with an output folder; a campaign file "
                       "names its campaign itself", err=True)
            raise typer.Exit(2)
        selection = _load(source)
        out_dir = out or camp.default_out_dir(selection)
    elif source.is_dir():
        if out is not None:
            typer.echo("error: --out goes with a campaign file; for a folder give the "
                       "folder itself", err=True)
            raise typer.Exit(2)
        selection, out_dir = campaign_name, source
    else:
        typer.echo(f"error: {source}: no such output folder or campaign file", err=True)
        raise typer.Exit(2)
    camp.set_aside_unreadable(out_dir, log=_log)  # the readable runs only
    with _collect_warnings():
        try:
            ds = collect_runs(out_dir, selection, include or (), fit_unsteady=fit_unsteady,
                              output=output, source=str(source) if source.is_file() else "",
                              fit_bulk=bulk)
        except (FileNotFoundError, ValueError) as exc:
            _log(f"error: {exc}")
            raise typer.Exit(2) from None
        except files.WriteError as exc:
            _log(f"error: {exc}" + ("" if output else "; give --output FILE to write the "
                                     "collected dataset elsewhere"))
            raise typer.Exit(1) from None
    target = output or out_dir / "steady.nc"
    typer.echo(f"{ds.sizes['run']} runs collected into {target}")


@contextmanager
def _collect_warnings():
    """Within the block, CollectWarnings (runs left out, missing, mixed) are printed as
    'warning: ...' lines on stderr; other warnings as Python prints them."""
    from .collect import CollectWarning

    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CollectWarning)
            yield
    finally:
        # printed once the recording has stopped: inside it, showwarning would record the
        # warning again, into the very list being printed, for ever
        for w in caught:
            if issubclass(w.category, CollectWarning):
                _log(f"warning: {w.message}")
            else:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def _csv_option(option: str, text: str, allowed: tuple[str, ...]) -> list[str]:
    """A comma-separated option's values; exit 2 naming the option and the allowed values."""
    values = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in values if v not in allowed]
    if bad or not values:
        what = ", ".join(f"'{v}'" for v in bad) or "an empty list"
        typer.echo(f"error: {option}: {what} is not allowed; choose from "
                   f"{', '.join(allowed)} (comma-separated)", err=True)
        raise typer.Exit(2)
    return values


@app.command()
def report(
    out_dir: Annotated[Path, typer.Argument(help="campaign output folder")],
    figures: Annotated[
        str | None, typer.Option("--figures", help="comma-separated figures to draw "
                                    "(default all): fig7, ..., fig13, fig13polar, profiles, "
                                    "network")
    ] = None,
    formats: Annotated[
        str, typer.Option("--format", help="comma-separated image formats: png, pdf, svg")
    ] = "png,pdf",
    log_iv: Annotated[
        bool, typer.Option("--log-iv", help="logarithmic I_v axes (Fig. 9 to 12)")
    ] = False,
    reference: Annotated[
        Path | None, typer.Option("--reference", help="another campaign's collected "
                                  "steady.nc (e.g. validation/lubrication_terms.nc): its "
                                  "points beside this campaign's in Fig. 9 to 12, and a "
                                  "table of the differences")
    ] = None,
    reference_variant: Annotated[
        str | None, typer.Option("--reference-variant", help="the variant of --reference "
                                 "to set beside every run (default: its only one, else "
                                 "each variant it shares with this campaign, beside the "
                                 "runs of the same name)")
    ] = None,
    fit_unsteady: FitUnsteadyOpt = False,
    bulk: BulkOpt = False,
    output: Annotated[
        Path | None, typer.Option("--output", help="the folder to write the figures, "
                                  "report.md and report.html into (default DIR/report/); "
                                  "nothing is then written into DIR (e.g. a read-only one): "
                                  "a steady.nc to collect again goes there too")
    ] = None,
) -> None:
    """Render the figures the results support and a summary page into DIR/report/
    (report.md and report.html), or into --output. report.md describes the figures of
    this invocation; figure files of earlier ones are kept and listed apart with their
    dates."""
    from . import campaign as camp
    from . import files
    from .report import build  # matplotlib is loaded only for a report

    names = None if figures is None else _csv_option("--figures", figures, build.FIGURES)
    kinds = _csv_option("--format", formats, build.FORMATS)
    if output is None:  # (with --output, DIR is read only: unreadable runs are skipped)
        camp.set_aside_unreadable(out_dir, log=_log)  # as collect: the readable runs only
    try:
        with _collect_warnings():
            path = build.build_report(out_dir, figures=names, formats=kinds, log_iv=log_iv,
                                      log=_log, reference=reference,
                                      reference_variant=reference_variant,
                                      fit_unsteady=fit_unsteady, output=output,
                                      bulk=bulk)
    except (FileNotFoundError, ValueError) as exc:
        _log(f"error: {exc}")
        raise typer.Exit(2) from None
    except files.WriteError as exc:
        _log(f"error: {exc}" + ("" if output else " (report writes DIR/report/ and, when "
                                 "it must collect again, DIR/steady.nc: give --output "
                                 "FOLDER to write the report elsewhere)"))
        raise typer.Exit(1) from None
    except (OSError, KeyError, files.CorruptFile) as exc:  # a truncated or foreign steady.nc
        what = f"{type(exc).__name__}: {exc}" if isinstance(exc, KeyError) else str(exc)
        _log(f"error: {out_dir}: the report cannot read its results ({what}); is "
             f"{out_dir / 'steady.nc'} a collected dataset of suspsim? Remove it and the "
             "report collects the runs again")
        raise typer.Exit(2) from None
    typer.echo(f"report in {path} and {path.with_suffix('.html').name}")


@app.command("config")
def config_reference(
    defaults: Annotated[
        bool, typer.Option("--defaults", help="print a complete campaign file (TOML) with "
                           "every default written out")
    ] = False,
    schema: Annotated[
        bool, typer.Option("--schema", help="print the JSON schema of campaign files, for "
                           "editors")
    ] = False,
) -> None:
    """Print every configuration field: type, default, unit, allowed range and meaning."""
    from . import config_reference as reference

    if defaults and schema:
        typer.echo("error: give --defaults or --schema, not both", err=True)
        raise typer.Exit(2)
    if defaults:
        text = reference.defaults_toml()
    elif schema:
        text = reference.schema_json()
    else:
        # to the terminal's width, within 60 to 100 columns
        text = reference.text_reference(width=min(100, max(60, terminal_width())))
    typer.echo(text, nl=False)


def main() -> None:  # pragma: no cover
    global _MAIN
    _MAIN = True
    try:
        sys.exit(app())
    finally:
        # the command is done and exits with its code: a stop signal now (a second SIGTERM
        # just after the one that stopped a run) must not turn that code into a kill; the
        # interpreter resets every handler but SIG_IGN as it shuts down; a command that
        # never imported the runner set no handler
        runner = sys.modules.get(f"{__package__ or 'suspsim'}.runner")
        for sig in runner.STOP_SIGNALS if runner is not None else ():
            signal.signal(sig, signal.SIG_IGN)


if __name__ == "__main__":  # python -m suspsim.cli
    main()
