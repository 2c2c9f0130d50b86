"""`twist-fmi cosim`: every run of an experiment file or SSP archive, its logs, table and figures (twist_fmi.orchestration)."""
from __future__ import annotations

import sys

from twist_fmi.cli._base import EXIT_FAILED
from twist_fmi.core.jsonout import dumps


NAME = 'cosim'
HELP = 'co-simulate an experiment file (MCAP logs, figures, summary)'


def add_arguments(p):
    from twist_fmi.system import algorithms
    p.add_argument("experiment", help="experiment file (e.g. examples/paper.toml) or SSP archive (.ssp)")
    p.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                   help="FMI version of the FMUs named by model (default: the file's run.fmi)")
    p.add_argument("--ordering", choices=tuple(algorithms.ALGORITHMS), default=None,
                   help="co-simulation ordering (default: the file's run.ordering)")
    p.add_argument("--h", type=float, default=None, help="communication step [s] (default: the file's run.h)")
    p.add_argument("--T", type=float, default=None, help="stop time [s] (default: the file's run.T)")
    p.add_argument("--out", default="build/cosim", help="output directory (default %(default)s)")
    p.add_argument("--fmu-dir", default=None, help="directory with fmi2/ and fmi3/ FMUs (default: where "
                   "`twist-fmi build` puts them, whatever the working directory)")
    p.add_argument("--json", action="store_true", help="print the summary rows as JSON instead of a table")
    p.add_argument("--no-mcap", action="store_true", help="do not write the MCAP logs (e.g. to time a run)")
    p.add_argument("--engine", choices=("c", "python"), default=None,
                   help="plan executor: the compiled stepper (default, where built) or the Python reference")
    p.add_argument("--allow-external-fmus", action="store_true",
                   help="let an SSP archive name FMUs and parameter files outside itself (an absolute path, or "
                        "../ resolved from the archive's folder); default: refused")


def run(a):
    from twist_fmi import files
    from twist_fmi.cli import interrupts
    from twist_fmi.core import signals
    from twist_fmi.core.output import OutputLock
    from twist_fmi.orchestration import cosim, run_summary
    if a.fmu_dir is None:   # where `twist-fmi build` puts them, whatever the working directory
        from twist_fmi.core.paths import default_fmu_dir
        a.fmu_dir = str(default_fmu_dir())
    exp, stage, plan, written = None, "load", [], []
    try:
        # the overrides go in before the file's checks: --ordering jacobi is what an algebraic loop is checked against
        exp = files.load(a.experiment, fmu_dir=a.fmu_dir, allow_external=a.allow_external_fmus,
                         overrides={"h": a.h, "ordering": a.ordering, "fmi": a.fmi, "T": a.T})
        with OutputLock(a.out):   # a second run into the same folder stops here, naming this process
            stage = "runs"
            # the summary and the figures from every point, as each run goes (bounded memory)
            results = cosim.run_all(exp, a.out, engine=a.engine, mcap=not a.no_mcap,
                                    observers=lambda i: [run_summary.observer(exp, i, dir=a.out)])
            stage, plan = "files", run_summary.planned(results)
            rows = run_summary.write(results, a.out, written)
        stage = "print"
        _print(a, exp, rows)
    except KeyboardInterrupt as exc:   # one true line: what completed, what was cut, what was not written
        with signals.held():
            message = interrupts.cosim(exc, exp, a.out, not a.no_mcap, stage, plan, written)
        raise signals.stopping(exc, message) from None
    failed = [r for r in results if not r.ok]
    for r in failed:
        print(f"twist-fmi: run {r.index} stopped ({r.status}) after {r.points} of {r.n_steps + 1} points: {r.reason}",
              file=sys.stderr)
    return EXIT_FAILED if failed else 0


def _print(a, exp, rows) -> None:
    from twist_fmi.orchestration import run_summary
    from twist_fmi.system import twisting
    if a.json:
        print(dumps(rows, indent=2))
    else:
        fmis = "/".join(str(v) for v in sorted({c.fmu.fmi for c in exp.system.components}))
        head = f"{exp.name}: FMI {fmis}, {exp.ordering}, h = {exp.h:g} s, T = {exp.T:g} s"
        if twisting.controller_of(exp.system):
            mu1, mu2 = twisting.gains(exp)
            head += f", mu1 = {mu1:g}, mu2 = {mu2:g}, Ts = {twisting.parameters(exp)['Ts']:g} s"
        print(f"{head} -> {a.out}/")
        if twisting.controller_of(exp.system):
            print(twisting.theorem1_statement(exp))
        print(run_summary.format_table(rows, exp))
