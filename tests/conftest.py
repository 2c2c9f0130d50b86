"""Shared fixtures. Several test modules use these: add fixtures, don't replace the file."""
from __future__ import annotations

import pytest

from twist_fmi import build


@pytest.fixture(scope="session")
def fmus():
    """Build (incrementally) and return {(name, fmi_version): path} for every FMU built."""
    result = build.build_all()
    return {(p.stem, int(p.parent.name[-1])): p for p in result.fmus}


@pytest.fixture(scope="session")
def dist_fmus():
    """Build (incrementally) the distributed FMUs, every platform's binary (twist_fmi/build/dist.py), into
    build/dist: the :class:`twist_fmi.build.dist.DistResult`."""
    from twist_fmi.build import dist
    return dist.build_dist()


@pytest.fixture(scope="session")
def fmu_dir(fmus):
    """The directory holding fmi2/ and fmi3/."""
    return next(iter(fmus.values())).parent.parent


class FmuInstance:
    """A name-based driver of one FMU instance, CS or ME, FMI 2 or 3, over fmpy's low-level
    classes: ``set``/``get`` by name, ``init``, ``step`` (CS); ``states``/``set_states``/
    ``derivatives`` (ME, in Continuous-Time Mode after ``init``)."""

    def __init__(self, path, fmi, unzipdir, me=False, name="inst"):
        import fmpy
        from fmpy.fmi2 import FMU2Model, FMU2Slave
        from fmpy.fmi3 import FMU3Model, FMU3Slave
        self.md = fmpy.read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.fmi, self.me, self.t = fmi, me, 0.0
        kind = self.md.modelExchange if me else self.md.coSimulation
        cls = {(2, False): FMU2Slave, (2, True): FMU2Model, (3, False): FMU3Slave, (3, True): FMU3Model}[fmi, me]
        self.fmu = cls(guid=self.md.guid, unzipDirectory=fmpy.extract(str(path), unzipdir=str(unzipdir)),
                       modelIdentifier=kind.modelIdentifier, instanceName=name)
        self.fmu.instantiate()

    def set(self, **values):
        for k, v in values.items():
            if self.types[k] == "Boolean":
                self.fmu.setBoolean([self.vr[k]], [bool(v)])
            else:
                (self.fmu.setReal if self.fmi == 2 else self.fmu.setFloat64)([self.vr[k]], [float(v)])

    def get(self, *names):
        vrs = [self.vr[n] for n in names]
        values = (self.fmu.getReal if self.fmi == 2 else self.fmu.getFloat64)(vrs)
        return values[0] if len(names) == 1 else values

    def init(self, start=0.0, **params):
        self.set(**params)
        self.t = start
        if self.fmi == 2:
            self.fmu.setupExperiment(startTime=start)
            self.fmu.enterInitializationMode()
        else:
            self.fmu.enterInitializationMode(startTime=start)
        self.fmu.exitInitializationMode()
        if self.me:
            if self.fmi == 2:
                self.fmu.newDiscreteStates()
            else:
                self.fmu.updateDiscreteStates()
            self.fmu.enterContinuousTimeMode()
        return self

    def step(self, h):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def set_states(self, *x):
        from ctypes import c_double
        self.fmu.setContinuousStates((c_double * len(x))(*x), len(x))

    def derivatives(self, n):
        from ctypes import c_double
        dx = (c_double * n)()
        (self.fmu.getDerivatives if self.fmi == 2 else self.fmu.getContinuousStateDerivatives)(dx, n)
        return list(dx)

    def close(self):
        from fmpy.fmi1 import FMICallException
        try:
            self.fmu.terminate()
        except FMICallException:  # never initialized, or already terminated
            pass
        self.fmu.freeInstance()


@pytest.fixture
def fmu_instance(fmus, tmp_path):
    """``fmu_instance(name, fmi, me=False)``: a new :class:`FmuInstance`, freed after the test."""
    made = []

    def make(name, fmi, me=False):
        inst = FmuInstance(fmus[name, fmi], fmi, tmp_path / f"{name}{fmi}{'me' if me else 'cs'}{len(made)}", me=me)
        made.append(inst)
        return inst
    yield make
    for inst in made:
        inst.close()


@pytest.fixture(scope="session", autouse=True)
def _band_cache(tmp_path_factory):
    """Certified-band results (analysis/band.py) go to a fresh cache, not the user's ~/.cache."""
    import os
    old = os.environ.get("TWIST_FMI_CACHE")
    os.environ["TWIST_FMI_CACHE"] = str(tmp_path_factory.mktemp("twist-fmi-cache"))
    yield
    if old is None:
        os.environ.pop("TWIST_FMI_CACHE", None)
    else:
        os.environ["TWIST_FMI_CACHE"] = old


@pytest.fixture(scope="session")
def foreign_fmu(tmp_path_factory):
    """``foreign_fmu(source, *options, feedthrough=False)``: the path of a pythonfmu FMU built from the
    source text of a ``pythonfmu.Fmi2Slave`` subclass (:func:`foreign_fmus.build`), once per session."""
    import hashlib
    import foreign_fmus
    built = {}

    def make(source, *options, feedthrough=False):
        key = hashlib.sha256(repr((source, options, feedthrough)).encode()).hexdigest()[:16]
        if key not in built:
            built[key] = foreign_fmus.build(source, tmp_path_factory.mktemp(f"foreign-{key}"), *options,
                                            feedthrough=feedthrough)
        return built[key]
    return make
