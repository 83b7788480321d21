"""Co-simulation of any SSP system of FMI 2.0 FMUs: reading SSP, loading the
FMUs (:mod:`.fmu`), the connection rules, the execution, the observers.
Generic: no robot names."""
