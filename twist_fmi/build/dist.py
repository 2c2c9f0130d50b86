"""The distributed FMUs: every model, FMI 2 and 3, with a binary for every platform of
:data:`twist_fmi.build.platforms.PLATFORMS` (``make dist``, ``twist-fmi build --platforms all``).

It writes ``build/dist/fmi2/<Model>.fmu``, ``build/dist/fmi3/<Model>.fmu`` and
``build/dist/SHA256SUMS`` (``sha256sum -c SHA256SUMS`` checks them). Everything but the
binaries is what the host build (:func:`twist_fmi.build.build_all`) writes, byte for byte:
the same modelDescription.xml (so the same GUID / instantiationToken) for every platform,
the same ``sources/`` from which ``fmpy.build.build_platform_binary`` rebuilds a binary
on any host.

The cross compiler is ``zig cc`` from the ``ziglang`` package on PyPI (the ``dist``
extra, pinned). One pip-installable toolchain builds all five targets, macOS included,
and brings each target's C library (glibc at a chosen version, the Windows UCRT import
libraries, macOS's libSystem stubs); mingw-w64 would cover Windows alone, and macOS
would need osxcross and Apple's SDK on top. The binaries are compiled with the host
build's flags (:data:`twist_fmi.build.CFLAGS`: warning-free, no FMA contraction) plus
:data:`DIST_FLAGS`.

Reproducible: the zip members have fixed time stamps and order, the binaries carry no
path of this machine (``-ffile-prefix-map``, no debug information, stripped) and no
build time (a DLL's time stamp field is the same in every build), so the same sources
and compiler give the same ``SHA256SUMS``. The build is incremental like the host build's: it does
nothing when its inputs' hash and its outputs are unchanged.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import importlib.util
import os
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from twist_fmi.build import fmu_build as build
from twist_fmi.build import platforms
from twist_fmi.core.errors import TwistFmiError

#: Where ``make dist`` writes.
DIST = build.default_fmu_dir().parent / "dist"   # the checkout's build/dist, or beside an installed package's FMUs
#: The flags of every distributed binary on top of :data:`twist_fmi.build.CFLAGS`: no debug information
#: (it holds paths), stripped (zig would write a PDB, with paths and a GUID, beside a Windows DLL).
DIST_FLAGS = ("-g0", "-s")
#: Compilers run side by side: the machine's cores, at most 4 (zig builds each target's C library the
#: first time, several targets at once when they run side by side)
COMPILE_JOBS = max(1, min(4, os.cpu_count() or 1))
INSTALL_HINT = "install the dist extra: pip install 'twist-fmi[dist]' (the ziglang package: zig's C cross compiler)"


def zig() -> list[str]:
    """The command of zig's C compiler, ``python -m ziglang cc``.

    Raises
    ------
    TwistFmiError
        If the ``ziglang`` package is not installed.
    """
    if importlib.util.find_spec("ziglang") is None:
        raise TwistFmiError(f"the cross compiler is missing: {INSTALL_HINT}")
    return [sys.executable, "-m", "ziglang", "cc"]


def zig_version() -> str:
    try:
        return importlib.metadata.version("ziglang")
    except importlib.metadata.PackageNotFoundError:
        raise TwistFmiError(f"the cross compiler is missing: {INSTALL_HINT}") from None


def platform_flags(p: platforms.Platform, identifier: str) -> tuple[str, ...]:
    """Flags of one target: a macOS library's install name is its file name (zig would write its build
    path there)."""
    if p.extension == ".dylib":
        return (f"-Wl,-install_name,@rpath/{identifier}{p.extension}",)
    return ()


def compile_for(p: platforms.Platform, model_dir: Path, gen_dir: Path, fmi: int, identifier: str,
                work: Path, cc: list[str] | None = None) -> Path:
    """Compile a model's FMI ``fmi`` binary for platform ``p`` in ``work`` (a directory of its own: zig puts
    an import library beside a DLL); returns the binary."""
    work.mkdir(parents=True)
    out = work / f"{identifier}{p.extension}"
    build.compile_binary(model_dir, gen_dir, fmi, out, cc=[*(zig() if cc is None else cc), "-target", p.target],
                         extra=(*DIST_FLAGS, *platform_flags(p, identifier)), what=f" on {p.tuple}")
    return out


@dataclass
class DistResult:
    fmus: list[Path]
    sums: Path
    built: bool


def _inputs_hash(selected: tuple[platforms.Platform, ...]) -> str:
    h = hashlib.sha256(build._inputs_hash().encode())
    for f in (Path(__file__), Path(platforms.__file__)):
        h.update(f.read_bytes())
    h.update(zig_version().encode())
    h.update(repr(selected).encode())
    return h.hexdigest()


def sha256sums(out: Path, fmus: list[Path]) -> str:
    """``sha256sum``'s format: ``<hex digest>  <path relative to out>``, sorted by path."""
    rows = sorted((f.relative_to(out).as_posix(), hashlib.sha256(f.read_bytes()).hexdigest()) for f in fmus)
    return "".join(f"{digest}  {name}\n" for name, digest in rows)


def build_dist(out: str | Path = DIST, force: bool = False) -> DistResult:
    """Build every model of :data:`twist_fmi.build.MODELS` for FMI 2 and 3 with every platform's binary.

    Raises
    ------
    TwistFmiError
        If the cross compiler is missing, or a compiler fails or warns.
    """
    out = Path(out)
    if not out.is_absolute():
        out = Path.cwd() / out
    selected = platforms.PLATFORMS
    fmus = [build.fmu_path(name, fmi, out) for fmi in (2, 3) for name in build.MODELS.values()]
    sums = out / "SHA256SUMS"
    digest = _inputs_hash(selected)
    stamp = out / ".build-stamp"
    if (not force and stamp.exists() and stamp.read_text() == digest and sums.exists()
            and all(f.exists() for f in fmus)):
        return DistResult(fmus, sums, built=False)
    cc = zig()   # before any work: a missing cross compiler is one error
    stamp.unlink(missing_ok=True)
    with tempfile.TemporaryDirectory(prefix="twist-fmi-dist-") as tmp, \
            ThreadPoolExecutor(max_workers=COMPILE_JOBS) as pool:
        tmp = Path(tmp)
        models = [(name, *build.prepare_model(model_subdir, name, tmp)) for model_subdir, name in build.MODELS.items()]
        # the compilers run side by side (each binary is its own process and directory); the FMUs are
        # zipped in a fixed order once all are done, so the bytes do not depend on which finished first
        jobs = {(name, fmi, p.directory(fmi)): pool.submit(compile_for, p, model_dir, gen_dir, fmi, m.identifier,
                                                           tmp / "bin" / name / str(fmi) / p.tuple, cc)
                for name, model_dir, gen_dir, m in models for fmi in (2, 3)
                for p in selected if p.directory(fmi) is not None}
        for name, model_dir, gen_dir, m in models:
            for fmi in (2, 3):
                binaries = {d: job.result() for (n, f, d), job in jobs.items() if (n, f) == (name, fmi)}
                build.package(m, model_dir, gen_dir, fmi, None, build.fmu_path(name, fmi, out), binaries=binaries)
    sums.write_text(sha256sums(out, fmus))
    stamp.write_text(digest)
    return DistResult(fmus, sums, built=True)


def run_cli(out: str | None, force: bool) -> int:
    """``twist-fmi build --platforms all``: build, print the FMUs and SHA256SUMS."""
    result = build_dist(DIST if out is None else out, force=force)
    for path in result.fmus:
        print(path)
    print(result.sums)
    tuples = ", ".join(p.tuple for p in platforms.PLATFORMS)
    print("up to date: nothing to do" if not result.built else
          f"built {len(result.fmus)} FMUs with binaries for {tuples}")
    return 0


def check_sums(out: Path) -> list[str]:
    """The FMUs of ``out/SHA256SUMS`` whose bytes do not match it (``sha256sum -c``)."""
    bad = []
    for line in (out / "SHA256SUMS").read_text().splitlines():
        digest, name = line.split("  ", 1)
        if hashlib.sha256((out / name).read_bytes()).hexdigest() != digest:
            bad.append(name)
    return bad
