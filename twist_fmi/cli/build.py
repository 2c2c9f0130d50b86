"""`twist-fmi build`: the FMUs and the compiled stepper from fmu_src (twist_fmi.build)."""
from __future__ import annotations



NAME = 'build'
HELP = 'compile the FMUs from fmu_src into build/fmus'


def add_arguments(p):
    p.add_argument("--out", default=None,
                   help="output directory (default: the checkout's build/fmus, an installed package's data folder, "
                        "or $TWIST_FMI_FMU_DIR; with --platforms all build/dist)")
    p.add_argument("--force", action="store_true", help="rebuild even when nothing changed")
    p.add_argument("--platforms", choices=("host", "all"), default="host",
                   help="host: this machine's binary (default); all: every platform of twist_fmi/build/platforms.py, "
                        "cross-compiled with zig (the dist extra), and SHA256SUMS")


def run(a):
    from twist_fmi import build
    if a.platforms == "all":
        from twist_fmi.build import dist
        return dist.run_cli(a.out, a.force)
    result = build.build_all(out=a.out, force=a.force)
    for path in result.fmus:
        print(path)
    print(result.stepper)
    where = result.fmus[0].parent.parent
    print(("up to date: nothing to do" if not result.built else f"built {len(result.fmus)} FMUs") + f" in {where}"
          + (" (where cosim and report find them)" if a.out is None else ""))
    return 0
