"""The FMI layer: the generic slave, the component declarations, the serialised
state, the shim and the build."""
