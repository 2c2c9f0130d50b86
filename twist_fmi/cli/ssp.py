"""`twist-fmi ssp export`: an experiment's system as an SSP 1.0 archive (twist_fmi.files.ssp)."""
from __future__ import annotations

from twist_fmi.cli._base import Parser


NAME = 'ssp'
HELP = 'SSP 1.0 archives: `ssp export FILE.toml --out X.ssp` (`cosim X.ssp` runs one)'


def add_arguments(p):
    sub = p.add_subparsers(dest="ssp_command", required=True, parser_class=Parser)
    e = sub.add_parser("export", help="write an experiment file's system as an SSP 1.0 archive")
    e.add_argument("experiment", help="experiment file, e.g. examples/paper.toml")
    e.add_argument("--out", required=True, help="the .ssp file to write")
    e.add_argument("--run", type=int, default=0, help="whose start values the parameter bindings hold (default 0)")
    e.add_argument("--fmi", type=int, choices=(2, 3), default=None, help="FMI version of the FMUs named by model")
    e.add_argument("--fmu-dir", default=None, help="directory with fmi2/ and fmi3/ FMUs (default: where "
                   "`twist-fmi build` puts them, whatever the working directory)")


def run(a):
    from twist_fmi import files
    from twist_fmi.files import ssp
    if a.fmu_dir is None:   # where `twist-fmi build` puts them, whatever the working directory
        from twist_fmi.core.paths import default_fmu_dir
        a.fmu_dir = str(default_fmu_dir())
    exp = files.load(a.experiment, fmu_dir=a.fmu_dir).with_overrides(fmi=a.fmi)
    out = ssp.export(exp, a.out, run=a.run)
    print(f"{out}: {len(exp.system.components)} components, {len(exp.system.connections)} connections, "
          f"the start values of run {a.run}")
    return 0
