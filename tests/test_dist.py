"""The distributed FMUs (``make dist``): every platform's binary, each tested here.

* Windows (x86_64) and ARM Linux binaries run the closed loops of ``tests/c/closed_loop.c``
  (a plain C master like ``benchmarks/c_master.c``, cross-compiled with the same zig) under
  Debian's wine64 and under qemu-aarch64; the x86_64 Linux binaries run it natively. Their
  trajectories equal, bit for bit, the host build's (``build/fmus``, the system compiler)
  run by the same master compiled for this machine, and that reference is the trajectory of
  twist-fmi's own master (``cosim.run``) for the paper's loop.
* The macOS binaries cannot run here: each exports every FMI function of its interfaces
  (Co-Simulation, and Model Exchange where its modelDescription declares it), as do all the
  others (``llvm-nm``, ``llvm-objdump -p`` for the DLLs' export tables).
* ``fmpy validate`` and ``fmutool -check`` pass on every distributed FMU; it differs from the
  host build's FMU in its binaries alone (the same modelDescription.xml, sources/,
  documentation), and its sources rebuild it with fmpy.
* Two clean builds give the same SHA256SUMS; two clean host builds the same FMUs.

A missing tool (wine64, qemu-user with libc6-arm64-cross, llvm) fails the test, naming the
Debian package that brings it (``.ci/run`` installs them).
"""
from __future__ import annotations

import os
import re
import shutil
import struct
import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.build import build_platform_binary
from fmpy.validation import validate_fmu

from twist_fmi import build
from twist_fmi.build import dist, platforms
from twist_fmi.orchestration import cosim
from twist_fmi.files import experiment
from twist_fmi.core.errors import TwistFmiError

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT / "tests" / "c" / "closed_loop.c"
NAMES = tuple(build.MODELS.values())
ALL = [(name, fmi) for fmi in (2, 3) for name in NAMES]
WINE = "/usr/lib/wine/wine64"
WINESERVER = "/usr/lib/wine/wineserver64"
AARCH64_SYSROOT = Path("/usr/aarch64-linux-gnu")
#: the harness's warning flags: the FMUs'
HARNESS_FLAGS = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wshadow", "-Wconversion", "-Werror"]
RUNNABLE = [p for p in platforms.PLATFORMS if p.check in ("native", "wine", "qemu")]
BY_TUPLE = {p.tuple: p for p in platforms.PLATFORMS}


def tool(path: str, package: str) -> str:
    """The program ``path`` (absolute, or a name on PATH); a missing one fails the test with what to install."""
    found = path if os.path.isabs(path) and os.access(path, os.X_OK) else shutil.which(path)
    if not found:
        pytest.fail(f"{path} is missing: apt-get install {package} (as .ci/run does)", pytrace=False)
    return found


def qemu() -> list[str]:
    exe = tool("qemu-aarch64", "qemu-user")
    if not (AARCH64_SYSROOT / "lib" / "ld-linux-aarch64.so.1").exists():
        pytest.fail(f"the aarch64 C library is missing from {AARCH64_SYSROOT}: apt-get install libc6-arm64-cross",
                    pytrace=False)
    return [exe, "-L", str(AARCH64_SYSROOT)]


# --- the loops ---------------------------------------------------------------------------
#: (component, FMU, start values) in doStep order; the links in exchange order; the recorded values.
#: "paper": examples/paper.toml's pendulum loop, its first initial state (the start values come from it).
#: "double_integrator": the controller without compensation, through an Actuator (lag, saturation below
#: mu1 + mu2, quantisation) into the DoubleIntegrator under its sine disturbance: all four models.
LOOPS = {
    "paper": {
        "components": [("plant", "Pendulum", None), ("controller", "TwistingController", None)],
        "links": [("plant.q", "controller.q"), ("plant.qd", "controller.qd"), ("controller.tau", "plant.tau")],
        "record": ["plant.q", "plant.qd", "plant.omega", "controller.x1", "controller.x2", "controller.u",
                   "controller.tau", "controller.V"],
    },
    "double_integrator": {
        "components": [("plant", "DoubleIntegrator", {"x1_0": 0.0, "x2_0": 1.6, "disturbance": 2.0}),
                       ("actuator", "Actuator", {"T_a": 5e-3, "u_max": 38.0, "quantum": 0.5}),
                       ("controller", "TwistingController", {"compensate": False})],
        "links": [("plant.x1", "controller.q"), ("plant.x2", "controller.qd"), ("controller.u", "actuator.u_in"),
                  ("actuator.y", "plant.u")],
        "record": ["plant.x1", "plant.x2", "plant.omega", "controller.u", "actuator.y", "controller.V"],
    },
}
H, N_STEPS = 1e-3, 2000
PAPER = ROOT / "examples" / "paper.toml"


class Unpacked:
    """An extracted FMU: its model description and the binary of a platform directory."""

    def __init__(self, fmu: Path, where: Path):
        with zipfile.ZipFile(fmu) as z:
            z.extractall(where)
        self.dir = where
        self.md = fmpy.read_model_description(str(fmu))
        self.fmi = int(self.md.fmiVersion[0])
        self.token = self.md.guid if self.fmi == 2 else self.md.instantiationToken
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}

    def binary(self, platform_dir: str) -> Path:
        return next((self.dir / "binaries" / platform_dir).iterdir())


def plan(fmi: int, units: dict, binary, paper_start: dict) -> str:
    """The harness's input: every loop of :data:`LOOPS` for FMI ``fmi``. ``units[name]`` is the Unpacked
    FMU, ``binary(unit)`` the path of its binary as the harness sees it."""
    lines = []
    for loop in LOOPS.values():
        names = [c for c, _, _ in loop["components"]]
        lines.append(f"run {fmi} {H.hex()} {N_STEPS}")
        for comp, fmu, start in loop["components"]:
            u = units[fmu]
            lines.append(f"comp {u.token} {binary(u)}")
            for k, v in (paper_start[comp] if start is None else start).items():
                if u.types[k] == "Boolean":
                    lines.append(f"bool {u.vr[k]} {int(bool(v))}")
                else:
                    lines.append(f"real {u.vr[k]} {float(v).hex()}")
        ref = {}
        for comp, fmu, _ in loop["components"]:
            for var, vr in units[fmu].vr.items():
                ref[f"{comp}.{var}"] = (names.index(comp), vr)
        for a, b in loop["links"]:
            lines.append(f"link {ref[a][0]} {ref[a][1]} {ref[b][0]} {ref[b][1]}")
        for r in loop["record"]:
            lines.append(f"rec {ref[r][0]} {ref[r][1]}")
        lines.append("go")
    return "\n".join(lines) + "\n"


def parse(out: str) -> list[np.ndarray]:
    """The loops the harness printed: one (N_STEPS + 1, recorded) uint64 array of IEEE 754 bits each."""
    loops, rows = [], None
    for line in out.splitlines():
        line = line.strip()
        if line.startswith("loop "):
            rows = []
        elif line.startswith("end "):
            loops.append(np.array(rows, dtype=np.uint64))
            rows = None
        elif rows is not None and line:
            rows.append([int(x, 16) for x in line.split()])
    return loops


def run_harness(cmd: list[str], text: str, env=None) -> list[np.ndarray]:
    r = subprocess.run(cmd, input=text, capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, f"{' '.join(cmd)} exited {r.returncode}:\n{r.stderr[-3000:]}"
    loops = parse(r.stdout)
    assert len(loops) == len(LOOPS) and all(a.shape == (N_STEPS + 1, len(loop["record"]))
                                            for a, loop in zip(loops, LOOPS.values())), r.stdout[-500:]
    return loops


# --- fixtures --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_start(fmu_dir):
    return experiment.load(PAPER, fmu_dir=fmu_dir).parameters(0)


@pytest.fixture(scope="module")
def unpacked(fmus, dist_fmus, tmp_path_factory):
    """{("host" | "dist", fmi): {FMU name: Unpacked}}."""
    d = tmp_path_factory.mktemp("unpacked")
    out = {}
    for kind, paths in (("host", [fmus[k] for k in ALL]), ("dist", dist_fmus.fmus)):
        for p in paths:
            fmi = int(p.parent.name[-1])
            out.setdefault((kind, fmi), {})[p.stem] = Unpacked(p, d / kind / f"fmi{fmi}" / p.stem)
    return out


@pytest.fixture(scope="module")
def harnesses(tmp_path_factory):
    """The harness compiled for this machine (the system compiler; it runs the x86_64 Linux binaries too)
    and, with zig, for wine and qemu: {"host" | platform tuple: executable}."""
    d = tmp_path_factory.mktemp("harness")
    headers = str(build.fmi_headers())
    exes = {"host": d / "closed_loop"}
    cmds = [[build.compiler(), *HARNESS_FLAGS, "-isystem", headers, str(HARNESS), "-o", str(exes["host"]), "-ldl"]]
    for p in (p for p in RUNNABLE if p.check != "native"):
        exe = d / p.tuple / ("closed_loop.exe" if p.extension == ".dll" else "closed_loop")
        exe.parent.mkdir()
        exes[p.tuple] = exe
        libs = [] if p.extension == ".dll" else ["-ldl"]
        cmds.append([*dist.zig(), "-target", p.target, *HARNESS_FLAGS, *dist.DIST_FLAGS, "-isystem", headers,
                     str(HARNESS), "-o", str(exe), *libs])
    for cmd in cmds:
        r = subprocess.run(cmd, capture_output=True, text=True)
        assert r.returncode == 0 and not r.stderr.strip(), f"{' '.join(cmd)}:\n{r.stderr}"
    return exes


@pytest.fixture(scope="module")
def reference(harnesses, unpacked, paper_start):
    """{fmi: the loops of the host build's binaries, run by the harness compiled for this machine}."""
    host_dir = {2: fmpy.platform, 3: fmpy.platform_tuple}
    return {fmi: run_harness([str(harnesses["host"])],
                             plan(fmi, unpacked["host", fmi], lambda u: u.binary(host_dir[fmi]), paper_start))
            for fmi in (2, 3)}


@pytest.fixture(scope="module")
def wine_env(tmp_path_factory):
    """A fresh wine prefix, quiet, without the Mono and Gecko installers; its wineserver is stopped after."""
    tool(WINE, "wine64")
    env = dict(os.environ, WINEPREFIX=str(tmp_path_factory.mktemp("wineprefix")), WINEDEBUG="-all",
               WINEDLLOVERRIDES="mscoree,mshtml=")
    env.pop("DISPLAY", None)
    yield env
    if os.access(WINESERVER, os.X_OK):
        subprocess.run([WINESERVER, "-k"], env=env, capture_output=True)


def _windows_path(p: Path) -> str:
    return "Z:" + str(p).replace("/", "\\")   # wine maps drive Z: to /


@pytest.fixture(scope="module")
def foreign(harnesses, unpacked, paper_start, request):
    """``foreign(platform)``: {fmi: loops} of that runnable platform's binaries of the distributed FMUs,
    both FMI versions in one process (wine starts once); run once a module."""
    done = {}

    def run(tuple_: str) -> dict:
        if tuple_ in done:
            return done[tuple_]
        p = BY_TUPLE[tuple_]
        if p.check == "native":
            cmd, env, where = [str(harnesses["host"])], None, str
        elif p.check == "qemu":
            cmd, env, where = [*qemu(), str(harnesses[p.tuple])], None, str
        else:
            env = request.getfixturevalue("wine_env")
            cmd, where = [WINE, str(harnesses[p.tuple])], _windows_path
        fmis = [fmi for fmi in (2, 3) if p.directory(fmi) is not None]
        text = "".join(plan(fmi, unpacked["dist", fmi], lambda u, d=p.directory(fmi): where(u.binary(d)),
                            paper_start) for fmi in fmis)
        r = subprocess.run(cmd, input=text, capture_output=True, text=True, env=env, timeout=600)
        assert r.returncode == 0, f"{p.tuple}: {' '.join(cmd)} exited {r.returncode}:\n{r.stderr[-3000:]}"
        loops = parse(r.stdout)
        assert len(loops) == len(LOOPS) * len(fmis), f"{p.tuple}:\n{r.stdout[-500:]}\n{r.stderr[-2000:]}"
        done[tuple_] = {fmi: loops[i * len(LOOPS):(i + 1) * len(LOOPS)] for i, fmi in enumerate(fmis)}
        return done[tuple_]
    return run


# --- the foreign binaries run, and give the host's numbers ------------------------------
@pytest.mark.parametrize("fmi", (2, 3))
def test_the_harness_is_twist_fmis_master(reference, fmu_dir, fmi):
    """The reference: the C harness on the host build gives cosim.run's trajectory of the paper's loop."""
    exp = experiment.load(PAPER, fmu_dir=fmu_dir).with_overrides(fmi=fmi, ordering="gauss-seidel", T=N_STEPS * H)
    assert exp.h == H and exp.n_steps == N_STEPS
    res = cosim.run(exp, 0, progress=False)
    assert res.ok, res.reason
    ours = np.ascontiguousarray(res.recording.block(LOOPS["paper"]["record"]), dtype=np.float64).view(np.uint64)
    np.testing.assert_array_equal(reference[fmi][0], ours)


def test_the_loops_exercise_the_models(reference):
    """Not a trivial run: the pendulum converges to the origin, the actuator saturates and quantises."""
    for fmi in (2, 3):
        paper, di = (a.view(np.float64) for a in reference[fmi])
        rec = LOOPS["paper"]["record"]
        V = paper[:, rec.index("controller.V")]   # from inside G_R (V = R) to the chattering band near 0
        assert V[0] > 1.0 and np.all(V[-500:] < 0.05 * V[0]), (V[0], V[-500:].max())
        y = di[:, LOOPS["double_integrator"]["record"].index("actuator.y")]
        assert np.max(np.abs(y)) > 37.9 and len(np.unique(np.round(y, 12))) > 10
        assert len(np.unique(paper[:, rec.index("controller.u")])) >= 3   # the twisting law switches


@pytest.mark.parametrize("platform", [p.tuple for p in RUNNABLE])
def test_binaries_reproduce_the_host_trajectories_bit_for_bit(foreign, reference, platform):
    runs = foreign(platform)
    assert sorted(runs) == [fmi for fmi in (2, 3) if BY_TUPLE[platform].directory(fmi) is not None]
    for fmi, loops in runs.items():
        for (name, loop), got, want in zip(LOOPS.items(), loops, reference[fmi]):
            diff = np.argwhere(got != want)
            assert diff.size == 0, (f"{platform} FMI {fmi} loop {name}: first difference at step {diff[0][0]}, "
                                    f"{loop['record'][diff[0][1]]}: {got[tuple(diff[0])].view(np.float64)} "
                                    f"against {want[tuple(diff[0])].view(np.float64)}")


# --- what every binary exports --------------------------------------------------------------
def fmi_functions(fmi: int, me: bool) -> set[str]:
    """The functions fmpy's fmi{2,3}Functions.h declares for the common, Co-Simulation and (if ``me``)
    Model Exchange interfaces: the sections that follow the header's declarations of the types."""
    text = (build.fmi_headers() / f"fmi{fmi}Functions.h").read_text()
    sections = re.split(r"/\*{10,}\s*\n(Common Functions|Functions for [^\n]+)", text)
    wanted = {"Common Functions", f"Functions for {'FMI2 for ' if fmi == 2 else ''}Co-Simulation"}
    if me:
        wanted.add(f"Functions for {'FMI2 for ' if fmi == 2 else ''}Model Exchange")
    names = set()
    for title, body in zip(sections[1::2], sections[2::2]):
        if title in wanted:
            names |= set(re.findall(rf"FMI{fmi}_Export\s+\w+TYPE\s+(fmi{fmi}\w+)\s*;", body))
    return names


def test_the_functions_read_from_the_headers_are_the_standards():
    cs2, me2 = fmi_functions(2, False), fmi_functions(2, True)
    cs3, me3 = fmi_functions(3, False), fmi_functions(3, True)
    assert {"fmi2Instantiate", "fmi2DoStep", "fmi2GetReal", "fmi2SerializeFMUstate"} <= cs2
    assert "fmi2GetDerivatives" in me2 - cs2 and "fmi2DoStep" not in me2 - cs2
    assert {"fmi3InstantiateCoSimulation", "fmi3DoStep", "fmi3GetFloat64", "fmi3EnterStepMode"} <= cs3
    assert "fmi3GetContinuousStateDerivatives" in me3 - cs3 and "fmi3ActivateModelPartition" not in me3
    assert len(cs2) == 34 and len(me2) == 44   # FMI 2.0: 25 common + 9 Co-Simulation + 10 Model Exchange


def exported(binary: Path) -> set[str]:
    """The functions ``binary`` exports: a DLL's export table (``llvm-objdump -p``), an ELF or Mach-O
    library's defined external symbols (``llvm-nm``, Mach-O's leading underscore taken off)."""
    head = binary.read_bytes()[:4]
    if head[:2] == b"MZ":
        out = subprocess.run([tool("llvm-objdump", "llvm"), "-p", str(binary)], capture_output=True, text=True,
                             check=True).stdout
        table = out.split("Export Table:", 1)[1]
        return set(re.findall(r"^\s+\d+\s+0x[0-9a-f]+\s+(\S+)$", table, flags=re.M))
    nm = [tool("llvm-nm", "llvm"), "--extern-only", "--defined-only", "--format=just-symbols"]
    if head == b"\x7fELF":
        nm.append("--dynamic")
    out = subprocess.run([*nm, str(binary)], capture_output=True, text=True, check=True).stdout.split()
    return {s[1:] if head != b"\x7fELF" and s.startswith("_") else s for s in out}


@pytest.mark.parametrize("platform", [p.tuple for p in platforms.PLATFORMS])
def test_every_binary_exports_the_fmi_functions_of_its_interfaces_by_plain_name(unpacked, platform):
    p = BY_TUPLE[platform]
    for fmi in (2, 3):
        if p.directory(fmi) is None:
            continue
        for name, u in unpacked["dist", fmi].items():
            binary = u.binary(p.directory(fmi))
            names = exported(binary)
            missing = fmi_functions(fmi, u.md.modelExchange is not None) - names
            assert not missing, f"{binary} does not export {sorted(missing)}"
            assert not {n for n in names if "@" in n}, f"{binary}: decorated names"


# --- the FMUs ------------------------------------------------------------------------------
#: (ELF e_machine | PE machine | Mach-O cputype) of each platform's binaries
MACHINES = {"x86_64-windows": 0x8664, "x86_64-linux": 62, "aarch64-linux": 183, "x86_64-darwin": 0x01000007,
            "aarch64-darwin": 0x0100000C}


def machine(data: bytes) -> tuple[str, int]:
    """(format, machine) from a binary's header."""
    if data[:2] == b"MZ":
        pe = struct.unpack_from("<I", data, 0x3C)[0]
        assert data[pe:pe + 4] == b"PE\0\0"
        return "pe", struct.unpack_from("<H", data, pe + 4)[0]
    if data[:4] == b"\x7fELF":
        return "elf", struct.unpack_from("<H", data, 18)[0]
    magic, cputype = struct.unpack_from("<II", data, 0)
    assert magic == 0xFEEDFACF, hex(magic)   # 64-bit Mach-O, little endian, one architecture
    return "macho", cputype


@pytest.mark.parametrize("name, fmi", ALL)
def test_dist_fmus_carry_a_binary_for_every_platform(dist_fmus, name, fmi):
    formats = {".dll": "pe", ".so": "elf", ".dylib": "macho"}
    with zipfile.ZipFile(build.fmu_path(name, fmi, dist.DIST)) as z:
        binaries = sorted(n for n in z.namelist() if n.startswith("binaries/"))
        want = sorted(f"binaries/{p.directory(fmi)}/{name}{p.extension}" for p in platforms.for_fmi(fmi))
        assert binaries == want
        for p in platforms.for_fmi(fmi):
            data = z.read(f"binaries/{p.directory(fmi)}/{name}{p.extension}")
            assert machine(data) == (formats[p.extension], MACHINES[p.tuple]), p.tuple
    if fmi == 2:
        assert [d.split("/")[1] for d in want] == ["darwin64", "linux64", "win64"]
    else:
        assert [d.split("/")[1] for d in want] == ["aarch64-darwin", "aarch64-linux", "x86_64-darwin",
                                                   "x86_64-linux", "x86_64-windows"]


@pytest.mark.parametrize("name, fmi", ALL)
def test_dist_fmus_differ_from_the_host_build_in_their_binaries_alone(fmus, dist_fmus, name, fmi):
    """The same modelDescription.xml (GUID / instantiationToken included), sources/ and documentation."""
    def members(path):
        with zipfile.ZipFile(path) as z:
            return {n: z.read(n) for n in z.namelist() if not n.startswith("binaries/")}
    host, ours = members(fmus[name, fmi]), members(build.fmu_path(name, fmi, dist.DIST))
    assert ours == host
    assert "modelDescription.xml" in ours and any(n.startswith("sources/") for n in ours)


@pytest.mark.parametrize("name, fmi", ALL)
def test_fmpy_and_fmutool_validate_the_dist_fmus(dist_fmus, name, fmi):
    path = build.fmu_path(name, fmi, dist.DIST)
    assert validate_fmu(str(path)) == []
    fmutool = Path(sys.executable).with_name("fmutool")
    r = subprocess.run([str(fmutool), "-input", str(path), "-check"], capture_output=True, text=True)
    out = r.stdout + r.stderr
    assert r.returncode == 0, out
    assert f"compliant with FMI-{fmi}.0" in out and f"No semantic error against the FMI-{fmi} standard" in out
    assert not re.search(r"\bERROR\b", out), out


@pytest.mark.parametrize("fmi", (2, 3))
def test_dist_sources_rebuild_a_working_binary(dist_fmus, tmp_path, fmi):
    unzip = tmp_path / "fmu"
    with zipfile.ZipFile(build.fmu_path("Pendulum", fmi, dist.DIST)) as z:
        z.extractall(unzip)
    ref = fmpy.simulate_fmu(str(unzip), stop_time=0.05, output_interval=1e-3, fmi_type="CoSimulation")
    shutil.rmtree(unzip / "binaries")
    (tmp_path / "cmake").mkdir()
    build_platform_binary(unzip, build_dir=tmp_path / "cmake")
    assert list((unzip / "binaries").rglob(f"*{fmpy.sharedLibraryExtension}")), "no binary was rebuilt"
    res = fmpy.simulate_fmu(str(unzip), stop_time=0.05, output_interval=1e-3, fmi_type="CoSimulation")
    for col in ref.dtype.names:
        np.testing.assert_array_equal(res[col], ref[col])


# --- reproducible ----------------------------------------------------------------------------
def test_two_clean_builds_give_the_same_sha256sums(dist_fmus, tmp_path):
    assert dist.check_sums(dist_fmus.sums.parent) == []
    again = dist.build_dist(tmp_path / "dist", force=True)
    assert again.built
    assert again.sums.read_text() == dist_fmus.sums.read_text()
    assert len(again.sums.read_text().splitlines()) == len(ALL)


def test_two_clean_host_builds_give_the_same_fmus(fmus, tmp_path):
    again = build.build_all(out=tmp_path / "fmus", force=True)
    for path in again.fmus:
        fmi = int(path.parent.name[-1])
        assert path.read_bytes() == fmus[path.stem, fmi].read_bytes(), path
    with zipfile.ZipFile(again.fmus[0]) as z:
        assert {i.date_time for i in z.infolist()} == {build.ZIP_TIME}


# --- the platform list, the tools ------------------------------------------------------------
def test_docs_platform_table_is_platforms_py():
    """docs/platforms.md's table lists the platforms of twist_fmi/build/platforms.py, in its order, with their
    FMI 2 directory and how each is tested."""
    text = (ROOT / "docs" / "platforms.md").read_text()
    rows = re.findall(r"^\| `([\w-]+)` \| (`\w+`|none) \|[^|]*\| (\w+) \|", text, flags=re.M)
    assert rows == [(p.tuple, f"`{p.fmi2}`" if p.fmi2 else "none", p.check) for p in platforms.PLATFORMS]


def test_readme_platform_table_names_every_binary_directory_of_platforms_py():
    """The README's short table (a platform a row, FMI 2 and FMI 3 columns) names exactly the binaries/
    directories of twist_fmi/build/platforms.py, each in its FMI version's column."""
    text = (ROOT / "README.md").read_text()
    rows = re.findall(r"^\| [^|`]+ \| ([^|]*) \| ([^|]*) \|", text.split("| platform | FMI 2 | FMI 3 |")[1], flags=re.M)
    fmi2 = {d for col, _ in rows for d in re.findall(r"`([\w-]+)`", col)}
    fmi3 = {d for _, col in rows for d in re.findall(r"`([\w-]+)`", col)}
    assert fmi2 == {p.fmi2 for p in platforms.PLATFORMS if p.fmi2}
    assert fmi3 == {p.tuple for p in platforms.PLATFORMS}


def test_a_missing_tool_fails_naming_the_package(monkeypatch):
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(pytest.fail.Exception, match="apt-get install qemu-user"):
        tool("qemu-aarch64", "qemu-user")
    with pytest.raises(pytest.fail.Exception, match="apt-get install wine64"):
        tool("/nonexistent/wine64", "wine64")


def test_a_missing_cross_compiler_is_one_clear_error(monkeypatch, capsys):
    import importlib.util
    from twist_fmi import cli
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "ziglang" else real(name, *a))
    with pytest.raises(TwistFmiError, match=r"pip install 'twist-fmi\[dist\]'"):
        dist.zig()
    assert cli.main(["build", "--platforms", "all", "--out", "/nonexistent/dist", "--force"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("twist-fmi: error: the cross compiler is missing") and err.count("\n") == 1
