"""Imported by every Dask worker when it starts (`distributed` preload, run.py): the modules a
job needs, so that numpy, scipy and cornet are imported once per worker, not in its first job."""
import importlib

for _name in ("coordinator.analysis.certify_cmd", "coordinator.analysis.simulate_cmd", "coordinator.sweep.jobs", "shared.design"):
    importlib.import_module(_name)
