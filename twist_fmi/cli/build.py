"""`twist-fmi build`: the FMUs and the compiled stepper from fmu_src (twist_fmi.build)."""
from __future__ import annotations



NAME = 'build'
HELP = 'compile the FMUs from fmu_src into build/fmus'


def add_arguments(p):
    p.add_argument("--out", default="build/fmus", help="output directory (default %(default)s)")
    p.add_argument("--force", action="store_true", help="rebuild even when nothing changed")


def run(a):
    from twist_fmi import build
    result = build.build_all(out=a.out, force=a.force)
    for path in result.fmus:
        print(path)
    print(result.stepper)
    print("up to date: nothing to do" if not result.built else f"built {len(result.fmus)} FMUs")
    return 0
