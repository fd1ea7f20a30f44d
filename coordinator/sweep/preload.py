"""Imported by every Dask worker when it starts (`distributed` preload, run.py): the modules a
job needs, so that numpy, scipy and cornet are imported once per worker, not in its first job."""
import coordinator.certify_cmd  # noqa: F401
import coordinator.simulate_cmd  # noqa: F401
import coordinator.sweep.jobs  # noqa: F401
import shared.design  # noqa: F401
