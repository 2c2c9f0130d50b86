"""Build and run the FMU fuzz driver (fmu_src/fuzz/fuzz_fmu.c).

    python fmu_src/fuzz/fuzz.py run [--seconds 600]      # what `make fuzz` runs: libFuzzer + coverage
    python fmu_src/fuzz/fuzz.py replay [--runs N]        # gcc + ASan/UBSan, corpus + regressions + random

One binary per model (controller, pendulum, ...: twist_fmi.build.MODELS), each holding that model with both FMI versions: the
driver is linked with fmu_src/common/{fmu,fmi2,fmi3}.c and the model's model.c, compiled with the
generated headers of twist_fmi/build.py (paper_defaults.h, guid.h) and fmpy's FMI headers.

`run` needs clang with libFuzzer (Debian: clang, libclang-rt-14-dev) and llvm-cov/llvm-profdata
(llvm). It fuzzes each target (every model, and the stepper where twist_fmi/stepper/c/stepper.c exists)
for an equal share of the time, one process at a time, with the corpus in fmu_src/fuzz/corpus/MODEL (new
inputs are added there, then the corpus is minimized), the regression inputs of
fmu_src/fuzz/regressions/MODEL replayed first, and findings saved in build/fuzz/findings/MODEL.
Then a separate build with -fprofile-instr-generate -fcoverage-mapping replays the corpus and the
regressions, and llvm-cov reports the line coverage of the FMU C code.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
sys.path.insert(0, str(ROOT))

from twist_fmi import build as fmu_build  # noqa: E402  (the FMUs' own build: headers, sources, flags)

MODELS = tuple(fmu_build.MODELS)  #: every model directory of fmu_src that the FMU build builds
#: the master's compiled stepper (issue 10), fuzzed by fuzz_stepper.c; TWIST_STEPPER_DIR may point elsewhere
STEPPER_DIR = Path(os.environ.get("TWIST_STEPPER_DIR", ROOT / "twist_fmi" / "stepper" / "c"))


def targets() -> tuple[str, ...]:
    """The fuzz targets: each model (with FMI 2 and 3), and the stepper where this tree has it."""
    return MODELS + (("stepper",) if (STEPPER_DIR / "stepper.c").exists() else ())

CORPUS = HERE / "corpus"
REGRESSIONS = HERE / "regressions"
OUT = ROOT / "build" / "fuzz"
#: the warning flags of the FMU build, without -shared/-fPIC/-fvisibility (the driver links the sources in)
FMU_WARNINGS = [f for f in fmu_build.CFLAGS if f.startswith("-W")]
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g"]
INSTALL_HINT = "apt-get install clang libclang-rt-14-dev llvm"


def generated_headers(model: str, gen: Path) -> Path:
    """Write paper_defaults.h and guid.h for ``model`` into ``gen`` (as twist_fmi/build.py does)."""
    gen.mkdir(parents=True, exist_ok=True)
    (gen / "paper_defaults.h").write_text(fmu_build.paper_defaults_header())
    m = fmu_build.describe(fmu_build.FMU_SRC / model, gen)
    (gen / "guid.h").write_text(f'#define MODEL_GUID "{m.guid}"\n')
    return gen


def fmu_sources(model: str) -> list[Path]:
    common = fmu_build.COMMON
    return [common / "fmu.c", common / "fmi2.c", common / "fmi3.c", fmu_build.FMU_SRC / model / "model.c"]


def target_sources(model: str) -> tuple[list[Path], Path, list[str]]:
    """(the code under test, its driver, include flags) of a target."""
    if model == "stepper":
        return [STEPPER_DIR / "stepper.c"], HERE / "fuzz_stepper.c", [f"-I{STEPPER_DIR}", f"-I{fmu_build.fmi_headers()}"]
    return fmu_sources(model), HERE / "fuzz_fmu.c", []


def compile_driver(model: str, kind: str, cc: str, out_dir: Path) -> Path:
    """Compile the driver for ``model``: kind 'libfuzzer', 'sanitize' (replay main) or 'coverage'."""
    sources, driver, inc = target_sources(model)
    if not inc:
        gen = generated_headers(model, out_dir / "gen" / model)
        inc = [f"-I{gen}", f"-I{fmu_build.FMU_SRC / model}", f"-I{fmu_build.COMMON}", f"-I{fmu_build.fmi_headers()}"]
    if kind == "libfuzzer":
        flags = ["-O1", "-fsanitize=fuzzer,address,undefined", *SANITIZE[1:]]
        mains: list[Path] = []
    elif kind == "sanitize":
        flags = ["-O1", *SANITIZE]
        mains = [HERE / "replay_main.c"]
    elif kind == "coverage":
        flags = ["-O0", "-fprofile-instr-generate", "-fcoverage-mapping"]
        mains = [HERE / "replay_main.c"]
    else:
        raise ValueError(kind)
    exe = out_dir / f"fuzz_{model}_{kind}"
    objs = []
    # the FMU's code with the FMU build's own warning flags, the driver with -Wall -Wextra
    for src in sources + [driver] + mains:
        obj = out_dir / "obj" / kind / model / (src.stem + ".o")
        obj.parent.mkdir(parents=True, exist_ok=True)
        warn = FMU_WARNINGS if src.parent != HERE else ["-Wall", "-Wextra", "-Werror"]
        std = ["-std=c99"]
        cmd = [cc, *std, *flags, *warn, *inc, "-c", str(src), "-o", str(obj)]
        if kind == "libfuzzer" and src.parent != HERE:
            cmd = [cc, *std, "-O1", "-fsanitize=fuzzer-no-link,address,undefined", *SANITIZE[1:], *warn, *inc,
                   "-c", str(src), "-o", str(obj)]
        _run(cmd)
        objs.append(str(obj))
    _run([cc, *flags, *objs, "-o", str(exe), "-lm"])
    return exe


def _run(cmd: list[str]) -> None:
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0 or res.stderr.strip():
        sys.exit(f"fuzz.py: {' '.join(cmd)}\n{res.stderr}")


def _input_dirs(model: str) -> list[Path]:
    dirs = [CORPUS / model, REGRESSIONS / model]
    return [d for d in dirs if d.is_dir() and any(d.iterdir())]


def replay(cc: str = "cc", runs: int = 20000, seed: int = 1, out_dir: Path = OUT / "replay") -> int:
    """gcc (or ``cc``) + ASan/UBSan: every committed input, then ``runs`` seeded random inputs, per model."""
    failures = 0
    for model in targets():
        exe = compile_driver(model, "sanitize", cc, out_dir)
        cmd = [str(exe), "-seed", str(seed), "-runs", str(runs), *map(str, _input_dirs(model))]
        res = subprocess.run(cmd, capture_output=True, text=True, env=_sanitizer_env())
        print(f"{model}: {res.stdout.strip()}" if res.returncode == 0 else f"{model}: FAILED\n{res.stderr[-4000:]}")
        failures += res.returncode != 0
    return failures


def _sanitizer_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ASAN_OPTIONS", "detect_leaks=1:abort_on_error=1:allocator_may_return_null=1")
    env.setdefault("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1")
    return env


def _tool(name: str) -> str | None:
    for cand in (name, f"{name}-14", f"/usr/lib/llvm-14/bin/{name}"):
        if shutil.which(cand):
            return shutil.which(cand)
    return None


def fuzz(seconds: int, out_dir: Path = OUT) -> dict:
    clang = _tool("clang")
    if clang is None:
        sys.exit(f"fuzz.py: clang with libFuzzer is needed: {INSTALL_HINT}")
    names = targets()
    per_model = max(1, seconds // len(names))
    stats = {}
    for model in names:
        try:
            exe = compile_driver(model, "libfuzzer", clang, out_dir)
        except SystemExit as exc:
            sys.exit(f"{exc}\nfuzz.py: is libFuzzer installed? {INSTALL_HINT}")
        corpus = CORPUS / model
        corpus.mkdir(parents=True, exist_ok=True)
        findings = out_dir / "findings" / model
        findings.mkdir(parents=True, exist_ok=True)
        log = out_dir / f"fuzz_{model}.log"
        cmd = [str(exe), str(corpus), *[str(d) for d in _input_dirs(model) if d != corpus],
               f"-max_total_time={per_model}", "-max_len=512", "-timeout=30", "-rss_limit_mb=2048",
               "-print_final_stats=1", "-use_value_profile=1", f"-artifact_prefix={findings}/"]
        print(f"fuzzing {model} for {per_model} s ...", flush=True)
        t0 = time.monotonic()
        with open(log, "w") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=_sanitizer_env()).returncode
        wall = time.monotonic() - t0
        text = log.read_text(errors="replace")
        execs = _last_int(r"stat::number_of_executed_units:\s*(\d+)", text)
        cov = _last_int(r"\bcov: (\d+)", text)
        ft = _last_int(r"\bft: (\d+)", text)
        found = sorted(p.name for p in findings.iterdir())
        stats[model] = dict(executions=execs, seconds=round(wall, 1), edges=cov, features=ft, exit=rc,
                            findings=found)
        print(f"  {model}: {execs} executions in {wall:.0f} s ({execs / max(wall, 1e-9):.0f}/s), "
              f"edge coverage {cov}, features {ft}, findings: {len(found)} {' '.join(found)}"
              + ("" if rc == 0 else f" (libFuzzer exit {rc}, see {log})"), flush=True)
        _minimize(exe, corpus, out_dir / "merge" / model)
    stats["coverage"] = coverage(out_dir)
    total = sum(s["executions"] for k, s in stats.items() if k in names)
    nfind = sum(len(s["findings"]) for k, s in stats.items() if k in names)
    print(f"total: {total} executions, {nfind} findings, line coverage of the FMU C code "
          f"{stats['coverage']['total']['percent']:.1f} %")
    (out_dir / "fuzz_stats.json").write_text(json.dumps(stats, indent=1))
    return stats


def _last_int(pattern: str, text: str) -> int:
    m = re.findall(pattern, text)
    return int(m[-1]) if m else 0


def _minimize(exe: Path, corpus: Path, tmp: Path) -> None:
    """Replace the corpus by libFuzzer's merge of it that keeps every covered edge (not every hit count
    or compared value, which would keep thousands of files): a few hundred small files to commit."""
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    res = subprocess.run([str(exe), "-merge=1", "-use_counters=0", "-use_value_profile=0", "-max_len=512", str(tmp),
                          str(corpus)], capture_output=True, text=True, env=_sanitizer_env())
    if res.returncode == 0 and any(tmp.iterdir()):
        shutil.rmtree(corpus)
        shutil.copytree(tmp, corpus)


def coverage(out_dir: Path = OUT) -> dict:
    """Line coverage of the FMU C code by the corpus and regressions, from a -fcoverage-mapping build."""
    clang, profdata, llvm_cov = _tool("clang"), _tool("llvm-profdata"), _tool("llvm-cov")
    if not (clang and profdata and llvm_cov):
        sys.exit(f"fuzz.py: the coverage report needs clang, llvm-profdata and llvm-cov: {INSTALL_HINT}")
    cov_dir = out_dir / "coverage"
    shutil.rmtree(cov_dir, ignore_errors=True)
    cov_dir.mkdir(parents=True)
    exes, profiles = [], []
    for model in targets():
        exe = compile_driver(model, "coverage", clang, cov_dir)
        raw = cov_dir / f"{model}.profraw"
        env = dict(os.environ, LLVM_PROFILE_FILE=str(raw))
        subprocess.run([str(exe), *map(str, _input_dirs(model))], check=True, capture_output=True, env=env)
        exes.append(str(exe))
        profiles.append(str(raw))
    merged = cov_dir / "merged.profdata"
    subprocess.run([profdata, "merge", "-sparse", *profiles, "-o", str(merged)], check=True)
    sources = sorted({str(p) for m in targets() for p in target_sources(m)[0]})
    out = subprocess.run([llvm_cov, "export", "-summary-only", exes[0], *[f"-object={e}" for e in exes[1:]],
                          f"-instr-profile={merged}", *sources], check=True, capture_output=True, text=True).stdout
    data = json.loads(out)["data"][0]
    report = {}
    for f in data["files"]:
        lines = f["summary"]["lines"]
        name = Path(f["filename"])
        report[str(name.relative_to(ROOT) if name.is_relative_to(ROOT) else name)] = dict(covered=lines["covered"], count=lines["count"],
                                                                  percent=lines["percent"])
    fmu = [r for name, r in report.items() if name.startswith("fmu_src/")]
    covered, count = sum(r["covered"] for r in fmu), sum(r["count"] for r in fmu)
    report["total"] = dict(covered=covered, count=count, percent=100.0 * covered / max(count, 1))  # the FMU C code
    print("line coverage of the FMU C code (llvm-cov, corpus + regressions replayed):")
    for name, r in report.items():
        label = "total (the FMU C code, fmu_src/)" if name == "total" else name
        print(f"  {label:36s} {r['covered']:4d} / {r['count']:4d} lines  {r['percent']:5.1f} %")
    subprocess.run([llvm_cov, "show", exes[0], *[f"-object={e}" for e in exes[1:]], f"-instr-profile={merged}",
                    "-format=text", f"-output-dir={cov_dir / 'show'}", *sources], check=True, capture_output=True)
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="libFuzzer run + coverage (make fuzz)")
    r.add_argument("--seconds", type=int, default=int(os.environ.get("FUZZ_SECONDS", 600)))
    sub.add_parser("coverage", help="only the coverage report of the committed corpus")
    rp = sub.add_parser("replay", help="gcc + ASan/UBSan replay of the corpus, regressions and random inputs")
    rp.add_argument("--cc", default=os.environ.get("CC", "cc"))
    rp.add_argument("--runs", type=int, default=20000)
    rp.add_argument("--seed", type=int, default=1)
    a = p.parse_args(argv)
    if a.cmd == "run":
        stats = fuzz(a.seconds)
        bad = sum(len(s["findings"]) + (s["exit"] != 0) for k, s in stats.items() if k in targets())
        return 1 if bad else 0
    if a.cmd == "coverage":
        coverage()
        return 0
    return 1 if replay(a.cc, a.runs, a.seed) else 0


if __name__ == "__main__":
    sys.exit(main())
