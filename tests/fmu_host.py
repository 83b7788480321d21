"""A minimal fmpy host for the FMU tests: one instance, values by name."""

import shutil

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fjr_fmu.cosim.fmu import callbacks_logging_to


class Instance:
    def __init__(self, fmu_path, name="instance", parameters=None, logs=None):
        self.md = read_model_description(str(fmu_path))
        self.dir = extract(str(fmu_path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.logs = logs if logs is not None else []
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(loggingOn=True, callbacks=callbacks_logging_to(self.logs))
        self.parameters = parameters or {}
        self.t, self.k, self.h = 0.0, 0, 1e-3

    def initialize(self):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(self.parameters)
        self.fmu.exitInitializationMode()
        return self

    def set(self, values):
        for name, value in values.items():
            kind = self.type[name]
            if kind == "Real":
                self.fmu.setReal([self.vr[name]], [float(value)])
            elif kind == "Integer":
                self.fmu.setInteger([self.vr[name]], [int(value)])
            else:
                self.fmu.setString([self.vr[name]], [str(value)])

    def get(self, names):
        return self.fmu.getReal([self.vr[n] for n in names])

    def step(self):
        self.fmu.doStep(currentCommunicationPoint=self.k * self.h, communicationStepSize=self.h)
        self.k += 1

    def free(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)
