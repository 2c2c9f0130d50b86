"""The platforms the distributed FMUs carry binaries for: the one list (``make dist``).

Each row is one binary per FMU: its FMI 3 platform tuple (FMI 3.0, section 2.5.1.4.1,
"Platform Tuple Definition"), its FMI 2 directory where FMI 2 names one, the ``zig cc`` target
that builds it, and how ``tests/test_dist.py`` checks it on this (x86_64 Linux) machine.

FMI 2 standardises only ``win32/64``, ``linux32/64`` and ``darwin32/64``, with "64"
meaning 64-bit x86 (FMI 2.0.5, section 2.3, "FMU Distribution"). So ``darwin64`` holds
the x86_64 macOS binary alone, not a universal binary, as in Modelica's Reference-FMUs,
and the FMI 2 FMUs carry no ARM binary: Apple Silicon and ARM Linux take the FMI 3
FMUs (or rebuild an FMI 2 FMU from its ``sources/``).

The targets pin the oldest system each binary needs, so one binary serves many:
glibc 2.17 (the manylinux2014 baseline) on Linux, macOS 11 (the first release on
Apple Silicon), and on Windows the Universal C Runtime (part of Windows 10 and later).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Platform:
    """One binary of a distributed FMU.

    Attributes
    ----------
    tuple : str
        FMI 3 platform tuple, the FMI 3 FMU's ``binaries/`` directory.
    fmi2 : str or None
        FMI 2 ``binaries/`` directory, None when FMI 2 names none for this platform.
    target : str
        ``zig cc -target`` (architecture-os-abi, with the minimum OS or libc version).
    extension : str
        Shared library extension.
    check : str
        How the tests check the binary here: ``native`` (run on this machine), ``wine``
        (run under Debian's wine64), ``qemu`` (run under qemu-aarch64) or ``exports``
        (cannot run here: every FMI function of its interfaces is exported).
    """

    tuple: str
    fmi2: str | None
    target: str
    extension: str
    check: str

    def directory(self, fmi: int) -> str | None:
        """The ``binaries/`` directory of this platform in an FMI ``fmi`` FMU, None if it has none."""
        return self.fmi2 if fmi == 2 else self.tuple


PLATFORMS = (
    Platform("x86_64-windows", "win64", "x86_64-windows-gnu", ".dll", "wine"),
    Platform("x86_64-linux", "linux64", "x86_64-linux-gnu.2.17", ".so", "native"),
    Platform("aarch64-linux", None, "aarch64-linux-gnu.2.17", ".so", "qemu"),
    Platform("x86_64-darwin", "darwin64", "x86_64-macos.11.0", ".dylib", "exports"),
    Platform("aarch64-darwin", None, "aarch64-macos.11.0", ".dylib", "exports"),
)


def for_fmi(fmi: int) -> list[Platform]:
    """The platforms an FMI ``fmi`` FMU carries, in the order of :data:`PLATFORMS`."""
    return [p for p in PLATFORMS if p.directory(fmi) is not None]
