"""Foreign FMUs for the tests: FMI 2 Co-Simulation FMUs whose code is Python, built with pythonfmu.

Our own FMUs are compiled C (fmu_src/); a user's plant may come from any
tool. pythonfmu (a test dependency, never inside a shipped FMU) packs a
Python class as an FMU whose binary embeds the *importer's* interpreter: its
``do_step`` runs in this very process, under our signal handlers, which is
what makes it the hard case for Ctrl-C (issue 24).

:func:`build` takes the source text of a ``pythonfmu.Fmi2Slave`` subclass
and returns the path of the FMU ``pythonfmu build`` made of it; any test can
use it for any plant (the ``foreign_fmu`` fixture in conftest.py caches the
builds for the session). :data:`CART` is a ready-made plant.
"""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

#: A double-integrator plant ``q'' = tau`` (explicit Euler over ``substeps`` per step), inputs ``tau``,
#: outputs ``q``, ``qd``, parameters ``q0``, ``qd0``. When the environment variable
#: ``TWIST_FMI_TEST_GATE`` names a FIFO, the first ``do_step`` at or after ``gate_t`` [s] waits at it
#: (:func:`gates.wait_here`) until the test has opened it for writing (so "the FMU is inside do_step" is a
#: fact the test waits on, not a time) and closed it again.
CART = '''
import os
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Cart(Fmi2Slave):
    author = "twist-fmi tests"
    description = "double integrator q'' = tau, in Python (pythonfmu)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.q = 0.0
        self.qd = 0.0
        self.tau = 0.0
        self.q0 = 0.0
        self.qd0 = 0.0
        self.gate_t = 0.05
        self.substeps = 4.0
        self._gated = False
        self.register_variable(Real("q", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.register_variable(Real("qd", causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.register_variable(Real("tau", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        for name in ("q0", "qd0", "gate_t", "substeps"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def exit_initialization_mode(self):
        self.q, self.qd = self.q0, self.qd0

    def do_step(self, current_time, step_size):
        if os.environ.get("TWIST_FMI_TEST_GATE") and not self._gated and current_time >= self.gate_t:
            self._gated = True
            import gates             # tests/gates.py, on the child's PYTHONPATH (Gate.env)
            gates.wait_here()        # until the test has opened the FIFO for writing and closed it again
        n = max(1, int(self.substeps))
        dt = step_size / n
        for _ in range(n):
            self.q += dt * self.qd
            self.qd += dt * self.tau
        return True
'''


#: A DC servo, the README's plant of your own (examples/own_plant.toml): J speed' = torque_cmd - c speed,
#: angle' = speed, solved exactly over each step with torque_cmd held. Input ``torque_cmd`` [N.m], outputs
#: ``angle`` [rad] and ``speed`` [rad/s], parameters ``J`` [kg.m2], ``c`` [N.m.s/rad] and the start values
#: ``angle0``, ``speed0``. No units declared and, as pythonfmu writes them, no output dependencies.
SERVO = '''
import math
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class ServoMotor(Fmi2Slave):
    author = "twist-fmi tests"
    description = "DC servo J speed' = torque_cmd - c speed, in Python (pythonfmu)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.angle = 0.0
        self.speed = 0.0
        self.torque_cmd = 0.0
        self.J = 0.01
        self.c = 5e-4
        self.angle0 = 0.0
        self.speed0 = 0.0
        for name in ("angle", "speed"):
            self.register_variable(Real(name, causality=Fmi2Causality.output, variability=Fmi2Variability.continuous))
        self.register_variable(Real("torque_cmd", causality=Fmi2Causality.input,
                                    variability=Fmi2Variability.continuous))
        for name in ("J", "c", "angle0", "speed0"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))

    def exit_initialization_mode(self):
        self.angle, self.speed = self.angle0, self.speed0

    def do_step(self, current_time, step_size):
        a, beta, h = self.c / self.J, 1.0 / self.J, step_size
        if a * h < 1e-9:   # no friction: the double integrator
            self.angle += h * self.speed + 0.5 * h * h * beta * self.torque_cmd
            self.speed += h * beta * self.torque_cmd
            return True
        e = -math.expm1(-a * h)   # 1 - exp(-a h)
        w_inf = beta * self.torque_cmd / a
        self.angle += w_inf * h + (self.speed - w_inf) * e / a
        self.speed = w_inf + (self.speed - w_inf) * (1.0 - e)
        return True
'''

def build(source: str, dest: str | os.PathLike, *options: str, feedthrough: bool = False) -> Path:
    """Build an FMU from the source text of one ``pythonfmu.Fmi2Slave`` subclass.

    Parameters
    ----------
    source : str
        A Python module defining the slave class; the FMU's model name and
        file name are the class's name.
    dest : path-like
        A folder for the script and the FMU (created).
    options : str
        More ``pythonfmu build`` options (default: ``--no-external-tool``
        only, so that the FMU declares that it needs no tool).
    feedthrough : bool
        pythonfmu declares no ``dependencies`` for the outputs, which by FMI 2
        means that each may depend directly on every input (an algebraic loop
        under Gauss-Seidel in any feedback loop). False (default): the
        modelDescription.xml is rewritten with ``dependencies=""`` on every
        output, for a plant whose outputs are its states; True: kept as built.

    Returns
    -------
    Path
        ``dest/<ClassName>.fmu``.
    """
    import re
    m = re.search(r"^class\s+(\w+)\s*\(", source, re.M)
    if m is None:
        raise ValueError("source: expected a class deriving from pythonfmu.Fmi2Slave")
    name = m.group(1)
    d = Path(dest)
    d.mkdir(parents=True, exist_ok=True)
    script = d / f"{name.lower()}_slave.py"
    script.write_text(textwrap.dedent(source))
    r = subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script), "-d", str(d),
                        "--no-external-tool", *options], capture_output=True, text=True, cwd=d, timeout=600)
    fmu = d / f"{name}.fmu"
    if r.returncode != 0 or not fmu.is_file():
        raise RuntimeError(f"pythonfmu build failed for {name} (is pythonfmu installed? it is in the test extra: "
                           f"pip install -e '.[test]'):\n{r.stdout}\n{r.stderr}")
    if not feedthrough:
        _no_feedthrough(fmu)
    return fmu


def _no_feedthrough(fmu: Path) -> None:
    """Rewrite the FMU's modelDescription.xml: ``dependencies=""`` on each ModelStructure output."""
    import re
    import zipfile
    tmp = fmu.with_name(fmu.name + ".rewrite")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item.filename)
            if item.filename == "modelDescription.xml":
                text = data.decode("utf-8")
                head, sep, rest = text.partition("<Outputs>")
                body, sep2, tail = rest.partition("</Outputs>")
                body = re.sub(r'<Unknown index="(\d+)"\s*/>', r'<Unknown index="\1" dependencies=""/>', body)
                data = (head + sep + body + sep2 + tail).encode("utf-8")
            dst.writestr(item, data)
    tmp.replace(fmu)
